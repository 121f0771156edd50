r"""Range-finder measurement models: the beam mixture and the likelihood field.

Beam mixture (Probabilistic Robotics Table 6.1)
-----------------------------------------------
A measured range ``z`` of a beam whose expected range is ``z*`` (from
:class:`labkit.raycast.Raycaster`) has density

.. math::
    p(z \mid z^*) = w_\text{hit} p_\text{hit} + w_\text{short} p_\text{short}
                  + w_\text{max} p_\text{max} + w_\text{rand} p_\text{rand},

* ``p_hit``: Gaussian ``N(z; z*, sigma_hit^2)`` normalised on ``[0, z_max]``
  (divided by ``Phi((z_max - z*)/sigma) - Phi(-z*/sigma)``);
* ``p_short``: exponential ``lambda e^{-lambda z}`` truncated to ``[0, z*]``
  (divided by ``1 - e^{-lambda z*}``; zero when ``z* = 0``);
* ``p_max``: a narrow uniform ``1 / width`` on ``[z_max - width, z_max]``;
* ``p_rand``: uniform ``1 / z_max`` on ``[0, z_max]``.

Each component, and so the mixture, integrates to one on ``[0, z_max]``
(``p_short`` only when ``z* > 0``; it is 0 for ``z* = 0``).

Valid beams (LaserScan rules)
-----------------------------
A range is *invalid* when it is NaN or infinite, below ``range_min``, above
``range_max``, or exactly 0.0 (the LDS-01 and Neato drivers' "no return"):
the valid ranges are ``[range_min, range_max]``, both ends included.
Invalid beams are skipped by every likelihood here: they add nothing,
never ``-inf``.

Likelihood field (Table 6.3)
----------------------------
:class:`DistanceField` holds, per cell, the Euclidean distance [m] from the
cell centre to the nearest occupied cell centre (OpenCV ``distanceTransform``
with the precise L2 mask), capped at ``max_distance``. An endpoint is looked
up in the cell that contains it (nearest, not bilinear); endpoints off the
map get ``max_distance``. A beam's likelihood is
``w_hit N(d; 0, sigma_hit^2) + w_rand / z_max``; max-range beams are skipped.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import cv2
import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.special import ndtr

from labkit._checks import (
    FloatArray,
    as_batch,
    as_float_array,
    as_last_dim,
    as_poses,
    as_vector,
    positive,
)
from labkit.errors import InputError, ScanFormatError
from labkit.grid import OccupancyGrid

__all__ = [
    "BEAM_DENSITIES",
    "BeamModelParams",
    "DistanceField",
    "LikelihoodFieldParams",
    "beam_endpoints",
    "beam_mixture",
    "benchmark_likelihood_field",
    "learn_beam_params",
    "likelihood_field_log_likelihood",
    "p_hit",
    "p_max",
    "p_rand",
    "p_short",
    "scan_log_likelihood",
    "subsample_beams",
    "valid_beams",
]


@dataclass(frozen=True)
class BeamModelParams:
    """Parameters of the beam mixture (Table 6.1).

    Parameters
    ----------
    w_hit, w_short, w_max, w_rand : float
        Mixture weights, non-negative, summing to one.
    sigma_hit : float [m]
    lambda_short : float [1/m]
    z_max : float [m]
        Maximum range of the sensor.
    max_width : float [m]
        Width of the ``p_max`` uniform below ``z_max``.
    range_min : float [m]
        Shorter ranges are invalid.
    """

    w_hit: float = 0.8
    w_short: float = 0.1
    w_max: float = 0.05
    w_rand: float = 0.05
    sigma_hit: float = 0.05
    lambda_short: float = 1.0
    z_max: float = 3.5
    max_width: float = 0.02
    range_min: float = 0.12

    def __post_init__(self) -> None:
        weights = (self.w_hit, self.w_short, self.w_max, self.w_rand)
        if any(not np.isfinite(w) or w < 0 for w in weights):
            msg = f"mixture weights must be non-negative, got {weights}"
            raise InputError(msg)
        if abs(sum(weights) - 1.0) > 1e-9:
            msg = f"mixture weights must sum to 1, got {sum(weights):.12g}"
            raise InputError(msg)
        for name in ("sigma_hit", "lambda_short", "z_max", "max_width"):
            positive(getattr(self, name), name)
        if not 0 <= self.range_min < self.z_max:
            msg = f"need 0 <= range_min < z_max, got {self.range_min}, {self.z_max}"
            raise InputError(msg)


@dataclass(frozen=True)
class LikelihoodFieldParams:
    """Parameters of the likelihood field (Table 6.3): ``w_hit + w_rand = 1``."""

    w_hit: float = 0.9
    w_rand: float = 0.1
    sigma_hit: float = 0.1
    z_max: float = 3.5
    range_min: float = 0.12

    def __post_init__(self) -> None:
        if min(self.w_hit, self.w_rand) < 0 or abs(self.w_hit + self.w_rand - 1.0) > 1e-9:
            msg = f"w_hit and w_rand must be >= 0 and sum to 1, got {self.w_hit}, {self.w_rand}"
            raise InputError(msg)
        positive(self.sigma_hit, "sigma_hit")
        positive(self.z_max, "z_max")


# -- the four components ----------------------------------------------------------------------
def _zz(z: Any, z_star: Any) -> tuple[FloatArray, FloatArray]:
    zz = as_float_array(z, "z", finite=False)
    zs = as_float_array(z_star, "z_star")
    try:
        return np.broadcast_arrays(zz, zs)  # type: ignore[return-value]
    except ValueError as err:
        msg = f"z {zz.shape} and z_star {zs.shape} do not broadcast"
        raise InputError(msg) from err


def p_hit(z: Any, z_star: Any, sigma_hit: float, z_max: float) -> FloatArray:
    """Gaussian around the expected range, normalised on ``[0, z_max]`` [1/m].

    Parameters
    ----------
    z, z_star : array_like [m]
        Measured and expected ranges; broadcast against each other.
    sigma_hit : float [m]
    z_max : float [m]

    Returns
    -------
    ndarray [1/m]
        Zero outside ``[0, z_max]``.

    References
    ----------
    Probabilistic Robotics, eq. 6.4-6.6.
    """
    zz, zs = _zz(z, z_star)
    s, zm = positive(sigma_hit, "sigma_hit"), positive(z_max, "z_max")
    norm = ndtr((zm - zs) / s) - ndtr(-zs / s)
    with np.errstate(invalid="ignore"):
        g = np.exp(-0.5 * ((zz - zs) / s) ** 2) / (s * math.sqrt(2 * math.pi))
        inside = (zz >= 0) & (zz <= zm)
    return np.where(inside, g / np.maximum(norm, 1e-300), 0.0)


def p_short(z: Any, z_star: Any, lambda_short: float) -> FloatArray:
    """Exponential for unexpected obstacles, truncated to ``[0, z*]`` [1/m].

    Returns ``lambda e^{-lambda z} / (1 - e^{-lambda z*})`` for ``0 <= z <= z*``,
    else 0 (and 0 everywhere when ``z* = 0``).

    References
    ----------
    Probabilistic Robotics, eq. 6.7-6.9.
    """
    zz, zs = _zz(z, z_star)
    lam = positive(lambda_short, "lambda_short")
    eta = -np.expm1(-lam * zs)
    with np.errstate(invalid="ignore", over="ignore"):
        inside = (zz >= 0) & (zz <= zs) & (zs > 0)
        val = lam * np.exp(-lam * np.where(inside, zz, 0.0)) / np.where(eta > 0, eta, 1.0)
    return np.where(inside, val, 0.0)


def p_max(z: Any, z_max: float, width: float) -> FloatArray:
    """Narrow uniform ``1 / width`` on ``[z_max - width, z_max]`` for max-range readings [1/m]."""
    zz = as_float_array(z, "z", finite=False)
    zm, wd = positive(z_max, "z_max"), positive(width, "width")
    with np.errstate(invalid="ignore"):
        return np.where((zz >= zm - wd) & (zz <= zm), 1.0 / wd, 0.0)


def p_rand(z: Any, z_max: float) -> FloatArray:
    """Uniform ``1 / z_max`` on ``[0, z_max]`` for unexplained readings [1/m]."""
    zz = as_float_array(z, "z", finite=False)
    zm = positive(z_max, "z_max")
    with np.errstate(invalid="ignore"):
        return np.where((zz >= 0) & (zz <= zm), 1.0 / zm, 0.0)


def beam_mixture(z: Any, z_star: Any, params: BeamModelParams) -> FloatArray:
    """The beam model density ``p(z | z*)`` [1/m] (Table 6.1, one beam).

    Examples
    --------
    >>> float(beam_mixture(3.0, 5.0, BeamModelParams(z_max=8.0)).round(6))
    0.011262
    """
    q = params
    zz, zs = _zz(z, z_star)
    return (
        q.w_hit * p_hit(zz, zs, q.sigma_hit, q.z_max)
        + q.w_short * p_short(zz, zs, q.lambda_short)
        + q.w_max * p_max(zz, q.z_max, q.max_width)
        + q.w_rand * p_rand(zz, q.z_max)
    )


# -- scans ------------------------------------------------------------------------------------
def valid_beams(z: Any, range_min: float, range_max: float) -> NDArray[np.bool_]:
    """Which ranges are valid by the LaserScan rules (see the module docstring).

    Parameters
    ----------
    z : (..., K) array_like [m]
    range_min, range_max : float [m]

    Returns
    -------
    (..., K) ndarray of bool
    """
    zz = as_float_array(z, "z", finite=False)
    with np.errstate(invalid="ignore"):
        ok: NDArray[np.bool_] = (
            np.isfinite(zz) & (zz != 0.0) & (zz >= range_min) & (zz <= range_max)
        )
    return ok


def beam_endpoints(
    poses: Any, ranges: Any, angles: Any, sensor_offset: Any = (0, 0, 0)
) -> FloatArray:
    """World coordinates of the beam endpoints for every pose.

    Parameters
    ----------
    poses : (N, 3) array_like [m, m, rad]
        Robot (base) poses in the world.
    ranges : (K,) array_like [m]
    angles : (K,) array_like [rad]
        Beam angles in the sensor frame.
    sensor_offset : (3,) array_like [m, m, rad]
        Pose of the sensor in the base frame.

    Returns
    -------
    (N, K, 2) ndarray [m]
        ``x_s + z R(theta_s + angle) e_x`` with ``x_s = pose . sensor_offset``.

    References
    ----------
    Probabilistic Robotics, Table 6.3 (the endpoint computation).
    """
    p = as_batch(poses, "poses", 3)
    z = as_vector(ranges, "ranges")
    a = as_vector(angles, "angles")
    if z.shape != a.shape:
        msg = f"ranges {z.shape} and angles {a.shape} must have the same shape (K,)"
        raise ScanFormatError(msg)
    off = as_poses(sensor_offset, "sensor_offset").reshape(3)
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    sx = p[:, 0] + c * off[0] - s * off[1]
    sy = p[:, 1] + s * off[0] + c * off[1]
    phi = (p[:, 2] + off[2])[:, None] + a[None, :]
    return np.stack([sx[:, None] + z * np.cos(phi), sy[:, None] + z * np.sin(phi)], axis=-1)


@njit(cache=True)
def _hit_normaliser_nb(
    zs: float, z_max: float, r2: float, tail: float
) -> float:  # pragma: no cover - numba
    """``Phi((z_max - z*)/s) - Phi(-z*/s)``, the p_hit normaliser of one z*, floored at 1e-300."""
    lo = 0.5 * math.erfc(zs / r2) if zs < tail else 0.0  # Phi(-z*/s)
    hi = 1.0 - 0.5 * math.erfc((z_max - zs) / r2) if z_max - zs < tail else 1.0
    return max(hi - lo, 1e-300)


@njit(cache=True)
def _short_denominator_nb(lz: float) -> float:  # pragma: no cover - numba
    """``1 - e^{-lz}`` (``lz = lambda z*``), by expm1 only where the subtraction would cancel."""
    return 1.0 - math.exp(-lz) if lz > 1e-2 else -math.expm1(-lz)


@njit(cache=True)
def _beam_tables_nb(
    z: FloatArray, ok: NDArray[np.bool_], prm: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, float]:  # pragma: no cover - numba
    """Per-beam terms of :func:`_beam_loglik_nb`, which do not depend on the particle.

    Returns ``(short_num, const, logs, d2_skip)``: the short numerator
    ``w_short lambda e^{-lambda z}``; the constant ``w_max p_max + w_rand p_rand``;
    ``logs[0]`` = log of the constant (log p where the hit and short terms
    drop out) and ``logs[1]`` = log p for ``z* = z_max``; and the threshold on ``d^2``
    (``d = (z - z*) / sigma``) above which ``c_hit e^{-d^2/2} / eta`` is below
    2^-56 of every beam's constant, so adding it cannot change the double sum.
    """
    w_hit, w_short, w_max, w_rand, s, lam, z_max, width = (
        prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6], prm[7])
    k_beams = z.shape[0]
    short_num, const = np.empty(k_beams), np.empty(k_beams)
    logs = np.empty((2, k_beams))
    r2, tail = s * math.sqrt(2.0), 9.0 * s
    c_hit = w_hit / (s * math.sqrt(2.0 * math.pi))
    den_max = _short_denominator_nb(lam * z_max)
    eta_max = _hit_normaliser_nb(z_max, z_max, r2, tail)
    const_min = math.inf
    for k in range(k_beams):
        short_num[k] = w_short * lam * math.exp(-lam * z[k])
        const[k] = w_rand / z_max + (w_max / width if z[k] >= z_max - width else 0.0)
        d = (z[k] - z_max) / s  # the element's own arithmetic, for z* = z_max
        p = c_hit * math.exp(-0.5 * d * d) / eta_max + const[k]
        p = p + short_num[k] / den_max if z[k] <= z_max else p
        logs[0, k] = math.log(const[k]) if const[k] > 0.0 else -math.inf
        logs[1, k] = math.log(p) if p > 0.0 else -math.inf
        if ok[k]:
            const_min = min(const_min, const[k])
    eta_min = min(_hit_normaliser_nb(0.0, z_max, r2, tail),  # eta(z*) is concave on [0, z_max]
                  _hit_normaliser_nb(z_max, z_max, r2, tail))
    d2_skip = math.inf
    if const_min > 0.0 and c_hit > 0.0:
        d2_skip = max(0.0, 2.0 * (math.log(c_hit / (eta_min * const_min)) + 56.0 * math.log(2.0)))
    return short_num, const, logs, d2_skip


@njit(cache=True)
def _beam_loglik_nb(
    z: FloatArray, ok: NDArray[np.bool_], z_star: FloatArray, prm: FloatArray
) -> FloatArray:  # pragma: no cover - numba
    """Sum over valid beams of log p(z_k | z*_ik): the loop of Table 6.1.

    Per element, ``p = c_hit e^{-d^2/2} / eta(z*) + const + short``. Where
    ``d^2 > d2_skip`` (:func:`_beam_tables_nb`) the hit term cannot change
    ``p`` in double precision, so it is not computed, and where moreover the
    short term is absent, or wherever ``z* = z_max`` (a ray that hit nothing),
    ``log p`` comes from the per-beam table: the result is bit-identical to computing
    every term, and a particle whose beams miss by many sigma costs no exp,
    erfc or log.
    """
    s, lam, z_max = prm[4], prm[5], prm[6]
    c_hit = prm[0] / (s * math.sqrt(2.0 * math.pi))
    r2, tail = s * math.sqrt(2.0), 9.0 * s  # Phi(-9) ~ 1e-19: below double precision next to 1
    short_num, const, logs, d2_skip = _beam_tables_nb(z, ok, prm)
    beams = np.flatnonzero(ok)
    out = np.zeros(z_star.shape[0])
    for i in range(z_star.shape[0]):
        acc = 0.0
        for k in beams:
            zk, zs = z[k], z_star[i, k]
            if zs == z_max:  # a ray that hit nothing: p depends on the beam only
                acc += logs[1, k]
                continue
            d = (zk - zs) / s
            if d * d > d2_skip and 0.0 <= zs <= z_max:  # hit term below rounding
                if zk > zs or zs == 0.0:  # and no short term
                    acc += logs[0, k]
                    continue
                p = const[k]
            else:
                eta = _hit_normaliser_nb(zs, z_max, r2, tail)
                p = c_hit * math.exp(-0.5 * d * d) / eta + const[k]
            if zs > 0.0 and zk <= zs:
                p += short_num[k] / _short_denominator_nb(lam * zs)
            acc += math.log(p)
        out[i] = acc
    return out


def scan_log_likelihood(z: Any, z_star: Any, params: BeamModelParams) -> FloatArray:
    """Log-likelihood of a scan for every particle: sum of log mixture over valid beams.

    Parameters
    ----------
    z : (K,) array_like [m]
        Measured ranges, raw (NaN, inf, 0.0 allowed: those beams are skipped).
    z_star : (N, K) array_like [m]
        Expected ranges for each particle.
    params : BeamModelParams
        ``range_min`` and ``z_max`` decide validity.

    Returns
    -------
    (N,) ndarray
        ``sum_k log p(z_k | z*_ik)`` over valid beams; zeros if none is valid.

    References
    ----------
    Probabilistic Robotics, Table 6.1.
    """
    zz = as_vector(z, "z", finite=False)
    zs = as_batch(z_star, "z_star", len(zz)) if np.ndim(z_star) == 2 else None
    if zs is None:
        msg = f"z_star must have shape (N, {len(zz)}), got {np.shape(z_star)}"
        raise InputError(msg)
    ok = valid_beams(zz, params.range_min, params.z_max)
    q = params
    prm = np.array(
        [q.w_hit, q.w_short, q.w_max, q.w_rand, q.sigma_hit, q.lambda_short, q.z_max, q.max_width]
    )
    return _beam_loglik_nb(np.where(ok, zz, 0.0), ok, np.ascontiguousarray(zs), prm)


# -- likelihood field -------------------------------------------------------------------------
class DistanceField:
    """Distance [m] from every cell to the nearest occupied cell (cv2.distanceTransform).

    Parameters
    ----------
    grid : OccupancyGrid
    max_distance : float [m]
        Cap on distances, also the distance of points off the map.
    """

    def __init__(self, grid: OccupancyGrid, max_distance: float = 2.0) -> None:
        self.grid = grid
        self.max_distance = positive(max_distance, "max_distance")
        free = np.where(grid.occupied, 0, 255).astype(np.uint8)
        if grid.occupied.any():
            d = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            dist = np.minimum(d.astype(np.float64) * grid.resolution, self.max_distance)
        else:
            dist = np.full(grid.shape, self.max_distance)
        self.distances: FloatArray = dist
        o = grid.origin
        self._frame = np.array([o[0], o[1], math.cos(o[2]), math.sin(o[2]), grid.resolution])
        self._tables: dict[tuple[float, ...], FloatArray] = {}

    def lookup(self, points: Any) -> FloatArray:
        """``(...)`` distances [m] at world points ``(..., 2)``: nearest cell, off-map = cap."""
        p = as_last_dim(points, "points", 2)
        o, res = self.grid.origin, self.grid.resolution
        cos, sin = np.cos(o[2]), np.sin(o[2])
        dx, dy = p[..., 0] - o[0], p[..., 1] - o[1]
        # the nearest cell: the map frame's [row, col] = floor of ([y, x] in cells)
        u, v = (cos * dx + sin * dy) / res, (-sin * dx + cos * dy) / res
        rc = np.stack([np.floor(v), np.floor(u)], axis=-1).astype(np.intp)
        inside = self.grid.contains(rc)
        r = np.where(inside, rc[..., 0], 0)
        c = np.where(inside, rc[..., 1], 0)
        return np.where(inside, self.distances[r, c], self.max_distance)

    def log_table(self, params: LikelihoodFieldParams) -> FloatArray:
        """``(H, W)`` per-cell ``log(w_hit N(d; 0, sigma^2) + w_rand / z_max)``, cached."""
        key = tuple(getattr(params, f.name) for f in fields(params))
        if key not in self._tables:
            self._tables[key] = _field_log_p(self.distances, params)
        return self._tables[key]


def _field_log_p(d: Any, q: LikelihoodFieldParams) -> FloatArray:
    gauss = np.exp(-0.5 * (np.asarray(d) / q.sigma_hit) ** 2) / (
        q.sigma_hit * math.sqrt(2 * math.pi)
    )
    return np.log(q.w_hit * gauss + q.w_rand / q.z_max)


@njit(cache=True)
def _field_loglik_nb(
    p: FloatArray,
    z: FloatArray,
    ca: FloatArray,
    sa: FloatArray,
    off: FloatArray,
    frame: FloatArray,
    table: FloatArray,
    log_off: float,
) -> FloatArray:  # pragma: no cover - numba
    """For each pose, sum the per-cell log-likelihood at each endpoint (Table 6.3)."""
    ox, oy, cy, sy, res = frame[0], frame[1], frame[2], frame[3], frame[4]
    h, w = table.shape
    out = np.zeros(p.shape[0])
    for i in range(p.shape[0]):
        c, s = math.cos(p[i, 2] + off[2]), math.sin(p[i, 2] + off[2])
        c0, s0 = math.cos(p[i, 2]), math.sin(p[i, 2])
        sxw = p[i, 0] + c0 * off[0] - s0 * off[1] - ox
        syw = p[i, 1] + s0 * off[0] + c0 * off[1] - oy
        acc = 0.0
        for k in range(z.shape[0]):
            ex = sxw + z[k] * (c * ca[k] - s * sa[k])
            ey = syw + z[k] * (s * ca[k] + c * sa[k])
            col = math.floor((cy * ex + sy * ey) / res)
            row = math.floor((-sy * ex + cy * ey) / res)
            if 0 <= row < h and 0 <= col < w:
                acc += table[int(row), int(col)]
            else:
                acc += log_off
        out[i] = acc
    return out


def likelihood_field_log_likelihood(
    poses: Any,
    z: Any,
    angles: Any,
    field: DistanceField,
    params: LikelihoodFieldParams,
    sensor_offset: Any = (0.0, 0.0, 0.0),
) -> FloatArray:
    """Likelihood-field log-likelihood of a scan for every pose.

    Parameters
    ----------
    poses : (N, 3) array_like [m, m, rad]
    z : (K,) array_like [m]
        Raw ranges; invalid and max-range beams are skipped.
    angles : (K,) array_like [rad]
    field : DistanceField
    params : LikelihoodFieldParams
    sensor_offset : (3,) array_like
        Laser pose in the base frame.

    Returns
    -------
    (N,) ndarray
        ``sum_k log(w_hit N(d_k; 0, sigma^2) + w_rand / z_max)`` with ``d_k``
        the field distance at endpoint ``k``.

    Notes
    -----
    The loop it runs (Table 6.3)::

        for each pose, for each valid beam k with z_k < z_max:
            (x, y) = endpoint;  d = field.lookup((x, y))
            q += log(w_hit * prob(d, sigma_hit) + w_rand / z_max)

    References
    ----------
    Probabilistic Robotics, Table 6.3.
    """
    p = as_batch(poses, "poses", 3)
    zz = as_vector(z, "z", finite=False)
    a = as_vector(angles, "angles")
    if zz.shape != a.shape:
        msg = f"z {zz.shape} and angles {a.shape} must have the same shape (K,)"
        raise ScanFormatError(msg)
    ok = valid_beams(zz, params.range_min, params.z_max) & (zz < params.z_max)
    off = as_poses(sensor_offset, "sensor_offset").reshape(3)
    log_off = float(_field_log_p(field.max_distance, params))
    return _field_loglik_nb(
        p,
        zz[ok],
        np.cos(a[ok]),
        np.sin(a[ok]),
        off,
        field._frame,
        field.log_table(params),
        log_off,
    )


def subsample_beams(n_beams: int, k: int) -> NDArray[np.intp]:
    """``(min(k, n_beams),)`` indices spread evenly over ``n_beams`` beams."""
    if n_beams < 1 or k < 1:
        msg = f"n_beams and k must be positive, got {n_beams}, {k}"
        raise InputError(msg)
    if k >= n_beams:
        return np.arange(n_beams, dtype=np.intp)
    idx: NDArray[np.intp] = np.floor(np.arange(k) * (n_beams / k)).astype(np.intp)
    return idx


# -- learning the mixture (Table 6.2) ---------------------------------------------------------
#: The densities :func:`learn_beam_params` needs, by name.
BEAM_DENSITIES = ("p_hit", "p_short", "p_max", "p_rand")


def _densities(densities: Mapping[str, Callable[..., object]]) -> list[Callable[..., object]]:
    missing = [n for n in BEAM_DENSITIES if not callable(densities.get(n))]
    if missing:
        msg = f"densities lacks the function(s) {', '.join(missing)} (give p_hit ... p_rand)"
        raise InputError(msg)
    return [densities[n] for n in BEAM_DENSITIES]


def _responsibilities(
    z: FloatArray, z_star: FloatArray, q: BeamModelParams, p: list[Callable[..., object]]
) -> FloatArray:
    """E-step: ``(4, M)`` posterior of hit, short, max, rand for every reading."""
    p_hit, p_short, p_max, p_rand = p
    comps = np.stack([
        q.w_hit * np.asarray(p_hit(z, z_star, q.sigma_hit, q.z_max), dtype=np.float64),
        q.w_short * np.asarray(p_short(z, z_star, q.lambda_short), dtype=np.float64),
        q.w_max * np.asarray(p_max(z, q.z_max, q.max_width), dtype=np.float64),
        q.w_rand * np.asarray(p_rand(z, q.z_max), dtype=np.float64),
    ])  # fmt: skip
    e: FloatArray = comps / np.maximum(comps.sum(axis=0), 1e-300)
    return e


def _truncated_exp_mean(lam: float, z_star: FloatArray) -> FloatArray:
    """Mean of ``lam e^{-lam z}`` truncated to ``[0, z*]``: ``1/lam - z* / (e^{lam z*} - 1)``."""
    x = lam * z_star
    with np.errstate(over="ignore", invalid="ignore"):
        tail = np.where(x > 0, z_star * np.exp(-x) / -np.expm1(-np.maximum(x, 1e-300)), 1 / lam)
    mean: FloatArray = 1.0 / lam - tail
    return mean


def _fit_lambda_short(z: FloatArray, z_star: FloatArray, e: FloatArray, lam: float) -> float:
    """M-step for ``lambda_short``: the weighted maximum-likelihood rate of a truncated exponential.

    Solves ``sum_i e_i (mean of the exponential truncated at z*_i) = sum_i e_i z_i``;
    the book's ``sum e / sum e z`` is the untruncated answer, biased low on
    ``w_short`` and high on ``lambda`` when ``lambda z*`` is small.
    """
    keep = (e > 1e-12) & (z_star > 0)
    if e[keep].sum() <= 1e-9:
        return lam
    ek, zk, zsk = e[keep], z[keep], z_star[keep]
    target = float(np.sum(ek * zk))  # not @: a BLAS call per step is slow on a busy machine

    def gap(log_lam: float) -> float:
        return float(np.sum(ek * _truncated_exp_mean(math.exp(log_lam), zsk))) - target

    # gap decreases with lambda: bracket the root around the previous lambda, widening as needed
    lo_lim, hi_lim = math.log(1e-6), math.log(1e4)
    lo, hi = max(math.log(lam) - 0.5, lo_lim), min(math.log(lam) + 0.5, hi_lim)
    while gap(lo) < 0.0:
        if lo <= lo_lim:  # readings as long as uniform ones: the flattest exponential
            return 1e-6
        lo, hi = max(lo - 2.0, lo_lim), lo
    while gap(hi) > 0.0:
        if hi >= hi_lim:
            return 1e4
        lo, hi = hi, min(hi + 2.0, hi_lim)
    from scipy.optimize import brentq  # here: importing scipy.optimize costs 0.35 s

    return math.exp(brentq(gap, lo, hi, xtol=1e-10))


def learn_beam_params(
    z: Any,
    z_star: Any,
    init: BeamModelParams,
    densities: Mapping[str, Callable[..., object]],
    iterations: int = 50,
    tol: float = 1e-9,
) -> BeamModelParams:
    """Fit the mixture weights, ``sigma_hit`` and ``lambda_short`` by EM.

    Parameters
    ----------
    z, z_star : (M,) array_like [m]
        Measured and expected ranges. Invalid readings are dropped, which
        also drops true short readings below ``range_min``: fit with
        ``init.range_min = 0`` when the data have them.
    init : BeamModelParams
        Starting point; ``z_max``, ``max_width`` and ``range_min`` are kept.
    densities : mapping of str to callable
        ``p_hit``, ``p_short``, ``p_max`` and ``p_rand`` with the signatures of
        this module's (``vars(labkit.sensor)``, a student's
        :class:`~labkit.student.StudentFunctions`, or ``globals()``).
    iterations : int
        At most this many EM iterations, >= 1.
    tol : float
        Stop when no weight, and no relative change of ``sigma_hit`` or
        ``lambda_short``, moves by more than this in one iteration.

    Returns
    -------
    BeamModelParams

    Raises
    ------
    InputError
        Shapes differ, fewer than 10 valid readings, ``iterations < 1``, a
        density missing from ``densities``.

    Notes
    -----
    Table 6.2, with two corrections that make it an EM for this mixture: the
    responsibilities include the mixture weights
    (``e_hit = w_hit p_hit / sum_c w_c p_c``; the book's table drops them),
    and ``lambda_short`` maximises the truncated-exponential likelihood
    (:func:`_fit_lambda_short`). ``sigma_hit`` is the book's
    ``sqrt(sum e_hit (z - z*)^2 / sum e_hit)``, which ignores the truncation
    of ``p_hit`` at 0 and ``z_max`` (negligible when ``sigma_hit`` is small).

    References
    ----------
    Probabilistic Robotics, Table 6.2.
    """
    zz = as_vector(z, "z", finite=False)
    zs = as_vector(z_star, "z_star")
    if zz.shape != zs.shape:
        msg = f"z {zz.shape} and z_star {zs.shape} must have the same shape (M,)"
        raise InputError(msg)
    if int(iterations) < 1:
        msg = f"iterations must be >= 1, got {iterations!r}"
        raise InputError(msg)
    p = _densities(densities)
    ok = valid_beams(zz, init.range_min, init.z_max)
    zz, zs = zz[ok], zs[ok]
    if zz.size < 10:
        msg = f"need at least 10 valid beams to fit the beam model, got {zz.size}"
        raise InputError(msg)
    q = init
    for _ in range(int(iterations)):
        e = _responsibilities(zz, zs, q, p)
        w = e.sum(axis=1) / zz.size
        sq = float(np.sum(e[0] * (zz - zs) ** 2))
        sigma = math.sqrt(max(sq / max(float(e[0].sum()), 1e-12), 1e-8))
        lam = _fit_lambda_short(zz, zs, e[1], q.lambda_short)
        new = BeamModelParams(
            w_hit=w[0], w_short=w[1], w_max=w[2], w_rand=1.0 - w[0] - w[1] - w[2],
            sigma_hit=sigma, lambda_short=lam, z_max=q.z_max, max_width=q.max_width,
            range_min=q.range_min,
        )
        step = max(
            float(np.max(np.abs(w - [q.w_hit, q.w_short, q.w_max, q.w_rand]))),
            abs(sigma / q.sigma_hit - 1.0), abs(lam / q.lambda_short - 1.0),
        )
        q = new
        if step < tol:
            break
    return q


def benchmark_likelihood_field(
    n: int = 10_000, repeats: int = 5, seed: int = 0
) -> dict[str, float]:
    """Time :func:`likelihood_field_log_likelihood` for ``n`` particles x 360 beams.

    On :func:`labkit.raycast.make_benchmark_map` (384 x 384 at 0.05 m).
    """
    from labkit.raycast import Raycaster, make_benchmark_map, random_free_poses

    grid = make_benchmark_map(seed)
    rng = np.random.default_rng(seed)
    poses = random_free_poses(grid, n, rng)
    angles = np.arange(360) * (2 * np.pi / 360)
    z = Raycaster(grid, 3.5).cast(random_free_poses(grid, 1, rng), angles)[0]
    field = DistanceField(grid)
    params = LikelihoodFieldParams()
    likelihood_field_log_likelihood(poses, z, angles, field, params)  # warm-up
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        likelihood_field_log_likelihood(poses, z, angles, field, params)
        best = min(best, time.perf_counter() - t0)
    return {"likelihood_field_ms_10k": 1e3 * best * 10_000 / n}
