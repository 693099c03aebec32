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
``report.md`` (:mod:`planner.report`: the paper's numbers beside ours, each row with a verdict computed
from ``results.json``). Every number in the report is measured in the run that writes it. The model
cache is :mod:`planner.cache`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from planner.cache import cache_key, cached_extract, default_cache_dir, package_versions
from planner.report import PAPER, render_report, to_jsonable

__all__ = ["ReproduceOptions", "run_reproduce", "cached_extract", "cache_key", "default_cache_dir",
           "scara_figures", "render_report", "PAPER"]

#: The paper's two starts (Figs. 7 and 8).
STARTS = {"fig7": {"x": 0.28, "y": 0.28}, "fig8": {"x": 0.49, "y": 0.28}}


@dataclass(frozen=True)
class ReproduceOptions:
    """Settings of :func:`run_reproduce`.

    Attributes
    ----------
    out : Path
        Output folder (figures, ``report.md``, ``results.json``, the models used).
    quick : bool
        Smaller studies and no K = 8 model (a smoke run, about a minute).
    cache_dir : Path or None
        Extracted models are cached here (default :func:`default_cache_dir`).
    seed : int
        Seed of the extraction samples and of the learning studies.
    workers : int or None
        Worker processes for extraction and the studies (default: all cores).
    maze_runs : int or None
        Paired runs of the maze Q-learning study (default 200; quick 40).
    scara_runs : int or None
        Paired runs of the SCARA study (default 10; quick 4).
    stat_samples : int or None
        K of the model for the statistical reduction (default 8; quick: skipped). 0 skips it.
    scara_n_levels : tuple of int or None
        Alpha level counts of the 9-D / 4-D ratio-against-N study (default (3, 7, 13); quick: skipped).
        ``()`` skips it.
    refine : bool
        Refine the plans with CasADi and replay them in Drake.
    progress : bool
        Show the extraction's progress bar (stderr).
    log : callable
        Where progress lines go (default ``print``).
    """

    out: Path = Path("out")
    quick: bool = False
    cache_dir: Path | None = None
    seed: int = 0
    workers: int | None = None
    maze_runs: int | None = None
    scara_runs: int | None = None
    stat_samples: int | None = None
    scara_n_levels: tuple[int, ...] | None = None
    refine: bool = True
    progress: bool = True
    log: Callable[[str], None] = field(default=print, compare=False)

    def resolved(self, name: str) -> int:
        """A size option after applying the ``quick`` defaults."""
        defaults = {"maze_runs": (200, 40), "scara_runs": (10, 4), "stat_samples": (8, 0)}
        v = getattr(self, name)
        return int(defaults[name][1 if self.quick else 0] if v is None else v)


# ------------------------------------------------------------------ figures
def _goal_xy(config) -> tuple[float, float]:
    g = config.grid
    return (g.x_values()[g.goal[0] - 1], g.y_values()[g.goal[1] - 1])


def _zoom(config) -> tuple[float, float, float, float]:
    w = config.walls
    return (w.floor_x[0] - 0.025, w.floor_y[0] - 0.025, w.floor_x[1] + 0.025, w.slot_end_y + 0.03)


def scara_figures(planner, out: Path, *, simulator=None, refine: bool = True, names: tuple[str, ...] = ("fig6", "fig7", "fig8"),
                  log: Callable[[str], None] = print) -> dict[str, Any]:
    """Figs. 6, 7 and 8 of a SCARA planner: cost distribution, and the two motions executed closed loop in Drake.

    Returns a dict with the written paths and, per motion, the plan, the execution and the refinement.
    """
    from models.scara.closed_loop import run_closed_loop
    from models.scara.config import wall_rectangles
    from models.scara.extract import config_from_meta
    from models.scara.figures import cost_distribution, plot_cost_distribution, plot_motion

    out = Path(out)
    config = config_from_meta(planner.model.meta)
    walls = wall_rectangles(config)
    result: dict[str, Any] = {"paths": {}}
    if "fig6" in names:
        dist = cost_distribution(planner.model, planner.J)
        result["fig6_distribution"] = dist
        result["paths"]["fig6"] = plot_cost_distribution(dist, out / "fig6_cost_distribution.png", walls=walls,
                                                         goal=_goal_xy(config))
    for name, start in STARTS.items():
        if name not in names:
            continue
        if simulator is None:
            from models.scara.plant import ScaraSimulator

            simulator = ScaraSimulator(config)
        plan = planner.plan(start)
        ex = run_closed_loop(plan.policy, start, config=config, grid=planner.model.grid, simulator=simulator)
        refined = replay = None
        if refine:
            from models.scara.plans import refine_plan  # casadi is required: a broken install fails here

            refined, replay = refine_plan(plan, config)
            log(f"      {name}: refinement " + ("succeeded" if refined.success else f"failed ({refined.reason})"))
        where = f"({start['x']:.2f}, {start['y']:.2f})"
        status = "reached the goal" if ex.reached else f"stopped ({ex.reason})"
        fig = "Fig. 7" if name == "fig7" else "Fig. 8"
        title = (f"{fig}: from {where}, planned {plan.steps} steps; executed closed loop in Drake: "
                 f"{status} in {ex.steps} steps")
        path = out / f"{name}_motion_{start['x']:.2f}_{start['y']:.2f}.png".replace("0.", "0")
        result["paths"][name] = plot_motion(
            ex.q, ex.peg_xy, path, config=config, walls=walls,
            peg_radius=config.arm.peg_radius, goal=_goal_xy(config),
            refined_xy=_refined_xy(refined),
            title=title, zoom=_zoom(config), controls=ex.controls)
        result[name] = {"plan": plan, "execution": ex, "refined": refined, "replay": replay}
    return result


