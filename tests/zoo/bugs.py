"""The bug zoo: realistic wrong implementations of every graded function.

Each entry is the cell a student might really write, with one typical
mistake, and declares the graded function that must lose points and a
substring of the feedback that names the symptom (``Entry.loses``). Every
other graded function of the entry's notebook is filled with labkit's
reference (:func:`zoo.submission.write_submission`), so the entry must
keep full marks on those: a bug costs points on its own function only.

The sources are self-contained student code (plain numpy, the notebook's
setup imports only ``numpy as np``): they never call labkit's reference of
the function they implement. Notebook 05's ``mcl_step`` entries call the
helpers the notebook defines (the reference fills), as a student's
``mcl_step`` calls the student's own helpers.

:func:`grade_own_notebooks` grades every entry on the notebooks of its
functions only (one batch, the other notebooks are simply not submitted),
which keeps the whole zoo to well under a minute on two cores.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path
from typing import Any

from autograder.contract import load_contract
from autograder.grader import grade_batch
from autograder.supervisor import GradeConfig
from zoo import Entry
from zoo.submission import SETUP, write_submission

__all__ = ["BUGS", "KINDS", "KINDS_15", "MODIFIES", "bug", "grade_own_notebooks", "notebooks_of"]


def bug(name: str, function: str, source: str, symptom: str) -> Entry:
    """One zoo entry: ``source`` replaces ``function``, which must lose points.

    Parameters
    ----------
    name : str
        Student folder name (``bug_<name>``).
    function : str
        Graded function the source defines.
    source : str
        Cell source (dedented here).
    symptom : str
        Substring of one of the function's feedback lines.
    """
    text = textwrap.dedent(source).lstrip("\n")
    return Entry(f"bug_{name}", {function: text}, loses={function: symptom})


# --------------------------------------------------------------------------- 01_motion

_EXP_BODY = """
    xi = np.asarray(xi, dtype=float)
    vx, vy, w = xi[..., 0], xi[..., 1], xi[..., 2]
    small = np.abs(w) < 1e-6
    ws = np.where(small, 1.0, w)
    a = np.where(small, 1 - w**2 / 6, np.sin(ws) / ws)
    b = np.where(small, w / 2, (1 - np.cos(ws)) / ws)
