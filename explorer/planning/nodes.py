"""Node memory: the open, visited and deleted POIs, and the rules that keep them few and honest.

GDAE keeps three lists (fact sheet 3.3-3.4): open nodes the robot may still go to, closed (visited) nodes
that record where it has been, and deleted nodes that turned out to sit on an obstacle. New POIs are
accepted only away from all of them, so a corridor seen scan after scan does not pile up hundreds of
nodes. Departures from the released code, all for the mission's sake:

* The global goal is not an open node and is never deleted. The released code deletes it like any node
  when a laser hit lands near it, after which an unreachable-looking goal is silently forgotten and the
  robot explores forever. Here the goal is *suspended* when it is blocked or fails as a waypoint, and
  comes back when there is a reason to try again: a new POI is accepted or a target reached (new
  knowledge), the planner's map within ``retry_radius`` of the goal changed, or the robot comes within
  ``retry_radius`` of it (it may see a way in from there).
* A node the planner finds no path to is *parked*, not deleted: "no path on this map" is not "no path",
  and a map still being built says the first far too often. A parked node stays in the open list (so the
  vicinity rules, laser-hit deletions and visits still apply to it) but is no candidate until the
  planner's map near it changes. A node that failed ``max_plan_failures`` times is deleted for good: a
  map that flickers near it (a wall cell at the occupancy threshold) must not bring it back forever.
  Map frontiers that fail to plan are parked the same way (:attr:`NodeMemory.parked_frontiers`).
* A waypoint is dropped for lack of *progress* (its distance did not shrink for N cycles), not for
  time since selection, and it goes to the deleted list so the same spot is not re-proposed at once.
  The distance is the one left *along the path* while the target is reached by the planner: the way to
  it may lead away from it first. Measured by the straight line, the goal was suspended after 30 s of
  driving up a dead-end wing toward the corridor its path took (building_7000009 task 0), and IDLE
  went back down the wing to the node nearest the goal, three times.

The memory does not know the costmap: what "the map near a point" is, is a *signature* the caller
computes (see :func:`explorer.planning.step.map_signature`) and hands to :meth:`NodeMemory.wake`.
:meth:`exhausted` says when no node is left to try and the goal is suspended; Algorithm 1 then falls back
to the map's frontiers, and only ends once none of those is reachable either.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from p3dx_driver.errors import ConfigError


@dataclass(frozen=True)
class NodeParams:
    """Node-memory rules (G/args and G/env unless marked).

    :ivar node_vicinity: a new POI within this of an open or visited node is rejected (m). 2.5 m.
    :ivar deleted_node_vicinity: ... or within this of a deleted node (m). 0.75 m.
    :ivar delete_range: an open node within this of a laser hit is deleted (m). 0.3 m.
    :ivar hit_check_range: only hits closer than this delete nodes (m). 7.5 m.
    :ivar reached_radius: open nodes this close to the robot become visited (m). 0.75 m.
    :ivar waypoint_reached_radius: the current target counts as reached this close (m). 1.0 m.
    :ivar trail_period: every this many cycles the robot position joins the visited list. 30.
    :ivar trail_spacing: ... unless a visited node is this close (m). 0.85 m.
    :ivar max_open: FIFO cap of open nodes. 400.
    :ivar max_visited: FIFO cap of visited nodes. 500.
    :ivar max_deleted: FIFO cap of deleted nodes. 500.
    :ivar no_progress_cycles: a target is dropped after this many cycles without progress. Ours: 300
        (30 s at 10 Hz); the released 700 counted unthrottled loop iterations since selection.
    :ivar min_progress: getting this much closer than the best distance so far counts as progress (m).
        Ours: 0.25 m, one robot radius.
    :ivar reselect_period: the target is re-chosen every this many cycles. 50 (``update_rate``).
    :ivar seed_ahead: the first node, this far ahead of the start pose (m). 4.5 m (the released code
        seeds (4.5, 0) in the map frame, i.e. ahead of a robot that starts at the origin facing +x).
    :ivar retry_radius: a parked node or frontier, or the suspended goal, is tried again when the
        planner's map within this of it changed; the suspended goal also when the robot comes this close
        (m). Ours: 3 m, a few robot lengths: what the robot sees from there decides whether a way in exists.
    :ivar max_plan_failures: a node (or a frontier spot) the planner failed to reach this many times,
        each time after the map near it changed, is deleted for good. Ours: 3; it bounds the retries
        where the map flickers.
    :ivar look_around_turn: no mission ends unreachable before the robot's scans have swept this much
        heading (rad): its turning since the start plus the scanner's field of view ... Ours: a full
        turn, so a robot with a 180 deg scanner that starts facing a wall has seen behind it first.
    :ivar look_around_travel: ... or it has travelled this far (m). Ours: 1 m; by then it has seen
        beyond its start.
    :ivar confirm_unreachable_cycles: an "unreachable" verdict must hold this many cycles, the robot
        turning in place and looking, before the mission ends on it. Ours: 150 (15 s at 10 Hz): a walking
        person mapped across a door closes it until the scans see through the door again (measured: a
        generalisation mission ended unreachable 23 s in, standing in the door it needed, closed by cells
        the true map has free).
    """

    node_vicinity: float = 2.5
    deleted_node_vicinity: float = 0.75
    delete_range: float = 0.3
    hit_check_range: float = 7.5
    reached_radius: float = 0.75
    waypoint_reached_radius: float = 1.0
    trail_period: int = 30
    trail_spacing: float = 0.85
    max_open: int = 400
    max_visited: int = 500
    max_deleted: int = 500
    no_progress_cycles: int = 300
    min_progress: float = 0.25
    reselect_period: int = 50
    seed_ahead: float = 4.5
    retry_radius: float = 3.0
    max_plan_failures: int = 3
    look_around_turn: float = 2.0 * math.pi
    look_around_travel: float = 1.0
    confirm_unreachable_cycles: int = 150

    def __post_init__(self) -> None:
        if min(self.trail_period, self.max_open, self.max_visited, self.max_deleted,
               self.no_progress_cycles, self.reselect_period, self.max_plan_failures) < 1:
            raise ConfigError("periods, counts and caps must be >= 1")
        if self.confirm_unreachable_cycles < 0:
            raise ConfigError("confirm_unreachable_cycles must be >= 0 (0: a verdict ends the mission at once)")
        if min(self.retry_radius, self.look_around_turn, self.look_around_travel) < 0:
            raise ConfigError("retry_radius and the look-around thresholds must be >= 0")


def _empty() -> np.ndarray:
    return np.zeros((0, 2))


def _near_any(points: np.ndarray, nodes: np.ndarray, radius: float) -> np.ndarray:
    """Bool (len(points),): which points lie within ``radius`` of any node.

    A compiled loop that stops at the first node in reach: it runs every scan, for the scan's hits
    against the open nodes and for its POIs against hundreds of visited ones, where the distance matrix
    as array code cost more than the comparisons."""
    if len(nodes) == 0 or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    return _near_any_loop(np.asarray(points, dtype=np.float64).reshape(-1, 2),
                          np.asarray(nodes, dtype=np.float64).reshape(-1, 2), float(radius) * float(radius))


@numba.njit(cache=True, nogil=True)
def _near_any_loop(points: np.ndarray, nodes: np.ndarray, r2: float) -> np.ndarray:  # pragma: no cover - compiled
    out = np.zeros(points.shape[0], dtype=np.bool_)
    for i in range(points.shape[0]):
        for j in range(nodes.shape[0]):
            dx, dy = points[i, 0] - nodes[j, 0], points[i, 1] - nodes[j, 1]
            if dx * dx + dy * dy <= r2:
                out[i] = True
                break
    return out


def compile_kernels() -> None:
    """Compile (or load from numba's cache) the node memory's kernel now, not in a control cycle."""
    _near_any_loop(np.zeros((1, 2)), np.zeros((1, 2)), 1.0)


def _rows_in(points: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Bool (len(points),): which points are, exactly, one of ``nodes`` (a sort, not a distance matrix:
    it runs on every scan's POIs against hundreds of nodes)."""
    if len(nodes) == 0 or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    return np.isin(points[:, 0] + 1j * points[:, 1], nodes[:, 0] + 1j * nodes[:, 1])


def _push(nodes: np.ndarray, new: np.ndarray, cap: int) -> np.ndarray:
    """Append ``new`` (K, 2) and keep the newest ``cap`` rows (FIFO)."""
    out = np.concatenate([nodes, np.asarray(new, dtype=np.float64).reshape(-1, 2)])
    return out[-cap:]


#: Signature of the map near each of K points, (K, S) int64: equal rows mean "unchanged near it".
Signature = Callable[[np.ndarray], np.ndarray]


@dataclass
class Parked:
    """Targets the planner found no path to, each waiting for the map near it to change.

    :ivar points: (P, 2) where they are, oldest first.
    :ivar signatures: (P, S) int64: the map near each when its plan last failed.
    :ivar failures: (P,) plan failures so far.
    :ivar waiting: (P,) bool: the map near it has not changed since its last failure, so planning to it
        again would fail again; False once it has (it may be tried).
    """

    points: np.ndarray = field(default_factory=_empty)
    signatures: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=np.int64))
    failures: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    waiting: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def fail(self, point: np.ndarray, signature: np.ndarray, radius: float, cap: int) -> int:
        """Record a failed plan to ``point`` with the map's ``signature`` near it now; returns its
        failures so far. The entry within ``radius`` counts it (a frontier's point moves a little as its
        cluster grows), else a new one does; at most ``cap`` entries are kept (FIFO)."""
        q = np.asarray(point, dtype=np.float64).reshape(2)
        sig = np.asarray(signature, dtype=np.int64).reshape(1, -1)
        d = np.hypot(self.points[:, 0] - q[0], self.points[:, 1] - q[1]) if len(self.points) else np.zeros(0)
        if len(d) and float(d.min()) <= radius:
            i = int(np.argmin(d))
            self.signatures[i], self.waiting[i] = sig[0], True
            self.failures[i] += 1
            return int(self.failures[i])
        self.points = np.concatenate([self.points, q[None]])[-cap:]
        self.signatures = np.concatenate([self.signatures.reshape(-1, sig.shape[1]), sig])[-cap:]
        self.failures = np.append(self.failures, 1)[-cap:]
        self.waiting = np.append(self.waiting, True)[-cap:]
        return 1

    def wake(self, signature: Signature) -> None:
        """Entries whose map changed stop waiting. Only waiting entries are looked at: the others
        are free to be tried already."""
        idx = np.nonzero(self.waiting)[0]
        if len(idx):
            self.waiting[idx] = (signature(self.points[idx]) == self.signatures[idx]).all(axis=1)

    def waiting_points(self) -> np.ndarray:
        """(W, 2): the entries that may not be tried yet."""
        return self.points[self.waiting]

    def keep(self, mask: np.ndarray) -> None:
        """Forget the entries where ``mask`` (P,) is False."""
        self.points, self.signatures = self.points[mask], self.signatures[mask]
        self.failures, self.waiting = self.failures[mask], self.waiting[mask]


