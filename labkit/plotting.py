"""Figures for the notebooks and the demos (the only labkit module importing matplotlib).

Two layers
----------
* **Axes helpers** (``plot_*``) draw onto an ``Axes`` you pass in and return
  the main artist; the demos compose them into their own figures.
* **Figure helpers** (``fig_*``) build one complete figure and return it, so
  that a narrative notebook cell is a single call. They use
  :class:`matplotlib.figure.Figure` directly (no pyplot state), which Jupyter
  displays once when it is the value of a cell; :func:`setup_notebook`
  registers that display.

Conventions
-----------
Maps are drawn in world coordinates (metres) with ``origin="lower"``, so row
0 of a grid is at the bottom (see :mod:`labkit.grid`); the map's yaw is not
drawn (the extent is the unrotated one). Free space is white, occupied black,
unknown grey. Ground truth is green, estimates red, particles blue. Angles
are shown in degrees on labels only.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib as mpl
import numpy as np
from numpy.typing import NDArray

from labkit._checks import FloatArray, as_batch, as_float_array, as_poses, as_vector
from labkit.errors import InputError
from labkit.grid import OccupancyGrid

if TYPE_CHECKING:  # the figure machinery is imported where used (about 0.5 s)
    from matplotlib.axes import Axes
    from matplotlib.collections import PathCollection
    from matplotlib.figure import Figure
    from matplotlib.image import AxesImage

__all__ = [
    "COLORS",
    "fig_beam_components",
    "fig_bresenham",
    "fig_deprivation",
    "fig_distance_field",
    "fig_integration_errors",
    "fig_inverse_sensor_model",
    "fig_likelihood_grid",
    "fig_log_odds",
    "fig_map_comparison",
    "fig_particle_snapshots",
    "fig_particles",
    "fig_pose_errors",
    "fig_resample_counts",
    "fig_resampler_variance",
    "fig_samples",
    "fig_scan",
    "fig_trajectories",
    "fig_weights",
    "figure_to_png",
    "format_number",
    "new_figure",
    "particle_animation",
    "plot_log_odds",
    "plot_map",
    "plot_particles",
    "plot_pose",
    "plot_pose_errors",
    "plot_scan",
    "plot_trajectories",
    "save_figure",
    "save_particle_animation",
    "setup_notebook",
]

COLORS: dict[str, str] = {
    "truth": "tab:green",
    "estimate": "tab:red",
    "particles": "tab:blue",
    "odometry": "tab:orange",
    "command": "tab:purple",
    "beam": "tab:red",
}
_UNKNOWN_SHADE = 0.78  # grey level of unknown cells (1 = white = free, 0 = black = occupied)


# -- set-up ---------------------------------------------------------------------------------
def setup_notebook(dpi: int = 90) -> None:
    """Set the plot style and make Jupyter display returned figures as PNG.

    Call it once in the first cell of a notebook. Outside IPython it only
    sets the style.
    """
    mpl.rcParams.update(
        {
            "figure.dpi": dpi,
            "figure.figsize": (6.4, 4.2),
            "axes.grid": True,
            "grid.alpha": 0.3,
            "axes.spines.top": False,
            "axes.spines.right": False,
            "legend.frameon": False,
            "legend.fontsize": 9,
            "image.interpolation": "nearest",
        }
    )
    try:
        from IPython import get_ipython
        from IPython.core.pylabtools import select_figure_formats
    except ImportError:  # pragma: no cover - IPython ships with Jupyter
        return
    shell = get_ipython()
    if shell is not None:
        select_figure_formats(shell, {"png"}, bbox_inches="tight", dpi=dpi)  # type: ignore[no-untyped-call]


def format_number(x: float, digits: int = 4) -> str:
    """Format a number for a label: at most ``digits`` decimals, no float noise, no trailing zeros.

    >>> format_number(0.9299999999999999), format_number(27.5), format_number(2.0)
    ('0.93', '27.5', '2')
    """
    return str(np.format_float_positional(float(x), precision=digits, unique=True, trim="-"))


def new_figure(
    nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float] | None = None
) -> tuple[Figure, list[Axes]]:
    """Create a figure (without pyplot) and its axes, as a flat list in row-major order."""
    if nrows < 1 or ncols < 1:
        msg = f"nrows and ncols must be >= 1, got {nrows} and {ncols}"
        raise InputError(msg)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    size = figsize or (4.6 * ncols, 4.0 * nrows)
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, [ax for row in axes for ax in row]


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Save ``fig`` (PNG, PDF or SVG by the suffix), creating parent folders; return the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out


# -- maps, poses, particles -----------------------------------------------------------------
def _map_shade(data: NDArray[np.int8]) -> FloatArray:
    """Grey level per cell: white free, black occupied, grey unknown."""
    shade = 1.0 - np.clip(data.astype(np.float64), 0.0, 100.0) / 100.0
    return np.where(data < 0, _UNKNOWN_SHADE, shade)


def plot_map(ax: Axes, grid: OccupancyGrid, *, title: str | None = None) -> AxesImage:
    """Draw an occupancy grid in world coordinates [m]; return the image artist."""
    image = ax.imshow(
        _map_shade(grid.data),
        cmap="gray",
        vmin=0.0,
        vmax=1.0,
        origin="lower",
        extent=grid.extent,
        interpolation="nearest",
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(False)
    if title is not None:
        ax.set_title(title)
    return image


def plot_pose(
    ax: Axes,
    pose: Any,
    *,
    color: str,
    label: str | None = None,
    length: float = 0.25,
    hollow: bool = False,
) -> None:
    """Draw a pose ``(3,)`` [m, m, rad] as a dot with a heading arrow of ``length`` metres.

    ``hollow`` draws an open circle (so that what lies under it stays
    visible). A pose with a NaN (no estimate yet) draws nothing.
    """
    p = as_float_array(pose, "pose", finite=False).reshape(-1)
    if p.shape != (3,):
        msg = f"pose must have shape (3,), got {np.shape(pose)}"
        raise InputError(msg)
    if not np.all(np.isfinite(p)):
        return
    face = "none" if hollow else color
    ax.plot(p[0], p[1], "o", color=color, markerfacecolor=face, markersize=7, mew=1.5,
            label=label, zorder=5)  # fmt: skip
    ax.annotate(
        "",
        xy=(p[0] + length * np.cos(p[2]), p[1] + length * np.sin(p[2])),
        xytext=(p[0], p[1]),
        arrowprops={"arrowstyle": "-|>", "color": color, "lw": 2},
        zorder=5,
    )


def plot_particles(
    ax: Axes,
    grid: OccupancyGrid | None,
    particles: Any,
    weights: Any = None,
    true_pose: Any = None,
    estimate: Any = None,
    title: str | None = None,
    *,
    max_particles: int = 2000,
) -> PathCollection:
    """Draw a particle cloud ``(N, 3)`` on a map, with optional truth and estimate.

    Particles are dots (darker and larger = heavier when ``weights`` ``(N,)`` is
    given; they are then drawn in order of weight, the heaviest on top),
    with short heading ticks when there are at most 400 of them; at most
    ``max_particles`` are drawn (evenly subsampled). Returns the scatter.
    """
    p = as_batch(particles, "particles", 3)
    keep = np.linspace(0, max(len(p) - 1, 0), min(len(p), max_particles)).astype(np.intp)
    p = p[keep]
    if grid is not None:
        plot_map(ax, grid)
    colors: Any = COLORS["particles"]
    sizes: Any = 6.0
    if weights is not None:  # heavier = darker and larger, drawn last (on top)
        w = as_vector(weights, "weights")[keep]
        order = np.argsort(w, kind="stable")
        p, rel = p[order], w[order] / max(float(w.max()), 1e-300)
        colors = mpl.colormaps["Blues"](0.35 + 0.65 * rel)
        sizes = 6.0 + 54.0 * rel
    dots = ax.scatter(p[:, 0], p[:, 1], s=sizes, c=colors, linewidths=0, zorder=3,
                      label="particles")  # fmt: skip
    if 0 < len(p) <= 400:
        tick = 0.15
        ends = p[:, :2] + tick * np.column_stack([np.cos(p[:, 2]), np.sin(p[:, 2])])
        from matplotlib.collections import LineCollection

        ax.add_collection(
            LineCollection(
                list(np.stack([p[:, :2], ends], axis=1)),
                colors=COLORS["particles"],
                linewidths=0.6,
                alpha=0.6,
                zorder=3,
            )
        )
    if true_pose is not None:
        plot_pose(ax, true_pose, color=COLORS["truth"], label="truth")
    if estimate is not None:
        plot_pose(ax, estimate, color=COLORS["estimate"], label="estimate", hollow=True)
    if title is not None:
        ax.set_title(title)
    return dots


def plot_trajectories(
    ax: Axes,
    trajectories: Mapping[str, Any],
    grid: OccupancyGrid | None = None,
    *,
    title: str | None = None,
    arrows: bool = True,
) -> None:
    """Draw labelled trajectories ``(T, 3)`` [m, m, rad], with a heading arrow at each end.

    A label starting with a key of :data:`COLORS` ("truth", "odometry", ...)
    gets that colour; the others get distinct unused ones. Line styles
    alternate, so that trajectories lying on top of each other stay visible.
    """
    if grid is not None:
        plot_map(ax, grid)
    named = {
        n: COLORS[n.split()[0].lower()] for n in trajectories if n.split()[0].lower() in COLORS
    }
    spare = iter(
        [c for c in [*COLORS.values(), "tab:brown", "tab:pink", "tab:olive", "tab:cyan"]
         if c not in named.values()]
    )  # fmt: skip
    styles = ["-", "--", "-.", ":"]
    for i, (name, traj) in enumerate(trajectories.items()):
        t = as_batch(traj, f"trajectories[{name!r}]", 3)
        color = named.get(name) or next(spare, "k")
        ax.plot(t[:, 0], t[:, 1], styles[i % 4], color=color, label=name, lw=1.8)
        if arrows and len(t):
            plot_pose(ax, t[-1], color=color, length=0.12)
    if grid is None:
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    ax.legend(loc="best")
    if title is not None:
        ax.set_title(title)


def plot_scan(
    ax: Axes,
    grid: OccupancyGrid | None,
    sensor_pose: Any,
    endpoints: Any,
    *,
    title: str | None = None,
    rays: bool = True,
) -> None:
    """Draw beam end points ``(K, 2)`` [m] from a sensor pose ``(3,)``, on an optional map."""
    s = as_poses(sensor_pose, "sensor_pose").reshape(3)
    e = _as_points(endpoints, "endpoints")
    if grid is not None:
        plot_map(ax, grid)
    if rays:
        segs = np.stack([np.broadcast_to(s[:2], e.shape), e], axis=1)
        from matplotlib.collections import LineCollection

        ax.add_collection(
            LineCollection(list(segs), colors=COLORS["beam"], linewidths=0.4, alpha=0.3)
        )
    ax.plot(e[:, 0], e[:, 1], ".", color=COLORS["beam"], markersize=4, label="beam end points")
    plot_pose(ax, s, color=COLORS["truth"], label="sensor")
    ax.legend(loc="upper right")
    if title is not None:
        ax.set_title(title)


def _as_points(x: Any, name: str) -> FloatArray:
    """Return ``x`` as a float array of shape ``(K, 2)`` (NaN rows allowed)."""
    arr = as_float_array(x, name, finite=False)
    if arr.ndim != 2 or arr.shape[1] != 2:
        msg = f"{name} must have shape (K, 2), got {arr.shape}"
        raise InputError(msg)
    return arr


def _legend(ax: Axes, **kwargs: Any) -> None:
    """Add a legend in which the (tiny) scatter dots are drawn at a readable size."""
    from matplotlib.collections import PathCollection

    legend = ax.legend(**kwargs)
    for handle in legend.legend_handles:
        if isinstance(handle, PathCollection):
            handle.set_sizes([30.0])
            handle.set_alpha(1.0)


def plot_pose_errors(ax: Axes, times: Any, pos_err: Any, head_err: Any) -> Axes:
    """Plot position error [m] on ``ax`` and heading error [rad, shown in deg] on a twin axis.

    Returns the twin axis (heading).
    """
    t = as_vector(times, "times")
    e_pos = as_vector(pos_err, "pos_err", finite=False)  # NaN: no estimate at that time
    e_head = as_vector(head_err, "head_err", finite=False)
    if not t.shape == e_pos.shape == e_head.shape:
        msg = (
            "times, pos_err, head_err must have equal shapes, "
            f"got {t.shape}, {e_pos.shape}, {e_head.shape}"
        )
        raise InputError(msg)
    ax.plot(t, e_pos, color=COLORS["estimate"], label="position error [m]")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error [m]", color=COLORS["estimate"])
    ax.set_ylim(bottom=0.0)
    twin = ax.twinx()
    twin.plot(t, np.degrees(np.abs(e_head)), color="tab:gray", lw=1.0)
    twin.set_ylabel("|heading error| [deg]", color="tab:gray")
    twin.set_ylim(bottom=0.0)
    twin.grid(False)
    return twin


def plot_log_odds(
    ax: Axes, log_odds: Any, resolution: float, origin: Any, *, title: str | None = None
) -> AxesImage:
    """Draw a log-odds grid ``(H, W)`` as occupancy probability (white 0, black 1)."""
    lo = as_float_array(log_odds, "log_odds", finite=False)
    if lo.ndim != 2:
        msg = f"log_odds must have shape (H, W), got {lo.shape}"
        raise InputError(msg)
    prob = 1.0 / (1.0 + np.exp(-np.clip(lo, -50.0, 50.0)))
    o = as_float_array(origin, "origin").reshape(-1)
    h, w = lo.shape
    extent = (o[0], o[0] + w * resolution, o[1], o[1] + h * resolution)
    image = ax.imshow(
        1.0 - prob,
        cmap="gray",
        vmin=0.0,
        vmax=1.0,
        origin="lower",
        extent=extent,
        interpolation="nearest",
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(False)
    if title is not None:
        ax.set_title(title)
    return image


# -- animation ------------------------------------------------------------------------------
def save_particle_animation(
    path_gif: str | Path,
    grid: OccupancyGrid,
    frames: Sequence[Any],
    *,
    true_poses: Any = None,
    estimates: Any = None,
    times: Any = None,
    fps: int = 5,
    title: str = "Monte Carlo localization",
    max_particles: int = 1000,
    dpi: int = 70,
) -> Path:
    """Write an animated GIF of particle clouds over a map (matplotlib's PillowWriter).

    Parameters
    ----------
    path_gif : str or Path
        Output file; parent folders are created.
    grid : OccupancyGrid
    frames : sequence of (N_t, 3) array_like [m, m, rad]
        Particles at each step (N_t may change between frames).
    true_poses, estimates : (T, 3) array_like, optional
        One pose per frame; drawn as a trail up to the current frame. A NaN row
        (no estimate yet) draws nothing at that frame.
    times : (T,) array_like [s], optional
        Shown in the frame title.
    fps : int
        Frames per second of the GIF.

    Returns
    -------
    Path
        ``path_gif``.
    """
    n = len(frames)
    if n == 0:
        msg = "frames must contain at least one particle array, got none"
        raise InputError(msg)
    truth = None if true_poses is None else _per_frame(true_poses, "true_poses", n)
    est = None if estimates is None else _per_frame(estimates, "estimates", n)
    stamps = None if times is None else as_vector(times, "times")
    fig, (ax,) = new_figure(figsize=(5.5, 5.0))
    plot_map(ax, grid)  # the static background is drawn once; each frame moves the artists
    artists = _AnimationArtists(ax, truth is not None, est is not None)

    def draw(k: int) -> list[Any]:
        label = f"{title}: step {k + 1}/{n}"
        if stamps is not None:
            label += f", t = {stamps[k] - stamps[0]:.1f} s"
        ax.set_title(label)
        p = as_batch(frames[k], f"frames[{k}]", 3)
        keep = np.linspace(0, max(len(p) - 1, 0), min(len(p), max_particles)).astype(np.intp)
        artists.update(p[keep], None if truth is None else truth[: k + 1],
                       None if est is None else est[: k + 1])  # fmt: skip
        return []

    out = Path(path_gif)
    out.parent.mkdir(parents=True, exist_ok=True)
    draw(0)
    fig.canvas.draw()  # lay the figure out once (constrained layout), then freeze it:
    fig.set_layout_engine("none")  # re-running the layout on every frame triples the time
    from matplotlib.animation import PillowWriter

    writer = PillowWriter(fps=max(1, int(fps)))
    with writer.saving(fig, str(out), dpi):
        for k in range(n):
            draw(k)
            writer.grab_frame()
    return out


class _AnimationArtists:
    """The moving parts of a particle animation: the cloud, the poses and their trails."""

    def __init__(self, ax: Axes, truth: bool, estimate: bool) -> None:
        self.cloud = ax.scatter([], [], s=6, c=COLORS["particles"], linewidths=0, zorder=3)
        self.poses = {}
        for name, on, face in (("truth", truth, None), ("estimate", estimate, "none")):
            if not on:
                continue
            color = COLORS[name]
            (trail,) = ax.plot([], [], "-", color=color, lw=1, zorder=4)
            (dot,) = ax.plot([], [], "o", color=color, markerfacecolor=face or color,
                             markersize=7, mew=1.5, zorder=5, label=name)  # fmt: skip
            (head,) = ax.plot([], [], "-", color=color, lw=2.5, zorder=5)
            self.poses[name] = (trail, dot, head)
        if self.poses:
            ax.legend(loc="upper right", fontsize=8)

    def update(self, particles: FloatArray, truth: FloatArray | None,
               estimate: FloatArray | None) -> None:  # fmt: skip
        """Show ``particles`` (N, 3) and the trails (k, 3) up to the current pose (last row)."""
        self.cloud.set_offsets(particles[:, :2])
        for name, trail_xy in (("truth", truth), ("estimate", estimate)):
            if trail_xy is None:
                continue
            trail, dot, head = self.poses[name]
            trail.set_data(trail_xy[:, 0], trail_xy[:, 1])  # NaN rows leave gaps
            x, y, th = trail_xy[-1]
            dot.set_data([x], [y])
            head.set_data([x, x + 0.3 * np.cos(th)], [y, y + 0.3 * np.sin(th)])


def _per_frame(x: Any, name: str, n: int) -> FloatArray:
    """One pose per frame ``(n, 3)``; NaN rows (no pose at that frame) are allowed."""
    arr = as_float_array(x, name, finite=False)
    if arr.ndim != 2 or arr.shape[1] != 3:
        msg = f"{name} must have shape (T, 3), got {arr.shape}"
        raise InputError(msg)
    if len(arr) != n:
        msg = f"{name} must have one pose per frame ({n}), got {len(arr)}"
        raise InputError(msg)
    return arr


def particle_animation(
    path_gif: str | Path, grid: OccupancyGrid, frames: Sequence[Any], **kwargs: Any
) -> Any:
    """Save a particle GIF (see :func:`save_particle_animation`) and return it for display.

    Returns an ``IPython.display.Image``, which a notebook shows as the
    animation when it is the value of a cell.
    """
    from IPython.display import Image

    path = save_particle_animation(path_gif, grid, frames, **kwargs)
    return Image(filename=str(path))  # type: ignore[no-untyped-call]


# -- figure helpers for notebook 1 (motion) -------------------------------------------------
def fig_trajectories(
    trajectories: Mapping[str, Any], *, grid: OccupancyGrid | None = None, title: str | None = None
) -> Figure:
    """One figure of labelled trajectories ``(T, 3)``, optionally over a map."""
    fig, (ax,) = new_figure(figsize=(6.0, 5.0))
    plot_trajectories(ax, trajectories, grid, title=title)
    return fig


def fig_samples(
    samples: Mapping[str, Any],
    start: Any,
    *,
    mean_paths: Mapping[str, Any] | None = None,
    title: str | None = None,
) -> Figure:
    """Scatter of sampled end poses ``(N, 3)`` per label, with the start pose and mean paths."""
    fig, (ax,) = new_figure(figsize=(6.0, 5.0))
    palette = ["tab:blue", "tab:orange", "tab:purple", "tab:brown"]
    for i, (name, pts) in enumerate(samples.items()):
        p = as_batch(pts, f"samples[{name!r}]", 3)
        ax.scatter(
            p[:, 0], p[:, 1], s=4, alpha=0.35, color=palette[i % 4], label=name, linewidths=0
        )
    for name, path in (mean_paths or {}).items():
        t = as_batch(path, f"mean_paths[{name!r}]", 3)
        ax.plot(t[:, 0], t[:, 1], "k--", lw=1, label=name)
    plot_pose(ax, start, color=COLORS["truth"], label="start", length=0.1)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    _legend(ax, loc="best")
    if title is not None:
        ax.set_title(title)
    return fig


def fig_integration_errors(
    dts: Any, errors: Mapping[str, Any], *, title: str | None = None
) -> Figure:
    """Log-log plot of end-point error [m] against step ``dt`` [s], one line per integrator."""
    h = as_vector(dts, "dts")
    fig, (ax,) = new_figure(figsize=(6.0, 4.2))
    for name, err in errors.items():
        e = as_vector(err, f"errors[{name!r}]")
        ax.loglog(h, np.maximum(e, 1e-17), "o-", label=name)
    ax.set_xlabel("integration step dt [s]")
    ax.set_ylabel("end-point position error [m]")
    ax.legend(loc="best")
    if title is not None:
        ax.set_title(title)
    return fig


# -- figure helpers for notebook 2 (beam model) ---------------------------------------------
def fig_beam_components(
    z: Any,
    components: Mapping[str, Any],
    mixture: Any,
    *,
    z_star: float,
    z_max: float,
    measured: Any = None,
    title: str | None = None,
) -> Figure:
    """Densities [1/m] of the beam components (weighted) and their mixture over ranges ``z``.

    ``measured`` (optional ``(M,)`` ranges [m]) adds a normalised histogram.
    """
    zz = as_vector(z, "z")
    fig, (ax,) = new_figure(figsize=(7.0, 4.2))
    if measured is not None:
        ax.hist(
            as_vector(measured, "measured"),
            bins=80,
            range=(0.0, z_max),
            density=True,
            color="0.8",
            label="measured ranges",
        )
    for name, dens in components.items():
        ax.plot(zz, as_vector(dens, f"components[{name!r}]"), lw=1.2, label=name)
    mix = as_vector(mixture, "mixture")
    ax.plot(zz, mix, "k", lw=2, label="mixture p(z | z*)")
    ax.axvline(z_star, color="0.4", ls=":", label=f"z* = {z_star:.2f} m")
    ax.set_xlim(0.0, z_max * 1.03)
    ax.set_xlabel("measured range z [m]")
    ax.set_ylabel("density [1/m] (log scale)")
    ax.set_yscale("log")
    ax.set_ylim(1e-3, 3.0 * max(float(np.max(mix)), 1e-3))
    ax.legend(loc="upper left", fontsize=8)
    if title is not None:
        ax.set_title(title)
    return fig


def fig_scan(
    grid: OccupancyGrid,
    sensor_pose: Any,
    endpoints: Any,
    *,
    title: str | None = None,
    zoom: float | None = None,
) -> Figure:
    """Draw a scan's end points over a map; ``zoom`` [m] crops a square around the sensor."""
    fig, (ax,) = new_figure(figsize=(6.0, 5.5))
    plot_scan(ax, grid, sensor_pose, endpoints, title=title)
    _zoom(ax, sensor_pose, zoom)
    return fig


def _zoom(ax: Axes, pose: Any, half: float | None) -> None:
    if half is not None:
        p = as_poses(pose, "pose").reshape(3)
        ax.set_xlim(p[0] - half, p[0] + half)
        ax.set_ylim(p[1] - half, p[1] + half)


def fig_likelihood_grid(
    grid: OccupancyGrid,
    xs: Any,
    ys: Any,
    log_lik: Any,
    true_pose: Any,
    *,
    title: str | None = None,
) -> Figure:
    """Scan log-likelihood over a grid of positions ``(len(ys), len(xs))`` around the truth.

    Left: the log-likelihood relative to its maximum (clipped at -200) over
    the map, with the truth and the maximum; right: the likelihood
    ``exp(l - max l)`` along x and along y through the maximum, against the
    offset from the true position, which shows how peaked it is.
    """
    x, y = as_vector(xs, "xs"), as_vector(ys, "ys")
    ll = as_float_array(log_lik, "log_lik", finite=False)
    if ll.shape != (len(y), len(x)):
        msg = f"log_lik must have shape (len(ys), len(xs)) = {(len(y), len(x))}, got {ll.shape}"
        raise InputError(msg)
    truth = as_poses(true_pose, "true_pose").reshape(3)
    rel = ll - np.max(ll[np.isfinite(ll)])
    r, c = np.unravel_index(int(np.nanargmax(ll)), ll.shape)
    fig, (a0, a1) = new_figure(1, 2, figsize=(10.5, 4.4))
    plot_map(a0, grid)
    im = a0.imshow(np.maximum(rel, -200.0), origin="lower", extent=(x[0], x[-1], y[0], y[-1]),
                   cmap="viridis", alpha=0.85, zorder=2)  # fmt: skip
    a0.plot(x[c], y[r], "r+", markersize=12, mew=2, label="maximum", zorder=6)
    plot_pose(a0, truth, color=COLORS["truth"], label="truth", length=0.1, hollow=True)
    _zoom(a0, truth, 0.75 * max(x[-1] - x[0], y[-1] - y[0]))
    from matplotlib.ticker import MaxNLocator

    for axis in (a0.xaxis, a0.yaxis):  # a zoomed map panel: few, uncrowded ticks
        axis.set_major_locator(MaxNLocator(5))
    a0.set_title("log-likelihood - max (clipped at -200)")
    a0.legend(loc="lower left", fontsize=8, framealpha=0.8, frameon=True)
    fig.colorbar(im, ax=a0, shrink=0.8, label="l - max l")
    a1.plot(100 * (x - truth[0]), np.exp(rel[r, :]), ".-", label="along x through the maximum")
    a1.plot(100 * (y - truth[1]), np.exp(rel[:, c]), ".-", label="along y through the maximum")
    a1.axvline(0.0, color=COLORS["truth"], lw=1, label="true position")
    a1.set_xlim(-25, 25)
    a1.set_xlabel("offset from the true position [cm]")
    a1.set_ylabel("exp(l - max l)")
    a1.set_title("how peaked the likelihood is")
    a1.legend(loc="upper right", fontsize=8)
    if title is not None:
        fig.suptitle(title)
    return fig


def fig_distance_field(
    grid: OccupancyGrid, distances: Any, *, endpoints: Any = None, title: str | None = None
) -> Figure:
    """Distance [m] to the nearest occupied cell over a map, with optional beam end points.

    ``distances`` is ``(H, W)`` on the grid of ``grid`` (a ``DistanceField``'s
    ``distances``); ``endpoints`` is ``(K, 2)`` [m].
    """
    d = as_float_array(distances, "distances")
    if d.shape != grid.shape:
        msg = f"distances must have the grid's shape {grid.shape}, got {d.shape}"
        raise InputError(msg)
    fig, (ax,) = new_figure(figsize=(6.4, 5.2))
    im = ax.imshow(d, origin="lower", extent=grid.extent, cmap="viridis", interpolation="nearest")
    fig.colorbar(im, ax=ax, shrink=0.8, label="distance to nearest obstacle [m]")
    if endpoints is not None:
        e = _as_points(endpoints, "endpoints")
        ax.plot(e[:, 0], e[:, 1], ".", color=COLORS["beam"], markersize=3, label="beam end points")
        ax.legend(loc="upper right")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(False)
    if title is not None:
        ax.set_title(title)
    return fig


# -- figure helpers for notebook 3 (mapping) ------------------------------------------------
def fig_bresenham(
    cells: Any, start: tuple[float, float], end: tuple[float, float], *, title: str | None = None
) -> Figure:
    """Cells ``(M, 2)`` ``[row, col]`` of a traced line, with the ideal segment in cell units.

    ``start`` and ``end`` are ``(row, col)`` in (fractional) cell coordinates
    of cell centres; the plot has col on x and row on y, row 0 at the bottom.
    """
    rc = np.asarray(cells, dtype=np.int64)
    if rc.ndim != 2 or rc.shape[1] != 2:
        msg = f"cells must have shape (M, 2), got {rc.shape}"
        raise InputError(msg)
    from matplotlib.patches import Rectangle

    fig, (ax,) = new_figure(figsize=(6.0, 4.5))
    for r, c in rc:
        ax.add_patch(Rectangle((c - 0.5, r - 0.5), 1, 1, color="tab:blue", alpha=0.5))
    ax.plot([start[1], end[1]], [start[0], end[0]], "k-", lw=1.5, label="ideal segment")
    ax.plot(rc[:, 1], rc[:, 0], "o", color="tab:blue", markersize=3, label="cell centres")
    lo, hi = rc.min(axis=0) - 1, rc.max(axis=0) + 1
    ax.set_xlim(lo[1] - 0.5, hi[1] + 0.5)
    ax.set_ylim(lo[0] - 0.5, hi[0] + 0.5)
    ax.set_xticks(np.arange(lo[1], hi[1] + 1))
    ax.set_yticks(np.arange(lo[0], hi[0] + 1))
    ax.set_aspect("equal")
    ax.set_xlabel("col (x)")
    ax.set_ylabel("row (y)")
    ax.legend(loc="upper left")
    if title is not None:
        ax.set_title(title)
    return fig


def fig_inverse_sensor_model(
    cell_ranges: Any,
    log_odds: Mapping[str, Any],
    *,
    z: float,
    alpha: float,
    z_max: float,
    title: str | None = None,
) -> Figure:
    """Inverse sensor model log-odds against the range of a cell along the beam.

    One panel per case (``log_odds`` maps a label to ``(M,)`` values over
    ``cell_ranges`` ``(M,)`` [m]), stacked with a shared range axis; the hit
    band ``z +- alpha / 2`` is marked where a case has occupied cells, ``z_max`` everywhere.
    """
    r = as_vector(cell_ranges, "cell_ranges")
    n = max(len(log_odds), 1)
    fig, axes = new_figure(n, 1, figsize=(7.0, 2.3 * n + 0.6))
    for ax, (name, lo) in zip(axes, log_odds.items(), strict=False):
        values = as_vector(lo, f"log_odds[{name!r}]")
        ax.step(r, values, where="mid", color="tab:blue", lw=1.8)
        if np.any(values > 0):  # a hit: mark the occupied band (a max-range return has none)
            ax.axvspan(
                z - alpha / 2, z + alpha / 2, color="0.85",
                label=f"z +- alpha/2 (z = {format_number(z)} m)",
            )  # fmt: skip
        ax.axvline(z_max, color="0.4", ls=":", label=f"z_max = {format_number(z_max)} m")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel("log-odds")
        ax.set_title(name, loc="left", fontsize=10)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("range of the cell along the beam r [m]")
    every = np.concatenate([np.zeros(1)] + [as_vector(v, "log_odds") for v in log_odds.values()])
    low, high = min(float(every.min()), 0.0), max(float(every.max()), 0.0)
    pad = 0.1 * max(high - low, 1e-3)
    for ax in axes:
        ax.set_ylim(low - pad, high + pad)  # the same scale in every panel
    for ax in axes[:-1]:
        ax.sharex(axes[-1])
        ax.tick_params(labelbottom=False)
    if title is not None:
        fig.suptitle(title)
    return fig


def fig_log_odds(
    log_odds: Any, resolution: float, origin: Any, *, poses: Any = None, title: str | None = None
) -> Figure:
    """Draw a log-odds map as occupancy probability, with an optional path ``(T, 3)``."""
    fig, (ax,) = new_figure(figsize=(6.0, 5.5))
    plot_log_odds(ax, log_odds, resolution, origin, title=title)
    if poses is not None:
        p = as_batch(poses, "poses", 3)
        ax.plot(p[:, 0], p[:, 1], "-", color=COLORS["truth"], lw=1, label="robot path")
        ax.legend(loc="upper right")
    return fig


def fig_map_comparison(
    built: OccupancyGrid, reference: OccupancyGrid, *, title: str | None = None
) -> Figure:
    """Built map, reference map and their differing cells, side by side."""
    if built.shape != reference.shape:
        msg = f"maps must have the same shape, got {built.shape} and {reference.shape}"
        raise InputError(msg)
    fig, axes = new_figure(1, 3, figsize=(10.5, 4.0))
    plot_map(axes[0], built, title="built (trinary)")
    plot_map(axes[1], reference, title="reference")
    diff = _trinary(built.data) != _trinary(reference.data)
    plot_map(axes[2], reference, title=f"differing cells: {100 * diff.mean():.2f} %")
    shown = np.ma.masked_where(~diff, diff.astype(float))
    axes[2].imshow(
        shown,
        origin="lower",
        extent=reference.extent,
        cmap="autumn",
        vmin=0,
        vmax=1,
        interpolation="nearest",
        alpha=0.9,
    )
    if title is not None:
        fig.suptitle(title)
    return fig


def _trinary(data: NDArray[np.int8]) -> NDArray[np.int8]:
    """Map occupancy percent to map_server's trinary classes {-1, 0, 100} (65 / 19.6 %)."""
    out = np.full(data.shape, -1, dtype=np.int8)
    out[(data >= 0) & (data <= 19)] = 0
    out[data >= 65] = 100
    return out


# -- figure helpers for notebook 4 (resampling) ---------------------------------------------
def fig_weights(w: Any, *, title: str | None = None, log: bool = False) -> Figure:
    """Stem plot of normalised weights ``(N,)`` against the particle index."""
    weights = as_vector(w, "w", finite=False)
    fig, (ax,) = new_figure(figsize=(7.0, 3.2))
    ax.vlines(np.arange(len(weights)), 0.0, weights, color=COLORS["particles"], lw=1)
    ax.set_xlabel("particle index i")
    ax.set_ylabel("weight w_i")
    if log:
        ax.set_yscale("log")
    if title is not None:
        ax.set_title(title)
    return fig


def fig_resample_counts(w: Any, counts: Mapping[str, Any], *, title: str | None = None) -> Figure:
    """Bar the copies of each particle per resampler against the expected ``N w_i``."""
    weights = as_vector(w, "w")
    idx = np.arange(len(weights))
    fig, (ax,) = new_figure(figsize=(8.0, 3.6))
    width = 0.8 / max(len(counts), 1)
    for k, (name, c) in enumerate(counts.items()):
        ax.bar(
            idx + (k - (len(counts) - 1) / 2) * width,
            as_vector(c, f"counts[{name!r}]"),
            width=width,
            label=name,
        )
    ax.plot(idx, len(weights) * weights, "k_", markersize=14, mew=2, label="expected N w_i")
    ax.set_xlabel("particle index i")
    ax.set_ylabel("copies after resampling")
    ax.legend(loc="best")
    if title is not None:
        ax.set_title(title)
    return fig


def fig_resampler_variance(
    w: Any, variances: Mapping[str, Any], *, title: str | None = None
) -> Figure:
    """Variance of the number of copies of each particle, per resampler.

    Drawn with the binomial variance ``N w (1 - w)`` of multinomial
    resampling and the bound 1/4 of systematic resampling.
    """
    weights = as_vector(w, "w")
    idx = np.arange(len(weights))
    fig, (ax,) = new_figure(figsize=(8.0, 3.6))
    for name, v in variances.items():
        ax.plot(idx, as_vector(v, f"variances[{name!r}]"), "o-", ms=3, label=name)
    n = len(weights)
    ax.plot(idx, n * weights * (1 - weights), "k--", lw=1, label="binomial N w (1 - w)")
    ax.axhline(0.25, color="tab:orange", ls=":", lw=1, label="1/4")
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("particle index i")
    ax.set_ylabel("variance of copies")
    ax.legend(loc="best", fontsize=8)
    if title is not None:
        ax.set_title(title)
    return fig


def fig_deprivation(unique_counts: Mapping[str, Any], *, title: str | None = None) -> Figure:
    """Distinct particles left after each of repeated resampling steps, per method."""
    fig, (ax,) = new_figure(figsize=(6.5, 3.8))
    for name, u in unique_counts.items():
        counts = as_vector(u, f"unique_counts[{name!r}]")
        ax.plot(np.arange(len(counts)), counts, label=name)
    ax.set_xlabel("resampling steps (no motion, no new measurement)")
    ax.set_ylabel("distinct particles")
    ax.set_yscale("log")
    ax.legend(loc="best")
    if title is not None:
        ax.set_title(title)
    return fig


# -- figure helpers for notebook 5 (MCL) ----------------------------------------------------
def fig_particles(
    grid: OccupancyGrid,
    particles: Any,
    weights: Any = None,
    *,
    true_pose: Any = None,
    estimate: Any = None,
    title: str | None = None,
) -> Figure:
    """One particle cloud on a map."""
    fig, (ax,) = new_figure(figsize=(6.0, 5.5))
    plot_particles(ax, grid, particles, weights, true_pose, estimate, title)
    _legend(ax, loc="upper right")
    return fig


def fig_particle_snapshots(
    grid: OccupancyGrid,
    frames: Sequence[Any],
    *,
    titles: Sequence[str],
    weights: Sequence[Any] | None = None,
    true_poses: Any = None,
    estimates: Any = None,
    ncols: int = 3,
    zoom: float | None = None,
) -> Figure:
    """Several particle clouds ``(N, 3)`` side by side (e.g. over time).

    ``weights`` is one ``(N,)`` array or None per frame; ``zoom`` [m] crops
    each panel to a square of that half-width around its true pose.
    """
    if len(frames) != len(titles) or not frames:
        msg = f"need >= 1 frame and one title per frame, got {len(frames)} and {len(titles)}"
        raise InputError(msg)
    if weights is not None and len(weights) != len(frames):
        msg = f"weights must have one entry per frame ({len(frames)}), got {len(weights)}"
        raise InputError(msg)
    nrows = -(-len(frames) // ncols)
    fig, axes = new_figure(nrows, ncols, figsize=(3.5 * ncols, 3.6 * nrows))
    truth = None if true_poses is None else _per_frame(true_poses, "true_poses", len(frames))
    est = None if estimates is None else _per_frame(estimates, "estimates", len(frames))
    for k, ax in enumerate(axes):
        if k >= len(frames):
            ax.set_axis_off()
            continue
        w = None if weights is None else weights[k]
        pose = None if truth is None else truth[k]
        plot_particles(ax, grid, frames[k], w, pose, None if est is None else est[k], titles[k],
                       max_particles=1500)  # fmt: skip
        if pose is not None:
            _zoom(ax, pose, zoom)
    _legend(axes[len(frames) - 1], loc="upper right", fontsize=8)  # the last has all the marks
    return fig


def fig_pose_errors(
    times: Any,
    pos_err: Any,
    head_err: Any,
    *,
    converged_at: float | None = None,
    title: str | None = None,
) -> Figure:
    """Position and heading error against time, with an optional convergence marker [s]."""
    fig, (ax,) = new_figure(figsize=(7.0, 3.6))
    plot_pose_errors(ax, times, pos_err, head_err)
    if converged_at is not None:
        ax.axvline(converged_at, color="k", ls=":", label=f"converged at {converged_at:.1f} s")
        ax.legend(loc="upper right")
    if title is not None:
        ax.set_title(title)
    return fig


def figure_to_png(fig: Figure, dpi: int = 90) -> bytes:
    """PNG bytes of a figure (used by the widgets and by tests)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()
