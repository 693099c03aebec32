r"""The online reduction of section III.E: find the low-dimensional space while learning.

After every Q-learning episode the current estimate ``J = min_u Q`` and greedy
policy ``mu`` (first minimising action: a deterministic tie rule keeps the
candidates from flickering) give, by Eq. 6, a candidate ``(J_S, mu_S)`` for
every non-empty subset ``S`` of the coordinates (the full set included).

* A candidate **converges** when ``mu_S`` has not changed and ``J_S`` has moved
  by less than ``tol`` (max norm, per episode) for ``window`` consecutive
  episodes; the algorithm knows it then (``declared_at``); ``stable_since`` is
  the first episode of that stable stretch.
* At that moment it is **verified** (step 2 of III.E): the lifted policy
  ``mu(i) = mu_S(block(i))`` is evaluated exactly on the full model.
  ``proper`` - it reaches the goal from every state ("feasible"); ``optimal`` -
  its cost-to-go equals ``J*`` (when ``J*`` is given).
* A candidate that is proper but not optimal when first declared is watched
  further: each later stable stretch of ``window`` episodes is verified again,
  and ``optimal_at`` is the first declaration that verifies as optimal. An
  improper candidate is not watched further. The run stops when no candidate is
  watched any more, or after ``max_episodes``.

On the maze the candidates over ``(ix, iy)`` and ``(ix, iy, iz)`` verify; every
subset without ``ix`` or ``iy`` gives an improper policy, as the paper says.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from models.errors import LearningError
from models.jsonable import fields_json
from models.transition import TransitionModel
from planner.learning.projection import all_subsets, blocks_for, eq6
from planner.learning.qlearning import (
    OptimalReference,
    QLearningOptions,
    compile_problem,
    initial_table,
    learned_model,
    optimal_reference,
    seed_state,
)

__all__ = ["OnlineOptions", "Candidate", "OnlineResult", "online_reduction"]


@dataclass(frozen=True)
class OnlineOptions:
    """Settings of the online reduction.

    Attributes
    ----------
    q : QLearningOptions
        The learner (its ``criterion``/``tol``/``hold`` are not used here).
    window : int
        Consecutive stable episodes that declare a candidate converged.
    tol : float
        Largest per-episode change of ``J_S`` (max norm over occupied blocks) counted as stable.
    max_episodes : int
        Stop after this many episodes even if some candidate has not converged.
    """

    q: QLearningOptions = field(default_factory=QLearningOptions)
    window: int = 200
    tol: float = 1e-3
    max_episodes: int = 200_000

    def __post_init__(self) -> None:
        if int(self.window) < 1 or int(self.max_episodes) < 1:
            raise LearningError(f"window and max_episodes must be >= 1, got {self.window}, {self.max_episodes}")
        if not self.tol > 0:
            raise LearningError(f"tol must be > 0, got {self.tol}")


@dataclass(frozen=True, eq=False)
class Candidate:
    """One coordinate subset's candidate.

    Attributes
    ----------
    keep : tuple of str
    n_blocks : int
        Reduced states (occupied blocks).
    stable_since, declared_at : int
        Episodes of the first declaration (see the module docstring); -1 if it never converged.
    proper, optimal : bool
        Verification of the lifted policy at ``declared_at`` (False if never declared).
    optimal_at : int
        First declaration whose lifted policy is optimal; -1 if none.
    J, policy : arrays over the kept sub-grid
        The candidate when declared (or at the end).
    """

    keep: tuple[str, ...]
    n_blocks: int
    stable_since: int
    declared_at: int
    proper: bool
    optimal: bool
    J: np.ndarray
    policy: np.ndarray
    optimal_at: int = -1


@dataclass(frozen=True, eq=False)
class OnlineResult:
    """All candidates of one run (full set first) and the episodes run."""

    candidates: list[Candidate]
    episodes: int
    steps: int

    def reducible(self) -> list[tuple[str, ...]]:
        """Kept sets whose candidate verified as optimal, smallest first."""
        return sorted((c.keep for c in self.candidates if c.optimal), key=len)

    def to_json(self) -> dict:
        """JSON-able data (arrays as lists, non-finite numbers as strings)."""
        return fields_json(self)


def online_reduction(model: TransitionModel, options: OnlineOptions | None = None, *, seed: int | None = 0,
                     J_star: np.ndarray | None = None, engine: str = "auto") -> OnlineResult:
    """Q-learning on ``model`` with Eq. 6 candidates for every coordinate subset after every episode.

    Parameters
    ----------
    model : TransitionModel
    options : OnlineOptions, optional
    seed : int
    J_star : float array (n_states,), optional
        Optimal cost-to-go for the ``optimal`` verdict; default: solved from ``model``.
    engine : {"auto", "numba", "python"}
    """
    from planner.learning import _kernels as K  # numba: imported where a kernel is called

    options = OnlineOptions() if options is None else options
    if J_star is None:
        ref = optimal_reference(learned_model(model, options.q))
    else:
        J_star = np.asarray(J_star, dtype=float)
        ref = OptimalReference(J_star, np.zeros((model.n_states, model.n_actions), dtype=bool),
                               np.full(model.n_states, -1, dtype=np.int64))
    J_star = ref.J
    problem = compile_problem(model, options.q, ref=ref)
    Q = initial_table(problem)
    o = options.q
    sp_, si, cdf, cost, term, starts, obs = problem.env
    env_args = (sp_, si, cdf, cost, term, starts, obs, problem.obs_terminal, float(o.gamma), problem.alpha,
                float(o.epsilon), int(o.max_steps))
    use_numba = (engine == "numba") or (engine == "auto" and K.HAVE_NUMBA)
    st = np.array([seed_state(seed)], dtype=np.uint64)
    py_state = int(st[0])
    subsets = all_subsets(model.coordinate_names)
    blocks = [blocks_for(model, s) for s in subsets]
    prev = [None] * len(subsets)
    stable = [0] * len(subsets)
    since = [-1] * len(subsets)
    declared: list[Candidate | None] = [None] * len(subsets)
    optimal_at = [-1] * len(subsets)
    watching = [True] * len(subsets)
    steps = 0
    ep = 0
    while ep < options.max_episodes and any(watching):
        if use_numba:
            s, _ = K.q_episodes(Q, st, *env_args, 1)
        else:
            Q, py_state, s, _ = K.q_episodes_python(Q, py_state, *env_args, 1)
        ep += 1
        steps += int(s)
        J = Q.min(axis=1)
        mu = np.where(model.terminal, -1, Q.argmin(axis=1))
        for k, bl in enumerate(blocks):
            if not watching[k]:
                continue
            Jk, muk, _ = eq6(J, mu, bl)
            occ = bl.occupied
            if prev[k] is not None and np.array_equal(muk, prev[k][1]) and \
                    np.max(np.abs(Jk[occ] - prev[k][0][occ])) < options.tol:
                stable[k] += 1
            else:
                stable[k] = 0
                since[k] = ep
            prev[k] = (Jk, muk)
            if stable[k] >= options.window:
                c = _verify(model, subsets[k], bl, Jk, muk, since[k], ep, J_star)
                if declared[k] is None:
                    declared[k] = c
                if c.optimal:
                    optimal_at[k] = ep
                watching[k] = c.proper and not c.optimal
                stable[k] = 0
                since[k] = ep
    out = []
    for k, bl in enumerate(blocks):
        if declared[k] is None:
            Jk, muk = prev[k] if prev[k] is not None else (np.full(bl.n_blocks, np.inf), np.full(bl.n_blocks, -1))
            out.append(Candidate(subsets[k], int(bl.occupied.size), -1, -1, False, False, Jk, muk))
        else:
            out.append(replace(declared[k], optimal_at=optimal_at[k]))
    return OnlineResult(out, ep, steps)


def _verify(model, keep, bl, Jk, muk, since, ep, J_star) -> Candidate:
    lifted = np.where(model.terminal, 0, muk[bl.block])
    lifted = np.where(lifted < 0, 0, lifted).astype(np.int64)
    J_lift = model.evaluate_policy(lifted)
    proper = bool(np.all(np.isfinite(J_lift)))
    optimal = proper and bool(np.allclose(J_lift, J_star, rtol=1e-9, atol=1e-9))
    return Candidate(tuple(keep), int(bl.occupied.size), int(since), int(ep), proper, optimal,
                     Jk.reshape(bl.shape) if bl.shape else Jk, muk.reshape(bl.shape) if bl.shape else muk)
