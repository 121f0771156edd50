"""Tests of labkit.sim: worlds, LDS-01 model, robot, drives and recordings.

Oracles: analytic ranges and distances, a dense point-sampling ray march, a
plain numpy point-to-segment distance, labkit.geometry's se2_exp and
labkit.motion's wheel kinematics, and chi-square / binomial bounds for the
noise statistics.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from labkit.errors import InputError
from labkit.geometry import se2_compose, se2_exp
from labkit.grid import OccupancyGrid
from labkit.motion import wheel_speeds_to_twist
from labkit.sim import (
    BURGER,
    BurgerParams,
    Lds01,
    Mover,
    Planner,
    Scenario,
    SimResult,
    World,
    arena,
    cast_rays,
    get_scenario,
    get_world,
    goto,
    house,
    kidnap,
    map_agreement,
    pause,
    simulate,
    spin,
)
from labkit.sim.drives import ANG_STEP, LIN_STEP
from labkit.sim.robot import DiffDriveRobot, integrate_arc, wheels_to_twist
from labkit.sim.worlds import rect

NS = 1_000_000_000


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def short_drive() -> Scenario:
    """A 20 s arena drive with a walking person, shared by the recording tests."""
    return Scenario(
        world=arena(),
        start=(0.0, -0.55, 0.0),
        actions=(goto(1.65, -0.85), goto(1.65, 0.85), spin(np.pi)),
        duration=20.0,
        movers=(Mover("person", ((0.9, -0.55), (0.9, 0.55)), 0.3),),
    )


@pytest.fixture(scope="module")
def short_result(short_drive: Scenario) -> SimResult:
    return simulate(short_drive, seed=7)


def _square_world() -> World:
    """One 1 m square at [1, 2] x [-0.5, 0.5] and one disc of radius 0.5 at (0, 2)."""
    return World(
        name="square",
        polygons=(rect(1.0, -0.5, 2.0, 0.5),),
        circles=np.array([[0.0, 2.0, 0.5]]),
        polygon_reflectivity=np.array([0.8]),
        circle_reflectivity=np.array([0.5]),
        map_origin=np.array([-1.0, -1.0, 0.0]),
        map_size=np.array([4.0, 4.0]),
        places={"origin": np.zeros(3)},
    )


# --------------------------------------------------------------------------- worlds
def test_arena_has_the_turtlebot3_world_layout() -> None:
    """Does the arena have 9 pillars on a 1.1 m grid and flats 4.5 m apart?"""
    w = arena()
    assert len(w.circles) == 9
    assert_allclose(np.sort(np.unique(w.circles[:, 0])), [-1.1, 0.0, 1.1], atol=1e-12)
    # a ray between the pillar rows meets the east and west flats at x = +-2.25
    r, _, _ = cast_rays([0.0, 0.55, 0.0], [0.0, np.pi], w.segments, w.circles, 10.0)
    assert_allclose(r, [2.25, 2.25], atol=1e-9)


def test_arena_is_not_symmetric_under_a_half_turn() -> None:
    """Does a 180-degree rotation of the arena change its occupancy (asymmetric features)?"""
    occ = arena().occupancy(0.05)
    assert occ.shape == (120, 120)
    assert np.sum(occ != occ[::-1, ::-1]) > 50
    assert np.sum(occ != occ[:, ::-1]) > 50
    assert np.sum(occ != occ[::-1, :]) > 50


def test_house_rooms_are_connected_through_doors() -> None:
    """Can the planner reach every room of the house from the living room?"""
    w = house()
    planner = Planner(w)
    for name, place in w.places.items():
        path = planner.plan(w.places["living"][:2], place[:2])
        assert len(path) > 1, name
        assert np.all(w.clearance(path[1:]) > BURGER.footprint_radius), name


def test_occupancy_matches_point_membership_at_cell_centres() -> None:
    """With one sample per cell, is a cell occupied exactly when its centre is inside a shape?"""
    w = house()
    occ = w.occupancy(0.05, supersample=1)
    h, wd = occ.shape
    cols, rows = np.meshgrid(np.arange(wd), np.arange(h))
    centres = w.map_origin[:2] + (np.stack([cols, rows], axis=-1) + 0.5) * 0.05
    assert_array_equal(occ, w.contains_point(centres))


def test_occupancy_area_matches_the_analytic_area() -> None:
    """Does the 0.01 m occupancy cover the shapes' area, within one cell of their perimeter?"""
    w = _square_world()
    occ = w.occupancy(0.01, supersample=1)
    area = occ.sum() * 0.01**2
    exact = 1.0 + np.pi * 0.25
    perimeter = 4.0 + np.pi
    assert abs(area - exact) < 0.01 * perimeter


