"""Honest arrival: the mission says "reached" only on a pose it is confident of, judged through the whole
stack in lockstep (emulated ARCOS robot and RPLIDAR over their bytes, the shipped policy), and the
localiser skips and counts the scans it must not fuse."""

from __future__ import annotations

import math

import numpy as np
import pytest

from explorer.localisation import Localiser
from explorer.mapping.occupancy import OccupancyGrid
from explorer.mission import Mission, MissionConfig
from explorer.policy.onnx_policy import OnnxPolicy
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.lasers import laser_device
from p3dx_driver.emulator.site import Site
from p3dx_driver.lasers.open_laser import connect_laser
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World
from p3dx_driver.transport.lockstep import LockstepLink

RES = 0.05


def hall() -> World:
    """An 8 m x 5 m hall with a few pillars, so every scan fixes the whole pose."""
    grid = np.full((int(5.0 / RES), int(8.0 / RES)), FREE, dtype=np.int8)
    grid[:2, :] = grid[-2:, :] = OCCUPIED
    grid[:, :2] = grid[:, -2:] = OCCUPIED
    for x, y in ((2.5, 1.2), (4.0, 3.8), (5.5, 1.5)):
        grid[int(y / RES):int((y + 0.3) / RES), int(x / RES):int((x + 0.3) / RES)] = OCCUPIED
    return World.from_map(OccupancyMap(grid, RES, (0.0, 0.0, 0.0)))


@pytest.fixture(scope="module")
def policy() -> OnnxPolicy:
    return OnnxPolicy()


def _mission(policy: OnnxPolicy, blind_for_s: float, confirm_s: float):
    """A mission from (1, 2.5) to 5 m ahead. From the moment the robot first comes within 1.5 m of the
    goal, the scanner drops 98 % of its returns for ``blind_for_s`` (the environment, not our stack: a
    scanner blinded by sunlight or glass at the goal)."""
    site = Site(hall(), EmulatorConfig(start_pose=(1.0, 2.5, 0.0)))
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    device = laser_device("rplidar", site, 0.0, 0.0, 0)
    laser = connect_laser("rplidar", LockstepLink(device, clock, baud=device.baud, url="rplidar+lockstep://"))
    goal_world = (6.0, 2.5)
    since: list[float] = []

    def blind(info) -> None:
        x, y, _ = site.robot.true_pose
        if not since and math.hypot(goal_world[0] - x, goal_world[1] - y) < 1.5:
            since.append(site.robot.now)
        device.sampler.dropout_prob = 0.98 if since and site.robot.now < since[0] + blind_for_s else 0.0

    mission = Mission(robot, laser, policy, MissionConfig(goal=(5.0, 0.0), time_limit_s=120.0,
                                                          confirm_arrival_s=confirm_s), on_cycle=blind)
    return mission, site, robot, laser, goal_world


def test_a_goal_where_the_scans_fail_is_not_claimed(policy: OnnxPolicy) -> None:
    """Blinded at the goal for good: the robot turns and keeps trying, then ends unconfirmed, never reached."""
    mission, site, robot, laser, goal = _mission(policy, math.inf, confirm_s=8.0)
    result = mission.run()
    robot.close()
    laser.close()
    assert result.outcome == "unconfirmed", (result.outcome, result.reason)
    assert "not confident" in result.reason
    assert result.arrival is not None and not result.arrival.confident
    assert result.localisation is not None and result.localisation.matches_rejected > 0


def test_a_goal_where_the_scans_fail_for_a_while_is_confirmed_once_they_match(policy: OnnxPolicy) -> None:
    """Blinded at the goal for 6 s: the robot re-observes, and says reached only once the matches are
    back, at a true distance the claim backs."""
    mission, site, robot, laser, goal = _mission(policy, 6.0, confirm_s=30.0)
    result = mission.run()
    truth = site.robot.true_pose
    robot.close()
    laser.close()
    assert result.outcome == "reached", (result.outcome, result.reason)
    assert math.hypot(goal[0] - truth[0], goal[1] - truth[1]) <= 0.75
    assert result.arrival is not None and result.arrival.confident
    assert result.localisation.matches_rejected > 0  # the blind spell was seen, and sat out


def _scan(stamp: float, ranges: np.ndarray) -> Scan:
    angles = np.linspace(-math.pi, math.pi, len(ranges), endpoint=False)
    return Scan(stamp, angles, ranges, 0.15, 12.0)


def test_a_scan_with_no_return_or_going_back_in_time_is_skipped_and_counted() -> None:
    """Neither is fused nor mapped; both are counted in the run's health."""
    from p3dx_driver.protocol.sip import StandardSip
    from p3dx_driver.robot import RobotState

    def state(t: float) -> RobotState:
        return RobotState(stamp=t, x=0.0, y=0.0, yaw=0.0, v=0.0, w=0.0, left_wheel_m_s=0.0, right_wheel_m_s=0.0,
                          battery_v=12.5, motors_enabled=True, estop=False, left_stall=False, right_stall=False,
                          front_bumpers=0, rear_bumpers=0, sip=StandardSip(0, 0, 0, 0, 0, 125, 0, 0, 1, 0))

    grid = OccupancyGrid()
    loc = Localiser(grid, (0.0, 0.0, 0.0))
    loc.on_state(state(0.0))
    loc.on_state(state(0.1))
    ranges = np.full(360, 3.0)
    loc.on_scan(_scan(0.1, ranges))
    mapped = grid.version
    assert loc.on_scan(_scan(0.2, np.full(360, np.inf))) is None  # nothing returned
    assert loc.on_scan(_scan(0.05, ranges)) is None  # older than the last scan
    assert grid.version == mapped  # neither was mapped
    health = loc.health()
    assert (health.scans_invalid, health.scans_out_of_order) == (1, 1)
    assert health.scans_skipped == 2 and health.matches_accepted + health.matches_rejected == 0
