"""World model: procedural worlds are connected for the robot, people show up in scans, no tunnelling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import label

from p3dx_driver.sim.map_file import OccupancyMap
from p3dx_driver.sim.world import Person, World, default_world, generate_world


def _wall_world() -> World:
    grid = np.zeros((40, 40), dtype=np.int8)
    grid[:, 20] = 100  # a one-cell (5 cm) wall at x in [1.0, 1.05)
    return World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_generated_world_is_connected_for_the_robot(seed: int) -> None:
    world = generate_world(seed)
    m = world.static_map
    fits = world.traversable(0.3)
    _, pieces = label(fits)
    assert pieces == 1
    assert fits.mean() > 0.3
    # 1 m solid frame
    assert m.occupied_mask[:20, :].all() and m.occupied_mask[-20:, :].all()
    assert m.occupied_mask[:, :20].all() and m.occupied_mask[:, -20:].all()
    # a disc can actually drive between neighbouring traversable cell centres
    rng = np.random.default_rng(seed)
    cells = np.argwhere(fits[:, :-1] & fits[:, 1:])
    pick = cells[rng.integers(len(cells), size=200)]
    a, b = m.cell_to_world(pick), m.cell_to_world(pick + [0, 1])
    assert (world.sweep(a, b, 0.29, dynamic=False) == 1.0).all()


def test_generation_is_deterministic() -> None:
    a, b = generate_world(5), generate_world(5)
    np.testing.assert_array_equal(a.static_map.occupancy, b.static_map.occupancy)
    np.testing.assert_array_equal(a.people_xy, b.people_xy)
    assert default_world().people


def test_people_walk_back_and_forth_and_appear_in_ranges() -> None:
    grid = np.zeros((100, 100), dtype=np.int8)
    world = World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)))
    walker = Person(np.array([[3.0, 1.0], [3.0, 4.0]]), speed=1.0)
    world = World.from_map(world.static_map, (walker,))
    np.testing.assert_allclose(world.people_xy, [[3.0, 1.0]])
    np.testing.assert_allclose(world.step(2.0).people_xy, [[3.0, 3.0]])
    np.testing.assert_allclose(world.step(5.0).people_xy, [[3.0, 2.0]])  # turned back at 3 s
    assert world.step(1.0).step(1.0).people_xy == pytest.approx(world.step(2.0).people_xy)

    pose = np.array([1.0, 1.0, 0.0])
    r = world.ranges(pose, np.array([0.0, np.pi / 2]), 10.0)
    assert r[0] == pytest.approx(1.75, abs=1e-5) and np.isinf(r[1])
    assert np.isinf(world.ranges(pose, np.array([0.0]), 10.0, dynamic=False)[0])
    later = world.step(2.0).ranges(pose, np.array([0.0]), 10.0, miss=10.0)
    assert later[0] == pytest.approx(10.0)  # walked out of the beam; misses report ``miss``
    assert world.collides(np.array([3.0, 1.4]), 0.2) and not world.collides(np.array([3.0, 1.5]), 0.2)


def test_person_nearer_than_wall_wins_and_batch_shapes() -> None:
    world = _wall_world()
    world = World.from_map(world.static_map, (Person(np.array([[0.6, 1.0], [0.6, 1.0]]), 0.0),))
    poses = np.array([[0.1, 1.0, 0.0], [0.1, 0.3, 0.0]])
    r = world.ranges(poses, np.linspace(-0.1, 0.1, 5), 5.0)
    assert r.shape == (2, 5)
    assert r[0, 2] == pytest.approx(0.25, abs=1e-5)  # person at 0.6 - 0.25
    assert r[1, 2] == pytest.approx(0.9, abs=1e-5)  # wall at x = 1.0


def test_sweep_never_tunnels_through_a_one_cell_wall() -> None:
    world = _wall_world()
    rng = np.random.default_rng(1)
    start = np.column_stack([rng.uniform(0.4, 0.9, 300), rng.uniform(0.5, 1.5, 300)])
    end = np.column_stack([rng.uniform(1.1, 1.8, 300), rng.uniform(0.5, 1.5, 300)])
    for radius in (0.0, 0.02, 0.3):
        f = world.sweep(start, end, radius)
        assert (f < 1.0).all()
        free = ~world.collides(start, radius)
        stop = start + f[:, None] * (end - start)
        assert (stop[free, 0] <= 1.0 - radius + 1e-9).all()
        assert not world.collides(stop[free], radius).any()
        assert (f[~free] == 0.0).all()
    # a move along the wall, clear of it, is free
    assert world.sweep(np.array([0.5, 0.5]), np.array([0.5, 1.5]), 0.3) == 1.0
    assert world.sweep(np.array([0.99, 0.5]), np.array([0.5, 0.5]), 0.3) == 0.0


def test_collides_is_exact_at_square_corners() -> None:
    grid = np.zeros((10, 10), dtype=np.int8)
    grid[5, 5] = 100  # square [0.25, 0.30) x [0.25, 0.30)
    world = World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)))
    corner = np.array([0.30, 0.30])
    d = 0.1
    outside = corner + d / np.sqrt(2) * np.array([1.0, 1.0])
    assert world.collides(outside, d + 1e-6) and not world.collides(outside, d - 1e-6)


def test_clearance_bound_never_clears_a_blocked_move() -> None:
    world = generate_world(1)
    rng = np.random.default_rng(3)
    grid = world.static_map
    lo, hi = grid.cell_to_world(np.array([0, 0])), grid.cell_to_world(np.array(grid.shape))
    cleared = 0
    for _ in range(400):
        a = rng.uniform(lo, hi)
        b = a + rng.normal(0.0, 0.3, 2)
        reach = 0.26 + float(np.hypot(*(b - a)))
        if world.clearance_at(*a) > reach:
            cleared += 1
            assert float(world.sweep(a, b, 0.26)) == 1.0
    assert cleared > 40  # and it does clear moves in open space
    assert world.clearance_at(-100.0, 0.0) == -np.inf  # off the grid: no bound
    walker = world.people[0]
    assert world.clearance_at(*walker.position(world.time)) < 0  # inside a person
