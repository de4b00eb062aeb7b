"""The safety supervisor: every policy action passes through it before it reaches the motors.

It is independent of the policy and knows nothing of how the action was chosen. Rules, in order of
precedence (the first that fires decides; every override is reported with its reason):

1. **E-stop** (SIP FLAGS bit 5) or motors disabled by the robot: command zero.
2. **Contact** (a stall or bumper bit in the SIP): move straight away from it for ``contact_backoff_s``
   (back for a front bumper or a stall while going forward, forward for a rear bumper or a stall while
   reversing), then turn away for ``contact_turn_s``.
3. **Front obstacle** (GDAE's ``min_in``; *off by default*, ``front_min_m = 0``; 0.62 m is GDAE's value):
   when the policy asks to move forward but a return lies closer than ``front_min_m`` *on the arc the
   command would sweep*, stop and turn in place (toward the policy's own turn when it asks for one, else
   toward the side with more room), the direction latched until the way is free. The distance is the
   travel along the arc until the body polygon plus ``clearance_m`` meets a return, plus the body's
   ``front`` (so a wall ahead fires at the same range as with GDAE's centre-measured rule). Why off: with
   a policy trained on the polygon among 0.65-1.2 m doors, the rule fought it at every door it had to
   turn into, while the braking envelope below already keeps every forward arc stoppable. Measured in
   the embedded dry-run world: 212 s, 1,220 overrides and one contact with the rule on; 26.7 s, 10
   overrides and no contact with it off; on hospital_narrow and simple_rooms (12 tasks, IDLE) 12 of 12
   reached either way, SPL 0.74 against 0.755, in half the wall time.
4. **Braking envelope** (ours): forward speed is capped so that the robot's footprint plus ``clearance_m``
   can stop ``stop_margin_m`` short of the first return on its arc, with one ``latency_s`` of reaction and
   braking at ``brake_m_s2``. A reversal asked while the robot still rolls the other way is judged on that
   roll first (its turn steered as for a stop), then on the reversal: measured, judged on the reversal
   alone, a reverse creep asked at 0.15 m/s ahead let the nose coast into a door jamb. While it brakes
   with a turn asked, the firmware holds the turn rate and the path tightens into a spiral off the arc
   judged; where that spiral meets the band, the turn rate is scaled with the speed so the robot brakes
   along the judged arc (measured: a corner met a wall after 0.27 m of spiral from 0.4 m/s).
   **Movers**: a return from something moving (the mission flags them, :mod:`explorer.movers`: space
   the map had long seen free, or space a scan half a second older saw through) is taken as
   ``mover_margin_m`` nearer, so the robot slows for a person early enough that one walking on toward it
   while it brakes is not met (:func:`bring_movers_nearer`). Walls that grazing beams have worn away in
   the map are flagged by the map's test too: measured on hospital_narrow task 3 (no people), 7 % of
   returns, 1.2 % within 2 m, mostly grazing walls 3-7 m off; they only cap the speed toward them.
5. **Wedged** (ours): the policy has asked to move forward for ``wedge_s`` while the robot has neither
   moved ``wedge_progress_m`` nor turned ``wedge_turn_rad`` (the envelope holds it and the turn guard
   refuses the turn the policy wants): back straight off at ``creep_m_s`` for ``wedge_backoff_s``, on the
   mirrored sweep (so only as far as the room behind allows), or, with no room behind, turn for the same
   time toward the side that turns freer. Measured without it: a robot nosed into a door jamb, asking
   again and again for forward-left, stood 450 s of a 600 s mission, its command cycling between a
   small left turn the guard allowed and the right turn it substituted (two of the 40 generalisation
   buildings).
   **Turn held up** (ours): the policy has asked to turn one way, in place or on an arc, for ``wedge_s``
   while the robot has got neither ``turn_stall_progress_m`` from where the clock started nor
   ``wedge_turn_rad`` further that way (the turn guard below swings it back and forth, or creeps it to
   and fro): make room with up to two slow moves (a turn in place, an arc, a straight creep; each swept
   free before it is chosen) that leave the asked turn freest. Measured without it: three
   generalisation missions stood 370-400 s nosed into a corner or a T, two ending unreachable.
   **Held back** (ours): over ``held_s`` the robot has stayed within ``turn_stall_progress_m`` of where the
   clock started and the command sent refused the policy's forward motion in ``held_share`` of the
   cycles: drive the forward arc nearest the policy's last refused turn rate that is free for
   ``held_drive_s`` at ``held_speed_m_s`` and the stop after it, tried each cycle until one is. Blind to
   the direction the policy asks, so a policy that swings between a refused forward arc and a turn back
   cannot restart it. Measured without it: building_7000027 task 1 stood 50 s in the mouth of a 0.7 m
   passage, its heading swinging 92-116 deg while the way through at 86-94 deg was free, and the run
   ended unreachable.
6. **Stuck** (GDAE's freeze detection, in seconds rather than loop iterations): positions over the last
   ``stuck_window_s`` with a standard deviation under ``stuck_std_m`` in x and y: drive out straight, or,
   if that drive and its stop are not free, turn where a turn is free, for ``escape_s``.
7. **Turn blocked** (ours): every turn in place (``|v| <= min_forward_m_s``), the policy's and the
   supervisor's own (front obstacle, contact turn, stuck escape), is swept with the polygon over the angle
   the robot would turn in ``turn_window_s`` plus its braking at ``rot_accel_rad_s2``. If a corner would
   come within the clearance band of a return, the turn is slowed to the rate that can still stop within
   the free angle (down to ``min_turn_rad_s``: a turn toward a corner a few degrees away is progress, and
   refusing it outright left the robot trading a small turn for the opposite one, cycle after cycle),
   else refused: a ``creep_m_s`` straight move, forward if the envelope lets it go at that speed, else
   backward on the mirrored scan (the room the turn needs); else the opposite turn if that one is free (a
   latched turn, the front-obstacle direction or a manoeuvre's, is flipped with it); else a small move
   that frees the body, else zero. Creeping comes before the opposite turn because the policy asks for
   its turn again as soon as the opposite one frees it: at a hospital_section start the two took turns
   for 600 s. The command as finally sent (after the ramps and the envelope) is swept once
   more and its rotation cut to zero if it is still blocked: the robot may still be spinning the old way.
8. **Limits**: speed caps and per-cycle acceleration limits (applied to every output, overridden or not).
   Slowing down is never ramped here: the firmware's own deceleration does that, and a ramp in the host
   kept a robot rolling at 0.3 m/s into a wall after the policy had asked it to stop (measured).

The braking envelope is then applied once more, to the command as sent, at the speed the robot really
moves (SIP), on the arc it will follow.

Why a polygon, not a disc: the body is :attr:`SafetyParams.footprint`, the robot's own convex polygon
(:mod:`p3dx_driver.sim.footprint`, the same shape the emulator calls a collision and the planner leaves
room for). The P3-DX's turning centre sits forward of the body's middle: its rear corners are 0.37 m from
it, its front 0.21 m and its sides 0.2125 m. ARIA's 0.25 m disc (0.30 m with the band) let a turn in
place swing a rear corner into a wall 0.35 m behind the centre, while a 0.37 m disc would close every
door under 0.84 m. The polygon's swept area is right in both cases: a 0.65 m door leaves 0.1125 m beside
each side, more than the 0.03 m band (which must stay well under that: at 0.05 m the robot stood for
minutes at hospital_narrow's 0.65 m doors, lined up to a few centimetres), so it is passed at speed; a turn that
swings a corner into a wall is refused.

How the sweep is computed: poses are sampled along the arc of ``(v, w)`` every ``arc_step_m`` of travel
(for a turn in place, every ``arc_step_m`` of the farthest corner's travel) and every return is tested
against the polygon at every pose: one matrix product of the poses' edge lines with the points gives a
mitred distance (never more than the true one, so it over-flags only near the corners), and the first
flagged poses are confirmed with the exact signed distance. Only returns that can be met at all are
tested: a rotation about the arc's centre keeps every body point's distance to that centre, so they lie in
the annulus the body spans about it (for a straight move, the strip as wide as the body). An arc is looked
along for ``arc_horizon_m`` of travel or until the heading has turned ``arc_max_turn_rad``, whichever comes
first: a tight arc is nearly a turn in place, and the next cycles judge what lies beyond. About 0.2 ms a
cycle for a 720-beam scan in a corridor (0.75 ms when a blocked turn is replaced), on a slow shared core.

Only what the scanner sees is avoided: a 180 or 270 deg laser gives no returns behind the robot, so a turn
or a reverse is judged there on nothing (the bumpers and stall detection of rule 2 are the last line).

**Sonar** (last, as a second and independent source): the ring hears glass the laser passes through and
clutter below the scan plane. Each transducer's latest echo (kept ``sonar_max_age_s``, moved by the
odometry since) is spread over its 30 deg cone; the arcs near which the laser has no return within
``sonar_laser_gap_m`` are obstacles the laser misses, and the braking envelope is applied once more to the
command against them; an override this adds is the rule ``sonar``. An echo the laser explains is left to
the laser: a door jamb heard across a cone 0.26 m wide at 1 m would otherwise close a 0.7 m door.

Departure from GDAE, measured: GDAE judges the *raw* minimum range over +-64 deg, and forces a straight
squeeze at 0.3 m/s when both sides are within 0.62 m. On a 0.5 m-radius disc path that fires on every door
jamb the robot clears by 0.3 m: in simple_rooms (1.2 m doors) the raw rule overrode the policy in 1421 of
3676 cycles and the goal room was never entered. Here every distance is measured along the swept arc of
the robot's own footprint, so a jamb beside the path is not an obstacle and the narrow-passage rule is not
needed; a wall the arc meets is stopped for just as early. Points already inside the clearance band (the
robot passing a wall closely) shrink the band to the closest one's distance, so they block only motion
that would bring some return closer still.

Thresholds are GDAE's defaults (``GDAM_args``), converted from per-iteration to per-second where GDAE's
loop was unthrottled.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from p3dx_driver.lasers.scan import Scan
from p3dx_driver.params import KNOWN_ROBOTS
from p3dx_driver.robot import RobotState
from p3dx_driver.sim.footprint import Footprint
from p3dx_driver.sonar import SONAR_CONE_RAD

Pose2 = tuple[float, float, float]


def _p3dx_footprint() -> Footprint:
    return KNOWN_ROBOTS["p3dx-sh"].footprint


@dataclass(frozen=True, slots=True)
class SafetyParams:
    """Supervisor thresholds (GDAE defaults where GDAE has one)."""

    front_min_m: float = 0.0  # GDAE min_in (0.62 m from the centre along the arc); 0 switches the rule off (module notes)
    footprint: Footprint = field(default_factory=_p3dx_footprint)  # the body polygon (robot frame)
    clearance_m: float = 0.03  # kept from returns on top of the polygon: a 0.65 m door leaves 0.1125 m a side
    arc_horizon_m: float = 1.5  # how far along the commanded arc returns are looked for
    arc_step_m: float = 0.02  # sampling of the sweep: travel of the centre (arcs) or the farthest corner (turns)
    arc_max_turn_rad: float = math.pi / 2  # an arc is looked along until its heading has turned this much
    turn_speed: float = 1.0  # rad/s, GDAE's recovery turn
    min_forward_m_s: float = 0.02  # |v| up to this is a turn in place (swept as a rotation)
    turn_window_s: float = 0.5  # a turn in place is swept over this long at its rate, plus its braking
    creep_m_s: float = 0.1  # the straight move when no turn in place is free
    min_turn_rad_s: float = 0.3  # a blocked turn is slowed to what can stop in the free angle (>= 0.17 rad), down to this
    min_creep_m_s: float = 0.03  # boxed in (no turn, no creep keeps the band): the speed it inches at
    contact_backoff_s: float = 1.0
    contact_backoff_speed: float = 0.1
    contact_turn_s: float = 1.0
    wedge_s: float = 3.0  # asking to go forward this long without moving or turning: back off
    wedge_progress_m: float = 0.05
    wedge_turn_rad: float = 0.3
    wedge_backoff_s: float = 2.0  # at creep_m_s: 0.2 m, enough for the nose to turn clear of a jamb
    # A turn held up: the to and fro of the turn guard's creeps and the envelope's straightened arcs spans
    # up to 0.22 m (measured), so staying within this of where the clock started is no progress
    turn_stall_progress_m: float = 0.3
    # Held back: the policy's forward motion refused in this share of the cycles over ``held_s`` while the
    # robot stays within ``turn_stall_progress_m``: take the free arc nearest the policy's for ``held_drive_s``
    held_s: float = 8.0
    held_share: float = 0.25
    held_speed_m_s: float = 0.2
    held_drive_s: float = 2.0
    stuck_window_s: float = 40.0  # GDAE freeze_rate 400 iterations at 10 Hz
    stuck_std_m: float = 0.16  # GDAE stddev_threshold
    escape_s: float = 0.8  # GDAE: 8 steps
    escape_speed: float = 0.35
    escape_turn: float = 0.7
    brake_m_s2: float = 0.25  # below the firmware's 0.3 m/s^2 default deceleration
    latency_s: float = 0.2  # one SIP cycle to act, one for the firmware to start braking
    stop_margin_m: float = 0.05
    # A return from space the map had long seen free (a person walking) is taken as this much nearer (m):
    # it may walk on toward the robot while the robot brakes (module notes)
    mover_margin_m: float = 0.5
    steer_tolerance_m_s: float = 0.05  # the robot's speed may exceed an arc's braking cap by this before steering
    v_max: float = 0.5
    w_max: float = 1.0
    # The sonar, a second source for what the laser does not see (module notes): an echo stays in play
    # this long (a transducer fires every 320 ms), and counts only where no laser return lies within
    # ``sonar_laser_gap_m`` of its arc (there the laser has it already, and a door jamb heard across a
    # 30 deg cone would close the door); 0 switches the sonar off
    sonar_max_age_s: float = 0.5
    sonar_laser_gap_m: float = 0.15
    accel_m_s2: float = 0.3  # the firmware's default ramp
    rot_accel_rad_s2: float = 2.0  # also the rotational braking a turn in place is swept with


@dataclass(slots=True)
class _HeldClock:
    """The held-back rule's clock: where and when it started, the cycles since, those in which the
    policy's forward motion was refused, and the turn it asked for in the last of them."""

    since: float
    x: float
    y: float
    cycles: int = 0
    refused: int = 0
    asked_w: float = 0.0


