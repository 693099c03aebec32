"""State grids: ordered named coordinates with bin centres.

A grid is the product of its coordinates in row-major order (the last
coordinate varies fastest), as in ``numpy.ravel_multi_index``.

Examples
--------
>>> g = StateGrid((Coordinate("ix", (1, 2, 3)), Coordinate("iy", (1, 2, 3))))
>>> g.ravel((2, 0))
6
>>> g.snap({"ix": 2.9, "iy": 1.2})
(2, 0)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from models.errors import GridError

__all__ = ["Coordinate", "StateGrid"]


def _integer_array(x, what: str) -> np.ndarray:
    """``x`` as int64, refusing non-integral values instead of truncating them."""
    a = np.asarray(x)
    if a.dtype.kind in "iu":
        return a.astype(np.int64)
    if a.dtype.kind == "f" and np.all(np.isfinite(a)) and np.all(a == np.round(a)):
        return a.astype(np.int64)
    if a.dtype.kind == "b":
        raise GridError(f"{what} must hold integers, got booleans")
    raise GridError(f"{what} must hold integers, got {a.ravel().tolist()[:5]} (dtype {a.dtype})")


@dataclass(frozen=True)
class Coordinate:
    """One state coordinate.

    Parameters
    ----------
    name : str
        Identifier, e.g. ``"x"``.
    values : sequence of float
        Bin centres in physical units, strictly increasing.
    unit : str
        Unit of the values (``"m"``, ``"N"``, ``""``).
    default : float, optional
        Value used when a caller leaves this coordinate out; must be one of
        ``values``. ``None`` means the coordinate must always be given, except
        when it takes a single value.
    period : float, optional
        For a periodic coordinate (an angle), its period: the values lie in one
        period, ``values[-1] - values[0] < period``, and ``x`` and ``x + period``
        are the same point. ``None`` (the default) for an ordinary coordinate.
    """

    name: str
    values: tuple[float, ...]
    unit: str = ""
    default: float | None = None
    period: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise GridError(f"coordinate name must be an identifier, got {self.name!r}")
        try:
            vals = tuple(float(v) for v in self.values)
        except (TypeError, ValueError) as exc:
            raise GridError(f"coordinate {self.name!r} values must be numbers: {exc}") from None
        if len(vals) == 0:
            raise GridError(f"coordinate {self.name!r} has no values")
        arr = np.asarray(vals)
        if not np.all(np.isfinite(arr)):
            raise GridError(f"coordinate {self.name!r} has non-finite values {vals}")
        if np.any(np.diff(arr) <= 0):
            raise GridError(f"coordinate {self.name!r} values must be strictly increasing, got {vals}")
        object.__setattr__(self, "values", vals)
        if not isinstance(self.unit, str):
            raise GridError(f"unit of coordinate {self.name!r} must be a string, got {self.unit!r}")
        if self.default is not None:
            try:
                d = float(self.default)
            except (TypeError, ValueError):
                raise GridError(f"default of coordinate {self.name!r} must be a number, got {self.default!r}") from None
            near = np.isclose(arr, d, rtol=0, atol=1e-12 * max(1.0, abs(d))) if np.isfinite(d) else arr != arr
            if not np.any(near):
                raise GridError(f"default {d} of coordinate {self.name!r} is not one of its values {vals}")
            object.__setattr__(self, "default", vals[int(np.flatnonzero(near)[0])])  # exactly a bin centre
        if self.period is not None:
            try:
                period = float(self.period)
            except (TypeError, ValueError):
                raise GridError(f"period of coordinate {self.name!r} must be a number, got {self.period!r}") from None
            if not np.isfinite(period) or period <= 0:
                raise GridError(f"period of coordinate {self.name!r} must be finite and > 0, got {period}")
            if vals[-1] - vals[0] >= period:
                raise GridError(f"the values of periodic coordinate {self.name!r} must lie within one period "
                                f"{period:g}: they span {vals[-1] - vals[0]:g}")
            object.__setattr__(self, "period", period)

    @property
    def size(self) -> int:
        """Number of bins."""
        return len(self.values)

    @property
    def midpoints(self) -> np.ndarray:
        """Midpoints between neighbouring bin centres, shape ``(size - 1,)``: the inner bin edges."""
        arr = np.asarray(self.values, dtype=float)
        return 0.5 * (arr[1:] + arr[:-1])

    @property
    def edges(self) -> tuple[float, float]:
        """Outer edges ``(lo, hi)`` of the bins: a value in ``[lo, hi)`` snaps without clipping.

        Half a bin beyond the outer centres (one unit either side of a single-valued coordinate).
        """
        arr = np.asarray(self.values, dtype=float)
        if arr.size == 1:
            return float(arr[0] - 0.5), float(arr[0] + 0.5)
        mids = self.midpoints
        return float(arr[0] - (mids[0] - arr[0])), float(arr[-1] + (arr[-1] - mids[-1]))

    def snap(self, value: float | np.ndarray, *, clip: bool = False) -> np.ndarray:
        """Index of the nearest bin centre; a value halfway between goes up.

        Parameters
        ----------
        value : float or array
            Physical value(s).
        clip : bool
            If True, values beyond the outer bins map to the outer bin;
            otherwise a value more than half a bin outside raises.

        Returns
        -------
        numpy.ndarray of int64, same shape as ``value``.

        Raises
        ------
        GridError
            A value lies outside the coordinate's range and ``clip`` is False.
        """
        v = np.asarray(value, dtype=float)
        lo_edge, hi_edge = self.edges
        if self.size == 1:
            idx = np.zeros(v.shape, dtype=np.int64)
        else:
            idx = np.searchsorted(self.midpoints, v, side="right").astype(np.int64)
        if not clip:
            bad = ~np.isfinite(v) | (v < lo_edge) | (v >= hi_edge)
            if np.any(bad):
                first = v[bad].ravel()[0] if v.ndim else float(v)
                raise GridError(
                    f"value {first} of coordinate {self.name!r} is outside its range "
                    f"[{lo_edge:g}, {hi_edge:g})"
                )
        elif np.any(~np.isfinite(v)):
            raise GridError(f"non-finite value for coordinate {self.name!r}")
        return idx


@dataclass(frozen=True)
class StateGrid:
    """The product of ordered coordinates.

    Parameters
    ----------
    coordinates : sequence of Coordinate
        In grid order; names must be unique.
    """

    coordinates: tuple[Coordinate, ...]
    _index: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        coords = tuple(self.coordinates)
        if not coords:
            raise GridError("a grid needs at least one coordinate")
        for c in coords:
            if not isinstance(c, Coordinate):
                raise GridError(f"grid coordinates must be Coordinate objects, got {type(c).__name__}")
        names = [c.name for c in coords]
        if len(set(names)) != len(names):
            raise GridError(f"coordinate names must be unique, got {names}")
        object.__setattr__(self, "coordinates", coords)
        object.__setattr__(self, "_index", {n: k for k, n in enumerate(names)})

    @classmethod
    def from_mapping(cls, coordinates: Mapping[str, Sequence[float]], *, units: Mapping[str, str] | None = None) -> StateGrid:
        """Grid from ``{name: values}`` in the mapping's order."""
        units = units or {}
        return cls(tuple(Coordinate(n, tuple(v), units.get(n, "")) for n, v in coordinates.items()))

    @property
    def names(self) -> tuple[str, ...]:
        """Coordinate names in grid order."""
        return tuple(c.name for c in self.coordinates)

    @property
    def shape(self) -> tuple[int, ...]:
        """Number of bins per coordinate."""
        return tuple(c.size for c in self.coordinates)

    @property
    def ndim(self) -> int:
        """Number of coordinates."""
        return len(self.coordinates)

    @property
    def n_cells(self) -> int:
        """Number of cells in the full product."""
        return int(np.prod(self.shape, dtype=np.int64))

    def axis(self, name: str) -> int:
        """Position of coordinate ``name``."""
        try:
            return self._index[name]
        except KeyError:
            raise GridError(f"unknown coordinate {name!r}; the grid has {list(self.names)}") from None

    def __getitem__(self, name: str) -> Coordinate:
        return self.coordinates[self.axis(name)]

    def ravel(self, index: Sequence[int] | np.ndarray) -> int | np.ndarray:
        """Flat cell number of coordinate indices (last axis ``d``)."""
        idx = _integer_array(index, "index")
        if idx.shape[-1:] != (self.ndim,):
            raise GridError(f"index must end in an axis of length {self.ndim}, got shape {idx.shape}")
        for k, n in enumerate(self.shape):
            col = idx[..., k]
            if np.any((col < 0) | (col >= n)):
                raise GridError(f"index of coordinate {self.names[k]!r} outside 0..{n - 1}: {col.ravel().tolist()[:5]}")
        flat = np.ravel_multi_index(tuple(np.moveaxis(idx, -1, 0)), self.shape)
        return int(flat) if idx.ndim == 1 else np.asarray(flat, dtype=np.int64)

    def unravel(self, cell: int | np.ndarray) -> np.ndarray:
        """Coordinate indices of flat cell numbers, shape ``(..., d)``."""
        c = _integer_array(cell, "cell")
        bad = (c < 0) | (c >= self.n_cells)
        if np.any(bad):
            raise GridError(f"cell number {int(c[bad].ravel()[0])} outside 0..{self.n_cells - 1}")
        return np.stack(np.unravel_index(c, self.shape), axis=-1).astype(np.int64)

    def values_of(self, index: Sequence[int] | np.ndarray) -> np.ndarray:
        """Physical values of coordinate indices, shape ``(..., d)``."""
        idx = _integer_array(index, "index")
        if idx.shape[-1:] != (self.ndim,):
            raise GridError(f"index must end in an axis of length {self.ndim}, got shape {idx.shape}")
        out = np.empty(idx.shape, dtype=float)
        for k, c in enumerate(self.coordinates):
            col = idx[..., k]
            if np.any((col < 0) | (col >= c.size)):
                raise GridError(f"index of coordinate {c.name!r} outside 0..{c.size - 1}: {col.ravel().tolist()[:5]}")
            out[..., k] = np.asarray(c.values)[idx[..., k]]
        return out

    def snap(self, values: Mapping[str, float], *, clip: bool = False) -> tuple[int, ...]:
        """Coordinate indices of the cell holding physical ``values``.

        Coordinates left out take their default; a single-valued coordinate
        needs no default.

        Raises
        ------
        GridError
            An unknown coordinate name, a missing coordinate without default,
            or a value outside the grid (unless ``clip``).
        """
        for name in values:
            self.axis(name)
        out = []
        for c in self.coordinates:
            if c.name in values:
                v = values[c.name]
            elif c.default is not None:
                v = c.default
            elif c.size == 1:
                v = c.values[0]
            else:
                raise GridError(f"coordinate {c.name!r} was not given and has no default")
            out.append(int(c.snap(float(v), clip=clip)))
        return tuple(out)

    def snap_array(self, values: np.ndarray, *, clip: bool = False) -> np.ndarray:
        """Coordinate indices for an array of physical values, shape ``(..., d)``."""
        v = np.asarray(values, dtype=float)
        if v.shape[-1:] != (self.ndim,):
            raise GridError(f"values must end in an axis of length {self.ndim}, got shape {v.shape}")
        return np.stack([c.snap(v[..., k], clip=clip) for k, c in enumerate(self.coordinates)], axis=-1)

    def to_json(self) -> list[dict]:
        """JSON-ready description (names, values, units, defaults; ``period`` only for a periodic coordinate)."""
        out = []
        for c in self.coordinates:
            d = {"name": c.name, "values": list(c.values), "unit": c.unit, "default": c.default}
            if c.period is not None:
                d["period"] = c.period
            out.append(d)
        return out

    @classmethod
    def from_json(cls, data: list[dict]) -> StateGrid:
        """Inverse of :meth:`to_json`."""
        try:
            return cls(tuple(Coordinate(d["name"], tuple(d["values"]), d.get("unit", ""), d.get("default"),
                                        d.get("period")) for d in data))
        except (KeyError, TypeError) as exc:
            raise GridError(f"malformed grid description: {exc}") from None
