"""Result types of the exact engine."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.errors import ModelError
from models.jsonable import jsonable, number
from models.tables import PolicyTable, build_policy_table
from models.transition import TransitionModel, discount_range

__all__ = ["SolveStats", "SolveResult"]


@dataclass(frozen=True)
class SolveStats:
    """Work counters of one solve.

    Attributes
    ----------
    iterations : int
        Sweeps (value iteration), improvement steps (policy iteration) or 1 (graph).
    backups : int
        Single-state Bellman backups performed (0 for graph search).
    seconds : float
        Wall time of the solve, conversion included.
    residual : float
        Final max-norm Bellman residual on finite states (0 for exact methods).
    converged : bool
        Whether the stopping rule was met.
    """

    iterations: int
    backups: int
    seconds: float
    residual: float
    converged: bool

    def to_json(self) -> dict:
        """JSON-able counters."""
        return {"iterations": int(self.iterations), "backups": int(self.backups), "seconds": float(self.seconds),
                "residual": number(self.residual), "converged": bool(self.converged)}


@dataclass(frozen=True, eq=False)
class SolveResult:
    """Optimal cost-to-go and policy of a model.

    Attributes
    ----------
    J : float array, shape (n_states,)
        Optimal expected cost to reach the terminal set; ``inf`` where it cannot be reached.
    policy : int array, shape (n_states,)
        Optimal action index; ``-1`` at terminal and hopeless states.
    Q : float array, shape (n_states, n_actions)
        ``Q[i, u] = cost[i, u] + sum_j p_ij(u) J[j]`` (``inf`` at disabled actions, 0 at terminal states).
        A solver may pass a function of no arguments instead: ``Q`` is then computed on first access and
        kept (``modified_policy_iteration`` does, since a model of 17 actions mostly disabled, a PRISM
        import, makes ``Q`` the largest array of the solve).
    method : str
        The method that produced it (``"graph"``, ``"policy_iteration"``, ``"value_iteration"``,
        ``"modified_policy_iteration"``).
    stats : SolveStats
    hopeless : bool array, shape (n_states,)
        States from which no policy reaches the terminal set.
    lower, upper : float arrays, shape (n_states,), optional
        Certified bounds ``lower <= J* <= upper`` (``sound=True`` of
        ``modified_policy_iteration``); ``None`` otherwise.
    """

    J: np.ndarray
    policy: np.ndarray
    Q: np.ndarray
    method: str
    stats: SolveStats
    hopeless: np.ndarray
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None

    def __getattribute__(self, name: str):
        value = object.__getattribute__(self, name)
        if name == "Q" and callable(value):  # deferred by the solver: computed on first access, then kept
            value = value()
            object.__setattr__(self, "Q", value)
        return value

    def policy_table(self, model: TransitionModel) -> PolicyTable:
        """One row per state of the solved ``model``: its coordinates, the optimal control, ``J*`` (:mod:`models.tables`).

        The result does not hold its model, so it takes it. The control is ``""`` (``control_index`` -1) at terminal
        and hopeless states (``J = inf``); a model with control sets ``U(i)`` also gets the column ``enabled``.
        ``table.to_pandas()`` gives a ``DataFrame`` (the ``pandas`` extra), :func:`models.tables.write_policy_table`
        a ``.csv``, ``.json`` or ``.parquet`` file.

        Raises
        ------
        ModelError
            ``model`` does not match the result (another number of states).

        Examples
        --------
        >>> from models.maze import paper_maze
        >>> from models.solvers import solve
        >>> maze = paper_maze()
        >>> t = solve(maze).policy_table(maze)
        >>> t.n_rows, float(t["ix"][0]), str(t["control"][0]), float(t["J"][0])
        (27, 1.0, 'uf', 6.0)
        """
        if model.n_states != np.asarray(self.J).size:
            raise ModelError(f"this result has {np.asarray(self.J).size} states, the model {model.n_states}")
        return build_policy_table(model, self.J, self.policy, method=self.method)

    def to_json(self, model=None) -> dict:
        """JSON-able summary: method, stats, J and the policy; with the solved ``model``, its sizes and names too.

        Non-finite ``J`` (hopeless states) is written ``"inf"`` (:mod:`models.jsonable`). With ``model`` the
        policy is given by action names (``null`` where there is none), the model's ``discount`` is given (``null``,
        a number, or ``{"min": .., "max": ..}`` of per-row factors), and a model that records its initial
        state in ``meta["initial"]`` (an imported PRISM model) also gets ``J_initial``; with certified bounds,
        ``lower``, ``upper`` and their largest relative gap ``max (upper - lower) / (1 + J)`` over finite states.

        Raises
        ------
        ModelError
            ``model`` does not match the result, or its ``meta["initial"]`` lies outside its states.
        """
        J = np.asarray(self.J, dtype=float)
        policy = np.asarray(self.policy)
        out: dict = {}
        if model is not None:
            if model.n_states != J.size:
                raise ModelError(f"this result has {J.size} states, the model {model.n_states}")
            out.update(n_states=model.n_states, n_actions=model.n_actions, coordinates=list(model.coordinate_names),
                       actions=list(model.actions), discount=_discount(model))
        out.update(method=self.method, stats=self.stats.to_json())
        if model is not None:
            out["terminal"] = int(np.count_nonzero(model.terminal))
        out["hopeless"] = int(np.count_nonzero(self.hopeless))
        out["J"] = jsonable(J)
        out["policy"] = ([model.actions[u] if u >= 0 else None for u in policy.tolist()] if model is not None
                         else policy.tolist())
        if model is not None:
            out.update(_initial(model, J))
        if self.lower is not None and self.upper is not None:
            lo, up = np.asarray(self.lower, dtype=float), np.asarray(self.upper, dtype=float)
            fin = np.isfinite(J)
            gap = float(np.max((up[fin] - lo[fin]) / (1.0 + J[fin]), initial=0.0))
            out.update(lower=jsonable(lo), upper=jsonable(up), gap=number(gap))
        return out


def _discount(model):
    """A model's discount as JSON: ``None``, the scalar, or the range of its per-row factors in use."""
    if model.discount is None or np.ndim(model.discount) == 0:
        return None if model.discount is None else float(model.discount)
    lo, hi = discount_range(model)
    return {"min": lo, "max": hi}


def _initial(model, J: np.ndarray) -> dict:
    """``{"initial": i, "J_initial": J[i]}`` when the model records an initial state (e.g. an imported PRISM model)."""
    init = model.meta.get("initial")
    if init is None:
        return {}
    idx = np.atleast_1d(np.asarray(init, dtype=np.int64))
    bad = idx[(idx < 0) | (idx >= model.n_states)]
    if bad.size:
        raise ModelError(f"the model's meta initial state {int(bad[0])} is outside 0..{model.n_states - 1}")
    vals = [number(J[i]) for i in idx.tolist()]
    return {"initial": jsonable(init), "J_initial": vals[0] if np.ndim(init) == 0 else vals}
