"""Emulated scanners measure each beam at its own instant, in batches the host cannot see.

The RPLIDAR device fixes which samples a burst carries when the burst leaves and measures them later in
one ray cast; the bytes must not depend on when the host reads. Beams are seen from the laser pose at
their own time (interpolated along the robot's physics steps), walkers where they were at that beam.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.hokuyo_device import HokuyoDevice
from p3dx_driver.emulator.rplidar_device import RangeSampler, RplidarConfig, RplidarDevice
from p3dx_driver.emulator.site import Site, laser_poses
from p3dx_driver.lasers.hokuyo import protocol as scip
from p3dx_driver.lasers.rplidar import protocol as rp
from p3dx_driver.odometry.frames import interpolate_poses
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import Person, World
from p3dx_driver.transport.lockstep import LockstepLink


def drifting_room(t, angles: np.ndarray) -> np.ndarray:
    """Truth that depends on the beam's time as well as its angle, so a sample measured late shows."""
    return 1.0 + 0.5 * np.cos(3 * angles) + 0.2 * np.asarray(t)


def stream(device: RplidarDevice, reads: np.ndarray) -> bytes:
    """Start a scan at t = 0, then let the host take the bytes at each of ``reads`` (s)."""
    express = device.config.model != "A1"
    request = rp.express_scan_request() if express else rp.Request(rp.Command.SCAN)
    device.receive(request.encode(), 0.0)
    out = bytearray()
    for t in reads:
        device.advance(float(t))
        out += device.take_output()
    return bytes(out)


@pytest.mark.parametrize("model", ["A1", "A2"])  # standard nodes and express capsules
def test_rplidar_bytes_do_not_depend_on_when_the_host_reads(model: str) -> None:
    config = RplidarConfig(model=model, noise_std_m=0.02, dropout_prob=0.1, seed=4)
    every_chunk = np.arange(1, 201) * 0.01
    rng = np.random.default_rng(0)
    irregular = np.sort(np.concatenate([rng.uniform(0.0, 2.0, 25), [2.0]]))
    expected = stream(RplidarDevice(drifting_room, config), every_chunk)
    assert len(expected) > 1000
    assert stream(RplidarDevice(drifting_room, config), np.array([2.0])) == expected  # one read: batches of measure_s
    assert stream(RplidarDevice(drifting_room, config), irregular) == expected


def test_each_rplidar_sample_is_measured_at_its_own_time() -> None:
    device = RplidarDevice(drifting_room, RplidarConfig(model="A1"))
    wire = stream(device, np.array([0.35]))
    (nodes,) = [a for a in rp.ResponseDecoder().feed(wire) if isinstance(a, rp.NodeBatch)]
    j = np.arange(len(nodes))
    assert len(nodes) > 600  # 0.35 s at 2 kS/s, several batches of measure_s
    raw = nodes.angle_q6 / 64.0
    theta = np.mod(math.pi - np.radians(raw), 2 * math.pi) - math.pi
    truth_mm = np.round(drifting_room(j / device.samples_per_s, theta) * 1000.0)
    np.testing.assert_array_equal(nodes.distance_q2 // 4, truth_mm)


def test_sampler_noise_does_not_depend_on_batching() -> None:
    def sampler() -> RangeSampler:
        return RangeSampler(drifting_room, noise_std_m=0.05, dropout_prob=0.3, rng=np.random.default_rng(9))

    angles = np.linspace(-3.0, 3.0, 50)
    whole = sampler().measure(0.0, angles, 0.1, 10.0)
    split = sampler()
    parts = np.concatenate([split.measure(0.0, angles[:17], 0.1, 10.0), split.measure(0.0, angles[17:], 0.1, 10.0)])
    np.testing.assert_array_equal(parts, whole)
    assert np.isinf(whole).any() and not np.isin(whole, drifting_room(0.0, angles)).any()


def test_hokuyo_measures_each_step_as_the_mirror_passes_it() -> None:
    seen: list[np.ndarray] = []

    def recording(t, angles: np.ndarray) -> np.ndarray:
        seen.append(np.broadcast_to(t, np.shape(angles)).copy())
        return np.full(np.shape(angles), 2.0)

    device = HokuyoDevice(recording)
    params = device.params
    device.receive(scip.Command("MD", "0044072501000").encode(), 0.03)  # mid-turn
    device.advance(0.35)
    assert len(seen) == 2
    turn = 1  # the first turn that begins after the MD
    steps = np.arange(44, 726)
    np.testing.assert_allclose(seen[0], (turn + steps / params.ares) * device.period)


def room() -> World:
    grid = np.full((80, 120), FREE, dtype=np.int8)  # 6 m x 4 m
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    return World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)))


def test_beams_during_a_turn_are_seen_from_the_pose_at_their_own_time() -> None:
    site = Site(room(), EmulatorConfig(start_pose=(3.0, 2.0, 0.0)))
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    robot.enable_motors(True)
    robot.drive(0.0, 1.0)  # turn in place at 1 rad/s
    while clock.now() < 2.0:  # past the ramp: a steady turn, yaw linear in time
        robot.read_state()
    source = site.laser_source(10.0)
    t_a = site.robot.now
    yaw_a = site.robot.true_pose[2]
    w = site.robot.velocity[1]  # what the firmware made of the command (whole deg/s)
    assert w == pytest.approx(1.0, abs=0.01)
    robot.read_state()  # the robot runs on to its next SIP
    t_b = site.robot.now
    assert t_b - t_a == pytest.approx(0.1)
    times = np.array([t_a, 0.5 * (t_a + t_b), t_b])
    beams = np.full(3, 0.6)  # a wall met at a slant: the range changes fast with heading
    seen = source(times, beams)
    x, y, _ = site.robot.true_pose
    robot_at = np.stack([np.full(3, x), np.full(3, y), yaw_a + w * (times - t_a)], axis=1)
    laser = laser_poses(robot_at, site.robot.params)
    truth = [float(site.world.ranges(pose, beams[:1], 10.0)[0]) for pose in laser]
    np.testing.assert_allclose(seen, truth, atol=1e-5)
    assert abs(seen[1] - seen[2]) > 0.05  # one pose for the whole batch would have been that far off
    robot.close()


def test_pose_interpolation_turns_the_short_way_and_clamps() -> None:
    knots_t = np.array([0.0, 1.0])
    knots = np.array([[0.0, 0.0, math.pi - 0.1], [1.0, 2.0, -math.pi + 0.1]])
    poses = interpolate_poses(np.array([-1.0, 0.5, 2.0]), knots_t, knots)
    np.testing.assert_allclose(poses[0], knots[0])
    np.testing.assert_allclose(poses[2], knots[1])
    np.testing.assert_allclose(poses[1, :2], [0.5, 1.0])
    assert abs(abs(poses[1, 2]) - math.pi) < 1e-9  # through pi, not through 0


def test_walkers_are_where_they_were_at_each_beam() -> None:
    walker = Person(np.array([[3.0, 1.0], [3.0, 4.0]]), speed=1.0)  # at (3, 1) at t = 0, (3, 2) at t = 1
    world = World.from_map(OccupancyMap(np.zeros((100, 100), dtype=np.int8), 0.05, (0.0, 0.0, 0.0)), (walker,))
    origins = np.array([[1.0, 2.0], [1.0, 2.0]])
    r = world.beam_ranges(origins, np.zeros(2), 10.0, dt=np.array([0.0, 1.0]))
    assert np.isinf(r[0]) and r[1] == pytest.approx(1.75, abs=1e-5)
    times = np.array([0.0, 1.0, 4.0])
    np.testing.assert_allclose(walker.position(times), [walker.position(t) for t in times])
    still = world.beam_ranges(origins, np.array([0.3, -2.0]), 10.0)
    np.testing.assert_array_equal(still, [world.ranges(np.array([1.0, 2.0, 0.0]), np.array([a]), 10.0)[0]
                                          for a in (0.3, -2.0)])


def test_pose_track_holds_the_recent_physics_steps() -> None:
    site = Site(room(), EmulatorConfig(start_pose=(2.0, 2.0, 0.0)))
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    robot.enable_motors(True)
    robot.drive(0.3, 0.5)
    while clock.now() < 1.5:
        robot.read_state()
    now = site.robot.now
    times, poses = site.robot.pose_track(now - 0.25)
    assert np.all(np.diff(times) > 0)
    assert times[0] <= now - 0.25 < times[1] and times[-1] == now
    np.testing.assert_array_equal(poses[-1], site.robot.true_pose)
    sips = [s for s in site.robot.ground_truth if s.t >= times[0]]
    assert len(sips) >= 2
    for sample in sips:  # every SIP ends a physics step
        k = int(np.argmin(np.abs(times - sample.t)))
        assert times[k] == pytest.approx(sample.t, abs=1e-9)
        np.testing.assert_allclose(poses[k], [sample.x, sample.y, sample.yaw])
    site.robot.rebase_time(100.0)
    shifted, _ = site.robot.pose_track(100.0 - 0.25)
    np.testing.assert_allclose(shifted, times + (100.0 - now))
    robot.close()
