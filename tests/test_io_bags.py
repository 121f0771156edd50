"""Tests of labkit.io.bags: reading and writing ROS 1 / ROS 2 bags with rosbags.

Small bags are built in ``tmp_path`` with write_bag or with rosbags' own
writers; the real recordings in ``../shared/datasets`` are read when present.
"""

from __future__ import annotations

import functools
import hashlib
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from labkit.errors import BagReadError, InputError, ScanFormatError, TopicNotFoundError
from labkit.geometry import angle_diff
from labkit.io.bags import list_topics, read_bag, write_bag
from labkit.io.bags.sources import _Ros1Walk
from labkit.io.recording import PoseSeries, Recording, Scans, TwistSeries

S = 1_000_000_000
T0 = 1_700_000_000 * S
FORMATS = [("ros1", "drive.bag"), ("sqlite3", "drive"), ("mcap", "drive")]


def make_recording(rng: np.random.Generator) -> Recording:
    """A small TurtleBot3-like recording with raw 0 / inf / NaN ranges."""
    n_scan, k = 12, 360
    stamps = T0 + np.arange(n_scan) * 200_000_000
    ranges = rng.uniform(0.12, 3.5, (n_scan, k)).astype(np.float32)
    ranges[0, :3] = [0.0, np.inf, np.nan]
    scans = Scans(stamps, ranges, angle_min=0.0, angle_increment=2 * np.pi / 360,
                  range_min=0.12, range_max=3.5, frame_id="base_scan",
                  intensities=rng.uniform(0, 200, (n_scan, k)).astype(np.float32),
                  scan_time=0.2, time_increment=0.2 / 360)
    ostamps = T0 + 3 + np.arange(40) * 66_666_667
    odom = PoseSeries(ostamps, np.column_stack([rng.normal(size=(40, 2)),
                                                rng.uniform(-np.pi, np.pi, 40)]),
                      rng.normal(size=(40, 3)), "odom", "base_footprint")
    cmd = TwistSeries(T0 + 5 + np.arange(8) * 300_000_000,
                      np.column_stack([rng.normal(size=8), np.zeros(8), rng.normal(size=8)]))
    gt = PoseSeries(stamps + 11, np.column_stack([rng.normal(size=(n_scan, 2)),
                                                  rng.uniform(-np.pi, np.pi, n_scan)]),
                    None, "map", "base_footprint")
    return Recording(scans, odom, cmd, gt, np.array([-0.032, 0.01, 0.0]), "test")


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Recording, Path]]:
    """One recording written once per format for the tests that only read it."""
    rec = make_recording(np.random.default_rng(2024))
    out = {}
    for fmt, name in FORMATS:
        folder = tmp_path_factory.mktemp(fmt)
        out[fmt] = (rec, write_bag(rec, folder / name, fmt))  # type: ignore[arg-type]
    return out


def digest(path: Path) -> list[str]:
    files = [path] if path.is_file() else sorted(path.iterdir())
    return [hashlib.sha256(f.read_bytes()).hexdigest() for f in files]


# --------------------------------------------------------------------------- round trip


@pytest.mark.parametrize("fmt", [f for f, _ in FORMATS])
def test_write_then_read_is_exact(written: dict[str, tuple[Recording, Path]], fmt: str) -> None:
    """Does a recording come back from each bag format with the same stamps, data and frames?"""
    rec, path = written[fmt]
    got = read_bag(path)
    s, g = rec.scans, got.scans
    assert_array_equal(g.stamps, s.stamps)
    assert_array_equal(g.ranges, s.ranges)  # NaN == NaN for assert_array_equal
    assert g.intensities is not None
    assert s.intensities is not None
    assert_array_equal(g.intensities, s.intensities)
    for attr in ("angle_min", "angle_increment", "range_min", "range_max", "scan_time",
                 "time_increment"):  # LaserScan stores these as float32
        assert getattr(g, attr) == pytest.approx(getattr(s, attr), rel=1e-7, abs=1e-12)
    assert (g.n_beams, g.frame_id) == (360, "base_scan")
    for a, b in ((got.odom, rec.odom), (got.ground_truth, rec.ground_truth)):
        assert a is not None
        assert b is not None
        assert_array_equal(a.stamps, b.stamps)
        assert_allclose(a.poses[:, :2], b.poses[:, :2], rtol=0, atol=1e-12)
        assert_allclose(angle_diff(a.poses[:, 2], b.poses[:, 2]), 0.0, atol=1e-12)
        assert (a.frame_id, a.child_frame_id) == (b.frame_id, b.child_frame_id)
    assert got.odom is not None
    assert rec.odom is not None
    assert got.odom.twists is not None
    assert_array_equal(got.odom.twists, rec.odom.twists)
    assert got.cmd is not None
    assert rec.cmd is not None
    assert_array_equal(got.cmd.stamps, rec.cmd.stamps)
    assert_array_equal(got.cmd.twists, rec.cmd.twists)
    assert_allclose(got.laser_pose, rec.laser_pose, rtol=0, atol=1e-12)
    assert got.topics == {"/cmd_vel": 8, "/ground_truth/pose": 12, "/odom": 40, "/scan": 12,
                          "/tf": 40, "/tf_static": 1}


