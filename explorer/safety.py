"""The safety supervisor: every policy action passes through it before it reaches the motors.

It is independent of the policy and knows nothing of how the action was chosen. Rules, in order of
precedence (the first that fires decides; every override is reported with its reason):

1. **E-stop** (SIP FLAGS bit 5) or motors disabled by the robot: command zero.
2. **Contact** (a stall or bumper bit in the SIP): move straight away from it for ``contact_backoff_s``
   (back for a front bumper or a stall while going forward, forward for a rear bumper or a stall while
   reversing), then turn away for ``contact_turn_s``.
3. **Front obstacle** (GDAE's ``min_in`` 0.62 m): when the policy asks to move forward but a return lies
   closer than ``front_min_m`` *on the arc the command would sweep*, stop and turn in place (toward the
   policy's own turn when it asks for one, else toward the side with more room), the direction latched
   until the way is free.
4. **Braking envelope** (ours): forward speed is capped so that the robot, a disc of ``robot_radius_m`` plus
   ``clearance_m``, can stop ``stop_margin_m`` short of the first return on its arc, with one
   ``latency_s`` of reaction and braking at ``brake_m_s2``.
5. **Stuck** (GDAE's freeze detection, in seconds rather than loop iterations): positions over the last
   ``stuck_window_s`` with a standard deviation under ``stuck_std_m`` in x and y: drive out straight, or
   turn if the front is blocked, for ``escape_s``.
6. **Limits**: speed caps and per-cycle acceleration limits (applied to every output, overridden or not).
   Slowing down is never ramped here: the firmware's own deceleration does that, and a ramp in the host
   kept a robot rolling at 0.3 m/s into a wall after the policy had asked it to stop (measured).

The braking envelope is then applied once more, to the command as sent, at the speed the robot really
moves (SIP), on the arc it will follow.

Departure from GDAE, measured: GDAE judges the *raw* minimum range over +-64 deg, and forces a straight
squeeze at 0.3 m/s when both sides are within 0.62 m. On a 0.5 m-radius disc path that fires on every door
jamb the robot clears by 0.3 m: in simple_rooms (1.2 m doors) the raw rule overrode the policy in 1421 of
3676 cycles and the goal room was never entered. Here every distance is measured along the swept arc of
the robot's own footprint, so a jamb beside the path is not an obstacle and the narrow-passage rule is not
needed; a wall the arc meets is stopped for just as early. Points already inside the clearance band (the
robot passing a wall closely) block only motion that would bring them closer still.

Thresholds are GDAE's defaults (``GDAM_args``), converted from per-iteration to per-second where GDAE's
loop was unthrottled.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from p3dx_driver.lasers.scan import Scan
from p3dx_driver.robot import RobotState

Pose2 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class SafetyParams:
    """Supervisor thresholds (GDAE defaults where GDAE has one)."""

    front_min_m: float = 0.62  # GDAE min_in, measured from the robot's centre along its arc
    robot_radius_m: float = 0.25  # ARIA's p3dx robotRadius
    clearance_m: float = 0.05  # kept from walls on top of the radius
    arc_horizon_m: float = 1.5  # how far along the commanded arc returns are looked for
    arc_step_m: float = 0.02
    turn_speed: float = 1.0  # rad/s, GDAE's recovery turn
    min_forward_m_s: float = 0.02  # slower is "turning in place": the front rule leaves it be (the envelope caps it)
    contact_backoff_s: float = 1.0
    contact_backoff_speed: float = 0.1
    contact_turn_s: float = 1.0
    stuck_window_s: float = 40.0  # GDAE freeze_rate 400 iterations at 10 Hz
    stuck_std_m: float = 0.16  # GDAE stddev_threshold
    escape_s: float = 0.8  # GDAE: 8 steps
    escape_speed: float = 0.35
    escape_turn: float = 0.7
    brake_m_s2: float = 0.25  # below the firmware's 0.3 m/s^2 default deceleration
    latency_s: float = 0.2  # one SIP cycle to act, one for the firmware to start braking
    stop_margin_m: float = 0.05
    steer_tolerance_m_s: float = 0.05  # the robot's speed may exceed an arc's braking cap by this before steering
    v_max: float = 0.5
    w_max: float = 1.0
    accel_m_s2: float = 0.3  # the firmware's default ramp
    rot_accel_rad_s2: float = 2.0


@dataclass(frozen=True, slots=True)
class SafetyEvent:
    """One override of the policy's action."""

    stamp: float
    rule: str
    policy_action: tuple[float, float]
    command: tuple[float, float]


def scan_points_in_robot(scan: Scan, laser_mount: Pose2) -> np.ndarray:
    """(N, 2) returns of ``scan`` in the robot frame (x ahead, y left), no-return beams left out."""
    valid = scan.valid
    a, r = np.asarray(scan.angles)[valid], np.asarray(scan.ranges)[valid]
    mx, my, mth = laser_mount
    return np.stack([mx + r * np.cos(a + mth), my + r * np.sin(a + mth)], axis=-1)


