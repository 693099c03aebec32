r"""Q-learning in the 9-D and the 4-D space of the extracted SCARA model (paper section IV.C).

The paper learns :math:`Q_9` over ``(x, y, alpha, xdot, ydot, alphadot, fx, fy, nz)``
and :math:`Q_{4-1}` over ``(x, y, fx, fy)`` with :math:`Q_0 = 20`, learning rate
:math:`\gamma = 0.9` and no discount (:math:`\alpha = 1`), and reports that the
9-D space takes about 30 or more times as long. The extracted model's velocities
and ``nz`` are single-valued coordinates, so the 9-D table differs from the 4-D
one by the 7 levels of ``alpha`` (and the extra states they create).

This module reuses :func:`planner.learning.study.learning_study` (paired runs,
seeded per run, parallel over runs) with the SCARA defaults; every setting the
paper leaves open (epsilon, the convergence criterion, the reading of "learning
in the reduced space", the caps) is an option.

Example
-------
>>> from planner.paper.scara_study import ScaraStudyOptions
>>> ScaraStudyOptions().keep
('x', 'y', 'fx', 'fy')
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from models.errors import ModelError
from models.scara.config import ScaraConfig, with_alpha_levels
from models.scara.extract import cached_model
from models.transition import TransitionModel
from planner.learning.qlearning import QLearningOptions
from planner.learning.study import LearningStudyOptions, learning_study
from reduction import search

__all__ = ["ScaraStudyOptions", "ScaraStudyResult", "scara_study", "ScaraNStudyOptions", "ScaraNStudyResult",
           "scara_n_study"]


@dataclass(frozen=True)
class ScaraStudyOptions:
    """Settings of the SCARA learning study.

    Attributes
    ----------
    runs : int
        Paired runs (default 20: finishes in seconds on 2 cores).
    seed : int
        Root seed (run ``r`` uses the ``r``-th child of ``SeedSequence(seed)``).
    gamma : float
        Learning rate (paper: 0.9).
    alpha : float
        Discount rate (paper: 1, no discount).
    q0 : float
        Initial Q of non-terminal pairs (paper: 20).
    epsilon : float
        Exploration probability (not given by the paper; default 0.1).
    criterion : {"policy", "value"}
        Convergence criterion (default ``"value"`` with ``tol`` 0.5, the maze study's default, so that
        both studies judge convergence "by the same convergence criteria").
    tol : float
        Tolerance of the ``value`` criterion (default 0.5).
    reduced : {"derived", "separate"}
        ``separate`` (default): the 4-D agent observes only the kept coordinates and learns
        its own table; ``derived``: Eq. 6 on the 9-D table after every episode.
    keep : tuple of str
        The reduced space (default ``("x", "y", "fx", "fy")``).
    hold : int
        Consecutive episodes the criterion must hold (default 200).
    max_episodes : int
        Cap on episodes per run (default 500_000, about twice what the 9-D learner needs at epsilon 0.1); a run that hits it counts as not converged.
    max_steps : int
        Cap on steps per episode (default 1000).
    workers : int or None
        Worker processes (``None``: one per core).
    """

    runs: int = 20
    seed: int = 0
    gamma: float = 0.9
    alpha: float = 1.0
    q0: float = 20.0
    epsilon: float = 0.1
    criterion: str = "value"
    tol: float = 0.5
    reduced: str = "separate"
    keep: tuple[str, ...] = ("x", "y", "fx", "fy")
    hold: int = 200
    max_episodes: int = 500_000
    max_steps: int = 1000
    workers: int | None = None


@dataclass(frozen=True)
class ScaraStudyResult:
    """Outcome of :func:`scara_study`.

    Attributes
    ----------
    episodes_full, episodes_reduced : list of int
        Episodes to convergence per run (9-D, 4-D); -1 where a run did not converge.
    ratio : dict
        ``n``, ``min``, ``median``, ``mean``, ``max`` of the per-run ratio 9-D / 4-D.
    n_states_full, n_states_reduced : int
        States of the 9-D model and occupied cells of the 4-D space.
    settings : dict
    seconds : float
    study : object
        The underlying :class:`planner.learning.study.LearningStudyResult`.
    """

    episodes_full: list[int]
    episodes_reduced: list[int]
    ratio: dict[str, float]
    n_states_full: int
    n_states_reduced: int
    settings: dict[str, Any]
    seconds: float
    study: Any

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (without the underlying study object)."""
        return {"episodes_full": list(self.episodes_full), "episodes_reduced": list(self.episodes_reduced),
                "ratio": dict(self.ratio), "n_states_full": self.n_states_full,
                "n_states_reduced": self.n_states_reduced, "settings": dict(self.settings), "seconds": self.seconds}


def scara_study(model: TransitionModel, options: ScaraStudyOptions | None = None) -> ScaraStudyResult:
    """Paired Q-learning runs in the full (9-D) and reduced (4-D) space of ``model``.

    Parameters
    ----------
    model : TransitionModel
        The extracted SCARA model (any model with the ``keep`` coordinates works).
    options : ScaraStudyOptions, optional
    """

    o = options or ScaraStudyOptions()
    for name in o.keep:
        model.grid.axis(name)
    q = QLearningOptions(gamma=o.gamma, alpha=o.alpha, q0=o.q0, epsilon=o.epsilon, criterion=o.criterion,
                         tol=o.tol, hold=o.hold, max_episodes=o.max_episodes, max_steps=o.max_steps)
    lo = LearningStudyOptions(runs=o.runs, seed=o.seed, reduced=o.reduced, learner="q", keep=tuple(o.keep), q=q,
                              workers=o.workers)
    res = learning_study(lo, model)
    axes = [model.grid.axis(k) for k in o.keep]
    n_red = len({tuple(r) for r in model.state_index[:, axes].tolist()})
    settings = {**asdict(o), "keep": list(o.keep), "n_states_full": model.n_states, "n_states_reduced": n_red}
    return ScaraStudyResult(list(res.episodes_full), list(res.episodes_reduced), dict(res.ratio), model.n_states,
                            n_red, settings, float(res.seconds), res)


