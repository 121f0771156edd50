"""Read and write ROS 1 bags and ROS 2 bags (sqlite3, mcap) without ROS.

This is the only module of labkit that imports :mod:`rosbags`. It turns a
bag into a :class:`labkit.io.recording.Recording` and back.

What is read
------------
``/scan``
    ``sensor_msgs/LaserScan``. ``K = len(ranges)`` and the beam angles are
    ``angle_min + k * angle_increment``; ``angle_max`` is only checked for
    gross disagreement (more than ``max(2, K / 100)`` beams), since drivers
    round it differently (Gazebo's ``0.017493`` rad increment is not
    ``2 pi / 360``). Ranges stay raw ``float32``. Every scan of a topic must
    have the same beam count and geometry (:class:`ScanFormatError` naming
    topic and message index otherwise).
``/odom``
    ``nav_msgs/Odometry``: pose -> ``[x, y, yaw]``, twist ->
    ``[linear.x, linear.y, angular.z]``. If every twist in the bag is exactly
    zero while the robot moves, the driver does not fill them and ``twists``
    is None (use :func:`labkit.io.recording.odometry_twists`).
``/cmd_vel``
    ``geometry_msgs/Twist`` (stamped with the bag's receive time) or
    ``TwistStamped``.
ground truth
    ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped`` or
    ``nav_msgs/Odometry``.
``/tf``, ``/tf_static``
    The laser's pose in the base frame is the chain of transforms from the
    base frame to the scan's ``frame_id`` (``base_footprint -> base_link ->
    base_scan`` on a TurtleBot3), composed in 3-D and projected to
    ``[x, y, yaw]``. Static transforms win; a transform found only on
    ``/tf`` (a ROS 1 ``static_transform_publisher``, as on the Neato) is
    taken from its first message.

Time
----
Stamps are integer nanoseconds. With ``clock="header"`` (default) every
stamped message keeps its ``header.stamp``, the time of measurement, and
series are sorted by it. A headerless ``Twist`` gets its receive time; when
the header clock and the bag clock differ by more than a second (a Gazebo
bag stamps headers with simulation time), the median offset between the two
clocks on the scan topic is added, so that commands land on the header
clock. ``clock="bag"`` uses receive times for everything.

Errors
------
Every failure to read becomes a :class:`labkit.errors.BagReadError` that names
the file: a missing path, a file that is not a bag, a truncated or corrupt
bag, and anything rosbags raises (including bare ``AssertionError``). A
ROS 1 bag whose index rosbags cannot parse (rosbags 0.11.9 asserts on some
nonstandard index records) is read again by a plain record walker, which
refuses any record that does not fit. A missing scan topic raises
:class:`labkit.errors.TopicNotFoundError` listing the topics the bag has.

Writing
-------
:func:`write_bag` writes what a TurtleBot3 Burger records: ``/scan``,
``/odom``, ``/cmd_vel``, ``/tf`` (``odom -> base_footprint``), ``/tf_static``
(``base_footprint -> base_link -> base_scan``, latched in ROS 1, transient
local in ROS 2) and the ground truth as ``PoseStamped`` in ``map``. Messages
are written in a fixed order (time, then topic), so the same recording gives
the same bytes.
"""

from __future__ import annotations

import shutil
import struct
from collections.abc import Collection, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype

from labkit._checks import FloatArray
from labkit.errors import (
    BagReadError,
    BagWriteError,
    InputError,
    LabkitError,
    ScanFormatError,
    TopicNotFoundError,
)
from labkit.geometry import wrap_angle
from labkit.io.recording import PoseSeries, Recording, Scans, TwistSeries

__all__ = [
    "BAG_FORMATS",
    "CMD_TOPIC",
    "GROUND_TRUTH_TOPIC",
    "ODOM_TOPIC",
    "SCAN_TOPIC",
    "list_topics",
    "read_bag",
    "write_bag",
]

SCAN_TOPIC = "/scan"
ODOM_TOPIC = "/odom"
CMD_TOPIC = "/cmd_vel"
GROUND_TRUTH_TOPIC = "/ground_truth/pose"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
BAG_FORMATS = ("ros1", "sqlite3", "mcap")

