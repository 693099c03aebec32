"""``bench_ssp.py --family vertices``: interpolated (vertex) models of continuous systems, ours against Storm.

Models: ``models.drake.examples`` -- the minimum-time double integrator (goal ball, undiscounted) and the pendulum
swing-up (quadratic cost, 0.999 a frame raised to each macro step's frames: per-row factors, cyclic, no goal) --
at a few grids, extracted once (``models.extract.extract``, one worker); an Acrobot-v1 vertex model
(``models.gym.system.GymSystem.from_env_id("Acrobot-v1", config)`` with the small config :data:`ACROBOT` written to
a temporary file). Ours: ``models.solvers.solve(model)``, best of ``--repeat`` calls. Storm: value iteration,
topological, policy iteration and optimistic value iteration (forced sound), at their default precision, best of
``--repeat`` calls, ``Rmin=? [F "goal"]`` on the model, or on its SSP form (``TransitionModel.as_ssp``: a stop state
entered with probability ``1 - d`` from each row of factor ``d``) for a discounted model with per-row factors --
the same optimal values on the model's states (stormpy's ``Cdiscount`` takes a single factor). J is checked
against Storm's optimistic value iteration forced sound at precision 1e-9 (its policy iteration stops unconverged here).
"""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np
from _ssp_common import timed  # (benchmarks/ is the script's folder)

from models.export import to_stormpy
from models.solvers import bellman_residual, solve

#: Storm's methods raced on these models (MinMaxMethod name, label, forced sound).
STORM_RACE = (("VALUE_ITERATION", "value iteration", False), ("TOPOLOGICAL", "topological", False),
              ("POLICY_ITERATION", "policy iteration", False),
              ("OPTIMISTIC_VALUE_ITERATION", "optimistic value iteration", True))

#: A small Acrobot-v1 vertex model: 11 vertices per coordinate (14 641 states), angles periodic, the speeds over the
#: env's clip range, three torques, macro steps of at most 4 frames.
ACROBOT = """env_id = "Acrobot-v1"
scheme = "vertices"
weights = "multilinear"

[[coordinates]]
name = "theta1"
range = [-3.141592653589793, 3.141592653589793]
vertices = 11
periodic = true

[[coordinates]]
name = "theta2"
range = [-3.141592653589793, 3.141592653589793]
vertices = 11
periodic = true

[[coordinates]]
name = "dtheta1"
range = [-12.566370614359172, 12.566370614359172]
vertices = 11

[[coordinates]]
name = "dtheta2"
range = [-28.274333882308138, 28.274333882308138]
vertices = 11

[[controls]]
name = "torque_neg"
action = 0

[[controls]]
name = "torque_zero"
action = 1

[[controls]]
name = "torque_pos"
action = 2

[macro_step]
max_frames = 4
min_cells = 1.0

[extract]
resets = 100
starts = "all"
"""


def drake_models(quick: bool):
    """``(label, builder)`` of the Drake vertex models (pydrake imported by the builders)."""
    from models.drake.examples import DoubleIntegrator, Pendulum, double_integrator_config, pendulum_config

    grids = [(31, 51), (101, 151)] if quick else [(31, 51), (101, 151), (301, 501)]
    for nq, nv in grids:
        yield f"double integrator {nq} x {nv}", lambda nq=nq, nv=nv: DoubleIntegrator(
            double_integrator_config(n_q=nq, n_v=nv))
    for nt, nd in ([(50, 51), (100, 101)] if quick else [(50, 51), (100, 101), (200, 201)]):
        yield f"pendulum {nt} x {nd}", lambda nt=nt, nd=nd: Pendulum(pendulum_config(n_theta=nt, n_thetadot=nd))


def acrobot_system():
    """The Acrobot-v1 system of :data:`ACROBOT`."""
    from models.gym.system import GymSystem

    fd, path = tempfile.mkstemp(suffix=".toml", prefix="acrobot-vertices-")
    with os.fdopen(fd, "w") as f:
        f.write(ACROBOT)
    try:
        return GymSystem.from_env_id("Acrobot-v1", path)
    finally:
        os.unlink(path)


def storm_race(model, repeat: int, timeout: float) -> tuple[dict, np.ndarray, str]:
    """Storm's methods on ``model`` (its SSP form if discounted), each in a forked process stopped after ``timeout``
    seconds: ``{label: seconds | "> T s"}``, the reference values and what they are (Storm's optimistic value
    iteration forced sound at precision 1e-9, or when that is stopped too, the fastest method that finished, at its
    default precision). Not its policy iteration: its iterative linear solves stop unconverged on these models
    (gmm++ warns) and leave J off by whole seconds on the double integrator."""
    import stormpy
    from _ssp_common import storm_race as forked_race

    ssp = model.as_ssp() if model.is_discounted else model
    mdp = to_stormpy(ssp)
    prop = stormpy.parse_properties('Rmin=? [F "goal"]')[0]
    out = forked_race(mdp, prop, repeat, timeout, set(), STORM_RACE)
    fastest = out.pop("_J")
    out.pop("_Js")
    ref, kind = _reference(mdp, prop, timeout), "Storm optimistic value iteration, sound, precision 1e-9"
    if ref is None:
        done = {k: v for k, v in out.items() if isinstance(v, float)}
        ref, kind = fastest, (f"Storm {min(done, key=done.get)}, default precision" if done else "none finished")
    return out, (None if ref is None else ref[:model.n_states]), kind


