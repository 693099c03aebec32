"""The generic sampling extractor: any :class:`models.system.System` -> :class:`TransitionModel` (DESIGN.md section 5).

From the start cells outward: for every discovered non-goal state and each action, ``K``
continuous states are drawn inside the cell, simulated for one macro step, discretised and
counted; ``P = counts / K``. Without exploration limits a state is expanded as soon as it is
discovered (no barrier between breadth-first waves, so the workers stay busy); the result is the
closure of the start cells whatever the order in which samples finish. With ``max_waves`` or
``max_states`` the exploration goes wave by wave so that the limits are exact.

* Seeds: sample ``k`` of ``(cell, u)`` uses ``numpy.random.default_rng(SeedSequence([seed, cell, u, k]))``;
  with ``K = 1`` the single sample is the cell centre (``rng=None``: a deterministic model).
* Work runs on any :class:`concurrent.futures.Executor` (a process pool by default, a Dask
  ``Client.get_executor()``, a thread pool); each worker builds its simulator once. Results are
  sorted by ``(cell, action, sample)`` before the model is built, so the same seed gives the same
  model whatever the executor or worker count; ``meta["run"]`` is the only part that differs.
* Failures: a sample whose simulation raises is retried once, then recorded in
  ``meta["failures"]`` and left out of the counts.
* Shards (``shard_dir``): each finished chunk is written there atomically as a JSON shard, under a
  manifest (``stmplan-shards.json``: system, identity digest, K, seed, grid, starts, limits, code
  version) and a lock (``stmplan-shards.lock``). ``resume=True`` takes over the shards of the same
  run and samples only what is missing; a shard of another run, or a folder of another run, is
  refused with one line; a damaged shard (truncated, invalid JSON, wrong count or checksum) is
  ignored with a warning and its samples are drawn again. :func:`remove_shards` deletes only the
  files this module wrote, and the folder only if it created it and it is then empty.
* Workers of the default process pool die with the extractor however it dies (Linux
  ``PR_SET_PDEATHSIG`` plus a thread watching the parent pid).

This module imports no system package.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import hashlib
import json
import math
import os
import re
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, as_completed, wait
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from models._atomic import atomic_write_text
from models.errors import ModelError
from models.system import StepResult, System, identity_digest
from models.transition import TransitionModel

__all__ = ["extract", "ExtractionInterrupted", "ShardWarning", "remove_shards", "RemovedShards", "file_lock", "SHARD_FORMAT",
           "MANIFEST_NAME", "LOCK_NAME"]

SHARD_FORMAT = "stmplan-shard-2"
MANIFEST_FORMAT = "stmplan-shards-2"
MANIFEST_NAME = "stmplan-shards.json"
LOCK_NAME = "stmplan-shards.lock"
SEEDING = "numpy SeedSequence([seed, cell, control, sample]); samples=1 uses cell centres"
_SHARD_RE = re.compile(r"^shard-(?:w(\d+)-)?(\d{6,})\.json$")
_TEMP_RE = re.compile(r"^\.(?:shard-(?:w\d+-)?\d{6,}\.json|stmplan-shards\.json)\..+\.tmp$")
_PARENT_POLL_S = 1.0


class ExtractionInterrupted(RuntimeError):
    """Raised by an ``on_shard`` callback to stop a run (the shards written so far are kept)."""


class ShardWarning(UserWarning):
    """A shard folder held damaged shards: they were ignored and their samples drawn again."""


# ------------------------------------------------------------------ locks
_HELD_LOCK_FDS: set[int] = set()  # closed in forked workers so that a lock dies with its owner


class file_lock(contextlib.AbstractContextManager):  # noqa: N801 - used like a function: ``with file_lock(p, w):``
    """An exclusive ``flock`` on ``path`` (created; removed on release), refused at once if another process holds it.

    The kernel drops the lock when its holder dies, so a killed run never blocks the next one.

    Parameters
    ----------
    path : path
        The lock file.
    what : str
        What it protects, for the refusal message (e.g. ``"output 'm.npz'"``).

    Raises
    ------
    ModelError
        Another live process (or another run in this one) holds the lock.
    """

    def __init__(self, path, what: str) -> None:
        self.path = Path(path)
        self.what = what
        self.fd: int | None = None

    def __enter__(self) -> file_lock:
        import fcntl

        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise
                holder = ""
                with contextlib.suppress(OSError):
                    holder = self.path.read_text(encoding="ascii").strip()
                raise ModelError(f"{self.what} is in use by another extraction"
                                 f"{f' (pid {holder})' if holder else ''}; lock file {str(self.path)!r}") from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:  # else the previous holder removed the file between our open and our lock: try again
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        self.fd = fd
        _HELD_LOCK_FDS.add(fd)
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
            _HELD_LOCK_FDS.discard(self.fd)
            os.close(self.fd)
            self.fd = None


# ------------------------------------------------------------------ worker side
_LOCAL = threading.local()


def _simulator(system: System):
    """This worker's simulator of ``system`` (built once per process or thread and identity)."""
    key = identity_digest({"system": system.name, "identity": system.identity()})
    cache = getattr(_LOCAL, "cache", None)
    if cache is None or cache[0] != key:
        _LOCAL.cache = (key, system.make_simulator())
    return _LOCAL.cache[1]


