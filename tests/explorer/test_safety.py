"""The safety supervisor, through the real byte path: a policy that drives at a wall is overridden in time."""

from __future__ import annotations

import math

import numpy as np

from explorer.safety import SafetyParams, SafetySupervisor
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.site import Site
from p3dx_driver.lasers.open_laser import open_laser
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World
from p3dx_driver.transport.lockstep import LockstepLink


def box_world() -> World:
    grid = np.full((80, 160), FREE, dtype=np.int8)  # 8 m x 4 m, walls all round
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    return World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)))


def test_policy_driving_at_a_wall_is_stopped_before_contact() -> None:
    site = Site(box_world(), EmulatorConfig(start_pose=(1.0, 2.0, 0.0)))
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    laser = open_laser("rplidar:lockstep://", clock=clock, range_source=site.laser_source(12.0))
    laser.start()
    supervisor = SafetySupervisor()
    robot.enable_motors(True)
    scan = None
    rules = set()
    for _ in range(300):  # 30 s of a policy that only ever says "full speed ahead"
        state = robot.read_state()
        scan = laser.poll() or scan
        command, event = supervisor.filter(state.stamp, (0.5, 0.0), state, scan, site.robot.true_pose)
        if event is not None:
            rules.add(event.rule)
        robot.drive(*command)
    assert site.robot.collisions == 0
    assert "front_obstacle" in rules
    assert all(e.policy_action == (0.5, 0.0) for e in supervisor.events)  # every override records what it replaced
    laser.close()
    robot.close()


def _state(**flags):
    from p3dx_driver.protocol.sip import StandardSip
    from p3dx_driver.robot import RobotState

    base = dict(stamp=0.0, x=0.0, y=0.0, yaw=0.0, v=0.0, w=0.0, left_wheel_m_s=0.0, right_wheel_m_s=0.0, battery_v=12.5,
                motors_enabled=True, estop=False, left_stall=False, right_stall=False, front_bumpers=0, rear_bumpers=0,
                sip=StandardSip(0, 0, 0, 0, 0, 125, 0, 0, 1, 0))
    base.update(flags)
    return RobotState(**base)


def open_scan(front: float = 5.0, left: float = 5.0, right: float = 5.0) -> Scan:
    a = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    r = np.full(a.shape, 5.0)
    r[np.abs(a) < 0.5] = front
    r[(a > 0.7) & (a < 0.85)] = left
    r[(a < -0.7) & (a > -0.85)] = right
    return Scan(0.0, a, r, 0.15, 12.0)


def test_estop_forces_zero() -> None:
    s = SafetySupervisor()
    cmd, ev = s.filter(0.0, (0.4, 0.2), _state(estop=True), open_scan(), (0, 0, 0))
    assert cmd == (0.0, 0.0) and ev is not None and ev.rule == "estop"


def test_narrow_passage_goes_straight_and_front_obstacle_turns_to_open_side() -> None:
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, decel_m_s2=100, rot_accel_rad_s2=100))
    cmd, ev = s.filter(0.0, (0.1, 0.8), _state(), open_scan(left=0.5, right=0.5), (0, 0, 0))
    assert ev.rule == "narrow_passage" and cmd == (0.3, 0.0)
    scan = open_scan(front=0.4, left=3.0, right=1.0)
    cmd, ev = s.filter(0.1, (0.5, 0.0), _state(), scan, (0, 0, 0))
    assert ev.rule == "front_obstacle" and cmd[0] == 0.0 and cmd[1] > 0  # left has more room


def test_contact_backs_off_then_turns() -> None:
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, decel_m_s2=100, rot_accel_rad_s2=100))
    cmd, ev = s.filter(0.0, (0.5, 0.0), _state(left_stall=True, right_stall=True), open_scan(), (0, 0, 0))
    assert ev.rule == "contact" and cmd[0] < 0
    cmd, ev = s.filter(1.05, (0.5, 0.0), _state(), open_scan(), (0, 0, 0))
    assert ev.rule == "contact_turn" and cmd[0] == 0.0 and cmd[1] != 0.0


def test_stuck_robot_escapes() -> None:
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, decel_m_s2=100, rot_accel_rad_s2=100))
    rules = [s.filter(k * 0.1, (0.0, 0.0), _state(), open_scan(), (0.01 * (k % 2), 0.0, 0.0))[1] for k in range(400)]
    assert any(e is not None and e.rule == "stuck" for e in rules)


def test_acceleration_is_limited() -> None:
    s = SafetySupervisor()
    s.filter(0.0, (0.0, 0.0), _state(), open_scan(), (0, 0, 0))
    cmd, _ = s.filter(0.1, (0.5, 0.0), _state(), open_scan(), (0, 0, 0))
    assert cmd[0] <= 0.03 + 1e-9
