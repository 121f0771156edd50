"""In-memory recordings: the types every reader returns and the simulator writes.

A :class:`Recording` holds one drive: laser :class:`Scans`, wheel odometry and
an optional ground truth as :class:`PoseSeries`, velocity commands as a
:class:`TwistSeries`, and the pose of the laser in the robot's base frame.
:func:`labkit.io.bags.read_bag`, :func:`labkit.io.logs.read_wean_log` and
:func:`labkit.io.logs.read_carmen_log` return one; the simulator builds one
and :func:`labkit.io.bags.write_bag` stores it as a ROS bag.

Conventions
-----------
* **Time** is integer nanoseconds (``int64``) everywhere, as in rosbags; a
  float array of stamps is refused so that seconds cannot slip in. Stamps
  are non-decreasing (readers sort them); equal stamps are allowed.
* **Poses** are ``[x, y, theta]`` of the *base* frame (m, m, rad, theta
  wrapped to ``[-pi, pi)``); **twists** are body-frame ``[v_x, v_y, omega]``
  (m/s, m/s, rad/s), see :mod:`labkit.geometry`.
* **Ranges** are kept raw, as recorded, in ``float32``: ``0.0``, ``inf`` and
  ``NaN`` (no return, by driver) and values outside
  ``[range_min, range_max]`` are not touched. Which beams are valid is the
  sensor model's business (``labkit.sensor.valid_beams``).
* The beam angles of a scan, in the laser frame, are
  ``angle_min + k * angle_increment`` for ``k = 0 .. K - 1`` with ``K`` the
  number of ranges (a LaserScan's ``angle_max`` is only a cross-check).

The dataclasses are frozen and their arrays are read-only copies, so a
recording cannot be changed behind a reader's back.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labkit._checks import FloatArray, as_float_array, non_negative
from labkit.errors import InputError
from labkit.geometry import angle_diff, relative_pose, se2_log, wrap_angle

__all__ = [
    "CMD_TIMEOUT",
    "PoseSeries",
    "Recording",
    "Scans",
    "StampArray",
    "TwistSeries",
    "align_twists",
    "interpolate_poses",
    "odometry_twists",
    "twists_at",
]

StampArray = NDArray[np.int64]

#: Seconds after which a TurtleBot3 stops when no new ``cmd_vel`` arrives
#: (the OpenCR firmware's ``CONTROL_MOTOR_TIMEOUT`` of 500 ms).
CMD_TIMEOUT = 0.5


def _readonly(arr: NDArray[Any]) -> NDArray[Any]:
    """Return ``arr`` marked read-only (``arr`` must be a private copy)."""
    arr.setflags(write=False)
    return arr


def as_stamps(x: Any, name: str = "stamps", *, sorted_: bool = True) -> StampArray:
    """Return ``x`` as a 1-D ``int64`` array of nanoseconds.

    Parameters
    ----------
    x : (T,) array_like of int [ns]
    name : str
        Argument name for error messages.
    sorted_ : bool
        Require non-decreasing stamps.

    Raises
    ------
    InputError
        If ``x`` is not 1-D, not integer (an empty float array is accepted)
        or, with ``sorted_``, decreases somewhere.
    """
    arr = np.asarray(x)
    if arr.ndim != 1:
        msg = f"{name} must have shape (T,), got {arr.shape}"
        raise InputError(msg)
    if arr.dtype.kind not in "iu" and not (arr.size == 0 and arr.dtype.kind in "fb"):
        msg = f"{name} must be integer nanoseconds (int64), got dtype {arr.dtype}"
        raise InputError(msg)
    if arr.dtype.kind == "u" and arr.size and int(arr.max()) > np.iinfo(np.int64).max:
        msg = f"{name} overflow int64 nanoseconds (max {int(arr.max())})"
        raise InputError(msg)
    out = np.array(arr, dtype=np.int64)
    if sorted_ and out.size > 1 and np.any(np.diff(out) < 0):
        i = int(np.argmax(np.diff(out) < 0))
        msg = f"{name} must be non-decreasing, but {name}[{i + 1}] = {out[i + 1]} < {out[i]}"
        raise InputError(msg)
    return out


def _rows(x: Any, name: str, n_rows: int, width: int) -> FloatArray:
    """Return ``x`` as a finite float64 ``(n_rows, width)`` array."""
    arr = as_float_array(x, name)
    if arr.shape != (n_rows, width):
        msg = f"{name} must have shape ({n_rows}, {width}) to match the stamps, got {arr.shape}"
        raise InputError(msg)
    return arr.copy()


def _finite(value: float, name: str) -> float:
    """Return ``value`` as a float after checking it is finite."""
    v = float(value)
    if not np.isfinite(v):
        msg = f"{name} must be finite, got {value!r}"
        raise InputError(msg)
    return v


def _text(value: Any, name: str) -> str:
    """Return ``value`` after checking it is a string."""
    if not isinstance(value, str):
        msg = f"{name} must be a str, got {type(value).__name__}"
        raise InputError(msg)
    return value


@dataclass(frozen=True, eq=False)
class Scans:
    """A sequence of planar laser scans with one fixed beam geometry.

    Parameters
    ----------
    stamps : (T,) ndarray of int64 [ns]
        Acquisition time of each scan (``header.stamp``), non-decreasing, ``T >= 1``.
    ranges : (T, K) ndarray of float32 [m]
        Raw ranges as recorded: ``0.0``, ``inf``, ``NaN`` and out-of-limit
        values are kept.
    angle_min : float [rad]
        Angle of beam 0 in the laser frame.
    angle_increment : float [rad]
        Angle between consecutive beams (non-zero; negative for a scanner
        turning clockwise).
    range_min, range_max : float [m]
        Sensor limits, ``0 <= range_min < range_max``.
    frame_id : str
        Laser frame name (``base_scan`` on a TurtleBot3).
    intensities : (T, K) ndarray of float32 or None
        Return intensities, if recorded.
    scan_time : float [s]
        Time of one revolution as the driver reports it (``0.0`` if unknown).
    time_increment : float [s]
        Time between beams (``0.0`` if unknown).

    Raises
    ------
    InputError
        On a wrong shape, dtype or value; the message names the field.

    Examples
    --------
    >>> s = Scans(np.array([0, 200_000_000]), np.ones((2, 4), np.float32),
    ...           angle_min=0.0, angle_increment=np.pi / 2, range_min=0.12, range_max=3.5)
    >>> s.angles.tolist() == [0.0, np.pi / 2, np.pi, 3 * np.pi / 2]
    True
    >>> len(s), s.n_beams
    (2, 4)
    """

    stamps: StampArray
    ranges: NDArray[np.float32]
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    frame_id: str = "base_scan"
    intensities: NDArray[np.float32] | None = None
    scan_time: float = 0.0
    time_increment: float = 0.0

    def __post_init__(self) -> None:
        stamps = as_stamps(self.stamps, "stamps")
        if stamps.size == 0:
            msg = "Scans needs at least one scan, got 0 stamps"
            raise InputError(msg)
        ranges = self._beam_array(self.ranges, "ranges", stamps.size)
        set_ = object.__setattr__
        set_(self, "stamps", _readonly(stamps))
        set_(self, "ranges", _readonly(ranges))
        if self.intensities is not None:
            inten = self._beam_array(self.intensities, "intensities", stamps.size)
            if inten.shape != ranges.shape:
                msg = f"intensities must have shape {ranges.shape} like ranges, got {inten.shape}"
                raise InputError(msg)
            set_(self, "intensities", _readonly(inten))
        self._set_geometry()
        set_(self, "frame_id", _text(self.frame_id, "frame_id"))

    @staticmethod
    def _beam_array(x: Any, name: str, n_scans: int) -> NDArray[np.float32]:
        try:
            arr = np.array(x, dtype=np.float32)
        except (TypeError, ValueError) as err:
            msg = f"{name} must be a numeric (T, K) array, got {type(x).__name__}"
            raise InputError(msg) from err
        if arr.ndim != 2 or arr.shape[0] != n_scans or arr.shape[1] == 0:
            msg = f"{name} must have shape ({n_scans}, K) with K >= 1, got {arr.shape}"
            raise InputError(msg)
        return arr

    def _set_geometry(self) -> None:
        set_ = object.__setattr__
        set_(self, "angle_min", _finite(self.angle_min, "angle_min"))
        inc = _finite(self.angle_increment, "angle_increment")
        if inc == 0.0:
            msg = "angle_increment must be non-zero, got 0.0"
            raise InputError(msg)
        set_(self, "angle_increment", inc)
        rmin = non_negative(self.range_min, "range_min")
        rmax = _finite(self.range_max, "range_max")
        if not rmax > rmin:
            msg = f"range_max must exceed range_min, got range_min={rmin}, range_max={rmax}"
            raise InputError(msg)
        set_(self, "range_min", rmin)
        set_(self, "range_max", rmax)
        set_(self, "scan_time", non_negative(self.scan_time, "scan_time"))
        set_(self, "time_increment", _finite(self.time_increment, "time_increment"))

    def __len__(self) -> int:
        """Return the number of scans ``T``."""
        return int(self.stamps.size)

    @property
    def n_beams(self) -> int:
        """Number of beams ``K`` per scan."""
        return int(self.ranges.shape[1])

    @property
    def angles(self) -> FloatArray:
        """``(K,)`` float64 [rad]: beam angles ``angle_min + k * angle_increment`` (laser frame)."""
        return self.angle_min + np.arange(self.n_beams, dtype=np.float64) * self.angle_increment

    @property
    def angle_max(self) -> float:
        """Angle of the last beam [rad], as a LaserScan's ``angle_max``."""
        return self.angle_min + (self.n_beams - 1) * self.angle_increment


