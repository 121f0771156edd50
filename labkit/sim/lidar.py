"""The LDS-01 laser distance sensor of the TurtleBot3, as its ROS driver publishes it.

Geometry is exact: each beam is intersected analytically with every polygon
edge and every circle of the world plus the moving clutter
(:func:`cast_rays`, a numba kernel; its plain loop is in the comments).

Sensor model (:class:`Lds01`), following the LDS-01 datasheet (HLS-LFCD2):

* 360 beams per revolution at 5 Hz; ``angle_min = 0``,
  ``angle_increment = 2 pi / 360``, ``angle_max = 2 pi - 2 pi / 360``,
  counter-clockwise from the sensor's x axis; ``range_min = 0.12``,
  ``range_max = 3.5`` m.
* Range noise: Gaussian, with standard deviation 15 mm for true ranges
  below 0.5 m and 5 % of the range beyond (the datasheet's accuracy,
  +-15 mm on 0.12-0.499 m and +-5.0 % on 0.5-3.5 m, read as one standard
  deviation; the conservative reading).
* No return is published as ``0.0``: beyond ``range_max``, closer than
  ``range_min``, and random dropouts (a base rate plus more at grazing
  incidence and on dark surfaces).
* Intensities: a return's signal strength, larger for bright surfaces,
  short ranges and normal incidence (a plausible model in the units the
  driver publishes, not a calibration of the device); 0.0 with no return.

The scan frame ``base_scan`` sits at ``(-0.032, 0, 0.172)`` m from
``base_link`` with no rotation (TurtleBot3 Burger URDF).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from labkit._checks import FloatArray, as_float_array, as_vector
from labkit.errors import InputError

__all__ = ["LDS01_MOUNT", "Lds01", "cast_rays"]

LDS01_MOUNT = (-0.032, 0.0, 0.172)  # base_link -> base_scan translation [m]


@njit(cache=True)
def _cast_kernel(
    ox: float,
    oy: float,
    oth: float,
    angles: FloatArray,
    seg: FloatArray,
    circ: FloatArray,
    max_range: float,
    out_r: FloatArray,
    out_cos: FloatArray,
    out_id: np.ndarray,
) -> None:  # pragma: no cover - compiled
    # for each beam k: t* = min over edges and circles of the first hit t > 0
    #   edge p + u (q - p), u in [0, 1]:  o + t d = p + u e  (2 x 2 Cramer)
    #   circle |o + t d - c| = r:         t = -b - sqrt(b^2 - |o - c|^2 + r^2)
    n_seg = seg.shape[0]
    n_circ = circ.shape[0]
    for k in range(angles.shape[0]):
        a = oth + angles[k]
        dx = np.cos(a)
        dy = np.sin(a)
        best = max_range
        cos_inc = 0.0
        hit = -1
        for s in range(n_seg):
            ex = seg[s, 2] - seg[s, 0]
            ey = seg[s, 3] - seg[s, 1]
            den = dx * ey - dy * ex
            if abs(den) < 1e-15:
                continue
            wx = seg[s, 0] - ox
            wy = seg[s, 1] - oy
            t = (wx * ey - wy * ex) / den
            u = (wx * dy - wy * dx) / den
            if t > 0.0 and t < best and u >= 0.0 and u <= 1.0:
                best = t
                hit = s
                cos_inc = abs(den) / np.sqrt(ex * ex + ey * ey)
        for c in range(n_circ):
            fx = ox - circ[c, 0]
            fy = oy - circ[c, 1]
            b = fx * dx + fy * dy
            q = fx * fx + fy * fy - circ[c, 2] * circ[c, 2]
            disc = b * b - q
            if disc < 0.0:
                continue
            t = -b - np.sqrt(disc)
            if t > 0.0 and t < best:
                best = t
                hit = n_seg + c
                cos_inc = abs(b + t) / circ[c, 2]
        out_r[k] = best
        out_cos[k] = min(cos_inc, 1.0)
        out_id[k] = hit


def cast_rays(
    sensor_pose: FloatArray,
    angles: FloatArray,
    segments: FloatArray,
    circles: FloatArray,
    max_range: float,
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Exact first hits of rays from one sensor pose against segments and circles.

    Parameters
    ----------
    sensor_pose : (3,) array_like [m, m, rad]
        Pose of the sensor in the world.
    angles : (K,) array_like [rad]
        Beam angles in the sensor frame.
    segments : (S, 4) array_like [m]
        ``[x0, y0, x1, y1]`` edges.
    circles : (C, 3) array_like [m]
        ``[cx, cy, r]`` discs (a ray starting inside a disc ignores it).
    max_range : float [m]
        Rays with no hit closer than this return ``max_range``.

    Returns
    -------
    ranges : (K,) ndarray [m]
        Distance to the first hit, ``max_range`` when none.
    cos_incidence : (K,) ndarray
        ``|cos|`` of the angle between the ray and the surface normal (0 when no hit).
    hit_id : (K,) ndarray of int64
        Index of the hit edge (``< S``) or ``S + circle index``; -1 when none.

    Examples
    --------
    >>> r, c, i = cast_rays([0.0, 0, 0], [0.0], np.zeros((0, 4)), [[2.0, 0, 0.5]], 3.5)
    >>> float(r[0]), float(c[0]), int(i[0])
    (1.5, 1.0, 0)
    """
    pose = as_float_array(sensor_pose, "sensor_pose")
    if pose.shape != (3,):
        msg = f"sensor_pose must have shape (3,), got {pose.shape}"
        raise InputError(msg)
    ang = as_vector(angles, "angles")
    seg = np.ascontiguousarray(as_float_array(segments, "segments").reshape(-1, 4))
    circ = np.ascontiguousarray(as_float_array(circles, "circles").reshape(-1, 3))
    out_r = np.empty(ang.shape[0])
    out_c = np.empty(ang.shape[0])
    out_i = np.empty(ang.shape[0], dtype=np.int64)
    _cast_kernel(
        float(pose[0]), float(pose[1]), float(pose[2]), ang, seg, circ, float(max_range),
        out_r, out_c, out_i,
    )
    return out_r, out_c, out_i


