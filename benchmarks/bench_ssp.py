"""Exact SSP solve time against the number of states, side by side with Storm, mdptoolbox, networkx, scipy.

Test beds: 2-D braided grid mazes (``models.maze.grid_maze``, wall density 0.3, seed 0), deterministic and
with each slip of ``--slips`` (default 0.1 0.2 0.3; above 1e5 states only those in ``--large-slips``,
default 0.2). For each size and kind:

* ``stmplan solve``   -- ``models.solvers.solve(model)``: graph search for deterministic mazes, modified
  policy iteration (compiled sweeps, exact end) for slip mazes; everything from the ``TransitionModel`` on
  included (the numba kernels are compiled or loaded from their cache once, before any timing);
* ``stmplan solve sound`` -- the same with ``ModifiedPolicyIterationOptions(sound=True)``: certified
  ``lower <= J* <= upper``, the relative gap ``max (upper - lower) / (1 + J)`` in the note;
* ``stmplan policy_iteration`` -- the previous default (SuperLU per evaluation), up to ``--pi-max`` states;
* ``scipy dijkstra``  -- ``scipy.sparse.csgraph.dijkstra`` alone (multi-source, ``min_only``) on a
  prebuilt reversed CSR graph; building that graph is shown apart;
* ``networkx``        -- ``networkx.multi_source_dijkstra_path_length`` on a prebuilt reversed ``DiGraph``;
* ``storm``           -- stormpy's sparse engine, ``Rmin=? [F "goal"]``, every ``MinMaxMethod`` Storm offers
  for the query in floating point: value iteration, topological value iteration, policy iteration (the one
  the tests use as an oracle), and the sound ones - optimistic value iteration, interval iteration, sound
  value iteration - at Storm's default precision (1e-6 relative), plus Storm's default environment; linear
  programming only up to ``--storm-lp-max`` states (154 s at 1e4 states here); rational search is left out
  (it refuses double precision). Model building (``SparseMatrixBuilder``, labels, rewards) shown apart.
  Each method runs in a forked process of its own that shares the built model; one still running after
  ``--storm-timeout`` seconds is stopped (its row reads ``> T s``) and not run on the larger mazes of that slip,
  seed and wall density. When every method was stopped on a maze, the ratio is the timeout over ours, a lower
  bound ("at least"): it shows a target met when it reaches it, and otherwise measures nothing;
* ``mdptoolbox``      -- ``hiive.mdptoolbox.mdp.ValueIteration`` (gamma = 1, reward = -cost, epsilon 1e-6,
  span stopping rule), only up to ``--mdptoolbox-max`` states.

Timing: wall clock (``time.perf_counter``) of the solve call alone, the best of ``--repeat`` calls (of
``--large-repeat`` above 1e5 states) - the same count for ours and for every Storm method. Every row
reports the max error ``max |J - J_ref|`` against the reference (our graph solve for deterministic mazes;
for slip mazes our policy iteration where it runs, else our solve) and the Bellman residual of the
returned ``J``. "Storm best / ours" on our rows is the fastest of Storm's methods divided by our time (the
sound row: the fastest of Storm's sound methods; the deterministic row: scipy's Dijkstra alone). "peak mem"
is the largest resident-set growth during our solve over the model's own arrays (P, cost, terminal).

``--random``: 40 random SSPs drawn by the test suite's generator (``tests.helpers.random_ssp``) over the
parameter ranges of its Storm-oracle tests (``tests/models/test_storm_oracle.py::params``: 2-8 states, 1-3
actions, 1-2 terminal states, integer or float costs, zero-cost rate 0 or 0.3, stochastic rows), from a
fixed seed - not the suite's own draws, which hypothesis makes anew each run. Per model, ``solve(model)``
against every Storm method's solve call (``stormpy.model_checking`` on the MDP, environment and property
built apart), each the best of ``--random-repeat`` calls (200), the ratio Storm best / ours and the worst
ratio.

Writes ``benchmarks/results/bench_ssp.json`` (``--random``: ``bench_ssp_random.json``; ``--result-name`` to choose) for
``benchmarks/report.py``, and prints the tables.

Usage::

    python benchmarks/bench_ssp.py --sizes 100000 1000000          # the 1e5 / 1e6 targets
    python benchmarks/bench_ssp.py --sizes 1000000 --slip-max 100000 --no-storm --networkx-max 0 \\
        --result-name bench_ssp_deterministic                            # the deterministic path against Dijkstra
    python benchmarks/bench_ssp.py --random                        # tiny random SSPs
    python benchmarks/bench_ssp.py --quick                         # 1e3, 1e4 (a smoke run)
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402
from _results import Result, add_result_options  # noqa: E402  (benchmarks/ is the script's folder)
from _ssp_common import (  # noqa: E402
    STORM_METHODS,
    STORM_SOUND,
    PeakRSS,
    max_err,
    model_bytes,
    storm_env,
    storm_race,
    timed,
)
from scipy.sparse import csgraph  # noqa: E402

from models.export import to_stormpy  # noqa: E402
from models.maze import grid_maze  # noqa: E402
from models.solvers import (  # noqa: E402
    ModifiedPolicyIterationOptions,
    ValueIterationOptions,
    bellman_residual,
    solve,
)
from models.transition import reversed_state_graph  # noqa: E402

#: The families of models (``--family``).
FAMILIES = ("maze", "random", "prism", "vertices", "startup")
TIMING = ("wall clock (time.perf_counter) of the solve call alone, best of {repeat} calls (best of {large} above "
          "1e5 states), the same count for ours and for every Storm method; model building shown apart; numba "
          "kernels compiled or loaded once before any timing")


# ------------------------------------------------------------------ tools
def scipy_dijkstra(model, repeat: int):
    R, build = timed(lambda: reversed_state_graph(model.P, model.n_actions, weights=np.asarray(model.cost).ravel()))
    src = np.flatnonzero(model.terminal)
    J, t = timed(lambda: csgraph.dijkstra(R, directed=True, indices=src, min_only=True), repeat=repeat)
    return J, t, build


def networkx_dijkstra(model, repeat: int):
    def build():
        m = model.n_actions
        src = np.arange(model.P.shape[0]) // m
        w = np.asarray(model.cost).ravel()
        order = np.lexsort((-w, src, model.P.indices))  # cheapest parallel edge added last
        G = nx.DiGraph()
        G.add_nodes_from(range(model.n_states))
        G.add_weighted_edges_from(zip(model.P.indices[order].tolist(), src[order].tolist(), w[order].tolist()))
        return G

    G, tb = timed(build)
    sources = set(np.flatnonzero(model.terminal).tolist())
    dist, t = timed(lambda: nx.multi_source_dijkstra_path_length(G, sources), repeat=repeat)
    J = np.full(model.n_states, np.inf)
    J[np.fromiter(dist.keys(), int)] = np.fromiter(dist.values(), float)
    return J, t, tb


def have_mdptoolbox() -> bool:
    import importlib.util

    return importlib.util.find_spec("hiive") is not None


def mdptoolbox_vi(model, repeat: int):
    from hiive.mdptoolbox.mdp import ValueIteration

    def build():
        m = model.n_actions
        return [model.P[np.arange(model.n_states) * m + u].tocsr() for u in range(m)], -np.asarray(model.cost)

    (Ps, R), tb = timed(build)
    def run():  # a fresh solver per call: run() keeps its values
        vi = ValueIteration(Ps, R, 1.0, epsilon=1e-6, max_iter=1_000_000, skip_check=True)
        vi.run()
        return vi

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        vi, t = timed(run, repeat=repeat)
    return -np.asarray(vi.V, dtype=float), t, tb, vi.iter


# ------------------------------------------------------------------- runs
def rows_for(n_states: int, slip: float, args, seed: int = 0, walls: float = 0.3,
             skips: dict[str, set[str]] | None = None) -> list[dict]:
    skips = {} if skips is None else skips  # Storm's methods stopped on a smaller maze of the same slip, seed and walls
    side = round(math.sqrt(n_states))
    model, t_model = timed(lambda: grid_maze((side, side), wall_density=walls, slip=slip, seed=seed))
    n = model.n_states
    kind = ("deterministic" if slip == 0 else f"slip {slip:g}") + (
        "" if (seed, walls) == (0, 0.3) else f", seed {seed}, walls {walls:g}")
    out = []

    def add(tool, seconds, build, J, ref, note="", ours=None, mem=math.nan):
        out.append(dict(kind=kind, n=n, tool=tool, seconds=seconds, build=build,
                        err=max_err(J, ref) if J is not None else math.nan,
                        residual=bellman_residual(model, J) if J is not None else math.nan, note=note,
                        ours=ours, mem=mem))

    repeat = args.repeat if n <= 100_000 else args.large_repeat
    with PeakRSS() as mem:
        res, t_solve = timed(lambda: solve(model), repeat=repeat)
    mem_ratio = mem.growth / model_bytes(model)
    ref = res.J
    if slip > 0 and n <= args.pi_max:
        pi, t_pi = timed(lambda: solve(model, "policy_iteration"), repeat=repeat)
        ref = pi.J
    add(f"stmplan solve ({res.method})", t_solve, math.nan, res.J, ref,
        f"{res.stats.iterations} it" if res.method != "graph" else "", ours="solve", mem=mem_ratio)
    if slip > 0 and not args.no_sound:
        opts = ModifiedPolicyIterationOptions(sound=True)
        snd, t = timed(lambda: solve(model, options=opts), repeat=repeat)
        fin = np.isfinite(snd.J)
        gap = float(np.max((snd.upper[fin] - snd.lower[fin]) / (1.0 + snd.J[fin]), initial=0.0))
        ok = bool(np.all(snd.lower[fin] <= ref[fin]) and np.all(ref[fin] <= snd.upper[fin]))
        add("stmplan solve sound (certified bounds)", t, math.nan, snd.J, ref,
            f"gap {gap:.1e}, brackets ref: {ok}", ours="sound")
    if slip > 0 and n <= args.pi_max:
        add("stmplan policy_iteration (SuperLU)", t_pi, math.nan, pi.J, ref, f"{pi.stats.iterations} it")
    if slip == 0:
        J, t, tb = scipy_dijkstra(model, repeat)
        add("scipy csgraph.dijkstra", t, tb, J, ref)
        if n <= args.networkx_max:
            J, t, tb = networkx_dijkstra(model, repeat)
            add("networkx dijkstra", t, tb, J, ref)
    if n <= args.vi_max:
        opts = ValueIterationOptions(tol=1e-9)
        r, t = timed(lambda: solve(model, "value_iteration", options=opts), repeat=repeat)
        add("stmplan value_iteration (Jacobi, tol 1e-9)", t, math.nan, r.J, ref, f"{r.stats.iterations} sweeps")
    if not args.no_storm:
        import stormpy

        mdp, tb = timed(lambda: to_stormpy(model))
        methods = [x for x in STORM_METHODS if not (x[0] == "LINEAR_PROGRAMMING" and n > args.storm_lp_max)]
        prop = stormpy.parse_properties('Rmin=? [F "goal"]')[0]
        race = storm_race(mdp, prop, repeat, args.storm_timeout, skips.setdefault(kind, set()), methods)
        for _method, name, _sound in methods:
            if name in race["_Js"]:
                add(name, race[name], tb, race["_Js"][name], ref)
            else:  # stopped after --storm-timeout, or stopped on a smaller maze of this slip
                add(name, math.nan, tb, None, ref, note=race[name])
    if n <= args.mdptoolbox_max and have_mdptoolbox():
        J, t, tb, it = mdptoolbox_vi(model, repeat)
        add("mdptoolbox-hiive ValueIteration", t, tb, J, ref, f"{it} it")
    # Ratios on our rows.
    by_tool = {r["tool"]: r["seconds"] for r in out}
    storm = {k: v for k, v in by_tool.items() if k.startswith("storm ") and not math.isnan(v)}
    best = min(storm, key=storm.get) if storm else None
    sound = {k: v for k, v in storm.items() if k in STORM_SOUND}
    best_sound = min(sound, key=sound.get) if sound else None
    # Every Storm method run on this maze and stopped after --storm-timeout: the ratio is at least the timeout over
    # ours (a lower bound: it can show a target met, never one missed).
    stopped = not args.no_storm and not storm and all(
        str(r["note"]).startswith(">") for r in out if r["tool"].startswith("storm "))
    for r in out:
        r["ratio"], r["versus"], r["bound"] = math.nan, "", False
        if r["ours"] == "solve" and slip == 0 and "scipy csgraph.dijkstra" in by_tool:
            r["ratio"], r["versus"] = by_tool["scipy csgraph.dijkstra"] / r["seconds"], "scipy csgraph.dijkstra"
        elif r["ours"] == "solve" and slip > 0 and best:
            r["ratio"], r["versus"] = storm[best] / r["seconds"], best
        elif r["ours"] == "solve" and slip > 0 and stopped:
            r["ratio"], r["versus"] = args.storm_timeout / r["seconds"], f"every Storm method > {args.storm_timeout:g} s"
            r["bound"] = True
        elif r["ours"] == "sound" and best_sound:
            r["ratio"], r["versus"] = sound[best_sound] / r["seconds"], best_sound
    for r in out:
        r["repeat"] = repeat
    print(f"# {kind} {n} states: model built in {t_model:.2f} s", file=sys.stderr, flush=True)
    return out


def random_ssp_rows(count: int, repeat: int, seed: int, lp_max: int, max_iterations: int
                    ) -> tuple[list[dict], list[str]]:
    """``solve`` against every Storm method's solve call on ``count`` random SSPs (see ``--random``)."""
    import stormpy

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.helpers import random_ssp

    rng = np.random.default_rng(seed)
    prop = stormpy.parse_properties('Rmin=? [F "goal"]')[0]
    rows = []
    for k in range(count):
        p = dict(seed=int(rng.integers(0, 2**31)), n_states=int(rng.integers(2, 9)), n_actions=int(rng.integers(1, 4)),
                 n_terminal=int(rng.integers(1, 3)), integer_costs=bool(rng.integers(0, 2)),
                 zero_cost_rate=float(rng.choice([0.0, 0.3])))
        model = random_ssp(**p, stochastic=True)
        res, ours = timed(lambda model=model: solve(model), repeat=repeat)
        mdp = to_stormpy(model)
        storm, errs = {}, {}
        for method, name, _sound in STORM_METHODS:
            if method == "LINEAR_PROGRAMMING" and model.n_states > lp_max:
                continue
            env = storm_env(mdp, method, max_iterations)
            out, storm[name] = timed(lambda mdp=mdp, env=env: stormpy.model_checking(mdp, prop, environment=env),
                                     repeat=repeat)
            errs[name] = max_err(res.J, np.array(out.get_value_vector(), dtype=float))
        best = min(storm, key=storm.get)
        rows.append({**p, "index": k, "our_path": res.method, "ours_s": ours, "storm_s": storm, "storm_best": best,
                     "ratio": storm[best] / ours, "max_error_vs_storm": max(errs.values())})
    methods = list(rows[0]["storm_s"]) if rows else []
    return rows, methods


