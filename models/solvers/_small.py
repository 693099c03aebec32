r"""Small models in one compiled call: exact policy iteration on a dense system, or Dijkstra when deterministic.

On a model of a few dozen states the general engine (:mod:`models.solvers.mpi`)
spends its time in Python, numpy and scipy overhead: sparse constructors, a
dozen kernel dispatches, the zero-cost tie branch's reversed graph and
Dijkstra. :func:`solve_small` does the whole solve in one numba kernel:

1. **Prob1E** (``_ssp_kernels.prob1e``): live states and allowed actions;
   the others get ``J = inf`` exactly.
2. **Howard policy iteration** from the proper start
   ``_ssp_kernels.descending_policy``: evaluate :math:`J^\mu` by Gaussian
   elimination (no pivoting: an M-matrix) of :math:`(I - P_\mu) J = g_\mu` on the live
   non-terminal states, then switch a state only where its best ``Q`` beats
   the current action by more than ``improve_rtol * (1 + |Q|)``. Strict
   improvements keep the policy proper (zero-cost cycles included); the final
   policy is checked proper by graph search all the same (its ``J^mu`` with
   ``T J = J`` is then optimal among proper policies). When no
   state switches but the Bellman residual still exceeds ``tol``, the
   improvement is repeated with ``improve_rtol = 0``, as the general engine does.
3. **The engine's outputs**: ``Q`` with :func:`~models.solvers._core.q_from_J`'s
   float operations (``sum_j p_ij(u) J[j]`` in row order, then ``+ cost``, 0 at
   terminal states), the Bellman residual over the finite non-terminal states,
   and the greedy policy with :func:`~models.solvers._core.greedy_policy_from_q`'s
   tie rule, its zero-cost branch included (hop distances over tied rows from
   the terminal set; the lowest-index tied action that moves closer, else the
   lowest tied index).

:func:`solve_small_graph` does the same for deterministic models: scipy's
Dijkstra relaxations (the same floats), then the same ``Q`` and tie rule.

Discounted models (``TransitionModel.discount``): :func:`solve_small` passes the
per-row factors ``d``; the kernel then reads each row as the row of the SSP form
(``d p_ij(u)`` and an exit ``1 - d`` into a cost-free stop state): Prob1E and the
proper start count the exit, the evaluation solves ``(I - D_mu P_mu) J = g_mu``,
``Q = cost + d sum_j p_ij(u) J[j]`` (``q_from_J``'s floats with ``disc``), and the
tie rule's hop search starts from the stop state too. :func:`solve_small_graph`
declines discounted models (shortest paths do not discount).

Anything doubtful (a pivot below :data:`PIVOT_MIN`, an improper or negative
evaluation, more improvement steps than ``max_rounds``) returns ``None`` and
the general engine answers.

Note: numba's cache of :func:`_small_kernel` is keyed on this file only; after
editing the kernels of ``_ssp_kernels`` it calls, touch this file (or clear
``__pycache__``) so that the cached kernel is recompiled.
"""

from __future__ import annotations

import time

import numba as nb
import numpy as np

from models.solvers._core import SMALL_MAX_ROWS as MAX_ROWS
from models.solvers._core import SMALL_MAX_STATES as MAX_STATES
from models.solvers._core import discount_rows
from models.solvers._ssp_kernels import (
    cheap_rows,
    compact_rows,
    descending_policy,
    prob1e,
    progress_policy,
    q_and_residual,
    reverse_entries,
)
from models.solvers.graph import GraphOptions
from models.solvers.mpi import ModifiedPolicyIterationOptions
from models.solvers.result import SolveResult, SolveStats
from models.transition import TransitionModel

__all__ = ["solve_small", "solve_small_graph", "MAX_STATES", "MAX_ROWS", "MAX_GRAPH_STATES", "MAX_GRAPH_ROWS",
           "PIVOT_MIN"]

#: The same for deterministic models (:func:`solve_small_graph`, an O(n^2) Dijkstra). Measured (deterministic
#: mazes, 4 actions, best of 30): 100 / 225 / 400 / 625 states took 22 / 67 / 173 / 387 us here against
#: 181 / 179 / 200 / 222 us for :func:`~models.solvers.graph_shortest_paths`.
MAX_GRAPH_STATES = 300
MAX_GRAPH_ROWS = 3000
#: Smallest accepted pivot of the policy's system ``I - P_mu`` (1 - the probability of returning to the
#: pivot's state); the final Bellman residual check (``<= tol``, as in the general engine) guards accuracy.
PIVOT_MIN = 1e-10

