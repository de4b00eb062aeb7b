"""Node memory: the open, visited and deleted POIs, and the rules that keep them few and honest.

GDAE keeps three lists (fact sheet 3.3-3.4): open nodes the robot may still go to, closed (visited) nodes
that record where it has been, and deleted nodes that turned out to sit on an obstacle. New POIs are
accepted only away from all of them, so a corridor seen scan after scan does not pile up hundreds of
nodes. Two departures from the released code, both for the mission's sake:

* The global goal is not an open node and is never deleted. The released code deletes it like any node
  when a laser hit lands near it, after which an unreachable-looking goal is silently forgotten and the
  robot explores forever. Here the goal is *suspended* when it is blocked or fails as a waypoint, and
  comes back whenever a new POI is accepted (new knowledge is a reason to try again).
* A waypoint is dropped for lack of *progress* (its distance did not shrink for N cycles), not for
  time since selection, and it goes to the deleted list so the same spot is not re-proposed at once.

When no open node is left and the goal is suspended, the goal is unreachable: :meth:`exhausted` says so
and Algorithm 1 ends there instead of spinning in place for a POI that never comes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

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

    def __post_init__(self) -> None:
        if min(self.trail_period, self.max_open, self.max_visited, self.max_deleted,
               self.no_progress_cycles, self.reselect_period) < 1:
            raise ConfigError("periods, counts and caps must be >= 1")


def _empty() -> np.ndarray:
    return np.zeros((0, 2))


def _near_any(points: np.ndarray, nodes: np.ndarray, radius: float) -> np.ndarray:
    """Bool (len(points),): which points lie within ``radius`` of any node."""
    if len(nodes) == 0 or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    d2 = ((points[:, None, :] - nodes[None, :, :]) ** 2).sum(axis=-1)
    return (d2 <= radius * radius).any(axis=1)


def _push(nodes: np.ndarray, new: np.ndarray, cap: int) -> np.ndarray:
    """Append ``new`` (K, 2) and keep the newest ``cap`` rows (FIFO)."""
    out = np.concatenate([nodes, np.asarray(new, dtype=np.float64).reshape(-1, 2)])
    return out[-cap:]


@dataclass
class NodeMemory:
    """What the global layer remembers between cycles. Mutated in place by its rules.

    :ivar goal: the global goal (x, y) in the map frame.
    :ivar params: the rules' thresholds.
    :ivar open: (N, 2) open nodes, oldest first.
    :ivar visited: (M, 2) visited (closed) nodes.
    :ivar deleted: (K, 2) deleted nodes.
    :ivar reached_targets: (R, 2) targets reached so far (nearest frontier skips these).
    :ivar goal_suspended: the goal failed or is blocked; it is not a candidate until a new POI arrives.
    :ivar target: the node (or the goal) currently pursued, or None.
    :ivar target_is_goal: whether ``target`` is the global goal.
    :ivar waypoint: where the local policy is sent now: the target, or a point on the path to it.
    :ivar path: string-pulled path (P, 2) to the target when backtracking, else None.
    :ivar goal_seen: the goal was in line of sight on the fine map last cycle.
    :ivar cycle: cycles seen.
    :ivar since_selection: cycles since the target was last chosen.
    :ivar best_distance: the nearest the robot has come to the target since it was chosen (m).
    :ivar stalled: cycles since the last progress towards the target.
    """

    goal: np.ndarray
    params: NodeParams = field(default_factory=NodeParams)
    open: np.ndarray = field(default_factory=_empty)
    visited: np.ndarray = field(default_factory=_empty)
    deleted: np.ndarray = field(default_factory=_empty)
    reached_targets: np.ndarray = field(default_factory=_empty)
    goal_suspended: bool = False
    target: np.ndarray | None = None
    target_is_goal: bool = False
    waypoint: np.ndarray | None = None
    path: np.ndarray | None = None
    goal_seen: bool = False
    cycle: int = 0
    since_selection: int = 0
    best_distance: float = float("inf")
    stalled: int = 0

    @classmethod
    def start(cls, goal: tuple[float, float], start_pose: tuple[float, float, float],
              params: NodeParams | None = None) -> NodeMemory:
        """Memory for a new mission: the start position visited, one seed node ahead of it."""
        p = params if params is not None else NodeParams()
        x, y, yaw = start_pose
        seed = np.array([[x + p.seed_ahead * np.cos(yaw), y + p.seed_ahead * np.sin(yaw)]])
        return cls(goal=np.asarray(goal, dtype=np.float64), params=p, open=seed, visited=np.array([[x, y]]))

    # ------------------------------------------------------------------ acceptance
    def add(self, points: np.ndarray) -> int:
        """Accept the POIs (K, 2) that respect the vicinity rules; returns how many were accepted.

        POIs are taken one by one, so two candidates from the same scan closer than ``node_vicinity``
        give one node. Any acceptance lifts a goal suspension.
        """
        p = self.params
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(pts) == 0:
            return 0
        keep = ~(_near_any(pts, np.concatenate([self.open, self.visited, self.goal[None]]), p.node_vicinity)
                 | _near_any(pts, self.deleted, p.deleted_node_vicinity))
        accepted: list[np.ndarray] = []
        for q in pts[keep]:
            if not accepted or not _near_any(q[None], np.array(accepted), p.node_vicinity)[0]:
                accepted.append(q)
        if accepted:
            self.open = _push(self.open, np.array(accepted), p.max_open)
            self.goal_suspended = False
        return len(accepted)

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
            self.goal_suspended = True
        else:
            i = self._index_of(self.target)
            if i is not None:
                self.open = np.delete(self.open, i, axis=0)
            self.deleted = _push(self.deleted, self.target[None], self.params.max_deleted)
        self._clear_target()

    def drop_node(self, node: np.ndarray) -> None:
        """Delete one open node (e.g. the planner found no path to it)."""
        i = self._index_of(np.asarray(node, dtype=np.float64))
        if i is not None:
            self._move_to_deleted(np.array([i]))

    def set_goal(self, goal: np.ndarray) -> None:
        """Switch to a new global goal: its suspension and the current target are forgotten."""
        self.goal = np.asarray(goal, dtype=np.float64).copy()
        self.goal_suspended = False
        self._clear_target()

    def exhausted(self) -> bool:
        """No open node is left and the goal is suspended: nothing remains to try."""
        return len(self.open) == 0 and self.goal_suspended

    def reselect_due(self) -> bool:
        """Whether the periodic re-selection is due this cycle (or there is no target)."""
        return self.target is None or self.since_selection >= self.params.reselect_period

    # ------------------------------------------------------------------ helpers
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
        self.since_selection, self.best_distance, self.stalled = 0, float("inf"), 0
