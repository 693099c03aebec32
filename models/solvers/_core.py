"""Array kernels shared by the solvers: graphs from CSR, reachability, Q, greedy policies.

Everything works on whole arrays of a :class:`~models.TransitionModel`
(no Python loop over states).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from models.errors import ModelError
from models.solvers.result import SolveResult
from models.transition import TransitionModel, reach_mask, reversed_state_graph, ssp_form_rows

#: Default relative tolerance under which two Q values count as a tie.
TIE_RTOL = 1e-9

#: Largest model (states, and state-action rows) of the compiled one-call path (``models.solvers._small``).
#: Measured (one shared-machine run, best of 30): slip-0.2 mazes of 64 / 100 / 144 states (4 actions) took
#: 55 / 125 / 356 us there against 154 / 165 / 188 us on the general path; random SSPs (3 actions) of
#: 64 / 96 / 128 states 47 / 123 / 615 us against 356 / 393 / 733 us: the dense O(k^3) evaluation
#: overtakes the general path's fixed overhead at 100-150 states. Here so that choosing a method imports no numba.
SMALL_MAX_STATES = 100
SMALL_MAX_ROWS = 600


def positive_P(model: TransitionModel) -> sp.csr_matrix:
    """``model.P`` without explicit zero entries (every stored entry is a positive probability)."""
    P = model.P
    if np.all(P.data > 0):
        return P
    Q = P.copy()
    Q.data[Q.data <= 0] = 0.0
    Q.eliminate_zeros()
    return Q


def discount_rows(model: TransitionModel) -> np.ndarray | None:
    """Flat per-row discount factors ``d(i, u)`` (row ``i * n_actions + u``), or ``None`` when undiscounted.

    1 at terminal and disabled rows (``TransitionModel.discount_s_a``).
    """
    if not model.is_discounted:
        return None
    return np.ascontiguousarray(model.discount_s_a, dtype=np.float64).reshape(-1)


def leaving_states(leave: np.ndarray | None, n_actions: int, rows_ok: np.ndarray | None = None) -> np.ndarray | None:
    """States with a row (among ``rows_ok``) that exits into the stop state of the SSP form (``d < 1``)."""
    if leave is None:
        return None
    ok = leave if rows_ok is None else leave & rows_ok
    return ok.reshape(-1, n_actions).any(axis=1)


def restricted(result: SolveResult, n_states: int) -> SolveResult:
    """A result of a model's SSP form (``TransitionModel.as_ssp``) on the model's own ``n_states`` states."""

    def cut(a):
        return None if a is None else np.ascontiguousarray(a[:n_states])

    return SolveResult(J=cut(result.J), policy=cut(result.policy), Q=cut(result.Q), method=result.method,
                       stats=result.stats, hopeless=cut(result.hopeless), lower=cut(result.lower),
                       upper=cut(result.upper))


def extended(model: TransitionModel, a, what: str, fill: float, *, integer: bool) -> np.ndarray:
    """A per-state option array of ``model`` checked and extended by the SSP form's stop state (value ``fill``)."""
    a = np.asarray(a)
    if a.shape != (model.n_states,) or (integer and not np.issubdtype(a.dtype, np.integer)):
        kind = "an int array" if integer else "an array"
        raise ModelError(f"{what} must be {kind} of shape ({model.n_states},), got {a.dtype} {a.shape}")
    return np.append(a, np.asarray(fill, dtype=a.dtype if integer else float))


def entry_rows(P: sp.csr_matrix) -> np.ndarray:
    """Row of every stored entry of a CSR matrix."""
    return np.repeat(np.arange(P.shape[0], dtype=np.int64), np.diff(P.indptr))


