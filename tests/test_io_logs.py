"""Tests of labkit.io.logs: CMU Wean Hall logs and map, CARMEN FLASER logs."""

from __future__ import annotations

import gzip
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from labkit.errors import InputError, LogFormatError, MapFormatError
from labkit.geometry import angle_diff, relative_pose, se2_compose
from labkit.io.logs import (
    CARMEN_RANGE_MAX,
    WEAN_RANGE_MAX,
    read_carmen_log,
    read_wean_log,
    read_wean_map,
)
from labkit.io.recording import interpolate_poses

MS = 1_000_000


def write(path: Path, text: str, *, gz: bool = False) -> Path:
    if gz:
        path.write_bytes(gzip.compress(text.encode()))
    else:
        path.write_text(text)
    return path


def wean_l(x: float, y: float, th: float, ranges: list[float], ts: str) -> str:
    laser = (x + 25 * np.cos(th), y + 25 * np.sin(th), th)
    values = [x, y, th, *laser, *ranges]
    return "L " + " ".join(f"{v:.6f}" for v in values) + f" {ts}\n"


WEAN = (
    "O 100.0 -50.0 0.5 0.010000\n"
    + wean_l(110.0, -40.0, 0.6, [float(r) for r in range(100, 280)], "0.025466")
    + "O 120.0 -30.0 0.7 0.040000\n"
    + wean_l(130.0, -20.0, 0.8, [8183.0] * 180, "1.5")
)


# --------------------------------------------------------------------------- Wean log


@pytest.mark.parametrize("gz", [False, True])
def test_wean_log_in_si_units(tmp_path: Path, gz: bool) -> None:
    """Are Wean lines converted from cm to m, seconds to exact ns, beams from -pi/2 at 1 deg?"""
    rec = read_wean_log(write(tmp_path / ("w.log.gz" if gz else "w.log"), WEAN, gz=gz))
    s = rec.scans
    assert_array_equal(s.stamps, [25_466_000, 1_500_000_000])
    assert_allclose(s.ranges[0], np.arange(100, 280) / 100.0, rtol=1e-7)
    assert s.ranges.dtype == np.float32
    assert_allclose(s.angles[[0, 90, 179]], np.deg2rad([-90.0, 0.0, 89.0]), atol=1e-12)
    assert (s.range_max, s.range_min) == (WEAN_RANGE_MAX, 0.0)
    assert s.ranges[1, 0] == pytest.approx(WEAN_RANGE_MAX)
    assert_allclose(rec.laser_pose, [0.25, 0.0, 0.0])
    assert rec.topics == {"O": 2, "L": 2}


def test_wean_odometry_merges_o_and_l_poses_by_time(tmp_path: Path) -> None:
    """Does odometry hold the O and the L robot poses in time order, known exactly at each scan?"""
    rec = read_wean_log(write(tmp_path / "w.log", WEAN))
    odom = rec.odom
    assert odom is not None
    assert_array_equal(odom.stamps, [10 * MS, 25_466_000, 40 * MS, 1_500_000_000])
    assert_allclose(
        odom.poses,
        [[1.0, -0.5, 0.5], [1.1, -0.4, 0.6], [1.2, -0.3, 0.7], [1.3, -0.2, 0.8]],
        atol=1e-12,
    )
    assert_allclose(interpolate_poses(odom, rec.scans.stamps), odom.poses[[1, 3]], atol=1e-12)
    assert odom.twists is None


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ("O 1 2 3\n", r"w\.log:2: an 'O' line has 5 fields, got 4"),
        ("X 1 2 3 4\n", r"w\.log:2: unknown line type 'X'"),
        ("O 1 2 abc 4\n", r"w\.log:2: expected numbers"),
        ("O 1 2 nan 4\n", r"w\.log:2: non-finite"),
        ("O 1 2 3 4s\n", r"w\.log:2: bad timestamp '4s'"),
    ],
)
def test_wean_malformed_line_names_file_and_line(tmp_path: Path, bad: str, match: str) -> None:
    """Is a malformed line in the middle a LogFormatError with file and line number?"""
    lines = WEAN.splitlines(keepends=True)
    with pytest.raises(LogFormatError, match=match):
        read_wean_log(write(tmp_path / "w.log", lines[0] + bad + "".join(lines[1:])))


