"""Grid maps and path planning for formation navigation (:ref:`concepts-navigation`).

Algorithm 1 of the paper plans on a 2-D occupancy grid with A*, treating the whole
formation as one disk of radius R: obstacles are inflated by R, the leaders follow the
planned path, and eq. 16 takes their velocity as the difference of consecutive path nodes.
This module holds that first half of navigation:

- :class:`GridMap`, an occupancy grid with world coordinates and a cached clearance map
  (distance to the nearest obstacle);
- :func:`plan_path`, a shortest route over the cells where a disk of radius R fits (jump
  point search, or A* when it prefers cells where a larger, the full, formation fits);
- :func:`shortcut`, line-of-sight smoothing that keeps the clearance constraint;
- :func:`speed_profile`, a timed, acceleration-limited trajectory along the waypoints,
  and :func:`node_velocities`, the paper's eq. 16 baseline.

Conventions: a world point is a complex number ``x + y·j`` (metres); a cell is an integer
pair ``(row, col)`` with the row counting up in y and the column in x; cell ``(0, 0)`` has
its centre at ``GridMap.origin``. The world outside the grid counts as occupied.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path as _FilePath

import numpy as np
from numpy.typing import ArrayLike
from scipy import ndimage

from ._validation import (
    _given,
    _is_bool,
    _parse_complex,
    as_choice,
    as_complex_vector,
    check_grid_size,
)
from .exceptions import InputError, NoPathError

__all__ = [
    "GridMap",
    "PlannedPath",
    "SpeedProfile",
    "node_velocities",
    "plan_path",
    "shortcut",
    "speed_profile",
]

_CONNECTIVITY = (4, 8)
#: Heuristic names and the codes the compiled search takes (``_astar.HEURISTICS``).
_HEURISTICS = {"octile": 0, "manhattan": 1, "euclidean": 2}
#: Search methods of :func:`plan_path`.
_METHODS = ("auto", "astar", "jps")
_ASCII_OCCUPIED = "#"
_ASCII_FREE = "."


# ------------------------------------------------------------------------------ helpers


#: Largest cell size a map may have (m): beyond it distances overflow.
MAX_RESOLUTION = 1e6


def _real(value, what: str, *, low: float = 0.0, strict: bool = True) -> float:
    """A finite float above ``low`` (or at least ``low`` when not ``strict``)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(x) or (x <= low if strict else x < low):
        bound = f"> {low:g}" if strict else f">= {low:g}"
        raise InputError(f"{what} must be finite and {bound}, got {value!r}")
    return x


def _point(value, what: str) -> complex:
    z = _parse_complex(value, what)
    if not (math.isfinite(z.real) and math.isfinite(z.imag)):
        raise InputError(f"{what} must have finite coordinates, got {value!r}")
    return z


def _fmt_point(z: complex) -> str:
    return f"({z.real:g}, {z.imag:g})"


# ----------------------------------------------------------------------------- GridMap


