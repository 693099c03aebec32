"""The engine's component-by-component solve, its slow-mixing switch to exact evaluations, the grouped rows of
models with disabled actions, and the method ``auto`` picks: each against the plain path, policy iteration and Storm.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from models.maze import grid_maze, paper_maze
from models.solvers import (
    ModifiedPolicyIterationOptions,
    modified_policy_iteration,
    policy_iteration,
    solve,
    value_iteration,
)
from models.solvers.api import UNCOMPILED_MAX_STATES
from models.transition import TransitionModel
from tests.helpers import random_ssp, trap_model
from tests.helpers.prism_cases import example
from tests.helpers.storm import assert_matches_storm, storm_rmin

ROOT = Path(__file__).resolve().parents[2]
MODES = [ModifiedPolicyIterationOptions(components=c, linear=lin) for c in ("never", "always", "auto")
         for lin in ("sweeps", "lu", "auto")]


def chain_of_cycles(n_cycles: int = 40, size: int = 5, exit_p: float = 0.05, seed: int = 0) -> TransitionModel:
    """Cycles of ``size`` states in a row: each state moves around its cycle or, with ``exit_p``, into the next
    cycle (the last into the goal); a second action jumps straight to the next cycle at a higher cost. The
    strongly connected components are the cycles, the goal is one more state."""
    rng = np.random.default_rng(seed)
    n = n_cycles * size + 1
    rows, cols, vals, cost = [], [], [], np.zeros((n, 2))
    for c in range(n_cycles):
        nxt = (c + 1) * size if c + 1 < n_cycles else n - 1
        for k in range(size):
            i = c * size + k
            around = c * size + (k + 1) % size
            rows += [2 * i, 2 * i, 2 * i + 1]
            cols += [around, nxt, nxt]
            vals += [1.0 - exit_p, exit_p, 1.0]
            cost[i] = [1.0 + rng.random(), 5.0 + 10.0 * rng.random()]
    rows += [2 * (n - 1), 2 * (n - 1) + 1]
    cols += [n - 1, n - 1]
    vals += [1.0, 1.0]
    P = sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, n))
    terminal = np.zeros(n, dtype=bool)
    terminal[-1] = True
    cost[-1] = 0.0
    return TransitionModel.from_arrays(P, cost, terminal)


def with_disabled_actions(model: TransitionModel, extra: int = 13) -> TransitionModel:
    """``model`` with ``extra`` more actions, disabled everywhere but at terminal states (a PRISM import's shape)."""
    n, m = model.n_states, model.n_actions
    M = m + extra
    old = np.arange(n * m)
    new = (old // m) * M + old % m
    P = model.P.tocoo()
    rows = [new[P.row]]
    cols, vals = [P.col], [P.data]
    term = np.flatnonzero(model.terminal)
    for u in range(m, M):  # a terminal state is absorbing under every enabled action
        rows.append(term * M + u)
        cols.append(term)
        vals.append(np.ones(term.size))
    P2 = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n * M, n))
    cost = np.zeros((n, M))
    cost[:, :m] = model.cost
    enabled = np.zeros((n, M), dtype=bool)
    enabled[:, :m] = True
    enabled[model.terminal] = True
    wide = TransitionModel.from_arrays(P2, cost, model.terminal, enabled=enabled)
    return wide if model.discount is None else wide.with_discount(float(model.discount))  # scalar factors here


def assert_same_answer(a, b, rtol=1e-12):
    assert np.array_equal(np.isinf(a.J), np.isinf(b.J)) and np.array_equal(a.hopeless, b.hopeless)
    fin = np.isfinite(b.J)
    np.testing.assert_allclose(a.J[fin], b.J[fin], rtol=rtol, atol=rtol)
    assert np.array_equal(a.policy, b.policy)


@pytest.mark.parametrize("model", [chain_of_cycles(), chain_of_cycles(size=30, exit_p=0.001, seed=1),
                                   grid_maze((30, 31), slip=0.2, seed=4), grid_maze((9, 9, 9), slip=0.3, seed=2),
                                   grid_maze((40, 40), wall_density=1.0, slip=0.1, seed=3),
                                   grid_maze((20, 20), slip=0.2, seed=1).with_discount(0.95), trap_model()],
                         ids=["cycles", "slow cycles", "maze", "3-D maze", "perfect maze", "discounted", "trap"])
def test_components_and_exact_evaluations_give_the_plain_answer(model):
    # Component by component (downstream first), SuperLU evaluations, or one block of sweeps: the same J (to
    # 1e-12) and the same policy as exact policy iteration, each to the engine's tolerance.
    exact = policy_iteration(model)
    for opts in MODES:
        r = modified_policy_iteration(model, opts)
        assert r.stats.converged and r.stats.residual <= 1e-9, opts
        assert_same_answer(r, exact)


