"""One mission in lockstep, bagged, and judged on the ground truth read back from its bag: the unit every
benchmark and campaign maps over.

:func:`run_task` is (world, task, strategy, policy, options) in, one plain record out, so the same run
gives the same record wherever it runs (a test, ``benchmarks/mission.py``, a worker process). The whole
stack is on the byte path: the emulated ARCOS robot and RPLIDAR over lockstep links, the driver, the
localiser, the global layer, the ONNX policy and the safety supervisor.

The run is written to a ROS 2 bag as it goes (:class:`explorer.bag.BagLogger`, the ``p3dx-explore
--emulator --bag`` topics that matter for judging and viewing: ``/ground_truth/odom``,
``/ground_truth/collisions``, ``/odometry/filtered``, ``/scan``, ``/cmd_vel``, ``/goal_pose``, the final
``/map``), and the record judges the run on the truth *in that bag*, never on what the mission claimed
nor on the emulator object: what a campaign reports is what anyone can check in the bag. *reached*
needs the true pose within :data:`REACHED_M` of the goal, a *false reached* is a claim the truth does
not back, and an *unreachable with a frontier left* is a give-up while the mission's own final map still
held a frontier the planner reaches. The fused pose is judged on the truth too, by evo
(:mod:`explorer.trajectory_error`): ``ape_rmse_m``, ``ape_rmse_pct`` (of the true distance) and
``rpe_rmse_m`` (per metre), None without two poses to compare. ``truth_path`` is the true trajectory in
the world (task) frame, thinned to points :data:`TRUTH_PATH_STEP_M` apart, for path overlays.

The bag goes to a temporary directory deleted after scoring, unless ``bag_dir`` keeps it.

Strategy :data:`ORACLE` is the upper bound on exploration: IDLE with the same planner, global layer and
policy, on a map that starts as the world's true map (:func:`oracle_prior`).
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from explorer.bag import BagLogger, GroundTruthFeed
from explorer.mapping.occupancy import MapperParams
from explorer.mission import CycleInfo, Mission, MissionConfig, MissionResult
from p3dx_driver.emulator.arcos_robot import REALISTIC_GYRO, REALISTIC_ODOMETRY_ERROR
from explorer.planning.frontier import nearest_frontier
from explorer.planning.path import build_costmap
from explorer.policy.onnx_policy import OnnxPolicy
from explorer.trajectory_error import trajectory_error
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig, TruthSample
from p3dx_driver.emulator.lasers import lockstep_scanner
from p3dx_driver.emulator.site import Site
from p3dx_driver.odometry.frames import Pose2, between, compose
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.map_file import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from p3dx_driver.sim.world import World
from p3dx_driver.transport.lockstep import LockstepLink

#: The truth must be this close to the goal for a run to count as reached (m).
REACHED_M = 0.75
#: ``truth_path`` keeps points at least this far apart (m), and always the last.
TRUTH_PATH_STEP_M = 0.2
#: The oracle baseline's strategy name: IDLE on the true map.
ORACLE = "oracle"
#: Bag times are the lockstep clock's seconds from this epoch (2024-01-01T00:00:00Z): epoch-like for
#: viewers, and known, so truth read back lines up with the mission's own stamps.
BAG_EPOCH_NS = 1_704_067_200 * 1_000_000_000


@dataclass(frozen=True)
class BagTruth:
    """The emulator's truth as read back from a run's bag, in the mission's map frame (the start pose).

    :ivar poses: (N, 4) rows ``t, x, y, yaw`` of ``/ground_truth/odom`` (t in clock seconds).
    :ivar collisions: (K, 3) rows ``t, x, y`` of ``/ground_truth/collisions``: where each contact began.
    """

    poses: np.ndarray
    collisions: np.ndarray


@dataclass
class Flight:
    """One mission flown in lockstep with its bag written: what judging it needs.

    :ivar site: the emulated robot in its world (its in-memory truth is not what the record judges on).
    :ivar start: the start pose in the world frame; the mission's map frame is this pose.
    :ivar goal: the goal in the map frame.
    :ivar wall_s: wall time of the mission loop, bagging included.
    """

    site: Site
    mission: Mission
    result: MissionResult
    start: Pose2
    goal: tuple[float, float]
    wall_s: float
    bag: Path


def _rounded(x: float, digits: int) -> float | None:
    """``x`` rounded, or None where evo had nothing to measure (NaN: no metre driven), so records stay JSON."""
    return round(x, digits) if math.isfinite(x) else None


# ----------------------------------------------------------------------------------------- the oracle
def oracle_prior(world_map: OccupancyMap, start: Pose2, resolution: float = MapperParams().resolution) -> OccupancyMap:
    """The world's true map in the mission's map frame (``start⁻¹ ⊕ world``), on the mapper's lattice.

    Each map cell is sampled at 3 x 3 points: occupied if any lands on an occupied world cell (so a wall
    rotated off the lattice stays closed), else free if any lands inside the world map, else unknown.
    Unknown world cells count as free, as they do to the emulator's collisions.
    """
    h, w = world_map.shape
    ox, oy, _ = world_map.origin
    corners = [(ox + cx * w * world_map.resolution, oy + cy * h * world_map.resolution, 0.0)
               for cx in (0, 1) for cy in (0, 1)]
    seen = np.array([between(start, c)[:2] for c in corners])
    lo = np.floor(seen.min(axis=0) / resolution).astype(int)
    hi = np.ceil(seen.max(axis=0) / resolution).astype(int)
    iy, ix = np.mgrid[lo[1]:hi[1], lo[0]:hi[0]]
    sub = (np.arange(3) - 1) / 3.0
    occupied = np.zeros(iy.shape, dtype=bool)
    inside = np.zeros(iy.shape, dtype=bool)
    c, s = math.cos(start[2]), math.sin(start[2])
    for dy in sub:
        for dx in sub:
            mx, my = (ix + 0.5 + dx) * resolution, (iy + 0.5 + dy) * resolution
            cells = world_map.world_to_cell(np.stack([start[0] + c * mx - s * my, start[1] + s * mx + c * my], -1))
            ok = world_map.in_bounds(cells)
            hit = np.zeros(ok.shape, dtype=bool)
            hit[ok] = world_map.occupied_mask[cells[ok][:, 0], cells[ok][:, 1]]
            occupied |= hit
            inside |= ok
    grid = np.where(occupied, OCCUPIED, np.where(inside, FREE, UNKNOWN)).astype(np.int8)
    return OccupancyMap(grid, resolution, (float(lo[0] * resolution), float(lo[1] * resolution), 0.0))


# ----------------------------------------------------------------------------------------- flying
class _Recorder:
    """The mission's cycles into its bag, the truth with them (:class:`GroundTruthFeed`)."""

    def __init__(self, logger: BagLogger, robot: ArcosEmulator, start: Pose2) -> None:
        self.logger, self.robot = logger, robot
        self.truth = GroundTruthFeed(logger, robot, start)
        self.mission: Mission | None = None

    def cycle(self, c: CycleInfo) -> None:
        assert self.mission is not None
        if c.new_scan and c.scan is not None:
            self.logger.scan(c.scan)
        est = self.mission.localiser.estimate()
        if est is not None:
            self.logger.fused_pose(est)
        self.logger.cmd_vel(c.stamp, c.command, c.policy_action)
        self.truth.poses()

    def finish(self, stamp: float) -> None:
        """The truth of the last cycles and where the robot came to rest (it moves on after the last SIP,
        while it stops and the link closes), where every contact began, and the final map."""
        assert self.mission is not None
        r = self.robot
        self.truth.poses()
        self.truth.resting_pose(TruthSample(r.now, *r.true_pose, *r.velocity, r.stalled))
        self.truth.collisions()
        self.logger.map(stamp, self.mission.grid)


