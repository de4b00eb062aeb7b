"""The emulated microcontroller at the byte level, fed the exact sequences ARIA and p2os send."""

from __future__ import annotations

import math

import numpy as np

import pytest

from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig, SyncState
from p3dx_driver.protocol import commands as cmd
from p3dx_driver.protocol.config import parse_config
from p3dx_driver.protocol.framing import Frame, FrameDecoder
from p3dx_driver.protocol.sip import CONFIG_PACKET, ENCODER_PACKET, SIP_MOVING, SIP_STOPPED, parse_encoder, parse_sip
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.transport.lockstep import LockstepLink

SYNC0, SYNC1, SYNC2 = (bytes.fromhex(h) for h in ("FAFB03000000", "FAFB03010001", "FAFB03020002"))
ARIA_OPEN = bytes.fromhex("FAFB06013B0100023B")
ARIA_CLOSE = bytes.fromhex("FAFB06023B0100033B")


class Host:
    """Feeds bytes to an emulator on a fake timeline and decodes what comes back."""

    def __init__(self, **config: object) -> None:
        self.emu = ArcosEmulator(EmulatorConfig(**config))  # type: ignore[arg-type]
        self.t = 0.0
        self.decoder = FrameDecoder()

    def send(self, data: bytes, dt: float = 0.0) -> list[Frame]:
        self.t += dt
        self.emu.receive(data, self.t)
        return self.decoder.feed(self.emu.take_output())

    def wait(self, dt: float, keepalive: bool = True) -> list[Frame]:
        """Let ``dt`` pass; a live host sends PULSE every 0.5 s meanwhile, as ARIA does."""
        frames: list[Frame] = []
        end = self.t + dt
        while self.t < end - 1e-9:
            self.t = min(end, self.t + 0.5)
            self.emu.advance(self.t)
            if keepalive:
                self.emu.receive(cmd.pulse(), self.t)
            frames += self.decoder.feed(self.emu.take_output())
        return frames

    def sips(self, frames: list[Frame]):
        return [parse_sip(f.type, f.payload) for f in frames if f.type in (SIP_STOPPED, SIP_MOVING)]


def open_like_aria(host: Host) -> None:
    assert host.send(b"WMS2\r") == []  # ARIA's radio-modem junk comes first
    assert host.send(SYNC0) == [Frame(0, b"")]
    assert host.send(SYNC1) == [Frame(1, b"")]
    (reply,) = host.send(SYNC2)
    assert reply.type == 2 and reply.payload.split(b"\0")[:3] == [b"P3DX-EMU", b"Pioneer", b"p3dx-sh"]
    assert host.send(ARIA_OPEN, dt=0.1) == []
    assert host.emu.state is SyncState.OPEN


def test_aria_handshake_bytes_and_sip_stream() -> None:
    host = Host()
    open_like_aria(host)
    (config,) = host.send(bytes.fromhex("FAFB06123B0100133B"))  # CONFIG with int 1, as ARIA asks
    assert config.type == CONFIG_PACKET and parse_config(config.payload).subclass == "p3dx-sh"
    sips = host.sips(host.wait(1.0))
    assert len(sips) == 10  # one SIP per 100 ms cycle
    assert not sips[-1].motors_enabled  # motors are disabled after every connect
    host.send(ARIA_CLOSE)
    assert host.emu.state is SyncState.WAIT0
    assert host.sips(host.wait(1.0)) == []  # CLOSE stops the SIPs


def test_p2os_handshake_without_arguments() -> None:
    host = Host()
    for sync in (SYNC0, SYNC1, SYNC2):
        host.send(sync)
    host.send(SYNC1)  # p2os sends OPEN with no argument
    host.send(SYNC0)  # and a PULSE straight after
    assert host.emu.state is SyncState.OPEN
    assert len(host.sips(host.wait(0.5))) == 5


def test_wrong_sync_sequence_restarts_at_sync0() -> None:
    host = Host()
    host.send(SYNC0)
    assert host.send(SYNC2) == []  # out of order: no reply, back to the start
    assert host.emu.state is SyncState.WAIT0
    assert host.send(SYNC1) == []  # SYNC1 without SYNC0 is ignored
    assert host.send(SYNC0) == [Frame(0, b"")]
    assert host.send(SYNC0) == [Frame(0, b"")]  # a repeated SYNC0 restarts at step 1
    assert host.send(SYNC1) == [Frame(1, b"")]


def test_sync_on_an_open_robot_gets_sips_back() -> None:
    host = Host()
    open_like_aria(host)
    host.send(SYNC0)  # in OPEN state this is a PULSE, so the client sees SIPs, not an echo
    frames = host.wait(0.2)
    assert frames and all(f.type in (SIP_STOPPED, SIP_MOVING) for f in frames)


def test_vel2_aria_sign_magnitude_trap() -> None:
    host = Host()
    open_like_aria(host)
    host.send(cmd.enable_motors(True))
    host.send(bytes.fromhex("FAFB06201BFD041D1F"))  # ARIA's VEL2 left=-5, right=+3
    host.wait(3.0)
    left, right = host.emu.odometry.left_speed, host.emu.odometry.right_speed
    assert left == pytest.approx(-0.100, abs=1e-6) and right == pytest.approx(0.060, abs=1e-6)