@pytest.mark.parametrize("yaw", [np.pi / 2, -np.pi, 0.3])
def test_laser_yaw_survives_the_tf_chain(tmp_path: Path, yaw: float) -> None:
    """Is a yawed laser (TurtleBot 4: +90 deg, Neato: 180 deg) recovered through tf_static?"""
    scans = Scans(np.array([S]), np.ones((1, 4), np.float32), angle_min=0.0,
                  angle_increment=0.1, range_min=0.0, range_max=2.0)
    rec = Recording(scans, laser_pose=np.array([-0.032, 0.01, yaw]))
    got = read_bag(write_bag(rec, tmp_path / "yaw.bag"))
    assert_allclose(got.laser_pose[:2], [-0.032, 0.01], atol=1e-12)
    assert abs(float(angle_diff(got.laser_pose[2], yaw))) < 1e-12


@pytest.mark.parametrize(("fmt", "name"), FORMATS)
def test_write_bag_is_deterministic(written: dict[str, tuple[Recording, Path]], tmp_path: Path,
                                    fmt: str, name: str) -> None:
    """Does writing the same recording again give a byte-identical bag?"""
    rec, one = written[fmt]
    two = write_bag(rec, tmp_path / name, fmt)  # type: ignore[arg-type]
    assert digest(one) == digest(two)


def test_minimal_recording_round_trips(tmp_path: Path) -> None:
    """Does a scans-only recording come back with no odometry, commands or ground truth?"""
    scans = Scans(np.array([S, 2 * S]), np.full((2, 4), 1.5, np.float32), angle_min=-1.0,
                  angle_increment=0.5, range_min=0.1, range_max=4.0)
    got = read_bag(write_bag(Recording(scans), tmp_path / "mini", "mcap"))
    assert (got.odom, got.cmd, got.ground_truth, got.scans.intensities) == (None, None, None, None)
    assert_allclose(got.laser_pose, 0.0, atol=0)
    assert list_topics(tmp_path / "mini") == {
        "/scan": ("sensor_msgs/msg/LaserScan", 2), "/tf_static": ("tf2_msgs/msg/TFMessage", 1)}


def test_odometry_without_twists_reads_back_without(tmp_path: Path) -> None:
    """Do all-zero twists of a moving robot read back as None (not filled by the driver)?"""
    scans = Scans(np.array([0, S]), np.ones((1 * 2, 3), np.float32), angle_min=0.0,
                  angle_increment=0.1, range_min=0.0, range_max=2.0)
    odom = PoseSeries(np.array([0, S]), np.array([[0.0, 0, 0], [0.1, 0, 0.2]]))
    got = read_bag(write_bag(Recording(scans, odom), tmp_path / "o.bag"))
    assert got.odom is not None
    assert got.odom.twists is None
    still = PoseSeries(np.array([0, S]), np.zeros((2, 3)), np.zeros((2, 3)))
    got = read_bag(write_bag(Recording(scans, still), tmp_path / "still.bag"))
    assert got.odom is not None
    assert got.odom.twists is not None


def test_static_tf_is_latched_and_transient_local(
        written: dict[str, tuple[Recording, Path]]) -> None:
    """Is /tf_static latched in ROS 1 and transient-local in ROS 2, with the TurtleBot3 chain?"""
    ros1, ros2 = written["ros1"][1], written["sqlite3"][1]
    with AnyReader([ros1]) as reader:
        conn = next(c for c in reader.connections if c.topic == "/tf_static")
        assert conn.ext.latching == 1  # type: ignore[union-attr]
        _, _, raw = next(reader.messages(connections=[conn]))
        msg: Any = reader.deserialize(raw, conn.msgtype)
        chain = [(t.header.frame_id, t.child_frame_id) for t in msg.transforms]
        assert chain == [("base_footprint", "base_link"), ("base_link", "base_scan")]
    with AnyReader([ros2]) as reader:
        conn = next(c for c in reader.connections if c.topic == "/tf_static")
        qos = conn.ext.offered_qos_profiles  # type: ignore[union-attr]
        assert qos[0].durability == QosDurability.TRANSIENT_LOCAL


