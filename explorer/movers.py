"""Which returns of a scan come from something moving: a person, not a wall.

Two tests, each catching what the other misses:

- **The map's test** (:meth:`OccupancyGrid.settled_free_around`): the return lies where the grid had long
  seen free space. It catches a person who steps into a corridor the robot has mapped, but not one who
  paces a short path in the robot's view: the cells it walks over are hit again and again, never long free.
- **The scan's test** (:func:`seen_through_earlier`, here): the return lies where a scan of half a second
  ago saw *through*, its beams reaching well beyond. A static world cannot do that, whatever the map says,
  so it catches the pacing walker the moment it moves toward the robot or across its view.

Both are pure: the mission keeps the recent scans (:class:`RecentScans`) and asks.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numba
import numpy as np

from p3dx_driver.lasers.scan import Scan
from p3dx_driver.odometry.frames import Pose2, compose

#: How far back the scan's test looks (s). A walker at 1 m/s has moved 0.5 m in that time, well past the
#: margin; a scan much older would compare against a pose whose relative error has grown.
MOVER_LOOKBACK_S = 0.5
#: How much nearer than the earlier beams a return must lie to count as seen through (m): above the
#: sweep's own skew (0.05 m at 0.5 m/s), the scanner's noise and half a second's odometry error; a walker
#: must come at least 0.4 m/s toward the robot (or across its view) to pass it.
SEEN_THROUGH_MARGIN_M = 0.2
#: How far either side of a return (m, across the beams) every earlier beam must have seen through it. One
#: beam alone is fooled by an edge, a door frame whose earlier beam slipped past it by a quarter of a beam;
#: at 0.4 m a few beams span millimetres, so the window is a width, not a count.
SEEN_THROUGH_WIDTH_M = 0.1
#: And at least this many beams either side, for returns far enough off that the width is under a beam.
MIN_NEIGHBOUR_BEAMS = 2


def laser_pose_in_world(pose: Pose2, mount: Pose2) -> Pose2:
    """The scanner's pose in the world, from the robot's pose and the scanner's mount on it."""
    return compose(pose, mount)


def seen_through_earlier(points: np.ndarray, earlier: Scan, earlier_laser_pose: Pose2,
                         margin_m: float = SEEN_THROUGH_MARGIN_M, width_m: float = SEEN_THROUGH_WIDTH_M) -> np.ndarray:
    """Bool (N,): did every beam of ``earlier`` that passed within ``width_m`` of each world point (and at
    least :data:`MIN_NEIGHBOUR_BEAMS` either side of its bearing) reach ``margin_m`` or more beyond it? A
    beam with no return counts as reaching its range limit.

    Why every beam: a wall seen at a grazing angle has beams on one side that reach farther along it, and
    an edge has beams that slip past it; the beams on its other side stop at the wall. A point outside the
    earlier sweep's angles, or beyond its range limit less the margin, is not flagged.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    angles, ranges = np.asarray(earlier.angles, dtype=np.float64), np.asarray(earlier.ranges, dtype=np.float64)
    if len(pts) == 0 or len(angles) < 2 * MIN_NEIGHBOUR_BEAMS + 2:
        return np.zeros(len(pts), dtype=bool)
    reach = np.where(np.isfinite(ranges), ranges, earlier.range_max)
    reach = np.where(ranges < earlier.range_min, 0.0, reach)  # a too-near or zero reading saw nothing beyond
    step = float(np.median(np.diff(angles)))
    lx, ly, lth = earlier_laser_pose
    return _seen_through(pts, angles, reach, step, float(lx), float(ly), float(lth), float(earlier.range_min),
                         float(earlier.range_max), float(margin_m), float(width_m), MIN_NEIGHBOUR_BEAMS)


@numba.njit(cache=True, nogil=True)
def _seen_through(pts: np.ndarray, angles: np.ndarray, reach: np.ndarray, step: float, lx: float, ly: float,
                  lth: float, range_min: float, range_max: float, margin_m: float, width_m: float,
                  min_beams: int) -> np.ndarray:  # pragma: no cover - compiled
    """The test of :func:`seen_through_earlier`, point by point: it runs on the control path for every
    return near the robot, and as array code it was some thirty numpy calls on small arrays a scan."""
    n = angles.shape[0]
    flagged = np.zeros(pts.shape[0], dtype=np.bool_)
    a0, a1 = angles[0], angles[n - 1]
    for k in range(pts.shape[0]):
        dx, dy = pts[k, 0] - lx, pts[k, 1] - ly
        r = math.hypot(dx, dy)
        bearing = (math.atan2(dy, dx) - lth - a0) % math.tau + a0
        if bearing < a0 or bearing > a1 or not r + margin_m < range_max or r < max(range_min, width_m):
            continue
        half = max(int(math.ceil(math.asin(width_m / r) / step)), min_beams)
        upper = np.searchsorted(angles, bearing)  # the beam at or just past the bearing
        seen = True
        for o in range(-half, half):
            if not reach[min(max(upper + o, 0), n - 1)] > r + margin_m:
                seen = False
                break
        flagged[k] = seen
    return flagged


def compile_kernels() -> None:
    """Compile (or load from numba's cache) the scan's test now, not in a control cycle."""
    angles = np.linspace(-1.0, 1.0, 8)
    _seen_through(np.ones((1, 2)), angles, np.ones(8), 0.25, 0.0, 0.0, 0.0, 0.1, 10.0, 0.2, 0.1, 2)


@dataclass(frozen=True)
class _Seen:
    scan: Scan
    laser_pose: Pose2


class RecentScans:
    """The last second or so of scans, each with the scanner's pose when it arrived, for
    :func:`seen_through_earlier` to compare a new scan against one ``lookback_s`` older."""

    def __init__(self, lookback_s: float = MOVER_LOOKBACK_S) -> None:
        self.lookback_s = lookback_s
        self._seen: deque[_Seen] = deque()

    def add(self, scan: Scan, laser_pose: Pose2) -> None:
        self._seen.append(_Seen(scan, laser_pose))
        # Keep the newest scan at least lookback old, and everything after it.
        while len(self._seen) > 1 and self._seen[1].scan.stamp <= scan.stamp - self.lookback_s:
            self._seen.popleft()

    def movers(self, scan: Scan, points: np.ndarray) -> np.ndarray:
        """Bool (N,) for world points of ``scan``: seen through by the newest scan at least ``lookback_s``
        older (all False until there is one)."""
        ref = self._seen[0] if self._seen else None
        if ref is None or ref.scan.stamp > scan.stamp - self.lookback_s:
            return np.zeros(len(points), dtype=bool)
        return seen_through_earlier(points, ref.scan, ref.laser_pose)
