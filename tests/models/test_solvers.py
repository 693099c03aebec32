"""The exact engine: hand-solved SSPs, properness, every method against every other, VI counters."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from models.errors import ModelError
from models.maze import grid_maze
from models.solvers import (
    GraphOptions,
    ModifiedPolicyIterationOptions,
    PolicyIterationOptions,
    SolveResult,
    ValueIterationOptions,
    bellman_residual,
    graph_view,
    greedy_policy,
    hopeless_states,
    live_states,
    modified_policy_iteration,
    policy_iteration,
    policy_path,
    reaches_terminal,
    solve,
    strongly_connected_components,
    value_iteration,
)
from models.transition import TransitionModel
from tests.helpers import random_ssp, ssp, trap_model

INF = np.inf





ALL_METHODS = [
    ("modified_policy_iteration", None),
    ("modified_policy_iteration", ModifiedPolicyIterationOptions(eval_sweeps=0, omega=1.0)),
    ("modified_policy_iteration", ModifiedPolicyIterationOptions(sound=True)),
    ("policy_iteration", None),
    ("value_iteration", ValueIterationOptions(tol=1e-13)),
    ("value_iteration", ValueIterationOptions(sweep="gauss_seidel", tol=1e-13)),
    ("value_iteration", ValueIterationOptions(sweep="gauss_seidel", order="random", seed=3, tol=1e-13)),
]
DET_METHODS = [("graph", None), ("graph", GraphOptions(backend="networkx"))] + ALL_METHODS


def all_results(model, methods):
    return [solve(model, meth, options=opt) for meth, opt in methods]


def check_optimal_policy(model, r: SolveResult, rtol=1e-9):
    """The returned policy is proper where J is finite and its exact value is J."""
    fin = np.isfinite(r.J)
    assert np.all(r.policy[~fin] == -1)
    assert np.all(r.policy[model.terminal] == -1)
    Jmu = model.evaluate_policy(np.where(r.policy < 0, 0, r.policy))
    np.testing.assert_allclose(Jmu[fin], r.J[fin], rtol=rtol, atol=1e-9)


# --------------------------------------------------------------- hand-solved
def test_risky_shortcut_hand_solved():
    # s0: "safe" cost 3 -> goal; "risky" cost 1 -> goal 1/2, s1 1/2.  s1: cost 1 -> goal.
    # J(s1) = 1; Q(s0, risky) = 1 + 1/2 * 0 + 1/2 * 1 = 1.5 < 3 = Q(s0, safe): J(s0) = 1.5, mu = risky.
    m = ssp({(0, 0): {2: 1.0}, (0, 1): {2: 0.5, 1: 0.5}, (1, 0): {2: 1.0}, (1, 1): {2: 1.0}},
            {(0, 0): 3.0, (0, 1): 1.0, (1, 0): 1.0, (1, 1): 2.0}, 3, 2, [2])
    for r in all_results(m, ALL_METHODS):
        np.testing.assert_allclose(r.J, [1.5, 1.0, 0.0], rtol=1e-12)
        assert r.policy.tolist() == [1, 0, -1]
        np.testing.assert_allclose(r.Q, [[3.0, 1.5], [1.0, 2.0], [0.0, 0.0]], rtol=1e-12)


def test_retry_action_hand_solved():
    # s0: a cost 2, goal w.p. 1/2 else stay: J = 2 + J/2 -> J = 4;  b cost 5 -> goal.  J(s0) = 4, mu = a.
    # s1: one action cost 1 -> s0: J(s1) = 5.
    m = ssp({(0, 0): {2: 0.5, 0: 0.5}, (0, 1): {2: 1.0}, (1, 0): {0: 1.0}, (1, 1): {0: 1.0}},
            {(0, 0): 2.0, (0, 1): 5.0, (1, 0): 1.0, (1, 1): 1.0}, 3, 2, [2])
    for r in all_results(m, ALL_METHODS):
        np.testing.assert_allclose(r.J, [4.0, 5.0, 0.0], rtol=1e-12)
        assert r.policy.tolist() == [0, 0, -1]





def test_trap_hand_solved():
    m = trap_model()
    assert hopeless_states(m).tolist() == [False, True, True, False]
    assert reaches_terminal(m).tolist() == [True, False, True, True]
    for r in all_results(m, ALL_METHODS):
        assert r.J.tolist() == [10.0, INF, INF, 0.0]
        assert r.policy.tolist() == [1, -1, -1, -1]
        assert r.hopeless.tolist() == [False, True, True, False]
        assert np.isinf(r.Q[1]).all() and np.isinf(r.Q[2]).all() and r.Q[0].tolist() == [INF, 10.0]


def test_deterministic_chain_hand_solved():
    # 0 -> 1 -> 2 (goal) at cost 2 and 3, or 0 -> 2 directly at cost 6: J = [5, 3, 0], mu(0) = 0.
    m = ssp({(0, 0): {1: 1.0}, (0, 1): {2: 1.0}, (1, 0): {2: 1.0}, (1, 1): {1: 1.0}},
            {(0, 0): 2.0, (0, 1): 6.0, (1, 0): 3.0, (1, 1): 1.0}, 3, 2, [2])
    for r in all_results(m, DET_METHODS):
        assert r.J.tolist() == [5.0, 3.0, 0.0]
        assert r.policy.tolist() == [0, 0, -1]


# ---------------------------------------------------------------- properness
def test_unreachable_goal_everything_hopeless():
    # No terminal state at all; and a model whose goal exists but is cut off from state 0.
    m = ssp({(0, 0): {1: 1.0}, (1, 0): {0: 1.0}}, {(0, 0): 1.0, (1, 0): 1.0}, 2, 1, [])
    for r in all_results(m, DET_METHODS):
        assert np.isinf(r.J).all() and r.hopeless.all() and (r.policy == -1).all()
    m = ssp({(0, 0): {1: 1.0}, (1, 0): {1: 1.0}, (2, 0): {3: 1.0}}, {(0, 0): 1.0, (1, 0): 1.0, (2, 0): 2.0}, 4, 1, [3])
    for r in all_results(m, DET_METHODS):
        assert r.J.tolist() == [INF, INF, 2.0, 0.0]
        assert r.hopeless.tolist() == [True, True, False, False]


@pytest.mark.parametrize("loop_cost", [0.0, 1.0])
def test_state_whose_only_actions_loop(loop_cost):
    # s0: both actions self loops; s1 -> goal. A cost-free loop must still give inf, not 0.
    m = ssp({(0, 0): {0: 1.0}, (0, 1): {0: 1.0}, (1, 0): {2: 1.0}, (1, 1): {0: 1.0}},
            {(0, 0): loop_cost, (0, 1): loop_cost, (1, 0): 1.0, (1, 1): 0.0}, 3, 2, [2])
    for r in all_results(m, DET_METHODS):
        assert r.J.tolist() == [INF, 1.0, 0.0]
        assert r.policy.tolist() == [-1, 0, -1]


def test_zero_cost_cycle_with_exit_gives_a_proper_policy():
    # A <-> B at cost 0 (action 0), A -> goal at cost 1, B -> goal at cost 1 (action 1).
    # J = [1, 1, 0]; action 0 ties at both states and would loop forever: the tie rule must pick action 1.
    m = ssp({(0, 0): {1: 1.0}, (0, 1): {2: 1.0}, (1, 0): {0: 1.0}, (1, 1): {2: 1.0}},
            {(0, 0): 0.0, (0, 1): 1.0, (1, 0): 0.0, (1, 1): 1.0}, 3, 2, [2])
    for r in all_results(m, DET_METHODS):
        assert r.J.tolist() == [1.0, 1.0, 0.0]
        assert r.policy.tolist() == [1, 1, -1]
        check_optimal_policy(m, r)


def test_zero_cost_tie_progress_rule():
    # A: action 0 -> B (cost 0), action 1 -> goal (cost 1). B: both actions -> goal (cost 1).
    # J = [1, 1, 0]; at A both actions tie. Over tied actions A and B are both one hop from the goal, so
    # action 0 (to B) makes no progress and the rule takes action 1 although 0 has the lower index.
    # C: action 0 a cost-free self loop (ties, no progress), action 1 -> A at cost 0 (C is 2 hops, A 1): action 1.
    m = ssp({(0, 0): {1: 1.0}, (0, 1): {2: 1.0}, (1, 0): {2: 1.0}, (1, 1): {2: 1.0},
             (3, 0): {3: 1.0}, (3, 1): {0: 1.0}},
            {(0, 0): 0.0, (0, 1): 1.0, (1, 0): 1.0, (1, 1): 1.0, (3, 0): 0.0, (3, 1): 0.0}, 4, 2, [2])
    for r in all_results(m, DET_METHODS):
        assert r.J.tolist() == [1.0, 1.0, 0.0, 1.0]
        assert r.policy.tolist() == [1, 0, -1, 1]
        check_optimal_policy(m, r)


def test_live_states_drops_risky_actions():
    live, allowed = live_states(trap_model())
    assert live.tolist() == [True, False, False, True]
    assert allowed.reshape(4, 2)[0].tolist() == [False, True]


# ------------------------------------------------------ methods and options
def test_auto_method_choice(maze):
    assert solve(maze).method == "graph"
    assert solve(grid_maze((4, 4), slip=0.2)).method == "modified_policy_iteration"
    assert solve(maze, options=ValueIterationOptions()).method == "value_iteration"


def test_graph_rejects_stochastic_model():
    with pytest.raises(ModelError, match="deterministic"):
        solve(grid_maze((3, 3), slip=0.1), "graph")


def test_bad_method_and_options(maze):
    with pytest.raises(ModelError, match="unknown method"):
        solve(maze, "dijkstra")
    with pytest.raises(ModelError, match="takes GraphOptions"):
        solve(maze, "graph", options=ValueIterationOptions())
    with pytest.raises(ModelError, match="TransitionModel"):
        solve(np.eye(3))
    with pytest.raises(ModelError, match="backend"):
        GraphOptions(backend="igraph")
    with pytest.raises(ModelError, match="sweep"):
        ValueIterationOptions(sweep="sor")
    with pytest.raises(ModelError, match="order"):
        ValueIterationOptions(order="backwards")
    with pytest.raises(ModelError, match="tol"):
        ValueIterationOptions(tol=0)
    with pytest.raises(ModelError, match="max_iterations"):
        PolicyIterationOptions(max_iterations=0)
    with pytest.raises(ModelError, match="J0"):
        solve(maze, "value_iteration", options=ValueIterationOptions(J0=np.zeros(5)))
    with pytest.raises(ModelError, match="J0 at state"):
        solve(maze, "value_iteration", options=ValueIterationOptions(J0=-1.0))
    with pytest.raises(ModelError, match="stop_at"):
        solve(maze, "value_iteration", options=ValueIterationOptions(stop_at=np.zeros(4)))
    with pytest.raises(ModelError, match="initial_policy at state"):
        solve(trap_model(), "policy_iteration", options=PolicyIterationOptions(initial_policy=np.zeros(4, int)))


def test_policy_iteration_from_given_policy_and_cap():
    m = grid_maze((6, 6), slip=0.2, seed=4)
    ref = solve(m)
    start = np.where(ref.policy < 0, 0, ref.policy)
    r = policy_iteration(m, PolicyIterationOptions(initial_policy=start))
    assert r.stats.iterations == 1 and r.stats.converged
    np.testing.assert_allclose(r.J, ref.J, rtol=1e-12)
    capped = policy_iteration(m, PolicyIterationOptions(max_iterations=1))
    assert capped.stats.iterations == 1
    assert capped.stats.converged == (ref.stats.iterations == 1)


def test_value_iteration_counts_on_the_paper_maze(maze):
    # J0 = inf: after k Jacobi sweeps exactly the states with J* <= k are exact, the others inf.
    # max J* = 8, so 8 sweeps reach J*, a 9th sees no change. 24 non-terminal states per sweep.
    Jstar = solve(maze).J
    r = value_iteration(maze, ValueIterationOptions(stop_at=Jstar, atol=0.0))
    assert (r.stats.iterations, r.stats.backups, r.stats.converged) == (8, 192, True)
    r = value_iteration(maze)
    assert (r.stats.iterations, r.stats.backups, r.stats.residual) == (9, 216, 0.0)
    part = value_iteration(maze, ValueIterationOptions(max_sweeps=3))
    assert not part.stats.converged and part.stats.iterations == 3
    np.testing.assert_array_equal(part.J, np.where(Jstar <= 3, Jstar, INF))
    # Gauss-Seidel never needs more sweeps than Jacobi; a random order too reaches J* exactly.
    for opts in (ValueIterationOptions(sweep="gauss_seidel", stop_at=Jstar),
                 ValueIterationOptions(sweep="gauss_seidel", order="random", seed=1, stop_at=Jstar)):
        g = value_iteration(maze, opts)
        assert g.stats.converged and g.stats.iterations <= 8 and g.stats.backups == 24 * g.stats.iterations
        np.testing.assert_array_equal(g.J, Jstar)
    # Starting at J*: zero sweeps to reach it.
    assert value_iteration(maze, ValueIterationOptions(J0=Jstar, stop_at=Jstar)).stats.backups == 0


def test_value_iteration_random_order_is_seeded():
    m = grid_maze((7, 7), slip=0.1, seed=2)
    a = value_iteration(m, ValueIterationOptions(sweep="gauss_seidel", order="random", seed=5, tol=1e-6))
    b = value_iteration(m, ValueIterationOptions(sweep="gauss_seidel", order="random", seed=5, tol=1e-6))
    assert a.stats.iterations == b.stats.iterations and np.array_equal(a.J, b.J)


def test_value_iteration_finite_start_on_stochastic_maze():
    m = grid_maze((6, 5), slip=0.3, seed=1)
    ref = solve(m)
    for J0 in (0.0, 100.0, np.inf):
        r = value_iteration(m, ValueIterationOptions(J0=J0, tol=1e-12))
        assert r.stats.converged
        np.testing.assert_allclose(r.J, ref.J, rtol=1e-9)
    assert ref.stats.residual < 1e-9 and bellman_residual(m, ref.J) < 1e-9


def test_inputs_not_mutated_and_read_only_inputs_accepted(maze):
    before = (maze.P.copy(), maze.cost.copy(), maze.terminal.copy())
    Jstar = solve(maze).J.copy()
    Jstar.flags.writeable = False
    J0 = np.full(maze.n_states, 50.0)
    J0.flags.writeable = False
    mu = np.where(solve(maze).policy < 0, 0, solve(maze).policy)
    mu.flags.writeable = False
    for meth, opt in DET_METHODS + [("value_iteration", ValueIterationOptions(J0=J0, stop_at=Jstar)),
                                    ("policy_iteration", PolicyIterationOptions(initial_policy=mu))]:
        solve(maze, meth, options=opt)
    assert (maze.P != before[0]).nnz == 0
    assert np.array_equal(maze.cost, before[1]) and np.array_equal(maze.terminal, before[2])
    assert np.all(J0 == 50.0)
    greedy_policy(maze, Jstar)
    bellman_residual(maze, Jstar)


def test_graph_view(maze):
    G = graph_view(maze)
    assert G.number_of_nodes() == 27
    assert G.nodes[0]["terminal"] is False and G.nodes[maze.state_of((2, 0, 0))]["terminal"] is True
    e = G.edges[maze.state_of((0, 0, 0)), maze.state_of((1, 0, 0))]
    assert (e["action_name"], e["probability"], e["cost"]) == ("ur", 1.0, 1.0)
    M = graph_view(maze, multigraph=True)
    assert M.number_of_edges() == maze.P.nnz
    # A wall: no edge (2,1,z) -> (3,1,z).
    assert not G.has_edge(maze.state_of((1, 0, 0)), maze.state_of((2, 0, 0)))
    s = graph_view(grid_maze((2, 2), slip=0.5), multigraph=True)
    assert sum(d["probability"] for _, _, k, d in s.out_edges(1, keys=True, data=True) if k == 0) == pytest.approx(1.0)


def test_greedy_policy_matches_solve_and_validates(maze):
    r = solve(maze)
    assert np.array_equal(greedy_policy(maze, r.J), r.policy)
    with pytest.raises(ModelError):
        greedy_policy(maze, np.zeros(3))


# ---------------------------------------------------- every method vs every other
def ssp_params(stochastic: bool):
    return st.fixed_dictionaries({
        "seed": st.integers(0, 2**31), "n_states": st.integers(2, 8), "n_actions": st.integers(1, 3),
        "n_terminal": st.integers(0, 2), "integer_costs": st.booleans(),
        "zero_cost_rate": st.sampled_from([0.0, 0.0, 0.3]), "stochastic": st.just(stochastic)})


def agree(model, results, exact_policy: bool):
    ref = results[0]
    for r in results:
        assert np.array_equal(np.isinf(r.J), np.isinf(ref.J))
        assert np.array_equal(r.hopeless, ref.hopeless)
        fin = np.isfinite(ref.J)
        np.testing.assert_allclose(r.J[fin], ref.J[fin], rtol=1e-9, atol=1e-9)
        check_optimal_policy(model, r)
        if exact_policy:
            assert np.array_equal(r.policy, ref.policy)
    assert np.array_equal(ref.hopeless, hopeless_states(model))


@settings(max_examples=25, deadline=None)
@given(ssp_params(stochastic=False))
def test_methods_agree_on_random_deterministic_ssps(params):
    m = random_ssp(**params)
    results = all_results(m, DET_METHODS)
    # Integer costs: J is exact in every method, so the tie rule picks the same actions.
    agree(m, results, exact_policy=params["integer_costs"])
    # Deterministic hopeless states are exactly those without a path to the goal.
    assert np.array_equal(results[0].hopeless, ~reaches_terminal(m))


@settings(max_examples=25, deadline=None)
@given(ssp_params(stochastic=True))
def test_methods_agree_on_random_stochastic_ssps(params):
    m = random_ssp(**params)
    agree(m, all_results(m, ALL_METHODS), exact_policy=False)


@pytest.mark.parametrize("slip", [0.0, 0.2])
def test_methods_agree_on_grid_mazes(slip):
    m = grid_maze((5, 6), slip=slip, irrelevant=(2,), seed=7)
    methods = DET_METHODS if slip == 0 else ALL_METHODS
    agree(m, all_results(m, methods), exact_policy=slip == 0)


def test_strongly_connected_components_and_policy_paths(maze):
    n, labels = strongly_connected_components(trap_model())
    # s0 -> s2? no: s2 -> s0 only. Components: {0}, {1}, {2}, {3}.
    assert n == 4 and len(set(labels.tolist())) == 4
    r = solve(maze)
    for s in range(maze.n_states):
        path = policy_path(maze, r.policy, s)
        assert maze.terminal[path[-1]] and len(path) - 1 == r.J[s]
    with pytest.raises(ModelError, match="loops"):
        policy_path(maze, np.zeros(27, int), maze.state_of((0, 0, 0)))  # ur from (1,1): (2,1), wall, stays
    with pytest.raises(ModelError, match="no action"):
        policy_path(maze, np.full(27, -1), 0)
    with pytest.raises(ModelError, match="deterministic"):
        policy_path(grid_maze((3, 3), slip=0.1), np.zeros(9, int), 0)


# ------------------------------------------------ modified policy iteration (the stochastic default)
@pytest.mark.parametrize("slip", [0.1, 0.3])
def test_mpi_is_exact_on_slip_mazes(slip):
    m = grid_maze((14, 13), slip=slip, seed=3)
    r = solve(m, "modified_policy_iteration")
    assert r.method == "modified_policy_iteration" and r.stats.converged
    assert r.stats.residual <= 1e-9 and bellman_residual(m, r.J) <= 1e-9
    # The policy's exact value (direct sparse solve) is J to machine precision, and the policy is greedy for J.
    Jmu = m.evaluate_policy(np.where(r.policy < 0, 0, r.policy))
    np.testing.assert_allclose(Jmu, r.J, rtol=1e-12)
    assert np.array_equal(greedy_policy(m, r.J), r.policy)
    np.testing.assert_allclose(r.J, policy_iteration(m).J, rtol=1e-12)


def test_mpi_csr_layout_on_uneven_rows():
    # One action with many successors, the others with one: rows too uneven for the padded layout.
    n = 40
    rng = np.random.default_rng(0)
    P = sp.lil_matrix((n * 2, n))
    for i in range(1, n):
        P[2 * i, i - 1] = 1.0
        succ = rng.choice(n, size=12, replace=False)
        for j in succ:
            P[2 * i + 1, j] = 1.0 / 12
    P[0, 0] = P[1, 0] = 1.0
    cost = np.ones((n, 2))
    cost[0] = 0.0
    m = TransitionModel.from_arrays(P.tocsr(), cost, np.arange(n) == 0)
    r = modified_policy_iteration(m)
    ref = policy_iteration(m)
    np.testing.assert_allclose(r.J, ref.J, rtol=1e-12)
    assert np.array_equal(r.policy, ref.policy)


def test_mpi_sound_bounds_bracket_the_exact_answer():
    for m in (grid_maze((9, 11), slip=0.25, seed=5), trap_model()):
        r = modified_policy_iteration(m, ModifiedPolicyIterationOptions(sound=True))
        ref = policy_iteration(m).J
        assert np.array_equal(np.isinf(r.lower), np.isinf(ref)) and np.array_equal(np.isinf(r.upper), np.isinf(ref))
        fin = np.isfinite(ref)
        assert np.all(r.lower[fin] <= ref[fin]) and np.all(ref[fin] <= r.upper[fin])
        assert np.all(r.upper[fin] - r.lower[fin] <= 1e-9 * (1 + ref[fin]))
    assert solve(grid_maze((4, 4), slip=0.2)).lower is None


def test_mpi_options_validate():
    for kw, msg in [({"eval_sweeps": -1}, "eval_sweeps"), ({"omega": 2.0}, "omega"), ({"tol": 0}, "tol"),
                    ({"max_rounds": 0}, "max_rounds"), ({"improve_rtol": -1}, "improve_rtol"),
                    ({"tie_rtol": -1}, "tie_rtol")]:
        with pytest.raises(ModelError, match=msg):
            ModifiedPolicyIterationOptions(**kw)
    with pytest.raises(ModelError, match="takes ModifiedPolicyIterationOptions"):
        solve(grid_maze((3, 3), slip=0.1), "modified_policy_iteration", options=PolicyIterationOptions())
    capped = modified_policy_iteration(grid_maze((8, 8), slip=0.2), ModifiedPolicyIterationOptions(max_rounds=1))
    assert capped.stats.iterations == 1 and not capped.stats.converged


def _work_of(model):
    """The engine's work rows of ``model`` (breadth-first order), its start policy and the start ``J``."""
    from models.solvers import _ssp_kernels as K
    from models.solvers.mpi import _prepare

    _, _, work, mu, ids, J, _ = _prepare(K, model, model.P, np.asarray(model.terminal))
    return K, work, mu, ids, J


