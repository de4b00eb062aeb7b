"""The P3-DX microcontroller (ARCOS) at protocol level: bytes in, bytes out, physics in between.

This class has no I/O and no clock of its own: the caller hands it received bytes with the time they
arrived (:meth:`ArcosEmulator.receive`), lets time pass (:meth:`ArcosEmulator.advance`) and collects the
bytes it sends (:meth:`ArcosEmulator.take_output`). The real-time pty/TCP servers and the in-process
lockstep link drive this same object, so a test in lockstep exercises exactly what a dry run serves.

What it emulates is listed in firmware_protocol.md, "What the emulator emulates".
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

from p3dx_driver.params import RobotParams, params_for
from p3dx_driver.protocol import commands as cmd
from p3dx_driver.protocol.commands import Command, ReceivedCommand, decode_command
from p3dx_driver.protocol.config import ConfigPacket, encode_config
from p3dx_driver.protocol.framing import FrameDecoder, encode_frame
from p3dx_driver.protocol import sim
from p3dx_driver.protocol.sip import (
    FLAG_ESTOP,
    FLAG_MOTORS,
    FLAG_SONAR_MASK,
    GYRO_DEG_S_PER_COUNT,
    GYRO_STILL_COUNT,
    EncoderPacket,
    MAX_SONAR_PER_SIP,
    GyroPacket,
    RobotIdentity,
    StandardSip,
    encode_encoder,
    encode_gyro,
    encode_identity,
    encode_sip,
)
from p3dx_driver.sim.kinematics import MotionLimits, integrate_pose, ramp, wrap_angle
from p3dx_driver.sim.truth import TruthSample
from p3dx_driver.sonar import NO_ECHO_MM
from p3dx_driver.errors import ProtocolError

#: Seconds of silence at a new baud rate after which both sides fall back (ARIA change log: ~0.5 s).
BAUD_FALLBACK_S = 0.5
#: Rate used by ESTOP (maximum deceleration), m/s^2 and rad/s^2.
ESTOP_DECEL_M_S2 = 2.0
ESTOP_DECEL_RAD_S2 = math.radians(500.0)
#: Commands an ESTOP in progress drops until the robot stands still (AMRISim's ``eStopInProgress``).
_MOTION_COMMANDS = frozenset({Command.VEL, Command.RVEL, Command.ROTATE, Command.VEL2, Command.MOVE,
                              Command.HEAD, Command.DHEAD, Command.STOP})
#: Commands that move the robot or change how it moves: what :attr:`ArcosEmulator.command_observer` hears.
AUDITED_COMMANDS = _MOTION_COMMANDS | {Command.ENABLE, Command.ESTOP, Command.SETA, Command.SETV, Command.SETRA,
                                       Command.SETRV, Command.SETO}
#: The simulator's commands this emulator answers (firmware_protocol.md §9.1); SIM_SET_POSE is read apart.
_SIM_COMMANDS = frozenset({sim.SimCommand.SIM_LRF_ENABLE, sim.SimCommand.OLD_LRF_ENABLE,
                           sim.SimCommand.SIM_LRF_SET_FOV_START, sim.SimCommand.OLD_LRF_CFG_START,
                           sim.SimCommand.SIM_LRF_SET_FOV_END, sim.SimCommand.OLD_LRF_CFG_END,
                           sim.SimCommand.SIM_LRF_SET_RES, sim.SimCommand.OLD_LRF_CFG_INC,
                           sim.SimCommand.SIM_STAT, sim.SimCommand.SIM_RESET})
#: Motor power is cut for this long after a stall (CONFIG StallCount, 200 ms).
STALL_COUNT_S = 0.2
#: Stalls closer together than this are one continued contact, counted as one collision.
STALL_SAME_CONTACT_S = 1.0
#: Time base of OdometryError.slip_std, s.
SLIP_REFERENCE_S = 0.1
#: The "reset" packet ARIA treats as a controller reset.
RESET_PACKET_TYPE = 0xFF
#: Physics-step ends kept for :meth:`ArcosEmulator.pose_track`: at 10 ms per step while the velocity
#: ramps (longer when steady), over 2.5 s of history, far more than a scanner's batch of beams spans.
POSE_TRACK_LEN = 256

#: The sonar's truth: ranges (m, +inf for no echo) of transducers (numbers) fired at times (s).
SonarSource = Callable[[np.ndarray, np.ndarray], np.ndarray]
#: Transducers per array (front 0-7, rear 8-15); one of each array fires every SonarCycle, the 40 ms
#: CONFIG reports (its default).
SONAR_PER_ARRAY = 8
SONAR_CYCLE_S = 0.040

#: The simulated laser's truth: ranges (m, +inf for no return) of beams at angles (rad, laser frame), now.
SimLaserSource = Callable[[float, np.ndarray], np.ndarray]

#: A collision check: (from_pose, to_pose) -> (fraction, contact). ``fraction`` in [0, 1] is how much of
#: that move (position linear, heading the short way) the robot's footprint can make before contact (1.0:
#: free); ``contact`` is where it touches, (x ahead, y left) in the robot frame, or None. The emulator
#: moves that far, stalls if < 1, and sets the bumper on the side that touched.
Contact = tuple[float, float] | None
CollisionCheck = Callable[[tuple[float, float, float], tuple[float, float, float]], tuple[float, Contact]]

#: Bumper segments per ring (the P3-DX's optional front and rear bumpers have 5 each; ARCOS reports
#: front segments in stall-and-bumpers bits 9-15 and rear ones in bits 1-7, segment 1 on the robot's left).
BUMPER_SEGMENTS = 5


@dataclass(frozen=True, slots=True)
class CollisionEvent:
    """The start of one contact between the robot's footprint and an obstacle."""

    t: float
    x: float
    y: float


