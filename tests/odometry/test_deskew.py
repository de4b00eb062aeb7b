"""Deskewing a sweep taken while turning puts a straight wall back on one line."""

from __future__ import annotations

import math

import numpy as np

from p3dx_driver.lasers.scan import Scan
from p3dx_driver.odometry.deskew import deskew, deskewed_points

W = 1.0  # rad/s, the P3-DX's turn limit
MOUNT = (0.1, 0.0, 0.0)


def _turning_sweep() -> tuple[Scan, np.ndarray, np.ndarray]:
    """A laser 0.1 m ahead of a robot spinning on the spot at W, facing a wall x = 2 (world): each beam
    measured at its own instant over a 0.1 s sweep. Returns the scan and the odometry track."""
    a = np.linspace(-0.6, 0.6, 121)
    times = (a - a[0]) / (a[-1] - a[0]) * 0.1  # swept in angle order over 0.1 s
    yaw = W * times
    ox, oy = MOUNT[0] * np.cos(yaw), MOUNT[0] * np.sin(yaw)  # laser position in the world
    ranges = (2.0 - ox) / np.cos(yaw + a)
    track_t = np.arange(-0.1, 0.25, 0.1)
    track = np.stack([np.zeros_like(track_t), np.zeros_like(track_t), W * track_t], axis=1)
    return Scan(0.0, a, ranges, 0.1, 12.0, scan_time=0.1, beam_times=times), track_t, track


def _wall_x(scan: Scan, t: float) -> np.ndarray:
    """World x of the scan's end points, seen from the robot's pose at ``t``."""
    yaw = W * t
    lx, ly = MOUNT[0] + scan.ranges * np.cos(scan.angles), scan.ranges * np.sin(scan.angles)
    return np.cos(yaw) * lx - np.sin(yaw) * ly


def test_a_wall_swept_during_a_turn_is_straight_again() -> None:
    scan, track_t, track = _turning_sweep()
    assert np.ptp(_wall_x(scan, 0.05)) > 0.05  # as measured: bent by the turn
    fixed = deskew(scan, 0.05, track_t, track, MOUNT)
    np.testing.assert_allclose(_wall_x(fixed, 0.05), 2.0, atol=1e-6)
    assert np.all(np.diff(fixed.angles) >= 0) and np.all(fixed.beam_times == 0.05)


def test_deskewed_points_keep_the_beams_order() -> None:
    """The mover test asks about each raw return by its index, so the deskewed end points must stay in the
    raw beams' order even where deskewing reorders the angles: each lies on the wall, at its own beam's
    bearing turned by the robot's turn since the sweep's middle."""
    scan, track_t, track = _turning_sweep()
    pts = deskewed_points(scan, 0.05, track_t, track, MOUNT)
    assert pts.shape == (len(scan.ranges), 2)
    yaw = W * 0.05
    world_x = np.cos(yaw) * (MOUNT[0] + pts[:, 0]) - np.sin(yaw) * pts[:, 1]
    np.testing.assert_allclose(world_x, 2.0, atol=1e-6)
    turned = W * (scan.beam_times - 0.05)
    np.testing.assert_allclose(np.arctan2(pts[:, 1], pts[:, 0] + MOUNT[0]),
                               np.arctan2(np.sin(scan.angles) * scan.ranges,
                                          MOUNT[0] + np.cos(scan.angles) * scan.ranges) + turned, atol=1e-9)
    plain = Scan(0.0, scan.angles, scan.ranges, 0.1, 12.0)
    np.testing.assert_array_equal(deskewed_points(plain, 0.05, track_t, track, MOUNT), plain.end_points)


def test_without_beam_times_or_track_the_scan_is_left_alone() -> None:
    scan, track_t, track = _turning_sweep()
    plain = Scan(0.0, scan.angles, scan.ranges, 0.1, 12.0)
    assert deskew(plain, 0.05, track_t, track, MOUNT) is plain
    assert deskew(scan, 0.05, track_t[:1], track[:1], MOUNT) is scan


def test_rplidar_beam_times_follow_the_clockwise_sweep() -> None:
    """Raw angle 0 starts the revolution; 90 deg clockwise (REP-103 -90 deg) is a quarter of it later."""
    from p3dx_driver.lasers.rplidar import protocol as rp

    raw = np.array([0.0, 90.0, 180.0, 270.0])
    s = rp.to_scan(raw, np.full(4, 1000.0), stamp=5.0, limits=rp.MODELS["A1"], scan_time=0.2)
    by_angle = dict(zip(np.round(np.degrees(s.angles)).astype(int), s.beam_times))
    assert by_angle[0] == 0.0 and math.isclose(by_angle[-90], 0.05) and math.isclose(by_angle[90], 0.15)


def test_rplidar_beam_times_survive_a_lost_start_and_the_seam() -> None:
    """Samples arrive clockwise from the first one received, whatever its angle: a revolution whose first
    samples were lost, or that starts just before the 0/360 seam, is timed from that first sample."""
    from p3dx_driver.lasers.rplidar import protocol as rp

    raw = np.array([359.0, 1.0, 90.0, 180.0])  # 359 belongs to this revolution (express offsets)
    s = rp.to_scan(raw, np.full(4, 1000.0), stamp=0.0, limits=rp.MODELS["A1"], scan_time=0.36)
    times = dict(zip(np.round(np.degrees(s.angles)).astype(int), s.beam_times))
    assert math.isclose(times[1], 0.0, abs_tol=1e-9) and math.isclose(times[-1], 0.002)
    assert math.isclose(times[-90], 0.091) and math.isclose(times[180 if 180 in times else -180], 0.181)
