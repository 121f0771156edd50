"""Expected ranges ``z*`` on an occupancy grid: an exact oracle, a baseline and a fast caster.

What a ray measures
-------------------
A ray starts at the sensor position and runs along ``theta + angle`` (world
frame). Its range is the distance to the point where it *enters* the first
occupied cell (``grid.occupied``; unknown cells are transparent), capped at
``max_range``. A ray that leaves the map without a hit returns ``max_range``,
and a sensor inside an occupied cell returns 0. Cells follow the
``[row, col]`` convention of :mod:`labkit.grid`, origin yaw included.

Conventions at the edges (shared by every caster here)
------------------------------------------------------
* All work happens in the grid frame in units of cells: the sensor sits at
  ``(u, v) = R(-yaw) (p - origin) / resolution`` and the ray direction is
  ``(cos, sin)(theta - yaw + angle)``, formed by the angle-addition formula.
  A point belongs to cell ``(floor(v), floor(u))``; the map is the
  half-open box ``[0, W) x [0, H)``.
* A direction component below ``1e-12`` in magnitude is snapped to 0, so
  that ``cos(pi / 2)`` does not tip a ray running along a cell boundary
  into the neighbouring column.
* The ray parameter of a cell boundary ``b`` is ``(b - u) * (1 / dx)``
  everywhere, so the casters round identically. On an exact corner
  crossing the x step is taken first: a ray that touches an occupied cell
  at its corner hits it.

Three casters
-------------
:func:`raycast_exact`
    Exact grid traversal (Amanatides & Woo, 1987) as a plain Python loop:
    the oracle, slow (about a microsecond per cell crossed).
:func:`raycast_marching_baseline`
    Fixed-step ray marching vectorised over all rays with numpy: what one
    writes first; accurate to one step.
:class:`Raycaster`
    Sphere tracing on a distance transform of the occupied cells, finished
    by the same exact traversal as the oracle near obstacles, and reusing
    the free discs found by the previous beam of the same pose (numba,
    single thread). It returns the oracle's ranges to rounding.

References
----------
Amanatides, J. and Woo, A., "A fast voxel traversal algorithm for ray
tracing", Eurographics 1987. Probabilistic Robotics, section 6.3 (the
expected range ``z*`` of Table 6.1). Walsh, C. and Karaman, S., "CDDT: fast
approximate 2D ray casting for accelerated localization", ICRA 2018 (the
distance-transform ray marching of range_libc).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from numba import njit
from numpy.typing import NDArray

from labkit._checks import FloatArray, as_batch, as_vector, positive
from labkit.errors import InputError
from labkit.grid import OccupancyGrid

__all__ = [
    "Raycaster",
    "benchmark_raycast",
    "clearance_field",
    "make_benchmark_map",
    "random_free_poses",
    "raycast_exact",
    "raycast_marching_baseline",
]

_SNAP = 1e-12  # direction components below this are exactly 0
_MARGIN = 1e-3  # [cells] taken off every clearance, so float32 rounding never overshoots
_MAX_DISCS = 64  # free discs remembered from one beam for the next
_JUMP = 0.5  # [cells] clearances are 0 or >= 1 - _MARGIN: jump on any positive one


# --------------------------------------------------------------------------- inputs


def _check_inputs(
    grid: OccupancyGrid, sensor_poses: Any, angles: Any, max_range: float
) -> tuple[FloatArray, FloatArray, float]:
    """Validate the public arguments; return poses (N, 3), angles (K,), max_range."""
    if not isinstance(grid, OccupancyGrid):
        msg = f"grid must be an OccupancyGrid, got {type(grid).__name__}"
        raise InputError(msg)
    poses = as_batch(sensor_poses, "sensor_poses", 3)
    beams = as_vector(angles, "angles")
    return poses, beams, positive(max_range, "max_range")


def _grid_frame(
    grid: OccupancyGrid, poses: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Sensor positions ``u, v`` [cells] and ``cos, sin`` of the heading in the grid frame, (N,)."""
    x0, y0, yaw = (float(a) for a in grid.origin)
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = poses[:, 0] - x0, poses[:, 1] - y0
    u = (c * dx + s * dy) / grid.resolution
    v = (-s * dx + c * dy) / grid.resolution
    heading = poses[:, 2] - yaw
    return u, v, np.cos(heading), np.sin(heading)


