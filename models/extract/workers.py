"""The extractor's worker side: one simulator per worker, the samples of a chunk, workers that die with their parent,
and the extractor's own process pool, started again when a worker is killed."""

from __future__ import annotations

import contextlib
import ctypes
import os
import queue
import signal
import sys
import threading
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from models.errors import ExtractionFailed
from models.extract.locks import HELD_LOCK_FDS
from models.interrupts import deferred_signals
from models.system import StepResult, System, identity_digest
from models.vertices import interpolate

__all__ = ["worker_simulator", "die_with_parent", "init_worker", "one_sample", "run_chunk", "WorkerPool",
           "MAX_POOL_RESTARTS", "deferred_signals"]

_PARENT_POLL_S = 1.0
#: How many times in one run :class:`WorkerPool` starts a new pool after a worker died.
MAX_POOL_RESTARTS = 3


_LOCAL = threading.local()


def worker_simulator(system: System):
    """This worker's simulator of ``system`` (built once per process or thread and identity)."""
    key = identity_digest({"system": system.name, "identity": system.identity()})
    cache = getattr(_LOCAL, "cache", None)
    if cache is None or cache[0] != key:
        _LOCAL.cache = (key, system.make_simulator())
    return _LOCAL.cache[1]


def die_with_parent(parent_pid: int) -> None:
    """Make this worker exit when ``parent_pid`` is gone: a parent-death signal (Linux) and a watching thread."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(_PARENT_POLL_S)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="stmplan-parent-watch", daemon=True).start()


def init_worker(system: System, parent_pid: int) -> None:
    """Initializer of the default pool's processes: drop inherited locks, die with the parent, build the simulator.

    A worker ignores SIGINT: Ctrl-C in a terminal reaches the whole process group, and the extractor, not each
    worker, answers it (the workers then die with it). SIGTERM ends a worker (the default, not a handler the
    extractor's process had when it forked).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the CLI's handler, inherited through fork
    for fd in list(HELD_LOCK_FDS):
        with contextlib.suppress(OSError):
            os.close(fd)
    HELD_LOCK_FDS.clear()
    die_with_parent(parent_pid)
    worker_simulator(system)


def one_sample(system: System, sim, samples: int, seed: int, job) -> dict:
    """One macro step of job ``(cell, u, k)`` and where it went.

    Cells: ``{"job", "next": cell, "clipped", "record"}``. Vertices (``system.scheme``): ``"next"`` is the list
    of vertices with a positive interpolation weight and ``"weights"`` their weights (a goal successor: its
    :meth:`~models.system.System.goal_cell` with weight 1).
    """
    cell, u, k = job
    rng = None if samples == 1 else np.random.default_rng(np.random.SeedSequence([seed, cell, u, k]))
    state = system.draw_state(int(cell), rng)
    out = system.step(sim, state, int(u))
    if not isinstance(out, StepResult):
        out = StepResult(*out)
    head = {"job": [int(cell), int(u), int(k)]}
    if getattr(system, "scheme", "cells") != "vertices":
        d = system.discretise(out.state)
        return {**head, "next": int(d.cell), "clipped": list(d.clipped), "record": dict(out.record)}
    values, goal = system.successor(out.state)
    if goal:
        return {**head, "next": [int(system.goal_cell(values))], "weights": [1.0], "clipped": [],
                "record": dict(out.record)}
    r = interpolate(system.grid, values, system.weights)
    keep = r.weights > 0.0
    names = system.grid.names
    return {**head, "next": [int(v) for v in r.vertices[keep]], "weights": [float(w) for w in r.weights[keep]],
            "clipped": [names[a] for a in np.flatnonzero(r.clipped)], "record": dict(out.record)}


def run_chunk(system: System, samples: int, seed: int, jobs: list) -> list[dict]:
    """Simulate a list of ``(cell, u, k)`` jobs in this process (simulator built once per process/thread)."""
    sim = worker_simulator(system)
    out = []
    for job in jobs:
        errors = []
        for _attempt in range(2):
            try:
                out.append(one_sample(system, sim, samples, seed, job))
                break
            except Exception as exc:  # noqa: BLE001 - a failing sample is recorded, not fatal
                errors.append(f"{type(exc).__name__}: {exc}")
        else:
            out.append({"job": [int(j) for j in job], "next": -1, "error": errors[-1], "attempts": 2})
    return out


class InlineExecutor(Executor):
    """An executor that runs each task at once in this thread (one worker and no pool to start).

    The extractor uses it for a batched system with ``workers=1``: a columnar chunk is large enough that a
    process pool only adds its start-up time.
    """

    def __init__(self, system: System) -> None:
        self._system = system

    def submit(self, fn, /, *args, **kwargs) -> Future:
        fut: Future = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future, as a pool would
            fut.set_exception(exc)
        return fut


class WorkerPool(Executor):
    """The extractor's own process pool (workers from :func:`init_worker`), started again when a worker dies.

    A worker killed (``kill -9``, the OOM killer) or crashed breaks a :class:`ProcessPoolExecutor` for good: every
    pending call fails with ``BrokenProcessPool``. Here those calls go to a new pool instead, so a run survives
    the loss of a worker and gives the same model; after ``max_restarts`` new pools in one run (a simulator that
    kills its worker each time) they fail with :class:`~models.errors.ExtractionFailed`. New pools are started
    by a thread of this object that lives as long as it: a worker's parent-death signal follows the thread that
    forked it, so a pool started from the broken pool's own (ending) thread would lose its workers at once.

    Parameters
    ----------
    system : System
        Built once in each worker.
    n_workers : int
        Processes of each pool.
    max_restarts : int
        New pools allowed after the first (default :data:`MAX_POOL_RESTARTS`).
    """

    def __init__(self, system: System, n_workers: int, *, max_restarts: int = MAX_POOL_RESTARTS) -> None:
        self._options = {"max_workers": n_workers, "initializer": init_worker, "initargs": (system, os.getpid())}
        self._lock = threading.Lock()
        self._pool = ProcessPoolExecutor(**self._options)
        self._unstarted = {self._pool}
        self._closed = False
        self._retries: queue.SimpleQueue = queue.SimpleQueue()
        self._respawner = threading.Thread(target=self._respawn, name="stmplan-pool-respawn", daemon=True)
        self._respawner.start()
        self.restarts = 0
        self.max_restarts = max_restarts

    def submit(self, fn, /, *args, **kwargs) -> Future:
        outer: Future = Future()
        self._submit(outer, fn, args, kwargs)
        return outer

    def _submit(self, outer: Future, fn, args, kwargs) -> None:
        while True:
            with self._lock:
                if self._closed:
                    raise RuntimeError("cannot schedule new futures after shutdown")
                pool = self._pool
            try:
                if pool in self._unstarted:  # the first call forks the workers
                    self._unstarted.discard(pool)
                    with deferred_signals():
                        inner = pool.submit(fn, *args, **kwargs)
                else:
                    inner = pool.submit(fn, *args, **kwargs)
                break
            except BrokenProcessPool as exc:  # broken before this call: a new pool, or the end
                if not self._restart(pool):
                    outer.set_exception(self._failed(exc))
                    return
        inner.add_done_callback(lambda f: self._done(outer, f, pool, (fn, args, kwargs)))

    def _done(self, outer: Future, inner: Future, pool: ProcessPoolExecutor, call) -> None:
        """An inner call ended (in the pool's thread): pass its result on, or hand it to the respawning thread."""
        if inner.cancelled():
            outer.cancel()
        elif isinstance(inner.exception(), BrokenProcessPool):
            self._retries.put((outer, pool, inner.exception(), call))
        elif inner.exception() is not None:
            outer.set_exception(inner.exception())
        else:
            outer.set_result(inner.result())

    def _respawn(self) -> None:
        while (item := self._retries.get()) is not None:
            outer, pool, exc, (fn, args, kwargs) = item
            if self._restart(pool):
                try:
                    self._submit(outer, fn, args, kwargs)
                except RuntimeError:  # shut down meanwhile
                    outer.cancel()
            elif self._closed:
                outer.cancel()
            else:
                outer.set_exception(self._failed(exc))

    def _restart(self, broken: ProcessPoolExecutor) -> bool:
        """A new pool in place of ``broken`` (one per broken pool); False when closed or out of restarts."""
        with self._lock:
            if self._closed:
                return False
            if self._pool is not broken:  # started already for another call of the broken pool
                return True
            if self.restarts >= self.max_restarts:
                return False
            self.restarts += 1
            broken.shutdown(wait=False)
            self._pool = ProcessPoolExecutor(**self._options)
            self._unstarted.add(self._pool)
            return True

    def _failed(self, exc: BaseException) -> ExtractionFailed:
        err = ExtractionFailed(f"a worker process of the extraction died {self.restarts + 1} times (killed, out of "
                               f"memory, or its simulator crashed); the shards written so far are kept for resume")
        err.__cause__ = exc
        return err

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            self._closed = True
            pool = self._pool
        pool.shutdown(wait=wait, cancel_futures=cancel_futures)
        self._retries.put(None)
        if wait:
            self._respawner.join()
