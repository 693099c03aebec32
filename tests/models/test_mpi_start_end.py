"""The large-model engine's start, its end and its deferred ``Q``: the start's cost per step ignores nearly pure
self loops, the end stops as close to the policy's value as the tie rule needs, and ``Q`` computed on demand is
the model's ``Q`` at the returned ``J``, against policy iteration and a direct matrix product.
"""

from __future__ import annotations

import pickle

import numpy as np
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from models.maze import grid_maze
from models.solvers import greedy_policy, modified_policy_iteration, policy_iteration
from models.solvers._core import discount_rows, masked_cost, positive_P, q_from_J
from models.transition import TransitionModel
from tests.helpers import random_ssp, ssp


def chain_with_sticky_action(n: int = 300, stay: float = 1.0 - 1e-12) -> TransitionModel:
    """States ``0 .. n - 1`` in a line to the goal ``n - 1``: action 0 steps on at cost 1, action 1 stays put with
    probability ``stay`` (else steps on) at cost 1, so that its row, its self loop solved for, costs
    ``1 / (1 - stay)``."""
    rows, cols, vals = [], [], []
    for i in range(n - 1):
        rows += [2 * i, 2 * i + 1, 2 * i + 1]
        cols += [i + 1, i, i + 1]
        vals += [1.0, stay, 1.0 - stay]
    rows += [2 * (n - 1), 2 * (n - 1) + 1]
    cols += [n - 1, n - 1]
    vals += [1.0, 1.0]
    P = sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, n))
    cost = np.ones((n, 2))
    cost[-1] = 0.0
    return TransitionModel.from_arrays(P, cost, np.arange(n) == n - 1)


def test_the_start_cost_per_step_leaves_out_nearly_pure_self_loops():
    from models.solvers import _ssp_kernels as K
    from models.solvers.mpi import _START_FACTOR, _prepare

    m = chain_with_sticky_action()
    _, _, work, _, work_ids, J, _ = _prepare(K, m, positive_P(m), np.asarray(m.terminal))
    assert work.wcost.max() > 1e11  # the sticky rows, self loops solved for
    hops = (m.n_states - 1 - work_ids).astype(float)  # one step on per hop
    np.testing.assert_allclose(J, _START_FACTOR * 1.0 * hops, rtol=1e-15)
    r = modified_policy_iteration(m)
    np.testing.assert_allclose(r.J, policy_iteration(m).J, rtol=1e-13)
    assert r.policy[:-1].tolist() == [0] * (m.n_states - 1)


def test_the_end_is_as_close_as_the_tie_rule_needs_on_mazes_and_open_grids():
    # The end stops at a distance of about 1e-13 max J from the policy's value (from the measured rate of the
    # sweeps), and switching takes every improvement above tol / 2 from the first round: J agrees with exact
    # policy iteration far inside the 1e-9 tie band, and so does the policy.
    for maze in (grid_maze((30, 30), slip=0.2, seed=4), grid_maze((30, 30), wall_density=0.0, slip=0.2, seed=4)):
        r, exact = modified_policy_iteration(maze), policy_iteration(maze)
        fin = np.isfinite(exact.J)
        assert r.stats.converged and r.stats.residual <= 1e-9
        assert np.max(np.abs(r.J[fin] - exact.J[fin])) <= 1e-11 * np.max(exact.J[fin])
        assert np.array_equal(r.policy, exact.policy)


def _masked_random(seed: int, n: int, m: int, share: float = 0.5, discount=None) -> TransitionModel:
    """A random SSP with about ``1 - share`` of its actions disabled (action 0 always enabled)."""
    base = random_ssp(seed, n, m, 3, stochastic=True)
    enabled = np.random.default_rng(seed).random((n, m)) < share
    enabled[:, 0] = True
    keep = sp.diags(enabled.ravel().astype(float))
    return TransitionModel.from_arrays(keep @ base.P, np.where(enabled, base.cost, 0.0), base.terminal,
                                       enabled=enabled, discount=discount)


def test_deferred_q_is_the_models_q_at_the_returned_J_computed_once():
    m = random_ssp(7, 400, 4, 3, stochastic=True)
    masked = _masked_random(7, 400, 4, share=0.6)
    for model in (m, masked, m.with_discount(0.9)):
        r = modified_policy_iteration(model)
        assert callable(vars(r)["Q"])  # not computed by the solve
        Q = r.Q
        assert r.Q is Q and not callable(vars(r)["Q"])
        direct = q_from_J(positive_P(model), masked_cost(model), model.terminal, r.J, discount_rows(model))
        np.testing.assert_array_equal(Q, direct)
        np.testing.assert_allclose(Q, policy_iteration(model).Q, rtol=1e-12, atol=1e-12)
        assert np.array_equal(np.isinf(Q[~model.terminal]), ~np.asarray(model.enabled)[~model.terminal]
                              | ~np.isfinite(r.J[~model.terminal])[:, None])
        assert np.array_equal(greedy_policy(model, r.J), r.policy)
        again = pickle.loads(pickle.dumps(modified_policy_iteration(model)))
        np.testing.assert_array_equal(again.Q, Q)


