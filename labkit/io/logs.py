"""Read classic text logs: CMU Wean Hall (16-831 particle filter) and CARMEN.

Both readers accept plain and gzipped files (recognised by content, so
``.log`` and ``.log.gz`` both work) and return a
:class:`labkit.io.recording.Recording` in SI units with integer-nanosecond
stamps (parsed from the decimal text exactly). Series are sorted by stamp
(stably: equal stamps keep file order).

Malformed lines
---------------
A malformed line raises :class:`labkit.errors.LogFormatError` naming the file
and the 1-based line number. One exception: the last line of a truncated
file (a gzip stream that ends early, or a final line with no newline that
does not parse) is skipped, and ``Recording.source`` says so. Blank lines are
ignored, and so are CARMEN message types other than ``FLASER``,
``ROBOTLASER1`` and ``PARAM`` (they are still counted in ``Recording.topics``).

The Wean Hall map
-----------------
``wean.dat`` is beesoft's map format: a header of
``robot_specifications->key value`` lines (sizes and resolution in cm), a
line ``global_map[0]: size_x size_y``, then ``size_x`` lines of ``size_y``
values. **Line i holds the cells of x = i, value j the cell of y = j**, so
the file is the transpose of labkit's ``[row = y, col = x]`` grid (row 0 at
the origin, see :mod:`labkit.grid`). This is bee-map.c's loop order, and
with it the grid drawn with row 0 at the bottom matches the picture shipped
with the data (``map/wean.gif``: the long corridor along the bottom left,
the loop at the top right). Values are ``-1`` for unknown and otherwise in
``[0, 1]``, and, whatever instruct.txt says, **they are P(free)**: the wide
corridors are 1, the walls beside them 0. So occupancy is ``1 - value``.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Any

import numpy as np

from labkit._checks import FloatArray, positive
from labkit.errors import LogFormatError, MapFormatError
from labkit.geometry import wrap_angle
from labkit.grid import OccupancyGrid
from labkit.io.recording import PoseSeries, Recording, Scans

__all__ = [
    "CARMEN_RANGE_MAX",
    "WEAN_LASER_POSE",
    "WEAN_RANGE_MAX",
    "read_carmen_log",
    "read_wean_log",
    "read_wean_map",
]

#: Laser of the Wean Hall robot: 25 cm ahead of the robot centre (instruct.txt).
WEAN_LASER_POSE = (0.25, 0.0, 0.0)
#: The Wean Hall logs' largest range, 8183 cm: the laser's max-range reading.
WEAN_RANGE_MAX = 81.83
#: Range limit for CARMEN logs without ``robot_front_laser_max``; SICK's
#: no-return codes (81.83, 81.91 m) lie above it.
CARMEN_RANGE_MAX = 50.0

_NS = 1_000_000_000
_WEAN_BEAMS = 180

Line = tuple[int, list[str]]


# --------------------------------------------------------------------------- text


def _read_bytes(path: Path, error: type[Exception]) -> tuple[bytes, bool]:
    """File content (gunzipped if gzip) and whether a gzip stream ended early."""
    if not path.is_file():
        msg = f"{path} does not exist or is not a file"
        raise error(msg)
    raw = path.read_bytes()
    if raw[:2] != b"\x1f\x8b":
        return raw, False
    out, rest = [], raw
    while rest[:2] == b"\x1f\x8b":
        dec = zlib.decompressobj(wbits=31)
        try:
            out.append(dec.decompress(rest))
        except zlib.error as err:
            msg = f"{path} is not a valid gzip file: {err}"
            raise error(msg) from err
        if not dec.eof:
            return b"".join(out), True
        rest = dec.unused_data
    return b"".join(out), False


def _read_lines(path: Path, error: type[Exception]) -> tuple[list[str], bool, bool]:
    """Lines of a text file, whether it lacks a final newline, whether gzip ended early."""
    data, gzip_cut = _read_bytes(path, error)
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as err:
        msg = f"{path} is not an ASCII text log (byte {err.start})"
        raise error(msg) from err
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()
        return lines, False, gzip_cut
    return lines, True, gzip_cut


class _Lines:
    """Tokenised lines of a log, with the truncated-last-line policy."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.lines, self.open_end, gzip_cut = _read_lines(path, LogFormatError)
        self.cut_last = self.open_end and gzip_cut  # a gzip stream cut mid-line
        self.skipped = False

    def __iter__(self) -> Iterator[Line]:
        last = len(self.lines)
        for no, text in enumerate(self.lines, start=1):
            tokens = text.split()
            if not tokens:
                continue
            if no == last and self.cut_last:
                self.skipped = True  # drop the partial line even if it happens to parse
                continue
            yield no, tokens

    def error(self, no: int, what: str) -> LogFormatError:
        """Return a LogFormatError for line ``no`` (1-based)."""
        return LogFormatError(f"{self.path}:{no}: {what}")

    def tolerate(self, no: int) -> bool:
        """Whether bad line ``no`` is the final, unterminated line (then it is skipped)."""
        if no == len(self.lines) and self.open_end:
            self.skipped = True
            return True
        return False

    def source(self) -> str:
        """Return the path, with a note when the last line was skipped."""
        return f"{self.path} (truncated last line skipped)" if self.skipped else str(self.path)


