"""The sonar ring: SIP readings in SI units, each with its transducer's pose (firmware_protocol.md §5.1).

A SIP carries (transducer number, range) pairs; the range is in RangeConvFactor units (1 mm on a P3-DX)
from the transducer's face. A beam that gets no echo reports the ring's maximum range, 5000 mm (AMRISim
sends Stage's ranger maximum, and ARIA's sonar device drops readings that far): that becomes ``+inf``,
never a distance. Pure functions; the driver calls :func:`sonar_readings` with every SIP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from p3dx_driver.params import RobotParams

#: A reading at or beyond this (mm) is no echo.
NO_ECHO_MM = 5000
#: Range limits a consumer should assume (m): Stage's pioneerSonar ``sview [0.1 5.0 30]``.
SONAR_MIN_RANGE_M = 0.1
SONAR_MAX_RANGE_M = 5.0
#: The cone a P3-DX transducer listens in (full angle, rad): about 30 deg.
SONAR_CONE_RAD = math.radians(30.0)


@dataclass(frozen=True, slots=True)
class SonarReading:
    """One transducer's reading: its number, the range (m, ``+inf`` for no echo) and its pose on the robot."""

    number: int
    range_m: float
    x_m: float
    y_m: float
    heading_rad: float


def sonar_readings(pairs: tuple[tuple[int, int], ...], params: RobotParams) -> tuple[SonarReading, ...]:
    """The SIP's (number, raw range) pairs for this robot; pairs naming a transducer the robot has not are
    dropped (a SIP from another model, or a corrupt number)."""
    poses = params.sonar_poses
    out = []
    for number, raw in pairs:
        if not 0 <= number < len(poses):
            continue
        mm = raw * params.range_conv
        x, y, th = poses[number]
        out.append(SonarReading(number, math.inf if mm >= NO_ECHO_MM else mm / 1000.0, x, y, th))
    return tuple(out)
