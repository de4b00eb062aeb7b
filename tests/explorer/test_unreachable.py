"""Unreachable only when it is true: a mission ends GOAL_UNREACHABLE only when no node is open and no
frontier the robot can reach is left; targets that fail to plan come back when the map near them changes.

Maps are drawn as rectangles on a trinary grid and loaded as the robot's map (unknown unless drawn), so
each test states exactly what the robot knows; the end-to-end ones add scans from a simulated world.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from explorer.mapping.occupancy import OccupancyGrid
from explorer.planning.frontier import FrontierParams
from explorer.planning.nodes import NodeMemory, NodeParams
from explorer.planning.step import Outcome, StepParams, observe, select, step
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.sim.map_file import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from p3dx_driver.sim.world import World

RES = 0.05
FAR_GOAL = (40.0, 3.0)  # far beyond every map below, in space the robot has never seen


def _cells(occ: np.ndarray, rect: tuple[float, float, float, float], value: int) -> None:
    x0, y0, x1, y1 = rect
    occ[int(round(y0 / RES)):int(round(y1 / RES)), int(round(x0 / RES)):int(round(x1 / RES))] = value


def _walls(x0: float, y0: float, x1: float, y1: float, t: float = 0.1) -> list[tuple[float, float, float, float]]:
    """The four walls of the box (x0, y0)-(x1, y1), each ``t`` thick, inside the box."""
    return [(x0, y0, x1, y0 + t), (x0, y1 - t, x1, y1), (x0, y0, x0 + t, y1), (x1 - t, y0, x1, y1)]


def _grid(size: tuple[float, float], free=(), walls=(), unknown=()) -> OccupancyGrid:
    """The robot's map: unknown, then the ``free`` rectangles (x0, y0, x1, y1), then the ``unknown``
    ones, then the ``walls``."""
    occ = np.full((int(round(size[1] / RES)), int(round(size[0] / RES))), UNKNOWN, np.int8)
    for rects, value in ((free, FREE), (unknown, UNKNOWN), (walls, OCCUPIED)):
        for rect in rects:
            _cells(occ, rect, value)
    return OccupancyGrid.from_occupancy_map(OccupancyMap(occ, RES, (0.0, 0.0, 0.0)))


def _set(grid: OccupancyGrid, rect: tuple[float, float, float, float], value: int) -> None:
    """Make part of the robot's map ``FREE`` or ``OCCUPIED``, as scans would."""
    iy0, ix0 = grid.cell_origin
    x0, y0, x1, y1 = (int(round(v / RES)) - o for v, o in zip(rect, (ix0, iy0, ix0, iy0)))
    lo = grid.params.min_log_odds if value == FREE else grid.params.max_log_odds
    grid.log_odds[y0:y1, x0:x1] = lo
    grid.mark_dirty((y0, y1, x0, x1))


def _memory(goal: tuple[float, float], open_nodes=(), confirm_cycles: int = 0) -> NodeMemory:
    """Memory with just these open nodes, of a robot that has looked around already; by default a verdict
    is taken at once (its confirmation is tested on its own)."""
    m = NodeMemory(goal=np.asarray(goal, dtype=np.float64), open=np.array(open_nodes, dtype=np.float64).reshape(-1, 2),
                   params=NodeParams(confirm_unreachable_cycles=confirm_cycles))
    m.turned = 2.0 * math.pi
    return m


# ---------------------------------------------------------------------- IDLE falls back to frontiers
def test_idle_with_no_node_left_targets_a_reachable_frontier_instead_of_ending():
    # A known room 0..6 x 0..6 whose right wall has a 1.2 m opening onto unseen space; the goal, far out
    # in that space, is suspended and no node is open.
    grid = _grid((12, 6), free=[(0, 0, 6, 6)], walls=[w for w in _walls(0, 0, 6, 6) if w[0] != 5.9]
                 + [(5.9, 0, 6, 2.4), (5.9, 3.6, 6, 6)])
    memory = _memory(FAR_GOAL)
    memory.suspend_goal()
    d = select(grid, memory, (2.0, 3.0, 0.0), FAR_GOAL)
    assert d.outcome is Outcome.WAYPOINT and d.reason == "frontier"
    assert 5.0 < d.target[0] < 6.5 and 2.4 < d.target[1] < 3.6  # the opening


