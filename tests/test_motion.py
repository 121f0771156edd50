"""Tests of labkit.motion against independent oracles.

Oracles: scipy solve_ivp of the unicycle kinematics, the printed formulas of
Probabilistic Robotics Tables 5.3 / 5.6 written out here with sin / cos,
rigid-body velocities of the wheel contact points, finite-difference
Jacobians, scipy.stats.norm, and numerical integration of the densities.
"""

from __future__ import annotations

import doctest
import functools
import math
from collections.abc import Callable

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.integrate import solve_ivp
from scipy.stats import norm

import labkit.motion as mo
from labkit.errors import InputError
from labkit.geometry import angle_diff, relative_pose, se2_compose, se2_exp, se2_log

R, L = 0.033, 0.160
COV = np.array([[0.02, 0.003, 0.004], [0.003, 0.005, -0.001], [0.004, -0.001, 0.03]])
ALPHAS_V = np.array([0.05, 0.01, 0.01, 0.05, 0.01, 0.01])
ALPHAS_O = np.array([0.05, 0.01, 0.02, 0.01])
# 6 sigma per bin / per statistic: with up to ~600 checks a correct
# implementation fails with probability < 1e-6 (the seeds are fixed anyway)
Z = 6.0


# the helpers built on SE(2) take Exp and composition; here, the references
_euler = functools.partial(mo.integrate_euler, compose=se2_compose)
_trapezoid = functools.partial(mo.integrate_trapezoid, compose=se2_compose)
_exact = functools.partial(mo.integrate_exact, exp=se2_exp, compose=se2_compose)
_velocity_pr = functools.partial(mo.sample_motion_model_velocity_pr, exp=se2_exp,
                                 compose=se2_compose)  # fmt: skip
_odometry = mo.sample_motion_model_odometry


def _ode_pose(x0: np.ndarray, twists: np.ndarray, dts: np.ndarray) -> np.ndarray:
    """Integrate xdot = R(theta) v, thetadot = omega through piecewise-constant twists."""
    state = np.array(x0, dtype=float)
    for tw, dt in zip(twists, dts, strict=True):
        vx, vy, w = tw

        def rhs(_t: float, s: np.ndarray, vx: float = vx, vy: float = vy, w: float = w) -> list:
            c, sn = math.cos(s[2]), math.sin(s[2])
            return [c * vx - sn * vy, sn * vx + c * vy, w]

        sol = solve_ivp(rhs, (0.0, dt), state, method="DOP853", rtol=1e-12, atol=1e-13)
        state = sol.y[:, -1]
    return state


