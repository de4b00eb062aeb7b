"""The P3-DX client: handshake, SIP stream, keep-alive, velocity commands, lost-link detection, clean stop.

It sees only a :class:`~p3dx_driver.transport.link.Link` and that link's clock, so the same code drives a
real robot on ``/dev/ttyUSB0``, MobileSim on ``tcp://localhost:8101`` and the emulator in lockstep.

The client is single-threaded and driven by the SIP stream: :meth:`P3dxRobot.read_state` waits for the
next SIP and, while doing so, sends the keep-alive. There is deliberately no background thread that
keeps the robot alive on its own: if the control loop hangs, the keep-alive stops and the robot's own
watchdog stops the motors, which is what the watchdog is for.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from types import TracebackType

from p3dx_driver.errors import ConnectionLost, HandshakeError, LinkError, NotAPioneerError, P3dxError, PacketError
from p3dx_driver.params import RobotParams, params_for
from p3dx_driver.protocol import commands as cmd
from p3dx_driver.protocol.config import ConfigPacket, parse_config
from p3dx_driver.protocol.framing import Frame, FrameDecoder
from p3dx_driver.protocol.sim import SIMSTAT_CONTINUOUS, SIMSTAT_PACKET, SIMSTAT_STOP, parse_simstat, sim_stat
from p3dx_driver.protocol.sip import (
    CONFIG_PACKET,
    ENCODER_PACKET,
    GYRO_DEG_S_PER_COUNT,
    GYRO_PACKET,
    GYRO_STILL_COUNT,
    RESET_PACKETS,
    EncoderPacket,
    PositionUnwrapper,
    RobotIdentity,
    wrap_delta,
    StandardSip,
    parse_encoder,
    parse_gyro,
    parse_identity,
    parse_sip,
)
from p3dx_driver.sim.kinematics import wrap_angle
from p3dx_driver.sim.truth import TruthSample
from p3dx_driver.sonar import SonarReading, sonar_readings
from p3dx_driver.transport.link import Link, open_link

log = logging.getLogger(__name__)

#: Seconds to wait for each SYNC echo (ARIA: 1000 ms).
SYNC_REPLY_TIMEOUT_S = 1.0
#: SYNC attempts that get no reply before we give up (3 s in all, well inside 10 s).
MAX_SYNC_SILENCES = 3
#: Wrong replies tolerated before deciding the device is not a Pioneer.
MAX_SYNC_WRONG_REPLIES = 6
#: How long to wait for the CONFIG packet after OPEN, and how often to ask again (ARIA: 1000 / 200 ms).
CONFIG_TIMEOUT_S = 1.0
CONFIG_RETRY_S = 0.2
#: Baud-switch confirmation window (ARIA: 900 ms).
BAUD_CONFIRM_S = 0.9
#: No SIP for this long means the link is dead. ARIA waits 8 s; a moving robot that cannot see its own
#: odometry for a second must stop and reconnect instead.
LOST_LINK_TIMEOUT_S = 1.0
#: How long a lost link is retried before giving up (s). The robot's own watchdog has stopped it long
#: before; a cable that is reseated, or a USB adapter that re-enumerates, within this time loses nothing.
RECONNECT_TIMEOUT_S = 30.0
#: Pause between reconnect attempts when the port itself is gone (s).
RECONNECT_RETRY_S = 0.5
#: SIPs kept for a slow reader before the oldest are dropped (5 s at 10 Hz).
MAX_PENDING_SIPS = 50
#: Resend the current setpoints (or PULSE) this often: well inside the 2 s watchdog, as ARIA's 500 ms.
KEEPALIVE_S = 0.3
#: After a reconnect, a pose this much further (m, rad) than the robot could have moved while the host was
#: away means the controller was reset: a brown-out with no reset packet still shows as a jump.
RESET_JUMP_MARGIN_M = 0.1
RESET_JUMP_MARGIN_RAD = 0.15
#: Braking assumed without a CONFIG packet (m/s², rad/s²): ARCOS's TransDecel and RotDecel defaults.
DEFAULT_DECEL_M_S2 = 0.3
DEFAULT_ROT_DECEL_RAD_S2 = math.radians(100.0)


@dataclass(frozen=True, slots=True)
class RobotState:
    """One SIP in SI units (REP-103: x forward, y left, yaw CCW) with the time it was received."""

    stamp: float
    x: float
    y: float
    yaw: float
    v: float
    w: float
    left_wheel_m_s: float
    right_wheel_m_s: float
    battery_v: float
    motors_enabled: bool
    estop: bool
    left_stall: bool
    right_stall: bool
    front_bumpers: int
    rear_bumpers: int
    sip: StandardSip
    #: Yaw rate from the gyro (rad/s, bias-corrected) over this SIP cycle, or None without a gyro.
    gyro_rad_s: float | None = None
    #: The sonar readings this SIP carried, in SI units with their transducers' poses.
    sonar: tuple[SonarReading, ...] = ()
    #: Counts the controller resets seen (:attr:`P3dxRobot.controller_resets`): x, y and yaw of states
    #: with different epochs are in different odometry frames, so no motion may be read between them.
    odometry_epoch: int = 0

    @property
    def stalled(self) -> bool:
        return self.left_stall or self.right_stall

    @property
    def bumped(self) -> bool:
        return bool(self.front_bumpers or self.rear_bumpers)


def _signed15(raw: int) -> int:
    return raw - 0x8000 if raw & 0x4000 else raw


class P3dxRobot:
    """A connected Pioneer. Use :meth:`connect`, and close it with ``with`` so the robot always stops."""

    def __init__(self, link: Link, *, max_vel_m_s: float | None = None, max_rotvel_rad_s: float | None = None,
                 switch_baud: bool = True, auto_reconnect: bool = True,
                 lost_link_timeout_s: float = LOST_LINK_TIMEOUT_S, keepalive_s: float = KEEPALIVE_S,
                 reconnect_timeout_s: float = RECONNECT_TIMEOUT_S,
                 laser_override: tuple[float, float, float] | None = None) -> None:
        self.link = link
        self.clock = link.clock
        self.switch_baud = switch_baud
        self.auto_reconnect = auto_reconnect
        self.lost_link_timeout_s = lost_link_timeout_s
        self.reconnect_timeout_s = reconnect_timeout_s
        self._reconnect_cancelled = False
        self.keepalive_s = keepalive_s
        self._laser_override = laser_override
        self._user_max_vel = max_vel_m_s
        self._user_max_rotvel = max_rotvel_rad_s
        self._decoder = FrameDecoder()
        self.identity: RobotIdentity | None = None
        self.params: RobotParams | None = None
        self.config: ConfigPacket | None = None
        self.encoder: EncoderPacket | None = None
        #: The most recent SIP, in SI units.
        self.state: RobotState | None = None
        #: SIPs received but not yet handed out by :meth:`read_state`, oldest first.
        self._pending: deque[RobotState] = deque(maxlen=MAX_PENDING_SIPS)
        #: SIPs dropped because the application did not read them in time.
        self.sips_dropped = 0
        self.connected = False
        self.lost = False
        self.reconnects = 0
        self.sips_received = 0
        self.malformed_sips = 0
        #: The gyro's ADC reading at rest, learnt while the wheels are still (ARIA's "still average").
        self.gyro_still_count = float(GYRO_STILL_COUNT)
        self._gyro_counts: list[int] | None = None
        self.last_malformed = ""
        self._first_sip_time: float | None = None
        self._unwrap = PositionUnwrapper()
        self._origin: tuple[int, int] | None = None
        #: Controller resets seen (a reset packet, or a pose jump after a reconnect); see
        #: :attr:`RobotState.odometry_epoch`.
        self.controller_resets = 0
        self._reset_announced = False
        #: The last state before the link was lost, kept to judge the first SIP after the reconnect.
        self._resumed_from: RobotState | None = None
        self._last_sip_time = 0.0
        self._last_tx = -math.inf
        self._want_motors = False
        self._setpoint = (0, 0)  # (mm/s, deg/s) last commanded
        self._last_clamp_warning = -math.inf
        self._closed = False
        #: Handlers of packet types this client does not parse itself (a simulated laser's chunks).
        self._listeners: dict[int, list[Callable[[Frame, float], None]]] = {}
        #: The simulator's true pose at every SIMSTAT (MobileSim/AMRISim after :meth:`request_sim_stat`),
        #: in its world frame; empty for a real robot.
        self.sim_truth: list[TruthSample] = []
        #: SIMSTAT was asked for: asked again after a reconnect (a new session starts without it).
        self._sim_stat_on = False
        self.malformed_simstats = 0

    # ------------------------------------------------------------------ life cycle
    @classmethod
    def connect(cls, url: str, **kwargs: object) -> P3dxRobot:
        """Open ``url`` and run the full handshake.

        :raises LinkError: the port cannot be opened.
        :raises HandshakeError: the far end does not complete the handshake (NotAPioneerError if it answers
            but is not a Pioneer we know).
        """
        link = open_link(url)
        robot = cls(link, **kwargs)  # type: ignore[arg-type]
        try:
            robot.handshake()
        except BaseException:
            link.close()
            raise
        return robot

    def __enter__(self) -> P3dxRobot:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def handshake(self) -> None:
        """SYNC0/1/2, OPEN, PULSE, CONFIG, the optional baud switch, and the first SIP."""
        self.connected = False
        self._decoder.reset()
        self._drain(0.1)
        self.identity = self._sync()
        self.params = params_for(self.identity.robot_class, self.identity.subclass, laser_override=self._laser_override)
        self._send(cmd.open_connection())
        self._send(cmd.pulse())
        # The odometry frame survives a reconnect (the wrap counters keep unwrapping) unless the first
        # SIP shows the controller was reset (see _on_sip).
        if self.state is not None:
            self._resumed_from = self.state
        self.state = None
        self._pending.clear()
        self.config = self._request_config()
        if self.config is None:
            log.warning("no CONFIG packet from %s within %.1f s; using parameter-file limits", self.link.url, CONFIG_TIMEOUT_S)
        self._maybe_switch_baud()
        if self.config is not None and self.config.gyro_type == 1:
            self._send(cmd.request_gyro(True))
        if self.state is None:
            self._wait_for(lambda f: self.state is not None, 1.0)
        if self.state is None:
            if self.malformed_sips:
                raise HandshakeError(f"{self.link.url} sends malformed SIPs: {self.last_malformed}", stage="sip")
            raise HandshakeError(f"{self.link.url} opened the connection but sends no SIPs", stage="sip")
        self.connected = True
        self.lost = False
        self._last_sip_time = self.clock.now()
        log.info("connected to %s: %s %s %r at %d baud", self.link.url, self.identity.robot_class,
                 self.identity.subclass, self.identity.name, self.link.baudrate)

    def close(self) -> None:
        """Stop, disable the motors, CLOSE and release the port. Idempotent; safe on a dead link."""
        if self._closed:
            return
        self._closed = True
        if self.connected:
            try:
                self._send(cmd.vel(0))
                self._send(cmd.rvel(0))
                self._send(cmd.enable_motors(False))
                self._pump(0.1)
                self._send(cmd.close_connection())
                self._pump(0.05)  # let CLOSE leave the UART before the port goes (ARIA waits a whole second)
            except LinkError as exc:
                log.warning("could not send the stop sequence: %s", exc)
        self.connected = False
        self.link.close()

    # ------------------------------------------------------------------ the SIP stream
    def read_state(self, timeout: float | None = None) -> RobotState:
        """The next SIP in SI units, in order and each exactly once, keeping the robot's watchdog fed.

        :raises ConnectionLost: no SIP within the lost-link timeout and no reconnect succeeded.
        """
        if self._closed:
            raise ConnectionLost("the robot connection is closed")
        if self.lost:
            self._try_reconnect()
        deadline = self.clock.now() + (self.lost_link_timeout_s if timeout is None else timeout)
        while not self._pending:
            if not self.lost:
                self._keepalive()
                wait = min(deadline, self._last_sip_time + self.lost_link_timeout_s) - self.clock.now()
                try:
                    self._pump(max(0.0, wait) + 1e-6)
                except LinkError as exc:
                    self._mark_lost(str(exc))
            if self._pending:
                break
            now = self.clock.now()
            if self.lost or now - self._last_sip_time > self.lost_link_timeout_s:
                self._mark_lost(f"no SIP from {self.link.url} for {now - self._last_sip_time:.2f} s")
                self._try_reconnect()
                deadline = self.clock.now() + self.lost_link_timeout_s
            elif now >= deadline:
                raise ConnectionLost(f"no SIP within {timeout} s")
        self._keepalive()
        return self._pending.popleft()

    def take_backlog(self) -> list[RobotState]:
        """The SIPs still queued behind the one :meth:`read_state` returned, oldest first, and the queue
        emptied: what a host that was late (frozen, swapped out) catches up on, so that it acts on the
        newest state and not on one from seconds ago."""
        backlog = list(self._pending)
        self._pending.clear()
        return backlog

    @property
    def sip_rate_hz(self) -> float:
        """SIPs per second since the first one (0 before two arrive)."""
        if self._first_sip_time is None or self.sips_received < 2:
            return 0.0
        span = self._last_sip_time - self._first_sip_time
        return (self.sips_received - 1) / span if span > 0 else 0.0

    # ------------------------------------------------------------------ commands
    def enable_motors(self, on: bool = True) -> None:
        self._require_link()
        self._want_motors = on
        if not on:
            self._setpoint = (0, 0)
        self._send(cmd.enable_motors(on))

    def drive(self, v_m_s: float, w_rad_s: float) -> tuple[float, float]:
        """Command body velocities, clamped to the robot's and the user's limits.

        :returns: the (v, w) actually sent, after clamping and unit rounding.
        :raises ConnectionLost: while the link is down.
        """
        self._require_link()
        v_max, w_max = self.velocity_limits
        v = min(max(v_m_s, -v_max), v_max)
        w = min(max(w_rad_s, -w_max), w_max)
        if (v, w) != (v_m_s, w_rad_s) and self.clock.now() - self._last_clamp_warning > 1.0:
            self._last_clamp_warning = self.clock.now()
            log.warning("velocity (%.3f m/s, %.3f rad/s) clamped to (%.3f, %.3f)", v_m_s, w_rad_s, v, w)
        assert self.params is not None
        mm_s = round(v * 1000.0 / self.params.vel_conv)
        deg_s = round(math.degrees(w))
        self._setpoint = (mm_s, deg_s)
        self._send(cmd.vel(mm_s) + cmd.rvel(deg_s))
        return mm_s / 1000.0 * self.params.vel_conv, math.radians(deg_s)

    def drive_wheels(self, left_m_s: float, right_m_s: float) -> None:
        """Independent wheel velocities (VEL2), each clamped to the translational limit."""
        self._require_link()
        assert self.params is not None
        v_max = self.velocity_limits[0]
        units = [round(min(max(s, -v_max), v_max) * 1000.0 / self.params.vel2_divisor) for s in (left_m_s, right_m_s)]
        units = [min(max(u, -127), 127) for u in units]
        self._send(cmd.vel2(units[0], units[1]))

    def stop(self) -> None:
        """Zero both velocity setpoints (the motors stay enabled)."""
        self._require_link()
        self._setpoint = (0, 0)
        self._send(cmd.vel(0) + cmd.rvel(0))

    def estop(self) -> None:
        """Stop at the firmware's maximum deceleration (ESTOP), not the SETA ramp; the motors stay
        enabled. AMRISim drops motion commands until the robot stands still, so this is a commitment to
        a full stop (firmware_protocol.md)."""
        self._require_link()
        self._setpoint = (0, 0)
        self._send(cmd.estop())

    def request_sim_stat(self, on: bool = True) -> None:
        """Ask a simulator for SIMSTAT before every SIP (its true pose fills :attr:`sim_truth`), or stop.
        A real controller ignores the command (firmware_protocol.md §9.1)."""
        self._require_link()
        self._sim_stat_on = on
        self._send(sim_stat(SIMSTAT_CONTINUOUS if on else SIMSTAT_STOP))

    def add_listener(self, packet_types: Iterable[int], handler: Callable[[Frame, float], None]) -> None:
        """Call ``handler(frame, arrival_time)`` for every packet of these types, as it is read.

        How a device that speaks inside the robot link (the simulator's laser) gets its packets without a
        second reader on the link: whoever reads the robot (:meth:`read_state`, :meth:`pump`) hands them on."""
        for t in packet_types:
            self._listeners.setdefault(int(t), []).append(handler)

    def remove_listener(self, handler: Callable[[Frame, float], None]) -> None:
        for handlers in self._listeners.values():
            while handler in handlers:
                handlers.remove(handler)

    def pump(self, timeout: float) -> None:
        """Read and handle what arrives within ``timeout`` s (returning early once anything does): SIPs
        queue for :meth:`read_state`, other packets go to their listeners.

        :raises LinkError: the link failed (the next :meth:`read_state` reconnects).
        """
        if self._closed:
            raise ConnectionLost("the robot connection is closed")
        self._pump(timeout)

    def send_raw(self, packet: bytes) -> None:
        """Send a pre-built command packet (see :mod:`p3dx_driver.protocol.commands`)."""
        self._require_link()
        self._send(packet)

    @property
    def velocity_limits(self) -> tuple[float, float]:
        """(m/s, rad/s): the least of the firmware's absolute maxima, its CONFIG maxima and the user's."""
        assert self.params is not None
        v, w = self.params.max_vel_m_s, self.params.max_rotvel_rad_s
        if self.config is not None and self.config.trans_vel_max_mm_s > 0:
            v = min(v, self.config.trans_vel_max_mm_s / 1000.0)
        if self.config is not None and self.config.rot_vel_max_deg_s > 0:
            w = min(w, math.radians(self.config.rot_vel_max_deg_s))
        if self._user_max_vel is not None:
            v = min(v, self._user_max_vel)
        if self._user_max_rotvel is not None:
            w = min(w, self._user_max_rotvel)
        return v, w

    # ------------------------------------------------------------------ internals
    def _send(self, data: bytes) -> None:
        self.link.write(data)
        self._last_tx = self.clock.now()

    def _require_link(self) -> None:
        if self._closed or not self.connected or self.lost:
            raise ConnectionLost(f"the link to {self.link.url} is down; command refused")

    def _keepalive(self) -> None:
        if self.clock.now() - self._last_tx < self.keepalive_s:
            return
        data = cmd.pulse()
        if self._setpoint != (0, 0):
            data = cmd.vel(self._setpoint[0]) + cmd.rvel(self._setpoint[1])
        if self._want_motors and self.state is not None and not self.state.motors_enabled and not self.state.estop:
            data = cmd.enable_motors(True) + data
        self._send(data)

    def _pump(self, timeout: float) -> list[Frame]:
        """Read for up to ``timeout`` s (returning early once anything arrives) and handle the frames."""
        data = self.link.read(max(0.0, timeout))
        frames = self._decoder.feed(data) if data else []
        for frame in frames:
            self._handle(frame)
        return frames

    def _handle(self, frame: Frame) -> None:
        if frame.type & 0xF0 == 0x30 and self.params is not None:
            try:
                sip = parse_sip(frame.type, frame.payload)
            except PacketError as exc:
                self.malformed_sips += 1
                self.last_malformed = str(exc)
                log.warning("dropped a malformed SIP: %s", exc)
                return
            self._on_sip(sip)
        elif frame.type == CONFIG_PACKET:
            self.config = parse_config(frame.payload)
        elif frame.type == GYRO_PACKET:
            try:
                self._gyro_counts = [r for r, _ in parse_gyro(frame.payload).readings]
            except PacketError as exc:
                log.warning("dropped a malformed GYRO packet: %s", exc)
        elif frame.type == ENCODER_PACKET:
            try:
                self.encoder = parse_encoder(frame.payload)
            except PacketError as exc:
                log.warning("dropped a malformed ENCODER packet: %s", exc)
        elif frame.type == SIMSTAT_PACKET:
            self._on_simstat(frame)
        elif frame.type in RESET_PACKETS and self.connected:
            self._reset_announced = True
            self._mark_lost("the microcontroller reset")
        for handler in self._listeners.get(frame.type, ()):
            handler(frame, self.clock.now())

    def _on_simstat(self, frame: Frame) -> None:
        try:
            stat = parse_simstat(frame.payload)
        except PacketError as exc:
            self.malformed_simstats += 1
            log.warning("dropped a malformed SIMSTAT packet: %s", exc)
            return
        s = self.state
        self.sim_truth.append(TruthSample(self.clock.now(), *stat.pose, s.v if s else 0.0, s.w if s else 0.0,
                                          s.stalled if s else False))

    def _on_sip(self, sip: StandardSip) -> None:
        p = self.params
        assert p is not None
        now = self.clock.now()
        if self._resumed_from is not None:
            self._judge_resumed(sip, now)
        if self._origin is None:
            self._origin = (_signed15(sip.x_raw), _signed15(sip.y_raw))
        cx, cy = self._unwrap.update(sip.x_raw, sip.y_raw)
        left = sip.left_vel_mm_s * p.vel_conv / 1000.0
        right = sip.right_vel_mm_s * p.vel_conv / 1000.0
        w = math.radians(sip.rotvel_x10 / 10.0) if sip.rotvel_x10 is not None else (right - left) * 1000.0 / 2.0 * p.diff_conv
        gyro = None
        if self._gyro_counts:
            raw = sum(self._gyro_counts) / len(self._gyro_counts)
            if sip.left_vel_mm_s == 0 and sip.right_vel_mm_s == 0:  # at rest: learn the bias
                self.gyro_still_count += 0.1 * (raw - self.gyro_still_count)
            gyro = math.radians(-(raw - self.gyro_still_count) * GYRO_DEG_S_PER_COUNT * p.gyro_scaler)
            self._gyro_counts = None
        self.state = RobotState(
            stamp=now, x=(self._origin[0] + cx) * p.dist_conv / 1000.0, y=(self._origin[1] + cy) * p.dist_conv / 1000.0,
            yaw=float(wrap_angle(sip.th_raw * p.angle_conv)), v=0.5 * (left + right), w=w,
            left_wheel_m_s=left, right_wheel_m_s=right, battery_v=sip.battery_v, motors_enabled=sip.motors_enabled,
            estop=sip.estop_pressed, left_stall=sip.left_stall, right_stall=sip.right_stall,
            front_bumpers=sip.front_bumpers, rear_bumpers=sip.rear_bumpers, sip=sip, gyro_rad_s=gyro,
            sonar=sonar_readings(sip.sonar, p) if sip.sonar else (), odometry_epoch=self.controller_resets,
        )
        if len(self._pending) == self._pending.maxlen:
            self.sips_dropped += 1
        self._pending.append(self.state)
        self.sips_received += 1
        if self._first_sip_time is None:
            self._first_sip_time = now
        self._last_sip_time = now

    def _judge_resumed(self, sip: StandardSip, now: float) -> None:
        """The first SIP after a reconnect: was the controller reset meanwhile? A reset packet says so. A
        brown-out may send none; then the pose says so: it jumped further than the robot could have
        coasted on its last velocity until its watchdog stopped it, and braked (the reconnect itself
        proves nothing: our CLOSE at every baud ends a session that survived). Then the odometry starts
        a new epoch, counted from this SIP."""
        before, self._resumed_from = self._resumed_from, None
        assert before is not None and self.params is not None
        p = self.params
        old = before.sip
        jump_m = math.hypot(wrap_delta(sip.x_raw - old.x_raw), wrap_delta(sip.y_raw - old.y_raw)) * p.dist_conv / 1000.0
        jump_rad = abs(float(wrap_angle((sip.th_raw - old.th_raw) * p.angle_conv)))
        coast_s = min(now - before.stamp, self.watchdog_s)
        decel, rot_decel = self._decelerations()
        # The firmware drives on toward the last setpoint, so the faster of it and the last measured speed.
        v = max(abs(before.v), abs(self._setpoint[0]) * p.vel_conv / 1000.0)
        w = max(abs(before.w), math.radians(abs(self._setpoint[1])))
        coast_m = v * coast_s + v * v / (2.0 * decel)
        coast_rad = w * coast_s + w * w / (2.0 * rot_decel)
        jumped = jump_m > coast_m + RESET_JUMP_MARGIN_M or jump_rad > coast_rad + RESET_JUMP_MARGIN_RAD
        if not (self._reset_announced or jumped):
            return
        why = "reset packet" if self._reset_announced else \
            f"the pose jumped {jump_m:.2f} m / {math.degrees(jump_rad):.0f} deg"
        self._reset_announced = False
        self.controller_resets += 1
        self._unwrap, self._origin = PositionUnwrapper(), None  # counting starts again at this SIP
        log.warning("the controller was reset while the link was down (%s): odometry epoch %d", why,
                    self.controller_resets)

    def _decelerations(self) -> tuple[float, float]:
        """The controller's braking (m/s², rad/s²): CONFIG's, or ARCOS's slowest defaults without one."""
        c = self.config
        decel = c.trans_decel_mm_s2 / 1000.0 if c is not None and c.trans_decel_mm_s2 > 0 else DEFAULT_DECEL_M_S2
        rot = math.radians(c.rot_decel_deg_s2) if c is not None and c.rot_decel_deg_s2 > 0 else DEFAULT_ROT_DECEL_RAD_S2
        return decel, rot

    @property
    def watchdog_s(self) -> float:
        """The controller's watchdog (CONFIG), or ARCOS's 2 s default without a CONFIG."""
        return self.config.watchdog_ms / 1000.0 if self.config is not None and self.config.watchdog_ms else 2.0

    def _wait_for(self, predicate, timeout: float) -> Frame | None:  # type: ignore[no-untyped-def]
        deadline = self.clock.now() + timeout
        while (left := deadline - self.clock.now()) > 0:
            for frame in self._pump(left):
                if predicate(frame):
                    return frame
        return None

    def _drain(self, quiet_s: float) -> None:
        """Discard whatever the far end is still sending until it has been quiet for ``quiet_s``."""
        limit = self.clock.now() + 5 * quiet_s
        while self.clock.now() < limit and self.link.read(quiet_s):
            pass
        self._decoder.reset()

    def _sync(self) -> RobotIdentity:
        step, silences, wrong = 0, 0, 0
        while True:
            self._send(cmd.sync(step))
            frame = self._wait_for(lambda f: True, SYNC_REPLY_TIMEOUT_S)
            if frame is None:
                silences += 1
                if silences >= MAX_SYNC_SILENCES:
                    if self._decoder.junk_bytes or self._decoder.rejected:
                        raise NotAPioneerError(f"{self.link.url} answers with bytes that are not ARCOS packets "
                                               "(wrong device or baud rate?)", stage=f"sync{step}")
                    raise HandshakeError(f"no answer from {self.link.url} to SYNC{step} after {silences} tries "
                                         "(robot off, wrong port, or not a Pioneer?)", stage=f"sync{step}")
                # A robot left synced or open by a dead client ignores SYNC0, maybe at another baud rate:
                # CLOSE at every rate (as ARIA does) puts it back to waiting at its power-up rate.
                self._close_at_every_baud()
                self._drain(0.1)
                step = 0
                continue
            if frame.type == step:
                if step == 2:
                    try:
                        return parse_identity(frame.payload)
                    except PacketError as exc:
                        raise NotAPioneerError(f"{self.link.url}: malformed SYNC2 reply: {exc}", stage="sync2") from None
                step += 1
                continue
            wrong += 1
            if wrong > MAX_SYNC_WRONG_REPLIES:
                raise NotAPioneerError(f"{self.link.url} answers, but not as a Pioneer (packet type 0x{frame.type:02X})",
                                       stage=f"sync{step}")
            if frame.type & 0xF0 == 0x30:
                log.info("robot at %s was still open from an earlier session; closing it first", self.link.url)
                self._send(cmd.close_connection())
            self._drain(0.2)
            step = 0

    def _close_at_every_baud(self) -> None:
        if not self.link.is_serial:
            self._send(cmd.close_connection())
            return
        home = self.link.baudrate
        for baud in (9600, 38400, 115200, 19200, 57600):
            self.link.set_baudrate(baud)
            self._send(cmd.close_connection())
            self.clock.sleep(0.003)
        self.link.set_baudrate(home)

    def _request_config(self) -> ConfigPacket | None:
        deadline = self.clock.now() + CONFIG_TIMEOUT_S
        while self.clock.now() < deadline:
            self._send(cmd.request_config())
            frame = self._wait_for(lambda f: f.type == CONFIG_PACKET, min(CONFIG_RETRY_S, deadline - self.clock.now()))
            if frame is not None:
                return parse_config(frame.payload)
        return None

    def _maybe_switch_baud(self) -> None:
        assert self.params is not None
        target = self.params.switch_to_baud
        old = self.link.baudrate
        if not (self.switch_baud and self.link.is_serial and self.config is not None and self.config.auto_baud == 2
                and target > old):
            return
        self._send(cmd.hostbaud(target))
        self.clock.sleep(0.01)
        self.link.set_baudrate(target)
        self._decoder.reset()
        self.clock.sleep(0.01)
        deadline = self.clock.now() + BAUD_CONFIRM_S
        while self.clock.now() < deadline:
            self._send(cmd.pulse())
            if self._wait_for(lambda f: True, min(0.1, deadline - self.clock.now())) is not None:
                log.info("switched %s to %d baud", self.link.url, target)
                return
        log.warning("robot did not answer at %d baud; staying at %d", target, old)
        self.link.set_baudrate(old)
        self._decoder.reset()
        self._drain(0.6)  # the robot falls back after 0.5 s of silence at the new rate

    def _mark_lost(self, why: str) -> None:
        if not self.lost:
            log.warning("link lost: %s", why)
        self.lost = True

    def cancel_reconnect(self) -> None:
        """Give up a reconnect in progress after its current attempt (safe from a signal handler)."""
        self._reconnect_cancelled = True

    def _try_reconnect(self) -> None:
        """Reopen the port and handshake again, retrying for ``reconnect_timeout_s``.

        :raises ConnectionLost: reconnecting is off, or every attempt failed.
        """
        if not self.auto_reconnect:
            raise ConnectionLost(f"link to {self.link.url} lost")
        want_motors = self._want_motors
        give_up = self.clock.now() + self.reconnect_timeout_s
        self._reconnect_cancelled = False
        while True:
            try:
                self.link.reopen()
                self.handshake()
                break
            except (P3dxError, OSError) as exc:  # a vanishing USB adapter raises serial/OS errors too
                if self._reconnect_cancelled:
                    raise ConnectionLost(f"link to {self.link.url} lost; reconnecting cancelled") from None
                if self.clock.now() >= give_up:
                    raise ConnectionLost(f"link to {self.link.url} lost; reconnect failed for "
                                         f"{self.reconnect_timeout_s:.0f} s: {exc}") from None
                log.warning("reconnect to %s failed (%s); retrying", self.link.url, exc)
                self.clock.sleep(RECONNECT_RETRY_S)
        self.reconnects += 1
        self._setpoint = (0, 0)
        if want_motors:
            self.enable_motors(True)
        if self._sim_stat_on:
            self.request_sim_stat(True)
        log.info("reconnected to %s (reconnect #%d)", self.link.url, self.reconnects)
