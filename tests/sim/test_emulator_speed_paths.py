"""The emulator's fast collision paths give the exact sweep's answers.

The physics asks, every step, how far the footprint can move. Two shortcuts make that cheap: the
clearance bound over the footprint's covering discs (:meth:`Site._provably_free`), and the one-gather
sweep (:func:`p3dx_driver.sim.world._footprint_sweep_hits`). Both must agree with the plain per-pose
test (:meth:`World.collides_footprint` on every sample) near walls, people and at exact touches.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.site import Site
from p3dx_driver.params import KNOWN_ROBOTS
from p3dx_driver.sim.footprint import Footprint, interpolate_motion
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World, generate_world

P3DX = KNOWN_ROBOTS["p3dx-sh"].footprint


def reference_sweep(world: World, start: np.ndarray, end: np.ndarray, footprint: Footprint,
                    n: int | None = None) -> float:
    """The fraction :meth:`World.sweep_footprint` must return, from the per-pose test on its samples
    (``n`` of them, by default as many as the move alone needs)."""
    if n is None:
        dth = abs((end[2] - start[2] + math.pi) % (2 * math.pi) - math.pi)
        travel = math.hypot(*(end[:2] - start[:2])) + footprint.circumradius * dth
        n = max(2, math.ceil(travel / (world.static_map.resolution / 4)) + 1)
    f = np.linspace(0.0, 1.0, n)
    blocked = world.collides_footprint(interpolate_motion(start, end, f)[0], footprint)
    if blocked[0]:
        return 0.0
    return float(f[np.argmax(blocked) - 1]) if blocked.any() else 1.0


def moves_near_walls(world: World, rng: np.random.Generator, count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Random short moves (physics steps) and some long ones, starting where a wall is within a body
    length, so the shortcuts are tried right at their edge."""
    grid, field = world.static_map, world.field
    near = np.argwhere((field.clearance >= 0) & (field.clearance * grid.resolution < 0.6))
    moves = []
    for _ in range(count):
        cell = near[rng.integers(len(near))]
        xy = grid.cell_to_world(cell) + rng.uniform(-0.5, 0.5, 2) * grid.resolution
        a = np.array([xy[0], xy[1], rng.uniform(-math.pi, math.pi)])
        long = rng.random() < 0.15
        step = rng.normal(0.0, 0.3 if long else 0.01, 2)
        turn = rng.normal(0.0, 0.6 if long else 0.02)
        moves.append((a, a + np.array([step[0], step[1], turn])))
    return moves


@pytest.mark.parametrize("seed", [1, 4])
def test_one_gather_sweep_matches_the_per_pose_test(seed: int) -> None:
    world = generate_world(seed)  # walls, clutter and walkers
    rng = np.random.default_rng(seed)
    fractions = []
    for a, b in moves_near_walls(world, rng, 600):
        got = float(world.sweep_footprint(a, b, P3DX))
        assert got == reference_sweep(world, a, b, P3DX)
        fractions.append(got)
    fractions = np.array(fractions)
    # the cases that matter all occur: starts in contact, moves cut short, free moves
    assert (fractions == 0).any() and ((fractions > 0) & (fractions < 1)).any() and (fractions == 1).any()


def test_batched_sweep_matches_the_per_pose_test() -> None:
    world = generate_world(2)
    moves = moves_near_walls(world, np.random.default_rng(0), 40)
    a, b = np.array([m[0] for m in moves]), np.array([m[1] for m in moves])
    # a batch shares one sample count, that of its longest move
    dth = np.abs((b[:, 2] - a[:, 2] + math.pi) % (2 * math.pi) - math.pi)
    longest = float((np.hypot(*(b[:, :2] - a[:, :2]).T) + P3DX.circumradius * dth).max())
    n = max(2, math.ceil(longest / (world.static_map.resolution / 4)) + 1)
    batched = world.sweep_footprint(a, b, P3DX)
    assert batched.shape == (40,)
    for i in range(len(a)):
        assert batched[i] == reference_sweep(world, a[i], b[i], P3DX, n)


