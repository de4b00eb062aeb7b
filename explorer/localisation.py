"""Where the robot is: wheel odometry and the gyro fused with scan-to-map matching against our own grid.

REP-105 frames come out of this one object:

* ``odom -> base_link`` is the controller's wheel odometry from the SIPs: continuous, drifting;
* ``map -> base_link`` is the EKF, which fuses the same odometry with scan-matching corrections;
* ``map -> odom`` is what links the two, and jumps when a scan match corrects the drift.

Each scan is matched against the map *before* it is added to it, at the fused pose, so the map and
the pose correct each other. The matcher's distance field is rebuilt at most every ``field_refresh_s``
of scan time, or when the robot nears the edge of the window it covers: a full signed-distance
transform is the expensive part of a match. Matching (:meth:`Localiser.match_scan`) is on the control
path; mapping and the field rebuild (:meth:`Localiser.maintain`) are not, so a loop with a deadline runs
them after its command is sent.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from explorer.mapping.loop_closure import ClosureParams, Correction, LoopCloser
from explorer.mapping.occupancy import OccupancyGrid
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.odometry.deskew import deskewed_points, scan_from_points
from p3dx_driver.odometry.ekf import EkfNoise, PoseEkf, PoseEstimate
from p3dx_driver.odometry.frames import Pose2, between, compose, inverse
from p3dx_driver.odometry.scan_match import (DistanceField, MatchParams, MatchResult, compile_kernels, match,
                                            scan_points)
from p3dx_driver.robot import RobotState


#: The reason a match gets when it is fused across its least-constrained direction only.
GATED_REASON = "ok across its weak direction only (improbable along it)"


@dataclass(frozen=True, slots=True)
class LocaliserParams:
    """How often the matcher's field is rebuilt and how large it is."""

    #: Rebuild the distance field at most this often (s of scan time).
    field_refresh_s: float = 1.0
    #: Uncertainty added at a controller reset (m, rad): what the robot may have moved unseen between its
    #: last SIP before the reset and its first after.
    reanchor_xy_std_m: float = 0.3
    reanchor_yaw_std_rad: float = 0.15
    #: Half-size of the square window the field covers (m): the laser's useful range plus a margin.
    field_half_size_m: float = 11.0
    #: Rebuild early when the robot is this close to the window's edge (m).
    field_margin_m: float = 3.0
    #: Scans used only to build the map before matching starts (the first scan has nothing to match).
    warmup_scans: int = 1
    #: Fold each scan into the grid at the fused pose. Off when something else maps (the GDAE step does).
    update_map: bool = True
    #: Map a scan only once the robot is this far (m) or this much turned (rad) from where it mapped the
    #: last one (every scan until it first moves). A robot that stands or rocks on the spot otherwise folds hundreds of
    #: scans of one view into the map at a pose that the matcher then aligns to that same map: any bias
    #: ratchets (measured: 11 deg of heading in 80 s of rocking, odometry steady, every match accepted,
    #: and a false arrival 4 m off). Cartographer's motion filter and gmapping's linear/angularUpdate are
    #: the same rule; their larger steps (0.2 m and more) cost realistic dev SPL 0.809 to 0.782 here.
    #: These small ones leave nearly every scan mapped at cruising speed (5 cm a scan at 0.5 m/s).
    map_min_travel_m: float = 0.05
    map_min_turn_rad: float = 0.03
    #: Above this yaw rate (rad/s) a 10 Hz sweep is smeared by more than about 2 degrees: a scan without
    #: beam times (which cannot be deskewed) is then neither matched nor mapped.
    max_match_turn_rad_s: float = 0.35
    #: The same limit for scans deskewed with their beam times: the residual smear is odometry's error over
    #: one sweep, so only a turn faster than the robot's own limit (1 rad/s) is left out. Measured at 0.6:
    #: the first match after a fast turn met a map drawn from a few scans seen from elsewhere and could be
    #: a degree off, and the map kept it (building_7000028 task 0 arrived 0.90 m off by a 1.5 deg error
    #: from its first turn); at 1.2 the generalisation set's worst APE fell from 1.30 % to 0.95 %.
    max_deskewed_turn_rad_s: float = 1.2
    #: Error the EKF does not model, per metre driven since the last match that fixed the whole pose: a
    #: wheel radius off by 1 % is a 1 % error along the way, which the EKF's white odometry noise
    #: understates by a factor that grows with the distance (it averages out; a radius error does not).
    drift_per_m: float = 0.01
    #: Arrival is confident when three standard deviations of the position toward the goal fit in
    #: this margin (m): the 0.25 m between the 0.5 m arrival radius and the 0.75 m at which a run that
    #: claims arrival counts as a false one.
    arrival_margin_m: float = 0.25
    #: ... and the last this many scans were matched, each correcting the pose by less than
    #: ``agree_correction_m``: a matcher that jumps is not agreeing with itself.
    agree_matches: int = 3
    agree_correction_m: float = 0.05
    #: The localiser has lost track when it drove this far (m) without one accepted match.
    lost_after_m: float = 3.0
    #: Returns are matched only this far inside the mapper's ``max_range`` (m): see :meth:`Localiser.match_scan`.
    match_range_margin_m: float = 1.0
    #: A match whose least-constrained direction has under this share of the strongest one's information
    #: (:attr:`MatchResult.weak_ratio`) is fused along that direction only when its correction there is
    #: probable: its square within ``weak_axis_chi2`` times the prediction's variance plus the match's own.
    #: Otherwise it corrects across that direction only (None: off). Why: along an office corridor the
    #: cell steps of scan-built walls and the doors' jambs make the match claim a fix along it, and each
    #: scan's fix jumps 5-15 cm; fused at their claimed millimetres, the jumps walked the estimate 1.4 m
    #: back over 43 m with perfect odometry, and the run arrived 1.3 m from its goal in truth.
    weak_axis_ratio: float | None = 0.5
    #: The gate on that direction's correction: 9, three standard deviations.
    weak_axis_chi2: float = 9.0
    #: Keyframes, loop closure and the map re-rendered after one (None: off).
    closure: ClosureParams | None = ClosureParams()
    match: MatchParams = MatchParams()
    noise: EkfNoise = EkfNoise()