@settings(max_examples=80, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 40), m=st.integers(1, 3), zero=st.sampled_from([0.0, 0.5]))
def test_a_policy_that_descends_is_proper_by_graph_search(seed, n, m, zero):
    from models.solvers import _ssp_kernels as K
    from models.solvers.mpi import _prepare

    model = random_ssp(seed, n, m, 1, stochastic=bool(seed % 2), zero_cost_rate=zero)
    _, _, work, mu, _, _, _ = _prepare(K, model, positive_P(model), np.asarray(model.terminal))
    rng = np.random.default_rng(seed)
    k = mu.size
    for trial in range(6):  # the start policy (proper by construction), then random work rows per state
        pol = mu if trial == 0 else (work.sptr[:-1] + rng.integers(0, np.maximum(np.diff(work.sptr), 1))).astype(
            np.int64)
        rows = (work.wptr, work.widx, work.wdat, work.wcost, work.wexit, pol)
        proper = bool(K.policy_is_proper(*rows))
        if K.policy_descends(*rows):
            assert proper
        if trial == 0 and k:
            assert proper


def test_a_zero_cost_cycle_does_not_descend():
    from models.solvers import _ssp_kernels as K
    from models.solvers.mpi import _prepare

    # States 0 and 1 swap at cost 0 (action 0) or pay 1 to reach the goal 2 (action 1).
    model = ssp({(0, 0): {1: 1.0}, (0, 1): {2: 1.0}, (1, 0): {0: 1.0}, (1, 1): {2: 1.0}},
                {(0, 1): 1.0, (1, 1): 1.0}, 3, 2, [2])
    _, _, work, _, _, _, _ = _prepare(K, model, positive_P(model), np.asarray(model.terminal))
    for actions, proper in (((0, 0), False), ((1, 1), True), ((0, 1), True), ((1, 0), True)):
        pol = np.array([work.sptr[s] + int(np.flatnonzero(work.wact[work.sptr[s]:work.sptr[s + 1]] == u)[0])
                        for s, u in enumerate(actions)], dtype=np.int64)
        rows = (work.wptr, work.widx, work.wdat, work.wcost, work.wexit, pol)
        assert bool(K.policy_is_proper(*rows)) == proper
        if not proper:
            assert not K.policy_descends(*rows)
    assert modified_policy_iteration(model).J.tolist() == [1.0, 1.0, 0.0]


def test_the_row_grouped_layout_is_kept_for_later_solves_and_left_unchanged_by_them():
    import gc

    from models.solvers import mpi

    for model in (_masked_random(3, 2000, 6), _masked_random(4, 2000, 6, discount=0.95)):
        first = modified_policy_iteration(model)
        g = mpi._GROUPED[model]
        kept = {name: np.array(getattr(g, name), copy=True) for name in vars(g)}
        for _ in range(2):
            again = modified_policy_iteration(model)
            assert mpi._GROUPED[model] is g
            np.testing.assert_array_equal(again.J, first.J)
            np.testing.assert_array_equal(again.policy, first.policy)
            np.testing.assert_array_equal(again.Q, first.Q)
        for name, before in kept.items():
            np.testing.assert_array_equal(getattr(g, name), before, err_msg=name)
        ref = policy_iteration(model)
        np.testing.assert_allclose(first.J, ref.J, rtol=1e-9, atol=1e-9)
    full = random_ssp(5, 500, 3, 3, stochastic=True)  # every action enabled: nothing kept
    modified_policy_iteration(full)
    assert full not in mpi._GROUPED
    held = len(mpi._GROUPED)
    del model, first, again, g
    gc.collect()
    assert len(mpi._GROUPED) == held - 1  # released with the model


def test_a_policy_that_steps_forward_to_proven_states_descends():
    from models.solvers import _ssp_kernels as K

    def rows(succ: list[int], exits: set[int]):
        k = len(succ)
        wptr = np.arange(k + 1, dtype=np.int64)
        widx = np.array(succ, dtype=np.int32)
        wexit = np.array([s in exits for s in range(k)])
        return wptr, widx, np.ones(k), np.ones(k), wexit, np.arange(k, dtype=np.int64)

    # Positions 0-2 step forward (to 1-3), 3 exits, the other 96 step back: proven in three more passes.
    forward = rows([1, 2, 3, 3, *range(3, 99)], {3})
    assert K.policy_descends(*forward) and K.policy_is_proper(*forward)
    # The same with 0-2 stepping among themselves (a cycle that never exits): not proper, not proven.
    cycle = rows([1, 2, 0, 3, *range(3, 99)], {3})
    assert not K.policy_descends(*cycle) and not K.policy_is_proper(*cycle)
