"""Benchmark: a fault campaign against stmplan; seeded trials of seven fault classes, each judged by an oracle.

Classes (one row each in BENCHMARKS.md):

1. **kills**: ``stmplan extract`` (process pool or ``--dask-workers 2``; the cell scheme, the vertex scheme
   and its columnar path) gets SIGKILL at a seeded instant, sent to the extractor, to one of its workers or
   to both; then ``--resume`` when the run did not finish;
2. **full disk**: ``stmplan extract``, ``stmplan export`` and ``stmplan reproduce --quick`` under a seeded
   ``RLIMIT_FSIZE`` (set in the child; Python ignores SIGXFSZ, so a write past it fails with EFBIG), drawn
   so that the lock, the manifest, a shard or the model (extract), one output file (export), the model copy,
   a figure or the report (reproduce) cannot be written; then the same command without the limit;
3. **signals**: SIGTERM to the extractor, or SIGINT to its process group (what Ctrl-C in a terminal sends),
   at a seeded instant; then the resume command it printed;
4. **fuzzed files**: seeded mutations of valid model files (bit flips, truncations, zip-header bytes, JSON
   header edits, ``.npy`` header edits and dtype/shape lies, member swaps, drops and extras, NaN / inf /
   negative numbers, rows that do not sum to 1, other dtypes and compressions) loaded with
   ``models.io.load_model``;
5. **fuzzed argv**: hypothesis draws a command line for every sub-command (unknown flags, wrong types,
   missing files, directories for files, paths with spaces and unicode, very long values), run in a fresh
   folder;
6. **cache**: a model-cache entry truncated, bit-flipped, replaced by a foreign or garbage file, or with its
   sidecar missing, damaged or another run's, then asked for again;
7. **concurrent readers**: one process saves two different models in turn to one path (atomic writes), four
   processes load it in a loop.

Oracles: a trial ends **as a clean run** (the same model as an uninterrupted run, all but ``meta["run"]``:
``models_equal(a, b, ignore_meta=("run",))``; for a fuzzed file, a load that returns a model, which
``TransitionModel`` has validated and which saves and loads back equal; for argv, exit 0; for a reader,
one of the two models), or with a **clean error** (one line ``stmplan: error: ...`` that is no internal
error, or ``ModelFileError`` / ``ModelError`` naming the file), with nothing of the user's lost. Anything
else is a bug: a traceback, a second stderr line, an ``internal error``, another exception type, a partial
or temporary file left, a file removed or changed that the user did not name as an output, a process left
running (every descendant the run ever had is recorded from ``/proc`` while it runs; all must be gone 5 s
after it), a file left that the run did not announce (the folder listing before and after), a different
model, a load over 2 s or over 200 MB of peak allocation (tracemalloc, in this process), a stop after a
signal slower than 2 s.

"Time to recover" is the wall time from the fault to the user's state being whole again: to the end of the
resumed (or re-run) command that gives the identical result (kills, full disk, signals), to the error or
the model of a load (fuzzed files, readers), to the end of the run (argv), to the re-extracted entry (cache).

Usage::

    python benchmarks/bench_faults.py                 # the campaign (about 20 minutes on 2 cores)
    python benchmarks/bench_faults.py --quick         # CI's size (tests/test_fault_campaign.py runs it)
    python benchmarks/bench_faults.py --only kills signals --kills 12

Writes ``benchmarks/results/bench_faults.json`` for ``benchmarks/report.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import resource
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
import zipfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from _results import Result, add_result_options  # noqa: E402  (benchmarks/ is the script's folder)

from models.errors import ModelError  # noqa: E402
from models.extract.shards import MANIFEST_NAME, read_shard  # noqa: E402
from models.io import load_model  # noqa: E402
from models.transition import TransitionModel, models_equal  # noqa: E402
from planner.commands import COMMANDS  # noqa: E402
from tests.helpers.processes import ProcessTree, alive, cli_env  # noqa: E402

#: Outcomes of a trial.
AS_CLEAN, CLEAN_ERROR, OTHER = "as a clean run", "clean error", "anything else"
#: The fault classes, in the report's order.
CLASSES = ("kills", "full disk", "signals", "fuzzed files", "fuzzed argv", "cache", "concurrent readers")
#: Bounds of one load of a fuzzed file.
MAX_LOAD_S, MAX_LOAD_MB = 2.0, 200.0
#: How long a stopped run may take to exit after SIGTERM / Ctrl-C, and the processes it leaves to go.
MAX_STOP_S, ORPHAN_WAIT_S = 2.0, 5.0

WALKER = "tests.helpers.toy_system:Walker"
#: scheme -> (the system and its arguments, chunk size, sleep per step in faulted runs).
SCHEMES = {
    "cells": ([WALKER, "--size", "7", "--samples", "2", "--seed", "3"], "4", "0.012"),
    "vertices": (["tests.helpers.toy_system:Drifter"], "3", "0.04"),
    "columnar": (["tests.helpers.toy_system:ManyDrifter"], "6", "0.04"),
}
EXECUTORS = {"pool": ["--workers", "2"], "dask": ["--dask-workers", "2"]}


@dataclass
class Trial:
    """One trial: its class, what was done, the outcome, the time to recover, and why when it is a bug."""

    fault: str
    case: str
    outcome: str
    seconds: float
    detail: str = ""
    kind: str = ""  # the sub-class of a detail table (a mutation kind, a sub-command, ...)
    peak_mb: float = 0.0  # fuzzed files: the load's peak allocation

    def to_json(self) -> dict:
        return {"fault": self.fault, "case": self.case, "outcome": self.outcome, "seconds": round(self.seconds, 3),
                "detail": self.detail, "kind": self.kind, "peak_mb": round(self.peak_mb, 2)}


# ------------------------------------------------------------------ the CLI in a child
class Workdir:
    """The campaign's folder: a fresh subfolder per trial, an environment whose caches and temporaries are ours."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.n = 0

    def fresh(self, name: str) -> tuple[Path, Path]:
        """``(cwd, tmp)``: an empty folder to run in and the child's own TMPDIR, beside it (not inside)."""
        self.n += 1
        cwd = self.root / f"{self.n:04d}-{name}"
        tmp = self.root / f"{self.n:04d}-{name}.tmp"
        cwd.mkdir()
        tmp.mkdir()
        return cwd, tmp

    def env(self, tmp: Path, **extra: str) -> dict[str, str]:
        return cli_env(PYTHONDONTWRITEBYTECODE="1", TMPDIR=str(tmp), HOME=str(tmp), MPLCONFIGDIR=str(tmp / ".mpl"),
                       STMPLAN_CACHE=str(self.root / "cache"), **extra)


def start_cli(args: list[str], cwd: Path, env: dict, *, fsize: int | None = None) -> subprocess.Popen:
    """``python -m planner.cli ARGS`` in its own session; ``fsize``: its ``RLIMIT_FSIZE`` (bytes)."""
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))

    return subprocess.Popen([sys.executable, "-m", "planner.cli", *args], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=limit if fsize is not None else None)


def run_cli(args: list[str], cwd: Path, env: dict, *, fsize: int | None = None, timeout: float = 300):
    """Run the CLI to its end: ``(returncode, stdout, stderr, seconds)``."""
    t0 = time.monotonic()
    proc = start_cli(args, cwd, env, fsize=fsize)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        return None, out, err + f"\n[timed out after {timeout} s]", time.monotonic() - t0
    return proc.returncode, out, err, time.monotonic() - t0


