"""Read a bag into a :class:`labkit.io.recording.Recording` (see :mod:`labkit.io.bags`)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labkit._checks import FloatArray
from labkit.errors import (
    BagReadError,
    InputError,
    ScanFormatError,
    TopicNotFoundError,
)
from labkit.geometry import wrap_angle
from labkit.io.bags.sources import _bag_path, _open_source, _Source
from labkit.io.bags.topics import (
    _CLOCK_MISMATCH_NS,
    _CMD_TYPES,
    _GT_TYPES,
    _NS,
    _ODOM_TYPES,
    _SCAN_TYPES,
    _TF_TYPE,
    CMD_TOPIC,
    GROUND_TRUTH_TOPIC,
    ODOM_TOPIC,
    SCAN_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    Clock,
)
from labkit.io.recording import PoseSeries, Recording, Scans, TwistSeries


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * _NS + int(header.stamp.nanosec)


def _yaw(q: Any) -> float:
    """Yaw [rad] of a quaternion (the z-y-x Euler angle)."""
    return float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))


def _frame(name: str) -> str:
    return name.lstrip("/")


@dataclass
class _ScanAcc:
    """Laser scans of one topic, checked message by message."""

    where: str
    header: list[int] = field(default_factory=list)
    bag: list[int] = field(default_factory=list)
    ranges: list[NDArray[np.float32]] = field(default_factory=list)
    intensities: list[NDArray[np.float32]] = field(default_factory=list)
    first: Any = None

    def add(self, msg: Any, bag_ns: int) -> None:
        k = len(msg.ranges)
        where = f"{self.where} message {len(self.header)}"
        _check_scan_geometry(msg, k, where)
        if self.first is None:
            self.first = msg
        elif k != len(self.first.ranges) or not _same_geometry(msg, self.first):
            msg_ = (
                f"{where}: {k} beams from {msg.angle_min:.6f} rad in steps of "
                f"{msg.angle_increment:.6f}, but message 0 has {len(self.first.ranges)} from "
                f"{self.first.angle_min:.6f} in steps of {self.first.angle_increment:.6f}"
            )
            raise ScanFormatError(msg_)
        self.header.append(_stamp(msg.header))
        self.bag.append(bag_ns)
        self.ranges.append(np.asarray(msg.ranges, dtype=np.float32))
        self.intensities.append(np.asarray(msg.intensities, dtype=np.float32))

    def build(self, clock: Clock) -> Scans:
        stamps = np.asarray(self.header if clock == "header" else self.bag, dtype=np.int64)
        order = np.argsort(stamps, kind="stable")
        ranges = np.stack(self.ranges)[order]
        k = ranges.shape[1]
        inten = None
        if all(len(i) == k for i in self.intensities):
            inten = np.stack(self.intensities)[order]
        m = self.first
        with _as_bag_error(self.where):
            return Scans(
                stamps[order], ranges, angle_min=float(m.angle_min),
                angle_increment=float(m.angle_increment), range_min=float(m.range_min),
                range_max=float(m.range_max), frame_id=_frame(m.header.frame_id),
                intensities=inten, scan_time=max(float(m.scan_time), 0.0),
                time_increment=float(m.time_increment),
            )


def _check_scan_geometry(msg: Any, k: int, where: str) -> None:
    """Refuse a LaserScan whose ranges grossly disagree with its angle limits."""
    inc, amin, amax = float(msg.angle_increment), float(msg.angle_min), float(msg.angle_max)
    if k == 0 or not np.isfinite([inc, amin, amax]).all() or inc == 0.0:
        msg_ = f"{where}: {k} ranges with angle_increment {inc!r} (need K >= 1, finite, non-zero)"
        raise ScanFormatError(msg_)
    implied = (amax - amin) / inc + 1.0
    if abs(implied - k) > max(2.0, 0.01 * k):
        msg_ = (
            f"{where}: {k} ranges, but angle_min {amin:.6f} to angle_max {amax:.6f} "
            f"in steps of {inc:.6f} rad implies {implied:.1f} beams"
        )
        raise ScanFormatError(msg_)


def _same_geometry(a: Any, b: Any) -> bool:
    return bool(
        abs(a.angle_min - b.angle_min) <= 1e-6
        and abs(a.angle_increment - b.angle_increment) <= 1e-9
        and a.range_min == b.range_min
        and a.range_max == b.range_max
    )


@contextmanager
def _as_bag_error(where: str) -> Iterator[None]:
    """Turn a validation error of bag contents into BagReadError naming the topic."""
    try:
        yield
    except ScanFormatError:
        raise
    except InputError as err:
        msg = f"{where}: {err}"
        raise BagReadError(msg) from err


@dataclass
class _PoseAcc:
    """Poses (and twists) of odometry or ground-truth messages."""

    where: str
    header: list[int] = field(default_factory=list)
    bag: list[int] = field(default_factory=list)
    rows: list[tuple[float, ...]] = field(default_factory=list)
    frame_id: str = ""
    child: str = ""

    def add(self, msg: Any, msgtype: str, bag_ns: int) -> None:
        pose = msg.pose if msgtype.endswith("PoseStamped") else msg.pose.pose
        twist = (0.0, 0.0, 0.0)
        if msgtype == "nav_msgs/msg/Odometry":
            t = msg.twist.twist
            twist = (float(t.linear.x), float(t.linear.y), float(t.angular.z))
            self.child = self.child or _frame(msg.child_frame_id)
        self.frame_id = self.frame_id or _frame(msg.header.frame_id)
        p = pose.position
        self.rows.append((float(p.x), float(p.y), _yaw(pose.orientation), *twist))
        self.header.append(_stamp(msg.header))
        self.bag.append(bag_ns)

    def build(self, clock: Clock, child: str, with_twists: bool) -> PoseSeries:
        stamps = np.asarray(self.header if clock == "header" else self.bag, dtype=np.int64)
        order = np.argsort(stamps, kind="stable")
        rows = np.asarray(self.rows, dtype=np.float64)[order]
        twists: FloatArray | None = rows[:, 3:]
        moving = bool(np.ptp(rows[:, :3], axis=0).max() > 0)
        if not with_twists or (moving and not np.any(rows[:, 3:])):
            twists = None
        with _as_bag_error(self.where):
            return PoseSeries(stamps[order], rows[:, :3], twists,
                              frame_id=self.frame_id, child_frame_id=self.child or child)


@dataclass
class _CmdAcc:
    """Velocity commands (Twist or TwistStamped)."""

    where: str
    stamps: list[int] = field(default_factory=list)
    headerless: list[bool] = field(default_factory=list)
    bag: list[int] = field(default_factory=list)
    rows: list[tuple[float, float, float]] = field(default_factory=list)

    def add(self, msg: Any, msgtype: str, bag_ns: int) -> None:
        stamped = msgtype.endswith("TwistStamped")
        t = msg.twist if stamped else msg
        self.rows.append((float(t.linear.x), float(t.linear.y), float(t.angular.z)))
        self.stamps.append(_stamp(msg.header) if stamped else bag_ns)
        self.headerless.append(not stamped)
        self.bag.append(bag_ns)

    def build(self, clock: Clock, offset_ns: int) -> TwistSeries:
        if clock == "bag":
            stamps = np.asarray(self.bag, dtype=np.int64)
        else:
            stamps = np.asarray(self.stamps, dtype=np.int64) + offset_ns * np.asarray(
                self.headerless, dtype=np.int64)
        order = np.argsort(stamps, kind="stable")
        with _as_bag_error(self.where):
            return TwistSeries(stamps[order], np.asarray(self.rows, dtype=np.float64)[order])


@dataclass
class _TfAcc:
    """Edges child -> (parent, 4x4 transform) of the tf tree."""

    static: dict[str, tuple[str, FloatArray]] = field(default_factory=dict)
    dynamic: dict[str, tuple[str, FloatArray]] = field(default_factory=dict)

    def add(self, msg: Any, is_static: bool) -> None:
        for tr in msg.transforms:
            edge = (_frame(tr.header.frame_id), _transform_matrix(tr.transform))
            child = _frame(tr.child_frame_id)
            if is_static:
                self.static[child] = edge  # a later /tf_static message wins
            else:
                self.dynamic.setdefault(child, edge)

    def parents(self) -> dict[str, tuple[str, FloatArray]]:
        return {**self.dynamic, **self.static}


def _transform_matrix(t: Any) -> FloatArray:
    """4x4 homogeneous matrix of a geometry_msgs/Transform."""
    q = np.array([t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z], dtype=np.float64)
    w, x, y, z = q / (np.linalg.norm(q) or 1.0)
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
    return m


Parents = dict[str, tuple[str, FloatArray]]


def _chain_to_root(frame: str, parents: Parents) -> tuple[str, FloatArray]:
    """Root frame of ``frame`` and the transform root <- frame."""
    m = np.eye(4)
    seen = {frame}
    while frame in parents:
        parent, t = parents[frame]
        m = t @ m
        if parent in seen:
            break  # a cycle in a broken tf tree: stop rather than loop
        seen.add(parent)
        frame = parent
    return frame, m


def _laser_pose(tf: _TfAcc, base: str, laser: str, path: Path) -> FloatArray:
    """Pose ``[x, y, yaw]`` of the laser frame in the base frame, from the tf tree."""
    if base == laser:
        return np.zeros(3)
    parents = tf.parents()
    root_b, t_b = _chain_to_root(base, parents)
    root_l, t_l = _chain_to_root(laser, parents)
    if root_b != root_l:
        frames = sorted(set(parents) | {p for p, _ in parents.values()})
        msg = (
            f"{path}: no chain of /tf_static or /tf transforms from base frame {base!r} "
            f"to laser frame {laser!r} (frames: {frames}); pass laser_pose= to read_bag"
        )
        raise BagReadError(msg)
    t = np.linalg.solve(t_b, t_l)
    if t[2, 2] < 0:
        msg = f"{path}: laser frame {laser!r} is mounted upside down in {base!r}; not supported"
        raise BagReadError(msg)
    return np.array([t[0, 3], t[1, 3], float(wrap_angle(np.arctan2(t[1, 0], t[0, 0])))])


def _check_type(topic: str, msgtype: str, allowed: tuple[str, ...], path: Path) -> None:
    if msgtype not in allowed:
        msg = f"{path}: topic {topic} has type {msgtype}, expected one of {list(allowed)}"
        raise BagReadError(msg)


def _wanted(src: _Source, path: Path, scan_topic: str, optional: dict[str, str | None],
            strict: bool) -> dict[str, list[str]]:
    """Map each topic to read onto its roles (one topic may serve two); check types."""
    have = src.topics
    listing = ", ".join(f"{t} ({ty}, {n})" for t, (ty, n) in sorted(have.items()))
    if scan_topic not in have:
        msg = f"{path} has no topic {scan_topic!r}; it has: {listing}"
        raise TopicNotFoundError(msg)
    roles: dict[str, list[str]] = {scan_topic: ["scan"]}
    for role, topic in optional.items():
        if topic is None:
            continue
        if topic in have:
            roles.setdefault(topic, []).append(role)
        elif strict:
            msg = f"{path} has no {role} topic {topic!r}; it has: {listing}"
            raise TopicNotFoundError(msg)
    allowed = {"scan": _SCAN_TYPES, "odom": _ODOM_TYPES, "cmd": _CMD_TYPES, "gt": _GT_TYPES}
    for topic, topic_roles in roles.items():
        for role in topic_roles:
            for ty in have[topic][0].split("|"):
                _check_type(topic, ty, allowed[role], path)
    for topic in (TF_TOPIC, TF_STATIC_TOPIC):
        if topic in have and have[topic][0] == _TF_TYPE:
            roles.setdefault(topic, []).append(topic)
    return roles


@dataclass
class _Collected:
    scan: _ScanAcc
    odom: _PoseAcc
    cmd: _CmdAcc
    gt: _PoseAcc
    tf: _TfAcc = field(default_factory=_TfAcc)


def _collect(src: _Source, roles: dict[str, list[str]], path: Path, progress: bool) -> _Collected:
    """Read every wanted message once, dispatching it to its roles."""
    from tqdm import tqdm

    name = {r: t for t, rs in roles.items() for r in rs}
    acc = _Collected(*(_ScanAcc(f"{path}: {name['scan']}"),
                       _PoseAcc(f"{path}: {name.get('odom')}"),
                       _CmdAcc(f"{path}: {name.get('cmd')}"),
                       _PoseAcc(f"{path}: {name.get('gt')}")))
    total = sum(src.topics[t][1] for t in roles)
    with tqdm(total=total, disable=not progress, unit="msg", desc=path.name) as bar:
        for topic, msgtype, bag_ns, msg in src.messages(set(roles)):
            for role in roles[topic]:
                _dispatch(acc, role, msg, msgtype, bag_ns)
            bar.update()
    if not acc.scan.header:
        msg_ = f"{path}: topic {name['scan']} has no messages"
        raise BagReadError(msg_)
    return acc


def _dispatch(acc: _Collected, role: str, msg: Any, msgtype: str, bag_ns: int) -> None:
    if role == "scan":
        acc.scan.add(msg, bag_ns)
    elif role == "odom":
        acc.odom.add(msg, msgtype, bag_ns)
    elif role == "gt":
        acc.gt.add(msg, msgtype, bag_ns)
    elif role == "cmd":
        acc.cmd.add(msg, msgtype, bag_ns)
    else:
        acc.tf.add(msg, role == TF_STATIC_TOPIC)


def _clock_offset(scan: _ScanAcc) -> int:
    """Median ``header - receive`` time on the scan topic if the clocks differ, else 0."""
    diff = np.asarray(scan.header, dtype=np.int64) - np.asarray(scan.bag, dtype=np.int64)
    med = int(np.median(diff))
    return med if abs(med) > _CLOCK_MISMATCH_NS else 0


def _base_frame(acc: _Collected, base_frame: str | None, laser: str) -> str:
    if base_frame is not None:
        return base_frame
    if acc.odom.child:
        return acc.odom.child
    frames = set(acc.tf.parents()) | {p for p, _ in acc.tf.parents().values()}
    return next((f for f in ("base_footprint", "base_link") if f in frames), laser)


def read_bag(
    path: str | Path,
    scan_topic: str = SCAN_TOPIC,
    odom_topic: str | None = ODOM_TOPIC,
    cmd_topic: str | None = CMD_TOPIC,
    ground_truth_topic: str | None = GROUND_TRUTH_TOPIC,
    *,
    base_frame: str | None = None,
    laser_pose: Any = None,
    clock: Clock = "header",
    strict: bool = False,
    progress: bool = False,
) -> Recording:
    """Read a ROS 1 or ROS 2 bag into a :class:`Recording`.

    Parameters
    ----------
    path : str or Path
        ROS 1 ``.bag`` file or ROS 2 bag folder (sqlite3 or mcap).
    scan_topic : str
        ``sensor_msgs/LaserScan`` topic; required.
    odom_topic, cmd_topic, ground_truth_topic : str or None
        Optional topics: absent ones give None in the recording (or raise with
        ``strict``); None skips the topic.
    base_frame : str or None
        Robot frame the laser pose is expressed in; None takes the odometry's
        ``child_frame_id``, else ``base_footprint`` or ``base_link`` if in tf,
        else the laser frame itself.
    laser_pose : (3,) array_like [m, m, rad] or None
        Override the laser pose found in tf (needed when tf lacks it).
    clock : {"header", "bag"}
        Stamp messages by ``header.stamp`` or by receive time (module docstring).
    strict : bool
        Raise TopicNotFoundError for absent optional topics too.
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    Recording
        ``source`` is the path, ``topics`` the message count of every topic.

    Raises
    ------
    BagReadError
        If the bag is missing, unreadable, truncated or corrupt, a topic has
        an unexpected type, or tf has no chain from base to laser frame.
    TopicNotFoundError
        If the scan topic (or, with ``strict``, another requested one) is absent.
    ScanFormatError
        If a scan's ranges do not match its angles or the beam geometry changes.
    InputError
        If ``clock`` or ``laser_pose`` is invalid.
    """
    if clock not in ("header", "bag"):
        msg = f"clock must be 'header' or 'bag', got {clock!r}"
        raise InputError(msg)
    p = _bag_path(path)
    optional = {"odom": odom_topic, "cmd": cmd_topic, "gt": ground_truth_topic}
    with _open_source(p) as src:
        roles = _wanted(src, p, scan_topic, optional, strict)
        acc = _collect(src, roles, p, progress)
        topics = {t: n for t, (_, n) in sorted(src.topics.items())}
    scans = acc.scan.build(clock)
    base = _base_frame(acc, base_frame, scans.frame_id)
    lp = _laser_pose(acc.tf, base, scans.frame_id, p) if laser_pose is None else laser_pose
    return Recording(
        scans=scans,
        odom=acc.odom.build(clock, base, with_twists=True) if acc.odom.rows else None,
        cmd=acc.cmd.build(clock, _clock_offset(acc.scan)) if acc.cmd.rows else None,
        ground_truth=acc.gt.build(clock, base, with_twists=False) if acc.gt.rows else None,
        laser_pose=lp,
        source=str(p),
        topics=topics,
    )
