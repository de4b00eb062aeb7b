"""``--laser sim`` end to end, as a lab runs it against MobileSim/AMRISim: ``p3dx-emulator --tcp`` in
another process (it speaks the simulator's SIM_LRF and SIMSTAT packets), ``p3dx-explore --port
tcp://... --laser sim`` in real time, and the truth error from SIMSTAT. Prints one JSON object.

Run: ``python benchmarks/sim_laser.py`` (a few minutes: real time). Not AMRISim itself, which this
machine cannot build; the same command runs against it unchanged.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: (world, start x y th, goal x y in the start frame): bundled dev maps, goals a few rooms away.
RUNS = [("simple_rooms", (-6.88, -4.82, 0.0), (6.0, 2.0)),
        ("simple_rooms", (-6.88, -4.82, 0.0), (12.0, 8.0)),
        ("autolab", None, None)]


def one(world: str, start: tuple[float, float, float] | None, goal: tuple[float, float] | None) -> dict:
    emulator = [sys.executable, "-m", "p3dx_driver.emulator.cli", "--tcp", "0", "--world", world]
    if start is not None:
        emulator += ["--start", *map(str, start)]
    server = subprocess.Popen(emulator, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    report = Path(tempfile.mkdtemp()) / "run"
    try:
        url = server.stdout.readline().split(" on ")[-1].strip()  # type: ignore[union-attr]
        if goal is None:  # the world's embedded goal, as the dry run would pick it, in the start frame
            from p3dx_driver.odometry.frames import between
            from p3dx_driver.sim.world_spec import default_goal, default_start, load_world
            w = load_world(world)
            pose = default_start(w)
            goal = between(pose, (*default_goal(w, pose), 0.0))[:2]
        command = ["p3dx-explore", "--port", url, "--laser", "sim", "--goal", f"{goal[0]:.2f}", f"{goal[1]:.2f}",
                   "--time-limit", "300", "--report", str(report)]
        t0 = time.monotonic()
        proc = subprocess.run([sys.executable, "-m", "explorer.cli", *command[1:]], capture_output=True, text=True)
        wall = time.monotonic() - t0
    finally:
        server.terminate()
        server.communicate(timeout=10)
    s = json.loads((report / "summary.json").read_text())
    return {"world": world, "command": " ".join(command[:-2]), "exit_code": proc.returncode, "outcome": s["outcome"],
            "path_m": round(s["distance_m"], 2), "time_s": round(s["time_s"], 1), "wall_s": round(wall, 1),
            "truth_source": s.get("truth_source"), "truth_rmse_m": s.get("truth_rmse_m"),
            "truth_final_error_m": s.get("truth_final_error_m"), "truth_ape_rmse_pct": s.get("truth_ape_rmse_pct"),
            "collisions_bumpers_and_stalls": s["collisions"], "control_path_ms": s["cycle_time"]}


def main() -> None:
    print(json.dumps({"runs": [one(*r) for r in RUNS]}, indent=1))


if __name__ == "__main__":
    main()
