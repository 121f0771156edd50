"""Tests of labkit.geometry against independent oracles.

Oracles: numerical integration of the unicycle kinematics (scipy solve_ivp),
the matrix exponential of the se(2) matrix (scipy.linalg.expm), power series
of A = sin(w)/w and B = (1 - cos w)/w summed term by term, and products of
homogeneous matrices.
"""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import labkit.geometry as geo
from labkit.errors import InputError

# twists [v_x, v_y, omega] chosen to hit the special cases of the closed form
SPECIAL_TWISTS = [
    (1.0, 0.0, 0.0),
    (0.7, -0.3, 0.0),
    (1.0, 0.5, 1e-9),
    (1.0, 0.5, -1e-9),
    (0.2, 0.0, 0.99e-4),
    (0.2, 0.0, 1.01e-4),
    (0.0, 0.0, 2.0),
    (0.0, 0.0, 0.0),
    (-1.5, 0.2, -3.0),
]


def _integrate_kinematics(xi: np.ndarray) -> np.ndarray:
    """Pose after one unit of time under xdot = R(theta) v, thetadot = omega (slow oracle)."""
    vx, vy, w = xi

    def rhs(_t: float, s: np.ndarray) -> list[float]:
        c, sn = math.cos(s[2]), math.sin(s[2])
        return [c * vx - sn * vy, sn * vx + c * vy, w]

    sol = solve_ivp(rhs, (0.0, 1.0), [0.0, 0.0, 0.0], method="DOP853", rtol=1e-13, atol=1e-14)
    assert sol.success
    return np.asarray(sol.y[:, -1])


def _series_ab(w: float, terms: int = 30) -> tuple[float, float]:
    """A = sum (-1)^k w^2k / (2k+1)!, B = sum (-1)^k w^(2k+1) / (2k+2)!, summed term by term."""
    a = sum((-1) ** k * w ** (2 * k) / math.factorial(2 * k + 1) for k in range(terms))
    b = sum((-1) ** k * w ** (2 * k + 1) / math.factorial(2 * k + 2) for k in range(terms))
    return a, b


def _random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    xy = rng.uniform(-5.0, 5.0, size=(n, 2))
    th = rng.uniform(-np.pi, np.pi, size=(n, 1))
    return np.hstack([xy, th])


