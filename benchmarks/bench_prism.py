"""Benchmark: the reducer on the PRISM MDPs that stormpy ships, beside Storm's strong bisimulation.

For every shipped MDP with a reward model and a goal label (see ``CASES``) it imports the model
(``models.prism.load_prism``: coordinates = PRISM variables), runs ``reduction.search`` (exact mode)
and reports: states, variables, the variables the reducer drops, states before/after, the search
time; beside it the size of Storm's strong bisimulation quotient of the same model under
``Rmin=? [F "goal"]`` and its time. Two different reductions of one model, side by side: ours merges
whole coordinates (the quotient by a projection), Storm's merges any states (the coarsest
bisimulation), so Storm's quotient is never larger than ours when ours is an exact invariance.

Usage::

    python benchmarks/bench_prism.py              # every case
    python benchmarks/bench_prism.py --markdown   # the table as Markdown
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

#: (file in stormpy/examples/files/mdp, goal label, reward model or None, constants)
CASES = (
    ("coin2-2.nm", "finished", "steps", ""),
    ("coin2.nm", "finished", "steps", "K=4"),
    ("csma2-2.nm", "all_delivered", "time", ""),
    ("csma2_2.nm", "all_delivered", "time", ""),
    ("die_c1.nm", "done", "coin_flips", ""),
    ("die_selection.nm", "done", "coin_flips", ""),
    ("firewire3-0.5.nm", "elected", "time", ""),
    ("firewire.nm", "elected", "time", "delay=1,fast=0.6"),
    ("leader4.nm", "elected", "rounds", ""),
    ("maze_2.nm", "goal", None, ""),
    ("maze_2_multigoal.nm", "goalalt1", None, ""),
    ("slipgrid.nm", "goal", None, ""),
    ("slipgrid_sketch.nm", "goal", None, "V=10"),
    ("tiny_rewards.nm", "target", None, ""),
    ("two_dice.nm", "done", "coinflips", ""),
)


def example_path(name: str) -> str:
    import stormpy.examples.files as f

    return os.path.join(os.path.dirname(f.__file__), "files", "mdp", name)


def run_case(name: str, goal: str, reward: str | None, constants: str, *, max_exhaustive: int = 12) -> dict:
    import stormpy
    import stormpy.transformations as tf

    from models.prism import build_storm_model, from_storm, rmin_formula
    from reduction import search

    t0 = time.perf_counter()
    program, smodel = build_storm_model(example_path(name), constants=constants)
    model = from_storm(program, smodel, goal=goal, reward=reward, source=name, constants=constants)
    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    rep = search(model, max_exhaustive=max_exhaustive)
    t_search = time.perf_counter() - t0
    prop = stormpy.parse_properties(rmin_formula(goal, model.meta["reward"]), program)
    t0 = time.perf_counter()
    quotient = tf.perform_bisimulation(smodel, prop, bisimulation_type=tf.BisimulationType.STRONG)
    t_bisim = time.perf_counter() - t0
    return {
        "model": name + (f" ({constants})" if constants else ""),
        "goal": goal,
        "states": model.n_states,
        "choices": int(model.enabled[~model.terminal].sum()),
        "variables": model.grid.ndim,
        "dropped": list(rep.dropped),
        "states_after": rep.n_states_reduced,
        "verified": bool(rep.verified),
        "exhaustive": bool(rep.exhaustive),
        "lumpable": bool(rep.dropped) and any(c.dropped == rep.dropped and c.invariant for c in rep.candidates),
        "search_s": t_search,
        "import_s": t_import,
        "storm_bisim_states": int(quotient.nr_states),
        "storm_bisim_s": t_bisim,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", action="store_true", help="print a Markdown table")
    ap.add_argument("--max-exhaustive", type=int, default=12, help="search every subset up to this many variables (12)")
    args = ap.parse_args(argv)
    rows = [run_case(*c, max_exhaustive=args.max_exhaustive) for c in CASES]
    if args.markdown:
        print("| model | goal | states | choices | variables | reducer drops | states after | verified (how) "
              "| search (s) | Storm bisimulation states | bisimulation (s) |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            how = "" if not r["dropped"] else (" (lumpable)" if r["lumpable"] else " (Eq. 6 + verification)")
            print(f"| {r['model']} | {r['goal']} | {r['states']} | {r['choices']} | {r['variables']} | "
                  f"{', '.join(r['dropped']) or '-'} | {r['states_after']} | "
                  f"{('yes' if r['verified'] else 'no') + how if r['dropped'] else '-'} | "
                  f"{r['search_s']:.2f} | {r['storm_bisim_states']} | {r['storm_bisim_s']:.3f} |")
    else:
        for r in rows:
            print(r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
