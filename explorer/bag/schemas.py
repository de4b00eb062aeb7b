"""The bag's layout: our own message definitions, the topic table, the latched QoS, and a typestore and
message builder that serve ROS 2 (Humble, Jazzy) and ROS 1 (Noetic) alike. Pure data and pure
functions: the writers, the live view and replay all build their messages from here."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from p3dx_driver.errors import ConfigError

#: Our own message types (ROS 2 .msg syntax; registered in every typestore the logger uses).
CUSTOM_MSGS: dict[str, str] = {
    "p3dx_msgs/msg/Sip": """\
# One ARCOS standard SIP. SI values as the stack used them (REP-103), then the raw fields as received.
std_msgs/Header header
float64 x
float64 y
float64 yaw
float64 v
float64 w
float64 left_wheel
float64 right_wheel
float64 battery_voltage
float64 gyro_rate
bool motors_enabled
bool estop
bool left_stall
bool right_stall
uint16 front_bumpers
uint16 rear_bumpers
int32 x_raw
int32 y_raw
int32 th_raw
int32 left_vel_mm_s
int32 right_vel_mm_s
int32 battery_dv
int32 stall_bumpers
int32 control
int32 flags
int32 compass
int32 grip_state
int32 anport
int32 analog
int32 digin
int32 digout
int32 battery_x10
int32 charge_state
int32 rotvel_x10
int32 fault_flags
bool moving
uint8[] sonar_index
uint16[] sonar_range_mm
int32 odometry_epoch   # controller resets seen before this SIP: x, y, yaw of different epochs are not comparable
float64 clock_s        # the stack's clock at this SIP, exactly as it was (header.stamp is rounded to ns)
""",
    "p3dx_msgs/msg/ScanBeams": """\
# The beams of the /scan with the same header where LaserScan's even spacing cannot hold them (an RPLIDAR's
# angles and times are uneven): each as the driver gave it, to LaserScan's float32, for a replay to see it too.
std_msgs/Header header
float32[] angles       # rad, laser frame, one per /scan range
float32[] beam_times   # s after header.stamp, one per range; empty when the driver gives none
""",
    "p3dx_msgs/msg/SafetyEvent": """\
# One override of the policy's action by the safety supervisor.
std_msgs/Header header
string rule
float64 policy_v
float64 policy_w
float64 command_v
float64 command_w
""",
    "p3dx_msgs/msg/CycleTime": """\
# One control cycle's compute, emulated devices excluded (seconds).
std_msgs/Header header
float64 control   # SIP in to command out
float64 total     # with the mapping and planning run after the command
float64 scan_stamp  # the stamp of the scan this cycle took in, on the stack's clock (as clock_s); NaN for none
""",
}

#: map_server / tf2 static QoS: KEEP_LAST 1, RELIABLE, TRANSIENT_LOCAL ("latched").
_INFINITE = QosTime(2147483647, 4294967295)
LATCHED_QOS = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                  _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False)
LATCHED_TOPICS = ("/map", "/tf_static")

#: Topic -> message type: the whole bag layout in one place.
TOPICS: dict[str, str] = {
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/scan": "sensor_msgs/msg/LaserScan",
    "/sonar": "sensor_msgs/msg/Range",
    "/odom": "nav_msgs/msg/Odometry",
    "/odometry/filtered": "nav_msgs/msg/Odometry",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/policy/cmd_vel": "geometry_msgs/msg/Twist",
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/goal_pose": "geometry_msgs/msg/PoseStamped",
    "/explorer/waypoint": "geometry_msgs/msg/PoseStamped",
    "/plan": "nav_msgs/msg/Path",
    "/explorer/nodes": "visualization_msgs/msg/MarkerArray",
    "/explorer/pois": "visualization_msgs/msg/MarkerArray",
    "/p3dx/sip": "p3dx_msgs/msg/Sip",
    "/p3dx/scan_beams": "p3dx_msgs/msg/ScanBeams",
    "/safety/events": "p3dx_msgs/msg/SafetyEvent",
    "/explorer/cycle_time": "p3dx_msgs/msg/CycleTime",
    "/ground_truth/odom": "nav_msgs/msg/Odometry",
    "/ground_truth/collisions": "geometry_msgs/msg/PointStamped",
}

#: Marker colours (r, g, b, a) per node-memory namespace.
NODE_COLOURS: dict[str, tuple[float, float, float, float]] = {
    "open": (0.1, 0.8, 0.1, 1.0),
    "visited": (0.2, 0.4, 1.0, 1.0),
    "deleted": (0.9, 0.1, 0.1, 1.0),
    "target": (1.0, 0.85, 0.0, 1.0),
    "pois": (1.0, 0.5, 0.0, 1.0),
}

_DISTROS = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY}
_DTYPES = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
           "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64,
           "uint64": np.uint64, "float32": np.float32, "float64": np.float64}


def make_typestore(ros1: bool = False, distro: str = "humble") -> Any:
    """The typestore the logger writes with: the distro's standard types plus :data:`CUSTOM_MSGS`.

    ROS 1 (Noetic) has no ``tf2_msgs`` in rosbags' store, so ``TFMessage`` is registered from its
    one-line definition.

    :raises ConfigError: an unknown distro.
    """
    if ros1:
        ts = get_typestore(Stores.ROS1_NOETIC)
        types = dict(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    else:
        if distro not in _DISTROS:
            raise ConfigError(f"unknown ROS 2 distro {distro!r}; expected one of {', '.join(_DISTROS)}")
        ts = get_typestore(_DISTROS[distro])
        types = {}
    for name, text in CUSTOM_MSGS.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about +z (ROS order)."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


class MessageBuilder:
    """Builds messages for one typestore by keyword, filling every field not given with its zero value.

    rosbags' message classes have no defaults, and ROS 1 and ROS 2 differ in a few fields (``seq`` in the
    ROS 1 Header, the texture/mesh fields of a ROS 2 Marker); filling the rest from the type definition lets
    one set of builders serve both.
    """

    def __init__(self, ts: Any) -> None:
        self.ts = ts
        self._fields: dict[str, list[tuple[str, Callable[[], Any]]]] = {}

    def __call__(self, typename: str, **given: Any) -> Any:
        fields = self._fields.get(typename)
        if fields is None:
            fields = self._fields[typename] = [(name, self._default(desc)) for name, desc in
                                               self.ts.fielddefs[typename][1]]
        for name, factory in fields:
            if name not in given:
                given[name] = factory()
        return self.ts.types[typename](**given)

    def _default(self, desc: tuple[Any, Any]) -> Callable[[], Any]:
        kind, arg = desc
        if kind == Nodetype.NAME:
            return lambda: self(arg)
        if kind == Nodetype.BASE:
            base = arg[0]
            if base == "string":
                return str
            if base == "bool":
                return bool
            return float if base.startswith("float") else int
        (sub_kind, sub_arg), count = arg
        length = count if kind == Nodetype.ARRAY else 0
        if sub_kind == Nodetype.BASE and sub_arg[0] in _DTYPES:
            dtype = _DTYPES[sub_arg[0]]
            return lambda: np.zeros(length, dtype=dtype)
        element = self._default((sub_kind, sub_arg))
        return lambda: [element() for _ in range(length)]
