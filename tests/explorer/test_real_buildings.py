"""Real-building scenarios through the whole stack in lockstep (emulated ARCOS robot and RPLIDAR over
their bytes, the shipped policy, the supervisor, the global layer), judged on the emulator's truth with
the polygon footprint.

1. A room whose only exits are 0.70 m doors, the goal outside it: reached, no contact.
2. A goal around the end of a thin partition: reached; a goal round by a corridor, with a node by a door
   too tight to pass on the straight line to it, reached by the corridor without circling.
3. A turn in place with the rear corner 0.05 m from a wall: the supervisor keeps the corner off it; nosed
   into a corner, it makes room and turns.
4. A sealed room: unreachable, after bounded exploration.
5. A goal inside a wall: unreachable, with the reason in the report.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from explorer.building_tasks import generalisation_world
from explorer.campaign import load_world
from explorer.lockstep_run import run_task
from explorer.policy.onnx_policy import OnnxPolicy
from explorer.safety import SafetySupervisor
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.lasers import lockstep_scanner
from p3dx_driver.emulator.site import Site
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World
from p3dx_driver.transport.lockstep import LockstepLink

RES = 0.05


def _c(m: float) -> int:
    return int(round(m / RES))


def _walled(width: float, height: float) -> np.ndarray:
    grid = np.full((_c(height), _c(width)), FREE, dtype=np.int8)
    grid[:2, :] = grid[-2:, :] = OCCUPIED
    grid[:, :2] = grid[:, -2:] = OCCUPIED
    return grid


def _room(grid: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> None:
    """Four 0.1 m walls round the box [x0, x1] x [y0, y1] (m), drawn into ``grid``."""
    a, b, c, d, t = _c(x0), _c(x1), _c(y0), _c(y1), _c(0.1)
    grid[c:c + t, a:b + t] = OCCUPIED
    grid[d:d + t, a:b + t] = OCCUPIED
    grid[c:d + t, a:a + t] = OCCUPIED
    grid[c:d + t, b:b + t] = OCCUPIED


def _world(grid: np.ndarray) -> World:
    return World.from_map(OccupancyMap(grid, RES, (0.0, 0.0, 0.0)))


def _task(start: tuple[float, float, float], goal: tuple[float, float], optimal: float) -> dict:
    return {"id": 0, "start": list(start[:2]), "start_yaw": start[2], "goal": list(goal), "optimal_m": optimal}


@pytest.fixture(scope="module")
def policy() -> OnnxPolicy:
    return OnnxPolicy()


def small_room_with_narrow_doors() -> World:
    """A 3 m x 3 m room in the middle of a 9 m x 7 m hall; its two exits are 0.70 m doors, one in its
    east wall and one in its north wall, off the straight line from the start to the goal."""
    grid = _walled(9.0, 7.0)
    _room(grid, 3.0, 6.0, 2.0, 5.0)
    grid[_c(4.0):_c(4.7), _c(6.0):_c(6.1)] = FREE  # east door, 0.70 m
    grid[_c(5.0):_c(5.1), _c(3.4):_c(4.1)] = FREE  # north door, 0.70 m
    return _world(grid)


def test_a_room_whose_exits_are_070_m_doors(policy: OnnxPolicy) -> None:
    world = small_room_with_narrow_doors()
    # Start inside the room facing west (away from both doors); the goal is in the hall's south-east.
    rec = run_task(world, _task((4.0, 3.0, math.pi), (7.8, 1.0), 5.2), "idle", policy, time_limit_s=240.0)
    assert rec["reached"], (rec["outcome"], rec["reason"], rec["truth_to_goal_m"])
    assert rec["collisions"] == 0


def partition_hall() -> World:
    """An 8 m x 6 m hall split by a thin (0.05 m) partition from the south wall up to y = 4.8 m: the
    only way from the west half to the east half is round its open north end (1.2 m gap)."""
    grid = _walled(8.0, 6.0)
    grid[:_c(4.8), _c(4.0):_c(4.05)] = OCCUPIED
    return _world(grid)


def test_a_goal_round_the_end_of_a_thin_partition(policy: OnnxPolicy) -> None:
    rec = run_task(partition_hall(), _task((2.5, 1.5, 0.0), (5.5, 1.5), 8.6), "idle", policy, time_limit_s=240.0)
    assert rec["reached"], (rec["outcome"], rec["reason"], rec["truth_to_goal_m"])
    assert rec["collisions"] == 0


def test_nearest_frontier_also_finds_the_way_round_the_partition(policy: OnnxPolicy) -> None:
    rec = run_task(partition_hall(), _task((2.5, 1.5, 0.0), (5.5, 1.5), 8.6), "nf", policy, time_limit_s=240.0)
    assert rec["reached"], (rec["outcome"], rec["reason"])


def test_a_goal_round_by_the_corridor_is_not_traded_for_a_node_by_a_tight_door(policy: OnnxPolicy) -> None:
    """hospital_narrow task 2: the goal is 9.4 m away in a line but 16.3 m round by the corridor; a POI
    lies by a door frame too tight to pass, on the line to the goal. Scored in a line, the goal and the
    POI took turns winning as the robot drove toward one and then the other: 130 m and 328 s to reach
    it, and on the true map a time-out."""
    world, tasks = load_world("dev", "hospital_narrow")
    task = next(t for t in tasks if t["id"] == 2)
    rec = run_task(world, task, "idle", policy, time_limit_s=200.0)
    assert rec["reached"], (rec["outcome"], rec["reason"], rec["truth_to_goal_m"])
    assert rec["path_m"] < 2.0 * task["optimal_m"] and rec["collisions"] == 0


@pytest.mark.parametrize("building, task_id, seconds",
                         [("building_7000023", 0, 22.0), ("building_7000029", 1, 40.0), ("building_7000029", 0, 96.0),
                          ("building_7000019", 0, 92.0)])
def test_a_walker_coming_head_on_is_not_touched(policy: OnnxPolicy, building: str, task_id: int, seconds: float) -> None:
    """Three generalisation contacts: a walker came head on (one turning back at its path's end) while the
    robot ran at 0.5 m/s. The envelope, braking for where the walker was, fired 0.84 m off, and the robot
    was still rolling when the walker stopped for it (at 15 s, 24 s and 94.7 s). Braked for as a mover, it
    is not touched. The third walker paces 1.4 m in the robot's view, so the map never sees its cells long
    free: only the scan's test (a return where half a second ago the beams reached beyond) flags it. The
    fourth turned back 1.7 m ahead and walked at the robot at 0.93 m/s: braked for at once, the robot still
    needed 1.7 s to stop at the SETA ramp and rolled into it (at 89 s); the hard stop (ESTOP) stops it in
    time."""
    world, tasks = generalisation_world(building)
    task = next(t for t in tasks if t["id"] == task_id)
    rec = run_task(world, task, "idle", policy, time_limit_s=seconds)
    assert rec["collisions"] == 0, rec["outcome"]


def test_braking_with_a_turn_asked_keeps_the_corner_off_the_wall(policy: OnnxPolicy) -> None:
    """A generalisation contact: rolling at 0.4 m/s, the policy asked for (0.02, -0.98). The arc of
    (0.4, -0.98) was clear, but the firmware brakes the speed and holds the turn, so the robot spiralled in
    off that arc for 0.27 m and its front corner met a wall at 101 s. Braking along the judged arc where
    the spiral would meet the band, it does not."""
    world, tasks = generalisation_world("building_7000025")
    task = next(t for t in tasks if t["id"] == 0)
    rec = run_task(world, task, "idle", policy, time_limit_s=102.0)
    assert rec["collisions"] == 0, rec["outcome"]


def _ask_to_turn(world: World, start: tuple[float, float, float], w: float, seconds: float) -> tuple[Site, set, float]:
    """A policy that only ever asks to turn in place at ``w``, through the supervisor, for ``seconds`` of
    lockstep time: the emulated robot, the set of rules that fired, and the true net turn (rad)."""
    site = Site(world, EmulatorConfig(start_pose=start))
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    laser = lockstep_scanner("rplidar", site, clock)
    params = robot.params
    supervisor = SafetySupervisor(laser_mount=(params.laser_x_m, params.laser_y_m, params.laser_th_rad))
    robot.enable_motors(True)
    laser.start()
    rules = set()
    scan = None
    turned, yaw = 0.0, start[2]
    t0 = clock.now()
    while clock.now() - t0 < seconds:
        state = robot.read_state()
        scan = laser.poll() or scan
        command, event = supervisor.filter(clock.now(), (0.0, w), state, scan, (state.x, state.y, state.yaw))
        if event is not None:
            rules.add(event.rule)
        robot.drive(*command)
        turned += math.remainder(site.robot.true_pose[2] - yaw, math.tau)
        yaw = site.robot.true_pose[2]
    robot.close()
    laser.close()
    return site, rules, turned


def test_the_supervisor_keeps_a_rear_corner_off_the_wall_in_a_turn() -> None:
    """The wall is 0.05 m behind the rear face. Asked to turn in place, the robot would scrape it with a
    rear corner (the emulator's polygon truth; a disc would miss it); through the supervisor it does not."""
    grid = _walled(6.0, 3.0)
    grid[:, _c(2.0):_c(2.05)] = OCCUPIED
    site, rules, _ = _ask_to_turn(_world(grid), (2.05 + 0.301 + 0.05, 1.5, 0.0), 1.0, 8.0)
    assert site.robot.collisions == 0
    assert "turn_blocked" in rules


@pytest.mark.parametrize("building, start", [("building_7000024", (18.667, 5.438, -0.33)),
                                             ("building_7000028", (20.39, 17.26, -0.272)),
                                             ("building_7000012", (17.85, 17.274, 3.067))])
def test_a_robot_nosed_into_a_corner_makes_room_and_turns(building: str, start: tuple[float, float, float]) -> None:
    """Where three generalisation missions stood for 370-400 s: nosed into a room's corner at an angle,
    or into a T with a wall 0.06 m beside the body, asked to turn clockwise, the robot can neither turn
    (a rear corner meets one wall) nor creep (the front meets the other). Without the make-room manoeuvre
    it swung to and fro and turned 0.3 rad net in 30 s; with it, it turns parallel to a wall and backs
    off along it, or backs off on a wide arc, and turns on, untouched."""
    world, _ = generalisation_world(building)
    site, rules, turned = _ask_to_turn(world, start, -1.0, 30.0)
    assert site.robot.collisions == 0
    assert "make_room" in rules
    assert turned < -2.0 * math.pi  # clockwise, more than a whole turn


def sealed_room() -> World:
    """A 4 m x 3 m room with no way out, inside a larger hall where the goal is."""
    grid = _walled(10.0, 6.0)
    _room(grid, 1.0, 5.0, 1.5, 4.5)
    return _world(grid)


@pytest.mark.parametrize("strategy", ["idle", "nf"])
def test_a_sealed_room_ends_unreachable_after_bounded_exploration(policy: OnnxPolicy, strategy: str) -> None:
    rec = run_task(sealed_room(), _task((2.5, 3.0, 0.0), (8.0, 3.0), 6.0), strategy, policy, time_limit_s=300.0)
    assert rec["outcome"] == "unreachable", (rec["outcome"], rec["reason"])
    assert rec["collisions"] == 0
    # About one pass over the 12 m^2 it can reach: a few tens of metres at most, not a wander.
    assert rec["path_m"] < 40.0 and rec["robot_time_s"] < 240.0
    assert rec["unreachable_with_frontier_left"] is False


def test_a_goal_inside_a_wall_ends_unreachable_with_its_reason(policy: OnnxPolicy) -> None:
    grid = _walled(8.0, 6.0)
    grid[_c(1.0):_c(5.0), _c(5.0):_c(6.5)] = OCCUPIED  # a 1.5 m thick block; the goal is in its middle
    rec = run_task(_world(grid), _task((1.5, 3.0, 0.0), (5.75, 3.0), 4.0), "idle", policy, time_limit_s=300.0)
    assert rec["outcome"] == "unreachable", (rec["outcome"], rec["reason"])
    assert rec["reason"]
    assert rec["collisions"] == 0


def test_a_goal_behind_the_start_is_turned_to_in_place(policy: OnnxPolicy) -> None:
    """An open 7 m x 4 m room, the goal 3.5 m straight behind the start. Left to the policy, a waypoint
    behind is a forward circle at full turn rate before it heads for the goal (3.78 m driven, measured);
    turned to in place first, the drive is about the straight line (3.36 m, inside the arrival radius)."""
    grid = np.full((80, 140), FREE, dtype=np.int8)
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    world = World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)))
    task = {"id": 0, "start": [5.0, 2.0], "start_yaw": 0.0, "goal": [1.5, 2.0], "optimal_m": 3.5}
    rec = run_task(world, task, "idle", policy, time_limit_s=60.0)
    assert rec["reached"] and rec["collisions"] == 0, rec["outcome"]
    assert rec["path_m"] < task["optimal_m"] + 0.2, rec["path_m"]