def random_result(args, argv) -> Result:
    rows, methods = random_ssp_rows(args.random_count, args.random_repeat, args.random_seed, args.storm_lp_max,
                                    args.random_storm_iterations)
    r = Result(args.result_name or "bench_ssp_random", "benchmarks/bench_ssp.py", argv,
               {"count": args.random_count, "repeat": args.random_repeat, "seed": args.random_seed,
                "storm_max_iterations": args.random_storm_iterations,
                "storm_methods": methods, "generator": "tests.helpers.random_ssp",
                "timing": f"wall clock (time.perf_counter) of one solve call, best of {args.random_repeat} calls, the "
                          "same for ours and every Storm method; Storm's model, environment and property built apart"},
               provisional=args.random_count < 40)
    ratios = np.array([x["ratio"] for x in rows])
    short = {m: m.removeprefix("storm ") for m in methods}
    r.table(f"{len(rows)} random SSPs (tests.helpers.random_ssp, seed {args.random_seed}): one solve call, best of "
            f"{args.random_repeat}, in microseconds",
            ["#", "states", "actions", "terminal", "costs", "zero rate", "our path", "ours", *short.values(),
             "Storm best / ours", "max error vs Storm"],
            [[x["index"], x["n_states"], x["n_actions"], x["n_terminal"], "integer" if x["integer_costs"] else "float",
              f"{x['zero_cost_rate']:g}", x["our_path"], f"{x['ours_s'] * 1e6:.1f}",
              *[f"{x['storm_s'][m] * 1e6:.1f}" if m in x["storm_s"] else "-" for m in methods],
              f"{x['ratio']:.2f}x", f"{x['max_error_vs_storm']:.1e}"] for x in rows])
    r.figures = {"rows": rows, "worst_ratio": float(ratios.min()), "median_ratio": float(np.median(ratios)),
                 "at_least_as_fast": int(np.sum(ratios >= 1.0)), "count": len(rows),
                 "ours_us": [float(min(x["ours_s"] for x in rows) * 1e6), float(max(x["ours_s"] for x in rows) * 1e6)]}
    r.target(f"never slower than Storm's best method on {len(rows)} random SSPs (worst Storm best / ours)",
             float(ratios.min()), ">=", 1.0, unit="x")
    r.note(TIMING.format(repeat=args.random_repeat, large=args.random_repeat))
    r.note(f"Storm's iterations capped at {args.random_storm_iterations:,} per call: interval and sound value iteration "
           "never stop on a model with a cost-free cycle that avoids the goal; a capped call is slower than Storm's "
           "other methods on these models, so the cap never makes it Storm's best.")
    return r