class SyncState(Enum):
    """Server states of the ARCOS connection life cycle."""

    WAIT0 = 0
    WAIT1 = 1
    WAIT2 = 2
    SYNCED = 3
    OPEN = 4


@dataclass(frozen=True, slots=True)
class OdometryError:
    """Systematic and random wheel odometry error, applied to what the SIP reports, never to the truth.

    :ivar left_scale: measured/true travel of the left wheel (wheel-radius mismatch).
    :ivar right_scale: same for the right wheel.
    :ivar slip_std: standard deviation of each wheel's fractional slip over 0.1 s of travel.
    """

    left_scale: float = 1.0
    right_scale: float = 1.0
    slip_std: float = 0.0


@dataclass(frozen=True, slots=True)
class GyroError:
    """An emulated analog yaw-rate gyro (CONFIG GyroType 1): constant bias plus white noise, in deg/s."""

    bias_deg_s: float = 0.5
    noise_deg_s: float = 0.3
    #: Readings per SIP cycle (ARIA integrates each over 25 ms, so 4 per 100 ms cycle).
    readings_per_sip: int = 4


#: ``--realistic``'s wheels: a 1.5 % differential wheel-radius mismatch and 1 % slip noise per 0.1 s, the
#: error of a P3-DX whose tyres were not calibrated (ARIA's DriftFactor and RevCount exist for it).
REALISTIC_ODOMETRY_ERROR = OdometryError(left_scale=0.995, right_scale=1.01, slip_std=0.01)
#: ``--realistic``'s gyro: an analog rate gyro with 0.5 deg/s bias and 0.3 deg/s noise per reading.
REALISTIC_GYRO = GyroError(bias_deg_s=0.5, noise_deg_s=0.3)


@dataclass(frozen=True, slots=True)
class EmulatorConfig:
    """Everything that distinguishes one emulated robot from another."""

    name: str = "P3DX-EMU"
    robot_class: str = "Pioneer"
    subclass: str = "p3dx-sh"
    sip_cycle_s: float = 0.1
    watchdog_s: float = 2.0
    battery_v: float = 12.8
    #: Volts lost per hour of driving. Driving alone never takes the battery below 11.0 V; a fault
    #: (:meth:`ArcosEmulator.drain_battery`) can, down to the shutdown voltage.
    battery_drain_v_per_h: float = 0.3
    #: CONFIG LowBattery (the alarm) and ShutdownVoltage (the controller switches itself off), V: ARCOS's
    #: FLASH defaults.
    low_battery_v: float = 11.5
    shutdown_v: float = 11.0
    physics_dt: float = 0.01
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    odometry_error: OdometryError = OdometryError()
    #: The gyro, or None for a robot without one.
    gyro: GyroError | None = None
    seed: int = 0
    #: CONFIG AutoBaud: 2 lets clients switch baud with HOSTBAUD.
    auto_baud: int = 2
    #: False emulates a controller that advertises AutoBaud but never changes rate (tests the fallback).
    honour_hostbaud: bool = True
    initial_baud: int = 9600


@dataclass
class _Motion:
    """Setpoints and the state of the motor controller."""

    trans_target: float = 0.0
    rot_target: float = 0.0
    wheel_targets: tuple[float, float] | None = None  # VEL2 mode, m/s
    heading_target: float | None = None  # HEAD/DHEAD mode, odometric radians
    move_remaining: float | None = None  # MOVE mode, metres
    v: float = 0.0
    w: float = 0.0
    estop_braking: bool = False


@dataclass
class _Odometry:
    x: float = 0.0
    y: float = 0.0
    th: float = 0.0
    left_travel_m: float = 0.0
    right_travel_m: float = 0.0
    #: Wheel speeds as the SIP reports them: travel over the last SIP cycle divided by its length.
    left_speed: float = 0.0
    right_speed: float = 0.0
    #: (time, left travel, right travel) at the last SIP.
    at_last_sip: tuple[float, float, float] = (0.0, 0.0, 0.0)