@dataclass(frozen=True, slots=True)
class ArrivalCheck:
    """Is the pose good enough to say the robot is at the goal? With the figures behind the verdict."""

    confident: bool
    #: Standard deviation (m) of the position toward the goal: the EKF's, plus the unmodelled drift.
    std_toward_goal_m: float
    reason: str


@dataclass(frozen=True, slots=True)
class LocalisationHealth:
    """How the localiser fared over a run: for the report and summary.json."""

    scans: int
    matches_accepted: int
    matches_rejected: int
    #: Accepted, but fused across their least-constrained direction only: the correction along it was
    #: improbable (:attr:`LocaliserParams.weak_axis_ratio`).
    matches_gated: int
    #: Not matched: turning too fast, no valid return, or a timestamp going backwards.
    scans_skipped: int
    scans_invalid: int
    scans_out_of_order: int
    closures_applied: int
    closures_rejected: int
    #: Pose covariance (x, y, yaw) at the end, 3 x 3 row-major, and its standard deviations.
    final_pose_cov: tuple[tuple[float, ...], ...]
    final_pose_std_m: tuple[float, float, float]
    #: The longest drive (m) without an accepted match, and whether it exceeded ``lost_after_m``.
    longest_unmatched_m: float
    lost_track: bool
    #: Times the odometry frame was re-anchored after a controller reset (:meth:`Localiser.on_state`).
    odometry_resets: int = 0

    @property
    def match_rate(self) -> float:
        """Accepted matches over match attempts (0 when none was attempted)."""
        attempts = self.matches_accepted + self.matches_rejected
        return self.matches_accepted / attempts if attempts else 0.0

    def as_dict(self) -> dict:
        """JSON-ready, with the match rate."""
        return {name: getattr(self, name) for name in self.__slots__} | {"match_rate": round(self.match_rate, 4)}


@dataclass(frozen=True)
class Sweep:
    """One scan as the localiser took it in: what the mission compares the next scans against to tell
    a person walking from a wall (:mod:`explorer.movers`), free of the smear and the lag of the raw scan.

    :ivar raw: the scan as the driver gave it.
    :ivar scan: the scan deskewed to its sweep's middle (``raw`` itself when it has no beam times).
    :ivar points: ``raw``'s valid returns (N, 2) in beam order, in the laser frame at the sweep's middle.
    :ivar pose: the fused robot pose at the sweep's middle, after the scan's own match.
    """

    raw: Scan
    scan: Scan
    points: np.ndarray
    pose: Pose2