# --------------------------------------------------------------------------- oracle


def _snap(d: float) -> float:
    """Return ``d``, or 0.0 when ``|d| < 1e-12`` (see the module docstring)."""
    return 0.0 if abs(d) < _SNAP else d


def _inverse(d: float) -> float:
    """``1 / d``, or 0.0 for ``d == 0`` (such an axis is never crossed)."""
    return 1.0 / d if d != 0.0 else 0.0


def _clip_to_box(
    u: float, v: float, dx: float, dy: float, w: int, h: int, t_max: float
) -> tuple[float, float]:
    """``[t0, t1]``: the part of the ray ``[0, t_max]`` inside the box ``[0, W) x [0, H)``."""
    t0, t1 = 0.0, t_max
    for p, d, size in ((u, dx, w), (v, dy, h)):
        if d == 0.0:
            if not 0.0 <= p < size:
                return 1.0, 0.0  # parallel to the box and outside it: empty
        else:
            inv = _inverse(d)
            ta, tb = (0.0 - p) * inv, (size - p) * inv
            t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    return t0, t1


def _next_boundary(p: float, cell: int, d: float) -> float:
    """Ray parameter at which the coordinate ``p + t d`` leaves ``cell`` (inf when ``d == 0``)."""
    if d > 0.0:
        return (cell + 1 - p) * _inverse(d)
    if d < 0.0:
        return (cell - p) * _inverse(d)
    return math.inf


def _exact_one(
    occ: NDArray[np.bool_], u: float, v: float, dx: float, dy: float, t_max: float
) -> float:
    """Return the range [cells] of one ray by exact traversal, ``-1.0`` for no hit by ``t_max``."""
    h, w = occ.shape
    t, t1 = _clip_to_box(u, v, dx, dy, w, h, t_max)
    if t >= t1:
        return -1.0
    col = min(max(math.floor(u + t * dx), 0), w - 1)
    row = min(max(math.floor(v + t * dy), 0), h - 1)
    step_c, step_r = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
    while True:
        if occ[row, col]:
            return t
        t_col, t_row = _next_boundary(u, col, dx), _next_boundary(v, row, dy)
        if t_col <= t_row:  # x first on a corner tie
            t, col = max(t, t_col), col + step_c
        else:
            t, row = max(t, t_row), row + step_r
        if t >= t1:
            return -1.0


def raycast_exact(
    grid: OccupancyGrid, sensor_poses: Any, angles: Any, max_range: float
) -> FloatArray:
    """Compute expected ranges by exact cell traversal (Amanatides & Woo): the slow oracle.

    Parameters
    ----------
    grid : OccupancyGrid
        Occupied cells (``grid.occupied``) stop rays; unknown cells do not.
    sensor_poses : (N, 3) array_like [m, m, rad]
        Sensor (laser) poses in the world frame.
    angles : (K,) array_like [rad]
        Beam angles in the sensor frame.
    max_range : float [m]
        Cap on every range, > 0.

    Returns
    -------
    (N, K) ndarray of float64 [m]
        Distance to where each ray enters its first occupied cell, or
        ``max_range`` when there is none within ``max_range`` or the ray
        leaves the map; 0 for a sensor inside an occupied cell.

    Raises
    ------
    InputError
        Wrong shapes, non-finite poses or angles, ``max_range <= 0``.

    References
    ----------
    Amanatides and Woo (1987); Probabilistic Robotics section 6.3 (``z*``).

    Examples
    --------
    >>> occ = np.zeros((20, 20), bool); occ[:, 15] = True  # wall at x = 1.5 m
    >>> grid = OccupancyGrid.from_occupied(occ, 0.1)
    >>> raycast_exact(grid, [[0.25, 1.0, 0.0]], [0.0, np.pi], 3.0).round(12).tolist()
    [[1.25, 3.0]]
    """
    poses, beams, max_range = _check_inputs(grid, sensor_poses, angles, max_range)
    occ, res = grid.occupied, grid.resolution
    u, v, cp, sp = _grid_frame(grid, poses)
    ca, sa = np.cos(beams), np.sin(beams)
    out = np.full((poses.shape[0], beams.shape[0]), max_range)
    for i in range(poses.shape[0]):
        for k in range(beams.shape[0]):
            dx = _snap(float(cp[i] * ca[k] - sp[i] * sa[k]))
            dy = _snap(float(sp[i] * ca[k] + cp[i] * sa[k]))
            t = _exact_one(occ, float(u[i]), float(v[i]), dx, dy, max_range / res)
            if t >= 0.0:
                out[i, k] = min(t * res, max_range)
    return out