def test_supersampled_occupancy_contains_the_fine_one() -> None:
    """Is every 0.05 m cell holding an occupied 0.01 m sample marked occupied?"""
    w = arena()
    fine = w.occupancy(0.01, supersample=1).reshape(120, 5, 120, 5).any(axis=(1, 3))
    assert_array_equal(w.occupancy(0.05, supersample=5), fine)


def _clearance_oracle(world: World, p: np.ndarray) -> np.ndarray:
    seg = world.segments
    a, b = seg[:, :2], seg[:, 2:]
    ab = b - a
    t = np.clip(np.einsum("psk,sk->ps", p[:, None] - a, ab) / np.sum(ab * ab, axis=1), 0, 1)
    d_seg = np.linalg.norm(p[:, None] - (a + t[..., None] * ab), axis=-1).min(axis=1)
    c = world.circles
    d_circ = np.abs(np.linalg.norm(p[:, None] - c[:, :2], axis=-1) - c[:, 2]).min(axis=1)
    d = np.minimum(d_seg, d_circ)
    return np.where(world.contains_point(p), -d, d)


def test_clearance_matches_a_numpy_oracle(rng: np.random.Generator) -> None:
    """Is the signed clearance the exact distance to the nearest surface, negative inside?"""
    for w in (arena(), house()):
        p = w.map_origin[:2] + rng.random((500, 2)) * w.map_size
        assert_allclose(w.clearance(p), _clearance_oracle(w, p), atol=1e-12)
    assert_allclose(arena().clearance([[0.0, 0.55]]), [0.4], atol=1e-12)


def test_true_grid_marks_the_outside_unknown() -> None:
    """Is the free space outside the outer walls unknown, and the inside free?"""
    g = arena().true_grid()
    assert g.unknown[0, 0]
    assert g.unknown[-1, -1]
    assert g.free[71, 60]
    assert g.occupied[60, 60]
    assert not np.any(g.unknown & arena().occupancy())
    hg = house().true_grid()
    row, col = hg.to_cell([4.0, 3.55])
    assert hg.free[row, col]
    assert hg.unknown[0, 0]


def test_map_agreement_counts_cells() -> None:
    """Does map_agreement count flipped cells among those both maps call known?"""
    w = arena()
    truth = w.true_grid()
    assert map_agreement(truth, w).fraction == 1.0
    data = truth.data.copy()
    free = np.argwhere(truth.free)[:40]
    data[free[:, 0], free[:, 1]] = 100
    data[0:5, 0:5] = 100  # outside the arena: not compared
    occ = np.argwhere(truth.occupied)[:10]
    data[occ[:, 0], occ[:, 1]] = -1  # unknown in the map: not compared
    a = map_agreement(OccupancyGrid(data, 0.05, truth.origin), "arena")
    n = int((truth.free | truth.occupied).sum()) - 10
    assert (a.n_compared, a.false_occupied, a.false_free) == (n, 40, 0)
    assert_allclose(a.fraction, (n - 40) / n, rtol=1e-12)
    with pytest.raises(InputError, match="grid must be an OccupancyGrid"):
        map_agreement(truth.data, w)


def test_unknown_world_is_refused() -> None:
    """Is an error raised when a world name is unknown?"""
    with pytest.raises(InputError, match="world must be one of"):
        get_world("moon")