@dataclass(frozen=True, slots=True)
class SafetyEvent:
    """One override of the policy's action."""

    stamp: float
    rule: str
    policy_action: tuple[float, float]
    command: tuple[float, float]


#: How much free turn (rad) in the asked direction :meth:`SafetySupervisor._make_room` aims for: a
#: third of a turn gets the robot going; if it needs more, the next stall frees the rest.
_ROOM_TO_TURN_RAD = 2.0 * math.pi / 3.0
#: The rule of a cycle where the sonar heard, in the path, what the laser did not see (glass, low clutter).
SONAR = "sonar"

#: Points spread over a sonar echo's arc (its 30 deg cone at the echo's range).
SONAR_ARC_POINTS = 7


class SonarEchoes:
    """The latest echo of each transducer, kept with the odometric pose it was heard at, so that the
    robot's motion since is allowed for (a transducer is heard again only every 320 ms)."""

    def __init__(self, max_age_s: float) -> None:
        self.max_age_s = max_age_s
        #: number -> (t, odometric x, y, yaw at the echo, transducer x, y, heading, range)
        self._latest: dict[int, tuple[float, float, float, float, float, float, float, float]] = {}

    def add(self, state: RobotState) -> None:
        """The SIP's readings: an echo replaces the transducer's last one, no echo clears it."""
        for r in state.sonar:
            if math.isfinite(r.range_m):
                self._latest[r.number] = (state.stamp, state.x, state.y, state.yaw, r.x_m, r.y_m, r.heading_rad,
                                          r.range_m)
            else:
                self._latest.pop(r.number, None)

    def unseen_points(self, state: RobotState, laser_points: np.ndarray, gap: float) -> np.ndarray:
        """(N, 2) robot-frame points on the arcs of the fresh echoes that no laser return lies near."""
        fresh = [e for e in self._latest.values() if state.stamp - e[0] <= self.max_age_s]
        if not fresh:
            return np.zeros((0, 2))
        e = np.array(fresh)  # t, x, y, yaw (odometry at the echo), sx, sy, sth (transducer), range
        spread = np.linspace(-0.5 * SONAR_CONE_RAD, 0.5 * SONAR_CONE_RAD, SONAR_ARC_POINTS)
        bearing = e[:, 6:7] + spread[None, :]
        arc_x = e[:, 4:5] + e[:, 7:8] * np.cos(bearing)  # in the robot frame of the echo
        arc_y = e[:, 5:6] + e[:, 7:8] * np.sin(bearing)
        c0, s0 = np.cos(e[:, 3:4]), np.sin(e[:, 3:4])  # to odometry, then into the robot frame now
        ox, oy = e[:, 1:2] + c0 * arc_x - s0 * arc_y, e[:, 2:3] + s0 * arc_x + c0 * arc_y
        c, s_ = math.cos(state.yaw), math.sin(state.yaw)
        dx, dy = ox - state.x, oy - state.y
        pts = np.stack([c * dx + s_ * dy, -s_ * dx + c * dy], axis=-1)  # (E, K, 2)
        if len(laser_points):
            near = np.abs(pts.reshape(-1, 1, 2).view(np.complex128)[:, 0, :]
                          - np.ascontiguousarray(laser_points, dtype=np.float64).view(np.complex128).ravel()[None, :])
            seen = (near.min(axis=1) <= gap).reshape(pts.shape[:2]).any(axis=1)
            pts = pts[~seen]
        return pts.reshape(-1, 2)


