"""Continuous systems solved near-optimally: vertex models against Drake's ``FittedValueIteration`` and Gym's envs.

1. **Double integrator, minimum time** (Underactuated's DP example: ``q``, ``v`` on ``[-3, 3]^2``, 9 inputs in
   ``[-1, 1]``, time step 0.01, goal ball ``q^2 + v^2 < 0.05``) at 31 x 51, 101 x 151 and 301 x 501 vertices,
   and at 301 x 501 with the ball shrunk to radius 0.05. Ours: ``models.extract.extract`` of the
   ``double_integrator`` system (one process, the batched macro step on Drake's own symbolic dynamics) plus
   ``models.solvers.solve``; Drake: ``pydrake.systems.controllers.FittedValueIteration`` on the same vertices,
   inputs, time step, cost and integrator (``models.drake.fvi``), the whole call. Best of ``--repeat`` on both
   sides. Error against the analytic minimum time to the origin ``T`` (the issue's physical limit) and against the
   exact minimum time into the goal ball ``T_ball`` (the problem both actually solve), median and max over the
   vertices with ``T < 4``.
2. **Pendulum swing-up** (51 x 51: 50 periodic angles, 51 speeds in ``[-10, 10]``, 9 torques in ``[-3, 3]``,
   quadratic cost, discount 0.999 per frame): our ``J`` against Drake's on the same vertices (the gap), speed,
   and closed-loop swing-up in Drake (``models.drake.PolicyController`` in a Diagram with ``PendulumPlant``) from
   20 random starts.
3. **Gymnasium** (MountainCar-v0, Acrobot-v1): the shipped vertex configs (``stmplan extract gym ENV --scheme
   vertices``) and the shipped cell configs, 100 episodes at seeds 1000..1099 (never reset seeds of a config),
   greedy and lookahead controllers; frames, extraction and solve seconds (2 worker processes). Beside them
   rl-baselines3-zoo's published returns (cited, not measured here) and tabular Q-learning from
   ``benchmarks/results/bench_gym.json`` when that file exists. Extraction sets the simulator's state (any
   state, any time); the zoo's agents and Q-learning only run episodes: a different kind of access.

Writes ``benchmarks/results/bench_continuous.json`` (``--result-dir``) and the figures to ``--out``
(default ``out/bench_continuous``). Run alone on the machine: ``python benchmarks/bench_continuous.py``
(about ten minutes; ``--quick`` shrinks every part to a smoke run whose numbers are marked provisional).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import Result, add_result_options  # noqa: E402
from _ssp_common import timed  # noqa: E402

from models.drake.examples import (  # noqa: E402
    DoubleIntegrator,
    Pendulum,
    double_integrator_config,
    double_integrator_min_time,
    double_integrator_min_time_to_ball,
    pendulum_config,
)
from models.drake.fvi import fitted_value_iteration  # noqa: E402
from models.extract import extract  # noqa: E402
from models.gym.evaluate import evaluate_model  # noqa: E402
from models.gym.system import GymSystem  # noqa: E402
from models.solvers import solve  # noqa: E402

#: rl-baselines3-zoo's benchmark table (mean return of trained agents; cited, not measured here).
ZOO = {"MountainCar-v0": [("DQN", -100.8, 120_000)],
       "Acrobot-v1": [("QR-DQN", -69.1, 100_000), ("PPO", -73.5, 100_000), ("DQN", -76.6, 100_000),
                      ("A2C", -83.4, 100_000)]}
#: Gym's "solved" thresholds.
GYM_SOLVED = {"MountainCar-v0": -110.0, "Acrobot-v1": -100.0}
EVAL_SEED = 1000


def _errors(J: np.ndarray, q: np.ndarray, v: np.ndarray, r2: float) -> dict:
    T = double_integrator_min_time(q, v)
    sel = T < 4
    Tb = double_integrator_min_time_to_ball(q[sel], v[sel], r2)
    e, eb = np.abs(J[sel] - T[sel]), np.abs(J[sel] - Tb)
    return {"n": int(sel.sum()), "median_T": float(np.median(e)), "max_T": float(e.max()),
            "median_ball": float(np.median(eb)), "max_ball": float(eb.max()),
            "mean_signed_ball": float(np.mean(J[sel] - Tb))}


def _ours_di(system):
    model = extract(system, workers=1, progress=False)
    t = time.perf_counter()
    res = solve(model)
    return model, res, time.perf_counter() - t


def double_integrator(result: Result, repeat: int, quick: bool, out: Path) -> None:
    grids = [(31, 51), (61, 91)] if quick else [(31, 51), (101, 151), (301, 501)]
    _ours_di(DoubleIntegrator(double_integrator_config(n_q=11, n_v=11)))  # warm: compiled kernels, symbolic plant
    rows, fig = [], {}
    runs = [(nq, nv, 0.05) for nq, nv in grids] + [(grids[-1][0], grids[-1][1], 0.0025)]
    for nq, nv, r2 in runs:
        system = DoubleIntegrator(double_integrator_config(n_q=nq, n_v=nv, goal_radius_sq=r2))
        (model, res, solve_s), total = timed(lambda s=system: _ours_di(s), repeat)
        vals = model.grid.values_of(model.state_index)
        free = vals[:, 2] == 0
        ours = _errors(res.J[free], vals[free, 0], vals[free, 1], r2)
        fvi, drake_s = timed(lambda s=system: fitted_value_iteration(s), repeat)
        qv = np.meshgrid(np.asarray(system.grid["q"].values), np.asarray(system.grid["v"].values), indexing="ij")
        drake = _errors(np.asarray(fvi.J).ravel(), qv[0].ravel(), qv[1].ravel(), r2)
        key = f"{nq}x{nv}" + ("" if r2 == 0.05 else " r=0.05")
        fig[key] = {"states": model.n_states, "rows_nnz": int(model.P.nnz), "build_solve_s": total,
                    "solve_s": solve_s, "drake_s": drake_s, "speedup": drake_s / total, "ours": ours, "drake": drake,
                    "frames": int(model.meta["frames"]), "radius_sq": r2}
        rows.append([key, model.n_states, f"{total:.3f}", f"{drake_s:.2f}", f"{drake_s / total:.1f}x",
                     f"{ours['median_T']:.3f} / {ours['max_T']:.2f}", f"{drake['median_T']:.3f} / {drake['max_T']:.2f}",
                     f"{ours['median_ball']:.3f}", f"{drake['median_ball']:.3f}"])
        if nq == grids[1][0] and r2 == 0.05:
            _plot_di(out / "double_integrator_J.png", system, res, model, np.asarray(fvi.J))
    result.figures["double_integrator"] = fig
    result.table("Double integrator, minimum time: ours (vertex model) against Drake's FittedValueIteration",
                 ["grid", "states", "ours build+solve s", "Drake s", "speed-up", "ours |J-T| median / max",
                  "Drake |J-T| median / max", "ours |J-T_ball| median", "Drake |J-T_ball| median"], rows,
                 note="T: analytic minimum time to the origin; T_ball: exact minimum time into the goal ball (the "
                      f"problem both solve); over vertices with T < 4. Best of {repeat} on both sides.")
    std = [k for k in fig if "r=" not in k]
    for k in std:
        result.target(f"double integrator {k}: our median |J - T| <= Drake's", fig[k]["ours"]["median_T"], "<=",
                      fig[k]["drake"]["median_T"])
        result.target(f"double integrator {k}: our median |J - T_ball| <= Drake's", fig[k]["ours"]["median_ball"],
                      "<=", fig[k]["drake"]["median_ball"])
    for a, b in zip(std, std[1:]):
        result.target(f"double integrator: our median |J - T| falls from {a} to {b}", fig[b]["ours"]["median_T"],
                      "<", fig[a]["ours"]["median_T"])
        result.target(f"double integrator: our median |J - T_ball| falls from {a} to {b}",
                      fig[b]["ours"]["median_ball"], "<", fig[a]["ours"]["median_ball"])
    for k in std[1:]:
        result.target(f"double integrator {k}: build + solve speed-up over FittedValueIteration", fig[k]["speedup"],
                      ">=", 10.0, unit="x")
    shrunk = [k for k in fig if "r=" in k][0]
    result.target(f"double integrator {shrunk}: our median |J - T|", fig[shrunk]["ours"]["median_T"], "<=", 0.1,
                  unit="s")


def _plot_di(path: Path, system, res, model, J_drake: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from models.figures import save_png

    q, v = np.asarray(system.grid["q"].values), np.asarray(system.grid["v"].values)
    J = np.full((q.size, v.size), np.nan)
    idx = model.grid.unravel(model.cells)
    free = idx[:, 2] == 0
    J[idx[free, 0], idx[free, 1]] = res.J[free]
    Q, V = np.meshgrid(q, v, indexing="ij")
    T = double_integrator_min_time(Q, V)
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    for ax, data, title in zip(axes, (J, J_drake, T, J - T),
                               ("ours: J* (vertex model)", "Drake FittedValueIteration: J", "analytic T (to the origin)",
                                "ours: J* - T")):
        im = ax.pcolormesh(q, v, data.T, shading="nearest", cmap="viridis" if "-" not in title else "coolwarm")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("q")
        fig.colorbar(im, ax=ax)
    axes[0].set_ylabel("v")
    fig.suptitle(f"Minimum-time double integrator on {q.size} x {v.size} vertices (goal ball q^2 + v^2 < 0.05)",
                 fontsize=10)
    save_png(fig, path)


def pendulum(result: Result, repeat: int, quick: bool, out: Path) -> None:
    n_theta, n_dot = (20, 21) if quick else (50, 51)
    system = Pendulum(pendulum_config(n_theta=n_theta, n_thetadot=n_dot))
    _ours_di(Pendulum(pendulum_config(n_theta=8, n_thetadot=9)))  # warm: the discounted kernels, the symbolic plant
    (model, res, solve_s), total = timed(lambda: _ours_di(system), repeat)
    fvi, drake_s = timed(lambda: fitted_value_iteration(system, convergence_tol=0.1), repeat)
    idx = model.grid.unravel(model.cells)
    J_drake = np.asarray(fvi.J)[idx[:, 0], idx[:, 1]]
    gap = res.J - J_drake
    rel = np.abs(gap) / np.maximum(np.abs(J_drake), 1e-9)
    starts = 5 if quick else 20
    ours_run = _swing_up(lambda: _ours_block(model, res), system, starts)
    drake_run = _swing_up(lambda: _drake_block(fvi), system, starts)
    vals = model.grid.values_of(model.state_index)
    fig = {"states": model.n_states, "build_solve_s": total, "solve_s": solve_s, "drake_s": drake_s,
           "speedup": drake_s / total, "gap_median": float(np.median(gap)), "gap_max_abs": float(np.abs(gap).max()),
           "rel_gap_median": float(np.median(rel)), "J_bottom_ours": float(res.J[_bottom(vals)]),
           "J_bottom_drake": float(J_drake[_bottom(vals)]), "swing_up_ours": ours_run, "swing_up_drake": drake_run,
           "discount": system.discount, "solve_method": res.method}
    result.figures["pendulum"] = fig
    result.table("Pendulum swing-up: ours against Drake's FittedValueIteration on the same vertices",
                 ["grid", "ours build+solve s", "Drake s", "speed-up", "median J - J_Drake", "median |gap| / J_Drake",
                  "swing-ups ours / Drake", "closed-loop cost ours / Drake (median)"],
                 [[f"{n_theta}x{n_dot}", f"{total:.3f}", f"{drake_s:.2f}", f"{drake_s / total:.1f}x",
                   f"{fig['gap_median']:.2f}", f"{fig['rel_gap_median']:.3f}",
                   f"{ours_run['successes']}/{starts} / {drake_run['successes']}/{starts}",
                   f"{ours_run['median_cost']:.1f} / {drake_run['median_cost']:.1f}"]],
                 note=f"J in the cost's units (quadratic, discount {system.discount:g} per frame; Drake iterated to "
                      f"convergence_tol 0.1, Underactuated's). Closed loop: each policy in a Diagram with Drake's "
                      f"PendulumPlant for {ours_run['seconds']:g} s from the same {starts} random starts (ours: "
                      f"models.drake.PolicyController, greedy on interpolated Q*; Drake's: its BarycentricMeshSystem "
                      f"after a WrapToSystem); its cost is the discounted running cost integrated along the run.")
    result.target("pendulum: swing-ups from random starts in Drake (ours)", ours_run["successes"], ">=", starts)
    result.target("pendulum: build + solve speed-up over FittedValueIteration", fig["speedup"], ">=", 10.0, unit="x")
    result.target("pendulum: our closed-loop cost <= Drake's policy's (median over the starts)",
                  ours_run["median_cost"], "<=", drake_run["median_cost"])


def _bottom(vals: np.ndarray) -> int:
    d = np.abs(vals[:, 0]) + np.abs(vals[:, 1]) + 10 * vals[:, 2]
    return int(np.argmin(d))


def _ours_block(model, res):
    from models.drake import PolicyController

    return PolicyController(model, res)


def _drake_block(fvi):
    """Drake's FittedValueIteration policy behind a wrap of theta into its mesh range [0, 2 pi)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import BarycentricMeshSystem, WrapToSystem

    builder = DiagramBuilder()
    wrap = builder.AddSystem(WrapToSystem(2))
    wrap.set_interval(0, 0.0, 2 * math.pi)
    mesh = fvi.policy_system
    policy = builder.AddSystem(BarycentricMeshSystem(mesh.get_mesh(), mesh.get_output_values()))
    builder.Connect(wrap.get_output_port(0), policy.get_input_port(0))
    builder.ExportInput(wrap.get_input_port(0), "state")
    builder.ExportOutput(policy.get_output_port(0), "actuation")
    return builder.Build()