# --------------------------------------------------------------------------- ray casting
def test_cast_rays_hits_circles_and_segments_analytically() -> None:
    """Are ranges, incidence and hit ids exact for a disc and an oblique wall?"""
    seg = np.array([[3.0, -5.0, 3.0 + 10.0 * np.cos(np.pi / 3), -5.0 + 10.0 * np.sin(np.pi / 3)]])
    circ = np.array([[0.0, 2.0, 0.5]])
    r, cos_i, hit = cast_rays([0.0, 0.0, 0.0], [0.0, np.pi / 2, np.pi], seg, circ, 10.0)
    # wall through (3, -5) at 60 deg: meets y = 0 at x = 3 + 5 / tan(60 deg)
    assert_allclose(r, [3.0 + 5.0 / np.tan(np.pi / 3), 1.5, 10.0], atol=1e-12)
    assert_allclose(cos_i[:2], [np.sin(np.pi / 3), 1.0], atol=1e-12)
    assert_array_equal(hit, [0, 1, -1])


def test_cast_rays_from_inside_a_disc_ignores_it() -> None:
    """Does a ray starting inside a disc (a person's leg around the sensor) pass through?"""
    r, _, hit = cast_rays([0.0, 0.0, 0.0], [0.0], np.zeros((0, 4)), [[0.0, 0.0, 0.2]], 3.5)
    assert_array_equal(r, [3.5])
    assert_array_equal(hit, [-1])


def test_cast_rays_agrees_with_dense_ray_marching(rng: np.random.Generator) -> None:
    """Do exact ranges in the house agree with sampling each ray every 2 mm?"""
    w = house()
    angles = np.linspace(0.0, 2 * np.pi, 48, endpoint=False)
    steps = np.arange(1, 1751) * 0.002
    for place in ("living", "corridor_east", "study"):
        pose = w.places[place] + np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        exact, _, _ = cast_rays(pose, angles, w.segments, w.circles, 3.5)
        th = pose[2] + angles
        pts = pose[:2] + steps[None, :, None] * np.stack([np.cos(th), np.sin(th)], -1)[:, None]
        inside = w.contains_point(pts)
        first = np.where(inside.any(axis=1), steps[np.argmax(inside, axis=1)], 3.5)
        assert_allclose(exact, first, atol=0.0021)


def test_cast_rays_refuses_bad_pose() -> None:
    """Is an error raised when the sensor pose is not (3,)?"""
    with pytest.raises(InputError, match="sensor_pose must have shape"):
        cast_rays([0.0, 0.0], [0.0], np.zeros((0, 4)), np.zeros((0, 3)), 3.5)


# --------------------------------------------------------------------------- LDS-01 model
def test_lds01_geometry_is_what_its_driver_publishes() -> None:
    """Are there 360 beams from 0 to 2 pi - 2 pi / 360 at 5 Hz between 0.12 and 3.5 m?"""
    lds = Lds01()
    assert lds.angles.shape == (360,)
    assert lds.angles[0] == 0.0
    assert_allclose(lds.angles[-1], 2 * np.pi - 2 * np.pi / 360, rtol=1e-15)
    assert_allclose(lds.angle_increment, 2 * np.pi / 360, rtol=1e-15)
    assert (lds.rate_hz, lds.range_min, lds.range_max) == (5.0, 0.12, 3.5)


@pytest.mark.parametrize(("true_range", "sigma"), [(0.3, 0.015), (2.0, 0.10), (3.0, 0.15)])
def test_range_noise_has_the_datasheet_sigma(
    rng: np.random.Generator, true_range: float, sigma: float
) -> None:
    """Is the range noise unbiased with sigma 15 mm below 0.5 m and 5 % of the range beyond?"""
    n = 20_000
    lds = dataclasses.replace(Lds01(), dropout=0.0, dropout_grazing=0.0, dropout_dark=0.0)
    z, _ = lds.measure(np.full(n, true_range), np.ones(n), np.ones(n), rng)
    z = z[z > 0].astype(np.float64)
    # 0.3 m: noise is clipped at range_min only 12 sigma away; 3.0 m: at 3.5 m, 3.3 sigma away
    assert len(z) > 0.99 * n
    std = np.std(z - true_range)
    # sample std of n normals: relative standard error 1 / sqrt(2 n) ~ 0.5 %
    assert abs(std / sigma - 1.0) < 0.03
    assert abs(np.mean(z) - true_range) < 5 * sigma / np.sqrt(len(z))