def test_components_are_solved_downstream_first():
    # An acyclic chain (state i to i + 1, or a coin flip between i + 1 and the goal): every component is one
    # state, each solved by one exact backup in order, so the answer takes one backup per state and no round.
    n = 200
    rows, cols, vals = [], [], []
    for i in range(n - 1):
        rows += [2 * i, 2 * i + 1, 2 * i + 1]
        cols += [i + 1, i + 1, n - 1]
        vals += [1.0, 0.5, 0.5]
    rows += [2 * n - 2, 2 * n - 1]
    cols += [n - 1, n - 1]
    vals += [1.0, 1.0]
    P = sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, n))
    cost = np.column_stack([np.ones(n), np.full(n, 1.2)])
    cost[-1] = 0.0
    model = TransitionModel.from_arrays(P, cost, np.arange(n) == n - 1)
    r = modified_policy_iteration(model, ModifiedPolicyIterationOptions(components="always"))
    assert r.stats.iterations == 1 and r.stats.backups == n - 1
    assert_same_answer(r, policy_iteration(model))


def chain_into_cycle(n: int = 2000, exit_p: float = 0.05) -> TransitionModel:
    """A forward chain ``0 -> 1 -> ... -> n - 1`` at cost 1 (or straight into the cycle at cost 3n), then a two-state
    cycle left into the goal with probability ``exit_p`` per step: nearly every state a component of its own, as
    in a protocol model explored forward from its initial state (csma2)."""
    a, b, goal = n, n + 1, n + 2
    rows, cols, vals = [], [], []
    for i in range(n):
        rows += [2 * i, 2 * i + 1]
        cols += [i + 1 if i + 1 < n else a, a]
        vals += [1.0, 1.0]
    for s, t in ((a, b), (b, a)):
        rows += [2 * s, 2 * s, 2 * s + 1]
        cols += [t, goal, goal]
        vals += [1.0 - exit_p, exit_p, 1.0]
    rows += [2 * goal, 2 * goal + 1]
    cols += [goal, goal]
    vals += [1.0, 1.0]
    P = sp.csr_matrix((vals, (rows, cols)), shape=(2 * (n + 3), n + 3))
    cost = np.column_stack([np.ones(n + 3), np.full(n + 3, 3.0 * n)])
    cost[[a, b], 1] = 30.0  # leaving the cycle at once costs more than waiting in it
    cost[goal] = 0.0
    return TransitionModel.from_arrays(P, cost, np.arange(n + 3) == goal)


