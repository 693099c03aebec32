"""Benchmark of the planning API and of ``stmplan reproduce``.

Measures, on the extracted SCARA model (K = 1, or ``--samples K``, from the model cache or extracted):

* (``--model``: any model file instead)
* the one-time solve of the full model and of the reduced model (``Planner`` construction, and
  ``models.solvers.solve`` alone), median of ``--repeat`` runs;
* the time per ``Planner.plan`` call after the solve, for the paper's two starts and for every
  non-terminal state of the model;
* optionally (``--reproduce``) ``stmplan reproduce`` end to end in a fresh process, with a cold
  model cache (extraction included) and a warm one.

Targets (with ``--reproduce``): ``stmplan reproduce`` under 5 minutes from a cold model cache; every
Meshcat page it writes under 20 MB. Writes ``benchmarks/results/bench_plan.json`` (``--result-name`` to choose,
e.g. ``bench_plan_k8``) for ``benchmarks/report.py``.
Run ``python benchmarks/bench_plan.py [--model FILE] [--reproduce]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _results import Result, add_result_options  # (benchmarks/ is the script's folder)


def _median_time(fn, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def bench_planner(repeat: int, cache: str | None, model_path: str | None = None, samples: int = 1) -> dict:
    import numpy as np

    from models.scara.extract import cached_model
    from models.solvers import solve
    from planner.api import Planner, PlannerOptions

    if model_path:
        from models.io import load_model

        model, path, hit = load_model(model_path), model_path, True
    else:
        c = cached_model(samples=samples, seed=0, cache_dir=cache)
        model, path, hit = c.model, c.path, c.hit
    out = {"model": Path(path).name, "n_states": model.n_states, "n_actions": model.n_actions, "cache_hit": hit,
           "deterministic": model.is_deterministic, "solve_method": solve(model).method}
    out["solve_full_s"] = _median_time(lambda: solve(model), repeat)
    out["planner_full_s"] = _median_time(lambda: Planner(model), repeat)
    out["planner_reduced_s"] = _median_time(lambda: Planner(model, PlannerOptions(reduce=True)), repeat)
    red = Planner(model, PlannerOptions(reduce=True))
    out["reduced_kept"] = list(red.reduction.kept)
    out["n_states_reduced"] = red.reduction.n_states_reduced
    out["solve_reduced_s"] = _median_time(lambda: solve(red.reduction.reduced), repeat)
    p = Planner(model)
    starts = {"fig7": {"x": 0.28, "y": 0.28}, "fig8": {"x": 0.49, "y": 0.28}}
    n_calls = 200
    for name, s in starts.items():
        out[f"plan_{name}_us"] = 1e6 * _median_time(lambda s=s: [p.plan(s) for _ in range(n_calls)], 5) / n_calls
    live = [i for i in range(model.n_states) if not model.terminal[i] and np.isfinite(p.J[i])]
    t = time.perf_counter()
    for i in live:
        p.plan(int(i))
    out["plan_all_states_us"] = 1e6 * (time.perf_counter() - t) / len(live)
    out["n_plan_all_states"] = len(live)
    return out


def bench_reproduce(extra: list[str]) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        for label in ("cold_cache", "warm_cache"):
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "planner.cli", "reproduce", "--out", str(Path(tmp) / label),
                                "--cache", str(cache), *extra], capture_output=True, text=True)
            out[f"reproduce_{label}_s"] = time.perf_counter() - t
            out[f"reproduce_{label}_rc"] = r.returncode
            if r.returncode:
                out[f"reproduce_{label}_stderr"] = r.stderr[-2000:]
            else:
                res = json.loads((Path(tmp) / label / "results.json").read_text())
                out[f"reproduce_{label}_stages"] = res["stage_seconds"]
                out[f"reproduce_{label}_pages_bytes"] = {k: v.get("size_bytes") for k, v in res.get("pages", {}).items()
                                                         if isinstance(v, dict)}
                out[f"reproduce_{label}_failed"] = res.get("failed_stages", {})
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="repetitions of each solve timing (median)")
    ap.add_argument("--cache", default=None, help="model cache folder (default ~/.cache/stmplan)")
    ap.add_argument("--model", default=None, help="benchmark this model file instead of the cached extraction")
    ap.add_argument("--samples", type=int, default=1, help="K of the cached SCARA extraction (default 1)")
    ap.add_argument("--reproduce", action="store_true", help="also time `stmplan reproduce` (cold and warm cache)")
    ap.add_argument("--quick", action="store_true", help="with --reproduce: time `stmplan reproduce --quick`")
    ap.add_argument("--result-name", default=None, help="results/<name>.json (default bench_plan)")
    add_result_options(ap)
    args = ap.parse_args(argv)
    r = Result(args.result_name or "bench_plan", "benchmarks/bench_plan.py", argv,
               {"repeat": args.repeat, "model": args.model, "samples": args.samples, "reproduce": args.reproduce,
                "quick": args.quick,
                "timing": f"wall clock, median of {args.repeat} solves and of 5 x 200 plan calls; reproduce: one "
                          "fresh process each, cold then warm model cache"}, provisional=args.quick)
    res = bench_planner(args.repeat, args.cache, args.model, args.samples)
    r.table(f"Planning API on {res['model']}",
            ["states", "solve method", "solve full", "Planner(model)", "Planner(model, reduce=True)", "reduced to",
             "plan (0.28, 0.28)", "plan (0.49, 0.28)", "plan, mean over every live state"],
            [[res["n_states"], res["solve_method"], f"{res['solve_full_s'] * 1e3:.2f} ms",
              f"{res['planner_full_s'] * 1e3:.2f} ms", f"{res['planner_reduced_s'] * 1e3:.1f} ms",
              f"({', '.join(res['reduced_kept'])}), {res['n_states_reduced']} states",
              f"{res['plan_fig7_us']:.0f} us", f"{res['plan_fig8_us']:.0f} us",
              f"{res['plan_all_states_us']:.0f} us ({res['n_plan_all_states']} states)"]])
    if args.reproduce:
        res.update(bench_reproduce(["--quick"] if args.quick else []))
        r.table("`stmplan reproduce" + (" --quick" if args.quick else "") + "` in a fresh process",
                ["model cache", "wall s", "exit code", "failed stages"],
                [[label.split("_")[0], f"{res[f'reproduce_{label}_s']:.1f}", res[f"reproduce_{label}_rc"],
                  ", ".join(res.get(f"reproduce_{label}_failed", {})) or "-"] for label in ("cold_cache", "warm_cache")])
        if not args.quick:
            r.target("`stmplan reproduce` from a cold model cache", res["reproduce_cold_cache_s"], "<", 300.0, unit="s")
        pages = res.get("reproduce_cold_cache_pages_bytes") or {}
        if pages:
            r.target("largest Meshcat page", max(pages.values()) / 1e6, "<", 20.0, unit="MB")
    r.figures = res
    for t in r.tables:
        print(f"### {t['title']}\n")
        print("| " + " | ".join(t["columns"]) + " |\n|" + "---|" * len(t["columns"]))
        print("\n".join("| " + " | ".join(map(str, row)) + " |" for row in t["rows"]) + "\n")
    r.write(args.result_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
