"""The localiser's two phases: matching is on the control path, mapping waits for :meth:`maintain`."""

from __future__ import annotations

import math

import numpy as np

from explorer.localisation import Localiser
from explorer.mapping.occupancy import OccupancyGrid
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.protocol.sip import StandardSip
from p3dx_driver.robot import RobotState


def _state(t: float) -> RobotState:
    return RobotState(stamp=t, x=0.0, y=0.0, yaw=0.0, v=0.0, w=0.0, left_wheel_m_s=0.0, right_wheel_m_s=0.0,
                      battery_v=12.5, motors_enabled=True, estop=False, left_stall=False, right_stall=False,
                      front_bumpers=0, rear_bumpers=0, sip=StandardSip(0, 0, 0, 0, 0, 125, 0, 0, 1, 0))


def _room_scan(t: float, half: float = 2.0) -> Scan:
    """A laser at the centre of a square room of side ``2 * half``."""
    a = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    r = half / np.maximum(np.abs(np.cos(a)), np.abs(np.sin(a)))
    return Scan(t, a, r, 0.15, 12.0, scan_time=0.1)


def _lockstep_rig(grid: np.ndarray, config):  # type: ignore[no-untyped-def]
    """An emulated robot in a 0.05 m map, its RPLIDAR scanning and its motors on, over the lockstep byte
    path; and a localiser with the robot's laser mount. ``(site, robot, laser, localiser)``."""
    from p3dx_driver.clock import FakeClock
    from p3dx_driver.emulator.site import Site
    from p3dx_driver.lasers.open_laser import open_laser
    from p3dx_driver.robot import P3dxRobot
    from p3dx_driver.sim.map_file import OccupancyMap
    from p3dx_driver.sim.world import World
    from p3dx_driver.transport.lockstep import LockstepLink

    site = Site(World.from_map(OccupancyMap(grid, 0.05, (0.0, 0.0, 0.0))), config)
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    laser = open_laser("rplidar:lockstep://", clock=clock, range_source=site.laser_source(12.0))
    laser.start()
    p = robot.params
    robot.enable_motors(True)
    return site, robot, laser, Localiser(OccupancyGrid(), (p.laser_x_m, p.laser_y_m, p.laser_th_rad))


def test_match_scan_leaves_the_map_to_maintain() -> None:
    grid = OccupancyGrid()
    loc = Localiser(grid, (0.0, 0.0, 0.0))
    loc.on_state(_state(0.0))
    loc.on_state(_state(0.1))
    loc.match_scan(_room_scan(0.0))
    assert not grid.occupied_mask().any()  # nothing mapped on the control path
    loc.maintain()
    assert grid.occupied_mask().any()
    loc.on_state(_state(0.2))
    result = loc.match_scan(_room_scan(0.1))  # matched against the field built from the first scan
    assert result is not None and result.accepted, result
    assert math.hypot(*loc.pose[:2]) < 0.02


def test_scans_swept_in_a_fast_turn_are_matched_and_mapped() -> None:
    """Through the lockstep byte path (ARCOS SIPs, the emulated RPLIDAR with its beam times): a turn in
    place at 1 rad/s, the policy's usual rate, for 200 degrees. Each scan, deskewed with the wheel
    odometry over its sweep, is matched and mapped; the heading ends within 0.5 degree of the truth.

    Why: the first match after a turn that was left to odometry meets a map drawn from a few scans seen
    from elsewhere, and can be a degree off; the map then keeps that error (measured: building_7000028
    task 0 arrived 0.90 m from the goal by a 1.5 degree heading error from its first turn)."""
    from p3dx_driver.emulator.arcos_robot import EmulatorConfig
    from p3dx_driver.sim.map_file import FREE, OCCUPIED

    grid = np.full((100, 140), FREE, dtype=np.int8)  # 7 x 5 m with a wall stub and a pillar
    grid[[0, -1], :] = OCCUPIED
    grid[:, [0, -1]] = OCCUPIED
    grid[0:40, 90:94] = OCCUPIED
    grid[70:76, 30:36] = OCCUPIED
    site, robot, laser, loc = _lockstep_rig(grid, EmulatorConfig(start_pose=(2.5, 2.5, 0.0)))
    in_turn = 0
    for k in range(80):  # 2 s still, 3.5 s turning, 2.5 s to stop and settle
        state = robot.read_state()
        loc.on_state(state)
        scan = laser.poll()
        if scan is not None:
            before = loc.matches_accepted
            loc.on_scan(scan)
            in_turn += int(abs(state.w) > 0.9) * (loc.matches_accepted - before)
        robot.drive(0.0, 1.0 if 20 <= k < 55 else 0.0)
    laser.close()
    robot.close()
    true_yaw = site.robot.true_pose[2]
    assert math.degrees(true_yaw) > 170 or math.degrees(true_yaw) < -150  # it did turn some 200 degrees
    assert in_turn >= 10
    assert abs(math.degrees(math.remainder(loc.pose[2] - true_yaw, math.tau))) < 0.5


def test_a_robot_rocking_on_the_spot_maps_its_view_once_per_motion_step_and_keeps_its_heading() -> None:
    """Through the lockstep byte path, with a real robot's gyro and wheel errors: 60 s of rocking 0.1 m
    back and forth, as the policy does when it is boxed in. A scan is mapped only once the robot has moved
    ``map_min_travel_m`` or turned ``map_min_turn_rad`` since the last one mapped; mapping every scan of
    the one view is what let the heading ratchet against the map it had just drawn (building_7000029:
    11 deg in 80 s of rocking, every match accepted, a false arrival 4 m from the goal)."""
    from p3dx_driver.emulator.arcos_robot import REALISTIC_GYRO, REALISTIC_ODOMETRY_ERROR, EmulatorConfig
    from p3dx_driver.odometry.frames import between
    from p3dx_driver.sim.map_file import FREE, OCCUPIED

    grid = np.full((60, 200), FREE, dtype=np.int8)  # a 10 x 3 m corridor end: weak along its length
    grid[[0, -1], :] = OCCUPIED
    grid[:, 0] = OCCUPIED
    site, robot, laser, loc = _lockstep_rig(grid, EmulatorConfig(start_pose=(1.2, 1.5, 0.3),
                                                               odometry_error=REALISTIC_ODOMETRY_ERROR,
                                                               gyro=REALISTIC_GYRO, seed=3))
    scans, start_version = 0, None
    for k in range(650):  # 5 s still, then 60 s of 1 s forward, 1 s back
        loc.on_state(robot.read_state())
        scan = laser.poll()
        if scan is not None:
            loc.on_scan(scan)
            scans += 1
            if k == 50:
                start_version = loc.grid.version
        robot.drive(0.0 if k < 50 else (0.1 if (k // 10) % 2 else -0.1), 0.0)
    laser.close()
    robot.close()
    assert start_version is not None and scans > 550
    mapped = loc.grid.version - start_version
    assert mapped < 0.25 * (scans - 50), (mapped, scans)  # not every scan of the one view
    tx, ty, tyaw = between((1.2, 1.5, 0.3), site.robot.true_pose)  # the truth in the start frame
    assert abs(math.degrees(math.remainder(loc.pose[2] - tyaw, math.tau))) < 1.0
    assert math.hypot(loc.pose[0] - tx, loc.pose[1] - ty) < 0.1