def test_pipelined_evaluation_sweeps_equal_plain_gauss_seidel():
    # The pipelined kernel runs several sweeps one block apart; with blocks >= the band it must reproduce
    # plain Gauss-Seidel sweeps bit for bit, on ELL (fixed-width) and CSR policy rows alike.
    K, work, mu, ids, J0 = _work_of(grid_maze((40, 40), slip=0.2, seed=1))
    assert work.width == 4 and work.block < ids.size // 2
    for rows in (work.policy(mu, 0, ids.size), work.policy(mu, 0, ids.size, csr=True)):
        a, b = J0.copy(), J0.copy()
        K.policy_sweeps(*rows, a, 0, 21, 0.0, 1.0, 0, 8)
        K.policy_sweeps(*rows, b, 0, 21, 0.0, 1.0, work.block, 8)
        assert np.array_equal(a, b)
    ell, csr = J0.copy(), J0.copy()  # and the two layouts sum in the same order
    K.policy_sweeps(*work.policy(mu, 0, ids.size), ell, 0, 5, 0.0, 1.0, 0, 8)
    K.policy_sweeps(*work.policy(mu, 0, ids.size, csr=True), csr, 0, 5, 0.0, 1.0, 0, 8)
    assert np.array_equal(ell, csr)


def test_compiled_deterministic_pass_equals_the_array_pass(monkeypatch):
    import models.solvers.graph as graph

    m = grid_maze((30, 31), irrelevant=(2,), seed=2)
    ref = solve(m)
    monkeypatch.setattr(graph, "_COMPILED_MIN_STATES", 1)
    r = solve(m)
    assert np.array_equal(r.J, ref.J) and np.array_equal(r.Q, ref.Q) and np.array_equal(r.policy, ref.policy)
    z = ssp({(0, 0): {1: 1.0}, (0, 1): {2: 1.0}, (1, 0): {0: 1.0}, (1, 1): {2: 1.0}},
            {(0, 0): 0.0, (0, 1): 1.0, (1, 0): 0.0, (1, 1): 1.0}, 3, 2, [2])
    assert solve(z).policy.tolist() == [1, 1, -1]  # zero-cost ties still take the progress rule


