"""Run a scripted drive in a world and record it as a TurtleBot3 would.

:func:`simulate` steps the robot at 30 Hz (the odometry rate) with exact
arc integration, sends a new ``/cmd_vel`` every third step (10 Hz) and
takes an LDS-01 scan every sixth step (5 Hz). Every stamp is an integer
number of nanoseconds from a fixed start time, and every random number
comes from one ``numpy.random.Generator`` seeded by the caller, so the same
seed gives a bit-identical :class:`~labkit.io.recording.Recording`.

What is recorded (and how :func:`labkit.io.bags.write_bag` names it):

* ``scans`` -> ``/scan`` (``sensor_msgs/LaserScan`` in ``base_scan``),
* ``odom`` -> ``/odom`` and ``/tf`` ``odom -> base_footprint`` (30 Hz),
* ``cmd`` -> ``/cmd_vel`` (10 Hz),
* ``ground_truth`` -> the ground-truth pose topic, ``base_footprint`` in ``map`` (30 Hz),
* ``laser_pose`` -> ``/tf_static`` ``base_footprint -> base_link -> base_scan``.

Each scan is cast from the pose at its stamp (the driver's stamp); the
skew of a real scan taken during a 0.2 s revolution is not modelled.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from labkit._checks import FloatArray, as_float_array, positive
from labkit.errors import InputError
from labkit.io.recording import PoseSeries, Recording, Scans, TwistSeries
from labkit.sim.drives import (
    Action,
    Driver,
    DriverParams,
    Mover,
    Planner,
    check_actions,
    clutter_shapes,
)
from labkit.sim.lidar import LDS01_MOUNT, Lds01, cast_rays
from labkit.sim.robot import BURGER, BurgerParams, DiffDriveRobot
from labkit.sim.worlds import World

__all__ = ["ODOM_HZ", "SimResult", "Scenario", "simulate"]

ODOM_HZ = 30  # physics, odometry and ground-truth rate [Hz]
CMD_EVERY = 3  # 10 Hz
SCAN_EVERY = 6  # 5 Hz
START_NS = 1_700_000_000_000_000_000  # 2023-11-14T22:13:20Z, the stamp of the first message


@dataclass(frozen=True)
class Scenario:
    """Everything that defines a simulated drive apart from the seed.

    Parameters
    ----------
    world : World
    start : (3,) tuple [m, m, rad]
        True start pose of ``base_footprint`` in the map frame.
    actions : tuple of Action
        The scripted drive.
    duration : float [s]
        Upper bound on the recording length (it stops earlier when the actions end).
    movers : tuple of Mover
        Moving clutter not in the map.
    extra_polygons : tuple of (V, 2) ndarray [m]
        Static clutter not in the map (e.g. a box put down after mapping):
        the robot sees it and steers round it.
    lidar : Lds01
    robot : BurgerParams
    driver : DriverParams
    """

    world: World
    start: tuple[float, float, float]
    actions: tuple[Action, ...]
    duration: float
    movers: tuple[Mover, ...] = ()
    extra_polygons: tuple[FloatArray, ...] = ()
    lidar: Lds01 = Lds01()
    robot: BurgerParams = BURGER
    driver: DriverParams = DriverParams()


    @property
    def scene(self) -> World:
        """The world plus the static clutter (what the robot and its lidar meet)."""
        w = self.world
        if not self.extra_polygons:
            return w
        return World(
            name=f"{w.name}+clutter",
            polygons=w.polygons + tuple(self.extra_polygons),
            circles=w.circles,
            polygon_reflectivity=np.r_[
                w.polygon_reflectivity, np.full(len(self.extra_polygons), 0.5)
            ],
            circle_reflectivity=w.circle_reflectivity,
            map_origin=w.map_origin,
            map_size=w.map_size,
            places=w.places,
        )


@dataclass(frozen=True)
class SimResult:
    """A simulated drive: the recording plus what only the simulator knows.

    Parameters
    ----------
    recording : Recording
    true_ranges : (T, K) ndarray of float32 [m]
        Exact ranges of every scan (``range_max`` where nothing was hit),
        including the clutter, before noise and dropouts.
    clutter_hit : (T, K) ndarray of bool
        Beams whose first hit was a mover or extra clutter.
    kidnap_stamps : (J,) ndarray of int64 [ns]
        When the robot was carried away.
    wheel_radii : (2,) ndarray [m]
        True left and right wheel radii of this run.
    """

    recording: Recording
    true_ranges: np.ndarray
    clutter_hit: np.ndarray
    kidnap_stamps: np.ndarray
    wheel_radii: FloatArray


def _stamp(k: int) -> int:
    """Stamp [ns] of physics step ``k`` (exact integer arithmetic)."""
    return START_NS + (k * 1_000_000_000) // ODOM_HZ


def simulate(scenario: Scenario, seed: int) -> SimResult:
    """Drive a scenario and record scans, odometry, commands and ground truth.

    Parameters
    ----------
    scenario : Scenario
    seed : int
        Seed of the one ``numpy.random.default_rng`` behind every random draw.

    Returns
    -------
    SimResult

    Raises
    ------
    InputError
        If the start pose is not free, the duration is not positive or an
        action cannot be driven.
    """
    duration = positive(scenario.duration, "duration")
    start = as_float_array(scenario.start, "start")
    if start.shape != (3,):
        msg = f"start must have shape (3,), got {start.shape}"
        raise InputError(msg)
    world = scenario.scene
    if float(world.clearance(start[:2])) <= scenario.robot.footprint_radius:
        msg = f"start {start.tolist()} is not free in world {world.name!r}"
        raise InputError(msg)
    check_actions(list(scenario.actions))
    rng = np.random.default_rng(seed)
    robot = DiffDriveRobot(start, rng=rng, params=scenario.robot)
    planner = Planner(world, inflation=scenario.robot.footprint_radius + 0.07)
    driver = Driver(planner, list(scenario.actions), rng, scenario.driver)
    return _run(scenario, duration, robot, driver, rng)


def _run(
    scenario: Scenario,
    duration: float,
    robot: DiffDriveRobot,
    driver: Driver,
    rng: np.random.Generator,
) -> SimResult:
    """Run the 30 Hz loop: command (10 Hz), scan (5 Hz), robot step, log."""
    world, lidar = scenario.scene, scenario.lidar
    seg_static, circ_static = world.segments, world.circles
    dt = 1.0 / ODOM_HZ
    n_steps = int(np.floor(duration * ODOM_HZ + 1e-9))
    log = _Log()
    v_cmd, w_cmd = 0.0, 0.0

    def is_free(p: FloatArray) -> bool:
        return float(world.clearance(p[:2])) > robot.params.footprint_radius

    for k in range(n_steps + 1):
        t = k * dt
        stamp = _stamp(k)
        movers = clutter_shapes(scenario.movers, t)
        log.pose(stamp, robot)
        if k % SCAN_EVERY == 0:
            segs = np.vstack([seg_static, movers[0]])
            circs = np.vstack([circ_static, movers[1]])
            sensor = _compose(robot.pose, np.array([LDS01_MOUNT[0], LDS01_MOUNT[1], 0.0]))
            true_r, cos_i, hit = cast_rays(sensor, lidar.angles, segs, circs, lidar.range_max + 0.5)
            refl, clutter = _hit_info(scenario.world, world, hit, len(segs), len(circs))
            ranges, inten = lidar.measure(true_r, cos_i, refl, rng)
            log.scan(stamp, ranges, inten, np.minimum(true_r, lidar.range_max), clutter)
        if k == n_steps or (driver.done and k % CMD_EVERY == 0):
            break
        if k % CMD_EVERY == 0:
            v_cmd, w_cmd = driver.command(CMD_EVERY * dt, robot.pose, movers)
            log.cmd.append((stamp, v_cmd, w_cmd))
            if driver.pending_kidnap is not None:
                robot.pose = np.array(driver.pending_kidnap, dtype=np.float64)
                robot.wheel_speed = np.zeros(2)
                driver.pending_kidnap = None
                log.kidnap.append(stamp)
        robot.step(v_cmd, w_cmd, dt, is_free)
    return log.package(scenario, robot)


def _compose(pose: FloatArray, offset: FloatArray) -> FloatArray:
    """``pose . offset`` for single poses (sensor pose from base pose)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.array(
        [pose[0] + c * offset[0] - s * offset[1], pose[1] + s * offset[0] + c * offset[1],
         pose[2] + offset[2]]
    )