def test_no_return_is_published_as_zero(rng: np.random.Generator) -> None:
    """Is 0.0 published beyond 3.5 m, below 0.12 m and for dropouts, with zero intensity?"""
    lds = Lds01()
    r = np.array([5.0, 3.6, 0.05, 1.0])
    z, inten = lds.measure(r, np.ones(4), np.ones(4), rng)
    assert z.dtype == np.float32
    assert inten.dtype == np.float32
    assert_array_equal(z[:3], [0.0, 0.0, 0.0])
    assert_array_equal(inten[:3], [0.0, 0.0, 0.0])
    assert z[3] > 0
    assert inten[3] > 0


def test_dropout_fraction_follows_the_model(rng: np.random.Generator) -> None:
    """Is the dropout fraction at normal incidence on a white wall the base rate (binomial)?"""
    n = 50_000
    lds = Lds01()
    z, _ = lds.measure(np.full(n, 1.0), np.ones(n), np.ones(n), rng)
    p = lds.dropout
    assert abs(np.mean(z == 0.0) - p) < 5 * np.sqrt(p * (1 - p) / n)
    grazing, _ = lds.measure(np.full(n, 1.0), np.full(n, 0.1), np.ones(n), rng)
    p_g = lds.dropout + lds.dropout_grazing * 0.9**4
    assert abs(np.mean(grazing == 0.0) - p_g) < 5 * np.sqrt(p_g * (1 - p_g) / n)


def test_intensity_is_brighter_for_near_bright_surfaces(rng: np.random.Generator) -> None:
    """Are returns from near, bright, square-on surfaces stronger than far, dark, oblique ones?"""
    lds = dataclasses.replace(Lds01(), dropout=0.0, dropout_grazing=0.0, dropout_dark=0.0)
    near, i_near = lds.measure(np.full(100, 0.5), np.ones(100), np.full(100, 0.9), rng)
    far, i_far = lds.measure(np.full(100, 3.0), np.full(100, 0.5), np.full(100, 0.3), rng)
    assert np.all(near > 0)
    assert np.all(far > 0)
    assert np.min(i_near) > 10 * np.max(i_far)


# --------------------------------------------------------------------------- robot
def test_integrate_arc_matches_se2_exp(rng: np.random.Generator) -> None:
    """Is the simulator's arc integration labkit.geometry's pose . Exp(dt * twist)?"""
    for _ in range(200):
        pose = rng.uniform([-3, -3, -np.pi], [3, 3, np.pi])
        v, vy, w, dt = rng.normal(0, 0.3), rng.normal(0, 0.02), rng.normal(0, 2.0), 1 / 30
        if rng.random() < 0.2:
            w = 0.0
        expected = se2_compose(pose, se2_exp(dt * np.array([v, vy, w])))
        assert_allclose(integrate_arc(pose, v, vy, w, dt), expected, atol=1e-12)


def test_wheel_kinematics_match_labkit_motion(rng: np.random.Generator) -> None:
    """Do the simulator's wheel kinematics give labkit.motion's twist for equal radii?"""
    for _ in range(50):
        wl, wr = rng.uniform(-6.6, 6.6, size=2)
        v, w = wheels_to_twist(wl, wr, 0.033, 0.033, 0.160)
        assert_allclose([v, 0.0, w], wheel_speeds_to_twist(wl, wr, 0.033, 0.160), atol=1e-12)


def _ideal() -> BurgerParams:
    return dataclasses.replace(
        BURGER, actuator_noise=0.0, radius_scale=0.0, radius_bias=0.0, slip=0.0,
        slip_turn=0.0, lateral_noise=0.0,
    )


def test_noise_free_robot_follows_the_command(rng: np.random.Generator) -> None:
    """Without noise, does the robot reach the commanded twist and odometry match the truth?"""
    robot = DiffDriveRobot(np.zeros(3), rng, _ideal())
    for _ in range(90):
        robot.step(0.2, 0.5, 1 / 30)
    assert_allclose(robot.true_twist, [0.2, 0.0, 0.5], atol=1e-4)
    # odometry = truth up to encoder quantisation (2 pi / 4096 rad of each wheel)
    assert_allclose(robot.odom_pose, robot.pose, atol=2e-3)