def test_residual_proves_properness_only_when_it_must_hold():
    # A finite J whose policy residual is below the policy's smallest cost rules out a closed class that
    # avoids the goal; a trap (0 <-> 1 forever) can never pass, whatever J, and zero-cost rows prove nothing.
    from types import SimpleNamespace

    from models.solvers import _ssp_kernels as K
    from models.solvers.mpi import _proper_by_residual

    def rows(ptr, idx, dat, g):  # one work row per state: the policy's
        return SimpleNamespace(wptr=np.array(ptr, dtype=np.int64), widx=np.array(idx, dtype=np.int32),
                               wdat=np.array(dat, dtype=float), wcost=np.array(g, dtype=float))

    mu = np.arange(2, dtype=np.int64)
    trap = rows([0, 1, 2], [1, 0], [1.0, 1.0], [1.0, 1.0])
    for J in ([5.0, 5.0], [0.0, 1.0], [3.0, 2.5], [1e6, 1e6 + 0.999]):
        assert not _proper_by_residual(K, trap, mu, np.array(J))
    chain = rows([0, 0, 1], [0], [1.0], [1.0, 1.0])  # state 0 leaves to the goal, state 1 goes to 0
    assert _proper_by_residual(K, chain, mu, np.array([1.0, 2.0]))
    assert not _proper_by_residual(K, chain, mu, np.array([1.0, 3.5]))  # residual 1.5 >= min cost: no proof
    free = rows([0, 0, 1], [0], [1.0], [0.0, 1.0])
    assert not _proper_by_residual(K, free, mu, np.array([0.0, 1.0]))


