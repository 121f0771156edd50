"""Public cases: the visible checks students run with ``labkit.checks.check``.

These cases are *not* the hidden ones (other inputs, simpler), and their
expected values are shown to students. ``python -m autograder build-fixtures``
runs labkit's reference on them and writes ``labkit/checks/public_cases.json``
(+ ``.npz`` for the arrays), which ship with the student bundle.

Each case: ``id``, ``description`` (what is tested), ``hint`` (shown when it
fails), the :class:`~autograder.cases.Call`, and ``compare``:

* ``{"kind": "close", "atol", "rtol", "angles"}`` against the reference output;
* ``{"kind": "equal"}`` for integers;
* ``{"kind": "raises", "error": "ValueError"}``;
* ``{"kind": "within", ...}``: every row lies in a box (stochastic outputs);
  the box is given as the expected value ``[[low...], [high...]]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autograder.cases import Call
from labkit.checks.spec import beam_params, grid, ism, lf_params, mcl_params, raycaster, rng
from labkit.checks.spec import field as dist_field

__all__ = ["PUBLIC", "PublicCase"]

CLOSE = {"kind": "close", "atol": 1e-9, "rtol": 1e-7}
POSE = {"kind": "close", "atol": 1e-9, "rtol": 1e-7, "angles": [2]}
EQUAL = {"kind": "equal"}


@dataclass(frozen=True)
class PublicCase:
    """One visible check."""

    id: str
    description: str
    hint: str
    call: Call
    compare: dict[str, Any] = field(default_factory=lambda: dict(CLOSE))
    box: tuple[tuple[float, ...], tuple[float, ...]] | None = None


def _room() -> dict[str, Any]:
    occ = np.zeros((20, 30), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return grid(np.where(occ, 100, 0), 0.1, (0.0, 0.0, 0.0))


_P = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, np.pi / 2], [-1.0, 0.5, -2.0]])
_ANG = np.linspace(-np.pi, np.pi, 8, endpoint=False)

PUBLIC: dict[str, list[PublicCase]] = {
    "se2_exp": [
        PublicCase("turn", "a quarter turn: xi = (pi/2, 0, pi/2)", "use A = sin(w)/w, "
                   "B = (1 - cos w)/w", Call((np.array([np.pi / 2, 0.0, np.pi / 2]),)), POSE),
        PublicCase("straight", "omega = 0: a straight line", "for |omega| tiny use the Taylor "
                   "series of A and B instead of dividing by omega",
                   Call((np.array([[1.0, 0.2, 0.0]]),)), POSE),
    ],
    "se2_compose": [
        PublicCase("rotate_then_move", "(1, 0, pi/2) . (1, 0, 0)", "rotate b's translation by "
                   "a's heading before adding", Call((np.array([1.0, 0.0, np.pi / 2]),
                                                      np.array([1.0, 0.0, 0.0]))), POSE),
        PublicCase("batch", "(3, 3) poses composed with one pose", "broadcast over the leading "
                   "axes; index with [..., 0]", Call((_P, np.array([0.5, 0.0, 0.1]))), POSE),
    ],
    "propagate": [
        PublicCase("arc", "half a metre per second, a quarter turn per second, 1 s",
                   "x0 . Exp(t * twist)", Call((np.zeros(3), np.array([0.5, 0.0, np.pi / 2]),
                                               1.0)), POSE),
        PublicCase("batch", "three start poses, t = 2 s", "compose each start pose with the "
                   "same Exp(t * twist)", Call((_P, np.array([0.2, 0.0, 0.3]), 2.0)), POSE),
    ],
    "sample_motion_model_velocity": [
        PublicCase("no_noise", "cov almost zero: samples equal propagate", "x_i . Exp(dt "
                   "(twist + dv_i)), dv_i ~ N(0, cov)", Call((_P, np.array([0.3, 0.0, 0.5]),
                                                              1.0, 1e-16 * np.eye(3), rng(0))),
                   {"kind": "close", "atol": 1e-6, "rtol": 0, "angles": [2]}),
        PublicCase("dt_zero", "dt = 0: nothing moves", "noise is added to the twist, which is "
                   "multiplied by dt", Call((_P, np.array([0.3, 0.0, 0.5]), 0.0,
                                             np.diag([0.01, 0.01, 0.02]), rng(1))),
                   {"kind": "close", "atol": 1e-12, "rtol": 0, "angles": [2]}),
    ],
    "sample_motion_model_odometry": [
        PublicCase("no_noise", "alphas = 0, the odometry drives 1 m ahead and turns 90 degrees",
                   "rot1 = atan2(dy, dx) - theta, trans = |(dx, dy)|, rot2 = dtheta - rot1, "
                   "applied in each particle's own frame",
                   Call((_P, np.zeros(3), np.array([1.0, 0.0, np.pi / 2]), np.zeros(4), rng(0))),
                   POSE),
        PublicCase("standing_still", "odom_now == odom_prev: nothing moves, noise or not",
                   "with no translation rot1 = 0 (atan2(0, 0) is no direction), so every "
                   "variance is 0", Call((_P, np.array([0.5, 0.5, 1.0]), np.array([0.5, 0.5, 1.0]),
                                          np.array([0.1, 0.02, 0.1, 0.05]), rng(1))),
                   {"kind": "close", "atol": 1e-12, "rtol": 0, "angles": [2]}),
    ],
    "motion_model_odometry": [
        PublicCase("at_the_odometry", "x_t where the odometry says, 1 m ahead",
                   "p(rot1 - rot1^) p(trans - trans^) p(rot2 - rot2^) / trans^, variances "
                   "from the odometry's (rot1, trans, rot2)",
                   Call((np.array([1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3),
                         np.array([1.0, 0.0, 0.0]), np.array([0.1, 0.02, 0.1, 0.05])))),
        PublicCase("batch", "three hypotheses after a 0.5 m drive turning 0.3 rad",
                   "angle differences wrapped to [-pi, pi)",
                   Call((np.array([[0.5, 0.05, 0.3], [0.45, 0.1, 0.25], [0.55, -0.05, 0.4]]),
                         np.zeros(3), np.array([2.0, 1.0, 1.0]),
                         np.array([2.0 + 0.5 * np.cos(1.1), 1.0 + 0.5 * np.sin(1.1), 1.3]),
                         np.array([0.1, 0.02, 0.1, 0.05])))),
    ],
    "wheel_speeds_to_twist": [
        PublicCase("forward", "both wheels at 10 rad/s", "v = r (w_r + w_l) / 2",
                   Call((10.0, 10.0))),
        PublicCase("turn", "left -1, right +1 rad/s", "omega = r (w_r - w_l) / L",
                   Call((np.array([-1.0]), np.array([1.0])))),
    ],
    "beam_endpoints": [
        PublicCase("simple", "two poses, four beams, no offset", "endpoint = sensor position + "
                   "z (cos, sin)(theta_sensor + angle)", Call((_P[:2], np.array([1.0, 2.0, 0.5,
                                                                                3.0]),
                                                              _ANG[::2], np.zeros(3)))),
        PublicCase("offset", "laser 0.1 m behind the centre, facing back", "first compose the "
                   "robot pose with the sensor offset", Call((_P[1:2], np.array([1.0]),
                                                              np.array([0.0]),
                                                              np.array([-0.1, 0.0, np.pi])))),
    ],
    "p_hit": [
        PublicCase("values", "z* = 2, sigma = 0.2", "a Gaussian normalised on [0, z_max]",
                   Call((np.array([0.0, 1.8, 2.0, 2.3, 3.5, 4.0]), 2.0, 0.2, 3.5))),
    ],
    "p_short": [
        PublicCase("values", "z* = 1.5, lambda = 1", "eta lambda exp(-lambda z) up to z*, with "
                   "eta = 1 / (1 - exp(-lambda z*))",
                   Call((np.array([0.0, 0.5, 1.5, 1.6, 3.0]), 1.5, 1.0))),
    ],
    "p_max": [
        PublicCase("values", "width 0.02 at z_max = 3.5", "1 / width on [z_max - width, z_max]",
                   Call((np.array([1.0, 3.47, 3.49, 3.5, 3.6]), 3.5, 0.02))),
    ],
    "p_rand": [
        PublicCase("values", "z_max = 3.5", "1 / z_max inside [0, z_max]",
                   Call((np.array([-0.1, 0.0, 1.0, 3.4, 3.6]), 3.5))),
    ],
    "beam_mixture": [
        PublicCase("defaults", "default parameters, z* = 1", "w_hit p_hit + w_short p_short + "
                   "w_max p_max + w_rand p_rand", Call((np.array([0.5, 1.0, 2.0, 3.5]), 1.0,
                                                       beam_params()))),
    ],
    "scan_log_likelihood": [
        PublicCase("valid", "four valid beams, two particles", "sum of log beam_mixture over "
                   "the beams", Call((np.array([1.0, 2.0, 0.5, 3.5]),
                                      np.array([[1.0, 2.0, 0.5, 3.5], [1.2, 1.5, 0.7, 2.0]]),
                                      beam_params()))),
        PublicCase("invalid", "NaN and 0 beams are skipped", "use only beams that are finite and "
                   "within [range_min, z_max]", Call((np.array([1.0, np.nan, 0.0, 2.0]),
                                                      np.array([[1.0, 1.0, 1.0, 2.0]]),
                                                      beam_params()))),
    ],
    "likelihood_field_log_likelihood": [
        PublicCase("room", "three poses in a 3 x 2 m room", "look up the distance of each beam "
                   "endpoint in the field", Call((np.array([[1.5, 1.0, 0.0], [1.0, 0.5, 1.0],
                                                            [2.0, 1.5, -2.0]]),
                                                  np.array([1.35, 0.85, 1.3, 0.85]),
                                                  _ANG[::2], dist_field(_room()), lf_params()))),
    ],
    "beam_em_step": [
        PublicCase("five_readings", "z* = 1 m: two hits, a short reading, one at z_max, one "
                   "random; default parameters", "e_c = w_c p_c / sum of w p; w_c = mean of e_c; "
                   "sigma^2 = sum e_hit (z - z*)^2 / sum e_hit; lambda = sum e_short eta / "
                   "sum e_short (z + (eta - 1)(z* + 1/lambda)), eta = 1 / (1 - exp(-lambda z*))",
                   Call((np.array([1.02, 0.98, 0.4, 3.5, 2.0]), np.full(5, 1.0), beam_params()))),
    ],
    "logit": [PublicCase("values", "p = 0.5, 0.7, 0.2", "log(p / (1 - p))",
                         Call((np.array([0.5, 0.7, 0.2]),)))],
    "inverse_logit": [PublicCase("values", "l = 0, 0.85, -1.4", "1 / (1 + exp(-l))",
                                 Call((np.array([0.0, 0.85, -1.4]),)))],
    "world_to_cell": [
        PublicCase("values", "points in a 0.1 m grid at the origin", "row from y, column from x, "
                   "floor of (coordinate - origin) / resolution",
                   Call((np.array([[0.26, 0.04], [0.05, 0.91]]), np.zeros(3), 0.1)), EQUAL),
        PublicCase("origin", "a map_server origin (-10, -10)", "subtract the origin first",
                   Call((np.array([[0.01, 0.01]]), np.array([-10.0, -10.0, 0.0]), 0.05)),
                   EQUAL),
    ],
    "bresenham": [
        PublicCase("shallow", "(0, 0) to (2, 5)", "one cell per step along the longer axis",
                   Call((0, 0, 2, 5)), EQUAL),
        PublicCase("steep_backwards", "(4, 1) to (0, 0)", "handle all eight octants",
                   Call((4, 1, 0, 0)), EQUAL),
    ],
    "inverse_sensor_model": [
        PublicCase("hit", "cells along a beam with a hit at 1 m", "free before z - alpha/2, "
                   "occupied within alpha/2, prior beyond",
                   Call((np.array([0.5, 0.99, 1.5]), 1.0, 3.5, ism()))),
        PublicCase("max_range", "a max-range return", "a max-range return only clears",
                   Call((np.array([0.5, 3.4, 3.6]), 3.5, 3.5, ism()))),
    ],
    "update_log_odds": [
        PublicCase("values", "add evidence and clamp", "clip(l_prev + l_ism - l0)",
                   Call((np.array([0.0, 9.5, -2.0]), np.array([0.85, 0.85, -0.4]), 0.0))),
    ],
    "to_trinary": [
        PublicCase("values", "log-odds 3, 0, -3", "p > 0.65 occupied (100), p < 0.196 free (0), "
                   "else -1", Call((np.array([[3.0, 0.0, -3.0]]),)), EQUAL),
    ],
    "ray_march": [
        PublicCase("room", "3 poses x 8 beams in a walled room, step 0.05 m",
                   "sample at n * step along theta + angle, stop at the first occupied cell",
                   Call((_room(), np.array([[1.52, 1.03, 0.1], [0.6, 0.4, 2.0],
                                            [2.3, 1.55, -1.0]]), _ANG + 0.05, 3.5, 0.05))),
    ],
    "dda_traverse": [
        PublicCase("room", "one ray up and to the right in a walled room",
                   "step to the nearer of the next column and row boundary (t_max += t_delta), "
                   "up to the first occupied cell",
                   Call((_room(), np.array([1.52, 1.03, 0.1]), 0.7, 3.5)), EQUAL),
        PublicCase("wall_ahead", "a wall 1.15 m ahead along a row",
                   "one column at a time, the occupied cell included",
                   Call((grid(np.where(np.arange(20)[None, :] == 14, 100, 0).repeat(20, 0),
                              0.1), np.array([0.25, 1.0, 0.0]), 0.0, 3.0)), EQUAL),
        PublicCase("max_range", "nothing within max_range = 0.45 m",
                   "stop before the cell entered at t >= max_range / resolution",
                   Call((grid(np.zeros((20, 20), dtype=np.int8), 0.1),
                         np.array([0.25, 1.0, 0.0]), 0.0, 0.45)), EQUAL),
    ],
    "log_sum_exp": [
        PublicCase("values", "three log-weights", "subtract the maximum before exp",
                   Call((np.array([0.0, 1.0, 2.0]),))),
        PublicCase("underflow", "log-weights around -1e4", "exp(-1e4) is 0 in floats: "
                   "subtract the maximum", Call((np.array([-1e4, -1e4]),))),
    ],
    "normalize_log_weights": [
        PublicCase("values", "log-weights around -1e4", "exp(l - l_max - LSE(l - l_max))",
                   Call((np.array([-1e4, -1e4 + np.log(3.0)]),))),
        PublicCase("all_inf", "all -inf", "no particle has weight: raise a ValueError",
                   Call((np.full(3, -np.inf),)), {"kind": "raises", "error": "ValueError"}),
    ],
    "effective_sample_size": [
        PublicCase("uniform", "four equal weights", "1 / sum(w^2)",
                   Call((np.full(4, 0.25),))),
    ],
    "multinomial_resample": [
        PublicCase("values", "three particles, three uniforms", "index i with C[i-1] <= u < C[i]",
                   Call((np.array([0.5, 0.0, 0.5]), np.array([0.1, 0.5, 0.99]))), EQUAL),
    ],
    "systematic_resample": [
        PublicCase("values", "three particles, u0 = 0.45", "points (k + u0) / N",
                   Call((np.array([0.1, 0.4, 0.5]), 0.45)), EQUAL),
    ],
    "resample": [
        PublicCase("one_hot", "one particle has all the weight", "indices of the particles to "
                   "keep", Call((np.array([0.0, 1.0, 0.0]), rng(0))), EQUAL),
    ],
    "initialize_particles_uniform": [
        PublicCase("one_free_cell", "a 3 x 3 map with one free cell (the centre)", "pick free "
                   "cells, then a uniform point inside the cell; mind the origin",
                   Call((grid(np.array([[100, 100, 100], [100, 0, 100], [100, 100, 100]]), 0.5,
                              (1.0, 2.0, 0.0)), 200, rng(0))),
                   {"kind": "within"}, ((1.5, 2.5, -np.pi), (2.0, 3.0, np.pi))),
    ],
    "estimate_pose": [
        PublicCase("wrap", "two particles at +-(pi - 0.1)", "circular mean: atan2 of the "
                   "weighted mean sin and cos", Call((np.array([[0.0, 0.0, np.pi - 0.1],
                                                                [2.0, 0.0, -np.pi + 0.1]]),
                                                      np.array([0.5, 0.5]))), POSE),
    ],
    "mcl_step": [
        PublicCase("no_noise", "identical particles, almost no motion noise", "predict with the "
                   "motion model, weight, resample",
                   Call((np.tile([1.5, 1.0, 0.0], (50, 1)), np.array([0.2, 0.0, 0.0]), 1.0,
                         np.array([1.25, 0.8, 1.5, 0.8]), _ANG[::2],
                         raycaster(_room(), 3.5),
                         mcl_params(1e-14 * np.eye(3), beam_params(), np.zeros(3)), rng(0))),
                   {"kind": "close", "atol": 1e-5, "rtol": 0, "angles": [2]}),
    ],
    "mcl_step_weighted": [
        PublicCase("no_resampling", "all beams invalid: the weights stay as they were, "
                   "normalised, and nothing is resampled", "add log p(z | x) to log_w, subtract "
                   "the log-sum-exp; resample only when ESS < ess_threshold N",
                   Call((np.tile([1.5, 1.0, 0.0], (4, 1)), np.log([1.0, 2.0, 3.0, 4.0]),
                         np.array([0.2, 0.0, 0.0]), 1.0, np.full(4, np.nan), _ANG[::2],
                         raycaster(_room(), 3.5),
                         mcl_params(1e-14 * np.eye(3), beam_params(), np.zeros(3)), rng(0), 0.5)),
                   {"kind": "close", "atol": 1e-5, "rtol": 0, "angles": [2]}),
    ],
    "augmented_mcl_update": [
        PublicCase("underflow", "w_slow, w_fast and w_avg around exp(-2000)", "log((1 - a) w + "
                   "a w_avg) with np.logaddexp and np.log1p", Call((-2000.0, -1999.0, -1990.0,
                                                                   0.01, 0.2))),
    ],
    "random_particle_count": [
        PublicCase("quarter", "w_fast / w_slow = 0.75 around exp(-2000)", "n max(0, 1 - "
                   "exp(log w_fast - log w_slow)), rounded",
                   Call((100, -2000.0, -2000.0 + float(np.log(0.75)))), EQUAL),
    ],
    "inject_random_particles": [
        PublicCase("all", "fraction 1 on a 3 x 3 map with one free cell: every particle is "
                   "replaced by one in the free cell", "replace round(fraction N) particles, "
                   "picked with rng.choice(N, k, replace=False), by initialize_particles_uniform",
                   Call((np.zeros((50, 3)), 1.0,
                         grid(np.array([[100, 100, 100], [100, 0, 100], [100, 100, 100]]), 0.5,
                              (1.0, 2.0, 0.0)), rng(0))),
                   {"kind": "within"}, ((1.5, 2.5, -np.pi), (2.0, 3.0, np.pi))),
    ],
}