def _close_poses(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    assert_allclose(a[..., :2], b[..., :2], rtol=0.0, atol=atol)
    assert_allclose(angle_diff(a[..., 2], b[..., 2]), 0.0, rtol=0.0, atol=atol)


def _random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack(
        [rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.uniform(-np.pi, np.pi, n)]
    )


# --------------------------------------------------------------------------- propagate


def test_propagate_equals_compose_exp(rng: np.random.Generator) -> None:
    """Is propagate(x0, v, t) = se2_compose(x0, se2_exp(t v))?"""
    x0, tw = _random_poses(rng, 50), rng.normal(size=(50, 3))
    _close_poses(mo.propagate(x0, tw, 0.7), se2_compose(x0, se2_exp(0.7 * tw)), 1e-14)


@pytest.mark.parametrize(
    "twist", [(0.4, 0.0, 0.9), (0.3, -0.1, -2.0), (1.0, 0.0, 0.0), (0.5, 0.0, 1e-9), (0, 0, 1.0)]
)
def test_propagate_matches_integrated_kinematics(twist: tuple[float, float, float]) -> None:
    """Does propagate match solve_ivp of the kinematics from a non-trivial start?"""
    x0 = np.array([1.0, -2.0, 2.5])
    got = mo.propagate(x0, np.array(twist), 2.3)
    want = _ode_pose(x0, np.array([twist]), np.array([2.3]))
    _close_poses(got, want, 1e-10)


def test_propagate_zero_dt_returns_same_poses(rng: np.random.Generator) -> None:
    """Does t = 0 return the start poses bit for bit?"""
    x0 = _random_poses(rng, 20)
    assert_array_equal(mo.propagate(x0, rng.normal(size=3), 0.0), x0)


def test_propagate_broadcasts() -> None:
    """Do (N, 3) poses with one (3,) twist give (N, 3), and one pose with (N, 3) twists?"""
    assert mo.propagate(np.zeros((5, 3)), [1.0, 0.0, 0.1], 1.0).shape == (5, 3)
    assert mo.propagate(np.zeros(3), np.ones((4, 3)), 1.0).shape == (4, 3)
    assert mo.propagate(np.zeros(3), [1.0, 0.0, 0.0], 1.0).shape == (3,)


@pytest.mark.parametrize(
    "args",
    [
        (np.zeros(2), np.zeros(3), 1.0),
        (np.zeros(3), np.zeros(4), 1.0),
        (np.zeros(3), np.zeros(3), np.nan),
        (np.zeros(3), np.zeros(3), [1.0, 2.0]),
        (np.zeros((2, 3)), np.zeros((3, 3)), 1.0),
    ],
)
def test_propagate_bad_input(args: tuple) -> None:
    """Is an InputError raised for bad shapes, a non-finite t or a non-scalar t?"""
    with pytest.raises(InputError):
        mo.propagate(*args)


# --------------------------------------------------------------------------- SE(2) sampler


def _recover_noise(x0: np.ndarray, x: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    return se2_log(relative_pose(x0, x, se2_compose), se2_exp) / dt - twist


def test_velocity_sampler_recovers_noise_mean_and_covariance(rng: np.random.Generator) -> None:
    """Are the body-frame twist perturbations zero-mean with covariance cov?"""
    n, dt, twist = 40_000, 0.5, np.array([0.3, 0.0, 0.8])
    x0 = _random_poses(rng, n)  # headings differ: noise must live in the body frame
    dv = _recover_noise(x0, mo.sample_motion_model_velocity(x0, twist, dt, COV, rng), twist, dt)
    mean_tol = Z * np.sqrt(np.diag(COV) / n)
    assert np.all(np.abs(dv.mean(axis=0)) <= mean_tol)
    # standard error of a sample covariance entry: sqrt((S_ij^2 + S_ii S_jj) / n)
    cov_tol = Z * np.sqrt((COV**2 + np.outer(np.diag(COV), np.diag(COV))) / n)
    assert np.all(np.abs(np.cov(dv.T) - COV) <= cov_tol)


def test_velocity_sampler_noise_independent_across_particles(rng: np.random.Generator) -> None:
    """Does each particle get its own dv (no noise shared between particles)?"""
    n, dt, twist = 20_000, 1.0, np.array([0.2, 0.0, 0.3])
    x0 = np.zeros((n, 3))
    dv = _recover_noise(x0, mo.sample_motion_model_velocity(x0, twist, dt, COV, rng), twist, dt)
    assert np.unique(dv[:, 0]).size == n
    # correlation of particle i's noise with particle i + n/2's: ~0, bounded by Z / sqrt(n/2)
    half = n // 2
    for k in range(3):
        r = np.corrcoef(dv[:half, k], dv[half:, k])[0, 1]
        assert abs(r) <= Z / np.sqrt(half)


def test_velocity_sampler_zero_cov_is_propagate(rng: np.random.Generator) -> None:
    """With cov = 0, is every sample the noise-free propagate?"""
    x0 = _random_poses(rng, 10)
    got = mo.sample_motion_model_velocity(x0, [0.3, 0.0, -1.1], 0.4, np.zeros((3, 3)), rng)
    _close_poses(got, mo.propagate(x0, [0.3, 0.0, -1.1], 0.4), 1e-14)


def test_velocity_sampler_zero_dt_returns_same_poses(rng: np.random.Generator) -> None:
    """Does dt = 0 leave the particles where they are, whatever the noise?"""
    x0 = _random_poses(rng, 10)
    assert_array_equal(mo.sample_motion_model_velocity(x0, [1, 0, 1], 0.0, COV, rng), x0)


def test_velocity_sampler_deterministic_for_a_seed() -> None:
    """Do equal seeds give equal samples, different seeds different ones?"""
    x0 = np.zeros((100, 3))

    def draw(seed: int) -> np.ndarray:
        return mo.sample_motion_model_velocity(
            x0, [0.2, 0, 0.4], 1.0, COV, np.random.default_rng(seed)
        )

    assert_array_equal(draw(7), draw(7))
    assert not np.allclose(draw(7), draw(8))


def test_velocity_sampler_does_not_touch_global_random_state() -> None:
    """Is numpy's global random state left untouched?"""
    np.random.seed(0)  # noqa: NPY002 - only to check it is not consumed
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    gen = np.random.default_rng(1)
    mo.sample_motion_model_velocity(np.zeros((10, 3)), [1, 0, 0], 1.0, COV, gen)
    assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_velocity_sampler_diagonal_cov_equals_matrix() -> None:
    """Does a (3,) diagonal give the same samples as the (3, 3) diagonal matrix?"""
    d = np.array([0.01, 0.002, 0.03])
    args = (np.zeros((50, 3)), [0.2, 0.0, 0.4], 1.0)
    a = mo.sample_motion_model_velocity(*args, d, np.random.default_rng(3))
    b = mo.sample_motion_model_velocity(*args, np.diag(d), np.random.default_rng(3))
    assert_allclose(a, b, rtol=0, atol=1e-15)


def test_velocity_sampler_singular_psd_cov(rng: np.random.Generator) -> None:
    """Does a rank-one PSD cov work, with all noise along its one direction?"""
    u = np.array([1.0, 0.0, 2.0]) / np.sqrt(5.0)
    cov = 0.01 * np.outer(u, u)
    x0 = np.zeros((2000, 3))
    dv = _recover_noise(x0, mo.sample_motion_model_velocity(x0, [0.2, 0, 0.1], 1.0, cov, rng),
                        np.array([0.2, 0, 0.1]), 1.0)  # fmt: skip
    assert_allclose(np.cross(dv, u), 0.0, atol=1e-12)
    assert_allclose(np.var(dv @ u), 0.01, rtol=Z * np.sqrt(2 / 2000))


@pytest.mark.parametrize(
    ("cov", "match"),
    [
        (np.array([[0.1, 0.02, 0], [0.0, 0.1, 0], [0, 0, 0.1]]), "symmetric"),
        (np.diag([0.1, -0.1, 0.1]), "semi-definite"),
        (np.array([0.1, -0.1, 0.1]), "non-negative"),
        (np.eye(2), r"\(3, 3\)"),
        (np.full((3, 3), np.nan), "finite"),
    ],
)
def test_velocity_sampler_bad_cov(cov: np.ndarray, match: str, rng: np.random.Generator) -> None:
    """Is an InputError naming cov raised for a non-symmetric, non-PSD or misshaped cov?"""
    with pytest.raises(InputError, match=match):
        mo.sample_motion_model_velocity(np.zeros((3, 3)), [1, 0, 0], 1.0, cov, rng)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"poses": np.zeros(3)},
        {"poses": np.zeros((4, 2))},
        {"twist": np.zeros((2, 3))},
        {"dt": -0.1},
        {"rng": np.random},
        {"rng": np.random.RandomState(0)},  # noqa: NPY002
    ],
)
def test_velocity_sampler_bad_arguments(kwargs: dict) -> None:
    """Is an InputError raised for bad poses, twist, dt or a non-Generator rng?"""
    args = {"poses": np.zeros((4, 3)), "twist": np.zeros(3), "dt": 1.0, "cov": np.zeros(3),
            "rng": np.random.default_rng(0)} | kwargs  # fmt: skip
    with pytest.raises(InputError):
        mo.sample_motion_model_velocity(**args)