def free_arc_length(points: np.ndarray, v: float, w: float, radius: float, horizon: float, step: float) -> float:
    """How far (m of travel) the robot can follow the arc of ``(v, w)``, v > 0, before a disc of ``radius``
    around its centre reaches a point of ``points`` (robot frame); ``horizon`` if nothing is met.

    When something is already closer than ``radius`` the disc shrinks to that distance for every point,
    so passing a wall closely stays allowed while getting any closer to anything is not. Pure; the arc is
    sampled every ``step``.
    """
    if points.size == 0:
        return horizon
    d_now = np.hypot(points[:, 0], points[:, 1])
    near = d_now < horizon + radius
    pts, d_now = points[near], d_now[near]
    if pts.size == 0:
        return horizon
    r_eff = min(radius, float(d_now.min()) - 1e-3)
    s = np.arange(step, horizon + 1e-9, step)
    k = w / v
    if abs(k) < 1e-6:
        cx, cy = s, np.zeros_like(s)
    else:
        cx, cy = np.sin(k * s) / k, (1.0 - np.cos(k * s)) / k
    d = np.hypot(pts[None, :, 0] - cx[:, None], pts[None, :, 1] - cy[:, None])
    hit = np.any(d < r_eff, axis=1)
    if not hit.any():
        return horizon
    return float(s[int(np.argmax(hit))] - step)