@dataclass(frozen=True)
class ScaraNStudyOptions:
    """Settings of :func:`scara_n_study`: the 9-D / 4-D ratio against the state ratio ``N``.

    Attributes
    ----------
    levels : tuple of int
        Alpha level counts (each one K = 1 model, alpha centred on the nominal 90 deg, 10 deg steps).
    study : ScaraStudyOptions
        The paired Q-learning study run at every level count, once per reduced reading
        (``reduced`` is overridden by ``readings``).
    readings : tuple of str
        Reduced readings run (default both, ``("separate", "derived")``).
    cache_dir : str or None
        Extraction cache (:func:`models.scara.extract.cached_model`; ``None``: its default).
    workers : int or None
        Extraction worker processes.
    """

    levels: tuple[int, ...] = (3, 5, 7, 9, 13)
    study: ScaraStudyOptions = ScaraStudyOptions()
    readings: tuple[str, ...] = ("separate", "derived")
    cache_dir: str | None = None
    workers: int | None = None

    def __post_init__(self) -> None:
        if not self.levels:
            raise ModelError("levels must name at least one alpha level count")
        for n in self.levels:
            if isinstance(n, bool) or int(n) != n or n < 1:
                raise ModelError(f"alpha level counts must be positive integers, got {n!r}")
        if len(set(self.levels)) != len(self.levels):
            raise ModelError(f"levels repeats a count: {list(self.levels)}")
        bad = [r for r in self.readings if r not in ("separate", "derived")]
        if not self.readings or bad:
            raise ModelError(f"readings must be 'separate' and/or 'derived', got {list(self.readings)}")


@dataclass(frozen=True)
class ScaraNStudyResult:
    """Outcome of :func:`scara_n_study`: one row per level count.

    Attributes
    ----------
    rows : list of dict
        ``levels``, ``n_full``, ``n_reduced``, ``state_ratio`` (``n_full / n_reduced``), ``reduction``
        (the kept coordinates ``stmplan reduce`` finds, verified or not), ``cache``, and ``ratio``:
        per reduced reading the 9-D / 4-D episode-ratio statistics (``min``, ``median``, ``mean``,
        ``max``, ``n``) with the episodes per run.
    settings : dict
    seconds : float
    """

    rows: list[dict[str, Any]]
    settings: dict[str, Any]
    seconds: float

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"rows": [dict(r) for r in self.rows], "settings": dict(self.settings), "seconds": self.seconds}

    def crossing(self, reading: str = "separate", mark: float = 30.0) -> dict[str, Any]:
        """Where the median ratio first reaches ``mark`` (the paper's "about 30"), or that it does not."""
        pts = [(r["state_ratio"], r["ratio"][reading]["median"]) for r in self.rows
               if r["ratio"].get(reading, {}).get("n", 0)]
        for n_ratio, med in sorted(pts):
            if med >= mark:
                return {"reading": reading, "mark": mark, "crosses": True, "state_ratio": n_ratio, "median": med}
        return {"reading": reading, "mark": mark, "crosses": False,
                "largest_median": max((m for _, m in pts), default=None)}


def scara_n_study(options: ScaraNStudyOptions | None = None) -> ScaraNStudyResult:
    """The SCARA Q-learning acceleration against the state ratio ``N``.

    For every alpha level count: extract the K = 1 model (cached), check the
    reduction (:func:`reduction.search`), and run the paired 9-D / 4-D study
    (:func:`scara_study`) once per reduced reading. The paper's claim to test:
    learning in the original space needs *more than N times* as many episodes.
    """
    import time

    o = options or ScaraNStudyOptions()
    t0 = time.perf_counter()
    rows = []
    for n in o.levels:
        config = with_alpha_levels(ScaraConfig(), int(n))
        cached = cached_model(config, samples=1, seed=o.study.seed, cache_dir=o.cache_dir, workers=o.workers)
        model, path, hit = cached.model, cached.path, cached.hit
        rep = search(model)
        ratios = {}
        n_red = None
        for reading in o.readings:
            res = scara_study(model, replace(o.study, reduced=reading))
            n_red = res.n_states_reduced
            ratios[reading] = {**{k: float(v) if k != "n" else int(v) for k, v in res.ratio.items()},
                               "episodes_full": list(res.episodes_full),
                               "episodes_reduced": list(res.episodes_reduced), "seconds": res.seconds}
        rows.append({"levels": int(n), "alpha_deg": list(config.grid.alpha_values_deg()),
                     "n_full": int(model.n_states), "n_reduced": int(n_red),
                     "state_ratio": float(model.n_states) / float(n_red),
                     "reduction": {"kept": list(rep.kept), "verified": rep.verified,
                                   "n_states_reduced": int(rep.n_states_reduced), "mode": rep.mode},
                     "ratio": ratios, "cache": str(path), "cache_hit": bool(hit)})
    settings = {"levels": [int(n) for n in o.levels], "readings": list(o.readings),
                "study": {**asdict(o.study), "keep": list(o.study.keep)}, "samples": 1}
    return ScaraNStudyResult(rows, settings, time.perf_counter() - t0)