_SCAN_TYPES = ("sensor_msgs/msg/LaserScan",)
_ODOM_TYPES = ("nav_msgs/msg/Odometry",)
_CMD_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
_GT_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
)
_TF_TYPE = "tf2_msgs/msg/TFMessage"
_TF_MSGDEF = "geometry_msgs/TransformStamped[] transforms\n"
_CLOCK_MISMATCH_NS = 1_000_000_000
_NS = 1_000_000_000

Clock = Literal["header", "bag"]
Message = tuple[str, str, int, Any]  # topic, msgtype, receive time [ns], message


# --------------------------------------------------------------------------- sources


class _Source(Protocol):
    """What read_bag needs from an open bag."""

    topics: dict[str, tuple[str, int]]

    def messages(self, topics: Collection[str]) -> Iterator[Message]:
        """Yield messages of the given topics in receive-time order."""
        ...


class _AnySource:
    """A bag opened with rosbags' AnyReader."""

    def __init__(self, reader: AnyReader) -> None:
        self.reader = reader
        types: dict[str, set[str]] = {}
        for conn in reader.connections:
            types.setdefault(conn.topic, set()).add(conn.msgtype)
        self.topics = {
            name: ("|".join(sorted(types.get(name, {"?"}))), info.msgcount)
            for name, info in reader.topics.items()
        }

    def messages(self, topics: Collection[str]) -> Iterator[Message]:
        conns = [c for c in self.reader.connections if c.topic in topics]
        if not conns:  # an empty filter would mean "all topics" to rosbags
            return
        # A ROS 2 bag may embed definitions for some types only; rosbags then
        # ignores the default typestore, so standard types fall back to Humble's.
        known = self.reader.typestore.fielddefs
        humble = get_typestore(Stores.ROS2_HUMBLE)
        for conn, stamp, raw in self.reader.messages(connections=conns):
            if self.reader.is2 and conn.msgtype not in known:
                msg = humble.deserialize_cdr(raw, conn.msgtype)
            else:
                msg = self.reader.deserialize(raw, conn.msgtype)
            yield conn.topic, conn.msgtype, stamp, msg


def _u32(buf: bytes, pos: int) -> int:
    return int(struct.unpack_from("<I", buf, pos)[0])