def test_auto_finds_the_components_first_when_most_states_are_components_of_their_own():
    # Above the one-call size and below TARJAN_FIRST, at most two states on a cycle: the components are solved one
    # by one, and each chain state takes one exact backup; one block of sweeps sweeps the whole chain until the
    # cycle has converged.
    from models.solvers import _ssp_kernels as K
    from models.solvers._core import positive_P
    from models.solvers.mpi import SMALL_COMPONENT, TARJAN_FIRST, _prepare

    model = chain_into_cycle()
    assert SMALL_COMPONENT < model.n_states - 1 <= TARJAN_FIRST
    auto = modified_policy_iteration(model)
    block = modified_policy_iteration(model, ModifiedPolicyIterationOptions(components="never"))
    assert auto.stats.backups < 2 * model.n_states < model.n_states * 10 < block.stats.backups
    exact = policy_iteration(model)
    assert auto.stats.residual <= 1e-9 and block.stats.residual <= 1e-9
    for r in (auto, block):  # both to the engine's tolerance (a slowly left cycle ends near tol, not at ulps)
        assert_same_answer(r, exact, rtol=1e-10)
    # Every state of a maze may lie on a cycle: the block solve, as before.
    maze = grid_maze((40, 40), slip=0.2, seed=3)
    assert modified_policy_iteration(maze).stats.backups == modified_policy_iteration(
        maze, ModifiedPolicyIterationOptions(components="never")).stats.backups
    for m, few in ((model, True), (maze, False)):
        work = _prepare(K, m, positive_P(m), np.asarray(m.terminal))[2]
        assert (2 * K.cycle_cover(work.sptr, work.wptr, work.widx, work.wdat) <= work.sptr.size - 1) == few


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 60), m=st.integers(1, 3), zero=st.sampled_from([0.0, 0.3]))
def test_every_state_of_a_cycle_lies_in_the_cycle_cover(seed, n, m, zero):
    # The bound counts the states inside an upward entry's interval; every state of a component of more than one
    # state (Tarjan's, and scipy's as a second oracle) must lie in one, and the count must bound their number.
    from scipy.sparse.csgraph import connected_components

    from models.solvers import _ssp_kernels as K
    from models.solvers._core import positive_P
    from models.solvers.mpi import _prepare

    model = random_ssp(seed=seed, n_states=n, n_actions=m, n_terminal=1, zero_cost_rate=zero, stochastic=True)
    work = _prepare(K, model, positive_P(model), np.asarray(model.terminal))[2]
    k = work.sptr.size - 1
    if k == 0:
        return
    comp, _ = K.work_components(work.sptr, work.wptr, work.widx)
    rows = np.repeat(np.arange(k), np.diff(work.sptr))
    ents = np.repeat(np.arange(work.wptr.size - 1), np.diff(work.wptr))
    src, dst, w = rows[ents], work.widx, work.wdat
    keep = (w > 0) & (src != dst)
    G = sp.csr_matrix((np.ones(int(keep.sum())), (src[keep], dst[keep])), shape=(k, k))
    _, lab = connected_components(G, directed=True, connection="strong")
    on_cycle = np.bincount(lab)[lab] > 1
    assert np.array_equal(on_cycle, np.bincount(comp)[comp] > 1)
    up = keep & (dst > src)
    covered = np.zeros(k, dtype=bool)
    for s_, t_ in zip(src[up], dst[up]):
        covered[s_:t_ + 1] = True
    assert not np.any(on_cycle & ~covered)
    assert K.cycle_cover(work.sptr, work.wptr, work.widx, work.wdat) == int(covered.sum())


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 300))
def test_the_sweep_order_is_by_hop_distance_then_the_last_numbered_first(seed, n):
    from models.solvers import _ssp_kernels as K

    rng = np.random.default_rng(seed)
    terminal = rng.random(n) < 0.2
    level = rng.integers(0, 6, n).astype(np.int32)
    level[terminal] = 0
    order = rng.permutation(n)[: rng.integers(0, n + 1)].astype(np.int64)  # the live states, any order
    keep = order[~terminal[order]]
    expected = keep[np.lexsort((-keep, level[keep]))]
    np.testing.assert_array_equal(K.level_order(order, level, terminal), expected)


def test_slowly_mixing_components_switch_to_exact_evaluations():
    # A long cycle left with probability 1e-4 per step: Gauss-Seidel sweeps contract by about that much per sweep.
    # The measured contraction sends the component to SuperLU evaluations, which end in a few steps.
    slow = chain_of_cycles(n_cycles=3, size=400, exit_p=1e-4, seed=5)
    r = modified_policy_iteration(slow)
    assert r.stats.converged and r.stats.iterations < 50
    assert_same_answer(r, policy_iteration(slow))


def test_grouped_rows_of_disabled_actions_give_the_answer_of_the_model_without_them():
    for base in (grid_maze((25, 24), slip=0.2, seed=6), chain_of_cycles(), grid_maze((12, 12), slip=0.1).with_discount(0.9)):
        wide = with_disabled_actions(base)
        for opts in (None, ModifiedPolicyIterationOptions(components="always"),
                     ModifiedPolicyIterationOptions(sound=True)):
            a, b = modified_policy_iteration(base, opts), modified_policy_iteration(wide, opts)
            np.testing.assert_allclose(a.J, b.J, rtol=1e-12)
            assert np.array_equal(a.policy, b.policy)
            assert np.array_equal(np.isinf(b.Q[:, base.n_actions:]), ~wide.enabled[:, base.n_actions:])
            np.testing.assert_array_equal(b.Q[:, :base.n_actions], a.Q)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 40), m=st.integers(1, 4), zero=st.sampled_from([0.0, 0.3]))
def test_every_mode_agrees_with_policy_iteration_on_random_ssps(seed, n, m, zero):
    model = random_ssp(seed=seed, n_states=n, n_actions=m, n_terminal=1 + seed % 2, integer_costs=bool(seed % 3),
                       zero_cost_rate=zero, stochastic=True)
    exact = policy_iteration(model)
    for opts in MODES:
        r = modified_policy_iteration(model, opts)
        assert_same_answer(r, exact, rtol=1e-10)


@pytest.mark.parametrize("case", [("firewire.nm", "elected", "time", "delay=3,fast=0.5"),
                                  ("coin2.nm", "finished", "steps", "K=8"),
                                  ("csma2_2.nm", "all_delivered", "time", ""),
                                  ("leader4.nm", "elected", "rounds", "")], ids=lambda c: f"{c[0]}[{c[3]}]")
