"""Routes: several goals in one run, the map and node memory carried from leg to leg, a row per leg."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from explorer.route import parse_route
from p3dx_driver.errors import ConfigError

CLI = [sys.executable, "-c", "from explorer.cli import main; main()"]
#: simple_rooms' default start (world frame), and two goals near it, in the world's frame.
START = (-6.875, -4.825)
GOALS = [(-0.875, -2.825), (-3.5, -2.0)]


def test_a_route_file_gives_its_goals_in_order() -> None:
    route = parse_route("# two stops\ngoals:\n  - [12, -3]\n  - [20.5, 4]\nreturn_home: true\n", Path("r.yaml"))
    assert route.goals == ((12.0, -3.0), (20.5, 4.0)) and route.return_home


@pytest.mark.parametrize("text, needle", [
    ("goals:\n  - [1, 2]\n  - [3]\n", "line 3"),
    ("goals:\n  - [1, 2]\n  - [north, 2]\n", "line 3"),
    ("goals:\n  - [1, .nan]\n", "line 2"),
    ("goals: []\n", "no 'goals' list"),
    ("goal:\n  - [1, 2]\n", "unknown key"),
    ("goals: [1, 2\n", "not valid YAML"),
    ("goals:\n  - [1, 2]\nreturn_home: maybe\n", "line 3"),
])
def test_a_malformed_route_is_refused_naming_its_line(text: str, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        parse_route(text, Path("r.yaml"))


def test_two_goals_and_home_in_lockstep_each_leg_reached_with_a_row_each(tmp_path: Path) -> None:
    args = ["--emulator", "--world", "simple_rooms"]
    for g in GOALS:
        args += ["--goal", str(g[0]), str(g[1])]
    proc = subprocess.run([*CLI, *args, "--return-home", "--report", str(tmp_path)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] == "reached" and summary["reason"] == "all 3 goals reached"
    assert [leg["outcome"] for leg in summary["legs"]] == ["reached"] * 3
    assert np.allclose(summary["goals_world_frame"], [GOALS[0], GOALS[1], START])
    # The last leg is home: the start pose, (0, 0) in the mission's frame; the truth agrees.
    assert summary["goal_map_frame"] == pytest.approx([0.0, 0.0], abs=1e-9)
    final = summary["final_position"]
    assert math.hypot(*final) < 0.6 and summary["collisions"] == 0
    # Distances add up leg by leg, with no jump between legs: the odometry total against the truth's.
    assert abs(summary["distance_m"] - sum(leg["distance_m"] for leg in summary["legs"])) < 0.05
    assert summary["distance_m"] < 1.2 * summary["truth_distance_m"]
    assert proc.stdout.count("goal ") >= 3


def test_a_route_file_with_a_bad_goal_is_one_line_before_the_robot_moves(tmp_path: Path) -> None:
    route = tmp_path / "route.yaml"
    route.write_text("goals:\n  - [1.0, 2.0]\n  - [3.0, east]\n")
    proc = subprocess.run([*CLI, "--emulator", "--route", str(route), "--report", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1 and "line 3" in lines[0], proc.stderr
    assert not (tmp_path / "run" / "summary.json").exists()