def _refined_xy(refined):
    """Dense peg path of a successful refinement (the Hermite motion the replay tracks), else None."""
    if refined is None or not refined.success:
        return None
    if hasattr(refined, "resample"):
        return refined.resample(10)[2]
    return refined.peg_path


# ------------------------------------------------------------------ the pipeline
class _Stages:
    def __init__(self, total: int, log: Callable[[str], None]) -> None:
        self.total, self.k, self.log = total, 0, log
        self.times: dict[str, float] = {}
        self.t0 = time.perf_counter()

    def start(self, name: str, text: str) -> None:
        self.k += 1
        self.name, self.ts = name, time.perf_counter()
        self.log(f"[{self.k}/{self.total}] {text} ...")

    def done(self, text: str = "") -> None:
        dt = time.perf_counter() - self.ts
        self.times[self.name] = round(dt, 3)
        self.log(f"      {text + ' ' if text else ''}({dt:.1f} s)")


def _plan_json(plan) -> dict:
    d = plan.to_json()
    d.pop("states", None)
    return d


def run_reproduce(options: ReproduceOptions | None = None) -> dict[str, Any]:
    """Run the whole reproduction; returns the results dict also written to ``results.json``."""
    from models.scara.config import ScaraConfig
    from planner.api import Planner
    from planner.solvers import solve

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
    model, cpath, hit = cached_extract(config, samples=1, seed=o.seed, cache_dir=o.cache_dir, workers=o.workers,
                                       progress=o.progress)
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
    rplanner, res["reduction"] = _reduce_stage(model, planner, out)
    red = res["reduction"]
    st.done(f"kept {red['kept']}, dropped {red['dropped']}, {red['n_states_full']} -> {red['n_states_reduced']} "
            f"states, verified={red['verified']}")

    st.start("plan", "plan from (0.28, 0.28) and (0.49, 0.28)")
    res["plans"] = _plan_stage(planner, rplanner)
    st.done(", ".join(f"{k}: {v['steps']} steps" for k, v in res["plans"].items()))

    st.start("drake", "execute both plans closed loop in Drake" + (" and refine them with CasADi" if o.refine else "")
             + "; Meshcat pages fig7.html and fig8.html")
    res.update(_drake_stage(o, planner, out))
    st.done(", ".join(f"{k}: {'goal' if v['reached'] else v['reason']} in {v['steps']} steps"
                      for k, v in res["execution"].items()))

    st.start("maze", f"maze: Eq. 4, value-iteration backups, Q-learning study ({o.resolved('maze_runs')} paired runs)")
    res["maze"] = _maze_stage(o, out)
    m = res["maze"]
    st.done(f"Eq. 4 {'equal' if m['eq4_equal'] else 'DIFFERENT'}; Q-learning ratio mean {m['study']['ratio']['mean']:.1f}")

    st.start("scara_study", f"SCARA Q-learning 9-D vs 4-D ({o.resolved('scara_runs')} paired runs)")
    res["scara_study"] = _scara_study_stage(o, model, out)
    r = res["scara_study"]["ratio"]
    st.done(f"ratio mean {r['mean']:.1f} (min {r['min']:.1f}, max {r['max']:.1f}, n={r['n']})")

    if n_levels:
        st.start("scara_n", f"SCARA 9-D / 4-D ratio against the state ratio N (alpha levels {list(n_levels)})")
        res["scara_n"] = _scara_n_stage(o, n_levels, out)
        st.done("; ".join(_crossing_text(c) for c in res["scara_n"]["crossing"].values()))
    if stat_k:
        st.start("statistical", f"statistical reduction on a model sampled with K={stat_k}")
        res["statistical"] = _statistical_stage(o, config, stat_k, out)
        s = res["statistical"]
        st.done(f"kept {s['kept']}, verified={s['verified']}")
    res["stage_seconds"] = st.times
    res["total_seconds"] = round(time.perf_counter() - st.t0, 2)
    data = to_jsonable(res)
    (out / "results.json").write_text(json.dumps(data, indent=2) + "\n")
    (out / "report.md").write_text(render_report(data))  # derived from exactly what results.json holds
    log(f"done in {res['total_seconds']:.1f} s: {out / 'report.md'}")
    return res


