"""Discounted solves against mdpsolver (PyPI, a C++ modified policy iteration) on random discounted models.

**Models:** ``random_discounted(n, m, k, alpha, seed)``: ``n`` states, ``m`` actions, every row ``k`` successors
drawn uniformly (duplicates merged), probabilities ``w / sum w`` with integer ``w`` in 1..4, costs uniform in
[0, 1), one scalar discount ``alpha`` (``TransitionModel.discount``), no terminal state (a pure discounted
problem: mdpsolver has no goal states). The same model, built once, goes to both sides.

**Ours:** ``models.solvers.solve(model)`` (``method="auto"``: modified policy iteration on the discounted
rows, exact end, residual <= ``--tol``), everything from the ``TransitionModel`` on included; numba's kernels
compiled or loaded once before any timing. One thread.

**mdpsolver:** ``model.mdp(discount=alpha, rewards=-cost, tranMatProbs=..., tranMatColumns=...)`` built once
(not timed: it is the model's construction, as ours), then ``model.solve(algorithm="mpi",
tolerance=--tol)`` timed, with its ``parallel=True`` default (its threads use both cores) and with
``parallel=False`` (``--parallel-only`` skips that); the target takes the faster of the two. Its values are
rewards: ``J = -value``.

**Timing:** best of ``--repeats`` (default 3) wall-clock calls on each side, the same number on both, in one
process, every call from a cold start: ours is a pure function; mdpsolver's model is built afresh (untimed)
before each call, because a second ``solve()`` of one mdpsolver model starts from the values of the first. **Agreement:** ``max |J_ours - J_mdpsolver| / (1 + |J|)`` and the Bellman residual of mdpsolver's
``J`` on the model (``models.solvers.bellman_residual``), so that a fast but inexact answer shows.

**Target:** at 1e6 states, our time within 2x of mdpsolver's (its faster mode), or
faster: ``ours / mdpsolver <= 2`` for every ``alpha`` (verdict computed, "not measured" without a 1e6 run).

Writes ``benchmarks/results/bench_discount.json`` through ``benchmarks/_results.py`` when that module is
there, else the same fields (command, settings, machine, figures, targets with computed verdicts) as plain
JSON. Needs ``pip install mdpsolver`` (the ``bench`` extra).

Usage::

    python benchmarks/bench_discount.py                      # 1e4, 1e5, 1e6 states; alpha 0.9 and 0.99
    python benchmarks/bench_discount.py --quick              # 1e3, 1e4: checks the script, not a result
    python benchmarks/bench_discount.py --sizes 1000000 --alphas 0.999 --parallel-only
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import operator
import os
import platform
import shlex
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

from models.solvers import ModifiedPolicyIterationOptions, bellman_residual, solve  # noqa: E402
from models.transition import TransitionModel  # noqa: E402

RESULTS_DIR = Path(__file__).resolve().parent / "results"
TARGET_RATIO = 2.0
TARGET_STATES = 1_000_000

try:  # the shared results writer, when it exists
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _results import Result as _SharedResult  # noqa: E402
except ImportError:  # pragma: no cover - depends on the tree
    _SharedResult = None


def random_discounted(n: int, m: int, k: int, alpha: float, seed: int) -> TransitionModel:
    """The random discounted model of the module docstring (vectorised: 1e6 states in a few seconds)."""
    rng = np.random.default_rng(seed)
    rows = n * m
    cols = rng.integers(0, n, size=(rows, k))
    w = rng.integers(1, 5, size=(rows, k)).astype(float)
    w /= w.sum(axis=1, keepdims=True)
    P = sp.csr_matrix((w.ravel(), (np.repeat(np.arange(rows), k), cols.ravel())), shape=(rows, n))
    P.sum_duplicates()
    cost = rng.random((n, m))
    return TransitionModel.from_arrays(P, cost, np.zeros(n, dtype=bool), discount=alpha,
                                       meta={"builder": "benchmarks.bench_discount.random_discounted", "seed": seed,
                                             "successors": k})


def mdpsolver_inputs(model: TransitionModel) -> dict:
    """mdpsolver's nested lists: ``rewards[s][a]``, ``tranMatProbs[s][a]``, ``tranMatColumns[s][a]``."""
    n, m = model.n_states, model.n_actions
    P = model.P
    splits = P.indptr[1:-1]
    probs = np.split(P.data, splits)
    cols = np.split(P.indices.astype(np.int64), splits)
    return {"rewards": (-np.asarray(model.cost)).tolist(),
            "tranMatProbs": [[probs[i * m + u].tolist() for u in range(m)] for i in range(n)],
            "tranMatColumns": [[cols[i * m + u].tolist() for u in range(m)] for i in range(n)]}


