"""Each node-memory rule on its own."""

from __future__ import annotations

import numpy as np

from explorer.planning.nodes import NodeMemory, NodeParams, remaining_along

ROBOT = np.array([0.0, 0.0])


def _memory(**kw) -> NodeMemory:
    m = NodeMemory.start((50.0, 0.0), (0.0, 0.0, 0.0), NodeParams(**kw))
    m.open = np.zeros((0, 2))
    return m


def test_start_seeds_a_node_ahead_and_visits_the_start():
    m = NodeMemory.start((50.0, 0.0), (1.0, 1.0, np.pi / 2))
    assert np.allclose(m.open, [[1.0, 5.5]]) and np.allclose(m.visited, [[1.0, 1.0]])


def test_vicinity_rules_stop_pois_piling_up():
    m = _memory()
    assert m.add(np.array([[5.0, 0.0], [5.5, 0.5], [10.0, 0.0]])) == 2  # the second is within 2.5 m of the first
    assert m.add(np.array([[6.0, 1.0]])) == 0  # near an open node
    m.deleted = np.array([[20.0, 0.0]])
    assert m.add(np.array([[20.5, 0.0]])) == 0  # within 0.75 m of a deleted node
    assert m.add(np.array([[20.9, 0.0]])) == 1  # a deleted node only blocks 0.75 m
    assert m.add(np.array([[1.0, 1.0]])) == 0  # near the visited start
    assert m.add(np.array([[49.0, 0.0]])) == 0  # near the goal


def test_open_nodes_are_capped_fifo():
    m = _memory(max_open=3)
    m.add(np.array([[10.0 * k, 30.0] for k in range(5)]))
    assert len(m.open) == 3 and np.allclose(m.open[0], [20.0, 30.0])


def test_a_laser_hit_on_a_node_deletes_it_but_never_the_goal():
    m = _memory()
    m.add(np.array([[3.0, 0.0], [0.0, 4.0]]))
    m.select(np.array([3.0, 0.0]), is_goal=False, robot_xy=ROBOT)
    was_target = m.delete_near_hits(np.array([[3.1, 0.1], [50.0, 0.0]]), ROBOT)
    assert was_target and m.target is None
    assert np.allclose(m.deleted, [[3.0, 0.0]]) and np.allclose(m.open, [[0.0, 4.0]])
    assert np.allclose(m.goal, [50.0, 0.0])  # a hit at the goal (beyond 7.5 m too) leaves it alone


def test_hits_beyond_the_check_range_delete_nothing():
    m = _memory()
    m.add(np.array([[8.0, 0.0]]))
    assert not m.delete_near_hits(np.array([[8.0, 0.0]]), ROBOT)
    assert len(m.open) == 1


def test_nodes_near_the_robot_become_visited():
    m = _memory()
    m.add(np.array([[3.0, 0.0]]))
    m.visit_near(np.array([2.5, 0.0]))
    assert len(m.open) == 0 and np.allclose(m.visited[-1], [3.0, 0.0])


def test_the_trail_is_left_every_period_and_spaced():
    m = _memory(trail_period=10)
    m.cycle = 10
    m.leave_trail(np.array([5.0, 0.0]))
    m.leave_trail(np.array([5.5, 0.0]))  # within 0.85 m of the last trail point
    m.cycle = 11
    m.leave_trail(np.array([9.0, 0.0]))  # not on the period
    assert np.allclose(m.visited, [[0.0, 0.0], [5.0, 0.0]])


def test_a_waypoint_without_progress_is_dropped_as_unreachable_after_n_cycles():
    m = _memory(no_progress_cycles=5)
    m.add(np.array([[4.0, 0.0]]))
    m.select(np.array([4.0, 0.0]), is_goal=False, robot_xy=ROBOT)
    stalled = [m.note_progress(ROBOT + [0.01 * k, 0.0]) for k in range(5)]
    assert stalled == [False] * 4 + [True]
    m.drop_target()
    assert len(m.open) == 0 and np.allclose(m.deleted, [[4.0, 0.0]])