def _hit_info(
    world: World, scene: World, hit: np.ndarray, n_seg: int, n_circ: int
) -> tuple[FloatArray, np.ndarray]:
    """Reflectivity and clutter flag of each beam's first hit.

    Shapes are ordered world, extra clutter, movers (segments first, then
    circles, as in :func:`cast_rays`); movers get reflectivity 0.5. A beam
    that hit nothing indexes a trailing sentinel (``hit == -1``).
    """
    seg_refl = np.full(n_seg, 0.5)
    seg_refl[: len(scene.segments)] = scene.segment_reflectivity
    circ_refl = np.full(n_circ, 0.5)
    circ_refl[: len(scene.circles)] = scene.circle_reflectivity
    refl_all = np.concatenate([seg_refl, circ_refl, [0.5]])
    is_world = np.concatenate(
        [np.arange(n_seg) < len(world.segments), np.arange(n_circ) < len(world.circles), [True]]
    )
    return refl_all[hit], ~is_world[hit]


@dataclass
class _Log:
    """Lists the loop appends to, turned into arrays by :meth:`package`."""

    pose_t: list[int] = field(default_factory=list)
    odom: list[FloatArray] = field(default_factory=list)
    odom_tw: list[FloatArray] = field(default_factory=list)
    gt: list[FloatArray] = field(default_factory=list)
    gt_tw: list[FloatArray] = field(default_factory=list)
    scan_t: list[int] = field(default_factory=list)
    ranges: list[np.ndarray] = field(default_factory=list)
    inten: list[np.ndarray] = field(default_factory=list)
    true_r: list[np.ndarray] = field(default_factory=list)
    clutter: list[np.ndarray] = field(default_factory=list)
    cmd: list[tuple[int, float, float]] = field(default_factory=list)
    kidnap: list[int] = field(default_factory=list)

    def pose(self, stamp: int, robot: DiffDriveRobot) -> None:
        self.pose_t.append(stamp)
        self.odom.append(robot.odom_pose.copy())
        self.odom_tw.append(robot.odom_twist.copy())
        self.gt.append(robot.pose.copy())
        self.gt_tw.append(robot.true_twist.copy())

    def scan(
        self, stamp: int, ranges: np.ndarray, inten: np.ndarray, true_r: FloatArray,
        clutter: np.ndarray,
    ) -> None:
        self.scan_t.append(stamp)
        self.ranges.append(ranges)
        self.inten.append(inten)
        self.true_r.append(true_r.astype(np.float32))
        self.clutter.append(clutter)

    def package(self, scenario: Scenario, robot: DiffDriveRobot) -> SimResult:
        lidar = scenario.lidar
        period = 1.0 / lidar.rate_hz
        scans = Scans(
            np.array(self.scan_t, dtype=np.int64), np.array(self.ranges, dtype=np.float32),
            angle_min=0.0, angle_increment=lidar.angle_increment, range_min=lidar.range_min,
            range_max=lidar.range_max, frame_id="base_scan",
            intensities=np.array(self.inten, dtype=np.float32),
            scan_time=period, time_increment=period / lidar.n_beams,
        )
        stamps = np.array(self.pose_t, dtype=np.int64)
        odom = PoseSeries(
            stamps, np.array(self.odom), np.array(self.odom_tw), "odom", "base_footprint"
        )
        gt = PoseSeries(stamps, np.array(self.gt), np.array(self.gt_tw), "map", "base_footprint")
        cmd_arr = np.array(self.cmd, dtype=np.float64).reshape(-1, 3)
        cmd = TwistSeries(
            np.array([c[0] for c in self.cmd], dtype=np.int64),
            np.column_stack([cmd_arr[:, 1], np.zeros(len(cmd_arr)), cmd_arr[:, 2]]),
        )
        rec = Recording(
            scans=scans, odom=odom, cmd=cmd, ground_truth=gt,
            laser_pose=np.array([LDS01_MOUNT[0], LDS01_MOUNT[1], 0.0]),
            source=f"labkit.sim world={scenario.world.name}",
        )
        return SimResult(
            recording=rec,
            true_ranges=np.array(self.true_r, dtype=np.float32),
            clutter_hit=np.array(self.clutter, dtype=bool),
            kidnap_stamps=np.array(self.kidnap, dtype=np.int64),
            wheel_radii=robot.true_radius.copy(),
        )