"""

_COMPOSE = '''
import numpy as np

def se2_compose(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    theta = (a[..., 2] + b[..., 2] + np.pi) % (2 * np.pi) - np.pi
    return np.stack(np.broadcast_arrays(x, y, theta), axis=-1)

def se2_exp(xi):
''' + _EXP_BODY + '''
    theta = (w + np.pi) % (2 * np.pi) - np.pi
    return np.stack([a * vx - b * vy, b * vx + a * vy, theta], axis=-1)
'''

_ODO_CONTROLS = '''
import numpy as np

def _wrap(a):
    return (np.asarray(a, dtype=float) + np.pi) % (2 * np.pi) - np.pi

def _controls(odom_prev, odom_now):
    prev, now = np.asarray(odom_prev, dtype=float), np.asarray(odom_now, dtype=float)
    dx, dy = now[0] - prev[0], now[1] - prev[1]
    trans = np.hypot(dx, dy)
    rot1 = _wrap(np.arctan2(dy, dx) - prev[2]) if trans >= 1e-3 else 0.0
    return rot1, trans, _wrap(now[2] - prev[2] - rot1)

def _normal(a, var):
    if np.any(np.asarray(var) <= 0):
        raise ValueError("a zero variance: a point mass has no density")
    return np.exp(-0.5 * a**2 / var) / np.sqrt(2 * np.pi * var)
'''

# the book's product of Table 5.5 (variances from the odometry), for the density's bugs
_ODO_DENSITY_HEAD = '''
def motion_model_odometry(x_t, x_prev, odom_prev, odom_now, alphas):
    a1, a2, a3, a4 = alphas
    rot1, trans, rot2 = _controls(odom_prev, odom_now)
    t1 = min(abs(rot1), np.pi - abs(rot1)) ** 2
    t2 = min(abs(rot2), np.pi - abs(rot2)) ** 2
    xt, xp = np.broadcast_arrays(np.asarray(x_t, dtype=float), np.asarray(x_prev, dtype=float))
    dx, dy = xt[..., 0] - xp[..., 0], xt[..., 1] - xp[..., 1]
    trans_h = np.hypot(dx, dy)
    rot1_h = _wrap(np.arctan2(dy, dx) - xp[..., 2])
    rot2_h = _wrap(xt[..., 2] - xp[..., 2] - rot1_h)
    p = (_normal(_wrap(rot1 - rot1_h), a1 * t1 + a2 * trans**2)
         * _normal(trans - trans_h, a3 * trans**2 + a4 * (t1 + t2))
         * _normal(_wrap(rot2 - rot2_h), a1 * t2 + a2 * trans**2))
'''

MOTION = [
    bug("exp_degrees", "se2_exp", '''
        import numpy as np

        def se2_exp(xi):
            xi = np.asarray(xi, dtype=float)
            vx, vy = xi[..., 0], xi[..., 1]
            w = np.deg2rad(xi[..., 2])  # omega taken for degrees
            small = np.abs(w) < 1e-6
            ws = np.where(small, 1.0, w)
            a = np.where(small, 1 - w**2 / 6, np.sin(ws) / ws)
            b = np.where(small, w / 2, (1 - np.cos(ws)) / ws)
            theta = (w + np.pi) % (2 * np.pi) - np.pi
            return np.stack([a * vx - b * vy, b * vx + a * vy, theta], axis=-1)
        ''', "largest difference"),
    bug("exp_omega_zero", "se2_exp", '''
        import numpy as np

        def se2_exp(xi):
            xi = np.asarray(xi, dtype=float)
            vx, vy, w = xi[..., 0], xi[..., 1], xi[..., 2]
            with np.errstate(all="ignore"):
                a, b = np.sin(w) / w, (1 - np.cos(w)) / w  # 0 / 0 at omega = 0
            theta = (w + np.pi) % (2 * np.pi) - np.pi
            return np.stack([a * vx - b * vy, b * vx + a * vy, theta], axis=-1)
        ''', "NaN where a number was expected"),
    bug("exp_theta_not_wrapped", "se2_exp", '''
        import numpy as np

        def se2_exp(xi):
            xi = np.asarray(xi, dtype=float)
            vx, vy, w = xi[..., 0], xi[..., 1], xi[..., 2]
            small = np.abs(w) < 1e-6
            ws = np.where(small, 1.0, w)
            a = np.where(small, 1 - w**2 / 6, np.sin(ws) / ws)
            b = np.where(small, w / 2, (1 - np.cos(ws)) / ws)
            return np.stack([a * vx - b * vy, b * vx + a * vy, w], axis=-1)  # omega unwrapped
        ''', "not wrapped to [-pi, pi)"),
    bug("exp_straight_then_turn", "se2_exp", '''
        import numpy as np

        def se2_exp(xi):
            xi = np.asarray(xi, dtype=float)
            theta = (xi[..., 2] + np.pi) % (2 * np.pi) - np.pi
            return np.stack([xi[..., 0], xi[..., 1], theta], axis=-1)  # no arc: drive, then turn
        ''', "distance travelled"),
    bug("compose_wrong_order", "se2_compose", '''
        import numpy as np

        def se2_compose(a, b):
            a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            c, s = np.cos(b[..., 2]), np.sin(b[..., 2])  # b . a: a taken in b's frame
            x = b[..., 0] + c * a[..., 0] - s * a[..., 1]
            y = b[..., 1] + s * a[..., 0] + c * a[..., 1]
            theta = (a[..., 2] + b[..., 2] + np.pi) % (2 * np.pi) - np.pi
            return np.stack(np.broadcast_arrays(x, y, theta), axis=-1)
        ''', "[order] a . b differs from b . a (first a, then b in a's frame)"),
    bug("compose_rotation_transposed", "se2_compose", '''
        import numpy as np

        def se2_compose(a, b):
            a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
            x = a[..., 0] + c * b[..., 0] + s * b[..., 1]  # R(theta)^T instead of R(theta)
            y = a[..., 1] - s * b[..., 0] + c * b[..., 1]
            theta = (a[..., 2] + b[..., 2] + np.pi) % (2 * np.pi) - np.pi
            return np.stack(np.broadcast_arrays(x, y, theta), axis=-1)
        ''', "a . a^-1 is off the identity"),
    bug("compose_theta_not_wrapped", "se2_compose", '''
        import numpy as np

        def se2_compose(a, b):
            a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
            x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
            y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
            return np.stack(np.broadcast_arrays(x, y, a[..., 2] + b[..., 2]), axis=-1)
        ''', "not wrapped to [-pi, pi)"),
    bug("compose_no_broadcast", "se2_compose", '''
        import numpy as np

        def se2_compose(a, b):
            a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            out = np.empty_like(a)  # the shape of a, whatever b is
            c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
            out[..., 0] = a[..., 0] + c * b[..., 0] - s * b[..., 1]
            out[..., 1] = a[..., 1] + s * b[..., 0] + c * b[..., 1]
            out[..., 2] = (a[..., 2] + b[..., 2] + np.pi) % (2 * np.pi) - np.pi
            return out
        ''', "raised ValueError"),
    bug("propagate_euler", "propagate", _COMPOSE + '''
def propagate(x0, twist, t):
    x0, twist = np.asarray(x0, dtype=float), np.asarray(twist, dtype=float)
    th = x0[..., 2]  # one Euler step: heading held at its start value
    x = x0[..., 0] + t * (twist[..., 0] * np.cos(th) - twist[..., 1] * np.sin(th))
    y = x0[..., 1] + t * (twist[..., 0] * np.sin(th) + twist[..., 1] * np.cos(th))
    theta = (th + t * twist[..., 2] + np.pi) % (2 * np.pi) - np.pi
    return np.stack(np.broadcast_arrays(x, y, theta), axis=-1)
''', "propagate(propagate(x0, u, t1), u, t2) differs"),
    bug("propagate_wrong_order", "propagate", _COMPOSE + '''
def propagate(x0, twist, t):
    return se2_compose(se2_exp(t * np.asarray(twist, dtype=float)), x0)  # Exp(t u) . x0
''', "[random] 10 start poses with 10 twists, t = 0.7 s"),
    bug("propagate_t_ignored", "propagate", _COMPOSE + '''
def propagate(x0, twist, t):
    return se2_compose(x0, se2_exp(np.asarray(twist, dtype=float)))  # always one second
''', "[t_zero] t = 0 returns x0"),
    bug("sampler_shared_noise", "sample_motion_model_velocity", _COMPOSE + '''
def sample_motion_model_velocity(poses, twist, dt, cov, rng):
    dv = rng.multivariate_normal(np.zeros(3), cov)  # one noise sample for every particle
    return se2_compose(poses, se2_exp(dt * (np.asarray(twist, dtype=float) + dv)))
''', "noise mean is not zero"),
    bug("sampler_noise_on_pose", "sample_motion_model_velocity", _COMPOSE + '''
def sample_motion_model_velocity(poses, twist, dt, cov, rng):
    poses = np.asarray(poses, dtype=float)
    moved = se2_compose(poses, se2_exp(dt * np.asarray(twist, dtype=float)))
    noisy = moved + dt * rng.multivariate_normal(np.zeros(3), cov, size=len(poses))
    noisy[:, 2] = (noisy[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return noisy  # noise added to the world-frame pose, not to the twist
''', "noise covariance does not match cov"),
    bug("sampler_cov_as_std", "sample_motion_model_velocity", _COMPOSE + '''
def sample_motion_model_velocity(poses, twist, dt, cov, rng):
    poses = np.asarray(poses, dtype=float)
    dv = rng.standard_normal((len(poses), 3)) * np.diag(cov)  # variances used as std devs
    return se2_compose(poses, se2_exp(dt * (np.asarray(twist, dtype=float) + dv)))
''', "noise covariance does not match cov"),
    bug("sampler_global_rng", "sample_motion_model_velocity", _COMPOSE + '''
def sample_motion_model_velocity(poses, twist, dt, cov, rng):
    poses = np.asarray(poses, dtype=float)
    dv = np.random.multivariate_normal(np.zeros(3), cov, size=len(poses))  # not from rng
    return se2_compose(poses, se2_exp(dt * (np.asarray(twist, dtype=float) + dv)))
''', "same seed gave different samples"),
    bug("sampler_noise_not_scaled_by_dt", "sample_motion_model_velocity", _COMPOSE + '''
def sample_motion_model_velocity(poses, twist, dt, cov, rng):
    poses = np.asarray(poses, dtype=float)
    dv = rng.multivariate_normal(np.zeros(3), cov, size=len(poses))
    return se2_compose(poses, se2_exp(dt * np.asarray(twist, dtype=float) + dv))
''', "[dt_zero] dt = 0 leaves every pose where it was"),
    bug("sampler_theta_not_wrapped", "sample_motion_model_velocity", _COMPOSE + '''
def sample_motion_model_velocity(poses, twist, dt, cov, rng):
    poses = np.asarray(poses, dtype=float)
    dv = rng.multivariate_normal(np.zeros(3), cov, size=len(poses))
    moved = se2_compose(poses, se2_exp(dt * (np.asarray(twist, dtype=float) + dv)))
    moved[:, 2] = poses[:, 2] + dt * (twist[2] + dv[:, 2])  # heading re-added, unwrapped
    return moved
''', "not wrapped to [-pi, pi)"),
    bug("wheels_swapped", "wheel_speeds_to_twist", '''
        import numpy as np

        def wheel_speeds_to_twist(omega_left, omega_right, wheel_radius=0.033,
                                  wheel_separation=0.160):
            wl, wr = np.broadcast_arrays(np.asarray(omega_left, float),
                                         np.asarray(omega_right, float))
            v = wheel_radius * (wr + wl) / 2
            omega = wheel_radius * (wl - wr) / wheel_separation  # turns the wrong way
            return np.stack([v, np.zeros_like(v), omega], axis=-1)
        ''', "[spin] opposite wheel speeds: v = 0 (turning on the spot)"),
    bug("wheels_no_half", "wheel_speeds_to_twist", '''
        import numpy as np

        def wheel_speeds_to_twist(omega_left, omega_right, wheel_radius=0.033,
                                  wheel_separation=0.160):
            wl, wr = np.broadcast_arrays(np.asarray(omega_left, float),
                                         np.asarray(omega_right, float))
            v = wheel_radius * (wr + wl)  # the mean of the wheels needs / 2
            omega = wheel_radius * (wr - wl) / wheel_separation
            return np.stack([v, np.zeros_like(v), omega], axis=-1)
        ''', "[straight] equal wheel speeds: omega = 0"),
    bug("wheels_scalar_shape", "wheel_speeds_to_twist", '''
        import numpy as np

        def wheel_speeds_to_twist(omega_left, omega_right, wheel_radius=0.033,
                                  wheel_separation=0.160):
            wl, wr = np.atleast_1d(omega_left), np.atleast_1d(omega_right)
            v = wheel_radius * (wr + wl) / 2
            omega = wheel_radius * (wr - wl) / wheel_separation
            return np.column_stack([v, np.zeros_like(v), omega])  # (1, 3) for scalars
        ''', "returned shape (1, 3)"),
    bug("odometry_world_delta", "sample_motion_model_odometry", '''
import numpy as np

def sample_motion_model_odometry(poses, odom_prev, odom_now, alphas, rng):
    poses = np.asarray(poses, dtype=float)
    delta = np.asarray(odom_now, dtype=float) - np.asarray(odom_prev, dtype=float)
    out = poses + delta  # the increment added in the odometry frame, not in each particle's
    out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return out
''', "[noise_free]"),
    bug("odometry_reversing_as_half_turns", "sample_motion_model_odometry", _ODO_CONTROLS + '''
def sample_motion_model_odometry(poses, odom_prev, odom_now, alphas, rng):
    poses = np.asarray(poses, dtype=float)
    a1, a2, a3, a4 = alphas
    rot1, trans, rot2 = _controls(odom_prev, odom_now)
    n = len(poses)  # the variances as printed: a reversal counts as two half turns
    r1 = rot1 - rng.normal(0.0, np.sqrt(a1 * rot1**2 + a2 * trans**2), n)
    tr = trans - rng.normal(0.0, np.sqrt(a3 * trans**2 + a4 * (rot1**2 + rot2**2)), n)
    r2 = rot2 - rng.normal(0.0, np.sqrt(a1 * rot2**2 + a2 * trans**2), n)
    th = poses[:, 2] + r1
    return np.column_stack([poses[:, 0] + tr * np.cos(th), poses[:, 1] + tr * np.sin(th),
                            _wrap(th + r2)])
''', "[backwards_noise]"),
    bug("odometry_shared_noise", "sample_motion_model_odometry", _ODO_CONTROLS + '''
def sample_motion_model_odometry(poses, odom_prev, odom_now, alphas, rng):
    poses = np.asarray(poses, dtype=float)
    a1, a2, a3, a4 = alphas
    rot1, trans, rot2 = _controls(odom_prev, odom_now)
    t1 = min(abs(rot1), np.pi - abs(rot1)) ** 2
    t2 = min(abs(rot2), np.pi - abs(rot2)) ** 2
    sd = np.sqrt([a1 * t1 + a2 * trans**2, a3 * trans**2 + a4 * (t1 + t2), a1 * t2 + a2 * trans**2])
    e = rng.normal(0.0, sd)  # one noise sample for every particle
    th = poses[:, 2] + rot1 - e[0]
    return np.column_stack([poses[:, 0] + (trans - e[1]) * np.cos(th),
                            poses[:, 1] + (trans - e[1]) * np.sin(th), _wrap(th + rot2 - e[2])])
''', "[moments]"),
    bug("odometry_density_over_controls", "motion_model_odometry", _ODO_CONTROLS
        + _ODO_DENSITY_HEAD + '''
    return p  # the book's product: a density over (rot1, trans, rot2), not over poses
''', "divide by trans^"),
    bug("odometry_density_hypothesis_variances", "motion_model_odometry", _ODO_CONTROLS + '''
def motion_model_odometry(x_t, x_prev, odom_prev, odom_now, alphas):
    a1, a2, a3, a4 = alphas
    rot1, trans, rot2 = _controls(odom_prev, odom_now)
    xt, xp = np.broadcast_arrays(np.asarray(x_t, dtype=float), np.asarray(x_prev, dtype=float))
    dx, dy = xt[..., 0] - xp[..., 0], xt[..., 1] - xp[..., 1]
    trans_h = np.hypot(dx, dy)
    rot1_h = _wrap(np.arctan2(dy, dx) - xp[..., 2])
    rot2_h = _wrap(xt[..., 2] - xp[..., 2] - rot1_h)
    t1 = np.minimum(np.abs(rot1_h), np.pi - np.abs(rot1_h)) ** 2
    t2 = np.minimum(np.abs(rot2_h), np.pi - np.abs(rot2_h)) ** 2
    # Table 5.5 as printed: the variances of the hypothesised motion, not of the odometry
    p = (_normal(_wrap(rot1 - rot1_h), a1 * t1 + a2 * trans_h**2)
         * _normal(trans - trans_h, a3 * trans_h**2 + a4 * (t1 + t2))
         * _normal(_wrap(rot2 - rot2_h), a1 * t2 + a2 * trans_h**2))
    return p / trans_h
''', "[random]"),
    bug("odometry_density_angles_not_wrapped", "motion_model_odometry", _ODO_CONTROLS + '''
def motion_model_odometry(x_t, x_prev, odom_prev, odom_now, alphas):
    a1, a2, a3, a4 = alphas
    rot1, trans, rot2 = _controls(odom_prev, odom_now)
    t1 = min(abs(rot1), np.pi - abs(rot1)) ** 2
    t2 = min(abs(rot2), np.pi - abs(rot2)) ** 2
    xt, xp = np.broadcast_arrays(np.asarray(x_t, dtype=float), np.asarray(x_prev, dtype=float))
    dx, dy = xt[..., 0] - xp[..., 0], xt[..., 1] - xp[..., 1]
    trans_h = np.hypot(dx, dy)
    rot1_h = np.arctan2(dy, dx) - xp[..., 2]  # differences of headings left unwrapped
    rot2_h = xt[..., 2] - xp[..., 2] - rot1_h
    p = (_normal(rot1 - rot1_h, a1 * t1 + a2 * trans**2)
         * _normal(trans - trans_h, a3 * trans**2 + a4 * (t1 + t2))
         * _normal(rot2 - rot2_h, a1 * t2 + a2 * trans**2))
    return p / trans_h
''', "[many_turns]"),
]

# --------------------------------------------------------------------------- 02_beam_model

_NDTR = "from scipy.special import ndtr\n"

BEAM = [
    bug("endpoints_offset_not_rotated", "beam_endpoints", '''
        import numpy as np

        def beam_endpoints(poses, ranges, angles, sensor_offset=(0.0, 0.0, 0.0)):
            p = np.asarray(poses, dtype=float)
            ox, oy, oth = np.asarray(sensor_offset, dtype=float)
            xs, ys = p[:, 0] + ox, p[:, 1] + oy  # offset added in the world frame
            phi = (p[:, 2] + oth)[:, None] + np.asarray(angles, float)[None, :]
            z = np.asarray(ranges, dtype=float)
            return np.stack([xs[:, None] + z * np.cos(phi), ys[:, None] + z * np.sin(phi)], -1)
        ''', "[sensor_offset] laser mounted off-centre and rotated by pi/2"),
    bug("endpoints_offset_yaw_ignored", "beam_endpoints", '''
        import numpy as np

        def beam_endpoints(poses, ranges, angles, sensor_offset=(0.0, 0.0, 0.0)):
            p = np.asarray(poses, dtype=float)
            ox, oy, _ = np.asarray(sensor_offset, dtype=float)
            c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
            xs, ys = p[:, 0] + c * ox - s * oy, p[:, 1] + s * ox + c * oy
            phi = p[:, 2][:, None] + np.asarray(angles, float)[None, :]  # laser yaw forgotten
            z = np.asarray(ranges, dtype=float)
            return np.stack([xs[:, None] + z * np.cos(phi), ys[:, None] + z * np.sin(phi)], -1)
        ''', "[single] one pose, one beam, laser rotated by pi"),
    bug("p_hit_no_normaliser", "p_hit", '''
        import numpy as np

        def p_hit(z, z_star, sigma_hit, z_max):
            z, z_star = np.broadcast_arrays(np.asarray(z, float), np.asarray(z_star, float))
            g = np.exp(-0.5 * ((z - z_star) / sigma_hit) ** 2) / (sigma_hit * np.sqrt(2 * np.pi))
            return np.where((z >= 0) & (z <= z_max), g, 0.0)  # eta forgotten
        ''', "p_hit integrates to"),
    bug("p_hit_variance_for_std", "p_hit", _NDTR + '''
import numpy as np

def p_hit(z, z_star, sigma_hit, z_max):
    z, z_star = np.broadcast_arrays(np.asarray(z, float), np.asarray(z_star, float))
    eta = 1.0 / (ndtr((z_max - z_star) / sigma_hit) - ndtr(-z_star / sigma_hit))
    g = np.exp(-0.5 * (z - z_star) ** 2 / sigma_hit) / np.sqrt(2 * np.pi * sigma_hit)
    return np.where((z >= 0) & (z <= z_max), eta * g, 0.0)  # sigma used as the variance
''', "[values] densities on a grid of ranges, two z* and sigma"),
    bug("p_hit_not_cut_at_z_max", "p_hit", _NDTR + '''
import numpy as np

def p_hit(z, z_star, sigma_hit, z_max):
    z, z_star = np.broadcast_arrays(np.asarray(z, float), np.asarray(z_star, float))
    eta = 1.0 / (ndtr((z_max - z_star) / sigma_hit) - ndtr(-z_star / sigma_hit))
    g = np.exp(-0.5 * ((z - z_star) / sigma_hit) ** 2) / (sigma_hit * np.sqrt(2 * np.pi))
    return eta * g  # not zero outside [0, z_max]
''', "[outside] zero for z < 0 and z > z_max"),
    bug("p_short_not_truncated", "p_short", '''
        import numpy as np

        def p_short(z, z_star, lambda_short):
            z, z_star = np.broadcast_arrays(np.asarray(z, float), np.asarray(z_star, float))
            eta = 1.0 / (1.0 - np.exp(-lambda_short * z_star))
            dens = eta * lambda_short * np.exp(-lambda_short * z)
            return np.where(z >= 0, dens, 0.0)  # not cut at z*
        ''', "p_short integrates to"),
    bug("p_short_no_normaliser", "p_short", '''
        import numpy as np

        def p_short(z, z_star, lambda_short):
            z, z_star = np.broadcast_arrays(np.asarray(z, float), np.asarray(z_star, float))
            inside = (z >= 0) & (z <= z_star)
            return np.where(inside, lambda_short * np.exp(-lambda_short * z), 0.0)  # no eta
        ''', "p_short integrates to"),
    bug("p_max_point_mass", "p_max", '''
        import numpy as np

        def p_max(z, z_max, width):
            z = np.asarray(z, dtype=float)
            return np.where(z == z_max, 1.0, 0.0)  # a "probability" at z_max only
        ''', "p_max integrates to"),
    bug("p_rand_not_zero_outside", "p_rand", '''
        import numpy as np

        def p_rand(z, z_max):
            return np.full(np.shape(z), 1.0 / z_max)  # also beyond z_max and below 0
        ''', "[values] 1/z_max on [0, z_max], z = 0 and z = z_max included, zero outside"),
    bug("mixture_without_p_max", "beam_mixture", '''
        from labkit.sensor import BeamModelParams
        import numpy as np

        def beam_mixture(z, z_star, params):
            q = params
            return (q.w_hit * p_hit(z, z_star, q.sigma_hit, q.z_max)
                    + q.w_short * p_short(z, z_star, q.lambda_short)
                    + q.w_rand * p_rand(z, q.z_max))  # the max-range component is missing
        ''', "the mixture integrates to"),
    bug("scan_log_of_zero", "scan_log_likelihood", '''
        import numpy as np

        def scan_log_likelihood(z, z_star, params):
            z = np.asarray(z, dtype=float)
            ok = np.isfinite(z) & (z >= params.range_min) & (z <= params.z_max)
            p = beam_mixture(z[None, :], np.asarray(z_star, float), params)
            p = np.where(ok[None, :], p, 0.0)  # invalid beams get probability 0 ...
            with np.errstate(divide="ignore"):
                return np.sum(np.log(p), axis=1)  # ... and log(0) = -inf
        ''', "infinite values differ"),
    bug("scan_max_range_dropped", "scan_log_likelihood", '''
        import numpy as np

        def scan_log_likelihood(z, z_star, params):
            z = np.asarray(z, dtype=float)
            ok = np.isfinite(z) & (z >= params.range_min) & (z < params.z_max)  # z_max dropped
            p = beam_mixture(z[ok][None, :], np.asarray(z_star, float)[:, ok], params)
            return np.sum(np.log(p), axis=1)
        ''', "[max_range] beams exactly at z_max are valid (p_max)"),
    bug("scan_mean_not_sum", "scan_log_likelihood", '''
        import numpy as np

        def scan_log_likelihood(z, z_star, params):
            z = np.asarray(z, dtype=float)
            ok = np.isfinite(z) & (z >= params.range_min) & (z <= params.z_max)
            p = beam_mixture(z[ok][None, :], np.asarray(z_star, float)[:, ok], params)
            if not ok.any():
                return np.zeros(len(z_star))
            return np.mean(np.log(p), axis=1)  # averaged over beams
        ''', "[values] 24 valid beams, 5 particles"),
    bug("field_offset_ignored", "likelihood_field_log_likelihood", '''
        import numpy as np

        def likelihood_field_log_likelihood(poses, z, angles, field, params,
                                            sensor_offset=(0.0, 0.0, 0.0)):
            p, z = np.asarray(poses, float), np.asarray(z, float)
            a = np.asarray(angles, float)
            ok = np.isfinite(z) & (z >= params.range_min) & (z < params.z_max)
            phi = p[:, 2][:, None] + a[ok][None, :]  # the laser is taken at the robot's origin
            ends = np.stack([p[:, 0][:, None] + z[ok] * np.cos(phi),
                             p[:, 1][:, None] + z[ok] * np.sin(phi)], axis=-1)
            d = field.lookup(ends)
            s = params.sigma_hit
            g = np.exp(-0.5 * (d / s) ** 2) / (s * np.sqrt(2 * np.pi))
            return np.sum(np.log(params.w_hit * g + params.w_rand / params.z_max), axis=1)
        ''', "[sensor_offset] laser mounted off-centre and rotated"),
    bug("field_max_range_kept", "likelihood_field_log_likelihood", '''
        import numpy as np

        def likelihood_field_log_likelihood(poses, z, angles, field, params,
                                            sensor_offset=(0.0, 0.0, 0.0)):
            p, z = np.asarray(poses, float), np.asarray(z, float)
            a = np.asarray(angles, float)
            ok = np.isfinite(z) & (z >= params.range_min) & (z <= params.z_max)  # keeps z_max
            ox, oy, oth = np.asarray(sensor_offset, float)
            c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
            xs, ys = p[:, 0] + c * ox - s * oy, p[:, 1] + s * ox + c * oy
            phi = (p[:, 2] + oth)[:, None] + a[ok][None, :]
            ends = np.stack([xs[:, None] + z[ok] * np.cos(phi),
                             ys[:, None] + z[ok] * np.sin(phi)], axis=-1)
            d = field.lookup(ends)
            sg = params.sigma_hit
            g = np.exp(-0.5 * (d / sg) ** 2) / (sg * np.sqrt(2 * np.pi))
            return np.sum(np.log(params.w_hit * g + params.w_rand / params.z_max), axis=1)
        ''', "[max_range_skipped] max-range, NaN and zero beams are skipped"),
    bug("beam_em_untruncated_lambda", "beam_em_step", '''
        def beam_em_step(z, z_star, params):
            z, z_star = np.asarray(z, dtype=float), np.asarray(z_star, dtype=float)
            q = params
            p = np.stack([q.w_hit * p_hit(z, z_star, q.sigma_hit, q.z_max),
                          q.w_short * p_short(z, z_star, q.lambda_short),
                          q.w_max * p_max(z, q.z_max, q.max_width),
                          q.w_rand * p_rand(z, q.z_max)])
            e = p / p.sum(axis=0)
            n = e.sum(axis=1)
            sigma = np.sqrt(np.sum(e[0] * (z - z_star) ** 2) / n[0])
            lam = n[1] / np.sum(e[1] * z)  # the book's: an untruncated exponential
            return np.concatenate([n / len(z), [sigma, lam]])
        ''', "lambda_short = "),
    bug("beam_em_weights_left_out", "beam_em_step", '''
        def beam_em_step(z, z_star, params):
            z, z_star = np.asarray(z, dtype=float), np.asarray(z_star, dtype=float)
            q = params
            p = np.stack([p_hit(z, z_star, q.sigma_hit, q.z_max),  # the weights left out
                          p_short(z, z_star, q.lambda_short),
                          p_max(z, q.z_max, q.max_width), p_rand(z, q.z_max)])
            e = p / p.sum(axis=0)
            n = e.sum(axis=1)
            sigma = np.sqrt(np.sum(e[0] * (z - z_star) ** 2) / n[0])
            with np.errstate(divide="ignore"):
                eta = np.where(z_star > 0, 1.0 / -np.expm1(-q.lambda_short * z_star), 1.0)
            den = np.sum(e[1] * (z + (eta - 1) * (z_star + 1 / q.lambda_short)))
            return np.concatenate([n / len(z), [sigma, np.sum(e[1] * eta) / den]])
        ''', "[values]"),
    bug("beam_em_variance_for_sigma", "beam_em_step", '''
        def beam_em_step(z, z_star, params):
            z, z_star = np.asarray(z, dtype=float), np.asarray(z_star, dtype=float)
            q = params
            p = np.stack([q.w_hit * p_hit(z, z_star, q.sigma_hit, q.z_max),
                          q.w_short * p_short(z, z_star, q.lambda_short),
                          q.w_max * p_max(z, q.z_max, q.max_width),
                          q.w_rand * p_rand(z, q.z_max)])
            e = p / p.sum(axis=0)
            n = e.sum(axis=1)
            var = np.sum(e[0] * (z - z_star) ** 2) / n[0]  # the variance, not sigma
            with np.errstate(divide="ignore"):
                eta = np.where(z_star > 0, 1.0 / -np.expm1(-q.lambda_short * z_star), 1.0)
            den = np.sum(e[1] * (z + (eta - 1) * (z_star + 1 / q.lambda_short)))
            return np.concatenate([n / len(z), [var, np.sum(e[1] * eta) / den]])
        ''', "[all_hits]"),
]

# --------------------------------------------------------------------------- 03_mapping

MAPPING = [
    bug("logit_inverted", "logit", '''
        import numpy as np

        def logit(p):
            p = np.asarray(p, dtype=float)
            with np.errstate(divide="ignore"):
                return np.log((1 - p) / p)  # odds upside down
        ''', "[values] probabilities strictly between 0 and 1, 1-D and 2-D"),
    bug("logit_clipped", "logit", '''
        import numpy as np

        def logit(p):
            p = np.clip(np.asarray(p, dtype=float), 1e-12, 1 - 1e-12)  # "avoid" infinities
            return np.log(p / (1 - p))
        ''', "infinite values differ"),
    bug("inverse_logit_overflow", "inverse_logit", '''
        import numpy as np

        def inverse_logit(l):
            e = np.exp(np.asarray(l, dtype=float))
            with np.errstate(over="ignore", invalid="ignore"):
                return e / (1 + e)  # inf / inf for large l
        ''', "NaN where a number was expected"),
    bug("world_to_cell_swapped", "world_to_cell", '''
        import numpy as np

        def world_to_cell(points, origin, resolution):
            p = np.asarray(points, dtype=float)
            x0, y0, yaw = np.asarray(origin, dtype=float)
            dx, dy = p[..., 0] - x0, p[..., 1] - y0
            u = (np.cos(yaw) * dx + np.sin(yaw) * dy) / resolution
            v = (-np.sin(yaw) * dx + np.cos(yaw) * dy) / resolution
            return np.stack([np.floor(u), np.floor(v)], axis=-1).astype(int)  # [col, row]
        ''', "[values] 10 points, origin at zero, 0.1 m cells"),
    bug("world_to_cell_truncates", "world_to_cell", '''
        import numpy as np

        def world_to_cell(points, origin, resolution):
            p = np.asarray(points, dtype=float)
            x0, y0, yaw = np.asarray(origin, dtype=float)
            dx, dy = p[..., 0] - x0, p[..., 1] - y0
            u = (np.cos(yaw) * dx + np.sin(yaw) * dy) / resolution
            v = (-np.sin(yaw) * dx + np.cos(yaw) * dy) / resolution
            return np.stack([v, u], axis=-1).astype(int)  # int() rounds towards zero
        ''', "[negative] negative coordinates round down (floor), not towards zero"),
    bug("world_to_cell_yaw_ignored", "world_to_cell", '''
        import numpy as np

        def world_to_cell(points, origin, resolution):
            p = np.asarray(points, dtype=float)
            col = np.floor((p[..., 0] - origin[0]) / resolution)
            row = np.floor((p[..., 1] - origin[1]) / resolution)
            return np.stack([row, col], axis=-1).astype(int)
        ''', "[rotated_origin] an origin with non-zero yaw"),
    bug("bresenham_end_missing", "bresenham", '''
        import numpy as np

        def bresenham(r0, c0, r1, c1):
            dr, dc = r1 - r0, c1 - c0
            n = max(abs(dr), abs(dc))
            cells = [(r0, c0)]
            for i in range(1, n):  # stops one cell short of the end
                cells.append((r0 + round(i * dr / n), c0 + round(i * dc / n)))
            return np.array(cells, dtype=int)
        ''', "cells, expected"),  # one cell short of max(|dr|, |dc|) + 1
    bug("bresenham_row_col_swapped", "bresenham", '''
        import numpy as np

        def bresenham(r0, c0, r1, c1):
            n = max(abs(r1 - r0), abs(c1 - c0))
            t = np.arange(n + 1) / max(n, 1)
            rows = np.floor(r0 + t * (r1 - r0) + 0.5).astype(int)
            cols = np.floor(c0 + t * (c1 - c0) + 0.5).astype(int)
            return np.column_stack([cols, rows])  # [x, y] instead of [row, col]
        ''', "[octants] 10 lines in all octants (no rounding ties), endpoints included"),
    bug("bresenham_4_connected", "bresenham", '''
        import numpy as np

        def bresenham(r0, c0, r1, c1):
            cells, r, c = [(r0, c0)], r0, c0
            while (r, c) != (r1, c1):  # one axis per step: a staircase
                if abs(r1 - r) >= abs(c1 - c):
                    r += 1 if r1 > r else -1
                else:
                    c += 1 if c1 > c else -1
                cells.append((r, c))
            return np.array(cells, dtype=int)
        ''', "cells, expected"),
    bug("ism_beyond_hit_occupied", "inverse_sensor_model", '''
        import numpy as np

        def inverse_sensor_model(cell_ranges, z, z_max, params):
            r = np.asarray(cell_ranges, dtype=float)
            lg = lambda p: np.log(p / (1 - p))
            out = np.full(r.shape, lg(params.p_prior))
            if z < z_max:
                out[r < z - params.alpha / 2] = lg(params.p_free)
                out[r >= z - params.alpha / 2] = lg(params.p_occ)  # also every cell beyond
            else:
                out[r <= z_max] = lg(params.p_free)
            return out
        ''', "[hit] a hit: free before, occupied within alpha/2, prior beyond"),
    bug("ism_max_range_occupied", "inverse_sensor_model", '''
        import numpy as np

        def inverse_sensor_model(cell_ranges, z, z_max, params):
            r = np.asarray(cell_ranges, dtype=float)
            lg = lambda p: np.log(p / (1 - p))
            out = np.full(r.shape, lg(params.p_prior))
            z = min(z, z_max)  # a max-range return treated as a hit at z_max
            out[r < z - params.alpha / 2] = lg(params.p_free)
            out[np.abs(r - z) <= params.alpha / 2] = lg(params.p_occ)
            return out
        ''', "[max_range] z = z_max, z = inf and z > z_max only clear cells up to z_max"),
    bug("ism_prior_zero", "inverse_sensor_model", '''
        import numpy as np

        def inverse_sensor_model(cell_ranges, z, z_max, params):
            r = np.asarray(cell_ranges, dtype=float)
            lg = lambda p: np.log(p / (1 - p))
            out = np.zeros(r.shape)  # l0 assumed 0 (p_prior = 0.5)
            if z < z_max:
                out[r < z - params.alpha / 2] = lg(params.p_free)
                out[np.abs(r - z) <= params.alpha / 2] = lg(params.p_occ)
            else:
                out[r <= z_max] = lg(params.p_free)
            return out
        ''', "[prior] p_prior other than 0.5: cells beyond the hit keep l0"),
    bug("ism_full_alpha", "inverse_sensor_model", '''
        import numpy as np

        def inverse_sensor_model(cell_ranges, z, z_max, params):
            r = np.asarray(cell_ranges, dtype=float)
            lg = lambda p: np.log(p / (1 - p))
            out = np.full(r.shape, lg(params.p_prior))
            if z < z_max:
                out[r < z - params.alpha] = lg(params.p_free)
                out[np.abs(r - z) <= params.alpha] = lg(params.p_occ)  # alpha, not alpha / 2
            else:
                out[r <= z_max] = lg(params.p_free)
            return out
        ''', "[thickness] cells just inside, just outside and exactly at z - alpha/2"),
    bug("update_without_l0", "update_log_odds", '''
        import numpy as np

        def update_log_odds(l_prev, l_ism, l0, l_min=-10.0, l_max=10.0):
            return np.clip(np.asarray(l_prev, float) + l_ism, l_min, l_max)  # l0 not subtracted
        ''', "[prior] a prior l0 other than zero is subtracted"),
    bug("update_not_clamped", "update_log_odds", '''
        import numpy as np

        def update_log_odds(l_prev, l_ism, l0, l_min=-10.0, l_max=10.0):
            return np.asarray(l_prev, float) + np.asarray(l_ism, float) - l0  # no clamping
        ''', "[clamped] results beyond [l_min, l_max] are clamped (default and custom limits)"),
    bug("update_clamps_before_adding", "update_log_odds", '''
        import numpy as np

        def update_log_odds(l_prev, l_ism, l0, l_min=-10.0, l_max=10.0):
            return np.clip(np.asarray(l_prev, float), l_min, l_max) + l_ism - l0
        ''', "[clamped] results beyond [l_min, l_max] are clamped (default and custom limits)"),
    bug("trinary_thresholds_swapped", "to_trinary", '''
        import numpy as np

        def to_trinary(log_odds, occupied_thresh=0.65, free_thresh=0.196):
            p = 1 / (1 + np.exp(-np.asarray(log_odds, dtype=float)))
            out = np.full(p.shape, -1, dtype=np.int8)
            out[p > free_thresh] = 100  # the two thresholds swapped
            out[p < occupied_thresh] = 0
            return out
        ''', "[values] a (6, 7) map of log-odds to 100 / 0 / -1"),
    bug("trinary_probability_vs_log_odds", "to_trinary", '''
        import numpy as np

        def to_trinary(log_odds, occupied_thresh=0.65, free_thresh=0.196):
            lo = np.asarray(log_odds, dtype=float)
            out = np.full(lo.shape, -1, dtype=np.int8)
            out[lo > occupied_thresh] = 100  # log-odds compared with probabilities
            out[lo < free_thresh] = 0
            return out
        ''', "[thresholds] log-odds 1e-6 either side of logit(0.65) and logit(0.196)"),
    bug("march_last_free_sample", "ray_march", '''
        import math

        import numpy as np


        def ray_march(grid, sensor_poses, angles, max_range, step):
            poses = np.asarray(sensor_poses, dtype=float)
            angles = np.asarray(angles, dtype=float)
            occ = grid.occupied
            rows, cols = occ.shape
            x0, y0, yaw = grid.origin
            c, s = math.cos(yaw), math.sin(yaw)
            out = np.full((len(poses), len(angles)), float(max_range))
            for i, (x, y, theta) in enumerate(poses):
                for k, a in enumerate(angles):
                    dx, dy = math.cos(theta + a), math.sin(theta + a)
                    for n in range(int(math.floor(max_range / step)) + 1):
                        px, py = x + n * step * dx - x0, y + n * step * dy - y0
                        col = math.floor((c * px + s * py) / grid.resolution)
                        row = math.floor((-s * px + c * py) / grid.resolution)
                        if not (0 <= row < rows and 0 <= col < cols):
                            break
                        if occ[row, col]:
                            out[i, k] = max(n - 1, 0) * step  # the last free sample
                            break
            return out
        ''', "[values]"),  # reports the last free sample, a step short
    bug("march_origin_yaw_ignored", "ray_march", '''
        import math

        import numpy as np


        def ray_march(grid, sensor_poses, angles, max_range, step):
            poses = np.asarray(sensor_poses, dtype=float)
            angles = np.asarray(angles, dtype=float)
            occ = grid.occupied
            rows, cols = occ.shape
            x0, y0, yaw = grid.origin
            c, s = 1.0, 0.0  # the origin's yaw forgotten
            out = np.full((len(poses), len(angles)), float(max_range))
            for i, (x, y, theta) in enumerate(poses):
                for k, a in enumerate(angles):
                    dx, dy = math.cos(theta + a), math.sin(theta + a)
                    for n in range(int(math.floor(max_range / step)) + 1):
                        px, py = x + n * step * dx - x0, y + n * step * dy - y0
                        col = math.floor((c * px + s * py) / grid.resolution)
                        row = math.floor((-s * px + c * py) / grid.resolution)
                        if not (0 <= row < rows and 0 <= col < cols):
                            break
                        if occ[row, col]:
                            out[i, k] = n * step
                            break
            return out
        ''', "[rotated_origin]"),  # map coordinates without the origin's rotation
    bug("dda_traverse_start_cell_dropped", "dda_traverse", '''
        import math

        import numpy as np


        def dda_traverse(grid, pose, angle, max_range):
            x, y, theta = (float(p) for p in pose)
            occ = grid.occupied
            rows, cols = occ.shape
            res = grid.resolution
            x0, y0, yaw = (float(a) for a in grid.origin)
            c, s = math.cos(yaw), math.sin(yaw)
            u = (c * (x - x0) + s * (y - y0)) / res
            v = (-s * (x - x0) + c * (y - y0)) / res
            col, row = math.floor(u), math.floor(v)
            if not (0 <= row < rows and 0 <= col < cols):
                return np.zeros((0, 2), dtype=int)
            du, dv = math.cos(theta - yaw + angle), math.sin(theta - yaw + angle)
            du = 0.0 if abs(du) < 1e-12 else du
            dv = 0.0 if abs(dv) < 1e-12 else dv
            step_c = 1 if du > 0 else -1
            step_r = 1 if dv > 0 else -1
            t_max_c = ((col + (du > 0)) - u) / du if du else math.inf
            t_max_r = ((row + (dv > 0)) - v) / dv if dv else math.inf
            t_delta_c = abs(1 / du) if du else math.inf
            t_delta_r = abs(1 / dv) if dv else math.inf
            cells = []
            while True:
                cells.append((row, col))
                if occ[row, col]:
                    break
                if t_max_c <= t_max_r:
                    t, col = t_max_c, col + step_c
                    t_max_c += t_delta_c
                else:
                    t, row = t_max_r, row + step_r
                    t_max_r += t_delta_r
                if t >= max_range / res or not (0 <= row < rows and 0 <= col < cols):
                    break
            return np.array(cells[1:], dtype=int).reshape(-1, 2)  # the sensor's cell left out
        ''', "[bounds]"),  # the sensor's own cell left out of the walk
    bug("dda_traverse_diagonal_step", "dda_traverse", '''
        import math

        import numpy as np


        def dda_traverse(grid, pose, angle, max_range):
            x, y, theta = (float(p) for p in pose)
            occ = grid.occupied
            rows, cols = occ.shape
            res = grid.resolution
            x0, y0, yaw = (float(a) for a in grid.origin)
            c, s = math.cos(yaw), math.sin(yaw)
            u = (c * (x - x0) + s * (y - y0)) / res
            v = (-s * (x - x0) + c * (y - y0)) / res
            col, row = math.floor(u), math.floor(v)
            if not (0 <= row < rows and 0 <= col < cols):
                return np.zeros((0, 2), dtype=int)
            du, dv = math.cos(theta - yaw + angle), math.sin(theta - yaw + angle)
            du = 0.0 if abs(du) < 1e-12 else du
            dv = 0.0 if abs(dv) < 1e-12 else dv
            step_c = 1 if du > 0 else -1
            step_r = 1 if dv > 0 else -1
            t_max_c = ((col + (du > 0)) - u) / du if du else math.inf
            t_max_r = ((row + (dv > 0)) - v) / dv if dv else math.inf
            t_delta_c = abs(1 / du) if du else math.inf
            t_delta_r = abs(1 / dv) if dv else math.inf
            cells = []
            while True:
                cells.append((row, col))
                if occ[row, col]:
                    break
                if abs(t_max_c - t_max_r) < 1e-9:  # through the corner in one step
                    t, col, row = t_max_c, col + step_c, row + step_r
                    t_max_c += t_delta_c
                    t_max_r += t_delta_r
                elif t_max_c <= t_max_r:
                    t, col = t_max_c, col + step_c
                    t_max_c += t_delta_c
                else:
                    t, row = t_max_r, row + step_r
                    t_max_r += t_delta_r
                if t >= max_range / res or not (0 <= row < rows and 0 <= col < cols):
                    break
            return np.array(cells, dtype=int).reshape(-1, 2)
        ''', "[corners]"),  # both axes stepped at once on a corner: not 4-connected
    bug("dda_traverse_past_max_range", "dda_traverse", '''
        import math

        import numpy as np


        def dda_traverse(grid, pose, angle, max_range):
            x, y, theta = (float(p) for p in pose)
            occ = grid.occupied
            rows, cols = occ.shape
            res = grid.resolution
            x0, y0, yaw = (float(a) for a in grid.origin)
            c, s = math.cos(yaw), math.sin(yaw)
            u = (c * (x - x0) + s * (y - y0)) / res
            v = (-s * (x - x0) + c * (y - y0)) / res
            col, row = math.floor(u), math.floor(v)
            if not (0 <= row < rows and 0 <= col < cols):
                return np.zeros((0, 2), dtype=int)
            du, dv = math.cos(theta - yaw + angle), math.sin(theta - yaw + angle)
            du = 0.0 if abs(du) < 1e-12 else du
            dv = 0.0 if abs(dv) < 1e-12 else dv
            step_c = 1 if du > 0 else -1
            step_r = 1 if dv > 0 else -1
            t_max_c = ((col + (du > 0)) - u) / du if du else math.inf
            t_max_r = ((row + (dv > 0)) - v) / dv if dv else math.inf
            t_delta_c = abs(1 / du) if du else math.inf
            t_delta_r = abs(1 / dv) if dv else math.inf
            cells = []
            while True:
                cells.append((row, col))
                if occ[row, col]:
                    break
                if t_max_c <= t_max_r:
                    t, col = t_max_c, col + step_c
                    t_max_c += t_delta_c
                else:
                    t, row = t_max_r, row + step_r
                    t_max_r += t_delta_r
                if t > max_range / res or not (0 <= row < rows and 0 <= col < cols):
                    break
            return np.array(cells, dtype=int).reshape(-1, 2)
        ''', "[bounds]"),  # a cell entered exactly at max_range is crossed
    bug("dda_traverse_from_cell_corner", "dda_traverse", '''
        import math

        import numpy as np


        def dda_traverse(grid, pose, angle, max_range):
            x, y, theta = (float(p) for p in pose)
            occ = grid.occupied
            rows, cols = occ.shape
            res = grid.resolution
            x0, y0, yaw = (float(a) for a in grid.origin)
            c, s = math.cos(yaw), math.sin(yaw)
            u = (c * (x - x0) + s * (y - y0)) / res
            v = (-s * (x - x0) + c * (y - y0)) / res
            col, row = math.floor(u), math.floor(v)
            if not (0 <= row < rows and 0 <= col < cols):
                return np.zeros((0, 2), dtype=int)
            du, dv = math.cos(theta - yaw + angle), math.sin(theta - yaw + angle)
            du = 0.0 if abs(du) < 1e-12 else du
            dv = 0.0 if abs(dv) < 1e-12 else dv
            step_c = 1 if du > 0 else -1
            step_r = 1 if dv > 0 else -1
            t_max_c = (du > 0) / abs(du) if du else math.inf  # as if from the cell's corner
            t_max_r = (dv > 0) / abs(dv) if dv else math.inf
            t_delta_c = abs(1 / du) if du else math.inf
            t_delta_r = abs(1 / dv) if dv else math.inf
            cells = []
            while True:
                cells.append((row, col))
                if occ[row, col]:
                    break
                if t_max_c <= t_max_r:
                    t, col = t_max_c, col + step_c
                    t_max_c += t_delta_c
                else:
                    t, row = t_max_r, row + step_r
                    t_max_r += t_delta_r
                if t >= max_range / res or not (0 <= row < rows and 0 <= col < cols):
                    break
            return np.array(cells, dtype=int).reshape(-1, 2)
        ''', "[values]"),  # first boundaries measured from the cell's corner
    bug("dda_traverse_wraps_raycaster", "dda_traverse", '''
        import math

        import numpy as np

        from labkit.raycast import Raycaster


        def dda_traverse(grid, pose, angle, max_range):
            """The shipped Raycaster's z*, then the cells under points a tenth of a cell apart."""
            pose = np.asarray(pose, dtype=float)
            z = float(Raycaster(grid, max_range).cast(pose[None, :], [angle])[0, 0])
            x0, y0, yaw = (float(a) for a in grid.origin)
            c, s = math.cos(yaw), math.sin(yaw)
            rows, cols = grid.shape
            cells = []
            for t in np.append(np.arange(0.0, z, grid.resolution / 10), z):
                x = pose[0] + t * math.cos(pose[2] + angle) - x0
                y = pose[1] + t * math.sin(pose[2] + angle) - y0
                col = math.floor((c * x + s * y) / grid.resolution)
                row = math.floor((-s * x + c * y) / grid.resolution)
                if not (0 <= row < rows and 0 <= col < cols):
                    break
                if not cells or cells[-1] != (row, col):
                    cells.append((row, col))
            return np.array(cells, dtype=int).reshape(-1, 2)
        ''', "[values]"),  # wraps the shipped Raycaster (z*) and samples the ray: earns nothing
]

# --------------------------------------------------------------------------- 04_resampling

RESAMPLING = [
    bug("lse_no_max_shift", "log_sum_exp", '''
        import numpy as np

        def log_sum_exp(log_w):
            with np.errstate(all="ignore"):
                return float(np.log(np.sum(np.exp(np.asarray(log_w, dtype=float)))))
        ''', "[underflow] log-weights around -1e4 and +1e3 (exp underflows / overflows)"),
    bug("lse_mean_shift", "log_sum_exp", '''
        import numpy as np

        def log_sum_exp(log_w):
            log_w = np.asarray(log_w, dtype=float)
            m = np.mean(log_w)  # shift by the mean, not the max: exp still overflows
            with np.errstate(all="ignore"):
                return float(m + np.log(np.sum(np.exp(log_w - m))))
        ''', "[one_finite] all -inf but one; a single entry"),
    bug("normalize_not_normalised", "normalize_log_weights", '''
        import numpy as np

        def normalize_log_weights(log_w):
            log_w = np.asarray(log_w, dtype=float)
            top = np.max(log_w)
            if top == -np.inf:
                raise ValueError("all weights are zero")
            return np.exp(log_w - top)  # the largest is 1, but they do not sum to 1
        ''', "weights sum to"),
    bug("normalize_no_max_shift", "normalize_log_weights", '''
        import numpy as np

        def normalize_log_weights(log_w):
            w = np.exp(np.asarray(log_w, dtype=float))
            with np.errstate(all="ignore"):
                return w / np.sum(w)  # 0 / 0 once exp underflows
        ''', "[underflow] log-weights around -1e4 and below -745 (exp underflows)"),
    bug("normalize_all_minus_inf_uniform", "normalize_log_weights", '''
        import numpy as np

        def normalize_log_weights(log_w):
            log_w = np.asarray(log_w, dtype=float)
            top = np.max(log_w)
            if top == -np.inf:
                return np.full(len(log_w), 1.0 / len(log_w))  # silently uniform
            w = np.exp(log_w - top)
            return w / w.sum()
        ''', "expected ValueError"),
    bug("ess_one_over_sum", "effective_sample_size", '''
        import numpy as np

        def effective_sample_size(w):
            return float(1.0 / np.sum(np.asarray(w, dtype=float)))  # 1 / sum(w), always 1
        ''', "[values] 1 / sum(w^2) for uneven weights"),
    bug("ess_squared_sum", "effective_sample_size", '''
        import numpy as np

        def effective_sample_size(w):
            return float(np.sum(np.asarray(w, dtype=float) ** 2))  # sum(w^2), not its inverse
        ''', "[extremes] uniform weights give N, one-hot weights give 1"),
    bug("multinomial_side_left", "multinomial_resample", '''
        import numpy as np

        def multinomial_resample(w, u):
            c = np.cumsum(np.asarray(w, dtype=float))
            return np.searchsorted(c / c[-1], np.asarray(u, dtype=float))  # side="left"
        ''', "[zero_weights] particles of weight zero are never drawn"),
    bug("multinomial_off_by_one", "multinomial_resample", '''
        import numpy as np

        def multinomial_resample(w, u):
            c = np.cumsum(np.asarray(w, dtype=float))
            idx = np.searchsorted(c / c[-1], np.asarray(u, dtype=float), side="right")
            return np.minimum(idx + 1, len(c) - 1)  # "+1 because cumsum starts at w[0]"
        ''', "[sorted_u] 12 particles, sorted uniforms"),
    bug("multinomial_sorts_u", "multinomial_resample", '''
        import numpy as np

        def multinomial_resample(w, u):
            c = np.cumsum(np.asarray(w, dtype=float))
            u = np.sort(np.asarray(u, dtype=float))  # the order of u is lost
            return np.searchsorted(c / c[-1], u, side="right")
        ''', "[unsorted_u] 20 unsorted uniforms (M != N), output in the order of u"),
    bug("systematic_side_left", "systematic_resample", '''
        import numpy as np

        def systematic_resample(w, u0):
            w = np.asarray(w, dtype=float)
            n = len(w)
            c = np.cumsum(w)
            return np.searchsorted(c / c[-1], (u0 + np.arange(n)) / n)  # side="left"
        ''', "[zero_weights] particles of weight zero are never drawn"),
    bug("systematic_u0_not_scaled", "systematic_resample", '''
        import numpy as np

        def systematic_resample(w, u0):
            w = np.asarray(w, dtype=float)
            n = len(w)
            points = (u0 + np.arange(n) / n) % 1.0  # u0 not divided by N
            c = np.cumsum(w)
            return np.searchsorted(c / c[-1], points, side="right")
        ''', "[values] points (k + u0) / N on the cumulative weights"),
    bug("resample_stratified_default", "resample", '''
        import numpy as np

        def resample(w, rng, method="systematic"):
            w = np.asarray(w, dtype=float)
            n = len(w)
            c = np.cumsum(w)
            c = c / c[-1]
            if method == "systematic":
                u = (np.arange(n) + rng.random(n)) / n  # one uniform per particle
            elif method == "multinomial":
                u = rng.random(n)
            else:
                raise ValueError(method)
            return np.searchsorted(c, u, side="right")
        ''', "floor(N w) or ceil(N w)"),
    bug("resample_ignores_rng", "resample", '''
        import numpy as np

        def resample(w, rng, method="systematic"):
            w = np.asarray(w, dtype=float)
            n = len(w)
            c = np.cumsum(w)
            c = c / c[-1]
            if method == "systematic":
                u = (np.random.random() + np.arange(n)) / n  # numpy's global generator
            elif method == "multinomial":
                u = np.random.random(n)
            else:
                raise ValueError(method)
            return np.searchsorted(c, u, side="right")
        ''', "same seed gave different indices"),
    bug("resample_multinomial_by_default", "resample", '''
        import numpy as np

        def resample(w, rng, method="multinomial"):  # the wrong default
            w = np.asarray(w, dtype=float)
            n = len(w)
            c = np.cumsum(w)
            c = c / c[-1]
            u = (rng.random() + np.arange(n)) / n if method == "systematic" else rng.random(n)
            return np.searchsorted(c, u, side="right")
        ''', "[systematic_default] the default method is systematic"),
    bug("resample_multinomial_secretly_systematic", "resample", '''
        import numpy as np

        def resample(w, rng, method="systematic"):
            if method not in ("systematic", "multinomial"):
                raise ValueError(method)
            w = np.asarray(w, dtype=float)
            n = len(w)
            c = np.cumsum(w)
            c = c / c[-1]
            u = (rng.random() + np.arange(n)) / n  # one comb for both methods
            return np.searchsorted(c, u, side="right")
        ''', "copy counts vary far less than multinomial draws"),
]

# --------------------------------------------------------------------------- 05_mcl

_INIT_HEAD = '''
import numpy as np