def _floats(tokens: list[str], lines: _Lines, no: int) -> FloatArray:
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError as err:
        raise lines.error(no, f"expected numbers, got {err}") from err
    if not np.all(np.isfinite(values)):
        raise lines.error(no, "non-finite number")
    return values


def _ns(token: str, lines: _Lines, no: int) -> int:
    """Seconds as decimal text -> integer nanoseconds, exactly."""
    try:
        value = Decimal(token)
    except InvalidOperation as err:
        raise lines.error(no, f"bad timestamp {token!r}") from err
    if not value.is_finite():
        raise lines.error(no, f"bad timestamp {token!r}")
    return int((value * _NS).to_integral_value())


def _sorted(stamps: list[int], *arrays: Any) -> tuple[Any, ...]:
    s = np.asarray(stamps, dtype=np.int64)
    order = np.argsort(s, kind="stable")
    return (s[order], *(np.asarray(a)[order] for a in arrays))


# --------------------------------------------------------------------------- Wean Hall


def _wean_line(tokens: list[str], lines: _Lines, no: int) -> tuple[str, FloatArray, int]:
    """Parse one ``O`` or ``L`` line: kind, values (without the stamp), stamp [ns]."""
    kind = tokens[0]
    want = {"O": 5, "L": 8 + _WEAN_BEAMS}.get(kind)
    if want is None:
        raise lines.error(no, f"unknown line type {kind!r} (expected 'O' or 'L')")
    if len(tokens) != want:
        raise lines.error(no, f"an {kind!r} line has {want} fields, got {len(tokens)}")
    return kind, _floats(tokens[1:-1], lines, no), _ns(tokens[-1], lines, no)


