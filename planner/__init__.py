"""stmplan's planning layer.

Only the exact engine's names are imported eagerly (so that
``reduction -> planner.solvers`` never loops back into ``reduction``); the
upper floors (planning API, learning, refinement, figures) are reached
lazily through module attributes.
"""

from __future__ import annotations

import importlib

from planner.solvers import (
    GraphOptions,
    PolicyIterationOptions,
    SolveResult,
    SolveStats,
    ValueIterationOptions,
    bellman_residual,
    greedy_policy,
    policy_iteration,
    solve,
    value_iteration,
)

__all__ = ["solve", "SolveResult", "SolveStats", "GraphOptions", "PolicyIterationOptions", "ValueIterationOptions",
           "bellman_residual", "greedy_policy", "policy_iteration", "value_iteration"]

# name -> module of the upper floors, imported on first use.
_LAZY: dict[str, str] = {
    "Planner": "planner.api",
    "PlannerOptions": "planner.api",
    "Plan": "planner.api",
    "Policy": "planner.api",
    "PlanningError": "planner.api",
    "ReproduceOptions": "planner.reproduce",
    "run_reproduce": "planner.reproduce",
    "ModelEnv": "planner.learning.env",
    "as_gymnasium": "planner.learning.env",
    "QLearningOptions": "planner.learning.qlearning",
    "q_learning": "planner.learning.qlearning",
    "ModelLearnerOptions": "planner.learning.model_based",
    "model_based_learning": "planner.learning.model_based",
    "online_reduction": "planner.learning.online",
    "LearningStudyOptions": "planner.learning.study",
    "learning_study": "planner.learning.study",
    "maze_vi_study": "planner.learning.study",
}


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        solvers = importlib.import_module("planner.solvers")
        if name in getattr(solvers, "__all__", ()):
            return getattr(solvers, name)
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
