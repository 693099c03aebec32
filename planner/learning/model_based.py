r"""Learning with a state-transition model (beyond the paper).

The agent counts the transitions it observes, builds the empirical model
:math:`\hat p_{ij}(u) = N_{iuj} / N_{iu}`, :math:`\hat g(i, u)` = mean observed cost,
solves it exactly with :func:`models.solvers.solve` and acts epsilon-greedily
on the solution (uniformly among the exactly optimal actions of the learned
model).

Choices the paper does not make (it has no such learner):

* **unvisited pairs are optimistic**: an action never tried in a state leads,
  in the learned model, to an extra absorbing goal at cost ``optimistic_cost``
  (default 0, a lower bound of every cost). The solution therefore steers to
  the nearest untried pair: systematic exploration, as R-max does;
* an observation is terminal once the environment has reported ``terminated``
  on arriving in it;
* **control sets**: the agent acts only among the actions the environment's
  ``info["action_mask"]`` enables (exploration and greedy choice alike); an
  action never enabled at a visited observation is disabled in the learned
  model, one enabled but untried is optimistic as above;
* **re-solving**: immediately after any transition that changes the learned
  model - a pair tried for the first time, a new successor, a new terminal
  observation, or any count of a row that has shown more than one successor
  (a stochastic row). Repeating a known deterministic transition changes
  nothing, so a fully explored deterministic model is never solved again.

* **discount**: the world's (``TransitionModel.discount``) is the learned model's:
  a scalar as it is, per-row factors per state (the full space only: an agent that
  observes only some coordinates would need one factor per observation, which a
  per-row discount does not give; that is an error).

The criteria are those of :mod:`planner.learning.qlearning`, applied to the
learned model's exact solution (``policy``: its optimal-action sets; ``value``:
its cost-to-go; for the ``derived`` reading, Eq. 6 on it), with the same hold rule.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from models.errors import LearningError
from models.jsonable import fields_json
from models.solvers import solve
from models.transition import TransitionModel
from planner.learning.env import ModelEnv
from planner.learning.qlearning import CheckOutcome, OptimalReference, QLearningOptions, compile_problem, seed_state

__all__ = ["model_chunk", "ModelLearnerOptions", "ModelLearnerResult", "model_based_learning"]


@dataclass(frozen=True)
class ModelLearnerOptions:
    """Settings of the model-based learner.

    Attributes
    ----------
    epsilon : float
        Probability of a uniformly random action.
    optimistic_cost : float
        Cost of an untried pair in the learned model (it then ends the episode).
    criterion : {"policy", "value"}
        As in :class:`~planner.learning.qlearning.QLearningOptions`, on the learned model's solution.
    tol : float
        Tolerance of the ``value`` criterion.
    hold : int
        Consecutive episodes the criterion must hold before the run stops.
    max_episodes : int
    max_steps : int
        Step cap per episode.
    """

    epsilon: float = 0.1
    optimistic_cost: float = 0.0
    criterion: str = "value"
    tol: float = 0.5
    hold: int = 1000
    max_episodes: int = 100_000
    max_steps: int = 10_000

    def __post_init__(self) -> None:
        if not 0 <= self.epsilon <= 1:
            raise LearningError(f"epsilon must lie in [0, 1], got {self.epsilon}")
        if not (np.isfinite(self.optimistic_cost) and self.optimistic_cost >= 0):
            raise LearningError(f"optimistic_cost must be finite and >= 0, got {self.optimistic_cost}")
        for name in ("hold", "max_episodes", "max_steps"):
            if int(getattr(self, name)) < 1:
                raise LearningError(f"{name} must be >= 1, got {getattr(self, name)}")


@dataclass(frozen=True, eq=False)
class ModelLearnerResult:
    """One model-based run.

    Attributes
    ----------
    J : float array (n_rows,)
        Cost-to-go of the final learned model (rows: states or kept-coordinate blocks).
    Q : float array (n_rows, n_actions)
    counts : int array (n_rows, n_actions, n_rows)
        Observed transition counts.
    checks : dict name -> CheckOutcome
    episodes, steps, solves, truncated : int
    """

    J: np.ndarray
    Q: np.ndarray
    counts: np.ndarray
    checks: dict[str, CheckOutcome] = field(default_factory=dict)
    episodes: int = 0
    steps: int = 0
    solves: int = 0
    truncated: int = 0

    def to_json(self) -> dict:
        """JSON-able data (arrays as lists, non-finite numbers as strings)."""
        return fields_json(self)


class _Learner:
    def __init__(self, n_rows: int, n_actions: int, options: ModelLearnerOptions, discount=None) -> None:
        self.n, self.m, self.o = n_rows, n_actions, options
        # the learned model has one more state (the optimistic goal), whose factors are ignored
        self.discount = np.vstack([discount, np.ones((1, n_actions))]) if isinstance(discount, np.ndarray) \
            else discount
        self.N = np.zeros((n_rows, n_actions, n_rows), dtype=np.int64)
        self.csum = np.zeros((n_rows, n_actions))
        self.term = np.zeros(n_rows, dtype=bool)
        self.allowed = np.zeros((n_rows, n_actions), dtype=bool)  # actions seen enabled at each observation
        self.solves = 0
        self.solve()

    def solve(self) -> None:
        n, m = self.n, self.m
        tot = self.N.sum(axis=2)
        # Observations never visited may take every action; visited ones only those seen enabled.
        on = np.where(self.allowed.any(axis=1)[:, None], self.allowed, True) | self.term[:, None]
        seen = (tot > 0) & ~self.term[:, None]
        unseen = (tot == 0) & ~self.term[:, None] & on
        D = np.zeros((n + 1, m, n + 1))
        D[:n, :, :n] = np.where(seen[:, :, None], self.N / np.maximum(tot, 1)[:, :, None], 0.0)
        D[:n, :, n] = unseen                                      # untried pair -> optimistic goal
        t = np.flatnonzero(self.term)
        D[t, :, t] = 1.0                                          # observed terminal: cost-free self loop
        D[n, :, n] = 1.0
        cost = np.zeros((n + 1, m))
        cost[:n] = np.where(seen, self.csum / np.maximum(tot, 1), np.where(unseen, self.o.optimistic_cost, 0.0))
        P = sp.csr_matrix(D.reshape((n + 1) * m, n + 1))
        terminal = np.r_[self.term, True]
        enabled = None if on.all() else np.vstack([on, np.ones((1, m), dtype=bool)])
        learned = TransitionModel.from_arrays(P, cost, terminal, enabled=enabled, discount=self.discount)
        res = solve(learned)
        self.solves += 1
        Q = np.asarray(res.Q, dtype=float)[:n]
        self.J = np.asarray(res.J, dtype=float)[:n]
        lo = Q.min(axis=1, keepdims=True)
        self.greedy = Q <= lo + 1e-9 * (1.0 + np.abs(lo))
        self.Q = np.where(self.greedy, lo, Q)  # exact ties among the optimal actions, for the checks

    def see(self, o: int, mask) -> np.ndarray | None:
        """Record the actions enabled at observation ``o`` (re-solving if that changes the learned model).

        Returns their indices, ``None`` if all are enabled.
        """
        mask = np.ones(self.m, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        before = self.allowed[o].copy() if self.allowed[o].any() else np.ones(self.m, dtype=bool)
        self.allowed[o] |= mask
        if not self.term[o] and not np.array_equal(before, self.allowed[o]):
            self.solve()
        return None if mask.all() else np.flatnonzero(mask)

    def act(self, o: int, rng: np.random.Generator, on: np.ndarray | None = None) -> int:
        if rng.random() < self.o.epsilon:
            return int(rng.integers(self.m)) if on is None else int(on[rng.integers(on.size)])
        if on is None:
            choices = np.flatnonzero(self.greedy[o])
        else:  # greedy among the enabled actions (an observation's states may differ in U(i))
            choices = on[self.greedy[o, on]]
            if choices.size == 0:
                q = self.Q[o, on]
                choices = on[q == q.min()]
        return int(choices[0]) if choices.size == 1 else int(choices[rng.integers(choices.size)])

    def observe(self, o: int, u: int, cost: float, oj: int, terminated: bool) -> bool:
        """Record a transition; returns whether the model must be re-solved now."""
        first = self.N[o, u].sum() == 0
        new_succ = self.N[o, u, oj] == 0
        self.N[o, u, oj] += 1
        self.csum[o, u] += cost
        new_term = terminated and not self.term[oj]
        if terminated:
            self.term[oj] = True
        stochastic = np.count_nonzero(self.N[o, u]) > 1
        return bool(first or new_term or new_succ or stochastic)


def _checks(Qsnap: np.ndarray, problem) -> list[bool]:
    from planner.learning import _kernels as K  # numba: imported where a kernel is called

    crit = K.CRIT_POLICY if problem.options.criterion == "policy" else K.CRIT_VALUE
    tol = float(problem.options.tol)
    Qt = Qsnap.tolist()
    set_ptr, blk_ptr, members, ref_J, ref_opt, blk_skip = (a.tolist() for a in problem.checks)
    return [K._py_check(Qt, Qsnap.shape[1], crit, tol, set_ptr, blk_ptr, members, ref_J, ref_opt, blk_skip, k)
            for k in range(len(set_ptr) - 1)]


def model_based_learning(model: TransitionModel, options: ModelLearnerOptions | None = None, *,
                         seed: int | None = 0, observe: Sequence[str] | None = None,
                         derived: Sequence[str] | None = None, ref: OptimalReference | None = None,
                         rng_state: int | None = None) -> ModelLearnerResult:
    """Learn ``model``'s optimal policy by counting transitions and re-solving.

    Parameters
    ----------
    model : TransitionModel
        The world (sampled through :class:`~planner.learning.env.ModelEnv`).
    options : ModelLearnerOptions, optional
    seed : int
        Seeds the run through ``np.random.SeedSequence(seed)`` (ignored if ``rng_state`` is given).
    observe : sequence of str, optional
        ``separate`` reading: the agent sees only these coordinates and models them.
    derived : sequence of str, optional
        Also judge Eq. 6 of the learned cost-to-go on these coordinates.
    ref : OptimalReference, optional
        True ``J*`` and optimal actions for the checks; default: solved.
    rng_state : int, optional
        64-bit state seeding ``np.random.default_rng`` directly (used by the study).
    """
    options = ModelLearnerOptions() if options is None else options
    qopt = QLearningOptions(epsilon=options.epsilon, criterion=options.criterion, tol=options.tol, hold=options.hold,
                            max_episodes=options.max_episodes, max_steps=options.max_steps)
    problem = compile_problem(model, qopt, ref=ref, observe=observe, derived=derived)
    env = ModelEnv(model, max_steps=options.max_steps, keep=observe)
    rng = np.random.default_rng(seed_state(seed) if rng_state is None else int(rng_state))
    env.np_random = rng
    if isinstance(model.discount, np.ndarray) and observe is not None:
        raise LearningError(f"a model with per-row discount factors cannot be learned over the observed coordinates "
                            f"{list(observe)} alone (one factor per observation is needed); learn the full space")
    agent = _Learner(env.n_observations, env.n_actions, options, model.discount)
    n_sets = len(problem.check_names)
    last_fail = [0] * n_sets
    held = [0] * n_sets
    relapses = [0] * n_sets
    conv_steps = [0] * n_sets
    steps = trunc = ep = 0
    checked_at, verdicts = -1, []
    while ep < options.max_episodes:
        o, info = env.reset()
        while True:
            on = agent.see(o, info.get("action_mask"))
            u = agent.act(o, rng, on)
            oj, cost, terminated, truncated, info = env.step(u)
            if agent.observe(o, u, cost, oj, terminated):
                agent.solve()
            steps += 1
            o = oj
            if terminated or truncated:
                trunc += int(truncated)
                break
        ep += 1
        done = True
        if agent.solves != checked_at:  # the verdicts change only when the learned model was re-solved
            verdicts, checked_at = _checks(agent.Q, problem), agent.solves
        for k, ok in enumerate(verdicts):
            if ok:
                if held[k] == 0:
                    conv_steps[k] = steps
                held[k] += 1
            else:
                if held[k] > 0:
                    relapses[k] += 1
                held[k] = 0
                last_fail[k] = ep
            done = done and held[k] >= options.hold
        if done:
            break
    checks = {name: CheckOutcome(last_fail[k] + 1 if held[k] >= options.hold else -1, conv_steps[k], relapses[k])
              for k, name in enumerate(problem.check_names)}
    return ModelLearnerResult(agent.J, agent.Q, agent.N, checks, ep, steps, agent.solves, trunc)


def model_chunk(model: TransitionModel, states: list[int], ref: OptimalReference, options: ModelLearnerOptions,
                 reduced: str, keep: tuple[str, ...]) -> list[tuple]:
    """Paired runs for the study: ``[(full (episodes, steps, relapses, truncated), reduced (...)), ...]``."""
    out = []
    for s in states:
        if reduced == "derived":
            r = model_based_learning(model, options, ref=ref, derived=keep, rng_state=s)
            f, d = r.checks["full"], r.checks["derived"]
            out.append(((f.episodes, f.steps, f.relapses, r.truncated), (d.episodes, d.steps, d.relapses, r.truncated)))
        else:
            a = model_based_learning(model, options, ref=ref, rng_state=s)
            b = model_based_learning(model, options, ref=ref, observe=keep, rng_state=s)
            rf, rr = a.checks["full"], b.checks["full"]
            out.append(((rf.episodes, rf.steps, rf.relapses, a.truncated), (rr.episodes, rr.steps, rr.relapses, b.truncated)))
    return out