def read_wean_log(path: str | Path) -> Recording:
    """Read a CMU Wean Hall robot log (16-831 particle-filter data).

    Lines ``O x y theta ts`` (odometry) and ``L x y theta xl yl thetal r1 ..
    r180 ts`` (laser, with the robot and laser odometry poses interpolated to
    the scan time); centimetres and radians, ``ts`` in seconds from the
    start. The 180 beams sweep counter-clockwise from the robot's right,
    ``-pi/2 + k pi/180``.

    Parameters
    ----------
    path : str or Path
        ``robotdata1.log`` or ``robotdata1.log.gz``.

    Returns
    -------
    Recording
        ``scans``: ``(T, 180)`` ranges [m], ``range_max`` :data:`WEAN_RANGE_MAX`;
        ``odom``: robot poses [m, m, rad] from the ``O`` lines *and* the ``L``
        lines, merged by time (so odometry is known exactly at every scan),
        no twists; ``laser_pose`` :data:`WEAN_LASER_POSE`; ``topics``: line
        counts ``{"O": n, "L": n}``.

    Raises
    ------
    LogFormatError
        If the file is missing or a line is malformed (file and line number).
    """
    lines = _Lines(Path(path))
    odom_t: list[int] = []
    odom: list[FloatArray] = []
    scan_t: list[int] = []
    ranges: list[FloatArray] = []
    counts = {"O": 0, "L": 0}
    for no, tokens in lines:
        try:
            kind, v, t = _wean_line(tokens, lines, no)
        except LogFormatError:
            if lines.tolerate(no):
                continue
            raise
        counts[kind] += 1
        odom_t.append(t)
        odom.append(v[:3] * [0.01, 0.01, 1.0])
        if kind == "L":
            scan_t.append(t)
            ranges.append(v[6:] * 0.01)
    if not scan_t:
        msg = f"{lines.path} has no laser ('L') lines"
        raise LogFormatError(msg)
    st, rr = _sorted(scan_t, ranges)
    ot, op = _sorted(odom_t, odom)
    scans = Scans(
        st,
        rr.astype(np.float32),
        angle_min=-np.pi / 2,
        angle_increment=np.pi / _WEAN_BEAMS,
        range_min=0.0,
        range_max=WEAN_RANGE_MAX,
        frame_id="laser",
    )
    return Recording(
        scans,
        odom=PoseSeries(ot, op, None, "odom", "base_link"),
        laser_pose=np.array(WEAN_LASER_POSE),
        source=lines.source(),
        topics=counts,
    )


# --------------------------------------------------------------------------- Wean map


def _wean_header(lines: list[str], path: Path) -> tuple[dict[str, str], int, int, int]:
    """Header keys, the map line index and the map size ``(size_x, size_y)``."""
    keys: dict[str, str] = {}
    for i, text in enumerate(lines):
        if text.startswith("robot_specifications->"):
            parts = text.split()
            keys[parts[0].split("->", 1)[1]] = parts[1] if len(parts) > 1 else ""
        elif text.startswith("global_map[0]:"):
            try:
                size_x, size_y = (int(v) for v in text.split(":", 1)[1].split())
            except ValueError as err:
                msg = f"{path}:{i + 1}: expected 'global_map[0]: size_x size_y', got {text!r}"
                raise MapFormatError(msg) from err
            return keys, i, size_x, size_y
        elif text.strip():
            msg = f"{path}:{i + 1}: unexpected header line {text[:60]!r}"
            raise MapFormatError(msg)
    msg = f"{path} has no 'global_map[0]: size_x size_y' line"
    raise MapFormatError(msg)


def _wean_resolution(keys: dict[str, str], path: Path) -> float:
    try:
        res_cm = float(keys["resolution"])
    except (KeyError, ValueError) as err:
        msg = f"{path}: header needs 'robot_specifications->resolution <cm>', got {keys}"
        raise MapFormatError(msg) from err
    if not np.isfinite(res_cm) or res_cm <= 0:
        msg = f"{path}: resolution must be a positive number of cm, got {res_cm}"
        raise MapFormatError(msg)
    return res_cm / 100.0


def _wean_values(lines: list[str], start: int, size_x: int, size_y: int, path: Path) -> FloatArray:
    """Return the ``(size_x, size_y)`` value block after the ``global_map`` line."""
    rows = [(no, t.split()) for no, t in enumerate(lines[start:], start=start + 1) if t.strip()]
    if len(rows) != size_x:
        msg = f"{path}: expected {size_x} map lines after 'global_map[0]', got {len(rows)}"
        raise MapFormatError(msg)
    for k, (no, tokens) in enumerate(rows):
        if len(tokens) != size_y:
            msg = (
                f"{path}:{no}: map line {k + 1} of {size_x} has {len(tokens)} values, "
                f"expected {size_y}"
            )
            raise MapFormatError(msg)
    try:
        return np.array([tokens for _, tokens in rows], dtype=np.float64)
    except ValueError as err:
        msg = f"{path}: map values must be numbers ({err})"
        raise MapFormatError(msg) from err