class Localiser:
    """Feed it every SIP state and every scan; read the fused pose and the three frames."""

    def __init__(self, grid: OccupancyGrid, laser_mount: Pose2, params: LocaliserParams = LocaliserParams()) -> None:
        compile_kernels()  # before the first cycle, not in it
        self.grid = grid
        self.laser_mount = laser_mount
        self.params = params
        self.ekf: PoseEkf | None = None
        self._odom_origin: Pose2 | None = None
        self._last_odom: tuple[float, Pose2] | None = None
        self._odom_epoch = 0
        self.odometry_resets = 0
        self._field: DistanceField | None = None
        self._field_built = -math.inf
        self._field_centre = (0.0, 0.0)
        self._scans = 0
        self.matches_accepted = 0
        self.matches_rejected = 0
        self.matches_gated = 0
        self.last_match: MatchResult | None = None
        self.matches_skipped = 0
        #: Fused poses at recent SIPs, to look up where the robot was when a scan was taken.
        self._history: deque[tuple[float, Pose2]] = deque(maxlen=20)
        #: Raw odometry at recent SIPs (t, x, y, yaw): smooth over a sweep, so what deskewing is done with.
        self._odom_track: deque[tuple[float, float, float, float]] = deque(maxlen=20)
        #: The newest scan taken in, as matched (see :class:`Sweep`).
        self.last_sweep: Sweep | None = None
        #: Scans matched but not yet mapped, with the pose to map them at (see :meth:`maintain`).
        self._pending: list[tuple[Scan, Pose2]] = []
        self._last_mapped: Pose2 | None = None
        self._last_scan_t: float | None = None
        self.scans_invalid = 0
        self.scans_out_of_order = 0
        self.closer = LoopCloser(laser_mount, grid.params, params.closure) if params.closure is not None else None
        #: Odometry distance driven (m).
        self.travelled_m = 0.0
        #: Distance (m) since the last match that fixed the whole pose, and since the last accepted one.
        self.unanchored_m = 0.0
        self.unmatched_m = 0.0
        self.longest_unmatched_m = 0.0
        #: Correction (m) of the recent match attempts, newest last; None for a rejected one.
        self._recent: deque[float | None] = deque(maxlen=max(1, params.agree_matches))

    # ------------------------------------------------------------------ inputs
    def on_state(self, state: RobotState) -> None:
        """One SIP: predict the EKF to its time and fuse the wheel odometry since the previous one."""
        odom = (state.x, state.y, state.yaw)
        if self._last_odom is not None and state.odometry_epoch != self._odom_epoch:
            self._reanchor(state, odom)
            return
        if self._odom_track and state.stamp - self._odom_track[-1][0] < 0.02:
            self._odom_track.pop()  # SIPs read in one burst share a receive time: keep the newest only
        self._odom_track.append((state.stamp, *odom))
        if self.ekf is None:
            self._odom_origin = odom
            self.ekf = PoseEkf((0.0, 0.0, 0.0), t=state.stamp, noise=self.params.noise)
            self._last_odom = (state.stamp, odom)
            return
        assert self._last_odom is not None
        t0, prev = self._last_odom
        dt = state.stamp - t0
        if dt <= 0:
            return
        delta = between(prev, odom)
        self.ekf.predict_odometry(delta, dt, state.gyro_rad_s)
        step = math.hypot(delta[0], delta[1])
        self.travelled_m += step
        self.unanchored_m += step
        self.unmatched_m += step
        self.longest_unmatched_m = max(self.longest_unmatched_m, self.unmatched_m)
        self._last_odom = (state.stamp, odom)
        self._history.append((state.stamp, self.ekf.pose))

    def _reanchor(self, state: RobotState, odom: Pose2) -> None:
        """The controller was reset: its odometry starts again from zero, in a frame of its own. No motion
        is read across the reset, ``odom -> base_link`` carries on from where it was (so the map pose does
        not jump), and the pose is made as uncertain as the robot's unseen coasting (the host was away, the
        watchdog had to stop it) until the scans fix it again."""
        before = self.odom_pose
        self._odom_origin = compose(odom, inverse(before))
        self._last_odom = (state.stamp, odom)
        self._odom_track.clear()
        self._odom_track.append((state.stamp, *odom))
        self._odom_epoch = state.odometry_epoch
        self.odometry_resets += 1
        assert self.ekf is not None
        self.ekf.inflate(self.params.reanchor_xy_std_m, self.params.reanchor_yaw_std_rad)
        self.unanchored_m += self.params.reanchor_xy_std_m

    def on_scan(self, scan: Scan) -> MatchResult | None:
        """One scan: :meth:`match_scan`, then :meth:`maintain` (map it, refresh the matcher's field)."""
        result = self.match_scan(scan)
        self.maintain()
        return result

    def match_scan(self, scan: Scan) -> MatchResult | None:
        """Correct the pose by matching ``scan`` to the map; the scan is queued for :meth:`maintain` to map.

        A scanner sweeps for ``scan.scan_time`` and the scan arrives after it: the match is made at the
        fused pose of the sweep's middle, and its correction carried forward to now (the usual delayed-
        measurement approximation). A scan with beam times is first deskewed to that instant with the wheel
        odometry over the sweep. One without them is smeared by a turn: while the robot turns faster than
        ``max_match_turn_rad_s`` the pose is left to odometry and the gyro, and the scan is not mapped.
        """
        if self.ekf is None:
            return None
        if self._last_scan_t is not None and scan.stamp <= self._last_scan_t:
            self.scans_out_of_order += 1  # a clock step or a replayed packet: never fused, never mapped
            self.matches_skipped += 1
            return None
        if not bool(np.any(scan.valid)):
            self.scans_invalid += 1  # a blinded or failing scanner: nothing to match, nothing to map
            self.matches_skipped += 1
            return None
        result = None
        self._scans += 1
        t_mid = scan.stamp + 0.5 * scan.scan_time
        at = self.pose_at(t_mid)
        limit = self.params.max_match_turn_rad_s
        track = np.array(self._odom_track) if self._odom_track else np.zeros((0, 4))
        covered = len(track) >= 2 and track[0, 0] <= scan.stamp and track[-1, 0] >= scan.stamp + scan.scan_time
        raw, points = scan, scan.end_points
        if scan.beam_times.size and covered:  # the odometry spans the sweep: no extrapolation
            points = deskewed_points(scan, t_mid, track[:, 0], track[:, 1:], self.laser_mount)
            scan = scan_from_points(scan, points, t_mid)
            limit = self.params.max_deskewed_turn_rad_s
        turning = abs(self.ekf.state[4]) > limit
        if self._scans > self.params.warmup_scans and turning:
            self.matches_skipped += 1
        elif self._scans > self.params.warmup_scans:
            if self._field is None:
                self._rebuild_field(scan.stamp)
            assert self._field is not None
            # Only returns well inside what the map is drawn from: a return beyond the mapper's range lies
            # past the end of every wall mapped so far, and the field pulls it back to that end. Along a
            # corridor those pulls all point back the way the robot came (measured: 0.4 m slid over 17 m
            # with perfect odometry, matched to 12 m against a map drawn to 10 m).
            reach = min(scan.range_max, self.grid.params.max_range - self.params.match_range_margin_m)
            pts = scan_points(scan.angles, scan.ranges, scan.range_min, reach)
            result = match(self._field, pts, self.laser_mount, at, self.params.match)
            if result.accepted and self.params.weak_axis_ratio is not None:
                result = self._gate_weak_axis(result, at)
            self.last_match = result
            if result.accepted:
                self.matches_accepted += 1
                self._recent.append(math.hypot(result.pose[0] - at[0], result.pose[1] - at[1]))
                now = compose(result.pose, between(at, self.ekf.pose))
                self.ekf.update_pose(now, result.covariance)
                at = result.pose
                self.unmatched_m = 0.0
                if result.reason == "ok":  # the whole pose fixed, not only across a corridor
                    self.unanchored_m = 0.0
            else:
                self.matches_rejected += 1
                self._recent.append(None)
        self._last_scan_t = scan.stamp
        if self.params.update_map and not turning and self._moved_since_mapped(at):
            self._pending.append((scan, at))
            self._last_mapped = at
        self.last_sweep = Sweep(raw, scan, points, at)
        return result

    def _moved_since_mapped(self, at: Pose2) -> bool:
        """Whether a scan taken at ``at`` is far enough from the last one mapped to be mapped too."""
        last, p = self._last_mapped, self.params
        if last is None or self._scans <= p.warmup_scans or self.travelled_m < p.map_min_travel_m:
            return True  # before the robot first moves its pose is the start by definition: every scan helps
        turned = abs((at[2] - last[2] + math.pi) % (2 * math.pi) - math.pi)
        return math.hypot(at[0] - last[0], at[1] - last[1]) >= p.map_min_travel_m or turned >= p.map_min_turn_rad

    def _gate_weak_axis(self, result: MatchResult, at: Pose2) -> MatchResult:
        """``result`` (accepted, at the sweep's middle where the prediction was ``at``), or the same match
        with its correction along its least-constrained direction taken out and that direction reported
        as unknown, when that correction is improbable (:attr:`LocaliserParams.weak_axis_ratio`)."""
        p = self.params
        assert p.weak_axis_ratio is not None
        if result.weak_ratio >= p.weak_axis_ratio or result.reason != "ok":
            return result
        u = np.array(result.weak_axis)
        along = float(u @ np.array([result.pose[0] - at[0], result.pose[1] - at[1]]))
        variance = float(u @ (self.ekf.covariance[:2, :2] + result.covariance[:2, :2]) @ u)
        if along * along <= p.weak_axis_chi2 * variance:
            return result
        self.matches_gated += 1
        cov = result.covariance.copy()
        cov[:2, :2] += p.match.unconstrained_std_m ** 2 * np.outer(u, u)
        return replace(result, pose=(result.pose[0] - along * u[0], result.pose[1] - along * u[1], result.pose[2]),
                       covariance=cov, reason=GATED_REASON)

    def maintain(self) -> None:
        """The work no command waits for: fold the queued scans into the map and rebuild the matcher's
        distance field when it is ``field_refresh_s`` old or the robot nears its edge.

        The mission calls this after sending the cycle's command, in the slack before the next SIP, so
        the map the global layer sees next cycle is one scan old at most.
        """
        for scan, at in self._pending:
            self.grid.update(scan, at, self.laser_mount)
            if self.closer is not None:
                self.closer.observe(scan, at, self.travelled_m)
        self._pending.clear()
        correction = self.closer.step() if self.closer is not None else None
        if correction is not None:
            self._apply(correction)
        p = self.params
        if self._last_scan_t is None or self._scans < self.params.warmup_scans:
            return
        x, y, _ = self.pose
        far = math.hypot(x - self._field_centre[0], y - self._field_centre[1]) > p.field_half_size_m - p.field_margin_m
        if self._field is None or far or self._last_scan_t - self._field_built >= p.field_refresh_s:
            self._rebuild_field(self._last_scan_t)

    def pose_at(self, t: float) -> Pose2:
        """The fused pose at time ``t``, interpolated between recent SIPs (the newest if ``t`` is later)."""
        h = self._history
        if not h or t >= h[-1][0]:
            return self.pose
        if t <= h[0][0]:
            return h[0][1]
        for (t0, p0), (t1, p1) in zip(h, list(h)[1:]):
            if t0 <= t <= t1:
                f = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
                dyaw = (p1[2] - p0[2] + math.pi) % (2 * math.pi) - math.pi
                return (p0[0] + f * (p1[0] - p0[0]), p0[1] + f * (p1[1] - p0[1]),
                        (p0[2] + f * dyaw + math.pi) % (2 * math.pi) - math.pi)
        return self.pose

    # ------------------------------------------------------------------ outputs
    @property
    def pose(self) -> Pose2:
        """``map -> base_link``: the fused pose."""
        return self.ekf.pose if self.ekf is not None else (0.0, 0.0, 0.0)

    @property
    def odom_pose(self) -> Pose2:
        """``odom -> base_link``: raw wheel odometry, relative to where the robot started."""
        if self._last_odom is None or self._odom_origin is None:
            return (0.0, 0.0, 0.0)
        return compose(inverse(self._odom_origin), self._last_odom[1])

    @property
    def map_to_odom(self) -> Pose2:
        """``map -> odom``, so that map -> odom -> base_link equals the fused pose."""
        return compose(self.pose, inverse(self.odom_pose))

    def position_covariance(self) -> np.ndarray:
        """2 x 2 covariance of the position (m^2): the EKF's, plus the unmodelled drift since the last full
        fix (isotropic: which way a scale or heading error pushes depends on the path since)."""
        if self.ekf is None:
            return np.zeros((2, 2))
        drift = (self.params.drift_per_m * self.unanchored_m) ** 2
        return self.ekf.covariance[:2, :2] + drift * np.eye(2)

    def arrival_check(self, goal_xy: tuple[float, float]) -> ArrivalCheck:
        """May the mission say it is at ``goal_xy``? Only if three standard deviations of the position
        toward the goal fit in ``arrival_margin_m`` and the last ``agree_matches`` scans were all matched
        with corrections under ``agree_correction_m``.

        Toward the goal, because that is the error that turns an arrival into a false one; when the
        estimate sits on the goal itself, the worst direction is taken.
        """
        p = self.params
        cov = self.position_covariance()
        x, y, _ = self.pose
        d = np.array([goal_xy[0] - x, goal_xy[1] - y])
        n = float(np.hypot(*d))
        std = math.sqrt(float(d @ cov @ d) / n**2) if n > 1e-3 else math.sqrt(float(np.linalg.eigvalsh(cov)[-1]))
        if 3.0 * std > p.arrival_margin_m:
            return ArrivalCheck(False, std, f"pose std toward the goal {std:.2f} m (3 sigma over {p.arrival_margin_m:.2f} m)")
        recent = list(self._recent)
        if len(recent) < p.agree_matches or any(c is None for c in recent):
            return ArrivalCheck(False, std, f"the last {p.agree_matches} scans were not all matched")
        worst = max(c for c in recent if c is not None)
        if worst > p.agree_correction_m:
            return ArrivalCheck(False, std, f"the last matches disagree (a correction of {worst:.2f} m)")
        return ArrivalCheck(True, std, "confident")

    def health(self) -> LocalisationHealth:
        """The run's figures so far (see :class:`LocalisationHealth`)."""
        cov = self.ekf.covariance[:3, :3] if self.ekf is not None else np.zeros((3, 3))
        cov = cov.copy()
        cov[:2, :2] = self.position_covariance()
        std = tuple(float(math.sqrt(max(v, 0.0))) for v in np.diag(cov))
        return LocalisationHealth(self._scans + self.scans_invalid + self.scans_out_of_order, self.matches_accepted,
                                  self.matches_rejected, self.matches_gated, self.matches_skipped, self.scans_invalid,
                                  self.scans_out_of_order, self.closures_applied, self.closures_rejected,
                                  tuple(tuple(float(v) for v in row) for row in cov), std,  # type: ignore[arg-type]
                                  round(self.longest_unmatched_m, 3), self.longest_unmatched_m > self.params.lost_after_m,
                                  self.odometry_resets)

    def estimate(self) -> PoseEstimate | None:
        """The fused pose and twist in nav_msgs/Odometry form."""
        return self.ekf.estimate() if self.ekf is not None else None

    @property
    def closures_applied(self) -> int:
        return self.closer.applied if self.closer is not None else 0

    @property
    def closures_rejected(self) -> int:
        return self.closer.rejected if self.closer is not None else 0

    # ------------------------------------------------------------------ internals
    def _apply(self, correction: Correction) -> None:
        """Swap in a closure's map and move the pose with it, in one step: the matcher never sees the
        corrected pose against the old map, or the reverse."""
        assert self.ekf is not None
        self.grid.assign(correction.grid)
        self.ekf.transform(correction.delta)
        self._history = deque(((t, compose(correction.delta, pose)) for t, pose in self._history),
                              maxlen=self._history.maxlen)
        self._field = None  # rebuilt on the new map at the next match
        self._recent.clear()  # matches before the jump say nothing about the pose after it

    def _rebuild_field(self, t: float) -> None:
        g = self.grid
        x, y, _ = self.pose
        self._field = DistanceField.around(g.log_odds, g.resolution, g.origin, (x, y), self.params.field_half_size_m,
                                           occupied_above=g.occupied_log_odds)
        self._field_built, self._field_centre = t, (x, y)