class SafetySupervisor:
    """Filters (v, w) each cycle; stateful (latches, manoeuvre timers, pose history)."""

    def __init__(self, params: SafetyParams = SafetyParams(), laser_mount: Pose2 = (0.0, 0.0, 0.0)) -> None:
        self.p = params
        self.laser_mount = laser_mount
        self._turn_sign = 0.0
        self._manoeuvre: tuple[str, float, tuple[float, float]] | None = None  # rule, until, command
        self._queued_turn: tuple[float, tuple[float, float]] | None = None
        self._history: deque[tuple[float, float, float]] = deque()
        self._last = (0.0, 0.0)
        self._last_t: float | None = None
        self.events: list[SafetyEvent] = []

    def filter(self, t: float, action: tuple[float, float], state: RobotState, scan: Scan | None,
               pose: Pose2) -> tuple[tuple[float, float], SafetyEvent | None]:
        """The command to send for the policy's ``action``, and the override event if one fired.

        The braking envelope is applied last, to the command as it will be sent and at the speed the robot
        is really moving (the SIP's), so neither a ramp limit nor a policy that has just asked to stop while
        the robot still rolls can carry it into a wall.
        """
        points = scan_points_in_robot(scan, self.laser_mount) if scan is not None else np.zeros((0, 2))
        rule, command = self._rules(t, action, state, scan, points, pose)
        command = self._limit(t, command if rule else action)
        guarded = self._envelope(command, state, points)
        if guarded != command and not rule:
            rule = "braking_envelope"
        self._last, self._last_t = guarded, t
        event = SafetyEvent(t, rule, (float(action[0]), float(action[1])), guarded) if rule else None
        if event is not None:
            self.events.append(event)
        return guarded, event

    # ------------------------------------------------------------------ rules
    def _rules(self, t: float, action: tuple[float, float], state: RobotState, scan: Scan | None,
               points: np.ndarray, pose: Pose2) -> tuple[str, tuple[float, float]]:
        p = self.p
        self._remember(t, pose)
        if state.estop or not state.motors_enabled:
            self._manoeuvre = None
            return ("estop" if state.estop else "motors_disabled"), (0.0, 0.0)
        if state.stalled or state.bumped:
            side = self._open_side(scan)
            # Away from what was touched: a rear bumper, or a stall while reversing, means forward.
            away = 1.0 if state.rear_bumpers and not state.front_bumpers else \
                -1.0 if state.front_bumpers or self._last[0] >= 0 else 1.0
            self._manoeuvre = ("contact_backoff", t + p.contact_backoff_s, (away * p.contact_backoff_speed, 0.0))
            self._queued_turn = (t + p.contact_backoff_s + p.contact_turn_s, (0.0, side * p.turn_speed))
            return "contact", self._manoeuvre[2]
        if self._manoeuvre is not None:
            rule, until, cmd = self._manoeuvre
            if t < until:
                return rule, cmd
            self._manoeuvre = None
            if rule == "contact_backoff" and self._queued_turn is not None:
                until2, cmd2 = self._queued_turn
                self._queued_turn = None
                self._manoeuvre = ("contact_turn", until2, cmd2)
                return "contact_turn", cmd2
        v, w = float(action[0]), float(action[1])
        if v > p.min_forward_m_s and self._free(points, v, w) + p.robot_radius_m < p.front_min_m:
            if self._turn_sign == 0.0:
                self._turn_sign = math.copysign(1.0, w) if abs(w) > 0.1 else self._open_side(scan)
            return "front_obstacle", (0.0, self._turn_sign * p.turn_speed)
        self._turn_sign = 0.0
        if self._stuck(t):
            ahead = self._free(points, 0.1, 0.0) + p.robot_radius_m
            cmd = (0.0, p.escape_turn) if ahead < 2 * p.front_min_m else (p.escape_speed, 0.0)
            self._manoeuvre = ("stuck_escape", t + p.escape_s, cmd)
            self._history.clear()
            return "stuck", cmd
        return "", action

    def _envelope(self, command: tuple[float, float], state: RobotState, points: np.ndarray) -> tuple[float, float]:
        """``command`` with its speed capped by the braking envelope on the arc the robot will follow.

        When the robot is already too fast for that arc (it cannot stop on it in time, whatever is
        commanded), the turn rate is changed too: to the nearest of a few candidates on whose arc it can
        still stop, else to the one whose arc stays free longest. Braking while turning into a wall is how
        a stop-and-turn at speed became a collision (measured in simple_rooms).
        Reversing is judged the same way on the mirrored scan: moving back at (v, w) is moving forward at
        (-v, -w) with ahead and behind swapped.
        """
        v, w = command
        sign = 1.0 if v > 0 or (v == 0 and state.v >= 0) else -1.0
        moving = max(sign * v, sign * state.v)
        if moving <= 0:
            return command
        pts = points if sign > 0 else points * np.array([-1.0, 1.0])
        cap = self._braking_speed(self._free(pts, moving, sign * w))
        if moving > cap + self.p.steer_tolerance_m_s:
            w_max = self.p.w_max
            caps = {c: self._braking_speed(self._free(pts, moving, sign * c))
                    for c in (w, 0.0, 0.5 * w_max, -0.5 * w_max, w_max, -w_max)}
            safe = [c for c, c_cap in caps.items() if c_cap >= moving]
            w = min(safe, key=lambda c: abs(c - w)) if safe else max(caps, key=lambda c: caps[c])
            cap = caps[w]
        return (sign * cap, w) if sign * v > cap else (v, w)

    def _free(self, points: np.ndarray, v: float, w: float) -> float:
        p = self.p
        return free_arc_length(points, v, w, p.robot_radius_m + p.clearance_m, p.arc_horizon_m, p.arc_step_m)

    def _braking_speed(self, free_m: float) -> float:
        """The fastest forward speed from which the robot, reacting after ``latency_s``, still stops
        ``stop_margin_m`` short of an obstacle ``free_m`` along its arc."""
        p = self.p
        room = max(0.0, free_m - p.stop_margin_m)
        a, lat = p.brake_m_s2, p.latency_s
        return -a * lat + math.sqrt((a * lat) ** 2 + 2.0 * a * room)

    def _open_side(self, scan: Scan | None) -> float:
        """+1 (turn left) if the left half has more room than the right, else -1."""
        if scan is None:
            return 1.0
        r = np.where(scan.valid, scan.ranges, scan.range_max)
        left = r[(scan.angles > 0) & (scan.angles <= math.pi / 2)]
        right = r[(scan.angles < 0) & (scan.angles >= -math.pi / 2)]
        lmin = float(left.min()) if left.size else math.inf
        rmin = float(right.min()) if right.size else math.inf
        return 1.0 if lmin >= rmin else -1.0

    def _remember(self, t: float, pose: Pose2) -> None:
        self._history.append((t, pose[0], pose[1]))
        while self._history and self._history[0][0] < t - self.p.stuck_window_s:
            self._history.popleft()

    def _stuck(self, t: float) -> bool:
        h = self._history
        if not h or t - h[0][0] < 0.875 * self.p.stuck_window_s:  # GDAE: judged once 350 of 400 are stored
            return False
        xy = np.array([(x, y) for _, x, y in h])
        return bool(xy[:, 0].std() < self.p.stuck_std_m and xy[:, 1].std() < self.p.stuck_std_m)

    # ------------------------------------------------------------------ limits
    def _limit(self, t: float, command: tuple[float, float]) -> tuple[float, float]:
        p = self.p
        v = min(max(float(command[0]), -p.v_max), p.v_max)
        w = min(max(float(command[1]), -p.w_max), p.w_max)
        if self._last_t is not None:
            dt = max(t - self._last_t, 0.0)
            lv, lw = self._last
            if v * lv < 0:
                lv = 0.0  # a reversal stops first, at once, and then ramps up the other way
            if abs(v) > abs(lv):  # speeding up is ramped; slowing down never is (the firmware ramps it)
                dv = p.accel_m_s2 * dt
                v = min(max(v, lv - dv), lv + dv)
            dw = p.rot_accel_rad_s2 * dt
            w = min(max(w, lw - dw), lw + dw)
        return v, w
