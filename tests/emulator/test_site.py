"""The emulated robot in a world: walls stop it (no tunnelling), walkers are hit, the truth is recorded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.site import Site
from p3dx_driver.errors import ConfigError
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import Person, World
from p3dx_driver.sim.world_spec import load_world
from p3dx_driver.transport.lockstep import LockstepLink


def corridor_with_thin_wall(wall_x: float = 2.0) -> World:
    """A 6 m x 3 m room with a wall one cell (5 cm) thick across it at x = wall_x."""
    res = 0.05
    grid = np.full((60, 120), FREE, dtype=np.int8)
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    grid[:, int(round(wall_x / res))] = OCCUPIED
    return World.from_map(OccupancyMap(grid, res, (0.0, 0.0, 0.0)))


def drive_for(site: Site, v: float, w: float, seconds: float) -> None:
    with P3dxRobot(LockstepLink(site.robot)) as robot:
        robot.handshake()
        robot.enable_motors(True)
        robot.drive(v, w)
        t0 = robot.clock.now()
        while robot.clock.now() - t0 < seconds:
            robot.read_state()


def test_robot_stops_at_a_thin_wall_and_stalls() -> None:
    site = Site(corridor_with_thin_wall(), EmulatorConfig(start_pose=(0.8, 1.5, 0.0)))
    drive_for(site, 1.0, 0.0, 8.0)  # full speed at a 5 cm wall
    x = site.robot.true_pose[0]
    assert x < 2.0 - 0.21 + 1e-9  # the body (0.21 m ahead of the centre) never crosses, let alone tunnels through
    assert x > 2.0 - 0.21 - 0.02  # and it stopped at contact, not short of it
    assert site.robot.collisions == 1
    assert any(sample.stalled for sample in site.robot.ground_truth)


def test_turn_in_place_scrapes_the_rear_corner_a_disc_would_miss() -> None:
    """The wall is 0.05 m behind the rear face: 0.35 m from the turning centre, clear of a 0.25 m disc,
    but the rear corners (0.37 m out) swing into it. The emulator reports the contact and the rear bumper."""
    wall_x = 2.0
    x = wall_x + 0.05 + 0.301 + 0.05  # the wall cell spans [2.0, 2.05]: rear face 0.05 m from its far edge
    site = Site(corridor_with_thin_wall(wall_x), EmulatorConfig(start_pose=(x, 1.5, 0.0)))
    assert not site.world.collides(np.array([x, 1.5]), 0.3)  # a disc, even of 0.3 m, would turn freely
    with P3dxRobot(LockstepLink(site.robot)) as robot:
        robot.handshake()
        robot.enable_motors(True)
        robot.drive(0.0, 0.5)
        rear = False
        for _ in range(40):
            state = robot.read_state()
            rear |= bool(state.rear_bumpers)
    assert site.robot.collisions >= 1 and rear
    assert abs(site.robot.true_pose[2]) < 0.5  # stopped early in the turn, at contact


def test_robot_can_back_away_from_contact() -> None:
    site = Site(corridor_with_thin_wall(), EmulatorConfig(start_pose=(0.8, 1.5, 0.0)))
    drive_for(site, 0.5, 0.0, 5.0)
    x_contact = site.robot.true_pose[0]
    drive_for(site, -0.2, 0.0, 2.0)
    assert site.robot.true_pose[0] < x_contact - 0.1


def test_walker_is_seen_by_the_laser_and_collided_with() -> None:
    walker = Person(path=np.array([[3.5, 0.5], [3.5, 2.5]]), speed=0.0, phase=1.0)  # standing at (3.5, 1.5)
    world = World.from_map(corridor_with_thin_wall(wall_x=5.5).static_map, people=(walker,))
    site = Site(world, EmulatorConfig(start_pose=(1.0, 1.5, 0.0)))
    ahead = site.laser_ranges(0.0, np.array([0.0]), 10.0)[0]
    assert ahead == pytest.approx(3.5 - 0.25 - 1.0 - 0.021, abs=0.01)  # laser sits 21 mm ahead of the centre
    drive_for(site, 0.5, 0.0, 10.0)
    assert site.robot.collisions == 1
    assert math.hypot(site.robot.true_pose[0] - 3.5, site.robot.true_pose[1] - 1.5) >= 0.25 + 0.21 - 1e-6


@pytest.mark.parametrize("yields", [True, False])
def test_a_walker_makes_way_for_the_robot_unless_told_not_to(yields: bool) -> None:
    """A walker heading straight at a robot standing in its way waits in front of it; with yielding off
    it walks on into (and through) the robot."""
    walker = Person(path=np.array([[4.5, 1.5], [0.5, 1.5]]), speed=0.8)  # walks -x along y = 1.5
    world = World.from_map(corridor_with_thin_wall(wall_x=5.5).static_map, people=(walker,))
    site = Site(world, EmulatorConfig(start_pose=(2.0, 1.5, 0.0)), walkers_yield=yields)
    closest = math.inf
    for k in range(1, 60):  # 6 s, looked at as a scanner would, ten times a second
        xy = site.world_at(0.1 * k).people_xy[0]
        closest = min(closest, math.hypot(xy[0] - 2.0, xy[1] - 1.5))
    if yields:
        assert 0.5 < closest <= 0.5 + 0.4 + 0.1
    else:
        assert closest < 0.1


def test_a_waiting_walker_is_seen_where_it_stands_by_beams_measured_earlier() -> None:
    """A sweep's beams are cast after the fact, each at its own earlier time. A walker that waits in front
    of the robot is where it stands at those times too, not back along its path: measured before waits
    were kept, a walker at 1.14 m/s showed up to 0.11 m farther off than it stood, and the supervisor
    let a turn swing a corner into it. Ranges to it agree whenever in the last 0.1 s they are taken."""
    walker = Person(path=np.array([[4.5, 1.5], [0.5, 1.5]]), speed=1.2)
    world = World.from_map(corridor_with_thin_wall(wall_x=5.5).static_map, people=(walker,))
    site = Site(world, EmulatorConfig(start_pose=(2.0, 1.5, 0.0)))
    ranges = site.laser_source(10.0)
    site.robot.advance(5.0)
    for k in range(1, 51):  # 5 s: the walker comes up and waits
        world = site.world_at(0.1 * k)
    person = world.people[0]
    stood = person.position(world.time)
    assert math.hypot(stood[0] - 2.0, stood[1] - 1.5) < 0.5 + 0.4 + 0.1  # waiting in front of the robot
    assert np.allclose(person.position(world.time - np.array([0.02, 0.05, 0.1])), stood)
    seen = ranges(np.array([4.9, 4.95, 5.0]), np.zeros(3))
    assert np.allclose(seen, seen[-1]) and seen[-1] < 1.0


def test_start_inside_an_obstacle_is_refused() -> None:
    with pytest.raises(ConfigError, match="inside an obstacle"):
        Site(corridor_with_thin_wall(), EmulatorConfig(start_pose=(2.0, 1.5, 0.0)))


def test_world_specs() -> None:
    assert load_world("procedural:5").static_map.shape == load_world("procedural:5").static_map.shape
    for bad in ("procedural:x", "nowhere", "missing.yaml"):
        with pytest.raises(ConfigError):
            load_world(bad)