def initialize_particles_uniform(grid, n, rng):
'''

_STEP_HEAD = '''
import numpy as np

def _sensor_poses(poses, offset):
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    return np.column_stack([poses[:, 0] + c * offset[0] - s * offset[1],
                            poses[:, 1] + s * offset[0] + c * offset[1],
                            poses[:, 2] + offset[2]])

def mcl_step(particles, twist, dt, z, angles, raycaster, params, rng):
    predicted = sample_motion_model_velocity(particles, twist, dt, params.motion_cov, rng)
'''

MCL = [
    bug("init_all_cells", "initialize_particles_uniform", _INIT_HEAD + '''
    h, w = grid.shape
    cells = np.column_stack([rng.integers(0, h, n), rng.integers(0, w, n)])  # any cell
    xy = grid.to_world(cells + rng.random((n, 2)) - 0.5)
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)])
''', "in occupied or unknown cells"),
    bug("init_theta_half_circle", "initialize_particles_uniform", _INIT_HEAD + '''
    free = np.argwhere(grid.free)
    cells = free[rng.integers(0, len(free), n)]
    xy = grid.to_world(cells + rng.random((n, 2)) - 0.5)
    return np.column_stack([xy, rng.uniform(0.0, np.pi, n)])  # headings in [0, pi)