_DEFAULT = ModifiedPolicyIterationOptions()
_DEFAULT_GRAPH = GraphOptions()

_OK, _SINGULAR, _IMPROPER, _NOT_CONVERGED = 0, 1, 2, 3
#: An undiscounted model's ``disc`` and ``leave`` (one compiled specialisation for both kinds of model).
_NO_DISC, _NO_LEAVE = np.empty(0), np.empty(0, dtype=np.bool_)


@nb.njit(cache=True, nogil=True)
def _policy_proper(rptr, rrow, grow, m, terminal, work, mu, seen, queue, leave):
    """Whether every work state reaches the terminal set (or, ``leave``, the stop state) with positive
    probability under ``mu`` (``rrow``: rows of :func:`~models.solvers._ssp_kernels.row_groups`, ``grow``)."""
    n = terminal.size
    k = 0
    for i in range(n):
        seen[i] = terminal[i]
        if terminal[i]:
            queue[k] = i
            k += 1
    if leave.size:
        for i in range(n):
            if not seen[i] and mu[i] >= 0 and leave[i * m + mu[i]]:
                seen[i] = True
                queue[k] = i
                k += 1
    head = 0
    while head < k:
        j = queue[head]
        head += 1
        for e in range(rptr[j], rptr[j + 1]):
            r = grow[rrow[e]]
            i = r // m
            if not seen[i] and mu[i] == r - i * m:
                seen[i] = True
                queue[k] = i
                k += 1
    for s in range(work.size):
        if not seen[work[s]]:
            return False
    return True


@nb.njit(cache=True, nogil=True)
def _evaluate(indptr, indices, data, c, m, work, pos, mu, A, b, J, disc):
    """``J[work] = J^mu`` by Gaussian elimination; False if a pivot is below ``PIVOT_MIN`` or ``J`` is not >= 0.

    ``disc`` (length 0 if none): the system is ``(I - D_mu P_mu) J = g_mu``."""
    k = work.size
    for s in range(k):
        for t in range(k):
            A[s, t] = 0.0
        A[s, s] = 1.0
        r = work[s] * m + mu[work[s]]
        b[s] = c[r]
        for e in range(indptr[r], indptr[r + 1]):
            t = pos[indices[e]]
            if t >= 0:  # terminal successors have J = 0; allowed rows never reach hopeless states
                if disc.size:
                    A[s, t] -= disc[r] * data[e]
                else:
                    A[s, t] -= data[e]
    # No pivoting: I - P_mu of a proper policy is a nonsingular M-matrix, whose pivots are all positive and
    # whose elimination only adds non-negative terms to b and to the off-diagonal entries (stable, J >= 0).
    for col in range(k):
        piv = A[col, col]
        if not piv > PIVOT_MIN:
            return False
        for r in range(col + 1, k):
            f = A[r, col] / piv
            if f != 0.0:
                for t in range(col + 1, k):
                    A[r, t] -= f * A[col, t]
                b[r] -= f * b[col]
    for s in range(k - 1, -1, -1):
        acc = b[s]
        for t in range(s + 1, k):
            acc -= A[s, t] * b[t]
        b[s] = acc / A[s, s]
        if not (b[s] >= 0.0 and b[s] < np.inf):  # J^mu of a proper policy with costs >= 0 is finite, >= 0
            return False
    for s in range(k):
        J[work[s]] = b[s]
    return True


@nb.njit(cache=True, nogil=True)
def _improve(indptr, indices, data, c, m, allowed, self_loop, work, mu, J, improve_rtol, disc):
    """One Howard improvement at fixed ``J``; returns (switches, max_s |min_u Q(s, u) - J(s)|).

    Pure self loops (``self_loop``) are skipped, as in the general engine: never strictly better.
    ``disc`` (length 0 if none): ``Q = c + d sum p J``.
    """
    switches = 0
    res = 0.0
    for s in range(work.size):
        i = work[s]
        cur = mu[i]
        best = np.inf
        bu = -1
        qcur = np.inf
        for u in range(m):
            r = i * m + u
            if not allowed[r] or self_loop[r]:
                continue
            acc = 0.0
            for e in range(indptr[r], indptr[r + 1]):
                acc += data[e] * J[indices[e]]
            if disc.size:
                acc *= disc[r]
            acc += c[r]
            if u == cur:
                qcur = acc
            if acc < best:
                best = acc
                bu = u
        if bu != cur and best < qcur - improve_rtol * (1.0 + abs(qcur)):
            mu[i] = bu
            switches += 1
        d = abs(best - J[i])
        if d > res:
            res = d
    return switches, res


