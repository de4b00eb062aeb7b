"""Listeners bind loopback unless told otherwise, and a bind that cannot be made is one line."""

from __future__ import annotations

import subprocess
import sys

EMULATOR = [sys.executable, "-c", "from p3dx_driver.emulator.cli import main; main()"]


def test_the_emulator_s_tcp_server_listens_on_loopback_by_default() -> None:
    proc = subprocess.Popen([*EMULATOR, "--tcp", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert " on tcp://127.0.0.1:" in line, line
    finally:
        proc.terminate()
        proc.wait(10)


def test_a_bind_address_that_is_not_this_machine_s_is_one_line() -> None:
    proc = subprocess.run([*EMULATOR, "--tcp", "0", "--bind", "192.0.2.1"], capture_output=True, text=True,
                          timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1 and "cannot listen on 192.0.2.1" in lines[0], proc.stderr