@dataclass(frozen=True, eq=False)
class GridMap:
    """An occupancy grid in world coordinates.

    Attributes
    ----------
    occupied : ndarray of bool, shape (rows, cols)
        ``occupied[row, col]`` is True for an obstacle cell; the row index grows with y,
        the column index with x. Stored read-only.
    resolution : float
        Cell size in metres (> 0).
    origin : complex
        World position of the centre of cell ``(0, 0)``.

    Notes
    -----
    The map covers ``x in [origin.x - res/2, origin.x + (cols - 1/2) res]`` and likewise
    in y (see :attr:`extent`). Everything outside counts as occupied, so a formation never
    leaves the map. :meth:`clearance` is computed once and cached.

    Examples
    --------
    >>> m = GridMap.from_ascii('''
    ... .....
    ... ..#..
    ... .....
    ... ''')
    >>> m.shape
    (3, 5)
    >>> m.to_cell(2 + 1j).tolist()  # the obstacle: row 1 (middle), column 2
    [1, 2]
    >>> float(m.clearance()[1, 0])  # one cell from the left border
    1.0
    """

    occupied: np.ndarray = field(repr=False)
    resolution: float = 1.0
    origin: complex = 0j

    def __post_init__(self):
        occ = np.asarray(self.occupied)
        if occ.ndim != 2 or occ.shape[0] == 0 or occ.shape[1] == 0:
            raise InputError(
                f"an occupancy grid must be a non-empty 2-D array (rows = y, cols = x), "
                f"got shape {occ.shape}"
            )
        if occ.dtype != bool:
            if not np.issubdtype(occ.dtype, np.number):
                raise InputError(f"occupancy values must be bool or 0/1, got dtype {occ.dtype}")
            bad = ~((occ == 0) | (occ == 1))
            if bad.any():
                r, c = (int(v) for v in np.argwhere(bad)[0])
                raise InputError(
                    f"occupancy values must be 0 (free) or 1 (occupied); cell (row {r}, col "
                    f"{c}) is {occ[r, c]!r}. Threshold a cost map first, e.g. costs > 0.5"
                )
        occ = np.array(occ, dtype=bool)  # a private copy, so freezing it is safe
        occ.flags.writeable = False
        object.__setattr__(self, "occupied", occ)
        res = _real(self.resolution, "resolution")
        if res > MAX_RESOLUTION:
            raise InputError(
                f"resolution = {res:g} m per cell is beyond any map (at most "
                f"{MAX_RESOLUTION:g} m); give the cell size in metres"
            )
        object.__setattr__(self, "resolution", res)
        object.__setattr__(self, "origin", _point(self.origin, "origin"))

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_array(cls, array: ArrayLike, resolution: float = 1.0, origin: complex = 0j) -> GridMap:
        """A map from a 2-D array of bool or 0/1 values (``array[row, col]``, row = y).

        Raises
        ------
        InputError
            A non-2-D or empty array, or values other than 0/1.
        """
        return cls(np.asarray(array), resolution, origin)

    @classmethod
    def from_shapes(
        cls,
        width: float,
        height: float,
        rectangles: Sequence[Sequence[float]] = (),
        polygons: Sequence[Sequence[Sequence[float]]] = (),
        resolution: float = 1.0,
        origin: complex = 0j,
    ) -> GridMap:
        """Rasterise rectangles and polygons given in world coordinates.

        Parameters
        ----------
        width, height : float
            Size of the map in metres; the grid has ``ceil(width / resolution)`` columns
            and ``ceil(height / resolution)`` rows.
        rectangles : sequence of (x0, y0, x1, y1)
            Axis-aligned obstacles (corners in either order).
        polygons : sequence of sequences of (x, y)
            Obstacle polygons, at least 3 vertices each (closed implicitly).
        resolution : float
            Cell size in metres.
        origin : complex
            World position of the centre of cell ``(0, 0)``.

        Returns
        -------
        GridMap
            A cell is occupied when its centre lies in a rectangle (boundary included) or
            inside a polygon (:meth:`matplotlib.path.Path.contains_points`).

        Notes
        -----
        A rectangle fills an index range (O(cells it covers)); a polygon tests the cell
        centres in its bounding box with one vectorised call (O(box cells x vertices)).

        Examples
        --------
        >>> m = GridMap.from_shapes(10, 4, rectangles=[(4, 0, 5, 2)])
        >>> m.shape, int(m.occupied.sum())
        ((4, 10), 6)
        """
        res = _real(resolution, "resolution")
        org = _point(origin, "origin")
        w = _real(width, "width")
        h = _real(height, "height")
        check_grid_size(w, h, res, "resolution")
        cols = max(1, math.ceil(w / res - 1e-9))
        rows = max(1, math.ceil(h / res - 1e-9))
        occ = np.zeros((rows, cols), dtype=bool)
        xs = org.real + res * np.arange(cols)
        ys = org.imag + res * np.arange(rows)
        for k, rect in enumerate(rectangles):
            try:
                x0, y0, x1, y1 = (float(v) for v in rect)
            except (TypeError, ValueError):
                raise InputError(
                    f"rectangles[{k}] must be (x0, y0, x1, y1) in metres, got {rect!r}"
                ) from None
            if not all(math.isfinite(v) for v in (x0, y0, x1, y1)):
                raise InputError(f"rectangles[{k}] has a non-finite coordinate: {rect!r}")
            c0, c1 = (
                np.searchsorted(xs, min(x0, x1), "left"),
                np.searchsorted(xs, max(x0, x1), "right"),
            )
            r0, r1 = (
                np.searchsorted(ys, min(y0, y1), "left"),
                np.searchsorted(ys, max(y0, y1), "right"),
            )
            occ[r0:r1, c0:c1] = True
        if len(polygons):
            from matplotlib.path import Path as MplPath

            for k, poly in enumerate(polygons):
                try:
                    verts = np.asarray(poly, dtype=float)
                except (TypeError, ValueError):
                    raise InputError(f"polygons[{k}] must be a list of (x, y) vertices") from None
                if verts.ndim != 2 or verts.shape[1] != 2 or verts.shape[0] < 3:
                    raise InputError(
                        f"polygons[{k}] must have at least 3 (x, y) vertices, got shape "
                        f"{verts.shape}"
                    )
                if not np.all(np.isfinite(verts)):
                    raise InputError(f"polygons[{k}] has a non-finite vertex")
                lo, hi = verts.min(axis=0), verts.max(axis=0)
                c0, c1 = np.searchsorted(xs, lo[0], "left"), np.searchsorted(xs, hi[0], "right")
                r0, r1 = np.searchsorted(ys, lo[1], "left"), np.searchsorted(ys, hi[1], "right")
                if c0 >= c1 or r0 >= r1:
                    continue
                gx, gy = np.meshgrid(xs[c0:c1], ys[r0:r1])
                inside = MplPath(verts).contains_points(np.column_stack([gx.ravel(), gy.ravel()]))
                occ[r0:r1, c0:c1] |= inside.reshape(gx.shape)
        return cls(occ, res, org)

    @classmethod
    def from_ascii(
        cls, text_or_path: str | os.PathLike, resolution: float = 1.0, origin: complex = 0j
    ) -> GridMap:
        """Read a map drawn with ``'#'`` (obstacle) and ``'.'`` (free).

        Parameters
        ----------
        text_or_path : str or os.PathLike
            The map text, or a path to a file holding it. A string is read as map text
            when it contains a newline or only ``'#'`` and ``'.'``; otherwise as a path.
            The first line is the top of the map (largest y). Leading and trailing blank
            lines and trailing whitespace on a line are ignored.
        resolution : float
            Cell size in metres.
        origin : complex
            World position of the centre of the bottom-left cell.

        Raises
        ------
        InputError
            An unreadable file, an empty map, a character other than ``'#'`` and ``'.'``
            or rows of different lengths; the message names the line and column (1-based,
            as in the file).

        Notes
        -----
        O(cells): one validation pass per line, one vectorised comparison for the grid.
        """
        source = ""
        if isinstance(text_or_path, os.PathLike) or (
            isinstance(text_or_path, str)
            and "\n" not in text_or_path
            and set(text_or_path.strip()) - {_ASCII_OCCUPIED, _ASCII_FREE}
        ):
            source = f"{os.fspath(text_or_path)}: "
            try:
                text = _FilePath(text_or_path).read_text(encoding="utf-8")
            except UnicodeDecodeError:
                raise InputError(
                    f"the map file {os.fspath(text_or_path)!r} is not text (not UTF-8); give an "
                    f"ASCII map: '{_ASCII_OCCUPIED}' for an obstacle, '{_ASCII_FREE}' for free"
                ) from None
            except OSError as exc:
                raise InputError(
                    f"cannot read the map file {os.fspath(text_or_path)!r} ({exc.strerror}); "
                    f"give a path to a text map or the map text itself"
                ) from None
        elif isinstance(text_or_path, str):
            text = text_or_path
        else:
            raise InputError(
                f"from_ascii needs the map text or a file path, got {type(text_or_path).__name__}"
            )
        lines = [(k + 1, line.rstrip()) for k, line in enumerate(text.splitlines())]
        while lines and not lines[0][1]:
            lines.pop(0)
        while lines and not lines[-1][1]:
            lines.pop()
        if not lines:
            raise InputError(f"{source}the map is empty; draw it with '#' and '.'")
        first_no, first = lines[0]
        width = len(first)
        allowed = {_ASCII_OCCUPIED, _ASCII_FREE}
        for no, line in lines:
            if set(line) - allowed:
                col = next(k for k, ch in enumerate(line) if ch not in allowed)
                raise InputError(
                    f"{source}line {no}, column {col + 1}: unexpected character "
                    f"{line[col]!r}; use '#' for obstacles and '.' for free cells"
                )
            if len(line) != width:
                raise InputError(
                    f"{source}line {no}, column {min(len(line), width) + 1}: the row has "
                    f"{len(line)} cells but line {first_no} has {width}; every row needs "
                    f"the same width"
                )
        raw = np.frombuffer("".join(line for _, line in lines).encode("ascii"), np.uint8)
        occ = (raw == ord(_ASCII_OCCUPIED)).reshape(len(lines), width)[::-1]
        return cls(occ, resolution, origin)

    # ------------------------------------------------------------------- geometry

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return (int(self.occupied.shape[0]), int(self.occupied.shape[1]))

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the cell edges, for ``imshow(..., extent=)``."""
        rows, cols = self.shape
        h = 0.5 * self.resolution
        x0, y0 = self.origin.real - h, self.origin.imag - h
        return (x0, x0 + cols * self.resolution, y0, y0 + rows * self.resolution)

    def to_cell(self, points: ArrayLike) -> np.ndarray:
        """The cell containing each world point.

        Parameters
        ----------
        points : complex or array_like of complex
            World points ``x + y·j``.

        Returns
        -------
        ndarray of int64, shape ``points.shape + (2,)``
            ``[row, col]`` of the nearest cell centre; may lie outside the grid (check
            with :meth:`contains`).
        """
        z = np.asarray(points)
        if not np.issubdtype(z.dtype, np.number):
            raise InputError(f"points must be complex numbers x + y·j, got dtype {z.dtype}")
        z = z.astype(complex, copy=False)
        if not np.all(np.isfinite(z)):
            raise InputError("points must have finite coordinates")
        rel = (z - self.origin) / self.resolution
        row = np.floor(rel.imag + 0.5).astype(np.int64)
        col = np.floor(rel.real + 0.5).astype(np.int64)
        return np.stack([row, col], axis=-1)

    def to_world(self, cells: ArrayLike) -> np.ndarray:
        """World positions of cell centres.

        Parameters
        ----------
        cells : array_like of int, shape (..., 2)
            ``[row, col]`` pairs.

        Returns
        -------
        ndarray of complex, shape ``cells.shape[:-1]``
        """
        rc = np.asarray(cells)
        if rc.shape[-1:] != (2,) or not np.issubdtype(rc.dtype, np.integer):
            raise InputError(f"cells must be integer [row, col] pairs, got {rc.dtype} {rc.shape}")
        return self.origin + self.resolution * (rc[..., 1] + 1j * rc[..., 0])

    def contains(self, cells: ArrayLike) -> np.ndarray:
        """Whether each ``[row, col]`` lies on the grid (bool array, shape ``cells.shape[:-1]``)."""
        rc = np.asarray(cells)
        rows, cols = self.shape
        return (rc[..., 0] >= 0) & (rc[..., 0] < rows) & (rc[..., 1] >= 0) & (rc[..., 1] < cols)

    # ------------------------------------------------------------------- clearance

    @cached_property
    def _clearance(self) -> np.ndarray:
        free = np.pad(~self.occupied, 1, constant_values=False)
        dist = ndimage.distance_transform_edt(free)[1:-1, 1:-1] * self.resolution
        dist.flags.writeable = False
        return dist

    def clearance(self) -> np.ndarray:
        """Distance in metres from each cell centre to the nearest occupied cell centre.

        The world outside the grid counts as occupied (one ring of occupied cells around
        the map), so a cell on the border has clearance ``resolution``; occupied cells
        have 0. Read-only and cached.

        Notes
        -----
        Exact Euclidean distance transform (:func:`scipy.ndimage.distance_transform_edt`),
        O(cells). Distances are between cell centres: the edge of an obstacle cell may be
        up to ``resolution / sqrt(2)`` closer than the clearance says, and a point inside
        a cell up to another ``resolution / sqrt(2)`` closer than its cell centre. Add
        about ``1.5 * resolution`` to a physical radius when that margin matters.
        """
        return self._clearance

    def clearance_at(self, points: ArrayLike, method: str = "bilinear") -> np.ndarray:
        """Clearance at arbitrary world points (0 outside the map).

        Parameters
        ----------
        points : complex or array_like of complex
        method : {"bilinear", "nearest"}
            ``"nearest"`` is the clearance of the containing cell, the quantity the
            planner constrains; ``"bilinear"`` interpolates between cell centres (a
            smooth profile for plots and radius schedules).

        Returns
        -------
        ndarray of float, shape ``points.shape``
        """
        z = np.asarray(points).astype(complex, copy=False)
        if method == "nearest":
            rc = self.to_cell(z)
            inside = self.contains(rc)
            rows, cols = self.shape
            r = np.clip(rc[..., 0], 0, rows - 1)
            c = np.clip(rc[..., 1], 0, cols - 1)
            return np.where(inside, self._clearance[r, c], 0.0)
        if method == "bilinear":
            if not np.all(np.isfinite(z)):
                raise InputError("points must have finite coordinates")
            rel = (z - self.origin) / self.resolution
            padded = np.pad(self._clearance, 1)  # the zero ring is the occupied outside
            coords = np.stack([rel.imag.ravel() + 1.0, rel.real.ravel() + 1.0])
            out = ndimage.map_coordinates(padded, coords, order=1, mode="constant", cval=0.0)
            return out.reshape(z.shape)
        raise InputError(f"method must be 'bilinear' or 'nearest', got {method!r}")

    def inflated(self, radius: float) -> np.ndarray:
        """Where a disk of ``radius`` m cannot be centred (occupied or clearance < radius)."""
        r = _real(radius, "radius", strict=False)
        return self.occupied | (self._clearance < r)

    # ------------------------------------------------------------------- output

    def to_ascii(self) -> str:
        """The map drawn with ``'#'`` and ``'.'``, top row first (for :meth:`from_ascii`)."""
        chars = np.where(self.occupied[::-1], _ASCII_OCCUPIED, _ASCII_FREE)
        return "\n".join("".join(row) for row in chars)

    def summary(self) -> str:
        """One line: size, resolution, origin and occupied fraction."""
        rows, cols = self.shape
        res = self.resolution
        return (
            f"grid map {cols} x {rows} cells ({cols * res:g} m x {rows * res:g} m at "
            f"{res:g} m/cell), origin {_fmt_point(self.origin)}, "
            f"{100.0 * self.occupied.mean():.1f}% occupied"
        )

    def __repr__(self) -> str:
        rows, cols = self.shape
        return (
            f"GridMap({cols}x{rows} cells, resolution={self.resolution:g}, "
            f"origin={_fmt_point(self.origin)}, occupied={100.0 * self.occupied.mean():.1f}%)"
        )

    def to_dict(self) -> dict:
        """JSON-safe form; ``rows`` is the ASCII drawing, top row first."""
        rows, cols = self.shape
        return {
            "shape": [rows, cols],
            "resolution": self.resolution,
            "origin": [self.origin.real, self.origin.imag],
            "rows": self.to_ascii().split("\n"),
        }


def _as_grid_map(grid_map) -> GridMap:
    if isinstance(grid_map, GridMap):
        return grid_map
    raise InputError(
        f"grid_map must be a GridMap, got {type(grid_map).__name__}; build one with "
        f"GridMap.from_array, GridMap.from_shapes or GridMap.from_ascii"
    )


# ------------------------------------------------------------------------- PlannedPath


@dataclass(frozen=True, eq=False)
class PlannedPath:
    """A planned route for a formation of radius ``radius``.

    Attributes
    ----------
    waypoints : ndarray of complex, shape (k,)
        Cell centres from start to goal (world coordinates).
    cells : ndarray of int64, shape (k, 2)
        ``[row, col]`` of every waypoint.
    length : float
        Sum of the Euclidean lengths of the segments, in metres.
    cost : float
        The planner's cost: the search's cost for :func:`plan_path` (move lengths, moves into
        narrow cells weighted by ``1 + preferred_weight``); for :func:`shortcut` the line
        integral of the same weights along the polyline. Equals ``length`` when no
        preference is set.
    clearance : ndarray of float, shape (k,)
        Clearance of every waypoint's cell, in metres.
    min_clearance : float
        Smallest clearance of any cell the polyline passes through or touches at a
        corner; at least ``radius``.
    explored : ndarray of bool, shape (rows, cols)
        The cells the search looked at, for plotting: those A* expanded (closed), or
        those jump point search expanded or walked over in its jumps.
    expanded : int
        The number of nodes expanded: cells for A*, jump points for jump point search.
    radius : float
        The formation radius the path was planned (or shortcut) for.
    preferred_radius : float or None
        Cells with clearance below it were penalised.
    preferred_weight : float
        The penalty: such moves cost ``1 + preferred_weight`` times their length.
    connectivity : int
        4 or 8.
    heuristic : str
    method : str
        The search, ``"astar"`` or ``"jps"``, with ``"+shortcut"`` after
        :func:`shortcut`.
    """

    waypoints: np.ndarray = field(repr=False)
    cells: np.ndarray = field(repr=False)
    length: float
    cost: float
    clearance: np.ndarray = field(repr=False)
    min_clearance: float
    explored: np.ndarray = field(repr=False)
    expanded: int
    radius: float
    preferred_radius: float | None = None
    preferred_weight: float = 0.0
    connectivity: int = 8
    heuristic: str = "octile"
    method: str = "astar"

    def __len__(self) -> int:
        return int(self.waypoints.shape[0])

    def summary(self) -> str:
        """A short human-readable description."""
        pref = ""
        if self.preferred_radius is not None and self.preferred_weight > 0:
            pref = (
                f", narrow cells (< {self.preferred_radius:g} m) weighted "
                f"x{1 + self.preferred_weight:g}"
            )
        return (
            f"path ({self.method}, radius {self.radius:g} m{pref}): {len(self)} waypoints, "
            f"length {self.length:.6g} m, cost {self.cost:.6g}, min clearance "
            f"{self.min_clearance:.4g} m, {self.expanded} cells expanded"
        )

    def to_dict(self) -> dict:
        """JSON-safe form (the explored grid as a count only)."""
        return {
            "method": self.method,
            "waypoints": [[z.real, z.imag] for z in self.waypoints.tolist()],
            "cells": self.cells.tolist(),
            "length": self.length,
            "cost": self.cost,
            "clearance": self.clearance.tolist(),
            "min_clearance": self.min_clearance,
            "expanded": self.expanded,
            "explored_cells": int(self.explored.sum()),
            "radius": self.radius,
            "preferred_radius": self.preferred_radius,
            "preferred_weight": self.preferred_weight,
            "connectivity": self.connectivity,
            "heuristic": self.heuristic,
        }


def _endpoint_cell(gm: GridMap, value, what: str) -> tuple[complex, tuple[int, int]]:
    z = _point(value, what)
    rc = gm.to_cell(z)
    if not bool(gm.contains(rc)):
        x0, x1, y0, y1 = gm.extent
        raise InputError(
            f"the {what} {_fmt_point(z)} is outside the map (x in [{x0:g}, {x1:g}], "
            f"y in [{y0:g}, {y1:g}]); move it onto the map"
        )
    r, c = int(rc[0]), int(rc[1])
    if gm.occupied[r, c]:
        raise InputError(
            f"the {what} {_fmt_point(z)} lies in an occupied cell (row {r}, col {c}); "
            f"move it into free space"
        )
    return z, (r, c)


def _widest_radius(gm: GridMap, a: tuple[int, int], b: tuple[int, int]) -> float | None:
    """The largest clearance threshold t with a and b connected through cells >= t.

    Reachability ignores diagonal moves: without corner cutting a diagonal step needs both
    axial cells beside it, so 4- and 8-connected reachability are the same. ``None`` when
    a and b are not connected through free cells at all.
    """
    clear = gm.clearance()
    top = min(clear[a], clear[b])
    levels = np.unique(clear[(clear > 0) & (clear <= top)])

    def connected(t: float) -> bool:
        labels, _ = ndimage.label(clear >= t)
        return labels[a] != 0 and labels[a] == labels[b]

    if levels.size == 0 or not connected(levels[0]):
        return None
    lo, hi = 0, levels.size - 1  # invariant: connected(levels[lo])
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if connected(levels[mid]):
            lo = mid
        else:
            hi = mid - 1
    return float(levels[lo])


def _shrink_hint(max_radius: float | None) -> str:
    if max_radius is None:
        return "start and goal are not connected through free space at any radius; move one of them"
    return (
        f"the widest route has clearance {max_radius:g} m (a formation must shrink to "
        f"radius <= {max_radius:g} m)"
    )


def _weights(clear: np.ndarray, preferred_radius: float | None, weight: float) -> np.ndarray:
    mult = np.ones(clear.shape)
    if preferred_radius is not None and weight > 0:
        mult[clear < preferred_radius] = 1.0 + weight
    return mult


def plan_path(
    grid_map: GridMap,
    start: complex | Sequence[float],
    goal: complex | Sequence[float],
    *,
    radius: float,
    preferred_radius: float | None = None,
    preferred_weight: float = 1.0,
    connectivity: int = 8,
    heuristic: str = "octile",
    method: str = "auto",
) -> PlannedPath:
    """Shortest route for a formation disk of radius ``radius`` (Algorithm 1).

    Parameters
    ----------
    grid_map : GridMap
    start, goal : complex or (x, y)
        World points; the path runs between the centres of their cells.
    radius : float
        Formation radius in metres. The search enters only cells whose clearance is at
        least ``radius`` (the obstacles inflated by ``radius``).
    preferred_radius : float, optional
        Moves into cells whose clearance is below this (e.g. the full formation radius,
        when ``radius`` is the smallest it can shrink to) cost ``1 + preferred_weight``
        times their length, so a narrow passage is used only when it pays.
    preferred_weight : float
        That penalty (>= 0).
    connectivity : {8, 4}
        8 allows diagonal moves, except across the corner of a blocked cell (both axial
        cells beside a diagonal step must be enterable).
    heuristic : {"octile", "manhattan", "euclidean"}
        All are lower bounds of the cost, so the path is optimal whichever is used;
        octile is the tightest for 8 moves. ``"manhattan"`` only with
        ``connectivity=4``.
    method : {"auto", "jps", "astar"}
        The search. ``"jps"`` (jump point search) needs uniform costs: 8-connectivity
        and no enterable cell penalised by the preference. ``"astar"`` handles every
        case and marks the classic explored region (every cell it expanded).
        ``"auto"`` takes jump point search when it applies, A* otherwise. All return a
        route of the same, optimal, cost.

    Returns
    -------
    PlannedPath
        ``method`` says which search ran.

    Raises
    ------
    InputError
        Bad parameters, start/goal outside the map or in an occupied cell, or
        ``method="jps"`` where costs are not uniform.
    NoPathError
        The formation does not fit at the start or the goal, or no route exists for this
        radius. ``error.max_radius`` is the largest radius for which a route exists.

    Notes
    -----
    Both searches are compiled with numba and use a binary heap with lazy deletion; a
    move costs ``resolution`` (axial) or ``sqrt(2) * resolution`` (diagonal) times the
    penalty of the cell entered. A cell's cost is kept as its counts of moves of each
    kind and every priority is computed from the counts by one formula, so routes of
    equal cost tie exactly, and ties go to the cell nearer the goal (larger cost so far):
    on open ground A* then follows one of the many equally short routes instead of
    expanding all of them. The heuristics are consistent for these costs, so the first
    time the goal is expanded its cost is optimal. A* is O(V log V) for the V cells
    expanded. Jump point search [1]_ [2]_ runs A* over jump points only: it walks
    straight and diagonal lines without pushing the cells on them, stopping where an
    obstacle makes a turn necessary (the no-corner-cutting rules of [2]_); the cells it
    walks dominate its time, typically far fewer operations than A* on open or
    corridor maps. Both use O(cells) memory; the clearance map is computed on the first
    call for a map and cached on it. On failure the widest route is found by a binary
    search over the distinct clearance values with a connected-component labelling per
    step: O(cells log cells).

    References
    ----------
    .. [1] D. Harabor and A. Grastien, "Online graph pruning for pathfinding on grid
       maps", Proc. AAAI Conference on Artificial Intelligence, 2011.
    .. [2] D. Harabor and A. Grastien, "Improving jump point search", Proc. International
       Conference on Automated Planning and Scheduling (ICAPS), 2014.

    Examples
    --------
    >>> m = GridMap.from_ascii('''
    ... ..........
    ... ....#.....
    ... ....#.....
    ... ..........
    ... ''')
    >>> p = plan_path(m, 0 + 1j, 9 + 1j, radius=0.5)
    >>> round(p.length, 6), len(p), p.method
    (9.828427, 10, 'jps')
    >>> plan_path(m, 0 + 1j, 9 + 1j, radius=0.5, method="astar").cost == p.cost
    True
    """
    gm = _as_grid_map(grid_map)
    radius = _real(radius, "radius", strict=False)
    if preferred_radius is not None:
        preferred_radius = _real(preferred_radius, "preferred_radius", strict=False)
    preferred_weight = _real(preferred_weight, "preferred_weight", strict=False)
    if (
        _is_bool(connectivity)
        or not isinstance(connectivity, (int, np.integer))
        or (connectivity not in _CONNECTIVITY)
    ):
        raise InputError(f"connectivity must be 4 or 8, got {_given(connectivity)}")
    heuristic = as_choice(heuristic, "heuristic", sorted(_HEURISTICS))
    if heuristic == "manhattan" and connectivity == 8:
        raise InputError(
            "the manhattan heuristic overestimates diagonal moves, so A* would not be "
            "optimal with connectivity=8; use 'octile' (or connectivity=4)"
        )
    method = as_choice(method, "method", list(_METHODS))
    if method == "jps" and connectivity != 8:
        raise InputError("jump point search needs connectivity=8; use method='astar' or 'auto'")
    z_start, s = _endpoint_cell(gm, start, "start")
    z_goal, g = _endpoint_cell(gm, goal, "goal")
    clear = gm.clearance()
    for what, z, cell in (("start", z_start, s), ("goal", z_goal, g)):
        if not clear[cell] >= radius:
            r_max = _widest_radius(gm, s, g)
            raise NoPathError(
                f"the formation of radius {radius:g} m does not fit at the {what} "
                f"{_fmt_point(z)}: its clearance is {clear[cell]:g} m; {_shrink_hint(r_max)}",
                radius=radius,
                max_radius=r_max,
            )

    rows, cols = gm.shape
    height, width = rows + 2, cols + 2  # the kernels' grid has a ring of blocked cells
    if height * width >= 2**31:
        raise InputError(
            f"the map has {rows * cols} cells; the planner handles up to (rows + 2) x "
            f"(cols + 2) < 2**31"
        )
    penalised = preferred_radius is not None and preferred_weight > 0
    from . import _astar  # numba: compiled (or loaded from its cache) on first use

    cls, narrow = _astar.grid_classes(
        clear.ravel(),
        rows,
        cols,
        radius,
        preferred_radius if penalised else -math.inf,
    )
    uniform = int(narrow) == 0
    if method == "jps" and not uniform:
        raise InputError(
            f"jump point search needs uniform costs, but {int(narrow)} enterable cells "
            f"have clearance below preferred_radius={preferred_radius:g} m and cost "
            f"{1 + preferred_weight:g}x; use method='auto' (A* here) or 'astar'"
        )
    use_jps = method == "jps" or (method == "auto" and uniform and connectivity == 8)
    s_flat = (s[0] + 1) * width + s[1] + 1
    g_flat = (g[0] + 1) * width + g[1] + 1
    hcode = _HEURISTICS[heuristic]
    if use_jps:
        found, counts, flat, state, expanded = _astar.jps(cls, height, width, s_flat, g_flat, hcode)
        seen = _astar.CLOSED | _astar.SCANNED
    else:
        found, counts, flat, state, expanded = _astar.astar(
            cls, height, width, s_flat, g_flat, int(connectivity), hcode, 1.0 + preferred_weight
        )
        seen = _astar.CLOSED
    if not found:
        r_max = _widest_radius(gm, s, g)
        raise NoPathError(
            f"no path for radius {radius:g} m from the start {_fmt_point(z_start)} to the "
            f"goal {_fmt_point(z_goal)}; {_shrink_hint(r_max)}",
            radius=radius,
            max_radius=r_max,
        )
    cells = np.column_stack([flat // width - 1, flat % width - 1]).astype(np.int64)
    steps = np.abs(np.diff(cells, axis=0))
    n_diag = int(np.count_nonzero(steps.min(axis=1)))
    n_axial = int(steps.shape[0]) - n_diag
    a1, b1, a2, b2 = (int(k) for k in counts)
    # the kernels' own cost formula (_astar._cost), in metres
    cost = gm.resolution * (
        (a1 + math.sqrt(2.0) * b1) + (1.0 + preferred_weight) * (a2 + math.sqrt(2.0) * b2)
    )
    waypoints = gm.to_world(cells)
    seg_min, _ = _scan_segments(gm, clear, None, waypoints[:-1], waypoints[1:])
    explored = (state.reshape(height, width)[1:-1, 1:-1] & seen) != 0
    return PlannedPath(
        waypoints=waypoints,
        cells=cells,
        length=gm.resolution * (n_axial + math.sqrt(2.0) * n_diag),
        cost=float(cost),
        clearance=clear[cells[:, 0], cells[:, 1]],
        min_clearance=float(min(seg_min.min(initial=np.inf), clear[s])),
        explored=explored,
        expanded=int(expanded),
        radius=radius,
        preferred_radius=preferred_radius,
        preferred_weight=preferred_weight,
        connectivity=int(connectivity),
        heuristic=heuristic,
        method="jps" if use_jps else "astar",
    )


# ---------------------------------------------------------------------------- shortcut


def _scan_segments(
    gm: GridMap,
    clear: np.ndarray,
    mult: np.ndarray | None,
    starts: np.ndarray,
    ends: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Per segment: the smallest clearance of the cells it meets, and its weighted length.

    Every segment is sampled at spacing <= resolution / 2, so consecutive samples lie in
    the same or neighbouring cells; when they are diagonal neighbours both cells beside
    the step are counted too (the segment crosses one of them or their shared corner).
    Cells off the map count as clearance 0. The weighted length is the midpoint rule on
    the sample intervals with the weight of the containing cell (zeros when ``mult`` is
    None: only the clearance is wanted).
    """
    m = starts.shape[0]
    if m == 0:
        return np.zeros(0), np.zeros(0)
    rows, cols = gm.shape
    delta = ends - starts
    seg_len = np.abs(delta)
    nsub = np.maximum(1, np.ceil(2.0 * seg_len / gm.resolution).astype(np.int64))
    offsets = np.concatenate([[0], np.cumsum(nsub + 1)])
    seg = np.repeat(np.arange(m), nsub + 1)
    t = (np.arange(offsets[-1]) - offsets[seg]) / nsub[seg]
    pts = starts[seg] + t * delta[seg]
    rc = gm.to_cell(pts)

    def clear_of(r, c):
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        return np.where(inside, clear[np.clip(r, 0, rows - 1), np.clip(c, 0, cols - 1)], 0.0)

    worst = np.full(m, np.inf)
    np.minimum.at(worst, seg, clear_of(rc[:, 0], rc[:, 1]))
    same = seg[1:] == seg[:-1]
    step = rc[1:] - rc[:-1]
    corner = np.flatnonzero(same & (step[:, 0] != 0) & (step[:, 1] != 0))
    if corner.size:
        side = np.minimum(
            clear_of(rc[corner, 0], rc[corner + 1, 1]), clear_of(rc[corner + 1, 0], rc[corner, 1])
        )
        np.minimum.at(worst, seg[corner], side)
    if mult is None:
        return worst, np.zeros(m)
    sub = np.flatnonzero(same)
    mid_rc = gm.to_cell(0.5 * (pts[sub] + pts[sub + 1]))
    r = np.clip(mid_rc[:, 0], 0, rows - 1)
    c = np.clip(mid_rc[:, 1], 0, cols - 1)
    sub_seg = seg[sub]
    cost = np.bincount(sub_seg, weights=mult[r, c] * seg_len[sub_seg] / nsub[sub_seg], minlength=m)
    return worst, cost


