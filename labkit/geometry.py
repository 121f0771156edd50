r"""Rigid motions of the plane: the Lie group SE(2) and its algebra se(2).

Conventions (the whole package follows them)
--------------------------------------------
* A pose is a ``(3,)`` array ``[x, y, theta]`` in metres and radians, with
  ``theta`` wrapped to ``[-pi, pi)``; a batch is ``(N, 3)``; every function
  here accepts ``(..., 3)`` and broadcasts leading dimensions.
* A twist (an element of se(2)) is ``(3,)`` ``[v_x, v_y, omega]`` in the
  body frame (m/s, m/s, rad/s), or, multiplied by a duration, a
  dimensionless-in-time displacement ``[dx, dy, dtheta]``.
* Homogeneous ``3 x 3`` matrices appear only inside this module
  (:func:`pose2mat`, :func:`mat2pose`, :func:`se2_hat`).

The exponential map has the closed form

.. math::
    \operatorname{Exp}(v_x, v_y, \omega) =
    \bigl(A v_x - B v_y,\; B v_x + A v_y,\; \omega\bigr),\quad
    A = \frac{\sin\omega}{\omega},\; B = \frac{1 - \cos\omega}{\omega},

with Taylor series for ``A`` and ``B`` when ``|omega| < 1e-4`` so that the
limit ``omega -> 0`` (straight-line motion) is exact to machine precision.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from labkit._checks import FloatArray, as_float_array, as_last_dim, as_poses
from labkit.errors import InputError

__all__ = [
    "Compose",
    "Exp",
    "angle_diff",
    "mat2pose",
    "pose2mat",
    "relative_pose",
    "se2_compose",
    "se2_exp",
    "se2_hat",
    "se2_inverse",
    "se2_log",
    "se2_vee",
    "transform_points",
    "wrap_angle",
]

_SMALL = 1e-4

#: What a helper built on the SE(2) exponential map takes: ``(..., 3) -> (..., 3)``
#: (:func:`se2_exp`, or a student's; the result is read with ``np.asarray``).
Exp = Callable[[FloatArray], Any]
#: What a helper built on SE(2) composition takes: ``((..., 3), (..., 3)) -> (..., 3)``
#: (:func:`se2_compose`, or a student's).
Compose = Callable[[FloatArray, FloatArray], Any]


def wrap_angle(theta: Any) -> FloatArray:
    """Wrap angles to ``[-pi, pi)``.

    Parameters
    ----------
    theta : (...,) array_like [rad]

    Returns
    -------
    (...,) ndarray [rad]
        Same shape as ``theta`` (a 0-d array for a scalar input).

    Examples
    --------
    >>> float(wrap_angle(3 * np.pi / 2))
    -1.5707963267948966
    >>> float(wrap_angle(np.pi))
    -3.141592653589793
    """
    t = as_float_array(theta, "theta", finite=False)
    w = np.mod(t + np.pi, 2.0 * np.pi) - np.pi
    w = np.where(w >= np.pi, w - 2.0 * np.pi, w)
    # angles already in range are returned exactly (t + pi - pi would round them)
    return np.where((t >= -np.pi) & (t < np.pi), t, w)


def angle_diff(a: Any, b: Any) -> FloatArray:
    """Return the wrapped difference ``a - b`` in ``[-pi, pi)`` [rad]."""
    return wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def _check_broadcast(
    shape_a: tuple[int, ...], shape_b: tuple[int, ...], name_a: str, name_b: str
) -> None:
    """Raise InputError unless the leading (batch) shapes broadcast."""
    try:
        np.broadcast_shapes(shape_a, shape_b)
    except ValueError as err:
        msg = (
            f"{name_a} and {name_b} must have broadcastable batch shapes, "
            f"got {shape_a} and {shape_b}"
        )
        raise InputError(msg) from err


def _exp_coefficients(omega: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return ``A = sin(w)/w`` and ``B = (1 - cos(w))/w``, stable near ``w = 0``."""
    small = np.abs(omega) < _SMALL
    w = np.where(small, 1.0, omega)
    w2 = omega * omega
    a = np.where(small, 1.0 - w2 / 6.0 + w2 * w2 / 120.0, np.sin(w) / w)
    # 1 - cos(w) = 2 sin^2(w / 2) avoids the cancellation of 1 - cos(w) for small w
    b = np.where(small, omega / 2.0 - omega * w2 / 24.0, 2.0 * np.sin(w / 2.0) ** 2 / w)
    return a, b