def best_of(f, repeats: int):
    """``(best seconds, last result)`` of ``repeats`` calls."""
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t0)
    return best, out


def run_case(n: int, alpha: float, args) -> dict:
    """One model: both sides timed, J compared."""
    t0 = time.perf_counter()
    model = random_discounted(n, args.actions, args.successors, alpha, args.seed)
    build_s = time.perf_counter() - t0
    opts = ModifiedPolicyIterationOptions(tol=args.tol)
    ours_s, ours = best_of(lambda: solve(model, options=opts), args.repeats)
    row = {"n_states": n, "alpha": alpha, "nnz": int(model.P.nnz), "build_s": build_s, "ours_s": ours_s,
           "ours_rounds": int(ours.stats.iterations), "ours_residual": float(ours.stats.residual),
           "ours_converged": bool(ours.stats.converged)}
    if args.no_mdpsolver:
        return row
    import mdpsolver

    t0 = time.perf_counter()
    inputs = mdpsolver_inputs(model)
    row["mdpsolver_inputs_s"] = time.perf_counter() - t0
    for mode, parallel in (("parallel", True),) if args.parallel_only else (("parallel", True), ("serial", False)):
        secs, value, peer = math.inf, None, None
        for _ in range(args.repeats):
            # A fresh model every call: a second solve() of the same mdpsolver model starts from the first's
            # values (measured: 1 iteration instead of 5), which would time a warm start.
            t0 = time.perf_counter()
            peer = mdpsolver.model()
            peer.mdp(discount=alpha, **inputs)
            row["mdpsolver_setup_s"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            peer.solve(algorithm="mpi", tolerance=args.tol, verbose=False, parallel=parallel)
            secs = min(secs, time.perf_counter() - t0)
            value = np.asarray(peer.getValueVector(), dtype=float)
        J = -value
        row[f"mdpsolver_{mode}_s"] = secs
        row[f"ratio_{mode}"] = ours_s / secs  # ours / theirs: <= 1 means we are faster
        row[f"agreement_{mode}"] = float(np.max(np.abs(ours.J - J) / (1.0 + np.abs(ours.J))))
        row[f"mdpsolver_{mode}_residual"] = float(bellman_residual(model, J))
        row[f"policy_agreement_{mode}"] = float(np.mean(np.asarray(peer.getPolicy()) == ours.policy))
    row["mdpsolver_best_s"] = min(row[k] for k in ("mdpsolver_parallel_s", "mdpsolver_serial_s") if k in row)
    row["ratio_best"] = ours_s / row["mdpsolver_best_s"]
    return row


def _machine() -> dict:
    import importlib.metadata as md

    versions = {}
    for name in ("numpy", "scipy", "numba", "mdpsolver"):
        try:
            versions[name] = md.version(name)
        except md.PackageNotFoundError:
            versions[name] = "not installed"
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "packages": versions, "load_average": load}