def shortcut(path: PlannedPath, grid_map: GridMap, *, radius: float | None = None) -> PlannedPath:
    """Line-of-sight shortcutting that keeps the clearance constraint.

    From each kept waypoint, later waypoints are tried in order; the path jumps straight
    to the last one before the first failure. A straight segment passes when every cell
    it meets (sampled at spacing <= resolution / 2, with the cells beside diagonal steps)
    has clearance >= ``radius`` and it costs no more than the stretch of path it replaces
    (the planner's narrow-cell penalty integrated along it). Start and goal are kept; the
    new waypoints are a subset of the old ones.

    Parameters
    ----------
    path : PlannedPath
        A path from :func:`plan_path` on ``grid_map``.
    grid_map : GridMap
    radius : float, optional
        Clearance every point of the new polyline must keep; ``path.radius`` by default.

    Returns
    -------
    PlannedPath
        ``method`` the search's followed by ``"+shortcut"``; ``explored`` and
        ``expanded`` are the original search's; ``cost`` is the line integral of the
        planner's weights.

    Raises
    ------
    InputError
        ``path`` was planned on a map of another shape, or one of its cells has clearance
        below ``radius``.

    Notes
    -----
    Greedy: candidates are tested in batches of growing size (each batch one vectorised
    sampling at spacing <= resolution / 2), stopping at the first segment that fails.
    O(k + sum of the tested segment lengths / resolution) for k waypoints.
    """
    gm = _as_grid_map(grid_map)
    if not isinstance(path, PlannedPath):
        raise InputError(f"path must be a PlannedPath from plan_path, got {type(path).__name__}")
    if path.explored.shape != gm.shape:
        raise InputError(
            f"the path was planned on a {path.explored.shape} grid, not this "
            f"{gm.shape} map; pass the map it was planned on"
        )
    radius = path.radius if radius is None else _real(radius, "radius", strict=False)
    clear = gm.clearance()
    if path.min_clearance < radius or gm.occupied[path.cells[:, 0], path.cells[:, 1]].any():
        raise InputError(
            f"the path comes within {path.min_clearance:g} m of an obstacle, less than the "
            f"radius {radius:g} m; plan it for this radius first"
        )
    mult = _weights(clear, path.preferred_radius, path.preferred_weight)
    pts = path.waypoints
    k = pts.shape[0]
    _, unit_cost = _scan_segments(gm, clear, mult, pts[:-1], pts[1:])
    cum = np.concatenate([[0.0], np.cumsum(unit_cost)])
    keep = [0]
    worst_kept = [float(clear[path.cells[0, 0], path.cells[0, 1]])]
    costs = []
    i = 0
    while i < k - 1:
        j_best = i + 1
        batch = 16
        lo = i + 1
        best = None
        while lo <= k - 1:
            cand = np.arange(lo, min(k - 1, lo + batch - 1) + 1)
            seg_min, seg_cost = _scan_segments(
                gm, clear, mult, np.full(cand.size, pts[i]), pts[cand]
            )
            good = (
                (seg_min >= radius)
                & (seg_min > 0)
                & (seg_cost <= cum[cand] - cum[i] + 1e-9 * (1.0 + cum[cand]))
            )
            fail = np.flatnonzero(~good)
            stop = int(fail[0]) if fail.size else cand.size
            if stop > 0:
                j_best = int(cand[stop - 1])
                best = (float(seg_min[stop - 1]), float(seg_cost[stop - 1]))
            if fail.size:
                break
            lo = int(cand[-1]) + 1
            batch *= 2
        if best is None:  # the original step itself (always valid, see the check above)
            seg_min, seg_cost = _scan_segments(gm, clear, mult, pts[i : i + 1], pts[i + 1 : i + 2])
            best = (float(seg_min[0]), float(seg_cost[0]))
        keep.append(j_best)
        worst_kept.append(best[0])
        costs.append(best[1])
        i = j_best
    idx = np.array(keep)
    new_pts = pts[idx]
    return PlannedPath(
        waypoints=new_pts,
        cells=path.cells[idx],
        length=float(np.abs(np.diff(new_pts)).sum()),
        cost=float(np.sum(costs)),
        clearance=path.clearance[idx],
        min_clearance=float(min(worst_kept)),
        explored=path.explored,
        expanded=path.expanded,
        radius=radius,
        preferred_radius=path.preferred_radius,
        preferred_weight=path.preferred_weight,
        connectivity=path.connectivity,
        heuristic=path.heuristic,
        method=path.method.split("+")[0] + "+shortcut",
    )