def _die_with_parent(parent_pid: int) -> None:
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


def _init_worker(system: System, parent_pid: int) -> None:
    """Initializer of the default pool's processes: drop inherited locks, die with the parent, build the simulator."""
    for fd in list(_HELD_LOCK_FDS):
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD_LOCK_FDS.clear()
    _die_with_parent(parent_pid)
    _simulator(system)


def _one_sample(system: System, sim, samples: int, seed: int, job) -> dict:
    cell, u, k = job
    rng = None if samples == 1 else np.random.default_rng(np.random.SeedSequence([seed, cell, u, k]))
    state = system.draw_state(int(cell), rng)
    out = system.step(sim, state, int(u))
    if not isinstance(out, StepResult):
        out = StepResult(*out)
    d = system.discretise(out.state)
    return {"job": [int(cell), int(u), int(k)], "next": int(d.cell), "clipped": list(d.clipped),
            "record": dict(out.record)}


def _run_chunk(system: System, samples: int, seed: int, jobs: list) -> list[dict]:
    """Simulate a list of ``(cell, u, k)`` jobs in this process (simulator built once per process/thread)."""
    sim = _simulator(system)
    out = []
    for job in jobs:
        errors = []
        for _attempt in range(2):
            try:
                out.append(_one_sample(system, sim, samples, seed, job))
                break
            except Exception as exc:  # noqa: BLE001 - a failing sample is recorded, not fatal
                errors.append(f"{type(exc).__name__}: {exc}")
        else:
            out.append({"job": [int(j) for j in job], "next": -1, "error": errors[-1], "attempts": 2})
    return out


