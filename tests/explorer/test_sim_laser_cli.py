"""``p3dx-explore --laser sim``: a mission on the laser and truth that MobileSim/AMRISim send on the robot
link, against our emulator, which speaks the same packets: in lockstep, and over TCP as a simulator serves."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from p3dx_driver.lasers.sim_laser import NO_SIM_LASER

CLI = [sys.executable, "-m", "explorer.cli"]
EMULATOR = [sys.executable, "-m", "p3dx_driver.emulator.cli"]


def scans_and_truth(bag: Path) -> tuple[list[int], int]:
    with AnyReader([bag]) as reader:
        scans = [c for c in reader.connections if c.topic == "/scan"]
        beams = [len(reader.deserialize(raw, c.msgtype).ranges) for c, _, raw in reader.messages(connections=scans)]
        truth = sum(c.msgcount for c in reader.connections if c.topic == "/ground_truth/odom")
    return beams, truth


def test_a_dry_run_on_the_robot_links_laser_reaches_its_goal(tmp_path: Path) -> None:
    proc = subprocess.run([*CLI, "--emulator", "--laser", "sim", "--world", "simple_rooms", "--goal", "-0.875", "-2.825",
                           "--time-limit", "120", "--report", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success"] and summary["collisions"] == 0 and summary["truth_source"] == "emulator"
    beams, truth = scans_and_truth(tmp_path / "bag")
    assert len(beams) > 50 and set(beams) == {181} and truth > 50  # the LMS200's 180 deg at 1 deg, every scan


def test_a_mission_over_tcp_takes_its_truth_from_simstat(tmp_path: Path) -> None:
    server = subprocess.Popen([*EMULATOR, "--tcp", "0", "--world", "simple_rooms"], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    try:
        line = server.stdout.readline()  # type: ignore[union-attr]
        url = line.split(" on ")[-1].strip()
        assert url.startswith("tcp://127.0.0.1:"), line
        proc = subprocess.run([*CLI, "--port", url, "--laser", "sim", "--goal", "3", "0", "--time-limit", "60",
                               "--report", str(tmp_path)], capture_output=True, text=True, timeout=120)
    finally:
        server.terminate()
        server.communicate(timeout=10)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success"] and summary["truth_source"].startswith("simulator SIMSTAT")
    assert summary["collisions_source"] == "bumpers_and_stalls"  # a pose-only truth knows no contacts
    assert "truth_rmse_m" in summary, proc.stdout
    assert 0 < summary["truth_rmse_m"] < 0.2 and np.isfinite(summary["truth_final_error_m"])
    beams, truth = scans_and_truth(tmp_path / "bag")
    assert set(beams) == {181} and truth > 20


def test_a_robot_whose_link_carries_no_laser_is_told_in_one_line(tmp_path: Path) -> None:
    proc = subprocess.run([*CLI, "--port", "lockstep://", "--laser", "sim", "--goal", "1", "0", "--report", str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [f"p3dx-explore: error: {NO_SIM_LASER}"]


def test_a_real_time_dry_run_stops_the_robot_before_its_servers_go(tmp_path: Path) -> None:
    proc = subprocess.run([*CLI, "--emulator", "--realtime", "--laser", "sim", "--world", "simple_rooms", "--goal", "-3.875",
                           "-4.825", "--time-limit", "60", "--report", str(tmp_path)], capture_output=True, text=True,
                          timeout=180)
    assert proc.returncode == 0, proc.stderr
    assert "could not send the stop sequence" not in proc.stderr  # the pty was still served at close
    assert json.loads((tmp_path / "summary.json").read_text())["success"]