def _assert_poses_close(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    """Compare positions directly and headings after wrapping their difference."""
    assert_allclose(a[..., :2], b[..., :2], rtol=0.0, atol=atol)
    assert_allclose(geo.angle_diff(a[..., 2], b[..., 2]), 0.0, rtol=0.0, atol=atol)


# --------------------------------------------------------------------------- exp / log


@pytest.mark.parametrize("xi", SPECIAL_TWISTS)
def test_exp_matches_integrated_kinematics_special(xi: tuple[float, float, float]) -> None:
    """Does Exp equal the integrated kinematics for omega = 0, 1e-9, near the series threshold?"""
    _assert_poses_close(geo.se2_exp(np.array(xi)), _integrate_kinematics(np.array(xi)), 1e-11)


def test_exp_matches_integrated_kinematics_random(rng: np.random.Generator) -> None:
    """Does Exp equal the integrated kinematics for random twists?"""
    xis = np.column_stack([rng.uniform(-2, 2, 20), rng.uniform(-1, 1, 20), rng.uniform(-4, 4, 20)])
    got = geo.se2_exp(xis)
    want = np.array([_integrate_kinematics(x) for x in xis])
    _assert_poses_close(got, want, 1e-10)


@pytest.mark.parametrize(
    "w", [0.0, 1e-12, 1e-9, 3e-7, 1e-5, 0.99e-4, 1e-4, 1.01e-4, 3e-4, 1e-3, 0.1, -0.5, 1.0]
)
def test_exp_relative_accuracy_small_omega(w: float) -> None:
    """Is Exp accurate to ~1e-15 relative in every coordinate as omega -> 0 (no cancellation)?"""
    a, b = _series_ab(w)
    vx, vy = 1.0, 0.5
    want = np.array([a * vx - b * vy, b * vx + a * vy, w])
    got = geo.se2_exp([vx, vy, w])
    # the lateral displacement b * vx is tiny for tiny w: compare it relatively
    assert_allclose(got, want, rtol=1e-14, atol=1e-300)
    pure_y = geo.se2_exp([1.0, 0.0, w])[1]
    assert_allclose(pure_y, b, rtol=1e-14, atol=1e-300)


def test_exp_matches_matrix_exponential(rng: np.random.Generator) -> None:
    """Is pose2mat(Exp(xi)) the matrix exponential of hat(xi)?"""
    for _ in range(20):
        xi = rng.normal(size=3) * [1.0, 1.0, 2.0]
        assert_allclose(geo.pose2mat(geo.se2_exp(xi)), expm(geo.se2_hat(xi)), atol=1e-12)


def test_exp_is_continuous_across_series_threshold() -> None:
    """Is there no jump in Exp where the Taylor series takes over (|omega| = 1e-4)?"""
    ws = np.array([np.nextafter(1e-4, 0.0), 1e-4, np.nextafter(1e-4, 1.0)])
    xi = np.column_stack([np.ones(3), np.ones(3), ws])
    out = geo.se2_exp(xi)
    assert_allclose(np.diff(out, axis=0), 0.0, atol=4.5e-16)


def test_log_of_exp_is_identity(rng: np.random.Generator) -> None:
    """Is log(exp(xi)) = xi for omega in [-pi, pi), including omega = 0 and 1e-9?"""
    xis = np.column_stack(
        [rng.normal(size=200), rng.normal(size=200), rng.uniform(-np.pi, np.pi, 200)]
    )
    xis[:3, 2] = [0.0, 1e-9, -np.pi]
    assert_allclose(geo.se2_log(geo.se2_exp(xis), geo.se2_exp), xis, rtol=0.0, atol=1e-11)


def test_exp_of_log_is_identity(rng: np.random.Generator) -> None:
    """Is exp(log(p)) = p for random poses?"""
    p = _random_poses(rng, 200)
    _assert_poses_close(geo.se2_exp(geo.se2_log(p, geo.se2_exp)), p, 1e-11)


def test_exp_of_scaled_twist_is_a_one_parameter_group(rng: np.random.Generator) -> None:
    """Is Exp((s + t) xi) = Exp(s xi) . Exp(t xi)?"""
    xi = rng.normal(size=(50, 3))
    s, t = 0.3, 1.7
    lhs = geo.se2_exp((s + t) * xi)
    rhs = geo.se2_compose(geo.se2_exp(s * xi), geo.se2_exp(t * xi))
    _assert_poses_close(lhs, rhs, 1e-12)


def test_exp_wraps_heading() -> None:
    """Is the heading of Exp wrapped into [-pi, pi) for a full turn and more?"""
    out = geo.se2_exp([[0.0, 0.0, 2 * np.pi], [0.0, 0.0, np.pi], [1.0, 0.0, 7.0]])
    assert np.all(out[:, 2] >= -np.pi)
    assert np.all(out[:, 2] < np.pi)
    assert_allclose(out[1, 2], -np.pi)


# --------------------------------------------------------------------------- compose / inverse


def test_compose_with_inverse_is_identity(rng: np.random.Generator) -> None:
    """Is a . a^-1 = a^-1 . a = identity?"""
    p = _random_poses(rng, 200)
    inv = geo.se2_inverse(p)
    _assert_poses_close(geo.se2_compose(p, inv), np.zeros_like(p), 1e-12)
    _assert_poses_close(geo.se2_compose(inv, p), np.zeros_like(p), 1e-12)


def test_compose_is_associative(rng: np.random.Generator) -> None:
    """Is (a . b) . c = a . (b . c)?"""
    a, b, c = (_random_poses(rng, 100) for _ in range(3))
    lhs = geo.se2_compose(geo.se2_compose(a, b), c)
    rhs = geo.se2_compose(a, geo.se2_compose(b, c))
    _assert_poses_close(lhs, rhs, 1e-12)


def test_compose_equals_matrix_product(rng: np.random.Generator) -> None:
    """Is se2_compose the product of homogeneous matrices?"""
    a, b = _random_poses(rng, 50), _random_poses(rng, 50)
    got = geo.pose2mat(geo.se2_compose(a, b))
    assert_allclose(got, geo.pose2mat(a) @ geo.pose2mat(b), atol=1e-12)
    assert_allclose(geo.pose2mat(geo.se2_inverse(a)), np.linalg.inv(geo.pose2mat(a)), atol=1e-12)


def test_compose_broadcasts_like_a_loop(rng: np.random.Generator) -> None:
    """Does composing a batch (N, 3) with one pose (3,) equal composing each in a loop?"""
    a = _random_poses(rng, 10)
    b = np.array([0.3, -0.2, 2.5])
    got = geo.se2_compose(a, b)
    for i in range(10):
        assert_allclose(got[i], geo.se2_compose(a[i], b), atol=0.0)
    assert geo.se2_compose(b, a).shape == (10, 3)
    assert geo.se2_compose(a[None], a[:, None]).shape == (10, 10, 3)


def test_relative_pose_inverts_compose(rng: np.random.Generator) -> None:
    """Does relative_pose(a, a . d) return d?"""
    a, d = _random_poses(rng, 50), _random_poses(rng, 50)
    _assert_poses_close(geo.relative_pose(a, geo.se2_compose(a, d), geo.se2_compose), d, 1e-11)


def test_pose2mat_mat2pose_round_trip(rng: np.random.Generator) -> None:
    """Is mat2pose(pose2mat(p)) = p, and is the rotation block orthonormal?"""
    p = _random_poses(rng, 50)
    m = geo.pose2mat(p)
    _assert_poses_close(geo.mat2pose(m), p, 1e-12)
    r = m[:, :2, :2]
    assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(2), r.shape), atol=1e-12)


