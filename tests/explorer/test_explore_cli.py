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


@pytest.fixture(scope="module")
def dry_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess, Path, Path]:
    """(process, working directory, run directory) of the README's first command, ``p3dx-explore
    --emulator`` with no other option, run in an empty working directory: every check of a default dry
    run reads this one run."""
    work = tmp_path_factory.mktemp("work")
    proc = subprocess.run([*CLI, "--emulator"], cwd=work, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (run,) = (work / "runs").iterdir()
    return proc, work, run


def test_dry_run_reaches_the_embedded_goal_and_logs_everything(
        dry_run: tuple[subprocess.CompletedProcess, Path, Path]) -> None:
    proc, work, run = dry_run
    summary = json.loads((run / "summary.json").read_text())
    assert summary["success"] is True
    assert summary["collisions_source"] == "ground_truth"
    assert summary["goal_frame"].startswith("map") and len(summary["goal_world_frame"]) == 2  # both frames
    shown = run.relative_to(work)  # printed as the user gave it: relative to the working directory
    assert f"report: {shown}/" in proc.stdout and f"bag:    {shown / 'bag'}" in proc.stdout, proc.stdout
    with AnyReader([run / "bag"]) as reader:
        topics = {c.topic for c in reader.connections}
        assert {"/scan", "/odom", "/tf", "/tf_static", "/cmd_vel", "/map", "/goal_pose", "/ground_truth/odom"} <= topics
        logged = sum(c.msgcount for c in reader.connections if c.topic == "/ground_truth/collisions")
        assert summary["collisions"] == logged  # the report and the bag agree on the emulator's truth
        scans = [c for c in reader.connections if c.topic == "/scan"]
        first = next(reader.messages(connections=scans))
        assert reader.deserialize(first[2], first[0].msgtype).header.frame_id == "laser"
    from mcap.reader import make_reader

    (mcap_file,) = (run / "bag").glob("*.mcap")
    with open(mcap_file, "rb") as f:
        header = make_reader(f).get_header()
        assert header.profile == "ros2"
    assert (run / "map.yaml").exists() and (run / "report.png").stat().st_size > 10_000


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


def test_a_run_writes_nothing_outside_its_run_directory(dry_run: tuple[subprocess.CompletedProcess, Path, Path]) -> None:
    """The default run directory (runs/<timestamp> under the working directory) holds the report and the
    bag; nothing else appears in the working directory."""
    _, work, run = dry_run
    assert [p.name for p in work.iterdir()] == ["runs"]
    assert run.parent == work / "runs"
    assert {p.name for p in run.iterdir()} <= {"summary.json", "summary.txt", "report.png", "map.yaml", "map.pgm", "bag"}


@pytest.mark.parametrize("args, needle", [
    (["--emulator", "--goal", "1", "nan"], "finite"),
    (["--emulator", "--model", "/nonexistent.onnx"], "missing"),
    (["--port", "/dev/ttyNOPE", "--goal", "1", "1"], "--laser"),
    (["--port", "/dev/ttyNOPE", "--laser", "rplidar:/dev/ttyNOPE2", "--goal", "1", "1"], "no such port"),
    (["--emulator", "--strategy", "greedy"], "strategy"),
    (["--emulator", "--goal", "1"], "--goal"),  # command-line mistakes: one line too
    (["--emulator", "--config", "/nonexistent.toml"], "cannot read"),
    (["--emulator", "--vmax", "3"], "--vmax"),
    (["--emulator", "--world", "simple_rooms", "--goal", "100", "0"], "outside the world's map"),
])
def test_bad_input_is_one_line(tmp_path: Path, args: list[str], needle: str) -> None:
    proc = subprocess.run([*CLI, *args, "--report", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("p3dx-explore: error:") and needle in lines[0], proc.stderr


@pytest.mark.parametrize("toml, needle", [
    ("vmax = 5.0", "--vmax"),  # outside the policy's range
    ("min_battery = 3.0", "--min-battery"),  # no 12 V lead-acid battery reads that
    ("estop_wait = -1", "--estop-wait"),
    ('goal = "north"', "--goal"),
    ("goal = [1.0, 2.0", "not valid TOML"),
    ("speed = 0.3", "unknown option"),
])
def test_a_config_file_value_out_of_its_range_is_one_line(tmp_path: Path, toml: str, needle: str) -> None:
    config = tmp_path / "run.toml"
    config.write_text(toml + "\n")
    proc = subprocess.run([*CLI, "--emulator", "--config", str(config), "--report", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1 and needle in lines[0], proc.stderr
    assert not (tmp_path / "run" / "summary.json").exists()  # refused before the robot moved


def test_scanner_that_never_answers_fails_clearly_and_leaves_the_robot_stopped(tmp_path: Path) -> None:
    import os
    import pty

    master, slave = pty.openpty()
    try:
        t0 = time.monotonic()
        proc = subprocess.run([*CLI, "--port", "lockstep://", "--laser", f"rplidar:{os.ttyname(slave)}", "--goal", "1", "0",
                               "--report", str(tmp_path)], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 1 and "Traceback" not in proc.stderr
        assert "RPLIDAR" in proc.stderr.strip().splitlines()[-1]
        assert time.monotonic() - t0 < 15
    finally:
        os.close(master)
        os.close(slave)


def test_goal_in_a_closed_room_ends_unreachable(tmp_path: Path) -> None:
    """The robot explores what it can reach, then says the goal is unreachable, instead of looping forever."""
    import numpy as np

    from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap, save_map

    grid = np.full((80, 120), FREE, dtype=np.int8)  # 6 m x 4 m
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    grid[:, 80] = OCCUPIED  # a wall with no door: the right third is sealed off
    yaml_path, _ = save_map(tmp_path / "sealed", OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)))
    config = tmp_path / "run.toml"
    config.write_text(f'world = "{yaml_path}"\nstart = [1.0, 2.0, 0.0]\ngoal = [5.5, 2.0]\ntime_limit = 600\n')
    proc = subprocess.run([*CLI, "--emulator", "--config", str(config), "--report", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["outcome"] == "unreachable" and summary["collisions"] == 0


@pytest.mark.parametrize("period_s, phase_s", [(0.1, 0.0), (0.2, 0.15), (0.3, 0.05), (1.3, 0.7)])
def test_the_map_is_logged_every_second_whatever_rate_and_phase_the_cycles_run_at(period_s: float,
                                                                                  phase_s: float) -> None:
    from explorer.cli import _Periodic

    due = _Periodic(1.0)
    stamps = [phase_s + period_s * k for k in range(int(60 / period_s))]
    logged = [t for t in stamps if due(t)]
    gaps = [b - a for a, b in zip(logged, logged[1:])]
    assert logged[0] == stamps[0] and min(gaps) >= 1.0 - 1e-9 and max(gaps) < 1.0 + period_s + 1e-9
