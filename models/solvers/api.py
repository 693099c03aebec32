"""``solve``: one entry point to the exact engine."""

from __future__ import annotations

import functools
import sys

import numpy as np

from models.errors import ModelError
from models.solvers._core import (
    SMALL_MAX_ROWS,
    SMALL_MAX_STATES,
    TIE_RTOL,
    discount_rows,
    greedy_policy_from_q,
    masked_cost,
    positive_P,
    q_from_J,
)
from models.solvers._core import residual_of_arrays as _bellman_residual
from models.solvers.graph import GraphOptions, graph_shortest_paths
from models.solvers.mpi import ModifiedPolicyIterationOptions, modified_policy_iteration
from models.solvers.pi import PolicyIterationOptions, policy_iteration
from models.solvers.result import SolveResult
from models.solvers.vi import ValueIterationOptions, value_iteration
from models.transition import TransitionModel

__all__ = ["solve", "METHODS", "CERTIFIES_INFINITE", "UNCOMPILED_MAX_STATES", "greedy_policy", "bellman_residual"]

#: Methods of :func:`solve`.
METHODS = ("auto", "graph", "modified_policy_iteration", "policy_iteration", "value_iteration")

#: Whether each method's ``J = inf`` is exact at the states with no proper policy (``hopeless``). Every method
#: here finds them by graph search before it iterates (Prob1E; Dijkstra's reachability for ``"graph"``), so all
#: are True; a method that only iterates (its ``J`` there would be a large number, or a finite fixed point of a
#: zero-cost cycle) would be False, and ``stmplan solve`` refuses it on a model with such states.
CERTIFIES_INFINITE = {"auto": True, "graph": True, "modified_policy_iteration": True, "policy_iteration": True,
                      "value_iteration": True}

_OPTIONS = {"graph": GraphOptions, "modified_policy_iteration": ModifiedPolicyIterationOptions,
            "policy_iteration": PolicyIterationOptions, "value_iteration": ValueIterationOptions}


def solve(model: TransitionModel, method: str = "auto", *,
          options: GraphOptions | ModifiedPolicyIterationOptions | PolicyIterationOptions | ValueIterationOptions
          | None = None) -> SolveResult:
    """Optimal cost-to-go ``J``, policy and ``Q`` of a stochastic shortest-path model.

    Parameters
    ----------
    model : TransitionModel
    method : {"auto", "graph", "modified_policy_iteration", "policy_iteration", "value_iteration"}
        ``"auto"``: chosen from the model's features. ``"graph"`` for undiscounted
        deterministic models (at most ``models.solvers._small.MAX_GRAPH_STATES``
        states: the same answer, bit for bit, in one compiled call once numba is
        loaded in the process); else, for a tiny model (at
        most ``models.solvers._small.MAX_STATES`` states),
        ``"modified_policy_iteration"``'s answer from exact policy iteration in one
        compiled call; up to :data:`UNCOMPILED_MAX_STATES` states
        ``"policy_iteration"`` (exact SuperLU evaluations, no numba: a first solve
        in a process pays no compiled-kernel loading); above,
        ``"modified_policy_iteration"`` (compiled sweeps, component by component
        where the model mixes slowly, exact end). With ``options`` given, the
        method those options belong to.
    options : the method's options dataclass, optional
        ``GraphOptions``, ``ModifiedPolicyIterationOptions``, ``PolicyIterationOptions``
        or ``ValueIterationOptions``.

    Returns
    -------
    SolveResult
        ``J = inf`` and ``policy = -1`` at hopeless states (``result.hopeless``),
        ``policy = -1`` at terminal states. Policy ties go to the lowest action
        index (see :func:`greedy_policy`).

        Every method honours the model's ``discount`` (:class:`~models.transition.TransitionModel`):
        ``Q(i, u) = cost(i, u) + d(i, u) sum_j p_ij(u) J(j)``; ``"graph"`` cannot.

    Raises
    ------
    ModelError
        Unknown method, options of another method, or ``"graph"`` on a stochastic or discounted model.

    Examples
    --------
    >>> from models.maze import paper_maze
    >>> r = solve(paper_maze())
    >>> r.method, r.J[:3].tolist()
    ('graph', [6.0, 6.0, 6.0])
    """
    if not isinstance(model, TransitionModel):
        raise ModelError(f"solve needs a TransitionModel, got {type(model).__name__}")
    if method not in METHODS:
        raise ModelError(f"unknown method {method!r}; methods are {list(METHODS)}")
    if method == "auto":
        if options is not None:
            method = next((k for k, v in _OPTIONS.items() if isinstance(options, v)), "")
            if not method:
                raise ModelError(f"options must be one of {[v.__name__ for v in _OPTIONS.values()]}, "
                                 f"got {type(options).__name__}")
        else:
            method = _auto_method(model)
    if options is not None and not isinstance(options, _OPTIONS[method]):
        raise ModelError(f"method {method!r} takes {_OPTIONS[method].__name__}, got {type(options).__name__}")
    if method == "graph":
        # Small models: the same answer, bit for bit, in one compiled call (the general path is Python overhead
        # there) -- once numba is loaded in this process: loading it (~0.3 s) for a model scipy solves in 0.2 ms
        # is what a one-shot process (stmplan solve) must not pay.
        small = _small_solvers()[1](model, options) if "numba" in sys.modules else None
        return small if small is not None else graph_shortest_paths(model, options)
    if method == "modified_policy_iteration":
        small = _small_solvers()[0](model, options)
        return small if small is not None else modified_policy_iteration(model, options)
    if method == "policy_iteration":
        return policy_iteration(model, options)
    return value_iteration(model, options)


