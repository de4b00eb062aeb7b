"""Scan-to-map matching: correct odometry drift by fitting a scan to the occupancy grid.

The map's occupied cells become a Euclidean distance field; Gauss-Newton then moves the scan's end
points downhill in that field (a likelihood-field matcher). Scan-to-map rather than scan-to-scan:
matching against the accumulated map does not chain one scan's error into the next, so drift stays
bounded while the robot revisits mapped space.

A match is *rejected* (the EKF then runs on odometry alone) when too few points land near mapped
obstacles, the residual stays large, the correction is implausibly big, or the geometry constrains
the pose poorly (a long featureless corridor): a wrong correction is worse than none.

Why numba: the match runs on the control path for every scan, and its Gauss-Newton iterations over 360
points were some fifteen numpy calls each on small arrays, about 1.5 ms a scan of call overhead. The
field sampling and the normal equations are one compiled loop (:func:`_normal_equations`); the
decisions around it (rejection, the corridor's weak direction) stay in numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.ndimage import distance_transform_edt

from p3dx_driver.odometry.frames import Pose2, compose


@dataclass(frozen=True, slots=True)
class MatchParams:
    """Matcher settings; defaults for a 0.05 m grid and a 2D indoor laser."""

    #: Gauss-Newton iterations at most, and the step (m + m + rad) below which it stops. A millimetre is
    #: far below the grid's resolution; a tighter test made one match in ten run all 20 iterations, the
    #: inlier set flickering at the correspondence edge, for no better pose.
    max_iterations: int = 12
    converged_step: float = 1e-3
    #: Match at most this many points, an even stride through the scan: 360 of a 720-beam RPLIDAR scan
    #: constrain a 2D pose as well as all of them (well beyond the grid's 0.05 m) at half the cost, and the
    #: match is on the control path.
    max_points: int = 360
    #: Points farther than this from any mapped obstacle are outliers (m).
    max_correspondence_m: float = 0.25
    #: Accept only if at least this share of the points are inliers, and at least this many.
    min_inlier_fraction: float = 0.6
    min_inliers: int = 40
    #: Accept only if the inliers' RMS distance to the map is below this (m).
    max_rms_m: float = 0.06
    #: Largest correction accepted relative to the prediction (m, rad).
    max_correction_m: float = 0.5
    max_correction_rad: float = 0.3
    #: An eigenvalue of the information matrix (yaw scaled by the scan's extent) below this fraction of the
    #: largest marks a direction the scan does not constrain: with one such direction (a corridor) the
    #: match corrects only across it, with two or more it is rejected. Measured: a featureless corridor
    #: reads 0.08 (a scan-built wall is never quite straight, and its cell steps look like features),
    #: rising to 0.15-0.2 where a far end wall is all that fixes the axis, and the matcher held the pose
    #: to that, the map creeping with it: 0.9 m off along a 50 m drive at 0.02, 0.6 m at 0.15, 0.1 m at
    #: 0.2. Along hospital_section and autolab runs 1 % of scans read under 0.25-0.30, none under 0.2.
    min_eigen_ratio: float = 0.2
    #: Standard deviation reported along an unconstrained direction (m): large enough that the EKF takes
    #: no information from it (a smaller one, repeated at 10 Hz, would make it overconfident there).
    unconstrained_std_m: float = 100.0
    #: Floor on the reported standard deviations (m, rad): the grid's resolution limits what a match knows.
    min_xy_std: float = 0.01
    min_yaw_std: float = 0.005


@dataclass(frozen=True, slots=True)
class MatchResult:
    """The matched pose with its covariance, and why it was accepted or rejected."""

    pose: Pose2
    covariance: np.ndarray
    accepted: bool
    reason: str
    inliers: int
    rms_m: float
    iterations: int
    #: The direction the match constrains least: the translation part (a unit xy vector) of the
    #: information matrix's weakest eigenvector (in x, y and yaw times the scan's extent), and that
    #: eigenvalue over the largest. Along a corridor it is the corridor's axis and a small share; a
    #: rejected match has the defaults.
    weak_axis: tuple[float, float] = (1.0, 0.0)
    weak_ratio: float = 1.0


class DistanceField:
    """Signed distance (m) from any point to the nearest occupied cell's edge, bilinearly interpolated."""

    def __init__(self, occupied: np.ndarray, resolution: float, origin_xy: tuple[float, float], *,
                 surface: str = "centre") -> None:
        """:param surface: where an obstacle's surface lies within its occupied cells. ``"centre"`` for maps
            built from scans (a hit marks the cell holding the end point, which on average is that cell's
            centre); ``"edge"`` for exact maps whose cells are the obstacles themselves (a ground-truth world).
            The wrong choice biases every match by half a cell, and in a map built from the matched poses that
            bias creeps: a pose pulled half a cell writes the next wall half a cell off.
        """
        if surface not in ("centre", "edge"):
            raise ValueError(f"surface must be 'centre' or 'edge', not {surface!r}")
        self.resolution = float(resolution)
        self.origin = (float(origin_xy[0]), float(origin_xy[1]))
        occ = np.asarray(occupied, dtype=bool)
        self.has_obstacles = bool(occ.any())
        if not self.has_obstacles:
            self.distance = np.full(occ.shape, np.inf)
            return
        # Signed distance (negative inside obstacles) whose zero level is the obstacle surface.
        res = self.resolution
        shift = 0.5 * res if surface == "edge" else 0.0
        outside = distance_transform_edt(~occ) * res - shift
        inside = _depth_in_cells(occ, math.ceil(INSIDE_DEPTH_M / res - 1e-9) + 1) * res - (res - shift)
        self.distance = np.where(occ, -inside, outside)

    @classmethod
    def around(cls, occupied: np.ndarray, resolution: float, origin_xy: tuple[float, float],
               centre_xy: tuple[float, float], half_size_m: float, *, surface: str = "centre",
               occupied_above: float | None = None) -> DistanceField:
        """The field over a square window of the grid around ``centre_xy``: a full-map EDT costs too much per scan.

        With ``occupied_above``, ``occupied`` holds values (log-odds) and a cell is occupied above that
        threshold, tested over the window only: thresholding a 100 m map whole to cut a 20 m window
        from it cost more than the window's transform.
        """
        h, w = occupied.shape
        ci = (centre_xy[1] - origin_xy[1]) / resolution
        cj = (centre_xy[0] - origin_xy[0]) / resolution
        r = int(math.ceil(half_size_m / resolution))
        i0, i1 = max(0, int(ci) - r), min(h, int(ci) + r + 1)
        j0, j1 = max(0, int(cj) - r), min(w, int(cj) + r + 1)
        if i0 >= i1 or j0 >= j1:
            return cls(np.zeros((1, 1), dtype=bool), resolution, origin_xy, surface=surface)
        window = occupied[i0:i1, j0:j1]
        if occupied_above is not None:
            window = window > occupied_above
        return cls(window, resolution, (origin_xy[0] + j0 * resolution, origin_xy[1] + i0 * resolution),
                   surface=surface)


