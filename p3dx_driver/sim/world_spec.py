"""Resolve a user's world argument (``--world``) into a :class:`World`.

Accepted forms: ``default`` (the embedded procedural world), ``procedural:SEED`` (a generated office
with rooms, doors, corridors, clutter and walkers), the name of a bundled map (:data:`BUNDLED_WORLDS`:
the dev worlds, shipped with the package under their GPL-2.0-or-later licence, see
``worlds/README.md``), or the path of a ROS map_server YAML file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from p3dx_driver.errors import ConfigError
from p3dx_driver.sim.map_file import load_map
from p3dx_driver.sim.world import World, default_world, generate_world

PROCEDURAL_PREFIX = "procedural:"
#: The folder of the bundled maps, in the map_server layout with ``NAME.tasks.json`` and ``worlds.json``.
BUNDLED_WORLDS = Path(__file__).resolve().parent / "worlds"


def bundled_world_names() -> list[str]:
    """Names of the bundled maps (``--world NAME``)."""
    return sorted(p.stem for p in BUNDLED_WORLDS.glob("*.yaml"))


def world_listing() -> str:
    """One line per bundled map (``--list-worlds``): its name, size and how many tasks ship with it."""
    import json

    lines = []
    for name in bundled_world_names():
        m = load_map(BUNDLED_WORLDS / f"{name}.yaml")
        h, w = m.shape
        tasks = BUNDLED_WORLDS / f"{name}.tasks.json"
        n = len(json.loads(tasks.read_text(encoding="utf-8")).get("tasks", [])) if tasks.is_file() else 0
        lines.append(f"{name:18s} {w * m.resolution:5.1f} m x {h * m.resolution:5.1f} m, {n} tasks")
    lines.append("default            the embedded procedural office; procedural:SEED for another")
    return "\n".join(lines)


def load_world(spec: str) -> World:
    """The world ``spec`` names.

    :raises ConfigError: for an unknown name, a bad seed, or a map file that cannot be loaded.
    """
    if spec == "default":
        return default_world()
    if spec.startswith(PROCEDURAL_PREFIX):
        seed = spec[len(PROCEDURAL_PREFIX):]
        if not seed.isdigit():
            raise ConfigError(f"world {spec!r}: the seed after 'procedural:' must be a non-negative integer")
        return generate_world(int(seed))
    if spec.endswith((".yaml", ".yml")):
        return World.from_map(load_map(Path(spec)))
    if spec in bundled_world_names():
        return World.from_map(load_map(BUNDLED_WORLDS / f"{spec}.yaml"))
    raise ConfigError(f"unknown world {spec!r}: use 'default', 'procedural:SEED', a bundled map "
                      f"({', '.join(bundled_world_names())}) or a map_server .yaml file")


#: Clearance (m) the default start pose keeps from every wall.
START_CLEARANCE_M = 0.5


def default_start(world: World) -> tuple[float, float, float]:
    """A start pose for when the user gives none: the free spot with 0.5 m clearance nearest the map's
    lower-left corner, facing +x. Deterministic for a world.

    :raises ConfigError: if the world has no such spot.
    """
    m = world.static_map
    cells = np.argwhere(world.traversable(START_CLEARANCE_M))
    if len(cells) == 0:
        raise ConfigError("the world has no free spot with room for the robot")
    iy, ix = cells[np.argmin(cells[:, 0] + cells[:, 1])]
    return m.origin[0] + (ix + 0.5) * m.resolution, m.origin[1] + (iy + 0.5) * m.resolution, 0.0


def default_goal(world: World, start: tuple[float, float, float]) -> tuple[float, float]:
    """A goal for a newcomer's first dry run: the free spot (0.5 m clearance) the start can reach that lies
    farthest from it, as a point in the world frame. Deterministic for a world and start.

    :raises ConfigError: if nothing is reachable.
    """
    from scipy import ndimage

    m = world.static_map
    free = world.traversable(START_CLEARANCE_M)
    labels, _ = ndimage.label(free)
    i0 = int((start[1] - m.origin[1]) / m.resolution)
    j0 = int((start[0] - m.origin[0]) / m.resolution)
    if not (0 <= i0 < free.shape[0] and 0 <= j0 < free.shape[1]) or labels[i0, j0] == 0:
        raise ConfigError("the start pose has no free space around it to choose a goal in")
    cells = np.argwhere(labels == labels[i0, j0])
    far = cells[np.argmax(np.hypot(cells[:, 0] - i0, cells[:, 1] - j0))]
    return m.origin[0] + (far[1] + 0.5) * m.resolution, m.origin[1] + (far[0] + 0.5) * m.resolution