def fly(world: World, task: dict, strategy: str, policy: OnnxPolicy, bag: Path, *, realistic: bool = False,
        time_limit_s: float = 600.0) -> Flight:
    """One task through the whole stack, logged to a new bag at ``bag``; ``realistic`` turns on a real
    robot's imperfections: scanner noise (0.01 m) and dropouts (1 %), wheel radii off by -0.5 % / +1 %
    with 1 % slip, and a gyro with 0.5 deg/s bias and 0.3 deg/s noise. :data:`ORACLE` flies IDLE on the
    true map."""
    start = (task["start"][0], task["start"][1], task["start_yaw"])
    goal = between(start, (task["goal"][0], task["goal"][1], 0.0))[:2]
    config = EmulatorConfig(start_pose=start)
    if realistic:
        config = EmulatorConfig(start_pose=start, odometry_error=REALISTIC_ODOMETRY_ERROR, gyro=REALISTIC_GYRO,
                                seed=task["id"])
    site = Site(world, config)
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    laser = lockstep_scanner("rplidar", site, clock, 0.01 if realistic else 0.0, 0.01 if realistic else 0.0, task["id"])
    prior = oracle_prior(world.static_map, start) if strategy == ORACLE else None
    logger = BagLogger(bag, epoch_offset_ns=BAG_EPOCH_NS, flush_period_s=0.0, fsync=False).open()
    recorder = _Recorder(logger, site.robot, start)
    mission = recorder.mission = Mission(robot, laser, policy,
                                         MissionConfig(goal=goal, strategy="idle" if prior is not None else strategy,
                                                       time_limit_s=time_limit_s),
                                         on_cycle=recorder.cycle, prior=prior)
    try:
        logger.static_tf(clock.now(), mission.mount)
        logger.goal(clock.now(), goal)
        t0 = time.perf_counter()
        result = mission.run()
        wall = time.perf_counter() - t0
        robot.close()
        laser.close()
        recorder.finish(clock.now())
    finally:
        logger.close()
    return Flight(site, mission, result, start, goal, wall, bag)


