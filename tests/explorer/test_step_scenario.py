"""Algorithm 1 end to end on simulated scans: a U-shaped trap a greedy goal-seeker cannot escape.

Local motion is an ideal point follower: each cycle it moves up to 0.25 m straight at the waypoint and
stops short if that would touch a wall. The same follower aimed straight at the goal stays stuck.
"""

from __future__ import annotations

import numpy as np
import pytest

from explorer.mapping.occupancy import OccupancyGrid
from explorer.planning.nodes import NodeMemory
from explorer.planning.step import Decision, Outcome, StepParams, step
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.sim.map_file import OccupancyMap
from p3dx_driver.sim.world import World

RES = 0.05
ANGLES = np.linspace(-np.pi / 2, np.pi / 2, 361)  # front 180 deg, as GDAE's fused scan
STEP_M = 0.25
#: The follower's disc: half the P3-DX's width, what the planner leaves room for along its legs.
ROBOT_RADIUS = 0.2125


def _world(walls) -> World:
    occ = np.zeros((int(16 / RES), int(24 / RES)), np.int8)
    for x0, y0, x1, y1 in [(0, 0, 24, 0.1), (0, 15.9, 24, 16), (0, 0, 0.1, 16), (23.9, 0, 24, 16), *walls]:
        occ[int(y0 / RES):int(np.ceil(y1 / RES)), int(x0 / RES):int(np.ceil(x1 / RES))] = 100
    return World.from_map(OccupancyMap(occ, RES, (0.0, 0.0, 0.0)))


U_TRAP = [(10, 5, 10.1, 11.1), (5, 5, 10.1, 5.1), (5, 11, 10.1, 11.1)]  # open towards -x
START, GOAL = np.array([8.0, 8.0, 0.0]), (18.0, 8.0)


def _move(world: World, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
    v = target - pose[:2]
    dist = float(np.hypot(*v))
    if dist < 1e-9:
        return pose
    yaw = float(np.arctan2(v[1], v[0]))
    nxt = pose[:2] + v / dist * min(STEP_M, dist)
    if world.collides(nxt, ROBOT_RADIUS, dynamic=False):
        return np.array([pose[0], pose[1], yaw])
    return np.array([nxt[0], nxt[1], yaw])


def _run(world: World, strategy: str, goal, start: np.ndarray, cycles: int) -> tuple[Decision, np.ndarray]:
    grid, memory = OccupancyGrid(), NodeMemory.start(goal, tuple(start))
    params = StepParams(strategy=strategy)
    pose = start.copy()
    decision = Decision(Outcome.SEARCHING)
    for k in range(cycles):
        ranges = np.asarray(world.ranges(pose, ANGLES, 10.0), dtype=np.float64)
        decision = step(Scan(0.1 * k, ANGLES, ranges, 0.05, 10.0), tuple(pose), grid, memory, goal, params)
        if decision.outcome in (Outcome.GOAL_REACHED, Outcome.GOAL_UNREACHABLE):
            break
        if decision.outcome is Outcome.SEARCHING:
            pose = pose + [0.0, 0.0, 0.3]
            continue
        pose = _move(world, pose, decision.waypoint)
    return decision, pose


def test_greedy_goal_seeker_is_trapped():
    world = _world(U_TRAP)
    pose = START.copy()
    for _ in range(200):
        pose = _move(world, pose, np.array(GOAL))
    assert np.hypot(*(pose[:2] - GOAL)) > 7.0  # still inside the U, against its bottom


@pytest.mark.parametrize("strategy", ["idle", "nf"])
def test_escapes_the_u_trap_and_reaches_the_goal(strategy):
    decision, pose = _run(_world(U_TRAP), strategy, GOAL, START, 700)
    assert decision.outcome is Outcome.GOAL_REACHED
    assert np.hypot(*(pose[:2] - GOAL)) <= 1.5


@pytest.mark.parametrize("strategy", ["idle", "nf"])
def test_a_goal_inside_a_closed_box_ends_as_unreachable(strategy):
    box = [(15, 6, 21, 6.1), (15, 10, 21, 10.1), (15, 6, 15.1, 10.1), (20.9, 6, 21, 10.1)]
    decision, _ = _run(_world(box), strategy, GOAL, np.array([3.0, 8.0, 0.0]), 3000)
    assert decision.outcome is Outcome.GOAL_UNREACHABLE


def test_goal_in_sight_on_the_map_is_the_waypoint_at_once():
    world = _world([])
    grid, memory = OccupancyGrid(), NodeMemory.start((6.0, 8.0), (3.0, 8.0, 0.0))
    ranges = np.asarray(world.ranges(np.array([3.0, 8.0, 0.0]), ANGLES, 10.0), dtype=np.float64)
    d = step(Scan(0.0, ANGLES, ranges, 0.05, 10.0), (3.0, 8.0, 0.0), grid, memory, (6.0, 8.0))
    assert d.outcome is Outcome.WAYPOINT and d.reason == "goal in sight"
    assert np.allclose(d.waypoint, [6.0, 8.0]) and d.path is None


def test_goal_within_tolerance_is_reached():
    world = _world([])
    grid, memory = OccupancyGrid(), NodeMemory.start((4.0, 8.0), (3.0, 8.0, 0.0))
    ranges = np.asarray(world.ranges(np.array([3.0, 8.0, 0.0]), ANGLES, 10.0), dtype=np.float64)
    d = step(Scan(0.0, ANGLES, ranges, 0.05, 10.0), (3.0, 8.0, 0.0), grid, memory, (4.0, 8.0))
    assert d.outcome is Outcome.GOAL_REACHED
