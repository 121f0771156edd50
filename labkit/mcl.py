"""Monte Carlo localization, built only from labkit's other modules.

Design
------
The graded functions (:func:`initialize_particles_uniform`,
:func:`estimate_pose`, :func:`mcl_step`, :func:`mcl_step_weighted`,
:func:`augmented_mcl_update`, :func:`random_particle_count`,
:func:`inject_random_particles`) are plain functions with everything they
need passed in, so a student's versions can stand in for them.
:class:`ParticleFilter` is the full filter used by the demos: augmented MCL
(Probabilistic Robotics Table 8.3) with ``w_slow`` / ``w_fast`` random
particle injection (or a fixed fraction of random particles, or none),
resampling only when the effective sample size falls below a threshold,
prediction from commanded twists (velocity model) or from wheel odometry
(odometry model, Table 5.6), and weighting by the beam model (Table 6.1, z*
from :class:`labkit.raycast.Raycaster`) or the likelihood field (Table 6.3).
The filter calls its building blocks through an :class:`MCLFunctions`
record, whose defaults are the reference implementations;
:meth:`MCLFunctions.from_namespace` takes a student's.

Particles are ``(N, 3)`` poses of the robot base in the map frame; weights are
kept as log-weights ``log_w`` ``(N,)`` between steps.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal

import numpy as np

from labkit._checks import FloatArray, as_batch, as_float_array, as_poses, as_vector, positive
from labkit.errors import InputError
from labkit.geometry import se2_compose, wrap_angle
from labkit.grid import OccupancyGrid
from labkit.motion import sample_motion_model_odometry, sample_motion_model_velocity
from labkit.raycast import Raycaster
from labkit.resampling import (
    effective_sample_size,
    log_sum_exp,
    normalize_log_weights,
    resample,
)
from labkit.sensor import (
    BeamModelParams,
    DistanceField,
    LikelihoodFieldParams,
    beam_endpoints,
    likelihood_field_log_likelihood,
    scan_log_likelihood,
)

__all__ = [
    "FilterConfig",
    "MCLFunctions",
    "MCLParams",
    "ParticleFilter",
    "augmented_mcl_update",
    "estimate_pose",
    "initialize_particles_uniform",
    "inject_random_particles",
    "mcl_step",
    "mcl_step_weighted",
    "pose_spread",
    "random_particle_count",
]


@dataclass(frozen=True)
class MCLParams:
    """Parameters of one :func:`mcl_step`.

    Parameters
    ----------
    motion_cov : (3, 3) ndarray [(m/s)^2, (m/s)^2, (rad/s)^2]
        Covariance of the body-frame twist noise.
    beam : BeamModelParams
        Beam mixture parameters (``z_max`` is the raycaster's max range).
    sensor_offset : (3,) ndarray [m, m, rad]
        Laser pose in the base frame.
    """

    motion_cov: FloatArray = field(default_factory=lambda: np.diag([0.02, 0.005, 0.05]) ** 2)
    beam: BeamModelParams = field(default_factory=BeamModelParams)
    sensor_offset: FloatArray = field(default_factory=lambda: np.zeros(3))


def initialize_particles_uniform(
    grid: OccupancyGrid, n: int, rng: np.random.Generator
) -> FloatArray:
    """Draw particles uniformly over the free space of a map.

    Parameters
    ----------
    grid : OccupancyGrid
    n : int
        Number of particles, >= 1.
    rng : numpy.random.Generator

    Returns
    -------
    (n, 3) ndarray [m, m, rad]
        Positions uniform over the area of the free cells (a free cell is
        picked uniformly, then a point uniformly inside it), headings uniform
        on ``[-pi, pi)``.

    Raises
    ------
    InputError
        If ``n < 1`` or the map has no free cell.

    References
    ----------
    Probabilistic Robotics, Section 8.3.2 (global localization).
    """
    if int(n) != n or n < 1:
        msg = f"n must be a positive integer, got {n!r}"
        raise InputError(msg)
    free = np.argwhere(grid.free)
    if len(free) == 0:
        msg = "the map has no free cell to put particles in"
        raise InputError(msg)
    cells = free[rng.integers(0, len(free), size=int(n))]
    # A point inside cell [r, c]: (r + v, c + u) cells from the origin, u, v ~ U[0, 1).
    offsets = rng.random((int(n), 2))
    xy = grid.to_world(cells + offsets - 0.5)
    theta = rng.uniform(-np.pi, np.pi, size=int(n))
    return np.column_stack([xy, wrap_angle(theta)])


def estimate_pose(particles: Any, w: Any) -> FloatArray:
    """Weighted mean pose, with the circular mean for the heading.

    Parameters
    ----------
    particles : (N, 3) array_like [m, m, rad]
    w : (N,) array_like
        Normalised weights (non-negative, summing to one).

    Returns
    -------
    (3,) ndarray [m, m, rad]
        ``[sum w x, sum w y, atan2(sum w sin(theta), sum w cos(theta))]``.

    Examples
    --------
    >>> p = np.array([[0.0, 0.0, np.pi - 0.1], [2.0, 0.0, -np.pi + 0.1]])
    >>> np.round(estimate_pose(p, [0.5, 0.5]), 6).tolist()
    [1.0, 0.0, -3.141593]
    """
    p = as_batch(particles, "particles", 3)
    weights = _check_weights(w, len(p))
    xy = weights @ p[:, :2]
    theta = np.arctan2(weights @ np.sin(p[:, 2]), weights @ np.cos(p[:, 2]))
    return np.array([xy[0], xy[1], float(wrap_angle(theta))])


def pose_spread(particles: Any, w: Any) -> FloatArray:
    """Spread of a weighted particle cloud.

    Returns
    -------
    (2,) ndarray [m, rad]
        ``[sqrt(weighted variance of x + of y), circular standard deviation
        sqrt(-2 ln R) of theta]``, where ``R`` is the mean resultant length.
    """
    p = as_batch(particles, "particles", 3)
    weights = _check_weights(w, len(p))
    mean = weights @ p[:, :2]
    var = weights @ np.sum((p[:, :2] - mean) ** 2, axis=1)
    r = float(np.clip(np.hypot(weights @ np.cos(p[:, 2]), weights @ np.sin(p[:, 2])), 1e-300, 1))
    return np.array([np.sqrt(max(float(var), 0.0)), np.sqrt(-2.0 * np.log(r))])


def _check_weights(w: Any, n: int) -> FloatArray:
    weights = as_vector(w, "w")
    if weights.shape != (n,):
        msg = f"w must have shape ({n},) to match the particles, got {weights.shape}"
        raise InputError(msg)
    if np.any(weights < 0) or not np.isclose(weights.sum(), 1.0, rtol=0, atol=1e-6):
        msg = f"w must be non-negative and sum to one, got sum {weights.sum():.6g}"
        raise InputError(msg)
    return weights


def mcl_step(
    particles: Any,
    twist: Any,
    dt: float,
    z: Any,
    angles: Any,
    raycaster: Raycaster,
    params: MCLParams,
    rng: np.random.Generator,
) -> FloatArray:
    """One step of Monte Carlo localization: predict, weight, resample.

    Parameters
    ----------
    particles : (N, 3) array_like [m, m, rad]
    twist : (3,) array_like [m/s, m/s, rad/s]
        Commanded body-frame twist held over ``dt``.
    dt : float [s]
    z : (K,) array_like [m]
        Measured ranges (invalid beams are skipped by the likelihood).
    angles : (K,) array_like [rad]
        Beam angles in the sensor frame.
    raycaster : Raycaster
        Gives the expected ranges z* on the map, cast from the laser poses
        ``particle . params.sensor_offset`` (the offset turns with each particle).
    params : MCLParams
    rng : numpy.random.Generator

    Returns
    -------
    (N, 3) ndarray
        The resampled particles.

    Notes
    -----
    The loop it vectorises (Probabilistic Robotics Table 4.3 / 8.2)::

        for i in range(N):
            x_i = sample_motion_model_velocity(x_i, u, dt)     # predict
            w_i = p(z | x_i, m)                                # weight
        draw N particles with probability proportional to w_i  # resample
    """
    p = as_batch(particles, "particles", 3)
    predicted = sample_motion_model_velocity(p, twist, dt, params.motion_cov, rng)
    sensor_poses = se2_compose(predicted, params.sensor_offset)
    z_star = raycaster.cast(sensor_poses, angles)
    log_w = scan_log_likelihood(z, z_star, params.beam)
    w = normalize_log_weights(log_w)
    return predicted[resample(w, rng)]


def mcl_step_weighted(
    particles: Any,
    log_w: Any,
    twist: Any,
    dt: float,
    z: Any,
    angles: Any,
    raycaster: Raycaster,
    params: MCLParams,
    rng: np.random.Generator,
    ess_threshold: float = 0.5,
) -> FloatArray:
    """One MCL step that carries log-weights and resamples only when the ESS is low.

    Parameters
    ----------
    particles : (N, 3) array_like [m, m, rad]
    log_w : (N,) array_like
        Log-weights of the particles (any constant offset; ``-inf`` for a
        particle of weight zero).
    twist, dt, z, angles, raycaster, params, rng
        As in :func:`mcl_step`.
    ess_threshold : float
        Resample when the effective sample size of the new weights is below
        ``ess_threshold * N``; in ``[0, 1]`` (0 never resamples, 1 resamples
        unless the weights are exactly uniform).

    Returns
    -------
    (N, 4) ndarray [m, m, rad, -]
        The particles and their new log-weights in the last column,
        ``out[:, :3]`` and ``out[:, 3]``, normalised so that
        ``exp(out[:, 3])`` sums to one. Without resampling the particles
        are the predicted ones and ``log_w' = log_w + log p(z | x', m) -
        LSE(...)``; after resampling every log-weight is ``-log N``.

    Raises
    ------
    InputError
        If ``log_w`` does not have shape ``(N,)``, is NaN or ``+inf``, or
        ``ess_threshold`` is outside ``[0, 1]``.

    Notes
    -----
    Probabilistic Robotics Table 4.3 / 8.2 with the weights kept between
    steps (Section 4.3.4, "sampling variance"): resampling every step
    throws away the information in the weights and adds sampling noise.
    All in logs, because a 360-beam log-likelihood is far below -745::

        for i in range(N):
            x_i = sample_motion_model_velocity(x_i, u, dt)
            log_w_i = log_w_i + log p(z | x_i, m)
        log_w = log_w - LSE(log_w)
        if ESS(exp(log_w)) < ess_threshold * N:
            draw N particles with probability exp(log_w_i); log_w_i = -log N

    Examples
    --------
    >>> from labkit.grid import OccupancyGrid
    >>> rc = Raycaster(OccupancyGrid(np.zeros((10, 10), np.int8), 0.1), 3.5)
    >>> out = mcl_step_weighted(np.zeros((4, 3)), np.log([0.1, 0.2, 0.3, 0.4]), [0, 0, 0], 0.1,
    ...                         [np.nan], [0.0], rc, MCLParams(), np.random.default_rng(0))
    >>> out.shape, np.round(np.exp(out[:, 3]), 6).tolist()
    ((4, 4), [0.1, 0.2, 0.3, 0.4])
    """
    p = as_batch(particles, "particles", 3)
    lw = as_vector(log_w, "log_w", finite=False)
    n = len(p)
    if lw.shape != (n,) or np.any(np.isnan(lw)) or np.any(lw == np.inf):
        msg = f"log_w must be ({n},) log-weights without NaN or +inf, got shape {lw.shape}"
        raise InputError(msg)
    if not 0.0 <= float(ess_threshold) <= 1.0:
        msg = f"ess_threshold must be in [0, 1], got {ess_threshold!r}"
        raise InputError(msg)
    predicted = sample_motion_model_velocity(p, twist, dt, params.motion_cov, rng)
    z_star = raycaster.cast(se2_compose(predicted, params.sensor_offset), angles)
    new_log_w = lw + scan_log_likelihood(z, z_star, params.beam)
    w = normalize_log_weights(new_log_w)
    if effective_sample_size(w) < float(ess_threshold) * n:
        return np.column_stack([predicted[resample(w, rng)], np.full(n, -np.log(n))])
    return np.column_stack([predicted, new_log_w - log_sum_exp(new_log_w)])


def augmented_mcl_update(
    log_w_slow: float,
    log_w_fast: float,
    log_w_avg: float,
    alpha_slow: float,
    alpha_fast: float,
) -> FloatArray:
    """Augmented MCL's two running averages of the scan likelihood, in logs.

    Parameters
    ----------
    log_w_slow, log_w_fast : float
        ``log w_slow`` and ``log w_fast`` before this scan; ``-inf`` for the
        book's start ``w_slow = w_fast = 0``.
    log_w_avg : float
        ``log w_avg``, the log of this scan's mean likelihood over the
        particles (far below -745 for a 360-beam scan).
    alpha_slow, alpha_fast : float
        Averaging rates in ``[0, 1]``, ``alpha_slow << alpha_fast``.

    Returns
    -------
    (2,) ndarray
        ``[log w_slow', log w_fast']`` with ``w' = w + alpha (w_avg - w) =
        (1 - alpha) w + alpha w_avg``, computed without leaving log space:
        ``log w' = logaddexp(log(1 - alpha) + log w, log(alpha) + log w_avg)``.
        ``alpha = 0`` keeps ``w``; ``alpha = 1`` gives ``w_avg``.

    Raises
    ------
    InputError
        If an alpha is outside ``[0, 1]`` or a log is NaN or ``+inf``.

    References
    ----------
    Probabilistic Robotics, Table 8.3 (lines 8, 10 and 11).

    Examples
    --------
    >>> np.round(augmented_mcl_update(-1000.0, -1000.0, -1000.0 + np.log(3), 0.5, 0.5), 6)
    array([-999.306853, -999.306853])
    """
    logs = np.array([log_w_slow, log_w_fast, log_w_avg], dtype=np.float64)
    if np.any(np.isnan(logs)) or np.any(logs == np.inf):
        msg = f"log w_slow, log w_fast and log w_avg must not be NaN or +inf, got {logs.tolist()}"
        raise InputError(msg)
    out = np.empty(2)
    for i, alpha in enumerate((alpha_slow, alpha_fast)):
        a = float(alpha)
        if not 0.0 <= a <= 1.0:
            msg = f"alpha_slow and alpha_fast must be in [0, 1], got {alpha_slow}, {alpha_fast}"
            raise InputError(msg)
        keep = np.log1p(-a) if a < 1 else -np.inf
        take = np.log(a) if a > 0 else -np.inf
        out[i] = np.logaddexp(keep + logs[i], take + logs[2])
    return out


def random_particle_count(n: int, log_w_slow: float, log_w_fast: float) -> int:
    """How many of ``n`` particles augmented MCL replaces by random ones.

    Parameters
    ----------
    n : int
        Particles drawn in this resampling, >= 0.
    log_w_slow, log_w_fast : float
        The running averages of :func:`augmented_mcl_update`.

    Returns
    -------
    int
        ``n max(0, 1 - w_fast / w_slow)`` rounded to the nearest integer,
        the ratio taken as ``exp(log w_fast - log w_slow)`` (both ``w`` may
        underflow to 0). 0 while ``w_slow = 0`` (``log_w_slow = -inf``:
        nothing averaged yet); ``n`` when ``w_fast = 0 < w_slow``.

    Raises
    ------
    InputError
        If ``n`` is not a non-negative integer or a log is NaN or ``+inf``.

    References
    ----------
    Probabilistic Robotics, Table 8.3 (line 12: each particle is random with
    probability ``max(0, 1 - w_fast / w_slow)``; this is its expected count).

    Examples
    --------
    >>> random_particle_count(100, -2000.0, -2000.0 + np.log(0.75))
    25
    """
    if int(n) != n or n < 0:
        msg = f"n must be a non-negative integer, got {n!r}"
        raise InputError(msg)
    logs = np.array([log_w_slow, log_w_fast], dtype=np.float64)
    if np.any(np.isnan(logs)) or np.any(logs == np.inf):
        msg = f"log_w_slow and log_w_fast must not be NaN or +inf, got {logs.tolist()}"
        raise InputError(msg)
    if logs[0] == -np.inf:
        return 0
    ratio = float(np.exp(logs[1] - logs[0]))
    return int(np.rint(int(n) * max(0.0, 1.0 - ratio)))


def inject_random_particles(
    particles: Any, fraction: float, grid: OccupancyGrid, rng: np.random.Generator
) -> FloatArray:
    """Replace a fixed fraction of the particles by poses drawn uniformly over free space.

    Parameters
    ----------
    particles : (N, 3) array_like [m, m, rad]
    fraction : float
        In ``[0, 1]``; ``k = round(fraction N)`` particles are replaced.
    grid : OccupancyGrid
        The map whose free space the new poses are drawn from.
    rng : numpy.random.Generator
        Picks which particles go (``k`` distinct indices, every set of ``k``
        equally likely) and draws their replacements
        (:func:`initialize_particles_uniform`).

    Returns
    -------
    (N, 3) ndarray [m, m, rad]
        A copy of ``particles`` with ``k`` rows replaced; the others unchanged
        and in place.

    Raises
    ------
    InputError
        If ``fraction`` is outside ``[0, 1]``.

    Notes
    -----
    The fixed-fraction alternative to augmented MCL (Probabilistic Robotics
    Section 8.3.5): random particles are always there, whether the robot is
    lost or not, so a converged filter pays for them in accuracy.

    Examples
    --------
    >>> from labkit.grid import OccupancyGrid
    >>> g = OccupancyGrid(np.zeros((10, 10), np.int8), 0.1)
    >>> out = inject_random_particles(np.full((20, 3), 5.0), 0.1, g, np.random.default_rng(1))
    >>> int(np.sum(np.any(out != 5.0, axis=1)))
    2
    """
    p = as_batch(particles, "particles", 3).copy()
    f = float(fraction)
    if not 0.0 <= f <= 1.0:
        msg = f"fraction must be in [0, 1], got {fraction!r}"
        raise InputError(msg)
    k = round(f * len(p))
    if k == 0:
        return p
    slots = rng.choice(len(p), size=k, replace=False)
    p[slots] = initialize_particles_uniform(grid, k, rng)
    return p


@dataclass(frozen=True)
class MCLFunctions:
    """The building blocks :class:`ParticleFilter` and the demos call; defaults are the references.

    The one seam through which localization calls a graded function: the
    filter calls every building block through this record, and the demos'
    scan fit calls its ``beam_endpoints``. A student's functions replace
    the references with :meth:`from_namespace` (e.g. from
    ``labkit.student.load_functions(...)`` or ``globals()``), so the filter
    and the demos run on the student's own code.
    """

    initialize_particles_uniform: Callable[..., Any] = initialize_particles_uniform
    sample_motion_model_velocity: Callable[..., Any] = sample_motion_model_velocity
    sample_motion_model_odometry: Callable[..., Any] = sample_motion_model_odometry
    scan_log_likelihood: Callable[..., Any] = scan_log_likelihood
    likelihood_field_log_likelihood: Callable[..., Any] = likelihood_field_log_likelihood
    normalize_log_weights: Callable[..., Any] = normalize_log_weights
    effective_sample_size: Callable[..., Any] = effective_sample_size
    resample: Callable[..., Any] = resample
    estimate_pose: Callable[..., Any] = estimate_pose
    se2_compose: Callable[..., Any] = se2_compose
    beam_endpoints: Callable[..., Any] = beam_endpoints
    augmented_mcl_update: Callable[..., Any] = augmented_mcl_update
    random_particle_count: Callable[..., Any] = random_particle_count
    inject_random_particles: Callable[..., Any] = inject_random_particles

    @classmethod
    def from_namespace(cls, namespace: Mapping[str, object]) -> MCLFunctions:
        """Take every building block found (and callable) in ``namespace``, e.g. ``globals()``."""
        found: dict[str, Callable[..., Any]] = {}
        for f in fields(cls):
            value = namespace.get(f.name)
            if callable(value):
                found[f.name] = value
        return cls(**found)


@dataclass(frozen=True)
class FilterConfig:
    """Settings of :class:`ParticleFilter`.

    Parameters
    ----------
    n_particles : int
        Particles kept once the cloud has converged.
    n_global : int
        Particles spread over the map by :meth:`ParticleFilter.initialize_global`;
        the cloud shrinks to ``n_particles`` at the first resampling after its
        spread falls below ``shrink_spread`` (a two-level KLD-sampling).
    shrink_spread : float [m]
    motion : {"odometry", "velocity"}
        Predict from wheel odometry (Table 5.6) or from commanded twists.
    motion_cov : (3, 3) ndarray
        Twist noise of the velocity model [(m/s)^2, (m/s)^2, (rad/s)^2].
    odom_alphas : (4,) ndarray
        Noise of the odometry model (Table 5.6).
    measurement : {"field", "beam"}
        Likelihood field (Table 6.3) or beam mixture (Table 6.1).
    n_beams : int
        Beams used per scan, evenly spread over the valid ones.
    likelihood_scale : float
        Exponent applied to the scan likelihood (``log_w += scale * log p``);
        below one it tempers the over-confidence of treating beams as
        independent.
    resample_ess : float
        Resample when ESS < ``resample_ess * N``.
    injection : {"augmented", "fixed", "none"}
        Random particles at each resampling: augmented MCL's count
        (Table 8.3, :func:`random_particle_count`), a fixed fraction
        ``random_fraction`` (:func:`inject_random_particles`), or none.
    random_fraction : float
        The fraction replaced at each resampling with ``injection="fixed"``.
    alpha_slow, alpha_fast : float
        Augmented MCL averaging rates (Table 8.3, :func:`augmented_mcl_update`);
        ``alpha_fast = 0`` disables random-particle injection. Both averages
        start at the first scan's mean likelihood (the book starts them at 0,
        which keeps ``w_fast / w_slow`` high for about ``1 / alpha_slow`` scans).
    injection_threshold : float
        Random particles are injected only when ``w_fast / w_slow`` falls
        below this ratio, then a fraction ``1 - ratio / threshold`` of them
        (the book's ``max(0, 1 - w_fast / w_slow)`` with ``w_slow`` scaled by
        the threshold, a dead band so that a few cluttered scans do not
        scatter a good cloud). While injecting, the cloud grows towards
        ``n_global`` in proportion, so a kidnapped robot is searched for with
        as many particles as a robot waking up.
    update_min_d, update_min_a : float [m, rad]
        After the first scan, a scan is used only once the robot has moved
        this far or turned this much since the last used scan (as AMCL
        does): a robot standing still would otherwise resample the same
        evidence over and over and collapse its cloud onto one particle.
    cluster_radius : float [m]
        :meth:`ParticleFilter.estimate` averages the particles within this
        distance of the heaviest part of the cloud, so injected particles do
        not pull the estimate towards the map's centre.
    """

    n_particles: int = 2000
    n_global: int = 20000
    shrink_spread: float = 0.5
    motion: Literal["odometry", "velocity"] = "odometry"
    motion_cov: FloatArray = field(default_factory=lambda: np.diag([0.03, 0.01, 0.1]) ** 2)
    odom_alphas: FloatArray = field(default_factory=lambda: np.array([0.1, 0.02, 0.1, 0.05]))
    measurement: Literal["field", "beam"] = "field"
    n_beams: int = 60
    likelihood_scale: float = 0.1
    beam: BeamModelParams = field(default_factory=BeamModelParams)
    field_params: LikelihoodFieldParams = field(default_factory=LikelihoodFieldParams)
    resample_ess: float = 0.5
    injection: Literal["augmented", "fixed", "none"] = "augmented"
    random_fraction: float = 0.1
    alpha_slow: float = 0.001
    alpha_fast: float = 0.1
    injection_threshold: float = 0.5
    cluster_radius: float = 0.75
    update_min_d: float = 0.02
    update_min_a: float = 0.03

    def __post_init__(self) -> None:
        positive(self.n_particles, "n_particles")
        if self.n_global < self.n_particles:
            msg = f"n_global ({self.n_global}) must be >= n_particles ({self.n_particles})"
            raise InputError(msg)
        positive(self.n_beams, "n_beams")
        positive(self.likelihood_scale, "likelihood_scale")
        if self.motion not in ("odometry", "velocity"):
            msg = f"motion must be 'odometry' or 'velocity', got {self.motion!r}"
            raise InputError(msg)
        if self.measurement not in ("field", "beam"):
            msg = f"measurement must be 'field' or 'beam', got {self.measurement!r}"
            raise InputError(msg)
        if self.injection not in ("augmented", "fixed", "none"):
            msg = f"injection must be 'augmented', 'fixed' or 'none', got {self.injection!r}"
            raise InputError(msg)
        if not 0.0 <= self.random_fraction <= 1.0:
            msg = f"random_fraction must be in [0, 1], got {self.random_fraction}"
            raise InputError(msg)
        if not 0.0 <= self.alpha_slow <= self.alpha_fast <= 1.0:
            msg = (
                f"need 0 <= alpha_slow <= alpha_fast <= 1, got {self.alpha_slow}, {self.alpha_fast}"
            )
            raise InputError(msg)

    def with_(self, **changes: Any) -> FilterConfig:
        """Return a copy with some settings changed."""
        return replace(self, **changes)


class ParticleFilter:
    """Augmented Monte Carlo localization on an occupancy grid.

    Parameters
    ----------
    grid : OccupancyGrid
        The map the robot localizes in.
    config : FilterConfig
    rng : numpy.random.Generator
    laser_pose : (3,) array_like [m, m, rad]
        Pose of the laser in the base frame.
    max_range : float [m]
        The sensor's maximum range (z_max).
    functions : MCLFunctions, optional
        Building blocks to call; the reference implementations by default.

    References
    ----------
    Probabilistic Robotics, Table 8.2 (MCL) and Table 8.3 (augmented MCL).
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        config: FilterConfig,
        rng: np.random.Generator,
        *,
        laser_pose: Any = (0.0, 0.0, 0.0),
        max_range: float = 3.5,
        functions: MCLFunctions | None = None,
    ) -> None:
        self.grid = grid
        self.config = config
        self.rng = rng
        self.laser_pose = as_poses(laser_pose, "laser_pose").reshape(3)
        self.max_range = positive(max_range, "max_range")
        self.fn = functions or MCLFunctions()
        self.beam_params = replace(config.beam, z_max=self.max_range)
        self.field_params = replace(config.field_params, z_max=self.max_range)
        self._raycaster: Raycaster | None = None
        self._field: DistanceField | None = None
        self.particles = np.zeros((0, 3))
        self.log_w = np.zeros(0)
        self.log_w_slow = -np.inf
        self.log_w_fast = -np.inf
        self.injected = 0
        self._moved = np.array([np.inf, np.inf])  # [m, rad] since the last used scan

    # -- set-up -------------------------------------------------------------
    def initialize_global(self) -> None:
        """Spread ``n_global`` particles uniformly over free space (the wake-up robot problem)."""
        n = self.config.n_global
        self.particles = as_batch(
            self.fn.initialize_particles_uniform(self.grid, n, self.rng), "particles", 3
        )
        self.log_w = np.full(n, -np.log(n))
        self.log_w_slow = self.log_w_fast = -np.inf
        self._moved = np.array([np.inf, np.inf])

    def initialize_at(self, pose: Any, std: Any = (0.1, 0.1, 0.1)) -> None:
        """Start from a Gaussian around a known pose (position tracking)."""
        n = self.config.n_particles
        mean = as_poses(pose, "pose").reshape(3)
        sd = as_float_array(std, "std").reshape(3)
        p = mean + self.rng.standard_normal((n, 3)) * sd
        p[:, 2] = wrap_angle(p[:, 2])
        self.particles = p
        self.log_w = np.full(n, -np.log(n))

    @property
    def raycaster(self) -> Raycaster:
        """The beam model's raycaster, built on first use."""
        if self._raycaster is None:
            self._raycaster = Raycaster(self.grid, self.max_range)
        return self._raycaster

    @property
    def field(self) -> DistanceField:
        """The likelihood field's distance map, built on first use."""
        if self._field is None:
            self._field = DistanceField(self.grid)
        return self._field

    # -- the filter ---------------------------------------------------------
    def predict_velocity(self, twist: Any, dt: float) -> None:
        """Move every particle by a commanded body-frame twist held for ``dt`` seconds."""
        self.particles = self.fn.sample_motion_model_velocity(
            self.particles, twist, dt, self.config.motion_cov, self.rng
        )
        u = as_float_array(twist, "twist").reshape(3) * float(dt)
        self._moved += [np.hypot(u[0], u[1]), abs(u[2])]

    def predict_odometry(self, odom_prev: Any, odom_now: Any) -> None:
        """Move every particle by the odometry increment between two odometry poses."""
        self.particles = self.fn.sample_motion_model_odometry(
            self.particles, odom_prev, odom_now, self.config.odom_alphas, self.rng
        )
        a = as_poses(odom_prev, "odom_prev").reshape(3)
        b = as_poses(odom_now, "odom_now").reshape(3)
        self._moved += [np.hypot(b[0] - a[0], b[1] - a[1]), abs(float(wrap_angle(b[2] - a[2])))]

    def scan_log_likelihoods(self, z: Any, angles: Any) -> FloatArray:
        """``(N,)`` log p(z | x_i, m) for a scan, on a subsample of the valid beams."""
        ranges = as_vector(z, "z", finite=False)
        ang = as_vector(angles, "angles")
        if ranges.shape != ang.shape:
            msg = f"z and angles must have the same shape, got {ranges.shape} and {ang.shape}"
            raise InputError(msg)
        idx = _spread_valid(ranges, self.beam_params.range_min, self.max_range, self.config.n_beams)
        if idx.size == 0:
            return np.zeros(len(self.particles))
        if self.config.measurement == "beam":
            sensor = self.fn.se2_compose(self.particles, self.laser_pose)
            z_star = self.raycaster.cast(sensor, ang[idx])
            ll = self.fn.scan_log_likelihood(ranges[idx], z_star, self.beam_params)
        else:
            ll = self.fn.likelihood_field_log_likelihood(
                self.particles,
                ranges[idx],
                ang[idx],
                self.field,
                self.field_params,
                self.laser_pose,
            )
        return np.asarray(ll, dtype=np.float64)

    def update(self, z: Any, angles: Any) -> bool:
        """Weight by a scan; resample (with injection) when the ESS is low.

        The scan is skipped (see ``update_min_d``) while the robot has not
        moved since the last scan used.

        Returns
        -------
        bool
            Whether the particles were resampled.
        """
        c = self.config
        if self._moved[0] < c.update_min_d and self._moved[1] < c.update_min_a:
            return False
        self._moved = np.zeros(2)
        ll = self.config.likelihood_scale * self.scan_log_likelihoods(z, angles)
        self._track_average_likelihood(ll)
        self.log_w = self.log_w + ll
        w = np.asarray(self.fn.normalize_log_weights(self.log_w), dtype=np.float64)
        self.log_w = np.log(np.maximum(w, 1e-300))
        n = len(self.particles)
        ess = float(self.fn.effective_sample_size(w))
        if ess >= self.config.resample_ess * n and self._random_count(n) == 0:
            return False
        self._resample(w)
        return True

    def _track_average_likelihood(self, ll: FloatArray) -> None:
        """Update log w_slow and log w_fast with the log of the weighted mean likelihood."""
        w_prev = np.exp(self.log_w - np.max(self.log_w))
        w_prev /= w_prev.sum()
        m = float(np.max(ll))
        log_avg = m + float(np.log(w_prev @ np.exp(ll - m)))
        if not np.isfinite(self.log_w_slow):
            self.log_w_slow = self.log_w_fast = log_avg
            return
        c = self.config
        slow, fast = np.asarray(
            self.fn.augmented_mcl_update(
                self.log_w_slow, self.log_w_fast, log_avg, c.alpha_slow, c.alpha_fast
            ),
            dtype=np.float64,
        ).reshape(2)
        self.log_w_slow, self.log_w_fast = float(slow), float(fast)

    def _random_count(self, n: int) -> int:
        """Augmented MCL's random particles among ``n`` (0 unless ``injection="augmented"``)."""
        c = self.config
        if c.injection != "augmented" or c.alpha_fast == 0 or not np.isfinite(self.log_w_slow):
            return 0
        # the dead band: w_fast / (threshold w_slow)
        slow = self.log_w_slow + float(np.log(c.injection_threshold))
        return int(self.fn.random_particle_count(int(n), slow, self.log_w_fast))

    def _resample(self, w: FloatArray) -> None:
        c = self.config
        idx = np.asarray(self.fn.resample(w, self.rng), dtype=np.intp)
        n = len(idx)
        grow = self._random_count(c.n_global - c.n_particles)
        if grow > 0:
            n = max(n, c.n_particles + grow)
        elif n > c.n_particles and self.spread()[0] < c.shrink_spread:
            n = c.n_particles
        if n != len(idx):
            idx = idx[self.rng.choice(len(idx), size=n, replace=n > len(idx))]
        new = self.particles[idx]
        fraction = c.random_fraction if c.injection == "fixed" else self._random_count(n) / n
        n_inject = round(fraction * n)
        if n_inject:
            new = as_batch(
                self.fn.inject_random_particles(new, fraction, self.grid, self.rng), "particles", 3
            )
        self.injected = n_inject
        self.particles = new
        self.log_w = np.full(n, -np.log(n))

    # -- read-out -----------------------------------------------------------
    @property
    def weights(self) -> FloatArray:
        """``(N,)`` normalised weights."""
        w: FloatArray = np.exp(self.log_w - np.max(self.log_w))
        out: FloatArray = w / w.sum()
        return out

    def estimate(self) -> FloatArray:
        """``(3,)`` weighted mean pose (circular mean heading) of the dominant cluster."""
        keep = self._dominant_cluster()
        w = self.weights[keep]
        return np.asarray(
            self.fn.estimate_pose(self.particles[keep], w / w.sum()), dtype=np.float64
        )

    def spread(self) -> FloatArray:
        """``(2,)`` ``[position spread m, heading spread rad]`` of the dominant cluster."""
        keep = self._dominant_cluster()
        w = self.weights[keep]
        return pose_spread(self.particles[keep], w / w.sum())

    def _dominant_cluster(self) -> np.ndarray:
        """Mask of the particles near the heaviest part of the cloud.

        The heaviest cell of a coarse histogram (cell = ``cluster_radius``) seeds
        two mean-shift steps with a disc of ``cluster_radius``.
        """
        p, w, r = self.particles, self.weights, self.config.cluster_radius
        cells = np.floor(p[:, :2] / r).astype(np.int64)
        keys, inverse = np.unique(cells, axis=0, return_inverse=True)
        mass = np.bincount(inverse.ravel(), weights=w, minlength=len(keys))
        centre = (keys[int(np.argmax(mass))] + 0.5) * r
        keep = np.ones(len(p), dtype=bool)
        for _ in range(2):
            near = np.hypot(*(p[:, :2] - centre).T) <= r
            if not near.any() or w[near].sum() <= 0:
                break
            keep = near
            centre = w[keep] @ p[keep, :2] / w[keep].sum()
        return keep


def _spread_valid(z: FloatArray, range_min: float, range_max: float, k: int) -> np.ndarray:
    """Indices of up to ``k`` valid beams spread evenly over the valid ones."""
    with np.errstate(invalid="ignore"):
        valid = np.flatnonzero(np.isfinite(z) & (z >= max(range_min, 1e-9)) & (z <= range_max))
    if valid.size <= k:
        return valid
    pick = np.linspace(0, valid.size - 1, k).round().astype(np.intp)
    return valid[pick]
