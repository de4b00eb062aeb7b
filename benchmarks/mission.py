"""Mission figures: the whole stack in lockstep on the dev worlds' tasks, IDLE against nearest frontier.

For each task: success, path length, SPL (success weighted by optimal / actual path length), collisions
(emulator ground truth), our cycle compute (emulated devices excluded) both on the control path (SIP in
to command out: ``cycle_*``) and for the whole cycle with the mapping and planning run after the command
(``cycle_total_*``), the lockstep real-time factor and the time to the first motion command. Prints one
JSON object; keys carry their units.

Run: ``python benchmarks/mission.py [--worlds simple_rooms,cave] [--tasks 2] [--strategies idle,nf] [--realistic]``
(the full set, 4 worlds x 6 tasks x 2 strategies, takes about half an hour on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from explorer.mission import Mission, MissionConfig
from explorer.odometry_trial import REALISTIC_GYRO, REALISTIC_ODOMETRY_ERROR
from explorer.policy.onnx_policy import OnnxPolicy
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.cli import lockstep_scanner
from p3dx_driver.emulator.site import Site
from p3dx_driver.odometry.frames import between
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.world import World
from p3dx_driver.sim.world_spec import load_world
from p3dx_driver.transport.lockstep import LockstepLink

WORLDS = Path(__file__).resolve().parents[1].parent / "shared" / "worlds"


def run_task(world: World, task: dict, strategy: str, policy: OnnxPolicy, *, realistic: bool = False) -> dict:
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
    mission = Mission(robot, laser, policy, MissionConfig(goal=goal, strategy=strategy, time_limit_s=600.0))
    t0 = time.perf_counter()
    result = mission.run()
    wall = time.perf_counter() - t0
    robot.close()
    laser.close()
    truth = [(s.x, s.y) for s in site.robot.ground_truth]
    true_length = float(np.sum(np.hypot(*np.diff(np.array(truth), axis=0).T))) if len(truth) > 1 else 0.0
    end = site.robot.true_pose
    reached = result.success and float(np.hypot(end[0] - task["goal"][0], end[1] - task["goal"][1])) <= 0.75
    spl = task["optimal_m"] / max(true_length, task["optimal_m"]) if reached else 0.0
    c = np.array(result.cycle_compute_s) * 1e3
    total = np.array(result.cycle_total_s) * 1e3
    return {"task": task["id"], "outcome": result.outcome, "reached": reached, "spl": round(spl, 3),
            "path_m": round(true_length, 2), "optimal_m": task["optimal_m"], "collisions": site.robot.collisions,
            "robot_time_s": round(result.duration_s, 1), "wall_s": round(wall, 1),
            "cycle_median_ms": round(float(np.median(c)), 3) if c.size else None,
            "cycle_p99_ms": round(float(np.percentile(c, 99)), 3) if c.size else None,
            "cycle_total_median_ms": round(float(np.median(total)), 3) if total.size else None,
            "cycle_total_p99_ms": round(float(np.percentile(total, 99)), 3) if total.size else None,
            "first_motion_s": result.first_motion_s}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", default="simple_rooms,cave,autolab,hospital_section")
    ap.add_argument("--tasks", type=int, default=6)
    ap.add_argument("--strategies", default="idle,nf")
    ap.add_argument("--realistic", action="store_true",
                    help="scanner noise and dropouts, wheel odometry error and slip, a biased gyro")
    args = ap.parse_args()
    policy = OnnxPolicy()
    runs: dict[str, list[dict]] = {}
    for name in args.worlds.split(","):
        world = load_world(str(WORLDS / f"{name}.yaml"))
        tasks = json.loads((WORLDS / f"{name}.tasks.json").read_text())["tasks"][: args.tasks]
        for strategy in args.strategies.split(","):
            for task in tasks:
                runs.setdefault(strategy, []).append({"world": name, **run_task(world, task, strategy, policy, realistic=args.realistic)})
    out: dict[str, object] = {"runs": runs, "realistic": args.realistic}
    for strategy, rs in runs.items():
        cycles = [r["cycle_p99_ms"] for r in rs if r["cycle_p99_ms"] is not None]
        out[strategy] = {
            "success_rate": round(float(np.mean([r["reached"] for r in rs])), 3),
            "spl_mean": round(float(np.mean([r["spl"] for r in rs])), 3),
            "collisions_total": int(sum(r["collisions"] for r in rs)),
            "cycle_median_ms_median": round(float(np.median([r["cycle_median_ms"] for r in rs if r["cycle_median_ms"]])), 3),
            "cycle_p99_ms_worst": round(float(max(cycles)), 3) if cycles else None,
            "cycle_total_median_ms_median": round(float(np.median([r["cycle_total_median_ms"] for r in rs
                                                                   if r["cycle_total_median_ms"]])), 3),
            "cycle_total_p99_ms_worst": round(float(max(r["cycle_total_p99_ms"] or 0.0 for r in rs)), 3),
            "realtime_factor_median": round(float(np.median([r["robot_time_s"] / r["wall_s"] for r in rs if r["wall_s"] > 0])), 1),
            "first_motion_s_max": max((r["first_motion_s"] or 0.0) for r in rs),
        }
    out["machine"] = f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}"
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
