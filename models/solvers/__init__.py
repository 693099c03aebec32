"""The exact engine: graph DP, policy iteration, value iteration, properness.

Modules: ``graph`` (networkx views, shortest paths), ``pi`` (policy iteration: SuperLU, no numba,
``"auto"``'s choice up to 1e4 states), ``mpi`` (modified policy iteration on compiled sweeps,
component by component where the model mixes slowly: the default above 1e4 states),
``vi`` (value iteration), ``api`` (``solve``), ``_core`` (array kernels,
reachability, the tie rule), ``_ssp_kernels`` (numba loops, imported on first
use), ``_small`` (models of up to a few hundred states in one compiled call,
the same answers); they are named apart from the functions so that
``models.solvers.policy_iteration`` is always the function.

Every method honours a model's discount (``TransitionModel.discount``: the paper's alpha,
or per-row factors): ``Q(i, u) = cost(i, u) + d(i, u) sum_j p_ij(u) J(j)``, except
``graph``, which refuses a discounted model (``auto`` never picks it for one).

Imports only :mod:`models` (and numpy, scipy, networkx; numba lazily).

>>> from models.maze import paper_maze
>>> from models.solvers import solve
>>> solve(paper_maze()).J.reshape(3, 3, 3)[:, :, 0].tolist()
[[6.0, 5.0, 4.0], [7.0, 8.0, 3.0], [0.0, 1.0, 2.0]]
"""

from models.solvers._core import TIE_RTOL, hopeless_states, live_states, reaches_terminal
from models.solvers.api import CERTIFIES_INFINITE, METHODS, bellman_residual, greedy_policy, solve
from models.solvers.graph import (
    GRAPH_BACKENDS,
    GraphOptions,
    graph_shortest_paths,
    graph_view,
    policy_path,
    strongly_connected_components,
)
from models.solvers.mpi import ModifiedPolicyIterationOptions, modified_policy_iteration
from models.solvers.pi import PolicyIterationOptions, policy_iteration
from models.solvers.result import SolveResult, SolveStats
from models.solvers.vi import VI_ORDERS, VI_SWEEPS, ValueIterationOptions, value_iteration

__all__ = [
    "CERTIFIES_INFINITE",
    "GRAPH_BACKENDS",
    "METHODS",
    "TIE_RTOL",
    "VI_ORDERS",
    "VI_SWEEPS",
    "GraphOptions",
    "ModifiedPolicyIterationOptions",
    "PolicyIterationOptions",
    "SolveResult",
    "SolveStats",
    "ValueIterationOptions",
    "bellman_residual",
    "graph_shortest_paths",
    "graph_view",
    "greedy_policy",
    "hopeless_states",
    "live_states",
    "modified_policy_iteration",
    "policy_iteration",
    "policy_path",
    "reaches_terminal",
    "solve",
    "strongly_connected_components",
    "value_iteration",
]