def test_hat_vee_round_trip(rng: np.random.Generator) -> None:
    """Is vee(hat(xi)) = xi?"""
    xi = rng.normal(size=(7, 3))
    assert_allclose(geo.se2_vee(geo.se2_hat(xi)), xi, atol=0.0)


# --------------------------------------------------------------------------- points


def test_transform_points_matches_matrices(rng: np.random.Generator) -> None:
    """Does transform_points equal pose2mat applied to homogeneous points?"""
    poses = _random_poses(rng, 6)
    pts = rng.normal(size=(6, 11, 2))
    got = geo.transform_points(poses, pts)
    hom = np.concatenate([pts, np.ones((6, 11, 1))], axis=-1)
    want = np.einsum("nij,nmj->nmi", geo.pose2mat(poses), hom)[..., :2]
    assert_allclose(got, want, atol=1e-12)


def test_transform_points_broadcasts_one_scan_to_many_poses(rng: np.random.Generator) -> None:
    """Do (N, 3) poses and one (M, 2) point set give (N, M, 2) world points?"""
    poses = _random_poses(rng, 4)
    pts = rng.normal(size=(9, 2))
    got = geo.transform_points(poses, pts)
    assert got.shape == (4, 9, 2)
    for i in range(4):
        assert_allclose(got[i], geo.transform_points(poses[i], pts), atol=0.0)


def test_transform_points_preserves_distances(rng: np.random.Generator) -> None:
    """Is transform_points a rigid motion (pairwise distances unchanged)?"""
    pts = rng.normal(size=(20, 2))
    out = geo.transform_points(np.array([1.0, -2.0, 0.7]), pts)
    d_in = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    d_out = np.linalg.norm(out[:, None] - out[None], axis=-1)
    assert_allclose(d_out, d_in, atol=1e-12)


# --------------------------------------------------------------------------- angles


def test_wrap_angle_edges() -> None:
    """Is pi mapped to -pi, -pi kept, and 0, +-3pi/2 mapped correctly?"""
    got = geo.wrap_angle([np.pi, -np.pi, 0.0, 1.5 * np.pi, -1.5 * np.pi, 2 * np.pi, -2 * np.pi])
    want = [-np.pi, -np.pi, 0.0, -0.5 * np.pi, 0.5 * np.pi, 0.0, 0.0]
    assert_allclose(got, want, rtol=0.0, atol=1e-15)


def test_wrap_angle_range_and_congruence(rng: np.random.Generator) -> None:
    """Is every wrapped angle in [-pi, pi) and congruent to its input modulo 2 pi?"""
    t = np.concatenate(
        [
            rng.uniform(-100, 100, 1000),
            np.array([np.nextafter(np.pi, 0), np.nextafter(-np.pi, 0), np.nextafter(-np.pi, -4)]),
            np.array([-1e-300, 1e-300, -5e-324, 1e10 + 0.25, -1e10 - 0.25]),
        ]
    )
    w = geo.wrap_angle(t)
    assert np.all(w >= -np.pi)
    assert np.all(w < np.pi)
    # congruence, within the rounding of t + pi at |t| = 1e10 (ulp 2e-6)
    tol = 1e-13 + np.abs(t) * 4e-16
    assert np.all(np.abs(np.sin(w) - np.sin(t)) <= tol)
    assert np.all(np.abs(np.cos(w) - np.cos(t)) <= tol)


