"""Scripted teleoperation-like drives and the moving clutter of a scene.

A drive is a list of actions -- go to a point, spin in place, pause, be
carried (kidnapped) to another place -- that :class:`Driver` turns into
``/cmd_vel`` commands at 10 Hz, like a person with ``turtlebot3_teleop``:
commands are quantised to the teleop key steps (0.01 m/s, 0.1 rad/s), the
cruise speed varies from leg to leg, and the operator watches the robot
(the controller sees the true pose) and keeps it off walls and out of the
way of people.

Paths between goals come from :class:`Planner`: Dijkstra on an 8-connected
0.05 m grid of the world, obstacles inflated by the robot's footprint plus
a margin, with a cost that prefers the middle of free space. A pure-pursuit
controller follows the path; it slows down near obstacles and stops for
moving clutter ahead.

:class:`Mover` is a person (two legs, swinging) or a box walking a closed
loop at constant speed: clutter the map does not contain, which the lidar
sees as short returns.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from labkit._checks import FloatArray
from labkit.errors import InputError
from labkit.sim.robot import BURGER
from labkit.sim.worlds import World, rect

__all__ = [
    "Action",
    "Driver",
    "DriverParams",
    "Mover",
    "Planner",
    "clutter_shapes",
    "goto",
    "kidnap",
    "pause",
    "spin",
]

LIN_STEP = 0.01  # turtlebot3_teleop_key LIN_VEL_STEP_SIZE [m/s]
ANG_STEP = 0.1  # turtlebot3_teleop_key ANG_VEL_STEP_SIZE [rad/s]


@dataclass(frozen=True)
class Action:
    """One step of a scripted drive.

    Parameters
    ----------
    kind : {"goto", "spin", "pause", "kidnap"}
    target : (3,) ndarray
        ``goto``/``kidnap``: ``[x, y, theta]`` [m, m, rad] (theta used by kidnap only);
        ``spin``: ``[angle, 0, 0]`` [rad] (signed); ``pause``: ``[seconds, 0, 0]``.
    """

    kind: Literal["goto", "spin", "pause", "kidnap"]
    target: tuple[float, float, float]


def goto(x: float, y: float) -> Action:
    """Drive to ``(x, y)`` [m] along a planned path."""
    return Action("goto", (float(x), float(y), 0.0))


def spin(angle: float) -> Action:
    """Turn in place by ``angle`` [rad] (positive counter-clockwise)."""
    return Action("spin", (float(angle), 0.0, 0.0))


def pause(seconds: float) -> Action:
    """Stand still for ``seconds`` [s]."""
    return Action("pause", (float(seconds), 0.0, 0.0))


def kidnap(x: float, y: float, theta: float) -> Action:
    """Stop, and be carried to ``(x, y, theta)``: the true pose jumps, odometry does not."""
    return Action("kidnap", (float(x), float(y), float(theta)))


# --------------------------------------------------------------------------- movers
@dataclass(frozen=True)
class Mover:
    """A moving obstacle that is not in the map.

    Parameters
    ----------
    kind : {"person", "box"}
        A person is two legs (discs of radius ``size``) 0.2 m apart that swing
        with the gait; a box is a square of half-side ``size``.
    path : tuple of (x, y)
        Closed loop of waypoints [m], walked at constant ``speed``.
    speed : float [m/s]
    size : float [m]
    phase : float [m]
        Distance along the loop at time 0.
    """

    kind: Literal["person", "box"]
    path: tuple[tuple[float, float], ...]
    speed: float
    size: float = 0.06
    phase: float = 0.0

    def state(self, t: float) -> tuple[FloatArray, float]:
        """Position ``(2,)`` [m] and heading [rad] at time ``t`` [s] since the start."""
        pts = np.asarray(self.path + self.path[:1], dtype=np.float64)
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        s = (self.phase + self.speed * t) % float(lengths.sum())
        i = int(np.searchsorted(np.cumsum(lengths), s, side="right"))
        i = min(i, len(lengths) - 1)
        f = (s - float(np.sum(lengths[:i]))) / lengths[i]
        return pts[i] + f * seg[i], float(np.arctan2(seg[i, 1], seg[i, 0]))

    def shapes(self, t: float) -> tuple[FloatArray, FloatArray]:
        """``(segments (S, 4), circles (C, 3))`` of the mover at time ``t`` [s]."""
        p, heading = self.state(t)
        c, s = np.cos(heading), np.sin(heading)
        if self.kind == "person":
            swing = 0.12 * np.sin(2.0 * np.pi * 1.6 * t)  # gait, 1.6 steps/s
            legs = [p + 0.1 * side * np.array([-s, c]) + side * swing * np.array([c, s])
                    for side in (-1.0, 1.0)]
            return np.zeros((0, 4)), np.array([[*leg, self.size] for leg in legs])
        h = self.size
        corners = rect(-h, -h, h, h) @ np.array([[c, s], [-s, c]]) + p
        segs = np.hstack([corners, np.roll(corners, -1, axis=0)])
        return segs, np.zeros((0, 3))


def clutter_shapes(movers: tuple[Mover, ...], t: float) -> tuple[FloatArray, FloatArray]:
    """Concatenated ``(segments, circles)`` of all movers at time ``t`` [s]."""
    parts = [m.shapes(t) for m in movers]
    segs = np.concatenate([p[0] for p in parts] + [np.zeros((0, 4))], axis=0)
    circs = np.concatenate([p[1] for p in parts] + [np.zeros((0, 3))], axis=0)
    return segs, circs


# --------------------------------------------------------------------------- planner
class Planner:
    """Shortest paths on an inflated grid of a world (Dijkstra, 8-connected).

    Parameters
    ----------
    world : World
    resolution : float [m / cell]
        Planning grid (0.05 m).
    inflation : float [m]
        Cells closer than this to an obstacle are not traversable
        (robot footprint 0.105 m + 0.07 m margin by default).
    centre_weight : float
        Extra cost per step near obstacles, decaying over 0.25 m, which keeps
        paths near the middle of corridors and doors.
    """

    def __init__(
        self,
        world: World,
        resolution: float = 0.05,
        inflation: float = BURGER.footprint_radius + 0.07,
        centre_weight: float = 4.0,
    ) -> None:
        self.world = world
        self.resolution = resolution
        free = ~world.occupancy(resolution)
        dist = cv2.distanceTransform(free.astype(np.uint8), cv2.DIST_L2, 5) * resolution
        self.clearance: FloatArray = dist.astype(np.float64)
        self.traversable = self.clearance > inflation
        cost = 1.0 + centre_weight * np.exp(-(self.clearance - inflation) / 0.25)
        self._graph = self._build_graph(cost)

    def _build_graph(self, cost: FloatArray) -> csr_matrix:
        h, w = cost.shape
        idx = np.arange(h * w).reshape(h, w)
        rows, cols, vals = [], [], []
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            r0, r1 = max(0, -dr), h - max(0, dr)
            c0, c1 = max(0, -dc), w - max(0, dc)
            a = (slice(r0, r1), slice(c0, c1))
            b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
            ok = self.traversable[a] & self.traversable[b]
            step = np.hypot(dr, dc) * 0.5 * (cost[a] + cost[b])
            rows.append(idx[a][ok])
            cols.append(idx[b][ok])
            vals.append(step[ok])
        r, c, v = (np.concatenate(x) for x in (rows, cols, vals))
        return csr_matrix((np.r_[v, v], (np.r_[r, c], np.r_[c, r])), shape=(h * w, h * w))

    def cell(self, xy: FloatArray) -> tuple[int, int]:
        """``(row, col)`` of the planning cell containing ``xy`` [m]."""
        o = self.world.map_origin
        return (
            int(np.floor((xy[1] - o[1]) / self.resolution)),
            int(np.floor((xy[0] - o[0]) / self.resolution)),
        )

    def nearest_traversable(self, xy: FloatArray) -> tuple[int, int]:
        """Return the traversable cell nearest to ``xy``."""
        rr, cc = np.nonzero(self.traversable)
        r, c = self.cell(xy)
        k = int(np.argmin((rr - r) ** 2 + (cc - c) ** 2))
        return int(rr[k]), int(cc[k])

    def plan(self, start: FloatArray, goal: FloatArray) -> FloatArray:
        """Path ``(P, 2)`` [m] of cell centres from ``start`` to ``goal`` (both ``(2,)`` [m]).

        The first point is ``start`` itself; the last is ``goal`` when it is
        traversable, else the nearest traversable cell centre.

        Raises
        ------
        InputError
            If no path exists.
        """
        h, w = self.traversable.shape
        s = self.nearest_traversable(start)
        g = self.nearest_traversable(goal)
        si, gi = s[0] * w + s[1], g[0] * w + g[1]
        dist, pred = dijkstra(self._graph, indices=si, return_predecessors=True)
        if not np.isfinite(dist[gi]):
            msg = f"no path in world {self.world.name!r} from {start.tolist()} to {goal.tolist()}"
            raise InputError(msg)
        chain = [gi]
        while chain[-1] != si:
            chain.append(int(pred[chain[-1]]))
        cells = np.array(chain[::-1])
        rc = np.stack([cells // w, cells % w], axis=1)
        o = self.world.map_origin
        pts = o[:2] + (rc[:, ::-1] + 0.5) * self.resolution
        if self.traversable[self.cell(goal)]:
            pts[-1] = goal
        return np.vstack([start[None, :2], pts])


# --------------------------------------------------------------------------- driver
@dataclass(frozen=True)
class DriverParams:
    """Tuning of the teleoperation-like controller.

    Parameters
    ----------
    cruise : (2,) tuple [m/s]
        Range of the cruise speed, drawn per leg.
    spin_rate : float [rad/s]
        Turn rate of ``spin`` actions.
    turn_rate : float [rad/s]
        Turn rate when the path turns sharply and the robot turns on the spot.
    lookahead : float [m]
        Pure-pursuit look-ahead distance along the path.
    turn_gain : float [1/s]
        omega = gain * heading error.
    turn_in_place : float [rad]
        Heading error beyond which the robot stops and turns.
    goal_tolerance : float [m]
    slow_clearance : float [m]
        Clearance below which the speed is reduced.
    stop_distance : float [m]
        Moving clutter closer than this ahead (within +-50 deg) stops the robot.
    jitter : float [m]
        Std of the random offset added to every goal (kept if traversable).
    """

    cruise: tuple[float, float] = (0.15, 0.22)
    spin_rate: float = 0.8
    turn_rate: float = 1.2
    lookahead: float = 0.3
    turn_gain: float = 1.8
    turn_in_place: float = 0.9
    goal_tolerance: float = 0.08
    slow_clearance: float = 0.25
    stop_distance: float = 0.55
    jitter: float = 0.08


@dataclass
class Driver:
    """Turns a list of actions into 10 Hz velocity commands.

    Parameters
    ----------
    planner : Planner
    actions : list of Action
    rng : numpy.random.Generator
    params : DriverParams
    """

    planner: Planner
    actions: list[Action]
    rng: np.random.Generator
    params: DriverParams = DriverParams()
    index: int = 0
    path: FloatArray | None = None
    progress: int = 0
    cruise: float = 0.18
    remaining: float = 0.0
    pending_kidnap: tuple[float, float, float] | None = None
    _started: bool = field(default=False, repr=False)

    @property
    def done(self) -> bool:
        """Whether all actions have been carried out."""
        return self.index >= len(self.actions)

    def command(
        self, dt: float, pose: FloatArray, clutter: tuple[FloatArray, FloatArray]
    ) -> tuple[float, float]:
        """Return the next ``(v [m/s], omega [rad/s])`` command, held for ``dt`` seconds.

        Parameters
        ----------
        dt : float [s]
            Command period (0.1 s).
        pose : (3,) ndarray [m, m, rad]
            True pose (the operator watches the robot).
        clutter : (segments (S, 4), circles (C, 3))
            Moving obstacles now.
        """
        while not self.done:
            action = self.actions[self.index]
            if not self._started:
                self._start(action, pose)
            cmd = self._follow(action, dt, pose, clutter)
            if cmd is not None:
                return _quantise(*cmd)
            self.index += 1
            self._started = False
        return 0.0, 0.0

    def _start(self, action: Action, pose: FloatArray) -> None:
        self._started = True
        tx, ty, tz = action.target
        if action.kind == "goto":
            goal = np.array([tx, ty]) + self.params.jitter * self.rng.standard_normal(2)
            if not self.planner.traversable[self.planner.cell(goal)]:
                goal = np.array([tx, ty])
            self.path = self.planner.plan(pose[:2].copy(), goal)
            self.progress = 0
            self.cruise = float(self.rng.uniform(*self.params.cruise))
        elif action.kind == "spin":
            self.remaining = tx
        elif action.kind == "pause":
            self.remaining = tx
        else:
            self.remaining = 1.5  # stand still, then the recorder carries the robot away
            self.pending_kidnap = None

    def _follow(
        self, action: Action, dt: float, pose: FloatArray, clutter: tuple[FloatArray, FloatArray]
    ) -> tuple[float, float] | None:
        """Command for the current action, or None when it is finished."""
        if action.kind == "spin":
            if abs(self.remaining) < 1e-9:
                return None
            step = np.sign(self.remaining) * min(abs(self.remaining), self.params.spin_rate * dt)
            self.remaining -= step
            return 0.0, float(step / dt)
        if action.kind in ("pause", "kidnap"):
            if self.remaining <= 1e-9:
                if action.kind == "kidnap":
                    self.pending_kidnap = action.target
                return None
            self.remaining -= dt
            return 0.0, 0.0
        return self._pursue(pose, clutter)

    def _pursue(
        self, pose: FloatArray, clutter: tuple[FloatArray, FloatArray]
    ) -> tuple[float, float] | None:
        """Pure pursuit along the planned path, slowing near walls, stopping for clutter."""
        assert self.path is not None
        p = self.params
        path = self.path
        d = np.hypot(path[:, 0] - pose[0], path[:, 1] - pose[1])
        # advance progress to the closest point within the next few metres of the path
        window = slice(self.progress, min(len(path), self.progress + 20))
        self.progress += int(np.argmin(d[window]))
        if d[-1] < p.goal_tolerance or (self.progress >= len(path) - 1 and d[-1] < 0.2):
            return None
        ahead = np.nonzero(d[self.progress :] >= p.lookahead)[0]
        target = path[self.progress + int(ahead[0])] if len(ahead) else path[-1]
        err = _wrap(np.arctan2(target[1] - pose[1], target[0] - pose[0]) - pose[2])
        if abs(err) > p.turn_in_place:
            return 0.0, float(np.sign(err) * p.turn_rate)
        clear = float(self.planner.world.clearance(pose[:2]))
        slow = float(np.clip(clear / p.slow_clearance, 0.5, 1.0))
        v = self.cruise * max(0.0, float(np.cos(err))) * slow
        if _clutter_ahead(pose, clutter, p.stop_distance):
            v = 0.0
        return v, float(np.clip(p.turn_gain * err, -1.5, 1.5))


def _clutter_ahead(pose: FloatArray, clutter: tuple[FloatArray, FloatArray], dist: float) -> bool:
    """Whether any moving obstacle point lies within ``dist`` ahead (+-50 deg)."""
    segs, circs = clutter
    pts = np.concatenate([segs[:, :2], circs[:, :2]], axis=0) if len(segs) + len(circs) else None
    if pts is None:
        return False
    rel = pts - pose[:2]
    r = np.hypot(rel[:, 0], rel[:, 1])
    bearing = _wrap(np.arctan2(rel[:, 1], rel[:, 0]) - pose[2])
    return bool(np.any((r < dist) & (np.abs(bearing) < np.deg2rad(50.0))))


def _wrap(a: FloatArray | float) -> FloatArray:
    """Wrap to ``[-pi, pi)``."""
    return np.asarray((np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi, dtype=np.float64)


def _quantise(v: float, w: float) -> tuple[float, float]:
    """Round to the teleop key steps (0.01 m/s, 0.1 rad/s), as ``turtlebot3_teleop`` sends."""
    return round(v / LIN_STEP) * LIN_STEP, round(w / ANG_STEP) * ANG_STEP


def check_actions(actions: list[Action]) -> None:
    """Raise InputError on an action list that cannot be driven."""
    for i, a in enumerate(actions):
        if a.kind not in ("goto", "spin", "pause", "kidnap"):
            msg = f"actions[{i}].kind must be goto, spin, pause or kidnap, got {a.kind!r}"
            raise InputError(msg)
        if a.kind == "pause" and a.target[0] < 0:
            msg = f"actions[{i}]: pause needs seconds >= 0, got {a.target[0]}"
            raise InputError(msg)
