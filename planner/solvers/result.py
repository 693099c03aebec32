"""Result types of the exact engine."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
        ``Q[i, u] = cost[i, u] + sum_j p_ij(u) J[j]``.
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