# ------------------------------------------------------------------ shards
def _code_digest(system: System) -> str:
    here = Path(__file__).parent
    files = [here / n for n in ("extract.py", "system.py", "grid.py", "transition.py")]
    files += [Path(p) for p in system.source_files()]
    h = hashlib.sha256()
    for p in files:
        with contextlib.suppress(OSError):
            h.update(p.name.encode("utf-8") + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _code_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("stmplan")
    except PackageNotFoundError:
        return "unknown"


def _manifest(system: System, samples, seed, starts, max_states, max_waves) -> dict:
    ident = system.identity()
    body = {"format": MANIFEST_FORMAT, "system": system.name, "identity": ident,
            "identity_digest": identity_digest(ident), "samples": samples, "seed": seed,
            "grid": system.grid.to_json(), "actions": list(system.actions), "starts": list(starts),
            "max_states": max_states, "max_waves": max_waves,
            "code": {"stmplan": _code_version(), "sources": _code_digest(system)}}
    body = json.loads(json.dumps(body, sort_keys=True, allow_nan=False))  # tuples -> lists, as read back
    body["run_id"] = hashlib.sha256(json.dumps(body, sort_keys=True).encode("utf-8")).hexdigest()[:16]
    return body


def _results_digest(results) -> str:
    return hashlib.sha256(json.dumps(results, sort_keys=True, separators=(",", ":")).encode("utf-8")).hexdigest()


def _valid_result(r, n_cells: int, n_actions: int, samples: int) -> bool:
    if not isinstance(r, dict):
        return False
    job, nxt = r.get("job"), r.get("next")
    if not (isinstance(job, list) and len(job) == 3 and all(type(j) is int for j in job)):
        return False
    c, u, k = job
    if not (0 <= c < n_cells and 0 <= u < n_actions and 0 <= k < samples and type(nxt) is int):
        return False
    if nxt == -1:
        return isinstance(r.get("error"), str)
    return 0 <= nxt < n_cells and isinstance(r.get("clipped"), list) and isinstance(r.get("record"), dict)


def _read_shard(path: Path, run_id: str, n_cells: int, n_actions: int, samples: int):
    """``(results, None)`` for a sound shard of this run, ``(None, why)`` for a damaged one; raises for another run's."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return None, f"unreadable ({type(exc).__name__})"
    if not isinstance(data, dict) or data.get("format") != SHARD_FORMAT:
        return None, f"not a {SHARD_FORMAT} file"
    if data.get("run_id") != run_id:
        raise ModelError(f"shard {str(path)!r} belongs to another run (run id {data.get('run_id')!r}, this run "
                         f"{run_id!r}); it is never mixed in - use another shard folder")
    results = data.get("results")
    if not isinstance(results, list) or data.get("n") != len(results):
        return None, "wrong sample count"
    if data.get("digest") != _results_digest(results):
        return None, "checksum mismatch"
    if not all(_valid_result(r, n_cells, n_actions, samples) for r in results):
        return None, "invalid sample entries"
    return results, None


@dataclass(frozen=True)
class _Opened:
    done: dict
    next_index: int
    damaged: tuple[str, ...]


def _our_shard_files(shard_dir: Path) -> list[tuple[int, Path]]:
    out = []
    for p in shard_dir.iterdir():
        m = _SHARD_RE.match(p.name)
        if m and p.is_file():
            out.append((int(m.group(2)), p))
    return sorted(out)


def _open_shards(shard_dir: Path, manifest: dict, resume: bool, created: bool, n_cells: int, n_actions: int,
                 samples: int) -> _Opened:
    mpath = shard_dir / MANIFEST_NAME
    files = _our_shard_files(shard_dir)
    done: dict[tuple, dict] = {}
    damaged: list[str] = []
    if mpath.exists():
        try:
            old = json.loads(mpath.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError):
            raise ModelError(f"shard folder {str(shard_dir)!r}: its manifest {MANIFEST_NAME} is damaged; "
                             f"use another shard folder") from None
        if not isinstance(old, dict) or old.get("format") != MANIFEST_FORMAT:
            raise ModelError(f"shard folder {str(shard_dir)!r}: {MANIFEST_NAME} is not a {MANIFEST_FORMAT} "
                             f"manifest; use another shard folder")
        if not resume:
            raise ModelError(f"shard folder {str(shard_dir)!r} already holds a run; pass resume=True "
                             f"(--resume) to continue it or choose another folder")
        if old.get("run_id") != manifest["run_id"]:
            diff = sorted(k for k in manifest if k != "run_id" and old.get(k) != manifest[k])
            raise ModelError(f"cannot resume from {str(shard_dir)!r}: it holds another run (different "
                             f"{', '.join(diff) or 'run id'}); choose another shard folder")
        created = bool(old.get("created_dir", False))
        for _, p in files:
            results, why = _read_shard(p, manifest["run_id"], n_cells, n_actions, samples)
            if results is None:
                damaged.append(f"{p.name} ({why})")
                continue
            for r in results:
                key = tuple(r["job"])
                if key in done and done[key] != r:
                    raise ModelError(f"shard {str(p)!r} contradicts an earlier shard on sample {list(key)}; "
                                     f"use another shard folder")
                done[key] = r
        if damaged:
            warnings.warn(f"shard folder {str(shard_dir)!r}: ignored damaged shard(s) {', '.join(damaged)}; "
                          f"their samples are drawn again", ShardWarning, stacklevel=3)
    else:
        if files:
            raise ModelError(f"shard folder {str(shard_dir)!r} holds shard files ({files[0][1].name}, ...) but no "
                             f"{MANIFEST_NAME}; choose another shard folder")
        atomic_write_text(mpath, json.dumps({**manifest, "created_dir": created}, sort_keys=True))
    next_index = files[-1][0] + 1 if files else 0
    return _Opened(done, next_index, tuple(damaged))


@dataclass(frozen=True)
class RemovedShards:
    """What :func:`remove_shards` did.

    Attributes
    ----------
    removed : int
        Files removed (shards of the run, its manifest, lock and temporaries).
    kept : tuple of str
        Names left in the folder (not ours, or damaged).
    folder_removed : bool
        Whether the folder itself went (only if the extractor created it and it was then empty).
    """

    removed: int
    kept: tuple[str, ...]
    folder_removed: bool


def remove_shards(shard_dir) -> RemovedShards:
    """Delete the shard files of the run in ``shard_dir``, and the folder if the extractor created it and it is empty.

    Only files this module wrote are deleted: shards whose name matches ``shard-*.json`` and whose
    content is a sound shard of the run named by the folder's manifest, the manifest, the lock and
    stale temporaries of those. A folder without a manifest is left alone.

    Raises
    ------
    ModelError
        Another extraction holds the folder's lock.
    """
    shard_dir = Path(shard_dir)
    mpath = shard_dir / MANIFEST_NAME
    if not mpath.is_file():
        return RemovedShards(0, tuple(sorted(p.name for p in shard_dir.iterdir())) if shard_dir.is_dir() else (),
                             False)
    removed = 0
    with file_lock(shard_dir / LOCK_NAME, f"shard folder {str(shard_dir)!r}"):
        try:
            manifest = json.loads(mpath.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError):
            manifest = None
        if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
            return RemovedShards(0, tuple(sorted(p.name for p in shard_dir.iterdir() if p.name != LOCK_NAME)), False)
        n_cells = int(np.prod([len(c["values"]) for c in manifest["grid"]], dtype=np.int64))
        for _, p in _our_shard_files(shard_dir):
            try:
                results, _ = _read_shard(p, manifest["run_id"], n_cells, len(manifest["actions"]),
                                         manifest["samples"])
            except ModelError:
                results = None  # another run's shard: not ours to delete
            if results is not None:
                p.unlink()
                removed += 1
        for p in list(shard_dir.iterdir()):
            if _TEMP_RE.match(p.name) and p.is_file():
                p.unlink()
                removed += 1
        mpath.unlink()
        removed += 1
    removed += 1  # the lock file, removed on release
    kept = tuple(sorted(p.name for p in shard_dir.iterdir()))
    gone = False
    if manifest.get("created_dir") and not kept:
        with contextlib.suppress(OSError):
            shard_dir.rmdir()
            gone = True
    return RemovedShards(removed, kept, gone)


# ------------------------------------------------------------------ driver
def _chunks(jobs: list, n_chunks_hint: int, max_chunk: int) -> list[list]:
    if not jobs:
        return []
    size = max(1, min(max_chunk, math.ceil(len(jobs) / max(1, n_chunks_hint))))
    return [jobs[i:i + size] for i in range(0, len(jobs), size)]


def _check_int(name: str, value, low: int, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ModelError(f"{name} must be an integer >= {low}, got {value!r}")


def extract(
    system: System,
    *,
    samples: int = 1,
    seed: int = 0,
    executor: Executor | None = None,
    workers: int | None = None,
    shard_dir=None,
    resume: bool = False,
    progress: bool = True,
    max_states: int | None = None,
    max_waves: int | None = None,
    chunk_size: int = 64,
    on_shard: Callable[[int], None] | None = None,
) -> TransitionModel:
    """Extract the transition model of ``system`` by sampling.

    Parameters
    ----------
    system : models.system.System
        What to sample (it must pickle for a process pool or Dask).
    samples : int
        ``K`` samples per (state, action); 1 = cell centres (deterministic model).
    seed : int
        Seed of the per-sample streams.
    executor : concurrent.futures.Executor, optional
        Where chunks run (e.g. ``distributed.Client.get_executor()``). Default: a
        :class:`ProcessPoolExecutor` with ``workers`` processes, created and shut down here, whose
        workers die with this process.
    workers : int, optional
        Process count of the default pool (default ``os.cpu_count()``); with an ``executor``, only
        a hint for the chunk size.
    shard_dir : path, optional
        Write each finished chunk there as it arrives (with a manifest and a lock); needed for ``resume``.
        The shards stay after success: :func:`remove_shards` deletes them once the model is saved.
    resume : bool
        Take over the shards of the same run in ``shard_dir`` and sample only what is missing.
    progress : bool
        Show a tqdm bar.
    max_states, max_waves : int, optional
        Stop exploring once this many states are known / after this many waves; states left
        unexpanded become self loops at :meth:`System.idle_cost`, listed in ``meta["unexpanded"]``.
    chunk_size : int
        Largest number of samples per task.
    on_shard : callable, optional
        Called with the number of shards written by this call after each one (may raise to interrupt).

    Returns
    -------
    TransitionModel
        States are the discovered cells in increasing cell order; ``counts`` hold the samples.

    Raises
    ------
    ModelError
        Bad arguments; a shard folder of another run, or locked by another extraction.
    """
    starts, n_u = _checked_run(system, samples, seed, workers, max_states, max_waves, chunk_size, resume, shard_dir)
    t_start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        opened, shard_path = _shards_of_run(stack, system, shard_dir, resume, samples, seed, starts, max_states,
                                            max_waves, n_u)
        resumed = len(opened.done)

        own_executor = executor is None
        n_workers = workers or os.cpu_count() or 1
        if own_executor:
            executor = ProcessPoolExecutor(max_workers=n_workers, initializer=_init_worker,
                                           initargs=(system, os.getpid()))
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=0, unit="sample", desc=f"extract {system.name}", dynamic_ncols=True, smoothing=0.05)

        run = _Run(system, samples, seed, executor, n_workers, chunk_size, opened.done, shard_path, opened.next_index,
                   on_shard, bar)
        _explore(run, starts, max_waves, max_states, executor if own_executor else None, bar)

    waves = _bfs_depth(starts, run.results, run.expanded, samples, n_u)
    ident = system.identity()
    run_meta = {"seconds": round(time.perf_counter() - t_start, 3), "executor": type(executor).__name__,
                "workers": n_workers, "resumed_samples": resumed, "system": system.name,
                "identity_digest": identity_digest(ident)}
    if opened.damaged:
        run_meta["damaged_shards"] = list(opened.damaged)
    return _build_model(system, samples, seed, run.discovered, run.expanded, run.results, waves, run_meta)


def _checked_run(system, samples, seed, workers, max_states, max_waves, chunk_size, resume, shard_dir):
    """Validate :func:`extract`'s arguments; returns the sorted start cells and the number of actions."""
    if not isinstance(system, System):
        raise ModelError(f"system must be a models.system.System, got {type(system).__name__}")
    _check_int("samples", samples, 1)
    _check_int("seed", seed, 0)
    _check_int("workers", workers, 1, allow_none=True)
    _check_int("max_states", max_states, 1, allow_none=True)
    _check_int("max_waves", max_waves, 0, allow_none=True)
    _check_int("chunk_size", chunk_size, 1)
    if resume and shard_dir is None:
        raise ModelError("resume needs a shard directory")
    grid = system.grid
    n_u = len(system.actions)
    if n_u < 1:
        raise ModelError(f"system {system.name!r} has no actions")
    starts = sorted(set(int(c) for c in system.start_cells()))
    if not starts or starts[0] < 0 or starts[-1] >= grid.n_cells:
        raise ModelError(f"system {system.name!r}: start cells must be flat cells in 0..{grid.n_cells - 1}, "
                         f"got {starts[:5]}")
    return starts, n_u


def _shards_of_run(stack, system, shard_dir, resume, samples, seed, starts, max_states, max_waves, n_u):
    """Lock and open the shard folder (if any) for this run: ``(opened shards, shard folder or None)``.

    A folder created here and refused (another run's, locked) is removed again if it is still empty.
    """
    if shard_dir is None:
        return _Opened({}, 0, ()), None
    shard_path = Path(shard_dir)
    created = not shard_path.exists()
    shard_path.mkdir(parents=True, exist_ok=True)
    try:
        stack.enter_context(file_lock(shard_path / LOCK_NAME, f"shard folder {str(shard_path)!r}"))
        opened = _open_shards(shard_path, _manifest(system, samples, seed, starts, max_states, max_waves),
                              resume, created, system.grid.n_cells, n_u, samples)
    except BaseException:
        stack.close()
        if created:  # leave no empty folder of ours behind a refusal
            with contextlib.suppress(OSError):
                shard_path.rmdir()
        raise
    return opened, shard_path


def _explore(run, starts, max_waves, max_states, own_executor, bar) -> None:
    """Run the exploration; shuts down ``own_executor`` (the pool created here, else None) and closes the bar."""
    try:
        if max_waves is None and max_states is None:
            run.explore_async(starts)
        else:
            run.explore_waves(starts, max_waves, max_states)
    except BaseException:
        if own_executor is not None:
            own_executor.shutdown(wait=True, cancel_futures=True)
            own_executor = None
        raise
    finally:
        if own_executor is not None:
            own_executor.shutdown(wait=True)
        if bar is not None:
            bar.close()


class _Run:
    """The bookkeeping of one extraction: submitted chunks, results, shards, discovered states."""

    def __init__(self, system, samples, seed, executor, n_workers, chunk_size, done, shard_path, next_index,
                 on_shard, bar) -> None:
        self.system, self.samples, self.seed = system, samples, seed
        self.executor, self.n_workers, self.chunk_size = executor, n_workers, chunk_size
        self.done, self.shard_path, self.on_shard, self.bar = done, shard_path, on_shard, bar
        self.next_index, self.n_written = next_index, 0
        self.run_id = None
        if shard_path is not None:
            self.run_id = json.loads((shard_path / MANIFEST_NAME).read_text(encoding="utf-8"))["run_id"]
        self.results: dict[tuple, dict] = {}
        self.discovered: set[int] = set()
        self.expanded: set[int] = set()
        self.n_u = len(system.actions)

    def _jobs(self, cells) -> tuple[list[tuple], list[tuple]]:
        """Jobs of newly expanded states: ``(to run, taken over from the shards)``."""
        cells = list(cells)
        goal = np.asarray(self.system.is_goal(np.asarray(cells, dtype=np.int64)), dtype=bool) if cells else []
        jobs = []
        for c, g in zip(cells, goal):
            if g:
                continue
            self.expanded.add(c)
            jobs += [(c, u, k) for u in range(self.n_u) for k in range(self.samples)]
        missing, taken = [], []
        for j in jobs:
            if j in self.done:
                self.results[j] = self.done[j]
                taken.append(j)
            else:
                missing.append(j)
        if self.bar is not None:
            self.bar.total += len(jobs)
            self.bar.update(len(taken))
        return missing, taken

    def _successors(self, jobs) -> list[int]:
        new = set()
        for j in jobs:
            nxt = self.results[j]["next"]
            if nxt >= 0 and nxt not in self.discovered:
                new.add(nxt)
        self.discovered |= new
        return sorted(new)

    def _submit(self, chunk):
        return self.executor.submit(_run_chunk, self.system, self.samples, self.seed, chunk)

    def _collect(self, fut, wave: int) -> list[tuple]:
        chunk_results = fut.result()
        for r in chunk_results:
            self.results[tuple(r["job"])] = r
        if self.shard_path is not None:
            i = self.next_index
            name = f"shard-w{wave:03d}-{i:06d}.json" if wave >= 0 else f"shard-{i:06d}.json"
            atomic_write_text(self.shard_path / name, json.dumps(
                {"format": SHARD_FORMAT, "run_id": self.run_id, "wave": wave, "n": len(chunk_results),
                 "digest": _results_digest(chunk_results), "results": chunk_results}, sort_keys=True))
            self.next_index += 1
            self.n_written += 1
            if self.on_shard is not None:
                self.on_shard(self.n_written)
        if self.bar is not None:
            self.bar.update(len(chunk_results))
            self.bar.set_postfix(states=len(self.discovered))
        return [tuple(r["job"]) for r in chunk_results]

    def explore_waves(self, starts: list[int], max_waves, max_states) -> None:
        """Breadth-first in waves (a barrier between waves), honouring the exploration limits."""
        self.discovered |= set(starts)
        frontier = list(starts)
        wave = 0
        while frontier:
            if max_waves is not None and wave >= max_waves:
                break
            missing, _ = self._jobs(frontier)
            jobs = [(c, u, k) for c in frontier if c in self.expanded
                    for u in range(self.n_u) for k in range(self.samples)]
            futures = [self._submit(ch) for ch in _chunks(missing, 4 * self.n_workers, self.chunk_size)]
            for fut in as_completed(futures):
                self._collect(fut, wave)
            frontier = self._successors(jobs)
            wave += 1
            if max_states is not None and len(self.discovered) >= max_states:
                break

    def explore_async(self, starts: list[int]) -> None:
        """Expand every state as soon as it is discovered (no barrier); the result is the same closure."""
        self.discovered |= set(starts)
        backlog: list[tuple] = []
        inflight: set = set()
        ready = list(starts)  # discovered, not yet expanded
        while True:
            while ready:  # expand, taking over resumed results (which may discover more at once)
                cells, ready = ready, []
                missing, taken = self._jobs(cells)
                backlog += missing
                ready += self._successors(taken)
            slots = 2 * self.n_workers - len(inflight)
            while backlog and (slots > 0 or len(backlog) >= self.chunk_size):
                size = min(self.chunk_size, max(1, math.ceil(len(backlog) / max(slots, 1))))
                inflight.add(self._submit(backlog[:size]))
                backlog = backlog[size:]
                slots -= 1
            if not inflight:
                break
            finished, inflight = wait(inflight, return_when=FIRST_COMPLETED)
            for fut in finished:
                ready += self._successors(self._collect(fut, -1))


def _bfs_depth(starts, results, expanded, samples, n_u) -> int:
    """Number of breadth-first layers from the starts that hold at least one expanded state."""
    seen = set(starts)
    frontier = list(starts)
    waves = 0
    while frontier:
        nxt = set()
        if any(c in expanded for c in frontier):
            waves += 1
        for c in frontier:
            if c not in expanded:
                continue
            for u in range(n_u):
                for k in range(samples):
                    r = results.get((c, u, k))
                    if r is not None and r["next"] >= 0 and r["next"] not in seen:
                        nxt.add(r["next"])
        seen |= nxt
        frontier = sorted(nxt)
    return waves


def _build_model(system: System, samples, seed, discovered, expanded, results, waves, run) -> TransitionModel:
    grid = system.grid
    actions = tuple(system.actions)
    cells = np.array(sorted(discovered), dtype=np.int64)
    pos = {int(c): i for i, c in enumerate(cells)}
    n, m = cells.size, len(actions)
    terminal = np.asarray(system.is_goal(cells), dtype=bool)
    rows, cols, vals = [], [], []
    cost = np.zeros((n, m))
    failures, clipped, ok = [], {}, []
    unexpanded = []
    for i, c in enumerate(cells):
        c = int(c)
        if terminal[i]:
            continue
        if c not in expanded:
            unexpanded.append(c)
            for u in range(m):
                cost[i, u] = system.idle_cost(c, u)
            continue
        for u in range(m):
            costs = []
            for k in range(samples):
                r = results[(c, u, k)]
                if r["next"] < 0:
                    failures.append({"state": c, "label": system.label(c), "control": actions[u], "sample": k,
                                     "seed": [seed, c, u, k], "error": r.get("error", "")})
                    continue
                rows.append(i * m + u)
                cols.append(pos[r["next"]])
                vals.append(1.0)
                costs.append(system.cost(c, u, r["record"]))
                ok.append(r)
                for name in r["clipped"]:
                    clipped[name] = clipped.get(name, 0) + 1
            # Expected stage cost over the samples.
            cost[i, u] = float(np.mean(costs)) if costs else system.idle_cost(c, u)
    counts = sp.csr_matrix((np.asarray(vals), (np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64))),
                           shape=(n * m, n))
    counts.sum_duplicates()
    tot = np.asarray(counts.sum(axis=1)).ravel()
    inv = np.divide(1.0, tot, out=np.zeros_like(tot), where=tot > 0)
    P = sp.diags(inv) @ counts
    # Rows without samples (terminal, unexpanded, all samples failed) are self loops.
    empty = np.flatnonzero(tot == 0)
    loops = sp.csr_matrix((np.ones(empty.size), (empty, empty // m)), shape=(n * m, n))
    P = sp.csr_matrix(P + loops)
    meta = {
        **system.model_meta(),
        "samples": samples,
        "seed": seed,
        "seeding": SEEDING,
        "waves": waves,
        "n_samples": int(len(vals) + len(failures)),
        "failures": failures,
        "n_failures": len(failures),
        "clipped": clipped,
        **system.summarise(ok),
        "unexpanded": unexpanded,
        "run": run,
    }
    return TransitionModel(grid, cells, actions, P, cost, terminal, counts=counts, meta=meta)