#: The rule of a cycle where the robot rolls too fast to stop on any arc at the SETA ramp: the command is
#: (0, 0) and the mission sends it as ESTOP, the firmware's stop at its maximum deceleration.
HARD_STOP = "hard_stop"
#: The ARCOS server-information cycle (s): a command holds until the next SIP's cycle sends another.
SIP_CYCLE_S = 0.1
Move = tuple[float, float, float]  # a constant command held for a while: v (m/s), w (rad/s), seconds


@functools.lru_cache(maxsize=8)
def _room_moves(creep: float, turn: float) -> tuple[tuple[Move | None, ...], tuple[Move | None, ...]]:
    """The first and the second of :meth:`SafetySupervisor._make_room`'s two moves, at the creep speed
    ``creep`` (m/s) and the turn rate ``turn`` (rad/s).

    First: none; turns in place of 30, 60, 90 deg either way; arcs ahead or back, either way, of radius
    ``creep / turn`` (0.2 m at the defaults) turning 30 or 60 deg, or of radius 0.6 m over 0.2 or 0.4 m
    (a wall along one side nearer than the rear corners swing is left only on an arc of 0.55 m or more).
    Second: none, or a straight creep of 0.1, 0.2 or 0.3 m ahead or back.
    """
    first: tuple[Move | None, ...] = (
        (None,)
        + tuple((0.0, s * turn, k * (math.pi / 6) / turn) for k in (1, 2, 3) for s in (1.0, -1.0))
        + tuple((v, s * turn, k * (math.pi / 6) / turn) for k in (1, 2) for v in (creep, -creep) for s in (1.0, -1.0))
        + tuple((v, s * creep / 0.6, d / creep) for d in (0.2, 0.4) for v in (creep, -creep) for s in (1.0, -1.0)))
    second: tuple[Move | None, ...] = (
        (None,) + tuple((v, 0.0, d / creep) for d in (0.1, 0.2, 0.3) for v in (creep, -creep)))
    return first, second


def _move_effort(move: Move, circumradius: float) -> float:
    """How far (m) a move carries the body's farthest corner, about: its travel plus its turn at the
    circumradius."""
    v, w, seconds = move
    return abs(v) * seconds + abs(w) * seconds * circumradius


def scan_points_in_robot(scan: Scan, laser_mount: Pose2) -> np.ndarray:
    """(N, 2) returns of ``scan`` in the robot frame (x ahead, y left), no-return beams left out."""
    valid = scan.valid
    a, r = np.asarray(scan.angles)[valid], np.asarray(scan.ranges)[valid]
    mx, my, mth = laser_mount
    return np.stack([mx + r * np.cos(a + mth), my + r * np.sin(a + mth)], axis=-1)


def bring_movers_nearer(points: np.ndarray, movers: np.ndarray, margin: float, keep_out: float) -> np.ndarray:
    """``points`` (N, 2, robot frame) with each one flagged in ``movers`` moved ``margin`` toward the
    turning centre, but never to within ``keep_out`` of it (nor nearer than it was).

    Why: the braking envelope stops the robot short of where a return is now; a person walking toward it
    closes the gap while it brakes (at the firmware's 0.3 m/s^2, 1.7 s from 0.5 m/s). Measured: two of the
    three generalisation contacts were a walker coming head on at 0.95 m/s while the robot ran at 0.5 m/s,
    the envelope firing at 0.84 m and the robot still rolling when the walker stopped for it. Kept out of
    the body's reach (its circumradius plus the band), a moved point never shrinks the clearance band nor
    blocks a turn in place: only the speed toward it is cut.
    """
    out = np.array(points, dtype=np.float64, copy=True)
    if not movers.any():
        return out
    q = out[movers]
    d = np.hypot(q[:, 0], q[:, 1])
    nearer = np.maximum(d - margin, np.minimum(d, keep_out + 1e-3))
    out[movers] = q * (nearer / np.maximum(d, 1e-9))[:, None]
    return out


# ---------------------------------------------------------------------- swept polygon
# Points and poses are complex numbers here (x + iy; a heading is e^{i theta}): a rigid motion of a whole
# set is then one multiply, and a complex array viewed as float64 is its (x, y) pairs, free.


@dataclass(frozen=True, eq=False)
class _Body:
    """A footprint's edge lines, prepared once: for a body-frame point q (M, 2), ``q @ normals - offsets``
    is its distance outside each edge's line (M, K) and ``q @ tangents - starts`` its position along each
    edge, 0 at the edge's first vertex and ``lengths`` at its last."""

    footprint: Footprint
    normals_c: np.ndarray  # (K,) complex outward unit normals
    normals: np.ndarray  # (2, K)
    offsets: np.ndarray  # (K,)
    tangents: np.ndarray  # (2, K)
    starts: np.ndarray  # (K,)
    lengths: np.ndarray  # (K,)
    half_width: float