# ---------------------------------------------------------------------- a POI that fails comes back
BOX = _walls(6, 1.5, 9, 4.5)  # a sealed 3 m box in the room below; its left wall spans x = 6.0..6.1


def _room_with_box() -> OccupancyGrid:
    return _grid((12, 6), free=[(0, 0, 12, 6)], walls=_walls(0, 0, 12, 6) + BOX)


def test_a_poi_that_fails_to_plan_is_parked_and_tried_again_once_the_map_near_it_changes():
    grid = _room_with_box()
    poi = (7.5, 3.0)  # inside the sealed box
    memory = _memory(FAR_GOAL, [poi])
    memory.suspend_goal()
    first = select(grid, memory, (2.0, 3.0, 0.0), FAR_GOAL)
    assert first.outcome is not Outcome.WAYPOINT
    assert np.allclose(memory.open, [poi]) and len(memory.deleted) == 0  # parked, not deleted
    assert len(memory.candidates()) == 0 and list(memory.parked_nodes.failures) == [1]

    select(grid, memory, (2.0, 3.0, 0.0), FAR_GOAL)  # the same map: not tried again
    assert list(memory.parked_nodes.failures) == [1]

    _set(grid, (6.0, 2.5, 6.1, 3.5), FREE)  # a door opens in the box's left wall
    d = select(grid, memory, (2.0, 3.0, 0.0), FAR_GOAL)
    assert d.outcome is Outcome.WAYPOINT and np.allclose(d.target, poi)


def test_a_poi_the_map_keeps_changing_near_but_never_reached_is_given_up_after_three_failures():
    grid = _room_with_box()
    memory = _memory(FAR_GOAL, [(7.5, 3.0)])
    memory.suspend_goal()
    for k in range(3):
        assert len(memory.deleted) == 0
        if k:
            _set(grid, (4.8 + 0.2 * k, 0.5, 5.0 + 0.2 * k, 0.7), OCCUPIED)  # a change within 3 m of it
        select(grid, memory, (2.0, 3.0, 0.0), FAR_GOAL)
    assert len(memory.open) == 0 and np.allclose(memory.deleted, [[7.5, 3.0]])


def test_an_unreachable_verdict_ends_the_mission_only_once_it_has_held_for_a_while():
    """The verdict must hold ``confirm_unreachable_cycles`` of looking; a target found in between (a
    person mapped across a door walked on) starts the clock again."""
    grid = _room_with_box()
    goal = (7.5, 3.0)  # inside the sealed box
    memory = _memory(goal, confirm_cycles=150)
    assert select(grid, memory, (2.0, 3.0, 0.0), goal).reason.startswith("looking around first")
    outcomes = []
    for _ in range(3):
        memory.cycle += 100
        outcomes.append(select(grid, memory, (2.0, 3.0, 0.0), goal).outcome)
    assert outcomes == [Outcome.SEARCHING, Outcome.SEARCHING, Outcome.GOAL_UNREACHABLE]
    memory.select(np.array([3.0, 3.0]), is_goal=False, robot_xy=np.array([2.0, 3.0]))
    assert select(grid, memory, (2.0, 3.0, 0.0), goal).outcome is Outcome.SEARCHING


