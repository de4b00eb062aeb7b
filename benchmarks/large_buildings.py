"""IDLE missions in buildings larger than the dev and generalisation sets: 60 m x 60 m procedural offices.

Why: the planner searches maps over 50 m x 50 m on two levels (``explorer/planning/path.py``), and the
localiser meets office corridors of 40 m and more; neither the dev worlds nor the generalisation
buildings (at most 45 m) have them. Each run is judged on its bag's truth, as in ``p3dx-bench``.

Prints one JSON object: a record per run (outcome, truth's distance to the goal, SPL, path, APE, the
whole cycle's p99) and the totals. Run: ``python benchmarks/large_buildings.py [--seeds 21 22 23]
[--tasks 2]`` (about two minutes on two cores, noise-free; ``--realistic`` for the realistic emulator).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from explorer.building_tasks import make_tasks
from explorer.lockstep_run import run_task
from explorer.policy.onnx_policy import OnnxPolicy
from p3dx_driver.sim.buildings import BuildingParams, generate_building

#: The building's free interior (m): over the planner's one-level limit of 50 m x 50 m.
SIZE_M = 60.0
#: Task lengths (m) by the planner on the true map.
MIN_LENGTH_M, MAX_LENGTH_M = 35.0, 70.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[21, 22, 23], help="building seeds")
    ap.add_argument("--tasks", type=int, default=2, help="tasks per building")
    ap.add_argument("--realistic", action="store_true", help="the realistic emulator (noise, slip, gyro bias)")
    args = ap.parse_args()
    policy = OnnxPolicy()
    runs = []
    for seed in args.seeds:
        world = generate_building(seed, BuildingParams(size_m=(SIZE_M, SIZE_M), plan="office", people=0)).world
        for task in make_tasks(world, args.tasks, seed, min_length_m=MIN_LENGTH_M, max_length_m=MAX_LENGTH_M):
            t0 = time.perf_counter()
            r = run_task(world, task, "idle", policy, realistic=args.realistic, time_limit_s=900.0)
            runs.append({"seed": seed, "task": task["id"], "outcome": r["outcome"], "reached": r["reached"],
                         "false_reached": r["false_reached"], "truth_to_goal_m": r["truth_to_goal_m"],
                         "spl": r["spl"], "path_m": r["path_m"], "optimal_m": r["optimal_m"],
                         "collisions": r["collisions"], "ape_rmse_pct": r["ape_rmse_pct"],
                         "cycle_total_p99_ms": r["cycle_total_p99_ms"], "wall_s": round(time.perf_counter() - t0, 1)})
    n = len(runs)
    print(json.dumps({
        "building_m": [SIZE_M, SIZE_M], "realistic": args.realistic, "runs": runs,
        "reached": sum(r["reached"] for r in runs), "of": n,
        "false_reached": sum(r["false_reached"] for r in runs),
        "collisions": sum(r["collisions"] for r in runs),
        "spl_mean": round(sum(r["spl"] for r in runs) / n, 3) if n else None,
        "ape_rmse_pct_max": max((r["ape_rmse_pct"] for r in runs if r["ape_rmse_pct"] is not None), default=None),
        "machine": f"{platform.machine()} {len(os.sched_getaffinity(0))} cores, Python {platform.python_version()}",
    }, indent=1))


if __name__ == "__main__":
    main()