def read_wean_map(path: str | Path) -> OccupancyGrid:
    """Read the CMU Wean Hall map (``wean.dat``, beesoft format) as an OccupancyGrid.

    See the module docstring for the layout and the value convention that
    were determined from the data: the file is transposed into
    ``[row = y, col = x]`` and occupancy is ``1 - value`` (the values are
    P(free)); negative values are unknown (``-1``).

    Parameters
    ----------
    path : str or Path
        ``wean.dat`` or ``wean.dat.gz``.

    Returns
    -------
    OccupancyGrid
        ``(size_y, size_x)`` int8 data (800 x 800 for Wean Hall) in percent,
        resolution from the header [m/cell] (0.1), origin ``(0, 0, 0)``
        (the header's ``autoshifted`` offsets are ignored).

    Raises
    ------
    MapFormatError
        If the file is missing, the header or the size line is malformed,
        the value block has the wrong shape, or a value is outside
        ``[0, 1]`` and not negative (unknown).
    """
    p = Path(path)
    lines, _, _ = _read_lines(p, MapFormatError)
    keys, at, size_x, size_y = _wean_header(lines, p)
    resolution = _wean_resolution(keys, p)
    values = _wean_values(lines, at + 1, size_x, size_y, p)
    if np.any(~np.isfinite(values)) or np.any(values > 1.0):
        msg = f"{p}: map values must be in [0, 1] or negative (unknown), max is {values.max()}"
        raise MapFormatError(msg)
    occupancy = np.where(values < 0, -1, np.rint(100.0 * (1.0 - values)))
    # File line i is x = i: transpose to labkit's [row = y, col = x].
    return OccupancyGrid(occupancy.T.astype(np.int8), resolution, np.zeros(3))


# --------------------------------------------------------------------------- CARMEN


def _param(tokens: list[str], params: dict[str, str]) -> None:
    if len(tokens) >= 3:
        params[tokens[1]] = tokens[2]


def _flaser(tokens: list[str], lines: _Lines, no: int) -> tuple[FloatArray, FloatArray, int]:
    """Parse ``FLASER n r1..rn x y theta ox oy otheta ipc_ts host logger_ts``."""
    try:
        n = int(tokens[1])
    except (IndexError, ValueError) as err:
        raise lines.error(no, "FLASER needs a reading count after the type") from err
    if n < 1 or len(tokens) != n + 11:
        raise lines.error(no, f"FLASER with {n} readings has {n + 11} fields, got {len(tokens)}")
    values = _floats(tokens[2 : n + 8], lines, no)
    return values[:n], values[n:], _ns(tokens[n + 8], lines, no)


#: Fields of a ``ROBOTLASER1`` line besides its ``n`` ranges and ``m`` remissions.
_RL1_FIXED = 24


def _robotlaser1(
    tokens: list[str], lines: _Lines, no: int
) -> tuple[FloatArray, FloatArray, int, tuple[float, float, float]]:
    """Parse a ``ROBOTLASER1`` line into what a FLASER line holds, and its scan geometry.

    ``ROBOTLASER1 laser_type start_angle fov angular_res max_range accuracy
    remission_mode n r1..rn m e1..em laser_x laser_y laser_theta robot_x
    robot_y robot_theta tv rv forward_safety side_safety turn_axis ipc_ts
    host logger_ts``. Returns the ranges, ``[laser pose, robot pose]`` (6,)
    as FLASER's ``x y theta odom_x odom_y odom_theta``, the stamp [ns] and
    ``(start_angle, angular_res, max_range)``.
    """
    try:
        n = int(tokens[8])
        m = int(tokens[9 + n]) if n >= 1 else -1
    except (IndexError, ValueError) as err:
        raise lines.error(no, "ROBOTLASER1 needs reading and remission counts") from err
    if n < 1 or m < 0 or len(tokens) != n + m + _RL1_FIXED:
        what = f"ROBOTLASER1 with {n} readings and {max(m, 0)} remissions has "
        raise lines.error(no, what + f"{n + max(m, 0) + _RL1_FIXED} fields, got {len(tokens)}")
    head = _floats(tokens[2:6], lines, no)
    ranges = _floats(tokens[9 : 9 + n], lines, no)
    poses = _floats(tokens[10 + n + m : 16 + n + m], lines, no)
    stamp = _ns(tokens[n + m + 21], lines, no)
    return ranges, poses, stamp, (float(head[0]), float(head[2]), float(head[3]))