def _reduce_stage(model, planner, out: Path):
    """The reduced planner (smallest verified reduction) and its JSON row; writes ``reduction_k1.txt``."""
    from planner.api import Planner, PlannerOptions

    rplanner = Planner(model, PlannerOptions(reduce=True))
    rep = rplanner.reduction
    d = {**rep.as_dict(candidates=False), "paper_candidate": _paper_candidate(rep, model),
         "planner_seconds": rplanner.solve_seconds, "reduced_solve_seconds": rplanner.result.stats.seconds,
         "J_equal": bool(np.array_equal(rplanner.J, planner.J))}
    (out / "reduction_k1.txt").write_text(rep.table() + "\n")
    return rplanner, d


def _plan_stage(planner, rplanner) -> dict[str, Any]:
    """Both starts' plans on the full and the reduced model, and the time of one ``plan`` call."""
    plans = {}
    for name, start in STARTS.items():
        p_full, p_red = planner.plan(start), rplanner.plan(start)
        t = time.perf_counter()
        for _ in range(100):
            planner.plan(start)
        per_call = (time.perf_counter() - t) / 100
        plans[name] = {"start": start, **_plan_json(p_full), "reduced_same_path": p_full.states == p_red.states,
                       "reduced_steps": p_red.steps, "plan_call_seconds": per_call}
    return plans


def _drake_stage(o: ReproduceOptions, planner, out: Path) -> dict[str, Any]:
    """Figs. 6-8 (PNG), both plans executed closed loop (and refined), and the Meshcat pages fig7/fig8.html."""
    from models.scara.pages import page_json, write_scara_animations

    figs = scara_figures(planner, out, refine=o.refine, log=o.log)
    execution = {}
    for name in STARTS:
        ex = figs[name]["execution"]
        d = {"reached": ex.reached, "steps": ex.steps, "reason": ex.reason, "controls": list(ex.controls),
             "penalties": ex.penalties, "all_settled": all(ex.settled), "sim_time": ex.sim_time,
             "seconds": ex.seconds, "peg_xy": np.round(ex.peg_xy, 5).tolist(),
             "same_cells_as_plan": [list(c) for c in ex.cells] == [list(c) for c in figs[name]["plan"].cell_indices]}
        ref, rp = figs[name]["refined"], figs[name]["replay"]
        if ref is not None:
            from models.scara.plans import refined_json

            d["refined"] = refined_json(ref, rp)
        execution[name] = d
    pages = write_scara_animations(planner, out, refine=o.refine, execute=True, starts=STARTS, log=o.log)
    return {"figures": {k: str(v) for k, v in figs["paths"].items()}, "execution": execution,
            "pages": {k: page_json(v) for k, v in pages.items()}}


def _maze_stage(o: ReproduceOptions, out: Path) -> dict[str, Any]:
    from models.maze import paper_maze
    from planner.figures_learning import plot_fig3
    from planner.learning.study import LearningStudyOptions, learning_study, maze_vi_study
    from planner.solvers import solve

    maze = paper_maze()
    sol = solve(maze)
    idx = maze.state_index
    J = np.full((3, 3, 3), np.nan)
    J[tuple(idx.T)] = sol.J
    eq4 = bool(all(np.array_equal(J[:, :, z], np.asarray(PAPER["eq4_J"], dtype=float)) for z in range(3)))
    vi = maze_vi_study(seed=o.seed)
    # The learning study's documented defaults (its choice of the settings the paper leaves open).
    study = learning_study(LearningStudyOptions(runs=o.resolved("maze_runs"), seed=o.seed, workers=o.workers))
    path = plot_fig3(study, out / "fig3_maze_qlearning.png")
    return {"eq4_equal": eq4, "J_iz1": J[:, :, 0].tolist(), "vi": vi, "study": study.to_json(), "fig3": str(path)}