def se2_exp(xi: Any) -> FloatArray:
    """Exponential map of SE(2): a twist ``[v_x, v_y, omega]`` to a pose.

    Parameters
    ----------
    xi : (..., 3) array_like [m, m, rad]
        Twist times duration, in the body frame.

    Returns
    -------
    (..., 3) ndarray [m, m, rad]
        The pose reached from the origin by following the constant twist for
        unit time, ``theta`` wrapped to ``[-pi, pi)``.

    Examples
    --------
    >>> se2_exp([1.0, 0.0, 0.0]).tolist()
    [1.0, 0.0, 0.0]
    >>> np.round(se2_exp([np.pi / 2, 0.0, np.pi / 2]), 12).tolist()
    [1.0, 1.0, 1.570796326795]
    """
    x = as_last_dim(xi, "xi", 3)
    vx, vy, w = x[..., 0], x[..., 1], x[..., 2]
    a, b = _exp_coefficients(w)
    return np.stack([a * vx - b * vy, b * vx + a * vy, wrap_angle(w)], axis=-1)


def se2_log(pose: Any, exp: Exp) -> FloatArray:
    """Logarithm of SE(2): the inverse of the exponential map ``exp``, ``theta`` in ``[-pi, pi)``.

    Parameters
    ----------
    pose : (..., 3) array_like [m, m, rad]
    exp : callable
        The exponential map to invert, ``(..., 3) -> (..., 3)`` (:func:`se2_exp`,
        or a student's).

    Returns
    -------
    (..., 3) ndarray
        Twist ``[v_x, v_y, omega]`` with ``exp(se2_log(p, exp)) == p``.

    Notes
    -----
    ``Exp`` is linear in ``(v_x, v_y)`` for a fixed ``omega``: ``exp([1, 0,
    omega])`` gives its first column ``(A, B)``, the second is ``(-B, A)``, and
    the log solves that 2 x 2 system. Nothing of ``exp``'s closed form is
    written here.
    """
    p = as_poses(pose, "pose")
    w = wrap_angle(p[..., 2])
    unit = np.stack([np.ones_like(w), np.zeros_like(w), w], axis=-1)
    column = np.asarray(exp(unit), dtype=np.float64)
    a, b = column[..., 0], column[..., 1]
    det = a * a + b * b
    x, y = p[..., 0], p[..., 1]
    return np.stack([(a * x + b * y) / det, (-b * x + a * y) / det, w], axis=-1)


def se2_compose(a: Any, b: Any) -> FloatArray:
    """Compose two poses, ``a . b`` (first ``a``, then ``b`` in ``a``'s frame).

    Parameters
    ----------
    a, b : (..., 3) array_like [m, m, rad]
        Broadcast against each other.

    Returns
    -------
    (..., 3) ndarray
        ``[x_a + R(theta_a) t_b, theta_a + theta_b]``, theta wrapped.

    Examples
    --------
    >>> np.round(se2_compose([1.0, 0.0, np.pi / 2], [1.0, 0.0, 0.0]), 12).tolist()
    [1.0, 1.0, 1.570796326795]
    """
    pa = as_poses(a, "a")
    pb = as_poses(b, "b")
    _check_broadcast(pa.shape[:-1], pb.shape[:-1], "a", "b")
    c, s = np.cos(pa[..., 2]), np.sin(pa[..., 2])
    x = pa[..., 0] + c * pb[..., 0] - s * pb[..., 1]
    y = pa[..., 1] + s * pb[..., 0] + c * pb[..., 1]
    return np.stack(np.broadcast_arrays(x, y, wrap_angle(pa[..., 2] + pb[..., 2])), axis=-1)


