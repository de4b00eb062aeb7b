"""``p3dx-explore --emulator`` end to end: bytes to decisions to bag and report, with the shipped model."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

CLI = [sys.executable, "-m", "explorer.cli"]


def test_dry_run_reaches_the_embedded_goal_and_logs_everything(tmp_path: Path) -> None:
    proc = subprocess.run([*CLI, "--emulator", "--report", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success"] is True
    assert summary["collisions"] == 0 and summary["collisions_source"] == "ground_truth"
    with AnyReader([tmp_path / "bag"]) as reader:
        topics = {c.topic for c in reader.connections}
        assert {"/scan", "/odom", "/tf", "/tf_static", "/cmd_vel", "/map", "/goal_pose", "/ground_truth/odom"} <= topics
        scans = [c for c in reader.connections if c.topic == "/scan"]
        first = next(reader.messages(connections=scans))
        assert reader.deserialize(first[2], first[0].msgtype).header.frame_id == "laser"
    from mcap.reader import make_reader

    (mcap_file,) = (tmp_path / "bag").glob("*.mcap")
    with open(mcap_file, "rb") as f:
        header = make_reader(f).get_header()
        assert header.profile == "ros2"
    assert (tmp_path / "map.yaml").exists() and (tmp_path / "report.png").stat().st_size > 10_000


def test_ctrl_c_stops_the_robot_and_finalises_the_bag(tmp_path: Path) -> None:
    proc = subprocess.Popen([*CLI, "--emulator", "--world", "procedural:9", "--report", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (tmp_path / "bag").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # let it drive a little
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert "Traceback" not in err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] in ("interrupted", "reached")
    with AnyReader([tmp_path / "bag"]) as reader:  # finalised: opens without recovery
        assert reader.message_count > 0


@pytest.mark.parametrize("args, needle", [
    (["--emulator", "--goal", "1", "nan"], "finite"),
    (["--emulator", "--model", "/nonexistent.onnx"], "missing"),
    (["--port", "/dev/ttyNOPE", "--goal", "1", "1"], "--laser"),
    (["--port", "/dev/ttyNOPE", "--laser", "rplidar:/dev/ttyNOPE2", "--goal", "1", "1"], "no such port"),
    (["--emulator", "--strategy", "greedy"], "strategy"),
])
def test_bad_input_is_one_line(tmp_path: Path, args: list[str], needle: str) -> None:
    proc = subprocess.run([*CLI, *args, "--report", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert needle in proc.stderr.strip().splitlines()[-1]
