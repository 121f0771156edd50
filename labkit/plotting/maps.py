"""Axes helpers: maps, poses, particle clouds, trajectories, scans, log-odds grids, errors."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import matplotlib as mpl
import numpy as np
from numpy.typing import NDArray

from labkit._checks import FloatArray, as_batch, as_float_array, as_poses, as_vector
from labkit.errors import InputError
from labkit.grid import OccupancyGrid
from labkit.plotting.base import COLORS, as_points

if TYPE_CHECKING:  # the figure machinery is imported where used (about 0.5 s)
    from matplotlib.axes import Axes
    from matplotlib.collections import PathCollection
    from matplotlib.image import AxesImage


_UNKNOWN_SHADE = 0.78  # grey level of unknown cells (1 = white = free, 0 = black = occupied)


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
    e = as_points(endpoints, "endpoints")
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