@dataclass(frozen=True, eq=False)
class PoseSeries:
    """Timestamped planar poses of a base frame (odometry or ground truth).

    Parameters
    ----------
    stamps : (T,) ndarray of int64 [ns]
        Non-decreasing, ``T >= 1``.
    poses : (T, 3) ndarray [m, m, rad]
        Pose of ``child_frame_id`` in ``frame_id``; theta is wrapped to ``[-pi, pi)``.
    twists : (T, 3) ndarray [m/s, m/s, rad/s] or None
        Body-frame velocity ``[v_x, v_y, omega]`` reported with each pose (an
        Odometry message's twist), or None when the source has none (see
        :func:`odometry_twists`).
    frame_id : str
        Fixed frame (``odom``; ``map`` for ground truth).
    child_frame_id : str
        The robot frame the poses are of (``base_footprint`` on a TurtleBot3).

    Raises
    ------
    InputError
        On a wrong shape, dtype or non-finite value.
    """

    stamps: StampArray
    poses: FloatArray
    twists: FloatArray | None = None
    frame_id: str = "odom"
    child_frame_id: str = "base_footprint"

    def __post_init__(self) -> None:
        stamps = as_stamps(self.stamps, "stamps")
        if stamps.size == 0:
            msg = "PoseSeries needs at least one pose, got 0 stamps"
            raise InputError(msg)
        poses = _rows(self.poses, "poses", stamps.size, 3)
        poses[:, 2] = wrap_angle(poses[:, 2])
        set_ = object.__setattr__
        set_(self, "stamps", _readonly(stamps))
        set_(self, "poses", _readonly(poses))
        if self.twists is not None:
            set_(self, "twists", _readonly(_rows(self.twists, "twists", stamps.size, 3)))
        set_(self, "frame_id", _text(self.frame_id, "frame_id"))
        set_(self, "child_frame_id", _text(self.child_frame_id, "child_frame_id"))

    def __len__(self) -> int:
        """Return the number of poses ``T``."""
        return int(self.stamps.size)


