"""Graph layer of the engine: networkx views of a model and exact shortest paths for deterministic models.

For a deterministic model, ``J*(i)`` is the length of the cheapest path from
``i`` into the terminal set, edge ``i -> j`` weighing ``cost[i, u]``. All of
them come from one multi-source Dijkstra run from the terminal set on the
reversed graph ``j -> i``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import csgraph

from models.errors import ModelError
from models.solvers._core import (
    TIE_RTOL,
    entry_rows,
    greedy_policy_from_q,
    masked_cost,
    positive_P,
    q_from_J,
)
from models.solvers.result import SolveResult, SolveStats
from models.transition import TransitionModel, discount_text, reversed_state_graph

if TYPE_CHECKING:
    import networkx as nx

__all__ = ["GraphOptions", "graph_shortest_paths", "graph_view", "GRAPH_BACKENDS", "strongly_connected_components",
           "policy_path"]

#: Models at least this large get Q and the policy from one compiled pass (numba loads once, ~0.3 s).
_COMPILED_MIN_STATES = 50_000


def _zero_cost_ties(cost: np.ndarray, terminal: np.ndarray, J: np.ndarray, tie_rtol: float) -> bool:
    """Whether some non-terminal action costs within the tie tolerance (``greedy_policy_from_q``'s test)."""
    fin = np.isfinite(J) & ~terminal
    tol_max = tie_rtol * (1.0 + float(np.max(J, where=fin, initial=0.0)))
    return int(np.count_nonzero(cost <= tol_max)) > cost.shape[1] * int(np.count_nonzero(terminal))


#: Backends of :func:`graph_shortest_paths`.
GRAPH_BACKENDS = ("scipy", "networkx")


@dataclass(frozen=True)
class GraphOptions:
    """Options of the ``graph`` method.

    Attributes
    ----------
    backend : {"scipy", "networkx"}
        ``"scipy"`` (default, fastest measured): ``scipy.sparse.csgraph.dijkstra``
        multi-source with ``min_only=True`` on the reversed CSR graph built
        straight from ``model.P``'s arrays. ``"networkx"``:
        ``networkx.multi_source_dijkstra_path_length`` on :func:`graph_view`-like
        reversed ``DiGraph``.
    tie_rtol : float
        Relative tolerance of the policy's tie rule (see :func:`models.solvers.greedy_policy`).
    """

    backend: str = "scipy"
    tie_rtol: float = TIE_RTOL

    def __post_init__(self) -> None:
        if self.backend not in GRAPH_BACKENDS:
            raise ModelError(f"graph backend must be one of {GRAPH_BACKENDS}, got {self.backend!r}")
        if not (self.tie_rtol >= 0):
            raise ModelError(f"tie_rtol must be >= 0, got {self.tie_rtol!r}")


def graph_view(model: TransitionModel, *, multigraph: bool = False) -> nx.DiGraph:
    """The model's transition graph as networkx: one node per state, one edge per positive ``p_ij(u)``.

    Parameters
    ----------
    model : TransitionModel
    multigraph : bool
        False (default): a ``DiGraph``; where several actions lead ``i -> j``,
        the edge carries the cheapest of them (ties: lowest action index).
        True: a ``MultiDiGraph`` with one edge per ``(i, u, j)``, keyed by ``u``.

    Returns
    -------
    networkx.DiGraph or networkx.MultiDiGraph
        Nodes ``0 .. n_states - 1`` with attributes ``terminal`` (bool) and
        ``label``; edges with ``action`` (index), ``action_name``,
        ``probability`` and ``cost``.

    Examples
    --------
    >>> from models.maze import paper_maze
    >>> G = graph_view(paper_maze())
    >>> G.edges[0, 9]["action_name"], G.edges[0, 9]["cost"]
    ('ur', 1.0)
    """
    P = positive_P(model)
    m = model.n_actions
    rows = entry_rows(P)
    src, act = np.divmod(rows, m)
    dst, prob = P.indices, P.data
    c = np.asarray(model.cost)[src, act]
    import networkx as nx  # only here and in the networkx backend: ~0.1 s of every solve's start-up otherwise

    G = nx.MultiDiGraph() if multigraph else nx.DiGraph()
    G.add_nodes_from((i, {"terminal": bool(t), "label": model.state_label(i)}) for i, t in enumerate(model.terminal))
    names = model.actions
    if multigraph:
        G.add_edges_from((int(i), int(j), int(u), {"action": int(u), "action_name": names[u], "probability": float(p),
                                                   "cost": float(w)}) for i, j, u, p, w in zip(src, dst, act, prob, c))
        return G
    # Cheapest action per (i, j), ties to the lowest action index: add in decreasing preference.
    order = np.lexsort((-act, -c, dst, src))
    G.add_edges_from((int(src[k]), int(dst[k]), {"action": int(act[k]), "action_name": names[act[k]],
                                                  "probability": float(prob[k]), "cost": float(c[k])}) for k in order)
    return G


def _require_deterministic(model: TransitionModel) -> None:
    # Every enabled row has >= 1 entry (rows sum to one), a disabled one none.
    if not model.is_deterministic:
        counts = np.diff(model.P.indptr)
        row = int(np.flatnonzero((counts != 1) & model.enabled.ravel())[0])
        i, u = divmod(row, model.n_actions)
        raise ModelError(f"method 'graph' needs a deterministic model, but state {i} {model.state_label(i)} "
                         f"action {u} ({model.actions[u]!r}) has {int(counts[row])} successors; "
                         f"use 'policy_iteration' or 'value_iteration'")


def _dijkstra_scipy(model: TransitionModel) -> np.ndarray:
    P = model.P
    cost = np.asarray(model.cost).reshape(-1)
    # One entry per row (every action enabled): entry k is row k's, no row index array needed.
    w = cost if P.nnz == P.shape[0] else cost[entry_rows(P)]
    R = reversed_state_graph(P, model.n_actions, weights=w)
    return csgraph.dijkstra(R, directed=True, indices=np.flatnonzero(model.terminal), min_only=True)


def _dijkstra_networkx(model: TransitionModel) -> np.ndarray:
    P = model.P
    m = model.n_actions
    n = model.n_states
    rows = entry_rows(P)  # one entry per enabled row (disabled rows are empty)
    src = rows // m
    dst = P.indices
    w = np.asarray(model.cost).reshape(-1)[rows]
    # Reversed edges j -> i; keep the cheapest of parallel edges (added last wins in a DiGraph).
    order = np.lexsort((-w, src, dst))
    import networkx as nx

    R = nx.DiGraph()
    R.add_nodes_from(range(n))
    R.add_weighted_edges_from(zip(dst[order].tolist(), src[order].tolist(), w[order].tolist()))
    dist = nx.multi_source_dijkstra_path_length(R, set(np.flatnonzero(model.terminal).tolist()))
    J = np.full(n, np.inf)
    if dist:
        k = np.fromiter(dist.keys(), dtype=np.int64, count=len(dist))
        J[k] = np.fromiter(dist.values(), dtype=float, count=len(dist))
    return J


def graph_shortest_paths(model: TransitionModel, options: GraphOptions | None = None) -> SolveResult:
    """Exact optimal cost-to-go of a deterministic model by shortest paths to the terminal set.

    ``J`` is the Dijkstra distance into the terminal set (``inf`` where no path
    exists: those states are ``hopeless``); the policy is greedy on ``Q`` of
    ``J`` with the engine's tie rule (lowest action index among ties).

    Parameters
    ----------
    model : TransitionModel
        Deterministic (one successor per state-action).
    options : GraphOptions, optional

    Raises
    ------
    ModelError
        The model is stochastic or discounted (``TransitionModel.is_discounted``).

    Examples
    --------
    >>> from models.maze import paper_maze
    >>> r = graph_shortest_paths(paper_maze())
    >>> r.J.reshape(3, 3, 3)[:, :, 0].tolist()
    [[6.0, 5.0, 4.0], [7.0, 8.0, 3.0], [0.0, 1.0, 2.0]]
    """
    opts = GraphOptions() if options is None else options
    if not isinstance(opts, GraphOptions):
        raise ModelError(f"options of method 'graph' must be GraphOptions, got {type(opts).__name__}")
    t0 = time.perf_counter()
    _require_deterministic(model)
    if model.is_discounted:
        raise ModelError(f"method 'graph' (shortest paths) cannot discount, and this model has discount "
                         f"{discount_text(model)}; use 'modified_policy_iteration', 'policy_iteration' "
                         f"or 'value_iteration'")
    if not np.any(model.terminal):
        J = np.full(model.n_states, np.inf)
    else:
        J = _dijkstra_scipy(model) if opts.backend == "scipy" else _dijkstra_networkx(model)
    terminal = np.asarray(model.terminal)
    J[terminal] = 0.0
    cost = masked_cost(model)
    # Dijkstra's d[i] is min over in-edges of d[j] + w with the same float additions as Q: min_u Q == J.
    # (the compiled pass reads one P entry per row: models with disabled actions, whose rows are empty, take the other)
    if model.n_states >= _COMPILED_MIN_STATES and model.all_enabled and \
            not _zero_cost_ties(cost, terminal, J, opts.tie_rtol):
        from models.solvers import _ssp_kernels as K  # one compiled pass instead of five array passes

        Q, policy = K.deterministic_q_policy(model.P.indices, cost, J, terminal, model.n_actions,
                                             float(opts.tie_rtol))
    else:
        Q = q_from_J(model.P, cost, terminal, J)
        policy = greedy_policy_from_q(model.P, cost, terminal, J, Q, tie_rtol=opts.tie_rtol, qmin=J)
    hopeless = ~np.isfinite(J)
    seconds = time.perf_counter() - t0
    return SolveResult(J=J, policy=policy, Q=Q, method="graph",
                       stats=SolveStats(iterations=1, backups=0, seconds=seconds, residual=0.0, converged=True),
                       hopeless=hopeless)


def strongly_connected_components(model: TransitionModel) -> tuple[int, np.ndarray]:
    """Strongly connected components of the positive-probability transition graph (all actions).

    Returns
    -------
    n_components : int
    labels : int array (n_states,)
        Component of every state (``scipy.sparse.csgraph.connected_components``, ``connection="strong"``).

    Examples
    --------
    >>> from models.maze import paper_maze
    >>> n, labels = strongly_connected_components(paper_maze())
    >>> n                     # every goal state is its own component; the other 24 states form one
    4
    """
    P = positive_P(model)
    fwd = reversed_state_graph(P, model.n_actions).T.tocsr()
    # scipy 1.17's strong components loop forever on duplicate entries (parallel actions): merge them.
    fwd.sum_duplicates()
    n, labels = csgraph.connected_components(fwd, directed=True, connection="strong")
    return int(n), labels.astype(np.int64)


def policy_path(model: TransitionModel, policy: np.ndarray, start: int, *, max_steps: int | None = None) -> list[int]:
    """States visited from ``start`` under ``policy`` in a deterministic model, up to a terminal state.

    Parameters
    ----------
    model : TransitionModel
        Deterministic.
    policy : int array (n_states,)
        Action per state, e.g. ``solve(model).policy``.
    start : int
        Start state.
    max_steps : int, optional
        Cap on the path length (default ``n_states``).

    Returns
    -------
    list of int
        ``[start, ..., terminal]``.

    Raises
    ------
    ModelError
        Stochastic model, bad start, a state without an action (-1) before the goal, or a loop.

    Examples
    --------
    >>> from models.maze import paper_maze
    >>> from models.solvers import solve
    >>> m = paper_maze()
    >>> [m.state_label(i) for i in policy_path(m, solve(m).policy, m.state_of((1, 2, 0)))]
    ['(ix=2, iy=3, iz=1)', '(ix=3, iy=3, iz=1)', '(ix=3, iy=2, iz=1)', '(ix=3, iy=1, iz=1)']
    """
    _require_deterministic(model)
    mu = np.asarray(policy)
    if mu.shape != (model.n_states,):
        raise ModelError(f"policy must have shape ({model.n_states},), got {mu.shape}")
    i = int(start)
    if not 0 <= i < model.n_states:
        raise ModelError(f"start state {start} outside 0..{model.n_states - 1}")
    cap = model.n_states if max_steps is None else int(max_steps)
    dst = model.P.indices
    path, seen = [i], {i}
    while not model.terminal[i]:
        u = int(mu[i])
        if not 0 <= u < model.n_actions:
            raise ModelError(f"policy has no action ({u}) at state {i} {model.state_label(i)} before the goal")
        if len(path) > cap:
            raise ModelError(f"no terminal state within {cap} steps from state {start}")
        if not model.enabled[i, u]:
            raise ModelError(f"policy picks action {u} ({model.actions[u]!r}) at state {i} {model.state_label(i)}, "
                             f"where it is disabled")
        i = int(dst[model.P.indptr[i * model.n_actions + u]])  # disabled rows are empty: index by the row pointer
        if i in seen:
            raise ModelError(f"policy loops at state {i} {model.state_label(i)} without reaching the goal")
        seen.add(i)
        path.append(i)
    return path