def test_wean_truncated_last_line_is_skipped(tmp_path: Path) -> None:
    """Is a cut final line (no newline) skipped and noted in source, but not a cut middle line?"""
    cut = WEAN[:-40]  # the last L line loses its tail
    rec = read_wean_log(write(tmp_path / "w.log", cut))
    assert len(rec.scans) == 1
    assert rec.source.endswith("(truncated last line skipped)")
    assert rec.topics == {"O": 2, "L": 1}
    with pytest.raises(LogFormatError, match=r"w2\.log:4:"):
        read_wean_log(write(tmp_path / "w2.log", cut + "\n"))  # terminated: a real error


def test_wean_cut_gzip_drops_the_partial_line(tmp_path: Path) -> None:
    """Is the partial last line of a gzip stream that ends early dropped even if it parses?"""
    text = WEAN + "O 140.0 -10.0 0.9 2.123456\n"
    data = gzip.compress(text.encode())
    full = read_wean_log(write(tmp_path / "full.log.gz", text, gz=True))
    assert full.odom is not None
    assert len(full.odom) == 5
    (tmp_path / "cut.log.gz").write_bytes(data[:-12])  # loses the trailer and a few bytes
    rec = read_wean_log(tmp_path / "cut.log.gz")
    assert rec.odom is not None
    assert len(rec.odom) == 4
    assert "truncated" in rec.source


def test_wean_log_without_scans_or_file_is_refused(tmp_path: Path) -> None:
    """Are a missing file and a log with no L line LogFormatErrors?"""
    with pytest.raises(LogFormatError, match="does not exist"):
        read_wean_log(tmp_path / "absent.log")
    with pytest.raises(LogFormatError, match="no laser"):
        read_wean_log(write(tmp_path / "o.log", "O 1 2 3 4\n"))
    (tmp_path / "bin.log").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(LogFormatError, match="not an ASCII"):
        read_wean_log(tmp_path / "bin.log")


# --------------------------------------------------------------------------- Wean map

MAP_HEADER = (
    "robot_specifications->global_mapsize_x                 300\n"
    "robot_specifications->global_mapsize_y                 200\n"
    "robot_specifications->resolution                       10\n"
    "robot_specifications->autoshifted_x                    0\n"
    "robot_specifications->autoshifted_y                    0\n"
    "\n"
    "global_map[0]: 3 2\n"
)


def test_wean_map_is_transposed_and_inverted(tmp_path: Path) -> None:
    """Is file line x, value y stored at [row=y, col=x] as occupancy 100 (1 - value), -1 unknown?"""
    body = "1.0 0.0\n-1.000 0.25\n0.5 0.9\n"  # lines x = 0, 1, 2; values y = 0, 1
    grid = read_wean_map(write(tmp_path / "m.dat", MAP_HEADER + body))
    assert grid.shape == (2, 3)
    assert_array_equal(grid.data, [[0, -1, 50], [100, 75, 10]])
    assert grid.resolution == pytest.approx(0.1)
    assert_allclose(grid.origin, 0.0)
    assert_array_equal(grid.to_cell([[0.25, 0.15]]), [[1, 2]])  # x = 0.25 m is column 2


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (MAP_HEADER + "1 0\n0 1\n", "expected 3 map lines"),
        (MAP_HEADER + "1 0\n0\n1 1\n", "map line 2 of 3 has 1 values"),
        (MAP_HEADER + "1 0\n0 1.5\n1 1\n", r"in \[0, 1\]"),
        (MAP_HEADER + "1 0\n0 x\n1 1\n", "numbers"),
        (MAP_HEADER.replace("resolution", "res"), "resolution"),
        (MAP_HEADER.replace("global_map[0]: 3 2", "global_map[0]: 3"), "size_x size_y"),
        ("hello\n", "unexpected header line"),
        ("robot_specifications->resolution 10\n", "no 'global_map"),
    ],
)
def test_wean_map_format_errors(tmp_path: Path, text: str, match: str) -> None:
    """Is each malformed map a MapFormatError saying what is wrong?"""
    with pytest.raises(MapFormatError, match=match):
        read_wean_map(write(tmp_path / "m.dat", text))
    with pytest.raises(MapFormatError, match="does not exist"):
        read_wean_map(tmp_path / "absent.dat")


# --------------------------------------------------------------------------- CARMEN