def table(rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    head = ["maze", "states", "tool", "solve [s]", "build [s]", "max error", "Bellman residual", "ratio (against)",
            "peak mem / model", "note"]
    out = []
    for r in rows:
        b = "" if math.isnan(r["build"]) else f"{r['build']:.3f}"
        ratio = "" if math.isnan(r["ratio"]) else f"{'at least ' if r.get('bound') else ''}{r['ratio']:.2f}x ({r['versus']})"
        mem = "" if math.isnan(r["mem"]) else f"{r['mem']:.2f}"
        secs = r["note"] if math.isnan(r["seconds"]) else f"{r['seconds']:.3f}"
        err = "" if math.isnan(r["err"]) else f"{r['err']:.1e}"
        out.append([r["kind"], f"{r['n']:,}", r["tool"], secs, b, err,
                    f"{r['residual']:.1e}", ratio, mem, r["note"]])
    return head, out


def warm_up() -> float:
    """Compile (or load from numba's cache) the engine's kernels once, outside every timing: every path ``solve``
    takes (the one-call path of tiny models, modified policy iteration with and without components, discounted,
    sound, the compiled pass of large deterministic models)."""
    t = time.perf_counter()
    slip = grid_maze((40, 40), slip=0.2)
    solve(grid_maze((4, 4), slip=0.2))
    solve(grid_maze((4, 4)))
    solve(slip, "modified_policy_iteration")
    solve(slip, options=ModifiedPolicyIterationOptions(components="always"))
    solve(slip.with_discount(0.9), "modified_policy_iteration")
    solve(slip, options=ModifiedPolicyIterationOptions(sound=True))
    solve(grid_maze((250, 250)))
    return time.perf_counter() - t


def _targets(r: Result, rows: list[dict]) -> None:
    """The engine's targets, for the sizes that were run: 5x Storm's best at 1e5, 10x at 1e6, sound faster than
    Storm's sound methods, residual <= 1e-9, peak memory at 1e6 <= 2x the model, deterministic within 1.5x of
    scipy's Dijkstra at 1e6."""
    for x in rows:
        where = f"{x['kind']}, {x['n']:,} states"
        stochastic = x["ours"] == "solve" and x["kind"] != "deterministic"
        if stochastic and x["n"] > 10_000 and x["versus"] and x["n"] < 50_000:
            r.target(f"never slower than Storm's best above 1e4 states ({where})", x["ratio"], ">=", 1.0, unit="x",
                     note=f"Storm's best: {x['versus']}")
        if stochastic and x["n"] >= 5_000_000:
            r.target(f"1e7-state slip maze solved within 60 s ({where})", x["seconds"], "<=", 60.0, unit="s")
            r.target(f"Bellman residual of our J <= 1e-9 ({where})", x["residual"], "<=", 1e-9)
            r.target(f"peak memory growth <= 2x the model's arrays ({where})", x["mem"], "<=", 2.0, unit="x")
            continue
        size = "1e6" if x["n"] >= 500_000 else "1e5" if x["n"] >= 50_000 else None
        if size is None or x["ours"] is None:
            continue
        if stochastic:
            need = 5.0 if size == "1e5" else 10.0
            value, note = x["ratio"], f"Storm's best: {x['versus']}"
            if x.get("bound"):  # a lower bound shows the target met, or measures nothing
                value, note = (value if value >= need else math.nan), f"{note}: the ratio is at least {x['ratio']:.2f}x"
            r.target(f"stochastic solve >= {need:g}x faster than Storm's best at {size} ({where})", value, ">=", need,
                     unit="x", note=note)
            r.target(f"Bellman residual of our J <= 1e-9 ({where})", x["residual"], "<=", 1e-9)
            if size == "1e6":
                r.target(f"peak memory growth <= 2x the model's arrays ({where})", x["mem"], "<=", 2.0, unit="x")
        elif x["ours"] == "sound":
            r.target(f"certified bounds faster than Storm's sound methods ({where})", x["ratio"], ">", 1.0, unit="x",
                     note=f"Storm's fastest sound method: {x['versus']}")
        elif x["ours"] == "solve" and size == "1e6" and x["versus"]:
            r.target(f"deterministic solve within 1.5x of scipy's Dijkstra alone ({where}; ours / Dijkstra)",
                     1.0 / x["ratio"], "<=", 1.5, unit="x")


def maze_result(args, argv, t_warm: float) -> Result:
    sizes = [1000, 10_000] if args.quick else args.sizes
    rows, skips = [], {}
    for n in sizes:
        if not args.no_deterministic:
            rows += rows_for(n, 0.0, args, skips=skips)
        if n <= args.slip_max:
            for slip in (args.slips if n <= 100_000 else [p for p in args.slips if p in args.large_slips]):
                for seed in args.seeds:
                    for walls in args.braids:
                        rows += rows_for(n, slip, args, seed, walls, skips)
    r = Result(args.result_name or "bench_ssp", "benchmarks/bench_ssp.py", argv,
               {"sizes": sizes, "slips": args.slips, "large_slips": args.large_slips, "slip_max": args.slip_max,
                "repeat": args.repeat, "large_repeat": args.large_repeat, "storm": not args.no_storm,
                "storm_lp_max": args.storm_lp_max, "pi_max": args.pi_max, "vi_max": args.vi_max,
                "networkx_max": args.networkx_max, "mdptoolbox_max": args.mdptoolbox_max, "seeds": args.seeds,
                "braids": args.braids, "deterministic": not args.no_deterministic, "sound": not args.no_sound,
                "timing": TIMING.format(repeat=args.repeat, large=args.large_repeat)},
               provisional=args.quick)
    head, body = table(rows)
    r.table("Solve time per maze and tool", head, body)
    r.figures = {"rows": rows, "warm_up_s": t_warm}
    _targets(r, rows)
    r.note(TIMING.format(repeat=args.repeat, large=args.large_repeat) + f"; warm-up {t_warm:.2f} s.")
    r.note("Storm's methods at its default precision (1e-6 relative): value iteration, topological, policy iteration, "
           f"optimistic value iteration, interval iteration, sound value iteration, its default environment; linear "
           f"programming up to {args.storm_lp_max:,} states; rational search left out (it refuses double precision).")
    return r


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10_000, 100_000, 1_000_000],
                    help="approximate state counts (square 2-D mazes)")
    ap.add_argument("--quick", action="store_true", help="sizes 1e3 and 1e4 only")
    ap.add_argument("--slips", type=float, nargs="+", default=[0.1, 0.2, 0.3], help="slip probabilities (> 0)")
    ap.add_argument("--slip-max", type=int, default=10_000_000, help="largest slip maze")
    ap.add_argument("--large-slips", type=float, nargs="+", default=[0.2],
                    help="the slips run above 1e5 states (Storm's value iteration takes about a minute per method "
                         "at 1e6)")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many calls per tool, ours and Storm's alike")
    ap.add_argument("--large-repeat", type=int, default=1, help="the same above 1e5 states (default 1)")
    ap.add_argument("--pi-max", type=int, default=100_000, help="largest slip maze for our policy iteration")
    ap.add_argument("--vi-max", type=int, default=10_000, help="largest maze for our value iteration")
    ap.add_argument("--networkx-max", type=int, default=1_000_000)
    ap.add_argument("--mdptoolbox-max", type=int, default=100_000)
    ap.add_argument("--storm-lp-max", type=int, default=1000, help="largest model for Storm's linear programming")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="maze seeds of the slip mazes (default 0)")
    ap.add_argument("--braids", type=float, nargs="+", default=[0.3],
                    help="wall densities of the slip mazes (models.maze.grid_maze's wall_density: 0 an open grid, 1 a "
                         "perfect maze; default 0.3)")
    ap.add_argument("--no-deterministic", action="store_true", help="no deterministic mazes")
    ap.add_argument("--no-sound", action="store_true", help="no certified-bounds rows")
    ap.add_argument("--no-storm", action="store_true")
    ap.add_argument("--family", choices=FAMILIES, default="maze",
                    help="maze (default), random (tiny random SSPs), prism (Storm's shipped MDPs), vertices (vertex "
                         "models of continuous systems), startup (first calls, fresh processes, one-time compilation)")
    ap.add_argument("--random", action="store_true", help="the same as --family random")
    ap.add_argument("--storm-timeout", type=float, default=120.0,
                    help="maze, prism and vertex families: a Storm method still running after this many seconds on a "
                         "model is stopped, and not run on the larger instances of the same file or slip (default "
                         "120)")
    ap.add_argument("--exact-max", type=int, default=1_000_000,
                    help="prism family: largest model checked against Storm's exact (rational) mode; larger ones "
                         "against its sound mode (default 1e6)")
    ap.add_argument("--startup-runs", type=int, default=5,
                    help="startup family: fresh processes per measurement (default 5)")
    ap.add_argument("--prism-max", type=int, default=4_000_000,
                    help="prism family: largest case run, by its states (default 4e6: every case)")
    ap.add_argument("--random-count", type=int, default=40)
    ap.add_argument("--random-repeat", type=int, default=200)
    ap.add_argument("--random-seed", type=int, default=2026)
    ap.add_argument("--random-storm-iterations", type=int, default=10_000,
                    help="cap of Storm's iterations per call on the random SSPs (default 10000)")
    ap.add_argument("--result-name", default=None,
                    help="results/<name>.json (default bench_ssp, or bench_ssp_<family> for another family)")
    add_result_options(ap)
    args = ap.parse_args(argv)
    if any(not 0 < p <= 1 for p in args.slips):
        ap.error(f"--slips must lie in (0, 1], got {args.slips}")
    if min(args.repeat, args.large_repeat, args.random_repeat) < 1:
        ap.error("--repeat, --large-repeat and --random-repeat must be >= 1")
    if not args.storm_timeout > 0:
        ap.error(f"--storm-timeout must be > 0 seconds, got {args.storm_timeout:g}")
    family = "random" if args.random else args.family
    if family == "startup":  # fresh processes: no warm-up here
        from _ssp_startup import startup_result

        r = startup_result(args, argv, Result)
    else:
        t_warm = warm_up()
        if family == "random":
            r = random_result(args, argv)
        elif family == "prism":
            from _ssp_prism import prism_result  # stormpy, the PRISM files

            r = prism_result(args, argv, Result)
        elif family == "vertices":
            from _ssp_vertices import vertices_result  # pydrake, gymnasium

            r = vertices_result(args, argv, Result)
        else:
            r = maze_result(args, argv, t_warm)
    for t in r.tables:
        print(f"### {t['title']}\n")
        print("| " + " | ".join(t["columns"]) + " |\n|" + "---|" * len(t["columns"]))
        print("\n".join("| " + " | ".join(row) + " |" for row in t["rows"]) + "\n")
    for t in r.targets:
        print(f"target: {t['name']}: {t['value']} {t['comparison']} {t['threshold']}: {t['verdict']}")
    r.write(args.result_dir)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
