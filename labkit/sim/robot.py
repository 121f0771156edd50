"""TurtleBot3 Burger: differential drive, actuator noise, wheel slip and encoder odometry.

The commanded twist ``(v, omega)`` is clipped to the Burger's limits
(0.22 m/s, 2.84 rad/s) and turned into wheel speeds
``w_{r,l} = (v +- omega L / 2) / r`` (r = 0.033 m, L = 0.160 m). Each motor
follows its target with a first-order lag (time constant ``motor_tau``) and
a multiplicative Ornstein-Uhlenbeck error (actuator noise). The ground
moves the robot with the *true* wheel radii, which differ from the nominal
0.033 m by a small per-run bias, and with a slip fraction per wheel that
grows with turning. The encoders (4096 ticks per revolution, Dynamixel
XL430) count the true wheel rotation; odometry integrates the tick deltas
with the *nominal* radius and separation, so it drifts from the truth.

The simulator keeps its own few lines of differential-drive kinematics
(:func:`wheels_to_twist`, :func:`integrate_arc`) instead of importing the
graded functions of :mod:`labkit.motion` and :mod:`labkit.geometry`, so that
it can ship in the student bundle; the tests check them against labkit's
``se2_exp``.

References: Probabilistic Robotics, section 5.3 (velocity motion model).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from labkit._checks import FloatArray

__all__ = ["BURGER", "BurgerParams", "DiffDriveRobot", "integrate_arc", "wheels_to_twist"]


@dataclass(frozen=True)
class BurgerParams:
    """Physical and noise parameters of a TurtleBot3 Burger.

    Parameters
    ----------
    wheel_radius : float [m]
        Nominal radius (0.033), the value odometry uses.
    wheel_separation : float [m]
        Nominal separation (0.160).
    max_linear : float [m/s]
        0.22.
    max_angular : float [rad/s]
        2.84.
    footprint_radius : float [m]
        Radius of a disc containing the robot (0.105, from 138 x 178 mm).
    base_link_height : float [m]
        ``base_footprint -> base_link`` z offset (0.010).
    encoder_ticks : int
        Ticks per wheel revolution (4096).
    motor_tau : float [s]
        Time constant of the wheel speed response.
    actuator_noise : float
        Stationary relative std of each wheel's speed error (OU process).
    actuator_tau : float [s]
        Correlation time of the speed error.
    radius_scale : float
        Mean relative error of the true wheel radii (tyres compressed under
        load: the true radius is 0.3 % smaller than the nominal one, so
        odometry overestimates distances).
    radius_bias : float
        Std of the per-run relative error of each true wheel radius, about
        the mean (their difference makes odometry's heading drift).
    slip : float
        Mean slip fraction of a wheel when driving straight.
    slip_turn : float [s/rad]
        Extra slip fraction per rad/s of true turn rate.
    lateral_noise : float [m/s]
        Std of the sideways skid velocity of the base.
    """

    wheel_radius: float = 0.033
    wheel_separation: float = 0.160
    max_linear: float = 0.22
    max_angular: float = 2.84
    footprint_radius: float = 0.105
    base_link_height: float = 0.010
    encoder_ticks: int = 4096
    motor_tau: float = 0.08
    actuator_noise: float = 0.04
    actuator_tau: float = 0.5
    radius_scale: float = -0.003
    radius_bias: float = 0.0005
    slip: float = 0.005
    slip_turn: float = 0.01
    lateral_noise: float = 0.003


BURGER = BurgerParams()


def wheels_to_twist(
    w_left: float, w_right: float, radius_left: float, radius_right: float, separation: float
) -> tuple[float, float]:
    """Body twist ``(v [m/s], omega [rad/s])`` from wheel angular speeds [rad/s].

    ``v = (r_r w_r + r_l w_l) / 2`` and ``omega = (r_r w_r - r_l w_l) / L``.
    """
    return (
        0.5 * (radius_right * w_right + radius_left * w_left),
        (radius_right * w_right - radius_left * w_left) / separation,
    )


def integrate_arc(pose: FloatArray, v: float, v_y: float, omega: float, dt: float) -> FloatArray:
    """Follow the constant body twist ``(v, v_y, omega)`` for ``dt`` seconds, exactly.

    Parameters
    ----------
    pose : (3,) ndarray [m, m, rad]
    v, v_y : float [m/s]
    omega : float [rad/s]
    dt : float [s]

    Returns
    -------
    (3,) ndarray [m, m, rad]
        ``pose . Exp(dt (v, v_y, omega))``, theta wrapped to ``[-pi, pi)``.
    """
    th = omega * dt
    if abs(th) < 1e-6:
        a, b = 1.0 - th * th / 6.0, th / 2.0
    else:
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / th
    dx, dy = (a * v - b * v_y) * dt, (b * v + a * v_y) * dt
    c, s = np.cos(pose[2]), np.sin(pose[2])
    theta = (pose[2] + th + np.pi) % (2.0 * np.pi) - np.pi
    return np.array([pose[0] + c * dx - s * dy, pose[1] + s * dx + c * dy, theta])


@dataclass
class DiffDriveRobot:
    """State of a simulated Burger: true pose, motors, encoders and odometry.

    Parameters
    ----------
    pose : (3,) ndarray [m, m, rad]
        True pose of ``base_footprint`` in the world (map) frame.
    rng : numpy.random.Generator
        Source of every random number the robot draws.
    params : BurgerParams
    """

    pose: FloatArray
    rng: np.random.Generator
    params: BurgerParams = BURGER
    odom_pose: FloatArray = field(default_factory=lambda: np.zeros(3))
    odom_twist: FloatArray = field(default_factory=lambda: np.zeros(3))
    true_twist: FloatArray = field(default_factory=lambda: np.zeros(3))
    wheel_speed: FloatArray = field(default_factory=lambda: np.zeros(2))
    wheel_angle: FloatArray = field(default_factory=lambda: np.zeros(2))
    ticks: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))
    speed_error: FloatArray = field(default_factory=lambda: np.zeros(2))
    true_radius: FloatArray = field(default_factory=lambda: np.zeros(2))
    bumped: bool = False

    def __post_init__(self) -> None:
        self.pose = np.asarray(self.pose, dtype=np.float64).copy()
        p = self.params
        bias = self.rng.normal(0.0, p.radius_bias, size=2)
        self.true_radius = p.wheel_radius * (1.0 + p.radius_scale + bias)

    def wheel_targets(self, v_cmd: float, omega_cmd: float) -> FloatArray:
        """Clip a commanded twist to the Burger's limits; return ``(2,)`` wheel speeds [rad/s]."""
        p = self.params
        v = float(np.clip(v_cmd, -p.max_linear, p.max_linear))
        w = float(np.clip(omega_cmd, -p.max_angular, p.max_angular))
        half = 0.5 * w * p.wheel_separation
        return np.array([(v - half) / p.wheel_radius, (v + half) / p.wheel_radius])

    def step(
        self,
        v_cmd: float,
        omega_cmd: float,
        dt: float,
        is_free: Callable[[FloatArray], bool] | None = None,
    ) -> None:
        """Advance the robot by ``dt`` seconds under a commanded twist.

        Parameters
        ----------
        v_cmd, omega_cmd : float [m/s, rad/s]
            The latest /cmd_vel.
        dt : float [s]
        is_free : callable, optional
            ``is_free(pose) -> bool`` for the candidate true pose; when it is
            False the robot has hit something: the wheels spin in place (full
            slip), so encoders and odometry move while the pose does not.
        """
        p = self.params
        target = self.wheel_targets(v_cmd, omega_cmd)
        lag = 1.0 - np.exp(-dt / p.motor_tau)
        self.wheel_speed = self.wheel_speed + lag * (target - self.wheel_speed)
        # Ornstein-Uhlenbeck relative speed error, exact discretisation
        decay = np.exp(-dt / p.actuator_tau)
        shock = p.actuator_noise * np.sqrt(1.0 - decay * decay)
        self.speed_error = decay * self.speed_error + shock * self.rng.standard_normal(2)
        actual = self.wheel_speed * (1.0 + self.speed_error)
        self.wheel_angle = self.wheel_angle + actual * dt
        self._ground_motion(actual, dt, is_free)
        self._odometry(dt)

    def _ground_motion(
        self, actual: FloatArray, dt: float, is_free: Callable[[FloatArray], bool] | None
    ) -> None:
        """Move the true pose with the true radii and slip."""
        p = self.params
        v0, w0 = wheels_to_twist(
            actual[0], actual[1], self.true_radius[0], self.true_radius[1], p.wheel_separation
        )
        jitter = 0.3 * p.slip * self.rng.standard_normal(2)
        slip = np.clip(p.slip + p.slip_turn * abs(w0) + jitter, 0.0, 0.5)
        grip = actual * (1.0 - slip)
        v, w = wheels_to_twist(
            grip[0], grip[1], self.true_radius[0], self.true_radius[1], p.wheel_separation
        )
        v_y = p.lateral_noise * self.rng.standard_normal()
        candidate = integrate_arc(self.pose, v, v_y, w, dt)
        self.bumped = is_free is not None and not is_free(candidate)
        if self.bumped:
            self.true_twist = np.zeros(3)
            return
        self.true_twist = np.array([v, v_y, w])
        self.pose = candidate

    def _odometry(self, dt: float) -> None:
        """Integrate encoder tick deltas with the nominal geometry (what turtlebot3_node does)."""
        p = self.params
        ticks = np.floor(self.wheel_angle * p.encoder_ticks / (2.0 * np.pi)).astype(np.int64)
        d_phi = (ticks - self.ticks) * (2.0 * np.pi / p.encoder_ticks)
        self.ticks = ticks
        v, w = wheels_to_twist(
            d_phi[0] / dt, d_phi[1] / dt, p.wheel_radius, p.wheel_radius, p.wheel_separation
        )
        self.odom_twist = np.array([v, 0.0, w])
        self.odom_pose = integrate_arc(self.odom_pose, v, 0.0, w, dt)
