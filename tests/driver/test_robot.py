"""The driver against the emulator through real bytes: lockstep, a real pty and TCP loopback."""

from __future__ import annotations

import logging
import math
import os
import pty

import pytest

from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig, SyncState
from p3dx_driver.errors import ConnectionLost
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.transport.faults import FaultInjector
from p3dx_driver.transport.lockstep import LockstepLink
from tests.driver.conftest import wait_until


def drive_square_leg(robot: P3dxRobot) -> None:
    """Drive 1 m forward at 0.3 m/s, rotate 90 degrees, stop: closed loop on the driver's own odometry."""
    robot.enable_motors(True)
    start = robot.read_state()
    robot.drive(0.3, 0.0)
    state = start
    # stop early by the distance the 0.3 m/s^2 deceleration still covers: v^2 / (2 a) = 0.15 m
    while state.x - start.x < 1.0 - 0.15:
        state = robot.read_state()
    robot.stop()
    while abs(state.v) > 1e-3:
        state = robot.read_state()
    robot.drive(0.0, math.radians(30))
    # 30 deg/s at 100 deg/s^2 decelerates over 4.5 degrees
    while state.yaw < math.radians(90 - 4.5):
        state = robot.read_state()
    robot.stop()
    while abs(state.w) > 1e-3 or abs(state.v) > 1e-3:
        state = robot.read_state()


def assert_pose_matches(state, odom: tuple[float, float, float]) -> None:
    assert state.x == pytest.approx(odom[0], abs=0.0011)
    assert state.y == pytest.approx(odom[1], abs=0.0011)
    assert state.yaw == pytest.approx(odom[2], abs=2 * math.pi / 4096)


def test_drive_and_turn_lockstep(lockstep) -> None:
    link = lockstep()
    with P3dxRobot(link) as robot:
        robot.handshake()
        drive_square_leg(robot)
        state = robot.read_state()
        assert_pose_matches(state, link.emulator.odom_pose)
        assert state.x == pytest.approx(1.0, abs=0.03)
        assert math.degrees(state.yaw) == pytest.approx(90.0, abs=2.0)
    assert link.emulator.state is SyncState.WAIT0
    assert not link.emulator.motors_enabled


def test_drive_and_turn_over_real_link(served) -> None:
    url, server = served
    with P3dxRobot.connect(url) as robot:
        drive_square_leg(robot)
        state = robot.read_state()
        with server.lock:
            odom = server.emulator.odom_pose
        assert_pose_matches(state, odom)
        assert state.x == pytest.approx(1.0, abs=0.05)
        assert math.degrees(state.yaw) == pytest.approx(90.0, abs=3.0)
    assert wait_until(lambda: server.emulator.state is SyncState.WAIT0)
    assert not server.emulator.motors_enabled


def test_pty_handshake_switches_to_38400(served) -> None:
    url, server = served
    with P3dxRobot.connect(url) as robot:
        robot.read_state()
        expected = 38400 if url.startswith("/") else 9600  # ARIA switches baud only on serial links
        assert robot.link.baudrate == expected
        with server.lock:
            assert server.emulator.baud == expected


def test_baud_switch_falls_back_when_robot_does_not_follow(lockstep) -> None:
    link = lockstep(honour_hostbaud=False)
    with P3dxRobot(link) as robot:
        robot.handshake()
        assert robot.link.baudrate == 9600
        assert robot.read_state().battery_v > 11


def test_watchdog_stops_robot_when_host_goes_silent(lockstep) -> None:
    link = lockstep()
    robot = P3dxRobot(link)
    robot.handshake()
    robot.enable_motors(True)
    robot.drive(0.3, 0.0)
    t0 = link.clock.now()
    while link.clock.now() - t0 < 2.0:
        robot.read_state()  # cruising at 0.3 m/s, keep-alive flowing
    emu = link.emulator
    assert emu.velocity[0] == pytest.approx(0.3)
    silent_from = link.clock.now()
    emu.advance(silent_from + 1.9)
    assert not emu.watchdog_tripped and emu.velocity[0] == pytest.approx(0.3)
    emu.advance(silent_from + 2.0 + 0.3 / 0.3 + 0.02)  # watchdog time, then the deceleration ramp
    assert emu.watchdog_tripped
    assert emu.velocity == (0.0, 0.0)
    link.clock.advance_to(emu.now)
    robot.read_state()  # the host comes back: the robot resumes its setpoint
    emu.advance(emu.now + 0.5)
    assert not emu.watchdog_tripped and emu.velocity[0] > 0.1
    robot.close()


def test_keepalive_prevents_watchdog_while_host_alive(lockstep) -> None:
    link = lockstep()
    with P3dxRobot(link) as robot:
        robot.handshake()
        robot.enable_motors(True)
        t0 = link.clock.now()
        while link.clock.now() - t0 < 10.0:  # stopped robot, nothing but keep-alives for 10 s
            robot.read_state()
        assert not link.emulator.watchdog_tripped
        assert link.emulator.motors_enabled


