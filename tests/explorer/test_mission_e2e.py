"""Mission runtime end to end: ``p3dx-explore --emulator`` as a user runs it, then its bag as a user reads it.

1. A lockstep run in a small map_server world whose straight line to the goal runs into a dead end reaches
   the goal with the shipped model, without a ground-truth collision, and its bag reads back the same
   through rosbags and through the independent ``mcap`` reader.
2. A run killed with SIGKILL mid-flight leaves a bag that ``p3dx-bag-recover`` makes readable, losing at
   most about the last second (README, "Bags, recovery and the run report"), for MCAP and ROS 1 bags.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap, save_map

CLI = [sys.executable, "-m", "explorer.cli"]
_SCRIPT = Path(sys.executable).with_name("p3dx-bag-recover")
#: The documented recovery command (the installed console script; the module where it is not installed).
RECOVER = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "explorer.bag.recover_cli"]

# ---------------------------------------------------------------------------------------------- the trap
RES = 0.05
WORLD_W, WORLD_H = 8.0, 6.0
#: A U-shaped cul-de-sac between start and goal, its mouth facing the start: arms along x from MOUTH_X to
#: BACK_X at y = ARM_LO and ARM_HI, closed by a back wall at BACK_X. Walls are 0.1 m thick.
MOUTH_X, BACK_X = 2.5, 5.0
ARM_LO, ARM_HI = 1.9, 4.1
WALL = 0.1
#: World start pose (facing +x, straight into the mouth) and the goal in the start frame (x ahead, y left);
#: the command line takes the goal in the world's frame (:func:`_goal_world`).
START = (1.0, 3.0, 0.0)
GOAL = (6.0, 0.0)
ROBOT_CLEARANCE_M = 0.3
TOPICS = ("/scan", "/odom", "/tf", "/tf_static", "/cmd_vel", "/map", "/goal_pose", "/ground_truth/odom")


def _cells(m: float) -> int:
    return int(round(m / RES))


def trap_world(stem: Path) -> Path:
    """An 8 m x 6 m walled room with the cul-de-sac; written as map_server YAML + PGM. Returns the YAML."""
    grid = np.full((_cells(WORLD_H), _cells(WORLD_W)), FREE, dtype=np.int8)  # row 0 is the bottom (y = 0)
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    t = _cells(WALL)
    x0, x1, y0, y1 = _cells(MOUTH_X), _cells(BACK_X), _cells(ARM_LO), _cells(ARM_HI)
    grid[y0:y0 + t, x0:x1 + t] = OCCUPIED  # lower arm
    grid[y1 - t:y1, x0:x1 + t] = OCCUPIED  # upper arm
    grid[y0:y1, x1:x1 + t] = OCCUPIED  # back wall: the dead end
    yaml_path, _ = save_map(stem, OccupancyMap(grid, RES, (0.0, 0.0, 0.0)))
    return yaml_path


def _goal_world() -> tuple[float, float]:
    c, s = math.cos(START[2]), math.sin(START[2])
    return START[0] + c * GOAL[0] - s * GOAL[1], START[1] + s * GOAL[0] + c * GOAL[1]


@pytest.fixture(scope="module")
def trap_yaml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return trap_world(tmp_path_factory.mktemp("world") / "trap")


def test_the_world_is_a_trap_for_going_straight_but_solvable(trap_yaml: Path) -> None:
    """Guards the scenario itself: the straight line hits the back wall from inside the pocket, a robot
    driving straight at the goal is boxed in on three sides, and there is a way round."""
    from scipy import ndimage

    from p3dx_driver.sim.world_spec import load_world

    world = load_world(str(trap_yaml))
    m = world.static_map
    gx, gy = _goal_world()
    line = np.linspace((START[0], START[1]), (gx, gy), 400)
    iy, ix = m.world_to_cell(line).T
    blocked = m.occupied_mask[iy, ix]
    assert blocked.any(), "the straight line to the goal must be blocked"
    assert line[blocked][:, 0].min() == pytest.approx(BACK_X, abs=RES), "blocked by the back wall, inside the pocket"
    # solvable with the robot's clearance
    free = world.traversable(ROBOT_CLEARANCE_M)
    labels, _ = ndimage.label(free)
    cell = lambda xy: tuple(m.world_to_cell(np.array(xy)))  # noqa: E731
    start_label, goal_label = labels[cell(START[:2])], labels[cell((gx, gy))]
    assert start_label != 0 and start_label == goal_label
    # a dead end: with its mouth shut, the pocket's inside (where going straight leads) no longer reaches the goal
    pocket = ((MOUTH_X + BACK_X) / 2, (ARM_LO + ARM_HI) / 2)
    assert labels[cell(pocket)] == goal_label
    shut = free.copy()
    shut[_cells(ARM_LO):_cells(ARM_HI), _cells(MOUTH_X):_cells(MOUTH_X + WALL)] = False
    shut_labels, _ = ndimage.label(shut)
    assert shut_labels[cell(pocket)] != 0 and shut_labels[cell(pocket)] != shut_labels[cell((gx, gy))]


# ---------------------------------------------------------------------------------------------- helpers
def _counts_rosbags(path: Path) -> Counter[str]:
    """Messages per topic, every one read (and the first of each topic decoded) through rosbags."""
    counts: Counter[str] = Counter()
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            if counts[conn.topic] == 0:
                reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] += 1
        assert sum(counts.values()) == reader.message_count
    return counts


def _counts_mcap(path: Path) -> Counter[str]:
    """Messages per topic through the independent ``mcap`` reader (the file inside the bag directory)."""
    from mcap.reader import make_reader

    (mcap_file,) = path.glob("*.mcap")
    counts: Counter[str] = Counter()
    with mcap_file.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        for _, channel, message in reader.iter_messages():
            assert message.data
            counts[channel.topic] += 1
        summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None  # finalised: summary and statistics present
    by_channel = summary.statistics.channel_message_counts
    stats: Counter[str] = Counter()
    for cid, ch in summary.channels.items():
        stats[ch.topic] += by_channel.get(cid, 0)
    assert +stats == +counts, "the summary's statistics agree with the messages"
    return counts


def _times(path: Path, topic: str) -> list[int]:
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return [t for _, t, _ in reader.messages(connections=conns)]


def _truth_poses(path: Path) -> np.ndarray:
    """(N, 3) x, y, yaw of ``/ground_truth/odom`` as logged."""
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == "/ground_truth/odom"]
        poses = []
        for conn, _, raw in reader.messages(connections=conns):
            pose = reader.deserialize(raw, conn.msgtype).pose.pose
            poses.append((pose.position.x, pose.position.y, 2 * math.atan2(pose.orientation.z, pose.orientation.w)))
    return np.array(poses)


def _in_start_frame(poses: np.ndarray) -> np.ndarray:
    """Poses relative to the first one (x ahead, y left of it)."""
    x0, y0, th0 = poses[0]
    c, s = math.cos(th0), math.sin(th0)
    dx, dy = poses[:, 0] - x0, poses[:, 1] - y0
    return np.stack([c * dx + s * dy, -s * dx + c * dy, poses[:, 2] - th0], axis=1)


# ---------------------------------------------------------------------------------------------- 1. the trap
@pytest.fixture(scope="module")
def trap_run(trap_yaml: Path,
             tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """One lockstep run of the shipped model in the trap world, the real CLI as a subprocess."""
    run = tmp_path_factory.mktemp("trap_run") / "run"
    cmd = [*CLI, "--emulator", "--world", str(trap_yaml), "--start", *map(str, START), "--goal", *map(str, _goal_world()),
           "--report", str(run), "--time-limit", "120"]
    return run, subprocess.run(cmd, capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_lockstep_run_round_the_dead_end_reaches_the_goal_and_its_bag_reads_back(
        trap_run: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    run, proc = trap_run
    assert proc.returncode == 0, f"report: {run / 'report.png'}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["success"] is True and summary["outcome"] == "reached"
    assert summary["collisions_source"] == "ground_truth"
    assert summary["collisions"] == 0 and summary["emulator_collisions"] == 0, summary

    bag = run / "bag"
    rb, mc = _counts_rosbags(bag), _counts_mcap(bag)
    assert rb == mc, "rosbags and mcap disagree on what the bag holds"
    missing = [t for t in TOPICS if rb[t] == 0]
    assert not missing, f"topics without messages: {missing} (have {dict(rb)})"
    assert rb["/ground_truth/collisions"] == 0  # the bag agrees with the report
    assert rb["/tf_static"] == 1 and rb["/goal_pose"] == 1

    # the truth from the bag, taken relative to its first sample (the start frame, as the report does): it
    # went round an arm of the pocket (whether or not it first went in and backed out), and truly ended at
    # the goal, not only by the EKF's reckoning
    truth = _in_start_frame(_truth_poses(bag))
    arm_half = (ARM_HI - ARM_LO) / 2
    alongside = (truth[:, 0] > MOUTH_X - START[0]) & (truth[:, 0] < BACK_X - START[0])
    assert (np.abs(truth[alongside, 1]) > arm_half + WALL).any(), "never passed alongside the pocket"
    assert np.hypot(*(truth[-1, :2] - np.array(GOAL))) <= 0.5 + 0.3, truth[-1]
    assert (run / "report.png").stat().st_size > 10_000


def test_ground_truth_in_the_bag_is_in_the_map_frame(trap_run: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    run, proc = trap_run
    assert proc.returncode == 0, proc.stderr
    truth = _truth_poses(run / "bag")
    # the map frame is the start frame (REP-105): the true pose starts at the origin, like /odometry/filtered
    np.testing.assert_allclose(truth[0], (0.0, 0.0, 0.0), atol=0.05)
    assert np.hypot(*(truth[-1, :2] - np.array(GOAL))) <= 0.5 + 0.3, truth[-1]


# ---------------------------------------------------------------------------------------------- 2. SIGKILL
#: Growths of the bag file to see before the kill (each a periodic flush; a ROS 1 bag's header counts as
#: one), and where in the flush period to kill (s after the last growth).
FLUSHES_BEFORE_KILL = 3
KILL_AFTER_FLUSH_S = 0.6
#: README: "the bag loses at most about the last second" (flush period 1 s), plus a scan's acquisition
#: latency and a slow cycle's worth of slack.
MAX_LOSS_S = 1.6


def _run_and_kill(trap_yaml: Path, run: Path, bag: Path, storage: Path, fmt: str) -> int:
    """Start a realtime run, wait (polling the file) for its periodic flushes, SIGKILL it; the kill's wall
    time in ns (the bag's clock in a realtime run: the first stamp is mapped to the wall time)."""
    cmd = [*CLI, "--emulator", "--realtime", "--world", str(trap_yaml), "--start", *map(str, START), "--goal",
           *map(str, _goal_world()), "--report", str(run), "--bag", str(bag), "--bag-format", fmt, "--time-limit", "60"]
    log_path = run.with_name(run.name + ".stderr")
    with log_path.open("w") as log:  # a file, not a pipe: a chatty child can never block on a full pipe
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log)
    try:
        sizes = [0]
        last_growth = 0.0
        deadline = time.monotonic() + 120.0  # generous: start-up alone can take seconds on a loaded machine
        while True:
            assert proc.poll() is None, f"the run ended before it was killed: {log_path.read_text()[-2000:]}"
            assert time.monotonic() < deadline, f"the bag never grew past {FLUSHES_BEFORE_KILL} flushes: {sizes}"
            size = storage.stat().st_size if storage.exists() else 0
            now = time.monotonic()
            if size > sizes[-1]:
                sizes.append(size)
                last_growth = now
            if len(sizes) > FLUSHES_BEFORE_KILL and now - last_growth >= KILL_AFTER_FLUSH_S:
                break
            time.sleep(0.02)
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:  # only the process this test started
            proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    return kill_ns