def test_covering_discs_cover_the_footprint() -> None:
    for footprint in (P3DX, Footprint.rectangle(0.3, 0.5, 0.1), Footprint(np.array([[0.3, 0], [0, 0.4], [-0.2, -0.1]]))):
        pts = np.random.default_rng(1).uniform(-0.6, 0.6, (4000, 2))
        inside = pts[footprint.signed_distance(pts) <= 0]
        discs = np.array(footprint.covering_discs)
        gap = np.hypot(inside[:, None, 0] - discs[None, :, 0], inside[:, None, 1] - discs[None, :, 1])
        assert (gap <= discs[None, :, 2] + 1e-12).any(axis=1).all()
        assert discs[:, 2].max() < footprint.circumradius  # tighter than the one disc, or it is no use
        edge_points = footprint.vertices
        gap = np.hypot(edge_points[:, None, 0] - discs[None, :, 0], edge_points[:, None, 1] - discs[None, :, 1])
        assert (gap <= discs[None, :, 2] + 1e-12).any(axis=1).all()


def _site(world: World) -> Site:
    grid = world.static_map
    free = np.argwhere(world.traversable(0.45))
    x, y = grid.cell_to_world(free[len(free) // 2])
    return Site(world, EmulatorConfig(start_pose=(float(x), float(y), 0.0)))


@pytest.mark.parametrize("seed", [1, 5])
def test_site_free_fraction_matches_the_exact_sweep_near_walls(seed: int) -> None:
    world = generate_world(seed)
    site = _site(world)
    here = site.world  # the world at the robot's time, which _free_fraction asks
    rng = np.random.default_rng(10 + seed)
    shortcut = 0
    for a, b in moves_near_walls(world, rng, 800):
        free, contact = site._free_fraction(tuple(a), tuple(b))
        exact = reference_sweep(here, a, b, P3DX)
        if exact == 0.0 and bool(here.collides_footprint(a, P3DX)):
            # in contact already: moves that end clear are allowed, the rest refused
            assert free == (0.0 if bool(here.collides_footprint(b, P3DX)) else 1.0)
        else:
            assert free == exact
        assert (contact is None) == (free == 1.0)
        if site._provably_free(here, tuple(a), math.hypot(*(b[:2] - a[:2])),
                               abs((b[2] - a[2] + math.pi) % (2 * math.pi) - math.pi)):
            shortcut += 1
            assert exact == 1.0
    assert shortcut > 100  # the covering discs do clear moves near walls


def _room(res: float = 0.05) -> World:
    """A 4 m x 3 m room with a one-cell wall across it at x = 2.0 m and a pillar, no walkers."""
    grid = np.full((60, 80), FREE, dtype=np.int8)
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    grid[:30, 40] = OCCUPIED
    grid[45:48, 20:23] = OCCUPIED
    return World.from_map(OccupancyMap(grid, res, (0.0, 0.0, 0.0)))


def test_exact_touches_agree() -> None:
    """Poses whose body edge lies on a wall's boundary, and moves ending there: touching is contact on
    every path."""
    world = _room()
    site = Site(world, EmulatorConfig(start_pose=(1.0, 0.8, 0.0)))
    fp = site.footprint
    cases = []
    for y in np.linspace(0.3, 1.2, 13):
        touch = np.array([2.0 - fp.front, y, 0.0])  # the front edge on the wall's face
        cases += [(touch - [0.03, 0.0, 0.0], touch), (touch, touch + [0.005, 0.0, 0.0]),
                  (touch - [0.004, 0.0, 0.0], touch + [0.004, 0.0, 0.01])]
        back = np.array([2.05 + fp.rear, y, 0.0])  # the rear edge on the wall's far face
        cases += [(back + [0.02, 0.0, 0.0], back), (back, back - [0.004, 0.0, 0.0])]
    side = np.array([1.0, 0.05 + fp.half_width, 0.0])  # the right side on the bottom wall's face
    cases += [(side + [0.0, 0.01, 0.0], side), (side, side + [0.01, 0.0, 0.0])]
    cut = 0
    for a, b in cases:
        exact = reference_sweep(world, a, b, fp)
        assert float(world.sweep_footprint(a, b, fp)) == exact
        free, _ = site._free_fraction(tuple(a), tuple(b))
        cut += free < 1.0
        if exact == 0.0 and bool(world.collides_footprint(a, fp)):
            assert free == (0.0 if bool(world.collides_footprint(b, fp)) else 1.0)
        else:
            assert free == exact
    assert cut >= len(cases) // 3  # the moves onto and along the walls' faces are contacts
