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

then every figure (PNG), ``results.json`` and ``report.md`` with the paper's numbers beside ours.
Every number in the report is measured in the run that writes it.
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

__all__ = ["ReproduceOptions", "run_reproduce", "cached_extract", "cache_key", "default_cache_dir",
           "scara_figures", "PAPER"]

#: The paper's numbers (Senda, Fujii & Mano 2004) that the report puts beside ours.
PAPER = {
    "eq4_J": [[6, 5, 4], [7, 8, 3], [0, 1, 2]],
    "vi_ratio": 3.0,
    "fig3_ratio": "30 to 400, mean about 130 (200 runs)",
    "scara_kept": ["x", "y", "fx", "fy"],
    "scara_ratio": "about 30 or more",
    "fig7_steps": 6,
    "fig8_steps": 5,
}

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
    from planner.figures import cost_distribution, plot_cost_distribution, plot_motion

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
            try:
                from planner.plan_refine import refine_plan

                refined, replay = refine_plan(plan, config)
            except ImportError as exc:  # refinement not installed: the figure is still drawn
                log(f"      refinement unavailable: {exc}")
        where = f"({start['x']:.2f}, {start['y']:.2f})"
        status = "reached the goal" if ex.reached else f"stopped ({ex.reason})"
        fig = "Fig. 7" if name == "fig7" else "Fig. 8"
        title = (f"{fig}: from {where}, planned {plan.steps} steps; executed closed loop in Drake: "
                 f"{status} in {ex.steps} steps")
        path = out / f"{name}_motion_{start['x']:.2f}_{start['y']:.2f}.png".replace("0.", "0")
        result["paths"][name] = plot_motion(
            ex.q, ex.peg_xy, path, link_lengths=config.arm.link_lengths, base=config.arm.base, walls=walls,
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
    from planner.api import Planner, PlannerOptions
    from planner.solvers import solve

    o = options or ReproduceOptions()
    log = o.log
    out = Path(o.out)
    out.mkdir(parents=True, exist_ok=True)
    stat_k = o.resolved("stat_samples")
    st = _Stages(8 if stat_k else 7, log)
    res: dict[str, Any] = {"paper": PAPER, "options": {k: (str(v) if isinstance(v, Path) else v)
                                                       for k, v in asdict(o).items() if k != "log"}}
    res["options"].update(maze_runs=o.resolved("maze_runs"), scara_runs=o.resolved("scara_runs"), stat_samples=stat_k)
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
    rplanner = Planner(model, PlannerOptions(reduce=True))
    rep = rplanner.reduction
    res["reduction"] = {**rep.as_dict(candidates=False), "paper_candidate": _paper_candidate(rep, model),
                        "planner_seconds": rplanner.solve_seconds,
                        "reduced_solve_seconds": rplanner.result.stats.seconds,
                        "J_equal": bool(np.array_equal(rplanner.J, planner.J))}
    (out / "reduction_k1.txt").write_text(rep.table() + "\n")
    st.done(f"kept {list(rep.kept)}, dropped {list(rep.dropped)}, {rep.n_states_full} -> {rep.n_states_reduced} "
            f"states, verified={rep.verified}")

    st.start("plan", "plan from (0.28, 0.28) and (0.49, 0.28)")
    res["plans"] = {}
    for name, start in STARTS.items():
        p_full, p_red = planner.plan(start), rplanner.plan(start)
        t = time.perf_counter()
        for _ in range(100):
            planner.plan(start)
        per_call = (time.perf_counter() - t) / 100
        res["plans"][name] = {"start": start, **_plan_json(p_full), "reduced_same_path": p_full.states == p_red.states,
                              "reduced_steps": p_red.steps, "plan_call_seconds": per_call}
    st.done(", ".join(f"{k}: {v['steps']} steps" for k, v in res["plans"].items()))

    st.start("drake", "execute both plans closed loop in Drake" + (" and refine them with CasADi" if o.refine else ""))
    figs = scara_figures(planner, out, refine=o.refine, log=log)
    res["figures"] = {k: str(v) for k, v in figs["paths"].items()}
    res["execution"] = {}
    for name in STARTS:
        ex = figs[name]["execution"]
        d = {"reached": ex.reached, "steps": ex.steps, "reason": ex.reason, "controls": list(ex.controls),
             "penalties": ex.penalties, "all_settled": all(ex.settled), "sim_time": ex.sim_time,
             "seconds": ex.seconds, "peg_xy": np.round(ex.peg_xy, 5).tolist(),
             "same_cells_as_plan": [list(c) for c in ex.cells] == [list(c) for c in figs[name]["plan"].cell_indices]}
        ref, rp = figs[name]["refined"], figs[name]["replay"]
        if ref is not None:
            from planner.plan_refine import refined_json

            d["refined"] = refined_json(ref, rp)
        res["execution"][name] = d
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

    if stat_k:
        st.start("statistical", f"statistical reduction on a model sampled with K={stat_k}")
        res["statistical"] = _statistical_stage(o, config, stat_k, out)
        s = res["statistical"]
        st.done(f"kept {s['kept']}, verified={s['verified']}")
    res["stage_seconds"] = st.times
    res["total_seconds"] = round(time.perf_counter() - st.t0, 2)
    (out / "results.json").write_text(json.dumps(_jsonable(res), indent=2) + "\n")
    (out / "report.md").write_text(render_report(res))
    log(f"done in {res['total_seconds']:.1f} s: {out / 'report.md'}")
    return res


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
    from planner.figures import plot_scara_study
    from planner.scara_study import ScaraStudyOptions, scara_study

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


def _candidate_text(c: dict | None) -> str:
    if c is None:
        return "the search did not evaluate (x, y, fx, fy)"
    if c.get("verified"):
        return "invariant and verified"
    why = c.get("reason") or ("not values-invariant" if not c.get("values_invariant") else "not verified")
    pair = c.get("worst_pair_labels")
    where = f"; worst pair {pair[0]} vs {pair[1]} under `{c.get('worst_control_name')}`" if pair else ""
    vals = "J* and the optimal policy do not depend on the dropped coordinates" if c.get("values_invariant") else \
        "J* or the optimal policy depends on the dropped coordinates"
    return (f"rejected (model check: {why}, statistic {_f(c.get('statistic'))}, p {_f(c.get('p_value'))}{where}; "
            f"{vals})")


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else str(v)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


# ------------------------------------------------------------------ the report
def _f(v, nd: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    return f"{x:.{nd}g}" if np.isfinite(x) else str(x)


def _ratio_text(r: dict, runs: int) -> str:
    if not r.get("n"):
        return f"no run converged on both sides ({runs} runs)"
    return (f"{_f(r['min'])} to {_f(r['max'])}, mean {_f(r['mean'])}, median {_f(r['median'])} "
            f"({r['n']} of {runs} runs converged)")


def _deviations(res: dict[str, Any]) -> list[str]:
    """Plain statements of where this run differs from the paper (derived from the numbers, not typed in)."""
    out = []
    red, ss = res["reduction"], res["scara_study"]
    if tuple(red["kept"]) != tuple(PAPER["scara_kept"]):
        out.append(f"The reduction of the extracted model keeps `{tuple(red['kept'])}`, not the paper's "
                   f"`(x, y, fx, fy)`: {_candidate_text(red.get('paper_candidate'))}. Planning on the kept "
                   f"coordinates gives {'the same' if red.get('J_equal') else 'a DIFFERENT'} J as the full model.")
    if not ss["ratio"].get("n"):
        out.append("The separate 4-D Q-learner (a table over (x, y, fx, fy) only) converged in no run: on this model "
                   "(x, y, fx, fy) is not an exact reduction, so what the 4-D learner observes is not a Markov "
                   "process and its values cannot settle on the reduced J*.")
    dr, sr = ss["derived"]["ratio"], ss["ratio"]
    low = [(lbl, r) for lbl, r in (("separate", sr), ("derived", dr)) if r.get("n") and r["mean"] < 30]
    if low:
        said = " and ".join(f"{_f(r['mean'])} ({lbl} reading)" for lbl, r in low)
        out.append(f"The mean 9-D / 4-D Q-learning episode ratio is {said}, below the paper's 'about 30 or more' "
                   f"(single runs reach {_f(max(r['max'] for _, r in low))}); our 9-D model has "
                   f"{ss['n_states_full']} states against {ss['n_states_reduced']} in 4-D (alpha's 7 levels), a state "
                   f"ratio of {_f(ss['n_states_full'] / max(ss['n_states_reduced'], 1))}. See the epsilon table below.")
    st = res.get("statistical")
    if st and tuple(st["kept"]) != tuple(PAPER["scara_kept"]):
        out.append(f"On the model sampled with K={st['samples']} the statistical mode keeps `{tuple(st['kept'])}`: "
                   f"{_candidate_text(st.get('paper_candidate'))}.")
    for name, steps in (("fig7", PAPER["fig7_steps"]), ("fig8", PAPER["fig8_steps"])):
        e = res["execution"][name]
        if not e["reached"] or e["steps"] != steps:
            out.append(f"{name}: the Drake execution took {e['steps']} steps ({e['reason']}), the paper {steps}.")
    return out


def render_report(res: dict[str, Any]) -> str:
    """``report.md`` from the results dict of :func:`run_reproduce`."""
    m, red, plans, ex = res["maze"], res["reduction"], res["plans"], res["execution"]
    ss = res["scara_study"]
    vi_rows = {r["sweep"]: r for r in m["vi"]["rows"]}
    fr = m["study"]["ratio"]
    sr = ss["ratio"]
    dr = ss["derived"]["ratio"]
    lines = [
        "# stmplan reproduce: Senda, Fujii & Mano (IROS 2004), end to end",
        "",
        f"Total wall time {res['total_seconds']:.1f} s. Every number below was measured in this run "
        f"(`results.json` holds them all). Versions: "
        + ", ".join(f"{k} {v}" for k, v in res["versions"].items()) + ".",
        "",
        "## The paper's numbers beside ours",
        "",
        "| paper | claim | paper's number | ours |",
        "|---|---|---|---|",
        f"| Eq. 4 | maze `J*` for every `iz` | `{PAPER['eq4_J']}` | `{[[int(v) for v in r] for r in m['J_iz1']]}` "
        f"(equal for every iz: {_f(m['eq4_equal'])}) |",
        f"| III.F | value iteration, full / reduced backups | N = 3 | Jacobi {_f(vi_rows['jacobi']['ratio'])}, "
        f"Gauss-Seidel {_f(vi_rows['gauss_seidel']['ratio'])}, random order {_f(vi_rows['gauss_seidel_random']['ratio'])} |",
        f"| Fig. 3 | maze Q-learning, full / reduced episodes | {PAPER['fig3_ratio']} | "
        f"{_ratio_text(fr, m['study']['settings']['runs'])} |",
        f"| IV.B | SCARA 9-D reduces to | `(x, y, fx, fy)` conserving the optimal policy | "
        f"kept `{tuple(red['kept'])}`, dropped `{tuple(red['dropped'])}`, {red['n_states_full']} -> "
        f"{red['n_states_reduced']} states, verified by policy evaluation: {_f(red['verified'])} |",
        f"| IV.C | SCARA Q-learning, 9-D / 4-D episodes | {PAPER['scara_ratio']} | "
        f"{_ratio_text(sr, ss['settings']['runs'])}; separate 4-D learner |",
        f"| IV.C | same, 4-D by Eq. 6 on the 9-D table (derived reading) | {PAPER['scara_ratio']} | "
        f"{_ratio_text(dr, ss['derived']['settings']['runs'])} |",
        f"| Fig. 7 | steps from (0.28, 0.28) | {PAPER['fig7_steps']} | planned {plans['fig7']['steps']}, "
        f"executed in Drake {ex['fig7']['steps']} (goal reached: {_f(ex['fig7']['reached'])}) |",
        f"| Fig. 8 | steps from (0.49, 0.28) | {PAPER['fig8_steps']} | planned {plans['fig8']['steps']}, "
        f"executed in Drake {ex['fig8']['steps']} (goal reached: {_f(ex['fig8']['reached'])}) |",
    ]
    if "statistical" in res:
        s = res["statistical"]
        lines.append(f"| IV.B (ours) | reduction of a model sampled with K={s['samples']} (statistical mode, "
                     f"level {s['alpha']}) | - | kept `{tuple(s['kept'])}`, {s['n_states_full']} -> "
                     f"{s['n_states_reduced']} states, verified: {_f(s['verified'])}; (x, y, fx, fy): "
                     f"{_candidate_text(s.get('paper_candidate'))} |")
        if "execution" in s:
            for name, fig in (("fig7", "Fig. 7"), ("fig8", "Fig. 8")):
                pl, e = s["plans"][name], s["execution"][name]
                lines.append(f"| {fig} (ours) | plan on the K={s['samples']} model | {PAPER[name + '_steps']} steps | "
                             f"most likely path {pl['steps']} steps, expected cost {_f(pl['expected_cost'])}, "
                             f"P(goal within {pl['steps']} steps) {_f(pl['probability'])}; executed in Drake: "
                             f"{e['steps']} steps ({e['reason']}) |")
    dev = _deviations(res)
    lines += ["", "## Where this run differs from the paper", ""]
    lines += [f"- {d}" for d in dev] if dev else ["- Nowhere in the rows above."]
    lines += ["", "## SCARA model", ""]
    mo = res["model"]
    lines += [f"- {mo['n_states']} states x {mo['n_actions']} controls, deterministic: {_f(mo['deterministic'])}; "
              f"{'reused from the cache' if mo['cache_hit'] else 'extracted in this run'} (`{mo['cache']}`, "
              f"extraction took {_f(mo['extract_seconds'])} s when it ran); sample failures {_f(mo['n_failures'])}, "
              f"not settled {_f(mo['not_settled'])}, clipped {mo['clipped']}.",
              f"- Exact solve: method `{res['solve']['method']}`, {_f(res['solve']['seconds'] * 1e3)} ms; "
              f"reduced model solve {_f(red['reduced_solve_seconds'] * 1e3)} ms; lifted reduced J equals the full J: "
              f"{_f(red['J_equal'])}.",
              f"- Reduction search: {red['n_candidates']} candidates ({'exhaustive' if red['exhaustive'] else 'greedy'}), "
              f"mode {red['mode']}, {_f(red['seconds'])} s; table in `reduction_k1.txt`. The paper's space "
              f"(x, y, fx, fy): {_candidate_text(red.get('paper_candidate'))}.",
              "", "## Plans and their execution in Drake", ""]
    lines += ["| start | planned steps | expected cost | P(goal within steps) | controls | executed steps | "
              "executed cells = planned | refined duration [s] | refined min clearance [mm] | replay contact | "
              "replay max deviation [mm] |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in STARTS:
        p, e = plans[name], ex[name]
        r = e.get("refined") or {}
        dev = r.get("replay_max_deviation")
        lines.append(
            f"| ({p['start']['x']}, {p['start']['y']}) | {p['steps']} | {_f(p['expected_cost'])} | "
            f"{_f(p['probability'])} | `{' '.join(p['controls'])}` | {e['steps']} ({e['reason']}) | "
            f"{_f(e['same_cells_as_plan'])} | {_f(r.get('duration'))} | "
            f"{_f(r['min_clearance'] * 1e3) if r.get('min_clearance') is not None else '-'} | "
            f"{_f(r.get('replay_contact'))} | {_f(dev * 1e3) if dev is not None else '-'} |")
    lines.append("")
    lines.append(f"Time per `Planner.plan` call after the one-time solve: "
                 f"{_f(plans['fig7']['plan_call_seconds'] * 1e6)} us and {_f(plans['fig8']['plan_call_seconds'] * 1e6)} us.")
    lines += ["", "## Learning studies (settings)", "",
              f"- Maze (Fig. 3): {m['study']['settings']['runs']} paired runs, seed {m['study']['settings']['seed']}, "
              f"epsilon {m['study']['settings']['epsilon']}, criterion {m['study']['settings']['criterion']} "
              f"(tol {m['study']['settings']['tol']}), reduced reading {m['study']['settings']['reduced']}, "
              f"learning rate {m['study']['settings']['gamma']}, Q0 {m['study']['settings']['q0']}; "
              f"{_f(m['study']['seconds'])} s.",
              f"- SCARA (IV.C): {ss['settings']['runs']} paired runs, epsilon {ss['settings']['epsilon']}, criterion "
              f"{ss['settings']['criterion']}, reduced reading {ss['settings']['reduced']}, learning rate "
              f"{ss['settings']['gamma']}, discount {ss['settings']['alpha']}, Q0 {ss['settings']['q0']}; "
              f"{ss['n_states_full']} states (9-D) vs {ss['n_states_reduced']} (4-D); {_f(ss['seconds'])} s. "
              f"Episodes 9-D: {ss['episodes_full']}; 4-D: {ss['episodes_reduced']} (-1: not converged). "
              f"Derived reading: 9-D {ss['derived']['episodes_full']}, 4-D {ss['derived']['episodes_reduced']}.",
              ""]
    if len(ss.get("sensitivity", [])) > 2:
        lines += ["SCARA 9-D / 4-D episode ratio against the exploration rate (same runs and seed per row):", "",
                  "| epsilon | 4-D learner | ratio |", "|---|---|---|"]
        lines += [f"| {row['epsilon']} | {row['reduced']} | {_ratio_text(row['ratio'], ss['settings']['runs'])} |"
                  for row in ss["sensitivity"]]
    lines += ["", "## Figures", ""]
    figs = {"Fig. 3 (maze Q-learning)": m["fig3"], "SCARA Q-learning 9-D vs 4-D (separate)": ss["figure"],
            "SCARA Q-learning 9-D vs 4-D (derived)": ss["derived"]["figure"]}
    figs.update({{"fig6": "Fig. 6", "fig7": "Fig. 7", "fig8": "Fig. 8"}[k]: v for k, v in res["figures"].items()})
    for label, p in figs.items():
        lines.append(f"- {label}: ![{label}]({Path(p).name})")
    lines += ["", "## Stage times [s]", "", "| stage | seconds |", "|---|---|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in res["stage_seconds"].items()]
    return "\n".join(lines) + "\n"
