"""Robot parameters by SYNC2 subclass, as ARIA's ``params/<subclass>.p`` files give them (firmware_protocol.md §7).

Only the Pioneer models whose parameters our fact sheet documents are accepted. An unknown subclass is
refused rather than guessed: wrong conversion factors would make odometry silently wrong by a factor of 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from p3dx_driver.errors import NotAPioneerError
from p3dx_driver.sim.footprint import Footprint


@dataclass(frozen=True, slots=True)
class RobotParams:
    """Geometry, conversion factors and absolute limits of one robot model."""

    subclass: str
    robot_class: str = "Pioneer"
    #: mm per position count (1.0 on ARCOS p3dx-sh, 0.485 on the old p3dx controller).
    dist_conv: float = 1.0
    #: rad per heading count: 2*pi/4096 (the .p file's rounded 0.00153 would lose 0.26 % per turn).
    angle_conv: float = 2.0 * math.pi / 4096.0
    #: mm/s per velocity unit.
    vel_conv: float = 1.0
    #: rad/s of rotation per mm/s of (right - left)/2 wheel speed difference.
    diff_conv: float = 0.0056
    #: mm/s per VEL2 unit.
    vel2_divisor: float = 20.0
    #: Scale of the analog gyro's rate readings (GyroScaler).
    gyro_scaler: float = 1.626
    #: The body (RobotWidth, RobotLengthFront, RobotLengthRear, m): :attr:`footprint` is made of these.
    #: None where a params file gives none; such a robot is refused wherever a body meets the world.
    width_m: float | None = 0.425
    length_front_m: float | None = 0.210
    length_rear_m: float | None = 0.301
    #: Absolute maximum translational velocity the firmware allows, m/s.
    max_vel_m_s: float = 2.2
    #: Absolute maximum rotational velocity, rad/s (500 deg/s).
    max_rotvel_rad_s: float = math.radians(500.0)
    #: Laser mount on the robot, from the params file (LaserX, LaserY, LaserTh).
    laser_x_m: float = 0.021
    laser_y_m: float = 0.0
    laser_th_rad: float = 0.0
    #: Baud rate ARIA switches to after CONFIG (SwitchToBaudRate); 0 disables the switch.
    switch_to_baud: int = 38400
    #: mm per SIP sonar range unit (RangeConvFactor; 1.0 on the P3-DX).
    range_conv: float = 1.0
    #: The sonar transducers (SonarUnit x mm, y mm, heading deg), in transducer-number order.
    sonar_units: tuple[tuple[int, int, int], ...] = ()

    @property
    def sonar_poses(self) -> tuple[tuple[float, float, float], ...]:
        """Each transducer's pose on the robot (x m, y m, heading rad)."""
        return tuple((x / 1000.0, y / 1000.0, math.radians(th)) for x, y, th in self.sonar_units)

    @property
    def footprint(self) -> Footprint:
        """The body polygon every layer uses (emulator truth, training, planner, supervisor).

        :raises ConfigError: when the parameters give no footprint, naming the subtype.
        """
        return Footprint.from_params(self)

    @property
    def track_m(self) -> float:
        """Effective wheel track implied by DiffConvFactor (about 0.357 m)."""
        return 2.0 / self.diff_conv / 1000.0


#: The P3-DX's 16 sonar transducers (SonarUnit: x mm, y mm, heading deg; +x ahead, +y left), identical in
#: ARIA's ``params/p3dx-sh.p`` and ``p3dx.p``: the front ring 0-7 from left to right, the rear 8-15 from
#: right to left.
P3DX_SONAR_UNITS: tuple[tuple[int, int, int], ...] = (
    (69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10), (166, -27, -10), (148, -78, -30),
    (114, -119, -50), (69, -136, -90), (-157, -136, -90), (-203, -119, -130), (-237, -78, -150),
    (-255, -27, -170), (-255, 27, 170), (-237, 78, 150), (-203, 119, 130), (-157, 136, 90))


#: Parameters of every subclass we support, keyed by the lower-cased SYNC2 subclass string.
KNOWN_ROBOTS: dict[str, RobotParams] = {
    "p3dx-sh": RobotParams("p3dx-sh", sonar_units=P3DX_SONAR_UNITS),
    "p3dx": RobotParams("p3dx", dist_conv=0.485, laser_x_m=0.018, sonar_units=P3DX_SONAR_UNITS),
}


def params_for(robot_class: str, subclass: str, *, laser_override: tuple[float, float, float] | None = None) -> RobotParams:
    """The parameters for a SYNC2 identity.

    :param laser_override: (x m, y m, yaw rad) replacing the params file's laser mount.
    :raises NotAPioneerError: if the class is not a Pioneer or the subclass is not one we know.
    """
    if robot_class.strip().lower() != "pioneer":
        raise NotAPioneerError(f"robot class {robot_class!r} is not a Pioneer", stage="sync2")
    key = subclass.strip().lower()
    if key not in KNOWN_ROBOTS:
        raise NotAPioneerError(
            f"unknown Pioneer subtype {subclass!r}; supported: {', '.join(sorted(KNOWN_ROBOTS))}", stage="sync2"
        )
    params = KNOWN_ROBOTS[key]
    if laser_override is not None:
        x, y, th = laser_override
        params = replace(params, laser_x_m=x, laser_y_m=y, laser_th_rad=th)
    return params
