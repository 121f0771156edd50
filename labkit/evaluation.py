"""Maps scored against the simulator's true world (notebook 3, section 7).

The shipped recordings are simulated (:mod:`labkit.sim`), so the true
occupancy of the arena and the house is known exactly: :func:`true_map`
rasterises it on the grid of the map to score (:meth:`labkit.sim.World.true_grid`:
a cell is occupied when any of ``supersample x supersample`` points inside
it lies in a solid shape, free when it is reachable from the world's places,
unknown outside the outer walls). :func:`score_map` then counts, cell by
cell, the 3 x 3 confusion of the classes *free*, *occupied* and *unknown*
(map_server's reading of a trinary map: occupied ``>= 65``, free ``0..19``).

The **cell agreement** is the fraction of the cells that both the truth and
the map classify (free or occupied) on which they agree; cells either calls
unknown are left out and shown by the confusion table instead (a map that
saw little scores its coverage there, not in the agreement). It is the
figure of :func:`labkit.sim.map_agreement`, with the full table beside it.

Nothing here builds a map: the map to score is handed in, built by whatever
functions the caller chose (the student's in the bundle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from labkit.errors import InputError
from labkit.grid import OccupancyGrid
from labkit.sim.worlds import World, get_world

__all__ = ["CLASSES", "MapScore", "cell_classes", "score_map", "true_map"]

#: Class names, in the order of the rows and columns of :attr:`MapScore.confusion`.
CLASSES = ("free", "occupied", "unknown")
_FREE, _OCC, _UNKNOWN = 0, 1, 2


def true_map(world: World | str, like: OccupancyGrid, supersample: int = 5) -> OccupancyGrid:
    """The world's true trinary occupancy on the grid of ``like``.

    Parameters
    ----------
    world : World or str
        The simulator's world (or its name, ``"arena"`` or ``"house"``).
    like : OccupancyGrid
        The map whose grid (resolution [m / cell], origin [m, m, rad] with yaw
        0, shape ``(H, W)``) the truth is rasterised on.
    supersample : int
        Sample points per cell side (5: the geometry resolved at 1 cm on 5 cm cells).

    Returns
    -------
    OccupancyGrid
        ``(H, W)``: 100 occupied, 0 free (reachable), -1 unknown (outside the world).

    Raises
    ------
    InputError
        If ``like`` is not an OccupancyGrid, its origin is rotated or the
        world is unknown.

    References
    ----------
    Probabilistic Robotics, section 9.2 (the map as a grid of binary cells).

    Examples
    --------
    >>> from labkit.sim import arena
    >>> w = arena()
    >>> truth = true_map(w, w.true_grid())
    >>> truth.shape, int(truth.occupied.sum()) == int(w.true_grid().occupied.sum())
    ((120, 120), True)
    """
    grid = _as_grid(like, "like")
    w = get_world(world) if isinstance(world, str) else world
    if not isinstance(w, World):
        msg = f"true_map: world must be a World or a world's name, got {type(world).__name__}"
        raise InputError(msg)
    return w.true_grid(grid.resolution, supersample, grid.origin, grid.shape)


def cell_classes(grid: OccupancyGrid) -> NDArray[np.int8]:
    """``(H, W)`` class index of each cell: 0 free, 1 occupied, 2 unknown (:data:`CLASSES`).

    Parameters
    ----------
    grid : OccupancyGrid
        Read as map_server reads it: occupied ``>= 65``, free ``0..19``,
        everything else (``-1`` and the values in between) unknown.

    Returns
    -------
    (H, W) ndarray of int8

    Examples
    --------
    >>> g = OccupancyGrid(np.array([[0, 100, -1, 50]], dtype=np.int8), 0.05, (0.0, 0.0, 0.0))
    >>> cell_classes(g).tolist()
    [[0, 1, 2, 2]]
    """
    g = _as_grid(grid, "grid")
    return np.where(g.free, _FREE, np.where(g.occupied, _OCC, _UNKNOWN)).astype(np.int8)


@dataclass(frozen=True)
class MapScore:
    """A map's cell-by-cell score against the truth (see :func:`score_map`).

    Parameters
    ----------
    confusion : (3, 3) ndarray of int64
        ``confusion[i, j]`` cells the truth calls ``CLASSES[i]`` and the map
        ``CLASSES[j]`` (rows: truth, columns: map; free, occupied, unknown).
    """

    confusion: NDArray[np.int64]

    @property
    def n_compared(self) -> int:
        """Cells that both the truth and the map classify (free or occupied)."""
        return int(self.confusion[:2, :2].sum())

    @property
    def agreement(self) -> float:
        """Fraction of the compared cells on which truth and map agree (NaN if none)."""
        n = self.n_compared
        return float(np.trace(self.confusion[:2, :2]) / n) if n else float("nan")

    @property
    def coverage(self) -> float:
        """Fraction of the truly free or occupied cells that the map classifies."""
        known = int(self.confusion[:2, :].sum())
        return self.n_compared / known if known else float("nan")

    def table(self) -> str:
        """The confusion as a small text table (rows: truth, columns: map)."""
        width = max(len(c) for c in CLASSES) + 2
        head = "truth \\ map".ljust(width + 4) + "".join(c.rjust(width + 2) for c in CLASSES)
        rows = [head]
        for i, name in enumerate(CLASSES):
            cells = "".join(f"{int(v):>{width + 2}d}" for v in self.confusion[i])
            rows.append(name.ljust(width + 4) + cells)
        return "\n".join(rows)

    def __str__(self) -> str:
        """One line for reports."""
        return (
            f"agreement {100 * self.agreement:.2f} % of {self.n_compared} cells "
            f"(coverage {100 * self.coverage:.1f} % of the world's cells)"
        )


def score_map(grid: OccupancyGrid, truth: OccupancyGrid) -> MapScore:
    """Confusion of free / occupied / unknown between a map and the truth, cell by cell.

    Parameters
    ----------
    grid : OccupancyGrid
        ``(H, W)`` the map to score.
    truth : OccupancyGrid
        ``(H, W)`` the true map on the same grid (:func:`true_map`).

    Returns
    -------
    MapScore
        ``confusion[i, j]``: truth class ``i``, map class ``j``; its
        :attr:`~MapScore.agreement` is the cell agreement.

    Raises
    ------
    InputError
        If either is not an OccupancyGrid or the two grids differ in shape,
        resolution or origin.

    References
    ----------
    Probabilistic Robotics, section 9.2; the per-class table is a confusion
    matrix over the three map_server classes.

    Examples
    --------
    >>> t = OccupancyGrid(np.array([[0, 0, 100, -1]], dtype=np.int8), 0.05, (0.0, 0.0, 0.0))
    >>> m = OccupancyGrid(np.array([[0, 100, 100, 0]], dtype=np.int8), 0.05, (0.0, 0.0, 0.0))
    >>> s = score_map(m, t)
    >>> s.agreement, s.confusion.tolist()
    (0.6666666666666666, [[1, 1, 0], [0, 1, 0], [1, 0, 0]])
    """
    g, t = _as_grid(grid, "grid"), _as_grid(truth, "truth")
    if g.shape != t.shape or g.resolution != t.resolution or not np.allclose(g.origin, t.origin):
        msg = (
            f"score_map: the map ({g.shape} at {g.resolution} m, origin {g.origin.tolist()}) and "
            f"the truth ({t.shape} at {t.resolution} m, origin {t.origin.tolist()}) "
            "must share one grid"
        )
        raise InputError(msg)
    pair = 3 * cell_classes(t).astype(np.int64) + cell_classes(g)
    confusion = np.bincount(pair.ravel(), minlength=9).reshape(3, 3).astype(np.int64)
    return MapScore(confusion)


def _as_grid(grid: object, name: str) -> OccupancyGrid:
    if not isinstance(grid, OccupancyGrid):
        msg = f"{name} must be an OccupancyGrid, got {type(grid).__name__}"
        raise InputError(msg)
    return grid
