"""Worlds of the simulator: exact 2-D geometry, defined by this project.

A :class:`World` is a set of solid convex polygons (walls, boxes, furniture)
and solid discs (pillars, table legs, plant pots), all at the height of the
LDS-01 scan plane. The geometry is exact: rays are intersected with polygon
edges and circles analytically (:mod:`labkit.sim.lidar`), and the ground-truth
occupancy is rasterised from the shapes at any resolution, by default with
5 x 5 samples per 0.05 m cell (0.01 m), see :meth:`World.occupancy`.

Two worlds ship with labkit, both drawn for this project (no ROBOTIS files):

* :func:`arena` -- a turtlebot3_world-like arena: a hexagonal wall 4.5 m
  across its flats, a 3 x 3 grid of round pillars, and three asymmetric
  features (a box, a wall notch and a wedge) so that the arena has no
  rotational symmetry and global relocalization is well posed.
* :func:`house` -- an 8 m x 7 m flat: living room, kitchen, corridor,
  bedroom, bathroom and study, joined by 0.8-1.0 m doors, with furniture.
  Tables are seen by the lidar as their legs only (the scan plane is 0.17 m
  above the floor).

Frames: the world frame *is* the map frame; ``World.map_origin`` and
``World.map_shape`` fix the grid the shipped maps use (0.05 m cells).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import cv2
import numpy as np
from numba import njit
from numpy.typing import NDArray

from labkit._checks import FloatArray, as_float_array, positive
from labkit.errors import InputError
from labkit.grid import OccupancyGrid

__all__ = ["WORLDS", "MapAgreement", "World", "arena", "get_world", "house", "map_agreement"]

BoolArray = NDArray[np.bool_]


def _ccw(vertices: Any, name: str) -> FloatArray:
    """Return convex polygon vertices ``(V, 2)`` in counter-clockwise order."""
    v = as_float_array(vertices, name)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        msg = f"{name} must have shape (V >= 3, 2), got {v.shape}"
        raise InputError(msg)
    x, y = v[:, 0], v[:, 1]
    area2 = float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    if abs(area2) < 1e-12:
        msg = f"{name} has zero area"
        raise InputError(msg)
    v = v if area2 > 0 else v[::-1].copy()
    edges = np.roll(v, -1, axis=0) - v
    nxt = np.roll(edges, -1, axis=0)
    turn = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
    if np.any(turn < -1e-12):
        msg = f"{name} must be convex"
        raise InputError(msg)
    return v


def rect(x0: float, y0: float, x1: float, y1: float) -> FloatArray:
    """Axis-aligned rectangle ``[x0, x1] x [y0, y1]`` as ``(4, 2)`` CCW vertices [m]."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


