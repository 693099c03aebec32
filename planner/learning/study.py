"""The acceleration study of section III.F: paired learning runs, full against reduced space.

Run ``r`` of a study with seed ``S`` uses the ``r``-th child of
``np.random.SeedSequence(S).spawn(runs)``: results do not depend on how many
worker processes share the runs. In the ``separate`` reading the full-space and
the reduced-space agents of a pair start from the same random state.

Example
-------
>>> res = learning_study(LearningStudyOptions(runs=4, seed=0, q=QLearningOptions(hold=50)))
>>> len(res.episodes_full), len(res.episodes_reduced)
(4, 4)
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from models.errors import LearningError
from models.maze import paper_maze
from models.solvers import ValueIterationOptions, value_iteration
from models.transition import TransitionModel
from planner.learning.model_based import ModelLearnerOptions, model_chunk
from planner.learning.qlearning import (
    CompiledProblem,
    OptimalReference,
    QLearningOptions,
    compile_problem,
    optimal_reference,
    run_compiled,
)
from reduction import reduce_model

__all__ = ["LearningStudyOptions", "LearningStudyResult", "learning_study", "ratio_stats", "run_states", "vi_backups_to", "maze_vi_study",
           "READINGS", "LEARNERS"]

READINGS = ("derived", "separate")
LEARNERS = ("q", "model")


@dataclass(frozen=True)
class LearningStudyOptions:
    """Settings of a paired study.

    Attributes
    ----------
    runs : int
        Paired runs.
    seed : int
        Root seed (``np.random.SeedSequence(seed).spawn(runs)``).
    reduced : {"derived", "separate"}
        Reading of "learning in the reduced space".
    learner : {"q", "model"}
        Q-learning (Eq. 3) or the model-based learner.
    keep : tuple of str
        Coordinates of the reduced space (maze: ``("ix", "iy")``).
    q : QLearningOptions
        Learning settings (epsilon, criterion, tol, hold, caps; also used by the model learner).
    workers : int or None
        Worker processes; ``None``: ``min(os.cpu_count(), runs)``; 1 runs in this process.
    engine : {"auto", "numba", "python"}
        Q-learning kernel.
    """

    runs: int = 200
    seed: int = 0
    reduced: str = "separate"
    learner: str = "q"
    keep: tuple[str, ...] = ("ix", "iy")
    q: QLearningOptions = field(default_factory=QLearningOptions)
    workers: int | None = None
    engine: str = "auto"

    def __post_init__(self) -> None:
        if int(self.runs) < 1:
            raise LearningError(f"runs must be >= 1, got {self.runs}")
        if self.reduced not in READINGS:
            raise LearningError(f"reduced must be one of {READINGS}, got {self.reduced!r}")
        if self.learner not in LEARNERS:
            raise LearningError(f"learner must be one of {LEARNERS}, got {self.learner!r}")
        if self.workers is not None and int(self.workers) < 1:
            raise LearningError(f"workers must be >= 1, got {self.workers}")


@dataclass(frozen=True)
class LearningStudyResult:
    """Per-run counts and ratio statistics of a study.

    Attributes
    ----------
    episodes_full, episodes_reduced : list of int
        Episodes to convergence per run (-1: not converged within ``max_episodes``).
    steps_full, steps_reduced : list of int
        Environment steps up to those episodes.
    relapses_full, relapses_reduced : list of int
        Failures of the criterion after it had first held.
    ratio : dict
        ``min``, ``median``, ``mean``, ``max`` of ``episodes_full / episodes_reduced`` over the
        runs where both converged, and ``n`` (how many).
    settings : dict
        Every setting (JSON-ready).
    seconds : float
        Wall time of the runs (excludes solving for ``J*``).
    truncated : dict
        Episodes cut by ``max_steps`` over all runs, ``full`` and ``reduced`` (the same run's count in the
        ``derived`` reading).
    """

    episodes_full: list[int]
    episodes_reduced: list[int]
    steps_full: list[int]
    steps_reduced: list[int]
    relapses_full: list[int]
    relapses_reduced: list[int]
    ratio: dict[str, float]
    settings: dict[str, Any]
    seconds: float
    truncated: dict[str, int] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """Plain dict for ``json.dumps``."""
        return asdict(self)


def ratio_stats(full: Sequence[int], reduced: Sequence[int]) -> dict[str, float]:
    """``min/median/mean/max`` of ``full / reduced`` over pairs where both converged (count ``n``)."""
    f = np.asarray(full, dtype=float)
    r = np.asarray(reduced, dtype=float)
    ok = (f > 0) & (r > 0)
    if not ok.any():
        return {"n": 0, "min": float("nan"), "median": float("nan"), "mean": float("nan"), "max": float("nan")}
    q = f[ok] / r[ok]
    return {"n": int(ok.sum()), "min": float(q.min()), "median": float(np.median(q)), "mean": float(q.mean()),
            "max": float(q.max())}


def run_states(seed: int, runs: int) -> list[int]:
    """The per-run 64-bit kernel states: ``SeedSequence(seed).spawn(runs)``, one ``uint64`` each."""
    return [int(c.generate_state(1, np.uint64)[0]) for c in np.random.SeedSequence(seed).spawn(runs)]


def _q_chunk(problems: tuple[CompiledProblem, ...], states: list[int], engine: str) -> list[list[tuple]]:
    out = []
    for s in states:
        row = []
        for p in problems:
            r = run_compiled(p, s, engine=engine)
            row.append(tuple((c.episodes, c.steps, c.relapses, r.truncated) for c in r.checks.values()))
        out.append(row)
    return out


def _map_runs(fn, payload: tuple, states: list[int], workers: int, executor: Executor | None = None) -> list:
    """Apply ``fn(payload[0], chunk, *payload[1:])`` over contiguous chunks of ``states``; concatenate in order."""
    if executor is None and (workers <= 1 or len(states) <= 1):
        return fn(*payload[:1], states, *payload[1:])
    chunks = [c.tolist() for c in np.array_split(np.asarray(states, dtype=np.uint64), max(workers, 1)) if c.size]

    def collect(ex: Executor) -> list:
        futs = [ex.submit(fn, *payload[:1], [int(x) for x in c], *payload[1:]) for c in chunks]
        out = []
        for f in futs:
            out.extend(f.result())
        return out

    if executor is not None:
        return collect(executor)
    with ProcessPoolExecutor(max_workers=workers) as ex:
        return collect(ex)


def learning_study(options: LearningStudyOptions | None = None, model: TransitionModel | None = None, *,
                   ref: OptimalReference | None = None, executor: Executor | None = None) -> LearningStudyResult:
    """Run ``options.runs`` paired runs (full against reduced space).

    Parameters
    ----------
    options : LearningStudyOptions, optional
    model : TransitionModel, optional
        Default: the paper's maze.
    ref : OptimalReference, optional
        ``J*`` and optimal actions; default: solved from ``model``.
    executor : concurrent.futures.Executor, optional
        Runs the chunks (one per worker) instead of a fresh process pool; reuse one across studies.
    """
    options = LearningStudyOptions() if options is None else options
    if model is None:
        model = paper_maze()
    ref = optimal_reference(model) if ref is None else ref
    states = run_states(options.seed, int(options.runs))
    workers = int(options.workers) if options.workers is not None else min(os.cpu_count() or 1, int(options.runs))
    t0 = time.perf_counter()
    if options.learner == "q":
        if options.reduced == "derived":
            problems = (compile_problem(model, options.q, ref=ref, derived=options.keep),)
        else:
            problems = (compile_problem(model, options.q, ref=ref),
                        compile_problem(model, options.q, ref=ref, observe=options.keep))
        rows = _map_runs(_q_chunk, (problems, options.engine), states, workers, executor)
        if options.reduced == "derived":
            full = [r[0][0] for r in rows]
            red = [r[0][1] for r in rows]
        else:
            full = [r[0][0] for r in rows]
            red = [r[1][0] for r in rows]
    else:
        mopt = ModelLearnerOptions(epsilon=options.q.epsilon, criterion=options.q.criterion, tol=options.q.tol,
                                   hold=options.q.hold, max_episodes=options.q.max_episodes,
                                   max_steps=options.q.max_steps)
        rows = _map_runs(model_chunk, (model, ref, mopt, options.reduced, tuple(options.keep)), states, workers,
                        executor)
        full = [r[0] for r in rows]
        red = [r[1] for r in rows]
    seconds = time.perf_counter() - t0
    ef, sf, rf, tf = (list(map(int, x)) for x in zip(*full))
    er, sr, rr, tr = (list(map(int, x)) for x in zip(*red))
    settings = {"runs": int(options.runs), "seed": int(options.seed), "reduced": options.reduced,
                "learner": options.learner, "keep": list(options.keep), "workers": workers, "engine": options.engine,
                **asdict(options.q)}
    return LearningStudyResult(ef, er, sf, sr, rf, rr, ratio_stats(ef, er), settings, seconds,
                               {"full": sum(tf), "reduced": sum(tr)})


# ------------------------------------------------------------ value iteration
def vi_backups_to(model: TransitionModel, J_star: np.ndarray, *, sweep: str, J0: float = 100.0,
                  rng: np.random.Generator | None = None, max_sweeps: int = 100_000) -> int:
    """Single-state Bellman backups (Eq. 2) until ``J`` equals ``J_star`` on every non-terminal state.

    Parameters
    ----------
    sweep : {"jacobi", "gauss_seidel", "gauss_seidel_random"}
        Synchronous sweeps (counted whole), in-place sweeps in state order, or in-place sweeps in a fresh
        random order each sweep (``rng``). In-place sweeps are counted up to the backup that completes ``J*``.
    J0 : float
        Initial cost-to-go of non-terminal states (the paper's ``J0 = 100``).
    """
    live = np.flatnonzero(~model.terminal)
    J = np.where(model.terminal, 0.0, float(J0))
    P, c, m = model.P, model.cost, model.n_actions
    wrong = int(np.count_nonzero(J[live] != J_star[live]))
    backups = 0
    for _ in range(max_sweeps):
        if wrong == 0:
            return backups
        if sweep == "jacobi":
            J = np.where(model.terminal, 0.0, (c + (P @ J).reshape(-1, m)).min(axis=1))
            backups += live.size
            wrong = int(np.count_nonzero(J[live] != J_star[live]))
            continue
        order = live if sweep == "gauss_seidel" else rng.permutation(live)
        for i in order:
            row = P[i * m:(i + 1) * m]
            new = float((c[i] + row @ J).min())
            was, J[i] = J[i] != J_star[i], new
            backups += 1
            wrong += int(new != J_star[i]) - int(was)
            if wrong == 0:
                return backups
    raise LearningError(f"value iteration did not reach J* within {max_sweeps} sweeps ({sweep})")


def _solver_backups(model: TransitionModel, J_star: np.ndarray, sweep: str, order: str, seed: int,
                    J0: float) -> tuple[int, int]:
    """(sweeps, backups) of ``models.solvers.value_iteration`` stopped at ``J*``."""

    r = value_iteration(model, ValueIterationOptions(sweep=sweep, order=order, seed=seed, J0=J0, stop_at=J_star))
    if not r.stats.converged:
        raise LearningError(f"value iteration did not reach J* ({sweep}, {order})")
    return int(r.stats.iterations), int(r.stats.backups)


def maze_vi_study(*, seed: int = 0, orders: int = 20, J0: float = 100.0, keep: Sequence[str] = ("ix", "iy"),
                  model: TransitionModel | None = None) -> dict[str, Any]:
    """Backups to ``J*`` in the full and the reduced maze (section III.F's "N = 3 times as long").

    Two counts per row: ``models.solvers.value_iteration`` with ``stop_at=J*`` counts whole sweeps
    (``sweeps_*``, ``backups_*`` = sweeps x live states, ``ratio``); :func:`vi_backups_to` counts
    in-place (Gauss-Seidel) sweeps up to the single backup that completes ``J*`` (``exact_*``,
    ``ratio_exact``; equal to the whole-sweep count for Jacobi). The reduced model is
    ``reduction.reduce_model(model, keep=keep)``.

    Returns
    -------
    dict
        JSON-ready: ``n_full``, ``n_reduced`` (live non-terminal states), ``J0``, ``keep`` and ``rows``
        (one per ``sweep``: ``jacobi``, ``gauss_seidel``, ``gauss_seidel_random``; the random row holds
        means over ``orders`` random-order runs seeded from ``np.random.SeedSequence(seed)``).
    """
    if model is None:
        model = paper_maze()

    red = reduce_model(model, keep=tuple(keep)).model
    Jf = optimal_reference(model).J
    Jr = optimal_reference(red).J
    rows = []
    for sweep in ("jacobi", "gauss_seidel"):
        sf, bf = _solver_backups(model, Jf, sweep, "fixed", 0, J0)
        sr, br = _solver_backups(red, Jr, sweep, "fixed", 0, J0)
        ef = vi_backups_to(model, Jf, sweep=sweep, J0=J0)
        er = vi_backups_to(red, Jr, sweep=sweep, J0=J0)
        rows.append({"sweep": sweep, "sweeps_full": sf, "sweeps_reduced": sr, "backups_full": bf,
                     "backups_reduced": br, "ratio": bf / br, "exact_full": ef, "exact_reduced": er,
                     "ratio_exact": ef / er})
    kids = np.random.SeedSequence(seed).spawn(2 * orders + 2)
    seeds = [int(k.generate_state(1)[0]) for k in kids[:2 * orders]]
    full = [_solver_backups(model, Jf, "gauss_seidel", "random", seeds[k], J0) for k in range(orders)]
    redu = [_solver_backups(red, Jr, "gauss_seidel", "random", seeds[orders + k], J0) for k in range(orders)]
    rf, rr = np.random.default_rng(kids[-2]), np.random.default_rng(kids[-1])
    ef = [vi_backups_to(model, Jf, sweep="gauss_seidel_random", J0=J0, rng=rf) for _ in range(orders)]
    er = [vi_backups_to(red, Jr, sweep="gauss_seidel_random", J0=J0, rng=rr) for _ in range(orders)]
    bf = float(np.mean([b for _, b in full]))
    br = float(np.mean([b for _, b in redu]))
    rows.append({"sweep": "gauss_seidel_random", "sweeps_full": float(np.mean([s for s, _ in full])),
                 "sweeps_reduced": float(np.mean([s for s, _ in redu])), "backups_full": bf, "backups_reduced": br,
                 "ratio": bf / br, "exact_full": float(np.mean(ef)), "exact_reduced": float(np.mean(er)),
                 "ratio_exact": float(np.mean(ef) / np.mean(er)), "orders": orders, "seed": seed})
    return {"n_full": int((~model.terminal).sum()), "n_reduced": int((~red.terminal).sum()), "J0": J0,
            "keep": list(keep), "rows": rows}