@dataclass
class _Ros1Walk:
    """A plain sequential reader of ROS 1 bag v2.0 records (rosbags fallback).

    It walks the file record by record (and into chunks), collects
    connections and messages, and ignores the index. Index-data records
    (op 4, version 1) are skipped by their entry count (12 bytes each),
    which is what some writers got right when they got the data length
    wrong. Any record that does not fit in the file is an error.
    """

    path: Path
    connections: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    records: list[tuple[int, int, bytes]] = field(default_factory=list)

    def __post_init__(self) -> None:
        data = self.path.read_bytes()
        if not data.startswith(b"#ROSBAG V2.0\n"):
            msg = f"{self.path} is not a ROS 1 bag v2.0 (bad magic {data[:13]!r})"
            raise BagReadError(msg)
        self._walk(data, 13, len(data))
        self.records.sort(key=lambda r: r[1])
        typestore = get_typestore(Stores.EMPTY)
        for _topic, msgtype, msgdef in self.connections.values():
            # Bags from before ROS 1.0 define Header as roslib/Header; "Header" means std_msgs'.
            msgdef = msgdef.replace("MSG: roslib/Header", "MSG: std_msgs/Header")
            typestore.register(get_types_from_msg(msgdef, msgtype))
        self.typestore = typestore
        counts: dict[int, int] = {}
        for conn, _, _ in self.records:
            counts[conn] = counts.get(conn, 0) + 1
        self.topics: dict[str, tuple[str, int]] = {}
        for cid, (topic, msgtype, _) in self.connections.items():
            old = self.topics.get(topic, (msgtype, 0))
            self.topics[topic] = (msgtype, old[1] + counts.get(cid, 0))

    def _record(self, buf: bytes, pos: int, end: int) -> tuple[dict[str, bytes], int, int]:
        """Parse the record header at ``pos``: fields, data start, data length."""
        if pos + 4 > end or pos + 8 + _u32(buf, pos) > end:
            msg = f"{self.path} is truncated: record at byte {pos} runs past the end ({end})"
            raise BagReadError(msg)
        hend = pos + 4 + _u32(buf, pos)
        return self._fields(buf, pos + 4, hend), hend + 4, _u32(buf, hend)

    def _fields(self, buf: bytes, pos: int, end: int) -> dict[str, bytes]:
        """Parse ``len name=value`` fields between ``pos`` and ``end``."""
        fields: dict[str, bytes] = {}
        while pos < end:
            flen = _u32(buf, pos) if pos + 4 <= end else end
            name, sep, value = buf[pos + 4 : pos + 4 + flen].partition(b"=")
            if not sep or pos + 4 + flen > end:
                msg = f"{self.path} is corrupt: bad record header field at byte {pos}"
                raise BagReadError(msg)
            fields[name.decode("ascii", "replace")] = value
            pos += 4 + flen
        return fields

    def _walk(self, buf: bytes, pos: int, end: int) -> None:
        while pos < end:
            fields, start, size = self._record(buf, pos, end)
            op = fields.get("op", b"\xff")[0]
            if op == 0x04 and _u32(fields.get("ver", b"\0\0\0\0"), 0) == 1:
                size = 12 * _u32(fields["count"], 0)
            if start + size > end:
                msg = f"{self.path} is truncated: record at byte {pos} needs {size} bytes"
                raise BagReadError(msg)
            self._handle(op, fields, buf[start : start + size])
            pos = start + size

    def _handle(self, op: int, fields: dict[str, bytes], data: bytes) -> None:
        if op == 0x05:
            inner = _decompress(fields.get("compression", b"none").decode(), data, self.path)
            self._walk(inner, 0, len(inner))
        elif op == 0x07:
            info = self._fields(data, 0, len(data))
            msgtype = normalize_msgtype(info["type"].decode())
            self.connections[_u32(fields["conn"], 0)] = (
                fields["topic"].decode(), msgtype, info["message_definition"].decode())
        elif op == 0x02:
            sec, nsec = struct.unpack_from("<II", fields["time"], 0)
            self.records.append((_u32(fields["conn"], 0), sec * _NS + nsec, data))
        elif op not in (0x03, 0x04, 0x06):
            msg = f"{self.path} is corrupt: unknown record op {op:#x}"
            raise BagReadError(msg)

    def messages(self, topics: Collection[str]) -> Iterator[Message]:
        for conn, stamp, raw in self.records:
            topic, msgtype, _ = self.connections[conn]
            if topic in topics:
                yield topic, msgtype, stamp, self.typestore.deserialize_ros1(raw, msgtype)


def _decompress(compression: str, data: bytes, path: Path) -> bytes:
    """Decompress one ROS 1 chunk."""
    if compression == "none":
        return data
    if compression == "bz2":
        import bz2

        return bz2.decompress(data)
    if compression == "lz4":
        import lz4.frame  # a dependency of rosbags

        return bytes(lz4.frame.decompress(data))
    msg = f"{path}: unsupported chunk compression {compression!r}"
    raise BagReadError(msg)


def _bag_path(path: str | Path) -> Path:
    """Return the bag path, accepting a ROS 2 storage file for its folder."""
    p = Path(path)
    if not p.exists():
        msg = f"bag {p} does not exist"
        raise BagReadError(msg)
    if p.is_file() and p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").is_file():
        return p.parent
    if p.is_dir() and not (p / "metadata.yaml").is_file():
        msg = f"{p} is a folder without metadata.yaml, so not a ROS 2 bag"
        raise BagReadError(msg)
    return p


def _describe(err: BaseException) -> str:
    text = str(err).strip()
    if isinstance(err, AssertionError):
        return f"rosbags failed an internal check (AssertionError{': ' + text if text else ''})"
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


@contextmanager
def _open_source(path: Path) -> Iterator[_Source]:
    """Open a bag; turn every non-labkit exception, here or in the body, into BagReadError."""
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except AssertionError as err:
        if not path.is_file():
            msg = f"cannot read bag {path}: {_describe(err)}"
            raise BagReadError(msg) from err
        with _translated(path, f"rosbags failed ({_describe(err)}) and the record walker too"):
            walk = _Ros1Walk(path)
        with _translated(path):
            yield walk
        return
    except Exception as err:
        msg = f"cannot read bag {path}: {_describe(err)}"
        raise BagReadError(msg) from err
    try:
        with _translated(path):
            yield _AnySource(reader)
    finally:
        with suppress(Exception):  # closing a half-broken reader must not mask the cause
            reader.close()


