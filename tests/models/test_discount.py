"""Discounting (the paper's Eq. 1 alpha, and per-row factors d(i, u) of semi-Markov macro steps).

Oracles: hand-solved models, dense policy values by ``numpy.linalg.solve`` and brute force over every policy
(:mod:`tests.helpers.oracles`), Storm's discounted total reward ``Rmin=? [Cdiscount=a]``, and the SSP form
(``TransitionModel.as_ssp``) solved undiscounted.
"""

from __future__ import annotations

import hashlib
import io
import json
import pickle
import zipfile
import zlib

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from models._format import MEMBER_DTYPES, _npy_bytes
from models.errors import ModelError, ModelFileError
from models.export import to_stormpy
from models.io import load_model, model_bytes, read_model_arrays, save_model
from models.maze import grid_maze, paper_maze
from models.solvers import (
    GraphOptions,
    ModifiedPolicyIterationOptions,
    PolicyIterationOptions,
    ValueIterationOptions,
    bellman_residual,
    greedy_policy,
    hopeless_states,
    live_states,
    modified_policy_iteration,
    policy_iteration,
    reaches_terminal,
    solve,
    value_iteration,
)
from models.solvers._core import discount_rows
from models.solvers._small import solve_small
from models.solvers.mpi import _contraction_bounds, _prepare, _work_modulus
from models.transition import TransitionModel, models_equal
from tests.helpers import random_ssp, ssp, trap_model
from tests.helpers.oracles import brute_force_optimum, dense_policy_value

INF = np.inf

METHODS = [
    ("auto", None),
    ("modified_policy_iteration", None),
    ("modified_policy_iteration", ModifiedPolicyIterationOptions(eval_sweeps=0)),
    ("modified_policy_iteration", ModifiedPolicyIterationOptions(sound=True)),
    ("policy_iteration", None),
    ("value_iteration", ValueIterationOptions(tol=1e-14)),
    ("value_iteration", ValueIterationOptions(sweep="gauss_seidel", tol=1e-14)),
    ("value_iteration", ValueIterationOptions(sweep="gauss_seidel", order="random", seed=3, tol=1e-14)),
]


def every_method(model):
    return [solve(model, method, options=opt) for method, opt in METHODS]


def general_mpi(model, **kw):
    """The general MPI path (``solve`` sends small models to the compiled small path first)."""
    return modified_policy_iteration(model, ModifiedPolicyIterationOptions(**kw))


def macro_step_model() -> TransitionModel:
    """Hand-solved semi-Markov example: per-frame discount 0.9, each action lasting k(i, u) frames.

    s0 "try" (cost 1, k 1): goal 1/2, stay 1/2.  s0 "detour" (cost 1, k 2): to s1.
    s1 "go" (cost 0.5, k 1): goal.              s1 "loop" (cost 0.2, k 4): back to s0.
    J(s1) = 0.5; Q(s0, detour) = 1 + 0.9^2 * 0.5 = 1.405; Q(s0, try) = 1 + 0.9 * (J(s0) / 2) = 1.63225
    at J(s0) = 1.405 (and try alone: 1 / 0.55 = 1.818 > 1.405); Q(s1, loop) = 0.2 + 0.9^4 * 1.405.
    """
    m = ssp({(0, 0): {2: 0.5, 0: 0.5}, (0, 1): {1: 1.0}, (1, 0): {2: 1.0}, (1, 1): {0: 1.0}},
            {(0, 0): 1.0, (0, 1): 1.0, (1, 0): 0.5, (1, 1): 0.2}, 3, 2, [2])
    k = np.array([[1, 2], [1, 4], [0, 0]])
    return m.with_discount(0.9 ** k)


MACRO_J = np.array([1.405, 0.5, 0.0])
MACRO_Q = np.array([[1.0 + 0.9 * 0.5 * 1.405, 1.405], [0.5, 0.2 + 0.9 ** 4 * 1.405], [0.0, 0.0]])