@nb.njit(cache=True, nogil=True)
def _greedy(gptr, cptr, cidx, cdat, ccost, cact, qstate, terminal, m, J, Q, qmin, disc, tie_rtol, rptr, rrow, policy,
            leave):
    """``Q``, ``qmin`` and ``policy``, the greedy policy of ``J`` with the engine's tie rule (``q_and_residual``,
    then ``progress_policy`` when zero-cost cycles are possible); returns the Bellman residual."""
    tied = np.empty(ccost.size, dtype=np.bool_)
    res, top, n_term = q_and_residual(gptr, cptr, cidx, cdat, ccost, cact, terminal, m, J, Q, qmin, disc, tie_rtol,
                                      policy, tied)
    if cheap_rows(ccost, tie_rtol * (1.0 + top)) > m * n_term:
        progress_policy(gptr, cptr, cidx, cact, qstate, terminal, m, tied, rptr, rrow, policy, leave)
    return res


@nb.njit(cache=True, nogil=True)
def _grouped(grow, c, disc, leave):
    """``c``, ``disc`` and ``leave`` (per model row; the last two of length 0 if undiscounted) per grouped row."""
    cc = np.empty(grow.size)
    for q in range(grow.size):
        cc[q] = c[grow[q]]
    if disc.size == 0:
        return cc, disc, leave
    cd = np.empty(grow.size)
    cl = np.empty(grow.size, dtype=np.bool_)
    for q in range(grow.size):
        cd[q] = disc[grow[q]]
        cl[q] = leave[grow[q]]
    return cc, cd, cl