# --------------------------------------------------------------------------- wheels


def test_equal_wheels_drive_straight() -> None:
    """Do equal wheel speeds give v = r w and no rotation?"""
    assert_allclose(mo.wheel_speeds_to_twist(5.0, 5.0), [R * 5.0, 0.0, 0.0], atol=1e-15)


def test_opposite_wheels_spin_in_place() -> None:
    """Do opposite wheel speeds give v = 0 and omega = 2 r w / L?"""
    assert_allclose(mo.wheel_speeds_to_twist(-3.0, 3.0), [0.0, 0.0, 2 * R * 3.0 / L], atol=1e-15)


def test_wheel_twist_gives_contact_point_speeds(rng: np.random.Generator) -> None:
    """Does the twist move each wheel's contact point at r * wheel speed (rigid body)?"""
    wl, wr = rng.uniform(-6, 6, 100), rng.uniform(-6, 6, 100)
    v, vy, w = mo.wheel_speeds_to_twist(wl, wr).T
    assert_allclose(vy, 0.0, atol=0.0)
    # forward velocity of a body point at lateral offset y is v - omega y
    assert_allclose(v - w * (L / 2), R * wl, atol=1e-13)
    assert_allclose(v - w * (-L / 2), R * wr, atol=1e-13)


def test_wheel_kinematics_round_trip(rng: np.random.Generator) -> None:
    """Are wheel_speeds_to_twist and twist_to_wheel_speeds inverse to each other?"""
    w = rng.uniform(-6, 6, size=(100, 2))
    twist = mo.wheel_speeds_to_twist(w[:, 0], w[:, 1])
    assert_allclose(mo.twist_to_wheel_speeds(twist), w, atol=1e-12)
    tw = np.column_stack([rng.uniform(-0.22, 0.22, 50), np.zeros(50), rng.uniform(-2.8, 2.8, 50)])
    back = mo.twist_to_wheel_speeds(tw, wheel_radius=0.05, wheel_separation=0.3)
    assert_allclose(mo.wheel_speeds_to_twist(*back.T, 0.05, 0.3), tw, atol=1e-14)


def test_wheel_kinematics_shapes() -> None:
    """Do scalars give (3,), arrays (N, 3), and broadcasting work?"""
    assert mo.wheel_speeds_to_twist(1.0, 2.0).shape == (3,)
    assert mo.wheel_speeds_to_twist(np.ones(4), 2.0).shape == (4, 3)
    assert mo.twist_to_wheel_speeds([0.1, 0.0, 0.2]).shape == (2,)


