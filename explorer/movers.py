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
    flagged = np.zeros(len(pts), dtype=bool)
    angles, ranges = np.asarray(earlier.angles), np.asarray(earlier.ranges)
    if len(pts) == 0 or len(angles) < 2 * MIN_NEIGHBOUR_BEAMS + 2:
        return flagged
    lx, ly, lth = earlier_laser_pose
    dx, dy = pts[:, 0] - lx, pts[:, 1] - ly
    r = np.hypot(dx, dy)
    bearing = np.remainder(np.arctan2(dy, dx) - lth - angles[0], math.tau) + angles[0]
    inside = (bearing >= angles[0]) & (bearing <= angles[-1]) & (r + margin_m < earlier.range_max)
    inside &= r >= max(earlier.range_min, width_m)
    if not inside.any():
        return flagged
    reach = np.where(np.isfinite(ranges), ranges, earlier.range_max)
    reach = np.where(ranges < earlier.range_min, 0.0, reach)  # a too-near or zero reading saw nothing beyond
    r_in = r[inside]
    step = float(np.median(np.diff(angles)))
    half = np.maximum(np.ceil(np.arcsin(width_m / r_in) / step), MIN_NEIGHBOUR_BEAMS).astype(int)
    upper = np.searchsorted(angles, bearing[inside])  # the beam at or just past the bearing
    offsets = np.arange(-int(half.max()), int(half.max()))
    idx = np.clip(upper[:, None] + offsets[None, :], 0, len(angles) - 1)
    in_window = (offsets[None, :] >= -half[:, None]) & (offsets[None, :] < half[:, None])
    flagged[inside] = ((reach[idx] > (r_in + margin_m)[:, None]) | ~in_window).all(axis=1)
    return flagged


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