# ----------------------------------------------------------------------------------------- judging
def read_truth(bag: Path, epoch_offset_ns: int = BAG_EPOCH_NS) -> BagTruth:
    """``/ground_truth/odom`` and ``/ground_truth/collisions`` of a bag, times in clock seconds
    (bag time less ``epoch_offset_ns``)."""
    from rosbags.highlevel import AnyReader

    poses, hits = [], []
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic in ("/ground_truth/odom", "/ground_truth/collisions")]
        for conn, t_ns, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, conn.msgtype)
            t = (t_ns - epoch_offset_ns) / 1e9
            if conn.topic == "/ground_truth/odom":
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                poses.append((t, p.x, p.y, 2.0 * math.atan2(q.z, q.w)))
            else:
                hits.append((t, msg.point.x, msg.point.y))
    return BagTruth(np.array(poses, dtype=float).reshape(-1, 4), np.array(hits, dtype=float).reshape(-1, 3))


def truth_path(poses: np.ndarray, start: Pose2, step_m: float = TRUTH_PATH_STEP_M) -> list[list[float]]:
    """The true trajectory (map-frame rows ``t, x, y, yaw``) in the world frame as [x, y] to 2 decimals,
    each point at least ``step_m`` from the one kept before it, and always the last."""
    if not len(poses):
        return []
    world = [compose(start, (float(x), float(y), 0.0))[:2] for x, y in poses[:, 1:3]]
    kept = [world[0]]
    for p in world[1:]:
        if math.hypot(p[0] - kept[-1][0], p[1] - kept[-1][1]) >= step_m:
            kept.append(p)
    if kept[-1] != world[-1]:
        kept.append(world[-1])
    return [[round(x, 2), round(y, 2)] for x, y in kept]


