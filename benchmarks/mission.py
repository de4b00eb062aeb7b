"""Mission figures: the whole stack in lockstep on tasks of many worlds, IDLE against nearest frontier.

For each task: success, path length, SPL (success weighted by optimal / actual path length), collisions
(emulator ground truth, the robot's polygon footprint), our cycle compute (emulated devices excluded)
both on the control path (SIP in to command out: ``cycle_*``) and for the whole cycle with the mapping
and planning run after the command (``cycle_total_*``), the lockstep real-time factor and the time to
the first motion command. Two honesty checks per run: a *false reached* (the mission said reached, the
truth is farther than 0.75 m from the goal), and an *unreachable with a frontier left* (the mission
gave up while its own final map still held a frontier the planner reaches). Prints one JSON object;
keys carry their units.

Sets: ``dev`` (the five bundled dev worlds, 6 tasks each) and ``gen`` (the generalisation set:
procedural buildings from seeds no training run uses, tasks planned on the true map,
:func:`explorer.building_tasks.generalisation_set`).

Run: ``python benchmarks/mission.py [--set dev|gen|all] [--worlds simple_rooms,cave] [--tasks 2]
[--strategies idle,nf] [--realistic] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from explorer.building_tasks import generalisation_names, generalisation_world
from explorer.campaign_summary import summarise
from explorer.lockstep_run import run_task
from explorer.policy.onnx_policy import OnnxPolicy
from p3dx_driver.sim.world import World
from p3dx_driver.sim.world_spec import BUNDLED_WORLDS, load_world

DEV_WORLDS = ("simple_rooms", "cave", "autolab", "hospital_section", "hospital_narrow")


def _world(set_name: str, name: str) -> tuple[World, list[dict]]:
    if set_name == "dev":
        tasks = json.loads((BUNDLED_WORLDS / f"{name}.tasks.json").read_text())["tasks"]
        return load_world(name), tasks
    return generalisation_world(name)


def _job(args: tuple[str, str, int, str, bool]) -> dict:
    set_name, name, task_index, strategy, realistic = args
    world, tasks = _world(set_name, name)
    return {"set": set_name, "world": name, "strategy": strategy,
            **{k: v for k, v in run_task(world, tasks[task_index], strategy, _policy(), realistic=realistic).items()
               if k != "result"}}


_POLICY: OnnxPolicy | None = None


def _policy() -> OnnxPolicy:
    global _POLICY
    if _POLICY is None:
        _POLICY = OnnxPolicy()
    return _POLICY


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", choices=("dev", "gen", "all"), default="dev")
    ap.add_argument("--worlds", default=None, help="comma-separated world names of the set (default: all)")
    ap.add_argument("--tasks", type=int, default=None, help="at most this many tasks per world")
    ap.add_argument("--strategies", default="idle,nf")
    ap.add_argument("--realistic", action="store_true",
                    help="scanner noise and dropouts, wheel odometry error and slip, a biased gyro")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    jobs = []
    for set_name in (("dev", "gen") if args.set == "all" else (args.set,)):
        if set_name == "dev":
            names = list(DEV_WORLDS)
        else:
            names = generalisation_names()
        if args.worlds:
            names = [n for n in names if n in args.worlds.split(",")]
        for name in names:
            n_tasks = len(_world(set_name, name)[1])
            for strategy in args.strategies.split(","):
                for k in range(min(n_tasks, args.tasks or n_tasks)):
                    jobs.append((set_name, name, k, strategy, args.realistic))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
        runs = list(pool.map(_job, jobs))
    out: dict[str, object] = {"runs": runs, "realistic": args.realistic, "wall_s": round(time.perf_counter() - t0, 1)}
    for set_name in sorted({r["set"] for r in runs}):
        for strategy in args.strategies.split(","):
            rs = [r for r in runs if r["set"] == set_name and r["strategy"] == strategy]
            if rs:
                s = summarise(rs)
                s["spl_by_world"] = {w: round(float(np.mean([r["spl"] for r in rs if r["world"] == w])), 3)
                                     for w in dict.fromkeys(r["world"] for r in rs)}
                out[f"{set_name}/{strategy}"] = s
        idle, nf = out.get(f"{set_name}/idle"), out.get(f"{set_name}/nf")
        if idle and nf and nf["spl_mean"] > 0:
            out[f"{set_name}/idle_over_nf_spl"] = round(idle["spl_mean"] / nf["spl_mean"], 2)
    out["machine"] = f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}"
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