def _swing_up(make_block, system, starts: int, seconds: float = 10.0) -> dict:
    """Each policy in a Diagram with PendulumPlant from seeded random starts: success and discounted cost."""
    from pydrake.examples import PendulumPlant
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    rng = np.random.default_rng(0)
    dt, gamma = system.time_step, system.discount
    ok, costs, finals = 0, [], []
    for _ in range(starts):
        builder = DiagramBuilder()
        plant = builder.AddSystem(PendulumPlant())
        ctl = builder.AddSystem(make_block())
        builder.Connect(plant.get_state_output_port(), ctl.get_input_port(0))
        builder.Connect(ctl.get_output_port(0), plant.get_input_port(0))
        xs = LogVectorOutput(plant.get_state_output_port(), builder, dt)
        us = LogVectorOutput(ctl.get_output_port(0), builder, dt)
        diagram = builder.Build()
        sim = Simulator(diagram)
        ctx = diagram.GetMutableSubsystemContext(plant, sim.get_mutable_context())
        ctx.SetContinuousState([rng.uniform(0.0, 2 * math.pi), rng.uniform(-2.0, 2.0)])
        sim.AdvanceTo(seconds)
        X, U = xs.FindLog(sim.get_context()).data(), us.FindLog(sim.get_context()).data()
        k = min(X.shape[1], U.shape[1])
        run = np.array([system.running_cost(X[:, f], U[:, f]) for f in range(k)])
        costs.append(float(np.sum(run * dt * gamma ** np.arange(k))))
        th, thd = X[:, -1]
        err = abs((th - math.pi + math.pi) % (2 * math.pi) - math.pi)
        finals.append([float(err), float(thd)])
        ok += int(err < 0.1 and abs(thd) < 0.5)
    return {"starts": starts, "successes": ok, "seconds": seconds, "median_cost": float(np.median(costs)),
            "costs": costs, "final_angle_error_speed": finals,
            "rule": "|theta - pi| < 0.1 rad and |thetadot| < 0.5 rad/s at the end of the run"}


