"""The fault matrix: every fault class of :mod:`explorer.fault_campaign`, injected during whole lockstep
missions at random times from a fixed seed, N missions a class; and SIGKILL, on a real ``p3dx-explore``
process driving the emulator over ptys in real time, followed by ``p3dx-bag-recover``.

Run: ``python benchmarks/faults.py [--missions 20] [--workers 2] [--out benchmarks/results/faults]``.
Writes ``faults.json`` (every run and the table's figures) and ``faults.md`` (the table for the README),
and prints the JSON summary. ``--only KIND`` (repeatable) runs a subset; ``--no-sigkill`` skips the real-
time row.

The missions are drawn from the dev worlds and the first generalisation buildings, tasks of 5-20 m, so
each fault meets the robot while it drives.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from explorer.fault_campaign import FAULT_CLASSES, STANDSTILL, FaultClass, run_fault

#: Tasks of this optimal length (m) make the pool: long enough for a fault to meet a moving robot.
TASK_RANGE_M = (5.0, 20.0)
GEN_WORLDS = 10


def task_pool() -> list[tuple[str, str, dict]]:
    """(source, world, task) of every task in :data:`TASK_RANGE_M`, dev worlds and the first generalisation
    buildings, in a fixed order."""
    from explorer.campaign import discover, load_world

    worlds, _ = discover(["dev", f"gen:{GEN_WORLDS}"])
    pool = []
    for entry in worlds:
        _, tasks = load_world(entry.source, entry.name)
        pool += [(entry.source, entry.name, t) for t in tasks if TASK_RANGE_M[0] <= t["optimal_m"] <= TASK_RANGE_M[1]]
    return pool


_POLICY = None
_WORLDS: dict = {}


def _one(args: tuple[FaultClass, str, str, dict, int]) -> dict:
    """One run in a worker (the policy and the worlds loaded once per worker)."""
    global _POLICY
    from explorer.campaign import load_world
    from explorer.policy.onnx_policy import OnnxPolicy

    fault, source, world_name, task, seed = args
    if _POLICY is None:
        _POLICY = OnnxPolicy()
    if (source, world_name) not in _WORLDS:
        _WORLDS[(source, world_name)] = load_world(source, world_name)[0]
    t0 = time.perf_counter()
    try:
        record = run_fault(fault, _WORLDS[(source, world_name)], {**task, "world": world_name}, seed, policy=_POLICY)
    except Exception as exc:  # a run that raises is a finding of the matrix, not the end of it
        record = {"fault": fault.name, "kind": fault.kind, "world": world_name, "task": task["id"], "seed": seed,
                  "outcome": "crashed", "reason": f"{type(exc).__name__}: {exc}", "expected": False,
                  "reached": False, "fault_fired": True, "collisions": 0, "wrong_commands": 0, "stop_s": None,
                  "brake_s": None, "bag_lost_s": None}
    record["wall_s"] = round(time.perf_counter() - t0, 2)
    return record


def _worker_init() -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


# ----------------------------------------------------------------------------------------- SIGKILL
def sigkill_run(source: str, world_name: str, task: dict, seed: int, workdir: Path) -> dict:
    """``p3dx-explore`` on ptys against the emulator served from this process, in real time; SIGKILL at a
    random moment of the drive, then ``p3dx-bag-recover``. Bag times are wall-clock (the explorer maps its
    first stamp to the wall time), so the seconds lost are the kill's wall time less the recovered bag's
    last message. The emulator lives on here, so its watchdog's stop is timed too."""
    import threading

    from explorer.campaign import load_world
    from explorer.fault_campaign import _StopWatch
    from p3dx_driver.emulator.arcos_robot import EmulatorConfig
    from p3dx_driver.emulator.lasers import laser_device
    from p3dx_driver.emulator.server import PtyServer
    from p3dx_driver.emulator.site import Site
    from p3dx_driver.odometry.frames import between

    rng = np.random.default_rng(seed)
    world = load_world(source, world_name)[0]
    start = (task["start"][0], task["start"][1], task["start_yaw"])
    goal = between(start, (task["goal"][0], task["goal"][1], 0.0))[:2]
    site = Site(world, EmulatorConfig(start_pose=start, seed=seed))
    lock = threading.Lock()
    servers = [PtyServer(site.robot, lock=lock), PtyServer(laser_device("rplidar", site, 0.0, 0.0, seed), lock=lock)]
    for s in servers:
        s.start()
    report = workdir / f"sigkill-{seed}"
    cmd = ["p3dx-explore", "--port", servers[0].port, "--laser", f"rplidar:{servers[1].port}",
           "--goal", f"{goal[0]:.3f}", f"{goal[1]:.3f}", "--report", str(report)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # Wait for the mission to drive: the first progress line comes once it has run 5 s.
        assert proc.stdout is not None
        for line in proc.stdout:
            if "travelled" in line:
                break
        time.sleep(float(rng.uniform(0.0, 6.0)))
        watch = _StopWatch()
        with lock:
            moving = abs(site.robot.motion.v) > STANDSTILL or abs(site.robot.motion.w) > STANDSTILL
            watch.since = site.robot.now
            site.robot.motion_observer = watch
            killed_at = time.time()
            proc.kill()
        proc.wait(10)
        time.sleep(5.0)  # the watchdog (2 s) and the braking that follows
    finally:
        if proc.poll() is None:
            proc.kill()
        for s in servers:
            s.stop()
    recovered = report / "bag-recovered"
    rec = subprocess.run(["p3dx-bag-recover", str(report / "bag"), "--out", str(recovered)],
                         capture_output=True, text=True)
    lost = None
    if rec.returncode == 0:
        from rosbags.highlevel import AnyReader

        with AnyReader([recovered]) as reader:
            lost = round(killed_at - reader.end_time / 1e9, 2)
    stop_s = None if watch.stopped_at is None else round(watch.stopped_at - watch.since, 2)
    brake_s = None if watch.braking_at is None else round(watch.braking_at - watch.since, 2)
    return {"fault": "SIGKILL, then p3dx-bag-recover", "kind": "sigkill", "world": world_name, "task": task["id"],
            "seed": seed, "outcome": "killed", "reason": (rec.stdout + rec.stderr).strip().splitlines()[-1:] or [""],
            "expected": rec.returncode == 0, "reached": False, "fault_fired": True,
            "collisions": site.robot.collisions, "wrong_commands": None, "moving_when_killed": moving,
            "stop_s": stop_s, "brake_s": brake_s, "bag_lost_s": lost, "recover_rc": rec.returncode}


# ----------------------------------------------------------------------------------------- the table
def summarise(fault: str, runs: list[dict], must_stop: bool) -> dict:
    fired = [r for r in runs if r.get("fault_fired", True)]
    stops = [r["stop_s"] for r in fired if r.get("stop_s") is not None]
    brakes = [r["brake_s"] for r in fired if r.get("brake_s") is not None]
    lost = [r["bag_lost_s"] for r in fired if r.get("bag_lost_s") is not None]
    outcomes = Counter(r["outcome"] for r in fired)
    reasons = Counter(str(r["reason"])[:90] for r in fired if not r.get("expected"))
    return {
        "fault": fault, "missions": len(runs), "fault_fired": len(fired),
        "completed": sum(r["reached"] for r in fired), "expected_outcome": sum(bool(r["expected"]) for r in fired),
        "collisions": sum(r["collisions"] for r in fired),
        "wrong_commands": None if any(r.get("wrong_commands") is None for r in fired)
        else sum(r["wrong_commands"] for r in fired),
        "must_stop": must_stop, "braked": len(brakes) if must_stop else None,
        "brake_s_median": round(statistics.median(brakes), 2) if brakes else None,
        "brake_s_max": round(max(brakes), 2) if brakes else None,
        "stood_still": len(stops) if must_stop else None,
        "stop_s_median": round(statistics.median(stops), 2) if stops else None,
        "stop_s_max": round(max(stops), 2) if stops else None,
        "bag_lost_s_median": round(statistics.median(lost), 2) if lost else None,
        "bag_lost_s_max": round(max(lost), 2) if lost else None,
        "outcomes": dict(outcomes), "unexpected_reasons": dict(reasons.most_common(3)),
    }


def markdown(rows: list[dict]) -> str:
    def num(v, fmt="{:.2f}"):  # type: ignore[no-untyped-def]
        return "-" if v is None else fmt.format(v)

    head = ("| fault | missions | reached | outcome as expected | collisions | wrong commands executed | "
            "braking: runs, s after the fault (median, max) | standstill before driving on: runs, s (median, max) "
            "| bag s lost (median, max) | outcomes |")
    lines = [head, "| " + " | ".join(["---"] * 10) + " |"]
    for r in rows:
        brake = "-" if not r["must_stop"] else \
            f"{r['braked']} / {r['fault_fired']}: {num(r['brake_s_median'])}, {num(r['brake_s_max'])}"
        stop = "-" if not r["must_stop"] else \
            f"{r['stood_still']} / {r['fault_fired']}: {num(r['stop_s_median'])}, {num(r['stop_s_max'])}"
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(r["outcomes"].items(), key=lambda kv: -kv[1]))
        lines.append(f"| {r['fault']} | {r['fault_fired']} | {r['completed']} | {r['expected_outcome']} | "
                     f"{r['collisions']} | {num(r['wrong_commands'], '{}')} | {brake} | {stop} | "
                     f"{num(r['bag_lost_s_median'])}, {num(r['bag_lost_s_max'])} | {outcomes} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", type=int, default=20)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", action="append", default=[], help="a fault kind (repeatable)")
    ap.add_argument("--no-sigkill", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/faults"))
    args = ap.parse_args()
    classes = [f for f in FAULT_CLASSES if not args.only or f.kind in args.only]
    pool = task_pool()
    rng = np.random.default_rng(args.seed)
    jobs = []
    for i, fault in enumerate(classes):
        for j in range(args.missions):
            source, world, task = pool[int(rng.integers(len(pool)))]
            jobs.append((fault, source, world, task, args.seed * 100_000 + i * 1000 + j))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.workers), initializer=_worker_init) as ex:
        runs = []
        for k, r in enumerate(ex.map(_one, jobs)):
            runs.append(r)
            print(f"[{k + 1}/{len(jobs)}] {r['fault']}: {r['outcome']} ({r['wall_s']} s)", file=sys.stderr, flush=True)
    rows = [summarise(f.name, [r for r in runs if r["fault"] == f.name], f.must_stop) for f in classes]
    if not args.no_sigkill and (not args.only or "sigkill" in args.only):
        kills = []
        with tempfile.TemporaryDirectory(prefix="p3dx-sigkill-") as tmp:
            for j in range(args.missions):
                source, world, task = pool[int(rng.integers(len(pool)))]
                kills.append(sigkill_run(source, world, task, args.seed * 100_000 + 99_000 + j, Path(tmp)))
                print(f"[sigkill {j + 1}/{args.missions}] lost {kills[-1]['bag_lost_s']} s", file=sys.stderr, flush=True)
        runs += kills
        rows.append(summarise("SIGKILL, then p3dx-bag-recover", kills, True))
    args.out.mkdir(parents=True, exist_ok=True)
    doc = {"missions_per_fault": args.missions, "seed": args.seed, "tasks_in_pool": len(pool),
           "wall_s": round(time.perf_counter() - t0, 1), "rows": rows, "runs": runs}
    (args.out / "faults.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    (args.out / "faults.md").write_text(markdown(rows), encoding="utf-8")
    print(json.dumps({k: v for k, v in doc.items() if k != "runs"}, indent=1))


if __name__ == "__main__":
    main()