def _frontier_left(flight: Flight) -> bool | None:
    """Did the mission's own final map still hold a frontier the planner reaches? (Only asked of a
    run that gave up as unreachable.)"""
    result, mission = flight.result, flight.mission
    if result.outcome != "unreachable":
        return None
    pose = result.trajectory[-1][1:3] if result.trajectory else (0.0, 0.0)
    costmap = build_costmap(mission.grid, mission.step_params.planner)
    return nearest_frontier(costmap, np.array(pose), None, mission.step_params.frontier,
                            mission.step_params.planner) is not None


def _cycle_figures(result: MissionResult) -> dict:
    """Median and p99 of the control path and of the whole cycle (ms)."""
    out: dict = {}
    for name, seconds in (("cycle", result.cycle_compute_s), ("cycle_total", result.cycle_total_s)):
        ms = np.array(seconds) * 1e3
        out[f"{name}_median_ms"] = round(float(np.median(ms)), 3) if ms.size else None
        out[f"{name}_p99_ms"] = round(float(np.percentile(ms, 99)), 3) if ms.size else None
    return out


def judge(flight: Flight, task: dict, truth: BagTruth) -> dict:
    """The run's record, every truth figure from ``truth`` (read back from the bag)."""
    result, xy = flight.result, truth.poses[:, 1:3]
    true_length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0
    end = xy[-1] if len(xy) else np.zeros(2)
    miss_m = float(np.hypot(end[0] - flight.goal[0], end[1] - flight.goal[1]))
    reached = result.success and miss_m <= REACHED_M
    spl = task["optimal_m"] / max(true_length, task["optimal_m"]) if reached else 0.0
    pose_error = trajectory_error(np.array(result.trajectory, dtype=float).reshape(-1, 4), truth.poses)
    return {"task": task["id"], "outcome": result.outcome, "reason": result.reason, "reached": reached,
            "false_reached": bool(result.success and not reached), "truth_to_goal_m": round(miss_m, 3),
            "unreachable_with_frontier_left": _frontier_left(flight), "spl": round(spl, 3),
            "path_m": round(true_length, 2), "optimal_m": task["optimal_m"], "collisions": len(truth.collisions),
            "robot_time_s": round(result.duration_s, 1), "wall_s": round(flight.wall_s, 1),
            **_cycle_figures(result), "first_motion_s": result.first_motion_s,
            "ape_rmse_m": None if pose_error is None else round(pose_error.ape_rmse_m, 3),
            "ape_rmse_pct": None if pose_error is None else _rounded(pose_error.ape_rmse_pct, 2),
            "rpe_rmse_m": None if pose_error is None else _rounded(pose_error.rpe_rmse_m, 3),
            "truth_path": truth_path(truth.poses, flight.start)}


def run_task(world: World, task: dict, strategy: str, policy: OnnxPolicy, *, realistic: bool = False,
             time_limit_s: float = 600.0, bag_dir: Path | None = None, run_name: str | None = None) -> dict:
    """One task flown (:func:`fly`) and judged on its bag's truth (:func:`judge`).

    :param bag_dir: keep the bag there, as ``bag_dir/run_name`` (a leftover of that name, from a run
        interrupted before its record was written, is replaced); None bags into a temporary directory
        deleted after scoring. The record's ``bag`` is the kept bag's path, or None.
    :param run_name: the kept bag's name; by default ``task<id>-<strategy>``.
    """
    name = run_name or f"task{task['id']}-{strategy}"
    scratch = None if bag_dir is not None else Path(tempfile.mkdtemp(prefix="p3dx-run-"))
    bag = (bag_dir if bag_dir is not None else scratch) / name  # type: ignore[operator]
    try:
        if bag_dir is not None:
            bag_dir.mkdir(parents=True, exist_ok=True)
            shutil.rmtree(bag, ignore_errors=True)
        flight = fly(world, task, strategy, policy, bag, realistic=realistic, time_limit_s=time_limit_s)
        record = judge(flight, task, read_truth(bag))
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    record["bag"] = None if bag_dir is None else str(bag)
    record["result"] = flight.result
    return record
