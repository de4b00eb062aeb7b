"""Localisation figures: ATE over emulator runs with realistic odometry error, EKF update and scan-match cost.

Prints one JSON object; keys carry their units. Run: ``python benchmarks/odometry.py`` (about 3 minutes).
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import time

import numpy as np
from scipy import ndimage

from explorer.mapping.occupancy import OccupancyGrid
from explorer.odometry_trial import REALISTIC_ODOMETRY_ERROR, run_trial
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.site import Site
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.odometry.ekf import PoseEkf
from p3dx_driver.odometry.scan_match import DistanceField, match, scan_points
from p3dx_driver.sim.world import World, generate_world

RUNS = ((11, 60.0), (12, 80.0), (13, 100.0))  # (world seed, distance m)


def start_in(world: World) -> tuple[float, float, float]:
    """A start in the largest free region, so the route can cover the whole world."""
    m = world.static_map
    labels, n = ndimage.label(world.traversable(0.5))
    biggest = 1 + int(np.argmax(np.bincount(labels.ravel())[1:]))
    cells = np.argwhere(labels == biggest)
    iy, ix = cells[len(cells) // 2]
    return m.origin[0] + (ix + 0.5) * m.resolution, m.origin[1] + (iy + 0.5) * m.resolution, 0.0


def ekf_update_us(n: int = 5000) -> tuple[float, float]:
    """(odometry prediction, scan-match pose update) in µs: what the localiser runs per SIP and per scan."""
    f = PoseEkf()
    t0 = time.perf_counter()
    for _ in range(n):
        f.predict_odometry((0.03, 0.0, 0.01), 0.1, 0.1)
    t1 = time.perf_counter()
    cov = np.diag([1e-4, 1e-4, 1e-5])
    for _ in range(n):
        f.update_pose(f.pose, cov)
    t2 = time.perf_counter()
    return (t1 - t0) / n * 1e6, (t2 - t1) / n * 1e6


def scan_match_ms(world: World, n: int = 30) -> tuple[float, float]:
    """(match only, distance-field build) in ms for 720-beam scans against a map built from scans."""
    start = start_in(world)
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    ranges = Site(world, EmulatorConfig(start_pose=start)).laser_ranges(0.0, angles, 10.0)
    grid = OccupancyGrid()
    for _ in range(3):
        grid.update(Scan(0.0, angles, ranges, 0.1, 10.0), start, (0.021, 0.0, 0.0))
    pts = scan_points(angles, ranges, 0.1, 10.0)
    guess = (start[0] + 0.1, start[1] - 0.1, start[2] + 0.03)
    build, run = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        field = DistanceField.around(grid.occupied_mask(), grid.resolution, grid.origin, guess[:2], 11.0)
        t1 = time.perf_counter()
        match(field, pts, (0.021, 0.0, 0.0), guess)
        t2 = time.perf_counter()
        build.append(t1 - t0)
        run.append(t2 - t1)
    return statistics.median(run) * 1e3, statistics.median(build) * 1e3


def main() -> None:
    trials = []
    for seed, distance in RUNS:
        world = generate_world(seed, size_m=(16.0, 12.0))
        r = run_trial(world, start_in(world), distance, seed=seed)
        trials.append({"world_seed": seed, "distance_m": round(r.distance_m, 1),
                       "fused_ate_pct_of_distance": round(r.fused_ate_pct, 3), "raw_ate_pct_of_distance": round(r.raw_ate_pct, 3),
                       "fused_final_error_m": round(r.fused_final_error_m, 3), "raw_final_error_m": round(r.raw_final_error_m, 3),
                       "matches_rejected": r.matches_rejected})
    ekf_us = ekf_update_us()
    match_ms, field_ms = scan_match_ms(generate_world(11, size_m=(16.0, 12.0)))
    err = REALISTIC_ODOMETRY_ERROR
    print(json.dumps({
        "odometry_error": {"left_scale": err.left_scale, "right_scale": err.right_scale, "slip_std_per_0_1s": err.slip_std},
        "runs": trials,
        "fused_ate_pct_of_distance_max": max(t["fused_ate_pct_of_distance"] for t in trials),
        "raw_ate_pct_of_distance_max": max(t["raw_ate_pct_of_distance"] for t in trials),
        "ekf_odometry_prediction_us": round(ekf_us[0], 1),
        "ekf_scan_match_update_us": round(ekf_us[1], 1),
        "scan_match_720_beams_ms": round(match_ms, 3),
        "distance_field_build_ms_per_refresh": round(field_ms, 3),
        "machine": f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}",
    }, indent=1))


if __name__ == "__main__":
    main()
