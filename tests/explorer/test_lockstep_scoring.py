"""A lockstep run is judged on the truth read back from its bag: the bag-based record agrees with the
emulator's own in-memory truth, ``truth_path`` is the true trajectory in the world frame, and a campaign
that keeps bags finds each run's bag, named after it, with its ``/ground_truth/odom``."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from explorer.bag import iter_topics
from explorer.campaign import RunSpec, load_world, run_spec
from explorer.lockstep_run import REACHED_M, TRUTH_PATH_STEP_M, Flight, fly, judge, read_truth, run_task
from explorer.policy.onnx_policy import OnnxPolicy


@pytest.fixture(scope="module")
def policy() -> OnnxPolicy:
    return OnnxPolicy()


@pytest.fixture(scope="module")
def flown(policy: OnnxPolicy, tmp_path_factory: pytest.TempPathFactory) -> tuple[Flight, dict, dict]:
    """Task 1 of the dev world simple_rooms (11 m, about 25 s of robot time), flown and judged."""
    world, tasks = load_world("dev", "simple_rooms")
    flight = fly(world, tasks[1], "idle", policy, tmp_path_factory.mktemp("bag") / "run", time_limit_s=120.0)
    return flight, tasks[1], judge(flight, tasks[1], read_truth(flight.bag))


def test_the_bag_record_agrees_with_the_emulators_own_truth(flown: tuple[Flight, dict, dict]) -> None:
    flight, task, record = flown
    emulator = flight.site.robot
    # every SIP's truth, then where the robot came to rest after the last one (it stops as the link closes)
    xy = np.array([(s.x, s.y) for s in emulator.ground_truth] + [emulator.true_pose[:2]])
    length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    miss = math.hypot(emulator.true_pose[0] - task["goal"][0], emulator.true_pose[1] - task["goal"][1])
    assert record["reached"] == (flight.result.success and miss <= REACHED_M) and record["reached"], record
    assert record["path_m"] == pytest.approx(length, abs=0.01)
    assert record["truth_to_goal_m"] == pytest.approx(miss, abs=0.01)
    assert record["collisions"] == emulator.collisions


def test_truth_path_is_the_true_trajectory_in_the_world_frame(flown: tuple[Flight, dict, dict]) -> None:
    flight, task, record = flown
    path = np.array(record["truth_path"])
    emulator = flight.site.robot
    assert path[0] == pytest.approx(task["start"], abs=0.01)
    assert path[-1] == pytest.approx(emulator.true_pose[:2], abs=0.01)
    steps = np.hypot(*np.diff(path, axis=0).T)
    assert (steps[:-1] >= TRUTH_PATH_STEP_M - 0.01).all()
    # every kept point lies on the emulator's own trajectory
    xy = np.array([(s.x, s.y) for s in emulator.ground_truth] + [emulator.true_pose[:2]])
    nearest = np.min(np.hypot(xy[None, :, 0] - path[:, None, 0], xy[None, :, 1] - path[:, None, 1]), axis=1)
    assert nearest.max() <= 0.01
    assert len(path) >= record["path_m"] / 0.5  # thinned, not emptied


def test_a_campaign_keeps_the_bag_named_after_the_run(tmp_path: Path) -> None:
    spec = RunSpec("dev", "simple_rooms", 1, "idle", seed=2, time_limit_s=3.0)
    record = run_spec(spec, keep_bags=tmp_path)
    assert not record["failed"], record
    bag = tmp_path / "dev-simple_rooms-task1-idle-seed2"
    assert record["bag"] == str(bag)
    topics = dict(iter_topics(bag))
    assert topics.get("/ground_truth/odom", 0) >= 25  # 3 s at 10 Hz
    assert "/odometry/filtered" in topics and "/goal_pose" in topics


def test_without_bag_dir_the_bag_is_deleted_after_scoring(policy: OnnxPolicy, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    world, tasks = load_world("dev", "simple_rooms")
    record = run_task(world, tasks[1], "idle", policy, time_limit_s=2.0)
    assert record["bag"] is None and record["path_m"] >= 0.0 and record["truth_path"]
    assert list(tmp_path.iterdir()) == []