def mixed_model() -> TransitionModel:
    """Some rows discounted, some not (d = 1): the SSP rules hold where the factor is 1.

    s0: a cost-0 self loop, d = 1, not terminal: no proper policy, J = inf.
    s1: a cost-1 self loop, d = 0.9: never reaches the goal but J = 1 / (1 - 0.9) = 10.
    s2: d = 1 to s0 or the goal, each 1/2 (improper); or d = 0.5 to s0 (cost 1 + 0.5 inf): J = inf.
    s3: d = 1 to s1 at cost 1: J = 1 + 10 = 11.      s4: goal.
    """
    m = ssp({(0, 0): {0: 1.0}, (0, 1): {0: 1.0}, (1, 0): {1: 1.0}, (1, 1): {1: 1.0},
             (2, 0): {0: 0.5, 4: 0.5}, (2, 1): {0: 1.0}, (3, 0): {1: 1.0}, (3, 1): {1: 1.0}},
            {(1, 0): 1.0, (1, 1): 1.0, (2, 0): 1.0, (2, 1): 1.0, (3, 0): 1.0, (3, 1): 1.0}, 5, 2, [4])
    d = np.ones((5, 2))
    d[1] = 0.9
    d[2, 1] = 0.5
    return m.with_discount(d)


MIXED_J = np.array([INF, 10.0, INF, 11.0, 0.0])


# ------------------------------------------------------------------ the model field
def test_discount_field_validates_and_normalises():
    m = paper_maze()
    assert m.discount is None and not m.is_discounted and np.all(m.discount_s_a == 1.0)
    assert m.with_discount(0.9).discount == 0.9 and m.with_discount(0.9).is_discounted
    one = m.with_discount(1.0)
    assert one.discount == 1.0 and not one.is_discounted  # set, but the SSP itself
    d = np.full((27, 6), 0.5)
    d[m.terminal] = np.nan  # terminal rows are ignored (stored as 1)
    md = m.with_discount(d)
    assert np.all(md.discount[m.terminal] == 1.0) and np.all(md.discount[~m.terminal] == 0.5)
    assert not md.discount.flags.writeable
    assert np.array_equal(md.discount_s_a, m.with_discount(0.5).discount_s_a)
    for bad, match in [(0.0, r"discount must lie in \(0, 1\], got 0.0"), (1.5, "got 1.5"), (np.nan, "got nan"),
                       (-0.1, "got -0.1"), (True, "must be a number"), ("0.9", "must hold real numbers"),
                       (np.full((27, 5), 0.9), r"shape \(n_states, n_actions\) = \(27, 6\), got \(27, 5\)"),
                       (np.full(27, 0.9), r"got \(27,\)")]:
        with pytest.raises(ModelError, match=match):
            m.with_discount(bad)
    d = np.full((27, 6), 0.9)
    d[4, 2] = 1.25
    with pytest.raises(ModelError, match=r"discount of state 4 \(ix=1, iy=2, iz=2\) action 2 \('uf'\) is 1.25, "
                                         r"outside \(0, 1\]"):
        m.with_discount(d)
    d[4, 2] = np.nan
    with pytest.raises(ModelError, match="is nan, outside"):
        m.with_discount(d)
    assert "discount=0.9" in repr(m.with_discount(0.9))


def test_disabled_rows_ignore_their_factor():
    m = ssp({(0, 0): {1: 1.0}}, {(0, 0): 1.0}, 2, 2, [1])
    en = np.array([[True, False], [True, True]])
    P = m.P.tolil()
    P[1, :] = 0
    masked = m.replace(P=P.tocsr(), enabled=en, discount=np.array([[0.5, np.nan], [np.nan, np.nan]]))
    assert masked.discount.tolist() == [[0.5, 1.0], [1.0, 1.0]]
    assert solve(masked).J.tolist() == [1.0, 0.0]


def test_equality_pickling_and_replace_keep_the_discount():
    m = paper_maze()
    a, b = m.with_discount(0.9), m.with_discount(0.9)
    arr = m.with_discount(np.full((27, 6), 0.9))
    assert models_equal(a, b) and not models_equal(a, m) and not models_equal(a, arr)  # stored apart
    assert not models_equal(a, m.with_discount(0.8))
    assert models_equal(pickle.loads(pickle.dumps(arr)), arr) and models_equal(pickle.loads(pickle.dumps(a)), a)
    assert a.replace(cost=a.cost).discount == 0.9 and a.with_meta({"x": 1}).discount == 0.9
    assert a.with_discount(None).discount is None and models_equal(a.with_discount(None), m)