# --------------------------------------------------------------------------- bags from rosbags


def _scan(ts: Any, stamp: int, k: int, amax: float, frame: str = "laser") -> Any:
    t = ts.types
    header = t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=stamp // S, nanosec=stamp % S), frame_id=frame)
    return t["sensor_msgs/msg/LaserScan"](
        header=header, angle_min=0.0, angle_max=amax, angle_increment=0.1, time_increment=0.0,
        scan_time=0.0, range_min=0.1, range_max=5.0, ranges=np.ones(k, np.float32),
        intensities=np.zeros(0, np.float32))


def raw_bag(path: Path, messages: list[tuple[str, str, int, Any]]) -> Path:
    """Write (topic, msgtype, receive time, message) with rosbags' ROS 2 writer."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Writer2(path, version=9) as w:
        conns: dict[str, Any] = {}
        for topic, msgtype, stamp, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
            w.write(conns[topic], stamp, bytes(ts.serialize_cdr(msg, msgtype)))
    return path


def test_scan_with_ranges_not_matching_angles_is_refused(tmp_path: Path) -> None:
    """Is a scan whose ranges grossly disagree with angle_max refused, naming topic and index?"""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    scan = "sensor_msgs/msg/LaserScan"
    ok = [("/scan", scan, S + i, _scan(ts, S + i, 10, 0.9)) for i in range(2)]
    bad = ("/scan", "sensor_msgs/msg/LaserScan", S + 2, _scan(ts, S + 2, 10, 1.9))
    path = raw_bag(tmp_path / "bad", [*ok, bad])
    with pytest.raises(ScanFormatError, match=r"/scan message 2: 10 ranges.*implies 20\.0 beams"):
        read_bag(path)


def test_scan_with_changing_beam_count_is_refused(tmp_path: Path) -> None:
    """Is a change of beam count between scans a ScanFormatError naming the message?"""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    msgs = [("/scan", "sensor_msgs/msg/LaserScan", S, _scan(ts, S, 10, 0.9)),
            ("/scan", "sensor_msgs/msg/LaserScan", 2 * S, _scan(ts, 2 * S, 11, 1.0))]
    with pytest.raises(ScanFormatError, match="message 1: 11 beams"):
        read_bag(raw_bag(tmp_path / "b", msgs))


def test_angle_max_rounding_is_tolerated(tmp_path: Path) -> None:
    """Is an angle_max one increment short or long (driver rounding) accepted, K = len(ranges)?"""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    msgs = [("/scan", "sensor_msgs/msg/LaserScan", S, _scan(ts, S, 10, 1.0)),
            ("/scan", "sensor_msgs/msg/LaserScan", 2 * S, _scan(ts, 2 * S, 10, 1.0))]
    got = read_bag(raw_bag(tmp_path / "r", msgs))
    assert got.scans.n_beams == 10
    assert_allclose(got.scans.angles, 0.1 * np.arange(10), rtol=1e-6)


def test_headerless_commands_follow_the_header_clock(tmp_path: Path) -> None:
    """With sim-time headers (Gazebo), are Twist commands shifted onto the header clock?"""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    t = ts.types
    wall, sim = T0, 288 * S  # receive times are wall clock, headers simulation time
    msgs = [("/scan", "sensor_msgs/msg/LaserScan", wall + i * S, _scan(ts, sim + i * S, 10, 0.9))
            for i in range(3)]
    twist = t["geometry_msgs/msg/Twist"](linear=t["geometry_msgs/msg/Vector3"](x=0.2, y=0.0, z=0.0),
                                        angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.5))
    msgs.append(("/cmd_vel", "geometry_msgs/msg/Twist", wall + S + 7, twist))
    path = raw_bag(tmp_path / "gz", sorted(msgs, key=lambda m: m[2]))
    got = read_bag(path)
    assert got.cmd is not None
    assert_array_equal(got.scans.stamps, sim + np.arange(3) * S)
    assert_array_equal(got.cmd.stamps, [sim + S + 7])
    assert_allclose(got.cmd.twists, [[0.2, 0.0, 0.5]])
    by_bag = read_bag(path, clock="bag")
    assert by_bag.cmd is not None
    assert_array_equal(by_bag.scans.stamps, wall + np.arange(3) * S)
    assert_array_equal(by_bag.cmd.stamps, [wall + S + 7])


def test_stamped_commands_and_covariance_ground_truth(tmp_path: Path) -> None:
    """Are TwistStamped commands and PoseWithCovarianceStamped ground truth stamped by header?"""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    t = ts.types
    hdr = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=3, nanosec=5),
                                   frame_id="map")
    vec = t["geometry_msgs/msg/Vector3"]
    cmd = t["geometry_msgs/msg/TwistStamped"](
        header=hdr, twist=t["geometry_msgs/msg/Twist"](linear=vec(x=0.1, y=0.0, z=0.0),
                                                       angular=vec(x=0.0, y=0.0, z=-0.3)))
    yaw = 2.5
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=0.0),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(yaw / 2),
                                                      w=np.cos(yaw / 2)))
    gt = t["geometry_msgs/msg/PoseWithCovarianceStamped"](
        header=hdr, pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose,
                                                                    covariance=np.zeros(36)))
    path = raw_bag(tmp_path / "st", [
        ("/scan", "sensor_msgs/msg/LaserScan", 3 * S, _scan(ts, 3 * S, 10, 0.9)),
        ("/cmd_vel", "geometry_msgs/msg/TwistStamped", 9 * S, cmd),
        ("/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", 9 * S, gt)])
    got = read_bag(path, ground_truth_topic="/amcl_pose")
    assert got.cmd is not None
    assert got.ground_truth is not None
    assert_array_equal(got.cmd.stamps, [3 * S + 5])
    assert_allclose(got.cmd.twists, [[0.1, 0.0, -0.3]])
    assert_allclose(got.ground_truth.poses, [[1.0, 2.0, yaw]], atol=1e-12)
    assert got.ground_truth.frame_id == "map"


# --------------------------------------------------------------------------- errors


def test_missing_and_non_bag_paths_raise_bag_read_error(tmp_path: Path) -> None:
    """Is every kind of non-bag path a BagReadError naming it?"""
    (tmp_path / "text.bag").write_text("hello")
    (tmp_path / "folder").mkdir()
    (tmp_path / "notes.txt").write_text("hi")
    for p in ("absent.bag", "text.bag", "folder", "notes.txt"):
        with pytest.raises(BagReadError, match=str(tmp_path / p)):
            read_bag(tmp_path / p)
    with pytest.raises(BagReadError, match="does not exist"):
        list_topics(tmp_path / "absent")


@pytest.mark.parametrize("fmt", [f for f, _ in FORMATS])
def test_truncated_bags_raise_bag_read_error(written: dict[str, tuple[Recording, Path]],
                                             tmp_path: Path, fmt: str) -> None:
    """Is a bag cut in half a BagReadError naming it (never a rosbags traceback)?"""
    good = written[fmt][1]
    bag = tmp_path / good.name
    if good.is_dir():
        shutil.copytree(good, bag)
        target = next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap"))
    else:
        shutil.copy(good, bag)
        target = bag
    data = target.read_bytes()
    target.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagReadError, match=str(bag)):
        read_bag(bag)


def test_missing_topic_lists_what_the_bag_has(written: dict[str, tuple[Recording, Path]]) -> None:
    """Does a missing scan topic raise TopicNotFoundError listing the bag's topics?"""
    bag = written["ros1"][1]
    listing = r"no topic '/base_scan'.*/odom \(nav_msgs/msg/Odometry, 40\)"
    with pytest.raises(TopicNotFoundError, match=listing):
        read_bag(bag, scan_topic="/base_scan")
    assert read_bag(bag, cmd_topic="/teleop").cmd is None
    with pytest.raises(TopicNotFoundError, match="no cmd topic '/teleop'"):
        read_bag(bag, cmd_topic="/teleop", strict=True)
    with pytest.raises(BagReadError, match="topic /odom has type nav_msgs/msg/Odometry"):
        read_bag(bag, scan_topic="/odom")