# --------------------------------------------------------------------------- baseline


def raycast_marching_baseline(
    grid: OccupancyGrid,
    sensor_poses: Any,
    angles: Any,
    max_range: float,
    step: float | None = None,
) -> FloatArray:
    """Compute expected ranges by fixed-step ray marching over all rays at once (numpy baseline).

    Every ray is sampled at ``0, step, 2 step, ...``; its range is the first
    sample lying in an occupied cell, so it exceeds the exact range by less
    than ``step`` (and a ray may slip through a corner thinner than a step).

    Parameters
    ----------
    grid, sensor_poses, angles, max_range
        As in :func:`raycast_exact`.
    step : float [m], optional
        Marching step, > 0; default half the grid resolution.

    Returns
    -------
    (N, K) ndarray of float64 [m]

    Raises
    ------
    InputError
        As :func:`raycast_exact`, and for ``step <= 0``.

    References
    ----------
    Probabilistic Robotics section 6.3.
    """
    poses, beams, max_range = _check_inputs(grid, sensor_poses, angles, max_range)
    h = grid.resolution / 2.0 if step is None else positive(step, "step")
    rows, cols = grid.shape
    # one transparent cell of padding, so that clipped samples never hit
    occ = np.pad(grid.occupied, 1).ravel()
    u, v, cp, sp = _grid_frame(grid, poses)
    dx = (cp[:, None] * np.cos(beams) - sp[:, None] * np.sin(beams)).ravel()
    dy = (sp[:, None] * np.cos(beams) + cp[:, None] * np.sin(beams)).ravel()
    u0, v0 = np.repeat(u, beams.shape[0]), np.repeat(v, beams.shape[0])
    out = np.full(u0.shape, max_range)
    live = np.arange(u0.shape[0])
    h_cells = h / grid.resolution
    for n in range(int(math.floor(max_range / h)) + 1):
        # every live ray: is the sample n h along it in an occupied cell?
        t = n * h_cells
        c = np.clip(np.floor(u0[live] + t * dx[live]), -1, cols) + 1
        r = np.clip(np.floor(v0[live] + t * dy[live]), -1, rows) + 1
        hit = occ[(r * (cols + 2) + c).astype(np.intp)]
        out[live[hit]] = n * h
        live = live[~hit]
        if live.size == 0:
            break
    return out.reshape(poses.shape[0], beams.shape[0])


# --------------------------------------------------------------------------- fast caster


