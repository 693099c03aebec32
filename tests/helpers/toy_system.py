"""A toy system written only against the documented interface (models.system, docs/systems.md).

A point walks on an ``n x n`` board of unit cells (centres ``0 .. n-1``). Each action moves
it by ``stride`` (default 1.2) along one axis; drawn anywhere inside its cell, it lands one
or two cells further (a stochastic model for ``K > 1``), and at the board's edge it is clipped
into the outer cell. The goal is the far corner ``(n-1, n-1)``; every step costs 1. ``delay``
seconds of sleep per step make runs long enough to interrupt in the fault tests.

Used by the tests through the CLI as ``tests.toy_system:Walker`` (``PYTHONPATH`` = the repository).
"""

from __future__ import annotations

import json
import time

import numpy as np

from models.errors import ModelError
from models.grid import Coordinate, StateGrid
from models.system import ManySteps, StepResult, System


def _delay(value) -> float:
    if not 0.0 <= float(value) <= 10.0:  # NaN fails too
        raise ModelError(f"delay must be between 0 and 10 seconds, got {value!r}")
    return float(value)


class Walker(System):
    """The ``n x n`` walker (see the module docstring)."""

    name = "walker"
    actions = ("+x", "-x", "+y", "-y")
    _MOVES = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))

    def __init__(self, size: int = 5, stride: float = 1.2, delay: float = 0.0) -> None:
        if size < 2:
            raise ModelError(f"size must be >= 2, got {size}")
        self.size, self.stride, self.delay = int(size), float(stride), _delay(delay)
        values = tuple(float(v) for v in range(self.size))
        self.grid = StateGrid((Coordinate("x", values, "m"), Coordinate("y", values, "m")))

    def identity(self) -> dict:
        # delay does not change the model, so it is not part of the identity
        return {"size": self.size, "stride": self.stride}

    def start_cells(self) -> list[int]:
        return [0]

    def is_goal(self, cells) -> np.ndarray:
        return np.asarray(cells) == self.grid.n_cells - 1

    def make_simulator(self):
        return {"steps": 0}  # a per-worker object; it need not pickle

    def draw_state(self, cell, rng):
        centre = self.grid.values_of(self.grid.unravel(int(cell)))
        return centre if rng is None else centre + rng.uniform(-0.5, 0.5, size=2)

    def step(self, sim, state, action):
        if self.delay:
            time.sleep(self.delay)
        sim["steps"] += 1
        dx, dy = self._MOVES[action]
        return StepResult(np.asarray(state) + self.stride * np.array([dx, dy]), {"frames": 1})

    def summarise(self, records) -> dict:
        return {"frames": sum(r["record"]["frames"] for r in records)}

    @classmethod
    def from_config(cls, config_path=None) -> Walker:
        if config_path is None:
            return cls()
        with open(config_path, encoding="utf-8") as fh:
            return cls(**json.load(fh))

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--size", type=int, help="board size (default 5 or the config file's)")
        parser.add_argument("--delay", type=float, default=0.0, help="seconds of sleep per step")

    @classmethod
    def from_args(cls, args) -> Walker:
        base = cls.from_config(args.config)
        return cls(size=args.size or base.size, stride=base.stride, delay=args.delay)


class Drifter(System):
    """A vertex-scheme toy: a point on non-uniform vertices of ``x`` (an angle, periodic) and ``y``, plus a goal flag.

    Action ``u`` moves it by ``MOVES[u]``; a successor with ``y >= 2.5`` is in the goal. The exact successor of
    every vertex is known, so each row of the model must be the interpolation weights of ``vertex + MOVES[u]``.
    ``delay`` seconds of sleep per step (``--delay``) make runs long enough to interrupt.
    """

    name = "drifter"
    actions = ("+x", "+y", "-y")
    MOVES = ((0.7, 0.15), (0.1, 0.45), (0.0, -0.45))
    scheme = "vertices"

    def __init__(self, weights: str = "multilinear", delay: float = 0.0) -> None:
        self.weights, self.delay = weights, _delay(delay)
        self.grid = StateGrid((Coordinate("x", (0.0, 0.5, 1.5, 2.0, 3.0), "rad", period=4.0),
                               Coordinate("y", (0.0, 0.4, 1.0, 1.6, 2.0, 3.0), "m"),
                               Coordinate("goal", (0.0, 1.0), "", default=0.0)))

    def identity(self) -> dict:
        return {"weights": self.weights}

    def start_cells(self) -> list[int]:
        return [0]

    def is_goal(self, cells) -> np.ndarray:
        idx = self.grid.unravel(np.asarray(cells, dtype=np.int64))
        return (idx[..., 2] == 1) | (np.asarray(self.grid["y"].values)[idx[..., 1]] >= 2.5)

    def make_simulator(self):
        return None

    def draw_state(self, cell, rng):
        return self.grid.values_of(self.grid.unravel(int(cell)))[:2]

    def step(self, sim, state, action):
        if self.delay:
            time.sleep(self.delay)
        return StepResult(np.asarray(state, dtype=float) + np.asarray(self.MOVES[action]), {"frames": 2})

    def successor(self, state):
        x = np.asarray(state, dtype=float)
        goal = bool(x[1] >= 2.5)
        return np.array([x[0], x[1], 1.0 if goal else 0.0]), goal

    def state_values(self, state):
        return np.append(np.asarray(state, dtype=float), 0.0)

    def state_of_values(self, values):
        return np.asarray(values, dtype=float)[:2]

    def cost(self, cell, action, record) -> float:
        return float(record["frames"])

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--delay", type=float, default=0.0, help="seconds of sleep per step")

    @classmethod
    def from_args(cls, args) -> Drifter:
        return cls(weights=cls.from_config(args.config).weights, delay=args.delay)


class ManyDrifter(Drifter):
    """The :class:`Drifter` that simulates many vertices at once (the extractor's columnar path; ``delay`` per row)."""

    name = "many-drifter"

    def step_many(self, sim, cells, actions):
        if self.delay:
            time.sleep(self.delay * len(cells))
        X = self.grid.values_of(self.grid.unravel(np.asarray(cells, dtype=np.int64)))[:, :2]
        X = X + np.asarray(self.MOVES)[np.asarray(actions)]
        goal = X[:, 1] >= 2.5
        values = np.column_stack([X, goal.astype(float)])
        return ManySteps(values, goal, np.full(len(cells), 2.0), np.full(len(cells), 2))
