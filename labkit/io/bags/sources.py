"""Open a bag as a stream of messages: rosbags' AnyReader, or a plain ROS 1 record walker."""

from __future__ import annotations

import struct
from collections.abc import Collection, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype

from labkit.errors import (
    BagReadError,
    LabkitError,
)
from labkit.io.bags.topics import _NS, Message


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