def se2_inverse(a: Any) -> FloatArray:
    """Inverse pose, so that ``se2_compose(a, se2_inverse(a))`` is the identity.

    Parameters
    ----------
    a : (..., 3) array_like [m, m, rad]

    Returns
    -------
    (..., 3) ndarray
    """
    p = as_poses(a, "a")
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    x = -(c * p[..., 0] + s * p[..., 1])
    y = s * p[..., 0] - c * p[..., 1]
    return np.stack([x, y, wrap_angle(-p[..., 2])], axis=-1)


def relative_pose(a: Any, b: Any, compose: Compose) -> FloatArray:
    """Pose of ``b`` expressed in the frame of ``a``: ``compose(a^-1, b)``.

    ``compose`` is :func:`se2_compose` (or a student's).
    """
    return np.asarray(compose(se2_inverse(a), b), dtype=np.float64)


def transform_points(pose: Any, points: Any) -> FloatArray:
    """Map points from a pose's frame to the world frame.

    Parameters
    ----------
    pose : (..., 3) array_like [m, m, rad]
    points : (..., M, 2) array_like [m]
        Points in the body frame; leading dimensions broadcast with ``pose``.

    Returns
    -------
    (..., M, 2) ndarray [m]
    """
    p = as_poses(pose, "pose")
    q = as_last_dim(points, "points", 2)
    if q.ndim < 2:
        msg = f"points must have shape (..., M, 2), got {q.shape}"
        raise InputError(msg)
    _check_broadcast(p.shape[:-1], q.shape[:-2], "pose", "points")
    c = np.cos(p[..., 2])[..., None]
    s = np.sin(p[..., 2])[..., None]
    x = p[..., 0][..., None] + c * q[..., 0] - s * q[..., 1]
    y = p[..., 1][..., None] + s * q[..., 0] + c * q[..., 1]
    return np.stack([x, y], axis=-1)


def se2_hat(xi: Any) -> FloatArray:
    """Twist ``(..., 3)`` to its ``(..., 3, 3)`` se(2) matrix."""
    x = as_last_dim(xi, "xi", 3)
    out = np.zeros((*x.shape[:-1], 3, 3))
    out[..., 0, 1] = -x[..., 2]
    out[..., 1, 0] = x[..., 2]
    out[..., 0, 2] = x[..., 0]
    out[..., 1, 2] = x[..., 1]
    return out


def se2_vee(m: Any) -> FloatArray:
    """Inverse of :func:`se2_hat`: ``(..., 3, 3)`` se(2) matrix to a twist ``(..., 3)``."""
    a = as_float_array(m, "m")
    if a.ndim < 2 or a.shape[-2:] != (3, 3):
        msg = f"m must have shape (..., 3, 3), got {a.shape}"
        raise InputError(msg)
    return np.stack([a[..., 0, 2], a[..., 1, 2], a[..., 1, 0]], axis=-1)


def pose2mat(pose: Any) -> FloatArray:
    """Pose ``(..., 3)`` to homogeneous matrix ``(..., 3, 3)``."""
    p = as_poses(pose, "pose")
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    out = np.zeros((*p.shape[:-1], 3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 0, 2] = p[..., 0]
    out[..., 1, 2] = p[..., 1]
    out[..., 2, 2] = 1.0
    return out


def mat2pose(m: Any) -> FloatArray:
    """Homogeneous matrix ``(..., 3, 3)`` to pose ``(..., 3)``, theta wrapped."""
    a = as_float_array(m, "m")
    if a.ndim < 2 or a.shape[-2:] != (3, 3):
        msg = f"m must have shape (..., 3, 3), got {a.shape}"
        raise InputError(msg)
    theta = np.arctan2(a[..., 1, 0], a[..., 0, 0])
    return np.stack([a[..., 0, 2], a[..., 1, 2], wrap_angle(theta)], axis=-1)
