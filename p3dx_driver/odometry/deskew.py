"""Undo the smear of a sweeping scanner: every beam re-expressed from the robot pose of one instant.

A 10 Hz scanner on a robot turning at 1 rad/s sees the first and last beams of a sweep from headings
0.1 rad apart, so a straight wall comes out bent and a scan-to-map match is biased. With each beam's own
time (:attr:`Scan.beam_times`) and the robot's wheel odometry over the sweep, which is smooth and
accurate over a tenth of a second, each end point is moved to where it lies seen from the pose at a
reference time. Pure functions; no state.
"""

from __future__ import annotations

import numpy as np

from p3dx_driver.lasers.scan import Scan
from p3dx_driver.odometry.frames import Pose2, interpolate_poses


def deskew(scan: Scan, t_ref: float, track_t: np.ndarray, track_pose: np.ndarray, laser_mount: Pose2) -> Scan:
    """``scan`` as the laser would have seen it, all at once, from the robot's pose at ``t_ref``.

    :param track_t: increasing times (K,) of odometry poses ``track_pose`` (K, 3) covering the sweep (any
        fixed frame: only motion relative to ``t_ref`` is used).
    :param laser_mount: the laser's pose on the robot.
    :returns: a scan with the moved beams' new angles and ranges (sorted by angle, no-return beams kept at
        their angles) and every beam time set to ``t_ref``. A scan without beam times, or a track of
        fewer than two poses, is returned unchanged.
    """
    if scan.beam_times.size == 0 or len(track_t) < 2:
        return scan
    return scan_from_points(scan, deskewed_points(scan, t_ref, track_t, track_pose, laser_mount), t_ref)


def deskewed_points(scan: Scan, t_ref: float, track_t: np.ndarray, track_pose: np.ndarray,
                    laser_mount: Pose2) -> np.ndarray:
    """The end points (N, 2) of ``scan``'s valid beams, in the beams' own order, in the laser frame of the
    robot's pose at ``t_ref`` (as :func:`deskew`; the raw end points for a scan without beam times or a
    track of fewer than two poses). Kept in beam order so that a per-return answer made from them lines up
    with the raw scan's returns."""
    if scan.beam_times.size == 0 or len(track_t) < 2:
        return scan.end_points
    valid = scan.valid
    a, r = scan.angles[valid], scan.ranges[valid]
    times = scan.stamp + scan.beam_times[valid]
    poses = interpolate_poses(np.concatenate([[t_ref], times]), track_t, track_pose)
    ref, at_beam = poses[0], poses[1:]
    # robot at each beam's time, seen from the robot at t_ref
    c0, s0 = np.cos(ref[2]), np.sin(ref[2])
    dx, dy = at_beam[:, 0] - ref[0], at_beam[:, 1] - ref[1]
    rel_x, rel_y, rel_th = c0 * dx + s0 * dy, -s0 * dx + c0 * dy, at_beam[:, 2] - ref[2]  # only its cos/sin matter
    # end point in the robot frame at the beam's time (through the mount), then at t_ref, then in the laser
    mx, my, mth = laser_mount
    ex, ey = mx + r * np.cos(a + mth), my + r * np.sin(a + mth)
    cr, sr = np.cos(rel_th), np.sin(rel_th)
    px, py = rel_x + cr * ex - sr * ey - mx, rel_y + sr * ex + cr * ey - my
    cm, sm = np.cos(mth), np.sin(mth)
    return np.stack([cm * px + sm * py, -sm * px + cm * py], axis=-1)


def scan_from_points(scan: Scan, points: np.ndarray, t_ref: float) -> Scan:
    """``scan`` with its valid beams replaced by ``points`` (their laser-frame end points, in beam order,
    as :func:`deskewed_points` gives them), sorted by angle, every beam time set to ``t_ref``."""
    valid = scan.valid
    angles = scan.angles.copy()
    ranges = scan.ranges.copy()
    angles[valid] = np.arctan2(points[:, 1], points[:, 0])
    ranges[valid] = np.hypot(points[:, 0], points[:, 1])
    order = np.argsort(angles, kind="stable")
    return Scan(scan.stamp, angles[order], ranges[order], scan.range_min, scan.range_max,
                scan.intensities[order], scan.scan_time, beam_times=np.full(len(order), t_ref - scan.stamp))