def flaser(
    ranges: list[float],
    laser: tuple[float, float, float],
    odom: tuple[float, float, float],
    ts: str,
) -> str:
    values = " ".join(str(v) for v in [*ranges, *laser, *odom])
    return f"FLASER {len(ranges)} {values} {ts} pippo {ts}\n"


def test_carmen_flaser_lines(tmp_path: Path) -> None:
    """Are ranges, stamps, corrected and odometry poses and counts read from FLASER lines?"""
    text = (
        "# comment\nODOM 0 0 0 0 0 0 0.1 pippo 0.1\n"
        + flaser([1.0] * 181, (1.0, 2.0, 0.5), (1.1, 2.1, 0.6), "21.0199")
        + "NEFF 3\n"
        + flaser([2.0] * 181, (1.5, 2.5, -3.0), (1.6, 2.6, -2.9), "1.13486e+09")
    )
    rec = read_carmen_log(write(tmp_path / "c.log.gz", text, gz=True))
    s = rec.scans
    assert_array_equal(s.stamps, [21_019_900_000, 1_134_860_000_000_000_000])
    assert s.n_beams == 181
    assert_allclose(s.angles[[0, 90, 180]], [-np.pi / 2, 0.0, np.pi / 2], atol=1e-12)
    assert s.range_max == CARMEN_RANGE_MAX
    gt, odom = rec.ground_truth, rec.odom
    assert gt is not None
    assert odom is not None
    assert_allclose(gt.poses, [[1.0, 2.0, 0.5], [1.5, 2.5, -3.0]], atol=1e-12)
    assert_allclose(odom.poses, [[1.1, 2.1, 0.6], [1.6, 2.6, -2.9]], atol=1e-12)
    assert (gt.frame_id, odom.frame_id) == ("map", "odom")
    assert rec.topics == {"#": 1, "ODOM": 1, "FLASER": 2, "NEFF": 1}


@pytest.mark.parametrize(
    ("n", "params", "kw", "increment"),
    [
        (180, "", {}, np.pi / 180),  # 180 beams at 1 deg stop short of +90 deg
        (361, "", {}, np.pi / 360),  # 361 beams include both ends
        (361, "PARAM laser_front_laser_resolution 0.25 b21 0\n", {}, np.deg2rad(0.25)),
        (100, "", {"fov": np.pi / 2, "angle_increment": 0.01}, 0.01),
    ],
)
def test_carmen_beam_angles(
    tmp_path: Path, n: int, params: str, kw: dict[str, float], increment: float
) -> None:
    """Is the angle increment taken from the arguments, then PARAM, then the beam count?"""
    text = params + flaser([1.0] * n, (0, 0, 0), (0, 0, 0), "1.0")
    s = read_carmen_log(write(tmp_path / "c.log", text), **kw).scans  # type: ignore[arg-type]
    assert s.angle_increment == pytest.approx(increment, rel=1e-12)
    assert s.angle_min == pytest.approx(-kw.get("fov", np.pi) / 2, rel=1e-12)


def test_carmen_laser_offset_moves_the_base_pose(tmp_path: Path) -> None:
    """With a front-laser offset, is the base pose the laser pose moved back along its heading?"""
    text = (
        "PARAM robot_frontlaser_offset 0.2 nohost 0\nPARAM robot_front_laser_max 30 nohost 0\n"
        + flaser([1.0] * 180, (1.0, 1.0, np.pi / 2), (0, 0, 0), "5")
    )
    rec = read_carmen_log(write(tmp_path / "c.log", text))
    assert rec.ground_truth is not None
    assert_allclose(rec.laser_pose, [0.2, 0.0, 0.0])
    assert_allclose(rec.ground_truth.poses, [[1.0, 0.8, np.pi / 2]], atol=1e-12)
    assert rec.scans.range_max == 30.0


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ("FLASER 3 1 2 3 0 0 0 0 0 0 1.0 pippo\n", r"c\.log:2: FLASER with 3 readings has 14"),
        ("FLASER x\n", r"c\.log:2: FLASER needs a reading count"),
        ("FLASER 4 1 2 3 4 0 0 0 0 0 0 1.0 pippo 1.0\n", r"c\.log:2: 4 readings, but the first"),
        ("FLASER 3 1 2 y 0 0 0 0 0 0 1.0 pippo 1.0\n", r"c\.log:2: expected numbers"),
    ],
)
def test_carmen_malformed_lines(tmp_path: Path, bad: str, match: str) -> None:
    """Is a malformed FLASER line a LogFormatError naming file and line?"""
    text = flaser([1.0, 2.0, 3.0], (0, 0, 0), (0, 0, 0), "1.0") + bad + "NEFF 1\n"
    with pytest.raises(LogFormatError, match=match):
        read_carmen_log(write(tmp_path / "c.log", text))