#: ``method="auto"`` on a stochastic model of at most this many states (and more than the compiled one-call path
#: takes, ``models.solvers._small.MAX_STATES``) solves by exact policy iteration (SuperLU), which needs no numba:
#: the first solve in a process then pays no compiled-kernel loading (numba's import alone is ~0.25 s).
UNCOMPILED_MAX_STATES = 10_000
def _auto_method(model: TransitionModel) -> str:
    """The method ``"auto"`` takes, from the model's features: shortest paths for an undiscounted deterministic
    model; else the compiled one-call path for a tiny model (``models.solvers._small.MAX_STATES``), exact policy
    iteration without numba up to :data:`UNCOMPILED_MAX_STATES` states, modified policy iteration on compiled
    sweeps above."""
    if model.is_deterministic and not model.is_discounted:  # shortest paths do not discount
        return "graph"
    n = model.n_states
    tiny = n <= SMALL_MAX_STATES and n * model.n_actions <= SMALL_MAX_ROWS
    return "policy_iteration" if not tiny and n <= UNCOMPILED_MAX_STATES else "modified_policy_iteration"


@functools.cache
def _small_solvers():
    """``solve_small`` and ``solve_small_graph`` of :mod:`models.solvers._small`, imported on first use (numba;
    an import per call costs ~1 us)."""
    from models.solvers._small import solve_small, solve_small_graph

    return solve_small, solve_small_graph


def greedy_policy(model: TransitionModel, J: np.ndarray, *, tie_rtol: float = TIE_RTOL) -> np.ndarray:
    """Greedy policy of ``J``: per state the lowest-index action minimising ``Q``; -1 at terminal/infinite states.

    Actions within ``tie_rtol * (1 + min Q)`` of the minimum tie. If some
    non-terminal action costs no more than that tolerance (zero-cost cycles
    possible), ties go to the lowest-index tied action that moves with
    positive probability closer (in hops over tied actions) to the terminal
    set, which keeps the greedy policy of ``J*`` proper.

    Parameters
    ----------
    model : TransitionModel
    J : float array (n_states,)

    Returns
    -------
    int array (n_states,)
    """
    J = np.asarray(J, dtype=float)
    if J.shape != (model.n_states,):
        raise ModelError(f"J must have shape ({model.n_states},), got {J.shape}")
    P = positive_P(model)
    T = np.asarray(model.terminal)
    cost = masked_cost(model)
    disc = discount_rows(model)
    Q = q_from_J(P, cost, T, J, disc)
    return greedy_policy_from_q(P, cost, T, J, Q, tie_rtol=tie_rtol, leave=None if disc is None else disc < 1.0)


def bellman_residual(model: TransitionModel, J: np.ndarray) -> float:
    """``max_i |(TJ)(i) - J(i)|`` over the states where ``J`` is finite (terminal states included, where it is 0).

    ``T`` is the model's Bellman operator, discounted when the model is.

    Examples
    --------
    >>> from models.maze import paper_maze
    >>> bellman_residual(paper_maze(), solve(paper_maze()).J)
    0.0
    """
    J = np.asarray(J, dtype=float)
    if J.shape != (model.n_states,):
        raise ModelError(f"J must have shape ({model.n_states},), got {J.shape}")
    return _bellman_residual(positive_P(model), masked_cost(model), np.asarray(model.terminal), J,
                             discount_rows(model))