def test_as_ssp_is_the_same_problem():
    m = grid_maze((6, 6), slip=0.2, seed=2).with_discount(0.9)
    s = m.as_ssp()
    assert (s.n_states, s.is_discounted, bool(s.terminal[-1])) == (m.n_states + 1, False, True)
    assert s.coordinate_names == m.coordinate_names + ("stopped",)
    assert s.state_label(0) == m.state_label(0)[:-1] + ", stopped=0)"
    np.testing.assert_allclose(np.asarray(s.P.sum(axis=1)).ravel(), 1.0, atol=1e-15)
    np.testing.assert_allclose(s.P[:-m.n_actions, -1].toarray().ravel(),
                               np.where(np.repeat(m.terminal, m.n_actions), 0.0, 0.1), atol=1e-15)
    np.testing.assert_allclose(solve(s).J[:-1], solve(m).J, rtol=1e-12, atol=1e-12)
    assert paper_maze().as_ssp() is not None and paper_maze().as_ssp().n_states == 27  # undiscounted: itself


# ------------------------------------------------------------------ hand-solved
def test_macro_steps_hand_solved_by_every_method():
    m = macro_step_model()
    for r in every_method(m) + [general_mpi(m), general_mpi(m, sound=True)]:
        np.testing.assert_allclose(r.J, MACRO_J, rtol=1e-12, atol=1e-12)
        assert r.policy.tolist() == [1, 0, -1], r.method
        np.testing.assert_allclose(r.Q, MACRO_Q, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(dense_policy_value(m, [1, 0, 0]), MACRO_J, rtol=1e-13)
    np.testing.assert_allclose(brute_force_optimum(m), MACRO_J, rtol=1e-13)
    # One scalar 0.9 for every row is another problem: detour then costs 1 + 0.9 * 0.5.
    assert solve(m.with_discount(0.9)).J[0] == pytest.approx(1.45, rel=1e-12)


def test_mixed_factors_follow_the_ssp_rules_where_d_is_one():
    m = mixed_model()
    np.testing.assert_array_equal(hopeless_states(m), np.isinf(MIXED_J))
    live, allowed = live_states(m)
    assert live.tolist() == [False, True, False, True, True]
    assert not allowed.reshape(5, 2)[2].any()
    assert reaches_terminal(m).tolist() == [False, True, True, True, True]
    for r in every_method(m) + [general_mpi(m), general_mpi(m, sound=True), policy_iteration(m)]:
        np.testing.assert_allclose(r.J, MIXED_J, rtol=1e-12)
        np.testing.assert_array_equal(r.hopeless, np.isinf(MIXED_J))
        assert r.policy[[0, 2, 4]].tolist() == [-1, -1, -1]
    np.testing.assert_allclose(brute_force_optimum(m), MIXED_J, rtol=1e-13)
    np.testing.assert_allclose(m.evaluate_policy(np.array([0, 0, 0, 0, -1])), MIXED_J, rtol=1e-13)
    # With every factor below 1 every policy is proper and every J finite, a zero-cost loop included.
    all_below = m.with_discount(np.minimum(m.discount, 0.9))
    r = solve(all_below)
    assert np.all(np.isfinite(r.J)) and not r.hopeless.any() and r.J[0] == 0.0
    np.testing.assert_allclose(r.J, brute_force_optimum(all_below), rtol=1e-12, atol=1e-12)


def test_small_kernel_properness_counts_only_leaving_rows():
    from models.solvers import _small
    from models.solvers import _ssp_kernels as K  # numba: imported where a kernel is called

    m = mixed_model()
    n, a, P = m.n_states, m.n_actions, m.P
    _, cptr, _, _, grow = K.compact_rows(P.indptr, n, a)
    rrow = np.empty(P.nnz, dtype=np.int32)
    rptr = K.reverse_entries(cptr, P.indices, n, rrow)
    leave = discount_rows(m) < 1.0
    seen, queue = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.int64)

    def proper(work, mu):
        return _small._policy_proper(rptr, rrow, grow, a, np.asarray(m.terminal), np.array(work), np.array(mu), seen,
                                     queue, leave)

    assert proper([1, 3], [0, 0, 0, 0, -1])  # s1 leaves (d = 0.9), s3 moves to s1
    assert not proper([0], [0, 0, 0, 0, -1])  # s0 loops with d = 1
    assert proper([2], [0, 0, 0, 0, -1])  # a path into the goal (the check is positive probability, on live rows)