@dataclass(frozen=True)
class World:
    """A static 2-D world made of solid convex polygons and discs.

    Parameters
    ----------
    name : str
    polygons : tuple of (V_i, 2) ndarray [m]
        Solid convex polygons (any vertex order; stored counter-clockwise).
    circles : (C, 3) ndarray [m, m, m]
        Solid discs ``[cx, cy, radius]``.
    polygon_reflectivity, circle_reflectivity : (P,), (C,) ndarray
        Diffuse reflectivity in ``(0, 1]`` used for lidar intensities and
        dropouts (white wall ~0.8, dark furniture ~0.3).
    map_origin : (3,) ndarray [m, m, rad]
        Origin of the map grid for this world (lower-left corner, yaw 0).
    map_size : (2,) ndarray [m]
        Width (x) and height (y) of the map.
    places : dict of str to (3,) ndarray [m, m, rad]
        Named poses (room centres, start poses) used by the scripted drives.
    """

    name: str
    polygons: tuple[FloatArray, ...]
    circles: FloatArray
    polygon_reflectivity: FloatArray
    circle_reflectivity: FloatArray
    map_origin: FloatArray
    map_size: FloatArray
    places: dict[str, FloatArray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        polys = tuple(_ccw(p, f"polygons[{i}]") for i, p in enumerate(self.polygons))
        object.__setattr__(self, "polygons", polys)
        circ = as_float_array(self.circles, "circles").reshape(-1, 3)
        if np.any(circ[:, 2] <= 0):
            msg = "circles must have positive radii"
            raise InputError(msg)
        object.__setattr__(self, "circles", circ)
        for attr, n in (("polygon_reflectivity", len(polys)), ("circle_reflectivity", len(circ))):
            r = as_float_array(getattr(self, attr), attr).reshape(-1)
            if r.shape != (n,) or np.any((r <= 0) | (r > 1)):
                msg = f"{attr} must have shape ({n},) with values in (0, 1], got {r.shape}"
                raise InputError(msg)
            object.__setattr__(self, attr, r)

    @cached_property
    def segments(self) -> FloatArray:
        """``(S, 4)`` ``[x0, y0, x1, y1]`` [m]: every polygon edge, CCW (outward normal right)."""
        if not self.polygons:
            return np.zeros((0, 4))
        return np.concatenate(
            [np.hstack([p, np.roll(p, -1, axis=0)]) for p in self.polygons], axis=0
        )

    @cached_property
    def segment_reflectivity(self) -> FloatArray:
        """``(S,)`` reflectivity of each edge in :attr:`segments`."""
        counts = [len(p) for p in self.polygons]
        return np.repeat(self.polygon_reflectivity, counts).astype(np.float64)

    @property
    def map_shape(self) -> tuple[int, int]:
        """``(H, W)`` cells of the 0.05 m map grid of this world."""
        return self.grid_shape(0.05)

    def grid_shape(self, resolution: float) -> tuple[int, int]:
        """``(H, W)`` cells covering :attr:`map_size` at ``resolution`` [m/cell]."""
        res = positive(resolution, "resolution")
        w, h = (int(round(s / res)) for s in self.map_size)
        return (h, w)

    def contains_point(self, points: Any) -> BoolArray:
        """Whether points ``(..., 2)`` [m] lie inside (or on) any solid shape.

        Parameters
        ----------
        points : (..., 2) array_like [m]

        Returns
        -------
        (...,) ndarray of bool
        """
        p = as_float_array(points, "points")
        if p.ndim == 0 or p.shape[-1] != 2:
            msg = f"points must have shape (..., 2), got {p.shape}"
            raise InputError(msg)
        inside = np.zeros(p.shape[:-1], dtype=bool)
        for poly in self.polygons:
            inside |= _in_convex(poly, p)
        for cx, cy, r in self.circles:
            inside |= _in_circle((cx, cy, r), p)
        return inside

    def occupancy(
        self,
        resolution: float = 0.05,
        supersample: int = 5,
        origin: Any = None,
        shape: tuple[int, int] | None = None,
    ) -> BoolArray:
        """Ground-truth occupancy ``(H, W)`` of a grid, ``[row, col]`` as in :mod:`labkit.grid`.

        A cell is occupied when any of ``supersample x supersample`` sample
        points spread evenly inside it lies in a solid shape, so at 0.05 m
        with 5 samples the geometry is resolved at 0.01 m, and a cell that a
        wall only touches counts as occupied (a beam can end in it).

        Parameters
        ----------
        resolution : float [m / cell]
        supersample : int
            Samples per cell side (>= 1).
        origin : (3,) array_like [m, m, rad], optional
            Grid origin (yaw must be 0); default :attr:`map_origin`.
        shape : (int, int), optional
            ``(H, W)``; default the cells covering :attr:`map_size`.

        Returns
        -------
        (H, W) ndarray of bool

        Raises
        ------
        InputError
            On a non-positive resolution, ``supersample < 1`` or a rotated origin.
        """
        res = positive(resolution, "resolution")
        if int(supersample) < 1:
            msg = f"supersample must be >= 1, got {supersample!r}"
            raise InputError(msg)
        o = self.map_origin if origin is None else as_float_array(origin, "origin")
        if o.shape != (3,) or o[2] != 0.0:
            msg = f"origin must be (3,) with yaw 0, got {o.tolist()}"
            raise InputError(msg)
        ss = int(supersample)
        h, w = self.grid_shape(res) if shape is None else (int(shape[0]), int(shape[1]))
        fine = res / ss
        xs = o[0] + (np.arange(w * ss) + 0.5) * fine
        ys = o[1] + (np.arange(h * ss) + 0.5) * fine
        mask = np.zeros((h * ss, w * ss), dtype=bool)
        for poly in self.polygons:
            lo, hi = poly.min(axis=0), poly.max(axis=0)
            _paint(mask, xs, ys, lo, hi, lambda p, q=poly: _in_convex(q, p))
        for cx, cy, r in self.circles:
            lo, hi = np.array([cx - r, cy - r]), np.array([cx + r, cy + r])
            _paint(mask, xs, ys, lo, hi, lambda p, c=(cx, cy, r): _in_circle(c, p))
        return np.asarray(mask.reshape(h, ss, w, ss).any(axis=(1, 3)), dtype=bool)

    def true_grid(
        self,
        resolution: float = 0.05,
        supersample: int = 5,
        origin: Any = None,
        shape: tuple[int, int] | None = None,
    ) -> OccupancyGrid:
        """Ground-truth trinary :class:`~labkit.grid.OccupancyGrid` of the world.

        ``100`` where :meth:`occupancy` says occupied, ``0`` for free cells
        connected (4-neighbours) to one of the world's :attr:`places`, and
        ``-1`` for free cells that are not: the outside of the outer walls,
        which is not part of the world (a lidar may see past a wall there,
        but the simulator makes no claim about it). Arguments as in
        :meth:`occupancy`.

        Examples
        --------
        >>> g = arena().true_grid()
        >>> bool(g.unknown[0, 0]), bool(g.free[71, 60])  # outside the hexagon; between pillars
        (True, True)
        """
        occ = self.occupancy(resolution, supersample, origin, shape)
        o = self.map_origin if origin is None else as_float_array(origin, "origin")
        _, labels = cv2.connectedComponents((~occ).astype(np.uint8), connectivity=4)
        seeds = set()
        for place in self.places.values():
            r = int(np.floor((place[1] - o[1]) / resolution))
            c = int(np.floor((place[0] - o[0]) / resolution))
            if 0 <= r < occ.shape[0] and 0 <= c < occ.shape[1] and not occ[r, c]:
                seeds.add(int(labels[r, c]))
        inside = np.isin(labels, sorted(seeds)) & ~occ
        data = np.where(occ, 100, np.where(inside, 0, -1)).astype(np.int8)
        return OccupancyGrid(data, resolution, np.array([o[0], o[1], 0.0]))

    def clearance(self, points: Any) -> FloatArray:
        """Signed distance ``(...,)`` [m] from points ``(..., 2)`` to the nearest obstacle surface.

        Positive in free space, negative inside a solid (minus the distance to
        its boundary). Exact point-to-segment and point-to-circle distances
        (a numba loop over points, edges and circles).

        Examples
        --------
        >>> float(arena().clearance([0.0, 0.55]))  # between two pillars 1.1 m apart
        0.4
        """
        p = as_float_array(points, "points")
        if p.ndim == 0 or p.shape[-1] != 2:
            msg = f"points must have shape (..., 2), got {p.shape}"
            raise InputError(msg)
        flat = np.ascontiguousarray(p.reshape(-1, 2))
        out = np.empty(flat.shape[0])
        _clearance_kernel(flat, self.segments, self._edge_offsets, self.circles, out)
        return out.reshape(p.shape[:-1])

    @cached_property
    def _edge_offsets(self) -> NDArray[np.int64]:
        """``(P + 1,)`` start of each polygon's edges in :attr:`segments`."""
        return np.concatenate([[0], np.cumsum([len(q) for q in self.polygons])]).astype(np.int64)


@njit(cache=True)
def _clearance_kernel(
    pts: FloatArray, seg: FloatArray, offsets: NDArray[np.int64], circ: FloatArray, out: FloatArray
) -> None:  # pragma: no cover - compiled
    # for each point: d = min over edges |p - closest point| and over circles ||p - c| - r|;
    # inside if left of every edge of some CCW polygon, or within some circle -> -d
    for i in range(pts.shape[0]):
        px, py = pts[i, 0], pts[i, 1]
        best = np.inf
        inside = False
        for j in range(offsets.shape[0] - 1):
            left_of_all = True
            for s in range(offsets[j], offsets[j + 1]):
                ax, ay, bx, by = seg[s, 0], seg[s, 1], seg[s, 2], seg[s, 3]
                ex, ey = bx - ax, by - ay
                wx, wy = px - ax, py - ay
                t = min(max((wx * ex + wy * ey) / (ex * ex + ey * ey), 0.0), 1.0)
                best = min(best, np.hypot(wx - t * ex, wy - t * ey))
                if ex * wy - ey * wx < 0.0:
                    left_of_all = False
            inside = inside or left_of_all
        for c in range(circ.shape[0]):
            dc = np.hypot(px - circ[c, 0], py - circ[c, 1]) - circ[c, 2]
            best = min(best, abs(dc))
            inside = inside or dc <= 0.0
        out[i] = -best if inside else best


def _in_convex(poly: FloatArray, p: FloatArray) -> BoolArray:
    """Points ``(..., 2)`` inside or on the CCW convex polygon ``(V, 2)``."""
    inside = np.ones(p.shape[:-1], dtype=bool)
    nxt = np.roll(poly, -1, axis=0)
    for (x0, y0), (x1, y1) in zip(poly, nxt, strict=True):
        inside &= (x1 - x0) * (p[..., 1] - y0) - (y1 - y0) * (p[..., 0] - x0) >= 0.0
    return inside


def _in_circle(c: tuple[float, float, float], p: FloatArray) -> BoolArray:
    """Points ``(..., 2)`` inside or on the disc ``(cx, cy, r)``."""
    return np.asarray((p[..., 0] - c[0]) ** 2 + (p[..., 1] - c[1]) ** 2 <= c[2] ** 2)


def _paint(
    mask: BoolArray, xs: FloatArray, ys: FloatArray, lo: FloatArray, hi: FloatArray, test: Any
) -> None:
    """Set ``mask`` where ``test(points)`` holds, evaluated only on the bounding box."""
    c0, c1 = np.searchsorted(xs, lo[0]), np.searchsorted(xs, hi[0], side="right")
    r0, r1 = np.searchsorted(ys, lo[1]), np.searchsorted(ys, hi[1], side="right")
    if c0 >= c1 or r0 >= r1:
        return
    gx, gy = np.meshgrid(xs[c0:c1], ys[r0:r1])
    mask[r0:r1, c0:c1] |= test(np.stack([gx, gy], axis=-1))


# --------------------------------------------------------------------------- arena
ARENA_APOTHEM = 2.25  # inner half-width of the hexagon, flat to flat 4.5 m
ARENA_WALL = 0.10  # wall thickness [m]
ARENA_PILLAR_R = 0.15
ARENA_PILLAR_PITCH = 1.10


def _hexagon(apothem: float) -> FloatArray:
    """Regular hexagon with flats at x = +-apothem (vertices at 30 + 60 k degrees)."""
    r = apothem / np.cos(np.pi / 6)
    a = np.deg2rad(30.0 + 60.0 * np.arange(6))
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def arena() -> World:
    """Return the turtlebot3_world-like arena (about 4.5 m across, 3 x 3 pillars).

    The hexagonal wall (4.5 m between inner flats, 0.10 m thick) is six
    trapezoids. Pillars of radius 0.15 m stand on a 1.1 m grid centred on
    the origin. Asymmetric features: a grey box in the north-east, a wall
    notch (a 0.35 m stub) on the west flat, and a triangular wedge in the
    south corner, so no rotation or reflection maps the arena onto itself.

    Returns
    -------
    World
        Map 6 m x 6 m with origin (-3, -3).

    Examples
    --------
    >>> w = arena()
    >>> len(w.circles), w.map_shape
    (9, (120, 120))
    """
    inner = _hexagon(ARENA_APOTHEM)
    outer = _hexagon(ARENA_APOTHEM + ARENA_WALL)
    walls = [
        np.array([inner[i], outer[i], outer[(i + 1) % 6], inner[(i + 1) % 6]]) for i in range(6)
    ]
    features = [
        rect(0.95, 1.55, 1.45, 1.90),  # box, north-east (short edge faces the pillars)
        rect(-ARENA_APOTHEM, 0.25, -ARENA_APOTHEM + 0.35, 0.45),  # notch stub on the west flat
        np.array([[0.55, -2.10], [1.20, -1.75], [0.85, -1.45]]),  # wedge, south-east
    ]
    g = ARENA_PILLAR_PITCH * np.array([-1.0, 0.0, 1.0])
    px, py = np.meshgrid(g, g)
    circles = np.stack([px.ravel(), py.ravel(), np.full(9, ARENA_PILLAR_R)], axis=1)
    places = {
        "centre": np.array([0.0, 0.0, 0.0]),
        "south_west": np.array([-1.65, -1.20, 0.0]),
        "north_west": np.array([-1.65, 1.30, 0.0]),
        "north": np.array([-0.55, 1.75, 0.0]),
        "north_east": np.array([1.65, 0.85, 0.0]),
        "south_east": np.array([1.65, -0.85, 0.0]),
        "south": np.array([-0.55, -1.75, 0.0]),
    }
    return World(
        name="arena",
        polygons=tuple(walls + features),
        circles=circles,
        polygon_reflectivity=np.array([0.8] * 6 + [0.45, 0.8, 0.6]),
        circle_reflectivity=np.full(9, 0.7),
        map_origin=np.array([-3.0, -3.0, 0.0]),
        map_size=np.array([6.0, 6.0]),
        places=places,
    )


# --------------------------------------------------------------------------- house
HOUSE_W, HOUSE_H = 8.0, 7.0  # interior extent [m]
_T = 0.05  # half thickness of interior walls [m]
_EXT = 0.15  # thickness of exterior walls [m]


Doors = tuple[tuple[float, float], ...]


def _hwall(y: float, x0: float, x1: float, doors: Doors = ()) -> list[FloatArray]:
    """Horizontal interior wall on ``y`` from ``x0`` to ``x1`` with door gaps ``(xa, xb)``."""
    cuts = [x0, *[v for d in doors for v in d], x1]
    return [rect(a, y - _T, b, y + _T) for a, b in zip(cuts[::2], cuts[1::2], strict=True) if b > a]


def _vwall(x: float, y0: float, y1: float, doors: Doors = ()) -> list[FloatArray]:
    """Vertical interior wall on ``x`` from ``y0`` to ``y1`` with door gaps ``(ya, yb)``."""
    cuts = [y0, *[v for d in doors for v in d], y1]
    return [rect(x - _T, a, x + _T, b) for a, b in zip(cuts[::2], cuts[1::2], strict=True) if b > a]


def _legs(x0: float, y0: float, x1: float, y1: float, r: float = 0.025) -> list[list[float]]:
    """Four table or chair legs (discs of radius ``r``) at the corners of a rectangle."""
    return [[x, y, r] for x in (x0 + r, x1 - r) for y in (y0 + r, y1 - r)]


def house() -> World:
    """Return the house: six rooms, doors, a corridor and furniture (8 m x 7 m inside).

    Layout (x to the east, y to the north, metres): living room
    ``[0, 4.5] x [0, 3]`` and kitchen ``[4.5, 8] x [0, 3]`` joined by a door;
    a corridor ``y in [3, 4.1]`` along the whole width; bedroom ``[0, 3.5]``,
    bathroom ``[3.5, 5.2]`` and study ``[5.2, 8]`` north of it
    (``y in [4.1, 7]``). Doors are 0.8-1.0 m wide.

    Returns
    -------
    World
        Map 9 m x 8 m with origin (-0.5, -0.5).
    """
    e = _EXT
    walls = [
        rect(-e, -e, HOUSE_W + e, 0.0),
        rect(-e, HOUSE_H, HOUSE_W + e, HOUSE_H + e),
        rect(-e, 0.0, 0.0, HOUSE_H),
        rect(HOUSE_W, 0.0, HOUSE_W + e, HOUSE_H),
        *_vwall(4.5, 0.0, 3.0, doors=((1.0, 1.9),)),
        *_hwall(3.0, 0.0, HOUSE_W, doors=((2.0, 3.0), (5.6, 6.5))),
        *_hwall(4.1, 0.0, HOUSE_W, doors=((1.9, 2.8), (3.9, 4.7), (6.1, 7.0))),
        *_vwall(3.5, 4.1, HOUSE_H),
        *_vwall(5.2, 4.1, HOUSE_H),
    ]
    furniture = [
        rect(0.25, 0.15, 2.05, 0.95),  # sofa
        rect(3.55, 0.25, 4.25, 0.95),  # armchair
        rect(0.15, 2.0, 0.55, 2.8),  # sideboard
        rect(7.35, 0.05, 7.95, 2.35),  # kitchen counter
        rect(5.55, 1.15, 6.55, 1.75),  # kitchen island
        rect(0.15, 5.0, 1.55, 6.9),  # bed
        rect(2.75, 6.35, 3.40, 6.95),  # wardrobe
        rect(3.6, 6.25, 5.1, 6.95),  # bathtub
        rect(4.65, 4.2, 5.1, 4.7),  # washbasin cabinet
        rect(6.4, 6.35, 7.9, 6.95),  # desk
        rect(5.3, 4.9, 5.6, 6.5),  # bookshelf
        rect(7.5, 3.15, 7.9, 3.95),  # shoe cabinet (corridor, east end)
    ]
    circles = [
        *_legs(0.8, 1.45, 1.7, 1.95),  # coffee table
        *_legs(6.85, 5.3, 7.3, 5.75),  # study chair
        [0.45, 3.55, 0.18],  # plant pot in the corridor
        [1.95, 6.6, 0.2],  # bedroom stool
        [5.0, 2.45, 0.17],  # kitchen bin
    ]
    n_walls = len(walls)
    places = {
        "living": np.array([2.6, 1.9, 0.0]),
        "living_east": np.array([3.3, 1.45, 0.0]),
        "kitchen": np.array([5.0, 0.6, 0.0]),
        "kitchen_north": np.array([6.9, 2.55, 0.0]),
        "corridor_west": np.array([1.3, 3.55, 0.0]),
        "corridor_east": np.array([6.9, 3.55, 0.0]),
        "bedroom": np.array([2.4, 5.4, 0.0]),
        "bathroom": np.array([4.3, 5.3, 0.0]),
        "study": np.array([6.4, 5.0, 0.0]),
    }
    return World(
        name="house",
        polygons=tuple(walls + furniture),
        circles=np.array(circles),
        polygon_reflectivity=np.array([0.85] * n_walls + [0.3, 0.4, 0.5, 0.7, 0.6, 0.35, 0.5,
                                                         0.9, 0.8, 0.45, 0.4, 0.5]),
        circle_reflectivity=np.array([0.5] * 8 + [0.3, 0.4, 0.6]),
        map_origin=np.array([-0.5, -0.5, 0.0]),
        map_size=np.array([9.0, 8.0]),
        places=places,
    )


WORLDS = {"arena": arena, "house": house}


def get_world(name: str) -> World:
    """Return a shipped world by name (``"arena"`` or ``"house"``).

    Raises
    ------
    InputError
        If the name is unknown.
    """
    try:
        return WORLDS[name]()
    except KeyError as err:
        msg = f"world must be one of {sorted(WORLDS)}, got {name!r}"
        raise InputError(msg) from err


@dataclass(frozen=True)
class MapAgreement:
    """How well a map agrees with a world's ground truth (see :func:`map_agreement`).

    Parameters
    ----------
    fraction : float
        ``n_agree / n_compared`` (NaN if nothing is compared).
    n_compared : int
        Cells that both the map and the truth call known.
    n_agree : int
        Of those, cells where both say occupied or both say free.
    false_occupied : int
        Map occupied, truth free.
    false_free : int
        Map free, truth occupied.
    """

    fraction: float
    n_compared: int
    n_agree: int
    false_occupied: int
    false_free: int

    def __str__(self) -> str:
        """One line for reports."""
        return (
            f"{100 * self.fraction:.2f} % of {self.n_compared} cells agree "
            f"({self.false_occupied} falsely occupied, {self.false_free} falsely free)"
        )


def map_agreement(grid: OccupancyGrid, world: World | str, supersample: int = 5) -> MapAgreement:
    """Compare a map with the simulator's true occupancy, cell by cell.

    The truth is :meth:`World.true_grid` on the map's own grid (same
    resolution, origin and shape). A map cell is known when it is occupied
    (``>= 65``) or free (``<= 19``); cells in between, as map_server reads
    them, are unknown. Only cells known in both are compared.

    Parameters
    ----------
    grid : OccupancyGrid
        The map to score (its origin yaw must be 0).
    world : World or str
        The world it was built in, or its name.
    supersample : int
        Samples per cell side for the truth.

    Returns
    -------
    MapAgreement

    Raises
    ------
    InputError
        If ``grid`` is not an OccupancyGrid or its origin is rotated.

    Examples
    --------
    >>> w = arena()
    >>> map_agreement(w.true_grid(), w).fraction
    1.0
    """
    if not isinstance(grid, OccupancyGrid):
        msg = f"grid must be an OccupancyGrid, got {type(grid).__name__}"
        raise InputError(msg)
    w = get_world(world) if isinstance(world, str) else world
    truth = w.true_grid(grid.resolution, supersample, grid.origin, grid.shape)
    both = (grid.occupied | grid.free) & ~truth.unknown
    agree = (grid.occupied == truth.occupied) & both
    n = int(both.sum())
    return MapAgreement(
        fraction=float(agree.sum() / n) if n else float("nan"),
        n_compared=n,
        n_agree=int(agree.sum()),
        false_occupied=int((grid.occupied & truth.free).sum()),
        false_free=int((grid.free & truth.occupied).sum()),
    )
