"""``p3dx-replay BAG``: the localiser and the global layer run again on a recorded run, to see why it did
what it did.

The bag's SIPs (``/p3dx/sip``) and scans (``/scan``, with ``/p3dx/scan_beams`` where the beams were
uneven) go back into the very :class:`~explorer.mission.Mission`
that drove the robot, through a recorded robot and a recorded scanner in place of the serial ports: the
same localiser, mapping, node memory, IDLE or nearest frontier, policy and supervisor, cycle by cycle,
each SIP once, each scan at the cycle that took it in (its log time is that cycle's SIP; a bag logged
otherwise, an older one, hands a scan to the first cycle after its sweep ended). The
recorded commands are ignored: what the replayed mission would command goes nowhere. The goals are the
bag's ``/goal_pose`` messages, in order.

It writes a new report, and compares the replayed waypoints (``/explorer/waypoint``) with the recorded
ones, cycle by cycle: the first cycle where they differ by more than :data:`SAME_M` is named. Replaying a
bag twice gives the same decisions, bit for bit (there is no clock but the bag's, no randomness, no
thread).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from p3dx_driver.clock import FakeClock
from p3dx_driver.errors import ConfigError, ConnectionLost
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.protocol.sip import StandardSip
from p3dx_driver.robot import RobotState

#: Waypoints closer than this (m) are the same decision. Not bit for bit: ``sensor_msgs/LaserScan`` keeps
#: ranges and angles as float32, so the replayed scans differ from the live ones in their last digits, and
#: the poses, nodes and paths drift by millimetres to centimetres; a different choice of target moves the
#: waypoint by metres.
SAME_M = 0.3
#: Topics a replay cannot do without.
REQUIRED = ("/p3dx/sip", "/scan")


@dataclass
class Recording:
    """What a bag holds that a replay needs. Messages are keyed by their bag time in integer nanoseconds
    (exact, as the bag has them); stamps are seconds since the first SIP (small, as the live clock's were).

    :ivar sip_ns: the bag time of each of ``states``.
    :ivar scan_at_cycle: per cycle (its SIP's bag time), the header time of the scan it took in, when the
        bag says (the scan's log time is that SIP's), else empty.
    :ivar exact_clock: the stamps are the live clock's own values (the bag's SIPs carry ``clock_s``), so
        every rule that compares times meets the same numbers it met live.
    :ivar waypoints: the recorded waypoint per cycle (its SIP's bag time).
    """

    states: list[RobotState]
    sip_ns: list[int]
    scans: dict[int, Scan]
    goals: list[tuple[float, float]]
    laser_mount: tuple[float, float, float]
    scan_at_cycle: dict[int, int] = field(default_factory=dict)
    waypoints: dict[int, tuple[float, float]] = field(default_factory=dict)
    exact_clock: bool = False


def _yaw(q) -> float:  # type: ignore[no-untyped-def]
    return 2.0 * math.atan2(q.z, q.w)


def read_recording(bag: Path) -> Recording:
    """The run a bag holds. :raises ConfigError: not a bag, or ``/scan`` or ``/p3dx/sip`` missing."""
    from rosbags.highlevel import AnyReader

    from explorer.bag import make_typestore

    if not bag.exists():
        raise ConfigError(f"{bag}: no such bag")
    try:
        reader_cm = AnyReader([bag], default_typestore=make_typestore())
        reader = reader_cm.__enter__()
    except Exception as exc:  # rosbags raises its own types for a directory or file that is not a bag
        raise ConfigError(f"{bag}: not a readable bag ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); "
                          "p3dx-bag-recover repairs one that was not closed") from None
    try:
        topics = {c.topic for c in reader.connections}
        missing = [t for t in REQUIRED if t not in topics]
        if missing:
            raise ConfigError(f"{bag}: no {' or '.join(missing)} in this bag; a replay needs both /p3dx/sip and /scan")
        rec = Recording([], [], {}, [], (0.0, 0.0, 0.0))
        origin: int | None = None
        offset: int | None = None  # bag ns = offset + round(clock s * 1e9), when the SIPs carry the clock
        scan_clock: dict[int, float] = {}
        scan_log: dict[int, int] = {}  # a scan's header time -> its log time
        beams: dict[int, Any] = {}  # a scan's header time -> its exact angles and beam times, where logged
        for conn, t_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/p3dx/sip":
                ns = _ns(msg.header)
                origin = ns if origin is None else origin
                clock = getattr(msg, "clock_s", math.nan)
                if math.isfinite(clock) and offset is None:
                    offset = ns - round(clock * 1e9)
                rec.states.append(_state(msg, clock if math.isfinite(clock) else (ns - origin) / 1e9))
                rec.sip_ns.append(ns)
            elif conn.topic == "/scan":
                rec.scans[_ns(msg.header)] = msg
                scan_log[_ns(msg.header)] = t_ns
            elif conn.topic == "/p3dx/scan_beams":
                beams[_ns(msg.header)] = msg
            elif conn.topic == "/goal_pose":
                rec.goals.append((float(msg.pose.position.x), float(msg.pose.position.y)))
            elif conn.topic == "/tf_static":
                for tf in msg.transforms:
                    if tf.child_frame_id == "laser":
                        tr = tf.transform
                        rec.laser_mount = (float(tr.translation.x), float(tr.translation.y), _yaw(tr.rotation))
            elif conn.topic == "/explorer/cycle_time" and math.isfinite(getattr(msg, "scan_stamp", math.nan)):
                scan_clock[t_ns] = float(msg.scan_stamp)
            elif conn.topic == "/explorer/waypoint":
                rec.waypoints[t_ns] = (float(msg.pose.position.x), float(msg.pose.position.y))
    finally:
        reader_cm.__exit__(None, None, None)
    if not rec.states or not rec.scans:
        raise ConfigError(f"{bag}: /p3dx/sip or /scan holds no message")
    assert origin is not None
    rec.exact_clock = offset is not None
    stamps = {ns: (ns - (offset if offset is not None else origin)) / 1e9 for ns in rec.scans}
    if offset is not None:  # the scan's stamp exactly as it was
        for clock in scan_clock.values():
            ns = offset + round(clock * 1e9)
            if ns in stamps:
                stamps[ns] = clock
    sips = set(rec.sip_ns)
    if scan_log and all(t in sips for t in scan_log.values()):  # logged when taken in: at its cycle's SIP
        rec.scan_at_cycle = {t: ns for ns, t in scan_log.items()}
    rec.scans = {ns: _scan(msg, stamps[ns], beams.get(ns)) for ns, msg in rec.scans.items()}
    if not rec.goals:
        raise ConfigError(f"{bag}: no /goal_pose: the goal the run was given is not in the bag")
    return rec


def _ns(header) -> int:  # type: ignore[no-untyped-def]
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _state(m, stamp: float) -> RobotState:  # type: ignore[no-untyped-def]
    def opt(v: int) -> int | None:
        return None if v < 0 else int(v)

    sonar = tuple(zip((int(i) for i in m.sonar_index), (int(r) for r in m.sonar_range_mm)))
    sip = StandardSip(int(m.x_raw), int(m.y_raw), int(m.th_raw), int(m.left_vel_mm_s), int(m.right_vel_mm_s),
                      int(m.battery_dv), int(m.stall_bumpers), int(m.control), int(m.flags), int(m.compass), sonar,
                      opt(m.grip_state), opt(m.anport), opt(m.analog), opt(m.digin), opt(m.digout), opt(m.battery_x10),
                      opt(m.charge_state), opt(m.rotvel_x10), opt(m.fault_flags), bool(m.moving))
    return RobotState(stamp, float(m.x), float(m.y), float(m.yaw), float(m.v), float(m.w), float(m.left_wheel),
                      float(m.right_wheel), float(m.battery_voltage), bool(m.motors_enabled), bool(m.estop),
                      bool(m.left_stall), bool(m.right_stall), int(m.front_bumpers), int(m.rear_bumpers), sip,
                      None if math.isnan(m.gyro_rate) else float(m.gyro_rate), (),
                      int(getattr(m, "odometry_epoch", 0)))


def _scan(m, stamp: float, beams=None) -> Scan:  # type: ignore[no-untyped-def]
    """The scan a ``LaserScan`` holds: its angles and beam times evenly spaced, or exactly as the stack had
    them where the bag logged them (``/p3dx/scan_beams``, for scanners with uneven beams)."""
    ranges = np.asarray(m.ranges, dtype=float)
    n = ranges.size
    if beams is not None and len(beams.angles) == n:
        angles = np.asarray(beams.angles, dtype=float)
        beam_times = np.asarray(beams.beam_times, dtype=float)
    else:
        angles = m.angle_min + m.angle_increment * np.arange(n)
        beam_times = m.time_increment * np.arange(n) if m.time_increment > 0 else np.zeros(0)
    intensities = np.asarray(m.intensities, dtype=float)
    return Scan(stamp, angles, ranges, float(m.range_min), float(m.range_max),
                intensities if intensities.size == n else np.zeros(0), float(m.scan_time), beam_times)


class _Link:
    """What the mission asks of a link: its URL, and no emulated device's time to subtract."""

    url = "replay://"
    device_seconds = 0.0


class RecordedRobot:
    """The robot as the bag saw it: its SIPs in order, each once; commands are taken and dropped."""

    def __init__(self, rec: Recording, params) -> None:  # type: ignore[no-untyped-def]
        self._states = iter(zip(rec.sip_ns, rec.states))
        #: The bag time of the SIP handed out last.
        self.now_ns = rec.sip_ns[0]
        self.params, self.config = params, None
        self.clock = FakeClock(rec.states[0].stamp)
        self.link = _Link()
        self.connected, self.lost, self.reconnects, self.controller_resets = True, False, 0, 0
        self.commands: list[tuple[float, float]] = []

    def read_state(self, timeout: float | None = None) -> RobotState:
        try:
            self.now_ns, state = next(self._states)
        except StopIteration:
            raise ConnectionLost("the bag ends here") from None
        self.clock.advance_to(state.stamp)
        self.controller_resets = state.odometry_epoch
        return state

    def take_backlog(self) -> list[RobotState]:
        return []

    def drive(self, v: float, w: float) -> tuple[float, float]:
        self.commands.append((v, w))
        return v, w

    def stop(self) -> None:
        self.commands.append((0.0, 0.0))

    estop = stop

    def enable_motors(self, on: bool = True) -> None:
        pass

    def cancel_reconnect(self) -> None:
        pass


class RecordedScanner:
    """The scanner as the bag saw it: each scan handed to the cycle that took it in."""

    streaming = True

    def __init__(self, rec: Recording, robot: RecordedRobot) -> None:
        self._rec, self._robot = rec, robot
        self._order = [rec.scans[k] for k in sorted(rec.scans)]
        self._next = 0  # for bags without scan_stamp: the next scan not yet handed out
        self.link = robot.link
        self.identity = "recorded scans"

    def start(self) -> None:
        pass

    def poll(self) -> Scan | None:
        if self._rec.scan_at_cycle:
            ns = self._rec.scan_at_cycle.get(self._robot.now_ns)
            return None if ns is None else self._rec.scans.get(ns)
        now, scans, newest = self._robot.clock.now(), self._order, None
        while self._next < len(scans) and scans[self._next].stamp + scans[self._next].scan_time <= now + 1e-6:
            newest = scans[self._next]
            self._next += 1
        return newest


@dataclass
class ReplayResult:
    cycles: int
    compared: int
    first_difference: dict | None


def replay(rec: Recording, subclass: str = "p3dx-sh", on_cycle=None):  # type: ignore[no-untyped-def]
    """Run the mission again over ``rec``; (the mission, its result per goal, the comparison)."""
    from explorer.mission import Mission, MissionConfig
    from explorer.policy.onnx_policy import OnnxPolicy
    from explorer.route import goes_on
    from p3dx_driver.params import params_for

    params = params_for("Pioneer", subclass, laser_override=rec.laser_mount)
    robot = RecordedRobot(rec, params)
    scanner = RecordedScanner(rec, robot)
    replayed: dict[int, tuple[float, float]] = {}

    def cycle(c) -> None:  # type: ignore[no-untyped-def]
        d = mission.last_decision
        if d is not None and d.waypoint is not None:
            replayed[robot.now_ns] = (float(d.waypoint[0]), float(d.waypoint[1]))
        if on_cycle is not None:
            on_cycle(c)

    mission = Mission(robot, scanner, OnnxPolicy(), MissionConfig(goal=rec.goals[0], time_limit_s=math.inf),  # type: ignore[arg-type]
                      on_cycle=cycle)
    legs = []
    for goal in rec.goals:
        legs.append(mission.run(goal))
        if not goes_on(legs[-1]):
            break
    return mission, legs, compare(rec.waypoints, replayed, rec.sip_ns)


def compare(recorded: dict[int, tuple[float, float]], replayed: dict[int, tuple[float, float]],
            cycles_ns: list[int]) -> ReplayResult:
    """The first cycle (by its SIP's bag time) where the recorded and the replayed waypoints differ."""
    compared = 0
    for k, ns in enumerate(cycles_ns):
        a, b = recorded.get(ns), replayed.get(ns)
        if a is None and b is None:
            continue
        compared += 1
        if a is None or b is None or math.hypot(a[0] - b[0], a[1] - b[1]) > SAME_M:
            return ReplayResult(len(cycles_ns), compared, {"cycle": k, "t_s": round((ns - cycles_ns[0]) / 1e9, 2),
                                                          "recorded": a, "replayed": b})
    return ReplayResult(len(cycles_ns), compared, None)
