"""``p3dx-replay``: a recorded emulator run, its SIPs and scans fed back through the mission, reproduces the
recorded decisions cycle by cycle, and does so every time; a bag that lacks what a replay needs is named."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from explorer.bag import BagLogger

CLI = [sys.executable, "-c", "from explorer.cli import main; main()"]
REPLAY = [sys.executable, "-c", "from explorer.replay_cli import main; main()"]


@pytest.fixture(scope="module", params=["hokuyo", "rplidar"])
def recorded(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    """(laser, run directory) of a dry run with the Hokuyo (evenly spaced beams: a LaserScan holds them
    exactly) or the RPLIDAR (uneven beams, logged exactly beside each /scan on /p3dx/scan_beams)."""
    run = tmp_path_factory.mktemp("run")
    proc = subprocess.run([*CLI, "--emulator", "--world", "simple_rooms", "--laser", request.param, "--report", str(run)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    with AnyReader([run / "bag"]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts.get("/p3dx/scan_beams", 0) == (counts["/scan"] if request.param == "rplidar" else 0)
    return request.param, run


def test_a_replay_reproduces_the_recorded_decisions_and_is_deterministic(recorded: tuple[str, Path],
                                                                         tmp_path: Path) -> None:
    """Each laser's bag replays the same throughout; the Hokuyo's is replayed twice, to the same report.
    (A replay that matches the recording decision for decision is deterministic in its decisions
    already; the second run checks the whole report, which a second laser would not add to.)"""
    laser, run = recorded
    outs = []
    for k in range(2 if laser == "hokuyo" else 1):
        out = tmp_path / f"replay{k}"
        proc = subprocess.run([*REPLAY, str(run / "bag"), "--report", str(out)], capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == 0, proc.stderr
        assert "the same throughout" in proc.stdout, proc.stdout
        outs.append(json.loads((out / "replay.json").read_text()))
    assert all(out == outs[0] for out in outs)  # deterministic
    comparison = outs[0]
    assert comparison["first_difference"] is None and comparison["compared"] > 100
    live = json.loads((run / "summary.json").read_text())
    again = json.loads((tmp_path / "replay0" / "summary.json").read_text())
    assert again["outcome"] == live["outcome"] == "reached"  # the replayed mission claims the same arrival


def test_a_bag_without_scans_or_sips_is_named_in_one_line(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    logger = BagLogger(bag, epoch_offset_ns=0).open()
    logger.goal(0.0, (1.0, 2.0))
    logger.cmd_vel(0.1, (0.2, 0.0))
    logger.close()
    proc = subprocess.run([*REPLAY, str(bag)], capture_output=True, text=True, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1 and "/p3dx/sip or /scan" in lines[0], proc.stderr


def test_a_path_that_is_not_a_bag_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "notabag").mkdir()
    proc = subprocess.run([*REPLAY, str(tmp_path / "notabag")], capture_output=True, text=True, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1 and "not a readable bag" in lines[0], proc.stderr