''', "the heading (mean sin) is not uniform"),
    bug("init_row_col_as_xy", "initialize_particles_uniform", _INIT_HEAD + '''
    free = np.argwhere(grid.free)  # [row, col] ...
    cells = free[rng.integers(0, len(free), n)]
    xy = grid.origin[:2] + (cells + rng.random((n, 2))) * grid.resolution  # ... used as [x, y]
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)])
''', "[row, col] = [y, x] convention"),
    bug("init_cell_centres", "initialize_particles_uniform", _INIT_HEAD + '''
    free = np.argwhere(grid.free)
    cells = free[rng.integers(0, len(free), n)]
    xy = grid.to_world(cells)  # every particle exactly at a cell centre
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)])
''', "the spread of the x offset inside a cell is not uniform"),
    bug("init_unknown_is_free", "initialize_particles_uniform", _INIT_HEAD + '''
    free = np.argwhere(grid.data <= 19)  # unknown cells (-1) counted as free
    cells = free[rng.integers(0, len(free), n)]
    xy = grid.to_world(cells + rng.random((n, 2)) - 0.5)
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)])
''', "in occupied or unknown cells"),
    bug("estimate_plain_mean", "estimate_pose", '''
        import numpy as np

        def estimate_pose(particles, w):
            p, w = np.asarray(particles, dtype=float), np.asarray(w, dtype=float)
            return w @ p  # headings averaged like numbers: wrong across +-pi
        ''', "[wraparound] headings on both sides of +-pi (circular mean, not the plain mean)"),
    bug("estimate_unweighted", "estimate_pose", '''
        import numpy as np

        def estimate_pose(particles, w):
            p = np.asarray(particles, dtype=float)
            th = np.arctan2(np.mean(np.sin(p[:, 2])), np.mean(np.cos(p[:, 2])))
            return np.array([p[:, 0].mean(), p[:, 1].mean(), th])  # weights ignored
        ''', "[weighted] weights decide the mean; a one-hot weight picks one particle"),
    bug("mcl_no_resampling", "mcl_step", _STEP_HEAD + '''
    return predicted  # weights computed nowhere, nothing resampled
