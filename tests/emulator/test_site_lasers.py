"""A robot and its scanner in one world on one timeline: scans through the real laser protocols see the world."""

from __future__ import annotations

import math
import signal
import subprocess
import sys

import numpy as np
import pytest

from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.site import Site
from p3dx_driver.lasers.open_laser import open_laser
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import Person, World
from p3dx_driver.transport.lockstep import LockstepLink


def room(walker: Person | None = None) -> World:
    grid = np.full((80, 120), FREE, dtype=np.int8)  # 6 m x 4 m
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    return World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)), people=(walker,) if walker else ())


@pytest.mark.parametrize("spec", ["rplidar:lockstep://", "rplidar-a2-express:lockstep://", "hokuyo:lockstep://"])
def test_scans_match_the_world_at_the_robots_true_pose(spec: str) -> None:
    site = Site(room(), EmulatorConfig(start_pose=(2.0, 2.0, 0.5)))
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    laser = open_laser(spec, clock=clock, range_source=site.laser_source(5.0))
    laser.start()
    robot.enable_motors(True)
    robot.drive(0.2, 0.3)  # moving, so a stale pose would show
    for _ in range(5):
        robot.read_state()
        scan = laser.read_scan(1.0)
    truth = site.laser_ranges(clock.now(), scan.angles, 5.0)
    ok = np.isfinite(scan.ranges) & np.isfinite(truth)
    assert ok.mean() > 0.8
    # a scan takes 0.1 s while the robot turns at 0.3 rad/s: allow for the sweep
    assert np.median(np.abs(scan.ranges[ok] - truth[ok])) < 0.08
    laser.close()
    robot.close()


def test_walker_appears_in_scans() -> None:
    walker = Person(path=np.array([[4.0, 0.6], [4.0, 3.4]]), speed=1.2)
    site = Site(room(walker), EmulatorConfig(start_pose=(1.0, 2.0, 0.0)))
    clock = FakeClock()
    laser = open_laser("rplidar:lockstep://", clock=clock, range_source=site.laser_source(8.0))
    laser.start()
    ahead = []
    for _ in range(30):
        scan = laser.read_scan(1.0)
        site.robot.advance(clock.now())
        front = np.abs(scan.angles) < 0.05
        ahead.append(np.nanmin(np.where(np.isfinite(scan.ranges[front]), scan.ranges[front], np.nan)))
    # the back wall is ~5 m ahead; the walker crossing at x = 4 m shows up about 2.7 m ahead
    assert max(ahead) > 4.5 and min(ahead) < 3.0
    laser.close()


def test_emulator_cli_serves_robot_and_scanner_together(tmp_path) -> None:
    robot_link, laser_link = tmp_path / "robot", tmp_path / "laser"
    proc = subprocess.Popen([sys.executable, "-m", "p3dx_driver.emulator.cli", "--pty", "--link", str(robot_link),
                             "--laser", "hokuyo", "--laser-link", str(laser_link), "--world", "procedural:4"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline() for _ in range(3)]
        assert "scanner on" in lines[-1], lines
        laser = open_laser(f"hokuyo:{laser_link}")
        laser.start()
        scan = laser.read_scan(2.0)
        assert np.isfinite(scan.ranges).mean() > 0.5 and np.nanmin(scan.ranges) > 0.2
        laser.close()
        with P3dxRobot.connect(str(robot_link)) as robot:
            assert math.isfinite(robot.read_state().x)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=5)
    assert proc.returncode == 0
