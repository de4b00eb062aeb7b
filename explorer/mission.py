"""The mission loop: GDAE's Algorithm 1 on a robot, one cycle per SIP.

Each cycle: read the SIP (which paces the loop at the robot's 10 Hz) and the newest scan; update the
EKF (odometry, gyro, scan match); fold the scan into the node memory and decide whether a new target is
due; build the policy state toward the current waypoint; run the ONNX policy (or, for a waypoint behind
the robot, turn in place toward it); pass the action through the safety supervisor; send the command.
Then, with the command on its way, the work no command waits for: the scan is added to the map, the
matcher's field refreshed, and, when due, the global layer (IDLE or nearest frontier, backtracking
through the planner) chooses the next waypoint, which steers from the
next cycle on. That keeps the SIP-to-command path to a few milliseconds while a plan across a large map
takes tens, as a planner thread would, but deterministically. The same code drives a real robot,
MobileSim, and the emulator over pty or lockstep.

The map frame is the odometry frame at start (REP-105): a goal (12, -3) is 12 m ahead and 3 m to the right
of where the robot stood when the mission began.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from explorer import movers
from explorer.localisation import ArrivalCheck, LocalisationHealth, Localiser, LocaliserParams
from explorer.mapping import occupancy
from explorer.mapping.occupancy import OccupancyGrid
from explorer.movers import RecentScans, laser_pose_in_world
from explorer.planning import nodes, path, poi
from explorer.planning.nodes import NodeMemory
from explorer.planning.path import PlannerParams
from explorer.planning.step import Decision, Outcome, StepParams, observe, select
from explorer.policy.state import waypoint_in_robot_frame
from explorer.safety import HARD_STOP, SafetyEvent, SafetyParams, SafetySupervisor, scan_points_in_robot
from p3dx_driver.errors import ConnectionLost, PolicyError, ScannerStalled
from p3dx_driver.lasers.client_base import LaserClient
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.robot import P3dxRobot, RobotState
from p3dx_driver.sim.map_file import OccupancyMap

log = logging.getLogger(__name__)

#: ARCOS's LowBattery alarm default (V), for a controller that sends no CONFIG.
DEFAULT_LOW_BATTERY_V = 11.5
#: Battery readings at or below this (V) are no reading: a simulator or a board without the sensor.
NO_BATTERY_READING_V = 1.0

#: A return counts as a mover only if every cell this near it (m) is long seen free: two cells, so a wall
#: seen a cell or two off (the pose's error, the grid's quantisation) is not taken for one.
MOVER_WALL_GAP_M = 0.1

Pose2 = tuple[float, float, float]


class Policy(Protocol):
    """The local policy: (scan, pose, waypoint, previous action) -> (v m/s, w rad/s)."""

    def act(self, scan: Scan, pose: np.ndarray, waypoint: np.ndarray, prev_action: np.ndarray) -> tuple[float, float]:
        ...


@dataclass(frozen=True)
class MissionConfig:
    """What the user asked for."""

    goal: tuple[float, float]
    strategy: str = "idle"
    vmax: float = 0.5
    goal_tolerance: float = 0.5
    #: Give up after this much robot time (s).
    time_limit_s: float = 1200.0
    #: How often the map is handed to the logger (s).
    map_period_s: float = 1.0
    #: Scans to wait for at start before declaring the laser dead (s).
    first_scan_timeout_s: float = 3.0
    #: Inside the arrival radius by the estimate but not confident of the pose (see
    #: :meth:`Localiser.arrival_check`): turn in place and keep matching for at most this long (s) before
    #: ending "unconfirmed". A full turn at the search rate takes 21 s.
    confirm_arrival_s: float = 30.0
    #: Inside the radius and confident, drive on until this close by the estimate (m), or until no
    #: closer for ``settle_s`` (a goal by a wall): see :class:`_Arrival`. The policy was trained to 0.3 m.
    arrival_depth_m: float = 0.3
    settle_s: float = 4.0
    #: A waypoint more than ``align_above_rad`` off the heading is turned to in place at ``align_rate_rad_s``
    #: until it is within ``align_below_rad``; the policy drives from there (see :meth:`Mission._action`).
    align_above_rad: float = 1.75
    align_below_rad: float = 0.6
    align_rate_rad_s: float = 1.0
    # Faults ridden out or ended on (docs/faults.md); the robot stands still meanwhile.
    #: The newest scan older than this (s), or than three scan periods of this scanner, is stale: the
    #: robot stops until a fresh one comes.
    scan_max_age_s: float = 0.6
    #: A scanner that stalls or unplugs mid-run is reopened every ``laser_retry_s`` for this long (s)
    #: before the mission ends ``laser_failed``.
    laser_recover_s: float = 15.0
    laser_retry_s: float = 1.0
    #: An e-stop pressed mid-run is waited on for this long (s), then the mission ends ``estop``.
    estop_wait_s: float = 120.0
    #: The battery's median over ``battery_window_s`` below this ends the mission ``battery_low``, before
    #: the controller switches itself off at its ShutdownVoltage. None: the controller's LowBattery alarm
    #: (CONFIG), :data:`DEFAULT_LOW_BATTERY_V` without one.
    min_battery_v: float | None = None
    battery_window_s: float = 3.0
    #: A scan of fewer beams than this is a garbled stream's fragment, not a sweep: dropped (every scanner
    #: we drive gives 181 or more over its field).
    min_scan_beams: int = 90
    #: SIPs further apart than this (s) mean the host was away (frozen, swapped out): said in the report.
    host_gap_s: float = 0.5


@dataclass
class CycleInfo:
    """What one cycle saw and did: handed to the logger and the progress display."""

    stamp: float
    state: RobotState
    scan: Scan | None
    new_scan: bool
    pose: Pose2
    decision: Decision | None
    policy_action: tuple[float, float]
    command: tuple[float, float]
    safety: SafetyEvent | None
    compute_s: float
    total_s: float
    distance_m: float
    elapsed_s: float


@dataclass
class MissionResult:
    """How the mission ended, with the figures the report needs."""

    #: "reached", "unconfirmed", "unreachable", "timeout", "interrupted", "laser_failed", "link_lost", "estop"
    #: or "battery_low"
    outcome: str
    reason: str
    duration_s: float
    distance_m: float
    contacts: int
    min_clearance_m: float
    #: Per cycle: SIP in to command out (the control path), and the whole cycle's work with what runs
    #: after the command (mapping, the matcher's field, target selection and planning).
    cycle_compute_s: list[float] = field(default_factory=list)
    cycle_total_s: list[float] = field(default_factory=list)
    trajectory: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, x, y, yaw (map)
    waypoints: list[tuple[float, float]] = field(default_factory=list)
    safety_events: list[SafetyEvent] = field(default_factory=list)
    first_motion_s: float | None = None
    localisation: LocalisationHealth | None = None
    #: The last arrival check made (None if the estimate never came within the arrival radius).
    arrival: ArrivalCheck | None = None
    #: Faults met and ridden out, in order: (mission time s, what happened).
    incidents: list[tuple[float, str]] = field(default_factory=list)
    #: Clock time (s) of the first SIP: mission time 0.
    started_at: float = 0.0

    @property
    def success(self) -> bool:
        return self.outcome == "reached"


class _Arrival:
    """Inside the arrival radius by the estimate: is the robot there? (GOAL_REACHED, GOAL_UNREACHABLE for
    "unconfirmed", or the decision to act on meanwhile.)

    Two things make an estimate claim an arrival the truth does not back. A pose the localiser is not sure
    of (a corridor, matches failing or jumping): then the robot turns in place, matching every scan,
    until :meth:`Localiser.arrival_check` is confident, for at most ``confirm_arrival_s``. And a confident
    pose that is still off, because the map it matches against drifted: its error is not in any
    covariance, so the robot does not stop at the radius's edge but drives on toward the goal until it is
    within ``arrival_depth_m`` (or has stopped getting closer for ``settle_s``), which leaves that error
    the whole radius instead of its rim.
    """

    def __init__(self, localiser: Localiser, config: MissionConfig, goal: tuple[float, float]) -> None:
        self.localiser, self.config, self.goal = localiser, config, goal
        self._confirming_since: float | None = None
        self._best: tuple[float, float] | None = None  # (closest estimate distance, when it was reached)

    def judge(self, rec: MissionResult, decision: Decision, pose: Pose2) -> Decision:
        cfg, now, goal_xy = self.config, rec.duration_s, self.goal
        rec.arrival = check = self.localiser.arrival_check(goal_xy)
        if not check.confident:
            if self._confirming_since is None:
                self._confirming_since = now
                log.info("at the goal by the estimate, confirming: %s", check.reason)
            elif now - self._confirming_since > cfg.confirm_arrival_s:
                return Decision(Outcome.GOAL_UNREACHABLE, target=decision.target,
                                reason=f"at the goal by the estimate, but the pose is not confident: {check.reason}")
            # Turn in place: every scan is matched again, and a turn shows walls the way ahead did not.
            return Decision(Outcome.SEARCHING, target=decision.target, reason="confirming arrival")
        distance = math.hypot(goal_xy[0] - pose[0], goal_xy[1] - pose[1])
        if self._best is None or distance < self._best[0] - 0.05:
            self._best = (distance, now)
        if distance <= cfg.arrival_depth_m or now - self._best[1] >= cfg.settle_s:
            return decision
        goal = np.asarray(goal_xy, dtype=float)
        return Decision(Outcome.WAYPOINT, waypoint=goal, target=goal, reason="closing in on the goal")


def compile_kernels() -> None:
    """The cycle's numba kernels (grid lookups, mover tests, POI rules, node nearness, the block search),
    compiled or loaded from numba's cache before the first cycle, not in it. ``p3dx-explore`` calls it
    before it connects: compiling afresh takes seconds, and a robot left unread that long has its link
    declared lost."""
    occupancy.compile_kernels()
    movers.compile_kernels()
    poi.compile_kernels()
    nodes.compile_kernels()
    path.compile_kernels()


class _FaultWatch:
    """The faults a mission stands still for, rides out, or ends on: a stalled or unplugged scanner, a
    stale scan, the e-stop button, a failing battery, a host that was away. Each is said once in
    :attr:`MissionResult.incidents` when it starts and when it ends."""

    def __init__(self, config: MissionConfig, robot: P3dxRobot, incidents: list[tuple[float, str]]) -> None:
        self.config, self.robot, self.incidents = config, robot, incidents
        low = robot.config.low_battery_dv / 10.0 if robot.config is not None and robot.config.low_battery_dv else 0.0
        self.min_battery_v = config.min_battery_v if config.min_battery_v is not None else (low or DEFAULT_LOW_BATTERY_V)
        self._battery: deque[tuple[float, float]] = deque()
        self.laser_down: tuple[float, str] | None = None  # (since, why)
        self._next_laser_try = -math.inf
        self._estop_since: float | None = None
        self._stale_since: float | None = None
        self._last_stamp: float | None = None
        self._reconnects, self._resets = robot.reconnects, robot.controller_resets
        self._garbled = 0
        self._scan_period: float | None = None  # typical seconds between scans, learnt as they come
        self._last_arrival: float | None = None

    def note(self, t: float, what: str) -> None:
        self.incidents.append((round(t, 2), what))
        log.warning("%.1f s: %s", t, what)

    # ------------------------------------------------------------------ per SIP
    def on_state(self, t: float, state: RobotState) -> tuple[str, str] | None:
        """Watch the SIP; an ending (outcome, reason) for an e-stop held too long or a failing battery."""
        gap = state.stamp - self._last_stamp if self._last_stamp is not None else 0.0
        if self.robot.reconnects != self._reconnects:
            self._reconnects = self.robot.reconnects
            self.note(t, f"link to the robot lost for {gap:.1f} s; reconnected")
        elif gap > self.config.host_gap_s:
            self.note(t, f"no cycle for {gap:.1f} s (the host was away); caught up on the newest SIP")
        if self.robot.controller_resets != self._resets:
            self._resets = self.robot.controller_resets
            self.note(t, "the controller was reset meanwhile: odometry re-anchored, the map pose kept")
        self._last_stamp = state.stamp
        if state.estop and self._estop_since is None:
            self._estop_since = t
            self.note(t, "e-stop pressed: waiting for its release")
        elif not state.estop and self._estop_since is not None:
            self.note(t, f"e-stop released after {t - self._estop_since:.1f} s: motors on again")
            self._estop_since = None
            self.robot.enable_motors(True)
        if self._estop_since is not None and t - self._estop_since > self.config.estop_wait_s:
            return "estop", f"the e-stop was held for more than {self.config.estop_wait_s:.0f} s"
        if state.battery_v > NO_BATTERY_READING_V:
            self._battery.append((state.stamp, state.battery_v))
            while self._battery and state.stamp - self._battery[0][0] > self.config.battery_window_s:
                self._battery.popleft()
            volts = float(np.median([v for _, v in self._battery]))
            if volts < self.min_battery_v and state.stamp - self._battery[0][0] >= 0.5 * self.config.battery_window_s:
                return "battery_low", f"battery at {volts:.1f} V, below {self.min_battery_v:.1f} V"
        return None

    @property
    def estopped(self) -> bool:
        return self._estop_since is not None

    # ------------------------------------------------------------------ the scanner
    def poll(self, laser: LaserClient, t: float) -> Scan | None:
        """The laser's newest scan, or None; a stalled or unplugged scanner is reopened every
        ``laser_retry_s`` (each attempt inside :meth:`LaserClient.poll`)."""
        if self.laser_down is not None and t < self._next_laser_try:
            return None
        try:
            scan = laser.poll()
        except ScannerStalled as exc:
            if self.laser_down is None:
                self.laser_down = (t, str(exc))
                self.note(t, f"laser lost ({exc}): stopped, reopening it")
            self._next_laser_try = t + self.config.laser_retry_s
            return None
        if scan is not None and scan.ranges.size < self.config.min_scan_beams:
            self._garbled += 1
            if self._garbled == 1:
                self.note(t, f"a scan of {scan.ranges.size} beams, not a whole sweep (a garbled stream): dropped")
            return None
        if scan is not None:
            self._garbled = 0
            if self.laser_down is not None:
                self.note(t, f"laser streaming again after {t - self.laser_down[0]:.1f} s")
                self.laser_down = None
            if self._last_arrival is not None and t > self._last_arrival:
                gap = t - self._last_arrival
                self._scan_period = gap if self._scan_period is None else self._scan_period + 0.1 * (gap - self._scan_period)
            self._last_arrival = t
        return scan

    def laser_ending(self, t: float) -> tuple[str, str] | None:
        if self.laser_down is not None and t - self.laser_down[0] > self.config.laser_recover_s:
            return "laser_failed", (f"the laser stopped and was not back within {self.config.laser_recover_s:.0f} s: "
                                    f"{self.laser_down[1]}")
        return None

    def stale(self, t: float) -> bool:
        """Has no new scan come for too long to drive on (since mission time ``t``)? By arrival, not by
        stamp: a scanner's latency (an LMS200 at 9600 baud sends a scan 0.4 s after taking it) is its
        own, a gap in its stream is a fault. Said once per stale spell."""
        if self.laser_down is not None:
            return True
        since = t - self._last_arrival if self._last_arrival is not None else 0.0
        limit = max(self.config.scan_max_age_s, 3.0 * (self._scan_period or 0.0))
        old = since > limit
        if old and self._stale_since is None:
            self._stale_since = t
            self.note(t, f"no new scan for {since:.1f} s: stopped until one comes")
        elif not old:
            self._stale_since = None
        return old


class Mission:
    """One run to one goal."""

    def __init__(self, robot: P3dxRobot, laser: LaserClient, policy: Policy, config: MissionConfig, *,
                 on_cycle: Callable[[CycleInfo], None] | None = None,
                 safety: SafetyParams | None = None, prior: OccupancyMap | None = None,
                 on_state: Callable[[RobotState], None] | None = None,
                 on_scan: Callable[[Scan, float], None] | None = None) -> None:
        """:param on_state: called with every SIP the mission reads, in order (the one each leg starts from,
            each cycle's, a late host's backlog), the cycles that end the mission included: what a log needs
            to hold them all (``p3dx-replay`` does).
        :param on_scan: called with every scan the mission takes in and the time of the SIP it came with.
        :param prior: a map known before the first scan, in the mission's map frame (the start pose):
            the oracle baseline's true map. Scans still update it. Loop closure is off with a prior,
            because a closure re-renders the map from its keyframes' scans alone and would drop it.
        """
        self.robot, self.laser, self.policy, self.config = robot, laser, policy, config
        p = robot.params
        assert p is not None
        self.mount: Pose2 = (p.laser_x_m, p.laser_y_m, p.laser_th_rad)
        self.grid = OccupancyGrid() if prior is None else OccupancyGrid.from_occupancy_map(prior)
        self.localiser = Localiser(self.grid, self.mount,
                                   LocaliserParams() if prior is None else LocaliserParams(closure=None))
        footprint = p.footprint  # refuses a robot whose parameters give no body
        self.step_params = StepParams(strategy=config.strategy, laser_mount=self.mount, goal_tolerance=config.goal_tolerance,
                                      update_map=False,
                                      planner=PlannerParams.for_footprint(footprint, self.grid.resolution))
        self.supervisor = SafetySupervisor(safety or SafetyParams(v_max=min(config.vmax, 0.5), footprint=footprint),
                                           laser_mount=self.mount)
        self.memory: NodeMemory | None = None
        #: The goal of the leg under way.
        self.goal: tuple[float, float] = tuple(config.goal)  # type: ignore[assignment]
        self.on_cycle = on_cycle
        self.on_state = on_state
        self.on_scan = on_scan
        self.last_decision: Decision | None = None
        self._aligning = 0.0  # the sign of the turn in place toward a waypoint behind, 0 when none
        self._stop_requested = False
        self._recent_scans = RecentScans()
        self._scan_movers: tuple[Scan | None, np.ndarray] = (None, np.zeros(0, dtype=bool))
        compile_kernels()

    @property
    def stop_requested(self) -> bool:
        return self._stop_requested

    def request_stop(self) -> None:
        """Ask the loop to end after the current cycle, or a reconnect in progress after its current
        attempt (signal handlers call this)."""
        self._stop_requested = True
        self.robot.cancel_reconnect()

    def run(self, goal: tuple[float, float] | None = None) -> MissionResult:
        """Drive until the goal (``config.goal`` unless given) is reached, found unreachable, the time runs
        out, or a stop is requested.

        Called again with the next goal of a route, it goes on from where the robot stands with the map,
        the localiser and the node memory as the last leg left them (:meth:`NodeMemory.new_leg`).
        The robot is stopped before this returns (when the link is lost for good, by its own watchdog); the
        caller closes the robot (which disables the motors).
        """
        cfg, robot = self.config, self.robot
        goal = self.goal = tuple(cfg.goal if goal is None else goal)  # type: ignore[assignment]
        if not self.laser.streaming:
            self.laser.start()
        if self.memory is not None:
            self.memory.new_leg(goal)
        self.last_decision, self._aligning = None, 0.0
        start_state = robot.read_state()
        self._seen(start_state)
        self.localiser.on_state(start_state)
        robot.enable_motors(True)
        t0 = start_state.stamp
        rec = MissionResult("timeout", f"not reached within {cfg.time_limit_s:.0f} s", 0.0, 0.0, 0, math.inf,
                            started_at=t0)
        scan: Scan | None = None
        prev_action = np.zeros(2)
        last_xy = self.localiser.pose[:2]  # where this leg starts: (0, 0) on the first
        in_contact = False
        arrival = _Arrival(self.localiser, cfg, goal)
        watch = _FaultWatch(cfg, robot, rec.incidents)
        holding = False
        try:
            while True:
                state = robot.read_state()
                wall0 = time.perf_counter()
                device0 = self._device_seconds()
                self._seen(state)
                self.localiser.on_state(state)
                for state in robot.take_backlog():  # a late host: every SIP's odometry, then act on the newest
                    self._seen(state)
                    self.localiser.on_state(state)
                rec.duration_s = state.stamp - t0
                ending = watch.on_state(rec.duration_s, state)
                new = watch.poll(self.laser, rec.duration_s)
                if new is not None:
                    scan = new
                    if self.on_scan is not None:
                        self.on_scan(scan, state.stamp)
                    self.localiser.match_scan(scan)
                pose = self.localiser.pose
                if scan is None and rec.duration_s > cfg.first_scan_timeout_s and watch.laser_down is None:
                    ending = "laser_failed", f"no scan from the laser in {cfg.first_scan_timeout_s:.0f} s"
                ending = ending or watch.laser_ending(rec.duration_s)
                if ending is not None:
                    rec.outcome, rec.reason = ending
                    break
                if scan is None or watch.estopped or watch.stale(rec.duration_s):
                    # Nothing fresh to drive on, or the button is down: stand still. A robot gone blind
                    # brakes at once (ESTOP), not down the SETA ramp: what is ahead is no longer known.
                    if scan is not None and not holding and not watch.estopped:
                        robot.estop()
                    else:
                        robot.stop()
                    holding = True
                    prev_action = np.zeros(2)
                    self._hold(rec, state, scan, pose, wall0, device0, last_xy, in_contact)
                    last_xy, in_contact = (pose[0], pose[1]), state.stalled or state.bumped
                    if self._stop_requested:
                        rec.outcome, rec.reason = "interrupted", "stop requested"
                        break
                    continue
                holding = False
                decision, select_due = None, False
                if new is not None:
                    if self.memory is None:
                        self.memory = NodeMemory.start(goal, pose)
                    decision = observe(scan, pose, self.grid, self.memory, goal, self.step_params)
                    if decision is not None and decision.outcome is Outcome.GOAL_REACHED:
                        decision = arrival.judge(rec, decision, pose)
                        if decision.outcome is Outcome.GOAL_REACHED:
                            rec.outcome, rec.reason = "reached", decision.reason
                            break
                        if decision.outcome is Outcome.GOAL_UNREACHABLE:
                            rec.outcome, rec.reason = "unconfirmed", decision.reason
                            break
                    if decision is not None:
                        self.last_decision = decision
                    select_due = decision is None
                try:
                    action = self._action(scan, pose, prev_action)
                except PolicyError as exc:  # a scan the policy's state cannot be made from: stand still
                    watch.note(rec.duration_s, f"the policy cannot use this scan ({exc}): stopped")
                    action = (0.0, 0.0)
                command, event = self.supervisor.filter(state.stamp, action, state, scan, pose, self._movers(scan, pose))
                if event is not None and event.rule == HARD_STOP:
                    robot.estop()
                else:
                    robot.drive(*command)
                prev_action = np.array(command, dtype=float)
                compute = time.perf_counter() - wall0 - (self._device_seconds() - device0)
                # After the command: the work no command waits for, in the slack before the next SIP.
                self.localiser.maintain()
                if select_due:
                    assert self.memory is not None
                    decision = select(self.grid, self.memory, pose, goal, self.step_params)
                    self.last_decision = decision
                total = time.perf_counter() - wall0 - (self._device_seconds() - device0)
                self._record(rec, state, scan, new is not None, pose, self.last_decision, command, compute, total,
                             last_xy, in_contact)
                last_xy, in_contact = (pose[0], pose[1]), state.stalled or state.bumped
                if self.on_cycle is not None:
                    self.on_cycle(CycleInfo(state.stamp, state, scan, new is not None, pose, decision, action, command,
                                            event, compute, total, rec.distance_m, rec.duration_s))
                if decision is not None and decision.outcome is Outcome.GOAL_UNREACHABLE:
                    rec.outcome, rec.reason = "unreachable", decision.reason
                    break
                if self._stop_requested:
                    rec.outcome, rec.reason = "interrupted", "stop requested"
                    break
                if rec.duration_s > cfg.time_limit_s:
                    break
        except ConnectionLost as exc:  # the driver gave up reconnecting: the robot's watchdog has stopped it
            rec.outcome, rec.reason = ("interrupted" if self._stop_requested else "link_lost"), str(exc)
        finally:
            rec.safety_events = list(self.supervisor.events)
            rec.localisation = self.localiser.health()
            try:
                robot.stop()
            except Exception as exc:  # the link may be why we are here; close() tries the stop again
                log.warning("could not stop the robot: %s", exc)
        return rec

    def _seen(self, state: RobotState) -> None:
        if self.on_state is not None:
            self.on_state(state)

    def _hold(self, rec: MissionResult, state: RobotState, scan: Scan | None, pose: Pose2, wall0: float,
              device0: float, last_xy: tuple[float, float], in_contact: bool) -> None:
        """A cycle standing still (no fresh scan, the e-stop down): recorded and logged like any other."""
        compute = time.perf_counter() - wall0 - (self._device_seconds() - device0)
        self._record(rec, state, scan, False, pose, None, (0.0, 0.0), compute, compute, last_xy, in_contact)
        if self.on_cycle is not None:
            self.on_cycle(CycleInfo(state.stamp, state, scan, False, pose, None, (0.0, 0.0), (0.0, 0.0), None,
                                    compute, compute, rec.distance_m, rec.duration_s))

    def _movers(self, scan: Scan, pose: Pose2) -> np.ndarray:
        """Which returns of ``scan`` (its valid beams) come from something moving, a person walking, for
        the supervisor to keep a wider berth (:func:`bring_movers_nearer`): those where the map had long
        seen free, and those a scan half a second older saw through (:mod:`explorer.movers`). Only returns
        the braking envelope can reach are looked up in the map: the cost stays a fraction of a millisecond."""
        p = self.supervisor.p
        q = scan_points_in_robot(scan, self.mount)
        if p.mover_margin_m <= 0:
            return np.zeros(len(q), dtype=bool)
        d = np.hypot(q[:, 0], q[:, 1])
        near = d <= self.supervisor.mover_reach_m
        flagged = self._seen_through(scan, near & (d > self.supervisor.mover_keep_out_m)).copy()
        if near.any():
            flagged[near] |= self.grid.settled_free_around(_to_world(q[near], pose), MOVER_WALL_GAP_M)
        return flagged

    def _seen_through(self, scan: Scan, asked: np.ndarray) -> np.ndarray:
        """The scan's test for ``scan``'s returns (those ``asked``: the ones a flag can move), made once
        per scan, on the localiser's deskewed end points at the matched pose of the sweep's middle: the raw
        scan seen from the pose now is off by the sweep's smear and its delivery lag, 0.1-0.2 m at 3 m
        while turning, and flagged walls by the dozen in a world with no one in it. A scan the localiser
        did not take in is not compared."""
        seen_for, flags = self._scan_movers
        if seen_for is scan:
            return flags
        flags = np.zeros(int(scan.valid.sum()), dtype=bool)
        sweep = self.localiser.last_sweep
        if sweep is not None and sweep.raw is scan:
            laser = laser_pose_in_world(sweep.pose, self.mount)
            if asked.any():
                flags[asked] = self._recent_scans.movers(sweep.scan, _to_world(sweep.points[asked], laser))
            self._recent_scans.add(sweep.scan, laser)
        self._scan_movers = (scan, flags)
        return flags

    def _action(self, scan: Scan, pose: Pose2, prev_action: np.ndarray) -> tuple[float, float]:
        """The policy's action toward the current waypoint.

        With no usable target (every plan failed this time) the robot turns in place and looks, as GDAE
        does; before the first selection (the first scan's cycle) it waits.
        """
        d = self.last_decision
        if d is None:
            return (0.0, 0.0)
        if d.outcome is Outcome.SEARCHING:
            return (0.0, 0.3)
        target = d.waypoint if d.waypoint is not None else self.goal
        cfg = self.config
        bearing = float(waypoint_in_robot_frame(np.asarray(pose), np.asarray(target, dtype=float))[1])
        if abs(bearing) > (cfg.align_below_rad if self._aligning else cfg.align_above_rad):
            # Why not the policy: asked for a waypoint behind it, it drives a forward circle at full turn
            # rate (0.5 m/s, 1 rad/s), 1.6 m of travel for a half turn, and the circle carries it off the
            # corner its path turns at (measured: hospital_narrow task 2 circled 25 s by its start room's
            # door, its path leg behind it each time it came round).
            self._aligning = self._aligning or math.copysign(1.0, bearing)
            return (0.0, self._aligning * cfg.align_rate_rad_s)
        self._aligning = 0.0
        return self.policy.act(scan, np.asarray(pose), np.asarray(target, dtype=float), prev_action)

    def _device_seconds(self) -> float:
        """Time the emulated devices behind lockstep links have used (0 on real links): not our compute."""
        links = {id(link): link for link in (self.robot.link, self.laser.link)}  # one link for --laser sim
        return sum(getattr(link, "device_seconds", 0.0) for link in links.values())

    @staticmethod
    def _record(rec: MissionResult, state: RobotState, scan: Scan | None, new_scan: bool, pose: Pose2, d: Decision | None,
                command: tuple[float, float], compute: float, total: float, last_xy: tuple[float, float],
                in_contact: bool) -> None:
        rec.cycle_compute_s.append(compute)
        rec.cycle_total_s.append(total)
        if rec.first_motion_s is None and command[0] > 0:
            rec.first_motion_s = rec.duration_s
        rec.distance_m += math.hypot(pose[0] - last_xy[0], pose[1] - last_xy[1])
        if (state.stalled or state.bumped) and not in_contact:
            rec.contacts += 1
        if new_scan:
            valid = scan.ranges[scan.valid]
            if valid.size:
                rec.min_clearance_m = min(rec.min_clearance_m, float(valid.min()))
        rec.trajectory.append((state.stamp, *pose))
        if d is not None and d.waypoint is not None:
            wp = (float(d.waypoint[0]), float(d.waypoint[1]))
            if not rec.waypoints or rec.waypoints[-1] != wp:
                rec.waypoints.append(wp)


def _to_world(q: np.ndarray, pose: Pose2) -> np.ndarray:
    """Robot-frame points (N, 2) in the world, at ``pose``."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack([x + c * q[:, 0] - s * q[:, 1], y + s * q[:, 0] + c * q[:, 1]], axis=-1)