@functools.lru_cache(maxsize=16)
def _body(footprint: Footprint) -> _Body:
    v = footprint.vertices
    e = np.roll(v, -1, axis=0) - v
    lengths = np.hypot(e[:, 0], e[:, 1])
    t = e / lengths[:, None]
    n = np.stack([t[:, 1], -t[:, 0]], axis=-1)  # outward for counter-clockwise vertices
    return _Body(footprint, n[:, 0] + 1j * n[:, 1], np.ascontiguousarray(n.T), (n * v).sum(axis=1),
                 np.ascontiguousarray(t.T), (t * v).sum(axis=1), lengths, footprint.half_width)


@functools.lru_cache(maxsize=16)
def _mirrored(footprint: Footprint) -> Footprint:
    """The footprint with ahead and behind swapped (x -> -x): the body as seen when reversing."""
    return Footprint(footprint.vertices * np.array([-1.0, 1.0]))


def _signed_distance(body: _Body, q: np.ndarray) -> np.ndarray:
    """(M,) signed distance of body-frame points q (M, 2) to the polygon, negative inside: the same as
    :meth:`Footprint.signed_distance`, in fewer array passes (it runs on the control path)."""
    h = q @ body.normals - body.offsets
    h_max = h.max(axis=1)  # inside a convex polygon, the signed distance is the largest edge-line distance
    u = q @ body.tangents - body.starts
    beyond = u - np.minimum(np.maximum(u, 0.0), body.lengths)  # past either end of the edge
    return np.where(h_max <= 0.0, h_max, np.sqrt((h * h + beyond * beyond).min(axis=1)))


def _within(body: _Body, q: np.ndarray, band: float) -> np.ndarray:
    """Bool (M,): is the signed distance of body-frame points q (M, 2) under ``band``?"""
    h = q @ body.normals - body.offsets
    h_max = h.max(axis=1)
    if band <= 0.0:
        return h_max < band
    u = q @ body.tangents - body.starts
    beyond = u - np.minimum(np.maximum(u, 0.0), body.lengths)
    return (h_max <= 0.0) | ((h * h + beyond * beyond).min(axis=1) < band * band)


def _first_contact(pc: np.ndarray, heading: np.ndarray, position: np.ndarray, body: _Body, band: float) -> int:
    """Index of the first pose (heading e^{i theta} (S,), position (S,), complex) at which one of the
    points ``pc`` (N,) complex, start frame) lies closer than ``band`` to the body, or -1.

    A mitred test first, for all poses and points in one product of the poses' edge lines with the
    points: the largest edge-line distance, never more than the true distance, so it over-flags only near
    the corners. The flagged pairs are then confirmed in pose order with the exact distance.
    """
    if pc.size == 0 or heading.size == 0:
        return -1
    rot = np.multiply.outer(heading, body.normals_c)  # (S, K) edge normals in the start frame
    n_poses, k = rot.shape
    lines = rot.view(np.float64).reshape(n_poses * k, 2)
    b = (rot * np.conj(position)[:, None]).real + body.offsets
    pts = pc.view(np.float64).reshape(-1, 2)
    mitred = (lines @ pts.T - b.reshape(-1, 1)).reshape(n_poses, k, -1).max(axis=1)  # (S, N)
    flagged = mitred < band
    rows = np.flatnonzero(flagged.any(axis=1))
    if rows.size == 0 or band <= 0.0:
        return int(rows[0]) if rows.size else -1  # inside the polygon the mitred distance is exact
    start, chunk = 0, 1  # the first flagged pose is nearly always a true contact: confirm it alone first
    while start < rows.size:
        rr = rows[start:start + chunk]
        start, chunk = start + chunk, 2 * chunk
        bj, bn = np.nonzero(flagged[rr])
        j = rr[bj]
        q = (pc[bn] - position[j]) * np.conj(heading[j])
        hit = _within(body, q.view(np.float64).reshape(-1, 2), band)
        if hit.any():
            return int(j[hit].min())
    return -1


class _Sweep:
    """The returns of one scan that can matter, and the clearance band for them, prepared once a cycle.

    The band is the clearance shrunk to just under the smallest current signed distance of a return,
    so that a return already inside the band (a wall passed closely) blocks only motion that brings one
    closer.
    """

    def __init__(self, points: np.ndarray, footprint: Footprint, clearance: float, reach: float) -> None:
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        pc = pts.view(np.complex128).ravel()
        d = np.abs(pc)
        r = footprint.circumradius
        keep = d <= reach + r + max(clearance, 0.0)
        self.pc, self.dist = pc[keep], d[keep]
        self.body = _body(footprint)
        self.radius = r
        self.band = clearance
        near = self.dist <= r + clearance
        if near.any():
            sd = _signed_distance(self.body, self.pc[near].view(np.float64).reshape(-1, 2))
            self.band = min(clearance, float(sd.min()) - 1e-3)
        self._memo: dict[tuple, float] = {}
        self._mirror: _Sweep | None = None

    def mirrored(self) -> _Sweep:
        """The same returns and band with ahead and behind swapped, and the mirrored body (reversing)."""
        if self._mirror is None:
            m = _Sweep.__new__(_Sweep)
            m.pc, m.dist, m.radius, m.band = -np.conj(self.pc), self.dist, self.radius, self.band
            m.body = _body(_mirrored(self.body.footprint))
            m._memo, m._mirror = {}, self
            self._mirror = m
        return self._mirror

    def free_arc(self, v: float, w: float, horizon: float, step: float, max_turn: float) -> float:
        """Travel (m) along the arc of ``(v, w)``, v > 0, before the body meets the band, rounded down to
        a sample; ``horizon`` if nothing is met within ``horizon`` of travel or ``max_turn`` of heading."""
        k = w / v
        straight = abs(k) < 1e-9
        key = ("arc", 0.0 if straight else k, horizon, step, max_turn)
        if key in self._memo:
            return self._memo[key]
        length = horizon if straight else min(horizon, max_turn / abs(k))
        s = step * np.arange(1, int(length / step + 1e-9) + 1)
        pc, m = self.pc, max(self.band, 0.0) + 1e-9
        vert = self.body.footprint.vertices
        if straight:
            heading, position = np.ones(s.size, dtype=np.complex128), s.astype(np.complex128)
            x, y = pc.real, pc.imag
            near = ((y >= vert[:, 1].min() - m) & (y <= vert[:, 1].max() + m)
                    & (x >= vert[:, 0].min() - m) & (x <= length + vert[:, 0].max() + m))
        else:
            heading = np.exp(1j * k * s)
            position = (heading - 1.0) * (-1j / k)
            # A constant (v, w) is a rotation about the centre (0, 1/k): every body point keeps its
            # distance to it, so only returns in the annulus the body spans about it can be met, and only
            # those within reach of the arc's middle.
            icc = 1j / k
            rho = np.abs(pc - icc)
            spans = np.abs(vert[:, 0] + 1j * vert[:, 1] - icc)
            rho_min = 1.0 / abs(k) - self.body.half_width  # the icc is on the y axis: no body point is nearer
            mid = (np.exp(0.5j * k * length) - 1.0) * (-1j / k)
            near = ((rho >= rho_min - m) & (rho <= float(spans.max()) + m)
                    & (np.abs(pc - mid) <= 0.5 * length + self.radius + m))
        j = _first_contact(pc[near], heading, position, self.body, self.band)
        free = horizon if j < 0 else float(j * step)
        self._memo[key] = free
        return free

    def path_hits(self, heading: np.ndarray, position: np.ndarray) -> bool:
        """Does the body, at any of the poses (heading e^{i theta}, position; complex, start frame), come
        within the band of a return? For motions that are neither an arc nor a turn in place."""
        reach = float(np.abs(position).max()) if position.size else 0.0
        pc = self.pc[self.dist <= reach + self.radius + max(self.band, 0.0) + 1e-9]
        return _first_contact(pc, heading, position, self.body, self.band) >= 0

    def free_turn(self, direction: float, max_angle: float, step: float) -> float:
        """Angle (rad, >= 0) the robot can turn in place toward ``direction`` (its sign) before the body
        meets the band, rounded down to a sample; ``max_angle`` if nothing is met that far. ``step`` is the
        farthest corner's travel between samples."""
        if max_angle <= 0.0:
            return 0.0
        key = ("turn", math.copysign(1.0, direction), max_angle, step)
        if key in self._memo:
            return self._memo[key]
        pc = self.pc[self.dist <= self.radius + max(self.band, 0.0) + 1e-9]
        n = max(1, math.ceil(max_angle * self.radius / step))
        heading = np.exp(1j * math.copysign(max_angle / n, direction) * np.arange(1, n + 1))
        j = _first_contact(pc, heading, np.zeros(n, dtype=np.complex128), self.body, self.band)
        free = max_angle if j < 0 else max_angle * j / n
        self._memo[key] = free
        return free


