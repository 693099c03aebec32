"""``stmplan extract``'s whole job as one library call: a system's model into a file, with its shards handled.

:func:`extract_to_file` picks the executor (a local process pool, a running Dask scheduler, or a local Dask
cluster it starts and stops), runs :func:`models.extract.extract` with a shard folder (default ``MODEL.shards``),
reports damaged shards as warnings, writes the model atomically under an output lock (one run per output),
and on success removes only the shard files it wrote (:func:`models.extract.remove_shards`).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing.forkserver
import signal
import sys
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path

from models.extract import ShardWarning, extract, file_lock, remove_shards
from models.extract.workers import deferred_signals
from models.system import System
from models.transition import TransitionModel

__all__ = ["ExtractionReport", "extract_to_file", "default_shard_dir"]


@dataclass(frozen=True, eq=False)
class ExtractionReport:
    """What :func:`extract_to_file` did.

    Attributes
    ----------
    model : TransitionModel
    path : Path
        The model file written.
    shard_dir : Path
    kept : tuple of str
        Files left in the shard folder that stmplan did not write (or all shards with ``keep_shards``).
    shard_warnings : tuple of str
        Damaged shards reported and sampled again.
    """

    model: TransitionModel
    path: Path
    shard_dir: Path
    kept: tuple[str, ...]
    shard_warnings: tuple[str, ...]

    def to_json(self) -> dict:
        """JSON-able summary (not the model)."""
        m = self.model
        return {"path": str(self.path), "shard_dir": str(self.shard_dir), "n_states": m.n_states,
                "n_actions": m.n_actions, "n_samples": m.meta.get("n_samples"), "kept": list(self.kept),
                "shard_warnings": list(self.shard_warnings)}


def default_shard_dir(out) -> Path:
    """``MODEL.shards`` beside the model file."""
    out = Path(out)
    return out.with_name(out.name + ".shards")


def extract_to_file(system: System, out, *, samples: int = 1, seed: int = 0, workers: int | None = None,
                    scheduler: str | None = None, dask_workers: int | None = None, shard_dir=None,
                    resume: bool = False, keep_shards: bool = False, progress: bool = False,
                    max_states: int | None = None, chunk_size: int | None = None) -> ExtractionReport:
    """Extract ``system`` into the model file ``out`` (see the module docstring).

    Parameters
    ----------
    scheduler : str, optional
        Address of a running ``dask.distributed`` scheduler.
    dask_workers : int, optional
        Start a local Dask cluster with this many worker processes (and stop it after).
    keep_shards : bool
        Leave the shards after success.

    The other parameters are those of :func:`models.extract.extract`.

    Raises
    ------
    ModelError
        Bad arguments, another run holding the output or the shard folder, a shard folder of another run.
    OSError
        The output or the shards cannot be written (a full disk, no permission).
    """
    out = Path(out)
    shard_dir = default_shard_dir(out) if shard_dir is None else Path(shard_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    with file_lock(out.with_name(out.name + ".lock"), f"output {str(out)!r}"):
        with _executor(scheduler, dask_workers, workers) as (executor, n_workers), \
                warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ShardWarning)
            model = extract(system, samples=samples, seed=seed, executor=executor, workers=n_workers,
                            shard_dir=shard_dir, resume=resume, progress=progress, max_states=max_states,
                            chunk_size=chunk_size)
        shard_warnings = []
        for w in caught:
            if issubclass(w.category, ShardWarning):
                shard_warnings.append(str(w.message))
            else:
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        model.save(out)
        kept = () if keep_shards else remove_shards(shard_dir).kept
    return ExtractionReport(model, out, shard_dir, tuple(kept), tuple(shard_warnings))


@contextlib.contextmanager
def _quiet_dask_logs():
    """Dask's own error logs left unsaid while the cluster of a stopped run closes.

    Each task still in flight when the client closes logs an error with a traceback (from Dask's and tornado's
    threads); the run has already said in one line why it stopped.
    """
    loggers = [logging.getLogger(name) for name in ("distributed", "tornado.application")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _forkserver_ignoring_ctrl_c() -> None:
    """Start multiprocessing's fork server with SIGINT ignored, so that Dask workers forked from it ignore Ctrl-C.

    Ctrl-C in a terminal reaches the whole process group; the extractor answers it (and closes the cluster), a
    worker would only print a traceback. An ignored signal stays ignored through fork and exec, and the fork
    server hands its children the disposition it started with.
    """
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if threading.current_thread() is threading.main_thread() \
        else None
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


class _executor:  # noqa: N801 - used like a function: ``with _executor(...) as (executor, workers):``
    """The executor of a run: None (the extractor's own process pool), or a Dask client's, closed on exit."""

    def __init__(self, scheduler, dask_workers, workers) -> None:
        self.scheduler, self.dask_workers, self.workers = scheduler, dask_workers, workers
        self.client = self.cluster = self.config = None

    def __enter__(self):
        if not (self.scheduler or self.dask_workers):
            return None, self.workers
        from distributed import Client, LocalCluster

        if self.scheduler:
            self.client = Client(self.scheduler)
            return self.client.get_executor(), max(1, len(self.client.scheduler_info().get("workers", {})))
        import dask

        try:
            with deferred_signals():
                _forkserver_ignoring_ctrl_c()
                self.config = dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"})
                self.cluster = LocalCluster(n_workers=self.dask_workers, threads_per_worker=1, processes=True,
                                            dashboard_address=None, silence_logs=logging.ERROR)
                self.client = Client(self.cluster)
        except BaseException:  # Ctrl-C or SIGTERM noted during the start arrives here: close what was started
            self.__exit__(*sys.exc_info())
            raise
        return self.client.get_executor(), self.dask_workers

    def __exit__(self, exc_type, exc, tb) -> None:
        # A signal while closing would leave a half-closed cluster to Dask's exit hook (10 s, a traceback).
        with deferred_signals(), _quiet_dask_logs() if exc_type is not None else contextlib.nullcontext():
            if self.client is not None:
                self.client.close()
            if self.cluster is not None:
                self.cluster.close()
        if self.config is not None:
            self.config.__exit__(None, None, None)
            self.config = None
