"""The small-model path of the stochastic engine (``models.solvers._small``): the general engine's answer, faster."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from models.maze import grid_maze, paper_maze
from models.solvers import (
    GraphOptions,
    ModifiedPolicyIterationOptions,
    SolveResult,
    bellman_residual,
    graph_shortest_paths,
    solve,
)
from models.solvers._core import greedy_policy_from_q, masked_cost, q_from_J
from models.solvers._small import MAX_GRAPH_STATES, MAX_ROWS, MAX_STATES, solve_small, solve_small_graph
from models.solvers.mpi import modified_policy_iteration
from models.transition import TransitionModel
from tests.helpers import random_ssp
from tests.helpers.storm import assert_matches_storm, storm_rmin


def draws(count: int, seed: int, *, stochastic: bool | None = True):
    """``random_ssp`` parameters drawn like ``test_storm_oracle.params`` (fixed seed; ``stochastic=None``: drawn)."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield dict(seed=int(rng.integers(0, 2**31)), n_states=int(rng.integers(2, 9)),
                   n_actions=int(rng.integers(1, 4)), n_terminal=int(rng.integers(1, 3)),
                   integer_costs=bool(rng.integers(0, 2)), zero_cost_rate=float(rng.choice([0.0, 0.3])),
                   stochastic=bool(rng.integers(0, 2)) if stochastic is None else stochastic)


def with_mask(model: TransitionModel, seed: int) -> TransitionModel:
    """``model`` with about a third of its non-terminal actions disabled (each state keeps one)."""
    rng = np.random.default_rng(seed)
    n, m = model.n_states, model.n_actions
    enabled = rng.random((n, m)) < 0.65
    enabled[np.arange(n), rng.integers(0, m, size=n)] = True
    enabled[model.terminal] = True
    keep = sp.diags(enabled.ravel().astype(float))
    cost = np.where(enabled, model.cost, 0.0)
    return TransitionModel.from_arrays(keep @ model.P, cost, model.terminal, enabled=enabled)


def assert_same_as_engine(model: TransitionModel, r: SolveResult) -> None:
    """``r`` is what ``modified_policy_iteration`` returns, and follows the engine's own Q and tie rule exactly."""
    ref = modified_policy_iteration(model)
    assert r.method == "modified_policy_iteration" and r.lower is None and r.upper is None
    assert np.array_equal(r.hopeless, ref.hopeless)
    assert np.array_equal(np.isinf(r.J), r.hopeless) and np.all(r.J[model.terminal] == 0.0)
    fin = np.isfinite(ref.J)
    assert np.array_equal(np.isfinite(r.J), fin)
    np.testing.assert_allclose(r.J[fin], ref.J[fin], rtol=1e-12, atol=1e-12)
    assert np.array_equal(r.policy, ref.policy)
    assert np.array_equal(np.isinf(r.Q), np.isinf(ref.Q))
    np.testing.assert_allclose(r.Q[np.isfinite(r.Q)], ref.Q[np.isfinite(ref.Q)], rtol=1e-12, atol=1e-12)
    # Bit for bit: Q as q_from_J computes it from r.J, the policy as greedy_policy_from_q picks it.
    cost = masked_cost(model)
    Q = q_from_J(model.P, cost, model.terminal, r.J)
    assert np.array_equal(r.Q, Q)
    assert np.array_equal(r.policy, greedy_policy_from_q(model.P, cost, model.terminal, r.J, Q))
    assert r.stats.converged and r.stats.residual == bellman_residual(model, r.J) and r.stats.residual <= 1e-9
    assert r.stats.backups >= r.stats.iterations * int((~model.terminal & ~r.hopeless).sum())


@pytest.mark.parametrize("stochastic", [True, False])
def test_small_path_equals_the_engine_on_random_ssps(stochastic):
    hopeless = free = 0
    for p in draws(300, seed=1 if stochastic else 2, stochastic=stochastic):
        m = random_ssp(**p)
        r = solve_small(m)
        assert r is not None, p
        assert_same_as_engine(m, r)
        hopeless += bool(r.hopeless.any())
        free += bool(np.any(m.cost[~m.terminal & ~r.hopeless] == 0))
    assert hopeless >= 30 and free >= 30  # the draws cover J = inf and the zero-cost tie branch


def test_small_path_equals_the_engine_with_control_sets():
    for k, p in enumerate(draws(200, seed=3, stochastic=None)):
        m = with_mask(random_ssp(**p), seed=k)
        r = solve_small(m)
        assert r is not None, p
        assert_same_as_engine(m, r)
        on = r.policy >= 0
        assert np.all(m.enabled[np.flatnonzero(on), r.policy[on]])


def test_small_path_matches_storm():
    for k, p in enumerate(draws(40, seed=4)):
        m = random_ssp(**p)
        if k % 2:
            m = with_mask(m, seed=k)
        storm = storm_rmin(m)
        assert_matches_storm(m, solve_small(m).J, storm)
        assert_matches_storm(m, solve(m).J, storm)


