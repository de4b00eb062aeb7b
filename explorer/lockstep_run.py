"""One mission in lockstep, judged on the emulator's ground truth: the unit every benchmark and campaign
maps over.

:func:`run_task` is (world, task, strategy, policy, options) in, one plain record out, so the same run
gives the same record wherever it runs (a test, ``benchmarks/mission.py``, a worker process). The whole
stack is on the byte path: the emulated ARCOS robot and RPLIDAR over lockstep links, the driver, the
localiser, the global layer, the ONNX policy and the safety supervisor. The record judges the run on the
truth, never on what the mission claimed: *reached* needs the true pose within :data:`REACHED_M` of the
goal, a *false reached* is a claim the truth does not back, and an *unreachable with a frontier left*
is a give-up while the mission's own final map still held a frontier the planner reaches. The fused
pose is judged on the truth too, by evo (:mod:`explorer.trajectory_error`): ``ape_rmse_m``,
``ape_rmse_pct`` (of the true distance) and ``rpe_rmse_m`` (per metre), None without two poses to compare.
"""

from __future__ import annotations

import math
import time

import numpy as np

from explorer.mission import Mission, MissionConfig
from explorer.odometry_trial import REALISTIC_GYRO, REALISTIC_ODOMETRY_ERROR
from explorer.planning.frontier import nearest_frontier
from explorer.planning.path import build_costmap
from explorer.policy.onnx_policy import OnnxPolicy
from explorer.report import truth_in_map
from explorer.trajectory_error import trajectory_error
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.cli import lockstep_scanner
from p3dx_driver.emulator.site import Site
from p3dx_driver.odometry.frames import between
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.world import World
from p3dx_driver.transport.lockstep import LockstepLink

#: The truth must be this close to the goal for a run to count as reached (m).
REACHED_M = 0.75


def _rounded(x: float, digits: int) -> float | None:
    """``x`` rounded, or None where evo had nothing to measure (NaN: no metre driven), so records stay JSON."""
    return round(x, digits) if math.isfinite(x) else None


def run_task(world: World, task: dict, strategy: str, policy: OnnxPolicy, *, realistic: bool = False,
             time_limit_s: float = 600.0) -> dict:
    """One task through the whole stack; ``realistic`` turns on a real robot's imperfections: scanner
    noise (0.01 m) and dropouts (1 %), wheel radii off by -0.5 % / +1 % with 1 % slip, and a gyro with
    0.5 deg/s bias and 0.3 deg/s noise."""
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
    mission = Mission(robot, laser, policy, MissionConfig(goal=goal, strategy=strategy, time_limit_s=time_limit_s))
    t0 = time.perf_counter()
    result = mission.run()
    wall = time.perf_counter() - t0
    robot.close()
    laser.close()
    truth = [(s.x, s.y) for s in site.robot.ground_truth]
    true_length = float(np.sum(np.hypot(*np.diff(np.array(truth), axis=0).T))) if len(truth) > 1 else 0.0
    end = site.robot.true_pose
    miss_m = float(np.hypot(end[0] - task["goal"][0], end[1] - task["goal"][1]))
    reached = result.success and miss_m <= REACHED_M
    spl = task["optimal_m"] / max(true_length, task["optimal_m"]) if reached else 0.0
    frontier_left = None
    if result.outcome == "unreachable":
        pose = result.trajectory[-1][1:3] if result.trajectory else (0.0, 0.0)
        costmap = build_costmap(mission.grid, mission.step_params.planner)
        frontier_left = nearest_frontier(costmap, np.array(pose), None, mission.step_params.frontier,
                                         mission.step_params.planner) is not None
    # the mission's map frame is the robot's start pose, so the truth goes into it from the task's start
    pose_error = trajectory_error(np.array(result.trajectory, dtype=float).reshape(-1, 4),
                                  truth_in_map(site.robot.ground_truth, start))
    c = np.array(result.cycle_compute_s) * 1e3
    total = np.array(result.cycle_total_s) * 1e3
    record = {"task": task["id"], "outcome": result.outcome, "reason": result.reason, "reached": reached,
            "false_reached": bool(result.success and not reached), "truth_to_goal_m": round(miss_m, 3),
            "unreachable_with_frontier_left": frontier_left, "spl": round(spl, 3),
            "path_m": round(true_length, 2), "optimal_m": task["optimal_m"], "collisions": site.robot.collisions,
            "robot_time_s": round(result.duration_s, 1), "wall_s": round(wall, 1),
            "cycle_median_ms": round(float(np.median(c)), 3) if c.size else None,
            "cycle_p99_ms": round(float(np.percentile(c, 99)), 3) if c.size else None,
            "cycle_total_median_ms": round(float(np.median(total)), 3) if total.size else None,
            "cycle_total_p99_ms": round(float(np.percentile(total, 99)), 3) if total.size else None,
            "first_motion_s": result.first_motion_s,
            "ape_rmse_m": None if pose_error is None else round(pose_error.ape_rmse_m, 3),
            "ape_rmse_pct": None if pose_error is None else _rounded(pose_error.ape_rmse_pct, 2),
            "rpe_rmse_m": None if pose_error is None else _rounded(pose_error.rpe_rmse_m, 3)}
    record["result"] = result
    return record