def test_write_bag_refuses_bad_arguments(tmp_path: Path, rng: np.random.Generator) -> None:
    """Are an existing path, an unknown format, a wrong suffix and a missing folder refused?"""
    rec = make_recording(rng)
    (tmp_path / "there.bag").write_text("")
    cases = [
        (tmp_path / "there.bag", "ros1", "exists already"),
        (tmp_path / "x.bag", "ros3", "fmt must be one of"),
        (tmp_path / "x", "ros1", "ending in .bag"),
        (tmp_path / "x.bag", "mcap", "not ending in .bag"),
        (tmp_path / "no" / "x.bag", "ros1", "does not exist"),
    ]
    for path, fmt, match in cases:
        with pytest.raises(InputError, match=match):
            write_bag(rec, path, fmt)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="recording must be a Recording"):
        write_bag(rec.scans, tmp_path / "y.bag")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="clock"):
        read_bag(tmp_path / "there.bag", clock="wall")  # type: ignore[arg-type]


def test_record_walker_agrees_with_rosbags(written: dict[str, tuple[Recording, Path]]) -> None:
    """Does the fallback ROS 1 record walker read a good bag exactly as rosbags does?"""
    bag = written["ros1"][1]
    walk = _Ros1Walk(bag)
    assert walk.topics == list_topics(bag)
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/scan"]
        want = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(conns)]
    got = [m for _, _, _, m in walk.messages({"/scan"})]
    assert len(got) == len(want) == 12
    for a, b in zip(got, want, strict=True):
        assert_array_equal(a.ranges, b.ranges)
        assert a.header.stamp == b.header.stamp