# ----------------------------------------------------------------------- speed profile


@dataclass(frozen=True, eq=False)
class SpeedProfile:
    """A timed trajectory along a polyline. Unpacks as ``t, p, v = profile``.

    Attributes
    ----------
    timepts : ndarray, shape (T,)
        Sample times ``0, dt, 2 dt, ...``; the last sample is at or just after arrival.
    positions : ndarray of complex, shape (T,)
    velocities : ndarray of complex, shape (T,)
        The exact derivative of the position at each sample (0 after arrival).
    corner_speeds : ndarray, shape (k,)
        The speed at every (de-duplicated) waypoint; 0 at start and goal.
    duration : float
        Arrival time at the goal.
    speed, max_accel, dt : float
        The parameters.
    """

    timepts: np.ndarray = field(repr=False)
    positions: np.ndarray = field(repr=False)
    velocities: np.ndarray = field(repr=False)
    corner_speeds: np.ndarray = field(repr=False)
    duration: float
    speed: float
    max_accel: float
    dt: float

    def __iter__(self):
        return iter((self.timepts, self.positions, self.velocities))

    def summary(self) -> str:
        """One line: duration, samples and the slowest corner."""
        inner = self.corner_speeds[1:-1]
        slow = f", slowest corner {inner.min():.3g} m/s" if inner.size else ""
        return (
            f"speed profile: {self.duration:.4g} s, {self.timepts.size} samples at dt = "
            f"{self.dt:g} s, cruise {self.speed:g} m/s, max accel {self.max_accel:g} m/s^2"
            f"{slow}"
        )

    def to_dict(self) -> dict:
        """JSON-safe form; points as ``[x, y]`` pairs."""
        return {
            "timepts": self.timepts.tolist(),
            "positions": [[z.real, z.imag] for z in self.positions.tolist()],
            "velocities": [[z.real, z.imag] for z in self.velocities.tolist()],
            "corner_speeds": self.corner_speeds.tolist(),
            "duration": self.duration,
            "speed": self.speed,
            "max_accel": self.max_accel,
            "dt": self.dt,
        }


