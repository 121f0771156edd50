"""Log-odds occupancy-grid mapping with known poses (Probabilistic Robotics ch. 9).

The building blocks are the graded functions of notebook 3:

* :func:`logit` / :func:`inverse_logit` convert probabilities and log-odds;
* :func:`world_to_cell` / :func:`cell_to_world` follow the ``[row, col]``
  convention of :mod:`labkit.grid` (same arithmetic, bit for bit);
* :func:`bresenham` lists the cells of a beam;
* :func:`inverse_sensor_model` says, for each cell along a beam, whether the
  measurement makes it free, occupied or tells nothing (PR Table 9.2);
* :func:`update_log_odds` adds the evidence and clamps (PR Table 9.1);
* :func:`to_trinary` thresholds the belief the way map_server does.

:class:`OccupancyMapper` integrates whole scans with a numba kernel and, as an
oracle, with a plain per-beam Python loop (:meth:`OccupancyMapper.integrate_naive`)
built from the graded functions; both give bit-identical maps.

Beam classes (how the mapper reads ``ranges``)
----------------------------------------------
* **hit**: finite ``range_min <= z < max_range`` (and ``z > 0``): cells before the
  hit are cleared, the cells within ``alpha / 2`` of ``z`` are marked occupied;
* **max range**: ``z >= max_range`` or ``z = +inf`` (REP 117: nothing within
  range): cells up to ``max_range`` are cleared, nothing is marked occupied;
* **invalid**: ``NaN``, ``-inf``, ``z <= 0`` (the LDS-01's "no return" ``0.0``)
  and ``z < range_min``: the beam is skipped and changes nothing, because a
  zero may as well mean a dark surface right in front of the sensor.

A caller that trusts returns only up to some ``use_range < z_max`` passes
``max_range = use_range``: longer returns then become max-range beams that
clear up to ``use_range``. Notebook 3 (section 7) scores that choice, and
dropping them, against the simulator's true world (:mod:`labkit.evaluation`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from labkit._checks import (
    FloatArray,
    IntArray,
    as_float_array,
    as_last_dim,
    as_vector,
    non_negative,
    positive,
)
from labkit.errors import InputError, ScanFormatError
from labkit.grid import OccupancyGrid

__all__ = [
    "InverseSensorModel",
    "OccupancyMapper",
    "bresenham",
    "cell_to_world",
    "inverse_logit",
    "inverse_sensor_model",
    "logit",
    "to_trinary",
    "update_log_odds",
    "world_to_cell",
]

# Per-scan cell labels used by both integration paths ("occupied wins over free").
_NONE, _FREE, _OCC = 0, 1, 2
# Beam classes (see the module docstring).
_SKIP, _HIT, _MAX = 0, 1, 2


# --------------------------------------------------------------------------- probabilities


def logit(p: Any) -> FloatArray:
    """Log-odds ``log(p / (1 - p))`` of probabilities.

    Parameters
    ----------
    p : (...,) array_like, values in [0, 1]

    Returns
    -------
    (...,) ndarray of float64
        Same shape as ``p`` (0-d for a scalar); ``-inf`` at 0 and ``+inf`` at 1,
        without warnings.

    Raises
    ------
    InputError
        If ``p`` is not numeric, is NaN or lies outside [0, 1].

    References
    ----------
    Probabilistic Robotics, eq. (9.5) and Table 9.1.

    Examples
    --------
    >>> float(logit(0.5)), float(logit(1.0))
    (0.0, inf)
    """
    q = as_float_array(p, "p", finite=False)
    if np.any(np.isnan(q)) or np.any((q < 0.0) | (q > 1.0)):
        msg = f"p must be probabilities in [0, 1], got values in [{np.nanmin(q)}, {np.nanmax(q)}]"
        raise InputError(msg)
    with np.errstate(divide="ignore"):
        return np.asarray(np.log(q) - np.log1p(-q), dtype=np.float64)


def inverse_logit(log_odds: Any) -> FloatArray:
    """Probabilities ``1 / (1 + exp(-l))`` of log-odds (the logistic function).

    Parameters
    ----------
    log_odds : (...,) array_like, values in [-inf, inf]

    Returns
    -------
    (...,) ndarray of float64 in [0, 1]
        Same shape (0-d for a scalar). Computed from ``exp(-|l|)`` so that no
        value overflows; ``-inf -> 0`` and ``+inf -> 1``.

    Raises
    ------
    InputError
        If ``log_odds`` is not numeric or contains NaN.

    References
    ----------
    Probabilistic Robotics, Table 9.1 (last line, recovering p from l).

    Examples
    --------
    >>> float(inverse_logit(0.0)), float(inverse_logit(-np.inf))
    (0.5, 0.0)
    """
    lo = as_float_array(log_odds, "log_odds", finite=False)
    if np.any(np.isnan(lo)):
        msg = "log_odds must not contain NaN"
        raise InputError(msg)
    e = np.exp(-np.abs(lo))  # in (0, 1]: never overflows
    return np.asarray(np.where(lo >= 0.0, 1.0 / (1.0 + e), e / (1.0 + e)), dtype=np.float64)


# --------------------------------------------------------------------------- cells


def world_to_cell(points: Any, origin: Any, resolution: float) -> IntArray:
    """Cells ``[row, col]`` containing world points (same arithmetic as :mod:`labkit.grid`).

    Parameters
    ----------
    points : (..., 2) array_like [m]
        World ``[x, y]``.
    origin : (3,) array_like [m, m, rad]
        Pose of the lower-left corner of cell ``[0, 0]`` (map_server ``origin``).
    resolution : float [m / cell]

    Returns
    -------
    (..., 2) ndarray of intp
        ``[row, col]`` with row along y and col along x (the floor of the
        coordinate in cells: a point exactly on a cell edge belongs to the
        cell that starts there); cells may lie outside the map.

    Raises
    ------
    InputError
        On a wrong shape, non-finite values or a non-positive resolution.

    References
    ----------
    Probabilistic Robotics, section 9.2 (the map as a grid of cells).

    Examples
    --------
    >>> world_to_cell([[0.26, 0.04]], (0.0, 0.0, 0.0), 0.1).tolist()
    [[0, 2]]
    """
    p = as_last_dim(points, "points", 2)
    o = _origin(origin)
    res = positive(resolution, "resolution")
    c, s = np.cos(o[2]), np.sin(o[2])
    dx, dy = p[..., 0] - o[0], p[..., 1] - o[1]
    u = (c * dx + s * dy) / res  # along x of the map frame, in cells
    v = (-s * dx + c * dy) / res  # along y of the map frame, in cells
    return np.stack([np.floor(v), np.floor(u)], axis=-1).astype(np.intp)


def cell_to_world(cells: Any, origin: Any, resolution: float) -> FloatArray:
    """World coordinates of cell centres (same arithmetic as :mod:`labkit.grid`).

    Parameters
    ----------
    cells : (..., 2) array_like of int
        ``[row, col]``.
    origin : (3,) array_like [m, m, rad]
    resolution : float [m / cell]

    Returns
    -------
    (..., 2) ndarray of float64 [m]
        ``origin + R(yaw) ((col + 0.5) res, (row + 0.5) res)``.

    Raises
    ------
    InputError
        On a wrong shape, non-finite values or a non-positive resolution.

    Examples
    --------
    >>> cell_to_world([[0, 2]], (0.0, 0.0, 0.0), 0.1).round(3).tolist()
    [[0.25, 0.05]]
    """
    rc = as_last_dim(cells, "cells", 2)
    o = _origin(origin)
    res = positive(resolution, "resolution")
    u = (rc[..., 1] + 0.5) * res
    v = (rc[..., 0] + 0.5) * res
    c, s = np.cos(o[2]), np.sin(o[2])
    return np.stack([o[0] + c * u - s * v, o[1] + s * u + c * v], axis=-1)


def _origin(origin: Any) -> FloatArray:
    o = as_float_array(origin, "origin")
    if o.shape != (3,):
        msg = f"origin must have shape (3,), got {o.shape}"
        raise InputError(msg)
    return o


def bresenham(r0: int, c0: int, r1: int, c1: int) -> IntArray:
    """Cells of the digital line from ``[r0, c0]`` to ``[r1, c1]``, both inclusive.

    One cell per step along the major axis (the one with the larger extent);
    the minor coordinate is the integer nearest to the exact line joining the
    two cell centres, and an exact tie (half way) goes to the larger index. The
    cells therefore do not depend on the direction: reversing the endpoints
    gives the same cells in reverse order. All eight octants are handled.

    Parameters
    ----------
    r0, c0 : int
        Start cell ``[row, col]``.
    r1, c1 : int
        End cell ``[row, col]``.

    Returns
    -------
    (M, 2) ndarray of intp
        ``[row, col]`` from start to end, ``M = max(|r1 - r0|, |c1 - c0|) + 1``;
        consecutive cells are 8-connected.

    Raises
    ------
    InputError
        If an argument is not an integer.

    References
    ----------
    Bresenham (1965); Probabilistic Robotics, Table 9.1 (the cells in the
    perceptual field of a beam). Compare scikit-image ``draw.line``.

    Examples
    --------
    >>> bresenham(0, 0, 2, 5)
    array([[0, 0],
           [0, 1],
           [1, 2],
           [1, 3],
           [2, 4],
           [2, 5]])
    >>> bresenham(1, 2, 0, 0).tolist()  # a tie at the middle: larger row, both ways
    [[1, 2], [1, 1], [0, 0]]
    """
    r0, c0, r1, c1 = (_as_int(v, n) for v, n in ((r0, "r0"), (c0, "c0"), (r1, "r1"), (c1, "c1")))
    dr, dc = r1 - r0, c1 - c0
    n = max(abs(dr), abs(dc))
    if n == 0:
        return np.array([[r0, c0]], dtype=np.intp)
    i = np.arange(n + 1, dtype=np.int64)
    # Straightforward loop (the error-term Bresenham computes the same cells):
    #   for i in range(n + 1):
    #       major = start + i * sign;   minor = round_half_up(i * d_minor / n)
    # floor((2 i d + n) / (2 n)) is round(i d / n) with ties up, in integers.
    if abs(dc) >= abs(dr):  # x-major (shallow): one cell per column
        cols = c0 + i * np.sign(dc)
        rows = r0 + (2 * i * dr + n) // (2 * n)
    else:  # y-major (steep): one cell per row
        rows = r0 + i * np.sign(dr)
        cols = c0 + (2 * i * dc + n) // (2 * n)
    return np.stack([rows, cols], axis=-1).astype(np.intp)


def _as_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        msg = f"{name} must be an integer cell index, got {value!r}"
        raise InputError(msg)
    return int(value)


# --------------------------------------------------------------------------- sensor model


def _log_odds(p: float) -> float:
    """``log(p / (1 - p))`` of a probability strictly inside (0, 1).

    The parameters' own arithmetic, kept apart from the graded :func:`logit`
    so that the student bundle (where :func:`logit` is the student's to
    write) can still build an :class:`InverseSensorModel`.
    """
    return math.log(p / (1.0 - p))


@dataclass(frozen=True)
class InverseSensorModel:
    """Parameters of the inverse range-sensor model (PR Table 9.2).

    Parameters
    ----------
    p_occ : float in (0, 1)
        Occupancy probability of a cell at the measured range.
    p_free : float in (0, 1)
        Occupancy probability of a cell the beam passed through.
    p_prior : float in (0, 1)
        Prior occupancy probability ``p(m_i)`` (0.5: no prior knowledge).
    alpha : float [m]
        Thickness of obstacles: cells with ``|r - z| <= alpha / 2`` are occupied.
        Keep it at least one cell wide, or walls hit at an angle get holes.

    Raises
    ------
    InputError
        Unless ``0 < p_free < p_prior < p_occ < 1`` and ``alpha > 0``.
    """

    p_occ: float = 0.7
    p_free: float = 0.4
    p_prior: float = 0.5
    alpha: float = 0.05

    def __post_init__(self) -> None:
        for name in ("p_occ", "p_free", "p_prior"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if not 0.0 < self.p_free < self.p_prior < self.p_occ < 1.0:
            msg = (
                "inverse sensor model needs 0 < p_free < p_prior < p_occ < 1, got "
                f"p_free={self.p_free}, p_prior={self.p_prior}, p_occ={self.p_occ}"
            )
            raise InputError(msg)
        object.__setattr__(self, "alpha", positive(self.alpha, "alpha"))

    @property
    def l_occ(self) -> float:
        """Log-odds of an occupied cell, ``logit(p_occ)``."""
        return _log_odds(self.p_occ)

    @property
    def l_free(self) -> float:
        """Log-odds of a free cell, ``logit(p_free)``."""
        return _log_odds(self.p_free)

    @property
    def l0(self) -> float:
        """Prior log-odds ``l_0 = logit(p_prior)``."""
        return _log_odds(self.p_prior)


_DEFAULT_ISM = InverseSensorModel()


def inverse_sensor_model(
    cell_ranges: Any, z: float, z_max: float, params: InverseSensorModel = _DEFAULT_ISM
) -> FloatArray:
    """Log-odds ``l(m_i | z)`` of the cells along one beam (PR Table 9.2).

    Parameters
    ----------
    cell_ranges : (M,) array_like [m]
        Distance ``r`` from the sensor to the centre of each cell on the beam.
    z : float [m]
        Measured range; ``z >= z_max`` (``inf`` included) is a max-range return.
    z_max : float [m]
        Maximum range of the sensor.
    params : InverseSensorModel

    Returns
    -------
    (M,) ndarray of float64
        For a hit (``z < z_max``): ``l_free`` where ``r < z - alpha/2``,
        ``l_occ`` where ``|r - z| <= alpha/2``, ``l0`` (no information) beyond.
        For a max-range return: ``l_free`` where ``r <= z_max``, ``l0`` beyond.

    Raises
    ------
    InputError
        If ``cell_ranges`` is not a finite non-negative ``(M,)`` array, ``z`` is
        NaN or negative, or ``z_max`` is not positive.

    References
    ----------
    Probabilistic Robotics, Table 9.2 (``inverse_range_sensor_model``), for the
    cells of one beam (the angular test is replaced by the beam's cells).

    Examples
    --------
    >>> inverse_sensor_model([0.5, 1.0, 1.5], 1.0, 3.5).round(3).tolist()
    [-0.405, 0.847, 0.0]
    >>> inverse_sensor_model([0.5, 3.4, 3.6], np.inf, 3.5).round(3).tolist()
    [-0.405, -0.405, 0.0]
    """
    r = as_vector(cell_ranges, "cell_ranges")
    if np.any(r < 0.0):
        msg = "cell_ranges must be non-negative distances"
        raise InputError(msg)
    zf = float(z)
    if np.isnan(zf) or zf < 0.0:
        msg = f"z must be a non-negative range (inf for max range), got {z!r}"
        raise InputError(msg)
    zm = positive(z_max, "z_max")
    out = np.full(r.shape, params.l0)
    if zf < zm:  # a hit: free before it, occupied within alpha/2 of it
        out[r < zf - params.alpha / 2] = params.l_free
        out[np.abs(r - zf) <= params.alpha / 2] = params.l_occ
    else:  # max range: only clears
        out[r <= zm] = params.l_free
    return out


def update_log_odds(
    l_prev: Any, l_ism: Any, l0: float, l_min: float = -10.0, l_max: float = 10.0
) -> FloatArray:
    """Add the evidence of one measurement to log-odds and clamp (PR Table 9.1).

    Parameters
    ----------
    l_prev : (...,) array_like
        Log-odds before the measurement.
    l_ism : (...,) array_like
        Inverse sensor model ``l(m_i | z_t, x_t)``, broadcast against ``l_prev``.
    l0 : float
        Prior log-odds.
    l_min, l_max : float
        Clamp limits, ``l_min < l_max``; they keep the map able to change its mind.

    Returns
    -------
    (...,) ndarray of float64
        ``clip(l_prev + l_ism - l0, l_min, l_max)`` (broadcast shape).

    Raises
    ------
    InputError
        On NaN inputs, shapes that do not broadcast, or ``l_min >= l_max``.

    References
    ----------
    Probabilistic Robotics, Table 9.1 (``occupancy_grid_mapping``).

    Examples
    --------
    >>> update_log_odds([0.0, 9.5], 0.85, 0.0).tolist()
    [0.85, 10.0]
    """
    lp = as_float_array(l_prev, "l_prev")
    li = as_float_array(l_ism, "l_ism")
    lz = float(as_float_array(l0, "l0"))
    lo, hi = float(l_min), float(l_max)
    if not lo < hi:
        msg = f"l_min must be smaller than l_max, got l_min={l_min!r}, l_max={l_max!r}"
        raise InputError(msg)
    try:
        total = lp + li - lz
    except ValueError as err:
        msg = f"l_prev {lp.shape} and l_ism {li.shape} do not broadcast"
        raise InputError(msg) from err
    return np.asarray(np.clip(total, lo, hi), dtype=np.float64)


def to_trinary(
    log_odds: Any, occupied_thresh: float = 0.65, free_thresh: float = 0.196
) -> NDArray[np.int8]:
    """Trinary map_server values from log-odds: 100 occupied, 0 free, -1 unknown.

    Parameters
    ----------
    log_odds : (H, W) array_like
    occupied_thresh : float in [0, 1]
        A cell with ``p > occupied_thresh`` is occupied (100).
    free_thresh : float in [0, 1], ``<= occupied_thresh``
        A cell with ``p < free_thresh`` is free (0); anything else is -1.

    Returns
    -------
    (H, W) ndarray of int8

    Raises
    ------
    InputError
        On a non-2-D or NaN input, or thresholds outside ``0 <= free <= occupied <= 1``.

    Notes
    -----
    The comparison is made in log-odds, ``l > logit(occupied_thresh)``, which is
    the same as ``p > occupied_thresh`` since the logistic function is
    increasing, but exact at the boundary: a cell whose log-odds equal
    ``logit(occupied_thresh)`` stays unknown.

    References
    ----------
    ROS map_server trinary mode; Probabilistic Robotics, Table 9.1.

    Examples
    --------
    >>> to_trinary([[3.0, 0.0, -3.0]]).tolist()
    [[100, -1, 0]]
    """
    lo = as_float_array(log_odds, "log_odds", finite=False)
    if lo.ndim != 2 or np.any(np.isnan(lo)):
        msg = f"log_odds must be a (H, W) array without NaN, got shape {lo.shape}"
        raise InputError(msg)
    occ, free = float(occupied_thresh), float(free_thresh)
    if not 0.0 <= free <= occ <= 1.0:
        msg = (
            "need 0 <= free_thresh <= occupied_thresh <= 1, "
            f"got free_thresh={free_thresh!r}, occupied_thresh={occupied_thresh!r}"
        )
        raise InputError(msg)
    out = np.full(lo.shape, -1, dtype=np.int8)
    out[lo > float(logit(occ))] = 100
    out[lo < float(logit(free))] = 0
    return out


# --------------------------------------------------------------------------- mapper


class _ScanGeometry(NamedTuple):
    """What both integration paths share: the sensor and the beam ends (internal)."""

    sensor_xy: FloatArray  # (2,) [m]
    sensor_rc: IntArray  # (2,) [row, col]
    z: FloatArray  # (K,) [m] measured ranges as given
    kind: NDArray[np.int8]  # (K,) _SKIP, _HIT or _MAX
    end_rc: IntArray  # (K, 2) [row, col] of the last cell to traverse


class OccupancyMapper:
    """Log-odds occupancy-grid mapping with known poses (PR Table 9.1).

    Parameters
    ----------
    shape : (int, int)
        ``(H, W)`` cells, ``[row, col]`` with row along y (see :mod:`labkit.grid`).
    resolution : float [m / cell]
    origin : (3,) array_like [m, m, rad]
        Pose of the lower-left corner of cell ``[0, 0]``.
    max_range : float [m]
        ``z_max`` of the inverse sensor model.
    ism : InverseSensorModel
    l_min, l_max : float
        Clamp limits of the log-odds.

    Notes
    -----
    Per scan, each beam's cells are traversed with :func:`bresenham` from the
    sensor's cell to the cell of the beam end, at ``min(z + alpha/2, max_range)``
    for a hit and at ``max_range`` for a max-range beam; the classes of beams
    are listed in the module docstring. Each cell is updated at most once per
    scan: occupied if any beam marks it occupied, else free if any beam
    clears it. Cells outside the map are ignored.

    Examples
    --------
    >>> m = OccupancyMapper((40, 40), 0.05, (-1.0, -1.0, 0.0), max_range=3.5)
    >>> for _ in range(4):  # four identical scans: 4 logit(0.4) < logit(0.196)
    ...     m.integrate([0.0, 0.0, 0.0], [0.51], [0.0])
    >>> m.to_grid().data[20, 20:32].tolist()  # free, then the hit at x = 0.51 m, then unknown
    [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 100, -1]
    """

    def __init__(
        self,
        shape: tuple[int, int],
        resolution: float,
        origin: Any,
        max_range: float,
        ism: InverseSensorModel = _DEFAULT_ISM,
        l_min: float = -10.0,
        l_max: float = 10.0,
    ) -> None:
        if len(shape) != 2 or any(int(n) != n or n < 1 for n in shape):
            msg = f"shape must be two positive integers (H, W), got {shape!r}"
            raise InputError(msg)
        if not isinstance(ism, InverseSensorModel):
            msg = f"ism must be an InverseSensorModel, got {type(ism).__name__}"
            raise InputError(msg)
        self._shape = (int(shape[0]), int(shape[1]))
        self._resolution = positive(resolution, "resolution")
        self._origin = _origin(origin).copy()
        self._max_range = positive(max_range, "max_range")
        self._ism = ism
        self.l_min, self.l_max = float(l_min), float(l_max)
        if not self.l_min < ism.l0 < self.l_max:
            msg = f"need l_min < l0 < l_max, got {self.l_min}, {ism.l0}, {self.l_max}"
            raise InputError(msg)
        o = self._origin
        # constants of the kernel, computed once (np.cos as in cell_to_world, bit for bit)
        self._frame = np.array(
            [o[0], o[1], np.cos(o[2]), np.sin(o[2]), self.resolution, self.max_range]
        )
        self._ism_values = np.array(
            [ism.l_occ, ism.l_free, ism.l0, ism.alpha / 2, self.l_min, self.l_max]
        )
        self._log_odds = np.full(self.shape, ism.l0, dtype=np.float64)
        self._marks = np.zeros(self.shape, dtype=np.int8)  # scratch, all _NONE between scans
        self._touched = np.empty(self.shape[0] * self.shape[1], dtype=np.int64)
        self.n_scans = 0

    # The geometry is fixed at construction (the kernel's constants depend on it).
    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` cells."""
        return self._shape

    @property
    def resolution(self) -> float:
        """Cell size [m]."""
        return self._resolution

    @property
    def origin(self) -> FloatArray:
        """``(3,)`` pose of the lower-left corner of cell ``[0, 0]`` [m, m, rad] (a copy)."""
        return self._origin.copy()

    @property
    def max_range(self) -> float:
        """``z_max`` of the inverse sensor model [m]."""
        return self._max_range

    @property
    def ism(self) -> InverseSensorModel:
        """The inverse sensor model parameters."""
        return self._ism

    @property
    def log_odds(self) -> FloatArray:
        """``(H, W)`` float64 log-odds (a read-only view; copy it to keep a snapshot)."""
        view = self._log_odds.view()
        view.flags.writeable = False
        return view

    def probabilities(self) -> FloatArray:
        """``(H, W)`` float64 occupancy probabilities ``inverse_logit(log_odds)``."""
        return inverse_logit(self._log_odds)

    def to_grid(self, occupied_thresh: float = 0.65, free_thresh: float = 0.196) -> OccupancyGrid:
        """Return the trinary map (:func:`to_trinary`) as an :class:`~labkit.grid.OccupancyGrid`."""
        data = to_trinary(self._log_odds, occupied_thresh, free_thresh)
        return OccupancyGrid(data, self.resolution, self.origin)

    def integrate(
        self,
        pose: Any,
        ranges: Any,
        angles: Any,
        sensor_offset: Any = (0.0, 0.0, 0.0),
        range_min: float = 0.0,
    ) -> None:
        """Integrate one scan taken at a known pose (numba kernel).

        Parameters
        ----------
        pose : (3,) array_like [m, m, rad]
            Robot (base) pose in the map frame.
        ranges : (K,) array_like [m]
            Measured ranges; NaN, inf and 0 allowed (see the module docstring).
        angles : (K,) array_like [rad]
            Beam angles in the sensor frame.
        sensor_offset : (3,) array_like [m, m, rad]
            Pose of the sensor in the base frame.
        range_min : float [m]
            Shorter ranges are invalid and skipped.

        Raises
        ------
        InputError, ScanFormatError
            On wrong shapes, non-finite poses or angles, or ``len(ranges) != len(angles)``.

        References
        ----------
        Probabilistic Robotics, Tables 9.1 and 9.2.
        """
        geo = self._prepare(pose, ranges, angles, sensor_offset, range_min)
        if geo is not None:
            _integrate_kernel(
                self._log_odds, self._marks, self._touched, geo.sensor_rc, geo.sensor_xy,
                geo.end_rc, geo.z, geo.kind, self._frame, self._ism_values,
            )  # fmt: skip
        self.n_scans += 1

    def integrate_naive(
        self,
        pose: Any,
        ranges: Any,
        angles: Any,
        sensor_offset: Any = (0.0, 0.0, 0.0),
        range_min: float = 0.0,
    ) -> None:
        """Integrate one scan with a per-beam Python loop (the oracle of :meth:`integrate`).

        Same parameters and result, bit for bit, as :meth:`integrate`; built from
        :func:`bresenham`, :func:`cell_to_world`, :func:`inverse_sensor_model`
        and :func:`update_log_odds`.
        """
        geo = self._prepare(pose, ranges, angles, sensor_offset, range_min)
        if geo is not None:
            self._apply_labels(self._label_cells_naive(geo))
        self.n_scans += 1

    # -- internals ------------------------------------------------------------------------

    def _label_cells_naive(self, geo: _ScanGeometry) -> NDArray[np.int8]:
        ism, h, w = self.ism, self.shape[0], self.shape[1]
        labels = np.zeros(self.shape, dtype=np.int8)
        for k in np.flatnonzero(geo.kind != _SKIP):
            cells = bresenham(
                geo.sensor_rc[0], geo.sensor_rc[1], geo.end_rc[k, 0], geo.end_rc[k, 1]
            )
            inside = (cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)
            cells = cells[inside]
            if len(cells) == 0:
                continue
            centres = cell_to_world(cells, self._origin, self.resolution)
            dx, dy = centres[:, 0] - geo.sensor_xy[0], centres[:, 1] - geo.sensor_xy[1]
            l_beam = inverse_sensor_model(np.sqrt(dx * dx + dy * dy), geo.z[k], self.max_range, ism)
            beam = np.where(l_beam == ism.l_occ, _OCC, np.where(l_beam == ism.l_free, _FREE, _NONE))
            rows, cols = cells[:, 0], cells[:, 1]
            labels[rows, cols] = np.maximum(labels[rows, cols], beam)  # occupied wins
        return labels

    def _apply_labels(self, labels: NDArray[np.int8]) -> None:
        touched = labels != _NONE
        l_ism = np.where(labels[touched] == _OCC, self.ism.l_occ, self.ism.l_free)
        self._log_odds[touched] = update_log_odds(
            self._log_odds[touched], l_ism, self.ism.l0, self.l_min, self.l_max
        )

    def _prepare(
        self, pose: Any, ranges: Any, angles: Any, sensor_offset: Any, range_min: float
    ) -> _ScanGeometry | None:
        """Check a scan and compute the beam geometry; ``None`` if it cannot touch the map."""
        x = as_float_array(pose, "pose")
        if x.shape != (3,):
            msg = f"pose must have shape (3,), got {x.shape}"
            raise InputError(msg)
        z = as_vector(ranges, "ranges", finite=False)
        a = as_vector(angles, "angles")
        if z.shape != a.shape:
            msg = f"ranges {z.shape} and angles {a.shape} must have the same length"
            raise ScanFormatError(msg)
        off = as_float_array(sensor_offset, "sensor_offset")
        if off.shape != (3,):
            msg = f"sensor_offset must have shape (3,), got {off.shape}"
            raise InputError(msg)
        z_min = non_negative(range_min, "range_min")
        # sensor pose = pose . sensor_offset (as geometry.se2_compose, unwrapped heading)
        c, s = math.cos(x[2]), math.sin(x[2])
        sx, sy = x[0] + c * off[0] - s * off[1], x[1] + s * off[0] + c * off[1]
        su, sv = self._map_coords(np.array([sx]), np.array([sy]))
        h, w = self.shape
        m = self.max_range / self.resolution + 2.0  # farther away, no beam reaches the map
        if not (-m <= su[0] <= w + m and -m <= sv[0] <= h + m):
            return None
        with np.errstate(invalid="ignore"):  # NaN compares False: invalid, no warning
            valid = (z > 0.0) & (z >= z_min)
        hit = valid & (z < self.max_range)
        kind = np.where(hit, _HIT, np.where(valid, _MAX, _SKIP)).astype(np.int8)
        d_end = np.full(z.shape, self.max_range)
        d_end[hit] = np.minimum(z[hit] + self.ism.alpha / 2, self.max_range)
        beam = (x[2] + off[2]) + a
        eu, ev = self._map_coords(sx + d_end * np.cos(beam), sy + d_end * np.sin(beam))
        end_rc = np.stack([np.floor(ev), np.floor(eu)], axis=-1).astype(np.intp)
        sensor_rc = np.array([math.floor(sv[0]), math.floor(su[0])], dtype=np.intp)
        return _ScanGeometry(np.array([sx, sy]), sensor_rc, z, kind, end_rc)

    def _map_coords(self, px: FloatArray, py: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Continuous map-frame coordinates in cells, the arithmetic of :func:`world_to_cell`."""
        ox, oy, c, s, res = self._frame[:5]
        dx, dy = px - ox, py - oy
        return (c * dx + s * dy) / res, (-s * dx + c * dy) / res


@njit(cache=True)
def _integrate_kernel(
    log_odds: FloatArray,
    marks: NDArray[np.int8],
    touched: NDArray[np.int64],
    sensor_rc: IntArray,
    sensor_xy: FloatArray,
    end_rc: IntArray,
    z: FloatArray,
    kind: NDArray[np.int8],
    frame: FloatArray,
    ism: FloatArray,
) -> None:  # pragma: no cover - compiled
    """Label the cells of every beam, then update each labelled cell once.

    The straightforward version is ``OccupancyMapper._label_cells_naive``:
    for each valid beam, the cells ``bresenham(sensor, end)`` inside the map
    get ``inverse_sensor_model(|centre - sensor|, z)``; occupied wins over free.
    """
    h, w = log_odds.shape
    ox, oy, co, so, res, z_max = frame[0], frame[1], frame[2], frame[3], frame[4], frame[5]
    l_occ, l_free, l0, half_alpha, l_min, l_max = ism[0], ism[1], ism[2], ism[3], ism[4], ism[5]
    r0, c0 = sensor_rc[0], sensor_rc[1]
    n_touched = 0
    for k in range(z.shape[0]):
        if kind[k] == _SKIP:
            continue
        dr, dc = end_rc[k, 0] - r0, end_rc[k, 1] - c0
        n = max(abs(dr), abs(dc))
        for i in range(n + 1):
            if n == 0:
                r, c = r0, c0
            elif abs(dc) >= abs(dr):  # same cells as bresenham()
                c = c0 + i * np.sign(dc)
                r = r0 + (2 * i * dr + n) // (2 * n)
            else:
                r = r0 + i * np.sign(dr)
                c = c0 + (2 * i * dc + n) // (2 * n)
            if r < 0 or r >= h or c < 0 or c >= w:
                continue
            u, v = (c + 0.5) * res, (r + 0.5) * res
            ddx = ox + co * u - so * v - sensor_xy[0]
            ddy = oy + so * u + co * v - sensor_xy[1]
            dist = np.sqrt(ddx * ddx + ddy * ddy)
            label = _NONE
            if kind[k] == _HIT:  # inverse_sensor_model, hit branch
                if dist < z[k] - half_alpha:
                    label = _FREE
                elif abs(dist - z[k]) <= half_alpha:
                    label = _OCC
            elif dist <= z_max:  # max-range branch
                label = _FREE
            if label > marks[r, c]:
                if marks[r, c] == _NONE:
                    touched[n_touched] = r * w + c
                    n_touched += 1
                marks[r, c] = label
    for j in range(n_touched):  # update_log_odds, once per labelled cell
        r, c = touched[j] // w, touched[j] % w
        l_ism = l_occ if marks[r, c] == _OCC else l_free
        log_odds[r, c] = min(max(log_odds[r, c] + l_ism - l0, l_min), l_max)
        marks[r, c] = _NONE
