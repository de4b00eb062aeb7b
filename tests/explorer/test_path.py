"""Planner: doors stay open, walls are respected, paths are pulled tight; frontier on the same grid."""

from __future__ import annotations

import numpy as np

from explorer.mapping.occupancy import OccupancyGrid
from explorer.planning.frontier import nearest_frontier
from explorer.planning.path import PlannerParams, build_costmap, plan, segment_clear, segments_clear


def _room_with_door(door: float) -> OccupancyGrid:
    """10 m x 6 m of known free space split at x = 5 by a wall with a door of ``door`` m at y in [3, 3+door]."""
    grid = OccupancyGrid()
    grid.ensure_contains(0, 0, 10, 6)
    cell = grid.world_to_cell
    a, b = cell(np.array([0.0, 0.0])), cell(np.array([10.0, 6.0]))
    grid.log_odds[a[0]:b[0], a[1]:b[1]] = -2.0
    grid.log_odds[a[0]:b[0], a[1]:a[1] + 2] = 3.0
    grid.log_odds[a[0]:b[0], b[1] - 2:b[1]] = 3.0
    grid.log_odds[a[0]:a[0] + 2, a[1]:b[1]] = 3.0
    grid.log_odds[b[0] - 2:b[0], a[1]:b[1]] = 3.0
    w = cell(np.array([5.0, 0.0]))[1]
    grid.log_odds[a[0]:b[0], w:w + 2] = 3.0
    d0, d1 = cell(np.array([0.0, 3.0]))[0], cell(np.array([0.0, 3.0 + door]))[0]
    grid.log_odds[d0:d1, w:w + 2] = -2.0
    return grid


def test_path_goes_through_a_door_the_robot_fits():
    cm = build_costmap(_room_with_door(0.8))
    path = plan(cm, np.array([2.0, 1.0]), np.array([8.0, 1.0]))
    assert path is not None
    assert np.allclose(path.waypoints[0], [2.0, 1.0]) and np.allclose(path.waypoints[-1], [8.0, 1.0])
    at_wall = path.cells[np.abs(path.cells[:, 0] - 5.05) < 0.15]
    assert np.all((at_wall[:, 1] > 3.0) & (at_wall[:, 1] < 3.8))
    assert 6.0 < path.length < 9.5  # pulled: near the straight-line detour, not a zig-zag
    assert len(path.waypoints) <= 8  # start, a few corners through the door, goal
    # Every leg keeps the clearance from the walls.
    legs = segments_clear(cm, path.waypoints[:-1], path.waypoints[1:], known_only=False)
    assert legs.all()


def test_a_door_narrower_than_the_robot_is_closed():
    cm = build_costmap(_room_with_door(0.4))
    assert plan(cm, np.array([2.0, 1.0]), np.array([8.0, 1.0])) is None


def test_unknown_space_is_traversable_or_not_per_parameter():
    grid = OccupancyGrid()
    grid.ensure_contains(0, 0, 10, 6)  # all unknown
    assert plan(build_costmap(grid), np.array([1.0, 1.0]), np.array([8.0, 5.0])) is not None
    blocked = build_costmap(grid, PlannerParams(unknown_cost=float("inf")))
    assert plan(blocked, np.array([1.0, 1.0]), np.array([8.0, 5.0])) is None


def test_line_of_sight_on_known_space():
    grid = _room_with_door(0.8)
    cm = build_costmap(grid)
    assert segment_clear(cm, np.array([1.0, 1.0]), np.array([4.0, 5.0]), known_only=True)
    assert not segment_clear(cm, np.array([1.0, 1.0]), np.array([8.0, 1.0]), known_only=False)


def test_nearest_frontier_is_nearest_by_path_not_by_straight_line():
    grid = _room_with_door(0.8)
    a = grid.world_to_cell(np.array([0.0, 0.0]))
    # Open two holes into unknown space: one right behind the wall from the robot (2 m straight, long way
    # round), one farther in straight line but directly reachable.
    near_wall = grid.world_to_cell(np.array([6.0, 1.0]))
    grid.log_odds[near_wall[0] - 8:near_wall[0] + 8, near_wall[1]:near_wall[1] + 8] = 0.0
    open_side = grid.world_to_cell(np.array([1.5, 5.0]))
    grid.log_odds[open_side[0]:a[0] + 200, open_side[1] - 8:open_side[1] + 8] = 0.0
    cm = build_costmap(grid)
    f = nearest_frontier(cm, np.array([4.0, 1.0]))
    assert f is not None and f.point[0] < 5.0
