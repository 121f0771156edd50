"""Figures of notebook 4 (resampling)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from labkit._checks import as_vector
from labkit.plotting.base import COLORS, new_figure

if TYPE_CHECKING:  # the figure machinery is imported where used (about 0.5 s)
    from matplotlib.figure import Figure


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
