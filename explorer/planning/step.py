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

Unreachable only when it is true. A plan that fails on a map still being built proves little, so:

* A mission ends unreachable only when no node may be tried, the goal is suspended (or, for ``nf``, has
  no path), and no frontier that the robot's footprint can reach is left on the map (a frontier is a
  known free planning cell next to an unknown one). IDLE falls back to the nearest reachable frontier
  when its nodes run out.
* A node, a frontier or the goal that fails to plan is parked, and comes back when the planner's map
  near it changes (:func:`map_signature`); the goal also when the robot comes near it (see
  :mod:`explorer.planning.nodes`). Only a change brings a target back, and a node or frontier spot is
  given up after a few failures, so a sealed room still ends after about one pass over what the robot
  can reach, with no retrying of the same target on the same map.
* A frontier search that ran out of A* calls before finding a reachable frontier leaves the rest for the
  next selection (:attr:`Outcome.SEARCHING`), it is not the end.
* Nothing ends before the robot has looked around (the first selection never does, nor any before its
  scans have swept a full turn or it drove off its start), nor on a verdict that has not held for
  15 s of turning and looking (a person mapped across a door closes it for a while), and nothing is
  judged while the robot stands where the planner cannot place it: it turns in place and looks instead.
  Where the robot stands counts as free to the planner (:func:`with_robot_spot_free`): it fits there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np

from explorer.mapping.occupancy import OccupancyGrid
from explorer.planning.frontier import Frontier, FrontierParams, FrontierSearch, search_frontiers
from explorer.planning.idle import IdleParams, distance_term, idle_scores
from explorer.planning.nodes import NodeMemory, Signature
from explorer.planning.path import (Costmap, PlannerParams, build_costmap, is_free, plan, segment_clear,
                                    segments_clear, snap_to_free, with_robot_spot_free)
from explorer.planning.poi import PoiParams, extract_pois, laser_pose_in_map, to_map_frame
from p3dx_driver.errors import ConfigError
from p3dx_driver.lasers.scan import Scan

Pose2D = tuple[float, float, float]
STRATEGIES = ("idle", "nf", "idle_nomap")