@dataclass(frozen=True, eq=False)
class TwistSeries:
    """Timestamped body-frame velocity commands (``cmd_vel``).

    Parameters
    ----------
    stamps : (T,) ndarray of int64 [ns]
        Non-decreasing; ``T = 0`` (no command: standing still) is allowed.
    twists : (T, 3) ndarray [m/s, m/s, rad/s]
        ``[v_x, v_y, omega]`` in the base frame (``linear.x``, ``linear.y``,
        ``angular.z`` of a ``geometry_msgs/Twist``).

    Raises
    ------
    InputError
        On a wrong shape, dtype or non-finite value.
    """

    stamps: StampArray
    twists: FloatArray

    def __post_init__(self) -> None:
        stamps = as_stamps(self.stamps, "stamps")
        twists = self.twists
        if stamps.size == 0 and np.size(twists) == 0:
            twists = np.zeros((0, 3))
        twists = _rows(twists, "twists", stamps.size, 3)
        object.__setattr__(self, "stamps", _readonly(stamps))
        object.__setattr__(self, "twists", _readonly(twists))

    def __len__(self) -> int:
        """Return the number of commands ``T``."""
        return int(self.stamps.size)


@dataclass(frozen=True, eq=False)
class Recording:
    """One recorded drive: scans, odometry, commands, ground truth, laser mounting.

    Parameters
    ----------
    scans : Scans
    odom : PoseSeries or None
        Wheel odometry (pose of the base frame in ``odom``).
    cmd : TwistSeries or None
        Velocity commands.
    ground_truth : PoseSeries or None
        True pose of the base frame (``map``), for evaluation only.
    laser_pose : (3,) ndarray [m, m, rad]
        Pose of the laser frame in the base frame (``base_scan`` in
        ``base_footprint`` on a TurtleBot3: ``[-0.032, 0, 0]``).
    source : str
        Where the recording came from (a path, or ``"labkit.sim ..."``).
    topics : Mapping[str, int]
        Message count of every topic (or line type) in the source.

    Raises
    ------
    InputError
        If a field has the wrong type or ``laser_pose`` is not a finite ``(3,)``.
    """

    scans: Scans
    odom: PoseSeries | None = None
    cmd: TwistSeries | None = None
    ground_truth: PoseSeries | None = None
    laser_pose: FloatArray = field(default_factory=lambda: np.zeros(3))
    source: str = ""
    topics: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_type(self.scans, Scans, "scans", optional=False)
        _check_type(self.odom, PoseSeries, "odom")
        _check_type(self.cmd, TwistSeries, "cmd")
        _check_type(self.ground_truth, PoseSeries, "ground_truth")
        lp = as_float_array(self.laser_pose, "laser_pose")
        if lp.shape != (3,):
            msg = f"laser_pose must have shape (3,), got {lp.shape}"
            raise InputError(msg)
        lp = lp.copy()
        lp[2] = wrap_angle(lp[2])
        object.__setattr__(self, "laser_pose", _readonly(lp))
        object.__setattr__(self, "source", _text(self.source, "source"))
        object.__setattr__(self, "topics", {str(k): int(v) for k, v in self.topics.items()})


