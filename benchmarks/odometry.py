"""Localisation figures: trajectory error over emulator runs, EKF update and scan-match cost.

The emulator is a realistic robot by default: scanner noise 0.015 m with 1 % dropouts, wheel radii off
by -0.5 % / +1 % with 1 % slip, and a gyro with 0.5 deg/s bias (``--ideal``: none of these). The error
of the fused and of the raw wheel-odometry pose against the emulator's truth is evo's APE and RPE
(:mod:`explorer.trajectory_error`), the computation the run report uses.

A long run goes twice round a 152 m ring corridor (304 m), with loop closure and without: the APE
where the loop began, on the second pass, is what a closure fixes.

Prints one JSON object; keys carry their units. Run: ``python benchmarks/odometry.py [--ideal]
[--no-loop]`` (about a minute without the loop, 10 with it, on two cores).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from explorer.localisation import LocaliserParams
from explorer.mapping.occupancy import OccupancyGrid
from explorer.trajectory_error import TrajectoryError, trajectory_error
from p3dx_driver.emulator.arcos_robot import REALISTIC_GYRO, REALISTIC_ODOMETRY_ERROR, EmulatorConfig, OdometryError
from p3dx_driver.emulator.site import Site
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.odometry.ekf import PoseEkf
from p3dx_driver.odometry.scan_match import DistanceField, match, scan_points
from p3dx_driver.sim.buildings import corridor_loop
from p3dx_driver.sim.world import World, generate_world

from odometry_trial import TrialResult, run_trial  # beside this script

RUNS = ((11, 60.0), (12, 80.0), (13, 100.0))  # (world seed, distance m)
#: A real scanner's range noise (m, 1 sigma) and fraction of beams that return nothing.
REALISTIC_RANGE_NOISE_M = 0.015
REALISTIC_DROPOUT = 0.01


#: (key suffix, :class:`TrajectoryError` field, decimals) of each figure a run reports.
FIGURES = (("ape_rmse_m", "ape_rmse_m", 3), ("ape_rmse_pct_of_distance", "ape_rmse_pct", 3),
           ("ape_final_m", "ape_final_m", 3), ("rpe_rmse_m_per_1m", "rpe_rmse_m", 4))


def error_figures(prefix: str, err: TrajectoryError | None) -> dict[str, float | None]:
    """:data:`FIGURES` keyed ``{prefix}_...``; None where evo had nothing to measure."""
    out: dict[str, float | None] = {}
    for key, name, digits in FIGURES:
        x = math.nan if err is None else getattr(err, name)
        out[f"{prefix}_{key}"] = round(x, digits) if math.isfinite(x) else None
    return out


def _judged(r: TrialResult) -> dict:
    """evo's figures for the fused and the raw pose of one trial (both against the truth, start frame)."""
    fused = trajectory_error(r.fused, r.truth)
    c = r.localiser.closer
    return {"distance_m": round(r.distance_m, 1),
            "evo_distance_m": None if fused is None else round(fused.distance_m, 1),
            **error_figures("fused", fused), **error_figures("raw", trajectory_error(r.raw, r.truth)),
            "matches_rejected": r.matches_rejected, "closures_applied": r.localiser.closures_applied,
            "closures_rejected": r.localiser.closures_rejected,
            "closure_attempt_ms_max": round(1e3 * max(c.attempt_s), 1) if c is not None and c.attempt_s else None,
            "closure_attempt_ms_median": round(1e3 * statistics.median(c.attempt_s), 1) if c is not None and c.attempt_s else None,
            "render_step_ms_max": round(1e3 * max(c.render_step_s), 1) if c is not None and c.render_step_s else None}


def _errors(ideal: bool) -> dict:
    return {"odometry_error": OdometryError() if ideal else REALISTIC_ODOMETRY_ERROR,
            "gyro": None if ideal else REALISTIC_GYRO, "range_noise_m": 0.0 if ideal else REALISTIC_RANGE_NOISE_M,
            "dropout": 0.0 if ideal else REALISTIC_DROPOUT}


