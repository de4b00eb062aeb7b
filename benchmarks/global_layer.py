"""Global-layer timings: prints one JSON object, keys carry their units.

* map update: one 720-beam, 180 deg scan with every beam at 10 m, into a grid that already covers it;
* POI + IDLE selection: POI extraction of a 720-beam scan plus IDLE scores of 400 nodes and the argmin,
  each run after a fresh scan was folded into the map (untimed), so the cached cell values must catch up
  with a whole scan's window every time;
* path planning: costmap + A* + string pulling across a 100 m x 100 m map (0.05 m cells) with nine
  walls, each with a 1 m gap, between the two ends. Each run follows a fresh 10 m scan (untimed), so the
  costmap is brought up to date over that scan's window (the case of every re-selection); the costmap
  built from scratch is timed on its own.

Each figure is the median of repeated runs on this machine (see ``nproc``).
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from explorer.mapping.occupancy import OccupancyGrid
from explorer.planning.idle import idle_scores
from explorer.planning.path import build_costmap, plan
from explorer.planning.poi import extract_pois
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.sim.world import World


def _median_ms(fn, repeats: int, before=None) -> float:
    times = []
    for _ in range(repeats):
        if before is not None:
            before()
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main() -> None:
    rng = np.random.default_rng(0)
    angles = np.deg2rad(np.arange(720) / 4.0 - 90.0)
    scan = Scan(0.0, angles, np.full(720, 10.0), 0.05, 10.0)
    grid = OccupancyGrid()
    grid.update(scan, (0.0, 0.0, 0.0))
    poses = iter([(0.01 * k, 0.0, 0.001 * k) for k in range(1000)])
    map_ms = _median_ms(lambda: grid.update(scan, next(poses)), 200)

    ranges = rng.uniform(0.5, 10.0, 720)
    ranges[rng.random(720) < 0.1] = np.inf
    busy = Scan(0.0, angles, ranges, 0.05, 10.0)
    nodes = rng.uniform(-10.0, 10.0, (400, 2))
    robot, goal = np.array([0.0, 0.0]), np.array([50.0, 0.0])

    def select() -> int:
        extract_pois(busy, (0.0, 0.0, 0.0))
        return int(np.argmin(idle_scores(nodes, robot, goal, grid)))

    idle_ms = _median_ms(select, 200, before=lambda: grid.update(scan, next(poses)))

    big = OccupancyGrid()
    big.ensure_contains(0.0, 0.0, 99.99, 99.99)
    big.log_odds[:] = -2.0
    n = big.shape[0]
    for k in range(1, 10):
        c = k * 200
        big.log_odds[:, c:c + 4] = 3.0
        gap = int(rng.integers(0, n - 40))
        big.log_odds[gap:gap + 20, c:c + 4] = -2.0
    big.mark_dirty()
    full_ms = _median_ms(lambda: build_costmap(big, incremental=False), 5)
    build_costmap(big)
    # Scans of the map itself, taken along the route (ray casting untimed).
    world = World.from_map(big.to_occupancy_map())
    scans = []
    for k in range(14):
        pose = (1.0 + 0.5 * k, 50.0 + 0.1 * k, 0.3 * k)
        r = np.asarray(world.ranges(np.array(pose), angles, 10.0), dtype=np.float64)
        scans.append((Scan(0.0, angles, r, 0.05, 10.0), pose))
    walk = iter(scans)

    parts: dict[str, list[float]] = {"costmap": [], "plan": []}

    def route() -> None:
        t0 = time.perf_counter()
        costmap = build_costmap(big)
        t1 = time.perf_counter()
        if plan(costmap, np.array([1.0, 50.0]), np.array([99.0, 50.0])) is None:
            raise RuntimeError("benchmark map has no path")
        parts["costmap"].append(t1 - t0)
        parts["plan"].append(time.perf_counter() - t1)

    path_ms = _median_ms(route, 11, before=lambda: big.update(*next(walk)))
    print(json.dumps({
        "map_update_ms_per_scan_720_beams_10m": round(map_ms, 3),
        "poi_plus_idle_selection_ms_400_nodes": round(idle_ms, 3),
        "path_planning_ms_100x100m": round(path_ms, 2),
        "of_which_costmap_update_ms": round(1e3 * float(np.median(parts["costmap"])), 2),
        "of_which_astar_and_pull_ms": round(1e3 * float(np.median(parts["plan"])), 2),
        "costmap_from_scratch_ms_100x100m": round(full_ms, 2),
        "nproc": os.cpu_count(),
    }))


if __name__ == "__main__":
    main()