def test_hand_solved_zero_cost_cycle_and_hopeless_states():
    # 0 goal; 1 <-> 2 by a free action a, each exits at cost 1 by b (J = 1: a ties b, but only b makes
    # progress); 3: a costs 2 and reaches the goal w.p. 1/2, else stays (J = 4); b costs 1 into the trap 4
    # (hopeless: Q = inf); 4 a trap, not a goal.
    rows = [0, 1, 2, 3, 4, 5, 6, 6, 7, 8, 9]
    cols = [0, 0, 2, 0, 1, 0, 0, 3, 4, 4, 4]
    vals = [1, 1, 1, 1, 1, 1, .5, .5, 1, 1, 1]
    P = sp.csr_matrix((vals, (rows, cols)), shape=(10, 5))
    cost = np.array([[0, 0], [0, 1], [0, 1], [2, 1], [1, 0]], dtype=float)
    m = TransitionModel.from_arrays(P, cost, np.arange(5) == 0)
    r = solve(m)
    assert r.method == "modified_policy_iteration" and solve_small(m) is not None
    assert r.J.tolist() == [0.0, 1.0, 1.0, 4.0, np.inf]
    assert r.policy.tolist() == [-1, 1, 1, 0, -1]
    assert r.hopeless.tolist() == [False, False, False, False, True]
    assert r.Q.tolist() == [[0, 0], [1, 1], [1, 1], [4, np.inf], [np.inf, np.inf]]
    assert r.stats.residual == 0.0 and r.stats.converged
    assert_same_as_engine(m, r)


def test_result_is_a_complete_solve_result():
    r = solve_small(random_ssp(5, 6, 2, 1, stochastic=True))
    assert set(vars(r)) == {f.name for f in dataclasses.fields(SolveResult)}
    assert set(vars(r.stats)) == {f.name for f in dataclasses.fields(type(r.stats))}
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.J = None
    rebuilt = SolveResult(**{f.name: getattr(r, f.name) for f in dataclasses.fields(SolveResult)})
    assert vars(rebuilt).keys() == vars(r).keys()


def test_size_limit_sends_big_models_to_the_general_path():
    big = grid_maze((11, 10), slip=0.2, seed=1)
    assert big.n_states > MAX_STATES or big.n_states * big.n_actions > MAX_ROWS
    assert solve_small(big) is None
    r, ref = solve(big, "modified_policy_iteration"), modified_policy_iteration(big)
    assert np.array_equal(r.J, ref.J) and np.array_equal(r.policy, ref.policy)
    # "auto" takes exact policy iteration (no numba) there, the same answer to the engine's tolerance
    auto = solve(big)
    assert auto.method == "policy_iteration" and np.array_equal(auto.policy, ref.policy)
    np.testing.assert_allclose(auto.J, ref.J, rtol=1e-12)
    assert r.stats.iterations == ref.stats.iterations  # the general path's counters (Bellman sweeps)
    small = grid_maze((4, 4), slip=0.2, seed=1)
    assert small.n_states <= MAX_STATES and solve_small(small) is not None
    assert_same_as_engine(small, solve(small))


def test_sound_and_doubtful_cases_go_to_the_general_path():
    m = random_ssp(7, 6, 2, 1, stochastic=True)
    assert solve_small(m, ModifiedPolicyIterationOptions(sound=True)) is None
    assert solve(m, options=ModifiedPolicyIterationOptions(sound=True)).lower is not None
    # A near-closed loop: 1 - p(stay) = 1e-12, below the accepted pivot; the general path solves the self loop.
    P = sp.csr_matrix(([1.0, 1e-12, 1.0 - 1e-12], ([0, 1, 1], [0, 0, 1])), shape=(2, 2))
    near = TransitionModel.from_arrays(P, np.array([[0.0], [1.0]]), np.array([True, False]))
    assert solve_small(near) is None
    r = solve(near)
    assert r.method == "modified_policy_iteration" and r.stats.converged
    np.testing.assert_allclose(r.J, [0.0, 1.0 / (1.0 - (1.0 - 1e-12))], rtol=1e-9)  # the stored stay probability
    # More improvement steps than max_rounds allows: the general path and its own cap answer.
    mm = next(mm for p in draws(200, seed=5) if solve_small(mm := random_ssp(**p)).stats.iterations >= 2)
    capped = ModifiedPolicyIterationOptions(max_rounds=1)
    assert solve_small(mm, capped) is None
    r = solve(mm, options=capped)
    assert r.stats.iterations == 1 and r.stats.backups > 0  # the general path's counters (one Bellman sweep)


def test_small_graph_path_equals_graph_shortest_paths():
    models = [paper_maze(), grid_maze((12, 12), wall_density=0.4, seed=3)]
    for k, p in enumerate(draws(300, seed=6, stochastic=False)):
        models.append(random_ssp(**p) if k % 2 else with_mask(random_ssp(**p), seed=k))
    for m in models:
        if not m.is_deterministic:
            continue
        r, ref = solve_small_graph(m), graph_shortest_paths(m)
        assert r.method == "graph" and (r.stats.iterations, r.stats.backups, r.stats.residual) == (1, 0, 0.0)
        for name in ("J", "Q", "policy", "hopeless"):
            assert np.array_equal(getattr(r, name), getattr(ref, name)), name
    for p in draws(20, seed=7, stochastic=False):
        m = random_ssp(**p)
        assert_matches_storm(m, solve_small_graph(m).J, storm_rmin(m))


def test_small_graph_path_declines():
    assert solve_small_graph(grid_maze((4, 4), slip=0.2)) is None  # stochastic
    assert solve_small_graph(paper_maze(), GraphOptions(backend="networkx")) is None
    big = grid_maze((20, 20), seed=1)
    assert big.n_states > MAX_GRAPH_STATES and solve_small_graph(big) is None