@nb.njit(cache=True, nogil=True)
def _small_kernel(indptr, indices, data, cost, terminal, enabled, improve_rtol, tie_rtol, tol, max_steps,
                  J, Q, policy, hopeless, disc, leave):
    """The whole solve into ``J``, ``Q``, ``policy``, ``hopeless``; returns (evaluations, backups, residual, status).

    ``disc``, ``leave`` (flat per-row discount factors and ``disc < 1``, both of length 0 if none): a discounted
    model.
    """
    n, m = cost.shape
    nrows = n * m
    c = np.empty(nrows)  # masked_cost, flat: inf at disabled actions
    for i in range(n):
        for u in range(m):
            c[i * m + u] = cost[i, u] if enabled[i, u] else np.inf
    rrow = np.empty(indptr[nrows], dtype=np.int32)
    gptr, cptr, cact, qstate, grow = compact_rows(indptr, n, m)
    cc, cd, cl = _grouped(grow, c, disc, leave)
    rptr = reverse_entries(cptr, indices, n, rrow)
    live, allowed_q, order, level = prob1e(cptr, indices, qstate, m, rptr, rrow, terminal, cl)
    allowed = np.zeros(nrows, dtype=np.bool_)  # per model row (a disabled action's empty row: never)
    for q in range(grow.size):
        allowed[grow[q]] = allowed_q[q]
    self_loop = np.zeros(nrows, dtype=np.bool_)
    for r in range(nrows):
        d = 0.0
        for e in range(indptr[r], indptr[r + 1]):
            if indices[e] == r // m:
                d += data[e]
        if disc.size:
            d *= disc[r]
        self_loop[r] = d >= 1.0
    mu = descending_policy(gptr, cptr, indices, data, cc, cact, allowed_q, live, terminal, level, cd)
    k = 0
    for i in order:
        if not terminal[i]:
            k += 1
    work = np.empty(k, dtype=np.int64)
    pos = np.full(n, -1, dtype=np.int64)
    k = 0
    for i in order:
        if not terminal[i]:
            work[k] = i
            pos[i] = k
            k += 1
    for i in range(n):
        J[i] = 0.0 if terminal[i] else np.inf
        hopeless[i] = not live[i]
    A = np.empty((k, k))
    b = np.empty(k)
    seen = np.empty(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    evaluations = 0
    backups = 0
    status = _OK
    rtol = improve_rtol
    switches = 1
    # Howard's method takes a handful of steps; many more mean switches on rounding noise (improve_rtol = 0).
    max_steps = min(max_steps, 2 * nrows + 16)
    while k > 0 and switches > 0:
        if evaluations >= max_steps:
            status = _NOT_CONVERGED
            break
        if not _evaluate(indptr, indices, data, c, m, work, pos, mu, A, b, J, disc):
            status = _SINGULAR
            break
        evaluations += 1
        switches, res = _improve(indptr, indices, data, c, m, allowed, self_loop, work, mu, J, rtol, disc)
        backups += k
        if switches == 0 and res > tol and rtol > 0.0:
            # Improvements below improve_rtol * (1 + |Q|) still exceed tol: take any.
            rtol = 0.0
            switches, res = _improve(indptr, indices, data, c, m, allowed, self_loop, work, mu, J, rtol, disc)
            backups += k
    # The evaluated policy is proper (graph search): J = J^mu with T J = J (checked below) is then optimal.
    if status == _OK and k > 0 and not _policy_proper(rptr, rrow, grow, m, terminal, work, mu, seen, queue, leave):
        status = _IMPROPER
    qmin = np.empty(n)
    residual = _greedy(gptr, cptr, indices, data, cc, cact, qstate, terminal, m, J, Q, qmin, cd, tie_rtol, rptr, rrow,
                       policy, cl)
    if status == _OK and not residual <= tol:
        status = _NOT_CONVERGED
    return evaluations, backups, residual, status


@nb.njit(cache=True, nogil=True)
def _graph_kernel(indptr, indices, data, cost, terminal, enabled, tie_rtol, J, Q, policy, hopeless):
    """Dijkstra from the terminal set into ``J`` (``d[j] + w`` as scipy's), then ``Q``, ``policy``, ``hopeless``.

    Array-based Dijkstra (``O(n^2)``, no heap: the models are small); the relaxations are scipy's, so the
    distances are the same floats.
    """
    n, m = cost.shape
    nrows = n * m
    c = np.empty(nrows)
    for i in range(n):
        for u in range(m):
            c[i * m + u] = cost[i, u] if enabled[i, u] else np.inf
    rrow = np.empty(indptr[nrows], dtype=np.int32)
    gptr, cptr, cact, qstate, grow = compact_rows(indptr, n, m)
    rptr = reverse_entries(cptr, indices, n, rrow)
    done = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        J[i] = 0.0 if terminal[i] else np.inf
    for _ in range(n):
        j = -1
        for i in range(n):
            if not done[i] and J[i] < np.inf and (j < 0 or J[i] < J[j]):
                j = i
        if j < 0:
            break
        done[j] = True
        for e in range(rptr[j], rptr[j + 1]):
            r = grow[rrow[e]]
            i = r // m
            d = J[j] + cost[i, r - i * m]
            if d < J[i]:
                J[i] = d
    for i in range(n):
        hopeless[i] = not J[i] < np.inf
    qmin = np.empty(n)
    # Dijkstra's J[i] is J[j] + cost exactly, the same float as Q's: min_u Q = J.
    # (data: a deterministic model's probabilities are all 1; the empty arrays made here, not global constants,
    # which numba would type read-only: the same specialisation of greedy as every other caller's)
    _greedy(gptr, cptr, indices, data, c[grow], cact, qstate, terminal, m, J, Q, qmin, np.empty(0), tie_rtol, rptr,
            rrow, policy, np.empty(0, dtype=np.bool_))


def solve_small(model: TransitionModel, opts: ModifiedPolicyIterationOptions | None = None) -> SolveResult | None:
    """``modified_policy_iteration(model, opts)``'s answer for a small model in one compiled call, else ``None``.

    Parameters
    ----------
    model : TransitionModel
    opts : ModifiedPolicyIterationOptions, optional
        ``improve_rtol``, ``tie_rtol``, ``tol`` and ``max_rounds`` (a cap on
        improvement steps here) apply; the sweep options do not (the
        evaluation is exact).

    Returns
    -------
    SolveResult or None
        ``method="modified_policy_iteration"``, ``stats.iterations`` the policy
        evaluations (improvement steps), ``stats.backups`` the single-state
        improvements. ``None`` when ``opts.sound`` is set, the model has more
        than :data:`MAX_STATES` states or :data:`MAX_ROWS` state-action rows, or
        the solve is numerically doubtful (see the module docstring): the
        caller then runs the general engine.

    Examples
    --------
    >>> from models.maze import grid_maze
    >>> r = solve_small(grid_maze((4, 4), slip=0.2))
    >>> r.method, bool(r.stats.converged), r.stats.residual < 1e-9
    ('modified_policy_iteration', True, True)
    """
    opts = _DEFAULT if opts is None else opts
    cost = model.cost
    n, m = cost.shape
    if opts.sound or n > MAX_STATES or n * m > MAX_ROWS:
        return None
    t0 = time.perf_counter()
    P = model.P
    J, Q = np.empty(n), np.empty((n, m))
    policy, hopeless = np.empty(n, dtype=np.int64), np.empty(n, dtype=bool)
    disc = discount_rows(model)
    evaluations, backups, residual, status = _small_kernel(
        P.indptr, P.indices, P.data, cost, model.terminal, model.enabled, opts.improve_rtol, opts.tie_rtol,
        opts.tol, opts.max_rounds, J, Q, policy, hopeless, _NO_DISC if disc is None else disc.copy(),  # writable
        _NO_LEAVE if disc is None else disc < 1.0)
    if status != _OK:
        return None
    stats = _frozen(SolveStats, {"iterations": evaluations, "backups": backups, "seconds": time.perf_counter() - t0,
                                 "residual": residual, "converged": True})
    return _frozen(SolveResult, {"J": J, "policy": policy, "Q": Q, "method": "modified_policy_iteration",
                                 "stats": stats, "hopeless": hopeless, "lower": None, "upper": None})


def solve_small_graph(model: TransitionModel, opts: GraphOptions | None = None) -> SolveResult | None:
    """``graph_shortest_paths(model, opts)``'s answer for a small deterministic model in one compiled call, else ``None``.

    Parameters
    ----------
    model : TransitionModel
    opts : GraphOptions, optional

    Returns
    -------
    SolveResult or None
        ``method="graph"``, the same ``J`` (the same float additions as scipy's
        Dijkstra), ``Q``, policy (``greedy_policy_from_q`` with ``qmin = J``) and
        counters. ``None`` for a stochastic model, the ``"networkx"`` backend,
        or more than :data:`MAX_GRAPH_STATES` states.

    Examples
    --------
    >>> from models.maze import paper_maze
    >>> solve_small_graph(paper_maze()).J.reshape(3, 3, 3)[:, :, 0].tolist()
    [[6.0, 5.0, 4.0], [7.0, 8.0, 3.0], [0.0, 1.0, 2.0]]
    """
    opts = _DEFAULT_GRAPH if opts is None else opts
    cost = model.cost
    n, m = cost.shape
    if opts.backend != "scipy" or n > MAX_GRAPH_STATES or n * m > MAX_GRAPH_ROWS or not model.is_deterministic \
            or model.is_discounted:
        return None
    t0 = time.perf_counter()
    P = model.P
    J, Q = np.empty(n), np.empty((n, m))
    policy, hopeless = np.empty(n, dtype=np.int64), np.empty(n, dtype=bool)
    _graph_kernel(P.indptr, P.indices, P.data, cost, model.terminal, model.enabled, opts.tie_rtol, J, Q, policy,
                  hopeless)
    stats = _frozen(SolveStats, {"iterations": 1, "backups": 0, "seconds": time.perf_counter() - t0,
                                 "residual": 0.0, "converged": True})
    return _frozen(SolveResult, {"J": J, "policy": policy, "Q": Q, "method": "graph", "stats": stats,
                                 "hopeless": hopeless, "lower": None, "upper": None})


def _frozen(cls, fields: dict):
    """An instance of the frozen dataclass ``cls`` holding ``fields`` (every field), its ``__init__`` skipped.

    The generated ``__init__`` of a frozen dataclass sets each field through
    ``object.__setattr__``: measured 2.4 us for a ``SolveResult`` with its
    ``SolveStats``, a third of a small solve; filling ``__dict__`` takes 0.9 us.
    The instance is the same (a test compares it field by field with one built normally).
    """
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj
