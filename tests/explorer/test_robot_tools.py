"""``p3dx-robot teleop`` and ``p3dx-robot scan`` against the emulated robot and RPLIDAR on ptys, in real time,
driven by a scripted key stream through a pipe, as an operator's keyboard would drive them."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

from explorer.robot_tools import Teleop, render_scan
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.lasers import laser_device
from p3dx_driver.emulator.server import PtyServer
from p3dx_driver.emulator.site import Site
from p3dx_driver.sim.world_spec import default_start, load_world

TOOL = [sys.executable, "-c", "from explorer.robot_tools import main; main()"]


def test_a_key_sets_its_axis_and_the_dead_man_stops_both() -> None:
    pilot = Teleop(vmax=0.3, wmax=0.7, deadman_s=0.5)
    pilot.key("w", 0.0)
    pilot.key("a", 0.1)
    assert pilot.request(0.2) == (0.3, 0.7)  # forward and left: an arc
    assert pilot.request(0.7) == (0.0, 0.0)  # no key for more than 0.5 s
    pilot.key("s", 1.0)
    assert pilot.request(1.1) == (-0.15, 0.0)  # the dead-man cleared the turn; backwards at half speed
    pilot.key("?", 1.2)  # not a key of the map: changes nothing, renews nothing
    assert pilot.request(1.55) == (0.0, 0.0)
    pilot.key("q", 2.0)
    assert pilot.quit and pilot.request(2.0) == (0.0, 0.0)


@pytest.fixture
def served():  # type: ignore[no-untyped-def]
    world = load_world("simple_rooms")
    site = Site(world, EmulatorConfig(start_pose=default_start(world)))
    lock = threading.Lock()
    servers = [PtyServer(site.robot, lock=lock), PtyServer(laser_device("rplidar", site, 0.0, 0.0, 0), lock=lock)]
    for s in servers:
        s.start()
    yield site, servers[0].port, servers[1].port
    for s in servers:
        s.stop()


def test_teleop_drives_at_most_vmax_and_the_dead_man_stops_the_robot(served) -> None:  # type: ignore[no-untyped-def]
    site, robot_port, laser_port = served
    proc = subprocess.Popen([*TOOL, "teleop", "--port", robot_port, "--laser", f"rplidar:{laser_port}", "--vmax", "0.25"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdin is not None and proc.stdout is not None
    proc.stdout.readline()  # the banner: connected, the scanner streams
    x0 = site.robot.true_pose[0]
    t0 = time.monotonic()
    for _ in range(20):  # 'w' held for 2 s (longer on a loaded machine: the bound below uses the real time)
        proc.stdin.write(b"w")
        proc.stdin.flush()
        time.sleep(0.1)
    held_s = time.monotonic() - t0
    moving = abs(site.robot.velocity[0])
    time.sleep(2.0)  # the keys stop: the dead-man (0.5 s) and the braking
    still = abs(site.robot.velocity[0])
    proc.stdin.write(b"q")
    proc.stdin.close()
    assert proc.wait(30) == 0, proc.stderr.read() if proc.stderr else ""
    out = proc.stdout.read()
    assert moving > 0.1 and still < 0.01
    assert max(abs(s.v) for s in site.robot.ground_truth) <= 0.25 + 1e-3  # never above --vmax
    # at most --vmax for the time held plus the 0.5 s dead-man, then the 0.3 m/s^2 braking (0.25^2 / 0.6 m)
    assert 0.2 < site.robot.true_pose[0] - x0 < 0.25 * (held_s + 0.5) + 0.25**2 / 0.6
    assert b"stopped at" in out


def test_scan_names_the_scanner_its_rate_and_draws_a_scan(served) -> None:  # type: ignore[no-untyped-def]
    _, _, laser_port = served
    proc = subprocess.run([*TOOL, "scan", "--laser", f"rplidar:{laser_port}", "--seconds", "1"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("scanner    RPLIDAR A1M8")
    rate = float(lines[1].split()[1])
    assert 5.0 <= rate <= 12.0
    assert any("@" in line for line in lines) and sum(line.count("#") for line in lines) > 20


def test_a_scan_of_a_wall_ahead_draws_it_above_the_scanner() -> None:
    import numpy as np

    angles = np.linspace(-0.3, 0.3, 31)
    text = render_scan(2.0 / np.cos(angles), angles, width=21, height=11, span_m=4.0).splitlines()
    at = next(i for i, line in enumerate(text) if "@" in line)
    walls = [i for i, line in enumerate(text) if "#" in line]
    assert walls and all(i < at for i in walls)  # x ahead is up


def test_teleop_on_a_port_that_is_not_there_is_one_line() -> None:
    proc = subprocess.run([*TOOL, "teleop", "--port", "/dev/ttyNOPE", "--laser", "rplidar:/dev/ttyNOPE2"],
                          capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1 and lines[0].startswith("p3dx-robot: error:"), proc.stderr
