"""``p3dx-explore --laser lms200``: a mission on the emulated SICK LMS200, over its own telegrams in lockstep."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader

CLI = [sys.executable, "-m", "explorer.cli"]


def test_a_dry_run_with_the_lms200_reaches_its_goal(tmp_path: Path) -> None:
    proc = subprocess.run([*CLI, "--emulator", "--laser", "lms200", "--world", "simple_rooms", "--goal", "-0.875", "-2.825",
                           "--time-limit", "120", "--report", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success"] and summary["collisions"] == 0
    with AnyReader([tmp_path / "bag"]) as reader:
        scans = [c for c in reader.connections if c.topic == "/scan"]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=scans)]
    assert len(msgs) > 100 and {len(m.ranges) for m in msgs} == {181}
    assert abs(msgs[0].angle_min + 1.5708) < 1e-3 and abs(msgs[0].time_increment) > 0  # per-beam times kept
