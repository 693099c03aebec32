"""What every benchmark writes: ``benchmarks/results/<name>.json``, read by ``benchmarks/report.py``.

A :class:`Result` holds the figures a run measured (free-form JSON under ``figures``), its tables
(rows of already formatted cells, each table with the command that made it), its targets and the
circumstances: the exact command line and settings, the machine (CPU count, platform, Python and
package versions, load average), the commit and the date. A target is ``{name, value, comparison,
threshold, verdict}`` whose verdict is computed by :func:`verdict`, never typed: ``"met"``,
``"not met"``, or ``"not measured"`` when the value is missing or not a number.

>>> verdict(6.58, ">=", 5.0), verdict(1.2, "<", 1.0), verdict(None, ">=", 5.0)
('met', 'not met', 'not measured')
"""

from __future__ import annotations

import datetime
import json
import math
import operator
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

from models.jsonable import jsonable

__all__ = ["COMPARISONS", "RESULTS_DIR", "SCHEMA", "Result", "add_result_options", "machine", "verdict"]

#: Version of the JSON layout below.
SCHEMA = 1
#: Where the benchmarks write (``--result-dir`` of each script overrides it).
RESULTS_DIR = Path(__file__).resolve().parent / "results"
#: The comparisons a target may use.
COMPARISONS = {">=": operator.ge, ">": operator.gt, "<=": operator.le, "<": operator.lt, "==": operator.eq}
#: Packages whose versions every result records (absent ones as "not installed").
PACKAGES = ("numpy", "scipy", "networkx", "numba", "stormpy", "drake", "casadi", "gymnasium", "mdptoolbox-hiive")


def verdict(value, comparison: str, threshold) -> str:
    """``"met"`` when ``value comparison threshold`` holds, ``"not met"`` when not, ``"not measured"`` without a value."""
    if comparison not in COMPARISONS:
        raise ValueError(f"comparison must be one of {sorted(COMPARISONS)}, got {comparison!r}")
    if value is None or isinstance(value, bool):
        return "not measured"
    try:
        v = float(value)  # JSON keeps inf and nan as the strings "inf", "nan"
    except (TypeError, ValueError):
        return "not measured"
    if math.isnan(v):
        return "not measured"
    return "met" if COMPARISONS[comparison](v, float(threshold)) else "not met"


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {}
    for name in PACKAGES:
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _commit() -> str:
    root = Path(__file__).resolve().parents[1]
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        # Other benchmarks' results written since the commit are not changes to the code that ran.
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":(exclude)benchmarks/results", ":(exclude)BENCHMARKS.md"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (sha or "unknown") + (" (with uncommitted changes)" if dirty else "")


def machine() -> dict:
    """CPU count, platform, processor, Python and package versions, and the load average now."""
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {"cpus": os.cpu_count(), "platform": platform.platform(), "machine": platform.machine(),
            "processor": platform.processor() or platform.machine(), "python": platform.python_version(),
            "packages": _versions(), "load_average": load}


def add_result_options(ap) -> None:
    """``--result-dir``: where ``<name>.json`` goes (default ``benchmarks/results``)."""
    ap.add_argument("--result-dir", default=str(RESULTS_DIR),
                    help="folder of the results JSON read by benchmarks/report.py (default benchmarks/results)")


class Result:
    """The JSON of one benchmark run (see the module docstring); ``write()`` puts it under ``results/``.

    Parameters
    ----------
    name : str
        File stem: ``results/<name>.json``.
    script : str
        The script's path relative to the repository (``benchmarks/bench_ssp.py``).
    argv : list of str
        The arguments the script was run with (``sys.argv[1:]``).
    settings : dict
        What shapes the numbers: sizes, repeats, seeds, timing mode.
    provisional : bool
        A shrunken run (``--quick``): the report says so beside every number.
    """

    def __init__(self, name: str, script: str, argv: list[str] | None, settings: dict, *,
                 provisional: bool = False) -> None:
        argv = list(sys.argv[1:] if argv is None else argv)
        self.name, self.script = name, script
        self.command = shlex.join(["python", script, *argv])
        self.settings, self.provisional = dict(settings), bool(provisional)
        self.tables: list[dict] = []
        self.targets: list[dict] = []
        self.notes: list[str] = []
        self.figures: dict = {}
        self.started = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
        self._t0 = time.perf_counter()
        self._machine = machine()

    def table(self, title: str, columns: list[str], rows: list[list], note: str = "") -> None:
        """A table as printed (cells formatted by the script)."""
        if any(len(r) != len(columns) for r in rows):
            raise ValueError(f"table {title!r}: every row needs {len(columns)} cells")
        self.tables.append({"title": title, "columns": list(columns), "rows": [[str(c) for c in r] for r in rows],
                            "note": note})

    def target(self, name: str, value, comparison: str, threshold, *, unit: str = "", note: str = "") -> str:
        """Record a target; returns its verdict (computed by :func:`verdict`)."""
        v = verdict(value, comparison, threshold)
        self.targets.append({"name": name, "value": value, "comparison": comparison, "threshold": threshold,
                             "unit": unit, "verdict": v, "note": note})
        return v

    def note(self, text: str) -> None:
        """A sentence printed under the section (e.g. how the timing was taken)."""
        self.notes.append(text)

    def to_json(self) -> dict:
        end = machine()["load_average"]
        return jsonable({"schema": SCHEMA, "name": self.name, "script": self.script, "command": self.command,
                         "settings": self.settings, "provisional": self.provisional, "started": self.started,
                         "seconds": round(time.perf_counter() - self._t0, 1), "commit": _commit(),
                         "machine": {**self._machine, "load_average_end": end}, "tables": self.tables,
                         "targets": self.targets, "notes": self.notes, "figures": self.figures})

    def write(self, folder: Path | str | None = None) -> Path:
        """Write ``<folder>/<name>.json`` (default :data:`RESULTS_DIR`) and return its path."""
        folder = RESULTS_DIR if folder is None else Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{self.name}.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=1) + "\n", encoding="utf-8")
        tmp.replace(path)
        print(f"wrote {path}", file=sys.stderr)
        return path