def gym(result: Result, quick: bool, out: Path) -> None:
    episodes = 10 if quick else 100
    rows, fig = [], {}
    for env_id in ("MountainCar-v0", "Acrobot-v1"):
        for scheme in ("vertices", "cells"):
            system = GymSystem.from_env_id(env_id, scheme=scheme)
            t = time.perf_counter()
            model = extract(system, samples=system.config.samples, workers=2, progress=False)
            t1 = time.perf_counter()
            res = solve(model)
            t2 = time.perf_counter()
            controllers = (("greedy", 1), ("lookahead", 1), ("lookahead", 2)) if scheme == "vertices" else (
                ("policy", 1),)
            default = (system.config.controller or "greedy", system.config.depth) if scheme == "vertices" else None
            for c, depth in controllers:
                ev = evaluate_model(model, episodes=episodes, seed=EVAL_SEED, controller=c, depth=depth)
                key = f"{env_id} {scheme} {c}" + (f" depth {depth}" if c == "lookahead" else "")
                fig[key] = {"env_id": env_id, "scheme": scheme, "controller": c, "states": model.n_states,
                            "frames": int(model.meta["frames"]), "extract_s": t1 - t, "solve_s": t2 - t1,
                            "mean_return": ev.mean_return, "std_return": ev.std_return,
                            "success_rate": ev.success_rate, "episodes": ev.episodes, "eval_s": ev.seconds,
                            "solve_method": res.method, "depth": depth, "default": (c, depth) == default}
                rows.append([env_id, scheme, key.split(f"{scheme} ", 1)[1] + (" (the config's default)" if
                                                                               (c, depth) == default else ""),
                             model.n_states, f"{int(model.meta['frames']):,}", f"{t1 - t:.1f}",
                             f"{t2 - t1:.2f}", f"{ev.mean_return:.2f} +- {ev.std_return:.1f}",
                             f"{ev.success_rate:.2f}"])
    q_learning = _q_learning_reference()
    for env_id, agents in ZOO.items():
        for name, ret, steps in agents:
            rows.append([env_id, "zoo (cited)", name, "-", f"{steps:,} steps", "-", "-", f"{ret}", "-"])
    result.figures["gym"] = fig
    result.figures["zoo"] = ZOO
    result.figures["q_learning"] = q_learning
    result.table("Gymnasium: vertex and cell models, 100 episodes at seeds 1000..1099",
                 ["env", "scheme", "controller", "states", "frames", "extract s", "solve s", "mean return", "success"],
                 rows, note="Extraction sets the simulator's state (any state, any time); rl-baselines3-zoo's agents "
                            "(cited, their training steps) and tabular Q-learning only run episodes.")
    mc = next(d for d in fig.values() if d["env_id"] == "MountainCar-v0" and d["default"])
    result.target(f"MountainCar-v0 vertex model, its default controller ({mc['controller']}): mean return "
                  "(100 episodes, unseen seeds)", mc["mean_return"], ">=", -99.5)
    result.target("MountainCar-v0 vertex model: frames", mc["frames"], "<=", 15000)
    ac = next(d for d in fig.values() if d["env_id"] == "Acrobot-v1" and d["default"])
    label = ac["controller"] + (f" depth {ac['depth']}" if ac["controller"] == "lookahead" else "")
    result.target(f"Acrobot-v1 vertex model, its default controller ({label}): mean return (100 episodes, unseen "
                  "seeds)", ac["mean_return"], ">=", -80.0)
    result.target(f"Acrobot-v1 vertex model, its default controller ({label}): mean return, the aim (ahead of DQN "
                  "and PPO)", ac["mean_return"], ">=", -75.0)
    result.target("Acrobot-v1 vertex model: frames", ac["frames"], "<=", 1_000_000)
    result.target("Acrobot-v1 vertex model: extract + solve seconds", ac["extract_s"] + ac["solve_s"], "<=", 120.0,
                  unit="s")
    _plot_gym(out / "return_vs_frames.png", fig, q_learning)


