"""The scripted drives behind the shipped datasets.

Each function returns a :class:`~labkit.sim.record.Scenario`; with its seed
(see :mod:`labkit.datasets`) it fixes a recording bit for bit.

* :func:`arena_mapping` -- about 2 min around and through the arena, with
  spins, so that every wall, pillar and feature is seen from several sides.
* :func:`arena_relocalization` -- a separate run from a start pose drawn from
  the seed (uniform over the free arena, any heading), past the asymmetric
  features; a person walks and a box that is not in the map stands in the
  arena (short returns).
* :func:`house_mapping` -- living room, kitchen, corridor, study, bathroom,
  bedroom.
* :func:`house_kidnapped` -- living room and kitchen, then the robot is
  picked up and carried to the bedroom (ground truth jumps, odometry does
  not), then on to the study.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from labkit.errors import InputError
from labkit.sim.drives import DriverParams, Mover, Planner, goto, kidnap, pause, spin
from labkit.sim.record import Scenario
from labkit.sim.worlds import arena, get_world, house, rect

__all__ = [
    "SCENARIOS",
    "arena_mapping",
    "arena_relocalization",
    "get_scenario",
    "house_kidnapped",
    "house_mapping",
    "random_start",
]

TWO_PI = 2.0 * np.pi


def random_start(world_name: str, seed: int, margin: float = 0.25) -> tuple[float, float, float]:
    """Draw a start pose uniformly over the free space of a world, heading uniform.

    Parameters
    ----------
    world_name : {"arena", "house"}
    seed : int
        Seed of a private generator (independent of the simulation's).
    margin : float [m]
        Minimum clearance to any obstacle.

    Returns
    -------
    (x, y, theta) : tuple of float [m, m, rad]
    """
    world = get_world(world_name)
    planner = Planner(world)
    rng = np.random.default_rng(seed)
    reach = world.true_grid().free & (planner.clearance > margin)
    rows, cols = np.nonzero(reach)
    k = int(rng.integers(len(rows)))
    xy = world.map_origin[:2] + (np.array([cols[k], rows[k]]) + rng.random(2)) * 0.05
    return float(xy[0]), float(xy[1]), float(rng.uniform(-np.pi, np.pi))


def arena_mapping(seed: int = 0) -> Scenario:
    """Drive through the arena to map it: the outer ring, the inner lanes, spins (about 2 min)."""
    del seed
    return Scenario(
        world=arena(),
        start=(0.0, -0.55, 0.0),
        actions=(
            spin(TWO_PI),
            goto(-1.65, -1.2),
            goto(-1.65, 1.3),
            goto(-0.55, 1.75),
            goto(1.65, 0.85),
            spin(np.pi),
            goto(1.65, -0.85),
            goto(-0.55, -1.75),
            goto(0.55, -0.55),
            goto(0.55, 0.55),
            spin(TWO_PI),
        ),
        duration=120.0,
        movers=(Mover("person", ((-1.7, -0.5), (-1.7, 0.7)), 0.35),),
    )


def arena_relocalization(seed: int = 0) -> Scenario:
    """Drive a relocalization run: unknown start (from ``seed``), past the box, notch and wedge."""
    return Scenario(
        world=arena(),
        start=random_start("arena", seed + 1000),
        actions=(
            pause(2.0),
            goto(1.65, 0.85),  # the box
            goto(-0.55, 1.75),
            goto(-1.65, 0.0),  # the notch
            goto(-1.65, -1.2),
            goto(0.55, -1.45),  # the wedge
            goto(1.65, -0.55),
            goto(0.0, 0.55),
        ),
        duration=90.0,
        movers=(
            Mover("person", ((0.55, -1.6), (1.7, 0.0)), 0.3, phase=0.5),
            Mover("box", ((-0.55, 0.5), (0.55, 0.5)), 0.1, size=0.12),
        ),
        extra_polygons=(rect(-2.1, -1.1, -1.8, -0.8),),
    )


def house_mapping(seed: int = 0) -> Scenario:
    """Drive through the house to map it: a loop through every room, in 2 min."""
    del seed
    return Scenario(
        world=house(),
        start=(3.0, 2.2, np.pi),
        actions=(
            goto(1.0, 2.45),
            goto(2.35, 3.55),
            goto(2.4, 5.6),
            goto(4.3, 4.3),
            goto(6.6, 5.3),
            goto(6.05, 3.55),
            goto(6.9, 2.55),
            goto(6.95, 0.65),
            goto(5.0, 0.6),
        ),
        duration=120.0,
        movers=(Mover("person", ((0.9, 3.45), (3.8, 3.6)), 0.45),),
        driver=DriverParams(cruise=(0.18, 0.22)),
    )


def house_kidnapped(seed: int = 0) -> Scenario:
    """Drive a kidnapped-robot run: living room, kitchen, carried to the bedroom, study."""
    del seed
    return Scenario(
        world=house(),
        start=(1.2, 1.3, 0.5),
        actions=(
            goto(3.3, 1.45),
            goto(5.0, 1.1),
            goto(6.9, 2.55),
            kidnap(1.9, 5.6, -1.2),
            pause(1.0),
            goto(2.35, 3.55),
            goto(6.05, 3.55),
            goto(6.4, 5.0),
            goto(5.9, 3.55),
            goto(4.3, 4.5),
        ),
        duration=110.0,
        movers=(
            Mover("person", ((1.2, 2.4), (3.6, 2.4)), 0.4),
            Mover("box", ((5.0, 0.45), (6.9, 0.45)), 0.08, size=0.15),
        ),
    )


SCENARIOS: dict[str, Callable[[int], Scenario]] = {
    "arena_mapping": arena_mapping,
    "arena_relocalization": arena_relocalization,
    "house_mapping": house_mapping,
    "house_kidnapped": house_kidnapped,
}


def get_scenario(name: str, seed: int = 0) -> Scenario:
    """Return a shipped scenario by name.

    Raises
    ------
    InputError
        If the name is unknown.
    """
    try:
        factory = SCENARIOS[name]
    except KeyError as err:
        msg = f"scenario must be one of {sorted(SCENARIOS)}, got {name!r}"
        raise InputError(msg) from err
    return factory(seed)
