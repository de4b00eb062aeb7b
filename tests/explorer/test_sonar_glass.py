"""Sonar, end to end: a glass door the laser passes through, heard by the emulated ring and stopped for by
the supervisor, through the real byte path in lockstep; and the same run without the sonar, which hits it."""

from __future__ import annotations

import numpy as np
import pytest

from explorer.mission import Mission, MissionConfig
from explorer.policy.onnx_policy import OnnxPolicy
from explorer.safety import SONAR, SafetyParams
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.lasers import lockstep_scanner
from p3dx_driver.emulator.site import Site
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World
from p3dx_driver.transport.lockstep import LockstepLink

RES = 0.05


def glass_corridor() -> World:
    """A corridor 8 m long and 1.6 m wide, closed at x = 4 m by a pane of glass the laser does not see."""
    grid = np.full((32, 160), FREE, dtype=np.int8)
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    glass = np.zeros_like(grid, dtype=bool)
    glass[1:-1, 80:82] = True
    grid[glass] = OCCUPIED
    return World.from_map(OccupancyMap(grid, RES, (0.0, 0.0, 0.0)), laser_invisible=glass)


def run(safety: SafetyParams) -> tuple[Site, list[str]]:
    site = Site(glass_corridor(), EmulatorConfig(start_pose=(1.0, 0.8, 0.0)))
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    laser = lockstep_scanner("rplidar", site, clock)
    with robot, laser:
        mission = Mission(robot, laser, OnnxPolicy(), MissionConfig(goal=(6.0, 0.0), time_limit_s=40.0), safety=safety)
        mission.run()
    return site, [e.rule for e in mission.supervisor.events]


def test_the_laser_sees_through_the_glass_and_the_sonar_does_not() -> None:
    world = glass_corridor()
    ahead = np.array([[3.0, 0.8, 0.0]])
    assert np.isinf(world.ranges(ahead[0], np.array([0.0]), 3.0))[0]  # laser: nothing within 3 m
    assert world.sonar_ranges(ahead, np.radians(np.linspace(-15, 15, 7)), 5.0, np.radians(10)) == \
        pytest.approx([1.0], abs=0.06)  # the pane at x = 4 m


def test_a_glass_door_is_stopped_for_by_the_sonar_and_hit_without_it() -> None:
    site, rules = run(SafetyParams())
    assert site.robot.collisions == 0 and SONAR in rules
    assert site.robot.true_pose[0] < 4.0 - 0.21  # stopped short of the pane
    deaf, deaf_rules = run(SafetyParams(sonar_max_age_s=0.0))
    assert deaf.robot.collisions > 0 and SONAR not in deaf_rules  # the laser alone drives into it
