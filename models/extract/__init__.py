"""The generic sampling extractor: any :class:`models.system.System` -> :class:`TransitionModel`.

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
  ``PR_SET_PDEATHSIG`` plus a thread watching the parent pid), and ignore Ctrl-C (the extractor answers it). A
  worker that dies (killed, out of memory) costs only its chunks: they go to a new pool
  (:class:`~models.extract.workers.WorkerPool`, at most three new pools a run), and the model is the same.

This module imports no system package.

The package's modules, each one job: :mod:`~models.extract.locks` (one run per output and shard
folder), :mod:`~models.extract.workers` (the worker side), :mod:`~models.extract.shards` (manifest,
shards, resume, removal), :mod:`~models.extract.explore` (the exploration and its bookkeeping),
:mod:`~models.extract.build` (samples -> model), :mod:`~models.extract.batch` (the columnar path),
:mod:`~models.extract.to_file` (the CLI's whole job) and :mod:`~models.extract.dask_host` (a local Dask cluster in
a process of its own); this file holds :func:`extract`, the driver.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable
from concurrent.futures import Executor
from pathlib import Path

from models.errors import ExtractionInterrupted, ModelError
from models.extract.batch import BATCH_CHUNK, BatchExploration, build_batch_model
from models.extract.build import build_model
from models.extract.explore import Exploration, bfs_depth
from models.extract.locks import file_lock
from models.extract.shards import (
    LOCK_NAME,
    MANIFEST_NAME,
    SHARD_FORMAT,
    OpenedShards,
    RemovedShards,
    ShardWarning,
    code_digest,
    open_shards,
    remove_shards,
    run_manifest,
)
from models.extract.workers import InlineExecutor, WorkerPool
from models.progress import progress_bar
from models.system import System, check_scheme, identity_digest
from models.transition import TransitionModel

__all__ = ["extract", "ExtractionInterrupted", "ShardWarning", "remove_shards", "RemovedShards", "file_lock",
           "SHARD_FORMAT", "MANIFEST_NAME", "LOCK_NAME", "code_digest", "run_manifest"]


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
    chunk_size: int | None = None,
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
        process pool with ``workers`` processes (:class:`~models.extract.workers.WorkerPool`), created and shut
        down here, whose workers die with this process and which a killed worker does not stop.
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
    chunk_size : int, optional
        Largest number of samples per task (default 64; 8192 for a system with ``step_many``, whose chunks
        are simulated as whole arrays).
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

        batched = system.step_many is not None and getattr(system, "scheme", "cells") == "vertices"
        if chunk_size is None:
            chunk_size = BATCH_CHUNK if batched else 64
        own_executor = executor is None
        n_workers = workers or os.cpu_count() or 1
        if own_executor and batched and n_workers == 1:
            executor = InlineExecutor(system)
        elif own_executor:
            executor = WorkerPool(system, n_workers)
        bar = progress_bar(0, f"extract {system.name}", enabled=progress, unit="sample")

        if batched:
            run = BatchExploration(system, executor, n_workers, chunk_size, opened.done, shard_path, opened.next_index,
                                   _run_id(shard_path), on_shard, bar)
        else:
            run = Exploration(system, samples, seed, executor, n_workers, chunk_size, opened.done, shard_path,
                              opened.next_index, on_shard, bar)
        _explore(run, starts, max_waves, max_states, executor if own_executor else None, bar)

    ident = system.identity()
    run_meta = {"seconds": round(time.perf_counter() - t_start, 3), "executor": type(executor).__name__,
                "workers": n_workers, "resumed_samples": run.resumed if batched else resumed, "system": system.name,
                "identity_digest": identity_digest(ident)}
    if opened.damaged:
        run_meta["damaged_shards"] = list(opened.damaged)
    if isinstance(executor, WorkerPool) and executor.restarts:
        run_meta["pool_restarts"] = executor.restarts
    if batched:
        return build_batch_model(system, run.chunks, run.discovered, run.expanded, run.waves, seed, run_meta)
    waves = bfs_depth(starts, run.results, run.expanded, samples, n_u)
    return build_model(system, samples, seed, run.discovered, run.expanded, run.results, waves, run_meta)


def _run_id(shard_path: Path | None) -> str | None:
    if shard_path is None:
        return None
    return json.loads((shard_path / MANIFEST_NAME).read_text(encoding="utf-8"))["run_id"]


def _checked_run(system, samples, seed, workers, max_states, max_waves, chunk_size, resume, shard_dir):
    """Validate :func:`extract`'s arguments; returns the sorted start cells and the number of actions."""
    if not isinstance(system, System):
        raise ModelError(f"system must be a models.system.System, got {type(system).__name__}")
    _check_int("samples", samples, 1)
    _check_int("seed", seed, 0)
    _check_int("workers", workers, 1, allow_none=True)
    _check_int("max_states", max_states, 1, allow_none=True)
    _check_int("max_waves", max_waves, 0, allow_none=True)
    _check_int("chunk_size", chunk_size, 1, allow_none=True)
    if resume and shard_dir is None:
        raise ModelError("resume needs a shard directory")
    scheme, _ = check_scheme(system)
    if scheme == "vertices" and samples != 1:
        raise ModelError(f"system {system.name!r} uses the vertex scheme: one macro step from each vertex's exact "
                         f"state, so samples must be 1, got {samples}")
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
        return OpenedShards({}, 0, ()), None
    shard_path = Path(shard_dir)
    created = not shard_path.exists()
    shard_path.mkdir(parents=True, exist_ok=True)
    try:
        stack.enter_context(file_lock(shard_path / LOCK_NAME, f"shard folder {str(shard_path)!r}"))
        opened = open_shards(shard_path, run_manifest(system, samples, seed, starts, max_states, max_waves),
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
        if isinstance(run, BatchExploration):
            run.explore(starts, max_waves, max_states)
        elif max_waves is None and max_states is None:
            run.explore_async(starts)
        else:
            run.explore_waves(starts, max_waves, max_states)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: stop now; the workers die with this process (or finish a chunk)
        if own_executor is not None:
            own_executor.shutdown(wait=False, cancel_futures=True)
            own_executor = None
        raise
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
