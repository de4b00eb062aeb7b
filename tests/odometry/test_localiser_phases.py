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
