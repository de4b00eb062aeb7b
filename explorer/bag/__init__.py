"""Mission bags: every cycle's data as a ROS bag that Foxglove, PlotJuggler and ``ros2 bag`` open as it is.

Written with rosbags (no hand-made CDR, no ROS install). By default a ROS 2 bag: a directory with
``metadata.yaml`` and one ``<dir>.mcap`` file (rosbag2 version 9, MCAP storage, zstd-compressed chunks,
Humble types, or Jazzy with ``distro="jazzy"``); ``fmt="ros1"`` writes a single ROS 1 ``.bag`` (Noetic types,
LZ4 chunks) instead. PlotJuggler 4 no longer reads ROS 1, so ``.bag`` is for ROS 1 tooling only.

The package, one job a module: :mod:`~explorer.bag.schemas` (our message definitions, the topic table,
the typestore), :mod:`~explorer.bag.logger` (the writer), :mod:`~explorer.bag.ground_truth` (the
emulator's truth into the bag), :mod:`~explorer.bag.recovery` (unfinalised bags made readable) and
:mod:`~explorer.bag.recover_cli` (``p3dx-bag-recover``).

Topics and frames (REP-103 units, REP-105 frames ``map -> odom -> base_link -> laser``)::

    topic                       type                              frame / notes
    /tf_static                  tf2_msgs/msg/TFMessage            base_link -> laser and -> sonar_<n>, once;
                                                                  latched QoS
    /tf                         tf2_msgs/msg/TFMessage            odom -> base_link (wheel odometry) and
                                                                  map -> odom (the localiser's correction)
    /scan                       sensor_msgs/msg/LaserScan         laser; no return = +inf, error = NaN
    /sonar                      sensor_msgs/msg/Range             sonar_<n>, one message per reading; no
                                                                  echo = +inf (REP-117)
    /odom                       nav_msgs/msg/Odometry             odom -> base_link, pose + twist covariances
    /odometry/filtered          nav_msgs/msg/Odometry             map -> base_link: the fused EKF pose
    /cmd_vel                    geometry_msgs/msg/Twist           the command sent (after the supervisor)
    /policy/cmd_vel             geometry_msgs/msg/Twist           the policy's raw action
    /map                        nav_msgs/msg/OccupancyGrid        map; ~1 Hz; latched QoS
    /goal_pose                  geometry_msgs/msg/PoseStamped     map; the global goal
    /explorer/waypoint          geometry_msgs/msg/PoseStamped     map; where the policy is sent now
    /plan                       nav_msgs/msg/Path                 map; the planner's path, when there is one
    /explorer/nodes             visualization_msgs/msg/MarkerArray map; ns open (green) / visited (blue) /
                                                                  deleted (red) / target (yellow)
    /explorer/pois              visualization_msgs/msg/MarkerArray map; POIs found this cycle (orange)
    /p3dx/sip                   p3dx_msgs/msg/Sip                 base_link; one SIP: SI fields + raw ARCOS
    /p3dx/scan_beams            p3dx_msgs/msg/ScanBeams           laser; beside a /scan whose beams LaserScan's
                                                                  even spacing misplaces: its angles and
                                                                  beam times as the driver gave them
    /safety/events              p3dx_msgs/msg/SafetyEvent         base_link; rule, policy action, command
    /explorer/cycle_time        p3dx_msgs/msg/CycleTime           base_link; one cycle's compute (s)
    /ground_truth/odom          nav_msgs/msg/Odometry             emulator only: true pose (map frame)
    /ground_truth/collisions    geometry_msgs/msg/PointStamped    emulator only: where a contact began

``p3dx_msgs`` are our own types, registered from the .msg text in :data:`CUSTOM_MSGS`; their definitions
travel inside the bag, so Foxglove, PlotJuggler and rosbags' ``AnyReader`` decode them without a ROS
package. ``/p3dx/sip`` carries every standard-SIP field in ARCOS units as received (``x_raw``, ``flags``,
``stall_bumpers``, sonar pairs, ...) next to the SI values the stack used; optional tail fields the robot
did not send are -1. ``/map`` and ``/tf_static`` carry map_server's latched QoS (KEEP_LAST 1, RELIABLE,
TRANSIENT_LOCAL; ``latching=1`` in ROS 1), so ``ros2 bag play`` re-offers them to late subscribers.

Time: every ``stamp`` handed in is the stack's clock in float seconds; the bag stores
``epoch_offset_ns + round(stamp * 1e9)``, so a lockstep run (fake clock from 0) still gets Unix-epoch-like
times. Without an offset, the first stamp is mapped to the wall-clock time at which it arrives.
``header.stamp`` is the acquisition time (the first beam of a scan, the SIP's arrival) and the bag's log
time is the same. ``/cmd_vel`` (Twist, no header) is the ROS default and what nav2 and Foxglove's Teleop
panel use; its time is the log time.

Viewers: Foxglove's 3D panel wants a fixed frame of ``map`` (it follows /tf and /tf_static and places each
message by ``header.stamp``); plot ``/odom``, ``/odometry/filtered`` and ``/p3dx/sip`` fields in its Plot
panel. PlotJuggler 4 opens the single ``.mcap`` file inside the bag directory (not ``metadata.yaml``).

Crash safety: Ctrl-C is safe as long as the caller calls :meth:`BagLogger.close` in a ``finally`` (it
writes the index and ``metadata.yaml``); do not wrap a long run in ``with Writer(...)``, which aborts on any
exception. Against SIGKILL and power loss, the open MCAP chunk (or ROS 1 chunk) is closed, flushed and
fsync'ed every ``flush_period_s`` (1 s) of wall time (``p3dx-explore`` times it by the run's clock: the
wall on a robot, robot time in lockstep), so an unfinalised bag loses at most about that much.
The fsync runs on a helper thread so that a slow disk never stalls a control cycle.
This uses two private parts of rosbags 0.11 (``Writer.storage.close_chunk()`` / ``.bio`` for MCAP,
``rosbag1.Writer.write_chunk()`` / ``.chunks`` / ``.bio`` for ROS 1); they are pinned by
``tests/explorer/test_bag.py``, and if a rosbags release removes them the logger warns once and keeps
logging without the periodic flush. Segment rotation was the public-API alternative; it was not chosen
because PlotJuggler opens one MCAP file, not a split bag. An unfinalised bag is repaired by::

    p3dx-bag-recover RUN_DIR_OR_BAG          # writes RUN_DIR_recovered/ (or run_recovered.bag)

or :func:`recover_bag` from Python; the original is left untouched.
"""

from explorer.bag.ground_truth import GroundTruthFeed
from explorer.bag.logger import BagLogger
from explorer.bag.recovery import iter_topics, recover_bag
from explorer.bag.schemas import CUSTOM_MSGS, LATCHED_QOS, NODE_COLOURS, TOPICS, make_typestore, yaw_quaternion
from p3dx_driver.errors import BagError

__all__ = ["CUSTOM_MSGS", "LATCHED_QOS", "NODE_COLOURS", "TOPICS", "BagError", "BagLogger", "GroundTruthFeed",
           "iter_topics", "make_typestore", "recover_bag", "yaw_quaternion"]
