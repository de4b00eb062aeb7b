"""Scan-to-map matching recovers known offsets on emulator scans and refuses to guess when it should."""

from __future__ import annotations

import math

import numpy as np
import pytest

from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.site import Site
from p3dx_driver.odometry.scan_match import DistanceField, match, scan_points
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World, default_world

ANGLES = np.linspace(-math.pi, math.pi, 720, endpoint=False)
MOUNT = (0.021, 0.0, 0.0)


def emulator_scan(world: World, pose, noise_std: float = 0.0, seed: int = 0) -> np.ndarray:
    ranges = Site(world, EmulatorConfig(start_pose=pose)).laser_ranges(0.0, ANGLES, 10.0)
    ranges = ranges + np.random.default_rng(seed).normal(0, noise_std, ranges.shape) if noise_std else ranges
    return scan_points(ANGLES, ranges, 0.1, 10.0)


def free_poses(world: World, n: int, seed: int):
    m = world.static_map
    cells = np.argwhere(world.traversable(0.4))
    rng = np.random.default_rng(seed)
    for iy, ix in cells[rng.choice(len(cells), n, replace=False)]:
        yield (m.origin[0] + (ix + 0.5) * m.resolution, m.origin[1] + (iy + 0.5) * m.resolution, rng.uniform(-3, 3))


@pytest.mark.parametrize("offset", [(0.15, -0.10, 0.05), (-0.2, 0.2, -0.08), (0.0, 0.3, 0.0)])
def test_recovers_known_offsets(offset) -> None:
    world = default_world()
    m = world.static_map
    for truth in free_poses(world, 8, seed=1):
        pts = emulator_scan(world, truth, noise_std=0.01)
        guess = (truth[0] + offset[0], truth[1] + offset[1], truth[2] + offset[2])
        field = DistanceField.around(m.occupied_mask, m.resolution, m.origin[:2], guess[:2], 11.0, surface="edge")
        res = match(field, pts, MOUNT, guess)
        assert res.accepted, res.reason
        assert math.hypot(res.pose[0] - truth[0], res.pose[1] - truth[1]) < 0.02
        assert abs((res.pose[2] - truth[2] + math.pi) % (2 * math.pi) - math.pi) < math.radians(0.5)
        assert np.all(np.linalg.eigvalsh(res.covariance) > 0)


def test_recovers_offsets_against_a_map_built_from_scans() -> None:
    """The real use: the map comes from our own mapper, so obstacle surfaces sit mid-cell."""
    from explorer.mapping.occupancy import OccupancyGrid
    from p3dx_driver.lasers.scan import Scan

    world = default_world()
    for truth in free_poses(world, 5, seed=3):
        grid = OccupancyGrid()
        ranges = Site(world, EmulatorConfig(start_pose=truth)).laser_ranges(0.0, ANGLES, 10.0)
        for _ in range(3):
            grid.update(Scan(0.0, ANGLES, ranges, 0.1, 10.0), truth, MOUNT)
        pts = emulator_scan(world, truth, noise_std=0.01, seed=9)
        guess = (truth[0] + 0.12, truth[1] - 0.1, truth[2] + 0.04)
        field = DistanceField.around(grid.occupied_mask(), grid.resolution, grid.origin, guess[:2], 11.0)
        res = match(field, pts, MOUNT, guess)
        assert res.accepted, res.reason
        assert math.hypot(res.pose[0] - truth[0], res.pose[1] - truth[1]) < 0.05  # within one cell of a one-scan map
        assert abs((res.pose[2] - truth[2] + math.pi) % (2 * math.pi) - math.pi) < math.radians(1.0)


def test_rejects_a_scan_from_somewhere_else() -> None:
    world = default_world()
    m = world.static_map
    a, b = list(free_poses(world, 2, seed=5))
    pts = emulator_scan(world, b)
    field = DistanceField.around(m.occupied_mask, m.resolution, m.origin[:2], a[:2], 11.0)
    res = match(field, pts, MOUNT, a)
    assert not res.accepted and res.pose == a


def test_a_featureless_corridor_corrects_across_it_only() -> None:
    """Two long parallel walls fix y and yaw but say nothing about x: the match must not invent x, but
    it does correct y and yaw, and reports x as unknown."""
    grid = np.full((60, 800), FREE, dtype=np.int8)
    grid[[10, 49], :] = OCCUPIED
    world = World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)))
    truth = (20.0, 1.5, 0.0)
    pts = emulator_scan(world, truth)
    field = DistanceField(world.static_map.occupied_mask, 0.05, (0.0, 0.0))
    res = match(field, pts, MOUNT, (20.3, 1.45, 0.02))
    assert res.accepted and "unconstrained along it" in res.reason, res
    assert abs(res.pose[0] - 20.3) < 0.01  # x is the prediction's
    assert abs(res.pose[1] - truth[1]) < 0.02 and abs(res.pose[2]) < 0.005
    assert res.covariance[0, 0] > 100.0 and res.covariance[1, 1] < 0.01


def test_rejects_when_nothing_is_mapped() -> None:
    field = DistanceField(np.zeros((50, 50), dtype=bool), 0.05, (0.0, 0.0))
    res = match(field, np.ones((100, 2)), MOUNT, (0.0, 0.0, 0.0))
    assert not res.accepted