def _q_learning_reference() -> dict | None:
    path = Path(__file__).resolve().parent / "results" / "bench_gym.json"
    if not path.is_file():
        return None
    data = json.loads(path.read_text())
    return {"source": "benchmarks/results/bench_gym.json", "figures": data.get("figures", {}).get("q_learning")}


def _plot_gym(path: Path, fig: dict, q_learning) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from models.figures import save_png

    f, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, env_id in zip(axes, ("MountainCar-v0", "Acrobot-v1")):
        for d in (d for d in fig.values() if d["env_id"] == env_id):
            marker = "o" if d["scheme"] == "vertices" else "s"
            ax.scatter(d["frames"], d["mean_return"], marker=marker, s=50,
                       label=f"ours: {d['scheme']}, {d['controller']}"
                       + (f" depth {d['depth']}" if d["controller"] == "lookahead" else ""))
        for name, ret, steps in ZOO[env_id]:
            ax.scatter(steps, ret, marker="x", s=50, label=f"zoo {name} (cited; episode steps)")
        ax.axhline(GYM_SOLVED[env_id], color="0.5", ls="--", lw=1, label="Gym's solved threshold")
        ax.set_xscale("log")
        ax.set_xlabel("environment frames (ours: set-state samples; zoo: episode steps)")
        ax.set_ylabel("mean return, 100 episodes")
        ax.set_title(env_id, fontsize=10)
        ax.legend(fontsize=6, loc="lower right")
    save_png(f, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="di,pendulum,gym", help="comma-separated: di, pendulum, gym (default all)")
    ap.add_argument("--repeat", type=int, default=3, help="best of N on both sides of a timing (default 3)")
    ap.add_argument("--quick", action="store_true", help="small sizes, one repeat: a smoke run (provisional)")
    ap.add_argument("--out", default="out/bench_continuous", help="figures folder")
    add_result_options(ap)
    logging.getLogger("drake").setLevel(logging.WARNING)  # FittedValueIteration logs four INFO lines a call
    args = ap.parse_args(argv)
    parts = [p.strip() for p in args.part.split(",") if p.strip()]
    repeat = 1 if args.quick else args.repeat
    out = Path(args.out)
    result = Result("bench_continuous", "benchmarks/bench_continuous.py", argv,
                    {"parts": parts, "repeat": repeat, "quick": args.quick, "eval_seed": EVAL_SEED,
                     "timing": "best of repeat, wall clock, one process for the double integrator and pendulum "
                               "(ours: extract + solve; Drake: the FittedValueIteration call); gym extraction on 2 "
                               "worker processes"},
                    provisional=args.quick)
    if "di" in parts:
        double_integrator(result, repeat, args.quick, out)
    if "pendulum" in parts:
        pendulum(result, repeat, args.quick, out)
    if "gym" in parts:
        gym(result, args.quick, out)
    result.write(args.result_dir)
    for t in result.targets:
        print(f"{t['verdict']:>12}  {t['name']}: {t['value']} {t['comparison']} {t['threshold']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