class _CarmenScans:
    """Scans of one CARMEN line type, in file order."""

    def __init__(self) -> None:
        self.stamps: list[int] = []
        self.ranges: list[FloatArray] = []
        self.poses: list[FloatArray] = []
        self.geometry: tuple[float, float, float] | None = None


def _carmen_float(params: dict[str, str], key: str, default: float, path: Path) -> float:
    if key not in params:
        return default
    try:
        return float(params[key])
    except ValueError as err:
        msg = f"{path}: PARAM {key} must be a number, got {params[key]!r}"
        raise LogFormatError(msg) from err


def _carmen_angles(
    n: int, params: dict[str, str], fov: float | None, increment: float | None, path: Path
) -> tuple[float, float]:
    """``(angle_min, angle_increment)`` of an ``n``-beam FLASER scan."""
    if fov is None:
        fov = _carmen_float(params, "laser_front_laser_fov", np.pi, path)
        fov = np.pi if abs(fov - np.pi) < 1e-4 else fov  # logged as 3.14159
    if increment is None:
        res_deg = _carmen_float(params, "laser_front_laser_resolution", 0.0, path)
        # A SICK LMS with 181 or 361 readings covers both ends of the field;
        # 180 or 360 readings stop one increment short of it.
        increment = np.deg2rad(res_deg) if res_deg > 0 else fov / (n - 1 if n % 2 and n > 1 else n)
    if not (np.isfinite(fov) and fov > 0 and np.isfinite(increment) and increment > 0):
        msg = f"{path}: PARAM field of view {fov!r} and resolution {increment!r} rad must be > 0"
        raise LogFormatError(msg)
    return -fov / 2.0, float(increment)


