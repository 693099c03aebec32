"""``stmplan extract``'s whole job as one library call: a system's model into a file, with its shards handled.

:func:`extract_to_file` picks the executor (a local process pool, a running Dask scheduler, or a local Dask
cluster it starts and stops), runs :func:`models.extract.extract` with a shard folder (default ``MODEL.shards``),
reports damaged shards as warnings, writes the model atomically under an output lock (one run per output),
and on success removes only the shard files it wrote (:func:`models.extract.remove_shards`).
"""

from __future__ import annotations

import contextlib
import logging
import subprocess
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

from models.errors import ExtractionFailed, StmplanError
from models.extract import ShardWarning, extract, file_lock, remove_shards
from models.extract.dask_host import read_address, start_host
from models.extract.workers import deferred_signals
from models.system import System
from models.transition import TransitionModel

__all__ = ["ExtractionReport", "extract_to_file", "default_shard_dir"]

_CLIENT_TIMEOUT_S = 5.0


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


def _silence_dask_logs() -> dict[str, int]:
    """Dask's and tornado's loggers set to CRITICAL; returns their levels before.

    While stmplan runs on a Dask cluster it reports what fails, in one line; Dask's client logs an error with a
    traceback for each task in flight when a run stops, the cluster dies or a worker is lost.
    """
    names = [n for n in logging.root.manager.loggerDict if n.split(".")[0] in ("distributed", "tornado")]
    levels = {}
    for name in {"distributed", "tornado", *names}:  # Dask's logging config sets its modules' levels one by one
        levels[name] = logging.getLogger(name).level
        logging.getLogger(name).setLevel(logging.CRITICAL)
    return levels


class _executor:  # noqa: N801 - used like a function: ``with _executor(...) as (executor, workers):``
    """The executor of a run: None (the extractor's own process pool), or a Dask client's, closed on exit.

    ``dask_workers``: a local cluster in a process of its own (:mod:`models.extract.dask_host`), closed when the
    run ends or the extractor dies.
    """

    def __init__(self, scheduler, dask_workers, workers) -> None:
        self.scheduler, self.dask_workers, self.workers = scheduler, dask_workers, workers
        self.client = self.host = None
        self.log_levels: dict[str, int] = {}

    def __enter__(self):
        if not (self.scheduler or self.dask_workers):
            return None, self.workers
        from distributed import Client

        self.log_levels = _silence_dask_logs()
        if self.scheduler:
            self.client = Client(self.scheduler)
            return self.client.get_executor(), max(1, len(self.client.scheduler_info().get("workers", {})))
        try:
            self.host = start_host(self.dask_workers)
            try:
                address = read_address(self.host)
            except RuntimeError as exc:
                raise ExtractionFailed(f"the local Dask cluster of {self.dask_workers} workers did not start: "
                                       f"{exc}") from None
            with deferred_signals():  # a client cut in half would leave its threads to Dask's exit hook
                # the scheduler is local: a client that loses it (the host killed) gives up after 5 s, not 30
                self.client = Client(address, timeout=_CLIENT_TIMEOUT_S)
        except BaseException:
            self.__exit__(*sys.exc_info())
            raise
        return self.client.get_executor(), self.dask_workers

    def __exit__(self, exc_type, exc, tb) -> None:
        client, self.client = self.client, None
        with deferred_signals():
            if client is not None:
                client.close()
        for name, level in self.log_levels.items():
            logging.getLogger(name).setLevel(level)
        host, self.host = self.host, None
        if host is None:
            return
        died = host.poll()
        with contextlib.suppress(OSError):  # its stdin closes: it closes the cluster and exits
            host.stdin.close()
        if exc_type is None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                host.wait(timeout=30)
        elif died is not None and not issubclass(exc_type, (KeyboardInterrupt, StmplanError)):
            # the cluster's process was killed (the OOM killer, kill -9): whatever Dask raised, say that
            raise ExtractionFailed(f"the process of the local Dask cluster died (exit code {died}); the shards "
                                   f"written so far are kept for resume") from exc