@contextmanager
def _translated(path: Path, context: str = "") -> Iterator[None]:
    """Re-raise any exception except labkit's own as BagReadError naming ``path``."""
    try:
        yield
    except LabkitError:
        raise
    except Exception as err:
        where = f"{context}: " if context else ""
        msg = f"cannot read bag {path}: {where}{_describe(err)}"
        raise BagReadError(msg) from err


def list_topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """Topics of a bag with their message type and count.

    Parameters
    ----------
    path : str or Path
        A ROS 1 ``.bag`` file, or a ROS 2 bag folder (or its ``.db3`` /
        ``.mcap`` file).

    Returns
    -------
    dict[str, tuple[str, int]]
        ``{topic: (msgtype, count)}`` with ROS 2 style type names
        (``sensor_msgs/msg/LaserScan``); types of a topic recorded with
        several types are joined with ``|``.

    Raises
    ------
    BagReadError
        If the bag is missing, not a bag, truncated or corrupt.
    """
    p = _bag_path(path)
    with _open_source(p) as src:
        return dict(sorted(src.topics.items()))


# --------------------------------------------------------------------------- reading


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


# --------------------------------------------------------------------------- writing

#: Heights of a TurtleBot3 Burger's frames (turtlebot3_description), for /tf_static.
_BASE_LINK_Z = 0.010
_SCAN_Z = 0.172