class Outcome(str, Enum):
    """What a step decided."""

    WAYPOINT = "waypoint"  #: drive to ``Decision.waypoint``
    #: no target this cycle (the plans tried failed, frontiers are left to try, or the robot has not
    #: looked around yet): turn in place and look
    SEARCHING = "searching"
    GOAL_REACHED = "goal_reached"  #: within ``goal_tolerance`` of the goal: stop
    #: no node is left, no frontier is reachable and the goal is out of reach: stop
    GOAL_UNREACHABLE = "goal_unreachable"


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

    :ivar strategy: ``"idle"`` (GDAE), ``"nf"`` (nearest frontier baseline) or ``"idle_nomap"`` (IDLE
        without its map-information term: the baseline of GDAE's released heuristic).
    :ivar laser_mount: the laser's pose (x, y, yaw) in the robot frame.
    :ivar goal_tolerance: the mission ends this close to the goal (m). 1.5 m (G/env).
    :ivar direct_range: a target this close and in line of sight is driven to directly; farther ones go
        through the planner (m). 5 m (G/env: the plan is used when the goal is more than 5 m away).
    :ivar leg_reached_radius: a waypoint on a path counts as reached this close, and the next leg is
        planned (m). Ours: 0.5 m, two robot radii; the 1.0 m target radius would skip corners.
    :ivar max_plan_attempts: candidates tried per cycle when plans fail (ours); each failure parks that
        node until the map near it changes, so the next cycle continues where this one stopped.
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
    memory.note_pose(pose, _field_of_view(scan))
    laser_pose = laser_pose_in_map(pose, p.laser_mount)
    reselect = memory.approach_goal(robot)  # a suspended goal is worth a new try from up close
    reselect |= memory.delete_near_hits(_hits(scan, laser_pose), robot)
    reselect |= memory.visit_near(robot)
    memory.leave_trail(robot)
    if p.strategy in ("idle", "idle_nomap"):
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
    """Choose the next target and the waypoint towards it (the expensive part: costmap and planner).

    Never :attr:`Outcome.GOAL_UNREACHABLE` at the first selection of a mission, nor before the robot has
    looked around (:meth:`NodeMemory.looked_around`): a robot that starts facing a wall has seen too
    little to say. It gets :attr:`Outcome.SEARCHING` instead, which turns it in place; and so it does
    while a verdict is being confirmed (:meth:`NodeMemory.confirm_unreachable`): the verdict must hold
    for a while of turning and looking, with no target found in between.
    """
    p = params if params is not None else StepParams()
    goal_xy = np.asarray(goal, dtype=np.float64)
    margin = p.planner.snap_radius + p.planner.robot_radius + p.planner.plan_resolution
    grid.ensure_contains(goal_xy[0] - margin, goal_xy[1] - margin, goal_xy[0] + margin, goal_xy[1] + margin)
    first = memory.selections == 0
    memory.selections += 1
    decision = _select(grid, memory, np.array(pose[:2], dtype=np.float64), goal_xy, p)
    if decision.outcome is Outcome.GOAL_UNREACHABLE and (first or not memory.looked_around()):
        return Decision(Outcome.SEARCHING, target=None, reason=f"looking around first ({decision.reason})")
    if decision.outcome is Outcome.GOAL_UNREACHABLE and not memory.confirm_unreachable():
        return Decision(Outcome.SEARCHING, target=None, reason=f"confirming ({decision.reason})")
    return decision


def map_signature(costmap: Costmap, points: np.ndarray, radius: float) -> np.ndarray:
    """(K, S) int64: the known and blocked planning cells in the square of half-side ``radius`` around
    each point (K, 2), packed into bits; cells outside the costmap count as unknown and not blocked.

    Whether a target that failed to plan deserves another try: equal signatures mean the planner's map
    near it is exactly as it was, so the same plan would fail again. The square is anchored to world
    cells, so the grid growing changes no signature.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    r = int(math.ceil(radius / costmap.resolution))
    off = np.arange(-r, r + 1)
    c = costmap.to_cell(pts)
    iy, ix = c[:, 0, None] + off[None, :], c[:, 1, None] + off[None, :]
    h, w = costmap.blocked.shape
    inside = ((iy >= 0) & (iy < h))[:, :, None] & ((ix >= 0) & (ix < w))[:, None, :]
    cy, cx = np.clip(iy, 0, h - 1)[:, :, None], np.clip(ix, 0, w - 1)[:, None, :]
    bits = np.concatenate([(costmap.known[cy, cx] & inside).reshape(len(pts), -1),
                           (costmap.blocked[cy, cx] & inside).reshape(len(pts), -1)], axis=1)
    packed = np.packbits(bits, axis=1)
    packed = np.pad(packed, ((0, 0), (0, -packed.shape[1] % 8)))
    return packed.view(np.int64)


def _select(grid: OccupancyGrid, memory: NodeMemory, robot: np.ndarray, goal_xy: np.ndarray,
            p: StepParams) -> Decision:
    costmap = build_costmap(grid, p.planner)
    radius = memory.params.retry_radius

    def signature(points: np.ndarray) -> np.ndarray:
        return map_signature(costmap, points, radius)

    memory.wake(signature)
    aim = _goal_aim(costmap, goal_xy, p)
    if aim is None and not memory.goal_suspended:
        memory.suspend_goal(signature(goal_xy[None])[0])
    if not memory.goal_suspended and aim is not None and segment_clear(costmap, robot, aim, known_only=True):
        memory.select(goal_xy, is_goal=True, robot_xy=robot)
        memory.waypoint, memory.path = aim.copy(), None
        return Decision(Outcome.WAYPOINT, memory.waypoint, goal_xy, None, "goal in sight")
    if snap_to_free(costmap, robot, p.planner.snap_radius) is None:
        # Every plan would fail for the robot's own sake: that says nothing about the targets.
        return Decision(Outcome.SEARCHING, target=None, reason="robot off the planning grid")
    # Plans start where the robot stands, which it fits (the signatures stay on the map's own costmap,
    # so the robot moving about wakes no parked target).
    planning = with_robot_spot_free(costmap, robot, p.planner.robot_radius, p.planner.tight_cost)
    if p.strategy in ("idle", "idle_nomap"):
        return _select_idle(grid, planning, memory, robot, goal_xy, aim, p, signature)
    return _select_frontier(planning, memory, robot, goal_xy, aim, p, signature)


def _select_idle(grid: OccupancyGrid, costmap: Costmap, memory: NodeMemory, robot: np.ndarray,
                 goal_xy: np.ndarray, aim: np.ndarray | None, p: StepParams, signature: Signature) -> Decision:
    """IDLE's best candidate, the goal among them while it is not suspended.

    The goal, once planned to, is scored with its path length for distance instead of the straight line
    (:func:`_routed_goal_score`), and the candidates are ranked again with that score.
    """
    scoring = p.idle if p.strategy == "idle" else replace(p.idle, map_term=False)
    goal_route: tuple[tuple[np.ndarray, np.ndarray | None], float] | None = None  # route, its score
    for _ in range(p.max_plan_attempts):
        nodes = memory.candidates()
        if len(nodes) == 0 and memory.goal_suspended:
            return _idle_fallback(costmap, memory, robot, goal_xy, p, signature)
        cands = nodes if memory.goal_suspended else np.concatenate([nodes, goal_xy[None]])
        scores = idle_scores(cands, robot, goal_xy, grid, scoring)
        if goal_route is not None and not memory.goal_suspended:
            scores[-1] = goal_route[1]
        i = int(np.argmin(scores))
        is_goal = not memory.goal_suspended and i == len(cands) - 1
        target = cands[i].copy()
        if is_goal and goal_route is not None:
            route = goal_route[0]
        else:
            route = _route(costmap, robot, aim if is_goal and aim is not None else target, p)
        if is_goal and route is not None and goal_route is None and route[1] is not None:
            goal_route = route, _routed_goal_score(scores[-1], robot, goal_xy, route[1], scoring)
            if len(nodes) and goal_route[1] > float(scores[:-1].min()):
                continue  # by its path the goal is farther than a node: rank again
        if route is None:
            if is_goal:
                memory.suspend_goal(signature(goal_xy[None])[0])
            else:
                memory.park_node(target, signature(target[None])[0])
            continue
        memory.select(target, is_goal=is_goal, robot_xy=robot)
        memory.waypoint, memory.path = route
        return Decision(Outcome.WAYPOINT, memory.waypoint, target, memory.path, "idle")
    if memory.exhausted():
        return _idle_fallback(costmap, memory, robot, goal_xy, p, signature)
    return Decision(Outcome.SEARCHING, target=None, reason="no plan to the best candidates yet")


def _routed_goal_score(straight_score: float, robot: np.ndarray, goal_xy: np.ndarray, path: np.ndarray,
                       params: IdleParams) -> float:
    """The goal's IDLE score with the planned ``path``'s length in place of the straight-line distance.

    Why: IDLE measures every candidate in a straight line, but the goal, once out of sight, is reached
    by the path. Where a wall lies between, the line shrinks as the robot drives toward the wall and
    grows as it follows the path round, so a node and the goal took turns winning (measured:
    hospital_narrow task 2, a POI by a door too tight to pass and a goal 16 m round by the corridor, the
    robot circling its start room for 600 s, even on the true map). A node's own line to the goal stays
    optimistic: that is what makes IDLE explore.
    """
    straight = float(np.hypot(*(goal_xy - robot)))
    length = float(np.sum(np.hypot(*np.diff(np.asarray(path, dtype=np.float64), axis=0).T)))
    return straight_score - float(distance_term(straight, params)) + float(distance_term(max(length, straight), params))


def _idle_fallback(costmap: Costmap, memory: NodeMemory, robot: np.ndarray, goal_xy: np.ndarray,
                   p: StepParams, signature: Signature) -> Decision:
    """IDLE with no node to try and the goal suspended: the nearest reachable frontier, as ``nf`` would,
    since the POI rules miss openings a frontier shows; unreachable only when none is left."""
    search = _search_frontiers(costmap, memory, robot, p, signature)
    if search.best is not None:
        return _to_frontier(costmap, memory, robot, search.best, p)
    return _last_resort(costmap, memory, robot, goal_xy, p, search, "no node open, no reachable frontier")


def _select_frontier(costmap: Costmap, memory: NodeMemory, robot: np.ndarray, goal_xy: np.ndarray,
                     aim: np.ndarray | None, p: StepParams, signature: Signature) -> Decision:
    search = _search_frontiers(costmap, memory, robot, p, signature)
    if search.best is not None:
        return _to_frontier(costmap, memory, robot, search.best, p)
    route = None if memory.goal_suspended or aim is None else _route(costmap, robot, aim, p)
    if route is not None:
        memory.select(goal_xy, is_goal=True, robot_xy=robot)
        memory.waypoint, memory.path = route
        return Decision(Outcome.WAYPOINT, memory.waypoint, goal_xy, memory.path, "goal by path")
    return _last_resort(costmap, memory, robot, goal_xy, p, search, "no reachable frontier left, no path to goal")


def _last_resort(costmap: Costmap, memory: NodeMemory, robot: np.ndarray, goal_xy: np.ndarray, p: StepParams,
                 search: FrontierSearch, reason: str) -> Decision:
    """No frontier found and no other target: keep searching while frontiers are left untried, else take
    a second look at one given up earlier, else the goal is unreachable (for ``reason``)."""
    if search.untried:
        return Decision(Outcome.SEARCHING, target=None, reason="frontiers left to plan to")
    second = _second_look(costmap, memory, robot, p)
    if second is not None:
        return second
    return Decision(Outcome.GOAL_UNREACHABLE, target=goal_xy, reason=reason)


def _search_frontiers(costmap: Costmap, memory: NodeMemory, robot: np.ndarray, p: StepParams,
                      signature: Signature) -> FrontierSearch:
    """The frontier search, skipping the spots given up or reached and the parked frontiers whose map
    has not changed, and keeping the target pursued while it is still a reachable frontier; the
    frontiers it fails to plan to are parked."""
    exclude = np.concatenate([memory.deleted, memory.reached_targets, memory.parked_frontiers.waiting_points()])
    prefer = None if memory.target_is_goal else memory.target
    search = search_frontiers(costmap, robot, exclude, p.frontier, p.planner, prefer)
    if len(search.failed):
        for point, sig in zip(search.failed, signature(search.failed)):
            memory.park_frontier(point, sig, p.frontier.exclude_radius)
    return search


def _second_look(costmap: Costmap, memory: NodeMemory, robot: np.ndarray, p: StepParams) -> Decision | None:
    """The last check before "unreachable": a frontier the search skipped (given up, reached, parked)
    that the planner reaches now, pursued once more, as often as it comes to this.

    Measured without it: nearest frontier ended 3 of 30 dev-world missions unreachable while its own
    map still held a frontier the planner reached, one it had dropped earlier for lack of progress.
    Capped at three a mission, it still ended 3 of 80 generalisation missions so (building_7000038
    task 1: the one frontier left, a 52-cell shadow in a room already entered, dropped for lack of
    progress again after the three looks were spent). A frontier the planner reaches is a way on, so
    while one is on the map the mission goes on, to its time limit if the robot never gets there.
    "Unreachable" is said only of a map with none.
    """
    search = search_frontiers(costmap, robot, None, p.frontier, p.planner, None)
    if search.best is None:
        return None
    decision = _to_frontier(costmap, memory, robot, search.best, p)
    return Decision(decision.outcome, decision.waypoint, decision.target, decision.path, "frontier, second look")


def _to_frontier(costmap: Costmap, memory: NodeMemory, robot: np.ndarray, frontier: Frontier,
                 p: StepParams) -> Decision:
    memory.select(frontier.point, is_goal=False, robot_xy=robot)
    memory.waypoint, memory.path = _waypoint_on(costmap, frontier.path.waypoints, robot, frontier.point, p)
    return Decision(Outcome.WAYPOINT, memory.waypoint, frontier.point, memory.path, "frontier")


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
    along the pulled path and never past its first corner farther than ``leg_reached_radius`` from the
    robot, that is still in free line of sight on the map from the path's start, so the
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
    # Never past the first corner the robot has not reached: a chord past it cuts the corner with the
    # planner's bare clearance, inside the supervisor's band at a door jamb.
    ahead = np.nonzero(np.hypot(*(pts[1:] - robot).T) > p.leg_reached_radius)[0]
    horizon = min(p.poi.path_lookahead, float(arc[1 + ahead[0]] if len(ahead) else arc[-1]))
    s = np.arange(0.0, horizon, 0.5 * costmap.resolution)
    s = np.append(s, horizon)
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
        if j > 1 and not segment_clear(costmap, robot, pick, known_only=True) and \
                float(np.hypot(*(pts[j - 1] - robot))) > p.leg_reached_radius:
            # Back to the corner the pick lies at, unless the robot already stands there: then that
            # waypoint would count as reached at once, forever (measured: a robot 4 cm from its corner
            # in a doorway turned on the spot for a minute); the leg on from that corner is clear by
            # construction of the pulled path.
            pick = pts[j - 1]
    if float(np.hypot(*(pick - pts[-1]))) < 1e-9:
        return target.copy()
    return pick.copy()


def _hits(scan: Scan, laser_pose: Pose2D) -> np.ndarray:
    """Map-frame points of the beams that returned."""
    valid = scan.valid
    polar = np.stack([np.asarray(scan.angles)[valid], np.asarray(scan.ranges)[valid]], axis=-1)
    return to_map_frame(polar, laser_pose)


def _field_of_view(scan: Scan) -> float:
    """The angle the scan's beams span (rad): first to last beam plus one beam's spacing."""
    a = np.asarray(scan.angles, dtype=np.float64)
    if len(a) < 2:
        return 0.0
    span = float(a.max() - a.min())
    return min(span + span / (len(a) - 1), 2.0 * math.pi)


def _goal_visible_fine(grid: OccupancyGrid, robot: np.ndarray, goal_xy: np.ndarray) -> bool:
    """Cheap per-cycle test on the fine map (no inflation): every cell from robot to goal is known free.

    It only triggers a re-selection; the selection then confirms with the planner's clearance test.
    The line is sampled once per cell and walked from the robot, stopping at the first cell that is not
    free (:meth:`OccupancyGrid.all_free_at`): the line to a goal 100 m away is 2 000 cells, and the first
    few metres nearly always settle it, so the cycle does not grow with the distance to the goal.
    """
    length = float(np.hypot(*(goal_xy - robot)))
    n = int(math.ceil(length / grid.resolution)) + 1
    return grid.all_free_at(robot, goal_xy - robot, np.linspace(0.0, 1.0, n + 1))