def _reference(mdp, prop, timeout: float):
    """Storm's sound optimistic value iteration at precision 1e-9 in a forked process, or None when stopped after
    ``timeout``."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_reference_child, args=(child, mdp, prop), daemon=True)
    p.start()
    child.close()
    ref = parent.recv() if parent.poll(timeout) else None
    p.kill()
    p.join()
    return ref


def _reference_child(conn, mdp, prop) -> None:
    import stormpy
    from stormpy import environments as senv

    env = senv.Environment()
    env.solver().min_max().method = senv.MinMaxMethod.OPTIMISTIC_VALUE_ITERATION
    env.solver().force_soundness = True
    env.solver().min_max().precision = stormpy.Rational(1e-9)
    conn.send(np.array(stormpy.model_checking(mdp, prop, environment=env).get_value_vector(), dtype=float))
    conn.close()


def _seconds(v) -> str:
    return f"{v:.4f}" if isinstance(v, float) else str(v)


def rel_err(J: np.ndarray, ref: np.ndarray | None) -> float:
    if ref is None:
        return math.nan
    if not np.array_equal(np.isinf(J), np.isinf(ref)):
        return math.inf
    fin = np.isfinite(ref)
    return float(np.max(np.abs(J[fin] - ref[fin]) / (1.0 + np.abs(ref[fin])), initial=0.0))


def run_model(label: str, system, repeat: int, timeout: float) -> dict:
    from models.extract import extract

    model, t_extract = timed(lambda: extract(system, workers=1, progress=False))
    res, ours = timed(lambda: solve(model), repeat=repeat)
    storm, ref, ref_kind = storm_race(model, repeat, timeout)
    done = {k: v for k, v in storm.items() if isinstance(v, float)}
    # Every method stopped: the ratio is at least the timeout over ours (reported as that lower bound).
    best = min(done, key=done.get) if done else f"every method > {timeout:g} s"
    best_s = done[best] if done else float(timeout)
    lo, hi = (float(np.min(model.discount_s_a)), float(np.max(model.discount_s_a))) if model.is_discounted else (1, 1)
    return dict(model=label, n=model.n_states, actions=model.n_actions, entries=int(model.P.nnz),
                discount="none" if not model.is_discounted else f"{lo:.3f}-{hi:.3f} per row",
                goal=int(np.count_nonzero(model.terminal)), extract_s=t_extract, ours_s=ours, our_method=res.method,
                residual=bellman_residual(model, res.J), storm=storm, storm_best=best, ratio=best_s / ours,
                err_vs_reference=rel_err(res.J, ref), reference=ref_kind)


def vertices_result(args, argv, result_cls):
    """The family's Result (see the module docstring)."""
    rows = [run_model(label, build(), args.repeat, args.storm_timeout) for label, build in drake_models(args.quick)]
    rows.append(run_model("Acrobot-v1 11^4", acrobot_system(), args.repeat, args.storm_timeout))
    for x in rows:
        print(f"# {x['model']}: {x['n']:,} states, ours {x['ours_s']:.4f} s, Storm best {x['storm_best']} "
              f"{x['ratio']:.2f}x", flush=True)
    r = result_cls(args.result_name or "bench_ssp_vertices", "benchmarks/bench_ssp.py", argv,
                   {"family": "vertices", "repeat": args.repeat, "models": [x["model"] for x in rows],
                    "timing": f"wall clock (time.perf_counter) of the solve call alone, best of {args.repeat} calls "
                              "for ours and for each Storm method (each in a forked process that shares the built "
                              f"model, stopped after {args.storm_timeout:g} s); extraction and Storm's model building "
                              "apart"},
                   provisional=args.quick)
    labels = [label for _, label, _ in STORM_RACE]
    r.table("Vertex models: one solve call, best of the repeats, in seconds",
            ["model", "states", "actions", "discount", "goal states", "extract [s]", "ours", "our method", *labels,
             "Storm best / ours", "residual", "J vs reference", "reference"],
            [[x["model"], f"{x['n']:,}", x["actions"], x["discount"], x["goal"], f"{x['extract_s']:.1f}",
              f"{x['ours_s']:.4f}", x["our_method"], *[_seconds(x["storm"][k]) for k in labels],
              f"{'>= ' if x['storm_best'].startswith('every') else ''}{x['ratio']:.2f}x ({x['storm_best']})",
              f"{x['residual']:.1e}", f"{x['err_vs_reference']:.1e}", x["reference"]]
             for x in rows])
    r.figures = {"rows": rows}
    for x in rows:
        where = f"{x['model']}, {x['n']:,} states"
        r.target(f"Bellman residual of our J <= 1e-9 ({where})", x["residual"], "<=", 1e-9)
        if math.isfinite(x["err_vs_reference"]):
            r.target(f"our J within 1e-6 (relative) of {x['reference']} ({where})", x["err_vs_reference"], "<=", 1e-6)
        if x["n"] > 10_000:
            r.target(f"never slower than Storm's best method above 1e4 states ({where})", x["ratio"], ">=", 1.0,
                     unit="x", note=f"Storm's best: {x['storm_best']}")
    r.note(r.settings["timing"] + ".")
    r.note("A discounted model (the pendulum: per-row factors) is solved by Storm as its SSP form, whose optimal values "
           "on the model's states are the discounted ones; stormpy's discounted reward formula takes one factor.")
    return r
