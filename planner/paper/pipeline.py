"""``stmplan reproduce``: the paper end to end on the embedded defaults.

Stages (each prints one progress line and is timed):

1. extract the SCARA model by sampling Drake (K = 1, cell centres), or reuse a cached file
   whose provenance (configuration, K, seed, package versions, source digest) is identical;
2. solve it exactly and build the :class:`~planner.api.Planner`;
3. search for the smallest verified reduction (paper IV.B) and plan on it;
4. plan from the paper's two starts (Figs. 7 and 8);
5. execute both plans closed loop on the live Drake simulator;
6. refine both peg paths with CasADi and replay them in Drake (when available);
7. the maze: Eq. 4, the value-iteration backup ratio and the Q-learning study (Fig. 3);
8. the SCARA learning study, 9-D against 4-D (paper IV.C);
9. the statistical reduction on a model sampled with K = 8 (skipped by ``quick``);

then every figure (PNG), the Meshcat pages ``fig7.html`` and ``fig8.html``, ``results.json`` and
``report.md`` (:mod:`planner.paper.report`: the paper's numbers beside ours, each row with a verdict computed
from ``results.json``). Every number in the report is measured in the run that writes it. The model
cache is :mod:`models.cache`.

Stages 1-4 make what every later stage needs: their failure ends the run. A later stage that fails
(Drake, the maze, the studies, the statistical reduction) leaves ``{"error": "..."}`` as its part of
``results.json``, the run goes on, and ``report.md`` shows the claims it would have measured as
``differs`` with the error; ``results["failed_stages"]`` names them (``stmplan reproduce`` then exits
non-zero).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from models._atomic import atomic_write_text
from models.cache import package_versions
from models.jsonable import jsonable
from models.scara.config import ScaraConfig
from models.scara.extract import cached_model
from models.solvers import solve
from planner.api import Planner
from planner.paper.claims import PAPER
from planner.paper.options import ReproduceOptions
from planner.paper.report import render_report
from planner.paper.stages import (
    STARTS,
    crossing_text,
    drake_stage,
    maze_stage,
    plan_stage,
    reduce_stage,
    scara_n_stage,
    scara_study_stage,
    statistical_stage,
)

__all__ = ["ReproduceOptions", "run_reproduce"]


# ------------------------------------------------------------------ the pipeline
class _Stages:
    def __init__(self, total: int, log: Callable[[str], None]) -> None:
        self.total, self.k, self.log = total, 0, log
        self.times: dict[str, float] = {}
        self.failed: dict[str, str] = {}
        self.t0 = time.perf_counter()

    def start(self, name: str, text: str) -> None:
        self.k += 1
        self.name, self.ts = name, time.perf_counter()
        self.log(f"[{self.k}/{self.total}] {text} ...")

    def done(self, text: str = "") -> None:
        dt = time.perf_counter() - self.ts
        self.times[self.name] = round(dt, 3)
        self.log(f"      {text + ' ' if text else ''}({dt:.1f} s)")

    def run(self, name: str, text: str, stage: Callable[[], Any], summary: Callable[[Any], str]) -> Any:
        """One stage that may fail without ending the run: its value, or ``{"error": ...}`` (logged, remembered)."""
        self.start(name, text)
        try:
            value = stage()
        except Exception as exc:  # noqa: BLE001 - any failure of a stage is reported, not hidden
            message = " ".join(f"{type(exc).__name__}: {exc}".split())
            self.failed[name] = message
            self.done(f"FAILED: {message[:300]}")
            return {"error": message}
        self.done(summary(value))
        return value


def run_reproduce(options: ReproduceOptions | None = None) -> dict[str, Any]:
    """Run the whole reproduction; returns the results dict also written to ``results.json``."""

    o = options or ReproduceOptions()
    log = o.log
    out = Path(o.out)
    out.mkdir(parents=True, exist_ok=True)
    stat_k = o.resolved("stat_samples")
    n_levels = (() if o.quick else (3, 7, 13)) if o.scara_n_levels is None else tuple(o.scara_n_levels)
    st = _Stages(7 + bool(stat_k) + bool(n_levels), log)
    res: dict[str, Any] = {"paper": PAPER, "options": {k: (str(v) if isinstance(v, Path) else v)
                                                       for k, v in asdict(o).items() if k != "log"}}
    res["options"].update(maze_runs=o.resolved("maze_runs"), scara_runs=o.resolved("scara_runs"), stat_samples=stat_k,
                          scara_n_levels=list(n_levels))
    res["versions"] = package_versions()
    config = ScaraConfig()

    st.start("extract", "SCARA model: extract by sampling Drake (K=1, cell centres) or reuse the cache")
    cached = cached_model(config, samples=1, seed=o.seed, cache_dir=o.cache_dir, workers=o.workers,
                          progress=o.progress, log=log)
    model, cpath, hit = cached.model, cached.path, cached.hit
    model.save(out / "scara_k1.npz")
    res["model"] = {"n_states": model.n_states, "n_actions": model.n_actions, "deterministic": model.is_deterministic,
                    "cache": str(cpath), "cache_hit": hit, "extract_seconds": model.meta.get("run", {}).get("seconds"),
                    "n_failures": model.meta.get("n_failures"), "clipped": model.meta.get("clipped"),
                    "not_settled": model.meta.get("not_settled")}
    st.done(f"{model.n_states} states, {'cache hit' if hit else 'extracted'}: {cpath}")

    st.start("solve", "solve the SCARA model exactly")
    fresh = solve(model)
    planner = Planner(model)
    res["solve"] = {"method": fresh.method, "seconds": fresh.stats.seconds, "planner_seconds": planner.solve_seconds,
                    "n_finite": int(np.isfinite(planner.J).sum()),
                    "J_start": {k: float(planner.J[planner.start_state(s)]) for k, s in STARTS.items()}}
    st.done(f"method {fresh.method}, {fresh.stats.seconds * 1e3:.1f} ms")

    st.start("reduce", "reduce: search every coordinate subset, verify the lifted policy (paper IV.B)")
    rplanner, res["reduction"] = reduce_stage(model, planner, out)
    red = res["reduction"]
    st.done(f"kept {red['kept']}, dropped {red['dropped']}, {red['n_states_full']} -> {red['n_states_reduced']} "
            f"states, verified={red['verified']}" + (f" by the {red['check']}" if red.get("check") else ""))

    st.start("plan", "plan from (0.28, 0.28) and (0.49, 0.28)")
    res["plans"] = plan_stage(planner, rplanner)
    st.done(", ".join(f"{k}: {v['steps']} steps" for k, v in res["plans"].items()))

    _later_stages(o, st, res, model, planner, config, out, n_levels, stat_k)
    res["stage_seconds"] = st.times
    res["failed_stages"] = dict(st.failed)
    res["total_seconds"] = round(time.perf_counter() - st.t0, 2)
    data = jsonable(res)
    atomic_write_text(out / "results.json", json.dumps(data, indent=2) + "\n")  # complete or absent (a full disk)
    atomic_write_text(out / "report.md", render_report(data))  # derived from exactly what results.json holds
    log(f"done in {res['total_seconds']:.1f} s: {out / 'report.md'}"
        + (f" (failed stages: {', '.join(st.failed)})" if st.failed else ""))
    return res


def _later_stages(o: ReproduceOptions, st: _Stages, res: dict, model, planner, config, out: Path,
                  n_levels: tuple[int, ...], stat_k: int) -> None:
    """Stages 5 on: each may fail alone (its part of ``res`` is then ``{"error": ...}``)."""
    drake = st.run("drake", "execute both plans closed loop in Drake"
                   + (" and refine them with CasADi" if o.refine else "") + "; Meshcat pages fig7.html and fig8.html",
                   lambda: drake_stage(o, planner, out),
                   lambda d: ", ".join(f"{k}: {'goal' if v['reached'] else v['reason']} in {v['steps']} steps"
                                       for k, v in d["execution"].items()))
    res.update(drake if "error" not in drake else {"execution": drake, "figures": {}, "pages": {}})
    res["maze"] = st.run("maze", f"maze: Eq. 4, value-iteration backups, Q-learning study "
                         f"({o.resolved('maze_runs')} paired runs)", lambda: maze_stage(o, out),
                         lambda m: f"Eq. 4 {'equal' if m['eq4_equal'] else 'DIFFERENT'}; Q-learning ratio mean "
                                   f"{m['study']['ratio']['mean']:.1f}")
    res["scara_study"] = st.run("scara_study", f"SCARA Q-learning 9-D vs 4-D ({o.resolved('scara_runs')} paired runs)",
                                lambda: scara_study_stage(o, model, out),
                                lambda s: f"ratio mean {s['ratio']['mean']:.1f} (min {s['ratio']['min']:.1f}, max "
                                          f"{s['ratio']['max']:.1f}, n={s['ratio']['n']})")
    if n_levels:
        res["scara_n"] = st.run("scara_n", f"SCARA 9-D / 4-D ratio against the state ratio N (alpha levels "
                                f"{list(n_levels)})", lambda: scara_n_stage(o, n_levels, out),
                                lambda s: "; ".join(crossing_text(c) for c in s["crossing"].values()))
    if stat_k:
        def summary(s: dict) -> str:
            verdict = ("nothing dropped" if s["verified"] is None else
                       f"{'not rejected' if s['verified'] else 'rejected'} by the {s.get('check') or 'loss test'}")
            return f"kept {s['kept']}, {verdict}"

        res["statistical"] = st.run("statistical", f"statistical reduction on a model sampled with K={stat_k}",
                                    lambda: statistical_stage(o, config, stat_k, out), summary)