def read_carmen_log(
    path: str | Path,
    *,
    fov: float | None = None,
    angle_increment: float | None = None,
    range_max: float | None = None,
) -> Recording:
    """Read the laser scans of a CARMEN log (Radish / Freiburg "corrected" logs).

    A line ``FLASER n r1 .. rn x y theta odom_x odom_y odom_theta ipc_timestamp
    ipc_hostname logger_timestamp`` holds ``n`` ranges [m] over the field of
    view starting at ``-fov/2`` counter-clockwise, the (corrected) laser pose
    and the robot's odometry pose; the scan is stamped with
    ``ipc_timestamp``. ``PARAM`` lines give the laser offset
    (``robot_frontlaser_offset``), range limit, field of view and
    resolution when logged.

    Newer CARMEN logs write ``ROBOTLASER1`` lines instead (``laser_type
    start_angle fov angular_res max_range accuracy remission_mode n r1..rn
    m e1..em laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv
    forward_safety side_safety turn_axis ipc_timestamp host logger_timestamp``);
    they are read like FLASER lines (laser pose, then the robot's pose as the
    odometry), with the line's own start angle, resolution and maximum range
    in place of the PARAM values. A log with both reads its FLASER lines.

    Parameters
    ----------
    path : str or Path
        ``*.log`` or ``*.log.gz``.
    fov : float or None [rad]
        Field of view; None: ``PARAM laser_front_laser_fov`` or pi.
    angle_increment : float or None [rad]
        None: ``PARAM laser_front_laser_resolution``, else ``fov / (n - 1)``
        for odd ``n`` (181, 361 beams: both ends included) and ``fov / n`` for
        even ``n`` (180 beams at 1 deg).
    range_max : float or None [m]
        None: ``PARAM robot_front_laser_max`` or :data:`CARMEN_RANGE_MAX`.

    Returns
    -------
    Recording
        ``ground_truth``: the corrected poses of the base in ``map`` (the
        laser pose moved back by the laser offset along its heading, CARMEN's
        offset lying on the robot's x axis); ``odom``: the
        odometry poses (identical to the corrected ones in the "corrected"
        logs, which carry no raw odometry); ``laser_pose``
        ``(robot_frontlaser_offset, 0, 0)``; ``topics``: line counts by type.

    Raises
    ------
    LogFormatError
        If the file is missing, has no FLASER or ROBOTLASER1 line, the reading count changes,
        or a line is malformed (file and line number).
    InputError
        If ``fov``, ``angle_increment`` or ``range_max`` is not a positive number.
    """
    for value, name in (
        (fov, "fov"),
        (angle_increment, "angle_increment"),
        (range_max, "range_max"),
    ):
        if value is not None:
            positive(value, name)
    lines = _Lines(Path(path))
    params: dict[str, str] = {}
    counts: dict[str, int] = {}
    scans: dict[str, _CarmenScans] = {"FLASER": _CarmenScans(), "ROBOTLASER1": _CarmenScans()}
    for no, tokens in lines:
        kind = tokens[0]
        counts[kind] = counts.get(kind, 0) + 1
        if kind == "PARAM":
            _param(tokens, params)
        elif kind in scans:
            into = scans[kind]
            try:
                if kind == "FLASER":
                    r, pose, t = _flaser(tokens, lines, no)
                else:
                    r, pose, t, geometry = _robotlaser1(tokens, lines, no)
                    into.geometry = into.geometry or geometry
                if into.ranges and r.size != into.ranges[0].size:
                    what = f"{r.size} readings, but the first {kind} has {into.ranges[0].size}"
                    raise lines.error(no, what)
            except LogFormatError:
                if lines.tolerate(no):
                    counts[kind] -= 1
                    continue
                raise
            into.ranges.append(r)
            into.poses.append(pose)
            into.stamps.append(t)
    found = scans["FLASER"] if scans["FLASER"].ranges else scans["ROBOTLASER1"]
    if not found.ranges:
        msg = f"{lines.path} has no FLASER or ROBOTLASER1 lines (line types: {counts})"
        raise LogFormatError(msg)
    if found.geometry is not None:  # ROBOTLASER1: each line states its own geometry
        start, res, line_max = found.geometry
        fov = fov if fov is not None else -2.0 * start
        angle_increment = angle_increment if angle_increment is not None else res
        range_max = range_max if range_max is not None else line_max
    return _carmen_recording(
        lines,
        params,
        found.stamps,
        found.ranges,
        found.poses,
        counts,
        fov,
        angle_increment,
        range_max,
    )


def _carmen_recording(
    lines: _Lines,
    params: dict[str, str],
    stamps: list[int],
    ranges: list[FloatArray],
    poses: list[FloatArray],
    counts: dict[str, int],
    fov: float | None,
    increment: float | None,
    range_max: float | None,
) -> Recording:
    path = lines.path
    st, rr, pp = _sorted(stamps, ranges, poses)
    angle_min, inc = _carmen_angles(rr.shape[1], params, fov, increment, path)
    rmax = (
        range_max
        if range_max is not None
        else _carmen_float(params, "robot_front_laser_max", CARMEN_RANGE_MAX, path)
    )
    offset = np.array([_carmen_float(params, "robot_frontlaser_offset", 0.0, path), 0.0, 0.0])
    scans = Scans(
        st,
        rr.astype(np.float32),
        angle_min=angle_min,
        angle_increment=inc,
        range_min=0.0,
        range_max=rmax,
        frame_id="laser",
    )
    # the base is the laser pose moved back by the offset along the laser's heading
    # (the offset lies on the robot's x axis, the laser looks along it)
    heading = pp[:, 2]
    base = np.column_stack([pp[:, 0] - np.cos(heading) * offset[0],
                            pp[:, 1] - np.sin(heading) * offset[0],
                            wrap_angle(heading)])  # fmt: skip
    return Recording(
        scans,
        odom=PoseSeries(st, pp[:, 3:6], None, "odom", "base_link"),
        ground_truth=PoseSeries(st, base, None, "map", "base_link"),
        laser_pose=offset,
        source=lines.source(),
        topics=counts,
    )
