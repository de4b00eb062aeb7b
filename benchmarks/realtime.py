"""The robot's own code path in real time, across processes: ``p3dx-emulator`` serves the robot and its
RPLIDAR on pseudo-terminals in one process, and ``p3dx-explore`` drives it from another, exactly as the
README's quick start does, bag and report included. The control-path figures (SIP in to command out) and
the whole cycle (with the work deferred past the command) come from each run's ``summary.json``.

Both processes share this machine's cores; on a robot the emulator's physics, ray casting and pty service
are not there. Prints one JSON object with each repeat and the spread over them.

Run: ``python benchmarks/realtime.py [--repeats 3] [--goal 10.95 0.15] [--time-limit 120]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _bin(name: str) -> str:
    """The console script next to this interpreter (the project's venv), else on PATH."""
    here = Path(sys.executable).with_name(name)
    found = str(here) if here.exists() else shutil.which(name)
    if found is None:
        raise SystemExit(f"realtime.py: {name} is not installed (pip install -e .)")
    return found


def _wait_for(paths: list[Path], proc: subprocess.Popen, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not all(p.exists() for p in paths):
        if proc.poll() is not None:
            raise SystemExit(f"realtime.py: p3dx-emulator exited with {proc.returncode} before serving")
        if time.monotonic() > deadline:
            raise SystemExit("realtime.py: p3dx-emulator did not create its pty links in time")
        time.sleep(0.05)


def one_run(goal: tuple[float, float], time_limit_s: float, work: Path) -> dict:
    robot_link, laser_link, report = work / "robot", work / "lidar", work / "report"
    emulator = subprocess.Popen([_bin("p3dx-emulator"), "--pty", "--link", str(robot_link), "--laser", "rplidar",
                                 "--laser-link", str(laser_link)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        _wait_for([robot_link, laser_link], emulator, 30.0)
        t0 = time.perf_counter()
        explore = subprocess.run([_bin("p3dx-explore"), "--port", str(robot_link), "--laser", f"rplidar:{laser_link}",
                                  "--goal", str(goal[0]), str(goal[1]), "--time-limit", str(time_limit_s),
                                  "--report", str(report)], capture_output=True, text=True, timeout=time_limit_s + 120)
        wall = time.perf_counter() - t0
    finally:
        emulator.send_signal(signal.SIGINT)
        try:
            emulator.wait(timeout=10)
        except subprocess.TimeoutExpired:
            emulator.kill()
    summary_file = report / "summary.json"
    if not summary_file.exists():
        raise SystemExit(f"realtime.py: p3dx-explore wrote no summary (exit {explore.returncode}): "
                         f"{explore.stderr.strip().splitlines()[-1:] or explore.stdout.strip().splitlines()[-1:]}")
    s = json.loads(summary_file.read_text())
    return {"outcome": s["outcome"], "time_s": round(s["time_s"], 1), "wall_s": round(wall, 1),
            "distance_m": round(s["distance_m"], 2),
            "control_path_ms": {k: round(s["cycle_time"][k], 3) for k in ("median_ms", "p99_ms", "max_ms")},
            "whole_cycle_ms": {k: round(s["cycle_time_total"][k], 3) for k in ("median_ms", "p99_ms", "max_ms")},
            "cycles": s["cycle_time"]["count"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--goal", type=float, nargs=2, default=(10.95, 0.15), help="goal X Y in the start frame (m)")
    ap.add_argument("--time-limit", type=float, default=120.0, help="robot seconds per run")
    args = ap.parse_args()
    runs = []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory(prefix="p3dx-realtime-") as tmp:
            runs.append(one_run(tuple(args.goal), args.time_limit, Path(tmp)))

    def spread(part: str, key: str) -> list[float]:
        values = [r[part][key] for r in runs]
        return [min(values), max(values)]

    print(json.dumps({
        "goal": list(args.goal), "runs": runs,
        "control_path_ms_range": {k: spread("control_path_ms", k) for k in ("median_ms", "p99_ms", "max_ms")},
        "whole_cycle_ms_range": {k: spread("whole_cycle_ms", k) for k in ("median_ms", "p99_ms", "max_ms")},
        "machine": f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}",
    }, indent=1))


if __name__ == "__main__":
    main()