# ---------------------------------------------------------------------- the suspended goal comes back
def test_a_suspended_goal_comes_back_when_the_map_near_it_changes():
    grid = _room_with_box()
    goal = (7.5, 3.0)  # inside the sealed box
    memory = _memory(goal)
    select(grid, memory, (2.0, 3.0, 0.0), goal)
    assert memory.goal_suspended
    assert select(grid, memory, (2.0, 3.0, 0.0), goal).outcome is Outcome.GOAL_UNREACHABLE  # same map
    _set(grid, (6.0, 2.5, 6.1, 3.5), FREE)  # a door opens next to it
    d = select(grid, memory, (2.0, 3.0, 0.0), goal)
    assert d.outcome is Outcome.WAYPOINT and np.allclose(d.target, goal) and not memory.goal_suspended


def test_a_suspended_goal_comes_back_when_the_robot_comes_within_three_metres():
    world = World.from_map(OccupancyMap(np.zeros((120, 240), np.int8), RES, (0.0, 0.0, 0.0)))
    angles = np.linspace(-np.pi / 2, np.pi / 2, 181)
    goal = (10.0, 3.0)
    grid, memory = OccupancyGrid(), _memory(goal)
    memory.suspend_goal()
    params = StepParams(strategy="nf")
    suspended = []
    for k, x in enumerate([4.0, 5.0, 6.0, 6.5, 7.5]):  # 6, 5, 4, 3.5, 2.5 m from the goal
        pose = (x, 3.0, 0.0)
        scan = Scan(0.1 * k, angles, np.asarray(world.ranges(np.array(pose), angles, 10.0), float), 0.05, 10.0)
        observe(scan, pose, grid, memory, goal, params)
        suspended.append(memory.goal_suspended)
    assert suspended == [True, True, True, True, False]


# ---------------------------------------------------------------------- the first look never ends it
def _sealed_world() -> World:
    occ = np.zeros((int(4 / RES), int(6 / RES)), np.int8)
    for rect in _walls(0, 0, 6, 4):
        _cells(occ, rect, OCCUPIED)
    return World.from_map(OccupancyMap(occ, RES, (0.0, 0.0, 0.0)))


ALL_ROUND = np.linspace(-np.pi, np.pi, 720, endpoint=False)


@pytest.mark.parametrize("strategy", ["idle", "nf"])
def test_the_first_selection_never_ends_the_mission(strategy):
    # A 6 m x 4 m sealed room a 360 deg scan sees whole at once: the map says "unreachable" already.
    world, start, goal = _sealed_world(), (3.0, 2.0, 0.0), (9.0, 2.0)
    ranges = np.asarray(world.ranges(np.array(start), ALL_ROUND, 10.0), dtype=np.float64)
    grid, memory = OccupancyGrid(), NodeMemory.start(goal, start)
    d = step(Scan(0.0, ALL_ROUND, ranges, 0.05, 10.0), start, grid, memory, goal, StepParams(strategy=strategy))
    assert d.outcome is Outcome.SEARCHING