@pytest.mark.parametrize(
    ("func", "args"),
    [
        (mo.wheel_speeds_to_twist, (1.0, 1.0, 0.0)),
        (mo.wheel_speeds_to_twist, (1.0, 1.0, 0.033, -0.16)),
        (mo.wheel_speeds_to_twist, (np.ones(3), np.ones(4))),
        (mo.wheel_speeds_to_twist, (np.nan, 1.0)),
        (mo.twist_to_wheel_speeds, ([0.1, 0.05, 0.0],)),
        (mo.twist_to_wheel_speeds, ([0.1, 0.0],)),
    ],
)
def test_wheel_kinematics_bad_input(func: Callable, args: tuple) -> None:
    """Is an InputError raised for non-positive geometry, bad shapes or sideways motion?"""
    with pytest.raises(InputError):
        func(*args)


# --------------------------------------------------------------------------- integration


def _substeps(twists: np.ndarray, dts: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    return np.repeat(twists, k, axis=0), np.repeat(dts / k, k)


def test_integrators_converge_with_expected_order(rng: np.random.Generator) -> None:
    """Does Euler converge to the exact pose at order 1 and trapezoid at order 2?"""
    x0 = np.array([0.5, -1.0, 2.8])
    twists = np.column_stack([rng.uniform(0.1, 0.5, 5), rng.uniform(-0.1, 0.1, 5),
                              rng.uniform(-2, 2, 5)])  # fmt: skip
    dts = rng.uniform(0.2, 0.6, 5)
    exact = _exact(x0, twists, dts)[-1]
    err_e, err_t = [], []
    for k in (8, 16, 32, 64):
        tw, d = _substeps(twists, dts, k)
        err_e.append(np.linalg.norm(_euler(x0, tw, d)[-1, :2] - exact[:2]))
        err_t.append(np.linalg.norm(_trapezoid(x0, tw, d)[-1, :2] - exact[:2]))
    ratio_e = np.array(err_e[:-1]) / np.array(err_e[1:])
    ratio_t = np.array(err_t[:-1]) / np.array(err_t[1:])
    assert np.all((ratio_e > 1.8) & (ratio_e < 2.2)), ratio_e
    assert np.all((ratio_t > 3.6) & (ratio_t < 4.4)), ratio_t
    assert np.all(np.array(err_t) < 0.1 * np.array(err_e))
    assert err_e[-1] < 1e-2


def test_integrators_headings_are_exact(rng: np.random.Generator) -> None:
    """Do all three integrators give the same, exact heading sequence?"""
    tw, d = rng.normal(size=(30, 3)), rng.uniform(0, 0.5, 30)
    want = angle_diff(2.0 + np.concatenate([[0], np.cumsum(d * tw[:, 2])]), 0.0)
    for f in (_euler, _trapezoid, _exact):
        assert_allclose(angle_diff(f([0, 0, 2.0], tw, d)[:, 2], want), 0.0, atol=1e-12)


def test_exact_integration_equals_repeated_propagate(rng: np.random.Generator) -> None:
    """Is integrate_exact the same as calling propagate step by step?"""
    x0, tw, d = np.array([1.0, 2.0, -3.0]), rng.normal(size=(40, 3)), rng.uniform(0, 0.3, 40)
    got = _exact(x0, tw, d)
    x = x0
    _close_poses(got[0], x0, 0.0)
    for k in range(40):
        x = mo.propagate(x, tw[k], d[k])
        _close_poses(got[k + 1], x, 1e-12)


def test_exact_integration_matches_solve_ivp(rng: np.random.Generator) -> None:
    """Does integrate_exact match solve_ivp through piecewise-constant twists?"""
    x0 = np.array([0.0, 0.0, 3.0])
    tw, d = rng.normal(size=(6, 3)), rng.uniform(0.1, 0.8, 6)
    _close_poses(_exact(x0, tw, d)[-1], _ode_pose(x0, tw, d), 1e-9)


def test_euler_step_is_the_textbook_formula() -> None:
    """Is one Euler step x + dt R(theta) [v_x, v_y]?"""
    out = _euler([1.0, 1.0, np.pi / 2], [[2.0, 0.5, 1.0]], [0.1])
    assert_allclose(out[1], [1.0 - 0.05, 1.0 + 0.2, np.pi / 2 + 0.1], atol=1e-14)


def test_integrators_shapes_and_empty_sequence() -> None:
    """Is the output (T+1, 3) with x0 first, and (1, 3) for T = 0?"""
    for f in (_euler, _trapezoid, _exact):
        assert f([1, 2, 0.5], np.zeros((0, 3)), np.zeros(0)).tolist() == [[1, 2, 0.5]]
        out = f([1, 2, 0.5], np.ones((4, 3)), np.full(4, 0.1))
        assert out.shape == (5, 3)
        assert_array_equal(out[0], [1, 2, 0.5])


@pytest.mark.parametrize(
    "args",
    [
        (np.zeros((2, 3)), np.zeros((4, 3)), np.zeros(4)),
        (np.zeros(3), np.zeros((4, 3)), np.zeros(3)),
        (np.zeros(3), np.zeros((4, 3)), -np.ones(4)),
        (np.zeros(3), np.zeros(3), np.zeros(1)),
    ],
)
def test_integrators_bad_input(args: tuple) -> None:
    """Is an InputError raised for a batched x0, mismatched lengths or negative dts?"""
    for f in (_euler, _trapezoid, _exact):
        with pytest.raises(InputError):
            f(*args)


# --------------------------------------------------------------------------- PR velocity model


def _book_arc(x: np.ndarray, v: float, w: float, g: float, dt: float) -> np.ndarray:
    """Table 5.3 lines 5-7 as printed (w != 0)."""
    r = v / w
    th = x[2]
    return np.array([x[0] - r * math.sin(th) + r * math.sin(th + w * dt),
                     x[1] + r * math.cos(th) - r * math.cos(th + w * dt),
                     th + w * dt + g * dt])  # fmt: skip


def _bin_probabilities(
    density: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, bins: int
) -> np.ndarray:
    """Probability of each of bins^3 boxes: midpoint rule, Richardson-extrapolated (O(h^4))."""

    def midpoint(sub: int) -> np.ndarray:
        n = bins * sub
        c = [lo[i] + (np.arange(n) + 0.5) * (hi[i] - lo[i]) / n for i in range(3)]
        grid = np.stack(np.meshgrid(*c, indexing="ij"), axis=-1)
        p = density(grid) * np.prod((hi - lo) / n)
        return p.reshape(bins, sub, bins, sub, bins, sub).sum(axis=(1, 3, 5))

    return np.clip((4.0 * midpoint(8) - midpoint(4)) / 3.0, 0.0, None)  # tails may dip below 0


def _assert_histogram_matches(samples: np.ndarray, probs: np.ndarray, lo, hi) -> None:
    n = samples.shape[0]
    counts, _ = np.histogramdd(samples, bins=probs.shape, range=list(zip(lo, hi, strict=True)))
    expected = n * probs
    tol = Z * np.sqrt(expected * (1 - probs)) + 2e-3 * expected + 3.0
    assert np.all(np.abs(counts - expected) <= tol), np.max(np.abs(counts - expected) - tol)


X0 = np.array([0.5, -0.2, 0.3])
VELOCITY_CASES = [  # (v, omega, box lo, box hi) enclosing all but ~1e-6 of the mass
    (1.0, 0.6, [0.3, -0.4, -0.4], [2.6, 1.3, 2.1]),
    (1.0, -0.6, [0.2, -0.9, -1.5], [2.8, 0.5, 0.9]),
    (-0.8, 0.4, [-1.2, -1.3, -0.3], [0.7, 0.0, 1.7]),
    (0.7, 0.0, [0.2, -0.5, -0.4], [2.0, 0.5, 1.0]),
]


def test_pr_velocity_sampler_without_noise_is_the_book_arc(rng: np.random.Generator) -> None:
    """With alphas = 0, is the sample the arc of Table 5.3 (a straight line for omega = 0)?"""
    x0 = _random_poses(rng, 5)
    for v, w in [(0.8, 0.5), (0.8, -1.3), (-0.4, 0.7)]:
        got = _velocity_pr(x0, v, w, 0.9, np.zeros(6), rng)
        want = np.array([_book_arc(x, v, w, 0.0, 0.9) for x in x0])
        _close_poses(got, want, 1e-13)
    got = _velocity_pr(x0, 0.8, 0.0, 0.9, np.zeros(6), rng)
    want = x0 + 0.72 * np.column_stack([np.cos(x0[:, 2]), np.sin(x0[:, 2]), np.zeros(5)])
    _close_poses(got, want, 1e-14)


@pytest.mark.parametrize(("v", "w", "lo", "hi"), VELOCITY_CASES)
def test_pr_velocity_density_integrates_to_one(v: float, w: float, lo: list, hi: list) -> None:
    """Does the pose density of Table 5.1 integrate to 1 over (x, y, theta)?"""
    probs = _bin_probabilities(
        lambda x: mo.motion_model_velocity_pr(x, X0, v, w, 1.0, ALPHAS_V), np.array(lo),
        np.array(hi), 6)  # fmt: skip
    assert_allclose(probs.sum(), 1.0, atol=2e-4)


@pytest.mark.parametrize(("v", "w", "lo", "hi"), VELOCITY_CASES[:3])
def test_pr_velocity_samples_follow_the_density(
    v: float, w: float, lo: list, hi: list, rng: np.random.Generator
) -> None:
    """Is the 3-D histogram of Table 5.3 samples the Table 5.1 density integrated over bins?"""
    lo_a, hi_a = np.array(lo), np.array(hi)
    samples = _velocity_pr(
        np.tile(X0, (200_000, 1)), v, w, 1.0, ALPHAS_V, rng
    )
    probs = _bin_probabilities(
        lambda x: mo.motion_model_velocity_pr(x, X0, v, w, 1.0, ALPHAS_V), lo_a, hi_a, 8
    )
    _assert_histogram_matches(samples, probs, lo_a, hi_a)


def test_pr_velocity_control_density_is_the_book_product() -> None:
    """At a pose made from known (v^, w^, g^), is space='control' the product of normal pdfs?"""
    v, w, dt = 0.9, -0.4, 0.8
    var = ALPHAS_V[0::2] * v**2 + ALPHAS_V[1::2] * w**2
    for vh, wh, gh in [(1.1, -0.2, 0.05), (0.7, -0.9, -0.1), (-0.3, 0.5, 0.2), (0.8, 0.3, 0.0)]:
        x_t = _book_arc(X0, vh, wh, gh, dt)
        got = mo.motion_model_velocity_pr(x_t, X0, v, w, dt, ALPHAS_V, space="control")
        want = (norm.pdf(v - vh, scale=np.sqrt(var[0])) * norm.pdf(w - wh, scale=np.sqrt(var[1]))
                * norm.pdf(gh, scale=np.sqrt(var[2])))  # fmt: skip
        assert_allclose(got, want, rtol=1e-9)


def test_pr_velocity_pose_density_uses_the_jacobian() -> None:
    """Is pose density / control density = 1 / |det J| of the Table 5.3 map (finite differences)?"""
    dt, h = 0.8, 1e-6
    for u in [np.array([1.1, -0.2, 0.05]), np.array([-0.3, 0.5, 0.2]), np.array([0.6, 1.5, 0.1])]:
        jac = np.empty((3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            jac[:, k] = (_book_arc(X0, *(u + e), dt) - _book_arc(X0, *(u - e), dt)) / (2 * h)
        x_t = _book_arc(X0, *u, dt)
        pose = mo.motion_model_velocity_pr(x_t, X0, 0.9, -0.4, dt, ALPHAS_V)
        ctrl = mo.motion_model_velocity_pr(x_t, X0, 0.9, -0.4, dt, ALPHAS_V, space="control")
        assert_allclose(pose / ctrl, 1.0 / abs(np.linalg.det(jac)), rtol=1e-6)


def test_pr_velocity_density_straight_line_limit() -> None:
    """Is the density continuous as the hypothesised arc becomes a straight line?"""
    poses = np.array([[0.7, 1e-12, 1e-12], [0.7, 0.0, 0.0], [0.7, -1e-12, -1e-12]])
    d = mo.motion_model_velocity_pr(poses, np.zeros(3), 0.7, 0.0, 1.0, ALPHAS_V)
    assert np.all(np.isfinite(d))
    assert_allclose(d, d[1], rtol=1e-8)


def test_pr_velocity_shapes_and_errors(rng: np.random.Generator) -> None:
    """Are shapes (N,) / () returned, and InputError raised for bad alphas, dt, space, variance?"""
    assert mo.motion_model_velocity_pr(np.zeros((4, 3)), X0, 1, 0, 1, ALPHAS_V).shape == (4,)
    assert mo.motion_model_velocity_pr(X0, X0, 1, 0, 1, ALPHAS_V).shape == ()
    assert _velocity_pr(np.zeros((4, 3)), 1, 0, 1, ALPHAS_V, rng).shape == (
        4, 3)  # fmt: skip
    with pytest.raises(InputError, match="alphas"):
        _velocity_pr(np.zeros((4, 3)), 1, 0, 1, np.ones(4), rng)
    with pytest.raises(InputError, match="alphas"):
        mo.motion_model_velocity_pr(X0, X0, 1, 0, 1, -ALPHAS_V)
    with pytest.raises(InputError, match="dt"):
        _velocity_pr(np.zeros((4, 3)), 1, 0, 0.0, ALPHAS_V, rng)
    with pytest.raises(InputError, match="space"):
        mo.motion_model_velocity_pr(X0, X0, 1, 0, 1, ALPHAS_V, space="world")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="variance"):
        mo.motion_model_velocity_pr(X0, X0, 0.0, 0.0, 1, ALPHAS_V)


# --------------------------------------------------------------------------- odometry model

ODOM_PREV = np.array([1.0, 2.0, -0.5])
ODOM_NOW = np.array([1.8, 2.3, 0.2])
ODOM_BOX = (np.array([-0.1, -0.3, -0.3]), np.array([1.8, 1.6, 2.2]))


@pytest.mark.parametrize(
    ("prev", "now", "want"),
    [
        ([0, 0, 0], [1, 0, 0], [0, 1, 0]),
        ([1, 1, np.pi / 2], [1, 3, np.pi / 2], [0, 2, 0]),
        ([0, 0, 0], [0, 1, 0], [np.pi / 2, 1, -np.pi / 2]),
        ([2, 2, 0.3], [2, 2, 1.2], [0, 0, 0.9]),
        ([0, 0, 3.0], [-1, 0, -3.0], [np.pi - 3.0 - 2 * np.pi, 1, -3.0 - np.pi + 2 * np.pi]),
    ],
)
def test_odometry_to_control_known_cases(prev: list, now: list, want: list) -> None:
    """Are straight, sideways, pure-rotation and wrap-around increments decomposed right?"""
    got = mo.odometry_to_control(prev, now)
    assert_allclose(angle_diff(got[[0, 2]], np.array(want)[[0, 2]]), 0.0, atol=1e-12)
    assert_allclose(got[1], want[1], atol=1e-12)
    assert np.all((got[[0, 2]] >= -np.pi) & (got[[0, 2]] < np.pi))


def test_odometry_sampler_without_noise_reproduces_increment(rng: np.random.Generator) -> None:
    """With alphas = 0, is odom_prev moved exactly to odom_now, any pose by the same increment?"""
    got = _odometry(ODOM_PREV[None], ODOM_PREV, ODOM_NOW, np.zeros(4), rng)
    _close_poses(got[0], ODOM_NOW, 1e-14)
    x0 = _random_poses(rng, 20)
    got = _odometry(x0, ODOM_PREV, ODOM_NOW, np.zeros(4), rng)
    _close_poses(got, se2_compose(x0, relative_pose(ODOM_PREV, ODOM_NOW, se2_compose)), 1e-13)


def test_odometry_sampler_noise_statistics(rng: np.random.Generator) -> None:
    """Are the sampled (rot1, trans, rot2) centred on the odometry with Table 5.6 variances?"""
    n = 40_000
    x0 = _random_poses(rng, n)
    out = _odometry(x0, ODOM_PREV, ODOM_NOW, ALPHAS_O, rng)
    hat = mo.odometry_to_control(x0, out)
    u = mo.odometry_to_control(ODOM_PREV, ODOM_NOW)
    a = ALPHAS_O
    var = np.array([a[0] * u[0] ** 2 + a[1] * u[1] ** 2,
                    a[2] * u[1] ** 2 + a[3] * (u[0] ** 2 + u[2] ** 2),
                    a[0] * u[2] ** 2 + a[1] * u[1] ** 2])  # fmt: skip
    err = np.column_stack([angle_diff(hat[:, 0], u[0]), hat[:, 1] - u[1],
                           angle_diff(hat[:, 2], u[2])])  # fmt: skip
    assert np.all(np.abs(err.mean(axis=0)) <= Z * np.sqrt(var / n))
    assert np.all(np.abs(err.var(axis=0) - var) <= Z * var * np.sqrt(2 / n))
    assert np.all(np.abs(np.corrcoef(err.T) - np.eye(3)) <= Z / np.sqrt(n))


def test_odometry_density_integrates_to_one() -> None:
    """Does the pose density of Table 5.5 integrate to 1 over (x, y, theta)?"""
    probs = _bin_probabilities(
        lambda x: mo.motion_model_odometry(x, X0, ODOM_PREV, ODOM_NOW, ALPHAS_O), *ODOM_BOX, 6
    )
    assert_allclose(probs.sum(), 1.0, atol=2e-4)


def test_odometry_samples_follow_the_density(rng: np.random.Generator) -> None:
    """Is the 3-D histogram of Table 5.6 samples the Table 5.5 density integrated over bins?"""
    samples = _odometry(
        np.tile(X0, (200_000, 1)), ODOM_PREV, ODOM_NOW, ALPHAS_O, rng
    )
    probs = _bin_probabilities(
        lambda x: mo.motion_model_odometry(x, X0, ODOM_PREV, ODOM_NOW, ALPHAS_O), *ODOM_BOX, 8
    )
    _assert_histogram_matches(samples, probs, *ODOM_BOX)


def test_odometry_control_density_is_the_book_product() -> None:
    """At a pose made from known (rot1^, trans^, rot2^), is space='control' p1 p2 p3?"""
    u = mo.odometry_to_control(ODOM_PREV, ODOM_NOW)
    a = ALPHAS_O
    sd = np.sqrt([a[0] * u[0] ** 2 + a[1] * u[1] ** 2,
                  a[2] * u[1] ** 2 + a[3] * (u[0] ** 2 + u[2] ** 2),
                  a[0] * u[2] ** 2 + a[1] * u[1] ** 2])  # fmt: skip
    for r1, tr, r2 in [(0.7, 0.9, -0.1), (1.0, 0.6, 0.2), (0.86, 0.85, -0.16)]:
        th = X0[2] + r1
        x_t = np.array([X0[0] + tr * math.cos(th), X0[1] + tr * math.sin(th), th + r2])
        got = mo.motion_model_odometry(x_t, X0, ODOM_PREV, ODOM_NOW, ALPHAS_O, space="control")
        want = (norm.pdf(u[0] - r1, scale=sd[0]) * norm.pdf(u[1] - tr, scale=sd[1])
                * norm.pdf(u[2] - r2, scale=sd[2]))  # fmt: skip
        assert_allclose(got, want, rtol=1e-10)
        pose = mo.motion_model_odometry(x_t, X0, ODOM_PREV, ODOM_NOW, ALPHAS_O)
        assert_allclose(pose, want / tr, rtol=1e-10)  # Jacobian of polar coordinates


def test_odometry_errors(rng: np.random.Generator) -> None:
    """Is an InputError raised for bad alphas, shapes, zero variance or an unknown space?"""
    with pytest.raises(InputError, match="alphas"):
        _odometry(np.zeros((2, 3)), ODOM_PREV, ODOM_NOW, np.ones(6), rng)
    with pytest.raises(InputError, match="odom_now"):
        _odometry(np.zeros((2, 3)), ODOM_PREV, np.zeros(2), ALPHAS_O, rng)
    with pytest.raises(InputError, match="poses"):
        _odometry(np.zeros(3), ODOM_PREV, ODOM_NOW, ALPHAS_O, rng)
    with pytest.raises(InputError, match="variance"):
        mo.motion_model_odometry(X0, X0, ODOM_PREV, ODOM_PREV, ALPHAS_O)
    with pytest.raises(InputError, match="space"):
        mo.motion_model_odometry(X0, X0, ODOM_PREV, ODOM_NOW, ALPHAS_O, space="x")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        mo.odometry_to_control(np.zeros((2, 3)), np.zeros((3, 3)))


def test_docstring_examples() -> None:
    """Do the doctests in labkit.motion pass?"""
    result = doctest.testmod(mo, globs={"np": np, **vars(mo)})
    assert result.attempted > 0
    assert result.failed == 0


def test_odometry_jitter_of_a_standing_robot_adds_no_turn(rng):
    """Does a micrometre of odometry jitter leave particles where they are (no random rot1)?"""

    poses = np.zeros((1000, 3))
    out = _odometry(
        poses, [0.0, 0.0, 0.0], [1e-6, -1e-6, 0.0], [0.1, 0.02, 0.1, 0.05], rng
    )
    assert np.abs(out).max() < 1e-4


def test_odometry_noise_of_reversing_is_that_of_driving_forward(rng):
    """Is backing up 0.1 m no noisier in heading than driving 0.1 m forward?"""

    poses = np.zeros((20000, 3))
    alphas = [0.1, 0.02, 0.1, 0.05]
    fwd = _odometry(poses, [0.0, 0.0, 0.0], [0.1, 0.0, 0.0], alphas, rng)
    back = _odometry(poses, [0.0, 0.0, 0.0], [-0.1, 0.0, 0.0], alphas, rng)
    assert np.std(back[:, 2]) < 1.2 * np.std(fwd[:, 2])


def test_odometry_turn_in_place_moves_particles_along_their_heading_only(
    rng: np.random.Generator,
) -> None:
    """Turning in place (rot1 = 0): is every displacement along the particle's own heading?"""
    x0 = _random_poses(rng, 2000)
    prev = np.array([0.4, -0.3, 2.0])
    out = _odometry(x0, prev, prev + [0.0, 0.0, 1.2], ALPHAS_O, rng)
    d = out[:, :2] - x0[:, :2]
    assert_allclose(-np.sin(x0[:, 2]) * d[:, 0] + np.cos(x0[:, 2]) * d[:, 1], 0.0, atol=1e-12)
    assert np.std(np.cos(x0[:, 2]) * d[:, 0] + np.sin(x0[:, 2]) * d[:, 1]) > 0.05  # trans noise
    turned = angle_diff(out[:, 2], x0[:, 2] + 1.2)
    assert abs(np.std(turned) - math.sqrt(ALPHAS_O[0]) * 1.2) < Z * 0.27 / math.sqrt(2000)


def test_odometry_headings_of_many_turns_change_nothing(rng: np.random.Generator) -> None:
    """Do headings of many turns (particles, odometry) give the wrapped answer and density?"""
    x0 = _random_poses(rng, 10)
    turns = 2 * np.pi * np.array([0.0, 0.0, 1.0])
    want = _odometry(x0, ODOM_PREV, ODOM_NOW, np.zeros(4), rng)
    got = _odometry(x0 + 7 * turns, ODOM_PREV - 3 * turns, ODOM_NOW + 11 * turns, np.zeros(4), rng)
    _close_poses(got, want, 1e-9)
    assert np.all((got[:, 2] >= -np.pi) & (got[:, 2] < np.pi))
    x_t = _odometry(x0, ODOM_PREV, ODOM_NOW, ALPHAS_O, rng)
    dens = mo.motion_model_odometry(x_t, x0, ODOM_PREV, ODOM_NOW, ALPHAS_O)
    many = mo.motion_model_odometry(x_t - 5 * turns, x0 + 9 * turns, ODOM_PREV + 2 * turns,
                                    ODOM_NOW - 4 * turns, ALPHAS_O)  # fmt: skip
    assert_allclose(many, dens, rtol=1e-8)
