"""The sonar's figures: readings (and rays) the emulator casts per second, and what the sonar adds to the
supervisor's cost per cycle. Prints one JSON object.

Run: ``python benchmarks/sonar.py``. The supervisor figure replays the very inputs of a lockstep mission
(its SIPs with their sonar readings, scans, poses and the policy's actions) through two fresh supervisors,
sonar on and sonar off, alternating call by call so both meet the same machine load.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from explorer.mission import Mission, MissionConfig
from explorer.policy.onnx_policy import OnnxPolicy
from explorer.safety import SafetyParams, SafetySupervisor
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.lasers import lockstep_scanner
from p3dx_driver.emulator.site import Site
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.world_spec import default_goal, default_start, load_world
from p3dx_driver.odometry.frames import between
from p3dx_driver.transport.lockstep import LockstepLink

WORLD = "hospital_section"


def emulator_rate(site: Site, seconds: float = 2.0) -> tuple[float, float]:
    """(readings/s, rays/s) of the emulated ring's beam model, two transducers a firing as ARCOS fires."""
    rng = np.random.default_rng(0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        numbers = rng.integers(0, 16, 2)
        site.sonar_ranges(np.full(2, site.robot.now), numbers)
        n += 2
    per_s = n / (time.perf_counter() - t0)
    from p3dx_driver.emulator.site import SONAR_RAYS
    return per_s, per_s * SONAR_RAYS


def recorded_inputs(mission_s: float = 60.0) -> tuple[list[tuple], Site]:
    world = load_world(WORLD)
    start = default_start(world)
    goal = between(start, (*default_goal(world, start), 0.0))[:2]
    site = Site(world, EmulatorConfig(start_pose=start))
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    laser = lockstep_scanner("rplidar", site, clock)
    mission = Mission(robot, laser, OnnxPolicy(), MissionConfig(goal=goal, time_limit_s=mission_s))
    calls: list[tuple] = []
    original = mission.supervisor.filter

    def record(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append((args, kwargs))
        return original(*args, **kwargs)

    mission.supervisor.filter = record  # type: ignore[method-assign]
    with robot, laser:
        mission.run()
    return calls, site


def supervisor_cost(calls: list[tuple], mount) -> dict:  # type: ignore[no-untyped-def]
    on, off = SafetySupervisor(SafetyParams(), mount), SafetySupervisor(SafetyParams(sonar_max_age_s=0.0), mount)
    t_on, t_off = [], []
    for args, kwargs in calls:
        for sup, out in ((on, t_on), (off, t_off)):
            t0 = time.perf_counter()
            sup.filter(*args, **kwargs)
            out.append(time.perf_counter() - t0)
    a_on, a_off = np.array(t_on) * 1e3, np.array(t_off) * 1e3
    added = a_on - a_off
    return {"cycles": len(calls), "with_sonar_median_ms": round(float(np.median(a_on)), 4),
            "without_sonar_median_ms": round(float(np.median(a_off)), 4),
            "added_median_ms": round(float(np.median(added)), 4), "added_mean_ms": round(float(added.mean()), 4),
            "added_p99_ms": round(float(np.percentile(added, 99)), 4),
            "sonar_overrides": sum(e.rule == "sonar" for e in on.events)}


def main() -> None:
    calls, site = recorded_inputs()
    readings, rays = emulator_rate(site)
    mount = (site.robot.params.laser_x_m, site.robot.params.laser_y_m, site.robot.params.laser_th_rad)
    with_readings = sum(1 for args, _ in calls if args[2].sonar)
    print(json.dumps({"world": WORLD, "emulator_sonar_readings_per_s": round(readings),
                      "emulator_sonar_rays_per_s": round(rays),
                      "sips_with_sonar_readings": with_readings, "supervisor": supervisor_cost(calls, mount),
                      "nproc": os.cpu_count()}, indent=1))


if __name__ == "__main__":
    main()