def test_trap_model_discounted_has_no_hopeless_state():
    # s1 (trap, cost 0) now has J = 0; s0: a costs 1 + 0.9 (0.9 * 0 + 0.1 * 0) = 1; s2: 1 + 0.9 * (J0 / 2).
    m = trap_model().with_discount(0.9)
    for r in every_method(m):
        np.testing.assert_allclose(r.J, [1.0, 0.0, 1.45, 0.0], rtol=1e-12, atol=1e-12)  # VI from 1e6: 0.9^k 1e6
        assert not r.hopeless.any()


def test_graph_method_refuses_and_auto_avoids_it():
    m = paper_maze().with_discount(0.9)
    with pytest.raises(ModelError, match="method 'graph' .* cannot discount, and this model has discount 0.9"):
        solve(m, "graph")
    with pytest.raises(ModelError, match="cannot discount"):
        solve(m, options=GraphOptions())
    assert solve(m).method == "modified_policy_iteration"
    assert solve(paper_maze().with_discount(1.0)).method == "graph"
    # Storm's discounted total reward of the paper's maze: 1 + 0.9 + ... per move, 8 moves at most.
    J = solve(m).J.reshape(3, 3, 3)[:, :, 0]
    steps = np.array([[6, 5, 4], [7, 8, 3], [0, 1, 2]])
    np.testing.assert_allclose(J, (1 - 0.9 ** steps) / 0.1, rtol=1e-13)


# ------------------------------------------------------------------ cross-checks
def discounted_params():
    return st.fixed_dictionaries({
        "seed": st.integers(0, 2**31), "n_states": st.integers(2, 6), "n_actions": st.integers(1, 3),
        "n_terminal": st.integers(0, 2), "zero_cost_rate": st.sampled_from([0.0, 0.3]),
        "kind": st.sampled_from(["scalar", "per-row", "mixed"]), "alpha": st.sampled_from([0.5, 0.9, 0.99])})


def discounted_model(p):
    m = random_ssp(p["seed"], p["n_states"], p["n_actions"], p["n_terminal"], stochastic=True, integer_costs=False,
                   zero_cost_rate=p["zero_cost_rate"])
    rng = np.random.default_rng(p["seed"])
    if p["kind"] == "scalar":
        return m.with_discount(p["alpha"])
    d = p["alpha"] ** rng.integers(1, 4, size=(m.n_states, m.n_actions))
    if p["kind"] == "mixed":
        d[rng.random(d.shape) < 0.5] = 1.0
    return m.with_discount(d)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(discounted_params())
