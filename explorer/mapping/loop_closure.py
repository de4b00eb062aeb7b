"""Loop closure: keyframes, recognising a return to a known place, and the map re-rendered on the
corrected poses.

Scan-to-map matching keeps the pose consistent with the map it is building, not with the world: a
heading error of half a degree, written into the map as the robot explores, stays in it. Coming back to
a place mapped long before, the robot sees it where the drifted map puts it. This module keeps a
keyframe every ``keyframe_every_m`` (the scan and the pose it was mapped at), tied to the previous one
by the localiser's own motion; when a new keyframe lies within ``search_radius_m`` of one mapped at
least ``min_separation_m`` of driving earlier, its scan is matched against a submap built from that
old keyframe and its neighbours alone, wide enough to find an offset of up to a metre. An accepted match
is a constraint between the two keyframes; the pose graph (:mod:`explorer.mapping.pose_graph`) spreads
its correction back along the loop, and the map is rendered again from every keyframe at its corrected
pose, a few keyframes per control cycle, then swapped in with the pose correction in one step (the
matcher must never see a corrected pose against the uncorrected map, or the reverse). A closure that
moves no keyframe by more than ``render_shift_m`` stays in the graph without a new render.

A closure is accepted only when the match fixes the whole pose (not a corridor's across-direction
alone), ``min_inlier_fraction`` of the scan lands on the submap with ``max_rms_m`` residual, the
correction is within ``max_correction_m`` / ``max_correction_rad`` (else it is rejected and logged:
drift that large means the two places are not the same one), and the solved graph satisfies the new
constraint within ``max_closure_residual`` standard deviations.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from explorer.mapping.occupancy import MapperParams, OccupancyGrid
from explorer.mapping.pose_graph import Edge, optimise, relative, residuals
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.odometry.frames import Pose2, compose, inverse
from p3dx_driver.odometry.scan_match import DistanceField, MatchParams, match, scan_points

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class ClosureParams:
    """When keyframes are kept, when a closure is tried, and what it must pass."""

    keyframe_every_m: float = 1.0
    keyframe_every_rad: float = 0.6
    #: Old keyframes this close (m, by the estimate) to a new one are closure candidates ...
    search_radius_m: float = 3.0
    #: ... when at least this much driving (m) lies between them: a revisit, not the last few metres.
    min_separation_m: float = 15.0
    #: Keyframes on each side of the candidate whose scans make up the submap matched against.
    submap_keyframes: int = 4
    #: Driving (m) between closure attempts, so one revisit is not matched over and over.
    attempt_every_m: float = 2.0
    #: A closure that would move the pose farther than this is rejected and logged.
    max_correction_m: float = 1.0
    max_correction_rad: float = 0.2
    min_inlier_fraction: float = 0.8
    max_rms_m: float = 0.05
    #: The solved graph must satisfy the new constraint within this many standard deviations.
    max_closure_residual: float = 5.0
    #: Standard deviations of the link between consecutive keyframes: a floor plus a share per metre
    #: (x, y) and a floor plus rad per metre (yaw). Scan-to-map drift measured 0.2-0.5 % of distance.
    link_std_m: float = 0.01
    link_std_per_m: float = 0.01
    link_std_rad: float = 0.002
    link_std_rad_per_m: float = 0.002
    #: Standard deviations of a closure constraint (m, m, rad): a submap is coarser than the live map.
    closure_std: tuple[float, float, float] = (0.03, 0.03, 0.01)
    #: Keyframes rendered into the new map per control cycle (each is one scan's update).
    render_per_step: int = 6
    #: The map is rendered again only once some keyframe's graph pose is this far (m, rad) from where it
    #: was mapped: a closure that confirms the map within a cell or two is kept in the graph, not redrawn.
    render_shift_m: float = 0.03
    render_turn_rad: float = 0.004
    #: The wide first match finds an offset of up to ``max_correction_m``; the second refines it.
    coarse_match: MatchParams = MatchParams(max_correspondence_m=0.6, max_correction_m=1.0, max_correction_rad=0.25,
                                            min_inlier_fraction=0.5)
    fine_match: MatchParams = MatchParams(max_correction_m=0.2, max_correction_rad=0.05, min_inlier_fraction=0.8,
                                          max_rms_m=0.05)


@dataclass(slots=True)
class Keyframe:
    """A scan kept for closures and re-rendering. ``mapped`` is the pose it was mapped at, in the frame of
    the live map; ``pose`` is its pose in the graph, which closures correct. The two frames agree again
    each time a re-rendered map is swapped in."""

    scan: Scan
    mapped: np.ndarray  # (3,)
    pose: np.ndarray  # (3,)
    travelled_m: float


@dataclass(frozen=True, slots=True)
class Correction:
    """A closure, ready to swap in: the map rendered on the corrected keyframes, and ``delta``, the map-frame
    transform that takes the uncorrected current pose to the corrected one."""

    grid: OccupancyGrid
    delta: Pose2


@dataclass(slots=True)
class _Render:
    grid: OccupancyGrid
    next: int = 0


@dataclass
class LoopCloser:
    """Keyframes, the graph over them, and the closure in progress; fed by the localiser's deferred work."""

    laser_mount: Pose2
    mapper: MapperParams = field(default_factory=MapperParams)
    params: ClosureParams = field(default_factory=ClosureParams)
    keyframes: list[Keyframe] = field(default_factory=list)
    edges: list[Edge] = field(default_factory=list)
    applied: int = 0
    rejected: int = 0
    #: Wall time (s) of every closure attempt (submap, two matches, the graph) and render step: deferred work.
    attempt_s: list[float] = field(default_factory=list)
    render_step_s: list[float] = field(default_factory=list)
    _render: _Render | None = None
    _last_attempt_m: float = -math.inf

    def observe(self, scan: Scan, pose: Pose2, travelled_m: float) -> None:
        """A scan as mapped at ``pose``: kept as a keyframe when the robot has moved far enough since the
        last one, and then a closure is looked for."""
        p = self.params
        mapped = np.asarray(pose, dtype=float)
        in_graph = mapped
        if self.keyframes:
            last = self.keyframes[-1]
            step = relative(last.mapped[None], mapped[None])[0]
            if math.hypot(step[0], step[1]) < p.keyframe_every_m and abs(step[2]) < p.keyframe_every_rad:
                return
            d = max(travelled_m - last.travelled_m, math.hypot(step[0], step[1]))
            std_xy = p.link_std_m + p.link_std_per_m * d
            self.edges.append(Edge(len(self.keyframes) - 1, len(self.keyframes), tuple(float(v) for v in step),  # type: ignore[arg-type]
                                   (std_xy, std_xy, p.link_std_rad + p.link_std_rad_per_m * d)))
            in_graph = np.asarray(compose(tuple(last.pose), tuple(step)), dtype=float)  # type: ignore[arg-type]
        self.keyframes.append(Keyframe(scan, mapped, in_graph, travelled_m))
        if self._render is None and travelled_m - self._last_attempt_m >= p.attempt_every_m:
            t0 = time.perf_counter()
            if self._try_closure():
                self.attempt_s.append(time.perf_counter() - t0)

    def step(self) -> Correction | None:
        """Render a few keyframes of the closure in progress; the finished correction when it is done."""
        job = self._render
        if job is None:
            return None
        t0 = time.perf_counter()
        end = min(job.next + self.params.render_per_step, len(self.keyframes))
        for kf in self.keyframes[job.next:end]:  # keyframes added meanwhile are in the graph too
            job.grid.update(kf.scan, tuple(kf.pose), self.laser_mount)  # type: ignore[arg-type]
        job.next = end
        self.render_step_s.append(time.perf_counter() - t0)
        if job.next < len(self.keyframes):
            return None
        self._render = None
        newest = self.keyframes[-1]
        delta = compose(tuple(newest.pose), inverse(tuple(newest.mapped)))  # type: ignore[arg-type]
        for kf in self.keyframes:
            kf.mapped = kf.pose.copy()  # the live map is the graph's from now on
        return Correction(job.grid, delta)

    # ------------------------------------------------------------------ internals
    def _try_closure(self) -> bool:
        """Look for a closure for the newest keyframe; True if a candidate was matched (timed)."""
        p = self.params
        k = len(self.keyframes) - 1
        new = self.keyframes[k]
        old = [j for j, kf in enumerate(self.keyframes[:k]) if new.travelled_m - kf.travelled_m >= p.min_separation_m]
        if not old:
            return False
        poses = np.array([self.keyframes[j].pose for j in old])
        gap = np.hypot(poses[:, 0] - new.pose[0], poses[:, 1] - new.pose[1])
        if gap.min() > p.search_radius_m:
            return False
        self._last_attempt_m = new.travelled_m
        j = old[int(np.argmin(gap))]
        lo, hi = max(0, j - p.submap_keyframes), min(old[-1], j + p.submap_keyframes)
        field_ = self._submap(range(lo, hi + 1))
        pts = scan_points(new.scan.angles, new.scan.ranges, new.scan.range_min, min(new.scan.range_max, self.mapper.max_range))
        guess = tuple(float(v) for v in new.pose)
        coarse = match(field_, pts, self.laser_mount, guess, p.coarse_match)  # type: ignore[arg-type]
        if not coarse.accepted:
            return True  # not recognised: an ordinary outcome, not a rejection
        fine = match(field_, pts, self.laser_mount, coarse.pose, p.fine_match)
        if not fine.accepted or fine.reason != "ok":
            return True
        shift = np.asarray(fine.pose) - new.pose
        turn = abs(math.remainder(float(shift[2]), math.tau))
        if math.hypot(shift[0], shift[1]) > p.max_correction_m or turn > p.max_correction_rad:
            self.rejected += 1
            log.warning("loop closure %d -> %d rejected: it would move the pose %.2f m / %.1f deg", j, k,
                        math.hypot(shift[0], shift[1]), math.degrees(turn))
            return True
        closure = Edge(j, k, tuple(float(v) for v in relative(self.keyframes[j].pose[None], np.asarray(fine.pose)[None])[0]),  # type: ignore[arg-type]
                       p.closure_std)
        before = np.array([kf.pose for kf in self.keyframes])
        solved = optimise(before, self.edges + [closure])
        misfit = float(np.linalg.norm(residuals(solved, [closure])[0]))
        if misfit > p.max_closure_residual:
            self.rejected += 1
            log.warning("loop closure %d -> %d rejected: the graph leaves it %.1f standard deviations off", j, k, misfit)
            return True
        self.edges.append(closure)
        for kf, q in zip(self.keyframes, solved):
            kf.pose = q
        self.applied += 1
        mapped = np.array([kf.mapped for kf in self.keyframes])
        moved = float(np.hypot(*(solved[:, :2] - mapped[:, :2]).T).max())
        turned = float(np.abs(np.remainder(solved[:, 2] - mapped[:, 2] + math.pi, math.tau) - math.pi).max())
        log.info("loop closure %d -> %d: keyframes moved up to %.2f m / %.1f deg", j, k, moved, math.degrees(turned))
        if moved >= p.render_shift_m or turned >= p.render_turn_rad:
            self._render = _Render(OccupancyGrid(self.mapper))
        return True

    def _submap(self, indices: range) -> DistanceField:
        """The distance field of the old keyframes' returns alone, at their graph poses."""
        res = self.mapper.resolution
        world = []
        for kf in (self.keyframes[i] for i in indices):
            pts = scan_points(kf.scan.angles, kf.scan.ranges, kf.scan.range_min, min(kf.scan.range_max, self.mapper.max_range))
            x, y, th = compose(tuple(kf.pose), self.laser_mount)  # type: ignore[arg-type]
            c, s = math.cos(th), math.sin(th)
            world.append(np.stack([x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1]], axis=1))
        xy = np.vstack(world)
        origin = (math.floor(xy[:, 0].min() / res) * res - 1.0, math.floor(xy[:, 1].min() / res) * res - 1.0)
        ij = np.floor((xy - origin) / res).astype(np.int64)
        occ = np.zeros((int(ij[:, 1].max()) + 21, int(ij[:, 0].max()) + 21), dtype=bool)
        occ[ij[:, 1], ij[:, 0]] = True
        return DistanceField(occ, res, origin)
