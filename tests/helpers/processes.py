"""Processes of the fault tests and the fault campaign (``benchmarks/bench_faults.py``): the CLI in a child, its
process tree read from ``/proc``, orphans, waiting.

``children(pid)`` / ``descendants(pid)``: the live children (all generations) of a process; ``alive(pid)``: a
process that has not exited (a zombie has); ``wait_for``: poll a condition; ``ProcessTree``: a thread that
records every descendant a process ever had, so that workers started and gone between two looks are still
checked for orphans; ``cli_env``: the environment of a CLI child (this repository on ``PYTHONPATH``).
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

from tests.helpers import ROOT

__all__ = ["children", "descendants", "descendant_parents", "alive", "wait_for", "cmdline", "ProcessTree", "cli_env"]


def _stat_fields(pid: int) -> list[str] | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()  # [state, ppid, ...]; the name in parentheses may hold spaces


def children(pid: int) -> list[int]:
    """The live processes whose parent is ``pid``."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            fields = _stat_fields(int(d.name))
            if fields is not None and int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def descendants(pid: int) -> list[int]:
    """Children, grandchildren, ... of ``pid`` (one pass over ``/proc``)."""
    return list(descendant_parents(pid))


def descendant_parents(pid: int) -> dict[int, int]:
    """Every descendant of ``pid`` and its parent (one pass over ``/proc``)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            fields = _stat_fields(int(d.name))
            if fields is not None:
                parent[int(d.name)] = int(fields[1])
    out: dict[int, int] = {}
    frontier = [pid]
    while frontier:
        nxt = [p for p, pp in parent.items() if pp in frontier]
        out.update((p, parent[p]) for p in nxt)
        frontier = nxt
    return out


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie has exited, it only waits to be reaped)."""
    fields = _stat_fields(pid)
    return fields is not None and fields[0] not in ("Z", "X")


def cmdline(pid: int) -> str:
    """The command line of ``pid`` (words joined by spaces; empty once it is gone)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode("utf-8", "replace").strip()
    except OSError:
        return ""


def wait_for(cond, timeout: float, what: str, poll: float = 0.05) -> None:
    """Poll ``cond()`` until it is true; AssertionError naming ``what`` after ``timeout`` seconds."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class ProcessTree:
    """Every descendant ``pid`` has had while watched: ``seen`` maps each to its command line, ``parent`` to its parent.

    A thread looks every ``poll`` seconds until :meth:`stop`; ``alive_now()`` lists the recorded ones still
    running (orphans, once ``pid`` is gone).
    """

    def __init__(self, pid: int, poll: float = 0.02) -> None:
        self.pid, self.poll = pid, poll
        self.seen: dict[int, str] = {}
        self.parent: dict[int, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="process-tree", daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        while not self._stop.is_set():
            self.look()
            self._stop.wait(self.poll)

    def look(self) -> None:
        for p, pp in descendant_parents(self.pid).items():
            if p not in self.seen:
                self.seen[p] = cmdline(p)
                self.parent[p] = pp

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def alive_now(self) -> list[int]:
        return [p for p in self.seen if alive(p)]


def cli_env(**extra: str) -> dict[str, str]:
    """``os.environ`` with this repository first on ``PYTHONPATH`` (and ``extra``), for a CLI child."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, **extra}
