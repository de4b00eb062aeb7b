"""Points of interest (POIs): where the robot might go next, read off one scan or one plan.

The paper proposes POIs where two sequential laser readings differ by more than a threshold (a gap
between obstacles) and where free space is seen through non-numerical readings (no return). The released
code adds a third scan rule, far free space, and a fourth source, a point taken from the global plan
(fact sheet 3.2, 3.8). Each rule is a function of plain arrays so it can be checked on hand-built scans.

Scan rules work in the laser frame and return (bearing rad, range m) pairs; :func:`extract_pois` places
them in the map frame. Widths are angles, not beam counts, so the rules mean the same on a 180-beam
scanner as on GDAE's 720-beam fused scan (0.25 deg per beam, where the released counts were set).

The rules walk the beams in compiled loops (numba): they run on the control path for every scan, and as
array code each was a dozen numpy calls on small arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from p3dx_driver.lasers.scan import Scan

Pose2D = tuple[float, float, float]


@dataclass(frozen=True)
class PoiParams:
    """POI rule thresholds (all from the released GDAE code, G/env, unless marked).

    :ivar gap_jump: two sequential readings differing by more than this form a gap (m). 1.5 m.
    :ivar gap_max_range: both readings of a gap must be closer than this (m). 8.5 m.
    :ivar far_min_range: far free space: readings farther than this (m). 4.5 m.
    :ivar far_max_range: ... and closer than this (m); a no-return beam breaks the run. 9.9 m.
    :ivar far_min_width: the run must span more than this (rad): 35 beams x 0.25 deg = 8.75 deg.
    :ivar far_poi_range: the far-free-space POI sits this far out on the run's centre bearing (m). 4 m.
    :ivar opening_hit_range: readings closer than this bound an opening (m). 6.9 m.
    :ivar opening_min_width: two bounding readings more than this apart (rad) form an opening:
        50 beams x 0.25 deg = 12.5 deg. The POI sits on the centre bearing at the nearer bounding range.
    :ivar path_lookahead: the plan POI is the first plan point farther than this from the robot (m). 4 m.
    :ivar path_min_last: if none is, the plan's last point, provided it is farther than this (m). 1.5 m.
    """

    gap_jump: float = 1.5
    gap_max_range: float = 8.5
    far_min_range: float = 4.5
    far_max_range: float = 9.9
    far_min_width: float = math.radians(35 * 0.25)
    far_poi_range: float = 4.0
    opening_hit_range: float = 6.9
    opening_min_width: float = math.radians(50 * 0.25)
    path_lookahead: float = 4.0
    path_min_last: float = 1.5


def _beam_width(angles: np.ndarray) -> float:
    return float(np.median(np.diff(angles))) if len(angles) > 1 else 0.0


def laser_gap_pois(angles: np.ndarray, ranges: np.ndarray, params: PoiParams) -> np.ndarray:
    """Gaps between sequential readings: (K, 2) of (bearing, range) in the laser frame.

    For beams i-1, i that are both finite and closer than ``gap_max_range`` and differ by more than
    ``gap_jump``, the POI lies on beam i's bearing at the mean of the two ranges, i.e. inside the gap.
    """
    return _gap_pois(np.asarray(angles, dtype=np.float64), np.asarray(ranges, dtype=np.float64),
                     params.gap_jump, params.gap_max_range)


@numba.njit(cache=True, nogil=True)
def _gap_pois(a: np.ndarray, r: np.ndarray, jump: float, max_range: float) -> np.ndarray:  # pragma: no cover - compiled
    out = np.empty((max(len(r) - 1, 0), 2))
    k = 0
    for i in range(1, len(r)):
        if r[i - 1] < max_range and r[i] < max_range and abs(r[i] - r[i - 1]) > jump:
            out[k, 0], out[k, 1] = a[i], 0.5 * (r[i - 1] + r[i])
            k += 1
    return out[:k]


def far_free_space_pois(angles: np.ndarray, ranges: np.ndarray, params: PoiParams) -> np.ndarray:
    """Runs of far but finite readings wider than ``far_min_width``: (K, 2) of (bearing, range).

    Unlike the released code, a run that touches the last beam counts too (ours): this rule needs no
    bounding reading, so the edge quirk of G/env has no reason here.
    """
    a = np.asarray(angles, dtype=np.float64)
    return _far_pois(a, np.asarray(ranges, dtype=np.float64), params.far_min_range, params.far_max_range,
                     params.far_min_width, _beam_width(a), params.far_poi_range)


@numba.njit(cache=True, nogil=True)
def _far_pois(a: np.ndarray, r: np.ndarray, near: float, far: float, min_width: float, beam: float,
              poi_range: float) -> np.ndarray:  # pragma: no cover - compiled
    out = np.empty((len(r) // 2 + 1, 2))
    k, start = 0, -1
    for i in range(len(r) + 1):
        inside = i < len(r) and near < r[i] < far
        if inside and start < 0:
            start = i
        elif not inside and start >= 0:
            if (i - start) * beam > min_width:  # the run is beams start .. i - 1
                out[k, 0], out[k, 1] = 0.5 * (a[start] + a[i - 1]), poi_range
                k += 1
            start = -1
    return out[:k]


def opening_pois(angles: np.ndarray, ranges: np.ndarray, params: PoiParams) -> np.ndarray:
    """Free space seen through no-return or distant readings: (K, 2) of (bearing, range).

    Readings closer than ``opening_hit_range`` are hits; two successive hits more than
    ``opening_min_width`` apart bound an opening, and its POI lies on the centre bearing at the nearer
    of the two hit ranges. An opening at the edge of the scan has no bounding hit and is not used.
    """
    return _opening_pois(np.asarray(angles, dtype=np.float64), np.asarray(ranges, dtype=np.float64),
                         params.opening_hit_range, params.opening_min_width)


@numba.njit(cache=True, nogil=True)
def _opening_pois(a: np.ndarray, r: np.ndarray, hit_range: float, min_width: float) -> np.ndarray:  # pragma: no cover - compiled
    out = np.empty((max(len(r) - 1, 0), 2))
    k, last = 0, -1
    for j in range(len(r)):
        if not r[j] < hit_range:
            continue
        if last >= 0 and (a[j] - a[last]) > min_width:
            out[k, 0], out[k, 1] = 0.5 * (a[last] + a[j]), min(r[last], r[j])
            k += 1
        last = j
    return out[:k]


def compile_kernels() -> None:
    """Compile (or load from numba's cache) the scan rules now, not in a control cycle."""
    a, r = np.linspace(-1.0, 1.0, 4), np.ones(4)
    _gap_pois(a, r, 1.0, 1.0)
    _far_pois(a, r, 1.0, 1.0, 1.0, 1.0, 1.0)
    _opening_pois(a, r, 1.0, 1.0)


def to_map_frame(polar: np.ndarray, laser_pose: Pose2D) -> np.ndarray:
    """(bearing, range) pairs in the laser frame -> (x, y) points (K, 2) in the map frame."""
    x, y, yaw = laser_pose
    b = polar[:, 0] + yaw
    return np.stack([x + polar[:, 1] * np.cos(b), y + polar[:, 1] * np.sin(b)], axis=-1)


def laser_pose_in_map(pose: Pose2D, laser_mount: Pose2D) -> Pose2D:
    """Compose the robot pose (map frame) with the laser's mount pose (robot frame)."""
    x, y, yaw = pose
    mx, my, myaw = laser_mount
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * mx - s * my, y + s * mx + c * my, yaw + myaw


def extract_pois(scan: Scan, laser_pose: Pose2D, params: PoiParams | None = None) -> np.ndarray:
    """All scan POIs of one scan, in the map frame: (K, 2) points (gaps, far free space, openings).

    Readings below the scanner's ``range_min`` or NaN are treated as no return: they bound nothing.
    """
    p = params if params is not None else PoiParams()
    r = np.asarray(scan.ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        r = np.where(np.isnan(r) | (r < scan.range_min), np.inf, r)
    polar = np.concatenate([laser_gap_pois(scan.angles, r, p), far_free_space_pois(scan.angles, r, p),
                            opening_pois(scan.angles, r, p)])
    return to_map_frame(polar, laser_pose)


def path_poi(path: np.ndarray, robot_xy: np.ndarray, params: PoiParams | None = None) -> np.ndarray | None:
    """The plan POI (G/env): the first plan point more than ``path_lookahead`` from the robot, else the
    plan's last point if it is more than ``path_min_last`` away, else None.

    :param path: plan points (N, 2), start first, dense enough that "first point past 4 m" is meaningful
        (a raw cell path, or a polyline densified by the caller).
    """
    p = params if params is not None else PoiParams()
    pts = np.asarray(path, dtype=np.float64)
    if len(pts) == 0:
        return None
    d = np.hypot(pts[:, 0] - robot_xy[0], pts[:, 1] - robot_xy[1])
    far = np.nonzero(d > p.path_lookahead)[0]
    if len(far):
        return pts[far[0]].copy()
    return pts[-1].copy() if d[-1] > p.path_min_last else None
