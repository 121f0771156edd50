"""Style, figure creation and saving, and the small helpers every figure module shares."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib as mpl
import numpy as np

from labkit._checks import FloatArray, as_float_array, as_poses
from labkit.errors import InputError

if TYPE_CHECKING:  # the figure machinery is imported where used (about 0.5 s)
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


COLORS: dict[str, str] = {
    "truth": "tab:green",
    "estimate": "tab:red",
    "particles": "tab:blue",
    "odometry": "tab:orange",
    "command": "tab:purple",
    "beam": "tab:red",
}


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


def figure_to_png(fig: Figure, dpi: int = 90) -> bytes:
    """PNG bytes of a figure (used by the widgets and by tests)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def legend(ax: Axes, **kwargs: Any) -> None:
    """Add a legend in which the (tiny) scatter dots are drawn at a readable size."""
    from matplotlib.collections import PathCollection

    legend = ax.legend(**kwargs)
    for handle in legend.legend_handles:
        if isinstance(handle, PathCollection):
            handle.set_sizes([30.0])
            handle.set_alpha(1.0)


def crop_around(ax: Axes, pose: Any, half: float | None) -> None:
    """Crop ``ax`` to a square of half-width ``half`` [m] around ``pose`` (None: no crop)."""
    if half is not None:
        p = as_poses(pose, "pose").reshape(3)
        ax.set_xlim(p[0] - half, p[0] + half)
        ax.set_ylim(p[1] - half, p[1] + half)


def as_points(x: Any, name: str) -> FloatArray:
    """Return ``x`` as a float array of shape ``(K, 2)`` (NaN rows allowed)."""
    arr = as_float_array(x, name, finite=False)
    if arr.ndim != 2 or arr.shape[1] != 2:
        msg = f"{name} must have shape (K, 2), got {arr.shape}"
        raise InputError(msg)
    return arr


def per_frame(x: Any, name: str, n: int) -> FloatArray:
    """One pose per frame ``(n, 3)``; NaN rows (no pose at that frame) are allowed."""
    arr = as_float_array(x, name, finite=False)
    if arr.ndim != 2 or arr.shape[1] != 3:
        msg = f"{name} must have shape (T, 3), got {arr.shape}"
        raise InputError(msg)
    if len(arr) != n:
        msg = f"{name} must have one pose per frame ({n}), got {len(arr)}"
        raise InputError(msg)
    return arr
