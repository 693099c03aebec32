"""The paper's 3x3x3 maze (Senda et al. 2004, section III.B) and larger grid mazes.

Example
-------
>>> m = paper_maze()
>>> m.n_states, m.actions
(27, ('ur', 'ul', 'uf', 'ub', 'uu', 'ud'))
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from models.errors import ModelError
from models.grid import Coordinate, StateGrid
from models.transition import TransitionModel

__all__ = ["paper_maze", "grid_maze", "grid_maze_actions", "PAPER_WALLS", "MAZE_ACTIONS"]

#: Controls and their moves in (ix, iy, iz).
MAZE_ACTIONS = {"ur": (1, 0, 0), "ul": (-1, 0, 0), "uf": (0, 1, 0), "ub": (0, -1, 0), "uu": (0, 0, 1), "ud": (0, 0, -1)}

#: Walls between (ix, iy) cells, identical on every z layer (1-based, as in the paper).
PAPER_WALLS = (((2, 1), (3, 1)), ((2, 2), (3, 2)), ((2, 2), (2, 3)), ((1, 2), (2, 2)))


def paper_maze() -> TransitionModel:
    """The paper's maze: 27 states ``(ix, iy, iz)``, goal ``(3, 1, iz)``, cost 1 per move.

    A move into a wall or off the grid leaves the state unchanged and still
    costs 1; z motion is never blocked.
    """
    grid = StateGrid(tuple(Coordinate(n, (1.0, 2.0, 3.0)) for n in ("ix", "iy", "iz")))
    walls = {frozenset(w) for w in PAPER_WALLS}
    names = tuple(MAZE_ACTIONS)
    n, m = grid.n_cells, len(names)
    idx = grid.unravel(np.arange(n)) + 1  # 1-based (ix, iy, iz)
    terminal = (idx[:, 0] == 3) & (idx[:, 1] == 1)
    dst = np.empty(n * m, dtype=np.int64)
    for i in range(n):
        for u, name in enumerate(names):
            nxt = idx[i] + np.asarray(MAZE_ACTIONS[name])
            blocked = (
                terminal[i]
                or np.any(nxt < 1)
                or np.any(nxt > 3)
                or frozenset({(int(idx[i, 0]), int(idx[i, 1])), (int(nxt[0]), int(nxt[1]))}) in walls
            )
            dst[i * m + u] = i if blocked else grid.ravel(nxt - 1)
    P = sp.csr_matrix((np.ones(n * m), (np.arange(n * m), dst)), shape=(n * m, n))
    cost = np.where(terminal[:, None], 0.0, 1.0) * np.ones((n, m))
    return TransitionModel(grid, np.arange(n), names, P, cost, terminal,
                           meta={"builder": "models.maze.paper_maze", "source": "Senda, Fujii & Mano, IROS 2004, Fig. 1"})


def _axis_names(prefix: str, count: int) -> tuple[str, ...]:
    return tuple(f"{prefix}{k}" for k in range(count))


def grid_maze_actions(d: int) -> tuple[str, ...]:
    """Action names of a ``d``-dimensional grid maze: ``+x0, -x0, +x1, -x1, ...``."""
    return tuple(f"{s}x{k}" for k in range(d) for s in "+-")


def _random_open_passages(shape: tuple[int, ...], wall_density: float, rng: np.random.Generator) -> list[np.ndarray]:
    """Open passages per axis: ``open_k[c]`` says whether ``c`` and ``c + e_k`` are joined.

    A random spanning tree of the grid graph (minimum spanning tree under
    random weights) is always open, so every cell reaches every other; each
    remaining passage is closed (a wall) with probability ``wall_density``.
    """
    from scipy.sparse.csgraph import minimum_spanning_tree

    n = int(np.prod(shape))
    cell = np.arange(n).reshape(shape)
    strides = [int(np.prod(shape[k + 1:])) for k in range(len(shape))]
    lo_parts, axis_parts = [], []
    for k, size in enumerate(shape):
        if size < 2:
            continue
        lo = np.take(cell, np.arange(size - 1), axis=k).ravel()
        lo_parts.append(lo)
        axis_parts.append(np.full(lo.size, k, dtype=np.int8))
    open_k = [np.zeros(shape, dtype=bool) for _ in shape]
    if not lo_parts:
        return open_k
    lo = np.concatenate(lo_parts)
    axis = np.concatenate(axis_parts)
    hi = lo + np.asarray(strides)[axis]
    weight = rng.random(lo.size) + 1.0  # > 0: explicit zeros would be dropped
    tree = minimum_spanning_tree(sp.csr_matrix((weight, (lo, hi)), shape=(n, n))).tocoo()
    in_tree = np.zeros(lo.size, dtype=bool)
    # Edge id from its (lo, hi) pair: sort the candidate edges by (lo, hi) once.
    key = lo * n + hi
    order = np.argsort(key, kind="stable")
    t_lo, t_hi = np.minimum(tree.row, tree.col), np.maximum(tree.row, tree.col)
    in_tree[order[np.searchsorted(key[order], t_lo.astype(np.int64) * n + t_hi)]] = True
    is_open = in_tree | (rng.random(lo.size) >= wall_density)
    for k in range(len(shape)):
        sel = axis == k
        flat = open_k[k].reshape(-1)
        flat[lo[sel]] = is_open[sel]
    return open_k


def grid_maze(
    shape: Sequence[int] = (10, 10),
    *,
    wall_density: float = 0.3,
    slip: float = 0.0,
    irrelevant: Sequence[int] = (),
    seed: int = 0,
    goal: Sequence[int] | None = None,
) -> TransitionModel:
    """A random ``d``-dimensional grid maze, a scalable test bed.

    Coordinates ``x0 .. x{d-1}`` (values ``1 .. n_k``) are the maze position;
    planted irrelevant coordinates ``z0, z1, ...`` (values ``1 .. size``,
    default 1) never change and affect neither dynamics nor cost. Actions
    ``+x0, -x0, +x1, -x1, ...`` move one cell along an axis at cost 1; a move
    into a wall or off the grid leaves the state unchanged and still costs 1.
    With probability ``slip`` a move goes instead in one of the other
    ``2 d - 1`` directions, uniformly (and stays if that one is blocked).
    Terminal states: the goal cell, for every value of the irrelevant coordinates.

    Walls: a random spanning tree of the grid's passages is always open (so
    every cell reaches the goal); each other passage is a wall with
    probability ``wall_density`` (0: open grid, 1: a perfect maze).

    Parameters
    ----------
    shape : sequence of int
        Maze size per axis, ``(n_1, ..., n_d)``, each >= 1.
    wall_density : float in [0, 1]
    slip : float in [0, 1]
    irrelevant : sequence of int
        Sizes of the planted irrelevant coordinates.
    seed : int
        Seed of the walls; the same seed gives the same model.
    goal : sequence of int, optional
        0-based goal cell ``(k_1, ..., k_d)``; default ``(n_1 - 1, 0, ..., 0)``
        (the paper's corner ``(3, 1)`` of the 3x3 maze).

    Returns
    -------
    TransitionModel
        ``prod(shape) * prod(irrelevant)`` states, ``2 d`` actions.

    Examples
    --------
    >>> m = grid_maze((4, 5), irrelevant=(2,), seed=1)
    >>> m.n_states, m.actions, m.coordinate_names
    (40, ('+x0', '-x0', '+x1', '-x1'), ('x0', 'x1', 'z0'))
    """
    shape, irrelevant, goal = _checked_maze_args(shape, wall_density, slip, irrelevant, goal)
    d = len(shape)

    rng = np.random.default_rng(seed)
    open_k = _random_open_passages(shape, float(wall_density), rng)
    n_maze = int(np.prod(shape))
    n_z = int(np.prod(irrelevant)) if irrelevant else 1
    n = n_maze * n_z
    m = 2 * d
    cell = np.arange(n_maze)
    nxt = _successor_cells(shape, open_k)
    goal_cell = int(np.ravel_multi_index(goal, shape))
    nxt[goal_cell] = goal_cell
    # State s = maze_cell * n_z + z (irrelevant coordinates vary fastest).
    z = np.arange(n_z)
    dst_dir = (nxt[:, None, :] * n_z + z[None, :, None]).reshape(n, m)
    terminal = np.repeat(cell == goal_cell, n_z)
    if slip == 0.0:
        P = sp.csr_matrix((np.ones(n * m), dst_dir.reshape(-1), np.arange(n * m + 1)), shape=(n * m, n))
    else:
        # Row (s, a) lists all 2d directions: intended 1 - slip, others slip / (2d - 1).
        w = np.full((m, m), float(slip) / (m - 1))
        np.fill_diagonal(w, 1.0 - float(slip))
        data = np.broadcast_to(w[None, :, :], (n, m, m)).reshape(-1)
        cols = np.broadcast_to(dst_dir[:, None, :], (n, m, m)).reshape(-1)
        P = sp.csr_matrix((data, cols, np.arange(0, n * m * m + 1, m)), shape=(n * m, n))
    cost = np.where(terminal[:, None], 0.0, 1.0) * np.ones((1, m))
    coords = [Coordinate(name, tuple(float(v) for v in range(1, s + 1))) for name, s in zip(_axis_names("x", d), shape)]
    coords += [Coordinate(name, tuple(float(v) for v in range(1, s + 1)), default=1.0)
               for name, s in zip(_axis_names("z", len(irrelevant)), irrelevant)]
    meta = {"builder": "models.maze.grid_maze", "shape": list(shape), "wall_density": float(wall_density),
            "slip": float(slip), "irrelevant": list(irrelevant), "seed": int(seed), "goal": list(goal)}
    return TransitionModel(StateGrid(tuple(coords)), np.arange(n), grid_maze_actions(d), P, cost, terminal, meta=meta)


def _checked_maze_args(shape, wall_density, slip, irrelevant, goal):
    """``shape``, ``irrelevant`` and ``goal`` as tuples of int; ModelError on any bad argument of :func:`grid_maze`."""
    shape = tuple(shape)
    if not shape or not all(isinstance(s, (int, np.integer)) and s >= 1 for s in shape):
        raise ModelError(f"shape must be a non-empty sequence of ints >= 1, got {shape!r}")
    shape = tuple(int(s) for s in shape)
    irrelevant = tuple(irrelevant)
    if not all(isinstance(s, (int, np.integer)) and s >= 1 for s in irrelevant):
        raise ModelError(f"irrelevant sizes must be ints >= 1, got {irrelevant!r}")
    irrelevant = tuple(int(s) for s in irrelevant)
    if not 0.0 <= float(wall_density) <= 1.0:
        raise ModelError(f"wall_density must lie in [0, 1], got {wall_density!r}")
    if not 0.0 <= float(slip) <= 1.0:
        raise ModelError(f"slip must lie in [0, 1], got {slip!r}")
    d = len(shape)
    goal = (shape[0] - 1,) + (0,) * (d - 1) if goal is None else tuple(int(g) for g in goal)
    if len(goal) != d or any(not 0 <= g < s for g, s in zip(goal, shape)):
        raise ModelError(f"goal {goal!r} is not a cell of a maze of shape {shape}")
    return shape, irrelevant, goal


def _successor_cells(shape: tuple[int, ...], open_k: list[np.ndarray]) -> np.ndarray:
    """Successor maze cell ``(n_cells, 2 d)`` of every (cell, direction ``+x0, -x0, ...``); blocked moves stay."""
    d = len(shape)
    n_maze = int(np.prod(shape))
    strides = [int(np.prod(shape[k + 1:])) for k in range(d)]
    cell = np.arange(n_maze)
    nxt = np.empty((n_maze, 2 * d), dtype=np.int64)
    for k in range(d):
        fwd = open_k[k].reshape(-1)
        back = np.zeros(n_maze, dtype=bool)
        back[cell[fwd] + strides[k]] = True  # open towards -e_k from c + e_k
        nxt[:, 2 * k] = np.where(fwd, cell + strides[k], cell)
        nxt[:, 2 * k + 1] = np.where(back, cell - strides[k], cell)
    return nxt