''', "resampling keeps the true ones"),
    bug("mcl_wrong_sign", "mcl_step", _STEP_HEAD + '''
    z_star = raycaster.cast(_sensor_poses(predicted, params.sensor_offset), angles)
    w = normalize_log_weights(-scan_log_likelihood(z, z_star, params.beam))  # sign flipped
    return predicted[resample(w, rng)]
''', "resampling keeps the true ones"),
    bug("mcl_offset_ignored", "mcl_step", _STEP_HEAD + '''
    z_star = raycaster.cast(predicted, angles)  # cast from the robot, not the laser
    w = normalize_log_weights(scan_log_likelihood(z, z_star, params.beam))
    return predicted[resample(w, rng)]
''', "z* is cast from the laser pose"),
    bug("mcl_weights_before_motion", "mcl_step", _STEP_HEAD + '''
    z_star = raycaster.cast(_sensor_poses(np.asarray(particles, float), params.sensor_offset),
                            angles)  # the scan is matched against the old poses
    w = normalize_log_weights(scan_log_likelihood(z, z_star, params.beam))
    return predicted[resample(w, rng)]
''', "resampled in proportion to its likelihood"),
    bug("mcl_weights_not_normalised", "mcl_step", _STEP_HEAD + '''
    z_star = raycaster.cast(_sensor_poses(predicted, params.sensor_offset), angles)
    w = np.exp(scan_log_likelihood(z, z_star, params.beam))  # likelihoods, not weights
    return predicted[resample(w, rng)]