def free_arc_length(points: np.ndarray, v: float, w: float, footprint: Footprint, clearance: float,
                    horizon: float, step: float, max_turn: float = math.pi / 2) -> float:
    """How far (m of travel) the robot can follow the arc of ``(v, w)``, v > 0, before its ``footprint``
    plus ``clearance`` reaches a point of ``points`` (robot frame); ``horizon`` if nothing is met within
    ``horizon`` of travel or ``max_turn`` rad of heading change.

    When something is already closer than ``clearance`` to the body, the band shrinks to that distance for
    every point, so passing a wall closely stays allowed while getting any closer to anything is not. Pure;
    the arc is sampled every ``step`` and the result rounded down to a sample.
    """
    return _Sweep(points, footprint, clearance, horizon).free_arc(v, w, horizon, step, max_turn)


def free_turn_angle(points: np.ndarray, w: float, footprint: Footprint, clearance: float,
                    max_angle: float, step: float) -> float:
    """How far (rad) the robot can turn in place toward the sign of ``w`` before its ``footprint`` plus
    ``clearance`` reaches a point of ``points`` (robot frame); ``max_angle`` if nothing is met. The band
    shrinks as in :func:`free_arc_length`; ``step`` is the farthest corner's travel between samples."""
    return _Sweep(points, footprint, clearance, 0.0).free_turn(w, max_angle, step)


