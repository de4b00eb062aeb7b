"""The state contract: the one function that turns a scan, a pose and a waypoint into the policy's input.

Training (:mod:`explorer.train.batch_sim`) and deployment (:mod:`explorer.policy.onnx_policy`, the mission
loop) both call :func:`build_state`, so the numbers the policy learned on are the numbers it meets on the
robot. ``models/README.md`` documents the same layout for people; keep the two in step.

Layout (float32, :data:`STATE_DIM` = 25)::

    [0:20]  laser sectors   min range per 9 deg sector over the front 180 deg, right (-90 deg) to left
                            (+90 deg), no-return readings set to MAX_RANGE_M first, divided by MAX_RANGE_M
    [20]    goal distance   min(d, GOAL_DIST_CLIP_M) / GOAL_DIST_CLIP_M, d = waypoint distance from base_link
    [21]    cos(bearing)    bearing = direction of the waypoint in the robot frame (CCW, 0 = straight ahead)
    [22]    sin(bearing)
    [23]    v_prev / V_MAX  the previous action's linear velocity, in [0, 1]
    [24]    w_prev / W_MAX  the previous action's angular velocity, in [-1, 1]

Conventions: SI units, REP-103 frames (x forward, angles CCW). Scan beam angles are in the laser frame; the
laser's 2 cm mount offset on the P3-DX is ignored by the sectors (it is far below the sector resolution) but
the simulator casts from the true mount, so the training data already carry it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from p3dx_driver.errors import PolicyError

#: Number of laser sectors (as the DRL-robot-navigation and IR-SIM TD3 policies: 20 x 9 deg).
N_SECTORS = 20
#: The sectors tile [-FOV/2, +FOV/2] (rad) of the laser frame: the front half-plane GDAE uses.
FOV_RAD = math.pi
#: Ranges are clipped to, and no-return readings replaced by, this value (m); the IR-SIM policy's 7 m. Beyond
#: it nothing changes a local decision at 0.5 m/s, and a short cast keeps the training simulator fast.
MAX_RANGE_M = 7.0
#: Waypoint distances are clipped here (m) before normalising: GDAE hands over waypoints within about 5 m
#: (4 m planner look-ahead, 5 m node vicinity), and farther ones all mean "keep going".
GOAL_DIST_CLIP_M = 5.0
#: Action scaling (eq. (3) of the paper): v = (a0 + 1) / 2 * V_MAX_M_S = (a0 + 1) / 4, w = a1 * W_MAX_RAD_S.
V_MAX_M_S = 0.5
W_MAX_RAD_S = 1.0
#: Width of the state vector.
STATE_DIM = N_SECTORS + 5
#: Field names, in order; exported into the model card.
STATE_LAYOUT: tuple[str, ...] = tuple(f"laser_sector_{i}" for i in range(N_SECTORS)) + (
    "goal_distance",
    "goal_bearing_cos",
    "goal_bearing_sin",
    "prev_v",
    "prev_w",
)


def sector_edges(n_sectors: int = N_SECTORS, fov_rad: float = FOV_RAD) -> np.ndarray:
    """(n_sectors + 1,) sector boundaries in the laser frame (rad), increasing from -fov/2 to +fov/2."""
    return np.linspace(-fov_rad / 2, fov_rad / 2, n_sectors + 1)


def sector_index(angles: np.ndarray, n_sectors: int = N_SECTORS, fov_rad: float = FOV_RAD) -> np.ndarray:
    """Sector (0..n-1) of each beam angle (rad), or -1 for beams outside the field of view.

    A beam exactly on an inner boundary belongs to the sector on its left (higher angle); the +fov/2 edge
    itself belongs to the last sector, so a scan with beams at exactly +-90 deg uses both.
    """
    a = np.asarray(angles, dtype=np.float64)
    width = fov_rad / n_sectors
    idx = np.floor((a + fov_rad / 2) / width).astype(np.int64)
    idx = np.where(np.isclose(a, fov_rad / 2), n_sectors - 1, idx)
    return np.where((idx >= 0) & (idx < n_sectors), idx, -1)


class SectorPooler:
    """Min-pooling of beams into sectors for one beam geometry (precomputed; reuse it for every scan).

    :param angles: beam angles (rad, laser frame), increasing, shape (B,).
    :raises PolicyError: angles not increasing, or a sector with no beam in it.
    """

    def __init__(self, angles: np.ndarray, n_sectors: int = N_SECTORS, fov_rad: float = FOV_RAD) -> None:
        a = np.asarray(angles, dtype=np.float64).ravel()
        if a.size > 1 and np.any(np.diff(a) <= 0):
            raise PolicyError("scan angles must be strictly increasing")
        idx = sector_index(a, n_sectors, fov_rad)
        counts = np.bincount(idx[idx >= 0], minlength=n_sectors)
        if np.any(counts == 0):
            empty = np.flatnonzero(counts == 0).tolist()
            raise PolicyError(f"scan of {a.size} beams leaves laser sectors {empty} empty (needs the front 180 deg)")
        inside = np.flatnonzero(idx >= 0)
        self.angles = a
        self.n_sectors = n_sectors
        #: first beam of each sector (sectors are contiguous because the angles increase)
        self.starts = inside[np.searchsorted(idx[inside], np.arange(n_sectors))]
        self.first, self.stop = int(inside[0]), int(inside[-1]) + 1

    def __call__(self, ranges: np.ndarray, max_range: float = MAX_RANGE_M) -> np.ndarray:
        """(..., n_sectors) float32 sector minima in metres, no-return (non-finite) readings as ``max_range``."""
        r = np.asarray(ranges, dtype=np.float32)
        if r.shape[-1] != self.angles.size:
            raise PolicyError(f"scan has {r.shape[-1]} ranges but the pooler was built for {self.angles.size} beams")
        r = clean_ranges(r, max_range)
        return np.minimum.reduceat(r[..., self.first : self.stop], self.starts - self.first, axis=-1)


def clean_ranges(ranges: np.ndarray, max_range: float = MAX_RANGE_M) -> np.ndarray:
    """No-return readings (``+inf``, NaN: REP-117) become ``max_range``; finite ones are clipped to [0, max_range]."""
    r = np.asarray(ranges, dtype=np.float32)
    return np.where(np.isfinite(r), np.clip(r, 0.0, max_range), np.float32(max_range)).astype(np.float32)


def build_state(
    sectors_m: np.ndarray,
    goal_distance_m: np.ndarray,
    goal_bearing_rad: np.ndarray,
    prev_action: np.ndarray,
) -> np.ndarray:
    """The policy state (..., :data:`STATE_DIM`) float32 from its physical ingredients.

    :param sectors_m: (..., N_SECTORS) sector minimum ranges (m), from :class:`SectorPooler`.
    :param goal_distance_m: (...,) waypoint distance from base_link (m).
    :param goal_bearing_rad: (...,) waypoint direction in the robot frame (rad, CCW, 0 = ahead).
    :param prev_action: (..., 2) the previous (v m/s, w rad/s) the policy commanded.
    """
    sectors = np.asarray(sectors_m, dtype=np.float32)
    d = np.asarray(goal_distance_m, dtype=np.float64)
    b = np.asarray(goal_bearing_rad, dtype=np.float64)
    act = np.asarray(prev_action, dtype=np.float64)
    out = np.empty(sectors.shape[:-1] + (STATE_DIM,), dtype=np.float32)
    out[..., :N_SECTORS] = np.clip(sectors / MAX_RANGE_M, 0.0, 1.0)
    out[..., N_SECTORS] = np.clip(d, 0.0, GOAL_DIST_CLIP_M) / GOAL_DIST_CLIP_M
    out[..., N_SECTORS + 1] = np.cos(b)
    out[..., N_SECTORS + 2] = np.sin(b)
    out[..., N_SECTORS + 3] = np.clip(act[..., 0] / V_MAX_M_S, 0.0, 1.0)
    out[..., N_SECTORS + 4] = np.clip(act[..., 1] / W_MAX_RAD_S, -1.0, 1.0)
    return out


def waypoint_in_robot_frame(pose: np.ndarray, waypoint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance m, bearing rad in [-pi, pi)) of ``waypoint`` (..., 2) seen from ``pose`` (..., 3) = (x, y, yaw)."""
    p = np.asarray(pose, dtype=np.float64)
    g = np.asarray(waypoint, dtype=np.float64)
    dx, dy = g[..., 0] - p[..., 0], g[..., 1] - p[..., 1]
    bearing = (np.arctan2(dy, dx) - p[..., 2] + np.pi) % (2 * np.pi) - np.pi
    return np.hypot(dx, dy), bearing


_POOLERS: dict[tuple[Any, ...], SectorPooler] = {}


def state_from_scan(scan: Any, pose: np.ndarray, waypoint: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
    """The (STATE_DIM,) state for one :class:`p3dx_driver.lasers.scan.Scan`, robot pose and waypoint.

    :param scan: the latest scan (angles in the laser frame, increasing; ``+inf`` for no return).
    :param pose: (x, y, yaw) of base_link in the frame the waypoint is given in.
    :param waypoint: (x, y) in that frame.
    :param prev_action: the (v, w) sent last cycle.
    :raises PolicyError: the scan does not cover every sector of the front 180 deg.
    """
    angles = np.asarray(scan.angles, dtype=np.float64)
    key = (angles.size, float(angles[0]) if angles.size else 0.0, float(angles[-1]) if angles.size else 0.0)
    pooler = _POOLERS.get(key)
    if pooler is None or not np.array_equal(pooler.angles, angles):
        pooler = SectorPooler(angles)
        if len(_POOLERS) > 16:
            _POOLERS.clear()
        _POOLERS[key] = pooler
    d, b = waypoint_in_robot_frame(pose, waypoint)
    return build_state(pooler(scan.ranges), d, b, prev_action)