def test_commands_are_clipped_to_the_burger_limits(rng: np.random.Generator) -> None:
    """Are commands beyond 0.22 m/s and 2.84 rad/s clipped?"""
    robot = DiffDriveRobot(np.zeros(3), rng, _ideal())
    wl, wr = robot.wheel_targets(1.0, 0.0)
    assert_allclose([wl, wr], [0.22 / 0.033] * 2, rtol=1e-12)
    wl, wr = robot.wheel_targets(0.0, -10.0)
    assert_allclose(wheels_to_twist(wl, wr, 0.033, 0.033, 0.160), (0.0, -2.84), atol=1e-12)


def test_blocked_robot_spins_its_wheels(rng: np.random.Generator) -> None:
    """When the motion is blocked, does the pose stay while odometry moves on?"""
    robot = DiffDriveRobot(np.zeros(3), rng, _ideal())
    for _ in range(30):
        robot.step(0.2, 0.0, 1 / 30, is_free=lambda p: False)
    assert_array_equal(robot.pose, np.zeros(3))
    assert robot.bumped
    assert robot.odom_pose[0] > 0.1


def test_wheel_radius_bias_makes_odometry_drift(rng: np.random.Generator) -> None:
    """With only a left/right radius difference, does odometry's heading drift on a straight run?"""
    params = dataclasses.replace(_ideal(), radius_bias=0.002)
    robot = DiffDriveRobot(np.zeros(3), rng, params)
    r_l, r_r = robot.true_radius
    for _ in range(300):
        robot.step(0.2, 0.0, 1 / 30)
    # the truth turns at omega = v (r_r - r_l) / (r_mean L); odometry believes it goes straight
    assert abs(robot.odom_pose[2]) < 2e-3
    expected = 10.0 * 0.2 * (r_r - r_l) / (0.5 * (r_r + r_l)) / 0.160
    assert_allclose(robot.pose[2], expected, rtol=0.05, atol=1e-3)


# --------------------------------------------------------------------------- drives
def test_planner_paths_keep_clear_of_obstacles() -> None:
    """Do planned paths in the arena stay more than the footprint away from obstacles?"""
    w = arena()
    planner = Planner(w)
    path = planner.plan(np.array([-1.65, -1.2]), np.array([1.65, 0.85]))
    assert np.all(w.clearance(path) > BURGER.footprint_radius)
    assert np.max(np.linalg.norm(np.diff(path, axis=0), axis=1)) < 0.1


def test_unreachable_goal_is_refused() -> None:
    """Is an error raised when no path joins start and goal?"""
    w = World(
        name="two rooms", polygons=(rect(-0.05, -2.0, 0.05, 2.0),), circles=np.zeros((0, 3)),
        polygon_reflectivity=np.array([0.5]), circle_reflectivity=np.zeros(0),
        map_origin=np.array([-1.0, -1.0, 0.0]), map_size=np.array([2.0, 2.0]),
    )
    with pytest.raises(InputError, match="no path"):
        Planner(w).plan(np.array([-0.5, 0.0]), np.array([0.5, 0.0]))


def test_mover_walks_its_loop_at_its_speed() -> None:
    """Does a mover cover its loop at constant speed and come back?"""
    m = Mover("box", ((0.0, 0.0), (1.0, 0.0)), speed=0.5, size=0.1)
    assert_allclose(m.state(1.0)[0], [0.5, 0.0], atol=1e-12)
    assert_allclose(m.state(3.0)[0], [0.5, 0.0], atol=1e-12)  # on the way back
    assert_allclose(m.state(4.0)[0], [0.0, 0.0], atol=1e-12)
    segs, circs = m.shapes(0.0)
    assert segs.shape == (4, 4)
    assert circs.shape == (0, 3)
    _, legs = Mover("person", ((0.0, 0.0), (1.0, 0.0)), 0.5).shapes(0.0)
    assert legs.shape == (2, 3)


