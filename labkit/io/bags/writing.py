"""Write a :class:`labkit.io.recording.Recording` as a ROS 1 or ROS 2 bag."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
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

from labkit._checks import FloatArray
from labkit.errors import (
    BagWriteError,
    InputError,
)
from labkit.io.bags.sources import _describe
from labkit.io.bags.topics import (
    _NS,
    _TF_MSGDEF,
    _TF_TYPE,
    BAG_FORMATS,
    CMD_TOPIC,
    GROUND_TRUTH_TOPIC,
    ODOM_TOPIC,
    SCAN_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
)
from labkit.io.recording import PoseSeries, Recording, Scans, TwistSeries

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