def one_error_line(err: str) -> str | None:
    """The line when ``err`` is exactly one ``stmplan: error: ...`` line that is no internal error, else None."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if len(lines) == 1 and lines[0].startswith("stmplan: error: ") and "internal error" not in lines[0]:
        return lines[0]
    return None


def listing(folder: Path) -> dict[str, str]:
    """Every file and folder under ``folder``: relative path -> SHA-256 of a file's bytes, or ``"dir"``."""
    out = {}
    for p in sorted(Path(folder).rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_symlink() or not p.is_file():
            out[rel] = "dir" if p.is_dir() else "other"
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


#: Dask's scratch space in the temporary folder: its locks stay after every run, and a worker killed by SIGKILL
#: leaves its folder there, which Dask purges when a worker next starts. Dask's, not stmplan's.
DASK_SCRATCH = "dask-scratch-space"


def stray(cwd: Path, tmp: Path, expected: set[str]) -> str:
    """What is left that should not be: files beside ``expected`` in ``cwd``, anything but Dask's scratch in ``tmp``."""
    extra = sorted(set(listing(cwd)) - expected)
    left = sorted(k for k in listing(tmp) if k.split("/")[0] not in (DASK_SCRATCH, ".mpl"))
    return "; ".join(filter(None, [f"stray files {extra}" if extra else "",
                                   f"left in TMPDIR {left[:5]}" if left else ""]))


def orphans(tree: ProcessTree, timeout: float = ORPHAN_WAIT_S) -> list[str]:
    """The recorded descendants still running ``timeout`` seconds on (each then killed): ``pid cmdline``."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and tree.alive_now():
        time.sleep(0.05)
    left = tree.alive_now()
    for p in left:
        with contextlib.suppress(ProcessLookupError):
            os.kill(p, signal.SIGKILL)
    return [f"{p} {tree.seen[p][:80]}" for p in left]


def same_model(path: Path, reference: TransitionModel) -> str:
    """Empty when ``path`` holds ``reference`` (all but meta.run), else what is wrong."""
    try:
        m = load_model(path)
    except ModelError as exc:
        return f"the model does not load: {exc}"
    return "" if models_equal(m, reference, ignore_meta=("run",)) else "a different model"


# ------------------------------------------------------------------ extraction runs: references and timings
def extract_args(scheme: str, executor: str, *extra: str) -> list[str]:
    system, chunk, _ = SCHEMES[scheme]
    return ["extract", *system, "-o", "m.npz", "--no-progress", "--chunk-size", chunk, *EXECUTORS[executor], *extra]


def delayed(scheme: str) -> list[str]:
    return ["--delay", SCHEMES[scheme][2]]


class References:
    """The clean run of each (scheme, executor): its model (the oracle) and its wall time with the delay."""

    def __init__(self, work: Workdir) -> None:
        self.work = work
        self.models: dict[str, TransitionModel] = {}
        self.seconds: dict[tuple[str, str], float] = {}

    def model(self, scheme: str) -> TransitionModel:
        if scheme not in self.models:
            cwd, tmp = self.work.fresh(f"reference-{scheme}")
            code, _, err, _ = run_cli(extract_args(scheme, "pool"), cwd, self.work.env(tmp))
            if code != 0:
                raise RuntimeError(f"the clean run of {scheme} failed: {err}")
            self.models[scheme] = load_model(cwd / "m.npz")
        return self.models[scheme]

    def duration(self, scheme: str, executor: str) -> float:
        """Wall time of a clean, delayed run (its model must be the reference: a first oracle)."""
        key = (scheme, executor)
        if key not in self.seconds:
            cwd, tmp = self.work.fresh(f"timing-{scheme}-{executor}")
            code, _, err, dt = run_cli(extract_args(scheme, executor, *delayed(scheme)), cwd, self.work.env(tmp))
            if code != 0 or same_model(cwd / "m.npz", self.model(scheme)):
                raise RuntimeError(f"the clean {executor} run of {scheme} failed or differs: {err}")
            self.seconds[key] = dt
        return self.seconds[key]


def _workers(tree: ProcessTree) -> list[int]:
    """The live worker processes of an extractor: its pool's or Dask's, not multiprocessing's resource tracker or
    the process hosting the local Dask cluster (the Dask workers' parent)."""
    tree.look()
    helpers = {p for p, cmd in tree.seen.items() if "resource_tracker" in cmd or "models.extract.dask_host" in cmd}
    return [p for p in tree.seen if alive(p) and p not in helpers]


def _wait(proc: subprocess.Popen, until: float) -> None:
    while time.monotonic() < until and proc.poll() is None:
        time.sleep(0.005)


def _resume(args: list[str], cwd: Path, env: dict, reference: TransitionModel) -> str:
    code, _, err, _ = run_cli(args, cwd, env)
    if code != 0:
        return f"the resumed run failed ({code}): {err.strip()[-300:]}"
    return same_model(cwd / "m.npz", reference)


# ------------------------------------------------------------------ 1. kills
def kill_trial(work: Workdir, refs: References, rng: np.random.Generator, scheme: str, executor: str,
               target: str) -> Trial:
    """SIGKILL to the extractor, a worker or both at a seeded instant; resume; the model, orphans, stray files."""
    reference, clean_s = refs.model(scheme), refs.duration(scheme, executor)
    cwd, tmp = work.fresh(f"kill-{scheme}-{executor}-{target}")
    (cwd / "notes.txt").write_text("the user's")
    env = work.env(tmp)
    args = extract_args(scheme, executor)
    at = float(rng.uniform(0.1, clean_s))
    case = f"{executor}, {scheme}, {target} at {at:.2f} s"
    t0 = time.monotonic()
    proc = start_cli(args + delayed(scheme), cwd, env)
    tree = ProcessTree(proc.pid)
    _wait(proc, t0 + at)
    killed = []
    if target in ("worker", "both"):
        while proc.poll() is None and not _workers(tree) and time.monotonic() < t0 + 2 * clean_s:
            time.sleep(0.01)
        ws = _workers(tree)
        if ws and proc.poll() is None:
            victim = int(rng.choice(sorted(ws)))
            with contextlib.suppress(ProcessLookupError):
                os.kill(victim, signal.SIGKILL)
            killed.append("a worker")
    if target in ("extractor", "both") and proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
        killed.append("the extractor")
    t_fault = time.monotonic()
    _, err = proc.communicate(timeout=300)
    tree.stop()
    case += f" ({' and '.join(killed) or 'nothing'} killed)"
    problems = []
    left = orphans(tree)
    if left:
        problems.append(f"orphans {left}")
    if killed == ["a worker"] and proc.returncode != 0:  # a lost worker must not end the run
        problems.append(f"exit {proc.returncode} after a worker was killed: {err.strip()[-300:]}")
    elif proc.returncode not in (0, -signal.SIGKILL) and one_error_line(err) is None:
        problems.append(f"exit {proc.returncode}: {err.strip()[-300:]}")
    if proc.returncode == 0:
        problems.append(same_model(cwd / "m.npz", reference))
    else:
        problems.append(_resume(args + ["--resume"], cwd, env, reference))
    problems.append(stray(cwd, tmp, {"notes.txt", "m.npz"}))
    return _verdict("kills", case, problems, time.monotonic() - t_fault, kind=f"{executor}, {scheme}, {target}")


def plan(combos: list, n: int, rng: np.random.Generator) -> list:
    """``n`` cases: the combinations in a seeded order, repeated; fewer trials than combinations take a seeded subset."""
    order = [combos[i] for i in rng.permutation(len(combos))]
    return [order[i % len(order)] for i in range(n)]


def _verdict(fault: str, case: str, problems: list[str], seconds: float, *, error: bool = False,
             kind: str = "") -> Trial:
    problems = [p for p in problems if p]
    if problems:
        return Trial(fault, case, OTHER, seconds, "; ".join(problems), kind)
    return Trial(fault, case, CLEAN_ERROR if error else AS_CLEAN, seconds, kind=kind)


def kills(work: Workdir, refs: References, n: int, seed: int, executors=tuple(EXECUTORS)) -> list[Trial]:
    """``n`` kill trials over every (executor, scheme, target), in a seeded order."""
    combos = [(s, e, t) for e in executors for s in SCHEMES for t in ("extractor", "worker", "both")]
    order = plan(combos, n, np.random.default_rng([seed, 1]))
    return [kill_trial(work, refs, np.random.default_rng([seed, 1, k]), *c) for k, c in enumerate(order)]


# ------------------------------------------------------------------ 2. a full disk (RLIMIT_FSIZE)
def _too_large(line: str | None, *names: str) -> str:
    """Empty when ``line`` is a one-line error naming one of ``names`` and saying the file is too large."""
    if line is None:
        return "not one error line"
    text = line.lower()
    if "file too large" not in text and "no space" not in text:
        return f"the error does not say 'file too large': {line!r}"
    if not any(n in line for n in names):
        return f"the error names no path: {line!r}"
    return ""


def _sizes(work: Workdir, scheme: str) -> dict[str, int]:
    """The sizes a clean run writes: the manifest, the largest shard, the model (a lock: any byte at all)."""
    cwd, tmp = work.fresh(f"sizes-{scheme}")
    code, _, err, _ = run_cli(extract_args(scheme, "pool", "--keep-shards"), cwd, work.env(tmp))
    if code != 0:
        raise RuntimeError(f"the clean run of {scheme} failed: {err}")
    shards = cwd / "m.npz.shards"
    return {"lock": 1, "manifest": (shards / MANIFEST_NAME).stat().st_size,
            "shard": max(p.stat().st_size for p in shards.glob("shard-*.json")),
            "model": (cwd / "m.npz").stat().st_size}


def _sound_shards(folder: Path) -> str:
    """Empty when every shard file in ``folder`` is a sound shard of its manifest's run and no temporary is left."""
    if not folder.exists():
        return ""
    temps = [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]
    if temps:
        return f"temporary files in the shard folder {temps[:3]}"
    files = list(folder.glob("shard-*.json"))
    if not files:
        return ""
    manifest = json.loads((folder / MANIFEST_NAME).read_text(encoding="utf-8"))
    n_cells = int(np.prod([len(c["values"]) for c in manifest["grid"]]))
    bad = [p.name for p in files if read_shard(p, manifest["run_id"], n_cells, len(manifest["actions"]),
                                               manifest["samples"], len(manifest["grid"]))[0] is None]
    return f"damaged shards {bad[:3]}" if bad else ""


def disk_extract_trial(work: Workdir, refs: References, rng: np.random.Generator, scheme: str, stage: str,
                       sizes: dict[str, int]) -> Trial:
    """``stmplan extract`` under a file-size limit at which ``stage`` (lock, manifest, shard, model) cannot be written."""
    bounds = {"lock": (0, 1), "manifest": (1, sizes["manifest"]),
              "shard": (sizes["manifest"], sizes["shard"]), "model": (sizes["shard"], sizes["model"])}
    low, high = bounds[stage]
    limit = int(rng.integers(low, high))
    case = f"extract, {scheme}, RLIMIT_FSIZE {limit} B (the {stage} cannot be written)"
    cwd, tmp = work.fresh(f"disk-extract-{scheme}-{stage}")
    (cwd / "notes.txt").write_text("the user's")
    env = work.env(tmp)
    args = extract_args(scheme, "pool")
    code, _, err, _ = run_cli(args, cwd, env, fsize=limit)
    t_fault = time.monotonic()
    problems = []
    if code != 1:
        problems.append(f"exit {code}: {err.strip()[-300:]}")
    problems.append(_too_large(one_error_line(err), "m.npz"))
    left = [p.name for p in cwd.iterdir() if p.name.startswith(".m.npz") or p.name == "m.npz"]
    if left:
        problems.append(f"a partial model or its temporary: {left}")
    problems.append(_sound_shards(cwd / "m.npz.shards"))
    if (cwd / "notes.txt").read_text() != "the user's":
        problems.append("the user's file changed")
    problems.append(_resume(args + ["--resume"], cwd, env, refs.model(scheme)))
    problems.append(stray(cwd, tmp, {"notes.txt", "m.npz"}))
    return _verdict("full disk", case, problems, time.monotonic() - t_fault, error=True, kind=f"extract: the {stage}")


#: The exports of the full-disk trials: name -> arguments after the model file.
EXPORTS = {
    "prism": ["--format", "prism", "-o", "out"],
    "storm": ["--format", "storm", "-o", "out"],
    "drn": ["--format", "drn", "-o", "out"],
    "policy csv": ["--policy", "-o", "out/policy.csv"],
    "policy json": ["--policy", "-o", "out/policy.json"],
    "policy chain (drn)": ["--policy", "--format", "drn", "-o", "out"],
}


class Exports:
    """The clean export of each kind (the oracle): its folder listing and the size of its largest file."""

    def __init__(self, work: Workdir, model: TransitionModel) -> None:
        self.work, self.model = work, model
        self.files: dict[str, dict[str, str]] = {}
        self.largest: dict[str, int] = {}

    def clean(self, kind: str) -> dict[str, str]:
        if kind not in self.files:
            cwd, tmp = self.work.fresh("export-clean")
            self.model.save(cwd / "model.npz")
            code, _, err, _ = run_cli(["export", "model.npz", *EXPORTS[kind]], cwd, self.work.env(tmp))
            if code != 0:
                raise RuntimeError(f"the clean export {kind} failed: {err}")
            self.files[kind] = listing(cwd)
            self.largest[kind] = max(p.stat().st_size for p in (cwd / "out").rglob("*") if p.is_file())
        return self.files[kind]


def disk_export_trial(work: Workdir, exports: Exports, rng: np.random.Generator, kind: str) -> Trial:
    """``stmplan export`` under a limit below its largest file; then without: the clean export's files."""
    clean = exports.clean(kind)
    limit = int(rng.integers(1, exports.largest[kind]))
    case = f"export {kind}, RLIMIT_FSIZE {limit} B"
    cwd, tmp = work.fresh(f"disk-export-{kind.split()[0]}")
    exports.model.save(cwd / "model.npz")
    env = work.env(tmp)
    args = ["export", "model.npz", *EXPORTS[kind]]
    code, _, err, _ = run_cli(args, cwd, env, fsize=limit)
    t_fault = time.monotonic()
    problems = [] if code == 1 else [f"exit {code}: {err.strip()[-300:]}"]
    problems.append(_too_large(one_error_line(err), "out"))
    partial = [k for k, v in listing(cwd).items() if v != "dir" and clean.get(k) != v]
    if partial:
        problems.append(f"partial or temporary files {partial[:3]}")
    code, _, err, _ = run_cli(args, cwd, env)
    if code != 0:
        problems.append(f"the export again failed: {err.strip()[-300:]}")
    elif listing(cwd) != clean:
        problems.append(f"the export again differs from a clean one: {sorted(set(listing(cwd)) ^ set(clean))[:4]}")
    return _verdict("full disk", case, problems, time.monotonic() - t_fault, error=True, kind=f"export: {kind}")


#: ``stmplan reproduce`` at its smallest (about 25 s with a cached model).
REPRODUCE = ["reproduce", "--quick", "--out", "out", "--maze-runs", "2", "--scara-runs", "1", "--no-refine",
             "--workers", "1", "--no-progress"]


def _complete(path: Path, limit: int | None) -> bool:
    """Whether an output of ``stmplan reproduce`` is whole (a write cut by the limit stops at exactly ``limit`` B)."""
    data = path.read_bytes()
    if path.name.startswith(".") or (limit is not None and len(data) == limit):
        return False
    if path.suffix == ".npz":
        try:
            load_model(path)
        except ModelError:
            return False
    if path.suffix == ".json":
        try:
            json.loads(data)
        except ValueError:
            return False
    if path.suffix == ".png":
        return data.endswith(b"IEND\xaeB`\x82")
    return True


class Reproduction:
    """A model cache prepared once (the SCARA model, K = 1) and the sizes of a clean run's outputs."""

    def __init__(self, work: Workdir) -> None:
        from models.scara.extract import cached_model

        self.work = work
        self.cache = work.root / "scara-cache"
        cached_model(samples=1, seed=0, cache_dir=self.cache, workers=2)
        cwd, tmp = work.fresh("reproduce-clean")
        code, _, err, _ = run_cli(REPRODUCE + ["--cache", str(self.cache)], cwd, work.env(tmp))
        if code != 0:
            raise RuntimeError(f"the clean reproduce failed: {err}")
        self.sizes = {p.name: p.stat().st_size for p in (cwd / "out").iterdir()}


def disk_reproduce_trial(work: Workdir, repro: Reproduction, rng: np.random.Generator, k: int) -> Trial:
    """``stmplan reproduce --quick`` under a limit between the ``k``-th and the next of its outputs' sizes (sorted);
    then again without it."""
    sizes = sorted(set(repro.sizes.values()))
    low, high = ([1] + sizes)[k % len(sizes)], sizes[k % len(sizes)]
    limit = int(rng.integers(low, high))
    smallest = min((n for n, s in repro.sizes.items() if s > limit), key=repro.sizes.get)
    case = f"reproduce --quick, RLIMIT_FSIZE {limit} B (no output of that size or more: {smallest}, ...)"
    cwd, tmp = work.fresh("disk-reproduce")
    env = work.env(tmp)
    args = REPRODUCE + ["--cache", str(repro.cache)]
    code, _, err, _ = run_cli(args, cwd, env, fsize=limit)
    t_fault = time.monotonic()
    problems = [] if code == 1 else [f"exit {code}: {err.strip()[-300:]}"]
    problems.append(_too_large(one_error_line(err), "out/"))
    partial = [p.name for p in (cwd / "out").iterdir() if not _complete(p, limit)] if (cwd / "out").exists() else []
    if partial:
        problems.append(f"partial or temporary files {partial[:3]}")
    code, _, err, _ = run_cli(args, cwd, env)
    if code != 0:
        problems.append(f"reproduce again failed: {err.strip()[-300:]}")
    else:
        names = {p.name for p in (cwd / "out").iterdir()}
        if names != set(repro.sizes) or not all(_complete(p, None) for p in (cwd / "out").iterdir()):
            problems.append(f"reproduce again differs from a clean run: {sorted(names ^ set(repro.sizes))[:4]}")
    return _verdict("full disk", case, problems, time.monotonic() - t_fault, error=True, kind="reproduce --quick")


def full_disk(work: Workdir, refs: References, n_extract: int, n_export: int, n_reproduce: int, seed: int) -> list[Trial]:
    """Full-disk trials of ``stmplan extract`` (every scheme's lock, manifest, shard, model), ``stmplan export`` (every
    kind) and ``stmplan reproduce --quick`` (limits between its outputs' sizes)."""
    trials = []
    sizes = {s: _sizes(work, s) for s in ("cells", "vertices")}
    combos = [(s, st) for s in sizes for st in ("lock", "manifest", "shard", "model") if
              {"lock": 0, "manifest": 1, "shard": sizes[s]["manifest"], "model": sizes[s]["shard"]}[st] < sizes[s][st]]
    for k, (scheme, stage) in enumerate(plan(combos, n_extract, np.random.default_rng([seed, 2]))):
        trials.append(disk_extract_trial(work, refs, np.random.default_rng([seed, 2, k]), scheme, stage,
                                         sizes[scheme]))
    exports = Exports(work, refs.model("cells"))
    for k, kind in enumerate(plan(list(EXPORTS), n_export, np.random.default_rng([seed, 4]))):
        trials.append(disk_export_trial(work, exports, np.random.default_rng([seed, 4, k]), kind))
    if n_reproduce:
        repro = Reproduction(work)
        n_sizes = len(set(repro.sizes.values()))
        trials += [disk_reproduce_trial(work, repro, np.random.default_rng([seed, 9, k]), k * n_sizes // n_reproduce)
                   for k in range(n_reproduce)]
    return trials


# ------------------------------------------------------------------ 3. SIGTERM and Ctrl-C
def signal_trial(work: Workdir, refs: References, rng: np.random.Generator, scheme: str, executor: str,
                 how: str) -> Trial:
    """SIGTERM to the extractor or SIGINT to its group at a seeded instant; the stop, the line, the resume."""
    reference, clean_s = refs.model(scheme), refs.duration(scheme, executor)
    cwd, tmp = work.fresh(f"signal-{scheme}-{executor}-{how}")
    (cwd / "notes.txt").write_text("the user's")
    users_folder = bool(rng.integers(2))
    expected = {"notes.txt", "m.npz"}
    args = extract_args(scheme, executor, *delayed(scheme))
    if users_folder:  # the user's own folder as the shard folder: it and its files stay
        (cwd / "mine").mkdir()
        (cwd / "mine" / "README").write_text("the user's")
        args += ["--shard-dir", "mine"]
        expected |= {"mine", "mine/README"}
    env = work.env(tmp)
    at = float(rng.uniform(0.1, clean_s))
    term = how == "SIGTERM"
    case = f"{executor}, {scheme}, {how} at {at:.2f} s" + (", shards in the user's folder" if users_folder else "")
    t0 = time.monotonic()
    proc = start_cli(args, cwd, env)
    tree = ProcessTree(proc.pid)
    _wait(proc, t0 + at)
    shards = sorted(p.name for p in (cwd / ("mine" if users_folder else "m.npz.shards")).glob("shard-*.json"))
    done = (cwd / "m.npz").exists()  # the model is written: the run is in its last steps
    t_signal = time.monotonic()
    sent = proc.poll() is None
    if sent:
        if term:
            proc.send_signal(signal.SIGTERM)
        else:
            os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    stopped = time.monotonic() - t_signal
    tree.stop()
    problems = [f"orphans {o}" for o in orphans(tree)]
    if not sent or done and proc.returncode in (0, -signal.SIGTERM, -signal.SIGINT):
        # the work was done (the model written) before the signal: it ends the process only (a run that ends
        # with 0 although signalled before its model existed lost the signal: a bug, below)
        case += " (after the end)"
        problems += [same_model(cwd / "m.npz", reference), stray(cwd, tmp, expected)]
        if "Traceback" in err:
            problems.append(f"stderr: {err.strip()[-400:]!r}")
        return _verdict("signals", case, problems, time.monotonic() - t_signal, kind=f"{executor}, {how}")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    name = "SIGTERM" if term else "Ctrl-C"
    if proc.returncode != (143 if term else 130):
        problems.append(f"exit {proc.returncode}")
    if stopped > MAX_STOP_S:
        problems.append(f"stopped after {stopped:.2f} s")
    if len(lines) != 1 or not lines[0].startswith(f"stmplan: interrupted by {name}"):
        problems.append(f"stderr: {err.strip()[-400:]!r}")
    if (cwd / "m.npz").exists():
        problems.append("a model file after the interruption")
    kept = {p.name for p in (cwd / ("mine" if users_folder else "m.npz.shards")).glob("shard-*.json")}
    if not set(shards) <= kept:
        problems.append(f"shards removed: {sorted(set(shards) - kept)[:3]}")
    if users_folder and (cwd / "mine" / "README").read_text() != "the user's":
        problems.append("the user's file changed")
    again = args + ["--resume"]
    if lines and "resume with: stmplan " in lines[0]:
        again = shlex.split(lines[0].split("resume with: stmplan ", 1)[1])
    elif (cwd / "m.npz.shards").exists() or (users_folder and set(listing(cwd / "mine")) != {"README"}):
        problems.append("shards kept but no resume command printed")
    problems += [_resume(again, cwd, env, reference), stray(cwd, tmp, expected)]
    return _verdict("signals", case, problems, time.monotonic() - t_signal, kind=f"{executor}, {how}")


def signals(work: Workdir, refs: References, n: int, seed: int, executors=tuple(EXECUTORS)) -> list[Trial]:
    """``n`` signal trials over every (executor, scheme, signal), in a seeded order."""
    combos = [(s, e, h) for e in executors for s in SCHEMES for h in ("SIGTERM", "Ctrl-C")]
    order = plan(combos, n, np.random.default_rng([seed, 3]))
    return [signal_trial(work, refs, np.random.default_rng([seed, 3, k]), *c) for k, c in enumerate(order)]


# ------------------------------------------------------------------ 4. fuzzed model files
def base_models() -> dict[str, TransitionModel]:
    """The valid models the mutations start from: sampled counts, control sets with per-row factors, a scalar
    discount, the vertex scheme, the paper's maze (format versions 1, 2 and 3)."""
    from concurrent.futures import ThreadPoolExecutor

    import scipy.sparse as sp

    from models.extract import extract
    from models.maze import paper_maze
    from tests.helpers.toy_system import Drifter, Walker

    with ThreadPoolExecutor(1) as pool:
        walker = extract(Walker(size=4), samples=2, seed=1, executor=pool, workers=1, progress=False)
        drifter = extract(Drifter(), executor=pool, workers=1, progress=False)
    maze = paper_maze()
    n, m = maze.n_states, maze.n_actions
    enabled = np.ones((n, m), dtype=bool)
    enabled[~maze.terminal, 0] = False
    keep = np.repeat(enabled.ravel(), np.diff(maze.P.indptr))
    rows = np.repeat(np.arange(n * m), np.diff(maze.P.indptr))[keep]
    P = sp.csr_matrix((maze.P.data[keep], (rows, maze.P.indices[keep])), shape=maze.P.shape)
    masked = TransitionModel(maze.grid, maze.cells, maze.actions, P, maze.cost, maze.terminal, enabled=enabled,
                             discount=np.full((n, m), 0.9), meta={"builder": "bench_faults", "note": "masked"})
    return {"walker (counts)": walker, "maze masked, per-row discount": masked,
            "walker, scalar discount": walker.with_discount(0.95), "drifter (vertices)": drifter, "maze": maze}


def _zip(members: list[tuple[str, bytes]], method: int = zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a duplicate name is one of the mutations
        for name, blob in members:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = method
            zf.writestr(info, blob)
    return buf.getvalue()


def _unzip(data: bytes) -> list[tuple[str, bytes]]:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        return [(i.filename, zf.read(i)) for i in zf.infolist()]


def _npy(arr: np.ndarray, descr: str | None = None, shape=None, fortran: bool | None = None,
         version: tuple[int, int] = (1, 0)) -> bytes:
    """An ``.npy`` member of ``arr``'s bytes, its header free to lie (descr, shape, order, version)."""
    arr = np.ascontiguousarray(arr)
    header = {"descr": descr if descr is not None else np.lib.format.dtype_to_descr(arr.dtype),
              "fortran_order": bool(fortran) if fortran is not None else False,
              "shape": tuple(arr.shape) if shape is None else shape}
    buf = io.BytesIO()
    if version == (1, 0):
        np.lib.format.write_array_header_1_0(buf, header)
    else:
        np.lib.format.write_array_header_2_0(buf, header)
    return buf.getvalue() + arr.tobytes()


def _split_npy(blob: bytes) -> tuple[bytes, bytes, bytes]:
    """``(magic and length, header text, data)`` of an ``.npy`` member."""
    major = blob[6]
    head = 10 if major == 1 else 12
    n = int.from_bytes(blob[8:head], "little")
    return blob[:head], blob[head:head + n], blob[head + n:]


def _array(blob: bytes) -> np.ndarray:
    return np.lib.format.read_array(io.BytesIO(blob), allow_pickle=False)


_VALUES = [None, -1, 0, 1, 2, 10**12, 2**63, -(2**63), 1.5, float("nan"), float("inf"), "x", "", [], {}, [[[]]],
           True, False, "stmplan-transition-model", [1, 2], {"a": 1}, "é" * 3, 1e308]
_DESCRS = ["<f4", ">f8", "<f2", "<i4", ">i8", "<u8", "|u1", "|b1", "<c16", "|O", "<U4", "|S8", "|V8", "<M8[s]",
           "<m8[ns]", "[('a', '<f8')]", "f8 extra", "<f16", "", "()"]


def _m_bitflip(rng, raw, members):
    b = bytearray(raw)
    k = int(rng.integers(1, 9))
    for _ in range(k):
        b[int(rng.integers(len(b)))] ^= 1 << int(rng.integers(8))
    return bytes(b), f"{k} bit flips"


def _m_truncate(rng, raw, members):
    cut = int(rng.integers(0, len(raw)))
    return raw[:cut], f"truncated to {cut} of {len(raw)} B"


def _m_zip_header(rng, raw, members):
    """A byte of a zip header (local or central: method, flags, sizes, name lengths) set to a random value."""
    starts = [i for sig in (b"PK\x03\x04", b"PK\x01\x02", b"PK\x05\x06") for i in _find_all(raw, sig)]
    at = int(rng.choice(starts)) + int(rng.integers(4, 30))
    b = bytearray(raw)
    b[min(at, len(b) - 1)] = int(rng.integers(256))
    return bytes(b), f"zip header byte {at}"


def _find_all(data: bytes, sig: bytes) -> list[int]:
    out, i = [], data.find(sig)
    while i >= 0:
        out.append(i)
        i = data.find(sig, i + 1)
    return out


def _m_json(rng, raw, members):
    """The JSON header edited: a key set to a strange value, removed or added, or its text cut or corrupted."""
    members = list(members)
    k = next(i for i, (n, _) in enumerate(members) if n == "header.npy")
    text = _array(members[k][1]).tobytes().decode("utf-8")
    header = json.loads(text)
    op = rng.choice(["set", "set", "set", "drop", "nested", "text", "cut"])
    if op in ("set", "drop"):
        key = str(rng.choice(sorted(header) + ["has_enabled", "has_discount", "discount", "extra"]))
        if op == "drop":
            header.pop(key, None)
        else:
            header[key] = _VALUES[int(rng.integers(len(_VALUES)))]
        label = f"header {op} {key}"
        text = json.dumps(header, allow_nan=True)
    elif op == "nested":
        c = header["coordinates"][int(rng.integers(len(header["coordinates"])))]
        key = str(rng.choice(["name", "values", "unit", "default", "period", "extra"]))
        c[key] = _VALUES[int(rng.integers(len(_VALUES)))] if rng.random() < 0.7 else list(rng.normal(size=3))
        label = f"header coordinate {key}"
        text = json.dumps(header, allow_nan=True)
    elif op == "text":
        b = bytearray(text.encode("utf-8"))
        for _ in range(int(rng.integers(1, 4))):
            b[int(rng.integers(len(b)))] = int(rng.choice(list(b'{}[]",:0123456789-.eE \\\xff\x00')))
        text, label = b.decode("utf-8", "replace"), "header text bytes"
    else:
        text, label = text[:int(rng.integers(len(text)))], "header text cut"
    members[k] = ("header.npy", _npy(np.frombuffer(text.encode("utf-8"), dtype=np.uint8)))
    return _zip(members), label


def _m_npy_header(rng, raw, members):
    """A member's ``.npy`` header lying (dtype, shape, order, version) or its dict text corrupted."""
    members = list(members)
    k = int(rng.integers(len(members)))
    name, blob = members[k]
    arr = _array(blob)
    op = rng.choice(["descr", "shape", "fortran", "version", "text", "text"])
    if op == "descr":
        descr = str(rng.choice(_DESCRS))
        try:
            members[k] = (name, _npy(arr, descr=eval(descr) if descr.startswith("[") else descr))  # noqa: S307
        except Exception:  # noqa: BLE001 - numpy refuses to write that lie: write the text itself
            members[k] = (name, _patched_header(blob, rng, f"'descr': '{descr}'"))
        label = f"{name} descr {descr}"
    elif op == "shape":
        n = arr.shape[0] if arr.ndim else 1
        shape = [(), (0,), (n + 1,), (max(n - 1, 0),), (n, 2), (2**40,), (2**62, 2**62), (n, 0), (-1,)][
            int(rng.integers(9))]
        members[k] = (name, _npy(arr, shape=shape) if -1 not in shape else _patched_header(blob, rng, "'shape': (-1,)"))
        label = f"{name} shape {shape}"
    elif op == "fortran":
        members[k] = (name, _npy(arr, fortran=True))
        label = f"{name} fortran order"
    elif op == "version":
        major = int(rng.choice([2, 3, 0, 9]))
        b = bytearray(_npy(arr, version=(2, 0)) if major == 2 else blob)
        b[6] = major
        members[k] = (name, bytes(b))
        label = f"{name} .npy version {major}"
    else:
        members[k] = (name, _patched_header(blob, rng, None))
        label = f"{name} .npy header text"
    return _zip(members), label


def _patched_header(blob: bytes, rng, text: str | None) -> bytes:
    """``blob`` with its ``.npy`` header dict's text corrupted (random bytes) or a part replaced by ``text``."""
    magic, head, data = _split_npy(blob)
    h = bytearray(head)
    if text is None:
        for _ in range(int(rng.integers(1, 4))):
            h[int(rng.integers(len(h) - 1))] = int(rng.choice(list(b"{}()[]'\":,0123456789 \\LFTrue\x00\xff#")))
    else:
        h = bytearray(head.decode("latin-1").replace(head.decode("latin-1").split(",")[0].strip("{ "), text, 1),
                      "latin-1")
    h = h[:len(head)].ljust(len(head), b" ")
    h[-1:] = b"\n"
    return magic + bytes(h) + data


def _m_members(rng, raw, members):
    """Members swapped, renamed to another's name, dropped, duplicated, reordered, or an extra one added."""
    members = list(members)
    op = rng.choice(["swap", "rename", "drop", "duplicate", "reorder", "extra", "pickle"])
    i, j = (int(x) for x in rng.choice(len(members), size=2, replace=False))
    if op == "swap":
        (a, x), (b, y) = members[i], members[j]
        members[i], members[j] = (a, y), (b, x)
    elif op == "rename":
        members[i] = (members[j][0], members[i][1])
    elif op == "drop":
        del members[i]
    elif op == "duplicate":
        members.append(members[i])
    elif op == "reorder":
        members = [members[t] for t in rng.permutation(len(members))]
    elif op == "extra":
        members.append((str(rng.choice(["extra.npy", "notes.txt", "cells.npy.bak", "../evil.npy"])),
                        _npy(np.arange(3))))
    else:
        buf = io.BytesIO()
        np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        members[i] = (members[i][0], buf.getvalue())
    return _zip(members), f"members {op}"


def _m_values(rng, raw, members):
    """Entries of a numeric member set to NaN, inf, negative, huge or zero (the member otherwise well formed)."""
    members = list(members)
    numeric = [k for k, (n, _) in enumerate(members) if n != "header.npy"]
    k = int(rng.choice(numeric))
    name, blob = members[k]
    arr = _array(blob).copy()
    value = rng.choice([np.nan, np.inf, -np.inf, -1.0, -0.0, 0.0, 1e308, 2.0, 0.5, 2**62, -(2**63), 1e-300])
    if arr.size:
        where = rng.choice(arr.size, size=int(rng.integers(1, min(arr.size, 4) + 1)), replace=False)
        flat = arr.reshape(-1)
        if arr.dtype.kind in "iub":
            value = 0 if not np.isfinite(value) else value
            with np.errstate(all="ignore"):
                flat[where] = np.array(value).astype(arr.dtype) if arr.dtype.kind != "b" else bool(value)
        else:
            flat[where] = value
    members[k] = (name, _npy(arr))
    return _zip(members), f"{name} entries set to {value}"


def _m_rows(rng, raw, members):
    """A row of ``P`` that does not sum to 1: scaled, one entry zeroed or nudged."""
    members = list(members)
    k = next(i for i, (n, _) in enumerate(members) if n == "P_data.npy")
    p = _array(members[k][1]).copy()
    indptr = _array(dict(members)["P_indptr.npy"])
    rows = np.flatnonzero(np.diff(indptr) > 0)
    r = int(rng.choice(rows))
    lo, hi = int(indptr[r]), int(indptr[r + 1])
    op = rng.choice(["scale", "zero", "nudge"])
    if op == "scale":
        p[lo:hi] *= float(rng.choice([0.5, 0.999, 1.001, 2.0]))
    elif op == "zero":
        p[lo + int(rng.integers(hi - lo))] = 0.0
    else:
        p[lo] += float(rng.choice([1e-6, -1e-6, 1e-12]))
    members[k] = ("P_data.npy", _npy(p))
    return _zip(members), f"row {r} of P {op}"


def _m_dtype(rng, raw, members):
    """A member re-encoded in another dtype (a faithful conversion: float32, int32, big-endian, bytes, ...)."""
    members = list(members)
    k = int(rng.integers(len(members)))
    name, blob = members[k]
    arr = _array(blob)
    to = str(rng.choice(["<f4", ">f8", "<i4", ">i8", "<u4", "|u1", "|b1", "<f2", "<c16"]))
    with np.errstate(all="ignore"):
        try:
            new = arr.astype(to)
        except (TypeError, ValueError):
            new = arr
    members[k] = (name, _npy(new))
    return _zip(members), f"{name} as {to}"


def _m_compression(rng, raw, members):
    method = int(rng.choice([zipfile.ZIP_STORED, zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA]))
    return _zip(list(members), method=method), f"compression {method}"


MUTATIONS = {"bit flips": _m_bitflip, "truncation": _m_truncate, "zip header": _m_zip_header,
             "JSON header": _m_json, ".npy header (dtype, shape, order, version)": _m_npy_header,
             "members (swap, rename, drop, extra, pickle)": _m_members, "NaN / inf / negative numbers": _m_values,
             "rows of P not summing to 1": _m_rows, "dtype conversion": _m_dtype, "other compression": _m_compression}


def load_trial(path: Path, data: bytes, case: str, kind: str = "") -> Trial:
    """One load of ``data``: a valid model (which saves and loads back equal) or ModelFileError/ModelError naming
    the file; at most 2 s and 200 MB of peak allocation (tracemalloc, numpy's arrays included)."""
    import tracemalloc

    path.write_bytes(data)
    tracemalloc.start()
    t0 = time.perf_counter()
    problem, outcome = "", AS_CLEAN
    try:
        with warnings.catch_warnings(record=True) as caught:  # a warning is a second line on the CLI's stderr
            warnings.simplefilter("always")
            model = load_model(path)
        if caught:
            problem = f"warned: {caught[0].category.__name__}: {str(caught[0].message)[:150]}"
    except ModelError as exc:
        outcome = CLEAN_ERROR
        text = str(exc)
        if str(path) not in text or "\n" in text.strip():
            problem = f"{type(exc).__name__} without the file or on several lines: {text[:200]!r}"
    except Exception as exc:  # noqa: BLE001 - the bug this campaign looks for
        problem = f"{type(exc).__name__}: {str(exc)[:200]}"
    else:
        again = path.with_suffix(".again.npz")
        model.save(again)
        if not models_equal(load_model(again), model):
            problem = "a loaded model that does not round-trip"
        again.unlink()
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    if seconds > MAX_LOAD_S:
        problem += f" took {seconds:.2f} s"
    if peak > MAX_LOAD_MB:
        problem += f" allocated {peak:.0f} MB"
    return Trial("fuzzed files", case, OTHER if problem else outcome, seconds, problem.strip(), kind, peak)


def fuzz_files(work: Workdir, n: int, seed: int) -> list[Trial]:
    """``n`` seeded mutations of the base models' files, spread over the mutation kinds, each loaded once."""
    from models.io import model_bytes

    bases = {name: model_bytes(m) for name, m in base_models().items()}
    parsed = {name: _unzip(raw) for name, raw in bases.items()}
    folder, _ = work.fresh("fuzzed-files")
    kinds = list(MUTATIONS)
    trials = []
    for i in range(n):
        rng = np.random.default_rng([seed, 5, i])
        kind = kinds[i % len(kinds)]
        base = list(bases)[int(rng.integers(len(bases)))]
        data, label = MUTATIONS[kind](rng, bases[base], parsed[base])
        trials.append(load_trial(folder / "mutant.npz", data, f"{kind}: {label} ({base}, #{i})", kind))
    return trials


# ------------------------------------------------------------------ 5. fuzzed command lines
#: Values hypothesis draws from, by what an argument takes. Every path is relative: the run's folder is fresh.
PATHS = ["model.npz", "maze.npz", "missing.npz", "a dir", "a dir/", "garbage.npz", "empty.npz", "spaced name.npz",
         "ünïcødé model.npz", "新しい/模型.npz", "out", "out dir/policy.csv", "x" * 300 + ".npz", "model.npz/inside",
         "config.toml", "walker.json", ".", "-", "", "new.npz", "new dir/m.npz", "table.parquet", "m.npz.shards"]
SYSTEMS_ARG = [WALKER, WALKER, "tests.helpers.toy_system:Drifter", "tests.helpers.toy_system:Nope", "no.such.module:X",
               "os:path", "builtins:print", "scara", "gym", "nonsense", ":", "tests.helpers.toy_system:"]
INTS = ["0", "1", "2", "3", "-1", "-5", "10", "1000000", "10" * 20, "abc", "1e3", "0x10", "", "nan", "2.5", "٣"]
FLOATS = ["0", "0.5", "1", "1.5", "-1", "nan", "inf", "-inf", "1e-300", "1e308", "abc", "", "0.9", "1e999"]
TEXTS = ["x", "", " ", "a b", "ünïcødé", "模型", "\t", "--", "-x", "0.28,0.28", "0.49,0.28", "1,2,3", "x=1",
         "a" * 10_000, "é" * 2_000, "../outside", "%s%n", "$HOME", "`id`", "\\"]
EXTRAS = ["--bogus", "-Z", "--no-such-flag=1", "--", "stray-word", "--help", "-h", "--version", "—o", "--output"]
PATH_DESTS = {"model", "output", "out", "config", "shard_dir", "cache", "save", "render", "file"}


def _fixtures(work: Workdir) -> Path:
    """The files every argv run starts with (models, a directory, garbage, unicode names, configs)."""
    from models.maze import paper_maze

    folder = work.root / "argv-fixtures"
    folder.mkdir()
    walker = base_models()["walker (counts)"]
    walker.save(folder / "model.npz")
    walker.save(folder / "spaced name.npz")
    walker.save(folder / "ünïcødé model.npz")
    paper_maze().save(folder / "maze.npz")
    (folder / "garbage.npz").write_bytes(b"PK\x03\x04 not really a zip" * 20)
    (folder / "empty.npz").write_bytes(b"")
    (folder / "a dir").mkdir()
    (folder / "a dir" / "note.txt").write_text("the user's")
    (folder / "config.toml").write_text("[[[ not toml")
    (folder / "walker.json").write_text('{"size": 3}')
    return folder


def _value(st, action):
    """A strategy for one value of ``action``: right, wrong or strange."""
    if action.dest == "system":
        return st.sampled_from(SYSTEMS_ARG)
    if action.dest in PATH_DESTS:
        return st.sampled_from(PATHS) | st.sampled_from(TEXTS)
    if action.choices:
        return st.sampled_from(sorted(map(str, action.choices))) | st.sampled_from(TEXTS)
    if action.type is int:
        return st.sampled_from(INTS) | st.integers(-10, 10**6).map(str)
    if action.type is float:
        return st.sampled_from(FLOATS) | st.floats(allow_nan=True, allow_infinity=True).map(repr)
    return st.sampled_from(TEXTS) | st.text(st.characters(exclude_characters="\x00", exclude_categories=("Cs",)),
                                            max_size=12)  # what a command line can hold (no NUL, no lone surrogate)


def _draw_args(draw, st, parser, argv: list[str]) -> list[str]:
    """Arguments for ``parser``: positionals (sometimes missing), a few options, a sub-command, stray extras."""

    positionals = [a for a in parser._actions if not a.option_strings and not isinstance(a, argparse._SubParsersAction)]
    options = [a for a in parser._actions if a.option_strings]
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    for a in positionals:
        if draw(st.integers(0, 9)) > 0:
            argv.append(draw(_value(st, a)))
    for sub in subs:
        name = draw(st.sampled_from(sorted(sub.choices) + ["bogus"]))
        argv.append(name)
        if name in sub.choices:
            argv = _draw_args(draw, st, sub.choices[name], argv)
    for a in draw(st.lists(st.sampled_from(options), max_size=5)):
        if a.dest == "help" and draw(st.integers(0, 4)):
            continue  # --help now and then, not in one run of two
        argv.append(draw(st.sampled_from(a.option_strings)))
        if a.nargs != 0:
            argv.append(draw(_value(st, a)))
    argv += draw(st.lists(st.sampled_from(EXTRAS), max_size=2)) if draw(st.integers(0, 3)) == 0 else []
    return argv


def _sub_parser(command: str):

    from planner.cli import build_parser

    parser = build_parser(command, [command, WALKER] if command == "extract" else [command])
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[command]


def _announced(rel: str, argv: list[str], text: str, defaults: tuple[str, ...]) -> bool:
    """Whether a new file ``rel`` was asked for (a path in argv, or under one), printed, or a command's default
    output folder (``out`` of reproduce, ``figures`` of figures)."""
    parts = Path(rel).parts
    ancestors = {"/".join(parts[:k]) for k in range(1, len(parts) + 1)}
    named = {os.path.normpath(a) for a in argv if a}
    return bool(ancestors & named) or any(a in text for a in ancestors) or bool(ancestors & set(defaults))


def argv_trial(work: Workdir, fixtures: Path, argv: list[str], budget: float) -> Trial:
    """One drawn command line in a fresh folder: exit 0, or one ``stmplan: error:`` line; no file it did not announce."""
    cwd, tmp = work.fresh("argv")
    shutil.copytree(fixtures, cwd, dirs_exist_ok=True)
    before = listing(cwd)
    case = shlex.join(argv)[:300]
    t0 = time.monotonic()
    proc = start_cli(argv, cwd, work.env(tmp))
    stopped = ""
    try:
        out, err = proc.communicate(timeout=budget)
    except subprocess.TimeoutExpired:  # a valid, long run (a study, an extraction): it must stop on SIGTERM
        proc.send_signal(signal.SIGTERM)
        t_term = time.monotonic()
        try:
            out, err = proc.communicate(timeout=MAX_STOP_S + 3)
            stopped = f"stopped by SIGTERM after {budget:.0f} s in {time.monotonic() - t_term:.1f} s"
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
            stopped = "did not stop on SIGTERM"
    seconds = time.monotonic() - t0
    with contextlib.suppress(ProcessLookupError):  # what the command started must be gone with it
        os.killpg(proc.pid, signal.SIGKILL)
    problems, outcome = [], AS_CLEAN
    if stopped:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        outcome = CLEAN_ERROR
        if stopped.startswith("did not") or len(lines) != 1 or not lines[0].startswith("stmplan: interrupted by "
                                                                                       "SIGTERM"):
            problems.append(f"{stopped}: {err.strip()[-300:]!r}")
    elif proc.returncode != 0:
        outcome = CLEAN_ERROR
        if one_error_line(err) is None:
            problems.append(f"exit {proc.returncode}: {err.strip()[-400:]!r}")
    if "Traceback" in out + err:
        problems.append("a traceback")
    defaults = {"reproduce": ("out",), "figures": ("figures",)}.get(argv[0] if argv else "", ())
    after = listing(cwd)
    new = [k for k in after if k not in before and not _announced(k, argv, out + err, defaults)]
    if new:
        problems.append(f"files it did not announce: {new[:3]}")
    lost = [k for k, v in before.items() if after.get(k) != v and os.path.normpath(k) not in
            {os.path.normpath(a) for a in argv if a}]
    if lost:
        problems.append(f"the user's files changed or removed: {lost[:3]}")
    kind = argv[0] if argv and argv[0] in COMMANDS else "(no command)"
    return Trial("fuzzed argv", case + (f" [{stopped}]" if stopped else ""), OTHER if problems else outcome, seconds,
                 "; ".join(problems), kind)


def fuzz_argv(work: Workdir, n: int, seed: int, budget: float = 8.0) -> list[Trial]:
    """``n`` command lines drawn by hypothesis, spread over every sub-command (and none), each run once."""
    fixtures = _fixtures(work)
    commands = [*COMMANDS, None]
    trials: list[Trial] = []
    for k, command in enumerate(commands):
        quota = n // len(commands) + (1 if k < n % len(commands) else 0)
        if quota:
            trials += _argv_examples(work, fixtures, command, quota, seed * 1000 + k, budget)
    return trials


def _argv_examples(work: Workdir, fixtures: Path, command: str | None, quota: int, seed: int,
                   budget: float) -> list[Trial]:
    """``quota`` runs of ``command`` (None: no sub-command) with argv drawn by hypothesis (generation only)."""
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hypothesis_seed
    from hypothesis import strategies as st

    parser = _sub_parser(command) if command else None
    trials: list[Trial] = []

    @st.composite
    def drawn(draw):
        if command is None:
            return draw(st.lists(st.sampled_from(EXTRAS + TEXTS[:6] + ["bogus", "Extract"]), max_size=3))
        return _draw_args(draw, st, parser, [command])

    @hypothesis_seed(seed)
    @settings(max_examples=quota, database=None, deadline=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(drawn())
    def run(argv):
        if len(trials) < quota:
            trials.append(argv_trial(work, fixtures, argv, budget))

    run()
    return trials


# ------------------------------------------------------------------ 6. the model cache
#: How an entry of the cache is damaged: name -> what is done to (model file, sidecar, another run's entry).
CACHE_DAMAGE = ("truncated model", "bit-flipped model", "another run's model", "garbage bytes", "empty model",
                "no sidecar", "damaged sidecar", "another run's sidecar", "model missing")


def _damage(rng, kind: str, path: Path, sidecar: Path, other: tuple[Path, Path]) -> str:
    """Damage the entry ``(path, sidecar)`` as ``kind`` says; returns the SHA-256 of the damaged model bytes."""
    data = path.read_bytes()
    if kind == "truncated model":
        path.write_bytes(data[:int(rng.integers(0, len(data)))])
    elif kind == "bit-flipped model":
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            b[int(rng.integers(len(b)))] ^= 1 << int(rng.integers(8))
        path.write_bytes(bytes(b))
    elif kind == "another run's model":
        shutil.copyfile(other[0], path)
    elif kind == "garbage bytes":
        path.write_bytes(rng.bytes(int(rng.integers(1, 5000))))
    elif kind == "empty model":
        path.write_bytes(b"")
    elif kind == "no sidecar":
        sidecar.unlink()
    elif kind == "damaged sidecar":
        text = sidecar.read_text()
        sidecar.write_text(text[:int(rng.integers(0, len(text)))])
    elif kind == "another run's sidecar":
        shutil.copyfile(other[1], sidecar)
    elif kind == "model missing":
        path.unlink()
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() and "model" in kind else ""


def cache_trial(work: Workdir, rng: np.random.Generator, kind: str, clean: TransitionModel,
                other: tuple[Path, Path]) -> Trial:
    """A damaged entry is reported in one line, never loaded, extracted again; the next call is a hit."""
    from unittest import mock

    import models.cache
    from models.cache import cached_extract
    from tests.helpers.toy_system import Walker

    folder, _ = work.fresh("cache")
    first = cached_extract(Walker(size=4), samples=2, seed=1, cache_dir=folder, workers=1)
    damaged = _damage(rng, kind, first.path, first.path.with_suffix(".json"), other)
    loaded: list[str] = []

    def spy(p):
        loaded.append(hashlib.sha256(Path(p).read_bytes()).hexdigest())
        return load_model(p)

    lines: list[str] = []
    t0 = time.monotonic()
    with mock.patch.object(models.cache, "load_model", spy):
        again = cached_extract(Walker(size=4), samples=2, seed=1, cache_dir=folder, workers=1, log=lines.append)
    seconds = time.monotonic() - t0
    problems = []
    if len(lines) != 1 or "not used" not in lines[0] or str(first.path) not in lines[0]:
        problems.append(f"reported as {lines!r}")
    if again.hit or damaged in loaded:
        problems.append("the damaged entry was loaded as a model")
    if not models_equal(again.model, clean, ignore_meta=("run",)):
        problems.append("the model extracted again differs")
    lines.clear()
    third = cached_extract(Walker(size=4), samples=2, seed=1, cache_dir=folder, workers=1, log=lines.append)
    if not third.hit or lines:
        problems.append(f"the entry was not repaired (hit {third.hit}, {lines})")
    return _verdict("cache", kind, problems, seconds, kind=kind)


def cache(work: Workdir, n: int, seed: int) -> list[Trial]:
    from models.cache import cached_extract
    from tests.helpers.toy_system import Walker

    folder, _ = work.fresh("cache-other")
    other = cached_extract(Walker(size=4), samples=2, seed=2, cache_dir=folder, workers=1)
    clean_dir, _ = work.fresh("cache-clean")
    clean = cached_extract(Walker(size=4), samples=2, seed=1, cache_dir=clean_dir, workers=1).model
    kinds = plan(list(CACHE_DAMAGE), n, np.random.default_rng([seed, 6]))
    return [cache_trial(work, np.random.default_rng([seed, 6, k]), kind, clean, (other.path,
                        other.path.with_suffix(".json"))) for k, kind in enumerate(kinds)]


# ------------------------------------------------------------------ 7. concurrent readers
def _writer(path: str, blobs: tuple[TransitionModel, TransitionModel], until: float) -> None:
    from models.io import save_model

    k = 0
    while time.time() < until:
        save_model(blobs[k % 2], path)
        k += 1


def _reader(path: str, digests: tuple[str, str], until: float, queue) -> None:
    from models.io import model_bytes

    seen, worst, problems = Counter(), 0.0, []
    while time.time() < until:
        t0 = time.perf_counter()
        try:
            d = hashlib.sha256(model_bytes(load_model(path))).hexdigest()
            seen["old" if d == digests[0] else "new" if d == digests[1] else "neither"] += 1
        except Exception as exc:  # noqa: BLE001 - any error is a torn read: a bug
            problems.append(f"{type(exc).__name__}: {str(exc)[:150]}")
        worst = max(worst, time.perf_counter() - t0)
    queue.put((dict(seen), worst, problems[:5], len(problems)))


def concurrent_readers(work: Workdir, seconds: float, readers: int = 4) -> list[Trial]:
    """One writer saves two models in turn to one path, ``readers`` processes load it: every load one of the two."""
    import multiprocessing
    from concurrent.futures import ThreadPoolExecutor

    from models.extract import extract
    from models.io import model_bytes
    from tests.helpers.toy_system import Walker

    with ThreadPoolExecutor(1) as pool:
        a = extract(Walker(size=5), samples=2, seed=1, executor=pool, workers=1, progress=False)
        b = extract(Walker(size=7), samples=3, seed=2, executor=pool, workers=1, progress=False)
    folder, _ = work.fresh("readers")
    path = str(folder / "shared.npz")
    a.save(path)
    digests = (hashlib.sha256(model_bytes(a)).hexdigest(), hashlib.sha256(model_bytes(b)).hexdigest())
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    until = time.time() + seconds
    procs = [ctx.Process(target=_writer, args=(path, (b, a), until))]
    procs += [ctx.Process(target=_reader, args=(path, digests, until, queue)) for _ in range(readers)]
    for p in procs:
        p.start()
    results = [queue.get(timeout=seconds + 60) for _ in range(readers)]
    for p in procs:
        p.join(timeout=30)
    trials = []
    for k, (seen, worst, problems, n_bad) in enumerate(results):
        kind = f"reader {k + 1}"
        case = f"{kind}: {seen.get('old', 0)} loads of one model, {seen.get('new', 0)} of the other"
        mine = [Trial("concurrent readers", case, AS_CLEAN, 0.0, kind=kind)
                for _ in range(seen.get("old", 0) + seen.get("new", 0))]
        mine += [Trial("concurrent readers", case, OTHER, 0.0, "a model that is neither", kind)
                 for _ in range(seen.get("neither", 0))]
        mine += [Trial("concurrent readers", case, OTHER, 0.0, problems[min(i, len(problems) - 1)], kind)
                 for i in range(n_bad)]
        if mine:
            mine[0].seconds = worst  # the slowest load of this reader (each trial is one load)
        trials += mine
    return trials


# ------------------------------------------------------------------ the campaign and its report
@dataclass(frozen=True)
class Sizes:
    """How many trials of each class (the campaign's defaults; :data:`QUICK` is CI's)."""

    kills: int = 54
    signals: int = 24
    disk_extract: int = 16
    disk_export: int = 12
    disk_reproduce: int = 8
    files: int = 6000
    argv: int = 390
    argv_budget_s: float = 8.0
    cache: int = 27
    readers_s: float = 20.0
    executors: tuple[str, ...] = tuple(EXECUTORS)

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


#: CI's campaign (tests/test_fault_campaign.py): a minute on 2 cores; the process pool only (Dask is in the campaign).
QUICK = Sizes(kills=5, signals=2, disk_extract=2, disk_export=1, disk_reproduce=0, files=300, argv=13,
              argv_budget_s=4.0, cache=4, readers_s=2.0, executors=("pool",))


def run_class(name: str, work: Workdir, refs: References, sizes: Sizes, seed: int) -> list[Trial]:
    """The trials of one fault class."""
    if name == "kills":
        return kills(work, refs, sizes.kills, seed, sizes.executors)
    if name == "full disk":
        return full_disk(work, refs, sizes.disk_extract, sizes.disk_export, sizes.disk_reproduce, seed)
    if name == "signals":
        return signals(work, refs, sizes.signals, seed, sizes.executors)
    if name == "fuzzed files":
        return fuzz_files(work, sizes.files, seed)
    if name == "fuzzed argv":
        return fuzz_argv(work, sizes.argv, seed, sizes.argv_budget_s)
    if name == "cache":
        return cache(work, sizes.cache, seed)
    if name == "concurrent readers":
        return concurrent_readers(work, sizes.readers_s)
    raise ValueError(f"unknown fault class {name!r}; the classes: {', '.join(CLASSES)}")


def _counts(trials: list[Trial]) -> dict:
    c = Counter(t.outcome for t in trials)
    return {"trials": len(trials), AS_CLEAN: c[AS_CLEAN], CLEAN_ERROR: c[CLEAN_ERROR], OTHER: c[OTHER],
            "worst_s": max((t.seconds for t in trials), default=None)}


def _row(label: str, trials: list[Trial]) -> list:
    c = _counts(trials)
    worst = "-" if c["worst_s"] is None else f"{c['worst_s']:.2f}"
    return [label, c["trials"], c[AS_CLEAN], c[CLEAN_ERROR], c[OTHER], worst]


COLUMNS = ["trials", "as a clean run", "clean error", "anything else", "worst time to recover (s)"]
#: What "as a clean run" and "time to recover" mean in each class (the report's notes).
MEANING = {
    "kills": ("the resumed run (or the run itself, after a worker's death) gives the identical model; no orphan, "
              "no stray file", "from the kill to the end of the run that gives the identical model"),
    "full disk": ("one error line naming the file and 'File too large', no partial file, the earlier shards sound; "
                  "the same command without the limit gives the clean run's result", "from the error to the end "
                  "of the run without the limit"),
    "signals": ("stopped within 2 s, exit 143 / 130, one line with the resume command, the user's files and the "
                "finished shards kept; that command gives the identical model", "from the signal to the end of "
                "the resumed run"),
    "fuzzed files": ("a load either returns a model (validated, it saves and loads back equal) or raises "
                     "ModelFileError / ModelError naming the file, within 2 s and 200 MB", "the load itself"),
    "fuzzed argv": ("exit 0, or one 'stmplan: error:' line (a long valid run: stopped by SIGTERM at the budget, in "
                    "one line); no traceback, no file it did not announce, no file of the user's changed",
                    "the whole run"),
    "cache": ("reported in one line, never loaded, extracted again (the identical model); the next call is a hit",
              "the call that extracts again"),
    "concurrent readers": ("every load is one of the two complete models", "the slowest load"),
}


def report(results: dict[str, list[Trial]], sizes: Sizes, seed: int, argv: list[str], quick: bool,
           result_dir: str | None) -> Result:
    """The results JSON: the table of fault classes, a table per class, a target per class."""
    r = Result("bench_faults", "benchmarks/bench_faults.py", argv,
               {**sizes.to_json(), "seed": seed, "quick": quick,
                "bounds": {"load_s": MAX_LOAD_S, "load_mb": MAX_LOAD_MB, "stop_s": MAX_STOP_S, "orphans_s": ORPHAN_WAIT_S},
                "memory": "tracemalloc peak of each load, in this process (numpy's arrays included)"},
               provisional=quick)
    rows = [_row(name, results[name]) for name in CLASSES if name in results]
    r.table("Fault classes: every trial, its outcome and the worst time to recover", ["fault class", *COLUMNS], rows,
            note="As a clean run: " + "; ".join(f"**{k}** {v[0]}" for k, v in MEANING.items() if k in results) + ".")
    for name in CLASSES:
        trials = results.get(name)
        if not trials:
            continue
        kinds = sorted({t.kind for t in trials})
        detail = [_row(k, [t for t in trials if t.kind == k]) for k in kinds]
        extra = ""
        if name == "fuzzed files":
            for row, k in zip(detail, kinds):
                row.append(f"{max(t.peak_mb for t in trials if t.kind == k):.1f}")
            extra = " The last column: the largest peak allocation of one load (MB)."
        r.table(f"{name}: by case", [name, *COLUMNS] + (["largest peak (MB)"] if name == "fuzzed files" else []),
                detail, note=f"Time to recover: {MEANING[name][1]}.{extra}")
        c = _counts(trials)
        r.target(f"{name}: trials that end as a clean run or with a clean error",
                 round(100.0 * (c["trials"] - c[OTHER]) / c["trials"], 2) if c["trials"] else None, ">=", 100.0,
                 unit="%", note=f"{c['trials']} trials")
    if "kills" in results:
        r.target("kills: trials", len(results["kills"]), ">=", 50)
    if "fuzzed files" in results:
        r.target("fuzzed files: mutated files loaded", len(results["fuzzed files"]), ">=", 5000)
    r.note("The worst time to recover is a wall time measured on a shared machine (2 cores, other work running); "
           "the counts and outcomes do not depend on it.")
    r.figures = {
        "classes": {name: _counts(ts) for name, ts in results.items()},
        "not_clean": [t.to_json() for ts in results.values() for t in ts if t.outcome == OTHER],
        "trials": {name: [t.to_json() for t in ts] for name, ts in results.items()
                   if name in ("kills", "full disk", "signals", "cache")},
        "by_case": {name: {k: _counts([t for t in ts if t.kind == k]) for k in sorted({t.kind for t in ts})}
                    for name, ts in results.items()},
    }
    if result_dir is not None:
        r.write(result_dir)
    return r


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI's size (tests/test_fault_campaign.py)")
    ap.add_argument("--only", nargs="+", choices=CLASSES, metavar="CLASS", help=f"some classes: {', '.join(CLASSES)}")
    ap.add_argument("--seed", type=int, default=0, help="seed of every trial (default 0)")
    for field, default in Sizes().to_json().items():
        if field != "executors":
            ap.add_argument(f"--{field.replace('_', '-')}", type=type(default), default=None,
                            help=f"trials (seconds for *_s) of that class (default {default})")
    ap.add_argument("--workdir", default=None, help="where trials run (default a temporary folder, removed after)")
    add_result_options(ap)
    args = ap.parse_args(argv)
    base = QUICK if args.quick else Sizes()
    sizes = Sizes(**{f: (getattr(args, f) if getattr(args, f, None) is not None else v)
                     for f, v in base.__dict__.items()})
    root = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="stmplan-faults-"))
    work = Workdir(root)
    refs = References(work)
    results: dict[str, list[Trial]] = {}
    try:
        for name in args.only or CLASSES:
            t0 = time.monotonic()
            results[name] = run_class(name, work, refs, sizes, args.seed)
            c = _counts(results[name])
            print(f"{name}: {c['trials']} trials, {c[AS_CLEAN]} as a clean run, {c[CLEAN_ERROR]} clean errors, "
                  f"{c[OTHER]} other ({time.monotonic() - t0:.0f} s)", flush=True)
            for t in results[name]:
                if t.outcome == OTHER:
                    print(f"  NOT CLEAN: {t.case}: {t.detail}", flush=True)
    finally:
        if not args.workdir:
            shutil.rmtree(root, ignore_errors=True)
    r = report(results, sizes, args.seed, argv, args.quick, args.result_dir)
    t = r.tables[0]
    print("| " + " | ".join(t["columns"]) + " |\n|" + "---|" * len(t["columns"]))
    print("\n".join("| " + " | ".join(row) + " |" for row in t["rows"]))
    return 0 if all(_counts(ts)[OTHER] == 0 for ts in results.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