def live_states(model: TransitionModel, P: sp.csr_matrix | None = None) -> tuple[np.ndarray, np.ndarray]:
    """States that reach the terminal set with probability one under some policy.

    The classic graph fixed point (Storm's ``Prob1E``): start from the states
    with any positive-probability path to the terminal set; drop every action
    that can leave the current set; recompute reachability with the remaining
    actions; repeat until nothing changes.

    Returns
    -------
    live : bool array (n_states,)
    allowed_rows : bool array (n_states * n_actions,)
        Actions whose successors all lie in ``live``.
    """
    P = positive_P(model) if P is None else P
    m = model.n_actions
    T = np.asarray(model.terminal)
    d = discount_rows(model)
    leave = None if d is None else d < 1.0  # rows that also exit into the stop state: it is terminal too
    rows = entry_rows(P)
    live = reach_mask(P, m, T if leave is None else T | leaving_states(leave, m))
    while True:
        out = ~live
        bad_entry = out[P.indices]
        row_bad = np.zeros(P.shape[0], dtype=bool)
        row_bad[rows[bad_entry]] = True
        allowed = ~row_bad & (np.diff(P.indptr) > 0)  # a disabled action's row is empty: never allowed
        seed = T if leave is None else T | leaving_states(leave, m, allowed)
        new = reach_mask(P, m, seed, keep=allowed[rows]) & live
        if np.array_equal(new, live):
            return live, allowed
        live = new


def hopeless_states(model: TransitionModel) -> np.ndarray:
    """States from which no policy reaches the terminal set with probability one (``J* = inf``).

    Found by graph search on positive-probability transitions (see
    :func:`live_states`). For a deterministic model these are exactly the
    states with no path to the terminal set. Storm reports ``inf`` for
    ``Rmin=? [F "goal"]`` at the same states.

    Examples
    --------
    >>> from models.maze import paper_maze
    >>> int(hopeless_states(paper_maze()).sum())
    0
    """
    return ~live_states(model)[0]


def reaches_terminal(model: TransitionModel) -> np.ndarray:
    """States with a positive-probability path into the terminal set (or the stop state of a discounted model)."""
    P = positive_P(model)
    d = discount_rows(model)
    T = np.asarray(model.terminal)
    return reach_mask(P, model.n_actions, T if d is None else T | leaving_states(d < 1.0, model.n_actions))


def masked_cost(model: TransitionModel) -> np.ndarray:
    """``model.cost`` with ``inf`` at disabled actions (``TransitionModel.enabled``).

    A disabled action's row of ``P`` is empty: with cost 0 its backup would read as a free exit.
    With ``inf`` every ``Q`` there is ``inf`` and no minimum picks it.
    """
    cost = np.asarray(model.cost)
    return cost if model.all_enabled else np.where(model.enabled, cost, np.inf)


def q_from_J(P: sp.csr_matrix, cost: np.ndarray, terminal: np.ndarray, J: np.ndarray,
             disc: np.ndarray | None = None) -> np.ndarray:
    """``Q[i, u] = cost[i, u] + d(i, u) sum_j p_ij(u) J[j]`` with ``inf`` propagating; 0 at terminal states.

    ``P`` must hold positive entries only (so ``p * inf`` never meets ``0 * inf``). ``disc``: the
    flat per-row factors ``d`` (:func:`discount_rows`), ``None`` for 1.
    """
    n, m = cost.shape
    if P.nnz == P.shape[0] and np.all(np.diff(P.indptr) == 1):  # deterministic: one successor per row
        Q = np.take(J, P.indices).reshape(n, m)
    else:
        Q = (P @ J).reshape(n, m)
    if disc is not None:
        Q *= disc.reshape(n, m)
    Q += cost
    Q[terminal] = 0.0
    return Q


def _column_min(Q: np.ndarray) -> np.ndarray:
    # Faster than Q.min(axis=1) for few columns.
    q = Q[:, 0].copy()
    for u in range(1, Q.shape[1]):
        np.minimum(q, Q[:, u], out=q)
    return q


_UINT_OF_WIDTH = {2: np.uint16, 4: np.uint32, 8: np.uint64}


def _first_true(mask: np.ndarray) -> np.ndarray:
    """Column of the first True per row of a C-contiguous bool ``(n, m)`` array (``m`` if none)."""
    n, m = mask.shape
    width = _UINT_OF_WIDTH.get(m)
    if width is None or not mask.flags.c_contiguous or np.little_endian is False:
        out = np.argmax(mask, axis=1)
        out[~mask[np.arange(n), out]] = m
        return out
    # One machine word per row: isolate the lowest set byte and count the bytes below it.
    v = mask.view(width).ravel()
    low = v & (~v + width(1))
    out = np.full(n, m, dtype=np.int64)
    out[low != 0] = 0
    for k in range(1, m):
        out += low > width(1 << (8 * k - 1))
    return out


