"""Ports that are not robots, and user mistakes: one clear line, a non-zero exit code, never a traceback."""

from __future__ import annotations

import errno
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import serial

from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig, SyncState
from p3dx_driver.emulator.server import PtyServer
from p3dx_driver.protocol import commands as cmd
from p3dx_driver.protocol.framing import FrameDecoder, encode_frame
from p3dx_driver.protocol.sip import RobotIdentity, encode_identity
from p3dx_driver.transport.serial_link import _describe_open_error
from tests.driver.conftest import wait_until

ROBOT_CLI = [sys.executable, "-m", "p3dx_driver.robot_cli"]


def run_cli(*args: str, timeout: float = 20.0) -> tuple[int, str, float]:
    t0 = time.monotonic()
    proc = subprocess.run([*ROBOT_CLI, *args], capture_output=True, text=True, timeout=timeout)
    return proc.returncode, proc.stderr.strip(), time.monotonic() - t0


def assert_one_line_error(rc: int, stderr: str, *needles: str) -> None:
    assert rc != 0
    assert "Traceback" not in stderr
    last = stderr.splitlines()[-1]
    assert last.startswith("p3dx-robot: error:"), stderr
    for needle in needles:
        assert needle in last, last


def handshake_responder(identity: RobotIdentity, after_open: bytes = b""):
    """A device that syncs like ARCOS with a given identity, then answers every packet with ``after_open``."""
    decoder = FrameDecoder()
    state = {"step": 0, "open": False}

    def respond(data: bytes) -> bytes:
        out = b""
        for frame in decoder.feed(data):
            if state["open"]:
                out += after_open
            elif frame.type == state["step"] and frame.type < 2:
                out += cmd.sync(frame.type)
                state["step"] += 1
            elif frame.type == 2 and state["step"] == 2:
                out += encode_identity(identity)
                state["step"] = 3
            elif frame.type == 1 and state["step"] == 3:
                state["open"] = True
            else:
                state["step"] = 0
        return out

    return respond


def test_silent_pty_fails_clearly_within_10_s(scripted_device) -> None:
    dev = scripted_device(lambda data: b"")
    rc, err, elapsed = run_cli("info", "--port", dev.path)
    assert_one_line_error(rc, err, "no answer", dev.path)
    assert elapsed < 10.0


def test_closed_tcp_port_fails_clearly() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rc, err, elapsed = run_cli("info", "--port", f"tcp://127.0.0.1:{port}")
    assert_one_line_error(rc, err, "connection refused")
    assert elapsed < 10.0


def test_device_answering_garbage_fails_clearly(scripted_device) -> None:
    rng = np.random.default_rng(0)
    dev = scripted_device(lambda data: rng.integers(0, 256, 40, dtype=np.uint8).tobytes().replace(b"\xfa\xfb", b"\x00\x00"))
    rc, err, elapsed = run_cli("info", "--port", dev.path)
    assert_one_line_error(rc, err, "not ARCOS packets")
    assert elapsed < 10.0


def test_unknown_subtype_is_refused(scripted_device) -> None:
    dev = scripted_device(handshake_responder(RobotIdentity("bot", "Pioneer", "p3at-sh")))
    rc, err, _ = run_cli("info", "--port", dev.path)
    assert_one_line_error(rc, err, "unknown Pioneer subtype 'p3at-sh'")


def test_robot_that_is_not_a_pioneer_is_refused(scripted_device) -> None:
    dev = scripted_device(handshake_responder(RobotIdentity("bot", "Seekur", "seekur")))
    rc, err, _ = run_cli("info", "--port", dev.path)
    assert_one_line_error(rc, err, "is not a Pioneer")


def test_sip_too_short_is_reported(scripted_device) -> None:
    short_sip = encode_frame(0x32, b"\x00" * 10)
    dev = scripted_device(handshake_responder(RobotIdentity("bot", "Pioneer", "p3dx-sh"), after_open=short_sip))
    rc, err, _ = run_cli("info", "--port", dev.path)
    assert_one_line_error(rc, err, "SIP too short")


def test_unknown_port_and_bad_url() -> None:
    rc, err, _ = run_cli("info", "--port", "/dev/ttyDOES_NOT_EXIST")
    assert_one_line_error(rc, err, "no such port")
    rc, err, _ = run_cli("info", "--port", "udp://robot:9")
    assert_one_line_error(rc, err, "unsupported port URL")


def test_permission_denied_message() -> None:
    exc = serial.SerialException(errno.EACCES, "could not open port /dev/ttyUSB0: [Errno 13] Permission denied")
    assert "permission denied on /dev/ttyUSB0" in _describe_open_error("/dev/ttyUSB0", exc)
    assert "dialout" in _describe_open_error("/dev/ttyUSB0", exc)


def test_ctrl_c_while_driving_stops_the_robot() -> None:
    server = PtyServer(ArcosEmulator(EmulatorConfig()))
    server.start()
    try:
        # Ctrl-C reaches the CLI as it would from a terminal, even when the tests themselves run as a
        # background job (whose children inherit SIGINT ignored: a CI runner's `cmd &`).
        proc = subprocess.Popen([*ROBOT_CLI, "drive", "--port", server.port, "--vel", "0.3", "--seconds", "30"],
                                stderr=subprocess.PIPE, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        assert wait_until(lambda: server.emulator.velocity[0] > 0.1, timeout=10.0)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)  # a bound, not a wait
        assert proc.returncode == 130 and "Traceback" not in err
        assert wait_until(lambda: server.emulator.state is SyncState.WAIT0)
        assert not server.emulator.motors_enabled
        assert wait_until(lambda: server.emulator.velocity == (0.0, 0.0), timeout=3.0)
    finally:
        server.stop()


def test_emulator_cli_serves_a_pty_and_stops_on_sigterm(tmp_path) -> None:
    from p3dx_driver.robot import P3dxRobot

    link = tmp_path / "robot"
    proc = subprocess.Popen([sys.executable, "-m", "p3dx_driver.emulator.cli", "--pty", "--link", str(link)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline()
        assert str(link) in first
        with P3dxRobot.connect(str(link)) as robot:
            assert robot.read_state().battery_v > 11
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=5)
    assert proc.returncode == 0
    assert not link.exists()


@pytest.mark.parametrize("args", [["--tcp", "8101", "--pty"], ["--tcp", "0", "--link", "/tmp/x"], []])
def test_emulator_cli_rejects_bad_options(args) -> None:
    proc = subprocess.run([sys.executable, "-m", "p3dx_driver.emulator.cli", *args], capture_output=True, text=True, timeout=20)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("p3dx-emulator: error:")
