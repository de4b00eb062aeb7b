"""The safety supervisor, through the real byte path: a policy that drives at a wall is overridden in time."""

from __future__ import annotations

import math

import numpy as np

from explorer.safety import SafetyParams, SafetySupervisor, free_arc_length, scan_points_in_robot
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


def corridor_scan(half_width: float, end: float = math.inf) -> Scan:
    """A laser at the robot's centre between two walls ``half_width`` to each side, and a wall ``end`` ahead."""
    a = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    with np.errstate(divide="ignore"):
        side = np.where(np.abs(np.sin(a)) > 1e-9, half_width / np.abs(np.sin(a)), np.inf)
        ahead = np.where(np.cos(a) > 1e-9, end / np.cos(a), np.inf)
    r = np.minimum(side, ahead)
    return Scan(0.0, a, np.where(r < 12.0, r, np.inf), 0.15, 12.0)


def test_a_door_the_robot_fits_through_is_not_refused() -> None:
    """GDAE's raw 0.62 m rule would stop here (the jambs are 0.45 m off); the swept arc is clear."""
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100))
    cmd, ev = s.filter(0.0, (0.4, 0.0), _state(), corridor_scan(0.45), (0, 0, 0))
    assert ev is None and cmd == (0.4, 0.0)
    cmd, ev = s.filter(0.1, (0.4, 1.0), _state(), corridor_scan(0.45), (0, 0, 0))  # but not turning into a jamb
    assert ev is not None and cmd[0] < 0.4


def test_wall_on_the_arc_stops_and_turns_toward_the_open_side() -> None:
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100))
    scan = open_scan(front=0.4, left=3.0, right=1.0)
    cmd, ev = s.filter(0.1, (0.5, 0.0), _state(), scan, (0, 0, 0))
    assert ev.rule == "front_obstacle" and cmd[0] == 0.0 and cmd[1] > 0  # left has more room
    cmd, ev = s.filter(0.2, (0.5, -0.05), _state(), open_scan(front=0.4, left=1.0, right=3.0), (0, 0, 0))
    assert ev.rule == "front_obstacle" and cmd[1] > 0  # the turn direction is latched until the way is free


def test_the_policy_turning_away_from_a_wall_is_let_through() -> None:
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100))
    scan = corridor_scan(2.0, end=0.6)
    cmd, ev = s.filter(0.0, (0.2, 1.0), _state(), scan, (0, 0, 0))  # a tight left arc that clears the wall
    assert ev is None and cmd == (0.2, 1.0)
    cmd, ev = s.filter(0.1, (0.5, 0.0), _state(), scan, (0, 0, 0))  # straight on: stop and turn
    assert ev.rule == "front_obstacle"


def test_braking_envelope_stops_short_of_the_wall() -> None:
    p = SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100)
    s = SafetySupervisor(p)
    cmd, ev = s.filter(0.0, (0.5, 0.0), _state(), corridor_scan(3.0, end=0.9), (0, 0, 0))
    assert ev.rule == "braking_envelope"
    v = cmd[0]
    free = 0.9 - p.robot_radius_m - p.clearance_m
    assert 0 < v < 0.5
    assert v * p.latency_s + v * v / (2 * p.brake_m_s2) <= free - p.stop_margin_m + 1e-6


def test_contact_backs_off_then_turns() -> None:
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100))
    cmd, ev = s.filter(0.0, (0.5, 0.0), _state(left_stall=True, right_stall=True), open_scan(), (0, 0, 0))
    assert ev.rule == "contact" and cmd[0] < 0
    cmd, ev = s.filter(1.05, (0.5, 0.0), _state(), open_scan(), (0, 0, 0))
    assert ev.rule == "contact_turn" and cmd[0] == 0.0 and cmd[1] != 0.0


def test_stuck_robot_escapes() -> None:
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100))
    rules = [s.filter(k * 0.1, (0.0, 0.0), _state(), open_scan(), (0.01 * (k % 2), 0.0, 0.0))[1] for k in range(400)]
    assert any(e is not None and e.rule == "stuck" for e in rules)