def greedy_policy_from_q(P: sp.csr_matrix, cost: np.ndarray, terminal: np.ndarray, J: np.ndarray,
                         Q: np.ndarray, *, tie_rtol: float = TIE_RTOL, qmin: np.ndarray | None = None,
                         leave: np.ndarray | None = None) -> np.ndarray:
    """Greedy policy of ``Q`` with the engine's tie rule; -1 at terminal and infinite-``J`` states.

    Tie rule: the lowest action index among the actions whose ``Q`` is within
    ``tie_rtol * (1 + min Q)`` of the minimum. When some non-terminal action
    costs no more than that tolerance (zero-cost cycles are possible), the
    lowest-index tied action that moves, with positive probability, to a
    state closer (in hops over tied actions) to the terminal set is taken
    instead, so the policy is proper.

    ``qmin`` may pass ``min_u Q`` when the caller has it exactly (it must be
    finite exactly where ``J`` is). ``leave`` (flat, rows with ``d < 1`` of a
    discounted model): those rows also move closer, into the stop state.
    """
    n, m = cost.shape
    if qmin is None:
        qmin = _column_min(Q)
        finite = np.isfinite(qmin)
        finite &= np.isfinite(J)
    else:  # the caller knows min_u Q == J (exact shortest paths)
        finite = np.isfinite(qmin)
    finite &= ~terminal
    thr = qmin * (1.0 + tie_rtol)
    thr += tie_rtol
    policy = np.full(n, -1, dtype=np.int64)
    if not finite.any():
        return policy
    tol_max = tie_rtol * (1.0 + float(np.max(qmin, where=finite, initial=0.0)))
    # Terminal rows cost 0; any other action costing <= tol_max may close a zero-cost cycle.
    cheap = np.count_nonzero(cost <= tol_max) > m * int(np.count_nonzero(terminal))
    tied = Q <= thr[:, None]
    if not cheap:
        return np.where(finite, _first_true(tied), -1)
    if leave is not None and leave.any():  # the SSP form: the stop state is one more terminal state
        data, indices, indptr = ssp_form_rows(P, m, np.where(leave, 0.5, 1.0))
        P = sp.csr_matrix((data, indices, indptr), shape=((n + 1) * m, n + 1))
        terminal, finite = np.append(terminal, True), np.append(finite, False)
        tied = np.vstack([tied, np.ones((1, m), dtype=bool)])
        return _progress_policy(P, m, terminal, finite, tied)[:n]
    return _progress_policy(P, m, terminal, finite, tied)


def _progress_policy(P: sp.csr_matrix, m: int, terminal: np.ndarray, finite: np.ndarray,
                     tied: np.ndarray) -> np.ndarray:
    """Possible zero-cost cycles among tied actions: break ties towards the terminal set."""
    n = terminal.size
    policy = np.full(n, -1, dtype=np.int64)
    rows = entry_rows(P)
    tied_rows = (tied & finite[:, None]).reshape(-1)
    hop = csgraph.dijkstra(reversed_state_graph(P, m, keep=tied_rows[rows]), directed=True,
                           indices=np.flatnonzero(terminal), unweighted=True, min_only=True)
    progress = hop[P.indices] < hop[rows // m]
    row_progress = np.zeros(P.shape[0], dtype=bool)
    row_progress[rows[progress]] = True
    cand = tied & row_progress.reshape(n, m)
    ok = finite & cand.any(axis=1)
    policy[ok] = np.argmax(cand[ok], axis=1)
    # States without a progressing tied action (only possible with an inexact J): lowest tied index.
    rest = finite & ~ok
    policy[rest] = np.argmax(tied[rest], axis=1)
    return policy


def residual_of_arrays(P: sp.csr_matrix, cost: np.ndarray, terminal: np.ndarray, J: np.ndarray,
                       disc: np.ndarray | None = None) -> float:
    """``max |(TJ)(i) - J(i)|`` over states with finite ``J`` (0 if none); ``inf`` if ``TJ`` is infinite there."""
    TJ = _column_min(q_from_J(P, cost, terminal, J, disc))
    fin = np.isfinite(J)
    if not fin.any():
        return 0.0
    return float(np.max(np.abs(TJ[fin] - J[fin])))