class _Factory:
    """Builds rosbags message objects for one typestore (ROS 1 or ROS 2)."""

    def __init__(self, ros1: bool) -> None:
        ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        if _TF_TYPE not in ts.types:  # rosbags' noetic store lacks tf2_msgs
            ts.register(get_types_from_msg(_TF_MSGDEF, _TF_TYPE))
        self.ts, self.ros1, self.t = ts, ros1, ts.types
        self.seq: dict[str, int] = {}

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        if self.ros1:
            return bytes(self.ts.serialize_ros1(msg, msgtype))
        return bytes(self.ts.serialize_cdr(msg, msgtype))

    def header(self, stamp: int, frame: str, topic: str) -> Any:
        time = self.t["builtin_interfaces/msg/Time"](sec=stamp // _NS, nanosec=stamp % _NS)
        if not self.ros1:
            return self.t["std_msgs/msg/Header"](stamp=time, frame_id=frame)
        seq = self.seq.get(topic, 0)
        self.seq[topic] = seq + 1
        return self.t["std_msgs/msg/Header"](seq=seq, stamp=time, frame_id=frame)

    def vec(self, x: float, y: float, z: float) -> Any:
        return self.t["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))

    def quat(self, yaw: float) -> Any:
        return self.t["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2)))

    def pose(self, p: FloatArray) -> Any:
        point = self.t["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=0.0)
        return self.t["geometry_msgs/msg/Pose"](position=point, orientation=self.quat(p[2]))

    def twist(self, v: FloatArray) -> Any:
        return self.t["geometry_msgs/msg/Twist"](
            linear=self.vec(v[0], v[1], 0.0), angular=self.vec(0.0, 0.0, v[2]))

    def transform(self, stamp: int, parent: str, child: str, pose: FloatArray, z: float,
                  topic: str) -> Any:
        tr = self.t["geometry_msgs/msg/Transform"](
            translation=self.vec(pose[0], pose[1], z), rotation=self.quat(pose[2]))
        return self.t["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp, parent, topic), child_frame_id=child, transform=tr)


@dataclass(order=True)
class _Out:
    """One message to write; sorted by time, then topic rank, then sequence."""

    stamp: int
    rank: int
    seq: int
    topic: str = field(compare=False)
    msgtype: str = field(compare=False)
    msg: Any = field(compare=False)


def _scan_messages(f: _Factory, s: Scans, topic: str) -> Iterator[_Out]:
    empty = np.zeros(0, dtype=np.float32)
    for i, stamp in enumerate(s.stamps.tolist()):
        msg = f.t["sensor_msgs/msg/LaserScan"](
            header=f.header(stamp, s.frame_id, topic), angle_min=s.angle_min,
            angle_max=s.angle_max, angle_increment=s.angle_increment,
            time_increment=s.time_increment, scan_time=s.scan_time, range_min=s.range_min,
            range_max=s.range_max, ranges=np.array(s.ranges[i]),
            intensities=empty if s.intensities is None else np.array(s.intensities[i]),
        )
        yield _Out(stamp, 2, i, topic, "sensor_msgs/msg/LaserScan", msg)


def _odom_messages(f: _Factory, o: PoseSeries, topic: str) -> Iterator[_Out]:
    cov = np.zeros(36, dtype=np.float64)
    twists = np.zeros((len(o), 3)) if o.twists is None else o.twists
    for i, stamp in enumerate(o.stamps.tolist()):
        msg = f.t["nav_msgs/msg/Odometry"](
            header=f.header(stamp, o.frame_id, topic), child_frame_id=o.child_frame_id,
            pose=f.t["geometry_msgs/msg/PoseWithCovariance"](
                pose=f.pose(o.poses[i]), covariance=cov),
            twist=f.t["geometry_msgs/msg/TwistWithCovariance"](
                twist=f.twist(twists[i]), covariance=cov),
        )
        yield _Out(stamp, 3, i, topic, "nav_msgs/msg/Odometry", msg)
        tf = f.transform(stamp, o.frame_id, o.child_frame_id, o.poses[i], 0.0, TF_TOPIC)
        yield _Out(stamp, 1, i, TF_TOPIC, _TF_TYPE, f.t[_TF_TYPE](transforms=[tf]))


def _cmd_messages(f: _Factory, c: TwistSeries, topic: str) -> Iterator[_Out]:
    for i, stamp in enumerate(c.stamps.tolist()):
        yield _Out(stamp, 4, i, topic, "geometry_msgs/msg/Twist", f.twist(c.twists[i]))


def _gt_messages(f: _Factory, g: PoseSeries, topic: str) -> Iterator[_Out]:
    for i, stamp in enumerate(g.stamps.tolist()):
        msg = f.t["geometry_msgs/msg/PoseStamped"](
            header=f.header(stamp, g.frame_id, topic), pose=f.pose(g.poses[i]))
        yield _Out(stamp, 5, i, topic, "geometry_msgs/msg/PoseStamped", msg)


def _static_message(f: _Factory, rec: Recording, stamp: int) -> _Out:
    """/tf_static: base_footprint -> base_link -> laser (or base -> laser directly)."""
    base = rec.odom.child_frame_id if rec.odom is not None else "base_footprint"
    laser = rec.scans.frame_id
    edges = []
    if base == "base_footprint" and laser != "base_link":
        edges.append(("base_footprint", "base_link", np.zeros(3), _BASE_LINK_Z))
        edges.append(("base_link", laser, rec.laser_pose, _SCAN_Z - _BASE_LINK_Z))
    elif base != laser:
        edges.append((base, laser, rec.laser_pose, _SCAN_Z))
    trs = [f.transform(stamp, a, b, p, z, TF_STATIC_TOPIC) for a, b, p, z in edges]
    return _Out(stamp, 0, 0, TF_STATIC_TOPIC, _TF_TYPE, f.t[_TF_TYPE](transforms=trs))


def _check_write_args(recording: Any, path: Path, fmt: str) -> None:
    if not isinstance(recording, Recording):
        msg = f"recording must be a Recording, got {type(recording).__name__}"
        raise InputError(msg)
    if fmt not in BAG_FORMATS:
        msg = f"fmt must be one of {BAG_FORMATS}, got {fmt!r}"
        raise InputError(msg)
    if path.exists():
        msg = f"{path} exists already; write_bag does not overwrite"
        raise InputError(msg)
    if not path.parent.is_dir():
        msg = f"folder {path.parent} of {path} does not exist"
        raise InputError(msg)
    if (fmt == "ros1") != (path.suffix == ".bag"):
        ending = "ending" if fmt == "ros1" else "not ending"
        msg = f"a {fmt} bag needs a path {ending} in .bag, got {path}"
        raise InputError(msg)
    series = (recording.scans, recording.odom, recording.cmd, recording.ground_truth)
    stamps = np.concatenate([s.stamps for s in series if s is not None])
    lo, hi = int(stamps.min()), int(stamps.max())
    if lo < 0 or hi >= 2**32 * _NS:
        msg = f"stamps must lie in [0, 2**32) s for a bag, got {lo} .. {hi} ns"
        raise InputError(msg)


def _qos(static: bool) -> list[Qos]:
    durability = QosDurability.TRANSIENT_LOCAL if static else QosDurability.VOLATILE
    never = QosTime(0, 0)
    return [Qos(QosHistory.KEEP_LAST, 1 if static else 10, QosReliability.RELIABLE, durability,
                never, never, QosLiveliness.AUTOMATIC, never, False)]


def _write(path: Path, fmt: str, f: _Factory, outs: list[_Out]) -> None:
    """Write sorted messages with rosbags' writer of the format."""
    topics = dict.fromkeys(o.topic for o in sorted(outs, key=lambda o: o.rank))
    types = {o.topic: o.msgtype for o in outs}
    if fmt == "ros1":
        with Writer1(path) as w1:
            conns1 = {t: w1.add_connection(t, types[t], typestore=f.ts, callerid="/labkit",
                                           latching=int(t == TF_STATIC_TOPIC)) for t in topics}
            for o in outs:
                w1.write(conns1[o.topic], o.stamp, f.serialize(o.msg, o.msgtype))
        return
    plugin = StoragePlugin.SQLITE3 if fmt == "sqlite3" else StoragePlugin.MCAP
    with Writer2(path, version=Writer2.VERSION_LATEST, storage_plugin=plugin) as w2:
        conns2 = {t: w2.add_connection(t, types[t], typestore=f.ts,
                                       offered_qos_profiles=_qos(t == TF_STATIC_TOPIC))
                  for t in topics}
        for o in outs:
            w2.write(conns2[o.topic], o.stamp, f.serialize(o.msg, o.msgtype))


def write_bag(
    recording: Recording,
    path: str | Path,
    fmt: Literal["ros1", "sqlite3", "mcap"] = "ros1",
    *,
    scan_topic: str = SCAN_TOPIC,
    odom_topic: str = ODOM_TOPIC,
    cmd_topic: str = CMD_TOPIC,
    ground_truth_topic: str = GROUND_TRUTH_TOPIC,
) -> Path:
    """Write a recording as a ROS 1 bag or a ROS 2 bag, as a TurtleBot3 records it.

    Topics: ``/scan`` (LaserScan, with intensities when the recording has
    them), ``/odom`` (Odometry, zero covariances; zero twists if the series
    has none), ``/tf`` (``odom -> base`` at every odometry stamp),
    ``/tf_static`` (``base_footprint -> base_link -> laser`` with the
    TurtleBot3 Burger's heights, latched / transient local), ``/cmd_vel``
    (Twist) and the ground truth (PoseStamped in ``ground_truth.frame_id``).
    Bag time equals header time. ROS 1 uses the Noetic message definitions,
    ROS 2 Humble's; the output is a deterministic function of the recording.

    Parameters
    ----------
    recording : Recording
    path : str or Path
        New ``.bag`` file (``ros1``) or new folder (``sqlite3``, ``mcap``);
        never overwritten.
    fmt : {"ros1", "sqlite3", "mcap"}
    scan_topic, odom_topic, cmd_topic, ground_truth_topic : str
        Topic names.

    Returns
    -------
    Path
        The bag written.

    Raises
    ------
    InputError
        If ``fmt`` is unknown, ``path`` exists, its folder is missing, its
        suffix does not fit ``fmt``, or stamps do not fit ROS time.
    BagWriteError
        If rosbags fails while writing (the partial output is removed).
    """
    p = Path(path)
    _check_write_args(recording, p, fmt)
    f = _Factory(ros1=fmt == "ros1")
    outs = list(_scan_messages(f, recording.scans, scan_topic))
    if recording.odom is not None:
        outs += _odom_messages(f, recording.odom, odom_topic)
    if recording.cmd is not None:
        outs += _cmd_messages(f, recording.cmd, cmd_topic)
    if recording.ground_truth is not None:
        outs += _gt_messages(f, recording.ground_truth, ground_truth_topic)
    outs.append(_static_message(f, recording, min(o.stamp for o in outs)))
    outs.sort()
    try:
        _write(p, fmt, f, outs)
    except Exception as err:
        _remove(p)
        msg = f"cannot write bag {p}: {_describe(err)}"
        raise BagWriteError(msg) from err
    return p


def _remove(path: Path) -> None:
    """Delete a partial bag this module created."""
    if path.is_dir():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists():
        path.unlink()

