"""The demos behind ``labkit demo``: mapping and global relocalization on recordings.

Design
------
A demo is three steps, each a function of its own so notebooks and tests can
call them one at a time:

1. *load*: :func:`load_recording` reads a ROS 1 bag, a ROS 2 bag folder, a
   CMU Wean Hall or CARMEN log, or a shipped dataset by name;
   :func:`load_grid` reads a map_server yaml or a Wean ``.dat`` map.
2. *run*: :func:`localize` runs :class:`labkit.mcl.ParticleFilter` over every
   scan (prediction from odometry or from commanded twists) and returns a
   :class:`LocalizationRun`; :func:`build_map` integrates every scan into a
   :class:`labkit.mapping.OccupancyMapper` at known poses.
3. *report*: :func:`localization_metrics` turns a run into numbers
   (convergence time, errors after convergence when ground truth exists, and
   always the *scan fit*: the median distance from scan endpoints at the
   estimated pose to the nearest occupied cell, which needs no ground
   truth), and the ``run_*_demo`` functions write PNG, GIF, JSON and maps.

Demos take an optional :class:`labkit.mcl.MCLFunctions`, so a student's own
functions can drive the whole demo.
"""

from __future__ import annotations

import gzip
import json
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from labkit._checks import FloatArray
from labkit.errors import InputError, LabkitError, MapMismatchError
from labkit.geometry import angle_diff
from labkit.grid import OccupancyGrid
from labkit.io.recording import Recording, interpolate_poses, twists_at
from labkit.mcl import FilterConfig, MCLFunctions, ParticleFilter
from labkit.sensor import DistanceField, beam_endpoints, valid_beams

__all__ = [
    "LocalizationRun",
    "MapMismatchError",
    "build_map",
    "load_grid",
    "load_recording",
    "localization_metrics",
    "localize",
    "run_localize_demo",
    "run_map_demo",
    "run_trials",
    "scan_fit",
]

#: Success thresholds of global relocalization (issue 3).
POSITION_TOL = 0.2
HEADING_TOL = np.radians(10.0)
#: Scan fit (fraction of endpoints on walls) below which, after localization, the map is
#: declared not to match the bag.
MISMATCH_FIT = 0.65
#: Scan fit from which a run counts as converged when there is no ground truth.
CONVERGED_FIT = 0.7
DEFAULT_BAG = "arena_relocalization"
DEFAULT_MAP = "arena_map"




# -- load -------------------------------------------------------------------------------------
def _resolve(path_or_name: str | Path) -> Path:
    """A path as given, or the file of the shipped dataset of that name."""
    p = Path(path_or_name)
    if p.exists():
        return p
    from labkit import datasets

    if str(path_or_name) in {d["name"] for d in datasets.list_datasets()}:
        return datasets.dataset_path(str(path_or_name))
    msg = f"no such file, folder or shipped dataset: {str(path_or_name)!r}"
    raise InputError(msg)


def _log_kind(path: Path) -> str:
    """``"wean"`` or ``"carmen"``, from the first informative lines of a text log."""
    opener: Any = gzip.open if path.suffix == ".gz" else open
    try:
        with opener(path, "rt", errors="replace") as f:
            for _, line in zip(range(2000), f, strict=False):
                head = line.split(maxsplit=1)[:1]
                if head and head[0] in ("FLASER", "ROBOTLASER1", "ODOM"):
                    return "carmen"
                if head and head[0] in ("O", "L"):
                    return "wean"
    except (OSError, EOFError, UnicodeError) as err:
        msg = f"{path}: cannot read log: {err}"
        raise LabkitError(msg) from err
    msg = f"{path}: neither a CMU Wean Hall log (O/L lines) nor a CARMEN log (FLASER lines)"
    raise LabkitError(msg)


