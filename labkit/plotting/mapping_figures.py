"""Figures of notebook 3 (log-odds occupancy mapping)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from labkit._checks import as_batch, as_vector
from labkit.errors import InputError
from labkit.grid import OccupancyGrid
from labkit.plotting.base import COLORS, format_number, new_figure
from labkit.plotting.maps import plot_log_odds, plot_map

if TYPE_CHECKING:  # the figure machinery is imported where used (about 0.5 s)
    from matplotlib.figure import Figure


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


def fig_ray_walks(
    grid: OccupancyGrid,
    pose: Any,
    angle: float,
    walks: Mapping[str, tuple[Any, float]],
    *,
    title: str | None = None,
) -> Figure:
    """The cells each caster looked at for one ray, one panel per caster, zoomed on the ray.

    Parameters
    ----------
    grid : OccupancyGrid
    pose : (3,) array_like [m, m, rad]
        Sensor pose in the world frame.
    angle : float [rad]
        Beam angle in the sensor frame.
    walks : mapping
        ``{name: (cells, z)}``: the ``(M, 2)`` ``[row, col]`` cells looked at,
        in order, repeats included (:func:`labkit.raycast.visited_cells`),
        and the range [m] the caster returned. A cell looked at ``n`` times
        is drawn ``n`` times darker.
    title : str, optional
    """
    p = as_vector(pose, "pose")
    if p.shape != (3,):
        msg = f"pose must have shape (3,), got {p.shape}"
        raise InputError(msg)
    if not walks:
        msg = "walks is empty: give at least one (cells, z) pair"
        raise InputError(msg)
    from matplotlib.patches import Rectangle

    fig, axes = new_figure(1, len(walks), figsize=(min(10.5, 4.6 * len(walks)), 4.4))
    res = grid.resolution
    phi = float(p[2]) + float(angle)
    for ax, (name, (cells, z)) in zip(axes, walks.items(), strict=True):
        rc = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        plot_map(ax, grid)
        uniq, counts = (np.unique(rc, axis=0, return_counts=True) if len(rc)
                        else (rc, np.zeros(0, dtype=np.int64)))  # fmt: skip
        centres = grid.to_world(uniq) if len(uniq) else np.zeros((0, 2))
        for (cx, cy), n in zip(centres, counts, strict=True):
            ax.add_patch(Rectangle((cx - res / 2, cy - res / 2), res, res, color="tab:blue",
                                   alpha=min(0.9, 0.3 * float(n)), lw=0))
        end = p[:2] + float(z) * np.array([np.cos(phi), np.sin(phi)])
        ax.plot([p[0], end[0]], [p[1], end[1]], "-", color=COLORS["estimate"], lw=1.2,
                label=f"z = {format_number(float(z))} m")
        ax.plot(*p[:2], "o", color=COLORS["truth"], markersize=5, label="sensor")
        ax.plot(*end, "x", color=COLORS["estimate"], markersize=7)
        lo = np.minimum(p[:2], end) - 3 * res
        hi = np.maximum(p[:2], end) + 3 * res
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_title(f"{name}: {len(rc)} lookups, {len(uniq)} cells")
        ax.legend(loc="upper right", fontsize=8)
    if title is not None:
        fig.suptitle(title)
    return fig


def fig_maps_vs_truth(
    truth: OccupancyGrid,
    maps: Mapping[str, tuple[OccupancyGrid, float]],
    *,
    paths: Mapping[str, Any] | None = None,
    title: str | None = None,
) -> Figure:
    """The true world, then each map with its cell agreement, side by side.

    Parameters
    ----------
    truth : OccupancyGrid
        ``(H, W)`` the true map (:func:`labkit.evaluation.true_map`).
    maps : mapping of str to (OccupancyGrid, float)
        Name -> ``(map, agreement)``, the map on the truth's grid and its cell
        agreement in [0, 1] (:attr:`labkit.evaluation.MapScore.agreement`).
        On each map, the cells that it and the truth both classify but
        classify differently are shown in red.
    paths : mapping of str to (T, 3) array_like [m, m, rad], optional
        The poses each map was built from, drawn on its panel (same names).
    title : str, optional
    """
    if not maps:
        msg = "fig_maps_vs_truth: maps must name at least one map"
        raise InputError(msg)
    for name, (grid, _) in maps.items():
        if grid.shape != truth.shape:
            msg = f"fig_maps_vs_truth: map {name!r} has shape {grid.shape}, truth {truth.shape}"
            raise InputError(msg)
    fig, axes = new_figure(1, 1 + len(maps), figsize=(3.4 * (1 + len(maps)), 3.9))
    plot_map(axes[0], truth, title="true world")
    t = _trinary(truth.data)
    colors = (COLORS["truth"], COLORS["odometry"], COLORS["particles"], COLORS["command"])
    for k, (ax, (name, (grid, agreement))) in enumerate(zip(axes[1:], maps.items(), strict=True)):
        plot_map(ax, grid, title=f"{name}: {100 * agreement:.1f} % agree")
        g = _trinary(grid.data)
        wrong = (g != t) & (g != -1) & (t != -1)
        shown = np.ma.masked_where(~wrong, np.zeros(wrong.shape))  # 0: the red of autumn
        ax.imshow(shown, origin="lower", extent=truth.extent, cmap="autumn", vmin=0, vmax=1,
                  interpolation="nearest", alpha=0.9)  # fmt: skip
        if paths is not None and name in paths:
            p = as_batch(paths[name], "paths", 3)
            ax.plot(p[:, 0], p[:, 1], "-", color=colors[k % len(colors)], lw=1)
    if title is not None:
        fig.suptitle(title)
    return fig