def test_acceleration_is_limited() -> None:
    s = SafetySupervisor()
    s.filter(0.0, (0.0, 0.0), _state(), open_scan(), (0, 0, 0))
    cmd, _ = s.filter(0.1, (0.5, 0.0), _state(), open_scan(), (0, 0, 0))
    assert cmd[0] <= 0.03 + 1e-9


def test_slowing_down_is_never_ramped() -> None:
    """A host-side deceleration ramp kept a robot rolling at 0.3 m/s into a wall after the policy had
    asked to stop; the firmware ramps the stop itself."""
    s = SafetySupervisor()
    for k in range(30):  # up to full speed in open space
        cmd, _ = s.filter(0.1 * k, (0.5, 0.0), _state(v=min(0.5, 0.03 * k)), open_scan(), (0.05 * k, 0, 0))
    assert cmd[0] == 0.5
    cmd, _ = s.filter(3.0, (0.0, -1.0), _state(v=0.5), open_scan(), (1.5, 0, 0))
    assert cmd[0] == 0.0


def test_a_robot_still_rolling_is_judged_at_its_real_speed() -> None:
    """The policy asks for 0.45 m/s, but the SIP says the robot still moves at 0.5 m/s toward a wall 0.8 m
    off, too close to stop on the straight arc: the command is changed so that on the arc it follows, at
    the speed the robot really has, it can still stop short of anything."""
    p = SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100)
    s = SafetySupervisor(p)
    scan = corridor_scan(3.0, end=0.8)
    cmd, ev = s.filter(0.0, (0.45, 0.0), _state(v=0.5), scan, (0, 0, 0))
    assert ev is not None and ev.rule == "braking_envelope" and cmd != (0.45, 0.0)
    free = free_arc_length(scan_points_in_robot(scan, (0.0, 0.0, 0.0)), 0.5, cmd[1],
                           p.robot_radius_m + p.clearance_m, p.arc_horizon_m, p.arc_step_m)
    assert 0.5 * p.latency_s + 0.5**2 / (2 * p.brake_m_s2) <= free - p.stop_margin_m


def test_driving_along_a_wall_already_close_is_allowed() -> None:
    """A wall 0.28 m from the centre (inside the 0.30 m clearance disc): going on beside it is fine,
    veering into it is not."""
    a = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    with np.errstate(divide="ignore"):
        r = np.where(np.sin(a) < -1e-9, 0.28 / np.abs(np.sin(a)), np.inf)  # a wall on the right only
    scan = Scan(0.0, a, np.where(r < 12.0, r, np.inf), 0.15, 12.0)
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100))
    cmd, ev = s.filter(0.0, (0.3, 0.0), _state(v=0.3), scan, (0, 0, 0))
    assert ev is None and cmd == (0.3, 0.0)
    cmd, ev = s.filter(0.1, (0.3, -0.5), _state(v=0.3), scan, (0, 0, 0))
    assert ev is not None and cmd[0] < 0.3


def test_contact_while_rolling_forward_never_pushes_on() -> None:
    s = SafetySupervisor()
    for k in range(3):
        s.filter(0.1 * k, (0.5, 0.0), _state(v=0.03 * k), open_scan(), (0, 0, 0))
    cmd, ev = s.filter(0.3, (0.5, 0.0), _state(v=0.06, front_bumpers=1), open_scan(), (0, 0, 0))
    assert ev.rule == "contact" and cmd[0] <= 0.0


def test_rear_bump_moves_forward_not_back() -> None:
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100))
    cmd, ev = s.filter(0.0, (0.0, 0.0), _state(rear_bumpers=1), open_scan(), (0, 0, 0))
    assert ev.rule == "contact" and cmd[0] > 0


def test_reversing_toward_a_wall_is_braked_too() -> None:
    """Backing up is judged on the mirrored scan: a wall 0.4 m behind caps the reverse speed."""
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100))
    a = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    with np.errstate(divide="ignore"):
        r = np.where(np.cos(a) < -1e-9, 0.4 / np.abs(np.cos(a)), np.inf)
    scan = Scan(0.0, a, np.where(r < 12.0, r, np.inf), 0.15, 12.0)
    cmd, ev = s.filter(0.0, (-0.3, 0.0), _state(), scan, (0, 0, 0))
    assert ev is not None and -0.3 < cmd[0] <= 0.0