def _as_waypoints(waypoints: PlannedPath | ArrayLike) -> np.ndarray:
    if isinstance(waypoints, PlannedPath):
        return waypoints.waypoints
    pts = as_complex_vector(waypoints, "waypoints")
    if pts.size == 0:
        raise InputError("waypoints: need at least one point")
    return pts


def speed_profile(
    waypoints: PlannedPath | ArrayLike, *, speed: float, max_accel: float, dt: float
) -> SpeedProfile:
    """Cruise along the polyline, slowing down at corners; sampled every ``dt``.

    Parameters
    ----------
    waypoints : PlannedPath or array_like of complex
        The polyline, start first (repeated points are dropped).
    speed : float
        Cruise speed (m/s, > 0).
    max_accel : float
        Acceleration limit (m/s², > 0).
    dt : float
        Sampling interval (s, > 0).

    Returns
    -------
    SpeedProfile
        Unpacks as ``timepts, positions, velocities``.

    Notes
    -----
    The scheme: the robot starts and stops at rest. At an interior waypoint where the
    direction turns by an angle θ, the velocity jumps from ``v·u_in`` to ``v·u_out``, a
    change of ``2 v sin(θ/2)``; the speed there is capped at
    ``min(speed, max_accel·dt / (2 sin(θ/2)))``, so the turn, spread over one sample
    interval, needs at most ``max_accel``. Along the segments the speed follows the
    trapezoidal envelope ``v(s) = min(speed, min_k sqrt(c_k² + 2·max_accel·|s - s_k|))``
    over the corner caps ``c_k`` at arclengths ``s_k`` (found with two cumulative minima),
    so the tangential acceleration never exceeds ``max_accel``. Each segment is then
    accelerate / cruise / decelerate in closed form, and samples are placed analytically.
    Sample-to-sample velocity differences are within ``max_accel·dt`` on straight runs
    and within ``2·max_accel·dt`` across a corner (turn plus tangential change).
    O(k + T) for k waypoints and T samples.

    A raw grid path turns by 45° every few cells, and each turn caps the speed near
    ``max_accel·dt``; run :func:`shortcut` first for a path with few, real corners.

    Examples
    --------
    >>> prof = speed_profile([0, 4], speed=1.0, max_accel=1.0, dt=0.5)
    >>> prof.duration  # 1 s up to speed (0.5 m), 3 m cruising, 1 s down (0.5 m)
    5.0
    >>> t, p, v = prof
    >>> complex(p[-1]), float(abs(v).max()), t.size
    ((4+0j), 1.0, 11)
    """
    speed = _real(speed, "speed")
    accel = _real(max_accel, "max_accel")
    dt = _real(dt, "dt")
    pts = _as_waypoints(waypoints)
    if pts.size > 1:
        keep = np.concatenate([[True], np.abs(np.diff(pts)) > 0])
        pts = pts[keep]
    k = pts.size
    if k == 1:
        zero = np.zeros(1)
        return SpeedProfile(zero, pts.copy(), zero.astype(complex), zero, 0.0, speed, accel, dt)

    delta = np.diff(pts)
    seg_len = np.abs(delta)
    unit = delta / seg_len
    s_at = np.concatenate([[0.0], np.cumsum(seg_len)])
    cap = np.full(k, speed)
    cap[0] = cap[-1] = 0.0
    turn = np.abs(unit[1:] - unit[:-1])  # 2 sin(θ/2) at the interior waypoints
    with np.errstate(divide="ignore"):
        cap[1:-1] = np.minimum(speed, np.where(turn > 1e-12, accel * dt / turn, np.inf))
    # v_k² = min_j (c_j² + 2a|s_k - s_j|): a forward and a backward cumulative minimum.
    fwd = 2 * accel * s_at + np.minimum.accumulate(cap**2 - 2 * accel * s_at)
    bwd = -2 * accel * s_at + np.minimum.accumulate((cap**2 + 2 * accel * s_at)[::-1])[::-1]
    v_at = np.sqrt(np.maximum(np.minimum(fwd, bwd), 0.0))

    v0, v1 = v_at[:-1], v_at[1:]
    peak = np.minimum(speed, np.sqrt(0.5 * (v0**2 + v1**2) + accel * seg_len))
    peak = np.maximum(peak, np.maximum(v0, v1))  # rounding: the envelope guarantees this
    d_up = (peak**2 - v0**2) / (2 * accel)
    d_down = (peak**2 - v1**2) / (2 * accel)
    d_cruise = np.maximum(seg_len - d_up - d_down, 0.0)
    t_up = (peak - v0) / accel
    t_cruise = d_cruise / peak
    t_down = (peak - v1) / accel

    # Three phases per segment: (start time, start arclength in segment, speed, accel).
    m = k - 1
    ph_dur = np.column_stack([t_up, t_cruise, t_down]).ravel()
    ph_s = np.column_stack([np.zeros(m), d_up, d_up + d_cruise]).ravel()
    ph_v = np.column_stack([v0, peak, peak]).ravel()
    ph_a = np.tile([accel, 0.0, -accel], m)
    ph_seg = np.repeat(np.arange(m), 3)
    ph_t = np.concatenate([[0.0], np.cumsum(ph_dur)])
    duration = float(ph_t[-1])

    n = max(1, math.ceil(duration / dt - 1e-9)) + 1
    timepts = dt * np.arange(n)
    ph = np.clip(np.searchsorted(ph_t, timepts, side="right") - 1, 0, 3 * m - 1)
    tau = np.clip(timepts - ph_t[ph], 0.0, ph_dur[ph])
    along = ph_s[ph] + ph_v[ph] * tau + 0.5 * ph_a[ph] * tau**2
    vel = np.maximum(ph_v[ph] + ph_a[ph] * tau, 0.0)
    seg = ph_seg[ph]
    along = np.minimum(along, seg_len[seg])
    positions = pts[seg] + unit[seg] * along
    velocities = unit[seg] * vel
    done = timepts >= duration
    positions[done] = pts[-1]
    velocities[done] = 0.0
    return SpeedProfile(timepts, positions, velocities, v_at, duration, speed, accel, dt)


def node_velocities(waypoints: PlannedPath | ArrayLike, dt: float) -> np.ndarray:
    """The paper's eq. 16: velocity = difference of consecutive path nodes / ``dt``.

    Parameters
    ----------
    waypoints : PlannedPath or array_like of complex, shape (k,)
    dt : float
        Time per node (s, > 0).

    Returns
    -------
    ndarray of complex, shape (k - 1,)
        ``(p[k+1] - p[k]) / dt``: the leaders' commanded velocity while moving from node
        k to node k + 1. Its magnitude jumps between ``resolution/dt`` and
        ``sqrt(2)·resolution/dt`` on a grid path and changes direction instantly at
        corners; :func:`speed_profile` is the smooth alternative.

    Notes
    -----
    O(k).

    Examples
    --------
    >>> node_velocities([0, 1, 1 + 1j], dt=0.5)
    array([2.+0.j, 0.+2.j])
    """
    dt = _real(dt, "dt")
    return np.diff(_as_waypoints(waypoints)) / dt
