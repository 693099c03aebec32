r"""Tabular Q-learning (Eq. 3) in the full and the reduced state space.

.. math::  Q(i, u) \leftarrow (1 - \gamma) Q(i, u) + \gamma [g(i, u, j) + \alpha \min_{u'} Q(j, u')]

Conventions (the paper's maze section III.B, and what it leaves open):

* ``Q = q0`` at non-terminal pairs, ``Q = 0`` at terminal states (never updated);
* epsilon-greedy: with probability ``epsilon`` a uniformly random action,
  otherwise a greedy one, uniformly at random among exact ties; both, and the
  ``min`` of the target, range over the actions enabled in the true state
  (``TransitionModel.enabled``; a disabled pair is never picked and its table
  entry is ``inf`` when the action is disabled in every state of the row);
* every episode starts in a uniformly random non-terminal state and runs to a
  terminal state or ``max_steps`` steps (then it is counted as truncated);
* after every episode the convergence criterion is evaluated:

  - ``policy``: in every non-terminal state every greedy action (every member
    of the argmin set, ties included) is an optimal action. Where ``mu*`` is
    unique (the maze) this is "the greedy action is the unique optimal action";
  - ``value``: ``max_i |min_u Q(i, u) - J*(i)| < tol`` over non-terminal states.

  Hopeless states (``J* = inf``: no policy reaches the goal) are not judged.

* the reported count is the episode after which the criterion held and never
  failed again. "Never again" is checked over a window: the run goes on until
  the criterion has held for ``hold`` consecutive episodes; failures after the
  first success are counted as ``relapses``. If ``max_episodes`` is reached
  first the count is ``-1`` (not converged).

Discount (Eq. 3's :math:`\alpha`): a model's ``discount`` (``TransitionModel.discount``,
a scalar or per-row factors ``d(i, u)``) is used unless the options give one: the target of
a step from row ``(i, u)`` is ``g + d(i, u) min Q(j, .)``. ``QLearningOptions.alpha`` is
``None`` by default (the model's discount, 1 without one). An explicit ``alpha`` on a model
without a discount is applied: the model is learned, and its reference ``J*`` solved, as
``model.with_discount(alpha)``. An explicit ``alpha`` on a model with a discount must agree
with every factor of it; a conflict is an error (``LearningError``), not an override: give
the model the discount to learn with (``model.with_discount(alpha)``), so that the learner
and the convergence reference ``J*`` use the same one.

Reduced space, the paper's two readings:

* ``derived``: the full table is learned; after every episode Eq. 6 gives the
  reduced J and policy (per block the member with the smallest ``min_u Q``) and
  the criterion is judged on them against the reduced ``J*``/``mu*``;
* ``separate``: the agent observes only the kept coordinates and learns its own
  table over them (on an exactly lumpable model, as the maze, this is an MDP).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from models.errors import LearningError, ModelError
from models.jsonable import fields_json
from models.solvers import solve
from models.transition import TransitionModel, discount_text
from planner.learning.projection import Blocks, blocks_for, eq6

__all__ = ["QLearningOptions", "CheckOutcome", "QLearningResult", "OptimalReference", "optimal_reference",
           "q_learning", "q_learning_env", "compile_problem", "CompiledProblem", "run_compiled", "learned_model"]

CRITERIA = ("policy", "value")


@dataclass(frozen=True)
class QLearningOptions:
    """Settings of a Q-learning run.

    Attributes
    ----------
    gamma : float
        Learning rate, 0 < gamma <= 1 (paper: 0.6).
    alpha : float, optional
        Discount rate, 0 < alpha <= 1 (paper: 1, no discount). Default ``None``: the model's
        discount (1 when it has none); see the module docstring for an explicit value.
    q0 : float
        Initial Q of non-terminal pairs (paper: 100).
    epsilon : float
        Exploration probability of the epsilon-greedy policy (the paper does not give it; 0.1).
    criterion : {"policy", "value"}
        Convergence criterion (see the module docstring; default ``"value"``).
    tol : float
        Tolerance of the ``value`` criterion (0.5: on integer costs, ``J`` rounds to ``J*``).

    Notes
    -----
    The defaults not fixed by the paper (epsilon 0.1, value criterion with tol 0.5,
    and the ``separate`` reading in the study) are the setting under which the
    paper's Fig. 3 statistic appears; ``examples/maze_study.py`` measures the
    others (``BENCHMARKS.md``).
    hold : int
        Consecutive episodes the criterion must hold before a run stops.
    max_episodes : int
        Cap on episodes per run.
    max_steps : int
        Cap on steps per episode (truncation).
    """

    gamma: float = 0.6
    alpha: float | None = None
    q0: float = 100.0
    epsilon: float = 0.1
    criterion: str = "value"
    tol: float = 0.5
    hold: int = 1000
    max_episodes: int = 1_000_000
    max_steps: int = 10_000

    def __post_init__(self) -> None:
        if not 0 < self.gamma <= 1:
            raise LearningError(f"learning rate gamma must lie in (0, 1], got {self.gamma}")
        if self.alpha is not None and not 0 < self.alpha <= 1:
            raise LearningError(f"discount alpha must lie in (0, 1], got {self.alpha}")
        if not 0 <= self.epsilon <= 1:
            raise LearningError(f"epsilon must lie in [0, 1], got {self.epsilon}")
        if self.criterion not in CRITERIA:
            raise LearningError(f"criterion must be one of {CRITERIA}, got {self.criterion!r}")
        if not self.tol > 0:
            raise LearningError(f"tol must be > 0, got {self.tol}")
        for name in ("hold", "max_episodes", "max_steps"):
            if int(getattr(self, name)) < 1:
                raise LearningError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not np.isfinite(self.q0):
            raise LearningError(f"q0 must be finite, got {self.q0}")


@dataclass(frozen=True, eq=False)
class OptimalReference:
    """``J*`` and the optimal-action sets of a model.

    Attributes
    ----------
    J : float array (n_states,)
    optimal : bool array (n_states, n_actions)
        ``Q*(i, u) <= J*(i) + 1e-9 (1 + |J*(i)|)``; all False at terminal states.
    policy : int array (n_states,)
        One optimal action (the solver's); -1 at terminal states.
    """

    J: np.ndarray
    optimal: np.ndarray
    policy: np.ndarray

    def to_json(self) -> dict:
        """JSON-able data (arrays as lists, non-finite numbers as strings)."""
        return fields_json(self)


def optimal_reference(model: TransitionModel) -> OptimalReference:
    """Solve ``model`` exactly (``models.solvers.solve``) and list every optimal action."""

    res = solve(model)
    J = np.asarray(res.J, dtype=float)
    Q = model.q_values(J)
    opt = (Q <= J[:, None] + 1e-9 * (1.0 + np.abs(J[:, None]))) & ~model.terminal[:, None]
    return OptimalReference(J, opt, np.asarray(res.policy, dtype=np.int64))


@dataclass(frozen=True)
class CheckOutcome:
    """Convergence of one quantity during a run.

    Attributes
    ----------
    episodes : int
        Episode after which the criterion held and never failed again (within the hold window); -1 if not.
    steps : int
        Environment steps up to and including that episode.
    relapses : int
        Times the criterion failed again after having held.
    """

    episodes: int
    steps: int
    relapses: int


@dataclass(frozen=True, eq=False)
class QLearningResult:
    """One Q-learning run.

    Attributes
    ----------
    Q : float array (n_rows, n_actions)
        Final table (rows: states, or kept-coordinate blocks for a ``separate`` agent).
    checks : dict name -> CheckOutcome
        ``"full"`` (the agent's own table) and, if asked, ``"derived"`` (Eq. 6 on it).
    episodes : int
        Episodes run.
    steps : int
        Environment steps run.
    truncated : int
        Episodes cut by ``max_steps``.
    """

    Q: np.ndarray
    checks: dict[str, CheckOutcome] = field(default_factory=dict)
    episodes: int = 0
    steps: int = 0
    truncated: int = 0

    def to_json(self) -> dict:
        """JSON-able data (arrays as lists, non-finite numbers as strings)."""
        return fields_json(self)


@dataclass(frozen=True, eq=False)
class CompiledProblem:
    """Flat arrays of one learning problem (environment, agent table, checks) for the kernels."""

    env: tuple
    n_rows: int
    obs_terminal: np.ndarray
    check_names: tuple[str, ...]
    checks: tuple
    options: QLearningOptions
    #: Eq. 3's discount of every row ``i * n_actions + u`` of the true model (:func:`learned_model`).
    alpha: np.ndarray

    def to_json(self) -> dict:
        """JSON-able data (arrays as lists, non-finite numbers as strings)."""
        return fields_json(self, skip=("env", "checks"))


def learned_model(model: TransitionModel, options: QLearningOptions) -> TransitionModel:
    """The model Q-learning learns: ``model``, or ``model.with_discount(alpha)`` for an explicit ``alpha`` on a model
    without a discount (the rule of the module docstring).

    Raises
    ------
    LearningError
        An explicit ``alpha`` that differs from a factor of the model's discount.
    """
    alpha = options.alpha
    if alpha is None or (model.discount is None and alpha == 1.0):
        return model
    if model.discount is None:
        return model.with_discount(float(alpha))
    d = model.discount_s_a[model.enabled & ~model.terminal[:, None]]
    if d.size and not np.all(d == alpha):
        k = int(np.argmax(d != alpha))
        raise LearningError(f"QLearningOptions.alpha = {alpha} conflicts with the model's discount "
                            f"{discount_text(model)} (a factor {float(d[k])!r}); leave alpha at None to use "
                            f"the model's, or learn model.with_discount({alpha})")
    return model


def _env_arrays(model: TransitionModel, start_states) -> tuple:
    P = model.P
    cdf = row_cdf(P)
    starts = np.flatnonzero(~model.terminal) if start_states is None else np.asarray(start_states, dtype=np.int64)
    if starts.size == 0:
        raise ModelError("no start states: every state is terminal")
    return (P.indptr.astype(np.int64), P.indices.astype(np.int64), cdf, np.ascontiguousarray(model.cost, dtype=float),
            np.ascontiguousarray(model.terminal, dtype=np.bool_), starts.astype(np.int64))


def row_cdf(P) -> np.ndarray:
    """Cumulative probabilities within each CSR row (aligned with ``P.data``); each row's last entry is 1."""
    cs = np.cumsum(P.data)
    before = np.r_[0.0, cs][P.indptr[:-1]]
    cdf = cs - np.repeat(before, np.diff(P.indptr))
    last = P.indptr[1:][np.diff(P.indptr) > 0] - 1
    cdf[last] = 1.0
    return cdf


def _reduced_reference(ref: OptimalReference, blocks: Blocks):
    """Eq. 6 of ``J*`` and the optimal set at each block's argmin member."""

    J_red, _, arg = eq6(ref.J, ref.policy, blocks)
    opt = np.zeros((blocks.n_blocks, ref.optimal.shape[1]), dtype=np.bool_)
    occ = arg >= 0
    opt[occ] = ref.optimal[arg[occ]]
    return J_red, opt, arg


def compile_problem(model: TransitionModel, options: QLearningOptions, *, ref: OptimalReference | None = None,
                    observe: Sequence[str] | None = None, derived: Sequence[str] | None = None,
                    start_states: Sequence[int] | None = None) -> CompiledProblem:
    """Arrays for :func:`run_compiled`.

    Parameters
    ----------
    model : TransitionModel
    options : QLearningOptions
    ref : OptimalReference, optional
        Default: :func:`optimal_reference` of ``model`` with the discount learned (:func:`learned_model`).
    observe : sequence of str, optional
        ``separate`` reading: the agent sees only these coordinates.
    derived : sequence of str, optional
        ``derived`` reading: also judge Eq. 6 on these coordinates of the (full) table.
    start_states : sequence of int, optional
    """
    if observe is not None and derived is not None:
        raise LearningError("give observe (separate reading) or derived (derived reading), not both")
    model = learned_model(model, options)
    ref = optimal_reference(model) if ref is None else ref
    env = _env_arrays(model, start_states)
    n = model.n_states
    if observe is None:
        obs_of_state = np.arange(n, dtype=np.int64)
        n_rows = n
        obs_terminal = np.ascontiguousarray(model.terminal, dtype=np.bool_)
        own_J, own_opt = ref.J, ref.optimal
        own_skip = model.terminal.copy()
    else:
        bl = blocks_for(model, observe)
        obs_of_state, n_rows = bl.block, bl.n_blocks
        term_any = np.zeros(n_rows, dtype=bool)
        term_all = np.ones(n_rows, dtype=bool)
        np.logical_or.at(term_any, bl.block, model.terminal)
        np.logical_and.at(term_all, bl.block, model.terminal)
        mixed = np.flatnonzero(term_any & ~term_all)
        if mixed.size:
            i = int(np.flatnonzero((bl.block == mixed[0]) & model.terminal)[0])
            raise ModelError(f"observing only {list(bl.keep)} merges terminal state {i} {model.state_label(i)} "
                             "with non-terminal states; the separate reading needs whole terminal blocks")
        obs_terminal = term_any
        own_J, own_opt, arg = _reduced_reference(ref, bl)
        own_skip = obs_terminal | (arg < 0)
    names = ["full"]
    sets = [(np.arange(n_rows, dtype=np.int64), np.arange(n_rows + 1, dtype=np.int64), own_J, own_opt, own_skip)]
    if derived is not None:
        bl = blocks_for(model, derived)
        J_red, opt_red, arg = _reduced_reference(ref, bl)
        any_term = np.zeros(bl.n_blocks, dtype=bool)
        np.logical_or.at(any_term, bl.block, model.terminal)
        # Blocks holding a terminal state are the reduced goal: not judged. The others hold only live states.
        live = np.flatnonzero(~model.terminal)
        members = live[np.lexsort((live, bl.block[live]))]
        counts = np.bincount(bl.block[live], minlength=bl.n_blocks)
        ptr = np.r_[0, np.cumsum(counts)].astype(np.int64)
        skip = (counts == 0) | any_term
        names.append("derived")
        sets.append((members.astype(np.int64), ptr, J_red, opt_red, skip))
    set_ptr = [0]
    members_all, ptr_all, J_all, opt_all, skip_all = [], [0], [], [], []
    for mem, ptr, J, opt, skip in sets:
        off = ptr_all[-1]
        members_all.append(mem)
        ptr_all.extend((ptr[1:] + off).tolist())
        J_all.append(np.where(np.isfinite(J), J, 0.0))
        opt_all.append(opt)
        skip_all.append(skip | ~np.isfinite(J))  # hopeless states (J* = inf) are not judged
        set_ptr.append(set_ptr[-1] + len(ptr) - 1)
    checks = (np.asarray(set_ptr, dtype=np.int64), np.asarray(ptr_all, dtype=np.int64),
              np.concatenate(members_all).astype(np.int64), np.concatenate(J_all).astype(float),
              np.ascontiguousarray(np.concatenate(opt_all), dtype=np.bool_),
              np.concatenate(skip_all).astype(np.bool_))
    alpha = np.ascontiguousarray(model.discount_s_a, dtype=float).reshape(-1)
    return CompiledProblem((*env, obs_of_state.astype(np.int64)), int(n_rows), obs_terminal.astype(np.bool_),
                           tuple(names), checks, options, alpha)


def initial_table(problem: CompiledProblem) -> np.ndarray:
    """``q0`` everywhere, 0 on terminal rows; ``inf`` where an action is disabled in every state of the row."""
    m = problem.env[3].shape[1]
    Q = np.full((problem.n_rows, m), float(problem.options.q0))
    on = np.diff(problem.env[0]).reshape(-1, m) > 0  # a disabled action's row of P is empty
    if not on.all():
        on_row = np.zeros((problem.n_rows, m), dtype=bool)
        np.logical_or.at(on_row, problem.env[6], on)
        Q[~on_row] = np.inf
    Q[problem.obs_terminal] = 0.0
    return Q


def run_compiled(problem: CompiledProblem, rng_state: int, *, engine: str = "auto") -> QLearningResult:
    """One run from a 64-bit random state; ``engine`` is ``"numba"``, ``"python"`` or ``"auto"``."""
    from planner.learning import _kernels as K  # numba: imported where a kernel is called

    o = problem.options
    Q = initial_table(problem)
    crit = K.CRIT_POLICY if o.criterion == "policy" else K.CRIT_VALUE
    sp, si, cdf, cost, term, starts, obs = problem.env
    args_env = (sp, si, cdf, cost, term, starts, obs, problem.obs_terminal, float(o.gamma), problem.alpha,
                float(o.epsilon), int(o.max_steps))
    args_chk = (crit, float(o.tol), *problem.checks, int(o.hold), int(o.max_episodes))
    if engine == "auto":
        engine = "numba" if K.HAVE_NUMBA else "python"
    if engine == "numba":
        if not K.HAVE_NUMBA:
            raise LearningError("engine 'numba' requested but numba is not installed")
        st = np.array([rng_state], dtype=np.uint64)
        out, ep, steps, trunc = K.q_run(Q, st, *args_env, *args_chk)
    elif engine == "python":
        Q, _, out, ep, steps, trunc = K.q_run_python(Q, int(rng_state), *args_env, *args_chk)
    else:
        raise LearningError(f"engine must be 'numba', 'python' or 'auto', got {engine!r}")
    checks = {name: CheckOutcome(int(out[k, 0]), int(out[k, 1]), int(out[k, 2]))
              for k, name in enumerate(problem.check_names)}
    return QLearningResult(Q, checks, int(ep), int(steps), int(trunc))


def q_learning(model: TransitionModel, options: QLearningOptions | None = None, *, seed: int | None = 0,
               observe: Sequence[str] | None = None, derived: Sequence[str] | None = None,
               start_states: Sequence[int] | None = None, engine: str = "auto") -> QLearningResult:
    """Run Q-learning on ``model`` until convergence (see the module docstring).

    Parameters
    ----------
    model : TransitionModel
    options : QLearningOptions, optional
    seed : int
        Seeds the run's random stream through ``np.random.SeedSequence(seed)``.
    observe : sequence of str, optional
        Learn in the reduced space, ``separate`` reading (the agent sees only these coordinates).
    derived : sequence of str, optional
        Also judge the ``derived`` reduced quantities (Eq. 6 on these coordinates).
    start_states : sequence of int, optional
    engine : {"auto", "numba", "python"}

    Examples
    --------
    >>> from models.maze import paper_maze
    >>> r = q_learning(paper_maze(), QLearningOptions(hold=50), seed=1, derived=("ix", "iy"))
    >>> sorted(r.checks)
    ['derived', 'full']
    """
    options = QLearningOptions() if options is None else options
    problem = compile_problem(model, options, observe=observe, derived=derived, start_states=start_states)
    return run_compiled(problem, seed_state(seed), engine=engine)


def _enabled_actions(info, n_actions: int) -> np.ndarray | None:
    """Indices of the actions an ``info["action_mask"]`` enables; ``None`` when there is no mask or all are."""
    mask = info.get("action_mask") if isinstance(info, dict) else None
    if mask is None:
        return None
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (n_actions,):
        raise LearningError(f"info['action_mask'] must have shape ({n_actions},), got {mask.shape}")
    if mask.all():
        return None
    on = np.flatnonzero(mask)
    if on.size == 0:
        raise LearningError("info['action_mask'] enables no action")
    return on


def seed_state(seed: int | np.random.SeedSequence | None) -> int:
    """64-bit kernel state from a seed (via ``np.random.SeedSequence``)."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return int(ss.generate_state(1, np.uint64)[0])


def q_learning_env(env, options: QLearningOptions | None = None, *, episodes: int, seed: int | None = 0,
                   terminal_observations: Sequence[int] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 3 against any :class:`~planner.learning.env.Environment` (a model or a live simulator).

    The same update, exploration and tie rule as the compiled kernel, in plain
    Python: one ``env.step`` per update, so it serves worlds without a model (the
    Drake SCARA step). No convergence check (``J*`` is unknown to a live world);
    run a fixed number of episodes.

    Parameters
    ----------
    env : Environment
        ``reset()`` / ``step(u)`` returning costs; ``n_observations``, ``n_actions``.
    options : QLearningOptions, optional
        ``gamma``, ``alpha``, ``q0``, ``epsilon`` are used. ``alpha=None``: the discount of the
        environment's model when it has one (a :class:`~planner.learning.env.ModelEnv`, with the rule
        of the module docstring), else 1.
    episodes : int
    seed : int
        Seeds the action choices and ``env.reset(seed=...)`` of the first episode.
    terminal_observations : sequence of int
        Observations known to be terminal beforehand (their rows start at 0); the
        others become terminal when the environment reports ``terminated`` on arrival.

    Returns
    -------
    Q : float array (n_observations, n_actions)
    steps : int array (episodes,)
        Steps of each episode.

    Notes
    -----
    An environment whose ``info`` carries an ``"action_mask"`` (as :class:`~planner.learning.env.ModelEnv`
    does) restricts the exploration, the greedy choice and the target's ``min`` to the actions it enables.
    """
    o = QLearningOptions() if options is None else options
    if int(episodes) < 1:
        raise LearningError(f"episodes must be >= 1, got {episodes}")
    world = getattr(env, "model", None)
    if isinstance(world, TransitionModel):  # a model's environment: its discount, per true state and action
        disc = learned_model(world, o).discount_s_a
        def discount(u: int) -> float:
            return float(disc[env.state, u])
    else:
        alpha = 1.0 if o.alpha is None else float(o.alpha)
        def discount(u: int) -> float:
            return alpha
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    Q = np.full((env.n_observations, env.n_actions), float(o.q0))
    term = np.zeros(env.n_observations, dtype=bool)
    term[list(terminal_observations)] = True
    Q[term] = 0.0
    steps = np.zeros(int(episodes), dtype=np.int64)
    for e in range(int(episodes)):
        obs, info = env.reset(seed=seed) if e == 0 else env.reset()
        on = _enabled_actions(info, env.n_actions)
        while True:
            if rng.random() < o.epsilon:
                u = int(rng.integers(env.n_actions)) if on is None else int(on[rng.integers(on.size)])
            else:
                row = Q[obs] if on is None else Q[obs, on]
                ties = np.flatnonzero(row == row.min())
                if on is not None:
                    ties = on[ties]
                u = int(ties[0]) if ties.size == 1 else int(ties[rng.integers(ties.size)])
            d = discount(u)
            nxt, cost, terminated, truncated, info = env.step(u)
            on = _enabled_actions(info, env.n_actions)
            if terminated and not term[nxt]:
                term[nxt] = True
                Q[nxt] = 0.0
            target = cost + (0.0 if term[nxt] else d * (Q[nxt] if on is None else Q[nxt, on]).min())
            if not term[obs]:
                Q[obs, u] = (1.0 - o.gamma) * Q[obs, u] + o.gamma * target
            steps[e] += 1
            obs = nxt
            if terminated or truncated:
                break
    return Q, steps
