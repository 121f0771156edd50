"""The pictures and the metrics file of a relocalization run."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from labkit.demos.localization import CONVERGED_FIT, LocalizationRun, pose_errors
from labkit.grid import OccupancyGrid

__all__ = ["write_localization_outputs"]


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
    _zoom_to_data(axes[0], grid)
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
        _zoom_to_data(ax, grid)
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
        pos, head = pose_errors(run)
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


def _zoom_to_data(ax: Any, grid: OccupancyGrid) -> None:
    """Limit a map plot to the known part of the map (with a margin)."""
    known = np.argwhere(grid.data >= 0)
    if known.size == 0:
        return
    lo = grid.to_world(known.min(axis=0)) - 0.5
    hi = grid.to_world(known.max(axis=0)) + 0.5
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
