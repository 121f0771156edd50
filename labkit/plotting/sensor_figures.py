"""Figures of notebook 2 (the beam model and the likelihood field)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from labkit._checks import as_float_array, as_poses, as_vector
from labkit.errors import InputError
from labkit.grid import OccupancyGrid
from labkit.plotting.base import COLORS, as_points, crop_around, new_figure
from labkit.plotting.maps import plot_map, plot_pose, plot_scan

if TYPE_CHECKING:  # the figure machinery is imported where used (about 0.5 s)
    from matplotlib.figure import Figure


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


def fig_beam_fit(
    z: Any,
    densities: Mapping[str, Any],
    *,
    measured: Any,
    z_max: float,
    title: str | None = None,
) -> Figure:
    """Histogram of recorded ranges [m] with the densities [1/m] that models give them.

    Parameters
    ----------
    z : (P,) array_like [m]
        The ranges the densities are evaluated at.
    densities : mapping of str to (P,) array_like [1/m]
        Label -> density of a range under a model, e.g. the beam mixture
        averaged over the recorded ``z*`` with the default and the learned
        parameters (Table 6.2).
    measured : (M,) array_like [m]
        The recorded ranges (a normalised histogram, 70 bins on ``[0, z_max]``).
    z_max : float [m]
    title : str, optional
    """
    zz = as_vector(z, "z")
    fig, (ax,) = new_figure(figsize=(7.0, 4.0))
    ax.hist(as_vector(measured, "measured"), bins=70, range=(0.0, z_max), density=True,
            color="0.8", label="recorded ranges")
    styles = ("k", "C3", "C0", "C2")
    for k, (name, dens) in enumerate(densities.items()):
        ax.plot(zz, as_vector(dens, f"densities[{name!r}]"), color=styles[k % 4], lw=1.6,
                ls="-" if k else "--", label=name)
    ax.set_xlim(0.0, z_max * 1.02)
    ax.set_xlabel("range z [m]")
    ax.set_ylabel("density [1/m] (log scale)")
    ax.set_yscale("log")
    ax.set_ylim(1e-3, None)
    ax.legend(loc="upper right", fontsize=8)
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
    crop_around(ax, sensor_pose, zoom)
    return fig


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
    crop_around(a0, truth, 0.75 * max(x[-1] - x[0], y[-1] - y[0]))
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
        e = as_points(endpoints, "endpoints")
        ax.plot(e[:, 0], e[:, 1], ".", color=COLORS["beam"], markersize=3, label="beam end points")
        ax.legend(loc="upper right")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(False)
    if title is not None:
        ax.set_title(title)
    return fig