@dataclass
class NodeMemory:
    """What the global layer remembers between cycles. Mutated in place by its rules.

    :ivar goal: the global goal (x, y) in the map frame.
    :ivar params: the rules' thresholds.
    :ivar open: (N, 2) open nodes, oldest first.
    :ivar visited: (M, 2) visited (closed) nodes.
    :ivar deleted: (K, 2) deleted nodes.
    :ivar reached_targets: (R, 2) targets reached so far (nearest frontier skips these).
    :ivar parked_nodes: open nodes the planner found no path to (see the module notes).
    :ivar parked_frontiers: frontier points the planner found no path to; the frontier search skips the
        waiting ones.
    :ivar goal_suspended: the goal failed or is blocked; it is not a candidate until one of the reasons in
        the module notes brings it back.
    :ivar goal_signature: the map near the goal when it was suspended; None until the next selection
        records it (a suspension for lack of progress happens where no costmap is at hand).
    :ivar goal_near: the robot was within ``retry_radius`` of the goal last cycle.
    :ivar target: the node (or the goal) currently pursued, or None.
    :ivar target_is_goal: whether ``target`` is the global goal.
    :ivar waypoint: where the local policy is sent now: the target, or a point on the path to it.
    :ivar path: string-pulled path (P, 2) to the target when backtracking, else None.
    :ivar goal_seen: the goal was in line of sight on the fine map last cycle.
    :ivar cycle: cycles seen.
    :ivar since_selection: cycles since the target was last chosen.
    :ivar best_distance: the nearest the robot has come to the target since it was chosen (m), along the
        path while there is one (:meth:`note_progress`).
    :ivar stalled: cycles since the last progress towards the target.
    :ivar progress_path: the path ``best_distance`` was last measured along (a new plan restarts it).
    :ivar selections: selections made so far.
    :ivar last_pose: the pose of the last cycle, or None before the first.
    :ivar turned: how far the robot has turned since the first cycle, all turns added (rad).
    :ivar travelled: how far it has driven since the first cycle (m).
    :ivar field_of_view: the widest scan seen (rad).
    :ivar unreachable_since: the cycle at which the verdict "unreachable" was first given since the last
        target, or None (see :meth:`confirm_unreachable`).
    """

    goal: np.ndarray
    params: NodeParams = field(default_factory=NodeParams)
    open: np.ndarray = field(default_factory=_empty)
    visited: np.ndarray = field(default_factory=_empty)
    deleted: np.ndarray = field(default_factory=_empty)
    reached_targets: np.ndarray = field(default_factory=_empty)
    parked_nodes: Parked = field(default_factory=Parked)
    parked_frontiers: Parked = field(default_factory=Parked)
    goal_suspended: bool = False
    goal_signature: np.ndarray | None = None
    goal_near: bool = False
    target: np.ndarray | None = None
    target_is_goal: bool = False
    waypoint: np.ndarray | None = None
    path: np.ndarray | None = None
    goal_seen: bool = False
    cycle: int = 0
    since_selection: int = 0
    best_distance: float = float("inf")
    stalled: int = 0
    progress_path: np.ndarray | None = None
    selections: int = 0
    last_pose: tuple[float, float, float] | None = None
    turned: float = 0.0
    travelled: float = 0.0
    field_of_view: float = 0.0
    unreachable_since: int | None = None

    @classmethod
    def start(cls, goal: tuple[float, float], start_pose: tuple[float, float, float],
              params: NodeParams | None = None) -> NodeMemory:
        """Memory for a new mission: the start position visited, one seed node ahead of it."""
        p = params if params is not None else NodeParams()
        x, y, yaw = start_pose
        seed = np.array([[x + p.seed_ahead * np.cos(yaw), y + p.seed_ahead * np.sin(yaw)]])
        return cls(goal=np.asarray(goal, dtype=np.float64), params=p, open=seed, visited=np.array([[x, y]]))

    def new_leg(self, goal: tuple[float, float]) -> None:
        """The next goal of a route. What was learnt about the building stays (the open, visited and
        deleted nodes, the parked ones, the frontiers reached); what was about the old goal and the target
        chosen for it goes."""
        self.goal = np.asarray(goal, dtype=np.float64)
        self.goal_suspended, self.goal_signature, self.goal_near, self.goal_seen = False, None, False, False
        self.target, self.target_is_goal, self.waypoint, self.path = None, False, None, None
        self.since_selection, self.best_distance, self.stalled, self.progress_path = 0, float("inf"), 0, None
        self.unreachable_since = None

    # ------------------------------------------------------------------ acceptance
    def add(self, points: np.ndarray) -> int:
        """Accept the POIs (K, 2) that respect the vicinity rules; returns how many were accepted.

        POIs are taken one by one, so two candidates from the same scan closer than ``node_vicinity``
        give one node. A parked node still waiting keeps new POIs away only as a deleted one does, as
        the released code's deletion of it would: a reachable spot beside an unreachable one is still
        taken. Any acceptance lifts a goal suspension.
        """
        p = self.params
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(pts) == 0:
            return 0
        waiting = self._waiting()
        keep = ~(_near_any(pts, np.concatenate([self.open[~waiting], self.visited, self.goal[None]]), p.node_vicinity)
                 | _near_any(pts, np.concatenate([self.deleted, self.open[waiting]]), p.deleted_node_vicinity))
        accepted: list[np.ndarray] = []
        for q in pts[keep]:
            if not accepted or not _near_any(q[None], np.array(accepted), p.node_vicinity)[0]:
                accepted.append(q)
        if accepted:
            self.open = _push(self.open, np.array(accepted), p.max_open)
            self.goal_suspended = False
        return len(accepted)

    # ------------------------------------------------------------------ plan failures and retries
    def candidates(self) -> np.ndarray:
        """(C, 2): the open nodes that may be tried, i.e. all but the parked ones still waiting."""
        return self.open[~self._waiting()]

    def park_node(self, node: np.ndarray, signature: np.ndarray) -> bool:
        """The planner found no path to the open ``node``; ``signature`` is the map near it now.

        It waits, still open, until the map near it changes; on its ``max_plan_failures``-th failure it is
        deleted instead (returns True then). Either way it stops being the target.
        """
        q = np.asarray(node, dtype=np.float64)
        failures = self.parked_nodes.fail(q, signature, 1e-9, self.params.max_open)
        if self._is_target(q[None]):
            self._clear_target()
        if failures < self.params.max_plan_failures:
            return False
        self.drop_node(q)
        return True

    def park_frontier(self, point: np.ndarray, signature: np.ndarray, radius: float) -> bool:
        """The planner found no path to the frontier at ``point``: as :meth:`park_node`; a frontier spot
        (the entry within ``radius``) that failed ``max_plan_failures`` times joins the deleted list, which
        the frontier search skips for good (returns True then)."""
        q = np.asarray(point, dtype=np.float64)
        p = self.params
        if self.parked_frontiers.fail(q, signature, radius, p.max_deleted) < p.max_plan_failures:
            return False
        self.parked_frontiers.keep(np.hypot(*(self.parked_frontiers.points - q).T) > radius)
        self.deleted = _push(self.deleted, q[None], p.max_deleted)
        return True

    def suspend_goal(self, signature: np.ndarray | None = None) -> None:
        """The goal is blocked or failed: no candidate until a reason to retry (module notes). Without a
        ``signature`` of the map near it, the next :meth:`wake` records one."""
        self.goal_suspended = True
        self.goal_signature = None if signature is None else np.asarray(signature, dtype=np.int64).copy()

    def wake(self, signature: Signature) -> None:
        """Bring back what the map changed near: parked nodes and frontiers, the suspended goal.

        ``signature`` maps points (K, 2) to the map near each ((K, S) int64) on the map the next selection
        plans on. Parked entries of nodes that have left the open list (visited, deleted) are dropped.
        """
        self.parked_nodes.keep(_rows_in(self.parked_nodes.points, self.open))
        self.parked_nodes.wake(signature)
        self.parked_frontiers.wake(signature)
        if self.goal_suspended:
            now = signature(self.goal[None])[0]
            if self.goal_signature is None:
                self.goal_signature = now
            elif not np.array_equal(now, self.goal_signature):
                self.goal_suspended = False

    def approach_goal(self, robot_xy: np.ndarray) -> bool:
        """Note whether the robot is within ``retry_radius`` of the goal; coming that close lifts a goal
        suspension (returns True then: worth a new selection). Cheap: one distance per cycle."""
        near = float(np.hypot(*(self.goal - np.asarray(robot_xy, dtype=np.float64)))) <= self.params.retry_radius
        came = near and not self.goal_near
        self.goal_near = near
        if came and self.goal_suspended:
            self.goal_suspended = False
            return True
        return False

    def note_pose(self, pose: tuple[float, float, float], field_of_view: float) -> None:
        """Add this cycle's turn and drive to :attr:`turned` and :attr:`travelled`; ``field_of_view`` is
        the angle this cycle's scan spans (rad)."""
        self.field_of_view = max(self.field_of_view, field_of_view)
        if self.last_pose is not None:
            x, y, yaw = self.last_pose
            self.turned += abs(math.remainder(pose[2] - yaw, 2.0 * math.pi))
            self.travelled += math.hypot(pose[0] - x, pose[1] - y)
        self.last_pose = (float(pose[0]), float(pose[1]), float(pose[2]))

    def looked_around(self) -> bool:
        """Whether the robot has seen all around or driven off its start: before that, what the map
        shows is too little to call the goal unreachable (the robot may just be facing a wall)."""
        p = self.params
        return self.turned + self.field_of_view >= p.look_around_turn or self.travelled >= p.look_around_travel

    def confirm_unreachable(self) -> bool:
        """Whether an "unreachable" verdict, given again now, has held ``confirm_unreachable_cycles``
        since it was first given (the clock starts at the first call; :meth:`select` stops it)."""
        if self.unreachable_since is None:
            self.unreachable_since = self.cycle
        return self.cycle - self.unreachable_since >= self.params.confirm_unreachable_cycles

    # ------------------------------------------------------------------ removal
    def delete_near_hits(self, hits: np.ndarray, robot_xy: np.ndarray) -> bool:
        """Delete open nodes within ``delete_range`` of a laser hit closer than ``hit_check_range``.

        The goal is never deleted (see the module notes). Returns whether the target was deleted.
        """
        p = self.params
        h = np.asarray(hits, dtype=np.float64).reshape(-1, 2)
        if len(self.open) == 0 or len(h) == 0:
            return False
        h = h[np.hypot(h[:, 0] - robot_xy[0], h[:, 1] - robot_xy[1]) < p.hit_check_range]
        # Only nodes that a hit could reach are compared, which keeps this O(hits x nearby nodes).
        reach = p.hit_check_range + p.delete_range
        near = np.hypot(self.open[:, 0] - robot_xy[0], self.open[:, 1] - robot_xy[1]) <= reach
        idx = np.nonzero(near)[0]
        gone = idx[_near_any(self.open[idx], h, p.delete_range)]
        return self._move_to_deleted(gone)

    def visit_near(self, robot_xy: np.ndarray) -> bool:
        """Open nodes within ``reached_radius`` of the robot become visited. Returns whether the target did."""
        if len(self.open) == 0:
            return False
        reached = np.nonzero(np.hypot(self.open[:, 0] - robot_xy[0], self.open[:, 1] - robot_xy[1])
                             <= self.params.reached_radius)[0]
        hit_target = self._is_target(self.open[reached])
        self.visited = _push(self.visited, self.open[reached], self.params.max_visited)
        self.open = np.delete(self.open, reached, axis=0)
        if hit_target:
            self._clear_target()
        return hit_target

    def leave_trail(self, robot_xy: np.ndarray) -> None:
        """Every ``trail_period`` cycles, the robot position becomes a visited node (if not near one)."""
        p = self.params
        if self.cycle % p.trail_period == 0 and not _near_any(np.asarray(robot_xy, float)[None], self.visited,
                                                              p.trail_spacing)[0]:
            self.visited = _push(self.visited, np.asarray(robot_xy, float)[None], p.max_visited)

    # ------------------------------------------------------------------ the target
    def select(self, target: np.ndarray, *, is_goal: bool, robot_xy: np.ndarray) -> None:
        """Pursue ``target`` from now on. Re-selecting the same target keeps its progress record, so a
        periodic re-selection cannot hide a target the robot never gets closer to."""
        new = np.asarray(target, dtype=np.float64).copy()
        self.unreachable_since = None
        same = self.target is not None and np.array_equal(new, self.target) and is_goal == self.target_is_goal
        self.target, self.target_is_goal, self.since_selection = new, is_goal, 0
        if not same:
            self.best_distance = float(np.hypot(*(new - robot_xy)))
            self.stalled = 0

    def target_reached(self, robot_xy: np.ndarray) -> bool:
        """Whether the robot is within ``waypoint_reached_radius`` of the target."""
        return self.target is not None and float(np.hypot(*(self.target - robot_xy))) <= \
            self.params.waypoint_reached_radius

    def note_progress(self, robot_xy: np.ndarray) -> bool:
        """Count one cycle towards the target; True when it made no progress for ``no_progress_cycles``."""
        if self.target is None:
            return False
        self.since_selection += 1
        if self.path is not None and len(self.path) >= 2:
            d = remaining_along(self.path, np.asarray(robot_xy, dtype=np.float64))
            if self.path is not self.progress_path:  # a new plan: the distance left is measured anew,
                self.progress_path, self.best_distance = self.path, d  # the stall count goes on
        else:
            d = float(np.hypot(*(self.target - robot_xy)))
        if d <= self.best_distance - self.params.min_progress:
            self.best_distance, self.stalled = d, 0
        else:
            self.stalled += 1
        return self.stalled >= self.params.no_progress_cycles

    def finish_target(self) -> None:
        """The target was reached: a node becomes visited, and what was seen there lifts a goal suspension."""
        if self.target is not None and not self.target_is_goal:
            i = self._index_of(self.target)
            if i is not None:
                self.open = np.delete(self.open, i, axis=0)
            self.visited = _push(self.visited, self.target[None], self.params.max_visited)
            self.reached_targets = _push(self.reached_targets, self.target[None], self.params.max_visited)
            self.goal_suspended = False
        self._clear_target()

    def drop_target(self) -> None:
        """The target is unreachable: a node is deleted, the goal suspended (never deleted)."""
        if self.target is None:
            return
        if self.target_is_goal:
            self.suspend_goal()
        else:
            i = self._index_of(self.target)
            if i is not None:
                self.open = np.delete(self.open, i, axis=0)
            self.deleted = _push(self.deleted, self.target[None], self.params.max_deleted)
        self._clear_target()

    def drop_node(self, node: np.ndarray) -> None:
        """Delete one open node (e.g. the planner failed to reach it too often)."""
        i = self._index_of(np.asarray(node, dtype=np.float64))
        if i is not None:
            self._move_to_deleted(np.array([i]))

    def set_goal(self, goal: np.ndarray) -> None:
        """Switch to a new global goal: its suspension and the current target are forgotten."""
        self.goal = np.asarray(goal, dtype=np.float64).copy()
        self.goal_suspended, self.goal_near = False, False
        self._clear_target()

    def exhausted(self) -> bool:
        """No open node may be tried and the goal is suspended: nothing in memory remains to try (the
        map's frontiers may still; see the module notes)."""
        return self.goal_suspended and len(self.candidates()) == 0

    def reselect_due(self) -> bool:
        """Whether the periodic re-selection is due this cycle (or there is no target)."""
        return self.target is None or self.since_selection >= self.params.reselect_period

    # ------------------------------------------------------------------ helpers
    def _waiting(self) -> np.ndarray:
        """Bool (N,): which open nodes are parked and still waiting."""
        return _rows_in(self.open, self.parked_nodes.waiting_points())

    def _index_of(self, xy: np.ndarray) -> int | None:
        if len(self.open) == 0:
            return None
        d = np.hypot(self.open[:, 0] - xy[0], self.open[:, 1] - xy[1])
        i = int(np.argmin(d))
        return i if d[i] < 1e-9 else None

    def _is_target(self, nodes: np.ndarray) -> bool:
        if self.target is None or self.target_is_goal or len(nodes) == 0:
            return False
        return bool(np.any(np.hypot(nodes[:, 0] - self.target[0], nodes[:, 1] - self.target[1]) < 1e-9))

    def _move_to_deleted(self, idx: np.ndarray) -> bool:
        if len(idx) == 0:
            return False
        hit_target = self._is_target(self.open[idx])
        self.deleted = _push(self.deleted, self.open[idx], self.params.max_deleted)
        self.open = np.delete(self.open, idx, axis=0)
        if hit_target:
            self._clear_target()
        return hit_target

    def _clear_target(self) -> None:
        self.target, self.target_is_goal, self.waypoint, self.path = None, False, None, None
        self.since_selection, self.best_distance, self.stalled, self.progress_path = 0, float("inf"), 0, None


def remaining_along(path: np.ndarray, robot_xy: np.ndarray) -> float:
    """How far is left along ``path`` (P, 2) from the point of it nearest the robot, plus the robot's
    distance to that point (m)."""
    a, b = path[:-1], path[1:]
    ab = b - a
    length = np.hypot(ab[:, 0], ab[:, 1])
    t = np.clip(np.einsum("ij,ij->i", robot_xy - a, ab) / np.maximum(length**2, 1e-12), 0.0, 1.0)
    foot = a + ab * t[:, None]
    gap = np.hypot(*(foot - robot_xy).T)
    k = int(np.argmin(gap))
    after = np.cumsum(length[::-1])[::-1]  # the length from each segment's start to the path's end
    return float(gap[k] + after[k] - t[k] * length[k])