def load_recording(bag: str | Path, topics: Mapping[str, str | None] | None = None) -> Recording:
    """Read a recording: ROS 1 / ROS 2 bag, Wean or CARMEN log, or a shipped dataset name.

    Parameters
    ----------
    bag : str or Path
    topics : mapping, optional
        ``scan_topic``, ``odom_topic``, ``cmd_topic``, ``ground_truth_topic``
        overrides for bags (None values keep the defaults).

    Raises
    ------
    LabkitError
        ``BagReadError``, ``TopicNotFoundError``, ``LogFormatError`` or
        ``InputError`` with the file named.
    """
    path = _resolve(bag)
    name = path.name.lower()
    if name.endswith((".log", ".log.gz", ".txt", ".txt.gz")) or (
        name.endswith(".gz") and not name.endswith(".bag.gz")
    ):
        from labkit.io import logs

        reader = logs.read_wean_log if _log_kind(path) == "wean" else logs.read_carmen_log
        return reader(path)
    from labkit.io.bags import read_bag

    kwargs: dict[str, Any] = {k: v for k, v in (topics or {}).items() if v is not None}
    return read_bag(path, **kwargs)


def load_grid(map_path: str | Path) -> OccupancyGrid:
    """Read a map_server yaml (any mode) or a CMU Wean ``.dat`` / ``.dat.gz`` map."""
    path = _resolve(map_path)
    if path.name.lower().endswith((".dat", ".dat.gz")):
        from labkit.io.logs import read_wean_map

        return read_wean_map(path)
    from labkit.io.maps import load_map

    return load_map(path)


# -- run: localization ------------------------------------------------------------------------
@dataclass
class LocalizationRun:
    """What a relocalization run produced, one entry per scan.

    Attributes
    ----------
    times : (T,) ndarray [s] since the first scan
    estimates : (T, 3) ndarray [m, m, rad]
    spreads : (T, 2) ndarray [m, rad]
    truth : (T, 3) ndarray or None
    fit : (T,) ndarray [m]
        Scan fit at the estimate (see :func:`scan_fit`).
    frames : list of (n, 3) ndarray
        Particle snapshots (subsampled) at ``frame_steps``.
    frame_steps : list of int
    prior : (n, 3) ndarray
        The initial cloud, before the first scan (subsampled).
    seconds_per_scan : float
        Wall-clock filter time per scan.
    """

    times: FloatArray
    estimates: FloatArray
    spreads: FloatArray
    truth: FloatArray | None
    fit: FloatArray
    frames: list[FloatArray] = field(default_factory=list)
    frame_steps: list[int] = field(default_factory=list)
    prior: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    seconds_per_scan: float = 0.0


def scan_fit(
    recording: Recording, field_: DistanceField, poses: FloatArray, steps: Iterable[int]
) -> FloatArray:
    """Fraction of each scan's endpoints that land on a wall of the map.

    An endpoint at range ``z`` lands on a wall when it lies within
    ``max(0.1 m, 3 cells, 0.03 z)`` of an occupied cell (the last term
    allows for a degree of map or heading error on long beams).

    Parameters
    ----------
    recording : Recording
    field_ : DistanceField
        Distance map of the map the poses are in.
    poses : (T, 3) ndarray
        Robot pose at each scan.
    steps : iterable of int
        Scan indices to score.

    Returns
    -------
    (len(steps),) ndarray in [0, 1]
        NaN for a scan without a valid beam. A well localized robot in the
        right map scores about 0.9 (clutter and unmapped things take the
        rest); a lost one, or one in the wrong map, scores about 0.5.
    """
    scans = recording.scans
    angles = scans.angles
    tol = max(0.1, 3 * field_.grid.resolution)
    out = []
    for k in steps:
        z = np.asarray(scans.ranges[k], dtype=np.float64)
        ok = valid_beams(z, scans.range_min, scans.range_max)
        ok &= z < scans.range_max
        if not ok.any():
            out.append(np.nan)
            continue
        ends = beam_endpoints(poses[k][None], z[ok], angles[ok], recording.laser_pose)[0]
        out.append(float(np.mean(field_.lookup(ends) <= np.maximum(tol, 0.03 * z[ok]))))
    return np.asarray(out, dtype=np.float64)


