"""The mission's bag writer (:class:`BagLogger`): one method per topic, taking our own types in SI units,
with the periodic chunk flush that bounds what a crash can lose, and truncation (never an exception
into the control loop) when the disk fails."""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np

from explorer.bag.schemas import (LATCHED_QOS, LATCHED_TOPICS, NODE_COLOURS, TOPICS, MessageBuilder, make_typestore,
                                  yaw_quaternion)
from p3dx_driver.errors import BagError, ConfigError
from p3dx_driver.lasers.scan import Scan

log = logging.getLogger(__name__)

Pose2 = tuple[float, float, float]


class BagLogger:
    """Writes one mission's data as a ROS bag. Call :meth:`open`, the logging methods, then :meth:`close`.

    Every logging method takes plain data (our own types, SI units, clock seconds). Topics are created the
    first time they are written, so a bag holds only what the run produced.

    :param path: the bag directory (ROS 2, must not exist) or ``.bag`` file (ROS 1, must not exist).
    :param fmt: ``"mcap"`` (rosbag2, default) or ``"ros1"``.
    :param distro: ROS 2 typestore, ``"humble"`` (default) or ``"jazzy"``; ignored for ROS 1.
    :param version: rosbag2 metadata version (9; 8 for Humble's ``ros2 bag play``).
    :param compress: zstd-compress MCAP chunks (viewers read them; maps shrink ~50x).
    :param epoch_offset_ns: added to ``round(stamp * 1e9)`` for every bag time; None maps the first
        stamp to the wall-clock time at which it arrives.
    :param flush_period_s: close, flush and fsync the open chunk at least this often (wall seconds);
        0 disables it.
    :param fsync: also ``os.fsync`` after each flush (power-loss safety, not only SIGKILL). The fsync runs
        on a helper thread, so a slow disk never stalls the control cycle (measured: up to ~90 ms inline).
    :param wall_clock: monotonic seconds for the flush period (injectable for tests).
    """

    def __init__(self, path: str | Path, *, fmt: Literal["mcap", "ros1"] = "mcap", distro: str = "humble",
                 version: int = 9, compress: bool = True, epoch_offset_ns: int | None = None,
                 flush_period_s: float = 1.0, fsync: bool = True,
                 wall_clock: Callable[[], float] = time.monotonic) -> None:
        if fmt not in ("mcap", "ros1"):
            raise ConfigError(f"bag format must be 'mcap' or 'ros1', got {fmt!r}")
        if version not in (8, 9):
            raise ConfigError(f"rosbag2 version must be 8 or 9, got {version!r}")
        if fmt == "ros1" and Path(path).suffix != ".bag":
            # rosbags' AnyReader and our recovery tell ROS 1 from rosbag2 by the name alone
            raise ConfigError(f"{path}: a ROS 1 bag's name must end in .bag")
        self.path = Path(path)
        self.fmt = fmt
        self.ros1 = fmt == "ros1"
        self.version = version
        self.compress = compress
        self.epoch_offset_ns = epoch_offset_ns
        self.flush_period_s = flush_period_s
        self.fsync = fsync
        self._wall = wall_clock
        self.ts = make_typestore(self.ros1, distro)
        self._make = MessageBuilder(self.ts)
        self._writer: Any = None
        self._connections: dict[str, Any] = {}
        self._last_flush = 0.0
        self._flush_ok = True
        self._closed = False
        #: Messages written so far, per topic.
        self.counts: dict[str, int] = {}
        #: Serialised payload bytes written so far (before compression).
        self.bytes_written = 0
        #: Wall seconds spent inside the logging methods (building, serialising, writing, flushing).
        self.busy_s = 0.0
        #: Periodic flushes done, and fsyncs completed by the helper thread.
        self.flushes = 0
        self.fsyncs = 0
        self._syncer: threading.Thread | None = None
        self._sync_wanted = threading.Event()
        self._sync_stop = False
        self._sync_fd = -1
        #: Called with ``(topic, ROS 2 type, bag time ns, CDR bytes)`` for every message, as it is written
        #: (the live view: :class:`explorer.live.LiveView`); ROS 2 bags only.
        self.sinks: list[Callable[[str, str, int, bytes], None]] = []
        #: Wall seconds spent in the sinks.
        self.sink_s = 0.0
        #: Why the bag stopped taking messages before :meth:`close` (a full disk, storage gone), or None.
        #: The bag then holds what was written before, and the mission goes on without it.
        self.truncated: str | None = None
        #: Bag time (clock seconds) of the last message written before the truncation.
        self.last_stamp_ns: int | None = None
        #: Messages not written because the bag was truncated.
        self.dropped = 0

    # ------------------------------------------------------------------ life cycle
    def open(self) -> BagLogger:
        """Create the bag.

        :raises BagError: the path exists or cannot be created.
        """
        if self.path.exists():
            raise BagError(f"{self.path}: already exists; a bag is never overwritten")
        try:
            if self.ros1:
                from rosbags.rosbag1 import Writer as Writer1

                self._writer = Writer1(self.path)
                if self.compress:
                    self._writer.set_compression(Writer1.CompressionFormat.LZ4)
            else:
                from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

                self._writer = Writer(self.path, version=self.version, storage_plugin=StoragePlugin.MCAP)
                if self.compress:
                    self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self._writer.open()
        except Exception as exc:  # rosbags' errors derive from Exception directly
            self._writer = None
            raise BagError(f"{self.path}: cannot create the bag ({exc})") from exc
        self._last_flush = self._wall()
        self._flush_ok = self._check_flush_hooks()
        return self

    def close(self) -> None:
        """Write the index and metadata. Idempotent; call it in a ``finally`` (Ctrl-C included)."""
        if self._closed or self._writer is None:
            self._closed = True
            return
        self._closed = True
        self._stop_syncer()
        writer, self._writer = self._writer, None
        if self.truncated is not None:
            _close_quietly(writer)
            return
        try:
            writer.close()
        except OSError as exc:  # the index and metadata did not fit: the chunks before them are on disk
            self.truncated = f"finalising failed ({exc.strerror or exc})"
            log.warning("bag %s: %s; recover it with p3dx-bag-recover", self.path, self.truncated)
            _close_quietly(writer)
            return
        log.info("bag %s closed: %d messages, %.1f MB", self.path, sum(self.counts.values()), self.bytes_written / 1e6)

    def __enter__(self) -> BagLogger:
        return self.open() if self._writer is None else self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()  # finalise even on an exception or Ctrl-C: a complete bag is what one wants then

    @property
    def storage_file(self) -> Path:
        """The file the messages go to (``<dir>/<dir>.mcap`` or the ``.bag`` itself)."""
        return self.path if self.ros1 else self.path / f"{self.path.name}.mcap"

    # ------------------------------------------------------------------ time
    @property
    def last_stamp_s(self) -> float | None:
        """Clock time (s) of the newest message written, or None before the first."""
        if self.last_stamp_ns is None or self.epoch_offset_ns is None:
            return None
        return (self.last_stamp_ns - self.epoch_offset_ns) / 1e9

    def to_ns(self, stamp: float) -> int:
        """Bag time (int ns) of a clock stamp (s)."""
        if self.epoch_offset_ns is None:
            self.epoch_offset_ns = time.time_ns() - round(stamp * 1e9)
        return self.epoch_offset_ns + round(stamp * 1e9)

    def _header(self, t_ns: int, frame: str) -> Any:
        stamp = self._make("builtin_interfaces/msg/Time", sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        return self._make("std_msgs/msg/Header", stamp=stamp, frame_id=frame)

    # ------------------------------------------------------------------ geometry builders
    def _pose(self, x: float, y: float, yaw: float) -> Any:
        qx, qy, qz, qw = yaw_quaternion(yaw)
        return self._make("geometry_msgs/msg/Pose",
                          position=self._make("geometry_msgs/msg/Point", x=float(x), y=float(y), z=0.0),
                          orientation=self._make("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw))

    def _transform(self, t_ns: int, parent: str, child: str, pose: Pose2) -> Any:
        qx, qy, qz, qw = yaw_quaternion(pose[2])
        tf = self._make("geometry_msgs/msg/Transform",
                        translation=self._make("geometry_msgs/msg/Vector3", x=float(pose[0]), y=float(pose[1]), z=0.0),
                        rotation=self._make("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw))
        return self._make("geometry_msgs/msg/TransformStamped", header=self._header(t_ns, parent),
                          child_frame_id=child, transform=tf)

    def _twist(self, v: float, w: float) -> Any:
        vec = "geometry_msgs/msg/Vector3"
        return self._make("geometry_msgs/msg/Twist", linear=self._make(vec, x=float(v), y=0.0, z=0.0),
                          angular=self._make(vec, x=0.0, y=0.0, z=float(w)))

    def _odometry(self, t_ns: int, frame: str, child: str, pose: Pose2, v: float, w: float,
                  pose_cov: Sequence[float] | None, twist_cov: Sequence[float] | None) -> Any:
        def cov(c: Sequence[float] | None) -> np.ndarray:
            arr = np.zeros(36) if c is None else np.ascontiguousarray(c, dtype=np.float64).ravel()
            if arr.size != 36:
                raise ConfigError(f"a covariance needs 36 values (6x6 row-major), got {arr.size}")
            return arr

        return self._make(
            "nav_msgs/msg/Odometry", header=self._header(t_ns, frame), child_frame_id=child,
            pose=self._make("geometry_msgs/msg/PoseWithCovariance", pose=self._pose(*pose), covariance=cov(pose_cov)),
            twist=self._make("geometry_msgs/msg/TwistWithCovariance", twist=self._twist(v, w),
                             covariance=cov(twist_cov)))

    def _pose_stamped(self, t_ns: int, frame: str, x: float, y: float, yaw: float) -> Any:
        return self._make("geometry_msgs/msg/PoseStamped", header=self._header(t_ns, frame), pose=self._pose(x, y, yaw))

    # ------------------------------------------------------------------ what the mission logs
    def static_tf(self, stamp: float, laser_mount: Pose2, *, laser_frame: str = "laser",
                  sonar_poses: Sequence[Pose2] = ()) -> None:
        """``/tf_static``: base_link -> laser, and -> ``sonar_<n>`` for each transducer. Call once, first
        (before any sensor message)."""
        t = self.to_ns(stamp)
        transforms = [self._transform(t, "base_link", laser_frame, laser_mount)]
        transforms += [self._transform(t, "base_link", f"sonar_{n}", pose) for n, pose in enumerate(sonar_poses)]
        self._write("/tf_static", t, self._make("tf2_msgs/msg/TFMessage", transforms=transforms))

    def sonar(self, stamp: float, readings: Sequence[Any]) -> None:
        """``/sonar``: one ``sensor_msgs/Range`` per reading (a :class:`~p3dx_driver.sonar.SonarReading`), in
        its transducer's frame; a reading with no echo is +inf, as REP-117 asks."""
        from p3dx_driver.sonar import SONAR_CONE_RAD, SONAR_MAX_RANGE_M, SONAR_MIN_RANGE_M

        t = self.to_ns(stamp)
        for r in readings:
            self._write("/sonar", t, self._make("sensor_msgs/msg/Range", header=self._header(t, f"sonar_{r.number}"),
                                                radiation_type=0, field_of_view=SONAR_CONE_RAD,
                                                min_range=SONAR_MIN_RANGE_M, max_range=SONAR_MAX_RANGE_M,
                                                range=float(r.range_m)))

    def scan(self, scan: Scan, *, frame: str = "laser", received: float | None = None) -> None:
        """``/scan``: one sweep, its angles evenly spaced from the first beam to the last. ``header.stamp``
        is the sweep's first beam; the log time is ``received`` (when the stack took the scan in: the SIP of
        that cycle, as ROS logs a message when it arrives), or the stamp without it. Where the even spacing
        misplaces a beam's angle or time (an RPLIDAR's beams are uneven), ``/p3dx/scan_beams`` holds them as
        the driver gave them (to LaserScan's float32), at the same times."""
        n = scan.ranges.size
        a0 = float(scan.angles[0]) if n else 0.0
        a1 = float(scan.angles[-1]) if n else 0.0
        inc = (a1 - a0) / (n - 1) if n > 1 else 0.0
        t_inc = _time_increment(scan, inc)
        t = self.to_ns(scan.stamp)
        header = self._header(t, frame)
        msg = self._make(
            "sensor_msgs/msg/LaserScan", header=header, angle_min=a0, angle_max=a1, angle_increment=inc,
            time_increment=t_inc, scan_time=float(scan.scan_time),
            range_min=float(scan.range_min), range_max=float(scan.range_max),
            ranges=np.ascontiguousarray(scan.ranges, dtype="<f4"),
            intensities=np.ascontiguousarray(scan.intensities, dtype="<f4"))
        log_t = t if received is None else self.to_ns(received)
        self._write("/scan", log_t, msg)
        if _uneven(scan, a0, inc, t_inc):
            self._write("/p3dx/scan_beams", log_t, self._make(
                "p3dx_msgs/msg/ScanBeams", header=header, angles=np.ascontiguousarray(scan.angles, dtype="<f4"),
                beam_times=np.ascontiguousarray(scan.beam_times, dtype="<f4")))

    def odometry(self, stamp: float, odom_pose: Pose2, *, velocity: tuple[float, float] = (0.0, 0.0),
                 pose_covariance: Sequence[float] | None = None,
                 twist_covariance: Sequence[float] | None = None) -> None:
        """``/odom``: odom -> base_link (wheel odometry), body twist (v, w) in base_link, 6x6 covariances."""
        t = self.to_ns(stamp)
        self._write("/odom", t, self._odometry(t, "odom", "base_link", odom_pose, *velocity,
                                               pose_covariance, twist_covariance))

    def fused_pose(self, estimate: Any) -> None:
        """``/odometry/filtered``: the EKF's :class:`~p3dx_driver.odometry.ekf.PoseEstimate` (map -> base_link)."""
        t = self.to_ns(estimate.stamp)
        self._write("/odometry/filtered", t, self._odometry(
            t, "map", "base_link", (estimate.x, estimate.y, estimate.yaw), estimate.v, estimate.w,
            estimate.pose_covariance, estimate.twist_covariance))

    def tf(self, stamp: float, odom_pose: Pose2, map_to_odom: Pose2 | None = None) -> None:
        """``/tf``: odom -> base_link and, when given, map -> odom (never map -> base_link: REP-105)."""
        t = self.to_ns(stamp)
        tfs = [self._transform(t, "odom", "base_link", odom_pose)]
        if map_to_odom is not None:
            tfs.append(self._transform(t, "map", "odom", map_to_odom))
        self._write("/tf", t, self._make("tf2_msgs/msg/TFMessage", transforms=tfs))

    def cmd_vel(self, stamp: float, command: tuple[float, float],
                policy_action: tuple[float, float] | None = None) -> None:
        """``/cmd_vel``: (v m/s, w rad/s) sent to the robot; ``/policy/cmd_vel``: the policy's own action."""
        t = self.to_ns(stamp)
        self._write("/cmd_vel", t, self._twist(*command))
        if policy_action is not None:
            self._write("/policy/cmd_vel", t, self._twist(*policy_action))

    def map(self, stamp: float, grid: Any) -> None:
        """``/map``: an :class:`~explorer.mapping.occupancy.OccupancyGrid` or a map-file ``OccupancyMap``."""
        if hasattr(grid, "to_int8"):
            if grid.log_odds.size == 0:
                return  # nothing mapped yet
            cells, (ox, oy), res = grid.to_int8(), grid.origin, grid.resolution
        else:
            cells, (ox, oy, _), res = grid.occupancy, grid.origin, grid.resolution
        h, w = cells.shape
        t = self.to_ns(stamp)
        info = self._make("nav_msgs/msg/MapMetaData", map_load_time=self._header(t, "").stamp,
                          resolution=float(res), width=int(w), height=int(h), origin=self._pose(ox, oy, 0.0))
        # row 0 of our grids is the bottom (smallest y), as in nav_msgs: data[iy * W + ix]
        self._write("/map", t, self._make("nav_msgs/msg/OccupancyGrid", header=self._header(t, "map"), info=info,
                                          data=np.ascontiguousarray(cells, dtype=np.int8).ravel()))

    def goal(self, stamp: float, goal: tuple[float, float] | Pose2) -> None:
        """``/goal_pose``: the global goal in the map frame."""
        t = self.to_ns(stamp)
        self._write("/goal_pose", t, self._pose_stamped(t, "map", goal[0], goal[1], goal[2] if len(goal) > 2 else 0.0))

    def waypoint(self, stamp: float, waypoint: Sequence[float] | np.ndarray | None,
                 robot_xy: Sequence[float] | None = None) -> None:
        """``/explorer/waypoint``: where the policy is sent (facing away from ``robot_xy`` when given)."""
        if waypoint is None:
            return
        yaw = 0.0
        if robot_xy is not None:
            yaw = math.atan2(float(waypoint[1]) - float(robot_xy[1]), float(waypoint[0]) - float(robot_xy[0]))
        t = self.to_ns(stamp)
        self._write("/explorer/waypoint", t, self._pose_stamped(t, "map", float(waypoint[0]), float(waypoint[1]), yaw))

    def plan(self, stamp: float, path: np.ndarray | None) -> None:
        """``/plan``: the planner's path (P, 2) in the map frame; nothing when there is none."""
        if path is None:
            return
        t = self.to_ns(stamp)
        poses = [self._pose_stamped(t, "map", float(x), float(y), 0.0) for x, y in np.asarray(path)[:, :2]]
        self._write("/plan", t, self._make("nav_msgs/msg/Path", header=self._header(t, "map"), poses=poses))

    def nodes(self, stamp: float, *, open_nodes: np.ndarray | None = None, visited: np.ndarray | None = None,
              deleted: np.ndarray | None = None, target: Sequence[float] | np.ndarray | None = None) -> None:
        """``/explorer/nodes``: node memory as one SPHERE_LIST marker per list (open, visited, deleted, target)."""
        t = self.to_ns(stamp)
        markers = []
        for i, (ns, pts, size) in enumerate((("open", open_nodes, 0.3), ("visited", visited, 0.25),
                                             ("deleted", deleted, 0.25),
                                             ("target", None if target is None else [target], 0.5))):
            markers.append(self._points_marker(t, ns, i, pts, size))
        self._write("/explorer/nodes", t, self._make("visualization_msgs/msg/MarkerArray", markers=markers))

    def pois(self, stamp: float, pois: np.ndarray | None) -> None:
        """``/explorer/pois``: POIs (N, 2) found this cycle (an empty list clears the previous ones)."""
        t = self.to_ns(stamp)
        marker = self._points_marker(t, "pois", 0, pois, 0.2)
        self._write("/explorer/pois", t, self._make("visualization_msgs/msg/MarkerArray", markers=[marker]))

    def _points_marker(self, t_ns: int, ns: str, mid: int, pts: Any, size: float) -> Any:
        arr = np.zeros((0, 2)) if pts is None else np.asarray(pts, dtype=float).reshape(-1, 2)
        r, g, b, a = NODE_COLOURS[ns]
        point = "geometry_msgs/msg/Point"
        return self._make(
            "visualization_msgs/msg/Marker", header=self._header(t_ns, "map"), ns=ns, id=mid,
            type=7, action=0,  # SPHERE_LIST, ADD: an empty list replaces the previous one
            pose=self._pose(0.0, 0.0, 0.0),
            scale=self._make("geometry_msgs/msg/Vector3", x=size, y=size, z=size),
            color=self._make("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a),
            points=[self._make(point, x=float(x), y=float(y), z=0.0) for x, y in arr])

    def sip(self, state: Any) -> None:
        """``/p3dx/sip``: one :class:`~p3dx_driver.robot.RobotState`, SI fields plus its raw SIP."""
        t = self.to_ns(state.stamp)
        sip = state.sip

        def opt(v: int | None) -> int:
            return -1 if v is None else int(v)

        sonar = np.asarray(sip.sonar, dtype=np.int64).reshape(-1, 2)
        msg = self._make(
            "p3dx_msgs/msg/Sip", header=self._header(t, "base_link"), x=state.x, y=state.y, yaw=state.yaw,
            v=state.v, w=state.w, left_wheel=state.left_wheel_m_s, right_wheel=state.right_wheel_m_s,
            battery_voltage=state.battery_v, gyro_rate=math.nan if state.gyro_rad_s is None else state.gyro_rad_s,
            motors_enabled=bool(state.motors_enabled), estop=bool(state.estop), left_stall=bool(state.left_stall),
            right_stall=bool(state.right_stall), front_bumpers=int(state.front_bumpers),
            rear_bumpers=int(state.rear_bumpers), x_raw=sip.x_raw, y_raw=sip.y_raw, th_raw=sip.th_raw,
            left_vel_mm_s=sip.left_vel_mm_s, right_vel_mm_s=sip.right_vel_mm_s, battery_dv=sip.battery_dv,
            stall_bumpers=sip.stall_bumpers, control=sip.control, flags=sip.flags, compass=sip.compass,
            grip_state=opt(sip.grip_state), anport=opt(sip.anport), analog=opt(sip.analog), digin=opt(sip.digin),
            digout=opt(sip.digout), battery_x10=opt(sip.battery_x10), charge_state=opt(sip.charge_state),
            rotvel_x10=opt(sip.rotvel_x10), fault_flags=opt(sip.fault_flags), moving=bool(sip.moving),
            sonar_index=np.ascontiguousarray(sonar[:, 0], dtype=np.uint8),
            sonar_range_mm=np.ascontiguousarray(sonar[:, 1], dtype=np.uint16),
            odometry_epoch=int(getattr(state, "odometry_epoch", 0)), clock_s=float(state.stamp))
        self._write("/p3dx/sip", t, msg)

    def safety(self, event: Any) -> None:
        """``/safety/events``: one :class:`~explorer.safety.SafetyEvent` (rule, policy action, command)."""
        t = self.to_ns(event.stamp)
        self._write("/safety/events", t, self._make(
            "p3dx_msgs/msg/SafetyEvent", header=self._header(t, "base_link"), rule=str(event.rule),
            policy_v=float(event.policy_action[0]), policy_w=float(event.policy_action[1]),
            command_v=float(event.command[0]), command_w=float(event.command[1])))

    def cycle_time(self, stamp: float, control_s: float, total_s: float, scan_stamp: float | None = None) -> None:
        """``/explorer/cycle_time``: one cycle's compute, on the control path and in all, and the stamp of
        the scan it took in (what ``p3dx-replay`` needs to hand the same scan to the same cycle)."""
        t = self.to_ns(stamp)
        scan_s = math.nan if scan_stamp is None else float(scan_stamp)
        self._write("/explorer/cycle_time", t, self._make(
            "p3dx_msgs/msg/CycleTime", header=self._header(t, "base_link"), control=float(control_s),
            total=float(total_s), scan_stamp=scan_s))

    def ground_truth(self, sample: Any, *, frame: str = "map") -> None:
        """``/ground_truth/odom``: an emulator :class:`~p3dx_driver.emulator.arcos_robot.TruthSample`.

        The sample must already be in ``frame`` (see :func:`explorer.report.truth_in_map`).
        """
        t = self.to_ns(sample.t)
        self._write("/ground_truth/odom", t, self._odometry(t, frame, "base_link", (sample.x, sample.y, sample.yaw),
                                                            sample.v, sample.w, None, None))

    def collision(self, event: Any, *, frame: str = "map") -> None:
        """``/ground_truth/collisions``: where an emulator :class:`CollisionEvent` began."""
        t = self.to_ns(event.t)
        point = self._make("geometry_msgs/msg/Point", x=float(event.x), y=float(event.y), z=0.0)
        self._write("/ground_truth/collisions", t,
                    self._make("geometry_msgs/msg/PointStamped", header=self._header(t, frame), point=point))

    # ------------------------------------------------------------------ writing
    def _write(self, topic: str, t_ns: int, msg: Any) -> None:
        if self.truncated is not None and not self.sinks:
            self.dropped += 1
            return
        if self._writer is None and self.truncated is None:
            raise BagError(f"{self.path}: the bag is {'closed' if self._closed else 'not open'}")
        t0 = time.perf_counter()
        typename = TOPICS[topic]
        data = self.ts.serialize_ros1(msg, typename) if self.ros1 else self.ts.serialize_cdr(msg, typename)
        if self.sinks and not self.ros1:
            t1 = time.perf_counter()
            for sink in self.sinks:
                sink(topic, typename, t_ns, data)
            self.sink_s += time.perf_counter() - t1
        if self.truncated is not None:  # the live view goes on after a full disk; the bag cannot
            self.dropped += 1
            return
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._connections[topic] = self._add_connection(topic, typename)
        try:
            self._writer.write(conn, t_ns, data)
        except OSError as exc:  # disk full, storage removed: the mission goes on, the bag stops here
            self._truncate(f"writing {topic} failed ({exc.strerror or exc})")
            return
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.bytes_written += len(data)
        self.last_stamp_ns = t_ns
        if self.flush_period_s > 0 and self._wall() - self._last_flush >= self.flush_period_s:
            self.flush()
        self.busy_s += time.perf_counter() - t0

    def _truncate(self, why: str) -> None:
        """Stop taking messages: a write failed. What the flushes put on disk stays readable
        (:func:`recover_bag`); the run must not end for want of its log."""
        self.truncated = why
        self.dropped += 1
        log.error("bag %s truncated: %s; the mission goes on without it", self.path, why)

    def _add_connection(self, topic: str, typename: str) -> Any:
        latched = topic in LATCHED_TOPICS
        if self.ros1:
            return self._writer.add_connection(topic, typename, typestore=self.ts, latching=1 if latched else None)
        return self._writer.add_connection(topic, typename, typestore=self.ts,
                                           offered_qos_profiles=[LATCHED_QOS] if latched else [])

    def flush(self) -> None:
        """Close the open chunk and push it to disk (and fsync), so a SIGKILL now loses nothing written."""
        self._last_flush = self._wall()
        if self._writer is None or not self._flush_ok:
            return
        try:
            if self.ros1:
                w = self._writer
                w.write_chunk(w.chunks[-1])
                bio = w.bio
            else:
                storage = self._writer.storage
                if storage.chunk.bio.tell():
                    storage.close_chunk()
                bio = storage.bio
            bio.flush()
            if self.fsync:
                self._request_fsync(bio.fileno())
        except OSError as exc:  # disk full: what the earlier flushes wrote stays
            self._truncate(f"flushing a chunk failed ({exc.strerror or exc})")
            return
        except AttributeError as exc:  # rosbags changed its internals: keep logging, lose crash safety
            self._flush_ok = False
            log.warning("rosbags internals changed (%s): bags are no longer flushed every %.1f s; a crash "
                        "may lose up to 1 MiB of messages", exc, self.flush_period_s)
            return
        self.flushes += 1

    def _request_fsync(self, fd: int) -> None:
        if self._syncer is None:
            self._sync_fd = fd
            self._syncer = threading.Thread(target=self._sync_loop, name="bag-fsync", daemon=True)
            self._syncer.start()
        self._sync_wanted.set()

    def _sync_loop(self) -> None:
        while True:
            self._sync_wanted.wait()
            self._sync_wanted.clear()
            try:
                os.fsync(self._sync_fd)  # also on the stop request, so the last flush is synced too
                self.fsyncs += 1
            except OSError as exc:  # a full or failing disk: say so once, keep logging to the page cache
                log.warning("fsync of %s failed: %s", self.storage_file, exc)
                return
            if self._sync_stop:
                return

    def _stop_syncer(self) -> None:
        """Join the fsync thread before the file (and its descriptor) is closed."""
        if self._syncer is not None:
            self._sync_stop = True
            self._sync_wanted.set()
            self._syncer.join()
            self._syncer = None

    def _check_flush_hooks(self) -> bool:
        w = self._writer
        if self.ros1:
            ok = callable(getattr(w, "write_chunk", None)) and hasattr(w, "chunks") and hasattr(w, "bio")
        else:
            st = getattr(w, "storage", None)
            ok = callable(getattr(st, "close_chunk", None)) and hasattr(st, "bio") and hasattr(st, "chunk")
        if not ok and self.flush_period_s > 0:
            log.warning("this rosbags version lacks the chunk-flush internals; a crash may lose up to 1 MiB")
        return ok


def _close_quietly(writer: Any) -> None:
    """Release a writer whose file can take no more bytes (its own close raises again: nothing to add)."""
    try:
        writer.close()
    except Exception as exc:  # a failing disk or the writer's state after a failed write: keep the chunks
        log.debug("closing a truncated bag: %s", exc)
    for attr in ("bio", "storage"):  # let the descriptor go even when close() stopped half-way
        f = getattr(writer, attr, None)
        f = getattr(f, "bio", f)
        try:
            if f is not None and hasattr(f, "close"):
                f.close()
        except Exception:  # the same full disk
            pass


#: How far (rad, s) LaserScan's evenly spaced angles and times may lie from a scan's own before the bag
#: also logs them exactly: well above float32's rounding of the even ones (~1e-7 at 2 rad).
UNEVEN_RAD = 1e-6
UNEVEN_S = 1e-6


def _uneven(scan: Scan, a0: float, inc: float, t_inc: float) -> bool:
    """Whether LaserScan's evenly spaced angles (or times, where the scan has its own) misplace a beam."""
    k = np.arange(scan.ranges.size)
    if k.size > 2 and float(np.max(np.abs(scan.angles - (a0 + inc * k)))) > UNEVEN_RAD:
        return True
    return scan.beam_times.size > 2 and float(np.max(np.abs(scan.beam_times - t_inc * k))) > UNEVEN_S


def _time_increment(scan: Scan, inc: float) -> float:
    """LaserScan's time between beams: from the beams' own times where the driver gives them (an LMS2xx
    sweeps 180 deg in half a turn), else a scanner turning a full circle per ``scan_time``."""
    bt = scan.beam_times
    if bt.size > 1:
        return float(bt[-1] - bt[0]) / (bt.size - 1)
    return abs(inc) / (2.0 * math.pi) * float(scan.scan_time)
