"""Resolve a user's world argument (``--world``) into a :class:`World`.

Accepted forms: ``default`` (the embedded procedural world), ``procedural:SEED`` (a generated office
with rooms, doors, corridors, clutter and walkers), or the path of a ROS map_server YAML file.
"""

from __future__ import annotations

from pathlib import Path

from p3dx_driver.errors import ConfigError
from p3dx_driver.sim.map_file import load_map
from p3dx_driver.sim.world import World, default_world, generate_world

PROCEDURAL_PREFIX = "procedural:"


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
    raise ConfigError(f"unknown world {spec!r}: use 'default', 'procedural:SEED' or a map_server .yaml file")