# ---------------------------------------------------------------------- a sealed room still ends
def _follow(world: World, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
    """An ideal point follower: 0.25 m a cycle straight at the target, stopping short of walls."""
    v = target - pose[:2]
    dist = float(np.hypot(*v))
    if dist < 1e-9:
        return pose
    nxt = pose[:2] + v / dist * min(0.25, dist)
    yaw = float(np.arctan2(v[1], v[0]))
    return np.array([*(pose[:2] if world.collides(nxt, 0.25, dynamic=False) else nxt), yaw])


@pytest.mark.parametrize("strategy", ["idle", "nf"])
def test_a_fully_known_sealed_room_with_the_goal_outside_ends_unreachable(strategy):
    world, goal = _sealed_world(), (9.0, 2.0)
    grid = _grid((6, 4), free=[(0, 0, 6, 4)], walls=_walls(0, 0, 6, 4))
    pose = np.array([1.0, 2.0, 0.0])
    memory = NodeMemory.start(goal, tuple(pose))
    angles = np.linspace(-np.pi / 2, np.pi / 2, 361)
    outcomes = []
    for k in range(400):
        ranges = np.asarray(world.ranges(pose, angles, 10.0), dtype=np.float64)
        d = step(Scan(0.1 * k, angles, ranges, 0.05, 10.0), tuple(pose), grid, memory, goal,
                 StepParams(strategy=strategy))
        outcomes.append(d.outcome)
        if d.outcome is Outcome.GOAL_UNREACHABLE:
            break
        pose = pose + [0.0, 0.0, 0.3] if d.outcome is Outcome.SEARCHING else _follow(world, pose, d.waypoint)
    assert outcomes[-1] is Outcome.GOAL_UNREACHABLE


# ---------------------------------------------------------------------- nearest frontier
def test_nf_a_frontier_that_fails_to_plan_is_not_the_end():
    # The room 0..14 x 0..6 opens to unseen space at its right end; a sealed box near the robot holds a
    # frontier of its own (its right half unseen) that no path reaches, and the goal.
    walls = [w for w in _walls(0, 0, 14, 6) if w[0] != 13.9] + [(13.9, 0, 14, 2.4), (13.9, 3.6, 14, 6)]
    grid = _grid((20, 6), free=[(0, 0, 14, 6)], unknown=[(7.6, 1.6, 9.4, 4.4)],
                 walls=walls + _walls(5.5, 1.5, 9.5, 4.5))
    goal = (6.5, 3.0)
    params = StepParams(strategy="nf", frontier=FrontierParams(max_queries=1))
    memory = _memory(goal)
    outcomes = [select(grid, memory, (4.0, 3.0, 0.0), goal, params) for _ in range(2)]
    assert outcomes[0].outcome is Outcome.SEARCHING  # the box's frontier failed; others are untried
    assert outcomes[1].outcome is Outcome.WAYPOINT and outcomes[1].target[0] > 13.0  # the opening


@pytest.mark.parametrize("strategy", ["nf", "idle"])
def test_a_frontier_given_up_again_and_again_is_pursued_while_the_planner_reaches_it(strategy):
    """The room 0..14 x 0..6 opens to unseen space at its right end; the robot has given that frontier up
    (no progress) after every selection, six times over. While the planner reaches it, each selection
    sends the robot back to it: the mission never ends unreachable with a way on in its map."""
    walls = [w for w in _walls(0, 0, 14, 6) if w[0] != 13.9] + [(13.9, 0, 14, 2.4), (13.9, 3.6, 14, 6)]
    grid = _grid((20, 6), free=[(0, 0, 14, 6)], walls=walls)
    memory = _memory(FAR_GOAL)
    memory.suspend_goal()
    for k in range(6):
        d = select(grid, memory, (4.0, 3.0, 0.0), FAR_GOAL, StepParams(strategy=strategy))
        assert d.outcome is Outcome.WAYPOINT and d.target[0] > 13.0, d
        assert d.reason == ("frontier" if k == 0 else "frontier, second look")
        memory.drop_target()  # no progress: the frontier joins the given-up ones
    assert len(memory.deleted) == 6


def test_no_target_is_judged_while_the_robot_stands_where_the_planner_cannot_place_it():
    # A 0.5 m slot, 2.5 m deep, off the room: the robot at its end is closer than the planner's radius
    # to both sides for more than the snap radius around it.
    grid = _grid((8, 6), free=[(0, 0, 8, 6)], walls=_walls(0, 0, 8, 6) + [(3.0, 0.1, 3.75, 2.5), (4.25, 0.1, 5, 2.5)])
    memory = _memory(FAR_GOAL, [(6.5, 4.5)])
    memory.suspend_goal()
    d = select(grid, memory, (4.0, 0.6, math.pi / 2), FAR_GOAL)
    assert d.outcome is Outcome.SEARCHING and d.reason == "robot off the planning grid"
    assert len(memory.parked_nodes.points) == 0 and len(memory.deleted) == 0