def test_setv_limits_velocity_and_close_restores_defaults() -> None:
    host = Host()
    open_like_aria(host)
    host.send(cmd.set_max_vel(200) + cmd.enable_motors(True) + cmd.vel(500))
    host.wait(3.0)
    assert host.emu.velocity[0] == pytest.approx(0.2)
    host.send(ARIA_CLOSE)
    assert host.emu.limits.max_vel_m_s == pytest.approx(1.2) and not host.emu.motors_enabled


def test_seta_changes_the_ramp() -> None:
    host = Host()
    open_like_aria(host)
    host.send(cmd.set_accel(1000) + cmd.enable_motors(True) + cmd.vel(500))
    host.wait(0.3)
    assert host.emu.velocity[0] == pytest.approx(0.3, abs=1e-6)  # 1 m/s^2 for 0.3 s


def test_seto_head_move_and_encoder_stream() -> None:
    host = Host()
    open_like_aria(host)
    host.send(cmd.enable_motors(True) + cmd.move(500))
    host.wait(6.0)
    assert host.emu.odom_pose[0] == pytest.approx(0.5, abs=0.005)
    host.send(cmd.head(90))
    host.wait(6.0)
    assert host.emu.odom_pose[2] == pytest.approx(math.pi / 2, abs=0.01)
    host.send(cmd.reset_odometry())
    assert host.emu.odom_pose == (0.0, 0.0, 0.0)
    frames = host.send(cmd.request_encoder(2)) + host.wait(0.5)
    encoders = [parse_encoder(f.payload) for f in frames if f.type == ENCODER_PACKET]
    assert len(encoders) == 5 and encoders[-1].left_ticks > 0


def test_stall_and_front_bumper_when_driving_into_a_wall() -> None:
    wall_x = 1.0
    front = EmulatorConfig().start_pose[0] + 0.21  # the footprint reaches 0.21 m ahead of the turning centre

    def wall(a, b):
        if b[0] + 0.21 <= wall_x:
            return 1.0, None
        return max(0.0, (wall_x - 0.21 - a[0]) / (b[0] - a[0])), (0.21, 0.0)

    assert front < wall_x
    emu = ArcosEmulator(EmulatorConfig(), collision=wall)
    with P3dxRobot(LockstepLink(emu)) as robot:
        robot.handshake()
        robot.enable_motors(True)
        robot.drive(0.3, 0.0)
        for _ in range(80):
            state = robot.read_state()
        assert state.left_stall and state.right_stall
        assert state.front_bumpers and not state.rear_bumpers
        assert emu.true_pose[0] + 0.21 == pytest.approx(wall_x) and emu.collisions == 1
        assert emu.ground_truth[-1].stalled and emu.collision_events[0].x < wall_x


def test_controller_reset_drops_the_connection_and_the_client_reconnects() -> None:
    emu = ArcosEmulator(EmulatorConfig())
    with P3dxRobot(LockstepLink(emu)) as robot:
        robot.handshake()
        robot.read_state()
        emu.reset_controller()
        for _ in range(5):
            robot.read_state()
        assert robot.reconnects == 1 and emu.state is SyncState.OPEN


def test_every_sip_is_delivered_once_in_order() -> None:
    emu = ArcosEmulator(EmulatorConfig())
    link = LockstepLink(emu)
    with P3dxRobot(link) as robot:
        robot.handshake()
        first = robot.read_state()
        link.clock.sleep(0.55)  # the application was busy for five cycles
        stamps = [robot.read_state() for _ in range(8)]
        assert robot.sips_dropped == 0
        xs = [s.sip for s in stamps]
        assert len(xs) == 8 and first.stamp <= stamps[0].stamp


def test_gyro_packets_bias_learnt_at_rest_then_rate_measured() -> None:
    from p3dx_driver.emulator.arcos_robot import GyroError

    emu = ArcosEmulator(EmulatorConfig(gyro=GyroError(bias_deg_s=2.0, noise_deg_s=0.3), seed=4))
    with P3dxRobot(LockstepLink(emu)) as robot:
        robot.handshake()
        assert robot.config is not None and robot.config.gyro_type == 1
        for _ in range(100):  # 10 s at rest: the driver learns the still reading (the bias)
            state = robot.read_state()
        assert state.gyro_rad_s is not None and abs(math.degrees(state.gyro_rad_s)) < 0.6
        robot.enable_motors(True)
        robot.drive(0.0, math.radians(30))
        rates = []
        for _ in range(60):
            state = robot.read_state()
            rates.append(math.degrees(state.gyro_rad_s))
        assert np.mean(rates[-20:]) == pytest.approx(30.0, abs=1.0)


def test_wheel_speeds_stay_sane_when_time_advances_in_slivers() -> None:
    """Wheel speeds are travel over the SIP cycle: a 1e-13 s physics sliver with slip noise once overflowed a SIP."""
    from p3dx_driver.emulator.arcos_robot import OdometryError

    host = Host(odometry_error=OdometryError(slip_std=0.05), seed=3)
    open_like_aria(host)
    host.send(cmd.enable_motors(True) + cmd.vel(400))
    frames = []
    for k in range(3000):  # ragged advances that land a hair either side of SIP boundaries
        host.t += 0.1 / 3 + (1e-13 if k % 2 else -1e-13)
        host.emu.advance(host.t)
        if k % 10 == 0:
            host.emu.receive(cmd.pulse(), host.t)
        frames += host.decoder.feed(host.emu.take_output())
    sips = host.sips(frames)
    assert len(sips) > 900
    assert max(abs(s.left_vel_mm_s) for s in sips[20:]) < 600
