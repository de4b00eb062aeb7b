"""The scan's test for movers (:func:`explorer.movers.seen_through_earlier`), on scans the emulator's own
ray caster casts in bundled and generalisation worlds: walls never pass it, however the robot moves
between the two scans; a walker coming toward the robot or across its view does."""

from __future__ import annotations

import math

import numpy as np
import pytest

from explorer.campaign import load_world
from explorer.movers import RecentScans, laser_pose_in_world, seen_through_earlier
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.sim.world import Person, World

ANGLES = np.linspace(-math.pi, math.pi, 720, endpoint=False)  # an RPLIDAR-like 0.5 deg ring
RANGE_MAX = 12.0


def _scan(world: World, laser_pose: tuple[float, float, float], stamp: float, noise: float = 0.0,
          rng: np.random.Generator | None = None) -> Scan:
    r = world.ranges(np.array(laser_pose), ANGLES, RANGE_MAX).astype(np.float64)
    if noise:
        assert rng is not None
        r = r + rng.normal(0.0, noise, r.shape)
    return Scan(stamp=stamp, angles=ANGLES, ranges=r, range_min=0.15, range_max=RANGE_MAX)


def _points(scan: Scan, laser_pose: tuple[float, float, float]) -> np.ndarray:
    v = scan.valid
    a, r = scan.angles[v] + laser_pose[2], scan.ranges[v]
    return np.stack([laser_pose[0] + r * np.cos(a), laser_pose[1] + r * np.sin(a)], axis=-1)


def _free_poses(world: World, n: int, rng: np.random.Generator) -> np.ndarray:
    grid = world.static_map
    free = np.argwhere(world.traversable(0.45))
    pick = free[rng.choice(len(free), n, replace=False)]
    xy = grid.origin[:2] + (pick[:, ::-1] + 0.5) * grid.resolution
    return np.column_stack([xy, rng.uniform(-math.pi, math.pi, n)])


@pytest.mark.parametrize("source, name", [("dev", "hospital_narrow"), ("dev", "cave"), ("gen", "building_7000029")])
@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_walls_are_never_seen_through_whatever_the_robot_did_in_between(source: str, name: str, noise: float) -> None:
    """Half a second of the fastest driving the supervisor allows (0.5 m/s ahead, or a 0.25 rad turn, or
    both), from 150 poses: not one wall return of the later scan passes."""
    world, _ = load_world(source, name)
    static = World.from_map(world.static_map)
    rng = np.random.default_rng(3)
    room = static.traversable(0.3)
    flagged = total = 0
    for x, y, yaw in _free_poses(static, 150, rng):
        step, turn = rng.choice([0.0, 0.25]), rng.choice([-0.25, 0.0, 0.25])
        after = (x + step * math.cos(yaw), y + step * math.sin(yaw), yaw + turn)
        if not room[tuple(static.static_map.world_to_cell(np.array(after[:2])))]:
            continue
        before_scan = _scan(static, (x, y, yaw), 0.0, noise, rng)
        after_scan = _scan(static, after, 0.5, noise, rng)
        flags = seen_through_earlier(_points(after_scan, after), before_scan, (x, y, yaw))
        flagged += int(flags.sum())
        total += len(flags)
    assert total > 50_000
    assert flagged == 0


def _with_walker(static: World, path: list[list[float]], speed: float) -> World:
    return World.from_map(static.static_map, people=(Person(path=np.array(path), speed=speed),))


def _walker_returns(world: World, t: float, laser_pose: tuple[float, float, float]) -> tuple[Scan, np.ndarray]:
    """A scan at time ``t`` and the mask of its returns that come from the walker."""
    snap = world.step(t)
    scan = _scan(snap, laser_pose, t)
    static = snap.ranges(np.array(laser_pose), ANGLES, RANGE_MAX, dynamic=False)
    on_walker = (scan.ranges < static - 0.05)[scan.valid]
    return scan, on_walker