class ArcosEmulator:
    """One emulated P3-DX microcontroller."""

    def __init__(self, config: EmulatorConfig = EmulatorConfig(), *, collision: CollisionCheck | None = None,
                 now: float = 0.0) -> None:
        self.config = config
        self.params: RobotParams = params_for(config.robot_class, config.subclass)
        self.collision = collision
        self._rng = np.random.default_rng(config.seed)
        self._decoder = FrameDecoder()
        self._out = bytearray()
        self._t = now
        self.state = SyncState.WAIT0
        self.baud = config.initial_baud
        self._baud_fallback: tuple[int, float] | None = None  # (old baud, deadline)
        self.true_pose = tuple(float(v) for v in config.start_pose)
        #: (time, x, y, yaw) at the end of recent physics steps; see :meth:`pose_track`.
        self._track: deque[tuple[float, float, float, float]] = deque([(now, *self.true_pose)], maxlen=POSE_TRACK_LEN)
        self.odometry = _Odometry()
        self.motion = _Motion()
        self.battery_v = config.battery_v
        self.estop_pressed = False
        self._stall_until = -math.inf
        #: Bumper bits of the last contact, reported while the stall lasts.
        self._bumpers = 0
        #: Every contact, in order; ``len(collision_events)`` is the collision count.
        self.collision_events: list[CollisionEvent] = []
        #: The true pose at every SIP (only while the connection is open).
        self.ground_truth: list[TruthSample] = []
        self.packets_received = 0
        self.commands_ignored = 0
        #: What the simulator's laser sees (set by the :class:`~p3dx_driver.emulator.site.Site` that places
        #: the robot in a world); None: a robot with no simulated laser, which ignores SIM_LRF_ENABLE.
        self.sim_laser: SimLaserSource | None = None
        #: The sonar ring's truth: ranges (m, +inf for no echo) for transducers fired at given times (set
        #: by the Site); None: the SIPs carry no sonar readings.
        self.sonar: SonarSource | None = None
        #: Sonar readings sent, for the emulator's figures.
        self.sonar_readings_sent = 0
        #: Called as ``(time, command number, integer argument)`` for every motion command the controller
        #: acts on (:data:`AUDITED_COMMANDS`): how a fault campaign checks that nothing it executed was
        #: other than what the host sent. None: no audit.
        self.command_observer: Callable[[float, int, int], None] | None = None
        #: Called as ``(time, v, w, braking)`` after every physics step: the true body velocity, and whether
        #: the controller now steers it to a standstill (motors off, watchdog, e-stop, zero setpoints). How
        #: a fault campaign times a stop while no SIP flows (a reset controller, a cut cable). None: no one
        #: asks.
        self.motion_observer: Callable[[float, float, float, bool], None] | None = None
        #: Extra volts per second drained while switched on (:meth:`drain_battery`).
        self._fault_drain_v_s = 0.0
        #: True once the battery fell below the shutdown voltage: the controller is off for good.
        self.powered_off = False
        self.controller_resets = 0
        self._restore_defaults()

    # ------------------------------------------------------------------ defaults and status
    def _restore_defaults(self) -> None:
        """FLASH defaults, restored at power-up and on every CLOSE."""
        self.motors_enabled = False
        self.sonar_on = False
        self.limits = MotionLimits()
        self._next_sip: float | None = None
        self._encoder_mode = 0
        self._gyro_on = False
        self._last_rx = self._t
        self.watchdog_tripped = False
        self.motion.trans_target = self.motion.rot_target = 0.0
        self.motion.wheel_targets = self.motion.heading_target = self.motion.move_remaining = None
        self.bumpstall = 0
        self._lrf_mode = sim.LRF_OFF
        self._lrf_fov = (-90.0, 90.0)
        self._lrf_resolution = 1.0
        self._simstat_mode = sim.SIMSTAT_STOP
        self._moved_by_set_pose = False
        self._sonar_fired_until = self._t  # firings up to here are done

    @property
    def now(self) -> float:
        return self._t

    @property
    def odom_pose(self) -> tuple[float, float, float]:
        """The controller's odometric pose (what SIPs report), in m and rad."""
        return self.odometry.x, self.odometry.y, self.odometry.th

    @property
    def collisions(self) -> int:
        return len(self.collision_events)

    @property
    def stalled(self) -> bool:
        """True while the motors are cut after a stall."""
        return self._t < self._stall_until

    @property
    def velocity(self) -> tuple[float, float]:
        """True body velocity (v m/s, w rad/s)."""
        return self.motion.v, self.motion.w

    def config_packet(self) -> ConfigPacket:
        """The CONFIG packet this robot reports, with its current working limits."""
        lim = self.limits
        return ConfigPacket(
            robot_class=self.config.robot_class, subclass=self.config.subclass, serial_number="EMU",
            name=self.config.name, sip_cycle_ms=round(self.config.sip_cycle_s * 1000),
            watchdog_ms=round(self.config.watchdog_s * 1000), auto_baud=self.config.auto_baud,
            low_battery_dv=round(self.config.low_battery_v * 10), shutdown_voltage_dv=round(self.config.shutdown_v * 10),
            trans_vel_max_mm_s=round(lim.max_vel_m_s * 1000), rot_vel_max_deg_s=round(math.degrees(lim.max_rotvel_rad_s)),
            trans_accel_mm_s2=round(lim.trans_accel_m_s2 * 1000), trans_decel_mm_s2=round(lim.trans_decel_m_s2 * 1000),
            rot_accel_deg_s2=round(math.degrees(lim.rot_accel_rad_s2)), rot_decel_deg_s2=round(math.degrees(lim.rot_decel_rad_s2)),
            firmware_version="p3dx-explore emulator", gyro_type=1 if self.config.gyro is not None else 0,
        )

    # ------------------------------------------------------------------ the byte interface
    def receive(self, data: bytes, now: float) -> None:
        """Bytes arrived from the host at time ``now``."""
        self.advance(now)
        if self.powered_off:
            return
        for frame in self._decoder.feed(data):
            self.packets_received += 1
            self._last_rx = now
            self.watchdog_tripped = False
            self._baud_fallback = None
            if frame.type == sim.SimCommand.SIM_SET_POSE and self.state is SyncState.OPEN:
                self._set_pose(frame.payload)  # three int32 after a type byte, not an ARCOS argument
                continue
            try:
                self._handle(decode_command(frame))
            except ProtocolError:
                self.commands_ignored += 1  # ARCOS silently ignores malformed commands

    def take_output(self) -> bytes:
        """Bytes the robot has sent since the last call."""
        out = bytes(self._out)
        self._out.clear()
        return out

    def next_event_time(self) -> float:
        """When the robot next sends something on its own (a SIP), or +inf."""
        return self._next_sip if self._next_sip is not None else math.inf

    def advance(self, now: float) -> None:
        """Run the controller and the physics up to ``now``, emitting SIPs at each cycle boundary."""
        while self._t < now - 1e-12:
            # Ramps are integrated in physics_dt steps; at a steady velocity one step to the next event is exact.
            step_end = now if self._steady() else min(now, self._t + self.config.physics_dt)
            if self._next_sip is not None:
                step_end = min(step_end, self._next_sip)
            self._physics(step_end - self._t)
            self._battery_step(step_end - self._t)
            self._t = step_end
            if self.motion_observer is not None:
                self.motion_observer(self._t, self.motion.v, self.motion.w, self._targets() == (0.0, 0.0))
            if step_end > self._track[-1][0]:
                self._track.append((step_end, *self.true_pose))
            if self._next_sip is not None and self._t >= self._next_sip - 1e-12:
                self._emit_sip()
                self._next_sip += self.config.sip_cycle_s
        if self._baud_fallback is not None and now >= self._baud_fallback[1]:
            self.baud, self._baud_fallback = self._baud_fallback[0], None

    # ------------------------------------------------------------------ test and fault controls
    def press_estop(self, pressed: bool = True) -> None:
        """The red STOP button: motors off until released and re-enabled (firmware_protocol.md §5, FLAGS bit 5)."""
        self.estop_pressed = pressed
        if pressed:
            self.motors_enabled = False

    def pose_track(self, since: float) -> tuple[np.ndarray, np.ndarray]:
        """The true pose at physics-step ends from the last one at or before ``since`` up to now.

        Returns times (K,) and poses (K, 3) (x, y, yaw), K >= 1, the last being the pose now. Within a
        step the robot drives one arc, so interpolating between these knots (a scanner measuring beams at
        their own instants) is off the true path by at most a chord's sagitta. Only the last
        :data:`POSE_TRACK_LEN` steps are kept: earlier times get the oldest pose kept.
        """
        knots = [(self._t, *self.true_pose)]
        for knot in reversed(self._track):
            if knot[0] < knots[-1][0]:
                knots.append(knot)
            if knot[0] <= since:
                break
        a = np.array(knots[::-1])
        return a[:, 0], a[:, 1:]

    def rebase_time(self, t: float) -> None:
        """Move the emulator's time base to ``t`` without simulating the gap (a server adopting a real clock)."""
        shift = t - self._t
        self._t = t
        self._sonar_fired_until += shift
        self._track = deque([(k[0] + shift, *k[1:]) for k in self._track], maxlen=POSE_TRACK_LEN)
        self._last_rx += shift
        if self._next_sip is not None:
            self._next_sip += shift
        if self._baud_fallback is not None:
            self._baud_fallback = (self._baud_fallback[0], self._baud_fallback[1] + shift)

    def end_session(self) -> None:
        """CLOSE, or the host is gone for good (a TCP client disconnected): back to waiting at the FLASH baud."""
        self.state = SyncState.WAIT0
        self.baud = self.config.initial_baud
        self._baud_fallback = None
        self._restore_defaults()

    def reset_controller(self, announce: bool = True) -> None:
        """A power-on reset (a brown-out, the reset button): the connection drops, the motors are off and
        the odometry and wheel counters start again from zero. ``announce`` sends the 0xFF packet first,
        as ARCOS does when it can; a brown-out may not."""
        if announce:
            self._out += encode_frame(RESET_PACKET_TYPE)
        self.controller_resets += 1
        self.odometry = _Odometry(at_last_sip=(self._t, 0.0, 0.0))
        self.end_session()

    def drain_battery(self, to_v: float, v_per_s: float = 0.0) -> None:
        """A failing battery: the voltage drops to ``to_v`` now and on by ``v_per_s``; below
        :attr:`EmulatorConfig.shutdown_v` the controller switches itself off (no SIPs, motors off)."""
        self.battery_v = to_v
        self._fault_drain_v_s = v_per_s

    # ------------------------------------------------------------------ command handling
    def _handle(self, command: ReceivedCommand) -> None:
        n = command.number
        if self.state is SyncState.OPEN:
            if n == Command.CLOSE:
                self.end_session()
            elif n not in (Command.PULSE, Command.OPEN):
                self._command(command)
            return
        if self.state is SyncState.SYNCED:
            if n == Command.OPEN:
                self._open()
            elif n == Command.CLOSE:
                self.state = SyncState.WAIT0
            return
        # WAIT0/1/2: the sync handshake. A wrong step restarts it; SYNC0 always restarts at step 1.
        expected = self.state.value
        if n == expected:
            if n == 2:
                ident = RobotIdentity(self.config.name, self.config.robot_class, self.config.subclass)
                self._out += encode_identity(ident)
                self.state = SyncState.SYNCED
            else:
                self._out += cmd.sync(n)
                self.state = SyncState(n + 1)
        elif n == 0:
            self._out += cmd.sync(0)
            self.state = SyncState.WAIT1
        else:
            self.state = SyncState.WAIT0

    def _open(self) -> None:
        self.state = SyncState.OPEN
        self.motors_enabled = False  # motors are disabled after every connect
        self.sonar_on = True
        self._next_sip = self._t + self.config.sip_cycle_s
        self._last_rx = self._t
        o = self.odometry
        o.at_last_sip = (self._t, o.left_travel_m, o.right_travel_m)

    def _command(self, c: ReceivedCommand) -> None:
        n, a = c.number, c.int_arg
        m, lim = self.motion, self.limits
        if self.command_observer is not None and n in AUDITED_COMMANDS:
            self.command_observer(self._t, int(n), int(a))
        if n == Command.ENABLE:
            self.motors_enabled = bool(a) and not self.estop_pressed
        elif n == Command.SETA:
            if a > 0:
                self.limits = replace(lim, trans_accel_m_s2=min(a, 1000) / 1000.0)
            elif a < 0:
                self.limits = replace(lim, trans_decel_m_s2=min(-a, 1000) / 1000.0)
        elif n == Command.SETV:
            self.limits = replace(lim, max_vel_m_s=min(a / 1000.0, self.params.max_vel_m_s))
        elif n == Command.SETRA:
            if a > 0:
                self.limits = replace(lim, rot_accel_rad_s2=math.radians(min(a, 500)))
            elif a < 0:
                self.limits = replace(lim, rot_decel_rad_s2=math.radians(min(-a, 500)))
        elif n == Command.SETRV:
            self.limits = replace(lim, max_rotvel_rad_s=min(math.radians(a), self.params.max_rotvel_rad_s))
        elif n == Command.SETO:
            self.odometry = replace_odometry(self.odometry)
        elif n in _MOTION_COMMANDS and m.estop_braking:
            pass  # as AMRISim: an ESTOP runs to a standstill, motion commands until then are dropped
        elif n == Command.VEL:
            m.trans_target, m.wheel_targets, m.move_remaining = a / 1000.0, None, None
        elif n in (Command.RVEL, Command.ROTATE):
            m.rot_target, m.wheel_targets, m.heading_target = math.radians(a), None, None
        elif n == Command.HEAD:
            m.heading_target, m.wheel_targets = float(wrap_angle(math.radians(a))), None
        elif n == Command.DHEAD:
            m.heading_target, m.wheel_targets = float(wrap_angle(self.odometry.th + math.radians(a))), None
        elif n == Command.MOVE:
            m.move_remaining, m.wheel_targets = a / 1000.0, None
        elif n == Command.VEL2:
            left, right = cmd.decode_vel2(a)
            d = self.params.vel2_divisor / 1000.0
            m.wheel_targets, m.heading_target, m.move_remaining = (left * d, right * d), None, None
        elif n == Command.STOP:
            m.trans_target = m.rot_target = 0.0
            m.wheel_targets = m.heading_target = m.move_remaining = None
        elif n == Command.ESTOP:
            m.trans_target = m.rot_target = 0.0
            m.wheel_targets = m.heading_target = m.move_remaining = None
            m.estop_braking = True
        elif n == Command.CONFIG:
            self._out += encode_config(self.config_packet())
        elif n == Command.ENCODER:
            self._encoder_mode = a
        elif n == Command.GYRO:
            self._gyro_on = bool(a) and self.config.gyro is not None
        elif n == Command.SONAR:
            self.sonar_on = bool(a)
        elif n == Command.BUMPSTALL:
            self.bumpstall = a
        elif n in _SIM_COMMANDS:
            self._sim_command(n, a)
        elif n == Command.HOSTBAUD:
            rates = {v: k for k, v in cmd.HOSTBAUD_INDEX.items()}
            if a in rates and self.config.auto_baud and self.config.honour_hostbaud:
                self._baud_fallback = (self.baud, self._t + BAUD_FALLBACK_S)
                self.baud = rates[a]
        else:
            self.commands_ignored += 1

    # ------------------------------------------------------------------ the simulator's extension
    def _sim_command(self, n: int, a: int) -> None:
        """SIM_LRF_* (and ARIA's SRISim forms), SIM_STAT and SIM_RESET, as AMRISim reads them."""
        c = sim.SimCommand
        if n in (c.SIM_LRF_ENABLE, c.OLD_LRF_ENABLE):
            self._lrf_mode = sim.LRF_OFF if a == 0 or self.sim_laser is None else (
                sim.LRF_EXTENDED if a == sim.LRF_EXTENDED else sim.LRF_STANDARD)
        elif n in (c.SIM_LRF_SET_FOV_START, c.OLD_LRF_CFG_START):
            self._lrf_fov = (float(a), self._lrf_fov[1])
        elif n in (c.SIM_LRF_SET_FOV_END, c.OLD_LRF_CFG_END):
            self._lrf_fov = (self._lrf_fov[0], float(a))
        elif n in (c.SIM_LRF_SET_RES, c.OLD_LRF_CFG_INC):
            if a > 0:
                self._lrf_resolution = a / 100.0
        elif n == c.SIM_STAT:
            if a == sim.SIMSTAT_ONCE:
                self._out += sim.encode_simstat(self._simstat())
            elif a in (sim.SIMSTAT_STOP, sim.SIMSTAT_CONTINUOUS):
                self._simstat_mode = a
        elif n == c.SIM_RESET:
            self.odometry = replace_odometry(self.odometry)
            self.true_pose = tuple(float(v) for v in self.config.start_pose)
            self._moved_by_set_pose = True

    def _set_pose(self, payload: bytes) -> None:
        """SIM_SET_POSE: the true pose jumps (odometry does not), as AMRISim's setSimulatorPose."""
        try:
            self.true_pose = sim.decode_set_pose(payload)
        except ProtocolError:
            self.commands_ignored += 1
            return
        self._moved_by_set_pose = True

    def _simstat(self) -> sim.SimStat:
        x, y, th = self.true_pose
        step_ms = round(self.config.sip_cycle_s * 1000)
        return sim.SimStat(flags=0, sim_interval_ms=step_ms, real_interval_ms=step_ms, last_interval_ms=step_ms,
                           x_mm=int(x * 1000.0), y_mm=int(y * 1000.0), z_mm=0, th_deg=round(math.degrees(th)))

    def _sim_laser_packets(self) -> bytes:
        """One whole scan from the true pose now, in chunks of 32, as AMRISim sends after each SIP."""
        assert self.sim_laser is not None
        start, end = self._lrf_fov
        total = sim.stage_sample_count(start, end, self._lrf_resolution)
        angles = np.radians(np.asarray(sim.stage_beam_angles_deg(start, end, total)))
        ranges = self.sim_laser(self._t, angles)
        mm = np.where(np.isfinite(ranges), np.minimum(ranges * 1000.0, sim.NO_RETURN_MM), sim.NO_RETURN_MM).astype(int)
        out = bytearray()
        o = self.odometry
        for first in range(0, total, sim.MAX_READINGS_PER_PACKET):
            part = tuple(int(v) for v in mm[first:first + sim.MAX_READINGS_PER_PACKET])
            if self._lrf_mode == sim.LRF_EXTENDED:
                refl = tuple(0 if r >= sim.NO_RETURN_MM else 1 for r in part)
                chunk = sim.SimLaserChunk(total, first, part, refl, None, 1 if self._moved_by_set_pose else 0)
                self._moved_by_set_pose = False
            else:
                pose = (_wrap16(round(o.x * 1000.0)), _wrap16(round(o.y * 1000.0)), round(math.degrees(o.th)))
                chunk = sim.SimLaserChunk(total, first, part, (), pose)
            out += sim.encode_sim_laser(chunk)
        return bytes(out)

    # ------------------------------------------------------------------ physics
    def _targets(self) -> tuple[float, float]:
        """The (v, w) the controller steers toward this step."""
        m, lim = self.motion, self.limits
        if not self.motors_enabled or self.watchdog_tripped or self.estop_pressed or self.state is not SyncState.OPEN:
            return 0.0, 0.0
        if m.wheel_targets is not None:
            left, right = m.wheel_targets
            v, w = 0.5 * (left + right), (right - left) / self.params.track_m
        else:
            v, w = m.trans_target, m.rot_target
            if m.move_remaining is not None:
                v = math.copysign(min(lim.max_vel_m_s, math.sqrt(2 * lim.trans_decel_m_s2 * abs(m.move_remaining))),
                                  m.move_remaining)
            if m.heading_target is not None:
                err = float(wrap_angle(m.heading_target - self.odometry.th))
                w = math.copysign(min(lim.max_rotvel_rad_s, math.sqrt(2 * lim.rot_decel_rad_s2 * abs(err))), err)
        return (float(min(max(v, -lim.max_vel_m_s), lim.max_vel_m_s)),
                float(min(max(w, -lim.max_rotvel_rad_s), lim.max_rotvel_rad_s)))

    def _steady(self) -> bool:
        """True when the robot is at its target velocity and nothing time-dependent is pending."""
        m = self.motion
        if m.move_remaining is not None or m.heading_target is not None or self.stalled:
            return False
        if self.state is SyncState.OPEN and not self.watchdog_tripped and \
                self._t + self.config.physics_dt > self._last_rx + self.config.watchdog_s:
            return False
        v_t, w_t = self._targets()
        return v_t == m.v and w_t == m.w

    def _physics(self, dt: float) -> None:
        if dt <= 1e-9:  # a sliver left by floating-point SIP boundaries: nothing moves in it
            return
        if self.state is SyncState.OPEN and self._t - self._last_rx > self.config.watchdog_s:
            self.watchdog_tripped = True
        m, lim = self.motion, self.limits
        v_t, w_t = self._targets()
        if m.estop_braking:
            v = float(ramp(m.v, v_t, ESTOP_DECEL_M_S2, ESTOP_DECEL_M_S2, dt))
            w = float(ramp(m.w, w_t, ESTOP_DECEL_RAD_S2, ESTOP_DECEL_RAD_S2, dt))
            m.estop_braking = v != 0.0 or w != 0.0  # done at a standstill: commands count again
        else:
            v = float(ramp(m.v, v_t, lim.trans_accel_m_s2, lim.trans_decel_m_s2, dt))
            w = float(ramp(m.w, w_t, lim.rot_accel_rad_s2, lim.rot_decel_rad_s2, dt))
        x, y, th = self.true_pose
        nx, ny, nth = (float(q) for q in integrate_pose(x, y, th, v, w, dt))
        free, contact = 1.0, None
        if self.collision is not None and (nx, ny, nth) != (x, y, th):
            free, contact = self.collision((x, y, th), (nx, ny, nth))
        if free < 1.0:
            # Firmware: the wheels stall, motor power is cut for StallCount, the stall bits are set.
            # The body stops at contact; pushing on within STALL_SAME_CONTACT_S is the same collision.
            if self._t - self._stall_until > STALL_SAME_CONTACT_S:
                self.collision_events.append(CollisionEvent(self._t, x, y))
            self._stall_until = self._t + dt + STALL_COUNT_S
            self._bumpers = _bumper_bits(contact)
            dth = float(wrap_angle(nth - th))
            nx, ny = x + free * (nx - x), y + free * (ny - y)
            self.true_pose = (nx, ny, float(wrap_angle(th + free * dth)))
            half = 0.5 * self.params.track_m * w * free
            self._odometry_step((v * free - half) * dt, (v * free + half) * dt, dt)
            m.v = m.w = 0.0
            return
        if self._t < self._stall_until:
            m.v = m.w = 0.0
            self._odometry_step(0.0, 0.0, dt)
            return
        m.v, m.w = v, w
        self.true_pose = (nx, ny, nth)
        if m.move_remaining is not None:
            m.move_remaining -= v * dt
            if abs(m.move_remaining) < 0.002:
                m.move_remaining, m.trans_target = None, 0.0
        half = 0.5 * self.params.track_m * w
        self._odometry_step((v - half) * dt, (v + half) * dt, dt)
        self.battery_v = max(min(11.0, self.battery_v),
                             self.battery_v - self.config.battery_drain_v_per_h * dt / 3600.0 * (abs(v) > 0))

    def _battery_step(self, dt: float) -> None:
        """A fault's drain, and the controller's shutdown below ShutdownVoltage."""
        if self._fault_drain_v_s:
            self.battery_v -= self._fault_drain_v_s * dt
        if not self.powered_off and self.battery_v < self.config.shutdown_v:
            self.powered_off = True
            self.end_session()

    def _odometry_step(self, true_left: float, true_right: float, dt: float) -> None:
        """Integrate what the encoders *measure*, with the configured error model."""
        err = self.config.odometry_error
        # slip_std is per SLIP_REFERENCE_S of travel; scaling by sqrt keeps the error statistics independent of dt
        std = err.slip_std * math.sqrt(SLIP_REFERENCE_S / dt)
        noise = self._rng.normal(0.0, std, 2) if err.slip_std > 0 else (0.0, 0.0)
        dl = true_left * err.left_scale * (1.0 + noise[0])
        dr = true_right * err.right_scale * (1.0 + noise[1])
        o = self.odometry
        track = self.params.track_m
        x, y, th = integrate_pose(o.x, o.y, o.th, 0.5 * (dl + dr) / dt, (dr - dl) / track / dt, dt)
        o.x, o.y, o.th = float(x), float(y), float(th)
        o.left_travel_m += dl
        o.right_travel_m += dr

    def _emit_sip(self) -> None:
        o, p = self.odometry, self.params
        t0, l0, r0 = o.at_last_sip
        if self._t - t0 > 1e-9:
            o.left_speed = (o.left_travel_m - l0) / (self._t - t0)
            o.right_speed = (o.right_travel_m - r0) / (self._t - t0)
        o.at_last_sip = (self._t, o.left_travel_m, o.right_travel_m)
        self.ground_truth.append(TruthSample(self._t, *self.true_pose, self.motion.v, self.motion.w, self.stalled))
        flags = (FLAG_MOTORS if self.motors_enabled else 0) | (FLAG_SONAR_MASK if self.sonar_on else 0)
        flags |= FLAG_ESTOP if self.estop_pressed else 0
        stall = (0x0101 | self._bumpers) if self.stalled else 0
        moving = abs(self.motion.v) > 1e-4 or abs(self.motion.w) > 1e-4
        sonar = self._sonar_firings()
        sip = StandardSip(
            x_raw=_wrap16(round(o.x * 1000.0 / p.dist_conv)), y_raw=_wrap16(round(o.y * 1000.0 / p.dist_conv)),
            th_raw=round(o.th / p.angle_conv), left_vel_mm_s=round(o.left_speed * 1000.0),
            right_vel_mm_s=round(o.right_speed * 1000.0), battery_dv=round(self.battery_v * 10),
            stall_bumpers=stall, control=0, flags=flags, compass=0, sonar=sonar,
            grip_state=0, anport=0, analog=0, digin=0xFF, digout=0, battery_x10=round(self.battery_v * 10),
            charge_state=0, rotvel_x10=round(math.degrees((o.right_speed - o.left_speed) / p.track_m) * 10),
            fault_flags=0, moving=moving,
        )
        if self._simstat_mode == sim.SIMSTAT_CONTINUOUS:
            self._out += sim.encode_simstat(self._simstat())  # AMRISim: SIMSTAT, the SIP, then the laser
        if self._gyro_on:
            self._out += encode_gyro(self._gyro_packet())  # extended packets precede the SIP they belong to
        self._out += encode_sip(sip)
        if self._lrf_mode != sim.LRF_OFF and self.sim_laser is not None:
            self._out += self._sim_laser_packets()
        if self._encoder_mode:
            ticks_mm = self.config_packet().ticks_mm
            self._out += encode_encoder(EncoderPacket(round(o.left_travel_m * 1000 * ticks_mm),
                                                      round(o.right_travel_m * 1000 * ticks_mm)))
            if self._encoder_mode == 1:
                self._encoder_mode = 0


    def _sonar_firings(self) -> tuple[tuple[int, int], ...]:
        """The readings fired since the last SIP, in firing order, as (number, mm) pairs.

        ARCOS fires the front array (0-7) and the rear array (8-15) at once, one transducer of each
        every SonarCycle (40 ms), each array in number order; a SIP carries the readings that came in
        since the one before (so about 5 per 100 ms cycle, each transducer every 320 ms)."""
        cycle = SONAR_CYCLE_S
        if not self.sonar_on or self.sonar is None or cycle <= 0:
            self._sonar_fired_until = self._t
            return ()
        last = math.floor(self._t / cycle + 1e-9)
        # after a long gap (the first SIP, a stalled host) at most one firing of each transducer
        first = max(math.floor(self._sonar_fired_until / cycle + 1e-9) + 1, last - SONAR_PER_ARRAY + 1)
        self._sonar_fired_until = self._t
        if last < first:
            return ()
        ticks = np.arange(first, last + 1)
        slot = ticks % SONAR_PER_ARRAY
        numbers = np.stack([slot, slot + SONAR_PER_ARRAY], axis=1).ravel()
        times = np.repeat(ticks * cycle, 2)
        ranges = self.sonar(times, numbers)
        mm = np.where(np.isfinite(ranges), np.minimum(np.round(ranges * 1000.0), NO_ECHO_MM), NO_ECHO_MM).astype(int)
        pairs = tuple((int(n), int(r)) for n, r in zip(numbers, mm))[-MAX_SONAR_PER_SIP:]
        self.sonar_readings_sent += len(pairs)
        return pairs

    def _gyro_packet(self) -> GyroPacket:
        g = self.config.gyro
        assert g is not None
        scale = GYRO_DEG_S_PER_COUNT * self.params.gyro_scaler
        rates = math.degrees(self.motion.w) + g.bias_deg_s + self._rng.normal(0.0, g.noise_deg_s, g.readings_per_sip)
        counts = np.clip(np.round(GYRO_STILL_COUNT - rates / scale), 0, 1023).astype(int)
        return GyroPacket(tuple((int(c), 25) for c in counts))


def replace_odometry(o: _Odometry) -> _Odometry:
    """SETO: the odometric pose returns to (0, 0, 0); wheel travel counters keep counting."""
    return _Odometry(left_travel_m=o.left_travel_m, right_travel_m=o.right_travel_m,
                     left_speed=o.left_speed, right_speed=o.right_speed, at_last_sip=o.at_last_sip)


def _wrap16(v: int) -> int:
    """Wrap an integer into int16 range, as the controller's counters do."""
    return ((v + 0x8000) & 0xFFFF) - 0x8000


def _bumper_bits(contact: Contact) -> int:
    """Stall-and-bumpers bits for a contact at body point ``contact``: a segment of the front ring
    (bits 9-15) for a touch ahead of the turning centre, else of the rear ring (bits 1-7); segments are
    spread over the body's width, segment 1 on the left as ARIA numbers them."""
    if contact is None:
        return 0
    x, y = contact
    bearing = math.atan2(y, x) if x >= 0 else math.atan2(y, -x)
    segment = min(BUMPER_SEGMENTS - 1, max(0, int((math.pi / 2 - bearing) / math.pi * BUMPER_SEGMENTS)))
    return (1 << (9 + segment)) if x >= 0 else (1 << (1 + segment))

