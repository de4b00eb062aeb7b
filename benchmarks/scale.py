"""Does a control cycle cost more late in a long mission in a large building than early on?

A 100 m x 100 m procedural office building (no people), a goal in its far corner and a mission of up to
``--distance`` m (default 500) with the whole stack in lockstep. The cycle figures (SIP to command, and
the whole cycle with the deferred work after the command, and the deferred work alone) are cut into
segments of 50 m of driving, with the count of cycles whose work ran past the next SIP, and the lockstep
speed is the robot's time over the wall time (emulator included). Prints one JSON object.

Run: ``python benchmarks/scale.py [--distance 500] [--seed 3]`` (several minutes on two cores).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from explorer.mission import CycleInfo, Mission, MissionConfig
from explorer.policy.onnx_policy import OnnxPolicy
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.lasers import lockstep_scanner
from p3dx_driver.emulator.site import Site
from p3dx_driver.odometry.frames import between
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.buildings import BuildingParams, generate_building
from p3dx_driver.transport.lockstep import LockstepLink

SEGMENT_M = 50.0


def _free_corners(world) -> tuple[tuple[float, float], tuple[float, float]]:  # type: ignore[no-untyped-def]
    """A start near one corner and a goal near the opposite one, both where the robot fits."""
    free = world.traversable(0.45)
    m = world.static_map
    cells = np.argwhere(free)
    xy = np.stack([m.origin[0] + (cells[:, 1] + 0.5) * m.resolution, m.origin[1] + (cells[:, 0] + 0.5) * m.resolution], 1)
    s = xy[np.argmin(xy.sum(axis=1))]
    g = xy[np.argmax(xy.sum(axis=1))]
    return (float(s[0]), float(s[1])), (float(g[0]), float(g[1]))


#: The robot's SIP period (s): deferred work that runs past it delays the next cycle.
SIP_PERIOD_S = 0.1


def _stats(ms: list[float]) -> dict:
    a = np.array(ms)
    return {"cycles": int(a.size), "median_ms": round(float(np.median(a)), 3), "p99_ms": round(float(np.percentile(a, 99)), 3),
            "max_ms": round(float(a.max()), 3)} if a.size else {"cycles": 0}


def _segment(to_m: float, control: list[float], whole: list[float]) -> dict:
    """One stretch's figures: the control path, the deferred work after the command (whole minus control)
    and the cycles whose whole work ran past the next SIP."""
    deferred = [w - c for c, w in zip(control, whole)]
    return {"to_m": round(to_m), "control_path": _stats(control), "deferred": _stats(deferred),
            "whole_cycle": _stats(whole), "past_next_sip": int(sum(w > SIP_PERIOD_S * 1e3 for w in whole))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--distance", type=float, default=500.0, help="stop after this much driving (m)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--size", type=float, default=100.0, help="building interior edge (m)")
    args = ap.parse_args()
    t_build = time.perf_counter()
    world = generate_building(args.seed, BuildingParams(size_m=(args.size, args.size), plan="office", people=0)).world
    start, goal_world = _free_corners(world)
    start_pose = (start[0], start[1], 0.0)
    build_s = time.perf_counter() - t_build
    site = Site(world, EmulatorConfig(start_pose=start_pose))
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    laser = lockstep_scanner("rplidar", site, clock)
    goal = between(start_pose, (*goal_world, 0.0))[:2]
    segments: list[dict] = []
    control: list[float] = []
    whole: list[float] = []
    state = {"next": SEGMENT_M}

    def on_cycle(c: CycleInfo) -> None:
        control.append(c.compute_s * 1e3)
        whole.append(c.total_s * 1e3)
        if c.distance_m >= state["next"]:
            segments.append(_segment(state["next"], control, whole))
            control.clear()
            whole.clear()
            state["next"] += SEGMENT_M
        if c.distance_m >= args.distance:
            mission.request_stop()

    mission = Mission(robot, laser, OnnxPolicy(), MissionConfig(goal=goal, time_limit_s=4.0 * args.distance),
                      on_cycle=on_cycle)
    t0 = time.perf_counter()
    result = mission.run()
    wall = time.perf_counter() - t0
    robot.close()
    laser.close()
    if control:
        segments.append(_segment(result.distance_m, control, whole))
    print(json.dumps({
        "building_m": [args.size, args.size], "seed": args.seed, "build_s": round(build_s, 1),
        "outcome": result.outcome, "reason": result.reason, "distance_m": round(result.distance_m, 1),
        "robot_time_s": round(result.duration_s, 1), "wall_s": round(wall, 1),
        "lockstep_speed_x": round(result.duration_s / wall, 1) if wall > 0 else None,
        "map_cells": int(np.prod(mission.grid.shape)), "segments": segments,
        "control_path_all": _stats([t * 1e3 for t in result.cycle_compute_s]),
        "whole_cycle_all": _stats([t * 1e3 for t in result.cycle_total_s]),
        "deferred_all": _stats([(w - c) * 1e3 for c, w in zip(result.cycle_compute_s, result.cycle_total_s)]),
        "past_next_sip": int(sum(w > SIP_PERIOD_S for w in result.cycle_total_s)),
        "machine": f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}",
    }, indent=1))


if __name__ == "__main__":
    main()
