"""The learning studies behind the paper's acceleration claims: the maze (III.F, Fig. 3) and the SCARA against N.

1. **Fig. 3** (``stmplan study maze --runs 200 --seed 0``): 200 paired Q-learning runs on the paper's maze,
   full against reduced space, at the defaults (separate reading, value criterion tol 0.5, epsilon 0.1,
   learning rate 0.6, Q0 100, hold 1000); the ratio's min, median, mean and max, judged by the rules of
   ``report.md`` (``planner.paper.claims.PAPER``): the mean against the band 100-160 around the paper's
   "about 130", single runs against the paper's 30-400.
2. **Value-iteration backups** (``stmplan study maze-vi``): full / reduced backups to ``J*`` for Jacobi,
   Gauss-Seidel in state order and in random order (mean of 20 orders).
3. **Where the paper's statistic appears**: the mean ratio for epsilon 0.1, 0.2, 0.3, 0.5 under both
   readings (separate learner, derived: Eq. 6 on the full table) and both criteria (value tol 0.5, policy),
   and the default setting under root seeds 0..4.
4. **The SCARA against N** (``stmplan study scara-n --levels 3,5,7,9,13 --runs 6 --seed 0``): one K = 1 model
   per alpha level count (model cache), the paired 9-D / 4-D study in both readings; target: the median
   ratio above N = 9-D / 4-D states at every N.

Writes ``benchmarks/results/bench_studies.json`` for ``benchmarks/report.py``.
Run: ``python benchmarks/bench_studies.py [--quick] [--skip scara-n]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from _results import Result, add_result_options  # (benchmarks/ is the script's folder)

READINGS = (("separate", "value", 0.5), ("separate", "policy", 0.5), ("derived", "value", 0.5),
            ("derived", "policy", 0.5))
EPSILONS = (0.1, 0.2, 0.3, 0.5)


def _study(runs: int, seed: int, workers, *, reduced="separate", criterion="value", tol=0.5, epsilon=0.1, hold=1000):
    from planner.learning.qlearning import QLearningOptions
    from planner.learning.study import LearningStudyOptions, learning_study

    q = QLearningOptions(epsilon=epsilon, criterion=criterion, tol=tol, hold=hold)
    return learning_study(LearningStudyOptions(runs=runs, seed=seed, reduced=reduced, q=q, workers=workers))


def fig3_part(r: Result, runs: int, seed: int, workers, hold: int) -> dict:
    from planner.learning.study import maze_vi_study
    from planner.paper.claims import PAPER

    t = time.perf_counter()
    res = _study(runs, seed, workers, hold=hold)
    seconds = time.perf_counter() - t
    st = res.ratio
    lo, hi = PAPER["fig3_ratio_range"]
    blo, bhi = PAPER["fig3_mean_band"]
    r.table(f"Fig. 3: Q-learning, full / reduced episodes ({runs} paired runs, seed {seed})",
            ["statistic", "paper", "ours"],
            [["min", f"{lo:g} (its 200 runs)", f"{st['min']:.1f}"], ["median", "-", f"{st['median']:.1f}"],
             ["mean", f"about 130 (band {blo:g}-{bhi:g})", f"{st['mean']:.1f}"],
             ["max", f"{hi:g} (its 200 runs)", f"{st['max']:.1f}"],
             ["runs converged on both sides", "-", f"{st['n']} of {runs}"]])
    r.target(f"Fig. 3 mean ratio inside the band {blo:g}-{bhi:g} around the paper's 'about 130' (lower edge)",
             st["mean"], ">=", blo)
    r.target(f"Fig. 3 mean ratio inside the band {blo:g}-{bhi:g} (upper edge)", st["mean"], "<=", bhi)
    r.target(f"Fig. 3 single runs inside the paper's {lo:g}-{hi:g}: the smallest", st["min"], ">=", lo)
    r.target(f"Fig. 3 single runs inside the paper's {lo:g}-{hi:g}: the largest", st["max"], "<=", hi)
    vi = maze_vi_study(seed=seed)
    r.table("III.F: value iteration, full / reduced backups to J* (paper: N = 3)", ["sweeps", "ratio"],
            [[row["sweep"], f"{row['ratio']:.2f}"] for row in vi["rows"]])
    return {"ratio": st, "seconds": seconds, "settings": res.settings, "vi": vi}


def sensitivity_part(r: Result, runs: int, workers, hold: int, quick: bool) -> dict:
    from planner.paper.claims import PAPER

    blo, bhi = PAPER["fig3_mean_band"]
    table = {}
    for reduced, criterion, tol in READINGS:
        for eps in EPSILONS:
            table[f"{reduced}/{criterion}/{eps}"] = _study(runs, 0, workers, reduced=reduced, criterion=criterion,
                                                           tol=tol, epsilon=eps, hold=hold).ratio
    rows = [[f"{reduced}, {criterion}" + (f" {tol}" if criterion == "value" else "")]
            + [f"{table[f'{reduced}/{criterion}/{eps}']['mean']:.0f}"
               + (" *" if blo <= table[f"{reduced}/{criterion}/{eps}"]["mean"] <= bhi else "") for eps in EPSILONS]
            for reduced, criterion, tol in READINGS]
    r.table(f"Where the paper's statistic appears: mean ratio over {runs} paired runs (`*`: mean inside {blo:g}-{bhi:g})",
            ["reading, criterion", *(f"epsilon {e}" for e in EPSILONS)], rows)
    seeds = {s: _study(runs, s, workers, hold=hold).ratio["mean"] for s in range(2 if quick else 5)}
    r.table("The default setting under other root seeds", ["root seed", "mean ratio"],
            [[s, f"{m:.1f}"] for s, m in seeds.items()])
    return {"table": table, "seeds": seeds}


def scara_n_part(r: Result, levels: tuple[int, ...], runs: int, seed: int, workers, cache) -> dict:
    from planner.paper.scara_study import ScaraNStudyOptions, ScaraStudyOptions, scara_n_study

    res = scara_n_study(ScaraNStudyOptions(levels=levels, study=ScaraStudyOptions(runs=runs, seed=seed,
                                                                                 workers=workers),
                                           cache_dir=cache, workers=workers))
    readings = res.settings.get("readings", ("separate", "derived"))
    r.table(f"SCARA: 9-D / 4-D episode ratio against N = 9-D / 4-D states ({runs} paired runs per level count)",
            ["N (alpha levels)", *(f"{k}: median [min, max]" for k in readings)],
            [[f"{row['state_ratio']:.0f} ({row['levels']})",
              *(f"{row['ratio'][k]['median']:.1f} [{row['ratio'][k]['min']:.1f}, {row['ratio'][k]['max']:.1f}]"
                if row["ratio"][k].get("n") else "no run converged" for k in readings)] for row in res.rows])
    for k in readings:
        margin = min((row["ratio"][k]["median"] / row["state_ratio"] if row["ratio"][k].get("n") else 0.0)
                     for row in res.rows)
        r.target(f"9-D needs more than N times the 4-D episodes at every N ({k} reading; smallest median / N)",
                 margin, ">", 1.0, unit="x")
    rows = [{**row, "cache": Path(row["cache"]).name} for row in res.rows]  # the file, not this machine's path
    return {"rows": rows, "crossing": {k: res.crossing(k) for k in readings}, "seconds": res.seconds}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="20 runs, hold 100, levels 3 and 5 (a smoke run)")
    ap.add_argument("--skip", nargs="*", default=(), choices=("fig3", "sensitivity", "scara-n"))
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    ap.add_argument("--cache", default=None, help="model cache folder for the SCARA models")
    add_result_options(ap)
    args = ap.parse_args(argv)
    runs, hold = (20, 100) if args.quick else (200, 1000)
    levels, scara_runs = ((3, 5), 2) if args.quick else ((3, 5, 7, 9, 13), 6)
    r = Result("bench_studies", "benchmarks/bench_studies.py", argv,
               {"runs": runs, "hold": hold, "levels": list(levels), "scara_runs": scara_runs, "seed": 0,
                "skip": list(args.skip)}, provisional=args.quick)
    r.note("Episode counts and ratios do not depend on the machine's load (seeded runs); the seconds do.")
    if "fig3" not in args.skip:
        r.figures["fig3"] = fig3_part(r, runs, 0, args.workers, hold)
    if "sensitivity" not in args.skip:
        r.figures["sensitivity"] = sensitivity_part(r, runs, args.workers, hold, args.quick)
    if "scara-n" not in args.skip:
        r.figures["scara_n"] = scara_n_part(r, levels, scara_runs, 0, args.workers, args.cache)
    for t in r.tables:
        print(f"### {t['title']}\n")
        print("| " + " | ".join(t["columns"]) + " |\n|" + "---|" * len(t["columns"]))
        print("\n".join("| " + " | ".join(row) + " |" for row in t["rows"]) + "\n")
    r.write(args.result_dir)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
