"""The emulated robot placed in a world: walls and walkers it collides with, and what its laser sees.

A :class:`Site` joins the ARCOS emulator and the world model on one timeline. The robot's disc is
swept against the world at the robot's own time, so it stops at contact and stalls, never tunnelling
through a thin wall; an emulated scanner asks :meth:`Site.laser_ranges` for the truth at the moment
of each beam. Both run unchanged under lockstep and under the real-time servers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig
from p3dx_driver.errors import ConfigError
from p3dx_driver.sim.kinematics import wrap_angle
from p3dx_driver.sim.world import World


class Site:
    """One emulated robot in one world."""

    def __init__(self, world: World, config: EmulatorConfig = EmulatorConfig(), *, now: float = 0.0) -> None:
        self._world = world
        self._t0 = now - world.time
        self.robot = ArcosEmulator(config, collision=self._free_fraction, now=now)
        x, y, _ = config.start_pose
        if bool(self.world_at(now).collides(np.array([x, y]), self.robot.params.radius_m)):
            raise ConfigError(f"start pose ({x:.2f}, {y:.2f}) puts the robot inside an obstacle")

    def world_at(self, t: float) -> World:
        """The world at emulator time ``t`` (only the walkers move)."""
        return replace(self._world, time=t - self._t0)

    @property
    def world(self) -> World:
        """The world now, at the robot's time."""
        return self.world_at(self.robot.now)

    def _free_fraction(self, start: tuple[float, float], end: tuple[float, float], radius: float) -> float:
        world = self.world_at(self.robot.now)
        a, b = np.asarray(start), np.asarray(end)
        if bool(world.collides(a, radius)):
            # Already in contact (a walker ran into us): allow moves that end clear, refuse the rest.
            return 0.0 if bool(world.collides(b, radius)) else 1.0
        return float(world.sweep(a, b, radius))

    def laser_source(self, max_range: float) -> Callable[[float, np.ndarray], np.ndarray]:
        """A range source for an emulated scanner of range ``max_range`` mounted on this robot."""
        return lambda t, angles: self.laser_ranges(t, angles, max_range)

    def laser_ranges(self, t: float, angles: np.ndarray, max_range: float) -> np.ndarray:
        """True ranges (m, +inf for no return within ``max_range``) for beams at ``angles`` in the laser frame."""
        if self.robot.now < t:
            self.robot.advance(t)
        x, y, yaw = self.robot.true_pose
        p = self.robot.params
        c, s = np.cos(yaw), np.sin(yaw)
        pose = np.array([x + c * p.laser_x_m - s * p.laser_y_m, y + s * p.laser_x_m + c * p.laser_y_m,
                         float(wrap_angle(yaw + p.laser_th_rad))])
        return self.world_at(t).ranges(pose, np.asarray(angles, dtype=np.float64), max_range).astype(np.float64)