def clearance_field(occupied: NDArray[np.bool_]) -> NDArray[np.float32]:
    """Sphere-tracing step [cells] of every cell: -1 on occupied cells.

    The value is the smallest distance from any point of the closed cell to
    any point of an occupied (closed) cell, less a margin of 1e-3 cells:
    the square-to-square distance ``sqrt((|dr|-1)_+^2 + (|dc|-1)_+^2)``
    minimised over occupied cells, which is the Euclidean distance transform
    of the occupied mask dilated by one cell (3 x 3). Cells touching an
    occupied cell get 0.

    Parameters
    ----------
    occupied : (H, W) ndarray of bool

    Returns
    -------
    (H, W) ndarray of float32 [cells]
        Capped at ``H + W`` when nothing is occupied.
    """
    occ = np.asarray(occupied, dtype=bool)
    cap = np.float32(occ.shape[0] + occ.shape[1])
    if not occ.any():
        return np.full(occ.shape, cap, dtype=np.float32)
    near = cv2.dilate(occ.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    dist = cv2.distanceTransform(np.where(near, 0, 255).astype(np.uint8),
                                 cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    safe = np.clip(dist - np.float32(_MARGIN), np.float32(0.0), cap)
    return np.where(occ, np.float32(-1.0), safe).astype(np.float32)


@njit(cache=True)
def _boundary_nb(p: float, cell: int, d: float, inv: float) -> float:  # pragma: no cover
    """As :func:`_next_boundary`, same arithmetic (so the same rounding)."""
    if d > 0.0:
        return (cell + 1 - p) * inv
    if d < 0.0:
        return (cell - p) * inv
    return np.inf


@njit(cache=True)
def _clip_nb(u: float, v: float, dx: float, dy: float, ix: float, iy: float,
             w: int, h: int, t_max: float) -> tuple[float, float]:  # pragma: no cover
    """As :func:`_clip_to_box`."""
    t0, t1 = 0.0, t_max
    if dx == 0.0:
        if not (u >= 0.0 and u < w):
            return 1.0, 0.0
    else:
        ta, tb = (0.0 - u) * ix, (w - u) * ix
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    if dy == 0.0:
        if not (v >= 0.0 and v < h):
            return 1.0, 0.0
    else:
        ta, tb = (0.0 - v) * iy, (h - v) * iy
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    return t0, t1


@njit(cache=True)
def _reuse_discs_nb(discs: FloatArray, n: int, dx: float, dy: float, t: float
                    ) -> tuple[float, int]:  # pragma: no cover
    """Advance ``t`` along the ray through the chain of free discs of the previous beam.

    Disc ``j`` has centre ``discs[j, :2]`` (the centre of a cell the
    previous beam jumped from, relative to the sensor) and squared radius
    ``r^2 = discs[j, 2]`` (the cell's clearance plus half a cell); nothing
    occupied lies inside it.
    Where the ray passes at distance ``e < r`` from the centre, it crosses
    the disc on ``along +- sqrt(r^2 - e^2)`` (the exact chord: one square
    root costs less than the sphere-tracing steps a shorter chord leaves;
    its rounding is far inside the 1e-3 cell margin of the clearances).
    Returns the new ``t`` and how many leading discs were used (they stay
    valid for the next beam).
    """
    m = 0
    while m < n:
        along = discs[m, 0] * dx + discs[m, 1] * dy
        across = discs[m, 0] * dy - discs[m, 1] * dx
        e2 = across * across
        if e2 >= discs[m, 2]:
            break
        half = math.sqrt(discs[m, 2] - e2)
        if along - half > t:  # a gap: the chain of free space ends
            break
        t = max(t, along + half)
        m += 1
    return t, m


@njit(cache=True)
def _traverse_nb(field: NDArray[np.float32], u: float, v: float, dx: float, dy: float,
                 ix: float, iy: float, t: float, t1: float,
                 row: int, col: int) -> tuple[float, int]:  # pragma: no cover
    """Exact traversal (as :func:`_exact_one`) from cell ``(row, col)`` at ``t``.

    Returns ``(t, status)``: status 1 = entered an occupied cell at ``t``;
    0 = reached ``t1`` without a hit; 2 = entered a cell of clearance
    ``s > 0``, and ``t`` is already advanced by ``s`` (sphere tracing
    resumes from there, which also guarantees progress).
    """
    step_c = 1 if dx > 0.0 else (-1 if dx < 0.0 else 0)
    step_r = 1 if dy > 0.0 else (-1 if dy < 0.0 else 0)
    t_col, t_row = _boundary_nb(u, col, dx, ix), _boundary_nb(v, row, dy, iy)
    while True:
        if t_col <= t_row:  # x first on a corner tie, as the oracle
            t, col = max(t, t_col), col + step_c
            t_col = _boundary_nb(u, col, dx, ix)
        else:
            t, row = max(t, t_row), row + step_r
            t_row = _boundary_nb(v, row, dy, iy)
        if t >= t1:
            return t, 0
        s = field[row, col]
        if s < 0.0:
            return t, 1
        if s >= _JUMP:
            return t + s, 2


@njit(cache=True)
def _cast_pose_nb(field: NDArray[np.float32], u: float, v: float, cp: float, sp: float,
                  ca: FloatArray, sa: FloatArray, t_max: float, discs: FloatArray,
                  out: FloatArray) -> None:  # pragma: no cover
    """Ranges [cells] of every beam of one sensor pose into ``out`` (K,); -1.0 for no hit.

    Per beam, the straightforward loop it implements::

        t = where the ray enters the map, advanced through the previous
            beam's free discs
        while t < t1:
            s = field[cell(t)]           # no occupied point within s of cell(t)
            if s < 0:  return t          # inside an occupied cell
            if s > 0:  t += s            # sphere tracing (remember the disc)
            else:      exact traversal, cell by cell, until a hit or s > 0
    """
    h, w = field.shape
    inside = u >= 0.0 and u < w and v >= 0.0 and v < h  # discs are relative to the sensor
    n_discs = 0
    for k in range(ca.shape[0]):
        dx = cp * ca[k] - sp * sa[k]
        dy = sp * ca[k] + cp * sa[k]
        dx = 0.0 if abs(dx) < _SNAP else dx
        dy = 0.0 if abs(dy) < _SNAP else dy
        ix = 1.0 / dx if dx != 0.0 else 0.0
        iy = 1.0 / dy if dy != 0.0 else 0.0
        t, t1 = _clip_nb(u, v, dx, dy, ix, iy, w, h, t_max)
        m = 0
        if inside:
            t, m = _reuse_discs_nb(discs, n_discs, dx, dy, t)
        record, hit = inside, -1.0
        while t < t1:
            px, py = t * dx, t * dy
            # int() truncates towards 0, which equals max(floor(.), 0) above -1:
            # every point of [t0, t1] is inside the box, up to rounding
            col = min(int(u + px), w - 1)
            row = min(int(v + py), h - 1)
            s = field[row, col]
            if s >= _JUMP:
                if record and m < discs.shape[0]:
                    # the disc of radius s + 1/2 about the cell centre is free: each
                    # of its points is within s of a point of the cell
                    r = s + 0.5
                    discs[m, 0], discs[m, 1], discs[m, 2] = col + 0.5 - u, row + 0.5 - v, r * r
                    m += 1
                t += s
                continue
            if s < 0.0:
                hit = t
                break
            record = False  # discs past a traversal do not chain from the sensor
            t, status = _traverse_nb(field, u, v, dx, dy, ix, iy, t, t1, row, col)
            if status != 2:
                hit = t if status == 1 else -1.0
                break
        out[k] = hit
        n_discs = m


@njit(cache=True)
def _cast_all_nb(field: NDArray[np.float32], u: FloatArray, v: FloatArray,
                 cp: FloatArray, sp: FloatArray, ca: FloatArray, sa: FloatArray,
                 res: float, max_range: float, out: FloatArray) -> None:  # pragma: no cover
    """Fill ``out[i, k]`` with the range [m] of pose ``i``, beam ``k``."""
    t_max = max_range / res
    discs = np.empty((_MAX_DISCS, 3))
    row = np.empty(ca.shape[0])
    for i in range(u.shape[0]):
        _cast_pose_nb(field, u[i], v[i], cp[i], sp[i], ca, sa, t_max, discs, row)
        for k in range(ca.shape[0]):
            out[i, k] = max_range if row[k] < 0.0 else min(row[k] * res, max_range)


class Raycaster:
    """Fast expected ranges on a fixed grid (sphere tracing + exact traversal, numba).

    Parameters
    ----------
    grid : OccupancyGrid
        The map; its occupied cells are turned into a clearance field once.
    max_range : float [m]
        Cap on every range, > 0.

    Raises
    ------
    InputError
        ``grid`` is not an OccupancyGrid, ``max_range <= 0``.

    Notes
    -----
    Each ray jumps through free space by the clearance of its current cell
    (:func:`clearance_field`), then crosses the cells next to obstacles with
    the oracle's exact traversal, so the ranges equal :func:`raycast_exact`
    up to rounding. Consecutive beams of one pose share work: the free discs
    that beam ``k`` jumped through also clear most of beam ``k + 1``, which
    halves the number of map lookups. Single-threaded; the first call after
    installation compiles (then cached on disk).

    Measured on the 384 x 384 benchmark map (:func:`benchmark_raycast`, 1000
    poses x 360 beams, 3.5 m): about 13 M rays/s of CPU time (27 ms per
    call) on the 2-core development machine (the goal was 20 M), 100 % of
    rays equal to the oracle; on ROBOTIS' turtlebot3_world map, where most
    rays end on a nearby wall, about 9 M rays/s. Per ray it checks about 5
    remembered discs and makes about 2.4 dependent map lookups; the loop is
    bound by the latency of those lookups and by mispredicted loop exits,
    not by memory or arithmetic. Tried and measured without gain: a
    one-byte field (147 kB instead of 590 kB), 2 to 8 rays marched in
    lockstep, and longer (square-root or cell-box) sphere steps, whose extra
    latency costs more than the steps they save.

    Examples
    --------
    >>> occ = np.zeros((20, 20), bool); occ[:, 15] = True
    >>> rc = Raycaster(OccupancyGrid.from_occupied(occ, 0.1), max_range=3.0)
    >>> rc.cast([[0.25, 1.0, 0.0]], [0.0, np.pi]).round(12).tolist()
    [[1.25, 3.0]]
    """

    def __init__(self, grid: OccupancyGrid, max_range: float) -> None:
        if not isinstance(grid, OccupancyGrid):
            msg = f"grid must be an OccupancyGrid, got {type(grid).__name__}"
            raise InputError(msg)
        self.grid = grid
        self.max_range = positive(max_range, "max_range")
        self._field = np.ascontiguousarray(clearance_field(grid.occupied))

    def cast(self, sensor_poses: Any, angles: Any) -> FloatArray:
        """Compute the expected range of every beam from every sensor pose.

        Parameters
        ----------
        sensor_poses : (N, 3) array_like [m, m, rad]
            Sensor (laser) poses in the world frame.
        angles : (K,) array_like [rad]
            Beam angles in the sensor frame; ordered beams run fastest.

        Returns
        -------
        (N, K) ndarray of float64 [m]
            As :func:`raycast_exact`.

        Raises
        ------
        InputError
            Wrong shapes, non-finite poses or angles.

        References
        ----------
        Probabilistic Robotics section 6.3 (``z*`` of Table 6.1).
        """
        poses, beams, _ = _check_inputs(self.grid, sensor_poses, angles, self.max_range)
        u, v, cp, sp = _grid_frame(self.grid, poses)
        out = np.empty((poses.shape[0], beams.shape[0]))
        _cast_all_nb(self._field, u, v, cp, sp, np.cos(beams), np.sin(beams),
                     self.grid.resolution, self.max_range, out)
        return out


# --------------------------------------------------------------------------- benchmark


def make_benchmark_map(
    seed: int = 0, shape: tuple[int, int] = (384, 384), resolution: float = 0.05,
    n_boxes: int = 60,
) -> OccupancyGrid:
    """Build a synthetic map: a 2-cell border wall and random boxes, deterministic from ``seed``.

    Parameters
    ----------
    seed : int
    shape : (H, W) cells
    resolution : float [m / cell]
    n_boxes : int
        Number of axis-aligned boxes, 2 to 24 cells a side.

    Returns
    -------
    OccupancyGrid
        Fully known (0 or 100), origin ``(0, 0, 0)``.
    """
    rng = np.random.default_rng(seed)
    h, w = shape
    occ = np.zeros(shape, dtype=bool)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    for _ in range(n_boxes):
        bh, bw = rng.integers(2, 25, size=2)
        r, c = rng.integers(0, h - bh), rng.integers(0, w - bw)
        occ[r : r + bh, c : c + bw] = True
    return OccupancyGrid.from_occupied(occ, resolution)


def random_free_poses(grid: OccupancyGrid, n: int, rng: np.random.Generator) -> FloatArray:
    """Poses ``(n, 3)`` uniform over the free cells (uniform within a cell), theta in [-pi, pi).

    A helper for benchmarks and tests; the graded version is
    ``labkit.mcl.initialize_particles_uniform``.

    Raises
    ------
    InputError
        The grid has no free cell.
    """
    rows, cols = np.nonzero(grid.free)
    if rows.size == 0:
        msg = "grid has no free cell to place poses in"
        raise InputError(msg)
    pick = rng.integers(0, rows.size, size=n)
    cells = np.stack([rows[pick] + rng.random(n), cols[pick] + rng.random(n)], axis=-1)
    xy = grid.to_world(cells - 0.5)  # to_world adds half a cell (centres)
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, size=n)])