def test_carmen_refuses_bad_arguments_and_empty_logs(tmp_path: Path) -> None:
    """Are a log without FLASER lines and a non-positive range_max refused?"""
    path = write(tmp_path / "c.log", "ODOM 0 0 0 0 0 0 0.1 pippo 0.1\n")
    with pytest.raises(LogFormatError, match="no FLASER"):
        read_carmen_log(path)
    with pytest.raises(InputError, match="range_max"):
        read_carmen_log(path, range_max=0.0)
    bad = write(
        tmp_path / "p.log",
        "PARAM robot_front_laser_max fifty h 0\n" + flaser([1.0], (0, 0, 0), (0, 0, 0), "1"),
    )
    with pytest.raises(LogFormatError, match="robot_front_laser_max must be a number"):
        read_carmen_log(bad)


# --------------------------------------------------------------------------- real logs


def raw_l_lines(path: Path) -> np.ndarray:
    """Independent parse of the L lines: (T, 187) floats in cm / rad."""
    with gzip.open(path, "rt") as f:
        return np.array(
            [[float(v) for v in line.split()[1:]] for line in f if line.startswith("L")]
        )


@pytest.mark.real_data
def test_real_wean_log(shared_datasets: Path) -> None:
    """Does robotdata1 read with its line counts, 180 beams and its L lines' 25 cm laser offset?"""
    path = shared_datasets / "cmu-wean-hall/log/robotdata1.log.gz"
    rec = read_wean_log(path)
    assert rec.topics == {"O": 1505, "L": 713}
    assert (len(rec.scans), rec.scans.n_beams) == (713, 180)
    raw = raw_l_lines(path)
    robot, laser = raw[:, 0:3] * [0.01, 0.01, 1], raw[:, 3:6] * [0.01, 0.01, 1]
    offset = relative_pose(robot, laser, se2_compose)
    assert_allclose(offset[:, 0], rec.laser_pose[0], atol=0.01)
    assert_allclose(offset[:, 1:], 0.0, atol=0.01)
    assert_allclose(rec.scans.ranges, raw[:, 6:186] / 100.0, rtol=1e-6)
    assert rec.odom is not None
    at_scans = interpolate_poses(rec.odom, rec.scans.stamps)
    assert_allclose(at_scans[:, :2], robot[:, :2], atol=1e-9)
    assert_allclose(angle_diff(at_scans[:, 2], robot[:, 2]), 0.0, atol=1e-9)


@pytest.mark.real_data
def test_real_wean_map_has_thin_occupied_walls(shared_datasets: Path) -> None:
    """Do walls come out occupied: thin occupied lines beside wide free corridors?"""
    grid = read_wean_map(shared_datasets / "cmu-wean-hall/map/wean.dat.gz")
    assert grid.shape == (800, 800)
    assert grid.resolution == pytest.approx(0.1)
    kernel = np.ones((5, 5), np.uint8)
    survive = {
        name: cv2.erode(m.astype(np.uint8), kernel).sum() / m.sum()
        for name, m in (("occupied", grid.occupied), ("free", grid.free))
    }
    assert grid.free.sum() > 2 * grid.occupied.sum()
    assert survive["occupied"] < 0.35  # walls are a few cells thick
    assert survive["free"] > 0.5  # corridors are wide
    assert 0.5 < grid.unknown.mean() < 0.9


@pytest.mark.real_data
@pytest.mark.parametrize(
    ("name", "n_scans", "n_beams", "res_deg"),
    [("intel", 910, 180, 1.0), ("aces", 440, 180, 1.0), ("csail", 406, 361, 0.5)],
)
def test_real_carmen_logs(
    shared_datasets: Path, name: str, n_scans: int, n_beams: int, res_deg: float
) -> None:
    """Do the corrected CARMEN logs read with their counts, 180-deg beams and sorted stamps?"""
    rec = read_carmen_log(shared_datasets / f"carmen-corrected/{name}-corrected.log.gz")
    assert (len(rec.scans), rec.scans.n_beams) == (n_scans, n_beams)
    assert np.rad2deg(rec.scans.angle_increment) == pytest.approx(res_deg)
    assert rec.ground_truth is not None
    assert rec.odom is not None
    assert np.all(np.diff(rec.scans.stamps) >= 0)
    # the "corrected" logs carry the corrected pose in both fields
    assert_allclose(rec.ground_truth.poses, rec.odom.poses, atol=1e-12)
    assert np.all(rec.scans.ranges > 0)