def test_every_method_equals_the_dense_reference_on_random_discounted_models(p):
    m = discounted_model(p)
    J_star = brute_force_optimum(m)
    inf = np.isinf(J_star)
    for r in every_method(m) + [general_mpi(m), policy_iteration(m)]:
        np.testing.assert_array_equal(np.isinf(r.J), inf)
        np.testing.assert_allclose(r.J[~inf], J_star[~inf], rtol=1e-9, atol=1e-9)
        # the returned policy's own dense value is J
        mu = np.where(r.policy < 0, 0, r.policy)
        Jmu = dense_policy_value(m, mu)
        np.testing.assert_allclose(Jmu[~inf], J_star[~inf], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(m.evaluate_policy(mu)[~inf], Jmu[~inf], rtol=1e-10, atol=1e-10)
        assert bellman_residual(m, r.J) <= 1e-9 * (1 + np.max(r.J[~inf], initial=0))
        if r.lower is not None:
            assert np.all(r.lower[~inf] <= J_star[~inf] + 1e-12) and np.all(J_star[~inf] <= r.upper[~inf] + 1e-12)
    assert np.array_equal(hopeless_states(m), inf)
    assert np.array_equal(greedy_policy(m, J_star) >= 0, ~inf & ~m.terminal)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(st.integers(0, 2**31), st.sampled_from([0.3, 0.8, 0.95]))
def test_policy_evaluation_equals_a_dense_linear_solve(seed, alpha):
    m = random_ssp(seed, 7, 3, 1, stochastic=True, integer_costs=False).with_discount(alpha)
    mu = np.random.default_rng(seed).integers(0, 3, size=7)
    J = m.evaluate_policy(mu)
    n = 7
    P = m.P.toarray().reshape(n, 3, n)[np.arange(n), mu]
    g = m.cost[np.arange(n), mu]
    live = ~m.terminal
    ref = np.zeros(n)
    ref[live] = np.linalg.solve(np.eye(live.sum()) - alpha * P[np.ix_(live, live)], g[live])
    np.testing.assert_allclose(J, ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(m.q_values(J)[np.arange(n), mu][live], J[live], rtol=1e-12, atol=1e-12)


def test_scalar_and_equivalent_per_row_factors_give_identical_answers():
    for base in (grid_maze((12, 12), slip=0.2, seed=4), random_ssp(5, 40, 3, 2, stochastic=True, zero_cost_rate=0.3),
                 paper_maze()):
        a = base.with_discount(0.93)
        b = base.with_discount(np.full((base.n_states, base.n_actions), 0.93))
        for (method, opt) in METHODS:
            ra, rb = solve(a, method, options=opt), solve(b, method, options=opt)
            for field in ("J", "policy", "Q", "hopeless", "lower", "upper"):
                assert np.array_equal(getattr(ra, field), getattr(rb, field)), (method, field)
        assert np.array_equal(a.evaluate_policy(np.zeros(base.n_states, int)), b.evaluate_policy(np.zeros(base.n_states, int)))


@pytest.mark.parametrize("alpha", [0.5, 0.95, 0.999])
def test_general_small_and_as_ssp_paths_agree_on_mazes(alpha):
    m = grid_maze((9, 9), slip=0.25, irrelevant=(2,), seed=3).with_discount(alpha)
    ref = restricted_ssp(m)
    for r in [solve(m), general_mpi(m), general_mpi(m, eval_sweeps=0), policy_iteration(m),
              value_iteration(m, ValueIterationOptions(tol=1e-13 * (1 - alpha)))]:
        np.testing.assert_allclose(r.J, ref.J, rtol=1e-9, atol=1e-9)
        assert np.array_equal(r.policy, ref.policy)
    small = solve_small(grid_maze((5, 5), slip=0.25, seed=3).with_discount(alpha))
    assert small is not None and small.stats.converged


def restricted_ssp(m):
    r = policy_iteration(m.as_ssp())
    return r.__class__(J=r.J[:-1], policy=r.policy[:-1], Q=r.Q[:-1], method=r.method, stats=r.stats,
                       hopeless=r.hopeless[:-1])


def test_sound_bounds_bracket_discounted_values():
    for m in (grid_maze((20, 20), slip=0.2, seed=1).with_discount(0.999),
              random_ssp(3, 200, 3, 2, stochastic=True, zero_cost_rate=0.5).with_discount(0.95),
              macro_step_model(), mixed_model()):
        exact = policy_iteration(m).J
        r = general_mpi(m, sound=True)
        fin = np.isfinite(exact)
        assert np.array_equal(np.isinf(r.lower), ~fin) and np.array_equal(np.isinf(r.upper), ~fin)
        assert np.all(r.lower[fin] <= exact[fin]) and np.all(exact[fin] <= r.upper[fin])
        assert np.max((r.upper[fin] - r.lower[fin]) / (1 + exact[fin]), initial=0) < 1e-9


def _work_of(model):
    """The engine's work rows of ``model``, its work states, and the work row of each state's action."""
    from models.solvers import _ssp_kernels as K  # numba: imported where a kernel is called

    _, _, work, _, ids, _, _ = _prepare(K, model, model.P, np.asarray(model.terminal))

    def rows(actions):
        return np.array([work.sptr[s] + np.flatnonzero(work.wact[work.sptr[s]:work.sptr[s + 1]] == u)[0]
                         for s, u in enumerate(actions)], dtype=np.int64)

    return K, work, ids, rows


def test_contraction_bounds_alone_are_certified():
    m = grid_maze((15, 15), slip=0.2, seed=5).with_discount(0.9 ** np.random.default_rng(0).integers(1, 3, (225, 4)))
    exact = policy_iteration(m)
    K, work, ids, rows = _work_of(m)
    assert _work_modulus(work) <= 0.9 + 1e-12
    J = exact.J[ids] + np.random.default_rng(1).uniform(-1e-6, 1e-6, ids.size)  # a residual to absorb
    mu = rows(exact.policy[ids])
    res, res_mu = work.check(J, mu)
    lower, upper = _contraction_bounds(K, work, J, mu, res, res_mu, 1e-15)
    assert np.all(lower <= exact.J[ids]) and np.all(exact.J[ids] <= upper)
    assert np.max(upper - lower) <= 2 * 10 * (max(res, res_mu) + 1e-12) / (1 - 0.9)
    # an undiscounted model whose rows do not all enter the terminal set: no contraction, no bounds
    plain = grid_maze((15, 15), slip=0.2, seed=5)
    K, work1, ids1, rows1 = _work_of(plain)
    mu1 = rows1(exact.policy[ids1])
    assert _contraction_bounds(K, work1, J[np.argsort(ids)][np.argsort(np.argsort(ids1))], mu1, res, res_mu,
                               1e-15) == (None, None)


def test_options_of_the_ssp_form_are_checked_against_the_model():
    m = macro_step_model()
    r = solve(m, options=PolicyIterationOptions(initial_policy=np.array([0, 0, -1])))
    np.testing.assert_allclose(r.J, MACRO_J, rtol=1e-12)
    with pytest.raises(ModelError, match=r"initial_policy must be an int array of shape \(3,\)"):
        solve(m, options=PolicyIterationOptions(initial_policy=np.array([0, 0])))
    r = solve(m, options=ValueIterationOptions(J0=np.array([5.0, 5.0, 0.0]), tol=1e-14))
    np.testing.assert_allclose(r.J, MACRO_J, rtol=1e-12)
    with pytest.raises(ModelError, match=r"J0 must be an array of shape \(3,\)"):
        solve(m, options=ValueIterationOptions(J0=np.zeros(4)))
    r = solve(m, options=ValueIterationOptions(stop_at=MACRO_J, atol=1e-12))
    assert r.stats.converged


def test_storm_discounted_total_reward_agrees():
    stormpy = pytest.importorskip("stormpy")
    from tests.helpers.storm import storm_rmin  # imports stormpy

    for base, alpha in ((grid_maze((7, 7), slip=0.2, seed=1), 0.9), (random_ssp(8, 30, 3, 2, stochastic=True), 0.95)):
        prop = stormpy.parse_properties(f"Rmin=? [Cdiscount={alpha}]")[0]
        res = stormpy.model_checking(to_stormpy(base), prop)
        storm = np.array(res.get_value_vector(), dtype=float)
        np.testing.assert_allclose(solve(base.with_discount(alpha)).J, storm, rtol=1e-6, atol=1e-6)
    # Per-row factors (no Storm formula for them): Storm's exact Rmin of the SSP form.
    for m in (macro_step_model(), mixed_model(), discounted_model({"seed": 11, "n_states": 25, "n_actions": 3,
                                                                   "n_terminal": 2, "zero_cost_rate": 0.3,
                                                                   "kind": "mixed", "alpha": 0.9})):
        storm = storm_rmin(m.as_ssp())[:-1]
        J = solve(m).J
        assert np.array_equal(np.isinf(J), np.isinf(storm))
        np.testing.assert_allclose(J[np.isfinite(J)], storm[np.isfinite(J)], rtol=1e-9, atol=1e-9)
    with pytest.raises(ModelError, match="exports are undiscounted MDPs.*as_ssp"):
        to_stormpy(paper_maze().with_discount(0.9))


# ------------------------------------------------------------------ model files
#: sha256 of model_bytes before discounts existed (zlib 1.2.13): undiscounted files must not change.
PINNED = {"paper_maze": "71aaacc9c938819cd2a0e30bf98db8e2cb301363d8a96edbed2f798014e0e471",
          "trap_model": "a4640abc23466c160e7f53662ecd6296a02dc5552bfda0148fc5a569a34b63e4"}


def test_files_without_a_discount_keep_their_bytes():
    if zlib.ZLIB_RUNTIME_VERSION != "1.2.13":
        pytest.skip(f"digests pinned with zlib 1.2.13, this is {zlib.ZLIB_RUNTIME_VERSION}")
    assert hashlib.sha256(model_bytes(paper_maze())).hexdigest() == PINNED["paper_maze"]
    assert hashlib.sha256(model_bytes(trap_model())).hexdigest() == PINNED["trap_model"]
    assert hashlib.sha256(model_bytes(paper_maze().with_discount(0.9).with_discount(None))).hexdigest() \
        == PINNED["paper_maze"]


@pytest.mark.parametrize("discount", [None, 0.9, 1.0, "per-row", "masked"])
def test_model_file_round_trips(tmp_path, discount):
    m = paper_maze()
    if discount == "per-row":
        m = m.with_discount(0.9 ** (1 + m.state_index[:, :1] * np.ones((1, 6))))
    elif discount == "masked":
        en = np.ones((27, 6), dtype=bool)
        en[5, 2] = False
        P = m.P.tolil()
        P[5 * 6 + 2, :] = 0
        m = m.replace(P=P.tocsr(), enabled=en, counts=sp.csr_matrix(P.tocsr() * 3), discount=0.5)
    elif discount is not None:
        m = m.with_discount(discount)
    path = save_model(m, tmp_path / "m.npz")
    back = load_model(path)
    assert models_equal(back, m)
    header, arrays = read_model_arrays(path)
    assert header["format_version"] == (1 if discount is None else 3)
    assert ("discount" in arrays) == (discount == "per-row")
    assert header.get("has_discount", False) == (discount == "per-row")
    assert header.get("discount") == (None if discount in (None, "per-row") else 0.5 if discount == "masked"
                                      else discount)
    assert model_bytes(back) == model_bytes(m)
    np.testing.assert_array_equal(solve(back).J, solve(m).J)


def _file_with(tmp_path, header_changes: dict, arrays_changes: dict | None = None):
    m = paper_maze().with_discount(0.9 ** (1 + paper_maze().state_index[:, :1] * np.ones((1, 6))))
    raw = zipfile.ZipFile(io.BytesIO(model_bytes(m)))
    header = json.loads(np.load(io.BytesIO(raw.read("header.npy"))).tobytes())
    header.update(header_changes)
    header = {k: v for k, v in header.items() if v is not ...}
    arrays = {name[:-4]: np.load(io.BytesIO(raw.read(name))) for name in raw.namelist() if name != "header.npy"}
    arrays.update(arrays_changes or {})
    arrays = {k: v for k, v in arrays.items() if v is not None}
    path = tmp_path / "bad.npz"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("header.npy", _npy_bytes(np.frombuffer(json.dumps(header).encode(), np.uint8), "|u1"))
        for k, v in arrays.items():
            zf.writestr(f"{k}.npy", _npy_bytes(v, MEMBER_DTYPES[k][0]))
    return path


@pytest.mark.parametrize("header_changes, arrays_changes, match", [
    ({"format_version": 2}, None, "header key 'has_discount' needs format version 3, the file says 2"),
    ({"has_discount": ..., "discount": 0.9, "format_version": 1}, {"discount": None},
     "header key 'discount' needs format version 3"),
    ({"discount": 0.9}, None, "both 'discount' and 'has_discount'"),
    ({"has_discount": ..., "discount": "0.9"}, {"discount": None}, "header key 'discount' is '0.9', expected a number"),
    ({"has_discount": ..., "discount": True}, {"discount": None}, "expected a number"),
    ({"has_discount": ..., "discount": 1.5}, {"discount": None}, r"discount must lie in \(0, 1\], got 1.5"),
    ({"has_discount": False}, None, "'has_discount' is False, expected true"),
    ({}, {"discount": None}, "announces per-row discount factors but array 'discount' is missing"),
    ({}, {"discount": np.full((27, 5), 0.9)}, r"array 'discount' has shape \(27, 5\)"),
    ({}, {"discount": np.full((27, 6), 0.0)}, r"discount of state 0 .* is 0.0, outside \(0, 1\]"),
])
def test_bad_discount_in_a_file_is_a_model_file_error(tmp_path, header_changes, arrays_changes, match):
    with pytest.raises(ModelFileError, match=match):
        load_model(_file_with(tmp_path, header_changes, arrays_changes))
