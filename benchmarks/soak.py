"""The soak: hours of robot time in lockstep, mission after mission in one process, across the dev and the
generalisation worlds, each mission with a fault of the matrix at random (or none), through the very path
``p3dx-explore`` takes (bag, report, signal handlers).

Run: ``python benchmarks/soak.py [--hours 4] [--seed 0] [--out benchmarks/results/soak.json]``.

After each mission the allocator's free pages go back to the system, as a campaign worker's do
(:mod:`explorer.process_memory`). Per 10 minutes of robot time it records the process's resident memory
(and what it was before that release) and the control path's cycle-time
percentiles; per mission its world, task, fault, the outcome and reason its report states, collisions,
wrong commands executed, robot and wall seconds. A mission that takes more than ``--hang-s`` wall seconds
is stopped by an alarm and counted as a hang. Prints the summary JSON; writes everything to ``--out``.

Goals (issue: reliability): resident memory grows by at most 50 MB after the first window (the warm-up
before it: every world built, one mission for numba's kernels and onnxruntime); cycle-time percentiles
flat across windows; no mission hangs; every mission ends with an outcome in its report. The cycle times
are the machine's as much as the stack's: run it alone to read them.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from explorer.fault_campaign import FAULT_CLASSES, FaultClass, run_fault
from explorer.process_memory import release_freed_memory, rss_mb

#: Robot seconds a window spans.
WINDOW_S = 600.0
#: The fault classes a soak draws from: the whole matrix, and no fault at all as often as any one of them.
NO_FAULT = FaultClass("no fault", "none")


class _Hang(Exception):
    pass


def _alarm(_signum, _frame):  # type: ignore[no-untyped-def]
    raise _Hang()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hang-s", type=int, default=300, help="wall seconds after which a mission counts as hung")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/soak.json"))
    args = ap.parse_args()
    from explorer.campaign import discover, load_world
    from explorer.policy.onnx_policy import OnnxPolicy

    rng = np.random.default_rng(args.seed)
    worlds, _ = discover(["dev", "gen"])
    policy = OnnxPolicy()
    # Warm-up, before any window: one mission, for numba's kernels and onnxruntime. Each mission then builds
    # its world afresh and drops it after, as a run of p3dx-explore does: a cache of every world would grow
    # as missions first use each one (their lazily built parts, the surface normals and masks), which is
    # the harness's memory, not the stack's (measured: the resident memory of a soak with such a cache
    # rose 224 MB and went flat once every world had been used).
    warm_world, warm_tasks = load_world(worlds[0].source, worlds[0].name)
    run_fault(NO_FAULT, warm_world, {**warm_tasks[0], "world": worlds[0].name}, 0, policy=policy, time_limit_s=120.0)
    del warm_world, warm_tasks
    release_freed_memory()
    rss_warm = rss_mb()
    classes = [NO_FAULT, *FAULT_CLASSES]
    robot_s, wall0 = 0.0, time.perf_counter()
    windows: list[dict] = []
    cycles: list[float] = []
    missions: list[dict] = []
    signal.signal(signal.SIGALRM, _alarm)
    next_window = WINDOW_S
    while robot_s < args.hours * 3600.0:
        entry = worlds[int(rng.integers(len(worlds)))]
        world, tasks = load_world(entry.source, entry.name)
        task = {**tasks[int(rng.integers(len(tasks)))], "world": entry.name}
        fault = classes[int(rng.integers(len(classes)))]
        seed = int(rng.integers(1 << 30))
        t0 = time.perf_counter()
        signal.alarm(args.hang_s)
        try:
            record = run_fault(fault, world, task, seed, policy=policy, time_limit_s=600.0, keep_cycles=True)
        except _Hang:
            record = {"fault": fault.name, "outcome": "hung", "reason": f"more than {args.hang_s} s wall",
                      "mission_s": 0.0, "cycle_ms": [], "collisions": 0, "wrong_commands": 0}
        except Exception as exc:  # a crash is a finding, recorded; the soak goes on
            record = {"fault": fault.name, "outcome": "crashed", "reason": f"{type(exc).__name__}: {exc}",
                      "mission_s": 0.0, "cycle_ms": [], "collisions": 0, "wrong_commands": 0}
        finally:
            signal.alarm(0)
        cycles += record.pop("cycle_ms") or []
        record.update(world=entry.name, task=task["id"], wall_s=round(time.perf_counter() - t0, 1),
                      robot_start_s=round(robot_s, 1))
        record.pop("incidents", None)
        missions.append(record)
        robot_s += record.get("mission_s") or 0.0
        del world, tasks
        rss_held = rss_mb()
        release_freed_memory()  # as a campaign worker does after each run (explorer.process_memory)
        if robot_s >= next_window:
            ms = np.array(cycles) if cycles else np.zeros(1)
            windows.append({"robot_h": round(robot_s / 3600.0, 3), "wall_s": round(time.perf_counter() - wall0, 1),
                            "missions": len(missions), "rss_mb": round(rss_mb(), 1),
                            "rss_before_release_mb": round(rss_held, 1), "cycles": len(cycles),
                            "cycle_median_ms": round(float(np.median(ms)), 3),
                            "cycle_p99_ms": round(float(np.percentile(ms, 99)), 3),
                            "cycle_max_ms": round(float(ms.max()), 3)})
            print(json.dumps(windows[-1]), file=sys.stderr, flush=True)
            cycles = []
            while next_window <= robot_s:
                next_window += WINDOW_S
    after = [w["rss_mb"] for w in windows[1:]] or [w["rss_mb"] for w in windows]
    p99 = [w["cycle_p99_ms"] for w in windows]
    med = [w["cycle_median_ms"] for w in windows]
    outcomes = Counter(m["outcome"] for m in missions)
    summary = {
        "robot_hours": round(robot_s / 3600.0, 2), "wall_s": round(time.perf_counter() - wall0, 1),
        "missions": len(missions), "outcomes": dict(outcomes),
        "hung": outcomes.get("hung", 0), "crashed": outcomes.get("crashed", 0),
        "without_outcome": sum(1 for m in missions if not m.get("outcome")),
        "collisions": sum(m.get("collisions") or 0 for m in missions),
        "wrong_commands": sum(m.get("wrong_commands") or 0 for m in missions),
        "rss_mb_after_warmup": round(rss_warm, 1),
        "rss_mb_first_window": windows[0]["rss_mb"] if windows else None,
        "rss_mb_growth_after_warmup": round(max(after) - after[0], 1) if after else None,
        "cycle_median_ms_windows": [min(med), max(med)] if med else None,
        "cycle_p99_ms_windows": [min(p99), max(p99)] if p99 else None,
        # Flat or growing: the least-squares trend of the windows' percentiles over the run, as a share
        # of their mean (a cost that grows with the hours shows here; a noisy machine shows in the ranges).
        "cycle_median_trend_pct_over_run": _trend_pct(windows, "cycle_median_ms"),
        "cycle_p99_trend_pct_over_run": _trend_pct(windows, "cycle_p99_ms"),
        "faults_drawn": dict(Counter(m["fault"] for m in missions)),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"summary": summary, "windows": windows, "missions": missions}, indent=1) + "\n",
                        encoding="utf-8")
    print(json.dumps(summary, indent=1))


def _trend_pct(windows: list[dict], key: str) -> float | None:
    """Change of ``key`` from the first window to the last along its least-squares line, in % of its mean."""
    if len(windows) < 3:
        return None
    t = np.array([w["robot_h"] for w in windows])
    y = np.array([w[key] for w in windows])
    slope = np.polyfit(t, y, 1)[0]
    return round(float(100.0 * slope * (t[-1] - t[0]) / y.mean()), 1)


if __name__ == "__main__":
    main()
