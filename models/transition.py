r"""The transition model: one frozen object shared by every part of stmplan.

A model is a stochastic shortest-path problem over ``n_states`` states and
``n_actions`` actions:

* ``P`` -- CSR matrix of shape ``(n_states * n_actions, n_states)``; row
  ``i * n_actions + u`` is the distribution :math:`p_{i\cdot}(u)`;
* ``cost`` -- ``(n_states, n_actions)`` expected stage cost
  :math:`\sum_j p_{ij}(u) g(i, u, j)`, finite and non-negative;
* ``terminal`` -- ``(n_states,)`` bool; terminal rows are cost-free self loops;
* ``enabled`` -- ``(n_states, n_actions)`` bool, the control set :math:`U(i)` of
  each state (default: every action everywhere). The row of a disabled action
  is empty in ``P`` (and ``counts``) and its cost is 0.
* ``discount`` -- optional: the paper's discount rate :math:`\alpha` (Eq. 1), a
  scalar in (0, 1], or per-row factors ``d(i, u)`` in (0, 1], shape
  ``(n_states, n_actions)`` (a semi-Markov macro step lasting ``k(i, u)`` frames
  of a per-frame discount ``gamma`` has ``d = gamma ** k``). The Bellman
  operator is :math:`Q(i, u) = g(i, u) + d(i, u) \sum_j p_{ij}(u) J(j)`.
  ``None`` (default): the undiscounted SSP, ``d = 1``.

States are cells of a :class:`~models.grid.StateGrid`; ``cells[i]`` is the
flat grid cell of state ``i``.

The stored ``P`` (and ``counts``) is canonical: float64 data, sorted column
indices, no duplicate and no explicitly stored zero entries, int32 indices
when they fit (int64 otherwise). Two models built from the same numbers
therefore hold bit-identical arrays and save to identical bytes.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
import scipy.sparse as sp

from models._atomic import atomic_write_bytes
from models._format import model_bytes
from models.errors import ModelError
from models.grid import Coordinate, StateGrid

__all__ = ["TransitionModel", "ROW_SUM_TOL", "STOP_COORDINATE", "models_equal", "evaluate_on", "reach_mask",
           "reversed_state_graph", "ssp_form_rows", "start_state_array", "discount_text",
           "discount_range"]

#: Largest accepted deviation of a probability row sum from one.
ROW_SUM_TOL = 1e-9
#: Name of the coordinate :meth:`TransitionModel.as_ssp` adds (underscores appended while the model has it).
STOP_COORDINATE = "stopped"


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.flags.writeable = False
    return a


def _real_dtype_ok(dtype: np.dtype) -> bool:
    return np.issubdtype(dtype, np.bool_) or np.issubdtype(dtype, np.integer) or np.issubdtype(dtype, np.floating)


def _canonical_csr(m, shape: tuple[int, int], what: str) -> sp.csr_matrix:
    """Copy of ``m`` as canonical read-only CSR (float64, sorted, no duplicates, no stored zeros)."""
    if not sp.issparse(m):
        raise ModelError(f"{what} must be a scipy.sparse matrix, got {type(m).__name__}")
    if tuple(m.shape) != tuple(shape):
        raise ModelError(f"{what} must have shape {shape} (n_states * n_actions, n_states), got {tuple(m.shape)}")
    if not _real_dtype_ok(m.dtype):
        raise ModelError(f"{what} must hold real numbers, got dtype {m.dtype}")
    csr = sp.csr_matrix(m, dtype=np.float64, copy=True)
    csr.sum_duplicates()
    csr.eliminate_zeros()  # NaN entries are kept (NaN != 0) and rejected by validation
    csr.sort_indices()
    big = max(int(csr.nnz), int(shape[0]) + 1, int(shape[1])) >= np.iinfo(np.int32).max
    idx_dtype = np.int64 if big else np.int32
    csr = sp.csr_matrix((np.ascontiguousarray(csr.data, dtype=np.float64),
                         np.ascontiguousarray(csr.indices, dtype=idx_dtype),
                         np.ascontiguousarray(csr.indptr, dtype=idx_dtype)), shape=shape, copy=False)
    if csr.indices.dtype != idx_dtype:  # scipy may pick its own index type; force ours
        csr.indices = csr.indices.astype(idx_dtype)
        csr.indptr = csr.indptr.astype(idx_dtype)
    csr.has_sorted_indices = True
    for a in (csr.data, csr.indices, csr.indptr):
        a.flags.writeable = False
    return csr


def _as_real_array(x, what: str, dtype) -> np.ndarray:
    """``np.asarray(x)`` converted to ``dtype``, or ModelError naming ``what``."""
    if sp.issparse(x):
        raise ModelError(f"{what} must be a dense array, got a sparse {type(x).__name__}")
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{what} is not an array: {exc}") from None
    if not _real_dtype_ok(a.dtype):
        raise ModelError(f"{what} must hold real numbers, got dtype {a.dtype}")
    return a if dtype is None else a.astype(dtype, copy=False)


@dataclass(frozen=True, eq=False)
class TransitionModel:
    """A validated, immutable stochastic shortest-path model.

    Parameters
    ----------
    grid : StateGrid
        The state space's coordinates.
    cells : array of int, shape (n_states,)
        Flat grid cell of each state, unique.
    actions : sequence of str
        Action names, unique.
    P : scipy.sparse matrix, shape (n_states * n_actions, n_states)
        Row ``i * n_actions + u`` holds :math:`p_{ij}(u)`.
    cost : array, shape (n_states, n_actions)
        Expected stage cost, finite and >= 0.
    terminal : bool array, shape (n_states,)
        Terminal states: every action is a cost-free self loop.
    counts : scipy.sparse matrix, optional
        Sample counts of a learned model, shape of ``P``.
    meta : mapping, optional
        JSON-serialisable provenance.
    enabled : bool array, shape (n_states, n_actions), optional
        The control set :math:`U(i)`: ``enabled[i, u]`` says whether action ``u``
        may be taken in state ``i``. Default (``None``): every action everywhere.
        Rows of disabled actions must be empty in ``P`` and ``counts``; their cost
        is ignored (stored as 0). Every non-terminal state needs one enabled action.
    discount : float or float array, shape (n_states, n_actions), optional
        The discount (paper Eq. 1, ``0 < alpha <= 1``): a scalar, or one factor
        ``d(i, u)`` in (0, 1] per row, multiplying the successor's cost-to-go:
        ``Q(i, u) = g(i, u) + d(i, u) sum_j p_ij(u) J(j)``. Factors of terminal
        and disabled rows are ignored (stored as 1). Default (``None``): undiscounted.
        With every factor below 1 every policy has a finite cost; rows with factor 1
        follow the SSP rules (``J = inf`` where the terminal set is not reached).

    Raises
    ------
    ModelError
        On any inconsistency; the message names the state, action and value.
    """

    grid: StateGrid
    cells: np.ndarray
    actions: tuple[str, ...]
    P: sp.csr_matrix
    cost: np.ndarray
    terminal: np.ndarray
    counts: sp.csr_matrix | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)
    enabled: np.ndarray | None = None
    discount: float | np.ndarray | None = None
    _cell_order: np.ndarray = field(init=False, repr=False)
    _all_enabled: bool = field(init=False, repr=False)
    _discounted: bool = field(init=False, repr=False)
    _deterministic: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.grid, StateGrid):
            raise ModelError(f"grid must be a StateGrid, got {type(self.grid).__name__}")
        if isinstance(self.actions, str):
            raise ModelError(f"actions must be a sequence of names, got the string {self.actions!r}")
        try:
            actions = tuple(self.actions)
        except TypeError:
            raise ModelError(f"actions must be a sequence of names, got {type(self.actions).__name__}") from None
        if not actions:
            raise ModelError("actions must not be empty")
        for u, a in enumerate(actions):
            if not isinstance(a, str) or not a or a != a.strip() or any(ch.isspace() for ch in a):
                raise ModelError(f"action {u} must be a non-empty string without whitespace, got {a!r}")
        if len(set(actions)) != len(actions):
            dup = next(a for a in actions if actions.count(a) > 1)
            raise ModelError(f"action names must be unique; {dup!r} appears {actions.count(dup)} times in {list(actions)}")
        object.__setattr__(self, "actions", actions)

        if sp.issparse(self.cells):
            raise ModelError("cells must be a dense integer array")
        cells = np.asarray(self.cells)
        if cells.ndim != 1 or cells.size == 0 or not np.issubdtype(cells.dtype, np.integer):
            raise ModelError(f"cells must be a non-empty 1-D integer array, got dtype {cells.dtype} shape {cells.shape}")
        cells = cells.astype(np.int64)
        out = (cells < 0) | (cells >= self.grid.n_cells)
        if out.any():
            i = int(np.flatnonzero(out)[0])
            raise ModelError(f"cells[{i}] = {int(cells[i])} (state {i}) is outside the grid's cells 0..{self.grid.n_cells - 1}")
        order = np.argsort(cells, kind="stable")
        dup = np.flatnonzero(np.diff(cells[order]) == 0)
        if dup.size:
            a, b = int(order[dup[0]]), int(order[dup[0] + 1])
            raise ModelError(f"cell {int(cells[a])} appears twice in cells (states {a} and {b})")
        object.__setattr__(self, "cells", _readonly(cells))
        object.__setattr__(self, "_cell_order", _readonly(order))
        n, m = cells.size, len(actions)

        object.__setattr__(self, "P", _canonical_csr(self.P, (n * m, n), "P"))
        cost = _as_real_array(self.cost, "cost", np.float64)
        if cost.shape != (n, m):
            raise ModelError(f"cost must have shape (n_states, n_actions) = {(n, m)}, got {cost.shape}")
        terminal = _as_real_array(self.terminal, "terminal", None)
        if terminal.shape != (n,):
            raise ModelError(f"terminal must have shape (n_states,) = {(n,)}, got {terminal.shape}")
        if terminal.dtype != bool:
            notbool = ~((terminal == 0) | (terminal == 1))
            if notbool.any():
                i = int(np.flatnonzero(notbool)[0])
                raise ModelError(f"terminal must be boolean; state {i} {self.state_label(i)} has {terminal[i].item()!r}")
            terminal = terminal.astype(bool)
        if self.enabled is None:
            enabled = np.ones((n, m), dtype=bool)
        else:
            enabled = _as_real_array(self.enabled, "enabled", None)
            if enabled.shape != (n, m):
                raise ModelError(f"enabled must have shape (n_states, n_actions) = {(n, m)}, got {enabled.shape}")
            if enabled.dtype != bool:
                notbool = ~((enabled == 0) | (enabled == 1))
                if notbool.any():
                    i, u = np.argwhere(notbool)[0]
                    raise ModelError(f"enabled must be boolean; state {i} {self.state_label(i)} action {u} "
                                     f"({actions[u]!r}) has {enabled[i, u].item()!r}")
                enabled = enabled.astype(bool)
            if not enabled.all():
                cost = np.where(enabled, cost, 0.0)  # the cost of a disabled action is ignored
        object.__setattr__(self, "enabled", _readonly(enabled))
        object.__setattr__(self, "_all_enabled", bool(enabled.all()))
        object.__setattr__(self, "cost", _readonly(cost))
        object.__setattr__(self, "terminal", _readonly(terminal))
        if self.counts is not None:
            counts = _canonical_csr(self.counts, (n * m, n), "counts")
            bad = ~np.isfinite(counts.data) | (counts.data < 0) | (counts.data != np.round(counts.data))
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise ModelError(f"counts must be non-negative integers; {self._where(self._row_of(counts, k))} -> "
                                 f"state {int(counts.indices[k])} has count {float(counts.data[k])!r}")
            object.__setattr__(self, "counts", counts)
        if not isinstance(self.meta, Mapping):
            raise ModelError(f"meta must be a mapping, got {type(self.meta).__name__}")
        try:
            meta = json.loads(json.dumps(dict(self.meta), allow_nan=False, sort_keys=True))
        except (TypeError, ValueError) as exc:
            raise ModelError(f"meta must be JSON-serialisable (str keys, finite numbers): {exc}") from None
        object.__setattr__(self, "meta", MappingProxyType(meta))
        self._validate()
        discount = self._checked_discount(self.discount)
        object.__setattr__(self, "discount", discount)
        object.__setattr__(self, "_discounted", discount is not None and bool(np.any(self.discount_s_a < 1.0)))
        object.__setattr__(self, "_deterministic", self._rows_deterministic())

    def __reduce__(self):
        # The meta mapping proxy does not pickle; rebuild (and revalidate) from plain fields.
        return (_rebuild, (self.grid, self.cells, self.actions, self.P, self.cost, self.terminal, self.counts,
                           dict(self.meta), None if self.all_enabled else self.enabled, self.discount))

    def _checked_discount(self, discount) -> float | np.ndarray | None:
        """``discount`` validated: ``None``, a float in (0, 1], or a read-only float64 ``(n_states, n_actions)``
        array in (0, 1] on the used rows (1 stored at terminal and disabled rows)."""
        if discount is None:
            return None
        if isinstance(discount, (bool, np.bool_)):
            raise ModelError(f"discount must be a number in (0, 1] or an array of them, got {discount!r}")
        d = _as_real_array(discount, "discount", np.float64)
        if d.ndim == 0:
            value = float(d)
            if not 0.0 < value <= 1.0:
                raise ModelError(f"discount must lie in (0, 1], got {value!r}")
            return value
        n, m = self.n_states, self.n_actions
        if d.shape != (n, m):
            raise ModelError(f"discount must be a scalar or have shape (n_states, n_actions) = {(n, m)}, "
                             f"got {d.shape}")
        used = self.enabled & ~self.terminal[:, None]
        bad = used & ~((d > 0.0) & (d <= 1.0))  # NaN fails both comparisons
        if bad.any():
            i, u = np.argwhere(bad)[0]
            raise ModelError(f"discount of {self._where(i * m + u)} is {float(d[i, u])!r}, outside (0, 1]")
        return _readonly(np.where(used, d, 1.0))

    # ------------------------------------------------------------------ checks
    @staticmethod
    def _row_of(csr: sp.csr_matrix, k: int) -> int:
        return int(np.searchsorted(csr.indptr, k, side="right") - 1)

    def _where(self, row: int) -> str:
        i, u = divmod(int(row), self.n_actions)
        return f"state {i} {self.state_label(i)} action {u} ({self.actions[u]!r})"

    def _validate(self) -> None:
        P, cost = self.P, self.cost
        on = self.enabled.ravel()
        if not self.all_enabled:
            free = ~self.enabled.any(axis=1) & ~self.terminal
            if free.any():
                i = int(np.flatnonzero(free)[0])
                raise ModelError(f"state {i} {self.state_label(i)} is not terminal but has no enabled action")
            for what, mat in (("P", P), ("counts", self.counts)):
                if mat is None:
                    continue
                filled = ~on & (np.diff(mat.indptr) > 0)
                if filled.any():
                    row = int(np.flatnonzero(filled)[0])
                    raise ModelError(f"{self._where(row)} is disabled but its row of {what} has "
                                     f"{int(np.diff(mat.indptr)[row])} entries; a disabled action's row must be empty")
        bad = ~np.isfinite(P.data)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ModelError(f"P has a non-finite probability {float(P.data[k])!r} at {self._where(self._row_of(P, k))} "
                             f"-> state {int(P.indices[k])}")
        neg = P.data < 0
        if neg.any():
            k = int(np.flatnonzero(neg)[0])
            raise ModelError(f"P has a negative probability {float(P.data[k])!r} at {self._where(self._row_of(P, k))} "
                             f"-> state {int(P.indices[k])}")
        sums = np.asarray(P.sum(axis=1)).ravel()
        off = (np.abs(sums - 1.0) > ROW_SUM_TOL) & on
        if off.any():
            row = int(np.flatnonzero(off)[0])
            raise ModelError(f"probabilities of {self._where(row)} sum to {float(sums[row])!r}, not 1")
        if not np.all(np.isfinite(cost)):
            i, u = np.argwhere(~np.isfinite(cost))[0]
            raise ModelError(f"cost of {self._where(i * self.n_actions + u)} is {float(cost[i, u])!r}, not finite")
        if np.any(cost < 0):
            i, u = np.argwhere(cost < 0)[0]
            raise ModelError(f"cost of {self._where(i * self.n_actions + u)} is {float(cost[i, u])!r}, negative")
        term = np.flatnonzero(self.terminal)
        if term.size:
            c = cost[term]
            if np.any(c != 0):
                k, u = np.argwhere(c != 0)[0]
                raise ModelError(f"terminal {self._where(term[k] * self.n_actions + u)} has cost {float(c[k, u])!r}, not 0")
            rows = (term[:, None] * self.n_actions + np.arange(self.n_actions)).ravel()
            diag = np.asarray(P[rows, np.repeat(term, self.n_actions)]).ravel()
            notloop = (np.abs(diag - 1.0) > ROW_SUM_TOL) & on[rows]
            if notloop.any():
                row = int(rows[np.flatnonzero(notloop)[0]])
                raise ModelError(f"terminal {self._where(row)} is not absorbing "
                                 f"(self-loop probability {float(diag[notloop][0])!r}, not 1)")

    # --------------------------------------------------------------- properties
    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.cells.size)

    @property
    def n_actions(self) -> int:
        """Number of actions."""
        return len(self.actions)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        """Coordinate names in grid order."""
        return self.grid.names

    @property
    def state_index(self) -> np.ndarray:
        """Coordinate indices of every state, shape ``(n_states, d)``."""
        return self.grid.unravel(self.cells)

    @property
    def state_values(self) -> np.ndarray:
        """Physical coordinate values of every state, shape ``(n_states, d)``."""
        return self.grid.values_of(self.state_index)

    @property
    def is_deterministic(self) -> bool:
        """Whether every enabled row of ``P`` has a single successor."""
        return self._deterministic

    def _rows_deterministic(self) -> bool:
        if self.all_enabled:  # every row holds >= 1 entry (it sums to one): one each iff nnz == rows
            return self.P.nnz == self.P.shape[0]
        nnz = np.diff(self.P.indptr)
        return bool(np.all(nnz[self.enabled.ravel()] == 1))

    @property
    def all_enabled(self) -> bool:
        """Whether every action is enabled in every state (no state-dependent control sets)."""
        return self._all_enabled

    @property
    def discount_s_a(self) -> np.ndarray:
        """Discount factor ``d(i, u)`` of every row, shape ``(n_states, n_actions)``: 1 at terminal and
        disabled rows and everywhere when ``discount`` is ``None``."""
        if isinstance(self.discount, np.ndarray):
            return self.discount
        d = np.ones((self.n_states, self.n_actions))
        if self.discount is not None and self.discount < 1.0:
            d[self.enabled & ~self.terminal[:, None]] = self.discount
        d.flags.writeable = False
        return d

    @property
    def is_discounted(self) -> bool:
        """Whether some enabled row of a non-terminal state has a discount factor below 1."""
        return self._discounted

    def state_label(self, i: int) -> str:
        """``(name=value, ...)`` of state ``i`` for messages."""
        idx = self.grid.unravel(int(self.cells[i]))
        return "(" + ", ".join(f"{c.name}={c.values[k]:g}" for c, k in zip(self.grid.coordinates, idx)) + ")"

    def action_index(self, action: int | str) -> int:
        """Index of an action given by name or index."""
        if isinstance(action, str):
            try:
                return self.actions.index(action)
            except ValueError:
                raise ModelError(f"unknown action {action!r}; actions are {list(self.actions)}") from None
        a = int(action)
        if not 0 <= a < self.n_actions:
            raise ModelError(f"action index {a} outside 0..{self.n_actions - 1}")
        return a

    def state_of_cell(self, cell: int | np.ndarray) -> int | np.ndarray:
        """State index of flat grid cells; ``-1`` where a cell is not a state."""
        c = np.asarray(cell, dtype=np.int64)
        sorted_cells = self.cells[self._cell_order]
        pos = np.clip(np.searchsorted(sorted_cells, c), 0, self.n_states - 1)
        out = np.where(sorted_cells[pos] == c, self._cell_order[pos], -1)
        return int(out) if out.ndim == 0 else out.astype(np.int64)

    def state_of(self, index: Sequence[int]) -> int:
        """State of coordinate indices, ``-1`` if that cell is not a state."""
        return int(self.state_of_cell(self.grid.ravel(index)))

    def transitions(self, action: int | str) -> sp.csr_matrix:
        """``(n_states, n_states)`` matrix :math:`p_{ij}(u)` of one action."""
        u = self.action_index(action)
        return self.P[np.arange(self.n_states) * self.n_actions + u]

    def policy_matrix(self, policy: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
        """Transition matrix and stage cost under a stationary policy.

        Parameters
        ----------
        policy : int array, shape (n_states,)
            Action index per state; ignored (may be -1) at terminal states.
        """
        mu = self._check_policy(policy)
        rows = np.arange(self.n_states) * self.n_actions + mu
        return self.P[rows], self.cost[np.arange(self.n_states), mu]

    def _check_policy(self, policy) -> np.ndarray:
        mu = np.asarray(policy)
        if mu.shape != (self.n_states,):
            raise ModelError(f"policy must have shape (n_states,) = {(self.n_states,)}, got {mu.shape}")
        if not np.issubdtype(mu.dtype, np.integer):
            raise ModelError(f"policy must hold action indices, got dtype {mu.dtype}")
        # At terminal states the action is ignored: take the first enabled one (0 when all are).
        first = np.argmax(self.enabled, axis=1) if not self.all_enabled else 0
        mu = np.where(self.terminal, first, mu).astype(np.int64)
        bad = (mu < 0) | (mu >= self.n_actions)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ModelError(f"policy at state {i} {self.state_label(i)} is {int(policy[i])}, outside 0..{self.n_actions - 1}")
        if not self.all_enabled:
            off = ~self.enabled[np.arange(self.n_states), mu] & ~self.terminal
            if off.any():
                i = int(np.flatnonzero(off)[0])
                raise ModelError(f"policy at state {i} {self.state_label(i)} picks action {int(mu[i])} "
                                 f"({self.actions[mu[i]]!r}), which is disabled there")
        return mu

    # ---------------------------------------------------------- model algebra
    def evaluate_policy(self, policy: np.ndarray) -> np.ndarray:
        r"""Exact cost-to-go :math:`J^\mu` of a stationary policy.

        Solves :math:`(I - P_\mu) J = g_\mu` on the states that reach the
        terminal set with probability one under ``mu``; the others (improper
        under ``mu``) get ``inf``. Terminal states get 0. A discounted model is
        evaluated as its SSP form (:meth:`as_ssp`): :math:`(I - D_\mu P_\mu) J = g_\mu`
        with :math:`D_\mu = \mathrm{diag}\, d(i, \mu(i))`, on the states from which the
        policy reaches a terminal state or the stop state (a row with ``d < 1`` enters it
        with probability ``1 - d``) almost surely: all of them when every factor is below 1.

        Parameters
        ----------
        policy : int array, shape (n_states,)
            Action index per state. ``-1`` means "no action": ignored at
            terminal states; at other states (e.g. the hopeless states of a
            solver's result) it never reaches the terminal set, so ``J = inf``
            there and wherever it is reached.

        Returns
        -------
        J : float array, shape (n_states,)

        Raises
        ------
        ModelError
            A policy of the wrong shape or type, or one that picks an action
            outside the state's control set (the message names state and action).

        Examples
        --------
        >>> from models.maze import paper_maze
        >>> m = paper_maze()
        >>> float(m.evaluate_policy([m.action_index("ur")] * 27)[m.state_of((1, 2, 0))])  # (2,3,1) -ur-> (3,3,1), then stuck
        inf
        """
        mu = np.asarray(policy)
        none = np.zeros(self.n_states, dtype=bool)
        if mu.shape == (self.n_states,) and np.issubdtype(mu.dtype, np.integer):
            none = (mu == -1) & ~self.terminal
            mu = np.where(none, np.argmax(self.enabled, axis=1) if not self.all_enabled else 0, mu)
        P_mu, g_mu = self.policy_matrix(mu)
        if none.any():  # no out-edges: these states cannot reach the terminal set
            P_mu = (sp.diags((~none).astype(float)) @ P_mu).tocsr()
            P_mu.eliminate_zeros()
        n = self.n_states
        T = self.terminal
        d_mu = self.discount_s_a[np.arange(n), self._check_policy(mu)] if self.is_discounted else None
        # States that reach the terminal set with probability one are those
        # from which no state that cannot reach it at all is reachable. A factor
        # d < 1 reaches the stop state of the SSP form (as_ssp): terminal too.
        reach = reach_mask(P_mu, 1, T if d_mu is None else T | ((d_mu < 1.0) & ~none))
        bad = ~reach
        if bad.any():
            reach_bad = reach_mask(P_mu, 1, bad)
            proper = ~reach_bad
        else:
            proper = np.ones(n, dtype=bool)
        J = np.full(n, np.inf)
        J[T] = 0.0
        # Successors of proper states are proper or terminal: the system closes on them.
        live = np.flatnonzero(proper & ~T)
        J[live] = evaluate_on(self.P, self.cost, mu, live, None if d_mu is None else self.discount_s_a)
        return J

    def q_values(self, J: np.ndarray) -> np.ndarray:
        """``Q[i, u] = cost[i, u] + d(i, u) sum_j p_ij(u) J[j]``, shape ``(n_states, n_actions)``.

        ``d`` is the discount (1 when there is none). ``inf`` entries of ``J`` propagate only where
        reached with positive probability; ``Q = inf`` at disabled actions of non-terminal states.
        """
        J = _as_real_array(J, "J", np.float64)
        if J.shape != (self.n_states,):
            raise ModelError(f"J must have shape (n_states,) = {(self.n_states,)}, got {J.shape}")
        bad = np.isnan(J) | (J == -np.inf)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ModelError(f"J at state {i} {self.state_label(i)} is {float(J[i])!r}; expected a number or +inf")
        fin = np.isfinite(J)
        EJ = self.P @ np.where(fin, J, 0.0)
        if not fin.all():
            hit = self.P @ (~fin).astype(float)
            EJ = np.where(hit > 0, np.inf, EJ)
        EJ = EJ.reshape(self.n_states, self.n_actions)
        if self.is_discounted:
            EJ *= self.discount_s_a
        Q = self.cost + EJ
        if not self.all_enabled:
            Q[~self.enabled] = np.inf
        Q[self.terminal] = 0.0
        return Q

    # ------------------------------------------------------------ constructors
    @classmethod
    def from_arrays(
        cls,
        P,
        cost,
        terminal,
        *,
        coordinates: Mapping[str, Sequence[float]] | None = None,
        actions: Sequence[str] | None = None,
        meta: Mapping[str, Any] | None = None,
        enabled=None,
        discount=None,
    ) -> TransitionModel:
        """Model from plain arrays.

        Parameters
        ----------
        P : array (n_actions, n_states, n_states) or sparse (n_states * n_actions, n_states)
            Dense: the MDPToolbox convention ``P[u, i, j]``. Sparse (or a dense 2-D array of
            that shape): row ``i * n_actions + u``. A list of ``n_actions`` sparse
            ``(n_states, n_states)`` matrices (MDPToolbox's sparse form) is accepted too.
        cost : array (n_states, n_actions)
        terminal : bool array (n_states,)
        coordinates : mapping name -> values (or a StateGrid), optional
            Their product, row-major (last coordinate fastest), is the state set.
            Default: one coordinate ``s`` with values ``0, 1, ..., n_states - 1``.
        actions : sequence of str, optional
            Default ``"0", "1", ...``.
        meta : mapping, optional
            JSON-serialisable provenance.
        enabled : bool array (n_states, n_actions), optional
            The control sets :math:`U(i)` (default: every action everywhere); rows of
            disabled actions must be empty (all zero) in ``P``.
        discount : float or float array (n_states, n_actions), optional
            The discount rate or per-row factors in (0, 1] (see the class); default undiscounted.

        Raises
        ------
        ModelError
            Inconsistent shapes or an invalid model (see the class).

        Examples
        --------
        >>> import numpy as np
        >>> P = np.array([[[0, 1], [0, 1]]])          # one action: 0 -> 1, 1 absorbing
        >>> m = TransitionModel.from_arrays(P, [[1.0], [0.0]], [False, True])
        >>> m.evaluate_policy(np.array([0, -1])).tolist()
        [1.0, 0.0]
        """
        cost = _as_real_array(cost, "cost", np.float64)
        if cost.ndim != 2:
            raise ModelError(f"cost must have shape (n_states, n_actions), got {cost.shape}")
        n, m = cost.shape
        if sp.issparse(P):
            Pm = P
        elif isinstance(P, (list, tuple)) and P and all(sp.issparse(p) for p in P):
            # MDPToolbox also allows one sparse (n_states, n_states) matrix per action.
            if len(P) != m or any(tuple(p.shape) != (n, n) for p in P):
                raise ModelError(f"P as a list must hold n_actions = {m} matrices of shape {(n, n)}, "
                                 f"got {[tuple(p.shape) for p in P]}")
            rows = np.arange(n * m).reshape(n, m)
            perm = np.argsort(rows.T.ravel())  # stacked row u * n + i goes to i * m + u
            Pm = sp.vstack([sp.csr_matrix(p, dtype=np.float64) for p in P], format="csr")[perm]
        else:
            Pd = _as_real_array(P, "P", np.float64)
            if Pd.ndim == 2 and Pd.shape == (n * m, n):
                Pm = sp.csr_matrix(Pd)
            elif Pd.shape == (m, n, n):
                Pm = sp.csr_matrix(np.transpose(Pd, (1, 0, 2)).reshape(n * m, n))
            else:
                raise ModelError(f"dense P must have shape (n_actions, n_states, n_states) = {(m, n, n)} "
                                 f"or (n_states * n_actions, n_states) = {(n * m, n)}, got {Pd.shape}")
        if coordinates is None:
            grid = StateGrid((Coordinate("s", tuple(float(i) for i in range(n))),))
        elif isinstance(coordinates, StateGrid):
            grid = coordinates
        elif isinstance(coordinates, Mapping):
            grid = StateGrid.from_mapping(coordinates)
        else:
            raise ModelError(f"coordinates must be a mapping name -> values, got {type(coordinates).__name__}")
        if grid.n_cells != n:
            raise ModelError(f"the coordinates' product {dict(zip(grid.names, grid.shape))} has {grid.n_cells} "
                             f"cells but cost has {n} states")
        if isinstance(actions, str):
            raise ModelError(f"actions must be a sequence of names, got the string {actions!r}")
        names = tuple(actions) if actions is not None else tuple(str(u) for u in range(m))
        if len(names) != m:
            raise ModelError(f"{len(names)} action names given for {m} actions (cost has {m} columns)")
        return cls(grid, np.arange(n), names, Pm, cost, np.asarray(terminal), meta={} if meta is None else meta,
                   enabled=enabled, discount=discount)

    def replace(self, **changes: Any) -> TransitionModel:
        """A copy with some fields replaced (validated again)."""
        fields = dict(grid=self.grid, cells=self.cells, actions=self.actions, P=self.P, cost=self.cost,
                      terminal=self.terminal, counts=self.counts, meta=copy.deepcopy(dict(self.meta)),
                      enabled=None if self.all_enabled else self.enabled, discount=self.discount)
        fields.update(changes)
        return TransitionModel(**fields)

    def with_discount(self, discount) -> TransitionModel:
        """A copy with ``discount`` replaced: a scalar in (0, 1], per-row factors, or ``None`` (undiscounted)."""
        return self.replace(discount=discount)

    def as_ssp(self) -> TransitionModel:
        r"""The equivalent undiscounted stochastic shortest-path model (``self`` when not discounted).

        One state is added, last (index ``n_states``): a terminal "stop" state, entered
        with probability :math:`1 - d(i, u)` from row ``(i, u)``, every other probability
        of the row scaled by :math:`d(i, u)`. Its Bellman operator on the first
        ``n_states`` states is the discounted one, :math:`g + d \sum_j p_{ij} J(j)` (the
        stop state's ``J`` is 0), so ``J``, ``Q``, the optimal policies and the proper
        policies (those that reach a terminal or the stop state almost surely) are the
        same. The grid gets one more coordinate, :data:`STOP_COORDINATE` with values
        0 (the model's states) and 1 (the stop state); ``counts`` are dropped.

        Examples
        --------
        >>> from models.maze import paper_maze
        >>> ssp = paper_maze().with_discount(0.9).as_ssp()
        >>> ssp.n_states, ssp.is_discounted, float(ssp.P[0, 27])    # state 0, action 0: stop w.p. 1 - 0.9
        (28, False, 0.09999999999999998)
        """
        if not self.is_discounted:
            return self
        n, m = self.n_states, self.n_actions
        data, indices, indptr = ssp_form_rows(self.P, m, self.discount_s_a.ravel())
        names = set(self.coordinate_names)
        name = STOP_COORDINATE
        while name in names:
            name += "_"
        grid = StateGrid(self.grid.coordinates + (Coordinate(name, (0.0, 1.0)),))
        enabled = None if self.all_enabled else np.vstack([self.enabled, np.ones((1, m), dtype=bool)])
        return TransitionModel(grid, np.append(2 * self.cells, 1), self.actions,
                               sp.csr_matrix((data, indices, indptr), shape=((n + 1) * m, n + 1)),
                               np.vstack([self.cost, np.zeros((1, m))]), np.append(self.terminal, True),
                               meta={"builder": "models.transition.TransitionModel.as_ssp", "source": dict(self.meta)},
                               enabled=enabled)

    def with_meta(self, updates: Mapping[str, Any]) -> TransitionModel:
        """A copy whose ``meta`` is this model's updated with ``updates`` (a shallow merge)."""
        merged = copy.deepcopy(dict(self.meta))
        merged.update(updates)
        return self.replace(meta=merged)

    # ---------------------------------------------------------------- file I/O
    def save(self, path) -> None:
        """Write the model to ``path`` (``.npz`` + JSON header), atomically (as :func:`models.io.save_model`)."""

        atomic_write_bytes(path, model_bytes(self))

    def __repr__(self) -> str:
        return (f"TransitionModel(n_states={self.n_states}, n_actions={self.n_actions}, "
                f"coordinates={list(self.coordinate_names)}, terminal={int(self.terminal.sum())}, "
                f"deterministic={self.is_deterministic}, counts={self.counts is not None}"
                + ("" if self.all_enabled else f", enabled={int(self.enabled.sum())}/{self.enabled.size}")
                + ("" if self.discount is None else f", discount={discount_text(self)}") + ")")


def discount_text(model: TransitionModel) -> str:
    """A model's ``discount`` for messages: ``0.9``, ``per-row 0.81..0.9`` (the range of the factors that are
    used: not those of terminal or disabled rows), or ``none``."""
    lo, hi = discount_range(model)
    if model.discount is None:
        return "none"
    return f"per-row {lo:g}..{hi:g}" if isinstance(model.discount, np.ndarray) else f"{model.discount:g}"


def discount_range(model: TransitionModel) -> tuple[float, float]:
    """Smallest and largest discount factor of the enabled rows of non-terminal states (1, 1 when there are none)."""
    used = model.discount_s_a[model.enabled & ~model.terminal[:, None]]
    return (float(used.min()), float(used.max())) if used.size else (1.0, 1.0)


def _rebuild(grid, cells, actions, P, cost, terminal, counts, meta, enabled=None, discount=None) -> TransitionModel:
    return TransitionModel(grid, cells, actions, P, cost, terminal, counts=counts, meta=meta, enabled=enabled,
                           discount=discount)


def models_equal(a: TransitionModel, b: TransitionModel, *, ignore_meta: Sequence[str] = ()) -> bool:
    """Whether two models hold identical data: grid, cells, actions, arrays (bit for bit), enabled, discount, counts
    and meta.

    ``TransitionModel`` compares by identity (``==`` is ``is``); this is the value comparison,
    e.g. for file round trips. Index dtypes of the sparse matrices are ignored, their values are not.
    ``ignore_meta`` names top-level ``meta`` keys left out of the comparison, e.g. ``("run",)`` for two
    extractions of the same run (``meta["run"]`` holds the wall time and the executor).
    """
    if not (isinstance(a, TransitionModel) and isinstance(b, TransitionModel)):
        return False

    def same(x: np.ndarray, y: np.ndarray, *, check_dtype: bool = True) -> bool:
        if x.shape != y.shape or (check_dtype and x.dtype != y.dtype):
            return False
        if x.dtype.kind == "f":  # bit-identical, so -0.0 != 0.0 and NaN payloads count
            return x.tobytes() == y.astype(x.dtype).tobytes()
        return bool(np.array_equal(x, y))

    def same_csr(x: sp.csr_matrix | None, y: sp.csr_matrix | None) -> bool:
        if x is None or y is None:
            return x is y
        return (x.shape == y.shape and same(x.data, y.data) and same(x.indices, y.indices, check_dtype=False)
                and same(x.indptr, y.indptr, check_dtype=False))

    def same_discount(x, y) -> bool:  # a scalar and an array of the same factors differ (they are stored apart)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            return isinstance(x, np.ndarray) and isinstance(y, np.ndarray) and same(x, y)
        return x is y if x is None or y is None else np.float64(x).tobytes() == np.float64(y).tobytes()

    return (a.grid == b.grid and a.actions == b.actions and same(a.cells, b.cells) and same(a.cost, b.cost)
            and same(a.terminal, b.terminal) and same(a.enabled, b.enabled) and same_csr(a.P, b.P) and same_csr(a.counts, b.counts)
            and same_discount(a.discount, b.discount)
            and _meta_json(a.meta, ignore_meta) == _meta_json(b.meta, ignore_meta))


def _meta_json(meta, ignore: Sequence[str]) -> str:
    return json.dumps({k: v for k, v in dict(meta).items() if k not in ignore}, sort_keys=True)


def evaluate_on(P: sp.csr_matrix, cost: np.ndarray, mu: np.ndarray, states: np.ndarray,
                discount: np.ndarray | None = None) -> np.ndarray:
    r"""Solve :math:`(I - D_\mu P_\mu) J = g_\mu` on ``states`` with ``J = 0`` elsewhere.

    ``mu`` must be proper and keep ``states`` closed apart from exits to
    ``J = 0`` states (terminal); returns ``J`` on ``states``. ``discount``: the
    factors ``d(i, u)``, shape ``(n_states, n_actions)`` (``D_mu = diag d(i, mu(i))``);
    ``None`` for 1.
    """
    import scipy.sparse.linalg as spla

    n, m = cost.shape
    k = states.size
    if k == 0:
        return np.zeros(0)
    Pm = P[states * m + mu[states]]
    if discount is not None:
        Pm.data *= np.repeat(discount[states, mu[states]], np.diff(Pm.indptr))
    colmap = np.full(n, -1, dtype=np.int64)
    colmap[states] = np.arange(k)
    cols = colmap[Pm.indices]
    inside = cols >= 0
    rows = np.repeat(np.arange(k, dtype=np.int64), np.diff(Pm.indptr))
    M = sp.csr_matrix((Pm.data[inside], (rows[inside], cols[inside])), shape=(k, k))
    A = (sp.identity(k, format="csr") - M).tocsc()
    g = cost[states, mu[states]]
    # I - P_mu on the transient states of a proper policy is a nonsingular M-matrix: LU without
    # pivoting exists and is stable, which lets SuperLU keep a symmetric fill-reducing ordering.
    lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    J = lu.solve(g)
    # One step of iterative refinement: cheap, and tightens the Bellman residual.
    J += lu.solve(g - A @ J)
    return J


def ssp_form_rows(P: sp.csr_matrix, n_actions: int, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR arrays ``(data, indices, indptr)`` of the SSP form of a discounted ``P`` (:meth:`TransitionModel.as_ssp`).

    Row ``r`` holds ``d[r] * p`` on its entries and, when ``d[r] < 1``, a last entry ``1 - d[r]`` in
    column ``n_states`` (the stop state); ``n_actions`` self-loop rows of the stop state follow. Shape
    ``((n_states + 1) * n_actions, n_states + 1)``; sorted, without duplicates or zeros when ``P`` is.
    """
    n = P.shape[1]
    nrows = P.shape[0]
    leave = d < 1.0
    extra = leave.astype(np.int64)
    sizes = np.diff(P.indptr)
    indptr = np.empty(nrows + n_actions + 1, dtype=np.int64)
    indptr[0] = 0
    np.cumsum(sizes + extra, out=indptr[1:nrows + 1])
    indptr[nrows + 1:] = indptr[nrows] + np.arange(1, n_actions + 1)
    indices = np.empty(int(indptr[-1]), dtype=np.int64)
    data = np.empty(int(indptr[-1]))
    keep = np.ones(indices.size, dtype=bool)  # the old entries, in order: every slot but the stop entries
    stop = indptr[1:nrows + 1][leave] - 1
    keep[stop] = False
    keep[indptr[nrows]:] = False
    indices[keep] = P.indices
    data[keep] = P.data * np.repeat(d, sizes)
    indices[stop] = n
    data[stop] = 1.0 - d[leave]
    indices[indptr[nrows]:] = n
    data[indptr[nrows]:] = 1.0
    return data, indices, indptr


def reversed_state_graph(P: sp.csr_matrix, n_actions: int, weights: np.ndarray | None = None,
                         keep: np.ndarray | None = None) -> sp.csr_matrix:
    """Reversed state graph ``j -> i`` for every stored ``p_ij(u)``, as CSR ``(n_states, n_states)``.

    Parameters
    ----------
    P : CSR, shape (n_states * n_actions, n_states), positive entries only
    n_actions : int
    weights : float array, shape (P.nnz,), optional
        Edge weights per stored entry (default 1).
    keep : bool array, shape (P.nnz,), optional
        Entries to keep (default all).

    Notes
    -----
    Parallel edges (several actions ``i -> j``) stay parallel; scipy's
    shortest-path routines take the cheapest. Explicit zero weights are edges.
    """
    n = P.shape[1]
    indptr = P.indptr[::n_actions]  # the rows of state i are consecutive
    data = np.ones(P.nnz) if weights is None else np.asarray(weights, dtype=float)
    if keep is None:
        fwd = sp.csr_matrix((data, P.indices, indptr), shape=(n, n))
    else:
        state = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
        ip = np.concatenate([[0], np.cumsum(np.bincount(state[keep], minlength=n))])
        fwd = sp.csr_matrix((data[keep], P.indices[keep], ip), shape=(n, n))
    return fwd.T.tocsr()


def reach_mask(P: sp.csr_matrix, n_actions: int, target: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
    """States with a path of positive probability into ``target`` (using only ``keep`` entries)."""
    import scipy.sparse.csgraph as csg

    n = P.shape[1]
    src = np.flatnonzero(target)
    if src.size == 0:
        return np.zeros(n, dtype=bool)
    R = reversed_state_graph(P, n_actions, keep=keep)
    d = csg.dijkstra(R, directed=True, indices=src, unweighted=True, min_only=True)
    return np.isfinite(d)


def start_state_array(model: TransitionModel, start_states=None) -> np.ndarray:
    """Start states of episodes on ``model``: the given indices checked, or every non-terminal state.

    Raises
    ------
    ModelError
        An index outside ``0..n_states-1``, or no start state at all.
    """
    if start_states is None:
        starts = np.flatnonzero(~model.terminal)
    else:
        starts = np.asarray(start_states, dtype=np.int64).ravel()
        bad = starts[(starts < 0) | (starts >= model.n_states)]
        if bad.size:
            raise ModelError(f"start state {int(bad[0])} outside 0..{model.n_states - 1}")
    if starts.size == 0:
        raise ModelError("no start states: every state is terminal")
    return starts
