"""``bench_ssp.py --family startup``: what a fresh process pays, and what a fresh install pays once.

Every measurement runs in fresh Python processes (``sys.executable``, this checkout on ``PYTHONPATH``):

* ``stmplan --help`` and ``stmplan solve MODEL`` wall clock (best of ``--startup-runs`` processes), on a 2,025-state
  slip maze (the 2e3-state target), a 10,000-state one and the paper's 27-state maze;
* the first ``solve()`` in a process against a warm one (the second and third call of the same process), on
  models of about 1e4 states: a 10,000-state slip maze, coin2 K=64 (8,208 states, Storm's shipped MDP) and the
  discounted pendulum vertex model (2,550 states), numba's caches warm on disk (a run before the timed ones fills
  them); the extra cost is the first call minus the faster warm one, the median over ``--startup-runs`` processes;
* the one-time compilation of a fresh install: the engine's whole workload (every path of ``solve``: the one-call
  path of tiny models, its deterministic twin, modified policy iteration with and without components, discounted,
  sound, the compiled pass of large deterministic models) and the other compiled kernels of the project (Q-learning
  with and without control sets, the reducer's row comparison), in a process whose numba cache is an empty
  temporary directory (``NUMBA_CACHE_DIR``); then the same workload again with that cache warm.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The engine's workload (every compiled path), then the project's other kernels; prints the seconds of each part.
WORKLOAD = r"""
import json, sys, time
import numpy as np
t0 = time.perf_counter()
from models.maze import grid_maze, paper_maze
from models.solvers import ModifiedPolicyIterationOptions as O, solve
slip = grid_maze((40, 40), slip=0.2)
solve(grid_maze((4, 4), slip=0.2)); solve(grid_maze((4, 4), slip=0.2).with_discount(0.9)); solve(paper_maze())
solve(slip, "modified_policy_iteration"); solve(slip, options=O(components="always"))
solve(slip, options=O(linear="lu")); solve(slip.with_discount(0.9), "modified_policy_iteration")
solve(slip, options=O(sound=True)); solve(slip.with_discount(0.9), options=O(sound=True))
solve(grid_maze((8, 8, 8), slip=0.2), "modified_policy_iteration")  # rows wider than four entries
solve(grid_maze((250, 250)))  # the compiled pass of large deterministic models
t1 = time.perf_counter()
from planner.learning.qlearning import QLearningOptions, q_learning
from reduction._kernels import positional_mismatch
import scipy.sparse as sp
from models.transition import TransitionModel
q_learning(paper_maze(), QLearningOptions(max_episodes=20), seed=0)
m0 = grid_maze((4, 4), slip=0.2)  # and a model with control sets (disabled actions)
en = np.ones((m0.n_states, m0.n_actions), bool)
en[~m0.terminal, 0] = False
masked = TransitionModel.from_arrays(sp.diags(en.ravel().astype(float)) @ m0.P, np.where(en, m0.cost, 0.0),
                                     m0.terminal, enabled=en)
q_learning(masked, QLearningOptions(max_episodes=20), seed=0)
P = paper_maze().P
positional_mismatch(P.indptr, P.indices, P.data, np.zeros(27, dtype=np.int64), np.arange(P.shape[0]))
t2 = time.perf_counter()
print(json.dumps({"engine_s": t1 - t0, "others_s": t2 - t1}))
"""

#: First solve against warm ones in one process (the model file is argv[1]).
FIRST_CALL = r"""
import json, sys, time
t0 = time.perf_counter()
from models.io import load_model
from models.solvers import solve
t1 = time.perf_counter()
m = load_model(sys.argv[1])
t2 = time.perf_counter()
times = []
for _ in range(3):
    t = time.perf_counter(); r = solve(m); times.append(time.perf_counter() - t)
print(json.dumps({"imports_s": t1 - t0, "load_s": t2 - t1, "calls_s": times, "method": r.method,
                  "numba": "numba" in sys.modules, "n_states": m.n_states}))
"""


def _env(**extra) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.update(extra)
    return env


def _python(code: str, *args: str, env: dict | None = None) -> dict:
    out = subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, env=env or _env(), capture_output=True,
                         text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def wall(cmd: list[str], runs: int) -> float:
    """Best wall clock of ``runs`` fresh processes of ``cmd``."""
    best = float("inf")
    for _ in range(runs):
        t = time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, check=True)
        best = min(best, time.perf_counter() - t)
    return best


def models(folder: Path) -> dict[str, Path]:
    """The model files: slip mazes of 2,025 and 10,000 states, the paper maze, coin2 K=64, the pendulum."""
    from models.io import save_model
    from models.maze import grid_maze, paper_maze

    out = {"slip maze 45 x 45": grid_maze((45, 45), slip=0.2, seed=0),
           "slip maze 100 x 100": grid_maze((100, 100), slip=0.2, seed=0), "paper maze": paper_maze()}
    try:
        from _ssp_prism import example

        from models.prism import build_storm_model, from_storm

        program, smodel = build_storm_model(example("coin2.nm"), constants="K=64")
        out["coin2 K=64"] = from_storm(program, smodel, goal="finished", reward="steps", source="coin2.nm",
                                       constants="K=64")
    except Exception as exc:  # noqa: BLE001 - the optional extra (stormpy) may be missing
        print(f"# coin2 left out: {exc}", file=sys.stderr)
    try:
        from models.drake.examples import Pendulum, pendulum_config
        from models.extract import extract

        out["pendulum 50 x 51 (discounted)"] = extract(Pendulum(pendulum_config()), workers=1, progress=False)
    except Exception as exc:  # noqa: BLE001 - the optional extra (pydrake) may be missing
        print(f"# pendulum left out: {exc}", file=sys.stderr)
    paths = {}
    for name, m in out.items():
        paths[name] = folder / (name.split(" (")[0].replace(" ", "_").replace("=", "") + ".npz")
        save_model(m, paths[name])
    return paths


def first_calls(paths: dict[str, Path], runs: int) -> list[dict]:
    rows = []
    for name, path in paths.items():
        if name == "paper maze" or name == "slip maze 45 x 45":
            continue
        _python(FIRST_CALL, str(path))  # caches warm on disk
        samples = [_python(FIRST_CALL, str(path)) for _ in range(runs)]
        extra = [s["calls_s"][0] - min(s["calls_s"][1:]) for s in samples]
        rows.append({"model": name, "n_states": samples[0]["n_states"], "method": samples[0]["method"],
                     "numba_loaded": samples[0]["numba"], "first_s": statistics.median(s["calls_s"][0] for s in samples),
                     "warm_s": statistics.median(min(s["calls_s"][1:]) for s in samples),
                     "extra_s": statistics.median(extra), "imports_s": statistics.median(s["imports_s"] for s in samples)})
    return rows


def compile_once() -> dict:
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        t = time.perf_counter()
        cold = _python(WORKLOAD, env=_env(NUMBA_CACHE_DIR=cache))
        cold["wall_s"] = time.perf_counter() - t
        t = time.perf_counter()
        warm = _python(WORKLOAD, env=_env(NUMBA_CACHE_DIR=cache))
        warm["wall_s"] = time.perf_counter() - t
    return {"cold": cold, "warm": warm}


def startup_result(args, argv, result_cls):
    """The family's Result (see the module docstring)."""
    runs = args.startup_runs
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp:
        paths = models(Path(tmp))
        cli = [sys.executable, "-m", "planner.cli"]
        help_s = wall([*cli, "--help"], runs)
        solve_s = {name: wall([*cli, "solve", str(paths[name])], runs)
                   for name in ("slip maze 45 x 45", "slip maze 100 x 100", "paper maze")}
        first = first_calls(paths, runs)
    once = compile_once()
    r = result_cls(args.result_name or "bench_ssp_startup", "benchmarks/bench_ssp.py", argv,
                   {"family": "startup", "runs": runs,
                    "timing": f"wall clock of fresh processes (best of {runs} for the commands; the median over {runs} "
                              "processes for first against warm calls)"}, provisional=args.quick)
    r.table("The command line in a fresh process (wall clock, best of the runs)", ["command", "seconds"],
            [["stmplan --help", f"{help_s:.3f}"], *[[f"stmplan solve ({k})", f"{v:.3f}"] for k, v in solve_s.items()]])
    r.table("The first solve() in a process against a warm one (caches warm on disk)",
            ["model", "states", "method", "numba loaded", "first [s]", "warm [s]", "first - warm [s]", "imports [s]"],
            [[x["model"], f"{x['n_states']:,}", x["method"], x["numba_loaded"], f"{x['first_s']:.4f}",
              f"{x['warm_s']:.4f}", f"{x['extra_s']:.4f}", f"{x['imports_s']:.3f}"] for x in first])
    r.table("One-time compilation (empty numba cache) and the same workload with the cache warm",
            ["part", "cold [s]", "warm [s]"],
            [["engine (every path of solve)", f"{once['cold']['engine_s']:.2f}", f"{once['warm']['engine_s']:.2f}"],
             ["Q-learning and the reducer's kernels", f"{once['cold']['others_s']:.2f}",
              f"{once['warm']['others_s']:.2f}"],
             ["whole process (wall)", f"{once['cold']['wall_s']:.2f}", f"{once['warm']['wall_s']:.2f}"]])
    r.figures = {"help_s": help_s, "solve_s": solve_s, "first_calls": first, "compile": once}
    r.target("stmplan --help (wall, fresh process)", help_s, "<=", 0.25, unit="s")
    r.target("stmplan solve on a 2e3-state model (slip maze 45 x 45, wall, fresh process)",
             solve_s["slip maze 45 x 45"], "<=", 0.5, unit="s")
    for x in first:
        if 5_000 <= x["n_states"] <= 20_000:
            r.target(f"first solve() pays at most 50 ms more than a warm one ({x['model']}, {x['n_states']:,} states)",
                     x["extra_s"], "<=", 0.05, unit="s")
    r.target("one-time compilation of every kernel (engine and the others)",
             once["cold"]["engine_s"] + once["cold"]["others_s"], "<=", 10.0, unit="s")
    r.note(r.settings["timing"] + ".")
    return r
