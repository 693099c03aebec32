"""``stmplan solve MODEL [--method M] [--sound] [--json]``: solve a model file exactly and summarise the result.

A model that records its initial state in ``meta["initial"]`` (an imported PRISM model) also gets
``J_initial``, the optimal cost-to-go there (``null`` if infinite; a list for several initial states).
``--sound`` adds certified bounds ``lower <= J* <= upper`` (modified policy iteration's ``sound=True``)
and their largest relative gap ``max (upper - lower) / (1 + J)``.
"""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["register", "run", "result_summary", "finite_or_none"]


def register(subparsers) -> None:
    p = subparsers.add_parser("solve", help="solve a model file (optimal cost-to-go J* and policy mu*)")
    p.add_argument("model", help="model file (.npz) written by stmplan")
    from planner.solvers import METHODS

    p.add_argument("--method", default="auto", help=f"solver method: {', '.join(METHODS)} (default auto)")
    p.add_argument("--sound", action="store_true",
                   help="also certify lower <= J* <= upper (method auto or modified_policy_iteration)")
    p.add_argument("--json", action="store_true", help="print J, policy and stats as JSON")
    p.set_defaults(func=run)


def finite_or_none(x: float) -> float | None:
    """JSON has no infinity: ``inf`` (hopeless) becomes ``null``."""
    return float(x) if math.isfinite(x) else None


def result_summary(model, result) -> dict:
    """JSON-ready summary of a solve: sizes, method, stats, J and policy (action names, null where none)."""
    J = np.asarray(result.J, dtype=float)
    policy = np.asarray(result.policy)
    stats = result.stats
    return {
        "n_states": model.n_states,
        "n_actions": model.n_actions,
        "coordinates": list(model.coordinate_names),
        "actions": list(model.actions),
        "method": result.method,
        "stats": {"iterations": int(stats.iterations), "backups": int(stats.backups),
                  "seconds": float(stats.seconds), "residual": float(stats.residual),
                  "converged": bool(stats.converged)},
        "terminal": int(np.count_nonzero(model.terminal)),
        "hopeless": int(np.count_nonzero(result.hopeless)),
        "J": [finite_or_none(v) for v in J.tolist()],
        "policy": [model.actions[u] if u >= 0 else None for u in policy.tolist()],
        **_initial_summary(model, J),
        **_bounds_summary(result),
    }


def _bounds_summary(result) -> dict:
    """``lower``, ``upper`` and the largest relative gap over finite states, when the solve certified bounds."""
    if result.lower is None or result.upper is None:
        return {}
    J = np.asarray(result.J, dtype=float)
    lo, up = np.asarray(result.lower, dtype=float), np.asarray(result.upper, dtype=float)
    fin = np.isfinite(J)
    gap = float(np.max((up[fin] - lo[fin]) / (1.0 + J[fin]), initial=0.0))
    return {"lower": [finite_or_none(v) for v in lo.tolist()], "upper": [finite_or_none(v) for v in up.tolist()],
            "gap": finite_or_none(gap)}


def _initial_summary(model, J: np.ndarray) -> dict:
    """``{"initial": i, "J_initial": J[i]}`` when the model records an initial state (e.g. an imported PRISM model)."""
    init = model.meta.get("initial")
    if init is None:
        return {}
    idx = np.atleast_1d(np.asarray(init, dtype=np.int64))
    bad = idx[(idx < 0) | (idx >= model.n_states)]
    if bad.size:
        raise ValueError(f"the model's meta initial state {int(bad[0])} is outside 0..{model.n_states - 1}")
    vals = [finite_or_none(float(J[i])) for i in idx.tolist()]
    return {"initial": init, "J_initial": vals[0] if np.ndim(init) == 0 else vals}


def run(args) -> int:
    from models import load_model
    from planner.solvers import solve

    model = load_model(args.model)
    if args.sound:
        from planner.solvers import ModifiedPolicyIterationOptions

        if args.method not in ("auto", "modified_policy_iteration"):
            raise ValueError(f"--sound needs --method auto or modified_policy_iteration, got {args.method!r}")
        result = solve(model, "modified_policy_iteration", options=ModifiedPolicyIterationOptions(sound=True))
    else:
        result = solve(model, method=args.method)
    summary = result_summary(model, result)
    if args.json:
        print(json.dumps(summary, allow_nan=False))
        return 0
    J = np.asarray(result.J, dtype=float)
    fin = np.isfinite(J)
    s = summary["stats"]
    kind = "deterministic" if model.is_deterministic else "stochastic"
    print(f"model: {args.model} (n_states={model.n_states}, n_actions={model.n_actions}, "
          f"coordinates={','.join(model.coordinate_names)}, {kind})")
    print(f"method: {result.method}")
    print(f"stats: iterations={s['iterations']} backups={s['backups']} seconds={s['seconds']:.4g} "
          f"residual={s['residual']:.3g} converged={s['converged']}")
    if fin.any():
        print(f"J: min {J[fin].min():.6g}, max {J[fin].max():.6g} over {int(fin.sum())} finite states")
    else:
        print("J: no state reaches the terminal set")
    print(f"terminal: {summary['terminal']}, hopeless: {summary['hopeless']}")
    if "J_initial" in summary:
        print(f"J at the initial state {summary['initial']}: {summary['J_initial']}")
    if "gap" in summary:
        print(f"certified bounds lower <= J* <= upper: largest relative gap {summary['gap']:.3g}")
    return 0