@pytest.mark.parametrize("width", [3, 6, 9])
def test_modified_policy_iteration_on_wide_rows_equals_policy_iteration(width):
    # Rows of 1-4 entries run compiled copies with the row length fixed; wider rows run the written-out loops.
    # Both must give policy iteration's exact answer (SuperLU), and the ELL layout must be the one taken.
    rng = np.random.default_rng(width)
    n, m = 1500, 3
    rows = n * m
    succ = np.minimum(np.arange(n)[:, None, None] + rng.integers(-40, 3, size=(n, m, width)), n - 1).clip(0)
    w = rng.integers(1, 5, size=(n, m, width)).astype(float)
    r = np.repeat(np.arange(rows), width)
    P = sp.csr_matrix((w.ravel(), (r, succ.ravel())), shape=(rows, n))
    P.sum_duplicates()
    P = sp.csr_matrix(sp.diags(1.0 / np.asarray(P.sum(axis=1)).ravel()) @ P)
    T = np.arange(n) < 5
    P = sp.lil_matrix(P)
    for i in np.flatnonzero(T):
        for u in range(m):
            P.rows[i * m + u], P.data[i * m + u] = [int(i)], [1.0]
    cost = rng.integers(1, 5, size=(n, m)).astype(float)
    cost[T] = 0.0
    model = TransitionModel.from_arrays(sp.csr_matrix(P), cost, T)
    mpi = modified_policy_iteration(model)
    pi = policy_iteration(model)
    assert mpi.stats.converged and mpi.stats.residual <= 1e-9
    fin = np.isfinite(pi.J)
    assert np.array_equal(fin, np.isfinite(mpi.J))
    assert np.max(np.abs(mpi.J[fin] - pi.J[fin]) / (1.0 + pi.J[fin])) < 1e-10
    assert np.array_equal(mpi.policy, pi.policy)
    # the layout this test means to cover
    _, work, _, _, _ = _work_of(model)
    assert work.width > (4 if width > 4 else 0)