def test_every_method_agrees_with_storm_on_prism_models(case):
    pytest.importorskip("stormpy")
    from models.prism import build_storm_model, from_storm

    name, goal, reward, constants = case
    program, smodel = build_storm_model(example(name), constants=constants)
    model = from_storm(program, smodel, goal=goal, reward=reward, constants=constants)
    storm = storm_rmin(model)
    exact = policy_iteration(model)
    assert_matches_storm(model, exact.J, storm)
    results = [solve(model), value_iteration(model)] + [modified_policy_iteration(model, o) for o in MODES]
    for r in results:
        assert_matches_storm(model, r.J, storm)
        if r.method != "value_iteration":
            assert_same_answer(r, exact, rtol=1e-10)


def test_auto_picks_by_size_and_loads_no_numba_below_the_compiled_size():
    tiny, medium = grid_maze((5, 5), slip=0.2), grid_maze((40, 40), slip=0.2)
    assert solve(tiny).method == "modified_policy_iteration"  # one compiled call
    assert solve(paper_maze()).method == "graph"
    r = solve(medium)
    assert medium.n_states <= UNCOMPILED_MAX_STATES and r.method == "policy_iteration"
    assert_same_answer(r, modified_policy_iteration(medium))
    big = grid_maze((101, 101), slip=0.2)
    assert big.n_states > UNCOMPILED_MAX_STATES and solve(big).method == "modified_policy_iteration"
    # A fresh process solving a medium model (and a tiny deterministic one) never imports numba.
    code = ("import sys\nfrom models.maze import grid_maze, paper_maze\nfrom models.solvers import solve\n"
            "solve(grid_maze((45, 45), slip=0.2)); solve(paper_maze())\nprint('numba' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def _prob1e(model: TransitionModel):
    """The compiled Prob1E on ``model``'s grouped rows, its ``allowed`` placed back on the model's rows."""
    from models.solvers import _ssp_kernels as K
    from models.solvers import mpi
    from models.solvers._core import positive_P

    P = positive_P(model)
    T = np.ascontiguousarray(model.terminal, dtype=bool)
    g = mpi._Grouped(K, model, P)
    rptr, rrow = mpi._reverse(K, g, P, model.n_states)
    live, allowed, order, level = K.prob1e(g.cptr, P.indices, g.qstate, model.n_actions, rptr, rrow, T, g.leave)
    rows = np.flatnonzero(np.diff(P.indptr) > 0)  # the grouped rows, in order
    on_model = np.zeros(P.shape[0], dtype=bool)
    on_model[rows if g.qstate.size else np.arange(P.shape[0])] = allowed
    return live, on_model & (np.diff(P.indptr) > 0), order, level


def _hops(model: TransitionModel, allowed: np.ndarray) -> np.ndarray:
    """Hop distance to the terminal set over ``allowed`` rows (breadth-first, in plain numpy)."""
    P = model.P.tocoo()
    keep = allowed[P.row]
    src, dst = P.row[keep] // model.n_actions, P.col[keep]
    hops = np.where(model.terminal, 0, -1)
    frontier, h = np.asarray(model.terminal), 0
    while frontier.any():
        h += 1
        new = np.zeros(model.n_states, dtype=bool)
        new[src[frontier[dst]]] = True
        new &= hops < 0
        hops[new] = h
        frontier = new
    return hops


@settings(max_examples=120, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 60), m=st.integers(1, 3), wide=st.booleans(),
       discount=st.sampled_from([None, 0.9]))
def test_the_compiled_prob1e_is_the_graph_fixed_point(seed, n, m, wide, discount):
    from models.solvers._core import live_states

    model = random_ssp(seed, n, m, 1 + seed % 2, stochastic=True)
    model = with_disabled_actions(model, 3) if wide else model
    model = model if discount is None else model.with_discount(discount)
    live, allowed, order, level = _prob1e(model)
    ref_live, ref_allowed = live_states(model)
    np.testing.assert_array_equal(live, ref_live)
    np.testing.assert_array_equal(allowed, ref_allowed & np.repeat(ref_live, model.n_actions))
    assert sorted(order.tolist()) == np.flatnonzero(live).tolist()
    assert np.all(np.diff(level[order]) >= 0)  # breadth-first
    if discount is None:
        np.testing.assert_array_equal(level[live], _hops(model, allowed)[live])


