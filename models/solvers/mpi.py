r"""Modified policy iteration, component by component, on compiled Gauss-Seidel sweeps: the large-model default.

Steps (all on whole arrays, the loops in :mod:`models.solvers._ssp_kernels`):

1. **Properness by graph search** (Storm's ``Prob1E``): the live states (the
   terminal set is reached almost surely under some policy) and their allowed
   actions (every successor live). Other states get ``J = inf`` exactly.
2. **Components**: the strongly connected components of the live non-terminal
   states over the allowed actions (Tarjan), in topological order, downstream
   first (``decompose=True``, the default). Within a component, the states run
   by hop distance from the terminal set, and within a distance by the model's
   numbering, last first (``level_order``: a model explored forward from its
   initial state numbers the states nearer its absorbing end later). The work
   rows of step 3 are renumbered into components in place, large ones one array
   at a time (``_Work.permute``), so that the peak is the rows and one array's copy.
3. **Renumbering**: the allowed rows of the work states copied once into that
   order (only the enabled actions: a PRISM import's many disabled ones cost
   nothing), self loops solved for, so that every sweep reads memory
   sequentially and mostly reads values already updated in the same sweep.
4. **Start**: ``J = 1.5 * mean cost * hops`` (meant to lie above ``J*``: greedy
   policies of an underestimate walk into what they underestimate; the mean over the
   work rows, self loops solved for, but not over nearly pure self loops, whose
   scaled cost ``c / (1 - d)`` can be 1e15) and a proper policy (per state the
   action most likely to move one hop closer, per unit cost).
   A discounted model counts the hops discounted, ``(1 - b^hops) / (1 - b)`` with
   ``b`` its largest factor below 1.
5. **One component at a time**, downstream first, so that every value a
   component reads outside itself is final: a single state (no cycle through it)
   takes one exact backup; a component of up to :data:`SMALL_COMPONENT` states is
   solved in one compiled call; a larger one by rounds of one Gauss-Seidel
   Bellman sweep (the improvement: a state switches action only on a strict
   improvement) and ``eval_sweeps`` Gauss-Seidel sweeps of the current policy's
   linear system, pipelined so that the rows stream from memory once per 8 sweeps.
   When the measured contraction of those sweeps predicts more than
   :data:`LU_SWEEPS` sweeps to machine precision (a slowly mixing component, e.g.
   a random walk over a long counter), the component is solved by Howard's policy
   iteration with exact evaluations instead (SuperLU on the component's policy
   system, ``linear="auto"``).
6. **Exact end** per component: when a Bellman sweep switches no action and
   changes ``J`` by at most ``1e3 * tol``, the policy's system is swept
   (over-relaxed) until the distance left, from the measured rate of the sweeps, is
   within ``1e-13 * max J`` (or the change of a sweep within a few ulps, if doubles
   get no closer) -- and the component's Bellman residual must be below ``tol``,
   else its rounds go on. Then ``Q`` computed on the model itself gives the
   residual that is reported; the final policy is proper when every state's row
   exits or steps to a state proven so (``policy_descends``: one pass in sweep
   order, up to three more over the states it leaves), or when its
   own residual is below its smallest cost (see ``_proper_by_residual``), else graph
   search decides.

Should the policy end up improper (possible only with zero-cost cycles), the
exact :func:`~models.solvers.policy_iteration` answers instead.

:func:`models.solvers.solve` sends models of at most
``models.solvers._small.MAX_STATES`` states to
:func:`models.solvers._small.solve_small` first: the same answer from exact
policy iteration in one compiled call (here the fixed per-call cost of these
steps would dominate).
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from models.errors import ModelError
from models.solvers._core import TIE_RTOL, discount_rows, masked_cost, positive_P, q_from_J
from models.solvers.pi import policy_iteration
from models.solvers.result import SolveResult, SolveStats
from models.transition import TransitionModel

__all__ = ["ModifiedPolicyIterationOptions", "modified_policy_iteration", "LINEAR_SOLVES", "SMALL_COMPONENT",
           "LU_SWEEPS", "ZERO_COST", "COMPONENT_MODES", "LU_MAX_STATES", "TARJAN_FIRST"]

_EPS = np.finfo(float).eps
#: Evaluation sweeps per pass over memory (measured at 1e6 states: 8-16 about 1.4x faster than plain sweeps).
_PIPELINE_DEPTH = 8
#: ELL work rows (fixed-width sweeps) unless padding costs more than this times the entries plus one per row.
#: Measured: Acrobot-v1's vertex model (rows of 1 to 16 entries, median 8, padded to 16: 1.39 times the entries
#: plus rows) sweeps 1.15x faster as CSR; the double integrator, the pendulum, mazes, firewire and slipgrid (at
#: most 1.0) keep ELL, which sweeps them 1.4-1.8x faster than CSR.
_ELL_SLACK = 1.2
#: Start ``J = _START_FACTOR * mean positive cost * hops to the terminal set``.
_START_FACTOR = 1.5
#: The start's mean cost per step leaves out rows whose self loop ``d`` scales their cost by more than this
#: (``1 / (1 - d)``): a nearly pure self loop says nothing about the cost of a step.
_START_MAX_SCALE = 1e3
#: The end sweeps the final policy's system until the distance left to its solution, estimated from the
#: measured rate ``rho`` of the last sweeps as ``change * rho / (1 - rho)``, is at most this times ``max J``
#: (and :data:`_END_TOL_SHARE` times ``tol``), or as far as doubles get: far inside the tie rule's 1e-9.
#: Going on to the last ulps took 7% more sweeps on Acrobot's vertex model (127 backups per state against
#: 118) and 4% on a 1e5-state slip maze (228 against 220).
_END_RTOL = 1e-13
_END_TOL_SHARE = 0.05
#: The exact end starts after a Bellman sweep without switches that changed ``J`` by at most this times ``tol``.
_FINAL_CHANGE = 1e3
#: Components of at most this many states are solved inside one compiled call (no Python per component).
SMALL_COMPONENT = 1024
#: Sweep budget of such a component (rounds and evaluation sweeps) before the general loop takes it over.
_SMALL_SWEEPS = 400
#: A component whose measured contraction predicts more sweeps than this to machine precision is solved by
#: policy iteration with exact (SuperLU) evaluations (``linear="auto"``).
LU_SWEEPS = 3000
#: Rows at most this cheap may take part in the zero-cost tie rule: the reverse graph is kept for it.
ZERO_COST = 1e-6
#: When the strongly connected components are solved one by one (``ModifiedPolicyIterationOptions.components``).
COMPONENT_MODES = ("auto", "always", "never")
#: ``components="auto"`` on at most this many work states solves the strongly connected components one by one
#: from the start when at most half of the states can lie on a cycle (``cycle_cover``, one sequential pass: an
#: upper bound on the states of components of more than one state): csma2 at 3e4 states, nearly all components
#: of their own, then takes 3e4 backups in all instead of 1.6e6. Larger models, and models most of whose states
#: may lie on cycles (mazes, vertex models, firewire's long retry loop), start as one block of sweeps, which
#: decomposes when it measures slow mixing.
TARJAN_FIRST = 65_536
#: Components up to this many states may be solved by SuperLU (its fill grows faster than the component).
LU_MAX_STATES = 500_000
#: How the policy's linear system of a large component is solved (``ModifiedPolicyIterationOptions.linear``).
LINEAR_SOLVES = ("auto", "sweeps", "lu")
#: An undiscounted model's ``disc`` / ``leave`` (one compiled specialisation of each kernel for both kinds).
_NO_FLOAT, _NO_BOOL, _NO_INT = np.empty(0), np.empty(0, dtype=np.bool_), np.empty(0, dtype=np.int32)
#: Work rows of at most this many bytes are renumbered into components in one pass, larger ones one array at a time
#: (:meth:`_Work.permute`). Measured on csma2-2 at lambda 1000 (30,135 states, 30,111 components): one pass 0.46 ms,
#: one array at a time 1.0 ms, of a 3 ms solve; at 1e6 states the peak memory is what counts.
_PERMUTE_ONE_PASS = 1 << 26
#: The row-grouped layout of each live model with disabled actions (:func:`_grouped`), kept for its later solves.
_GROUPED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@dataclass(frozen=True)
class ModifiedPolicyIterationOptions:
    """Options of the ``modified_policy_iteration`` method.

    Attributes
    ----------
    eval_sweeps : int
        Policy-evaluation (Gauss-Seidel) sweeps after a Bellman sweep that switched actions (default 16).
    omega : float in (0, 2)
        Over-relaxation of the final evaluation, to machine precision (default 1:
        Gauss-Seidel; 1.2 measured 1.5x fewer sweeps at 1e5 states but 2x more at
        1e6 on slip mazes); falls back to 1 as soon as the change of 8 sweeps grows.
    tol : float
        Largest accepted Bellman residual ``max |TJ - J|`` at the end (default 1e-9;
        the machine-precision end usually gives about ``1e-13 * max J``).
    max_rounds : int
        Cap on the Bellman sweeps of one component (default 100000); hitting it gives ``converged=False``.
    improve_rtol : float
        A state switches action only if its best ``Q`` beats the current one by
        more than ``improve_rtol * (1 + |Q|)`` (default 1e-11), and by no more than
        ``tol / 2`` of ``1 + max J`` (the start's) relative, so that the improvements
        that ``tol`` needs are taken in the first rounds.
    tie_rtol : float
        Tie rule of the returned policy (see :func:`models.solvers.greedy_policy`).
    sound : bool
        Also return certified bounds ``lower <= J* <= upper`` (``SolveResult.lower``,
        ``.upper``): ``lower = (1 - a) J`` with ``T lower >= lower`` checked, and
        ``upper = (1 + b) J`` with ``T_mu upper <= upper`` checked for the proper
        returned policy ``mu``; ``a`` and ``b`` from the measured residuals. A
        discounted model whose factors are all below 1 also gets the contraction bounds
        ``J - r / (1 - beta) <= J* <= J + r_mu / (1 - beta)`` (``beta <= max d``, ``r`` and
        ``r_mu`` the residuals of ``T`` and ``T_mu``; see ``_contraction_bounds``), and
        every state keeps the tighter of the two bounds.
    components : {"auto", "always", "never"}
        Solve the strongly connected components one at a time, downstream first:
        ``"auto"`` (default) when at most half of at most :data:`TARJAN_FIRST` work states
        can lie on a cycle, or once the sweeps over all live states in one
        block measure a slowly mixing model (see ``linear``), where each component then
        gets its own method; ``"always"`` from the start; ``"never"``: one block (the same ``J``
        to the tolerance either way).
    linear : {"auto", "sweeps", "lu"}
        How a large component's policy system is solved: Gauss-Seidel sweeps, switching
        to exact SuperLU evaluations (Howard's policy iteration on the component) when
        the sweeps' measured contraction predicts more than :data:`LU_SWEEPS` sweeps
        (``"auto"``, default); always sweeps; always SuperLU.
    """

    eval_sweeps: int = 16
    omega: float = 1.0
    tol: float = 1e-9
    max_rounds: int = 100_000
    improve_rtol: float = 1e-11
    tie_rtol: float = TIE_RTOL
    sound: bool = False
    components: str = "auto"
    linear: str = "auto"

    def __post_init__(self) -> None:
        if int(self.eval_sweeps) < 0:
            raise ModelError(f"eval_sweeps must be >= 0, got {self.eval_sweeps!r}")
        if not (0.0 < self.omega < 2.0):
            raise ModelError(f"omega must lie in (0, 2), got {self.omega!r}")
        if not (self.tol > 0):
            raise ModelError(f"tol must be > 0, got {self.tol!r}")
        if int(self.max_rounds) < 1:
            raise ModelError(f"max_rounds must be >= 1, got {self.max_rounds!r}")
        if not (self.improve_rtol >= 0):
            raise ModelError(f"improve_rtol must be >= 0, got {self.improve_rtol!r}")
        if not (self.tie_rtol >= 0):
            raise ModelError(f"tie_rtol must be >= 0, got {self.tie_rtol!r}")
        if self.components not in COMPONENT_MODES:
            raise ModelError(f"components must be one of {COMPONENT_MODES}, got {self.components!r}")
        if self.linear not in LINEAR_SOLVES:
            raise ModelError(f"linear must be one of {LINEAR_SOLVES}, got {self.linear!r}")


class _Grouped:
    """The model's rows grouped by state (:func:`~models.solvers._ssp_kernels.compact_rows`): only the enabled
    actions of a model with disabled ones (a PRISM import's 17 actions of which two or three are enabled), the
    identity grouping of one without (no copy). ``cost``, ``disc`` and ``leave`` are per grouped row."""

    def __init__(self, K, model: TransitionModel, P) -> None:
        n, m = model.n_states, model.n_actions
        cost = np.ascontiguousarray(model.cost, dtype=np.float64).reshape(-1)
        disc = discount_rows(model)  # None: undiscounted; else the rows of the SSP form (as_ssp)
        # Writable arrays only (copies of the model's read-only ones): numba compiles a kernel once per argument
        # type, read-only-ness included, and the one-call path of models.solvers._small makes writable ones.
        if model.all_enabled:  # every row non-empty: the identity grouping
            self.gptr = np.arange(n + 1, dtype=np.int64) * m
            self.cptr = P.indptr.astype(np.int32)
            self.cact = self.qstate = _NO_INT
            self.cost = cost.copy()
            self.disc = _NO_FLOAT if disc is None else disc.copy()
        else:
            self.gptr, self.cptr, self.cact, self.qstate, grow = K.compact_rows(P.indptr, n, m)
            self.cost = K.take_rows(cost, grow)
            self.disc = _NO_FLOAT if disc is None else K.take_rows(disc, grow)
        self.leave = _NO_BOOL if self.disc.size == 0 else self.disc < 1.0


def _grouped(K, model: TransitionModel, P) -> _Grouped:
    """``_Grouped(K, model, P)``; for a model with disabled actions built once and kept while the model lives.

    Such a model's ``P`` has ``n_states * n_actions`` rows, most of them empty (firewire at delay 100: 66M rows
    for 9M enabled actions), and grouping them is one pass over all of them -- the row-grouped matrix that Storm
    builds once, when it builds the model. The layout is a function of the model alone, and the model cannot
    change (its arrays are read-only), so later solves reuse it; no kernel writes into it. A model with every
    action enabled groups by identity in no time and keeps nothing.
    """
    if model.all_enabled or P is not model.P:
        return _Grouped(K, model, P)
    g = _GROUPED.get(model)
    if g is None:
        g = _GROUPED[model] = _Grouped(K, model, P)
    return g


def _pipeline_block(band) -> int:
    """Evaluation sweeps are pipelined over blocks wider than the band: same result, rows read once per group."""
    return max(int(band) + 1, 512)


class _Work:
    """The work rows (:func:`~models.solvers._ssp_kernels.work_rows`), with the sweep kernels bound to them."""

    def __init__(self, K, rows: tuple) -> None:
        self.K = K
        self.sptr, self.wact, self.wptr, self.widx, self.wdat, self.wcost, self.wexit, band, width = rows
        self.width = int(width)  # > 0: ELL rows of this width (wptr[q] = q * width)
        self.block = _pipeline_block(band)

    def permute(self, mu, comp, ncomp):
        """The rows renumbered component by component in place (:func:`~models.solvers._ssp_kernels.permute_plan`);
        returns the new ``mu``, the old position of every new state and each component's first position.

        Rows of more than :data:`_PERMUTE_ONE_PASS` bytes are copied one array at a time, each old one freed before
        the next is copied: a perfect 1e6-state maze decomposes, and a copy of all its work rows beside the old ones
        took its peak memory to 2.3-2.8 times the model's arrays. Smaller ones are copied in one pass.
        """
        K = self.K
        rows = ("sptr", "wact", "wptr", "widx", "wdat", "wcost", "wexit")
        if sum(getattr(self, a).nbytes for a in rows) <= _PERMUTE_ONE_PASS:
            *new, mu, perm, cstart, band = K.permute_work(*(getattr(self, a) for a in rows), mu, comp, ncomp)
            for a, x in zip(rows, new):
                setattr(self, a, x)
            self.block = _pipeline_block(band)
            return mu, perm, cstart
        perm, newpos, cstart, sptr, eptr, mu = K.permute_plan(self.sptr, self.wptr, mu, comp, ncomp)
        self.wdat = K.permute_blocks(self.wdat, self.sptr, self.wptr, eptr, perm)
        self.widx = K.permute_blocks(self.widx, self.sptr, self.wptr, eptr, perm)
        band = K.renumber_entries(self.widx, newpos, eptr, cstart)
        del newpos
        self.wptr = K.permute_wptr(self.sptr, self.wptr, sptr, eptr, perm)
        ident = np.arange(perm.size + 1, dtype=np.int64)
        self.wact = K.permute_blocks(self.wact, ident, self.sptr, sptr, perm)
        self.wcost = K.permute_blocks(self.wcost, ident, self.sptr, sptr, perm)
        self.wexit = K.permute_blocks(self.wexit, ident, self.sptr, sptr, perm)
        self.sptr = sptr
        self.block = _pipeline_block(band)
        return mu, perm, cstart

    def bellman(self, J, mu, improve_rtol, lo, hi, prows):
        """One Gauss-Seidel Bellman sweep of states ``lo:hi``; returns (change, switches, the policy's rows)."""
        if self.width:  # the policy's ELL rows follow the switches in place
            change, switches = self.K.bellman_sweep_ell(self.sptr, self.widx, self.wdat, self.wcost, self.width, J,
                                                        mu, improve_rtol, lo, hi, prows[1], prows[2], prows[3])
            return change, switches, prows
        change, switches = self.K.bellman_sweep(self.sptr, self.wptr, self.widx, self.wdat, self.wcost, J, mu,
                                                improve_rtol, lo, hi)
        return change, switches, (self.policy(mu, lo, hi) if switches else prows)

    def policy(self, mu, lo, hi, csr: bool = False):
        """The policy's rows over ``lo:hi``: ``(pptr, pidx, pdat, g, width)`` (ELL like the work rows unless ``csr``)."""
        return self.K.policy_rows(self.wptr, self.widx, self.wdat, self.wcost, mu, lo, hi, 0 if csr else self.width)

    def evaluate(self, prows, J, lo, n_sweeps, tol, omega):
        """Up to ``n_sweeps`` sweeps of the policy's system (pipelined on four blocks or more)."""
        pptr, pidx, pdat, g, width = prows
        block = self.block if 4 * self.block <= g.size else 0
        return self.K.policy_sweeps(pptr, pidx, pdat, g, width, J, lo, int(n_sweeps), tol, omega, block,
                                    _PIPELINE_DEPTH)

    def check(self, J, mu, lo=0, hi=None):
        """``(max |T J - J|, max |T_mu J - J|)`` over ``lo:hi``."""
        hi = J.size if hi is None else hi
        return self.K.bellman_check(self.sptr, self.wptr, self.widx, self.wdat, self.wcost, J, mu, lo, hi)


@dataclass
class _Counts:
    """Work counters of one solve: the most Bellman sweeps of a component, backups, whether every part converged."""

    most: int = 0
    backups: int = 0
    converged: bool = True

    def add(self, rounds: int, backups: int, converged: bool) -> None:
        self.most = max(self.most, int(rounds))
        self.backups += int(backups)
        self.converged &= bool(converged)


def _tol_rtol(opts, J: np.ndarray) -> float:
    """The switching threshold: improvements below ``improve_rtol * (1 + J)`` but above ``tol / 2`` must be taken,
    those of rounding noise must not (at 0, exactly tied actions of a symmetric model switch back and forth on the
    last bits for dozens of rounds: measured 39 rounds instead of 8 on an open 1e5-state grid). Used from the
    first round, and again on an end that left a residual above ``tol``: on that grid ``improve_rtol`` alone
    left improvements above ``tol`` untaken until the end's check, and the rounds after it took the solve to
    575 backups per state, against 255 with this threshold from the first round."""
    return min(float(opts.improve_rtol), 0.5 * float(opts.tol) / (1.0 + float(np.max(J, initial=0.0))))


def _slow(c1: float, c2: float, n2: int, scale: float) -> bool:
    """Whether sweeps whose change fell from ``c1`` to ``c2`` in ``n2`` sweeps need more than ``LU_SWEEPS`` more.

    Only a change that falls tells a rate: one that stays put is a front still travelling along long
    chains (a timer), which sweeps in breadth-first order pass in a few sweeps more.
    """
    if not (0.0 < c2 < c1) or n2 < 1:
        return False
    rate = (c2 / c1) ** (1.0 / n2)
    return math.log(8.0 * _EPS * scale / c2) / math.log(rate) > LU_SWEEPS


def _to_machine_precision(work: _Work, prows, J, lo, opts, linear: str):
    """The policy's system swept until the distance left to its solution, from the measured rate of the sweeps,
    is at most ``_END_RTOL * max J`` (and ``_END_TOL_SHARE * tol``), or as far as doubles get; returns (sweeps,
    whether the sweeps are too slow)."""
    top = float(np.max(J[lo:lo + prows[3].size], initial=0.0))
    scale = 1.0 + top
    tol_eval = 8.0 * _EPS * scale
    close = min(_END_RTOL * top, _END_TOL_SHARE * float(opts.tol))  # the distance to J_mu that is enough
    omega = float(opts.omega)
    previous = lowest = np.inf
    first = None
    sweeps = stall = 0
    while True:
        done, last = work.evaluate(prows, J, lo, 8, tol_eval, omega)
        sweeps += done
        if last <= tol_eval:
            return sweeps, False
        if 0.0 < last < previous < np.inf and done:  # the distance left, from the rate of these sweeps: sum of c rho^k
            rho = (last / previous) ** (1.0 / done)
            if last * rho / (1.0 - rho) <= close:
                return sweeps, False
        if first is None:
            first = last
        elif linear == "auto" and sweeps >= 32 and _slow(first, last, sweeps - 8, scale):
            return sweeps, True
        if last >= previous:  # over-relaxation does not contract here, rounding noise, or no contraction at all
            if lowest <= close:  # stopped falling within reach: rounding noise, which more sweeps do not cut
                return sweeps, False
            omega = 1.0
        if last < lowest:
            lowest, stall = last, 0
        else:
            stall += 1
            if stall >= 4:  # no new lowest change in four groups of sweeps: as exact as doubles get
                return sweeps, False
        previous = last


def _solve_component(work: _Work, lo: int, hi: int, J, mu, opts, counts: _Counts, stop_slow: bool = False) -> bool:
    """Modified policy iteration on states ``lo:hi`` (their exits final) to machine precision and ``tol``.

    Returns False only with ``stop_slow``, when the sweeps measure a slowly mixing system: the
    caller then decomposes (``J`` and ``mu`` as far as they got, the counters updated).
    """
    linear = str(opts.linear)
    if linear == "lu":
        _solve_by_lu(work, lo, hi, J, mu, opts, counts, 0)
        return True
    rounds = sweeps = 0
    k = hi - lo
    improve_rtol = _tol_rtol(opts, J[lo:hi])
    prows = work.policy(mu, lo, hi)
    half = max(int(opts.eval_sweeps) // 2, 1)
    while rounds < int(opts.max_rounds):
        change, switches, prows = work.bellman(J, mu, improve_rtol, lo, hi, prows)
        rounds += 1
        if switches or change > _FINAL_CHANGE * float(opts.tol):
            if opts.eval_sweeps:
                n1, c1 = work.evaluate(prows, J, lo, half, 0.0, 1.0)
                n2, c2 = work.evaluate(prows, J, lo, int(opts.eval_sweeps) - n1, 0.0, 1.0)
                sweeps += n1 + n2
                # The rate of a policy that did not change this round (early policies' sweeps mix transients).
                if linear == "auto" and not switches and _slow(c1, c2, n2, 1.0 + float(np.max(J[lo:hi], initial=0.0))):
                    return _slow_component(work, lo, hi, J, mu, opts, counts, rounds, sweeps, stop_slow)
            continue
        # No switch, small change: the policy's system to machine precision, then the component's residual.
        done, slow = _to_machine_precision(work, prows, J, lo, opts, linear)
        sweeps += done
        if slow:
            return _slow_component(work, lo, hi, J, mu, opts, counts, rounds, sweeps, stop_slow)
        if work.check(J, mu, lo, hi)[0] <= float(opts.tol):
            counts.add(rounds, k * (rounds + sweeps), True)
            return True
        improve_rtol = _tol_rtol(opts, J[lo:hi])
    counts.add(rounds, k * (rounds + sweeps), False)
    return True


def _slow_component(work: _Work, lo: int, hi: int, J, mu, opts, counts: _Counts, rounds: int, sweeps: int,
                    stop: bool) -> bool:
    """Sweeps measured too slow on ``lo:hi``: policy iteration with exact evaluations there, or (``stop``) back to
    the caller, which decomposes first."""
    counts.add(rounds, (hi - lo) * (rounds + sweeps), True)
    if stop:
        return False
    if hi - lo > LU_MAX_STATES:  # SuperLU's fill could exceed the memory: keep sweeping
        return _solve_component(work, lo, hi, J, mu, replace(opts, linear="sweeps"), counts)
    _solve_by_lu(work, lo, hi, J, mu, opts, counts, rounds)
    return True


def _solve_by_lu(work: _Work, lo: int, hi: int, J, mu, opts, counts: _Counts, rounds: int) -> None:
    """Howard's policy iteration on states ``lo:hi``: each policy's system solved exactly (SuperLU)."""
    k = hi - lo
    improve_rtol = float(opts.improve_rtol)
    steps = 0
    while rounds + steps < int(opts.max_rounds):
        pptr, pidx, pdat, g, _ = work.policy(mu, lo, hi, csr=True)
        rows = np.repeat(np.arange(k), np.diff(pptr))
        inside = pidx >= lo  # the rest lead to components solved before (final values)
        b = g + np.bincount(rows[~inside], weights=pdat[~inside] * J[pidx[~inside]], minlength=k)
        A = sp.identity(k, format="csc") - sp.csc_matrix((pdat[inside], (rows[inside], pidx[inside] - lo)),
                                                         shape=(k, k))
        try:
            J[lo:hi] = splu(A).solve(b)
        except RuntimeError:  # an improper policy (zero-cost cycle): the caller's checks catch it
            return counts.add(rounds + steps, k * steps, False)
        steps += 1
        switches, res = work.K.improve(work.sptr, work.wptr, work.widx, work.wdat, work.wcost, J, mu,
                                       improve_rtol, lo, hi)
        if switches == 0:
            tight = _tol_rtol(opts, J[lo:hi])
            if res <= float(opts.tol) or improve_rtol <= tight:
                return counts.add(rounds + steps, k * steps, res <= float(opts.tol))
            improve_rtol = tight
    counts.add(rounds + steps, k * steps, False)


def _solve(K, work: _Work, J, mu, work_ids, opts):
    """The work states solved, in one block or component by component (``opts.components``); returns the work
    rows, ``J``, ``mu`` and the work states (renumbered when decomposed) and the counters."""
    k = J.size
    counts = _Counts()
    if k == 0:
        return work, J, mu, work_ids, counts
    comp = None
    if opts.components == "never" or (opts.components == "auto" and k > SMALL_COMPONENT):
        block = True
        if opts.components == "auto" and k <= TARJAN_FIRST:
            # At most this many states lie on cycles: are most states components of their own?
            block = 2 * int(K.cycle_cover(work.sptr, work.wptr, work.widx, work.wdat)) > k
            if not block:
                comp, ncomp = K.work_components(work.sptr, work.wptr, work.widx)
        if block and _solve_component(work, 0, k, J, mu, opts, counts, stop_slow=opts.components == "auto"):
            return work, J, mu, work_ids, counts
    # "always", a small model, mostly small components, or sweeps measured too slow on the whole: one by one.
    if comp is None:
        comp, ncomp = K.work_components(work.sptr, work.wptr, work.widx)
    cstart = np.array([0, k], dtype=np.int64)
    if ncomp > 1:
        mu, perm, cstart = work.permute(mu, comp, ncomp)
        J, work_ids = J[perm], work_ids[perm]
    del comp
    _solve_all(work, K, cstart, J, mu, opts, counts)
    return work, J, mu, work_ids, counts


def _solve_all(work: _Work, K, cstart: np.ndarray, J, mu, opts, counts: _Counts) -> None:
    """Every component in order (downstream first): small ones in compiled calls, large ones by
    :func:`_solve_component`."""
    ncomp = cstart.size - 1
    c = 0
    final_change = _FINAL_CHANGE * float(opts.tol)
    max_small = min(_SMALL_SWEEPS, int(opts.max_rounds))
    while c < ncomp:
        c, most, backups = K.solve_chain(work.sptr, work.wptr, work.widx, work.wdat, work.wcost, cstart, c,
                                         SMALL_COMPONENT, J, mu, float(opts.improve_rtol), float(opts.tol),
                                         int(opts.eval_sweeps), final_change, max_small)
        counts.add(most, backups, True)
        if c < ncomp:  # a large component, or a small one that needs more than its budget
            _solve_component(work, int(cstart[c]), int(cstart[c + 1]), J, mu, opts, counts)
            c += 1


def _proper_by_residual(K, work: _Work, mu: np.ndarray, J: np.ndarray) -> bool:
    r"""Whether the policy's own residual proves it proper (it reaches the terminal set almost surely).

    For any finite ``J`` and a closed class ``C`` of the policy's chain that
    avoids the terminal set, with stationary distribution ``pi`` on ``C``:
    :math:`\sum_C \pi_i (g_i + (P_\mu J)_i - J_i) = \sum_C \pi_i g_i \ge \min g`.
    So ``max |g + P_mu J - J| < min g`` (with room for rounding) rules out every
    such class. The work rows (self loops solved for) are a chain of their own
    with the same closed classes. Zero-cost rows give no proof: the caller then
    searches the graph.
    """
    if not J.size:
        return True
    res, g_min, g_max, width = K.policy_row_residual(work.wptr, work.widx, work.wdat, work.wcost, mu, J)
    room = 4.0 * (width + 2) * _EPS * (1.0 + float(np.max(J)) + g_max)
    return bool(g_min > 0.0 and res + room < g_min)


def modified_policy_iteration(model: TransitionModel,
                              options: ModifiedPolicyIterationOptions | None = None) -> SolveResult:
    """Optimal cost-to-go and policy of a stochastic shortest-path model by modified policy iteration.

    Parameters
    ----------
    model : TransitionModel
    options : ModifiedPolicyIterationOptions, optional

    Returns
    -------
    SolveResult
        ``J = inf`` and policy -1 at hopeless states; ``stats.iterations`` counts
        the Bellman sweeps of the component that took the most (1 when every
        component is a single state), ``stats.backups`` all single-state backups
        (Bellman and evaluation); with ``sound=True`` also ``lower`` and ``upper``.

    Examples
    --------
    >>> from models.maze import grid_maze
    >>> r = modified_policy_iteration(grid_maze((5, 5), slip=0.1))
    >>> bool(r.stats.converged), r.stats.residual < 1e-9
    (True, True)
    """
    opts = ModifiedPolicyIterationOptions() if options is None else options
    if not isinstance(opts, ModifiedPolicyIterationOptions):
        raise ModelError(f"options of method 'modified_policy_iteration' must be ModifiedPolicyIterationOptions, "
                         f"got {type(opts).__name__}")
    t0 = time.perf_counter()
    n, m = model.n_states, model.n_actions
    P = positive_P(model)
    if max(P.nnz, n * m) >= 2**31 - 1:  # int32 kernels; such models do not fit this engine's memory anyway
        return policy_iteration(model)
    from models.solvers import _ssp_kernels as K  # numba: loaded (and compiled or read from cache) on first use

    T = np.ascontiguousarray(model.terminal, dtype=bool)
    g, live, work, mu, work_ids, Jw, reverse = _prepare(K, model, P, T)
    work, Jw, mu, work_ids, counts = _solve(K, work, Jw, mu, work_ids, opts)
    rows = (work.wptr, work.widx, work.wdat, work.wcost, work.wexit, mu)
    proper = bool(K.policy_descends(*rows)) or _proper_by_residual(K, work, mu, Jw) or bool(K.policy_is_proper(*rows))
    if not proper:  # zero-cost cycles fooled the rounds: the exact method answers
        return policy_iteration(model)
    lower = upper = None
    if opts.sound:
        lower, upper = _bounds_on_model(K, work, Jw, mu, work_ids, T, g.disc.size > 0)
    J = np.full(n, np.inf)
    J[T] = 0.0
    J[work_ids] = Jw
    del work, Jw, mu
    qmin = np.empty(n)
    policy = np.empty(n, dtype=np.int64)
    tied = np.empty(g.cost.size, dtype=bool)
    tie_rtol = float(opts.tie_rtol)
    residual, top, n_term = K.q_and_residual(g.gptr, g.cptr, P.indices, P.data, g.cost, g.cact, T, m, J,
                                             np.empty((0, m)), qmin, g.disc, tie_rtol, policy, tied)
    if K.cheap_rows(g.cost, tie_rtol * (1.0 + top)) > m * n_term:  # zero-cost cycles possible: the progress rule
        if reverse is None:
            reverse = _reverse(K, g, P, n)
        K.progress_policy(g.gptr, g.cptr, P.indices, g.cact, g.qstate, T, m, tied, *reverse, policy, g.leave)
    residual = float(residual)
    seconds = time.perf_counter() - t0
    stats = SolveStats(iterations=counts.most, backups=counts.backups, seconds=seconds, residual=residual,
                       converged=bool(counts.converged and residual <= opts.tol))
    return SolveResult(J=J, policy=policy, Q=DeferredQ(model, J), method="modified_policy_iteration", stats=stats,
                       hopeless=~live, lower=lower, upper=upper)


class DeferredQ:
    """``Q`` of ``model`` at ``J``, computed when called (:attr:`SolveResult.Q` on first access): the same floats as
    the solve's own (``q_and_residual``), without an ``n_states x n_actions`` array in every solve. ``J`` is
    copied: changing the result's ``J`` in place before the first access does not change ``Q``."""

    def __init__(self, model: TransitionModel, J: np.ndarray) -> None:
        self.model, self.J = model, J.copy()

    def __call__(self) -> np.ndarray:
        model = self.model
        return q_from_J(positive_P(model), masked_cost(model), model.terminal, self.J, discount_rows(model))


def _reverse(K, g: _Grouped, P, n: int):
    """``(rptr, rrow)``: the reverse graph over the grouped rows (:func:`~models.solvers._ssp_kernels.reverse_entries`)."""
    rrow = np.empty(P.nnz, dtype=np.int32)
    return K.reverse_entries(g.cptr, P.indices, n, rrow), rrow


def _prepare(K, model: TransitionModel, P, T: np.ndarray):
    """Steps 1-4 of the module docstring: the grouped rows, the live states, the work rows in hop-distance order
    (``level_order``) with the proper start policy and the start ``J``; the reverse graph when the tie rule may
    need it again.

    Returns ``(grouped, live, work, mu, work_ids, J, reverse)``.
    """
    n, m = model.n_states, model.n_actions
    g = _grouped(K, model, P)
    rptr, rrow = _reverse(K, g, P, n)
    live, allowed, order, level = K.prob1e(g.cptr, P.indices, g.qstate, m, rptr, rrow, T, g.leave)
    reverse = (rptr, rrow) if K.has_cheap_row(g.cost, g.qstate, m, T, ZERO_COST) else None  # memory at 1e7
    del rptr, rrow
    work_ids = K.level_order(order, level, T)  # by hop distance, the model's last-numbered first
    new_id = np.full(n, -1, dtype=np.int32)
    new_id[work_ids] = np.arange(work_ids.size, dtype=np.int32)
    sptr, ent0, width = K.work_counts(g.gptr, g.cptr, P.indices, P.data, allowed, work_ids, new_id, T, g.disc,
                                      _ELL_SLACK)
    *rows, mu, band, step_cost = K.work_rows(g.gptr, g.cptr, P.indices, P.data, g.cost, g.cact, allowed, new_id,
                                             level, T, g.disc, sptr, ent0, width, _START_MAX_SCALE)
    del sptr, ent0
    # The largest factor below 1 of the rows that can be chosen (the start counts hops discounted by it).
    b = float(np.max(g.disc[allowed], initial=0.0)) if g.disc.size else 1.0
    del new_id, allowed
    work = _Work(K, (*rows, band, width))
    del rows
    # Start above J* where possible: greedy policies of an underestimate walk into the states they
    # underestimate, and every round then climbs slowly (measured: 35 rounds at 1e6 states from
    # c_min * hops, 26 from 1.5 * mean cost * hops).
    J = _START_FACTOR * step_cost * _discounted_hops(level[work_ids], b)
    return g, live, work, mu, work_ids, J, reverse


def _bounds_on_model(K, work: _Work, Jw, mu, work_ids, T, discounted: bool):
    """Certified bounds of the work states (:func:`_certified_bounds`), placed on the model's states."""
    lower_w, upper_w = _certified_bounds(K, work, Jw, mu, discounted=discounted)
    n = T.size
    lower = np.full(n, np.inf)
    upper = np.full(n, np.inf)
    lower[T] = upper[T] = 0.0
    lower[work_ids], upper[work_ids] = lower_w, upper_w
    return lower, upper


def _discounted_hops(level: np.ndarray, b: float) -> np.ndarray:
    """``level`` as floats, or for ``b < 1`` (a discounted model's largest factor) ``(1 - b^level) / (1 - b)``:
    the discounted number of steps of a walk that many hops long."""
    h = level.astype(float)
    if b < 1.0:
        h = -np.expm1(h * np.log(b)) / (1.0 - b)
    return h


def _tenfold(a: float, b: float, n: int = 12):
    """``(a, b)``, then both ten times larger, ``n`` pairs in all."""
    for _ in range(n):
        yield a, b
        a, b = 10.0 * a, 10.0 * b


def _first_bounds(K, work: _Work, mu: np.ndarray, candidates, lower, upper):
    """The first candidate ``(L, U)`` pairs that pass ``T L >= L`` / ``T_mu U <= U``; bounds already found stay."""
    for L, U in candidates:
        L = L if lower is None else lower
        U = U if upper is None else upper
        low, up = K.bound_checks(work.sptr, work.wptr, work.widx, work.wdat, work.wcost, L, U, mu)
        if lower is None and low >= 0.0:
            lower = L
        if upper is None and up <= 0.0:
            upper = U
        if lower is not None and upper is not None:
            break
    return lower, upper


def _work_modulus(work: _Work) -> float:
    """``beta``: the largest row sum of the work rows (all can be chosen), with room for rounding."""
    sizes = np.diff(work.wptr)
    sums = np.bincount(np.repeat(np.arange(sizes.size), sizes), weights=work.wdat, minlength=sizes.size)
    beta = float(np.max(sums, initial=0.0))
    return beta + (float(np.max(sizes, initial=0)) + 2.0) * _EPS


def _contraction_bounds(K, work: _Work, J: np.ndarray, mu: np.ndarray, res: float, res_mu: float, base: float):
    r"""Bounds ``lower <= J* <= upper`` from the max-norm contraction of a discounted model, or ``(None, None)``.

    Every work row ``q`` of state ``s`` reads ``Q_q(J) = c_q + sum_e w_e J(j_e)`` with ``w >= 0``
    and ``sum_e w_e <= beta`` (:func:`_work_modulus`). For the SSP form of a discounted model
    (factor ``d``, self loop ``p_ss``, terminal mass ``p_T``) the sum is
    ``d (1 - p_ss - p_T) / (1 - d p_ss) <= d``, so ``beta <= max d`` over the work rows,
    below 1 when every such factor is. Then ``|Q_q(J) - Q_q(J')| <= beta ||J - J'||``, so
    ``T`` and ``T_mu`` are ``beta``-contractions in the max norm, and with ``r = ||T J - J||``,
    ``r_mu = ||T_mu J - J||``:

    .. math:: \|J - J^*\| \le r + \|T J - T J^*\| \le r + \beta \|J - J^*\|
              \;\Rightarrow\; J^* \ge J - r / (1 - \beta), \qquad
              J^* \le J^\mu \le J + r_\mu / (1 - \beta),

    and ``J* >= 0`` (costs are). Both are also checked as ``T L >= L`` and ``T_mu U <= U`` in
    doubles (they hold exactly for these ``L``, ``U``: ``T L >= T J - beta r / (1 - beta) >= L``);
    the radii grow tenfold from the residuals plus a rounding allowance until they pass.
    """
    beta = _work_modulus(work)
    if not beta < 1.0:
        return None, None
    room = base + 4.0 * (float(np.max(np.diff(work.wptr), initial=0)) + 2.0) * _EPS * (
        1.0 + float(np.max(J, initial=0.0)) + float(np.max(work.wcost, initial=0.0)))
    radii = (((res + room) * k / (1.0 - beta), (res_mu + room) * k / (1.0 - beta)) for k, _ in _tenfold(1.0, 0.0))
    return _first_bounds(K, work, mu, ((np.maximum(J - r, 0.0), J + r_mu) for r, r_mu in radii), None, None)


def _certified_bounds(K, work: _Work, J: np.ndarray, mu: np.ndarray, *,
                      discounted: bool = False) -> tuple[np.ndarray, np.ndarray]:
    r"""``lower = (1 - a) J`` with ``T lower >= lower`` and ``upper = (1 + b) J`` with ``T_mu upper <= upper``.

    ``T L >= L`` gives ``L <= J^nu`` for every proper ``nu`` (apply ``T_nu``
    repeatedly), hence ``L <= J*``; ``T_mu U <= U`` with ``mu`` proper gives
    ``J* <= J^mu <= U``. For ``L = (1 - a) J``: ``Q_u(L) = a c_u + (1 - a) Q_u(J)``,
    which is ``>= L`` once ``a c_u >= (1 - a) (J - Q_u(J))``; similarly for
    ``U``. ``a`` and ``b`` start from the residuals and grow tenfold until the
    check passes (it is computed in doubles, like Storm's sound methods). A
    discounted model also gets the contraction bounds of :func:`_contraction_bounds`,
    and each state keeps the tighter bound of the two (both are certified). With
    zero-cost actions the scaling cannot absorb a residual; then ``J -/+ eta h``
    with ``h`` the policy's expected number of steps is tried the same way, and
    a bound that still fails falls back to ``0`` (lower) or ``inf`` (upper).
    """
    res, res_mu = work.check(J, mu)
    c_pos = work.wcost[work.wcost > 0]
    c_min = float(c_pos.min()) if c_pos.size else 0.0
    base = max(res, res_mu, 16.0 * _EPS * (1.0 + float(np.max(J, initial=0.0))))
    a = b = 2.0 * base / c_min if c_min > 0 else 1e-12
    scaled = (((1.0 - min(a_k, 1.0)) * J, (1.0 + b_k) * J) for a_k, b_k in _tenfold(a, b))
    lower, upper = _first_bounds(K, work, mu, scaled, None, None)
    if lower is None or upper is None:
        # Zero-cost actions: shift by the policy's expected (scaled) number of steps h = 1 + P_mu h instead,
        # T_mu (J + eta h) = T_mu J + eta (h - 1), which absorbs a residual up to eta.
        pptr, pidx, pdat, _, width = work.policy(mu, 0, J.size)
        h = np.ones_like(J)
        work.evaluate((pptr, pidx, pdat, np.ones_like(J), width), h, 0, 1_000_000, 1e-6 * (1.0 + float(np.max(h))),
                      1.0)
        shifted = ((np.maximum(J - eta * h, 0.0), J + eta * h) for eta, _ in _tenfold(2.0 * base, 0.0))
        lower, upper = _first_bounds(K, work, mu, shifted, lower, upper)
    if lower is None:
        lower = np.zeros_like(J)
    if upper is None:
        upper = np.full_like(J, np.inf)
    if not discounted:
        return lower, upper
    lower_c, upper_c = _contraction_bounds(K, work, J, mu, res, res_mu, base)
    # Both pairs are certified: the tighter one at every state is too.
    if lower_c is not None:
        lower = np.maximum(lower, lower_c)
    if upper_c is not None:
        upper = np.minimum(upper, upper_c)
    return lower, upper
