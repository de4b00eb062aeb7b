"""``--laser sim``: the simulator's laser and truth on the robot link, client against our emulator in
lockstep (real bytes, fake clock), as MobileSim/AMRISim send them."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig
from p3dx_driver.emulator.site import Site, laser_poses
from p3dx_driver.errors import LaserError
from p3dx_driver.lasers.sim_laser import NO_SIM_LASER, SimLaserClient
from p3dx_driver.protocol import sim
from p3dx_driver.protocol.args import encode_int
from p3dx_driver.protocol.framing import encode_frame
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.world_spec import default_start, load_world
from p3dx_driver.transport.faults import FaultInjector
from p3dx_driver.transport.lockstep import LockstepLink


def connected(site_or_robot: Site | ArcosEmulator, **link: object) -> P3dxRobot:
    device = site_or_robot.robot if isinstance(site_or_robot, Site) else site_or_robot
    robot = P3dxRobot(LockstepLink(device, FakeClock(), **link))  # type: ignore[arg-type]
    robot.handshake()
    return robot


@pytest.fixture(scope="module")
def world():  # type: ignore[no-untyped-def]
    return load_world("simple_rooms")


def site_in(world) -> Site:  # type: ignore[no-untyped-def]
    return Site(world, EmulatorConfig(start_pose=default_start(world)))


def test_scans_are_the_true_ranges_at_the_sip_they_follow(world) -> None:  # type: ignore[no-untyped-def]
    site = site_in(world)
    robot = connected(site)
    robot.enable_motors(True)
    laser = SimLaserClient(robot)
    laser.start()
    robot.drive(0.3, 0.4)
    checked = 0
    for _ in range(20):
        robot.read_state()
        scan = laser.poll()
        if scan is None:
            continue
        assert scan.stamp == robot.state.stamp and len(scan.ranges) == 181  # type: ignore[union-attr]
        # the SIP before the scan's first chunk: the scan was cast from the true pose of that moment
        truth_pose = next(t for t in site.robot.ground_truth if abs(t.t - scan.stamp) < 1e-9)
        assert np.degrees(scan.angles[-1]) == pytest.approx(90 - 180 / 181)
        # AMRISim's p3dx models carry the LMS200 at the turning centre, and so does our emulator's
        at = replace(site.robot.params, laser_x_m=0.0, laser_y_m=0.0, laser_th_rad=0.0)
        mount = laser_poses(np.array([[truth_pose.x, truth_pose.y, truth_pose.yaw]]), at)[0]
        expected = site.world_at(truth_pose.t).ranges(mount, scan.angles, 32.767)
        hit = np.isfinite(expected)
        assert np.array_equal(np.isfinite(scan.ranges), hit)
        assert np.max(np.abs(scan.ranges[hit] - expected[hit])) < 0.0011  # whole mm on the wire
        checked += 1
    assert checked >= 18 and laser.incomplete_scans == 0


def test_half_degree_scans_come_in_twelve_chunks(world) -> None:  # type: ignore[no-untyped-def]
    site = site_in(world)
    robot = connected(site)
    firsts: list[int] = []
    robot.add_listener(sim.SIM_LASER_PACKETS, lambda frame, now: firsts.append(sim.parse_sim_laser(frame.type, frame.payload).first))
    laser = SimLaserClient(robot, resolution_deg=0.5)
    laser.start()
    scan = laser.read_scan(timeout=0.5)
    assert len(scan.ranges) == 361 and np.diff(scan.angles) == pytest.approx(np.radians(180 / 361))
    firsts.clear()
    robot.pump(0.1)
    assert firsts == list(range(0, 361, 32))  # one scan per SIP cycle: 11 chunks of 32 and one of 9


def test_arias_srisim_commands_start_the_emulators_laser_too(world) -> None:  # type: ignore[no-untyped-def]
    """ArSimulatedLaser sends 36 (start), 37 (end), 38 (increment x100) and 35 (2: extended)."""
    site = site_in(world)
    robot = connected(site)
    chunks = []
    robot.add_listener(sim.SIM_LASER_PACKETS, lambda frame, now: chunks.append(sim.parse_sim_laser(frame.type, frame.payload)))
    robot.send_raw(b"".join(encode_frame(n, encode_int(v)) for n, v in ((36, -90), (37, 90), (38, 100), (35, 2))))
    robot.read_state()
    robot.read_state()
    assert chunks and all(c.extended and c.total == 181 for c in chunks)
    assert sorted({c.first for c in chunks}) == [0, 32, 64, 96, 128, 160]


def test_a_robot_with_no_simulated_laser_is_named_in_one_line() -> None:
    robot = connected(ArcosEmulator(EmulatorConfig()))
    laser = SimLaserClient(robot)
    t0 = robot.clock.now()
    with pytest.raises(LaserError) as err:
        laser.start()
    assert str(err.value) == NO_SIM_LASER and robot.clock.now() - t0 == pytest.approx(3.0, abs=0.2)


def test_corrupt_chunks_cost_their_scans_only(world) -> None:  # type: ignore[no-untyped-def]
    site = site_in(world)
    robot = connected(site, to_host=FaultInjector(flip_prob=2e-4, seed=3))
    laser = SimLaserClient(robot)
    laser.start()
    scans = []
    for _ in range(100):
        robot.read_state()
        if (scan := laser.poll()) is not None:
            scans.append(scan)
    # a flipped byte fails the frame's checksum, so its chunk never arrives and that scan is dropped whole
    assert laser.incomplete_scans > 0 and 60 <= len(scans) < 100
    assert all(len(s.ranges) == 181 and np.isfinite(s.ranges).sum() > 100 for s in scans)


def test_simstat_gives_the_true_pose_and_set_pose_moves_the_truth_not_the_odometry(world) -> None:  # type: ignore[no-untyped-def]
    site = site_in(world)
    robot = connected(site)
    robot.request_sim_stat()
    for _ in range(3):
        robot.read_state()
    x, y, th = site.robot.true_pose
    last = robot.sim_truth[-1]
    assert (last.x, last.y) == pytest.approx((x, y), abs=0.0011) and last.yaw == pytest.approx(th, abs=math.radians(0.5))
    odom = robot.state.x, robot.state.y  # type: ignore[union-attr]
    robot.send_raw(sim.sim_set_pose(x + 1.0, y - 0.5, th + 0.3))
    for _ in range(2):
        state = robot.read_state()
    assert robot.sim_truth[-1].x == pytest.approx(x + 1.0, abs=0.0011)
    assert (state.x, state.y) == pytest.approx(odom, abs=1e-3)
    robot.send_raw(sim.sim_reset())
    for _ in range(2):
        state = robot.read_state()
    assert (robot.sim_truth[-1].x, robot.sim_truth[-1].y) == pytest.approx(site.robot.config.start_pose[:2], abs=0.0011)
    assert (state.x, state.y) == pytest.approx((0.0, 0.0), abs=1e-3)
