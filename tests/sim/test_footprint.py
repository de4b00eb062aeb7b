"""The robot's polygon footprint: validation, geometry, and exact collision tests against map cells."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from p3dx_driver.errors import ConfigError
from p3dx_driver.params import KNOWN_ROBOTS
from p3dx_driver.sim.footprint import Footprint
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World

P3DX = KNOWN_ROBOTS["p3dx-sh"].footprint


def test_p3dx_footprint_comes_from_its_parameters() -> None:
    assert P3DX.half_width == pytest.approx(0.2125)
    assert P3DX.front == pytest.approx(0.210) and P3DX.rear == pytest.approx(0.301)
    assert P3DX.circumradius == pytest.approx(math.hypot(0.301, 0.2125))  # the rear corners, 0.37 m out
    assert KNOWN_ROBOTS["p3dx"].footprint.vertices.tolist() == P3DX.vertices.tolist()


def test_a_subtype_without_a_footprint_is_refused_by_name() -> None:
    params = dataclasses.replace(KNOWN_ROBOTS["p3dx-sh"], subclass="p3dx-custom", width_m=None)
    with pytest.raises(ConfigError, match="'p3dx-custom' has no footprint"):
        params.footprint


def test_a_footprint_must_contain_the_turning_centre() -> None:
    with pytest.raises(ConfigError, match="turning centre"):
        Footprint(np.array([[0.1, -0.2], [0.5, -0.2], [0.5, 0.2], [0.1, 0.2]]))  # wholly ahead of it
    with pytest.raises(ConfigError, match="turning centre"):
        Footprint(np.array([[0.0, -0.2], [0.5, -0.2], [0.5, 0.2], [0.0, 0.2]]))  # on its edge is not inside
    with pytest.raises(ConfigError, match="turning centre"):
        dataclasses.replace(KNOWN_ROBOTS["p3dx-sh"], length_rear_m=-0.1).footprint


def test_a_footprint_must_be_convex() -> None:
    with pytest.raises(ConfigError, match="convex"):
        Footprint(np.array([[0.3, -0.2], [0.3, 0.2], [0.05, 0.0], [-0.3, 0.2], [-0.3, -0.2]]))


def test_clockwise_vertices_are_accepted_and_reordered() -> None:
    cw = Footprint(P3DX.vertices[::-1])
    assert np.allclose(cw.signed_distance(np.array([[0.5, 0.0]])), P3DX.signed_distance(np.array([[0.5, 0.0]])))


def test_signed_distance() -> None:
    d = P3DX.signed_distance(np.array([[0.0, 0.0], [0.5, 0.0], [-0.301, 0.5], [0.3, 0.3]]))
    assert d == pytest.approx([-0.21, 0.29, 0.5 - 0.2125, math.hypot(0.09, 0.0875)])


def _room(cells: list[tuple[int, int]], shape=(40, 40)) -> World:
    grid = np.full(shape, FREE, dtype=np.int8)
    for iy, ix in cells:
        grid[iy, ix] = OCCUPIED
    return World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)))


def _brute_force_hit(pose, world: World) -> bool:
    """Dense sampling of the polygon's interior against occupied squares (a slow, independent check)."""
    xs = np.linspace(-0.301, 0.21, 120)
    ys = np.linspace(-0.2125, 0.2125, 100)
    bx, by = np.meshgrid(xs, ys)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    wx, wy = pose[0] + c * bx - s * by, pose[1] + s * bx + c * by
    cells = world.static_map.world_to_cell(np.stack([wx.ravel(), wy.ravel()], axis=-1))
    ok = world.static_map.in_bounds(cells)
    return bool(world.static_map.occupied_mask[cells[ok, 0], cells[ok, 1]].any())


def test_polygon_collision_is_exact_against_cells() -> None:
    rng = np.random.default_rng(4)
    world = _room([(int(a), int(b)) for a, b in rng.integers(5, 35, size=(6, 2))])
    poses = np.c_[rng.uniform(0.5, 1.5, 400), rng.uniform(0.5, 1.5, 400), rng.uniform(-math.pi, math.pi, 400)]
    got = world.collides_footprint(poses, P3DX, dynamic=False)
    want = np.array([_brute_force_hit(p, world) for p in poses])
    # The dense samples miss contacts thinner than their spacing; the exact test finds every sampled one.
    assert (got | ~want).all()
    assert (got & ~want).sum() <= 0.03 * len(poses)
    assert 50 < got.sum() < 350


def test_rear_corners_collide_where_a_disc_does_not() -> None:
    world = _room([(iy, 10) for iy in range(40)])  # a wall whose cells span x in [0.50, 0.55]
    pose = np.array([0.55 + 0.301 + 0.05, 1.0, 0.0])  # rear face 5 cm from the wall
    assert not world.collides_footprint(pose, P3DX)
    assert not world.collides(pose[:2], 0.30)
    turned = pose + (0, 0, math.radians(40))
    assert world.collides_footprint(turned, P3DX)
    assert world.sweep_footprint(pose, turned, P3DX) < 0.5


def test_sweep_does_not_tunnel_through_a_one_cell_wall() -> None:
    world = _room([(iy, 20) for iy in range(40)])
    start = np.array([0.5, 1.0, 0.0])
    end = np.array([1.6, 1.0, 0.0])
    f = float(world.sweep_footprint(start, end, P3DX))
    stop = start[0] + f * (end[0] - start[0])
    assert 1.0 - 0.21 - 0.02 < stop < 1.0 - 0.21


def test_a_grown_footprint_holds_every_point_within_the_margin_and_no_far_one() -> None:
    grown = P3DX.grown(0.04)
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.6, 0.6, size=(20000, 2))
    d = P3DX.signed_distance(pts)
    inside_grown = grown.signed_distance(pts) <= 0
    assert inside_grown[d <= 0.04].all()
    assert not inside_grown[d > 0.04 * np.sqrt(2) + 1e-9].any()  # a mitred corner reaches no farther
    assert grown.half_width == pytest.approx(P3DX.half_width + 0.04)
    assert grown.rear == pytest.approx(P3DX.rear + 0.04)