class SafetySupervisor:
    """Filters (v, w) each cycle; stateful (latches, manoeuvre timers, pose history)."""

    def __init__(self, params: SafetyParams = SafetyParams(), laser_mount: Pose2 = (0.0, 0.0, 0.0)) -> None:
        self.p = params
        self.laser_mount = laser_mount
        self._turn_sign = 0.0
        self._creep_sign = 0.0
        self._manoeuvre: tuple[str, float, tuple[float, float]] | None = None  # rule, until, command
        self._queued: list[tuple[str, float, tuple[float, float]]] = []  # rule, seconds, command: steps to come
        self._history: deque[tuple[float, float, float]] = deque()  # t, x, y relative to _ref
        self._progress: tuple[float, float, float, float] | None = None  # t, x, y, yaw of the last progress
        self._turn_progress: tuple[float, float, float, float, float] | None = None  # t, x, y, yaw, sign
        self._held: _HeldClock | None = None
        self._ref, self._sums, self._updates = (0.0, 0.0), [0.0, 0.0, 0.0, 0.0], 0
        self._last = (0.0, 0.0)
        self._last_t: float | None = None
        self._hard_stop = False  # this cycle: no arc is stoppable at the SETA ramp (see filter)
        self.events: list[SafetyEvent] = []
        self.sonar = SonarEchoes(params.sonar_max_age_s)

    @property
    def mover_reach_m(self) -> float:
        """How far from the centre (m) a return can still matter once brought ``mover_margin_m`` nearer:
        the sweep looks at returns within the arc horizon plus the body and its band. Farther returns
        need no mover flag."""
        return self.p.arc_horizon_m + self.mover_keep_out_m + self.p.mover_margin_m

    @property
    def mover_keep_out_m(self) -> float:
        """How near the centre (m) a flagged return is never brought (:func:`bring_movers_nearer`): the
        body's reach and its band, so a flag never blocks a turn in place. Nearer returns need no flag."""
        return self.p.footprint.circumradius + self.p.clearance_m

    def filter(self, t: float, action: tuple[float, float], state: RobotState, scan: Scan | None,
               pose: Pose2, movers: np.ndarray | None = None) -> tuple[tuple[float, float], SafetyEvent | None]:
        """The command to send for the policy's ``action``, and the override event if one fired.

        ``movers``: bool, one per return of :func:`scan_points_in_robot` (``scan``'s valid beams), true
        where the return comes from something moving (:mod:`explorer.movers`); those are brought
        ``mover_margin_m`` nearer (:func:`bring_movers_nearer`).

        The braking envelope is applied last, to the command as it will be sent and at the speed the robot
        is really moving (the SIP's), so neither a ramp limit nor a policy that has just asked to stop while
        the robot still rolls can carry it into a wall; then a turn in place as sent is swept once more.
        """
        p = self.p
        points = scan_points_in_robot(scan, self.laser_mount) if scan is not None else np.zeros((0, 2))
        if movers is not None and p.mover_margin_m > 0:
            points = bring_movers_nearer(points, movers, p.mover_margin_m, self.mover_keep_out_m)
        sweep = _Sweep(points, p.footprint, p.clearance_m, p.arc_horizon_m)
        self._hard_stop = False
        rule, command = self._rules(t, action, state, scan, sweep, pose)
        request, blocked = self._guard_turn(command if rule else action, state, sweep,
                                            front_blocked=rule in ("front_obstacle", "contact_turn"))
        if blocked:
            self._relatch(rule, request)
            rule = "turn_blocked"
        command = self._limit(t, request)
        guarded = self._envelope(command, state, sweep)
        if guarded != command and not rule:
            rule = "braking_envelope"
        v, w = guarded
        if abs(v) <= p.min_forward_m_s and w != 0.0 and self._turn_blocked(sweep, w, state):
            # The command as sent is a blocked turn in place (the envelope took its speed, or a ramp or the
            # SIP's rate left it turning the blocked way): what replaces such a turn, with the front taken
            # as blocked. Stopping it was not enough: a policy asking again and again to go forward and
            # turn into a wall held the robot for 525 s in a hospital_narrow doorway.
            alt, _ = self._guard_turn((0.0, w), state, sweep, front_blocked=True)
            alt = self._envelope(alt, state, sweep)
            if alt[1] != 0.0 and abs(alt[0]) <= p.min_forward_m_s and self._turn_blocked(sweep, alt[1], state):
                alt = (alt[0], 0.0)
            guarded, rule = alt, "turn_blocked"
        if self._hard_stop:
            guarded, rule = (0.0, 0.0), HARD_STOP
        elif p.sonar_max_age_s > 0:
            self.sonar.add(state)
            heard = self.sonar.unseen_points(state, points, p.sonar_laser_gap_m)
            if len(heard):
                by_sonar = self._envelope(guarded, state, _Sweep(heard, p.footprint, p.clearance_m, p.arc_horizon_m))
                if by_sonar != guarded:
                    guarded, rule = by_sonar, SONAR
        self._count_held(t, action, guarded, pose)
        self._last, self._last_t = guarded, t
        event = SafetyEvent(t, rule, (float(action[0]), float(action[1])), guarded) if rule else None
        if event is not None:
            self.events.append(event)
        return guarded, event

    # ------------------------------------------------------------------ rules
    def _rules(self, t: float, action: tuple[float, float], state: RobotState, scan: Scan | None,
               sweep: _Sweep, pose: Pose2) -> tuple[str, tuple[float, float]]:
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
            self._queued = [("contact_turn", p.contact_turn_s, (0.0, side * p.turn_speed))]
            return "contact", self._manoeuvre[2]
        if self._manoeuvre is not None:
            rule, until, cmd = self._manoeuvre
            if t < until:
                return rule, cmd
            self._manoeuvre = None
            if self._queued:
                rule, seconds, cmd = self._queued.pop(0)
                self._manoeuvre = (rule, t + seconds, cmd)
                return rule, cmd
        v, w = float(action[0]), float(action[1])
        if self._wedged(t, v, pose):
            back = self._free(sweep, p.creep_m_s, 0.0, reverse=True)
            if self._braking_speed(back) >= p.creep_m_s:
                cmd = (-p.creep_m_s, 0.0)
            else:
                left = sweep.free_turn(1.0, math.pi / 2, p.arc_step_m)
                right = sweep.free_turn(-1.0, math.pi / 2, p.arc_step_m)
                cmd = (0.0, 0.5 * p.turn_speed * (1.0 if left >= right else -1.0))
            self._manoeuvre = ("wedged", t + p.wedge_backoff_s, cmd)
            self._progress = None
            return "wedged", cmd
        if self._turn_stalled(t, v, w, pose):
            self._turn_progress = None
            steps = self._make_room(sweep, w)
            if steps:
                (rule, seconds, cmd), self._queued = steps[0], steps[1:]
                self._manoeuvre = (rule, t + seconds, cmd)
                return rule, cmd
        if v > p.min_forward_m_s and self._free(sweep, v, w) + p.footprint.front < p.front_min_m:
            if self._turn_sign == 0.0:
                self._turn_sign = math.copysign(1.0, w) if abs(w) > 0.1 else self._open_side(scan)
            return "front_obstacle", (0.0, self._turn_sign * p.turn_speed)
        self._turn_sign = 0.0
        if self._held_back(t):
            # Tried every cycle until one is free: the policy's swings pass headings where one is.
            cmd = self._nearest_free_arc(sweep, self._held.asked_w)
            if cmd is not None:
                self._held = None
                self._manoeuvre = ("held_back", t + p.held_drive_s, cmd)
                return "held_back", cmd
        if self._stuck(t):
            cmd = self._escape(sweep)
            self._manoeuvre = ("stuck_escape", t + p.escape_s, cmd)
            self._history.clear()
            return "stuck", cmd
        return "", action

    def _escape(self, sweep: _Sweep) -> tuple[float, float]:
        """GDAE's freeze escape: straight out if the whole drive and the stop after it are free, else a
        turn in place toward the side it is free to, else straight all the same (the envelope lets it go
        as far as is free).

        Why not GDAE's test (turn when the front is within twice its front threshold): that rule is off
        here, and tied to it every escape drove straight; one at a wall 0.3 m ahead moved 0.09 m before
        the envelope stopped it, eight times over 300 s, the policy's turn chattering left and right in
        between (building_7000038 task 1). Turning only where the turn is free keeps the old way out of a
        wedge whose every turn is blocked (building_7000027 task 1 stood 150 s that way)."""
        p = self.p
        drive = p.escape_speed * p.escape_s
        if self._braking_speed(self._free(sweep, p.escape_speed, 0.0) - drive) >= p.escape_speed:
            return (p.escape_speed, 0.0)
        angle = p.escape_turn * p.escape_s
        for side in (1.0, -1.0):
            if sweep.free_turn(side, angle, p.arc_step_m) >= angle:
                return (0.0, side * p.escape_turn)
        return (p.escape_speed, 0.0)

    def _guard_turn(self, command: tuple[float, float], state: RobotState, sweep: _Sweep, *,
                    front_blocked: bool = False) -> tuple[tuple[float, float], bool]:
        """``command``, or what replaces it when it is a turn in place that would bring the body within
        the clearance band of a return (and True then): the same turn slowed to what stops in the free
        angle, else a straight creep (forward if the envelope lets it go at ``creep_m_s``, else backward;
        the direction latched while it lasts), else the opposite turn, else :meth:`_unwedge`.

        When the turn was itself the answer to a blocked front (``front_blocked``: a front obstacle or a
        contact), the creep goes backward first: creeping on toward what the front rule stopped for, in a
        doorway too tight to turn in, had the policy and the supervisor take turns for minutes (measured
        in the embedded dry-run world)."""
        p = self.p
        v, w = float(command[0]), float(command[1])
        if abs(v) > p.min_forward_m_s or w == 0.0 or not self._turn_blocked(sweep, w, state):
            self._creep_sign = 0.0
            return command, False
        slow = self._stoppable_turn_rate(sweep, w)
        if slow >= p.min_turn_rad_s:
            return (0.0, math.copysign(min(slow, abs(w)), w)), True
        order = ([self._creep_sign] if self._creep_sign else []) + ([-1.0, 1.0] if front_blocked else [1.0, -1.0])
        for sign in order:
            free = self._free(sweep, p.creep_m_s, 0.0, reverse=sign < 0)
            if self._braking_speed(free) >= p.creep_m_s:
                self._creep_sign = sign
                return (sign * p.creep_m_s, 0.0), True
        self._creep_sign = 0.0
        if not self._turn_blocked(sweep, -w, state):
            return (0.0, -w), True
        return self._unwedge(sweep), True

    def _unwedge(self, sweep: _Sweep) -> tuple[float, float]:
        """Boxed in: no turn and no creep keeps the band. Of a few slow moves (inching ahead or back,
        turning a little, both), the one whose end pose leaves the nearest return farthest from the body,
        if that is farther than now; else zero. Measured without it: a robot wedged across a
        hospital_narrow doorway stood for 525 s."""
        p = self.p
        points = sweep.pc.view(np.float64).reshape(-1, 2)
        if len(points) == 0:
            return (0.0, 0.0)
        now = float(_signed_distance(sweep.body, points).min())
        best, best_d = (0.0, 0.0), now + 1e-3
        dt = 0.3
        for v in (0.0, p.min_creep_m_s, -p.min_creep_m_s):
            for w in (0.0, 0.3, -0.3):
                if v == 0.0 and w == 0.0:
                    continue
                th = w * dt
                x, y = (v * dt, 0.0) if w == 0.0 else (v / w * math.sin(th), v / w * (1.0 - math.cos(th)))
                c, s_ = math.cos(th), math.sin(th)
                rel = points - (x, y)
                body = np.stack([c * rel[:, 0] + s_ * rel[:, 1], -s_ * rel[:, 0] + c * rel[:, 1]], axis=-1)
                d = float(_signed_distance(sweep.body, body).min())
                if d > best_d:
                    best, best_d = (v, w), d
        return best

    def _relatch(self, rule: str, request: tuple[float, float]) -> None:
        """A latched turn that was flipped stays flipped: the front-obstacle direction, or a manoeuvre's."""
        w = request[1]
        if request[0] != 0.0 or w == 0.0:
            return  # a creep or a stop: the latched turn is tried again next cycle
        if rule == "front_obstacle":
            self._turn_sign = math.copysign(1.0, w)
        elif self._manoeuvre is not None and self._manoeuvre[0] == {"stuck": "stuck_escape"}.get(rule, rule):
            self._manoeuvre = (self._manoeuvre[0], self._manoeuvre[1], (0.0, w))

    def _turn_blocked(self, sweep: _Sweep, w: float, state: RobotState) -> bool:
        """Would turning in place at ``w`` (or faster, at the rate the SIP reports, if it turns that way
        already) for ``turn_window_s`` and then braking bring the body within the band of a return?"""
        p = self.p
        rate = abs(w)
        if state.w * w > 0:
            rate = max(rate, abs(state.w))
        angle = rate * p.turn_window_s + rate * rate / (2.0 * p.rot_accel_rad_s2)
        return sweep.free_turn(w, angle, p.arc_step_m) < angle

    def _stoppable_turn_rate(self, sweep: _Sweep, w: float) -> float:
        """The fastest rate (rad/s) of a turn in place toward the sign of ``w`` that can run for
        ``turn_window_s`` and brake at ``rot_accel_rad_s2`` within the angle that is free that way (the
        rotational twin of :meth:`_braking_speed`)."""
        p = self.p
        a, window = p.rot_accel_rad_s2, p.turn_window_s
        reach = abs(w) * window + w * w / (2.0 * a)
        free = sweep.free_turn(w, reach, p.arc_step_m)
        return a * (-window + math.sqrt(window * window + 2.0 * free / a))

    def _envelope(self, command: tuple[float, float], state: RobotState, sweep: _Sweep) -> tuple[float, float]:
        """``command`` with its speed capped by the braking envelope on the arc the robot will follow.

        When the robot is already too fast for that arc (it cannot stop on it in time, whatever is
        commanded), the turn rate is changed too: to the nearest of a few candidates on whose arc it can
        still stop, else to the one whose arc stays free longest. Braking while turning into a wall is how
        a stop-and-turn at speed became a collision (measured in simple_rooms).
        Reversing is judged the same way on the mirrored scan and body: moving back at (v, w) is moving
        forward at (-v, -w) with ahead and behind swapped.
        """
        v, w = command
        if abs(state.v) > self.p.min_forward_m_s and state.v * v < 0:
            # A reversal asked while the robot still rolls the other way: it rolls on until the firmware
            # has braked it, so that roll is judged first (its turn steered as for a stop), then the
            # reversal itself. Measured: judged on the reversal alone, a reverse creep asked at 0.15 m/s
            # ahead let the nose coast into a door jamb (building_7000035).
            w = self._envelope_one_way((0.0, w), state, sweep)[1]
        return self._envelope_one_way((v, w), state, sweep)

    def _envelope_one_way(self, command: tuple[float, float], state: RobotState,
                          sweep: _Sweep) -> tuple[float, float]:
        """:meth:`_envelope` for one direction of travel: the command's, or the robot's for a stop."""
        v, w = command
        sign = 1.0 if v > 0 or (v == 0 and state.v >= 0) else -1.0
        moving = max(sign * v, sign * state.v)
        if moving <= 0:
            return command
        reverse = sign < 0

        def cap_for(c: float) -> float:
            # The turn rate changes no faster than the firmware ramps it, so until the robot has turned as
            # commanded it follows something between its present arc and the commanded one: both must be
            # stoppable (measured: a 0.2 m/s sharp turn allowed on the commanded arc ran, on the straighter
            # arc the lagging turn rate gave, into a hospital_section wall).
            free = self._free(sweep, moving, sign * c, reverse)
            if abs(state.w - c) > 0.1:
                free = min(free, self._free(sweep, moving, sign * state.w, reverse))
            return self._braking_speed(free)

        cap = cap_for(w)
        if moving > cap + self.p.steer_tolerance_m_s:
            w_max = self.p.w_max
            caps = {c: cap_for(c) for c in (w, 0.0, 0.5 * w_max, -0.5 * w_max, w_max, -w_max)}
            safe = [c for c, c_cap in caps.items() if c_cap >= moving]
            w = min(safe, key=lambda c: abs(c - w)) if safe else max(caps, key=lambda c: caps[c])
            # Rolling faster than any arc can stop from at the SETA ramp: only the firmware's ESTOP, at
            # its maximum deceleration, may still stop it short (see filter).
            rolling = sign * state.v
            self._hard_stop |= rolling > self.p.min_forward_m_s and \
                rolling > max(caps.values()) + self.p.steer_tolerance_m_s
            cap = caps[w]
        v_out = sign * cap if sign * v > cap else v
        return v_out, self._braking_turn(sign * v_out, w, moving, state, sweep, sign)

    def _braking_turn(self, v_to: float, w: float, moving: float, state: RobotState, sweep: _Sweep,
                      sign: float) -> float:
        """The turn rate to send with a speed ``v_to`` below the ``moving`` one (both along the travel
        direction ``sign``), so that braking keeps the robot on the arc the envelope judged rather than
        spiralling in from it.

        Why: the firmware brakes the speed and holds the turn rate, so the path tightens as the robot slows,
        toward a turn in place at its end, and its outer front corner swings out past the arc judged free.
        Measured: asked for (0.02, -0.98) at 0.4 m/s, a robot rolled 0.27 m on that spiral and its corner
        met a wall the arc of (0.4, -0.98) had cleared (building_7000025 task 0). When the spiral as the
        firmware would fly it meets the band, the turn rate is scaled with the speed it will have next
        cycle instead, which holds the judged curvature; a spiral that stays clear is left as asked.
        """
        p = self.p
        if w == 0.0 or moving <= p.min_forward_m_s or v_to >= moving - p.steer_tolerance_m_s:
            return w
        spiral = self._braking_spiral(moving, v_to, sign * w, sign * state.w)  # backing up: mirrored, as _free
        if not (sweep.mirrored() if sign < 0 else sweep).path_hits(*spiral):
            return w
        v_next = max(v_to, moving - p.brake_m_s2 * SIP_CYCLE_S)
        return w * v_next / moving

    def _braking_spiral(self, moving: float, v_to: float, w: float, w_now: float) -> tuple[np.ndarray, np.ndarray]:
        """Poses (complex heading, position) of the robot braking from ``moving`` to ``v_to`` (both >= 0,
        travel direction taken as ahead) with its turn rate going from ``w_now`` to ``w``: the speed held
        for ``latency_s``, then falling at ``brake_m_s2``; the turn rate held as long, then ramping at
        ``rot_accel_rad_s2``."""
        p = self.p
        dt = 0.02  # 1 cm of travel at 0.5 m/s: finer than the 0.02 m arc sampling at every speed below it
        n = max(1, math.ceil((p.latency_s + (moving - max(v_to, 0.0)) / p.brake_m_s2) / dt))
        t = dt * np.arange(1, n + 1)
        acting = np.maximum(t - p.latency_s, 0.0)
        speed = np.clip(moving - p.brake_m_s2 * acting, max(v_to, 0.0), None)
        rate = w_now - np.clip(w_now - w, -p.rot_accel_rad_s2 * acting, p.rot_accel_rad_s2 * acting)
        theta = np.cumsum(rate) * dt
        heading = np.exp(1j * theta)
        position = np.cumsum(speed * np.exp(1j * (theta - 0.5 * rate * dt))) * dt
        return heading, position

    def _free(self, sweep: _Sweep, v: float, w: float, reverse: bool = False) -> float:
        """Free travel along the arc of (v > 0, w); ``reverse``: in the mirrored frame (backing up)."""
        p = self.p
        return (sweep.mirrored() if reverse else sweep).free_arc(v, w, p.arc_horizon_m, p.arc_step_m,
                                                                  p.arc_max_turn_rad)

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
        """Keep the positions of the last ``stuck_window_s``, and their running sums (relative to the first
        one, re-added from scratch now and then so that rounding cannot build up): the stuck test runs
        every cycle and must not cost a pass over 400 stored poses."""
        h = self._history
        if not h:
            self._ref, self._sums, self._updates = (float(pose[0]), float(pose[1])), [0.0, 0.0, 0.0, 0.0], 0
        x, y = float(pose[0]) - self._ref[0], float(pose[1]) - self._ref[1]
        h.append((t, x, y))
        sums = self._sums
        sums[0] += x
        sums[1] += y
        sums[2] += x * x
        sums[3] += y * y
        while h and h[0][0] < t - self.p.stuck_window_s:
            _, ox, oy = h.popleft()
            sums[0] -= ox
            sums[1] -= oy
            sums[2] -= ox * ox
            sums[3] -= oy * oy
        self._updates += 1
        if self._updates >= 1024:
            self._sums = [sum(e[1] for e in h), sum(e[2] for e in h),
                          sum(e[1] ** 2 for e in h), sum(e[2] ** 2 for e in h)]
            self._updates = 0

    def _wedged(self, t: float, v: float, pose: Pose2) -> bool:
        """Has the policy asked to go forward (``v``) for ``wedge_s`` with the robot neither moving nor
        turning meaningfully? The clock restarts whenever the robot makes progress or the policy asks for
        no forward motion."""
        p = self.p
        x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
        last = self._progress
        if (v <= p.min_forward_m_s or last is None or math.hypot(x - last[1], y - last[2]) > p.wedge_progress_m
                or abs(math.remainder(yaw - last[3], math.tau)) > p.wedge_turn_rad):
            self._progress = (t, x, y, yaw)
            return False
        return t - last[0] >= p.wedge_s

    def _turn_stalled(self, t: float, v: float, w: float, pose: Pose2) -> bool:
        """Has the policy asked to turn one way (in place or on an arc) for ``wedge_s`` while the robot has
        neither got ``turn_stall_progress_m`` from where the clock started nor ``wedge_turn_rad`` further
        that way than it had been? The turn guard lets such a turn run until a corner meets the band, then
        turns the robot back (the opposite turn is the free one) or creeps it ahead and back, the envelope
        straightens an arc it cannot stop on, and the policy asks again: the heading or the position swings
        to and fro with no net gain."""
        p = self.p
        x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
        sign = math.copysign(1.0, w)
        last = self._turn_progress
        asked = abs(w) >= p.min_turn_rad_s
        moved = last is not None and math.hypot(x - last[1], y - last[2]) > p.turn_stall_progress_m
        if (not asked or last is None or last[4] != sign or moved
                or sign * math.remainder(yaw - last[3], math.tau) > p.wedge_turn_rad):
            self._turn_progress = (t, x, y, yaw, sign)
            return False
        return t - last[0] >= p.wedge_s

    def _count_held(self, t: float, action: tuple[float, float], sent: tuple[float, float], pose: Pose2) -> None:
        """Count the cycles since the robot was last ``turn_stall_progress_m`` from where the clock started,
        and those in which the policy asked to go forward and the command sent did not (and the policy's
        turn then)."""
        p = self.p
        x, y = float(pose[0]), float(pose[1])
        h = self._held
        if h is None or math.hypot(x - h.x, y - h.y) > p.turn_stall_progress_m:
            h = self._held = _HeldClock(t, x, y)
        h.cycles += 1
        if float(action[0]) > p.min_forward_m_s and abs(sent[0]) <= p.min_forward_m_s:
            h.refused += 1
            h.asked_w = float(action[1])

    def _held_back(self, t: float) -> bool:
        """Has the robot stayed put for ``held_s``, its forward motion refused in ``held_share`` of the
        cycles? Why a test of its own: the policy can take turns between a forward arc the envelope refuses
        (it turns in place instead) and a turn back the other way, each for a second; the wedge and the
        turn-stall clocks restart at every flip. Measured: building_7000027 task 1 swung between 92 and 116
        deg in a 0.7 m gap for 50 s, while the straight way through, at 86-94 deg, was free, then gave up."""
        h = self._held
        return h is not None and t - h.since >= self.p.held_s and h.refused >= self.p.held_share * h.cycles

    def _nearest_free_arc(self, sweep: _Sweep, w: float) -> tuple[float, float] | None:
        """The forward arc at ``held_speed_m_s`` whose turn rate is nearest ``w`` of those along which the
        robot can drive ``held_drive_s`` and stop clear of the band, or None."""
        p = self.p
        v = p.held_speed_m_s
        travel = v * p.held_drive_s + p.stop_margin_m
        rates = np.linspace(-p.w_max, p.w_max, 21)
        for rate in sorted(rates.tolist(), key=lambda r: (abs(r - w), abs(r))):
            if self._free(sweep, v, rate) >= travel:
                return (v, rate)
        return None

    def _make_room(self, sweep: _Sweep, w: float) -> list[tuple[str, float, tuple[float, float]]]:
        """Steps (rule, seconds, command) that free the turn toward the sign of ``w``: up to two slow
        moves at ``creep_m_s`` and half ``turn_speed``, each free of the band where it is made
        (:func:`_room_moves`: turns in place and arcs, then straight creeps ahead or back), chosen
        so that the asked turn is freest afterwards (up to :data:`_ROOM_TO_TURN_RAD`), with the least
        corner travel among equals; [] when no pair frees the asked turn by more than ``wedge_turn_rad``.

        Why: a P3-DX nosed into a corner at an angle can neither turn (a rear corner meets one wall, a front
        corner the other) nor creep straight; it must first turn parallel to a wall and back off along it,
        or, with a wall along one side closer than its rear corners swing, arc away from it. Measured
        without it: three generalisation missions stood 370-400 s in such corners, two ending unreachable
        with the building still open, one timing out.
        """
        p = self.p
        sign = math.copysign(1.0, w)
        goal = _ROOM_TO_TURN_RAD
        now = min(sweep.free_turn(sign, goal, p.arc_step_m), goal)
        best: tuple[float, float, list] | None = None
        first_moves, second_moves = _room_moves(p.creep_m_s, 0.5 * p.turn_speed)
        for first in first_moves:
            after_first = self._after_move(sweep, first)
            if after_first is None:
                continue
            for second in second_moves:
                if first is None and second is None:
                    continue
                after = self._after_move(after_first, second)
                if after is None:
                    continue
                score = min(after.free_turn(sign, goal, p.arc_step_m), goal)
                effort = sum(_move_effort(m, p.footprint.circumradius) for m in (first, second) if m is not None)
                if score > now + p.wedge_turn_rad and (best is None or (score, -effort) > (best[0], -best[1])):
                    steps = [("make_room", m[2], (m[0], m[1])) for m in (first, second) if m is not None]
                    best = (score, effort, steps)
        return [] if best is None else best[2]

    def _after_move(self, sweep: _Sweep, move: Move | None) -> _Sweep | None:
        """The sweep as seen from where the constant command ``move`` (v, w, seconds) ends, or None when
        the move itself would bring the body within the band (checked on its whole arc, like the
        envelope's, plus ``stop_margin_m``). ``None`` as the move: the sweep itself."""
        if move is None:
            return sweep
        p = self.p
        v, w, seconds = move
        turn, travel = w * seconds, abs(v) * seconds
        if v == 0.0:
            if sweep.free_turn(w, abs(turn), p.arc_step_m) < abs(turn):
                return None
            pos = 0.0j
        else:
            if self._free(sweep, abs(v), w if v > 0 else -w, reverse=v < 0) < travel + p.stop_margin_m:
                return None
            pos = complex(v * seconds) if w == 0.0 else (v / w) * complex(math.sin(turn), 1.0 - math.cos(turn))
        moved = (sweep.pc - pos) * np.exp(-1j * turn)
        return _Sweep(moved.view(np.float64).reshape(-1, 2), p.footprint, p.clearance_m, p.arc_horizon_m)

    def _stuck(self, t: float) -> bool:
        h = self._history
        if not h or t - h[0][0] < 0.875 * self.p.stuck_window_s:  # GDAE: judged once 350 of 400 are stored
            return False
        n = len(h)
        sx, sy, sxx, syy = self._sums
        var_x, var_y = sxx / n - (sx / n) ** 2, syy / n - (sy / n) ** 2  # the population variance, as np.std
        return var_x < self.p.stuck_std_m ** 2 and var_y < self.p.stuck_std_m ** 2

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