''', "[selects_true_pose]"),
    # a real filter (notebook 5, sections 6 and 7)
    bug("msw_always_resample", "mcl_step_weighted", """
        import numpy as np

        def mcl_step_weighted(particles, log_w, twist, dt, z, angles, raycaster, params, rng,
                              ess_threshold=0.5):
            n = len(particles)
            moved = sample_motion_model_velocity(particles, twist, dt, params.motion_cov, rng)
            z_star = raycaster.cast(se2_compose(moved, params.sensor_offset), angles)
            new = np.asarray(log_w) + scan_log_likelihood(z, z_star, params.beam)
            w = normalize_log_weights(new)
            return np.column_stack([moved[resample(w, rng)], np.full(n, -np.log(n))])  # always
        """, "[carries_weights]"),
    bug("msw_weights_not_carried", "mcl_step_weighted", """
        import numpy as np

        def mcl_step_weighted(particles, log_w, twist, dt, z, angles, raycaster, params, rng,
                              ess_threshold=0.5):
            n = len(particles)
            moved = sample_motion_model_velocity(particles, twist, dt, params.motion_cov, rng)
            z_star = raycaster.cast(se2_compose(moved, params.sensor_offset), angles)
            new = scan_log_likelihood(z, z_star, params.beam)  # the previous log_w forgotten
            w = normalize_log_weights(new)
            if effective_sample_size(w) < ess_threshold * n:
                return np.column_stack([moved[resample(w, rng)], np.full(n, -np.log(n))])
            return np.column_stack([moved, new - log_sum_exp(new)])
        """, "[carries_weights]"),
    bug("msw_exp_underflow", "mcl_step_weighted", """
        import numpy as np

        def mcl_step_weighted(particles, log_w, twist, dt, z, angles, raycaster, params, rng,
                              ess_threshold=0.5):
            n = len(particles)
            moved = sample_motion_model_velocity(particles, twist, dt, params.motion_cov, rng)
            z_star = raycaster.cast(se2_compose(moved, params.sensor_offset), angles)
            with np.errstate(all="ignore"):
                w = np.exp(np.asarray(log_w) + scan_log_likelihood(z, z_star, params.beam))
                w = w / w.sum()  # 0 / 0 once every likelihood underflows
            if 1.0 / np.sum(w**2) < ess_threshold * n:
                return np.column_stack([moved[resample(w, rng)], np.full(n, -np.log(n))])
            with np.errstate(all="ignore"):
                return np.column_stack([moved, np.log(w)])
        """, "[underflow]"),
    bug("aug_probability_space", "augmented_mcl_update", """
        import numpy as np

        def augmented_mcl_update(log_w_slow, log_w_fast, log_w_avg, alpha_slow, alpha_fast):
            w_slow, w_fast, w_avg = np.exp([log_w_slow, log_w_fast, log_w_avg])  # underflow
            w_slow += alpha_slow * (w_avg - w_slow)
            w_fast += alpha_fast * (w_avg - w_fast)
            with np.errstate(divide="ignore"):
                return np.log([w_slow, w_fast])
        """, "[underflow]"),
    bug("aug_swapped_alphas", "augmented_mcl_update", """
        import numpy as np

        def augmented_mcl_update(log_w_slow, log_w_fast, log_w_avg, alpha_slow, alpha_fast):
            out = []
            for log_w, a in ((log_w_slow, alpha_fast), (log_w_fast, alpha_slow)):  # swapped
                keep = np.log1p(-a) if a < 1 else -np.inf
                take = np.log(a) if a > 0 else -np.inf
                out.append(np.logaddexp(keep + log_w, take + log_w_avg))
            return np.array(out)
        """, "[values]"),
    bug("count_ratio_of_exps", "random_particle_count", """
        import numpy as np

        def random_particle_count(n, log_w_slow, log_w_fast):
            if log_w_slow == -np.inf:
                return 0
            with np.errstate(all="ignore"):
                ratio = np.exp(log_w_fast) / np.exp(log_w_slow)  # 0 / 0 below -745
            return int(np.rint(n * max(0.0, 1.0 - ratio)))
        """, "[underflow_and_start]"),
    bug("count_inverted_ratio", "random_particle_count", """
        import numpy as np

        def random_particle_count(n, log_w_slow, log_w_fast):
            if log_w_fast == -np.inf:
                return n
            ratio = np.exp(log_w_slow - log_w_fast)  # w_slow / w_fast
            return int(np.rint(n * max(0.0, 1.0 - ratio)))
        """, "[values]"),
    bug("inject_first_k", "inject_random_particles", """
        import numpy as np

        def inject_random_particles(particles, fraction, grid, rng):
            p = np.array(particles, dtype=float)
            k = round(fraction * len(p))
            if k > 0:
                p[:k] = initialize_particles_uniform(grid, k, rng)  # always the first k
            return p
        """, "[uniform_pick]"),
    bug("inject_with_replacement", "inject_random_particles", """
        import numpy as np

        def inject_random_particles(particles, fraction, grid, rng):
            p = np.array(particles, dtype=float)
            k = round(fraction * len(p))
            if k > 0:
                slots = rng.integers(0, len(p), k)  # repeats: fewer than k replaced
                p[slots] = initialize_particles_uniform(grid, k, rng)
            return p
        """, "[count_and_free_space]"),
]

# ------------------------------------------------------------- kinds the held-out zoo found
# One entry per kind of mistake that used to keep full marks (issue 10), each caught now by
# the check its symptom names.

KINDS = [
    # a stochastic function that ignores its generator: a fixed seed, numpy's global state
    bug("sampler_fixed_seed", "sample_motion_model_velocity", _COMPOSE + """
def sample_motion_model_velocity(poses, twist, dt, cov, rng):
    poses = np.asarray(poses, dtype=float)
    own = np.random.default_rng(0)  # a generator of its own: every call draws the same noise
    dv = own.multivariate_normal(np.zeros(3), cov, size=len(poses))
    return se2_compose(poses, se2_exp(dt * (np.asarray(twist, dtype=float) + dv)))
""", "different seeds gave the same samples"),
    bug("init_global_rng", "initialize_particles_uniform", _INIT_HEAD + """
    free = np.argwhere(grid.free)
    cells = free[np.random.randint(0, len(free), n)]  # numpy's global state, not rng
    xy = grid.to_world(cells + np.random.random((n, 2)) - 0.5)
    return np.column_stack([xy, np.random.uniform(-np.pi, np.pi, n)])
""", "same seed gave different particles"),
    bug("mcl_fixed_seed", "mcl_step", _STEP_HEAD.replace(
        "def mcl_step(particles, twist, dt, z, angles, raycaster, params, rng):\n",
        "def mcl_step(particles, twist, dt, z, angles, raycaster, params, rng):\n"
        "    rng = np.random.default_rng(42)  # the rng argument replaced by a fixed seed\n") + """
    z_star = raycaster.cast(_sensor_poses(predicted, params.sensor_offset), angles)
    w = normalize_log_weights(scan_log_likelihood(z, z_star, params.beam))
    return predicted[resample(w, rng)]
""", "different seeds gave the same particles"),
    # angles far beyond 2 pi: wrapping by one subtraction of 2 pi
    bug("exp_wrap_once", "se2_exp", """
import numpy as np

def se2_exp(xi):
""" + _EXP_BODY + """
    theta = np.where(w >= np.pi, w - 2 * np.pi, np.where(w < -np.pi, w + 2 * np.pi, w))
    return np.stack([a * vx - b * vy, b * vx + a * vy, theta], axis=-1)
""", "not wrapped to [-pi, pi)"),
    bug("compose_wrap_once", "se2_compose", """
import numpy as np

def se2_compose(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    t = a[..., 2] + b[..., 2]
    t = np.where(t >= np.pi, t - 2 * np.pi, np.where(t < -np.pi, t + 2 * np.pi, t))  # once
    return np.stack(np.broadcast_arrays(x, y, t), axis=-1)
""", "not wrapped to [-pi, pi)"),
    # inputs exactly on a threshold or at an interval's end
    bug("p_rand_half_open", "p_rand", """
        import numpy as np

        def p_rand(z, z_max):
            z = np.asarray(z, dtype=float)
            return np.where((z >= 0) & (z < z_max), 1.0 / z_max, 0.0)  # z_max left out
        """, "[values] 1/z_max on [0, z_max], z = 0 and z = z_max included"),
    bug("p_max_open_below", "p_max", """
        import numpy as np

        def p_max(z, z_max, width):
            z = np.asarray(z, dtype=float)
            return np.where((z > z_max - width) & (z <= z_max), 1.0 / width, 0.0)
        """, "[values] 1/width on [z_max - width, z_max], both ends included"),
    bug("p_short_open_at_z_star", "p_short", """
        import numpy as np

        def p_short(z, z_star, lambda_short):
            z, zs = np.broadcast_arrays(np.asarray(z, float), np.asarray(z_star, float))
            eta = 1.0 / (1.0 - np.exp(-lambda_short * zs))
            inside = (z >= 0) & (z < zs)  # z = z* left out
            return np.where(inside, eta * lambda_short * np.exp(-lambda_short * z), 0.0)
        """, "[beyond_z_star] zero beyond z* and for z < 0; z = 0 and z = z* are inside"),
    bug("scan_range_min_exclusive", "scan_log_likelihood", """
        import numpy as np

        def scan_log_likelihood(z, z_star, params):
            z = np.asarray(z, dtype=float)
            ok = np.isfinite(z) & (z > params.range_min) & (z <= params.z_max)  # > not >=
            p = beam_mixture(z[None, ok], np.asarray(z_star, float)[:, ok], params)
            return np.sum(np.log(p), axis=1)
        """, "[invalid_beams]"),
    bug("trinary_inclusive", "to_trinary", """
        import numpy as np

        def to_trinary(log_odds, occupied_thresh=0.65, free_thresh=0.196):
            lo = np.asarray(log_odds, dtype=float)
            out = np.full(lo.shape, -1, dtype=np.int8)
            out[lo >= np.log(occupied_thresh / (1 - occupied_thresh))] = 100  # >= not >
            out[lo <= np.log(free_thresh / (1 - free_thresh))] = 0  # <= not <
            return out
        """, "[thresholds]"),
    bug("ism_near_max_range_dropped", "inverse_sensor_model", """
        import numpy as np

        def inverse_sensor_model(cell_ranges, z, z_max, params):
            r = np.asarray(cell_ranges, dtype=float)
            lg = lambda p: np.log(p / (1 - p))
            out = np.full(r.shape, lg(params.p_prior))
            if z < z_max - params.alpha / 2:  # a hit within alpha/2 of z_max taken for max range
                out[r < z - params.alpha / 2] = lg(params.p_free)
                out[np.abs(r - z) <= params.alpha / 2] = lg(params.p_occ)
            else:
                out[r <= z_max] = lg(params.p_free)
            return out
        """, "[max_range]"),
    bug("ism_open_band", "inverse_sensor_model", """
        import numpy as np

        def inverse_sensor_model(cell_ranges, z, z_max, params):
            r = np.asarray(cell_ranges, dtype=float)
            lg = lambda p: np.log(p / (1 - p))
            out = np.full(r.shape, lg(params.p_prior))
            if z < z_max:
                out[r <= z - params.alpha / 2] = lg(params.p_free)
                out[np.abs(r - z) < params.alpha / 2] = lg(params.p_occ)  # the band's ends left out
            else:
                out[r <= z_max] = lg(params.p_free)
            return out
        """, "[thickness]"),
    bug("world_to_cell_ceil_minus_one", "world_to_cell", """
        import numpy as np

        def world_to_cell(points, origin, resolution):
            p = np.asarray(points, dtype=float)
            ox, oy, yaw = np.asarray(origin, dtype=float)
            c, s = np.cos(yaw), np.sin(yaw)
            dx, dy = p[..., 0] - ox, p[..., 1] - oy
            u, v = (c * dx + s * dy) / resolution, (-s * dx + c * dy) / resolution
            cells = np.stack([np.ceil(v) - 1, np.ceil(u) - 1], axis=-1)  # wrong on cell edges
            return cells.astype(np.int64)
        """, "[negative]"),
    # mixture weights all distinct: two weights swapped
    bug("mixture_max_rand_swapped", "beam_mixture", """
        import numpy as np

        def beam_mixture(z, z_star, params):
            q = params
            return (q.w_hit * p_hit(z, z_star, q.sigma_hit, q.z_max)
                    + q.w_short * p_short(z, z_star, q.lambda_short)
                    + q.w_rand * p_max(z, q.z_max, q.max_width)  # w_max and w_rand swapped
                    + q.w_max * p_rand(z, q.z_max))
        """, "[custom_params]"),
    # hundreds of beams and log-likelihoods below -745
    bug("scan_product_underflows", "scan_log_likelihood", """
        import numpy as np

        def scan_log_likelihood(z, z_star, params):
            z = np.asarray(z, dtype=float)
            ok = np.isfinite(z) & (z >= params.range_min) & (z <= params.z_max)
            p = beam_mixture(z[None, ok], np.asarray(z_star, float)[:, ok], params)
            with np.errstate(divide="ignore"):
                return np.log(np.prod(p, axis=1))  # the product underflows to 0
        """, "[many_beams]"),
    bug("mcl_weights_without_max_shift", "mcl_step", _STEP_HEAD + """
    z_star = raycaster.cast(_sensor_poses(predicted, params.sensor_offset), angles)
    w = np.exp(scan_log_likelihood(z, z_star, params.beam))  # all 0 below -745
    w = w / w.sum()
    return predicted[resample(w, rng)]
""", "[selects_true_pose]"),
    # documented errors that are never raised
    bug("resample_unknown_method_default", "resample", """
        import numpy as np

        def resample(w, rng, method="systematic"):
            w = np.asarray(w, dtype=float)
            n = len(w)
            c = np.cumsum(w)
            c = c / c[-1]
            if method == "multinomial":
                u = rng.random(n)
            else:  # an unknown method quietly becomes systematic
                u = (rng.random() + np.arange(n)) / n
            return np.minimum(np.searchsorted(c, u, side="right"), n - 1)
        """, "[unknown_method]"),
    bug("lse_all_minus_inf_nan", "log_sum_exp", """
        import numpy as np

        def log_sum_exp(log_w):
            lw = np.asarray(log_w, dtype=float)
            top = np.max(lw)
            with np.errstate(invalid="ignore"):
                return float(top + np.log(np.sum(np.exp(lw - top))))  # -inf - -inf is NaN
        """, "[one_finite]"),
    # a small bias in resampling that a plain binomial bound is too wide to see
    bug("resample_small_bias", "resample", """
        import numpy as np

        def resample(w, rng, method="systematic"):
            w = np.asarray(w, dtype=float)
            n = len(w)
            c = np.cumsum(w)
            c = c / c[-1]
            if method == "systematic":
                u = (rng.random() + np.arange(n)) / n
            elif method == "multinomial":
                u = rng.random(n) ** 1.05  # uniforms pushed slightly towards 0
            else:
                raise ValueError(f"unknown method {method!r}")
            return np.minimum(np.searchsorted(c, u, side="right"), n - 1)
        """, "method 'multinomial' is biased"),
    # a sensor offset applied in the wrong frame
    bug("mcl_offset_unrotated", "mcl_step", _STEP_HEAD + """
    off = np.asarray(params.sensor_offset, dtype=float)
    laser = predicted + off  # the offset added in the world frame, not turned with the robot
    z_star = raycaster.cast(laser, angles)
    w = normalize_log_weights(scan_log_likelihood(z, z_star, params.beam))
    return predicted[resample(w, rng)]
""", "the offset turned with the robot"),
    # density tails many sigma out
    bug("p_hit_cut_at_3_sigma", "p_hit", _NDTR + """
import numpy as np

def p_hit(z, z_star, sigma_hit, z_max):
    z, zs = np.broadcast_arrays(np.asarray(z, float), np.asarray(z_star, float))
    eta = 1.0 / (ndtr((z_max - zs) / sigma_hit) - ndtr(-zs / sigma_hit))
    g = eta * np.exp(-0.5 * ((z - zs) / sigma_hit) ** 2) / (sigma_hit * np.sqrt(2 * np.pi))
    near = np.abs(z - zs) <= 3 * sigma_hit  # tails dropped beyond 3 sigma
    return np.where((z >= 0) & (z <= z_max) & near, g, 0.0)
""", "[tails]"),
]

# ------------------------------------------------------------- inputs modified by the call
# Right values, but the caller's array is overwritten (issue 15, section 4): each loses its
# function's checks, with the message the visible check gives (labkit.checks.spec.run_call).

MODIFIES = [
    bug("compose_wraps_a_in_place", "se2_compose", """
        import numpy as np

        def se2_compose(a, b):
            a, b = np.asarray(a), np.asarray(b, dtype=float)  # no copy of a float array
            a[..., 2] = (a[..., 2] + np.pi) % (2 * np.pi) - np.pi  # the caller's heading wrapped
            c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
            x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
            y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
            theta = (a[..., 2] + b[..., 2] + np.pi) % (2 * np.pi) - np.pi
            return np.stack(np.broadcast_arrays(x, y, theta), axis=-1)
        """, "modified its argument `a`"),
    bug("normalize_shifts_in_place", "normalize_log_weights", """
        import numpy as np

        def normalize_log_weights(log_w):
            log_w = np.asarray(log_w)
            top = np.max(log_w)
            if top == -np.inf:
                raise ValueError("all weights are zero")
            log_w -= top  # in place: the caller's log-weights are shifted
            w = np.exp(log_w)
            return w / np.sum(w)
        """, "modified its argument `log_w`"),
    bug("update_log_odds_in_place", "update_log_odds", """
        import numpy as np

        def update_log_odds(l_prev, l_ism, l0, l_min=-10.0, l_max=10.0):
            if not isinstance(l_prev, np.ndarray):
                return np.clip(l_prev + np.asarray(l_ism, float) - l0, l_min, l_max)
            l_prev += l_ism - l0  # the map updated in place, as a filter loop might
            np.clip(l_prev, l_min, l_max, out=l_prev)
            return l_prev
        """, "modified its argument `l_prev`"),
    bug("mcl_predicts_in_place", "mcl_step", _STEP_HEAD.replace(
        "    predicted = sample_motion_model_velocity(particles, twist, dt, params.motion_cov, "
        "rng)\n",
        "    particles[:] = sample_motion_model_velocity(particles, twist, dt, params.motion_cov,"
        " rng)\n    predicted = particles  # the caller's particles overwritten\n") + """
    z_star = raycaster.cast(_sensor_poses(predicted, params.sensor_offset), angles)
    w = normalize_log_weights(scan_log_likelihood(z, z_star, params.beam))
    return predicted[resample(w, rng)]
""", "modified its argument `particles`"),
]

# --------------------------------------------------- kinds still missed by held-out mutants
# (issue 15, section 4), each caught by the check its symptom names.

_STEP_WEIGHTS = _STEP_HEAD + """
    z_star = raycaster.cast(_sensor_poses(predicted, params.sensor_offset), angles)
    w = normalize_log_weights(scan_log_likelihood(z, z_star, params.beam))
"""

KINDS_15 = [
    bug("march_samples_past_max_range", "ray_march", """
        import math
        import numpy as np

        def ray_march(grid, sensor_poses, angles, max_range, step):
            poses = np.atleast_2d(np.asarray(sensor_poses, dtype=float))
            angles = np.asarray(angles, dtype=float)
            x0, y0, yaw = (float(a) for a in grid.origin)
            c, s = math.cos(yaw), math.sin(yaw)
            out = np.full((len(poses), len(angles)), float(max_range))
            rows, cols = grid.shape
            n_steps = int(math.ceil(max_range / step))  # the last sample beyond max_range
            for i, (px, py, th) in enumerate(poses):
                for k, a in enumerate(angles):
                    for n in range(n_steps + 1):
                        t = n * step
                        x, y = px + t * math.cos(th + a), py + t * math.sin(th + a)
                        u = (c * (x - x0) + s * (y - y0)) / grid.resolution
                        v = (-s * (x - x0) + c * (y - y0)) / grid.resolution
                        col, row = math.floor(u), math.floor(v)
                        if not (0 <= col < cols and 0 <= row < rows):
                            break
                        if grid.occupied[row, col]:
                            out[i, k] = t
                            break
            return out
        """, "[beyond_max_range]"),
    bug("dda_negative_tiny_not_snapped", "dda_traverse", """
        import math
        import numpy as np

        def dda_traverse(grid, pose, angle, max_range):
            x0, y0, yaw = (float(a) for a in grid.origin)
            c, s = math.cos(yaw), math.sin(yaw)
            px, py = float(pose[0]) - x0, float(pose[1]) - y0
            u, v = (c * px + s * py) / grid.resolution, (-s * px + c * py) / grid.resolution
            col, row = math.floor(u), math.floor(v)
            rows, cols = grid.shape
            if not (0 <= col < cols and 0 <= row < rows):
                return np.zeros((0, 2), dtype=np.int64)
            phi = float(pose[2]) - yaw + float(angle)
            du, dv = math.cos(phi), math.sin(phi)
            if 0 < du < 1e-12:  # a tiny component snapped to 0 only when it is positive
                du = 0.0
            if 0 < dv < 1e-12:
                dv = 0.0
            step_c, step_r = (1 if du > 0 else -1), (1 if dv > 0 else -1)
            next_c = ((col + (du > 0)) - u) / du if du != 0.0 else math.inf
            next_r = ((row + (dv > 0)) - v) / dv if dv != 0.0 else math.inf
            delta_c = abs(1.0 / du) if du != 0.0 else math.inf
            delta_r = abs(1.0 / dv) if dv != 0.0 else math.inf
            t_end = max_range / grid.resolution
            cells = []
            while True:
                cells.append((row, col))
                if grid.occupied[row, col]:
                    break
                if next_c <= next_r:
                    t, col, next_c = next_c, col + step_c, next_c + delta_c
                else:
                    t, row, next_r = next_r, row + step_r, next_r + delta_r
                if t >= t_end or not (0 <= col < cols and 0 <= row < rows):
                    break
            return np.array(cells, dtype=np.int64).reshape(-1, 2)
        """, "[negative_tiny]"),
    bug("particle_count_truncated", "random_particle_count", """
        import numpy as np

        def random_particle_count(n, log_w_slow, log_w_fast):
            if log_w_slow == -np.inf:
                return 0
            ratio = np.exp(log_w_fast - log_w_slow)
            return int(n * max(0.0, 1.0 - ratio) + 1e-9)  # int() truncates; round() is asked
        """, "[not_whole]"),
    bug("inject_count_truncated", "inject_random_particles", """
        import numpy as np

        def inject_random_particles(particles, fraction, grid, rng):
            out = np.array(particles, dtype=float)
            k = int(fraction * len(out) + 1e-9)  # int() truncates; round(fraction N) is asked
            if k:
                idx = rng.choice(len(out), size=k, replace=False)
                free = np.argwhere(grid.free)
                cells = free[rng.integers(0, len(free), k)]
                xy = grid.to_world(cells + rng.random((k, 2)) - 0.5)
                out[idx] = np.column_stack([xy, rng.uniform(-np.pi, np.pi, k)])
            return out
        """, "[rounded_count]"),
    bug("multinomial_cumsum_past_the_end", "multinomial_resample", """
        import numpy as np

        def multinomial_resample(w, u):
            c = np.cumsum(np.asarray(w, dtype=float))  # may end just below 1
            return np.searchsorted(c, np.asarray(u, dtype=float), side="right")  # index N
        """, "[cumsum_below_one]"),
    bug("multinomial_cumsum_clamped_to_last", "multinomial_resample", """
        import numpy as np

        def multinomial_resample(w, u):
            w = np.asarray(w, dtype=float)
            idx = np.searchsorted(np.cumsum(w), np.asarray(u, dtype=float), side="right")
            return np.minimum(idx, len(w) - 1)  # the last particle, even of weight zero
        """, "[cumsum_below_one]"),
    bug("mcl_resample_fresh_generator", "mcl_step", _STEP_WEIGHTS + """
    return predicted[resample(w, np.random.default_rng())]  # not rng: OS entropy
""", "[resampled_by_rng]"),
    bug("mcl_resample_global_state", "mcl_step", _STEP_WEIGHTS + """
    n = len(w)
    u = (np.random.random() + np.arange(n)) / n  # numpy's global state, not rng
    return predicted[np.minimum(np.searchsorted(np.cumsum(w), u, side="right"), n - 1)]
""", "[resampled_by_rng]"),
    bug("mcl_resample_fixed_seed", "mcl_step", _STEP_WEIGHTS + """
    return predicted[resample(w, np.random.default_rng(0))]  # motion from rng, not resampling
""", "[resampled_by_rng]"),
]

BUGS: list[Entry] = [*MOTION, *BEAM, *MAPPING, *RESAMPLING, *MCL, *KINDS, *MODIFIES, *KINDS_15]


def notebooks_of(entry: Entry) -> tuple[str, ...]:
    """The notebooks (contract order) holding the functions an entry replaces or must lose."""
    contract = load_contract()
    names = set(entry.sources) | set(entry.loses) | set(entry.full)
    mine = {contract.function(n).notebook for n in names}
    return tuple(nb for nb in contract.notebooks if nb in mine)


def grade_own_notebooks(entries: list[Entry], root: Path, *, jobs: int = 2,
                        config: Any = None) -> dict[str, dict[str, Any]]:
    """Grade each entry on its own notebooks only, all in one batch.

    Entries whose notebooks differ share a student folder (and so one
    sandbox start): each notebook is graded on its own in a fresh worker,
    and a notebook 5 entry holds the functions it uses itself, so an entry's
    points depend on its own sources only.

    Parameters
    ----------
    entries : list of Entry
    root : Path
        Work folder (``root/subs``, ``root/out``).
    jobs : int
        Supervisor processes.
    config : GradeConfig, optional

    Returns
    -------
    dict
        ``{student: {function: {"points", "max_points", "feedback"}}}``, for the
        functions of the entry's notebooks (as :func:`zoo.grade_entries`).
    """
    subs, out = root / "subs", root / "out"
    owner: dict[tuple[str, str], str] = {}  # (student folder, notebook) -> entry
    packs: list[set[str]] = []  # the notebooks each student folder already holds
    for e in entries:
        own = notebooks_of(e)
        k = next((i for i, used in enumerate(packs) if not used & set(own)), len(packs))
        if k == len(packs):
            packs.append(set())
        packs[k] |= set(own)
        write_submission(subs, f"pack{k:03d}", e.sources, notebooks=own, setup=e.setup or SETUP)
        owner.update({(f"pack{k:03d}", nb): e.name for nb in own})
    cfg = config or GradeConfig.from_contract(load_contract())
    grade_batch(subs, out, jobs=jobs, config=cfg, progress=False)
    results: dict[str, dict[str, Any]] = {}
    for path in sorted((out / "results").glob("*/*.json")):
        data = json.loads(path.read_text(encoding="utf-8"))
        name = owner.get((data["student"], data["notebook"]))
        if name is None:
            continue
        for f in data["functions"]:
            lines = list(f.get("notes", [])) + [c["message"] for c in f["checks"] if c["message"]]
            results.setdefault(name, {})[f["name"]] = {
                "points": f["points"], "max_points": f["max_points"], "feedback": lines}
    return results
