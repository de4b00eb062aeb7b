"""Mapper on synthetic scans: which cells end free, occupied or unknown; growth; map-file round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

from explorer.mapping.occupancy import MapperParams, OccupancyGrid
from p3dx_driver.errors import ConfigError
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.sim.map_file import FREE, OCCUPIED, UNKNOWN, load_map, save_map


def _scan(angles, ranges, range_max=10.0) -> Scan:
    return Scan(0.0, np.asarray(angles, float), np.asarray(ranges, float), 0.05, range_max)


def test_single_beam_marks_free_cells_then_the_hit_and_nothing_beyond():
    grid = OccupancyGrid()
    grid.update(_scan([0.0], [3.0]), (0.0, 0.0, 0.0))
    xs = np.arange(0.4, 2.9, 0.05) + 0.025
    assert np.all(grid.states_at(np.stack([xs, np.full_like(xs, 0.025)], -1)) == FREE)
    assert grid.states_at(np.array([3.025, 0.025])) == OCCUPIED
    assert grid.states_at(np.array([3.5, 0.025])) == UNKNOWN
    assert grid.states_at(np.array([1.0, 1.0])) == UNKNOWN  # off the beam


def test_pose_and_laser_mount_place_the_hit():
    grid = OccupancyGrid()
    # Robot at (1, 2) facing +y, laser 0.2 m ahead: the beam along the laser's x hits (1, 2 + 0.2 + 2).
    grid.update(_scan([0.0], [2.0]), (1.0, 2.0, math.pi / 2), laser_mount=(0.2, 0.0, 0.0))
    assert grid.states_at(np.array([1.01, 4.21])) == OCCUPIED


def test_no_return_clears_to_the_clearing_range_and_marks_nothing():
    params = MapperParams(free_space_clearing_range=2.0)
    grid = OccupancyGrid(params)
    grid.update(_scan([-0.001, 0.0, 0.001], [np.inf] * 3), (0.0, 0.0, 0.0))  # a run of no-returns: open space
    assert grid.states_at(np.array([1.9, 0.025])) == FREE
    assert grid.states_at(np.array([2.3, 0.025])) == UNKNOWN
    assert not grid.occupied_mask().any()


def test_an_isolated_no_return_between_returns_is_a_dropout_and_clears_nothing():
    grid = OccupancyGrid(MapperParams(free_space_clearing_range=4.0))
    grid.update(_scan([-0.02, 0.0, 0.02], [1.0, np.inf, 1.0]), (0.0, 0.0, 0.0))
    assert grid.states_at(np.array([3.0, 0.0])) == UNKNOWN  # not punched through the wall at 1 m


def test_nan_and_too_close_readings_change_nothing_but_the_footprint():
    grid = OccupancyGrid()
    grid.update(_scan([0.0, 0.5], [np.nan, 0.01]), (0.0, 0.0, 0.0))
    assert not grid.occupied_mask().any()
    assert grid.free_mask().sum() == len(grid._disc[0])


def test_footprint_disc_is_cleared_even_over_an_old_obstacle():
    grid = OccupancyGrid()
    for _ in range(5):
        grid.update(_scan([0.0], [1.0]), (0.0, 0.0, 0.0))
    assert grid.states_at(np.array([1.0, 0.0])) == OCCUPIED
    grid.update(_scan([0.0], [np.nan]), (1.0, 0.0, 0.0))  # the robot now stands there
    assert grid.states_at(np.array([1.0, 0.0])) == FREE
    assert grid.states_at(np.array([1.0 + 0.2, 0.0])) == FREE


def test_moving_obstacle_clears_after_repeated_misses():
    grid = OccupancyGrid()
    grid.update(_scan([0.0], [2.0]), (0.0, 0.0, 0.0))
    assert grid.states_at(np.array([2.01, 0.01])) == OCCUPIED
    for _ in range(3):
        grid.update(_scan([0.0], [5.0]), (0.0, 0.0, 0.0))
    assert grid.states_at(np.array([2.01, 0.01])) == FREE


def test_settled_free_is_space_crossed_again_and_again_and_away_from_walls():
    """A fan of beams to a wall 3 m ahead, taken five times: the middle of the crossed space is settled
    free; a point 0.07 m short of the wall is not (a wall cell is within 0.1 m), nor is space crossed
    only once, nor unknown space. A person stepping in (one hit) leaves its cell settled."""
    grid = OccupancyGrid()
    fan = np.linspace(-0.3, 0.3, 121)
    grid.update(_scan(fan, np.full(fan.size, 3.0 / np.cos(0.3))), (0.0, 0.0, 0.0))
    once = grid.settled_free_around(np.array([1.5, 0.0]), 0.1)
    for _ in range(4):
        grid.update(_scan(fan, 3.0 / np.cos(fan)), (0.0, 0.0, 0.0))
    pts = np.array([[1.5, 0.0], [2.93, 0.0], [1.5, 3.0]])
    assert not once
    assert grid.settled_free_around(pts, 0.1).tolist() == [True, False, False]
    grid.update(_scan([0.0], [1.5]), (0.0, 0.0, 0.0))
    assert grid.states_at(np.array([1.5, 0.0])) != OCCUPIED
    assert bool(grid.settled_free_around(np.array([1.51, 0.01]), 0.1))


def test_grid_grows_in_chunks_and_keeps_cells_in_place():
    grid = OccupancyGrid(MapperParams(chunk_cells=64))
    grid.update(_scan([0.0], [2.0]), (0.0, 0.0, 0.0))
    h0, w0 = grid.shape
    assert h0 % 64 == 0 and w0 % 64 == 0
    grid.update(_scan([0.0], [2.0]), (30.0, -20.0, 0.0))
    assert grid.shape[0] > h0 and grid.shape[1] > w0
    assert grid.shape[0] % 64 == 0 and grid.shape[1] % 64 == 0
    assert grid.states_at(np.array([2.01, 0.01])) == OCCUPIED
    assert grid.states_at(np.array([32.01, -19.99])) == OCCUPIED


def test_full_scan_room_walls_and_interior():
    # A 4 m x 4 m room centred on the robot, seen by a 360 deg scan.
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    ranges = 2.0 / np.maximum(np.abs(np.cos(angles)), np.abs(np.sin(angles)))
    grid = OccupancyGrid()
    grid.update(_scan(angles, ranges), (0.0, 0.0, 0.0))
    occ = grid.to_int8()
    assert grid.states_at(np.array([2.01, 0.3])) == OCCUPIED
    assert grid.states_at(np.array([-1.99, -1.0])) == OCCUPIED
    assert grid.states_at(np.array([1.0, 1.0])) == FREE
    assert grid.states_at(np.array([3.0, 0.0])) == UNKNOWN
    assert set(np.unique(occ)) <= {UNKNOWN, FREE, OCCUPIED}


def test_map_file_round_trip_is_exact(tmp_path):
    angles = np.linspace(-math.pi / 2, math.pi / 2, 361)
    grid = OccupancyGrid()
    grid.update(_scan(angles, np.where(np.abs(angles) < 0.5, np.inf, 3.0)), (0.3, -0.7, 0.4))
    omap = grid.to_occupancy_map()
    yaml_path, _ = save_map(tmp_path / "room", omap)
    loaded = load_map(yaml_path)
    assert np.array_equal(loaded.occupancy, omap.occupancy)
    assert loaded.origin == omap.origin and loaded.resolution == omap.resolution
    again = OccupancyGrid.from_occupancy_map(loaded)
    assert np.array_equal(again.to_int8(), omap.occupancy)
    assert again.origin == grid.origin


def test_loading_a_map_off_our_lattice_is_refused():
    grid = OccupancyGrid()
    grid.update(_scan([0.0], [1.0]), (0.0, 0.0, 0.0))
    omap = grid.to_occupancy_map()
    from p3dx_driver.sim.map_file import OccupancyMap
    with pytest.raises(ConfigError):
        OccupancyGrid.from_occupancy_map(OccupancyMap(omap.occupancy, 0.1, omap.origin))
    with pytest.raises(ConfigError):
        OccupancyGrid.from_occupancy_map(OccupancyMap(omap.occupancy, 0.05, (0.01, 0.0, 0.0)))


def test_bad_params_are_config_errors():
    with pytest.raises(ConfigError):
        MapperParams(resolution=0.0)
    with pytest.raises(ConfigError):
        MapperParams(free_probability=0.7)


def test_change_log_covers_every_changed_cell():
    grid = OccupancyGrid(MapperParams(chunk_cells=64))
    v0 = grid.version
    assert grid.changed_box(v0) is None
    before = grid.log_odds.copy()
    angles = np.linspace(-math.pi / 2, math.pi / 2, 91)
    grid.update(_scan(angles, np.full(91, 3.0)), (0.5, 0.2, 0.3))
    v1 = grid.version
    grid.update(_scan(angles, np.full(91, np.inf)), (4.0, -2.0, 2.0))
    y0, y1, x0, x1 = grid.changed_box(v0)
    # Compare against the first state embedded in the grown grid: changes lie inside the box only.
    old = np.zeros(grid.shape, np.float32)
    assert before.size == 0
    changed = np.argwhere(grid.log_odds != old)
    assert changed[:, 0].min() >= y0 and changed[:, 0].max() < y1
    assert changed[:, 1].min() >= x0 and changed[:, 1].max() < x1
    assert grid.changed_box(grid.version) is None
    assert grid.changed_box(v1) is not None
    grid.mark_dirty((3, 5, 7, 9))
    assert grid.changed_box(grid.version - 1) == (3, 5, 7, 9)