def _check_type(value: Any, cls: type, name: str, *, optional: bool = True) -> None:
    """Raise InputError unless ``value`` is a ``cls`` (or None when optional)."""
    if value is None and optional:
        return
    if not isinstance(value, cls):
        msg = f"{name} must be a {cls.__name__}, got {type(value).__name__}"
        raise InputError(msg)


def interpolate_poses(series: PoseSeries, stamps: Any) -> FloatArray:
    """Poses of a series at arbitrary times, by linear interpolation.

    ``x`` and ``y`` are interpolated linearly; theta along the shorter arc
    (``theta_0 + f * wrap(theta_1 - theta_0)``), then wrapped. Times before the
    first or after the last stamp get the first or last pose (clamped, no
    extrapolation). Between two equal stamps the later pose is used.

    Parameters
    ----------
    series : PoseSeries
    stamps : (M,) array_like of int [ns]
        Query times, in any order.

    Returns
    -------
    (M, 3) ndarray [m, m, rad]

    Raises
    ------
    InputError
        If ``series`` is not a PoseSeries or ``stamps`` are not integer.

    Examples
    --------
    >>> s = PoseSeries(np.array([0, 10]), np.array([[0.0, 0, 3.0], [1.0, 2, -3.0]]))
    >>> np.round(interpolate_poses(s, [-5, 5, 20]), 6).tolist()
    [[0.0, 0.0, 3.0], [0.5, 1.0, -3.141593], [1.0, 2.0, -3.0]]
    """
    _check_type(series, PoseSeries, "series", optional=False)
    t = as_stamps(stamps, "stamps", sorted_=False)
    s, p = series.stamps, series.poses
    if len(s) == 1:
        return np.repeat(p, t.size, axis=0)
    # Straightforward loop: for each t, find i with s[i] <= t < s[i+1] and blend p[i], p[i+1].
    j = np.clip(np.searchsorted(s, t, side="right"), 1, len(s) - 1)
    i = j - 1
    span = (s[j] - s[i]).astype(np.float64)
    frac = np.divide((t - s[i]).astype(np.float64), span, out=np.ones_like(span), where=span > 0)
    frac = np.clip(frac, 0.0, 1.0)
    xy = p[i, :2] + frac[:, None] * (p[j, :2] - p[i, :2])
    theta = wrap_angle(p[i, 2] + frac * angle_diff(p[j, 2], p[i, 2]))
    return np.column_stack([xy, theta])