_COMPARE = {"<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt}


class _PlainResult:
    """The fields of ``benchmarks/_results.Result`` this script uses, written as plain JSON (fallback)."""

    def __init__(self, name, script, argv, settings, *, provisional=False):
        self.name, self.provisional = name, bool(provisional)
        self.command = shlex.join(["python", script, *argv])
        self.settings, self.figures, self.targets, self.tables, self.notes = dict(settings), {}, [], [], []
        self._machine = _machine()

    def table(self, title, columns, rows, note=""):
        self.tables.append({"title": title, "columns": list(columns), "rows": [[str(c) for c in r] for r in rows],
                            "note": note})

    def target(self, name, value, comparison, threshold, *, unit="", note=""):
        ok = value is not None and not (isinstance(value, float) and math.isnan(value))
        verdict = ("met" if _COMPARE[comparison](float(value), float(threshold)) else "not met") if ok \
            else "not measured"
        self.targets.append({"name": name, "value": value, "comparison": comparison, "threshold": threshold,
                             "unit": unit, "verdict": verdict, "note": note})
        return verdict

    def note(self, text):
        self.notes.append(text)

    def write(self, folder=None):
        folder = RESULTS_DIR if folder is None else Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{self.name}.json"
        out = {"name": self.name, "command": self.command, "settings": self.settings, "provisional": self.provisional,
               "machine": self._machine, "figures": self.figures, "targets": self.targets, "tables": self.tables,
               "notes": self.notes}
        path.write_text(json.dumps(out, indent=1, allow_nan=False, default=float) + "\n", encoding="utf-8")
        print(f"wrote {path}", file=sys.stderr)
        return path


def _cell(x, fmt="{:.3g}"):
    return "-" if x is None else fmt.format(x)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--alphas", type=float, nargs="+", default=[0.9, 0.99])
    ap.add_argument("--actions", type=int, default=4)
    ap.add_argument("--successors", type=int, default=4, help="successors drawn per row (duplicates merged)")
    ap.add_argument("--repeats", type=int, default=3, help="best of this many calls, on both sides")
    ap.add_argument("--tol", type=float, default=1e-9, help="our residual bound and mdpsolver's tolerance")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--parallel-only", action="store_true", help="time mdpsolver with parallel=True only")
    ap.add_argument("--no-mdpsolver", action="store_true", help="our side only")
    ap.add_argument("--quick", action="store_true", help="sizes 1e3 and 1e4, one alpha: a check of the script")
    ap.add_argument("--result-dir", default=str(RESULTS_DIR))
    args = ap.parse_args(argv)
    if args.quick:
        args.sizes, args.alphas = [1000, 10_000], args.alphas[:1]
    if not args.no_mdpsolver and importlib.util.find_spec("mdpsolver") is None:
        print("bench_discount: mdpsolver is not installed: pip install -e '.[bench]', or run with --no-mdpsolver",
              file=sys.stderr)
        return 2
    settings = {k: getattr(args, k) for k in ("sizes", "alphas", "actions", "successors", "repeats", "tol", "seed",
                                               "parallel_only", "no_mdpsolver", "quick")}
    settings["timing"] = (f"best of {args.repeats} wall-clock calls per side in one process; model construction "
                          f"(ours and mdpsolver's mdp()) not timed; our numba kernels warmed first")
    make = _SharedResult if _SharedResult is not None else _PlainResult
    result = make("bench_discount", "benchmarks/bench_discount.py", argv, settings, provisional=args.quick)
    solve(random_discounted(50, args.actions, args.successors, 0.9, args.seed))  # compile / load the kernels
    rows = []
    for n in args.sizes:
        for alpha in args.alphas:
            row = run_case(n, alpha, args)
            rows.append(row)
            print(f"n={n} alpha={alpha}: ours {row['ours_s']:.4g} s ({row['ours_rounds']} rounds, residual "
                  f"{row['ours_residual']:.2g}); mdpsolver "
                  + ("skipped" if args.no_mdpsolver else f"{row['mdpsolver_best_s']:.4g} s (faster mode), "
                     f"ours/theirs {row['ratio_best']:.3g}, agreement {row['agreement_parallel']:.2g}"), flush=True)
    result.figures["cases"] = rows
    columns = ["states", "alpha", "nnz", "ours s", "mdpsolver parallel s", "mdpsolver serial s", "ours / mdpsolver",
               "J agreement", "mdpsolver residual"]
    result.table("Discounted solve: ours against mdpsolver (ratio: its faster mode)", columns,
                 [[r["n_states"], r["alpha"], r["nnz"], _cell(r["ours_s"]), _cell(r.get("mdpsolver_parallel_s")),
                   _cell(r.get("mdpsolver_serial_s")), _cell(r.get("ratio_best")),
                   _cell(r.get("agreement_parallel"), "{:.1e}"), _cell(r.get("mdpsolver_parallel_residual"), "{:.1e}")]
                  for r in rows])
    for alpha in args.alphas:
        at = [r for r in rows if r["n_states"] >= TARGET_STATES and r["alpha"] == alpha and "ratio_best" in r]
        value = max(r["ratio_best"] for r in at) if at else None
        result.target(f"discounted random models, alpha {alpha}, 1e6 states: ours / mdpsolver", value, "<=",
                      TARGET_RATIO, unit="x", note="within 2x of mdpsolver's faster mode, or faster")
    for r in rows:
        if "agreement_parallel" in r:
            result.target(f"J agreement with mdpsolver, n={r['n_states']} alpha={r['alpha']}",
                          r["agreement_parallel"], "<=", 1e-6)
    if args.quick:
        result.note("--quick: a check of the script on small models, not a benchmark result")
    for t in result.targets:
        print(f"target: {t['name']}: {t['value']} {t['comparison']} {t['threshold']} -> {t['verdict']}")
    result.write(args.result_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