def test_lost_link_is_detected_and_reconnected(lockstep) -> None:
    link = lockstep()
    with P3dxRobot(link, reconnect_timeout_s=5.0) as robot:
        robot.handshake()
        robot.enable_motors(True)
        robot.drive(0.2, 0.0)
        for _ in range(5):
            robot.read_state()
        link.to_robot.cut = link.to_host.cut = True  # the cable is pulled
        t_cut = link.clock.now()
        with pytest.raises(ConnectionLost, match="reconnect failed for 5 s"):
            for _ in range(30):
                robot.read_state()
        assert robot.lost and link.clock.now() - t_cut >= 5.0  # retried for the whole window first
        with pytest.raises(ConnectionLost):
            robot.drive(0.2, 0.0)  # commands are refused while the link is down
        link.to_robot.cut = link.to_host.cut = False
        state = robot.read_state()
        assert robot.reconnects == 1 and not robot.lost
        for _ in range(3):
            state = robot.read_state()
        assert state.motors_enabled  # the motor state the application asked for is restored
        assert link.emulator.velocity == (0.0, 0.0)  # but no stale velocity is resumed


def test_reconnect_over_pty_after_cable_drop() -> None:
    from p3dx_driver.emulator.server import PtyServer

    server = PtyServer(ArcosEmulator(EmulatorConfig()))
    server.start()
    try:
        with P3dxRobot.connect(server.port, reconnect_timeout_s=0.5) as robot:
            robot.read_state()
            server.pause(True)
            with pytest.raises(ConnectionLost):
                for _ in range(30):
                    robot.read_state()
            server.pause(False)
            robot.read_state()
            assert robot.reconnects == 1
    finally:
        server.stop()


def test_reconnect_follows_a_by_id_link_to_the_adapter_s_new_name(tmp_path) -> None:
    """A USB adapter that re-enumerates comes back under another /dev/ttyUSBn; udev's /dev/serial/by-id
    link follows it. Given the link, the driver reopens the link, not the name it once resolved to."""
    from p3dx_driver.emulator.server import PtyServer

    robot_emu = ArcosEmulator(EmulatorConfig())
    by_id = tmp_path / "usb-FTDI_FT232R_USB_UART_A1B2C3-if00-port0"
    first = PtyServer(robot_emu, link=by_id)
    first.start()
    second = None
    try:
        with P3dxRobot.connect(str(by_id)) as robot:
            before = robot.read_state()
            old_name = first.path
            first.stop()  # unplugged: the old tty is gone, and so is the link
            spare = pty.openpty()  # someone else takes the old number meanwhile, as another adapter would
            try:
                second = PtyServer(robot_emu, link=by_id)  # replugged: a new tty, the same link
                second.start()
                assert second.path != old_name
                after = robot.read_state()
            finally:
                for fd in spare:
                    os.close(fd)
            assert robot.reconnects == 1 and robot.controller_resets == 0
            assert after.stamp > before.stamp
    finally:
        for server in (first, second):
            if server is not None:
                server.stop()


def test_client_that_died_leaves_robot_open_and_next_client_closes_it(lockstep) -> None:
    link = lockstep()
    dead = P3dxRobot(link)
    dead.handshake()
    dead.read_state()  # the process dies here without CLOSE
    assert link.emulator.state is SyncState.OPEN
    link.reopen()
    with P3dxRobot(link) as robot:
        robot.handshake()
        assert robot.read_state().battery_v > 11


def test_legacy_p3dx_distance_conversion(lockstep) -> None:
    """MobileSim reports the old 'p3dx' subclass, whose position counts are 0.485 mm."""
    link = lockstep(subclass="p3dx", name="MobileSim")
    with P3dxRobot(link) as robot:
        robot.handshake()
        assert robot.params is not None and robot.params.dist_conv == 0.485
        robot.enable_motors(True)
        robot.drive(0.5, 0.0)
        t0 = link.clock.now()
        while link.clock.now() - t0 < 4.0:
            state = robot.read_state()
        assert state.x == pytest.approx(link.emulator.odom_pose[0], abs=0.001)


def test_out_of_range_velocity_is_clamped_with_warning(lockstep, caplog) -> None:
    link = lockstep()
    with P3dxRobot(link, max_vel_m_s=0.5) as robot:
        robot.handshake()
        with caplog.at_level(logging.WARNING, logger="p3dx_driver.robot"):
            sent = robot.drive(3.0, -20.0)
        assert sent[0] == pytest.approx(0.5)
        assert sent[1] == pytest.approx(-robot.velocity_limits[1], abs=0.01)
        assert "clamped" in caplog.text