def test_progress_resets_the_stall_counter_and_reselection_does_not():
    m = _memory(no_progress_cycles=3)
    m.select(np.array([4.0, 0.0]), is_goal=False, robot_xy=ROBOT)
    m.note_progress(ROBOT)
    m.note_progress(ROBOT)
    assert not m.note_progress(np.array([1.0, 0.0]))  # 1 m closer: progress
    m.note_progress(np.array([1.0, 0.0]))
    m.select(np.array([4.0, 0.0]), is_goal=False, robot_xy=np.array([1.0, 0.0]))  # periodic re-selection
    m.note_progress(np.array([1.0, 0.0]))
    assert m.note_progress(np.array([1.0, 0.0]))


def test_progress_along_a_path_that_leads_away_first_keeps_the_goal():
    """The goal 50 m ahead, its path going 20 m back up a wing before it turns: driving that path is
    progress, though the straight line to the goal grows (building_7000009 task 0)."""
    m = _memory(no_progress_cycles=5)
    m.select(m.goal, is_goal=True, robot_xy=ROBOT)
    m.path = np.array([[0.0, 0.0], [0.0, 20.0], [50.0, 20.0], [50.0, 0.0]])
    for k in range(40):  # 2 m a cycle up the wing, and on along the corridor
        robot = np.array([0.0, 2.0 * k]) if k <= 10 else np.array([2.0 * (k - 10), 20.0])
        assert not m.note_progress(robot), k
    assert not m.goal_suspended and m.target is not None


def test_a_new_plan_restarts_the_distance_but_not_the_stall_count():
    m = _memory(no_progress_cycles=4)
    m.select(np.array([4.0, 0.0]), is_goal=False, robot_xy=ROBOT)
    m.path = np.array([[0.0, 0.0], [4.0, 0.0]])
    m.note_progress(ROBOT)
    m.note_progress(ROBOT)
    m.path = np.array([[0.0, 0.0], [0.0, 3.0], [4.0, 3.0], [4.0, 0.0]])  # a wall found: a longer way round
    assert not m.note_progress(ROBOT)  # measured anew along the new plan: 10 m left
    assert m.best_distance == 10.0
    assert m.note_progress(ROBOT)  # standing still all along: dropped on the fourth cycle


def test_remaining_along_a_path() -> None:
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    assert remaining_along(path, np.array([5.0, 1.0])) == 16.0  # 1 m off it, 5 m of the first leg, 10 m on
    assert remaining_along(path, np.array([11.0, 9.0])) == 2.0


def test_a_failing_goal_is_suspended_not_deleted_and_a_new_poi_revives_it():
    m = _memory()
    m.select(m.goal, is_goal=True, robot_xy=ROBOT)
    m.drop_target()
    assert m.goal_suspended and np.allclose(m.goal, [50.0, 0.0]) and len(m.deleted) == 0
    assert m.exhausted()
    m.add(np.array([[10.0, 10.0]]))
    assert not m.goal_suspended and not m.exhausted()


def test_reselection_is_due_at_the_set_rate():
    m = _memory(reselect_period=3)
    assert m.reselect_due()  # no target
    m.select(np.array([4.0, 0.0]), is_goal=False, robot_xy=ROBOT)
    due = []
    for _ in range(3):
        m.note_progress(ROBOT)
        due.append(m.reselect_due())
    assert due == [False, False, True]


def test_reaching_the_target_visits_it():
    m = _memory()
    m.add(np.array([[4.0, 0.0]]))
    m.select(np.array([4.0, 0.0]), is_goal=False, robot_xy=ROBOT)
    assert m.target_reached(np.array([3.1, 0.0]))
    m.finish_target()
    assert len(m.open) == 0 and m.target is None and np.allclose(m.reached_targets, [[4.0, 0.0]])


# ---------------------------------------------------------------------- plan failures and retries
def _signature(value: int):
    """A map signature that reads the same near every point: ``value`` stands for "the map as it is"."""
    return lambda points: np.full((len(points), 2), value, dtype=np.int64)


def test_a_node_that_fails_to_plan_waits_for_the_map_near_it_to_change():
    m = _memory()
    m.add(np.array([[4.0, 0.0], [0.0, 4.0]]))
    assert not m.park_node(np.array([4.0, 0.0]), _signature(7)(np.zeros((1, 2)))[0])
    assert len(m.open) == 2 and np.allclose(m.candidates(), [[0.0, 4.0]])
    m.wake(_signature(7))  # the same map: still waiting
    assert np.allclose(m.candidates(), [[0.0, 4.0]])
    m.wake(_signature(8))  # the map near it changed
    assert len(m.candidates()) == 2