@dataclass(frozen=True)
class Lds01:
    """LDS-01 parameters: geometry, rate and the noise model (datasheet values by default).

    Parameters
    ----------
    n_beams : int
        Beams per revolution (360).
    rate_hz : float [Hz]
        Revolutions per second (5).
    range_min, range_max : float [m]
        0.12 and 3.5 m.
    sigma_near : float [m]
        Range noise standard deviation below ``near_limit`` (0.015).
    sigma_far_fraction : float
        Range noise standard deviation beyond ``near_limit`` as a fraction of the range (0.05).
    near_limit : float [m]
        0.5 m.
    dropout : float
        Base probability that a beam has no return (0.01).
    dropout_grazing : float
        Extra dropout probability at grazing incidence, scaled by ``(1 - cos)^4``.
    dropout_dark : float
        Extra dropout probability on dark surfaces, scaled by ``(1 - reflectivity)`` and range.
    intensity_scale : float
        Intensity of a reflectivity-1 surface at 1 m, normal incidence.
    intensity_noise : float
        Relative standard deviation of the intensity.
    """

    n_beams: int = 360
    rate_hz: float = 5.0
    range_min: float = 0.12
    range_max: float = 3.5
    sigma_near: float = 0.015
    sigma_far_fraction: float = 0.05
    near_limit: float = 0.5
    dropout: float = 0.01
    dropout_grazing: float = 0.3
    dropout_dark: float = 0.04
    intensity_scale: float = 3000.0
    intensity_noise: float = 0.05

    @property
    def angle_increment(self) -> float:
        """``2 pi / n_beams`` [rad]."""
        return 2.0 * np.pi / self.n_beams

    @property
    def angles(self) -> FloatArray:
        """``(n_beams,)`` beam angles ``0, inc, ..., 2 pi - inc`` [rad]."""
        return np.arange(self.n_beams, dtype=np.float64) * self.angle_increment

    def sigma(self, true_range: FloatArray) -> FloatArray:
        """Range noise standard deviation ``(K,)`` [m] at true ranges ``(K,)`` [m]."""
        r = np.asarray(true_range, dtype=np.float64)
        return np.where(r < self.near_limit, self.sigma_near, self.sigma_far_fraction * r)

    def measure(
        self,
        true_range: FloatArray,
        cos_incidence: FloatArray,
        reflectivity: FloatArray,
        rng: np.random.Generator,
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Turn exact ranges into a published scan: noise, dropouts, 0.0 for no return.

        Parameters
        ----------
        true_range : (K,) ndarray [m]
            Exact range to the first surface, ``>= range_max`` meaning none.
        cos_incidence : (K,) ndarray
            ``|cos|`` of the incidence angle of each beam.
        reflectivity : (K,) ndarray
            Reflectivity of the surface hit (ignored where there is none).
        rng : numpy.random.Generator

        Returns
        -------
        ranges : (K,) ndarray of float32 [m]
            Noisy ranges in ``[range_min, range_max]``, or 0.0 for no return.
        intensities : (K,) ndarray of float32
            Signal strength, 0.0 for no return.
        """
        r = np.asarray(true_range, dtype=np.float64)
        cos_i = np.asarray(cos_incidence, dtype=np.float64)
        refl = np.asarray(reflectivity, dtype=np.float64)
        # draw every random number for every beam, so the stream does not depend on the hits
        noise = rng.standard_normal(r.shape)
        u_drop = rng.random(r.shape)
        u_int = rng.standard_normal(r.shape)
        z = r + self.sigma(r) * noise
        p_drop = (
            self.dropout
            + self.dropout_grazing * (1.0 - cos_i) ** 4
            + self.dropout_dark * (1.0 - refl) * np.minimum(r / self.range_max, 1.0)
        )
        valid = (r < self.range_max) & (z >= self.range_min) & (z <= self.range_max)
        valid &= u_drop >= p_drop
        strength = self.intensity_scale * refl * np.maximum(cos_i, 0.05) / np.maximum(r, 0.1) ** 2
        strength = strength * (1.0 + self.intensity_noise * u_int)
        ranges = np.where(valid, z, 0.0).astype(np.float32)
        intensities = np.where(valid, np.maximum(strength, 1.0), 0.0).astype(np.float32)
        return ranges, intensities
