"""Algorithm 1 of GDAE as one step function: a scan and a pose in, a decision out.

Each control cycle the step folds the scan into the map, updates the node memory (deletions near laser
hits, visited nodes, the robot's trail, new POIs), checks the target for arrival or lack of progress,
and, when a re-selection is due, picks the next target: the goal itself when it is in free line of sight
on our map, else the best IDLE candidate (or the nearest frontier for the ``nf`` baseline). A target that
is far or out of sight is reached through the planner: the decision then carries the string-pulled path
and a look-ahead waypoint on it, which is how the robot backtracks out of dead ends.

:func:`step` is :func:`observe` (cheap: the memory updates and whether a re-selection is due) followed,
when due, by :func:`select` (the costmap and the planner, tens of milliseconds on a large map); a loop
with a deadline calls them apart, sending its command in between.

No I/O, no clock, no randomness: the same inputs give the same decision on the robot, in the emulator
and in the benchmarks. The map and the memory are updated in place (see :class:`OccupancyGrid`).

Departures from the released code, each for a reported failure (fact sheet 3.6, 5): the goal is never
deleted, an unreachable goal ends in :attr:`Outcome.GOAL_UNREACHABLE` instead of endless exploration,
and the goal in line of sight on the map wins at once instead of competing as a node.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from explorer.mapping.occupancy import OccupancyGrid
from explorer.planning.frontier import FrontierParams, nearest_frontier
from explorer.planning.idle import IdleParams, idle_scores
from explorer.planning.nodes import NodeMemory
from explorer.planning.path import (Costmap, PlannerParams, build_costmap, is_free, plan, segment_clear,
                                    segments_clear, snap_to_free)
from explorer.planning.poi import PoiParams, extract_pois, laser_pose_in_map, to_map_frame
from p3dx_driver.errors import ConfigError
from p3dx_driver.lasers.scan import Scan

Pose2D = tuple[float, float, float]
STRATEGIES = ("idle", "nf")


class Outcome(str, Enum):
    """What a step decided."""

    WAYPOINT = "waypoint"  #: drive to ``Decision.waypoint``
    SEARCHING = "searching"  #: no target this cycle (every plan failed); turn in place and look
    GOAL_REACHED = "goal_reached"  #: within ``goal_tolerance`` of the goal: stop
    GOAL_UNREACHABLE = "goal_unreachable"  #: every node is exhausted and the goal is out of reach: stop


@dataclass(frozen=True)
class Decision:
    """One step's result.

    :ivar outcome: see :class:`Outcome`.
    :ivar waypoint: (x, y) map frame for the local policy, or None.
    :ivar target: the node, frontier or goal being pursued, or None.
    :ivar path: string-pulled path (P, 2) to the target when the planner routes there, else None.
    :ivar reason: why, in a few words (for logs and bags): ``goal in sight``, ``idle``, ``frontier``,
        ``held`` (no re-selection this cycle), ...
    """

    outcome: Outcome
    waypoint: np.ndarray | None = None
    target: np.ndarray | None = None
    path: np.ndarray | None = None
    reason: str = ""


@dataclass(frozen=True)
class StepParams:
    """Algorithm 1 settings.

    :ivar strategy: ``"idle"`` (GDAE) or ``"nf"`` (nearest frontier baseline).
    :ivar laser_mount: the laser's pose (x, y, yaw) in the robot frame.
    :ivar goal_tolerance: the mission ends this close to the goal (m). 1.5 m (G/env).
    :ivar direct_range: a target this close and in line of sight is driven to directly; farther ones go
        through the planner (m). 5 m (G/env: the plan is used when the goal is more than 5 m away).
    :ivar leg_reached_radius: a waypoint on a path counts as reached this close, and the next leg is
        planned (m). Ours: 0.5 m, two robot radii; the 1.0 m target radius would skip corners.
    :ivar max_plan_attempts: candidates tried per cycle when plans fail (ours); each failure deletes that
        node, so the next cycle continues where this one stopped.
    :ivar poi: POI rules. :ivar idle: IDLE score. :ivar planner: planner. :ivar frontier: frontier rules.
    """

    strategy: str = "idle"
    laser_mount: Pose2D = (0.0, 0.0, 0.0)
    #: Fold the scan into the grid at ``pose`` first. Off when the caller maps each scan itself at the pose
    #: of the moment it was taken (the mission's localiser), which a sweeping scanner needs.
    update_map: bool = True
    goal_tolerance: float = 1.5
    direct_range: float = 5.0
    leg_reached_radius: float = 0.5
    max_plan_attempts: int = 5
    poi: PoiParams = field(default_factory=PoiParams)
    idle: IdleParams = field(default_factory=IdleParams)
    planner: PlannerParams = field(default_factory=PlannerParams)
    frontier: FrontierParams = field(default_factory=FrontierParams)

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ConfigError(f"strategy must be one of {STRATEGIES}, got {self.strategy!r}")


def step(scan: Scan, pose: Pose2D, grid: OccupancyGrid, memory: NodeMemory, goal: tuple[float, float],
         params: StepParams | None = None) -> Decision:
    """One cycle of Algorithm 1 (see the module notes); ``grid`` and ``memory`` are updated in place.

    The same as :func:`observe` followed, when it asks for one, by :func:`select`.
    """
    p = params if params is not None else StepParams()
    decision = observe(scan, pose, grid, memory, goal, p)
    return decision if decision is not None else select(grid, memory, pose, goal, p)


def observe(scan: Scan, pose: Pose2D, grid: OccupancyGrid, memory: NodeMemory, goal: tuple[float, float],
            params: StepParams | None = None) -> Decision | None:
    """The cheap part of a cycle: fold in what the scan shows and decide whether a new selection is due.

    Returns the decision when none is (the goal reached, or the target held), or None when
    :func:`select` must choose the next target. A caller with a deadline (the mission loop) sends its
    command first and selects after, in the slack before the next SIP.
    """
    p = params if params is not None else StepParams()
    goal_xy = np.asarray(goal, dtype=np.float64)
    if not np.array_equal(goal_xy, memory.goal):
        memory.set_goal(goal_xy)
    if p.update_map:
        grid.update(scan, pose, p.laser_mount)
    robot = np.array(pose[:2], dtype=np.float64)
    if float(np.hypot(*(goal_xy - robot))) <= p.goal_tolerance:
        memory.set_goal(goal_xy)
        return Decision(Outcome.GOAL_REACHED, target=goal_xy, reason="goal reached")

    memory.cycle += 1
    laser_pose = laser_pose_in_map(pose, p.laser_mount)
    reselect = memory.delete_near_hits(_hits(scan, laser_pose), robot)
    reselect |= memory.visit_near(robot)
    memory.leave_trail(robot)
    if p.strategy == "idle":
        memory.add(extract_pois(scan, laser_pose, p.poi))
    if memory.target_reached(robot):
        memory.finish_target()
        reselect = True
    elif memory.note_progress(robot):
        memory.drop_target()
        reselect = True
    if memory.waypoint is not None and memory.path is not None and \
            float(np.hypot(*(memory.waypoint - robot))) <= p.leg_reached_radius:
        reselect = True  # an intermediate waypoint on the path is reached: plan the next leg
    seen = _goal_visible_fine(grid, robot, goal_xy)
    if seen and not memory.goal_seen and not memory.target_is_goal:
        reselect = True  # the goal just came into sight on the map
    memory.goal_seen = seen
    if not (reselect or memory.reselect_due()) and memory.waypoint is not None:
        return Decision(Outcome.WAYPOINT, memory.waypoint, memory.target, memory.path, "held")
    return None


def select(grid: OccupancyGrid, memory: NodeMemory, pose: Pose2D, goal: tuple[float, float],
           params: StepParams | None = None) -> Decision:
    """Choose the next target and the waypoint towards it (the expensive part: costmap and planner)."""
    p = params if params is not None else StepParams()
    goal_xy = np.asarray(goal, dtype=np.float64)
    margin = p.planner.snap_radius + p.planner.robot_radius + p.planner.plan_resolution
    grid.ensure_contains(goal_xy[0] - margin, goal_xy[1] - margin, goal_xy[0] + margin, goal_xy[1] + margin)
    return _select(grid, memory, np.array(pose[:2], dtype=np.float64), goal_xy, p)


def _select(grid: OccupancyGrid, memory: NodeMemory, robot: np.ndarray, goal_xy: np.ndarray,
            p: StepParams) -> Decision:
    costmap = build_costmap(grid, p.planner)
    aim = _goal_aim(costmap, goal_xy, p)
    if aim is None:
        memory.goal_suspended = True
    if not memory.goal_suspended and aim is not None and segment_clear(costmap, robot, aim, known_only=True):
        memory.select(goal_xy, is_goal=True, robot_xy=robot)
        memory.waypoint, memory.path = aim.copy(), None
        return Decision(Outcome.WAYPOINT, memory.waypoint, goal_xy, None, "goal in sight")
    if p.strategy == "idle":
        return _select_idle(grid, costmap, memory, robot, goal_xy, aim, p)
    return _select_frontier(costmap, memory, robot, goal_xy, aim, p)


def _select_idle(grid: OccupancyGrid, costmap: Costmap, memory: NodeMemory, robot: np.ndarray,
                 goal_xy: np.ndarray, aim: np.ndarray | None, p: StepParams) -> Decision:
    for _ in range(p.max_plan_attempts):
        if memory.exhausted():
            return Decision(Outcome.GOAL_UNREACHABLE, target=goal_xy, reason="every node exhausted")
        cands = memory.open if memory.goal_suspended else np.concatenate([memory.open, goal_xy[None]])
        i = int(np.argmin(idle_scores(cands, robot, goal_xy, grid, p.idle)))
        is_goal = not memory.goal_suspended and i == len(cands) - 1
        target = cands[i].copy()
        route = _route(costmap, robot, aim if is_goal and aim is not None else target, p)
        if route is None:
            if is_goal:
                memory.goal_suspended = True
            else:
                memory.drop_node(target)
            continue
        memory.select(target, is_goal=is_goal, robot_xy=robot)
        memory.waypoint, memory.path = route
        return Decision(Outcome.WAYPOINT, memory.waypoint, target, memory.path, "idle")
    if memory.exhausted():
        return Decision(Outcome.GOAL_UNREACHABLE, target=goal_xy, reason="every node exhausted")
    return Decision(Outcome.SEARCHING, target=None, reason="no plan to the best candidates yet")


def _select_frontier(costmap: Costmap, memory: NodeMemory, robot: np.ndarray, goal_xy: np.ndarray,
                     aim: np.ndarray | None, p: StepParams) -> Decision:
    exclude = np.concatenate([memory.deleted, memory.reached_targets])
    frontier = nearest_frontier(costmap, robot, exclude, p.frontier, p.planner)
    if frontier is not None:
        memory.select(frontier.point, is_goal=False, robot_xy=robot)
        memory.waypoint, memory.path = _waypoint_on(costmap, frontier.path.waypoints, robot, frontier.point, p)
        return Decision(Outcome.WAYPOINT, memory.waypoint, frontier.point, memory.path, "frontier")
    route = None if memory.goal_suspended or aim is None else _route(costmap, robot, aim, p)
    if route is None:
        return Decision(Outcome.GOAL_UNREACHABLE, target=goal_xy, reason="no frontier left, no path to goal")
    memory.select(goal_xy, is_goal=True, robot_xy=robot)
    memory.waypoint, memory.path = route
    return Decision(Outcome.WAYPOINT, memory.waypoint, goal_xy, memory.path, "goal by path")


def _goal_aim(costmap: Costmap, goal_xy: np.ndarray, p: StepParams) -> np.ndarray | None:
    """Where the robot drives to reach the goal: the goal itself when the robot fits there, else the
    nearest planning cell it fits in that still lies within the arrival radius; None when there is none.

    A goal 0.4 m from a wall is a normal request, but the costmap inflates that wall by the robot's radius
    and the map's walls wander by a localisation error or two: demanding the goal's own cell would suspend
    such a goal for good (measured: simple_rooms task 0 explored every room, stood 3 m from its goal and
    gave up). Only a goal with no room for the robot anywhere within the arrival radius is blocked.
    """
    if is_free(costmap, goal_xy):
        return goal_xy
    cell = snap_to_free(costmap, goal_xy, min(p.planner.snap_radius, 0.9 * p.goal_tolerance))
    return None if cell is None else costmap.to_world(cell[None])[0]


def _route(costmap: Costmap, robot: np.ndarray, target: np.ndarray,
           p: StepParams) -> tuple[np.ndarray, np.ndarray | None] | None:
    """(waypoint, path or None) to reach ``target``, or None when the planner finds no way."""
    if float(np.hypot(*(target - robot))) <= p.direct_range and segment_clear(costmap, robot, target,
                                                                                known_only=False):
        return target.copy(), None
    path = plan(costmap, robot, target, p.planner)
    if path is None:
        return None
    return _lookahead(costmap, path.waypoints, robot, target, p), path.waypoints


def _waypoint_on(costmap: Costmap, waypoints: np.ndarray, robot: np.ndarray, target: np.ndarray,
                 p: StepParams) -> tuple[np.ndarray, np.ndarray | None]:
    """Like :func:`_route` for a path already planned (the frontier search plans anyway)."""
    if float(np.hypot(*(target - robot))) <= p.direct_range and segment_clear(costmap, robot, target,
                                                                                known_only=False):
        return target.copy(), None
    return _lookahead(costmap, waypoints, robot, target, p), waypoints


def _lookahead(costmap: Costmap, waypoints: np.ndarray, robot: np.ndarray, target: np.ndarray,
               p: StepParams) -> np.ndarray:
    """The path point the local policy is sent to.

    G/env takes the first plan point beyond 4 m. Here: the farthest point, at most ``path_lookahead``
    along the pulled path, that is still in free line of sight on the map from the path's start, so the
    local policy is never pointed through a wall corner, not even one it has not seen yet. When that
    point is closer than ``leg_reached_radius`` (the robot stands at a corner), the next corner of the
    path is taken instead when the robot can drive to it straight, else the corner it stands at. "Line of
    sight" is the planner's exact clearance test (:func:`segments_clear`), and the path starts at the
    robot, so the point is never behind a corner the robot would clip.
    """
    pts = np.asarray(waypoints, dtype=np.float64)
    if len(pts) < 2:
        return target.copy()
    seg = np.hypot(*np.diff(pts, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.arange(0.0, min(p.poi.path_lookahead, float(arc[-1])), 0.5 * costmap.resolution)
    s = np.append(s, min(p.poi.path_lookahead, float(arc[-1])))
    j = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(seg) - 1)
    frac = np.where(seg[j] > 0, (s - arc[j]) / np.where(seg[j] > 0, seg[j], 1.0), 0.0)
    dense = pts[j] + (pts[j + 1] - pts[j]) * frac[:, None]
    clear = segments_clear(costmap, np.repeat(pts[:1], len(dense), axis=0), dense, known_only=True)
    n_ok = len(dense) if clear.all() else max(int(np.argmin(clear)), 1)
    pick = dense[n_ok - 1]
    if float(np.hypot(*(pick - robot))) <= p.leg_reached_radius:
        # Nothing farther in sight: the next corner if the robot can drive to it straight (keeping the
        # planner's clearance), else the corner the pick lies at, however close, so no corner is cut.
        beyond = np.nonzero(arc > s[n_ok - 1])[0]
        j = int(beyond[0]) if len(beyond) else len(pts) - 1
        pick = pts[j]
        if j > 1 and not segment_clear(costmap, robot, pick, known_only=True):
            pick = pts[j - 1]
    if float(np.hypot(*(pick - pts[-1]))) < 1e-9:
        return target.copy()
    return pick.copy()


def _hits(scan: Scan, laser_pose: Pose2D) -> np.ndarray:
    """Map-frame points of the beams that returned."""
    valid = scan.valid
    polar = np.stack([np.asarray(scan.angles)[valid], np.asarray(scan.ranges)[valid]], axis=-1)
    return to_map_frame(polar, laser_pose)


def _goal_visible_fine(grid: OccupancyGrid, robot: np.ndarray, goal_xy: np.ndarray) -> bool:
    """Cheap per-cycle test on the fine map (no inflation): every cell from robot to goal is known free.

    It only triggers a re-selection; the selection then confirms with the planner's clearance test.
    """
    n = int(math.ceil(float(np.hypot(*(goal_xy - robot))) / grid.resolution)) + 1
    t = np.linspace(0.0, 1.0, n + 1)[:, None]
    return bool(np.all(grid.states_at(robot + (goal_xy - robot) * t) == 0))
