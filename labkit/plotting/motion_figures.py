"""Figures of notebook 1 (the velocity motion model)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from labkit._checks import as_batch, as_vector
from labkit.grid import OccupancyGrid
from labkit.plotting.base import COLORS, legend, new_figure
from labkit.plotting.maps import plot_pose, plot_trajectories

if TYPE_CHECKING:  # the figure machinery is imported where used (about 0.5 s)
    from matplotlib.figure import Figure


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
    legend(ax, loc="best")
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