def twists_at(series: TwistSeries, stamps: Any, timeout: float | None = CMD_TIMEOUT) -> FloatArray:
    """Return the command in force at given times (zero-order hold with a timeout).

    At time ``t`` the robot executes the latest command stamped at or before
    ``t``; if that command is older than ``timeout`` seconds, or there is none
    yet, it stands still (zero twist), as a TurtleBot3 does.

    Parameters
    ----------
    series : TwistSeries
    stamps : (M,) array_like of int [ns]
        Query times, in any order.
    timeout : float or None [s]
        Age after which a command lapses (default :data:`CMD_TIMEOUT`, 0.5 s);
        None holds every command until the next one.

    Returns
    -------
    (M, 3) ndarray [m/s, m/s, rad/s]

    Raises
    ------
    InputError
        If ``series`` is not a TwistSeries, ``stamps`` are not integer or
        ``timeout`` is negative.

    Examples
    --------
    >>> cmd = TwistSeries(np.array([0, 1_000_000_000]), np.array([[0.2, 0, 0], [0, 0, 1.0]]))
    >>> twists_at(cmd, [-1, 0, 400_000_000, 600_000_000, 1_100_000_000]).tolist()
    [[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    """
    _check_type(series, TwistSeries, "series", optional=False)
    t = as_stamps(stamps, "stamps", sorted_=False)
    out = np.zeros((t.size, 3))
    if len(series) == 0:
        return out
    # Straightforward loop: k = last index with series.stamps[k] <= t; zero if none or too old.
    k = np.searchsorted(series.stamps, t, side="right") - 1
    live = k >= 0
    if timeout is not None:
        limit = round(non_negative(timeout, "timeout") * 1e9)
        live &= (t - series.stamps[np.maximum(k, 0)]) <= limit
    out[live] = series.twists[k[live]]
    return out


#: The name :mod:`docs/design.md` gives to :func:`twists_at`.
align_twists = twists_at


def odometry_twists(
    series: PoseSeries,
    exp: Callable[[FloatArray], Any],
    compose: Callable[[FloatArray, FloatArray], Any],
) -> TwistSeries:
    """Body-frame twists that carry each odometry pose to the next.

    For consecutive poses ``p_i, p_{i+1}`` with ``dt = t_{i+1} - t_i > 0`` the
    twist is ``xi_i = Log(p_i^-1 . p_{i+1}) / dt``, so that moving with the
    constant twist ``xi_i`` for ``dt`` from ``p_i`` lands exactly on
    ``p_{i+1}`` (a circular arc, not a chord). It is stamped ``t_i``, the
    start of its interval: ``twists_at(odometry_twists(s), t, timeout=None)``
    gives the velocity in force at ``t``. Intervals of zero length are
    dropped.

    Parameters
    ----------
    series : PoseSeries
        Odometry whose messages carry no (or unreliable) twists.
    exp, compose : callable
        The SE(2) exponential map and composition (:func:`labkit.geometry.se2_exp`
        and :func:`~labkit.geometry.se2_compose`, or a student's): the twist is
        ``se2_log(relative_pose(p_i, p_{i+1}, compose), exp) / dt``.

    Returns
    -------
    TwistSeries
        ``T - 1`` twists or fewer, [m/s, m/s, rad/s].

    Raises
    ------
    InputError
        If ``series`` is not a PoseSeries.

    Examples
    --------
    >>> s = PoseSeries(np.array([0, 500_000_000]), np.array([[0.0, 0, 0], [0.1, 0, 0]]))
    >>> from labkit.geometry import se2_compose, se2_exp
    >>> odometry_twists(s, se2_exp, se2_compose).twists.round(12).tolist()
    [[0.2, 0.0, 0.0]]

    References
    ----------
    Probabilistic Robotics, Section 5.4 (odometry as a velocity measurement
    between two poses); the exact arc is the SE(2) logarithm.
    """
    _check_type(series, PoseSeries, "series", optional=False)
    dt_ns = np.diff(series.stamps)
    keep = dt_ns > 0
    # Straightforward loop: for i with dt > 0: xi = se2_log(relative_pose(p[i], p[i+1])) / dt.
    rel = relative_pose(series.poses[:-1][keep], series.poses[1:][keep], compose)
    twists = se2_log(rel, exp) / (dt_ns[keep].astype(np.float64) * 1e-9)[:, None]
    return TwistSeries(series.stamps[:-1][keep], twists.reshape(-1, 3))