def test_prob1e_searches_again_only_when_a_dropped_row_found_its_state():
    from tests.helpers import ssp

    # s0's first action found it (goal) and is dropped (it may fall into the trap s1): s0 is hopeless.
    lost = ssp({(0, 0): {2: 0.5, 1: 0.5}, (0, 1): {1: 1.0}, (1, 0): {1: 1.0}, (1, 1): {1: 1.0}},
               {(0, 0): 1.0, (0, 1): 1.0, (1, 0): 1.0, (1, 1): 1.0}, 3, 2, [2])
    # s0 was found through its safe first action; the dropped second one found nothing: s0 stays live.
    kept = ssp({(0, 0): {2: 1.0}, (0, 1): {2: 0.5, 1: 0.5}, (1, 0): {1: 1.0}, (1, 1): {1: 1.0}},
               {(0, 0): 1.0, (0, 1): 1.0, (1, 0): 1.0, (1, 1): 1.0}, 3, 2, [2])
    for model, want in ((lost, [False, False, True]), (kept, [True, False, True])):
        live, allowed, _, _ = _prob1e(model)
        assert live.tolist() == want
        assert allowed.tolist() == [want[0] and model is kept, False, False, False, True, True]
        assert np.isinf(solve(model).J[1]) and np.isinf(solve(model).J[0]) == (model is lost)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 80), m=st.integers(1, 3), zero=st.sampled_from([0.0, 0.3]),
       ell=st.booleans(), one_pass=st.booleans())
def test_the_rows_renumbered_in_place_are_the_same_rows_component_by_component(seed, n, m, zero, ell, one_pass):
    # _Work.permute copies small rows in one pass and large ones one array at a time (both paths: the size limit set
    # to 0 or to every size); the result must be the old rows, state by state, renumbered so that each component is
    # contiguous and every entry stays in its own component or steps to an earlier one.
    from models.solvers import _ssp_kernels as K
    from models.solvers import mpi
    from models.solvers._core import positive_P

    model = random_ssp(seed=seed, n_states=n, n_actions=m, n_terminal=1, zero_cost_rate=zero, stochastic=True)
    slack = mpi._ELL_SLACK
    try:
        mpi._ELL_SLACK = 10.0 if ell else 0.0  # both layouts: ELL rows (padded) and CSR rows
        _, _, work, mu, _, _, _ = mpi._prepare(K, model, positive_P(model), np.asarray(model.terminal))
    finally:
        mpi._ELL_SLACK = slack
    k = work.sptr.size - 1
    if k == 0:
        return
    comp, ncomp = K.work_components(work.sptr, work.wptr, work.widx)
    old = {a: getattr(work, a).copy() for a in ("sptr", "wact", "wptr", "widx", "wdat", "wcost", "wexit")}
    mu0 = mu.copy()
    assert (work.width > 0) == (ell and work.widx.size > 0)
    block, limit = mpi._pipeline_block, mpi._PERMUTE_ONE_PASS
    try:
        mpi._pipeline_block = int  # the block is the band itself: checked below
        mpi._PERMUTE_ONE_PASS = 2**62 if one_pass else 0
        mu2, perm, cstart = work.permute(mu, comp, ncomp)
    finally:
        mpi._pipeline_block, mpi._PERMUTE_ONE_PASS = block, limit
    assert np.array_equal(np.sort(perm), np.arange(k))
    newpos = np.empty(k, dtype=np.int64)
    newpos[perm] = np.arange(k)
    assert np.array_equal(np.diff(cstart), np.bincount(comp, minlength=ncomp))
    assert np.all(np.diff(comp[perm]) >= 0)  # components contiguous, in Tarjan's order (downstream first)
    band = 0
    for t, s in enumerate(perm):
        q0, q1, r0 = old["sptr"][s], old["sptr"][s + 1], work.sptr[t]
        assert work.sptr[t + 1] - r0 == q1 - q0 and mu2[t] - r0 == mu0[s] - q0
        for a in ("wact", "wcost", "wexit"):
            assert np.array_equal(getattr(work, a)[r0:r0 + q1 - q0], old[a][q0:q1])
        for q, r in zip(range(q0, q1), range(r0, r0 + q1 - q0)):
            e, f = slice(old["wptr"][q], old["wptr"][q + 1]), slice(work.wptr[r], work.wptr[r + 1])
            assert np.array_equal(work.widx[f], newpos[old["widx"][e]])
            assert np.array_equal(work.wdat[f], old["wdat"][e])
            lo, hi = cstart[comp[s]], cstart[comp[s] + 1]
            assert np.all(work.widx[f] < hi)  # its own component or a downstream one
            mine = work.widx[f][work.widx[f] >= lo]
            band = max(band, int(np.max(np.abs(mine - t), initial=0)))
    assert work.block == band
