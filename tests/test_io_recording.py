"""Tests of labkit.io.recording: the recording types and their time helpers."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from labkit.errors import InputError
from labkit.geometry import angle_diff, se2_compose, se2_exp
from labkit.io.recording import (
    CMD_TIMEOUT,
    PoseSeries,
    Recording,
    Scans,
    TwistSeries,
    align_twists,
    interpolate_poses,
    odometry_twists,
    twists_at,
)

MS = 1_000_000
S = 1_000_000_000


def make_scans(t: int = 3, k: int = 5, **kw: object) -> Scans:
    args: dict[str, object] = {
        "angle_min": -1.0,
        "angle_increment": 0.5,
        "range_min": 0.1,
        "range_max": 4.0,
    }
    args.update(kw)
    return Scans(np.arange(t) * 200 * MS, np.ones((t, k), np.float32), **args)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- Scans


def test_scans_keep_raw_ranges_as_float32() -> None:
    """Are 0.0, inf, NaN and out-of-limit ranges kept untouched, in float32?"""
    raw = np.array([[0.0, np.inf, np.nan, 9.0, 1.25]])
    s = Scans(np.array([7]), raw, angle_min=0.0, angle_increment=0.1, range_min=0.12, range_max=3.5)
    assert s.ranges.dtype == np.float32
    assert_array_equal(s.ranges, raw.astype(np.float32))
    assert s.stamps.dtype == np.int64


def test_scans_angles_follow_angle_min_and_increment() -> None:
    """Are the beam angles angle_min + k * increment for k < K, with angle_max the last?"""
    s = make_scans(k=7, angle_min=0.3, angle_increment=-0.25)
    expected = [0.3 - 0.25 * k for k in range(7)]
    assert_allclose(s.angles, expected, rtol=0, atol=1e-15)
    assert s.angle_max == pytest.approx(expected[-1], abs=1e-15)
    assert (len(s), s.n_beams) == (3, 7)


def test_scans_are_read_only_copies() -> None:
    """Are the scan arrays read-only copies, unaffected by later changes to the input?"""
    ranges = np.ones((2, 3), np.float32)
    s = Scans(
        np.array([0, 1]), ranges, angle_min=0.0, angle_increment=0.1, range_min=0.0, range_max=2.0
    )
    ranges[0, 0] = 5.0
    assert s.ranges[0, 0] == 1.0
    with pytest.raises(ValueError, match="read-only"):
        s.ranges[0, 0] = 2.0
    with pytest.raises(ValueError, match="read-only"):
        s.stamps[0] = 3


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"angle_increment": 0.0}, "angle_increment"),
        ({"angle_min": np.nan}, "angle_min"),
        ({"range_min": -0.1}, "range_min"),
        ({"range_min": 2.0, "range_max": 1.0}, "range_max must exceed"),
        ({"range_max": np.inf}, "range_max"),
        ({"scan_time": -1.0}, "scan_time"),
        ({"frame_id": 3}, "frame_id"),
        ({"intensities": np.ones((3, 4))}, "intensities"),
    ],
)
def test_scans_refuse_bad_geometry(kw: dict[str, object], match: str) -> None:
    """Is an InputError naming the field raised for each bad scan parameter?"""
    with pytest.raises(InputError, match=match):
        make_scans(**kw)


def test_scans_refuse_float_or_unsorted_stamps() -> None:
    """Are stamps in float seconds, decreasing stamps and a (T, K) mismatch refused?"""
    ranges = np.ones((2, 3))
    geo = {"angle_min": 0.0, "angle_increment": 0.1, "range_min": 0.0, "range_max": 1.0}
    with pytest.raises(InputError, match="integer nanoseconds"):
        Scans(np.array([0.0, 0.2]), ranges, **geo)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"non-decreasing.*stamps\[1\]"):
        Scans(np.array([5, 4]), ranges, **geo)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"shape \(3, K\)"):
        Scans(np.array([1, 2, 3]), ranges, **geo)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="at least one scan"):
        Scans(np.zeros(0, np.int64), np.ones((0, 3)), **geo)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- series


def test_pose_series_wraps_theta_and_checks_shapes() -> None:
    """Is theta wrapped to [-pi, pi), and are wrong shapes and NaN refused?"""
    s = PoseSeries(np.array([0, 1]), np.array([[0, 0, np.pi], [1, 1, 7.0]]))
    assert_allclose(s.poses[:, 2], [-np.pi, 7.0 - 2 * np.pi], atol=1e-15)
    assert (s.frame_id, s.child_frame_id, s.twists) == ("odom", "base_footprint", None)
    with pytest.raises(InputError, match=r"poses must have shape \(2, 3\)"):
        PoseSeries(np.array([0, 1]), np.zeros((3, 3)))
    with pytest.raises(InputError, match="twists"):
        PoseSeries(np.array([0, 1]), np.zeros((2, 3)), np.zeros((2, 2)))
    with pytest.raises(InputError, match="finite"):
        PoseSeries(np.array([0, 1]), np.full((2, 3), np.nan))
    with pytest.raises(InputError, match="at least one pose"):
        PoseSeries(np.zeros(0, np.int64), np.zeros((0, 3)))


def test_twist_series_may_be_empty() -> None:
    """Is an empty TwistSeries allowed (no command), and a mismatched one refused?"""
    empty = TwistSeries(np.zeros(0, np.int64), np.zeros((0, 3)))
    assert len(empty) == 0
    assert empty.twists.shape == (0, 3)
    assert_array_equal(twists_at(empty, [0, 5]), np.zeros((2, 3)))
    with pytest.raises(InputError, match=r"\(2, 3\)"):
        TwistSeries(np.array([0, 1]), np.zeros((1, 3)))


def test_recording_checks_types_and_laser_pose() -> None:
    """Does Recording refuse a wrong field type or laser pose, and copy topics into a dict?"""
    scans = make_scans()
    topics = {"/scan": 3}
    rec = Recording(scans, laser_pose=[0.1, 0.0, 3 * np.pi / 2], topics=topics)
    topics["/odom"] = 1
    assert rec.topics == {"/scan": 3}
    assert rec.laser_pose[2] == pytest.approx(-np.pi / 2)
    with pytest.raises(InputError, match="scans must be a Scans"):
        Recording(np.zeros(3))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="odom must be a PoseSeries"):
        Recording(scans, odom=TwistSeries(np.array([0]), np.zeros((1, 3))))  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"laser_pose must have shape \(3,\)"):
        Recording(scans, laser_pose=[0.0, 0.0])


# --------------------------------------------------------------------------- interpolation


def interpolate_loop(stamps: np.ndarray, poses: np.ndarray, t: int) -> np.ndarray:
    """Slow oracle: scan for the bracketing pair and blend (theta along the short arc)."""
    if t <= stamps[0]:
        return poses[0]
    if t >= stamps[-1]:
        return poses[-1]
    for i in range(len(stamps) - 1):
        if stamps[i] <= t < stamps[i + 1]:
            f = (t - stamps[i]) / (stamps[i + 1] - stamps[i])
            d = (poses[i + 1, 2] - poses[i, 2] + np.pi) % (2 * np.pi) - np.pi
            th = (poses[i, 2] + f * d + np.pi) % (2 * np.pi) - np.pi
            return np.array([*(poses[i, :2] + f * (poses[i + 1, :2] - poses[i, :2])), th])
    raise AssertionError("unreachable")


def test_interpolate_poses_matches_a_slow_loop(rng: np.random.Generator) -> None:
    """Does interpolation agree with a per-query loop on random series, inside and outside?"""
    stamps = np.cumsum(rng.integers(1, 50 * MS, size=40))
    poses = np.column_stack([rng.normal(size=(40, 2)), rng.uniform(-np.pi, np.pi, 40)])
    series = PoseSeries(stamps, poses)
    query = rng.integers(stamps[0] - S, stamps[-1] + S, size=300)
    got = interpolate_poses(series, query)
    want = np.array([interpolate_loop(series.stamps, series.poses, int(t)) for t in query])
    assert_allclose(got[:, :2], want[:, :2], rtol=0, atol=1e-12)
    assert_allclose(angle_diff(got[:, 2], want[:, 2]), 0.0, atol=1e-12)


def test_interpolate_poses_hits_samples_and_takes_the_short_arc() -> None:
    """Are samples reproduced, ends clamped, and theta blended across +-pi the short way?"""
    series = PoseSeries(np.array([0, 10, 20]), np.array([[0, 0, 3.0], [1, 0, -3.0], [1, 2, 0.0]]))
    assert_allclose(interpolate_poses(series, series.stamps), series.poses, atol=1e-15)
    mid = interpolate_poses(series, [5])[0]
    assert abs(abs(mid[2]) - np.pi) < 1e-12  # not 0, which the long way round would give
    assert_allclose(interpolate_poses(series, [-100, 999]), series.poses[[0, 2]], atol=0)
    one = PoseSeries(np.array([3]), np.array([[1.0, 2.0, 0.5]]))
    assert_allclose(interpolate_poses(one, [0, 3, 9]), np.repeat(one.poses, 3, axis=0))


def test_interpolate_poses_with_duplicate_stamps_uses_the_later_pose() -> None:
    """Is a duplicated stamp resolved to the later pose, without division by zero?"""
    series = PoseSeries(
        np.array([0, 10, 10, 20]), np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    )
    assert_allclose(interpolate_poses(series, [10, 15])[:, 0], [2.0, 2.5], atol=1e-15)


def test_interpolate_poses_refuses_float_stamps() -> None:
    """Is a float query (seconds by mistake) refused?"""
    series = PoseSeries(np.array([0]), np.zeros((1, 3)))
    with pytest.raises(InputError, match="integer nanoseconds"):
        interpolate_poses(series, np.array([0.5]))
    with pytest.raises(InputError, match="series must be a PoseSeries"):
        interpolate_poses(TwistSeries(np.array([0]), np.zeros((1, 3))), [0])  # type: ignore[arg-type]


# --------------------------------------------------------------------------- commands


def twists_loop(stamps: np.ndarray, twists: np.ndarray, t: int, timeout_ns: float) -> np.ndarray:
    """Slow oracle: the last command at or before t, zero when none or too old."""
    best = None
    for k in range(len(stamps)):
        if stamps[k] <= t:
            best = k
    if best is None or t - stamps[best] > timeout_ns:
        return np.zeros(3)
    return twists[best]


@pytest.mark.parametrize("timeout", [CMD_TIMEOUT, 0.05, None])
def test_twists_at_matches_a_slow_loop(rng: np.random.Generator, timeout: float | None) -> None:
    """Does the zero-order hold with timeout agree with a loop, for several timeouts?"""
    stamps = np.sort(rng.integers(0, 10 * S, size=30))
    twists = rng.normal(size=(30, 3))
    series = TwistSeries(stamps, twists)
    query = rng.integers(-S, 11 * S, size=400)
    limit = np.inf if timeout is None else timeout * 1e9
    want = np.array([twists_loop(stamps, twists, int(t), limit) for t in query])
    assert_array_equal(twists_at(series, query, timeout), want)
    assert align_twists is twists_at


def test_twists_at_stops_after_half_a_second() -> None:
    """Does a command lapse just after 0.5 s, as on a TurtleBot3, but not before?"""
    series = TwistSeries(np.array([S]), np.array([[0.2, 0.0, 0.5]]))
    got = twists_at(series, [S - 1, S, S + 500 * MS, S + 500 * MS + 1])
    assert_array_equal(got[:, 0], [0.0, 0.2, 0.2, 0.0])
    with pytest.raises(InputError, match="timeout"):
        twists_at(series, [0], timeout=-1.0)


# --------------------------------------------------------------------------- odometry twists


def arc(p0: np.ndarray, v: float, w: float, t: float) -> np.ndarray:
    """Analytic unicycle pose after moving with constant (v, w) for t seconds."""
    th = p0[2] + w * t
    if abs(w) < 1e-12:
        return np.array([p0[0] + v * t * np.cos(p0[2]), p0[1] + v * t * np.sin(p0[2]), th])
    return np.array(
        [
            p0[0] + v / w * (np.sin(th) - np.sin(p0[2])),
            p0[1] - v / w * (np.cos(th) - np.cos(p0[2])),
            th,
        ]
    )


def test_odometry_twists_recover_constant_arcs(rng: np.random.Generator) -> None:
    """Are piecewise-constant (v, omega) recovered from poses on analytic arcs, with v_y = 0?"""
    dts = rng.integers(20 * MS, 200 * MS, size=25)
    vw = np.column_stack([rng.uniform(-0.3, 0.3, 25), rng.uniform(-2.0, 2.0, 25)])
    vw[3, 1] = 0.0  # a straight segment
    poses = [np.array([0.5, -1.0, 3.0])]
    for (v, w), dt in zip(vw, dts, strict=True):
        poses.append(arc(poses[-1], v, w, dt * 1e-9))
    stamps = np.concatenate([[10 * S], 10 * S + np.cumsum(dts)])
    got = odometry_twists(PoseSeries(stamps, np.array(poses)), se2_exp, se2_compose)
    assert_array_equal(got.stamps, stamps[:-1])
    assert_allclose(got.twists[:, 0], vw[:, 0], rtol=0, atol=1e-9)
    assert_allclose(got.twists[:, 1], 0.0, atol=1e-9)
    assert_allclose(got.twists[:, 2], vw[:, 1], rtol=0, atol=1e-9)


def test_odometry_twists_drop_zero_length_intervals() -> None:
    """Are intervals between equal stamps dropped, and a single pose giving no twist?"""
    poses = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0, 0], [0.3, 0, 0]])
    got = odometry_twists(PoseSeries(np.array([0, S, S, 2 * S]), poses), se2_exp, se2_compose)
    assert_array_equal(got.stamps, [0, S])
    assert_allclose(got.twists[:, 0], [0.1, 0.2], atol=1e-12)
    one = PoseSeries(np.array([0]), np.zeros((1, 3)))
    assert len(odometry_twists(one, se2_exp, se2_compose)) == 0
