"""The occupancy grid type and its index convention (the one place it is stated).

Index convention
----------------
A grid is a ``(H, W)`` array indexed ``[row, col]`` with **row = y** and
**col = x**. Row 0 is at the map origin, which is the *lower-left* corner of
the map in map_server terms; rows grow with ``y`` and columns with ``x``.
PGM images store the top row first, so :mod:`labkit.io.maps` flips rows on
load and on save; nothing else in labkit flips anything.

``origin`` is the pose ``[x, y, yaw]`` (m, m, rad) of the lower-left corner
of cell ``[0, 0]`` in the world frame (map_server's ``origin``). The centre of
cell ``[r, c]`` is at ``origin + R(yaw) @ ((c + 0.5) res, (r + 0.5) res)``.

Values
------
``data`` is ``int8`` as in ``nav_msgs/OccupancyGrid``: ``-1`` unknown,
``0..100`` occupancy probability in percent. A cell is *occupied* when
``data >= OCCUPIED`` (65, map_server's default ``occupied_thresh``) and
*free* when ``0 <= data <= FREE`` (19, i.e. below ``free_thresh`` 0.196).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labkit._checks import FloatArray, as_float_array, as_last_dim, positive
from labkit.errors import InputError

__all__ = ["FREE", "OCCUPIED", "UNKNOWN", "OccupancyGrid"]

OCCUPIED = 65
FREE = 19
UNKNOWN = -1


@dataclass(frozen=True)
class OccupancyGrid:
    """An occupancy grid map.

    Parameters
    ----------
    data : (H, W) ndarray of int8
        ``-1`` unknown, else occupancy in percent (0..100); ``[row, col]`` with
        row = y, row 0 at the origin (see the module docstring).
    resolution : float [m / cell]
    origin : (3,) array_like [m, m, rad]
        Pose of the lower-left corner of cell ``[0, 0]``.
    """

    data: NDArray[np.int8]
    resolution: float
    origin: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        data = np.asarray(self.data)
        if data.ndim != 2 or data.size == 0:
            msg = f"grid data must be a non-empty (H, W) array, got shape {data.shape}"
            raise InputError(msg)
        if np.issubdtype(data.dtype, np.floating) and not np.all(np.isfinite(data)):
            msg = "grid data must be finite"
            raise InputError(msg)
        if data.min() < -1 or data.max() > 100:
            msg = f"grid data must lie in -1..100, got {data.min()}..{data.max()}"
            raise InputError(msg)
        object.__setattr__(self, "data", np.ascontiguousarray(data, dtype=np.int8))
        object.__setattr__(self, "resolution", positive(self.resolution, "resolution"))
        origin = as_float_array(self.origin, "origin")
        if origin.shape != (3,):
            msg = f"origin must have shape (3,), got {origin.shape}"
            raise InputError(msg)
        object.__setattr__(self, "origin", origin)

    @classmethod
    def from_occupied(
        cls, occupied: Any, resolution: float, origin: Any = (0.0, 0.0, 0.0)
    ) -> OccupancyGrid:
        """Build a fully known grid from a boolean ``(H, W)`` occupied mask."""
        occ = np.asarray(occupied, dtype=bool)
        return cls(np.where(occ, 100, 0).astype(np.int8), resolution, np.asarray(origin, float))

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``: rows (along y) and columns (along x)."""
        return (int(self.data.shape[0]), int(self.data.shape[1]))

    @property
    def occupied(self) -> NDArray[np.bool_]:
        """``(H, W)`` bool: cells with occupancy >= 65 %."""
        return self.data >= OCCUPIED

    @property
    def free(self) -> NDArray[np.bool_]:
        """``(H, W)`` bool: known cells with occupancy <= 19 %."""
        return (self.data >= 0) & (self.data <= FREE)

    @property
    def unknown(self) -> NDArray[np.bool_]:
        """``(H, W)`` bool: cells of unknown occupancy."""
        return self.data < 0

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` [m] of the (unrotated) map, for plotting."""
        h, w = self.shape
        x0, y0 = float(self.origin[0]), float(self.origin[1])
        return (x0, x0 + w * self.resolution, y0, y0 + h * self.resolution)

    def to_cell(self, points: Any) -> NDArray[np.intp]:
        """Cells ``(..., 2)`` ``[row, col]`` containing world points ``(..., 2)`` [m].

        Cells may lie outside the grid; see :meth:`contains`.
        """
        p = as_last_dim(points, "points", 2)
        c, s = np.cos(self.origin[2]), np.sin(self.origin[2])
        dx, dy = p[..., 0] - self.origin[0], p[..., 1] - self.origin[1]
        u = (c * dx + s * dy) / self.resolution
        v = (-s * dx + c * dy) / self.resolution
        return np.stack([np.floor(v), np.floor(u)], axis=-1).astype(np.intp)

    def to_world(self, cells: Any) -> FloatArray:
        """World coordinates ``(..., 2)`` [m] of the centres of cells ``(..., 2)`` [row, col]."""
        rc = as_last_dim(cells, "cells", 2)
        u = (rc[..., 1] + 0.5) * self.resolution
        v = (rc[..., 0] + 0.5) * self.resolution
        c, s = np.cos(self.origin[2]), np.sin(self.origin[2])
        return np.stack(
            [self.origin[0] + c * u - s * v, self.origin[1] + s * u + c * v], axis=-1
        )

    def contains(self, cells: Any) -> NDArray[np.bool_]:
        """``(...,)`` bool: whether cells ``(..., 2)`` ``[row, col]`` lie inside the grid."""
        rc = np.asarray(cells)
        h, w = self.shape
        return (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)