def _motion_kind(recording: Recording, motion: str) -> str:
    if motion == "auto":
        if recording.odom is not None and len(recording.odom) > 1:
            return "odometry"
        if recording.cmd is not None and len(recording.cmd) > 0:
            return "velocity"
        msg = (
            f"{recording.source}: the recording has neither odometry nor commanded twists "
            "(cmd_vel): nothing to predict the motion from (see --odom-topic, --cmd-topic)"
        )
        raise InputError(msg)
    if motion == "odometry" and (recording.odom is None or len(recording.odom) < 2):
        msg = f"{recording.source}: --motion odometry needs odometry, and the recording has none"
        raise InputError(msg)
    if motion == "velocity" and recording.cmd is None:
        msg = f"{recording.source}: --motion velocity needs commanded twists (cmd_vel), none found"
        raise InputError(msg)
    return motion


def localize(
    recording: Recording,
    grid: OccupancyGrid,
    config: FilterConfig,
    rng: np.random.Generator,
    *,
    functions: MCLFunctions | None = None,
    n_frames: int = 40,
    progress: bool = False,
    max_scans: int | None = None,
) -> LocalizationRun:
    """Global relocalization over every scan of a recording.

    Parameters
    ----------
    recording : Recording
    grid : OccupancyGrid
        The map of the recording's world.
    config : FilterConfig
        Its ``motion`` chooses odometry or commanded twists.
    rng : numpy.random.Generator
    functions : MCLFunctions, optional
        The filter's building blocks (reference by default).
    n_frames : int
        Particle snapshots kept for the animation.
    progress : bool
        Show a tqdm progress bar.
    max_scans : int, optional
        Stop after this many scans.

    Returns
    -------
    LocalizationRun
    """
    scans = recording.scans
    n = len(scans) if max_scans is None else min(len(scans), int(max_scans))
    if n < 2:
        msg = f"{recording.source}: need at least 2 scans to localize, got {n}"
        raise InputError(msg)
    pf = ParticleFilter(
        grid,
        config,
        rng,
        laser_pose=recording.laser_pose,
        max_range=scans.range_max,
        functions=functions,
    )
    stamps = scans.stamps[:n]
    odom = None if recording.odom is None else interpolate_poses(recording.odom, stamps)
    cmd = None if recording.cmd is None else twists_at(recording.cmd, stamps)
    if config.motion == "odometry":
        cmd = None
    else:
        odom = None
    truth = (
        None
        if recording.ground_truth is None
        else interpolate_poses(recording.ground_truth, stamps)
    )
    early = {k for k in (0, 1, 2, 4, 8, 16) if k < n}  # the collapse happens early: show it
    frame_steps = sorted(early | set(np.linspace(0, n - 1, min(n, n_frames)).round().astype(int)))
    est, spread, frames = np.zeros((n, 3)), np.zeros((n, 2)), []
    angles = scans.angles
    pf.initialize_global()
    prior = pf.particles[:: max(1, len(pf.particles) // 1500)].copy()
    t0 = time.perf_counter()
    for k in _progress(range(n), progress, "localizing"):
        if k > 0:
            if odom is not None:
                pf.predict_odometry(odom[k - 1], odom[k])
            else:
                assert cmd is not None
                pf.predict_velocity(cmd[k - 1], (stamps[k] - stamps[k - 1]) * 1e-9)
        pf.update(np.asarray(scans.ranges[k], dtype=np.float64), angles)
        est[k], spread[k] = pf.estimate(), pf.spread()
        if k in frame_steps:
            frames.append(pf.particles[:: max(1, len(pf.particles) // 1500)].copy())
    elapsed = time.perf_counter() - t0
    fit = scan_fit(recording, pf.field, est, range(n))
    return LocalizationRun(
        times=(stamps - stamps[0]) * 1e-9,
        estimates=est,
        spreads=spread,
        truth=truth,
        fit=fit,
        frames=frames,
        frame_steps=list(frame_steps),
        prior=prior,
        seconds_per_scan=elapsed / n,
    )


def _progress(it: Iterable[int], show: bool, desc: str) -> Iterable[int]:
    if not show:
        return it
    from tqdm import tqdm

    wrapped: Iterable[int] = tqdm(it, desc=desc, unit="scan", leave=False)
    return wrapped


# -- report -----------------------------------------------------------------------------------
def _settled_from(ok: np.ndarray) -> int | None:
    """First index from which ``ok`` stays true to the end, or None."""
    if ok.size == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return 0 if bad.size == 0 else int(bad[-1] + 1)


def kidnap_index(truth: FloatArray, jump: float = 0.5) -> int | None:
    """Index of the first scan after the ground truth jumps by more than ``jump`` metres."""
    steps = np.hypot(*np.diff(truth[:, :2], axis=0).T)
    idx = np.flatnonzero(steps > jump)
    return None if idx.size == 0 else int(idx[0] + 1)


def localization_metrics(run: LocalizationRun, resolution: float) -> dict[str, Any]:
    """Numbers that judge a relocalization run.

    With ground truth: position and heading error over time, convergence
    time (from when both stay under 0.2 m and 10 degrees to the end), mean
    errors after convergence, success, and for a kidnapped robot whether it
    recovered. Always: the scan fit (see :func:`scan_fit`) and the time
    from which the fit stays at or above ``CONVERGED_FIT`` with the cloud
    spread under 0.5 m, a convergence measure that needs no ground truth.
    """
    fit_ok = np.nan_to_num(run.fit, nan=0.0) >= CONVERGED_FIT
    fit_ok &= run.spreads[:, 0] < 0.5
    k_fit = _settled_from(_smooth_ok(fit_ok))
    tail = run.fit[len(run.fit) * 3 // 4 :]
    m: dict[str, Any] = {
        "scans": len(run.times),
        "duration_s": float(run.times[-1]),
        "filter_ms_per_scan": 1e3 * run.seconds_per_scan,
        "scan_fit_final": float(np.nanmedian(tail)) if np.isfinite(tail).any() else None,
        "converged_by_fit": k_fit is not None,
        "convergence_time_by_fit_s": None if k_fit is None else float(run.times[k_fit]),
        "final_estimate": run.estimates[-1].round(4).tolist(),
        "final_spread_m": float(run.spreads[-1, 0]),
        "has_ground_truth": run.truth is not None,
    }
    if run.truth is None:
        m["success"] = bool(k_fit is not None)
        return m
    pos = np.hypot(*(run.estimates[:, :2] - run.truth[:, :2]).T)
    head = np.abs(angle_diff(run.estimates[:, 2], run.truth[:, 2]))
    ok = (pos < POSITION_TOL) & (head < HEADING_TOL)
    k = _settled_from(ok)
    kid = kidnap_index(run.truth)
    m.update(
        converged=k is not None,
        convergence_time_s=None if k is None else float(run.times[k]),
        position_error_after_convergence_m=None if k is None else float(pos[k:].mean()),
        heading_error_after_convergence_deg=None
        if k is None
        else float(np.degrees(head[k:].mean())),
        final_position_error_m=float(pos[-1]),
        final_heading_error_deg=float(np.degrees(head[-1])),
        kidnapped_at_s=None if kid is None else float(run.times[kid]),
    )
    if kid is not None:
        m["recovered"] = k is not None and k >= kid
        m["recovery_time_s"] = None if not m["recovered"] else float(run.times[k] - run.times[kid])
    m["success"] = bool(k is not None)
    return m


def _smooth_ok(ok: np.ndarray, window: int = 5) -> np.ndarray:
    """True where most of the last ``window`` steps were ok (one bad scan is not divergence)."""
    c = np.convolve(ok.astype(float), np.ones(window) / window, mode="full")[: len(ok)]
    return c >= 0.6


def _errors(run: LocalizationRun) -> tuple[FloatArray, FloatArray]:
    assert run.truth is not None
    pos = np.hypot(*(run.estimates[:, :2] - run.truth[:, :2]).T)
    return pos, angle_diff(run.estimates[:, 2], run.truth[:, 2])


def write_localization_outputs(
    run: LocalizationRun, grid: OccupancyGrid, metrics: Mapping[str, Any], out_dir: Path
) -> list[Path]:
    """Write snapshots (PNG), the animation (GIF), errors or scan fit (PNG), metrics.json."""
    from labkit import plotting

    out_dir.mkdir(parents=True, exist_ok=True)
    written = [out_dir / "metrics.json"]
    written[0].write_text(json.dumps(dict(metrics), indent=2, sort_keys=True) + "\n")
    picks = sorted({0, 2, len(run.frames) // 4, len(run.frames) // 2, len(run.frames) - 1})
    fig, axes = plotting.new_figure(ncols=len(picks) + 1, figsize=(4.2 * (len(picks) + 1), 4.4))
    plotting.plot_particles(
        axes[0],
        grid,
        run.prior,
        true_pose=None if run.truth is None else run.truth[0],
        title="before the first scan: uniform over free space",
    )
    _zoom_to_data(axes[0], run, grid)
    for ax, i in zip(axes[1:], picks, strict=True):
        k = run.frame_steps[i]
        plotting.plot_particles(
            ax,
            grid,
            run.frames[i],
            estimate=run.estimates[k],
            true_pose=None if run.truth is None else run.truth[k],
            title=f"after scan {k + 1} (t = {run.times[k]:.1f} s)",
        )
        _zoom_to_data(ax, run, grid)
    written.append(plotting.save_figure(fig, out_dir / "snapshots.png"))
    truth = None if run.truth is None else run.truth[run.frame_steps]
    written.append(
        plotting.save_particle_animation(
            out_dir / "localization.gif",
            grid,
            run.frames,
            true_poses=truth,
            estimates=run.estimates[run.frame_steps],
            times=run.times[run.frame_steps],
        )
    )
    fig, (ax,) = plotting.new_figure(figsize=(7.0, 3.5))
    if run.truth is not None:
        pos, head = _errors(run)
        plotting.plot_pose_errors(ax, run.times, pos, head)
        ax.set_title("error against ground truth")
        written.append(plotting.save_figure(fig, out_dir / "errors.png"))
    else:
        ax.plot(run.times, run.fit, label="scan fit: endpoints on walls")
        ax.plot(run.times, np.minimum(run.spreads[:, 0], 1.0), label="cloud spread [m], max 1")
        ax.axhline(CONVERGED_FIT, color="gray", lw=0.8, ls="--")
        ax.set_xlabel("time [s]")
        ax.set_ylim(0, 1.05)
        ax.legend()
        ax.set_title("no ground truth: scan fit and spread")
        written.append(plotting.save_figure(fig, out_dir / "scan_fit.png"))
    return written


def _zoom_to_data(ax: Any, run: LocalizationRun, grid: OccupancyGrid) -> None:
    """Limit a map plot to the known part of the map (with a margin)."""
    known = np.argwhere(grid.data >= 0)
    if known.size == 0:
        return
    lo = grid.to_world(known.min(axis=0)) - 0.5
    hi = grid.to_world(known.max(axis=0)) + 0.5
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])


def _filter_config(
    recording: Recording, n_particles: int | None, measurement: str, motion: str, augmented: bool
) -> FilterConfig:
    config = FilterConfig(
        measurement=cast(Any, measurement), motion=cast(Any, _motion_kind(recording, motion))
    )
    changes: dict[str, Any] = {}
    if n_particles is not None:
        changes["n_particles"] = n_particles
    if not augmented:
        changes["alpha_fast"] = 0.0
        changes["alpha_slow"] = 0.0
    return config.with_(**changes)


def run_localize_demo(
    bag: str | Path | None = None,
    map_yaml: str | Path | None = None,
    out_dir: Path = Path("out/demo"),
    *,
    n_particles: int | None = None,
    seed: int = 0,
    measurement: str = "field",
    motion: str = "auto",
    topics: Mapping[str, str | None] | None = None,
    progress: bool = True,
    augmented: bool = True,
    functions: MCLFunctions | None = None,
) -> dict[str, Any]:
    """``labkit demo localize``: relocalize globally, write pictures and metrics.

    Defaults to the shipped arena relocalization drive and its map.

    Raises
    ------
    MapMismatchError
        After writing the outputs, when the scans still do not fit the map
        (the map is not of this bag's world).
    """
    recording = load_recording(bag or DEFAULT_BAG, topics)
    map_yaml = map_yaml or _default_map(bag)
    grid = load_grid(map_yaml)
    config = _filter_config(recording, n_particles, measurement, motion, augmented)
    run = localize(
        recording, grid, config, np.random.default_rng(seed), functions=functions, progress=progress
    )
    metrics = localization_metrics(run, grid.resolution)
    metrics.update(
        bag=str(bag or DEFAULT_BAG),
        map=str(map_yaml),
        seed=seed,
        particles=config.n_particles,
        measurement=config.measurement,
        motion=config.motion,
    )
    write_localization_outputs(run, grid, metrics, out_dir)
    fit = metrics["scan_fit_final"]
    if fit is None or fit < MISMATCH_FIT:
        shown = "no valid beam" if fit is None else f"{100 * fit:.0f} %"
        msg = (
            f"the scans of {metrics['bag']} do not fit the map {metrics['map']}: "
            f"only {shown} of scan endpoints land on its walls after localization "
            f"(a matching map gives over {100 * MISMATCH_FIT:.0f} %); outputs are in {out_dir}"
        )
        raise MapMismatchError(msg)
    return metrics


# -- mapping ----------------------------------------------------------------------------------
def _mapping_poses(recording: Recording, pose_source: str) -> tuple[FloatArray, str]:
    """Robot poses at the scan times, and where they came from."""
    stamps = recording.scans.stamps
    if pose_source in ("auto", "ground_truth") and recording.ground_truth is not None:
        return interpolate_poses(recording.ground_truth, stamps), "ground_truth"
    if pose_source == "ground_truth":
        msg = f"{recording.source}: --poses ground_truth asked, but the recording has none"
        raise InputError(msg)
    if recording.odom is None:
        msg = f"{recording.source}: no ground truth and no odometry: cannot map with known poses"
        raise InputError(msg)
    return interpolate_poses(recording.odom, stamps), "odometry"


def _map_bounds(
    recording: Recording, poses: FloatArray, max_range: float, margin: float = 0.5
) -> tuple[FloatArray, FloatArray]:
    """Lower-left and upper-right corners [m] covering every valid endpoint."""
    scans = recording.scans
    lo, hi = poses[:, :2].min(axis=0), poses[:, :2].max(axis=0)
    angles = scans.angles
    for k in range(0, len(scans), max(1, len(scans) // 200)):
        z = np.asarray(scans.ranges[k], dtype=np.float64)
        ok = valid_beams(z, scans.range_min, scans.range_max) & (z <= max_range)
        if ok.any():
            ends = beam_endpoints(poses[k][None], z[ok], angles[ok], recording.laser_pose)[0]
            lo, hi = np.minimum(lo, ends.min(axis=0)), np.maximum(hi, ends.max(axis=0))
    return lo - margin, hi + margin


def integrate_recording(
    mapper: Any,
    recording: Recording,
    poses: FloatArray,
    use_range: float,
    *,
    progress: bool = False,
) -> float:
    """Integrate every scan of a recording into a mapper at known poses.

    Parameters
    ----------
    mapper : OccupancyMapper
    recording : Recording
    poses : (T, 3) ndarray [m, m, rad]
        Robot pose at each scan.
    use_range : float [m]
        Returns beyond it are skipped (neither marking nor clearing): a noisy
        long return that overshoots a wall would otherwise wipe it out.
    progress : bool

    Returns
    -------
    float
        Seconds spent in the mapper per scan.
    """
    scans = recording.scans
    angles = scans.angles
    t0 = time.perf_counter()
    for k in _progress(range(len(scans)), progress, "mapping"):
        z = np.asarray(scans.ranges[k], dtype=np.float64)
        z[z > use_range] = np.nan  # invalid for the mapper: skipped
        mapper.integrate(poses[k], z, angles, recording.laser_pose, scans.range_min)
    return (time.perf_counter() - t0) / max(1, len(scans))


def default_use_range(range_max: float) -> float:
    """Longest return a map uses: 2 m for an LDS-01-class scanner, else up to 20 m."""
    from labkit.datasets import MAPPER

    return MAPPER.use_range if range_max <= 4.0 else min(range_max, 20.0)


def build_map(
    recording: Recording,
    *,
    resolution: float = 0.05,
    pose_source: str = "auto",
    use_range: float | None = None,
    progress: bool = False,
) -> tuple[Any, dict[str, Any]]:
    """Integrate every scan of a recording at known poses into a log-odds map.

    The grid covers every valid endpoint; the inverse sensor model is the
    shipped maps' (:data:`labkit.datasets.MAPPER`).

    Parameters
    ----------
    recording : Recording
    resolution : float [m / cell]
    pose_source : {"auto", "ground_truth", "odometry"}
        ``auto`` takes ground truth when the recording has it.
    use_range : float, optional [m]
        Longest return used (default :func:`default_use_range`).
    progress : bool

    Returns
    -------
    mapper : OccupancyMapper
    metrics : dict
        ``scans``, ``pose_source``, ``ms_per_scan``, ``shape``, ``use_range_m``.
    """
    from labkit.datasets import MAPPER
    from labkit.mapping import InverseSensorModel, OccupancyMapper

    scans = recording.scans
    poses, source = _mapping_poses(recording, pose_source)
    z_use = default_use_range(scans.range_max) if use_range is None else float(use_range)
    lo, hi = _map_bounds(recording, poses, z_use)
    shape = tuple(int(v) for v in np.ceil((hi - lo) / resolution)[::-1])
    if shape[0] * shape[1] > 25_000_000:
        msg = f"{recording.source}: the map would be {shape} cells; raise --resolution"
        raise InputError(msg)
    ism = InverseSensorModel(p_occ=MAPPER.p_occ, p_free=MAPPER.p_free, alpha=resolution)
    mapper = OccupancyMapper(
        (shape[0], shape[1]), resolution, (lo[0], lo[1], 0.0), max(scans.range_max, z_use), ism=ism
    )
    per_scan = integrate_recording(mapper, recording, poses, z_use, progress=progress)
    return mapper, {
        "scans": len(scans),
        "pose_source": source,
        "shape": list(shape),
        "ms_per_scan": 1e3 * per_scan,
        "resolution": resolution,
        "use_range_m": z_use,
    }


def run_map_demo(
    bag: str | Path | None = None,
    out_dir: Path = Path("out/map"),
    *,
    resolution: float = 0.05,
    topics: Mapping[str, str | None] | None = None,
    progress: bool = True,
    pose_source: str = "auto",
) -> dict[str, Any]:
    """``labkit demo map``: build a map; write map.pgm, map.yaml, map.png, metrics.json."""
    from labkit import plotting
    from labkit.io.maps import save_map

    recording = load_recording(bag or "arena_mapping", topics)
    mapper, metrics = build_map(
        recording, resolution=resolution, pose_source=pose_source, progress=progress
    )
    metrics.update(_agreement_with_truth(mapper.to_grid(), bag or "arena_mapping"))
    grid = mapper.to_grid()
    out_dir.mkdir(parents=True, exist_ok=True)
    save_map(grid, out_dir / "map.yaml")
    poses, _ = _mapping_poses(recording, pose_source)
    fig, (ax,) = plotting.new_figure(figsize=(7.0, 7.0))
    plotting.plot_trajectories(
        ax,
        {metrics["pose_source"]: poses},
        grid,
        title=f"log-odds map of {Path(str(bag or 'arena_mapping')).name}",
        arrows=False,
    )
    plotting.save_figure(fig, out_dir / "map.png")
    known = grid.data >= 0
    metrics.update(
        bag=str(bag or "arena_mapping"),
        known_cells=int(known.sum()),
        occupied_cells=int((grid.data == 100).sum()),
    )
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    return metrics


def _agreement_with_truth(grid: OccupancyGrid, bag: str | Path) -> dict[str, Any]:
    """For a shipped simulated dataset: agreement of the map with the simulator's truth."""
    from labkit import datasets

    if str(bag) not in {d["name"] for d in datasets.list_datasets()}:
        return {}
    from labkit.sim.worlds import map_agreement

    a = map_agreement(grid, datasets.dataset_info(str(bag))["world"])
    return {"agreement_with_truth": a.fraction, "cells_compared": a.n_compared}


# -- many seeds -------------------------------------------------------------------------------
def _default_map(bag: str | Path | None) -> str:
    """The map to localize a bag in when none is given: its world's, for a shipped dataset."""
    if bag is None:
        return DEFAULT_MAP
    from labkit import datasets

    if str(bag) in {d["name"] for d in datasets.list_datasets()}:
        return _map_of(datasets.dataset_info(str(bag)))
    msg = f"--map is needed to localize {bag} (only shipped datasets have a default map)"
    raise InputError(msg)


def _map_of(info: Mapping[str, Any]) -> str:
    """The shipped map of a shipped recording's world."""
    return f"{info['world']}_map"


def run_trials(
    dataset: str = DEFAULT_BAG,
    n_seeds: int = 20,
    *,
    map_name: str | None = None,
    n_particles: int | None = None,
    measurement: str = "field",
    progress: bool = True,
) -> dict[str, Any]:
    """Relocalize one recording with ``n_seeds`` seeds and count successes.

    For a kidnapped-robot recording a success is a recovery after the
    kidnapping; otherwise it is convergence (errors under 0.2 m and 10
    degrees from some time to the end).
    """
    from labkit import datasets

    recording = load_recording(dataset)
    grid = load_grid(map_name or _map_of(datasets.dataset_info(dataset)))
    config = _filter_config(recording, n_particles, measurement, "auto", True)
    rows = []
    for seed in _progress(range(n_seeds), progress, f"seeds of {dataset}"):
        run = localize(recording, grid, config, np.random.default_rng(seed))
        m = localization_metrics(run, grid.resolution)
        ok = m.get("recovered", m.get("converged", m["success"]))
        rows.append(
            {
                "seed": seed,
                "success": bool(ok),
                "convergence_time_s": m.get("convergence_time_s"),
                "final_position_error_m": m.get("final_position_error_m"),
            }
        )
    wins = sum(bool(r["success"]) for r in rows)
    return {
        "dataset": dataset,
        "seeds": n_seeds,
        "successes": wins,
        "summary": f"{wins}/{n_seeds} seeds succeeded on {dataset}",
        "runs": rows,
        "particles": config.n_particles,
        "measurement": measurement,
    }


__all__ += ["kidnap_index", "write_localization_outputs"]