def _scara_study_stage(o: ReproduceOptions, model, out: Path) -> dict[str, Any]:
    from models.scara.figures import plot_scara_study
    from models.scara.study import ScaraStudyOptions, scara_study

    r = scara_study(model, ScaraStudyOptions(runs=o.resolved("scara_runs"), seed=o.seed, workers=o.workers))
    path = plot_scara_study(r, out / "scara_qlearning_9d_vs_4d.png")
    # The other reading of "learning in the reduced space": Eq. 6 on the 9-D table after every episode.
    d = scara_study(model, ScaraStudyOptions(runs=o.resolved("scara_runs"), seed=o.seed, workers=o.workers,
                                             reduced="derived"))
    dpath = plot_scara_study(d, out / "scara_qlearning_9d_vs_4d_derived.png")
    # Sensitivity to the exploration rate (the paper does not give it); epsilon 0.1 is the runs above.
    sens = [{"epsilon": r.settings["epsilon"], "reduced": x.settings["reduced"], "ratio": x.ratio} for x in (r, d)]
    if not o.quick:
        for eps in (0.2, 0.3):
            for reading in ("separate", "derived"):
                x = scara_study(model, ScaraStudyOptions(runs=o.resolved("scara_runs"), seed=o.seed, workers=o.workers,
                                                         reduced=reading, epsilon=eps))
                sens.append({"epsilon": eps, "reduced": reading, "ratio": x.ratio})
    return {**r.to_json(), "figure": str(path), "derived": {**d.to_json(), "figure": str(dpath)}, "sensitivity": sens}


def _scara_n_stage(o: ReproduceOptions, levels: tuple[int, ...], out: Path) -> dict[str, Any]:
    from models.scara.study import ScaraNStudyOptions, ScaraStudyOptions, scara_n_study
    from planner.figures_learning import plot_ratio_vs_n

    r = scara_n_study(ScaraNStudyOptions(levels=levels, study=ScaraStudyOptions(runs=o.resolved("scara_runs"),
                                                                               seed=o.seed, workers=o.workers),
                                         cache_dir=None if o.cache_dir is None else str(o.cache_dir),
                                         workers=o.workers))
    path = plot_ratio_vs_n(r, out / "scara_ratio_vs_n.png")
    return {**r.to_json(), "figure": str(path), "crossing": {k: r.crossing(k) for k in r.settings.get(
        "readings", ("separate", "derived"))}}


def _crossing_text(c: dict) -> str:
    if c["crosses"]:
        return f"{c['reading']}: median ratio reaches {c['mark']:g} at N = {c['state_ratio']:g} ({c['median']:.1f})"
    largest = c['largest_median']
    return (f"{c['reading']}: median ratio never reaches {c['mark']:g} (largest "
            f"{'-' if largest is None else f'{largest:.1f}'})")


def _statistical_stage(o: ReproduceOptions, config, k: int, out: Path) -> dict[str, Any]:
    import reduction
    from planner.api import Planner

    model, cpath, hit = cached_extract(config, samples=k, seed=o.seed, cache_dir=o.cache_dir, workers=o.workers,
                                       progress=o.progress)
    model.save(out / f"scara_k{k}.npz")
    rep = reduction.search(model, mode="statistical")
    (out / f"reduction_k{k}.txt").write_text(rep.table() + "\n")
    d = {**rep.as_dict(candidates=True), "paper_candidate": _paper_candidate(rep, model), "samples": k, "cache": str(cpath), "cache_hit": hit,
         "n_states": model.n_states, "deterministic": model.is_deterministic,
         "extract_seconds": model.meta.get("run", {}).get("seconds")}
    try:
        p = Planner(model)
        d["plans"] = {name: {"steps": pl.steps, "expected_cost": pl.expected_cost, "probability": pl.probability}
                      for name, pl in ((n, p.plan(s)) for n, s in STARTS.items())}
    except ValueError as exc:
        d["plans"] = {"error": str(exc)}
        return d
    # The K-sample model's policy on the live simulator (closed loop, from the cell centres).
    from models.scara.closed_loop import run_closed_loop
    from models.scara.plant import ScaraSimulator

    sim = ScaraSimulator(config)
    d["execution"] = {}
    for name, start in STARTS.items():
        ex = run_closed_loop(p.policy, start, config=config, grid=model.grid, simulator=sim)
        d["execution"][name] = {"reached": ex.reached, "steps": ex.steps, "reason": ex.reason}
    return d


def _paper_candidate(rep, model) -> dict | None:
    """The search's row for the paper's reduced space ``(x, y, fx, fy)``, with the worst pair labelled."""
    for c in rep.candidates:
        if tuple(c.kept) == tuple(PAPER["scara_kept"]):
            d = c.as_dict()
            if c.worst_pair is not None:
                i, j = c.worst_pair
                d["worst_pair_labels"] = [model.state_label(int(i)), model.state_label(int(j))]
                d["worst_control_name"] = model.actions[int(c.worst_control)] if c.worst_control >= 0 else None
            return d
    return None