@njit(cache=True, nogil=True)
def _bilinear(d: np.ndarray, ox: float, oy: float, res: float, px: float, py: float) -> tuple[float, float, float]:
    """Bilinear distance and gradient at one point (cell centres at half cells); inf and zero outside the
    window, or on a window too small to interpolate."""
    h, w = d.shape
    fx = (px - ox) / res - 0.5
    fy = (py - oy) / res - 0.5
    j0 = math.floor(fx)
    i0 = math.floor(fy)
    if j0 < 0 or i0 < 0 or j0 >= w - 1 or i0 >= h - 1:
        return math.inf, 0.0, 0.0
    ax, ay = fx - j0, fy - i0
    d00, d01, d10, d11 = d[i0, j0], d[i0, j0 + 1], d[i0 + 1, j0], d[i0 + 1, j0 + 1]
    value = (1 - ay) * ((1 - ax) * d00 + ax * d01) + ay * ((1 - ax) * d10 + ax * d11)
    gx = ((1 - ay) * (d01 - d00) + ay * (d11 - d10)) / res
    gy = ((1 - ax) * (d10 - d00) + ax * (d11 - d01)) / res
    return value, gx, gy


@njit(cache=True, nogil=True)
def _normal_equations(d: np.ndarray, ox: float, oy: float, res: float, q: np.ndarray, x: float, y: float,
                      th: float, max_corr: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One Gauss-Newton step's terms for robot-frame points ``q`` (N, 2) at pose (x, y, th): the normal
    matrix H and vector b over the inliers (|distance| < ``max_corr``), the distances (N,) and the inlier
    mask (N,)."""
    c, s = math.cos(th), math.sin(th)
    n = q.shape[0]
    H, b = np.zeros((3, 3)), np.zeros(3)
    r, inl = np.empty(n), np.zeros(n, dtype=np.bool_)
    for k in range(n):
        qx, qy = q[k, 0], q[k, 1]
        value, gx, gy = _bilinear(d, ox, oy, res, x + c * qx - s * qy, y + s * qx + c * qy)
        r[k] = value
        if abs(value) < max_corr:
            inl[k] = True
            jt = gx * (-s * qx - c * qy) + gy * (c * qx - s * qy)
            jac = (gx, gy, jt)
            for i in range(3):
                b[i] += jac[i] * value
                for j in range(3):
                    H[i, j] += jac[i] * jac[j]
    return H, b, r, inl


#: How deep inside an obstacle the field is resolved (m); deeper cells read this depth. A scan-built
#: wall is a few cells thick, and a point farther inside than ``max_correspondence_m`` is an outlier anyway.
INSIDE_DEPTH_M = MatchParams().max_correspondence_m


def _depth_in_cells(occ: np.ndarray, max_depth: int) -> np.ndarray:
    """For occupied cells, 1 + how many 4-neighbour erosions they survive (capped at ``max_depth``): the
    distance in cells to the nearest free cell by the city-block metric, which is what a second Euclidean
    transform would give up to a factor of sqrt 2 on diagonals, at a tenth of its cost."""
    depth = occ.astype(np.float64)
    cur = occ
    for _ in range(max_depth - 1):
        nxt = cur.copy()
        nxt[1:, :] &= cur[:-1, :]
        nxt[:-1, :] &= cur[1:, :]
        nxt[:, 1:] &= cur[:, :-1]
        nxt[:, :-1] &= cur[:, 1:]
        nxt[[0, -1], :] = False  # the window's edge counts as free: nothing is known beyond it
        nxt[:, [0, -1]] = False
        if not nxt.any():
            break
        depth += nxt
        cur = nxt
    return depth


def compile_kernels() -> None:
    """Compile (or load from numba's cache) the matcher's kernels now, on tiny inputs: a caller with a
    control loop calls this before its first cycle, so that cycle does not pay the 0.1-2 s it takes."""
    d, q = np.zeros((2, 2)), np.zeros((1, 2))
    _normal_equations(d, 0.0, 0.0, 1.0, q, 0.0, 0.0, 0.0, 1.0)


def scan_points(angles: np.ndarray, ranges: np.ndarray, range_min: float, range_max: float) -> np.ndarray:
    """End points (N, 2) in the laser frame of the beams that returned."""
    ok = np.isfinite(ranges) & (ranges >= range_min) & (ranges <= range_max)
    return np.stack([ranges[ok] * np.cos(angles[ok]), ranges[ok] * np.sin(angles[ok])], axis=1)


def match(field: DistanceField, points_laser: np.ndarray, laser_mount: Pose2, guess: Pose2,
          params: MatchParams = MatchParams()) -> MatchResult:
    """Fit laser-frame points to the field, starting from the robot pose ``guess``; returns the robot pose."""
    p = params
    if len(points_laser) > p.max_points:
        points_laser = points_laser[:: -(-len(points_laser) // p.max_points)]
    # points in the robot frame, once
    cm, sm = math.cos(laser_mount[2]), math.sin(laser_mount[2])
    q = np.empty_like(points_laser)
    q[:, 0] = laser_mount[0] + cm * points_laser[:, 0] - sm * points_laser[:, 1]
    q[:, 1] = laser_mount[1] + sm * points_laser[:, 0] + cm * points_laser[:, 1]
    x, y, th = guess
    H = np.zeros((3, 3))
    inl = np.zeros(len(q), dtype=bool)
    r = np.zeros(len(q))
    it = 0
    if not field.has_obstacles or len(q) < p.min_inliers:
        return _reject(guess, "nothing mapped to match against" if not field.has_obstacles else "too few returns", 0, 0.0, 0)
    d, ox, oy, res = field.distance, float(field.origin[0]), float(field.origin[1]), float(field.resolution)
    for it in range(1, p.max_iterations + 1):
        H, b, r, inl = _normal_equations(d, ox, oy, res, q, float(x), float(y), float(th), p.max_correspondence_m)
        if inl.sum() < p.min_inliers:
            return _reject(guess, f"only {int(inl.sum())} points near mapped obstacles", int(inl.sum()), math.inf, it)
        try:
            step = -np.linalg.solve(H + 1e-9 * np.eye(3), b)
        except np.linalg.LinAlgError:
            return _reject(guess, "singular geometry", int(inl.sum()), math.inf, it)
        x, y, th = x + step[0], y + step[1], th + step[2]
        if abs(step[0]) + abs(step[1]) + abs(step[2]) < p.converged_step:
            break
    n_in = int(inl.sum())
    rms = float(math.sqrt(np.mean(r[inl] ** 2))) if n_in else math.inf
    pose = (float(x), float(y), float((th + math.pi) % (2 * math.pi) - math.pi))
    if n_in < p.min_inliers or n_in < p.min_inlier_fraction * len(q):
        return _reject(guess, f"{n_in} of {len(q)} points match the map", n_in, rms, it)
    if rms > p.max_rms_m:
        return _reject(guess, f"RMS residual {rms:.3f} m too large", n_in, rms, it)
    # Scaled coordinates u = (x, y, yaw * extent), in which the information matrix compares like with like.
    extent = float(np.sqrt(np.mean(np.sum(q[inl] ** 2, axis=1)))) or 1.0
    scale = np.array([1.0, 1.0, 1.0 / extent])
    eig, vec = np.linalg.eigh(H * np.outer(scale, scale))
    weak = eig < p.min_eigen_ratio * eig[-1]
    if weak.sum() > 1:
        return _reject(guess, "geometry leaves the pose unconstrained (e.g. a featureless corridor)", n_in, rms, it)
    delta_u = np.array([pose[0] - guess[0], pose[1] - guess[1],
                        ((pose[2] - guess[2] + math.pi) % (2 * math.pi) - math.pi) * extent])
    info_u = np.maximum(eig, 1e-12) / max(rms, p.min_xy_std) ** 2
    if weak.any() and abs(float(vec[:, weak][:, 0] @ delta_u)) > 2 * p.max_correction_m:
        return _reject(guess, "slid along the unconstrained direction", n_in, rms, it)
    if weak.any():
        # A corridor: the walls fix the pose across it and its heading, not along it. Keep the prediction's
        # component along the weak direction and report it as unknown there, rather than reject the match
        # and let the heading drift (measured: 0.55 m off at the end of a 42 m hospital corridor run).
        v = vec[:, weak][:, 0]
        delta_u -= float(v @ delta_u) * v
        info_u[weak] = 1.0 / p.unconstrained_std_m**2
    delta = delta_u * scale
    pose = (float(guess[0] + delta[0]), float(guess[1] + delta[1]),
            float((guess[2] + delta[2] + math.pi) % (2 * math.pi) - math.pi))
    if math.hypot(delta[0], delta[1]) > p.max_correction_m or abs(delta[2]) > p.max_correction_rad:
        return _reject(guess, f"correction ({math.hypot(delta[0], delta[1]):.2f} m, {math.degrees(abs(delta[2])):.1f} deg) "
                              "implausible", n_in, rms, it)
    cov = (vec / info_u) @ vec.T * np.outer(scale, scale)
    cov[0, 0] = max(cov[0, 0], p.min_xy_std**2)
    cov[1, 1] = max(cov[1, 1], p.min_xy_std**2)
    cov[2, 2] = max(cov[2, 2], p.min_yaw_std**2)
    reason = "ok" if not weak.any() else "ok across the corridor only (unconstrained along it)"
    axis = vec[:2, 0] / (float(np.hypot(*vec[:2, 0])) or 1.0)
    return MatchResult(pose, cov, True, reason, n_in, rms, it, (float(axis[0]), float(axis[1])),
                       float(eig[0] / eig[-1]))


def _reject(guess: Pose2, reason: str, inliers: int, rms: float, iterations: int) -> MatchResult:
    return MatchResult(guess, np.full((3, 3), np.nan), False, reason, inliers, rms, iterations)


def laser_pose(robot: Pose2, mount: Pose2) -> Pose2:
    """The laser's pose in the world for a robot pose and the laser's mount on the robot."""
    return compose(robot, mount)