def robotlaser1(
    ranges: list[float],
    laser: tuple[float, float, float],
    robot: tuple[float, float, float],
    ts: str,
    *,
    start: float = -np.pi / 2,
    res: float = np.pi / 180,
    max_range: float = 40.0,
    remissions: int = 0,
) -> str:
    """A ROBOTLASER1 line as CARMEN's logger writes it (carmen/src/logtools/writelog.c)."""
    head = f"ROBOTLASER1 0 {start!r} {res * (len(ranges) - 1)!r} {res!r} {max_range} 0.01 0"
    rem = " ".join(["0.5"] * remissions)
    values = " ".join(str(v) for v in [*laser, *robot])
    rest = f"{values} 0.1 0.2 0.3 0.4 0.5 {ts} pippo {ts}"
    return f"{head} {len(ranges)} {' '.join(map(str, ranges))} {remissions} {rem} {rest}\n"


def test_carmen_robotlaser1_lines_read_like_flaser(tmp_path: Path) -> None:
    """Are ROBOTLASER1 lines (newer CARMEN logs) read like FLASER lines: ranges, stamps, laser
    pose as the corrected pose (moved back by the offset), robot pose as odometry, with the
    line's own start angle, resolution and maximum range?"""
    text = (
        "PARAM robot_frontlaser_offset 0.1 nohost 0\n"
        + robotlaser1([1.0] * 361, (1.0, 2.0, 0.0), (0.9, 2.0, 0.0), "3.5", res=np.pi / 360)
        + "ODOM 0 0 0 0 0 0 4.0 pippo 4.0\n"
        + robotlaser1([2.0] * 361, (1.0, 1.0, np.pi / 2), (1.0, 0.9, np.pi / 2), "4.25",
                      res=np.pi / 360, remissions=361)
    )  # fmt: skip
    rec = read_carmen_log(write(tmp_path / "rl.log", text))
    s = rec.scans
    assert_array_equal(s.stamps, [3_500_000_000, 4_250_000_000])
    assert s.n_beams == 361
    assert s.angle_min == pytest.approx(-np.pi / 2, rel=1e-12)
    assert s.angle_increment == pytest.approx(np.pi / 360, rel=1e-12)
    assert s.range_max == 40.0
    assert_allclose(s.ranges[1], 2.0)
    assert rec.ground_truth is not None
    assert rec.odom is not None
    assert_allclose(rec.ground_truth.poses, [[0.9, 2.0, 0.0], [1.0, 0.9, np.pi / 2]], atol=1e-12)
    assert_allclose(rec.odom.poses, [[0.9, 2.0, 0.0], [1.0, 0.9, np.pi / 2]], atol=1e-12)
    assert rec.topics == {"PARAM": 1, "ROBOTLASER1": 2, "ODOM": 1}


def test_carmen_log_with_both_line_types_reads_flaser(tmp_path: Path) -> None:
    """With FLASER and ROBOTLASER1 lines for the same scans, are the FLASER lines read?"""
    text = robotlaser1([3.0] * 5, (0, 0, 0), (0, 0, 0), "1.0") + flaser(
        [1.0] * 180, (0, 0, 0), (0, 0, 0), "1.0"
    )
    assert read_carmen_log(write(tmp_path / "c.log", text)).scans.n_beams == 180


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ("ROBOTLASER1 0 -1.57 3.14 0.01 40 0.01 0 x\n", r"c\.log:1: ROBOTLASER1 needs reading"),
        ("ROBOTLASER1 0 -1.57 3.14 0.01 40 0.01 0 2 1 1 0 0 0\n", r"c\.log:1: .*has 26 fields"),
    ],
)
def test_carmen_malformed_robotlaser1(tmp_path: Path, bad: str, match: str) -> None:
    """Is a malformed ROBOTLASER1 line a LogFormatError naming file and line?"""
    with pytest.raises(LogFormatError, match=match):
        read_carmen_log(write(tmp_path / "c.log", bad + "NEFF 1\n"))