def _recover(bag: Path) -> Path:
    proc = subprocess.run([*RECOVER, str(bag), "--list"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    first = proc.stdout.splitlines()[0]
    assert first.startswith("recovered: "), proc.stdout
    out = Path(first.split(": ", 1)[1])
    assert out != bag and out.exists()
    assert "/scan" in proc.stdout and "/odom" in proc.stdout
    return out


def _check_recovered(out: Path, kill_ns: int) -> Counter[str]:
    counts = _counts_rosbags(out)
    assert counts["/scan"] > 0 and counts["/odom"] > 0 and counts["/tf_static"] == 1, dict(counts)
    # The run's control cycles start with its first scan, and /odom and /scan with them. The laser's start
    # before that (seconds, on a loaded machine) lies between the bag's /tf_static and the first cycle,
    # so the start is judged from the first cycle: a first chunk lost takes /tf_static with it (counted
    # above), and a later one leaves a hole (below).
    first_cycle = min(_times(out, "/odom")[0], _times(out, "/scan")[0])
    for topic, period_s in (("/scan", 0.1), ("/odom", 0.1)):
        times = _times(out, topic)
        assert times == sorted(times)
        gaps = np.diff(times) / 1e9
        assert gaps.max() < 5 * period_s, f"{topic}: a hole of {gaps.max():.2f} s in the recovered bag"
        assert (times[0] - first_cycle) / 1e9 < 1.0, f"{topic}: the start of the run is missing"
        lost = (kill_ns - times[-1]) / 1e9
        assert -0.2 < lost <= MAX_LOSS_S, f"{topic}: the last {lost:.2f} s before the kill are lost"
        covered = (times[-1] - times[0]) / 1e9
        assert len(times) >= 0.7 * covered / period_s, f"{topic}: {len(times)} messages over {covered:.1f} s"
    return counts


@pytest.mark.slow
def test_sigkill_mid_run_leaves_a_bag_that_recovers_to_all_but_the_last_second(trap_yaml: Path,
                                                                               tmp_path: Path) -> None:
    bag = tmp_path / "killed"
    kill_ns = _run_and_kill(trap_yaml, tmp_path / "run", bag, bag / "killed.mcap", "mcap")
    assert not (bag / "metadata.yaml").exists()  # it really was cut short
    with pytest.raises(Exception):
        _counts_rosbags(bag)  # unreadable as it lies
    out = _recover(bag)
    assert out == tmp_path / "killed_recovered"
    counts = _check_recovered(out, kill_ns)
    assert _counts_mcap(out) == counts


@pytest.mark.slow
def test_sigkill_mid_run_ros1_bag_recovers_too(trap_yaml: Path, tmp_path: Path) -> None:
    bag = tmp_path / "killed.bag"
    kill_ns = _run_and_kill(trap_yaml, tmp_path / "run", bag, bag, "ros1")
    out = _recover(bag)
    assert out == tmp_path / "killed_recovered.bag"
    _check_recovered(out, kill_ns)


def test_default_ros1_bag_of_a_run_opens_and_is_recoverable(trap_yaml: Path, tmp_path: Path) -> None:
    from explorer.bag import recover_bag

    run = tmp_path / "run"
    proc = subprocess.run([*CLI, "--emulator", "--world", str(trap_yaml), "--start", *map(str, START), "--goal",
                           *map(str, _goal_world()), "--report", str(run), "--bag-format", "ros1", "--time-limit", "120"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    bag = Path(json.loads((run / "summary.json").read_text())["bag"])
    assert _counts_rosbags(bag)["/scan"] > 0
    assert recover_bag(bag) == bag  # finalised: the recovery command sees it as readable
