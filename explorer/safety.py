"""The safety supervisor: every policy action passes through it before it reaches the motors.

It is independent of the policy and knows nothing of how the action was chosen. Rules, in order of
precedence (the first that fires decides; every override is reported with its reason):

1. **E-stop** (SIP FLAGS bit 5) or motors disabled by the robot: command zero.
2. **Contact** (a stall or bumper bit in the SIP): back off straight for ``contact_backoff_s``, then turn
   away for ``contact_turn_s``.
3. **Narrow passage** (GDAE's ``side_min_in`` 0.62 m on *both* sides, about 38-50 deg, while the cone
   straight ahead inside them is clear): squeeze through straight at ``narrow_speed``. It is checked before
   the front rule because the side bands lie inside the front rule's +-64 deg.
4. **Front obstacle** (GDAE's ``min_in`` 0.62 m over about +-64 deg): stop and turn toward the side with
   more room, the turn direction latched until the front clears.
5. **Braking envelope** (ours): forward speed is capped so that the robot can stop, at ``brake_m_s2``,
   ``brake_margin_m`` short of the nearest return ahead. GDAE's 0.62 m rule alone is not enough at 0.5 m/s
   on a P3-DX whose firmware decelerates at 0.3 m/s^2 (0.42 m to stop, plus a cycle of latency).
6. **Stuck** (GDAE's freeze detection, in seconds rather than loop iterations): positions over the last
   ``stuck_window_s`` with a standard deviation under ``stuck_std_m`` in x and y: drive out straight, or
   turn if the front is blocked, for ``escape_s``.
7. **Limits**: speed caps and per-cycle acceleration limits (applied to every output, overridden or not).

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


@dataclass(frozen=True, slots=True)
class SafetyParams:
    """Supervisor thresholds (GDAE defaults where GDAE has one)."""

    front_min_m: float = 0.62  # GDAE min_in
    front_half_angle_rad: float = math.radians(64.3)  # GDAE: beams 720/7 .. 6*720/7 of the front 180 deg
    side_min_m: float = 0.62  # GDAE side_min_in
    side_angles_rad: tuple[float, float] = (math.radians(38.6), math.radians(50.0))
    turn_speed: float = 1.0  # rad/s, GDAE's recovery turn
    narrow_speed: float = 0.3  # m/s, GDAE's squeeze speed
    contact_backoff_s: float = 1.0
    contact_backoff_speed: float = 0.1
    contact_turn_s: float = 1.0
    stuck_window_s: float = 40.0  # GDAE freeze_rate 400 iterations at 10 Hz
    stuck_std_m: float = 0.16  # GDAE stddev_threshold
    escape_s: float = 0.8  # GDAE: 8 steps
    escape_speed: float = 0.35
    escape_turn: float = 0.7
    brake_m_s2: float = 0.25  # below the firmware's 0.3 m/s^2 default deceleration
    brake_margin_m: float = 0.35  # from the laser: 0.21 m of robot ahead of the centre plus 0.14 m to spare
    v_max: float = 0.5
    w_max: float = 1.0
    accel_m_s2: float = 0.3  # the firmware's default ramp
    decel_m_s2: float = 0.6
    rot_accel_rad_s2: float = 2.0


@dataclass(frozen=True, slots=True)
class SafetyEvent:
    """One override of the policy's action."""

    stamp: float
    rule: str
    policy_action: tuple[float, float]
    command: tuple[float, float]