def test_record_walker_refuses_a_truncated_bag(written: dict[str, tuple[Recording, Path]],
                                               tmp_path: Path) -> None:
    """Does the record walker refuse a cut bag instead of returning part of it?"""
    bag = tmp_path / "w.bag"
    bag.write_bytes(written["ros1"][1].read_bytes()[:-100])
    with pytest.raises(BagReadError, match="truncated"):
        _Ros1Walk(bag)


def test_progress_bar_does_not_change_the_result(written: dict[str, tuple[Recording, Path]],
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """Does progress=True draw a bar on stderr and read the same recording?"""
    bag = written["mcap"][1]
    quiet, loud = read_bag(bag), read_bag(bag, progress=True)
    assert_array_equal(quiet.scans.ranges, loud.scans.ranges)
    assert "msg" in capsys.readouterr().err


# --------------------------------------------------------------------------- real bags

REAL = [
    # folder, scans, beams, odom, cmd, duration [s], laser pose
    ("neato-ros1/left_side.bag", 174, 361, 260, 6, 35.0, (-0.1016, 0.0, np.pi)),
    ("turtlebot4-ros2/macfirst_floor_take_2", 357, 720, 920, 192, 46.2,
     (0.00393584, 0.0, np.pi / 2)),
    ("tb3-gazebo-ros2/rosbag2_2023_10_25-16_35_56", 114, 360, 661, 0, 23.7, (-0.032, 0.0, 0.0)),
]


@functools.cache
def read_timed(path: Path) -> tuple[Recording, float]:
    """Read a real bag once per test session, timing it."""
    start = time.perf_counter()
    rec = read_bag(path)
    return rec, time.perf_counter() - start


@pytest.fixture(params=REAL, ids=["neato", "turtlebot4", "tb3-gazebo"])
def real_bag(request: pytest.FixtureRequest, shared_datasets: Path) -> tuple[Any, ...]:
    path = shared_datasets / request.param[0]
    if not path.exists():
        pytest.skip(f"{path} not found")
    return (*read_timed(path), *request.param[1:])


@pytest.mark.real_data
def test_real_bags_read_fast_with_the_documented_counts(real_bag: tuple[Any, ...]) -> None:
    """Does each real bag read in under 10 s with the README's message and beam counts?"""
    rec, seconds, n_scan, k, n_odom, n_cmd, _, _ = real_bag
    assert seconds < 10.0
    assert (len(rec.scans), rec.scans.n_beams, len(rec.odom)) == (n_scan, k, n_odom)
    assert (0 if rec.cmd is None else len(rec.cmd)) == n_cmd
    assert rec.ground_truth is None


@pytest.mark.real_data
def test_real_bags_laser_pose_comes_from_tf(real_bag: tuple[Any, ...]) -> None:
    """Is the laser mounting (Neato yaw pi, TurtleBot 4 yaw +90 deg, TB3 x -0.032) found in tf?"""
    rec, *_, laser = real_bag
    assert_allclose(rec.laser_pose[:2], laser[:2], atol=1e-6)
    assert abs(float(angle_diff(rec.laser_pose[2], laser[2]))) < 1e-5


@pytest.mark.real_data
def test_real_bags_odometry_is_stamped_in_order(real_bag: tuple[Any, ...]) -> None:
    """Are odometry stamps strictly increasing, on the scans' clock, spanning the bag's duration?"""
    rec, *_, duration, _ = real_bag
    odom, scans = rec.odom, rec.scans
    assert np.all(np.diff(odom.stamps) > 0)
    assert abs(int(odom.stamps[0]) - int(scans.stamps[0])) < S
    assert (odom.stamps[-1] - odom.stamps[0]) / S == pytest.approx(duration, abs=1.5)
    assert odom.twists is not None


@pytest.mark.real_data
def test_real_bags_keep_raw_no_return_values(shared_datasets: Path) -> None:
    """Are no-return values kept raw: 0.0 on the Neato, inf and > range_max on the TB4?"""
    neato = read_timed(shared_datasets / REAL[0][0])[0].scans
    assert 0.15 < np.mean(neato.ranges == 0.0) < 0.35
    tb4 = read_timed(shared_datasets / REAL[1][0])[0].scans
    assert np.isinf(tb4.ranges).any()
    assert (np.isfinite(tb4.ranges) & (tb4.ranges > tb4.range_max)).any()
    gz = read_timed(shared_datasets / REAL[2][0])[0].scans
    assert gz.scan_time == 0.0
    assert gz.angle_increment == pytest.approx(0.017493, abs=1e-6)
    assert np.isinf(gz.ranges).any()


@pytest.mark.real_data
def test_odd_ros1_bag_is_read_or_refused_cleanly(shared_datasets: Path) -> None:
    """Is the bag with a nonstandard index, on which rosbags asserts, read by the record walker?"""
    path = shared_datasets / "odd-bags" / "laser_scan_matcher_demo.bag"
    if not path.exists():
        pytest.skip(f"{path} not found")
    rec = read_bag(path)
    assert rec.scans.n_beams == 681
    assert np.rad2deg(rec.scans.angle_min) == pytest.approx(-119.5, abs=0.1)
    assert rec.topics == {"/scan": 360}
    assert np.all(np.diff(rec.scans.stamps) > 0)
    assert rec.odom is None


@pytest.mark.real_data
def test_written_ros1_definitions_match_a_real_bag(
        shared_datasets: Path, written: dict[str, tuple[Recording, Path]]) -> None:
    """Do the md5 sums of what write_bag writes equal those in a real ROS 1 bag?"""
    ours = written["ros1"][1]
    sums = {}
    for bag in (shared_datasets / "neato-ros1/left_side.bag", ours):
        with AnyReader([bag]) as reader:
            sums[bag] = {c.topic: c.digest for c in reader.connections
                         if c.topic in ("/scan", "/odom", "/tf", "/cmd_vel")}
    assert sums[ours] == sums[shared_datasets / "neato-ros1/left_side.bag"]


def test_ros1_writer_alone_cannot_be_confused_with_ros2(tmp_path: Path) -> None:
    """Do rosbags' own writers produce bags read_bag reads (ROS 1 writer used directly)?"""
    ts = get_typestore(Stores.ROS1_NOETIC)
    t = ts.types
    path = tmp_path / "direct.bag"
    with Writer1(path) as w:
        conn = w.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        header = t["std_msgs/msg/Header"](
            seq=0, stamp=t["builtin_interfaces/msg/Time"](sec=4, nanosec=2), frame_id="laser")
        msg = t["sensor_msgs/msg/LaserScan"](
            header=header, angle_min=-1.0, angle_max=1.0, angle_increment=0.5,
            time_increment=0.0, scan_time=0.1, range_min=0.0, range_max=3.0,
            ranges=np.array([1, 2, 0, np.inf, 3], np.float32), intensities=np.zeros(0, np.float32))
        w.write(conn, 4 * S + 9, bytes(ts.serialize_ros1(msg, "sensor_msgs/msg/LaserScan")))
    got = read_bag(path)
    assert_array_equal(got.scans.stamps, [4 * S + 2])
    assert_array_equal(got.scans.ranges, [[1, 2, 0, np.inf, 3]])
    assert_allclose(got.laser_pose, 0.0)
