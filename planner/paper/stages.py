"""The stages of ``stmplan reproduce`` (:mod:`planner.paper.pipeline` runs them in order).

Each stage takes the run's options and what earlier stages made, and returns the JSON-able part of
``results.json`` it is responsible for; the figures it draws are written under the output folder.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import reduction
from models._atomic import atomic_write_text
from models.maze import paper_maze
from models.scara.closed_loop import run_closed_loop
from models.scara.config import wall_rectangles
from models.scara.extract import cached_model, config_from_meta
from models.scara.figures import plot_cost_distribution, plot_motion, plot_scara_study
from models.scara.pages import write_scara_animations
from models.scara.plans import refine_plan, refined_json
from models.solvers import solve
from planner.api import Planner, PlannerOptions
from planner.figures_learning import plot_fig3, plot_ratio_vs_n
from planner.learning.study import LearningStudyOptions, learning_study, maze_vi_study
from planner.paper.claims import PAPER
from planner.paper.options import ReproduceOptions
from planner.paper.scara_study import ScaraNStudyOptions, ScaraStudyOptions, scara_n_study, scara_study
from reduction.project import cost_distribution

__all__ = ["STARTS", "scara_figures", "fig3", "reduce_stage", "plan_stage", "drake_stage", "maze_stage", "scara_study_stage",
           "scara_n_stage", "statistical_stage", "crossing_text"]

#: The paper's two starts (Figs. 7 and 8).
STARTS = {"fig7": {"x": 0.28, "y": 0.28}, "fig8": {"x": 0.49, "y": 0.28}}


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


def _plan_json(plan) -> dict:
    d = plan.to_json()
    d.pop("states", None)
    return d


def reduce_stage(model, planner, out: Path):
    """The reduced planner (smallest verified reduction) and its JSON row; writes ``reduction_k1.txt``."""

    rplanner = Planner(model, PlannerOptions(reduce=True))
    rep = rplanner.reduction
    d = {**rep.to_json(candidates=False), "paper_candidate": _paper_candidate(rep, model),
         "planner_seconds": rplanner.solve_seconds, "reduced_solve_seconds": rplanner.result.stats.seconds,
         "J_equal": bool(np.array_equal(rplanner.J, planner.J))}
    atomic_write_text(out / "reduction_k1.txt", rep.table() + "\n")
    return rplanner, d


def plan_stage(planner, rplanner) -> dict[str, Any]:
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


def drake_stage(o: ReproduceOptions, planner, out: Path) -> dict[str, Any]:
    """Figs. 6-8 (PNG), both plans executed closed loop (and refined), and the Meshcat pages fig7/fig8.html."""

    figs = scara_figures(planner, out, refine=o.refine, log=o.log)
    execution = {}
    for name in STARTS:
        ex = figs[name]["execution"]
        d = {**ex.to_json(),
             "same_cells_as_plan": [list(c) for c in ex.cells] == [list(c) for c in figs[name]["plan"].cell_indices]}
        ref, rp = figs[name]["refined"], figs[name]["replay"]
        if ref is not None:
            d["refined"] = refined_json(ref, rp)
        execution[name] = d
    pages = write_scara_animations(planner, out, refine=o.refine, execute=True, starts=STARTS, log=o.log)
    return {"figures": {k: str(v) for k, v in figs["paths"].items()}, "execution": execution,
            "pages": {k: v.to_json() for k, v in pages.items()}}


def fig3(out: Path, *, runs: int, seed: int = 0, workers: int | None = None):
    """The paper's Fig. 3: the maze Q-learning study at its documented defaults, drawn; ``(study, png path)``."""
    # The learning study's documented defaults (its choice of the settings the paper leaves open).
    study = learning_study(LearningStudyOptions(runs=runs, seed=seed, workers=workers))
    return study, plot_fig3(study, Path(out) / "fig3_maze_qlearning.png")


def maze_stage(o: ReproduceOptions, out: Path) -> dict[str, Any]:
    maze = paper_maze()
    sol = solve(maze)
    idx = maze.state_index
    J = np.full((3, 3, 3), np.nan)
    J[tuple(idx.T)] = sol.J
    eq4 = bool(all(np.array_equal(J[:, :, z], np.asarray(PAPER["eq4_J"], dtype=float)) for z in range(3)))
    vi = maze_vi_study(seed=o.seed)
    study, path = fig3(out, runs=o.resolved("maze_runs"), seed=o.seed, workers=o.workers)
    return {"eq4_equal": eq4, "J_iz1": J[:, :, 0].tolist(), "vi": vi, "study": study.to_json(), "fig3": str(path)}


def scara_study_stage(o: ReproduceOptions, model, out: Path) -> dict[str, Any]:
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


def scara_n_stage(o: ReproduceOptions, levels: tuple[int, ...], out: Path) -> dict[str, Any]:
    r = scara_n_study(ScaraNStudyOptions(levels=levels, study=ScaraStudyOptions(runs=o.resolved("scara_runs"),
                                                                               seed=o.seed, workers=o.workers),
                                         cache_dir=None if o.cache_dir is None else str(o.cache_dir),
                                         workers=o.workers))
    path = plot_ratio_vs_n(r, out / "scara_ratio_vs_n.png")
    return {**r.to_json(), "figure": str(path), "crossing": {k: r.crossing(k) for k in r.settings.get(
        "readings", ("separate", "derived"))}}


def crossing_text(c: dict) -> str:
    if c["crosses"]:
        return f"{c['reading']}: median ratio reaches {c['mark']:g} at N = {c['state_ratio']:g} ({c['median']:.1f})"
    largest = c['largest_median']
    return (f"{c['reading']}: median ratio never reaches {c['mark']:g} (largest "
            f"{'-' if largest is None else f'{largest:.1f}'})")


def statistical_stage(o: ReproduceOptions, config, k: int, out: Path) -> dict[str, Any]:
    cached = cached_model(config, samples=k, seed=o.seed, cache_dir=o.cache_dir, workers=o.workers,
                          progress=o.progress, log=o.log)
    model, cpath, hit = cached.model, cached.path, cached.hit
    model.save(out / f"scara_k{k}.npz")
    rep = reduction.search(model, mode="statistical")
    atomic_write_text(out / f"reduction_k{k}.txt", rep.table() + "\n")
    d = {**rep.to_json(candidates=True), "paper_candidate": _paper_candidate(rep, model), "samples": k, "cache": str(cpath), "cache_hit": hit,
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
            d = c.to_json()
            if c.worst_pair is not None:
                i, j = c.worst_pair
                d["worst_pair_labels"] = [model.state_label(int(i)), model.state_label(int(j))]
                d["worst_control_name"] = model.actions[int(c.worst_control)] if c.worst_control >= 0 else None
            return d
    return None
