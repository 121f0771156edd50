"""Particle-cloud animations (GIF, with matplotlib's PillowWriter)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labkit._checks import FloatArray, as_batch, as_vector
from labkit.errors import InputError
from labkit.grid import OccupancyGrid
from labkit.plotting.base import COLORS, new_figure, per_frame
from labkit.plotting.maps import plot_map

if TYPE_CHECKING:  # the figure machinery is imported where used (about 0.5 s)
    from matplotlib.axes import Axes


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
    """Write an animated GIF of particle clouds over a map (drawn by blitting, saved by Pillow).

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
    truth = None if true_poses is None else per_frame(true_poses, "true_poses", n)
    est = None if estimates is None else per_frame(estimates, "estimates", n)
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
    fig.set_dpi(dpi)
    fig.canvas.draw()  # lay the figure out once (constrained layout), then freeze it
    fig.set_layout_engine("none")
    # blitting: the map, axes and legend are drawn once into a background; each frame
    # restores it and draws only the moving artists (5x faster than redrawing it all)
    moving = [ax.title, *artists.moving()]
    for artist in moving:
        artist.set_animated(True)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)  # type: ignore[attr-defined]
    from PIL import Image

    images = []
    for k in range(n):
        draw(k)
        canvas.restore_region(background)  # type: ignore[attr-defined]
        for artist in moving:
            ax.draw_artist(artist)
        rgba = np.asarray(canvas.buffer_rgba())  # type: ignore[attr-defined]
        images.append(Image.fromarray(rgba[..., :3].copy()))
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:],
                   duration=int(1000 / max(1, int(fps))), loop=0)  # fmt: skip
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

    def moving(self) -> list[Any]:
        """Every artist a frame changes (for blitting)."""
        return [self.cloud, *(a for trio in self.poses.values() for a in trio)]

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