def test_clean_stop_on_exception(lockstep) -> None:
    link = lockstep()
    with pytest.raises(RuntimeError):
        with P3dxRobot(link) as robot:
            robot.handshake()
            robot.enable_motors(True)
            robot.drive(0.4, 0.3)
            for _ in range(10):
                robot.read_state()
            raise RuntimeError("planner crashed")
    emu = link.emulator
    assert emu.state is SyncState.WAIT0 and not emu.motors_enabled
    emu.advance(emu.now + 3.0)
    assert emu.velocity == (0.0, 0.0)


def test_corrupted_and_junk_bytes_do_not_break_the_stream(lockstep) -> None:
    emu = ArcosEmulator(EmulatorConfig(seed=1))
    link = LockstepLink(emu, to_robot=FaultInjector(flip_prob=2e-3, junk_prob=0.05, seed=2),
                        to_host=FaultInjector(flip_prob=2e-3, junk_prob=0.05, seed=3))
    with P3dxRobot(link) as robot:
        robot.handshake()
        robot.enable_motors(True)
        robot.drive(0.3, 0.1)
        t0 = link.clock.now()
        while link.clock.now() - t0 < 30.0:
            state = robot.read_state()
        assert robot._decoder.rejected > 0  # corruption really happened and was rejected
        assert link.to_host.bytes_flipped > 0
        assert state.x == pytest.approx(emu.odom_pose[0], abs=0.05)


def test_lockstep_runs_are_deterministic() -> None:
    def run() -> tuple[float, float, float]:
        link = LockstepLink(ArcosEmulator(EmulatorConfig(seed=7, odometry_error=__import__(
            "p3dx_driver.emulator.arcos_robot", fromlist=["OdometryError"]).OdometryError(slip_std=0.02))))
        with P3dxRobot(link) as robot:
            robot.handshake()
            robot.enable_motors(True)
            robot.drive(0.3, 0.2)
            for _ in range(50):
                state = robot.read_state()
        return state.x, state.y, state.yaw
    assert run() == run()


def test_odometry_error_is_applied_to_odometry_not_truth(lockstep) -> None:
    from p3dx_driver.emulator.arcos_robot import OdometryError

    link = lockstep(odometry_error=OdometryError(left_scale=1.0, right_scale=1.02))
    with P3dxRobot(link) as robot:
        robot.handshake()
        robot.enable_motors(True)
        robot.drive(0.3, 0.0)
        for _ in range(60):
            state = robot.read_state()
    truth = link.emulator.true_pose
    assert truth[1] == pytest.approx(0.0, abs=1e-9) and truth[2] == pytest.approx(0.0, abs=1e-9)
    assert state.yaw > math.radians(3)  # the longer right wheel makes odometry think it turned left


def test_estop_flag_and_motor_cut(lockstep) -> None:
    link = lockstep()
    with P3dxRobot(link) as robot:
        robot.handshake()
        robot.enable_motors(True)
        robot.drive(0.3, 0.0)
        for _ in range(15):
            robot.read_state()
        link.emulator.press_estop(True)
        for _ in range(20):
            state = robot.read_state()
        assert state.estop and not state.motors_enabled
        assert link.emulator.velocity == (0.0, 0.0)


def test_estop_brakes_at_the_maximum_rate_and_drops_motion_commands_until_standstill(lockstep) -> None:
    """ESTOP stops far sooner than the SETA ramp, and, as AMRISim does, a drive command sent while it
    brakes is dropped: the robot comes to rest first. The driver resends its last setpoint as a keepalive
    (as ARIA resends its actions' command every cycle), so the robot then moves on by itself."""
    link = lockstep()
    with P3dxRobot(link) as robot:
        robot.handshake()
        robot.enable_motors(True)
        robot.drive(0.5, 0.0)
        for _ in range(30):  # 3 s: up to speed at 0.3 m/s^2
            robot.read_state()
        assert link.emulator.velocity[0] == pytest.approx(0.5)
        x0 = link.emulator.true_pose[0]
        robot.estop()
        robot.read_state()
        robot.drive(0.5, 0.0)  # dropped: the ESTOP is still braking
        speeds = []
        for _ in range(3):
            robot.read_state()
            speeds.append(link.emulator.velocity[0])
        stopped_at = link.emulator.true_pose[0]
        assert 0.0 in speeds  # at rest within 0.4 s of the ESTOP, the drive sent meanwhile notwithstanding
        # 0.5 m/s at the ESTOP rate: 6 cm and a cycle's latency; the SETA ramp would have needed 0.42 m
        assert stopped_at - x0 < 0.5 * 0.1 + 0.5**2 / (2 * 2.0) + 0.02
        for _ in range(10):
            state = robot.read_state()
        assert state.v > 0.2  # at a standstill commands count again: the keepalive's setpoint moves it