def test_wrap_angle_is_exact_on_wrapped_angles(rng: np.random.Generator) -> None:
    """Are angles already in [-pi, pi) returned bit for bit, so wrapping is idempotent?"""
    t = np.concatenate([rng.uniform(-np.pi, np.pi, 1000), [1e-12, -1e-300, 0.1, -np.pi]])
    np.testing.assert_array_equal(geo.wrap_angle(t), t)
    w = geo.wrap_angle(rng.uniform(-50, 50, 1000))
    np.testing.assert_array_equal(geo.wrap_angle(w), w)


def test_wrap_angle_huge_values_stay_in_range() -> None:
    """Do huge angles (1e15, 1e300, -1e300) still wrap into [-pi, pi)?"""
    w = geo.wrap_angle([1e15, -1e15, 1e300, -1e300, np.finfo(float).max])
    assert np.all(np.isfinite(w))
    assert np.all(w >= -np.pi)
    assert np.all(w < np.pi)


def test_wrap_angle_shape_and_nan() -> None:
    """Does a scalar give a 0-d array, and does NaN propagate rather than raise?"""
    out = geo.wrap_angle(4.0)
    assert isinstance(out, np.ndarray)
    assert out.shape == ()
    assert_allclose(out, 4.0 - 2 * np.pi, atol=1e-15)
    assert np.isnan(geo.wrap_angle(np.nan))
    assert geo.wrap_angle(np.zeros((2, 5))).shape == (2, 5)


def test_angle_diff_crosses_the_cut() -> None:
    """Is the difference of angles either side of +-pi small, not ~2 pi?"""
    assert_allclose(geo.angle_diff(np.pi - 0.1, -np.pi + 0.1), -0.2, atol=1e-12)
    assert_allclose(geo.angle_diff(-np.pi + 0.1, np.pi - 0.1), 0.2, atol=1e-12)


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("func", "args"),
    [
        (geo.se2_exp, ([1.0, 2.0],)),
        (geo.se2_exp, (np.zeros((4, 2)),)),
        (geo.se2_exp, (1.0,)),
        (geo.se2_exp, ([1.0, np.nan, 0.0],)),
        (geo.se2_exp, ("abc",)),
        (geo.se2_log, (np.zeros((3, 4)), geo.se2_exp)),
        (geo.se2_compose, (np.zeros(3), np.zeros(2))),
        (geo.se2_compose, (np.zeros((2, 3)), np.zeros((4, 3)))),
        (geo.se2_inverse, (np.zeros(4),)),
        (geo.relative_pose, (np.zeros(3), [np.inf, 0.0, 0.0], geo.se2_compose)),
        (geo.transform_points, (np.zeros(3), np.zeros(2))),
        (geo.transform_points, (np.zeros(3), np.zeros((5, 3)))),
        (geo.transform_points, (np.zeros((4, 3)), np.zeros((2, 5, 2)))),
        (geo.se2_hat, (np.zeros(2),)),
        (geo.se2_vee, (np.zeros((2, 2)),)),
        (geo.pose2mat, (np.zeros((5, 2)),)),
        (geo.mat2pose, (np.zeros(3),)),
    ],
)
def test_bad_input_raises_input_error(func: object, args: tuple[object, ...]) -> None:
    """Is an InputError (not a bare numpy error) raised for a bad shape or value?"""
    with pytest.raises(InputError):
        func(*args)  # type: ignore[operator]


def test_error_message_names_argument_and_shapes() -> None:
    """Does the error message name the argument and the shape that came?"""
    with pytest.raises(InputError, match=r"xi must have shape \(\.\.\., 3\), got \(2,\)"):
        geo.se2_exp([1.0, 2.0])
    with pytest.raises(InputError, match=r"a and b .*\(2,\) and \(4,\)"):
        geo.se2_compose(np.zeros((2, 3)), np.zeros((4, 3)))


def test_docstring_examples() -> None:
    """Do the doctests in labkit.geometry pass?"""
    result = doctest.testmod(geo, globs={"np": np, **vars(geo)}, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0
    assert result.failed == 0
