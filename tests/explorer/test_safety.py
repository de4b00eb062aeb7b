"""The safety supervisor, through the real byte path: a policy that drives at a wall is overridden in time;
and, on synthetic scans, the rules measured with the robot's own polygon (doors, turns in place)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from explorer.safety import SafetyParams, SafetySupervisor, bring_movers_nearer, free_arc_length, free_turn_angle, scan_points_in_robot
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.site import Site
from p3dx_driver.lasers.open_laser import open_laser
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.params import KNOWN_ROBOTS

#: GDAE's stop-and-turn front rule switched on (it is off by default; see explorer.safety).
GDAE = {"front_min_m": 0.62}
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.footprint import Footprint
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
    supervisor = SafetySupervisor(SafetyParams(**GDAE))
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
    s = SafetySupervisor(SafetyParams(**GDAE))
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
    s = SafetySupervisor(SafetyParams(**GDAE, accel_m_s2=100, rot_accel_rad_s2=100))
    cmd, ev = s.filter(0.0, (0.4, 0.0), _state(), corridor_scan(0.45), (0, 0, 0))
    assert ev is None and cmd == (0.4, 0.0)
    cmd, ev = s.filter(0.1, (0.4, 1.0), _state(), corridor_scan(0.45), (0, 0, 0))  # but not turning into a jamb
    assert ev is not None and cmd[0] < 0.4


def test_wall_on_the_arc_stops_and_turns_toward_the_open_side() -> None:
    s = SafetySupervisor(SafetyParams(**GDAE, accel_m_s2=100, rot_accel_rad_s2=100))
    scan = open_scan(front=0.4, left=3.0, right=1.0)
    cmd, ev = s.filter(0.1, (0.5, 0.0), _state(), scan, (0, 0, 0))
    assert ev.rule == "front_obstacle" and cmd[0] == 0.0 and cmd[1] > 0  # left has more room
    cmd, ev = s.filter(0.2, (0.5, -0.05), _state(), open_scan(front=0.4, left=1.0, right=3.0), (0, 0, 0))
    assert ev.rule == "front_obstacle" and cmd[1] > 0  # the turn direction is latched until the way is free


def test_the_policy_turning_away_from_a_wall_is_let_through() -> None:
    s = SafetySupervisor(SafetyParams(**GDAE, accel_m_s2=100, rot_accel_rad_s2=100))
    scan = corridor_scan(2.0, end=0.6)
    cmd, ev = s.filter(0.0, (0.2, 1.0), _state(), scan, (0, 0, 0))  # a tight left arc that clears the wall
    assert ev is None and cmd == (0.2, 1.0)
    cmd, ev = s.filter(0.1, (0.5, 0.0), _state(), scan, (0, 0, 0))  # straight on: stop and turn
    assert ev.rule == "front_obstacle"


def test_braking_envelope_stops_short_of_the_wall() -> None:
    p = SafetyParams(**GDAE, accel_m_s2=100, rot_accel_rad_s2=100)
    s = SafetySupervisor(p)
    cmd, ev = s.filter(0.0, (0.5, 0.0), _state(), corridor_scan(3.0, end=0.8), (0, 0, 0))
    assert ev.rule == "braking_envelope"
    v = cmd[0]
    free = 0.8 - p.footprint.front - p.clearance_m
    assert 0 < v < 0.5
    assert v * p.latency_s + v * v / (2 * p.brake_m_s2) <= free - p.stop_margin_m + 1e-6


def test_a_mover_ahead_is_braked_for_earlier_than_a_wall() -> None:
    """The same wall 1.2 m ahead: as a wall the robot may go faster than when its returns are flagged
    as movers (space the map had long seen free: a person who may walk on toward the robot), where the
    cap is what stops ``mover_margin_m`` shorter."""
    p = SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100)
    scan = corridor_scan(3.0, end=1.2)
    pts = scan_points_in_robot(scan, (0.0, 0.0, 0.0))
    ahead = pts[:, 0] > 1.0
    wall, _ = SafetySupervisor(p).filter(0.0, (0.5, 0.0), _state(), scan, (0, 0, 0))
    mover, ev = SafetySupervisor(p).filter(0.0, (0.5, 0.0), _state(), scan, (0, 0, 0), movers=ahead)
    assert ev.rule == "braking_envelope"
    free = 1.2 - p.mover_margin_m - p.footprint.front - p.clearance_m
    assert 0 < mover[0] < wall[0]
    assert mover[0] * p.latency_s + mover[0] ** 2 / (2 * p.brake_m_s2) <= free - p.stop_margin_m + 1e-6


def test_movers_are_brought_nearer_but_never_into_the_body_reach() -> None:
    pts = np.array([[2.0, 0.0], [0.0, -0.6], [0.3, 0.0], [3.0, 4.0]])
    out = bring_movers_nearer(pts, np.array([True, True, True, False]), 0.5, 0.4)
    assert np.allclose(out[0], [1.5, 0.0])
    assert np.allclose(out[1], [0.0, -0.401])  # stops just outside the reach
    assert np.allclose(out[2], [0.3, 0.0])  # already inside: never moved, nearer or farther
    assert np.allclose(out[3], [3.0, 4.0])


def test_contact_backs_off_then_turns() -> None:
    s = SafetySupervisor(SafetyParams(**GDAE, accel_m_s2=100, rot_accel_rad_s2=100))
    cmd, ev = s.filter(0.0, (0.5, 0.0), _state(left_stall=True, right_stall=True), open_scan(), (0, 0, 0))
    assert ev.rule == "contact" and cmd[0] < 0
    cmd, ev = s.filter(1.05, (0.5, 0.0), _state(), open_scan(), (0, 0, 0))
    assert ev.rule == "contact_turn" and cmd[0] == 0.0 and cmd[1] != 0.0


def test_stuck_robot_escapes() -> None:
    s = SafetySupervisor(SafetyParams(**GDAE, accel_m_s2=100, rot_accel_rad_s2=100))
    rules = [s.filter(k * 0.1, (0.0, 0.0), _state(), open_scan(), (0.01 * (k % 2), 0.0, 0.0))[1] for k in range(400)]
    assert any(e is not None and e.rule == "stuck" for e in rules)


@pytest.mark.parametrize("scan, escape", [(open_scan(), "drive"), (open_scan(front=0.55), "turn"),
                                          (corridor_scan(0.3, end=0.55), "drive")])
def test_a_stuck_robot_drives_out_only_where_the_drive_is_free(scan: Scan, escape: str) -> None:
    """With the default parameters (GDAE's front rule off), a robot that has stood 40 s while the policy
    chattered left and right escapes straight ahead in the open, and turns in place facing a wall: a drive
    at it would be stopped by the envelope within centimetres. Wedged in a dead end too tight to turn in,
    it drives all the same, for the envelope to let it go as far as is free."""
    s = SafetySupervisor(SafetyParams(accel_m_s2=100, rot_accel_rad_s2=100))
    events = [s.filter(k * 0.1, (0.0, 0.15 if k % 2 else -0.15), _state(), scan, (0, 0, 0))[1]
              for k in range(400)]
    stuck = [e for e in events if e is not None and e.rule == "stuck"]
    assert stuck
    v, w = stuck[0].command
    assert (v > 0 and w == 0.0) if escape == "drive" else (v == 0.0 and w != 0.0)


def test_acceleration_is_limited() -> None:
    s = SafetySupervisor(SafetyParams(**GDAE))
    s.filter(0.0, (0.0, 0.0), _state(), open_scan(), (0, 0, 0))
    cmd, _ = s.filter(0.1, (0.5, 0.0), _state(), open_scan(), (0, 0, 0))
    assert cmd[0] <= 0.03 + 1e-9


def test_slowing_down_is_never_ramped() -> None:
    """A host-side deceleration ramp kept a robot rolling at 0.3 m/s into a wall after the policy had
    asked to stop; the firmware ramps the stop itself."""
    s = SafetySupervisor(SafetyParams(**GDAE))
    for k in range(30):  # up to full speed in open space
        cmd, _ = s.filter(0.1 * k, (0.5, 0.0), _state(v=min(0.5, 0.03 * k)), open_scan(), (0.05 * k, 0, 0))
    assert cmd[0] == 0.5
    cmd, _ = s.filter(3.0, (0.0, -1.0), _state(v=0.5), open_scan(), (1.5, 0, 0))
    assert cmd[0] == 0.0


def _stop_distance(p: SafetyParams, v: float) -> float:
    return v * p.latency_s + v * v / (2 * p.brake_m_s2)


@pytest.mark.parametrize("sip_w", [0.0, 0.5, -1.0])
def test_a_robot_still_rolling_is_judged_at_its_real_speed_and_turn_rate(sip_w: float) -> None:
    """The policy asks for 0.45 m/s, but the SIP says the robot still moves at 0.5 m/s toward a wall 0.8 m
    off: the command is changed, and the speed sent can stop short of the wall both on the arc commanded
    and on the arc the robot is on now (its turn rate lags the command); where the robot rolls too fast
    for every arc tried, it is a hard stop (the firmware's ESTOP)."""
    p = SafetyParams(**GDAE, accel_m_s2=100, rot_accel_rad_s2=100, clearance_m=0.05)
    scan = corridor_scan(3.0, end=0.8)
    cmd, ev = SafetySupervisor(p).filter(0.0, (0.45, 0.0), _state(v=0.5, w=sip_w), scan, (0, 0, 0))
    assert ev is not None and cmd != (0.45, 0.0)
    pts = scan_points_in_robot(scan, (0.0, 0.0, 0.0))

    def free(*ws: float) -> float:
        return min(free_arc_length(pts, 0.5, w, p.footprint, p.clearance_m, p.arc_horizon_m, p.arc_step_m,
                                   p.arc_max_turn_rad) for w in ws)

    if ev.rule == "hard_stop":
        assert cmd == (0.0, 0.0)
        assert all(_stop_distance(p, 0.5 - p.steer_tolerance_m_s) > free(w, sip_w) - p.stop_margin_m
                   for w in (0.0, 0.5, -0.5, 1.0, -1.0))
    else:
        assert ev.rule == "braking_envelope"
        assert _stop_distance(p, cmd[0]) <= free(cmd[1], sip_w) - p.stop_margin_m + 1e-9


def test_driving_along_a_wall_already_close_is_allowed() -> None:
    """A wall 0.24 m from the centre, 0.0275 m from the body's right side (inside the 0.05 m band): going on
    beside it is fine, veering into it is not."""
    a = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    with np.errstate(divide="ignore"):
        r = np.where(np.sin(a) < -1e-9, 0.24 / np.abs(np.sin(a)), np.inf)  # a wall on the right only
    scan = Scan(0.0, a, np.where(r < 12.0, r, np.inf), 0.15, 12.0)
    s = SafetySupervisor(SafetyParams(**GDAE, accel_m_s2=100, rot_accel_rad_s2=100))
    cmd, ev = s.filter(0.0, (0.3, 0.0), _state(v=0.3), scan, (0, 0, 0))
    assert ev is None and cmd == (0.3, 0.0)
    cmd, ev = s.filter(0.1, (0.3, -0.5), _state(v=0.3), scan, (0, 0, 0))
    assert ev is not None and cmd[0] < 0.3


def test_contact_while_rolling_forward_never_pushes_on() -> None:
    s = SafetySupervisor(SafetyParams(**GDAE))
    for k in range(3):
        s.filter(0.1 * k, (0.5, 0.0), _state(v=0.03 * k), open_scan(), (0, 0, 0))
    cmd, ev = s.filter(0.3, (0.5, 0.0), _state(v=0.06, front_bumpers=1), open_scan(), (0, 0, 0))
    assert ev.rule == "contact" and cmd[0] <= 0.0


def test_rear_bump_moves_forward_not_back() -> None:
    s = SafetySupervisor(SafetyParams(**GDAE, accel_m_s2=100, rot_accel_rad_s2=100))
    cmd, ev = s.filter(0.0, (0.0, 0.0), _state(rear_bumpers=1), open_scan(), (0, 0, 0))
    assert ev.rule == "contact" and cmd[0] > 0


def test_reversing_toward_a_wall_is_braked_too() -> None:
    """Backing up is judged on the mirrored scan: a wall 0.4 m behind caps the reverse speed."""
    s = SafetySupervisor(SafetyParams(**GDAE, accel_m_s2=100, rot_accel_rad_s2=100))
    a = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    with np.errstate(divide="ignore"):
        r = np.where(np.cos(a) < -1e-9, 0.4 / np.abs(np.cos(a)), np.inf)
    scan = Scan(0.0, a, np.where(r < 12.0, r, np.inf), 0.15, 12.0)
    cmd, ev = s.filter(0.0, (-0.3, 0.0), _state(), scan, (0, 0, 0))
    assert ev is not None and -0.3 < cmd[0] <= 0.0


# ---------------------------------------------------------------------- the body polygon
P3DX = KNOWN_ROBOTS["p3dx-sh"].footprint
FAST = dict(GDAE, accel_m_s2=100, rot_accel_rad_s2=100)  # no ramps: each test sees the rule's own command


def segment_scan(segments, beams: int = 720) -> Scan:
    """A full-circle laser at the robot's centre, ray-cast against wall segments ((x0, y0), (x1, y1))."""
    a = np.linspace(-math.pi, math.pi, beams, endpoint=False)
    dx, dy = np.cos(a), np.sin(a)
    r = np.full(a.shape, np.inf)
    for (x0, y0), (x1, y1) in segments:
        ex, ey = x1 - x0, y1 - y0
        den = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (x0 * ey - y0 * ex) / den
            u = (x0 * dy - y0 * dx) / den
        hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        r = np.where(hit, np.minimum(r, t), r)
    return Scan(0.0, a, np.where(r < 12.0, r, np.inf), 0.15, 12.0)


def wall_behind_scan(gap: float) -> Scan:
    """A wall across the robot's back, ``gap`` behind its rear face."""
    x = -(P3DX.rear + gap)
    return segment_scan([((x, -3.0), (x, 3.0))])


def disc(radius: float) -> Footprint:
    """A 64-gon round the turning centre, outside a circle of ``radius``: ARIA's old disc model."""
    a = np.linspace(0.0, 2 * math.pi, 64, endpoint=False)
    return Footprint(radius / math.cos(math.pi / 64) * np.stack([np.cos(a), np.sin(a)], axis=-1))


def brute_free_arc(points, v, w, fp, clearance, horizon, step, max_turn) -> float:
    """free_arc_length the slow way: every sample pose, every point, Footprint.signed_distance."""
    band = min(clearance, float(fp.signed_distance(points).min()) - 1e-3) if len(points) else clearance
    k = w / v
    length = horizon if abs(k) < 1e-9 else min(horizon, max_turn / abs(k))
    for j in range(1, int(length / step + 1e-9) + 1):
        s = j * step
        th = k * s
        x, y = (s, 0.0) if abs(k) < 1e-9 else (math.sin(th) / k, (1 - math.cos(th)) / k)
        if (fp.signed_distance(fp.body_points(np.array([x, y, th]), points)) < band).any():
            return (j - 1) * step
    return horizon


def test_the_swept_polygon_matches_a_brute_force_sweep() -> None:
    rng = np.random.default_rng(3)
    for _ in range(40):
        points = rng.uniform(-1.5, 1.5, size=(int(rng.integers(20, 60)), 2))
        points = points[P3DX.signed_distance(points) > 0.005]  # none inside the body; some inside the band
        band = min(0.05, float(P3DX.signed_distance(points).min()) - 1e-3)
        v, w = float(rng.uniform(0.05, 0.5)), float(rng.choice([0.0, rng.uniform(-1.0, 1.0)]))
        fast = free_arc_length(points, v, w, P3DX, 0.05, 1.5, 0.02)
        assert math.isclose(fast, brute_free_arc(points, v, w, P3DX, 0.05, 1.5, 0.02, math.pi / 2)), (v, w)
        for direction in (1.0, -1.0):  # and turning in place
            n = math.ceil(0.75 * P3DX.circumradius / 0.02)
            hits = [j for j in range(1, n + 1) if (P3DX.signed_distance(
                P3DX.body_points(np.array([0.0, 0.0, direction * 0.75 * j / n]), points)) < band).any()]
            brute = 0.75 * (hits[0] - 1) / n if hits else 0.75
            assert math.isclose(free_turn_angle(points, direction, P3DX, 0.05, 0.75, 0.02), brute)


def test_default_params_use_the_p3dx_polygon() -> None:
    p = SafetyParams(**GDAE)
    assert np.array_equal(p.footprint.vertices, P3DX.vertices)
    assert p.clearance_m < (0.65 / 2 - p.footprint.half_width)  # a 0.65 m door leaves room beside the band
    assert not hasattr(p, "robot_radius_m")


def test_a_065_m_door_is_passed_at_speed() -> None:
    """A 0.65 m gap in a 0.1 m thick wall, centred on the robot: the jambs pass 0.1125 m beside the body's
    sides, outside the clearance band, so neither the front rule nor the envelope touches the command,
    from well before the door to half through it."""
    p = SafetyParams(**FAST)
    half_gap = 0.325
    for d in (1.5, 1.0, 0.7, 0.5, 0.3, 0.1, 0.0, -0.1, -0.25):  # the wall's near face, ahead of the centre
        jambs = [((d, half_gap), (d + 0.1, half_gap)), ((d, -half_gap), (d + 0.1, -half_gap)),
                 ((d, half_gap), (d, 3.0)), ((d, -half_gap), (d, -3.0)),
                 ((d + 0.1, half_gap), (d + 0.1, 3.0)), ((d + 0.1, -half_gap), (d + 0.1, -3.0))]
        s = SafetySupervisor(p)
        cmd, ev = s.filter(0.0, (0.5, 0.0), _state(v=0.5), segment_scan(jambs), (0, 0, 0))
        assert ev is None and cmd == (0.5, 0.0), d
    # The same wall with a door the body fits but its band does not (0.0175 m beside each side) is stopped for.
    tight = [((0.5, 0.23), (0.5, 3.0)), ((0.5, -0.23), (0.5, -3.0))]
    cmd, ev = SafetySupervisor(p).filter(0.0, (0.5, 0.0), _state(), segment_scan(tight), (0, 0, 0))
    assert ev is not None and ev.rule == "front_obstacle"


def test_a_wall_ahead_triggers_front_obstacle_at_the_same_range_as_before() -> None:
    """GDAE's 0.62 m from the centre along the arc: the disc rule fired while (wall - radius - clearance)
    + radius < 0.62, i.e. for a wall nearer than 0.67 m; the polygon rule adds the body's front instead
    of the radius to the same free travel, so it fires at the same range."""
    p = SafetyParams(**FAST)
    limit = p.front_min_m + p.clearance_m
    for end, fires in ((limit - 0.03, True), (limit - 0.01, True), (limit + 0.02, False), (limit + 0.1, False)):
        cmd, ev = SafetySupervisor(p).filter(0.0, (0.5, 0.0), _state(), corridor_scan(3.0, end=end), (0, 0, 0))
        assert (ev is not None and ev.rule == "front_obstacle") == fires, end


def test_turning_in_place_with_a_rear_corner_near_a_wall_is_refused() -> None:
    """The rear corners are 0.368 m from the turning centre: with the wall 0.05 m behind the rear face
    (0.351 m from the centre) either turn would swing a corner into it. The old 0.25 m disc (0.30 m with
    the band) would have turned. The open way ahead is taken instead, slowly."""
    p = SafetyParams(**FAST)
    scan = wall_behind_scan(0.05)
    points = scan_points_in_robot(scan, (0.0, 0.0, 0.0))
    angle = 1.0 * p.turn_window_s
    assert free_turn_angle(points, 1.0, disc(0.25), p.clearance_m, angle, p.arc_step_m) == angle
    for w in (1.0, -1.0):
        assert free_turn_angle(points, w, P3DX, p.clearance_m, angle, p.arc_step_m) < 0.2
        s = SafetySupervisor(p)
        cmd, ev = s.filter(0.0, (0.0, w), _state(), scan, (0, 0, 0))
        assert ev is not None and ev.rule == "turn_blocked" and ev.policy_action == (0.0, w)
        assert cmd == (p.creep_m_s, 0.0)
    # Shut in ahead too (0.07 m before the front face): no creep either way is free, so it stops.
    back, front = -(P3DX.rear + 0.05), P3DX.front + 0.07
    box = [((back, -3.0), (back, 3.0)), ((front, -3.0), (front, 3.0))]
    cmd, ev = SafetySupervisor(p).filter(0.0, (0.0, 1.0), _state(), segment_scan(box), (0, 0, 0))
    assert ev.rule == "turn_blocked" and cmd == (0.0, 0.0)
    # A wall 0.2 m behind the rear face is clear of the corners: the turn goes through.
    cmd, ev = SafetySupervisor(p).filter(0.0, (0.0, 1.0), _state(), wall_behind_scan(0.2), (0, 0, 0))
    assert ev is None and cmd == (0.0, 1.0)


def test_a_turn_in_place_already_spinning_into_a_wall_is_cut() -> None:
    """Whatever the ramp lets out: the robot spins at -1 rad/s (SIP) toward a wall stub by its rear-left
    corner; the turn as sent is swept at that rate and never sent on the blocked way (the firmware's own
    deceleration brakes the spin first)."""
    stub = [((-0.30, P3DX.half_width + 0.05), (-0.20, P3DX.half_width + 0.05))]
    s = SafetySupervisor(SafetyParams(**GDAE))  # default ramps: the command cannot reverse at once
    s.filter(0.0, (0.0, -1.0), _state(), corridor_scan(3.0), (0, 0, 0))  # open: the turn ramps up
    cmd, ev = s.filter(0.1, (0.0, -1.0), _state(w=-1.0), segment_scan(stub), (0, 0, 0))
    assert ev.rule == "turn_blocked" and cmd[1] >= 0.0
    cmd, ev = s.filter(0.2, (0.0, -1.0), _state(w=0.0), segment_scan(stub), (0, 0, 0))
    assert ev.rule == "turn_blocked" and cmd[1] >= 0.0 and cmd != (0.0, 0.0)  # it makes way, not the blocked turn


def test_a_blocked_turn_makes_room_by_creeping_first() -> None:
    """A wall stub 0.05 m left of the body's rear half: turning right (clockwise) swings the rear-left
    corner into it, turning left swings it away. Asked for the right turn, the supervisor creeps ahead
    (the room a turn needs), rather than turning the other way: the policy would ask for the right turn
    again as soon as the left one freed it, and the two took turns for minutes (measured: a
    hospital_section start). Asked for the left turn, it lets it through."""
    p = SafetyParams(**FAST)
    stub = [((-0.30, P3DX.half_width + 0.05), (-0.20, P3DX.half_width + 0.05))]
    scan = segment_scan(stub)
    cmd, ev = SafetySupervisor(p).filter(0.0, (0.0, -0.8), _state(), scan, (0, 0, 0))
    assert ev.rule == "turn_blocked" and cmd == (p.creep_m_s, 0.0)
    cmd, ev = SafetySupervisor(p).filter(0.0, (0.0, 0.8), _state(), scan, (0, 0, 0))
    assert ev is None and cmd == (0.0, 0.8)
    # The supervisor's own stop-and-turn is swept too: with a wall ahead its turn to the right is
    # replaced by a creep back, never the blocked turn.
    s = SafetySupervisor(p)
    scan = segment_scan(stub + [((0.5, -3.0), (0.5, 3.0))])  # and a wall ahead
    cmd, ev = s.filter(0.0, (0.5, -0.5), _state(), scan, (0, 0, 0))  # front_obstacle would turn right
    assert ev.rule == "turn_blocked" and cmd == (-p.creep_m_s, 0.0)


def test_the_contact_turn_is_swept() -> None:
    """After a front bump the supervisor backs off and turns toward the open side; a stub by the rear
    corner on that side blocks that turn, and what is sent instead never turns into it."""
    p = SafetyParams(**FAST)
    stub = [((-0.30, -P3DX.half_width - 0.05), (-0.20, -P3DX.half_width - 0.05))]  # right-rear
    scan = segment_scan(stub)
    s = SafetySupervisor(p)
    cmd, ev = s.filter(0.0, (0.5, 0.0), _state(front_bumpers=1), scan, (0, 0, 0))
    assert ev.rule == "contact" and cmd[0] < 0
    cmd, ev = s.filter(1.05, (0.5, 0.0), _state(), scan, (0, 0, 0))
    assert ev.rule == "turn_blocked" and cmd[1] <= 0.0 and cmd != (0.0, 0.0)  # left would hit the stub


def test_a_blind_spot_is_not_avoided() -> None:
    """A 270 deg scanner sees nothing in the 90 deg behind the robot: a wall there is not known, and a
    turn in place is let through (the bumpers are the last line)."""
    full = wall_behind_scan(0.05)
    blind = Scan(0.0, full.angles, np.where(np.abs(full.angles) > 0.75 * math.pi, np.inf, full.ranges), 0.15, 12.0)
    cmd, ev = SafetySupervisor(SafetyParams(**FAST)).filter(0.0, (0.0, 1.0), _state(), blind, (0, 0, 0))
    assert ev is None and cmd == (0.0, 1.0)


def test_by_default_a_wall_ahead_is_braked_for_without_stop_and_turn() -> None:
    """The default supervisor leaves steering to the policy: a wall 0.6 m ahead brings no front_obstacle
    override, but the braking envelope still caps the speed so the robot can stop short of it."""
    s = SafetySupervisor()
    scan = corridor_scan(3.0, end=0.6)
    cmd, ev = s.filter(0.0, (0.5, 0.0), _state(v=0.2), scan, (0, 0, 0))
    assert ev is not None and ev.rule == "braking_envelope"
    assert cmd[0] < 0.5


@pytest.mark.parametrize("end, rule", [(0.6, "hard_stop"), (0.85, "braking_envelope"), (3.0, None)])
def test_a_robot_rolling_too_fast_to_stop_at_the_ramp_is_hard_stopped(end: float, rule: str | None) -> None:
    """At 0.5 m/s the SETA ramp needs 0.6 m to stop. A corridor's end wall 0.6 m ahead of the centre
    (0.36 m of room) leaves no arc to brake on: a hard stop, which the mission sends as ESTOP. At 0.85 m
    the envelope brakes on the arc; at 3 m nothing is changed."""
    s = SafetySupervisor()
    cmd, ev = s.filter(0.0, (0.5, 0.0), _state(v=0.5), corridor_scan(3.0, end=end), (0, 0, 0))
    assert (ev.rule if ev is not None else None) == rule
    if rule == "hard_stop":
        assert cmd == (0.0, 0.0)
    elif rule == "braking_envelope":
        assert 0.0 < cmd[0] < 0.5


def jamb_scan() -> Scan:
    """The robot nosed into a door jamb: a wall 0.055 m ahead of its front face on the right half only,
    open to the left. Forward is braked to zero and a left turn swings the front-right corner into the
    jamb within a few degrees; straight back is free."""
    x = P3DX.front + 0.055
    return segment_scan([((x, -0.09), (x, -3.0))])


def test_a_robot_wedged_against_a_jamb_backs_off() -> None:
    """The policy asks again and again for forward-left; the robot, held by the envelope and the turn
    guard, does not move. After ``wedge_s`` the supervisor backs it straight off, then hands back."""
    p = SafetyParams(**FAST)
    s = SafetySupervisor(p)
    scan = jamb_scan()
    commands = []
    for k in range(int((p.wedge_s + 1.0) / 0.1)):
        cmd, ev = s.filter(k * 0.1, (0.25, 1.0), _state(), scan, (0.0, 0.0, 0.0))
        commands.append((k * 0.1, cmd, ev.rule if ev else ""))
    assert all(c[0] <= 0.0 for _, c, _ in commands)  # never into the jamb
    wedged = [(t, c) for t, c, rule in commands if rule == "wedged"]
    assert wedged and wedged[0][0] >= p.wedge_s - 1e-9
    assert wedged[0][1] == (-p.creep_m_s, 0.0)
    # Moving clears the clock: a robot that makes way is never called wedged.
    s = SafetySupervisor(p)
    rules = [s.filter(k * 0.1, (0.25, 1.0), _state(), scan, (0.01 * k, 0.0, 0.0))[1] for k in range(60)]
    assert not any(e is not None and e.rule == "wedged" for e in rules)


def test_a_blocked_turn_is_slowed_to_what_stops_in_the_free_angle() -> None:
    """A wall stub behind the rear-left corner, which a counter-clockwise turn swings back into it after
    about 0.38 rad: a full-rate turn would not stop in time, a slower one does, and the guard sends the
    slower one rather than refusing the turn."""
    p = SafetyParams(**FAST)
    stub = [((-0.39, 0.0), (-0.39, 0.30))]
    points = scan_points_in_robot(segment_scan(stub), (0.0, 0.0, 0.0))
    free = free_turn_angle(points, 1.0, P3DX, p.clearance_m, math.pi, p.arc_step_m)
    assert 0.17 < free < 0.75  # blocked at 1 rad/s (0.75 rad to turn and stop), free for a slower turn
    cmd, ev = SafetySupervisor(p).filter(0.0, (0.0, 1.0), _state(), segment_scan(stub), (0, 0, 0))
    assert ev.rule == "turn_blocked" and cmd[0] == 0.0 and p.min_turn_rad_s <= cmd[1] < 1.0
    rate = cmd[1]
    assert rate * p.turn_window_s + rate * rate / (2 * p.rot_accel_rad_s2) <= free + 1e-9


def test_a_reversal_asked_while_still_rolling_ahead_is_judged_on_the_arc_ahead() -> None:
    """The robot rolls straight ahead at 0.25 m/s with a jamb ahead on its left; the policy asks to back off
    turning right. The firmware brakes it through some 0.18 m ahead first, so that roll is what the
    envelope judges (measured: judged on the free room behind alone, the reverse creep let the nose
    coast into a door jamb in a generalisation building). The turn is steered onto an arc ahead that
    stays free longer, the reverse speed is left to brake."""
    p = SafetyParams(**FAST)
    scan = segment_scan([((0.45, 0.05), (0.45, 1.0))])
    pts = scan_points_in_robot(scan, (0.0, 0.0, 0.0))
    cmd, ev = SafetySupervisor(p).filter(0.0, (-0.1, -0.5), _state(v=0.25), scan, (0, 0, 0))

    def free_ahead(w: float) -> float:
        return free_arc_length(pts, 0.25, w, p.footprint, p.clearance_m, p.arc_horizon_m, p.arc_step_m,
                               p.arc_max_turn_rad)

    assert _stop_distance(p, 0.25) > free_ahead(-0.5) - p.stop_margin_m  # the asked turn rolls into the jamb
    assert ev is not None and ev.rule == "braking_envelope"
    assert cmd[0] == -0.1 and free_ahead(cmd[1]) > free_ahead(-0.5)


def _post_scan(angle: float, rng: float) -> Scan:
    """One return, at the beam nearest ``angle``, ``rng`` off; nothing else in sight."""
    a = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    r = np.full(a.shape, np.inf)
    r[int(np.argmin(np.abs(np.remainder(a - angle + math.pi, 2 * math.pi) - math.pi)))] = rng
    return Scan(0.0, a, r, 0.15, 12.0)


def test_braking_with_a_turn_asked_holds_the_judged_arc() -> None:
    """Rolling at 0.4 m/s, the policy asks (0.02, -0.98). The firmware brakes the speed and holds the turn,
    so the path spirals in off the arc of (0.4, -0.98), toward a turn in place. Of posts to the right that
    the arc clears for a metre, those the spiral meets get the turn rate scaled with the speed the robot
    will have next cycle (the arc's curvature held), and those it clears get the command as asked."""
    p = SafetyParams()
    state = _state(v=0.4, w=-0.98)
    asked = (0.02, -0.98)
    scaled = -0.98 * (0.4 - p.brake_m_s2 * 0.1) / 0.4
    outcomes = {"held the arc": 0, "as asked": 0}
    for angle in np.linspace(-1.6, 0.2, 19):
        for rng in np.linspace(0.3, 1.2, 19):
            scan = _post_scan(float(angle), float(rng))
            pts = scan_points_in_robot(scan, (0.0, 0.0, 0.0))
            if free_arc_length(pts, 0.4, -0.98, p.footprint, p.clearance_m, p.arc_horizon_m, p.arc_step_m,
                               p.arc_max_turn_rad) < 1.0:
                continue  # the arc itself meets it: the envelope's business
            cmd, event = SafetySupervisor(p).filter(0.0, asked, state, scan, (0, 0, 0))
            if event is not None and event.rule == "turn_blocked":
                continue  # a turn on the spot from here meets it: the turn guard's business
            assert cmd == asked or cmd == (asked[0], pytest.approx(scaled)), (angle, rng, cmd)
            outcomes["held the arc" if cmd != asked else "as asked"] += 1
    assert outcomes["held the arc"] >= 3 and outcomes["as asked"] >= 3, outcomes


def passage_world() -> World:
    """5 x 5 m: a long wall at x 1.50-1.65 m and a block at x 2.35-2.90, y 3.0-3.4 m beside it, which
    leave a 0.7 m passage 0.4 m deep (the shape of the building_7000027 wedge)."""
    grid = np.full((100, 100), FREE, dtype=np.int8)
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    grid[:, 30:33] = OCCUPIED
    grid[60:68, 47:58] = OCCUPIED
    return World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)))