# --------------------------------------------------------------------------- recordings
def test_same_seed_gives_an_identical_recording(
    short_drive: Scenario, short_result: SimResult
) -> None:
    """Does the same seed give bit-identical scans, odometry, commands and truth?"""
    again = simulate(short_drive, seed=7)
    a, b = short_result.recording, again.recording
    assert_array_equal(a.scans.ranges, b.scans.ranges)
    assert_array_equal(a.scans.intensities, b.scans.intensities)
    assert_array_equal(a.odom.poses, b.odom.poses)
    assert_array_equal(a.ground_truth.poses, b.ground_truth.poses)
    assert_array_equal(a.cmd.twists, b.cmd.twists)
    assert_array_equal(a.scans.stamps, b.scans.stamps)
    other = simulate(short_drive, seed=8).recording
    assert not np.array_equal(a.scans.ranges, other.scans.ranges)


def test_rates_are_those_of_a_turtlebot3(short_result: SimResult) -> None:
    """Are /cmd_vel at 10 Hz, /scan at 5 Hz and /odom at 30 Hz?"""
    rec = short_result.recording
    assert set(np.diff(rec.cmd.stamps)) == {NS // 10}
    assert set(np.diff(rec.scans.stamps)) == {NS // 5}
    assert_allclose(np.diff(rec.odom.stamps), NS / 30, atol=1)
    assert_array_equal(rec.odom.stamps, rec.ground_truth.stamps)
    assert len(rec.scans) == 101
    assert len(rec.cmd) == 200


def test_scans_have_the_lds01_layout(short_result: SimResult) -> None:
    """Do the recorded scans carry the LDS-01 driver's geometry, frame and mounting?"""
    rec = short_result.recording
    s = rec.scans
    assert (s.n_beams, s.angle_min, s.range_min, s.range_max) == (360, 0.0, 0.12, 3.5)
    assert s.frame_id == "base_scan"
    assert_allclose(s.angle_max, 2 * np.pi - 2 * np.pi / 360, rtol=1e-12)
    assert s.ranges.dtype == np.float32
    assert s.intensities is not None
    assert_allclose(rec.laser_pose, [-0.032, 0.0, 0.0], atol=0)
    assert (rec.odom.frame_id, rec.ground_truth.frame_id) == ("odom", "map")
    assert rec.odom.child_frame_id == "base_footprint"


def test_recorded_noise_is_the_sensor_model(short_result: SimResult) -> None:
    """Are recorded returns the true ranges plus noise of the datasheet sigma, 0.0 where none?"""
    rec, true_r = short_result.recording, short_result.true_ranges.astype(np.float64)
    z = rec.scans.ranges.astype(np.float64)
    assert np.all(z[true_r >= 3.5] == 0.0)
    valid = z > 0
    resid = (z[valid] - true_r[valid]) / Lds01().sigma(true_r[valid])
    assert abs(np.std(resid) - 1.0) < 0.03
    assert abs(np.mean(resid)) < 0.02
    assert 0.005 < np.mean(~valid & (true_r < 3.0)) < 0.1  # dropouts


def test_clutter_gives_short_returns(short_drive: Scenario, short_result: SimResult) -> None:
    """Do beams that hit the walking person return shorter ranges than the map predicts?"""
    clutter = short_result.clutter_hit
    assert clutter.any()
    poses = short_result.recording.ground_truth.poses[::6]
    w = short_drive.world
    for k in np.nonzero(clutter.any(axis=1))[0][:5]:
        sensor = se2_compose(poses[k], [-0.032, 0.0, 0.0])
        static, _, _ = cast_rays(sensor, Lds01().angles, w.segments, w.circles, 3.5)
        assert np.all(short_result.true_ranges[k][clutter[k]] < static[clutter[k]])


def test_commands_are_teleop_steps_within_limits(short_result: SimResult) -> None:
    """Are commands multiples of the teleop steps (0.01 m/s, 0.1 rad/s) within the limits?"""
    tw = short_result.recording.cmd.twists
    assert_allclose(tw[:, 0] / LIN_STEP, np.round(tw[:, 0] / LIN_STEP), atol=1e-9)
    assert_allclose(tw[:, 2] / ANG_STEP, np.round(tw[:, 2] / ANG_STEP), atol=1e-9)
    assert np.all(np.abs(tw[:, 0]) <= 0.22)
    assert np.all(np.abs(tw[:, 2]) <= 2.84)
    assert np.all(tw[:, 1] == 0.0)
    assert np.max(tw[:, 0]) > 0.1  # it did drive


def test_true_motion_deviates_from_the_command(short_result: SimResult) -> None:
    """Does the true speed scatter around the command (actuator noise) without a large bias?"""
    rec = short_result.recording
    true_v = rec.ground_truth.twists[1:, 0]
    cmd_v = np.repeat(rec.cmd.twists[:, 0], 3)[: len(true_v)]
    cruising = (cmd_v > 0.1) & (np.abs(np.repeat(rec.cmd.twists[:, 2], 3)[: len(true_v)]) < 0.05)
    ratio = true_v[cruising] / cmd_v[cruising]
    assert np.std(ratio) > 0.01
    assert abs(np.median(ratio) - 1.0) < 0.08


def test_odometry_drifts_but_stays_near_the_truth(short_result: SimResult) -> None:
    """Over a 20 s drive, does odometry drift by more than 5 mm but stay within 0.3 m?"""
    rec = short_result.recording
    start = rec.ground_truth.poses[0]
    odom_in_map = se2_compose(start, rec.odom.poses)
    err = np.linalg.norm(odom_in_map[:, :2] - rec.ground_truth.poses[:, :2], axis=1)
    heading = np.angle(np.exp(1j * (odom_in_map[:, 2] - rec.ground_truth.poses[:, 2])))
    assert err[-1] > 0.005
    assert np.max(err) < 0.3
    assert np.max(np.abs(heading)) < 0.15
    assert_allclose(rec.odom.poses[0], [0.0, 0.0, 0.0], atol=0)


def test_kidnapping_moves_the_truth_but_not_the_odometry() -> None:
    """When the robot is carried away, does the truth jump while odometry stays put?"""
    sc = Scenario(
        world=house(), start=(2.6, 1.9, 0.0),
        actions=(goto(3.3, 1.45), kidnap(2.4, 5.4, 1.0), pause(1.0), goto(2.35, 4.6)),
        duration=30.0,
    )
    res = simulate(sc, seed=3)
    rec = res.recording
    assert len(res.kidnap_stamps) == 1
    gt_step = np.linalg.norm(np.diff(rec.ground_truth.poses[:, :2], axis=0), axis=1)
    odom_step = np.linalg.norm(np.diff(rec.odom.poses[:, :2], axis=0), axis=1)
    k = int(np.argmax(gt_step))
    assert gt_step[k] > 3.0
    assert rec.ground_truth.stamps[k + 1] > res.kidnap_stamps[0] - NS // 10
    assert np.max(odom_step) < 0.22 / 30 * 1.2


def test_bad_scenarios_are_refused() -> None:
    """Is an error raised for a start inside a wall or a non-positive duration?"""
    with pytest.raises(InputError, match="is not free"):
        simulate(Scenario(arena(), (0.0, 0.0, 0.0), (), 1.0), seed=0)
    with pytest.raises(InputError, match="duration"):
        simulate(Scenario(arena(), (0.0, 0.55, 0.0), (), 0.0), seed=0)


# --------------------------------------------------------------------------- must show
def test_arena_map_agrees_with_the_true_occupancy() -> None:
    """Does the arena drive mapped with true poses agree with the truth in >= 97 % of cells?"""
    from labkit.datasets import build_map, simulate_dataset

    result = simulate_dataset("arena_mapping")
    grid = build_map(result.recording, arena())
    agreement = map_agreement(grid, arena())
    assert agreement.fraction >= 0.97, str(agreement)
    assert agreement.n_compared > 0.9 * np.sum(~arena().true_grid().unknown)


def test_shipped_scenarios_exist() -> None:
    """Can every shipped scenario be built, and is an unknown name refused?"""
    for name in ("arena_mapping", "arena_relocalization", "house_mapping", "house_kidnapped"):
        assert get_scenario(name, 1).duration > 0
    with pytest.raises(InputError, match="scenario must be one of"):
        get_scenario("mars")