def test_a_node_that_keeps_failing_is_deleted_at_the_last_allowed_failure():
    m = _memory(max_plan_failures=3)
    m.add(np.array([[4.0, 0.0]]))
    m.select(np.array([4.0, 0.0]), is_goal=False, robot_xy=ROBOT)
    deleted = []
    for k in range(3):
        m.wake(_signature(k))
        deleted.append(m.park_node(np.array([4.0, 0.0]), np.array([k, k])))
    assert deleted == [False, False, True] and m.target is None
    assert len(m.open) == 0 and np.allclose(m.deleted, [[4.0, 0.0]])


def test_a_waiting_node_keeps_new_pois_away_only_as_a_deleted_one_does():
    m = _memory()
    m.add(np.array([[4.0, 0.0]]))
    m.park_node(np.array([4.0, 0.0]), np.array([1, 1]))
    assert m.add(np.array([[4.5, 0.0]])) == 0  # within 0.75 m of it
    assert m.add(np.array([[5.5, 0.0]])) == 1  # 1.5 m: beside an unreachable spot may be a reachable one


def test_parked_entries_go_with_nodes_that_leave_the_open_list():
    m = _memory()
    m.add(np.array([[4.0, 0.0]]))
    m.park_node(np.array([4.0, 0.0]), np.array([1, 1]))
    m.visit_near(np.array([3.8, 0.0]))
    m.wake(_signature(1))
    assert len(m.parked_nodes.points) == 0


def test_a_frontier_spot_that_keeps_failing_is_deleted_for_good():
    m = _memory(max_plan_failures=2)
    assert not m.park_frontier(np.array([5.0, 0.0]), np.array([1, 1]), radius=1.0)
    assert np.allclose(m.parked_frontiers.waiting_points(), [[5.0, 0.0]])
    m.wake(_signature(2))
    assert len(m.parked_frontiers.waiting_points()) == 0
    assert m.park_frontier(np.array([5.4, 0.2]), np.array([2, 2]), radius=1.0)  # the same spot, moved a little
    assert np.allclose(m.deleted, [[5.4, 0.2]]) and len(m.parked_frontiers.points) == 0


def test_a_suspended_goal_comes_back_when_the_map_near_it_changes():
    m = _memory()
    m.suspend_goal()  # no signature yet: the next look records it
    m.wake(_signature(1))
    m.wake(_signature(1))
    assert m.goal_suspended
    m.wake(_signature(2))
    assert not m.goal_suspended


def test_a_suspended_goal_comes_back_when_the_robot_comes_near_not_while_it_stays_there():
    m = _memory(retry_radius=3.0)
    assert not m.approach_goal(np.array([46.0, 0.0]))
    m.suspend_goal(np.array([0, 0]))
    assert m.approach_goal(np.array([47.5, 0.0])) and not m.goal_suspended  # 2.5 m: it came near
    m.suspend_goal(np.array([0, 0]))
    assert not m.approach_goal(np.array([48.0, 0.0])) and m.goal_suspended  # still near: no new reason
    m.approach_goal(np.array([40.0, 0.0]))
    assert m.approach_goal(np.array([48.0, 0.0])) and not m.goal_suspended  # left and came back


def test_the_robot_has_looked_around_once_its_scans_swept_a_full_turn_or_it_drove_off():
    m = _memory()
    m.note_pose((0.0, 0.0, 3.0), np.pi)  # a 180 deg scanner
    m.note_pose((0.0, 0.0, -3.0), np.pi)  # 0.28 rad across the +-pi seam
    assert not m.looked_around() and abs(m.turned - (2 * np.pi - 6.0)) < 1e-12
    for k in range(1, 12):
        m.note_pose((0.0, 0.0, -3.0 + 0.3 * k), np.pi)
    assert m.looked_around()
    m360 = _memory()
    m360.note_pose((0.0, 0.0, 0.0), 2 * np.pi)
    assert m360.looked_around()
    moved = _memory()
    moved.note_pose((0.0, 0.0, 0.0), np.pi)
    moved.note_pose((1.0, 0.0, 0.0), np.pi)
    assert moved.looked_around()