def best_time(fn: Callable[[], object], repeats: int) -> float:
    """Best wall time [s] of ``repeats`` calls of ``fn()`` (``time.perf_counter``)."""
    best = math.inf
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def benchmark_raycast(
    seed: int = 0, n_poses: int = 1000, n_beams: int = 360, max_range: float = 3.5,
    repeats: int = 5, n_check_poses: int = 40,
) -> dict[str, float]:
    """Time :class:`Raycaster` and the numpy baseline on :func:`make_benchmark_map`.

    Parameters
    ----------
    seed : int
        Seeds the map and the poses.
    n_poses, n_beams : int
        Rays per timed call: ``n_poses * n_beams``, beams evenly spread over 2 pi.
    max_range : float [m]
    repeats : int
        Best of this many timed calls, after a warm-up call (numba compilation).
    n_check_poses : int
        The first poses whose rays are also cast with :func:`raycast_exact`,
        to measure agreement (the oracle is slow).

    Returns
    -------
    dict
        ``raycast_mrays_per_s``, ``baseline_raycast_mrays_per_s`` [million rays / s],
        ``raycast_within_one_cell`` (fraction of the checked rays within one
        resolution of the exact range), ``raycast_max_abs_error_m``.
    """
    grid = make_benchmark_map(seed)
    poses = random_free_poses(grid, n_poses, np.random.default_rng(seed + 1))
    angles = np.arange(n_beams) * (2.0 * np.pi / n_beams)
    caster = Raycaster(grid, max_range)
    fast = caster.cast(poses, angles)  # warm-up
    t_fast = best_time(lambda: caster.cast(poses, angles), repeats)
    t_base = best_time(lambda: raycast_marching_baseline(grid, poses, angles, max_range), 2)
    check = poses[:n_check_poses]
    err = np.abs(fast[: check.shape[0]] - raycast_exact(grid, check, angles, max_range))
    rays = n_poses * n_beams
    return {
        "raycast_mrays_per_s": rays / t_fast / 1e6,
        "baseline_raycast_mrays_per_s": rays / t_base / 1e6,
        "raycast_within_one_cell": float(np.mean(err <= grid.resolution)),
        "raycast_max_abs_error_m": float(err.max()),
    }
