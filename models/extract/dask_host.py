"""A local Dask cluster in a process of its own, for ``stmplan extract --dask-workers N``.

``python -m models.extract.dask_host N`` starts a ``distributed.LocalCluster`` of ``N`` worker processes, prints
``address <scheduler address>`` on its stdout (or ``error <why>`` after three failed starts), and closes the
cluster and exits when its stdin closes: when the extractor is done with it, or dies however it dies. Its worker
processes go with it. :func:`start_host` starts it in a session of its own, so that Ctrl-C in a terminal reaches
the extractor only (which stops the run and closes the cluster), never a worker, and with its output and its
workers' (Dask's logs, their tracebacks when the run stops) discarded.

A worker killed while the cluster starts makes Dask's start fail ("Nanny failed to start"): the start is tried
again, up to three times.
"""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
import sys
import threading
import time

__all__ = ["start_host", "read_address", "HOST_STARTS", "host_cluster"]

#: How many times the host tries to start its cluster.
HOST_STARTS = 3
_PARENT_POLL_S = 1.0


def start_host(n_workers: int) -> subprocess.Popen:
    """The host process of a cluster of ``n_workers`` (its own session; stdin and stdout are pipes to it)."""
    return subprocess.Popen([sys.executable, "-m", "models.extract.dask_host", str(int(n_workers))],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            start_new_session=True)


def read_address(host: subprocess.Popen) -> str:
    """The scheduler address the host prints; RuntimeError with its reason when it could not start a cluster."""
    line = host.stdout.readline().strip()
    if line.startswith("address "):
        return line.split(" ", 1)[1]
    raise RuntimeError(line.split(" ", 1)[1] if line.startswith("error ") else
                       f"its process ended with code {host.wait()}")


def _watch(stop: threading.Event, parent: int) -> None:
    """Set ``stop`` when stdin closes or the parent is gone."""
    def stdin() -> None:
        with contextlib.suppress(OSError, ValueError):
            sys.stdin.read()
        stop.set()

    def ppid() -> None:
        while not stop.wait(_PARENT_POLL_S):
            if os.getppid() != parent:
                stop.set()

    for target in (stdin, ppid):
        threading.Thread(target=target, daemon=True).start()


def host_cluster(n: int) -> int:
    """The host's whole job (see the module docstring): a cluster of ``n`` workers until stdin closes; exit status."""
    from distributed import LocalCluster

    stop = threading.Event()
    _watch(stop, os.getppid())
    cluster, why = None, ""
    for _ in range(HOST_STARTS):
        try:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=logging.ERROR)
            break
        except Exception as exc:  # noqa: BLE001 - a start that failed (a worker killed meanwhile): again
            why = " ".join(f"{type(exc).__name__}: {exc}".split())
            if stop.is_set():
                break
            time.sleep(0.2)
    with contextlib.suppress(OSError):  # the extractor may be gone already
        print(f"address {cluster.scheduler_address}" if cluster else f"error the local Dask cluster did not start "
              f"({why})", flush=True)
    if cluster is None:
        return 1
    stop.wait()
    with contextlib.suppress(Exception):
        cluster.close(timeout=10)
    return 0


if __name__ == "__main__":
    sys.exit(host_cluster(int(sys.argv[1])))