def _drive_a_dithering_policy(start: tuple[float, float, float], params: SafetyParams) -> tuple[float, int, set]:
    """30 s of a policy that asks forward-left until the heading reaches 115 deg, then turns right in
    place until it is below 97 deg, and again (what the ONNX policy did in the passage's mouth), through
    the lockstep byte path. Returns the farthest true y reached, the collisions and the rules fired."""
    site = Site(passage_world(), EmulatorConfig(start_pose=start))
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    laser = open_laser("rplidar:lockstep://", clock=clock, range_source=site.laser_source(12.0))
    laser.start()
    supervisor = SafetySupervisor(params)
    robot.enable_motors(True)
    scan, left, farthest, rules = None, True, start[1], set()
    for _ in range(300):
        state = robot.read_state()
        scan = laser.poll() or scan
        heading = math.degrees(site.robot.true_pose[2])
        left = heading < 115.0 if left else heading <= 97.0
        action = (0.5, 0.92) if left else (0.0, -1.0)
        command, event = supervisor.filter(state.stamp, action, state, scan, (state.x, state.y, state.yaw))
        if event is not None:
            rules.add(event.rule)
        robot.drive(*command)
        farthest = max(farthest, site.robot.true_pose[1])
    laser.close()
    robot.close()
    return farthest, site.robot.collisions, rules


@pytest.mark.parametrize("start", [(2.02, 2.8, math.radians(106)), (2.05, 2.85, math.radians(110))])
def test_a_policy_swinging_in_a_passage_mouth_is_taken_through_on_the_nearest_free_arc(start) -> None:
    """The policy's forward-left arc is refused (the envelope turns it in place instead) and its turn back
    right is swung back again, so the heading swings between 97 and 115 deg and the robot stays in the
    mouth, though at 90 deg the way through is free. After ``held_s`` the supervisor drives the free arc
    nearest the policy's: through, without a contact. With the rule off it stays in the mouth."""
    farthest, collisions, rules = _drive_a_dithering_policy(start, SafetyParams())
    assert "held_back" in rules and collisions == 0
    assert farthest > 3.5  # the centre past the block's far side (3.4 m)
    stays, _, _ = _drive_a_dithering_policy(start, SafetyParams(held_s=math.inf))
    assert stays < 3.4
