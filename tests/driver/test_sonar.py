"""The sonar ring through real bytes: SIP readings from the emulator in SI units with their transducers'
poses, the no-echo value as +inf, the firing order, and the beam model's specular rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.site import Site
from p3dx_driver.params import params_for
from p3dx_driver.protocol.sip import StandardSip, encode_sip, parse_sip
from p3dx_driver.protocol.framing import decode_frame
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World
from p3dx_driver.sonar import sonar_readings
from p3dx_driver.transport.lockstep import LockstepLink


def box_room(angle_deg: float = 0.0) -> World:
    """A 6 m x 6 m room; ``angle_deg`` tilts a wall 2 m ahead of the start at (1.5, 3)."""
    grid = np.full((120, 120), FREE, dtype=np.int8)
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    ys, xs = np.mgrid[0:120, 0:120]
    x, y = (xs + 0.5) * 0.05, (ys + 0.5) * 0.05
    a = math.radians(angle_deg)
    dist = (x - 3.5) * math.cos(a) + (y - 3.0) * math.sin(a)  # signed distance from a line through (3.5, 3)
    grid[(np.abs(dist) < 0.05) & (x > 2.5)] = OCCUPIED  # from wall to wall: no end in view to scatter
    return World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0)))


def connected(world: World) -> tuple[Site, P3dxRobot]:
    site = Site(world, EmulatorConfig(start_pose=(1.5, 3.0, 0.0)))
    robot = P3dxRobot(LockstepLink(site.robot, FakeClock()))
    robot.handshake()
    return site, robot


def test_no_echo_is_inf_and_every_reading_carries_its_transducers_pose() -> None:
    sip = StandardSip(x_raw=0, y_raw=0, th_raw=0, left_vel_mm_s=0, right_vel_mm_s=0, battery_dv=128,
                      stall_bumpers=0, control=0, flags=0, compass=0, sonar=((3, 1234), (4, 5000), (9, 0), (20, 700)))
    parsed = parse_sip(0x32, decode_frame(encode_sip(sip)).payload)
    readings = sonar_readings(parsed.sonar, params_for("Pioneer", "p3dx-sh"))
    assert [r.number for r in readings] == [3, 4, 9]  # no transducer 20 on a P3-DX
    assert readings[0].range_m == 1.234 and math.isinf(readings[1].range_m) and readings[2].range_m == 0.0
    assert (readings[0].x_m, readings[0].y_m, readings[0].heading_rad) == pytest.approx((0.166, 0.027, math.radians(10)))


def test_the_ring_fires_one_of_each_array_every_40_ms_in_number_order() -> None:
    _, robot = connected(box_room())
    numbers: list[int] = []
    for _ in range(12):
        numbers += [r.number for r in robot.read_state().sonar]
    front = [n for n in numbers if n < 8]
    rear = [n for n in numbers if n >= 8]
    assert len(numbers) == pytest.approx(12 * 0.1 / 0.04 * 2, abs=4)  # 50 readings a second
    assert all((b - a) % 8 == 1 for a, b in zip(front, front[1:])) and [n - 8 for n in rear] == front


def test_a_wall_is_heard_only_by_transducers_that_face_it_within_25_deg() -> None:
    """Transducers 3 and 4 look 10 deg left and right; the wall ahead is tilted by 0, 20 or 45 deg."""
    square_on = 3.45 - 1.5 - 0.166  # the transducers sit 0.166 m ahead of the centre, the face at x = 3.45
    for angle in (0.0, 20.0, 45.0):
        _, robot = connected(box_room(angle))
        heard: dict[int, list[float]] = {3: [], 4: []}
        for _ in range(10):
            for r in robot.read_state().sonar:
                if r.number in heard:
                    heard[r.number].append(r.range_m)
        for number, heading in ((3, 10.0), (4, -10.0)):
            ranges = np.array(heard[number])
            if abs(heading - angle) <= 25.0:  # within the 15 deg half-cone plus the 10 deg echo rule
                assert np.all(ranges <= square_on + 0.06), (angle, number, ranges)
                if angle == 0.0:
                    assert np.median(ranges) == pytest.approx(square_on, abs=0.06)
            else:
                assert np.all(np.isinf(ranges)), (angle, number, ranges)