@pytest.mark.parametrize("direction", ["head_on", "across"])
def test_a_walker_coming_toward_the_robot_or_across_its_view_is_seen_through(direction: str) -> None:
    """A person at 1 m/s, 1.5-3 m off: most of its returns lie where the scan half a second earlier saw
    through, and no wall return does. Standing still, it is not flagged."""
    world, _ = load_world("dev", "autolab")
    static = World.from_map(world.static_map)
    for x, y, yaw in _free_poses(static, 2000, np.random.default_rng(5)):  # 4 m clear ahead, 1.2 m each side
        ahead = static.ranges(np.array((x, y, yaw)), np.array([-0.6, -0.3, 0.0, 0.3, 0.6]), RANGE_MAX)
        if ahead.min() > 4.0:
            break
    else:
        pytest.fail("no open pose in autolab")
    c, s = math.cos(yaw), math.sin(yaw)
    if direction == "head_on":
        path = [[x + 3.5 * c, y + 3.5 * s], [x + 0.5 * c, y + 0.5 * s]]
    else:  # crossing 2 m ahead, right to left
        path = [[x + 2.0 * c + 1.0 * s, y + 2.0 * s - 1.0 * c], [x + 2.0 * c - 1.0 * s, y + 2.0 * s + 1.0 * c]]
    pose = (x, y, yaw)
    walking = _with_walker(static, path, 1.0)
    before, _ = _walker_returns(walking, 0.0, pose)
    after, on_walker = _walker_returns(walking, 0.6, pose)
    flags = seen_through_earlier(_points(after, pose), before, pose)
    assert on_walker.sum() >= 5
    assert flags[on_walker].mean() >= 0.5
    assert not flags[~on_walker].any()
    standing = _with_walker(static, path, 0.0)
    before, _ = _walker_returns(standing, 0.0, pose)
    after, on_walker = _walker_returns(standing, 0.6, pose)
    assert on_walker.sum() >= 5 and not seen_through_earlier(_points(after, pose), before, pose).any()


def test_recent_scans_compare_against_the_newest_scan_old_enough() -> None:
    world, _ = load_world("dev", "simple_rooms")
    pose = tuple(_free_poses(World.from_map(world.static_map), 1, np.random.default_rng(0))[0])
    recent = RecentScans(lookback_s=0.5)
    scans = [_scan(world, pose, 0.1 * k) for k in range(12)]
    first = recent.movers(scans[0], _points(scans[0], pose))
    assert first.shape == (int(scans[0].valid.sum()),) and not first.any()  # nothing to compare with yet
    for s in scans:
        recent.add(s, pose)
    assert recent._seen[0].scan.stamp == pytest.approx(0.6)  # the newest at least 0.5 s before 1.1 s
    assert laser_pose_in_world((1.0, 2.0, math.pi / 2), (0.1, 0.0, 0.0)) == pytest.approx((1.0, 2.1, math.pi / 2))


def test_in_a_mission_with_no_one_about_no_return_is_seen_through(monkeypatch: pytest.MonkeyPatch) -> None:
    """The mission's own use of the test, through the whole stack in lockstep: hospital_section task 3
    turns hard in its first seconds. Compared on the raw scans at the pose of the cycle that received
    them, dozens of wall returns a scan passed the test (the sweep's smear and its delivery lag); on the
    localiser's deskewed sweeps at their matched poses, none does."""
    from explorer.lockstep_run import run_task
    from explorer.policy.onnx_policy import OnnxPolicy

    flagged, compared = [], []
    movers = RecentScans.movers

    def counting(self: RecentScans, scan: Scan, points: np.ndarray) -> np.ndarray:
        out = movers(self, scan, points)
        flagged.append(int(out.sum()))
        compared.append(len(out))
        return out

    monkeypatch.setattr(RecentScans, "movers", counting)
    world, tasks = load_world("dev", "hospital_section")
    run_task(world, next(t for t in tasks if t["id"] == 3), "idle", OnnxPolicy(), time_limit_s=15.0)
    assert len(compared) > 100 and sum(compared) > 10_000  # returns within the reach a flag matters in
    assert sum(flagged) == 0