def trial(seed: int, distance_m: float, ideal: bool) -> dict:
    """One route through world ``seed``, judged by evo against the truth in the map frame (the start)."""
    world = generate_world(seed, size_m=(16.0, 12.0))
    return {"world_seed": seed, **_judged(run_trial(world, start_in(world), distance_m, seed=seed, **_errors(ideal)))}


#: The long run: a 46 m x 34 m ring corridor, one lap 152 m, driven twice (304 m).
LOOP = (46.0, 34.0, 2)


def loop_trial(ideal: bool, closure: bool) -> dict:
    """Twice round :data:`LOOP`, with and without loop closure; the APE where the loop began, on the
    second pass, as well as over the run."""
    length, width, laps = LOOP
    world, route = corridor_loop(length, width, seed=5)
    lap_m = 2 * (length + width) - 8.0
    r = run_trial(world, (*route[0], 0.0), laps * lap_m + 5.0, seed=5, route=[route[0]] + route[1:] * laps,
                  localiser_params=LocaliserParams() if closure else LocaliserParams(closure=None), **_errors(ideal))
    error = np.hypot(*(r.fused[:, 1:3] - r.truth[:, 1:3]).T)
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(r.truth[:, 1:3], axis=0).T))])
    again = (np.hypot(*r.truth[:, 1:3].T) < 0.5) & (travelled > 0.8 * lap_m)
    return {"loop_m": f"{length:.0f} x {width:.0f}", "laps": laps, "closure": closure, **_judged(r),
            "ape_at_loop_start_second_pass_m": round(float(error[again].max()), 3) if again.any() else None,
            "ape_final_m_sip": round(float(error[-1]), 3)}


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


def _max(trials: Sequence[dict], key: str) -> float | None:
    values = [t[key] for t in trials if t[key] is not None]
    return max(values) if values else None


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ideal", action="store_true",
                        help="an ideal emulator: no scanner noise or dropouts, exact wheels, no gyro")
    parser.add_argument("--no-loop", action="store_true", help="leave out the 304 m loop (about 10 minutes)")
    args = parser.parse_args(argv)
    ideal = args.ideal
    trials = [trial(seed, distance, ideal) for seed, distance in RUNS]
    loops = [] if args.no_loop else [loop_trial(ideal, closure) for closure in (True, False)]
    ekf_us = ekf_update_us()
    match_ms, field_ms = scan_match_ms(generate_world(11, size_m=(16.0, 12.0)))
    err = OdometryError() if ideal else REALISTIC_ODOMETRY_ERROR
    print(json.dumps({
        "emulator": "ideal" if ideal else "realistic",
        "odometry_error": {"left_scale": err.left_scale, "right_scale": err.right_scale, "slip_std_per_0_1s": err.slip_std},
        "gyro": None if ideal else {"bias_deg_s": REALISTIC_GYRO.bias_deg_s, "noise_deg_s": REALISTIC_GYRO.noise_deg_s},
        "scanner": {"range_noise_m": 0.0 if ideal else REALISTIC_RANGE_NOISE_M,
                    "dropout": 0.0 if ideal else REALISTIC_DROPOUT},
        "trajectory_error": "evo APE (translation, no alignment) and RPE (translation, 1 m of true path)",
        "runs": trials,
        "loop_runs": loops,
        "fused_ape_rmse_pct_of_distance_max": _max(trials, "fused_ape_rmse_pct_of_distance"),
        "raw_ape_rmse_pct_of_distance_max": _max(trials, "raw_ape_rmse_pct_of_distance"),
        "fused_rpe_rmse_m_per_1m_max": _max(trials, "fused_rpe_rmse_m_per_1m"),
        "ekf_odometry_prediction_us": round(ekf_us[0], 1),
        "ekf_scan_match_update_us": round(ekf_us[1], 1),
        "scan_match_720_beams_ms": round(match_ms, 3),
        "distance_field_build_ms_per_refresh": round(field_ms, 3),
        "machine": f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}",
    }, indent=1))


if __name__ == "__main__":
    main()