class SafetySupervisor:
    """Filters (v, w) each cycle; stateful (latches, manoeuvre timers, pose history)."""

    def __init__(self, params: SafetyParams = SafetyParams()) -> None:
        self.p = params
        self._turn_sign = 0.0
        self._manoeuvre: tuple[str, float, tuple[float, float]] | None = None  # rule, until, command
        self._history: deque[tuple[float, float, float]] = deque()
        self._last = (0.0, 0.0)
        self._last_t: float | None = None
        self.events: list[SafetyEvent] = []

    def filter(self, t: float, action: tuple[float, float], state: RobotState, scan: Scan | None,
               pose: tuple[float, float, float]) -> tuple[tuple[float, float], SafetyEvent | None]:
        """The command to send for the policy's ``action``, and the override event if one fired."""
        rule, command = self._rules(t, action, state, scan, pose)
        command = self._limit(t, command if rule else action)
        event = SafetyEvent(t, rule, (float(action[0]), float(action[1])), command) if rule else None
        if event is not None:
            self.events.append(event)
        return command, event

    # ------------------------------------------------------------------ rules
    def _rules(self, t: float, action: tuple[float, float], state: RobotState, scan: Scan | None,
               pose: tuple[float, float, float]) -> tuple[str, tuple[float, float]]:
        p = self.p
        self._remember(t, pose)
        if state.estop or not state.motors_enabled:
            self._manoeuvre = None
            return ("estop" if state.estop else "motors_disabled"), (0.0, 0.0)
        if state.stalled or state.bumped:
            side = self._open_side(scan)
            self._manoeuvre = ("contact_backoff", t + p.contact_backoff_s, (-p.contact_backoff_speed, 0.0))
            self._queued_turn = (t + p.contact_backoff_s + p.contact_turn_s, (0.0, side * p.turn_speed))
            return "contact", self._manoeuvre[2]
        if self._manoeuvre is not None:
            rule, until, cmd = self._manoeuvre
            if t < until:
                return rule, cmd
            self._manoeuvre = None
            if rule == "contact_backoff" and getattr(self, "_queued_turn", None):
                until2, cmd2 = self._queued_turn
                self._queued_turn = None
                self._manoeuvre = ("contact_turn", until2, cmd2)
                return "contact_turn", cmd2
        front, left, right, centre = self._sectors(scan)
        if left < p.side_min_m and right < p.side_min_m and centre >= p.front_min_m:
            return "narrow_passage", (min(p.narrow_speed, self._braking_speed(centre)), 0.0)
        if front < p.front_min_m:
            if self._turn_sign == 0.0:
                self._turn_sign = self._open_side(scan)
            return "front_obstacle", (0.0, self._turn_sign * p.turn_speed)
        self._turn_sign = 0.0
        if self._stuck(t):
            cmd = (0.0, p.escape_turn) if front < 2 * p.front_min_m else (p.escape_speed, 0.0)
            self._manoeuvre = ("stuck_escape", t + p.escape_s, cmd)
            self._history.clear()
            return "stuck", cmd
        cap = self._braking_speed(front)
        if action[0] > cap:
            return "braking_envelope", (cap, float(action[1]))
        return "", action

    def _braking_speed(self, free_ahead_m: float) -> float:
        """The fastest forward speed that still stops ``brake_margin_m`` short of a return ``free_ahead_m`` away."""
        room = max(0.0, free_ahead_m - self.p.brake_margin_m)
        return math.sqrt(2.0 * self.p.brake_m_s2 * room)

    def _sectors(self, scan: Scan | None) -> tuple[float, float, float, float]:
        """Nearest return in front, in the left and right side bands, and in the cone between them (m)."""
        if scan is None:
            return math.inf, math.inf, math.inf, math.inf
        a, r = scan.angles, np.where(scan.valid, scan.ranges, np.inf)
        lo, hi = self.p.side_angles_rad

        def nearest(mask: np.ndarray) -> float:
            sel = r[mask]
            return float(sel.min()) if sel.size else math.inf

        return (nearest(np.abs(a) <= self.p.front_half_angle_rad), nearest((a >= lo) & (a <= hi)),
                nearest((a <= -lo) & (a >= -hi)), nearest(np.abs(a) < lo))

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

    def _remember(self, t: float, pose: tuple[float, float, float]) -> None:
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
            up = abs(v) > abs(lv)
            dv = (p.accel_m_s2 if up else p.decel_m_s2) * dt
            v = min(max(v, lv - dv), lv + dv)
            dw = p.rot_accel_rad_s2 * dt
            w = min(max(w, lw - dw), lw + dw)
        self._last, self._last_t = (v, w), t
        return v, w
