"""BagLogger: every topic round-trips through rosbags and the independent mcap reader; crashes are recoverable."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosHistory, QosReliability

from explorer.bag import NODE_COLOURS, TOPICS, BagError, BagLogger, recover_bag
from explorer.bag.recover_cli import main as recover_main
from explorer.mapping.occupancy import OccupancyGrid
from explorer.safety import SafetyEvent
from p3dx_driver.emulator.arcos_robot import CollisionEvent, TruthSample
from p3dx_driver.sonar import SonarReading
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.odometry.ekf import PoseEstimate
from p3dx_driver.protocol.sip import StandardSip
from p3dx_driver.robot import RobotState

EPOCH = 1_700_000_000_000_000_000
MOUNT = (0.16, 0.01, 0.02)
CYCLES = 30  # 3 s at 10 Hz
ANGLES = np.linspace(-math.pi / 2, math.pi / 2, 361)
#: An RPLIDAR-like sweep: its beams up to 0.1 deg off the even spacing, which a LaserScan cannot hold.
UNEVEN = ANGLES + 0.002 * np.sin(np.arange(ANGLES.size))
REPO = Path(__file__).resolve().parents[2]


class FakeWall:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _ns(t: float) -> int:
    return EPOCH + round(t * 1e9)


def _state(t: float, i: int) -> RobotState:
    sip = StandardSip(1000 + i, 2000, 100, 300, 310, 125, 0x0100, 0, 1, 0, sonar=((0, 1500), (3, 800)),
                      battery_x10=1250, rotvel_x10=None)
    return RobotState(t, 0.1 * i, 0.0, 0.01 * i, 0.3, 0.1, 0.3, 0.31, 12.5, True, False, False, True, 0, 2, sip,
                      gyro_rad_s=0.05 if i % 2 else None)


def _ranges(i: int) -> np.ndarray:
    r = np.linspace(0.5, 5.0, ANGLES.size) + 0.001 * i
    r[::10] = np.inf
    r[5] = np.nan
    return r


def _cov(scale: float) -> tuple[float, ...]:
    return tuple((np.eye(6) * scale + 0.001).ravel())


def _grid() -> OccupancyGrid:
    grid = OccupancyGrid()
    grid.update(Scan(0.0, ANGLES, _ranges(0), 0.02, 30.0), (0.0, 0.0, 0.0), MOUNT)
    return grid


def write_all_topics(path: Path, fmt: str = "mcap", distro: str = "humble") -> BagLogger:
    """Synthetic cycles through every logging method, as the mission would call them."""
    wall = FakeWall()
    bag = BagLogger(path, fmt=fmt, distro=distro, epoch_offset_ns=EPOCH, wall_clock=wall)  # type: ignore[arg-type]
    bag.open()
    try:
        bag.static_tf(0.0, MOUNT)
        grid = _grid()
        bag.map(0.0, grid)
        bag.goal(0.0, (12.0, -3.0))
        for i in range(CYCLES):
            t = 0.1 * i
            wall.t = t
            bag.sip(_state(t, i))
            bag.sonar(t, (SonarReading(i % 16, math.inf if i % 4 == 0 else 0.5 + 0.01 * i, 0.069, 0.136, math.pi / 2),))
            bag.scan(Scan(t - 0.02, UNEVEN if i % 2 else ANGLES, _ranges(i), 0.02, 30.0))
            odom = (0.1 * i, 0.0, 0.01 * i)
            bag.odometry(t, odom, velocity=(0.3, 0.1), pose_covariance=_cov(0.01), twist_covariance=_cov(0.02))
            bag.fused_pose(PoseEstimate(t, 0.1 * i + 0.05, 0.02, 0.01 * i, 0.3, 0.1, _cov(0.03), _cov(0.04)))
            bag.tf(t, odom, (0.05, 0.02, 0.001))
            bag.cmd_vel(t, (0.3, 0.1), (0.4, 0.2))
            bag.cycle_time(t, 0.0015, 0.004)
            bag.waypoint(t, (4.0, 1.0), robot_xy=(0.1 * i, 0.0))
            bag.plan(t, np.array([[0.0, 0.0], [2.0, 0.5], [4.0, 1.0]]))
            bag.nodes(t, open_nodes=np.array([[4.0, 1.0], [6.0, -2.0]]), visited=np.array([[0.0, 0.0]]),
                      deleted=np.zeros((0, 2)), target=(4.0, 1.0))
            bag.pois(t, np.array([[5.0, 5.0], [6.0, 6.0], [7.0, 7.0]]))
            bag.ground_truth(TruthSample(t, 0.1 * i + 0.01, 0.0, 0.01 * i, 0.3, 0.1, False))
            if i % 10 == 5:
                bag.safety(SafetyEvent(t, "front_stop", (0.4, 0.2), (0.0, 0.2)))
                bag.collision(CollisionEvent(t, 1.5, 0.25))
            if i % 10 == 9:
                bag.map(t, grid)
    finally:
        bag.close()
    return bag


@pytest.fixture(scope="module")
def mcap_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, BagLogger]:
    path = tmp_path_factory.mktemp("bags") / "run"
    return path, write_all_topics(path)


def _read_all(path: Path) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


def _stamp(msg: object) -> int:
    s = msg.header.stamp  # type: ignore[attr-defined]
    return s.sec * 1_000_000_000 + s.nanosec


def _check_messages(msgs: dict[str, list[tuple[int, object]]]) -> None:
    assert set(msgs) == set(TOPICS)
    assert len(msgs["/scan"]) == CYCLES and len(msgs["/map"]) == 4 and len(msgs["/safety/events"]) == 3
    # the uneven sweeps (odd cycles), and only they, have their exact angles beside them, at the same times
    scans = {t: m for t, m in msgs["/scan"]}
    assert len(msgs["/p3dx/scan_beams"]) == CYCLES // 2
    for t, beams in msgs["/p3dx/scan_beams"]:
        assert _stamp(beams) == _stamp(scans[t]) and np.array_equal(beams.angles, UNEVEN.astype(np.float32))  # type: ignore[attr-defined]
    (t_static, tf_static), = msgs["/tf_static"]
    (tr,) = tf_static.transforms  # type: ignore[attr-defined]
    assert (tr.header.frame_id, tr.child_frame_id) == ("base_link", "laser")
    assert tr.transform.translation.x == pytest.approx(MOUNT[0])
    assert 2 * math.atan2(tr.transform.rotation.z, tr.transform.rotation.w) == pytest.approx(MOUNT[2])

    assert len(msgs["/sonar"]) == CYCLES
    _, echo = msgs["/sonar"][7]
    _, silence = msgs["/sonar"][8]
    assert echo.header.frame_id == "sonar_7" and echo.range == pytest.approx(0.57)  # type: ignore[attr-defined]
    assert math.isinf(silence.range) and silence.max_range == pytest.approx(5.0)  # type: ignore[attr-defined]

    t, scan = msgs["/scan"][7]
    assert scan.header.frame_id == "laser" and _stamp(scan) == _ns(0.7 - 0.02) == t  # type: ignore[attr-defined]
    r = np.asarray(scan.ranges)  # type: ignore[attr-defined]
    expected = _ranges(7).astype(np.float32)
    assert np.isposinf(r[::10]).all() and np.isnan(r[5])
    np.testing.assert_array_equal(r, expected)
    assert scan.angle_min == pytest.approx(ANGLES[0], abs=1e-6)  # type: ignore[attr-defined]
    n = ANGLES.size
    assert scan.angle_min + (n - 1) * scan.angle_increment == pytest.approx(scan.angle_max, abs=1e-5)  # type: ignore[attr-defined]

    _, odom = msgs["/odom"][3]
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")  # type: ignore[attr-defined]
    assert odom.pose.pose.position.x == pytest.approx(0.3) and odom.twist.twist.angular.z == 0.1  # type: ignore[attr-defined]
    np.testing.assert_allclose(odom.pose.covariance, _cov(0.01))  # type: ignore[attr-defined]
    np.testing.assert_allclose(odom.twist.covariance, _cov(0.02))  # type: ignore[attr-defined]
    _, fused = msgs["/odometry/filtered"][3]
    assert fused.header.frame_id == "map" and fused.pose.pose.position.x == pytest.approx(0.35)  # type: ignore[attr-defined]

    _, tf = msgs["/tf"][2]
    pairs = [(x.header.frame_id, x.child_frame_id) for x in tf.transforms]  # type: ignore[attr-defined]
    assert pairs == [("odom", "base_link"), ("map", "odom")]
    _, cmd = msgs["/cmd_vel"][0]
    assert (cmd.linear.x, cmd.angular.z) == (0.3, 0.1)  # type: ignore[attr-defined]
    _, pol = msgs["/policy/cmd_vel"][0]
    assert (pol.linear.x, pol.angular.z) == (0.4, 0.2)  # type: ignore[attr-defined]

    _, grid_msg = msgs["/map"][-1]
    grid = _grid()
    cells = grid.to_int8()
    info = grid_msg.info  # type: ignore[attr-defined]
    assert grid_msg.header.frame_id == "map" and (info.height, info.width) == cells.shape  # type: ignore[attr-defined]
    assert info.resolution == pytest.approx(grid.resolution)
    assert (info.origin.position.x, info.origin.position.y) == pytest.approx(grid.origin)
    np.testing.assert_array_equal(np.asarray(grid_msg.data).reshape(cells.shape), cells)  # type: ignore[attr-defined]
    assert {0, 100, -1} <= set(np.unique(cells).tolist())

    _, goal = msgs["/goal_pose"][0]
    assert goal.header.frame_id == "map" and goal.pose.position.x == 12.0 and goal.pose.position.y == -3.0  # type: ignore[attr-defined]
    _, wp = msgs["/explorer/waypoint"][0]
    assert wp.pose.position.x == 4.0 and 2 * math.atan2(wp.pose.orientation.z, wp.pose.orientation.w) == pytest.approx(math.atan2(1, 4))  # type: ignore[attr-defined]
    _, path = msgs["/plan"][0]
    assert [p.pose.position.x for p in path.poses] == [0.0, 2.0, 4.0]  # type: ignore[attr-defined]

    _, nodes = msgs["/explorer/nodes"][0]
    by_ns = {m.ns: m for m in nodes.markers}  # type: ignore[attr-defined]
    assert set(by_ns) == {"open", "visited", "deleted", "target"}
    assert [(p.x, p.y) for p in by_ns["open"].points] == [(4.0, 1.0), (6.0, -2.0)]
    assert by_ns["deleted"].points == [] and by_ns["open"].header.frame_id == "map"
    c = by_ns["deleted"].color
    assert (c.r, c.g, c.b, c.a) == pytest.approx(NODE_COLOURS["deleted"])
    _, pois = msgs["/explorer/pois"][0]
    assert len(pois.markers[0].points) == 3  # type: ignore[attr-defined]

    _, sip = msgs["/p3dx/sip"][4]
    assert sip.header.frame_id == "base_link" and sip.x_raw == 1004 and sip.x == pytest.approx(0.4)  # type: ignore[attr-defined]
    assert sip.right_stall and not sip.left_stall and sip.rear_bumpers == 2 and sip.battery_x10 == 1250  # type: ignore[attr-defined]
    assert sip.rotvel_x10 == -1 and math.isnan(sip.gyro_rate)  # type: ignore[attr-defined]
    assert list(sip.sonar_index) == [0, 3] and list(sip.sonar_range_mm) == [1500, 800]  # type: ignore[attr-defined]
    assert msgs["/p3dx/sip"][5][1].gyro_rate == 0.05  # type: ignore[attr-defined]
    _, ct = msgs["/explorer/cycle_time"][3]
    assert (ct.control, ct.total) == (0.0015, 0.004) and len(msgs["/explorer/cycle_time"]) == CYCLES  # type: ignore[attr-defined]
    _, ev = msgs["/safety/events"][0]
    assert ev.rule == "front_stop" and (ev.policy_v, ev.command_v) == (0.4, 0.0)  # type: ignore[attr-defined]
    assert _stamp(ev) == _ns(0.5)
    _, truth = msgs["/ground_truth/odom"][1]
    assert truth.header.frame_id == "map" and truth.pose.pose.position.x == pytest.approx(0.11)  # type: ignore[attr-defined]
    _, col = msgs["/ground_truth/collisions"][0]
    assert (col.point.x, col.point.y) == (1.5, 0.25)  # type: ignore[attr-defined]

    # log time == header.stamp == epoch offset + clock stamp
    assert t_static == _stamp(tr) == _ns(0.0)
    assert all(_stamp(m) == t for topic in ("/odom", "/map", "/p3dx/sip") for t, m in msgs[topic])
    assert [t for t, _ in msgs["/odom"]] == [_ns(0.1 * i) for i in range(CYCLES)]


def test_every_topic_round_trips_through_rosbags(mcap_bag: tuple[Path, BagLogger]) -> None:
    path, bag = mcap_bag
    assert (path / "metadata.yaml").exists() and bag.storage_file.exists()
    _check_messages(_read_all(path))
    assert sum(bag.counts.values()) == sum(len(v) for v in _read_all(path).values())


def test_latched_qos_on_map_and_tf_static_only(mcap_bag: tuple[Path, BagLogger]) -> None:
    from rosbags.rosbag2 import Reader

    for source in (mcap_bag[0], mcap_bag[1].storage_file):  # metadata.yaml, and the bare .mcap (channel metadata)
        with Reader(source) as reader:
            for conn in reader.connections:
                qos = conn.ext.offered_qos_profiles
                if conn.topic in ("/map", "/tf_static"):
                    (q,) = qos
                    assert q.durability == QosDurability.TRANSIENT_LOCAL
                    assert q.reliability == QosReliability.RELIABLE
                    assert (q.history, q.depth) == (QosHistory.KEEP_LAST, 1)
                else:
                    assert qos == [], conn.topic


def test_independent_mcap_reader_sees_the_ros2_profile(mcap_bag: tuple[Path, BagLogger]) -> None:
    from mcap.reader import make_reader

    path, bag = mcap_bag
    with bag.storage_file.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        topics = {ch.topic: ch for ch in summary.channels.values()}
        assert set(topics) == set(TOPICS)
        for ch in topics.values():
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "cdr" and schema.encoding == "ros2msg"
            assert schema.name == TOPICS[ch.topic] and "offered_qos_profiles" in ch.metadata
        assert "TRANSIENT_LOCAL" in topics["/map"].metadata["offered_qos_profiles"].upper()
        assert "MSG: std_msgs/Header" in summary.schemas[topics["/p3dx/sip"].schema_id].data.decode()
        count = sum(1 for _ in reader.iter_messages())
        assert count == sum(bag.counts.values())
    try:
        from mcap_ros2.decoder import DecoderFactory
    except ImportError:
        return  # the raw checks above stand in for an independent CDR decoder
    with bag.storage_file.open("rb") as f:  # pragma: no cover - only where mcap-ros2-support is installed
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic == "/scan":
                assert msg.header.frame_id == "laser"


def test_jazzy_store_writes_the_same_layout(tmp_path: Path) -> None:
    bag = write_all_topics(tmp_path / "jazzy", distro="jazzy")
    assert set(bag.counts) == set(TOPICS)
    _check_messages(_read_all(tmp_path / "jazzy"))


def test_ros1_bag_round_trips_with_latching(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Reader

    path = tmp_path / "run.bag"
    write_all_topics(path, fmt="ros1")
    _check_messages(_read_all(path))
    with Reader(path) as reader:
        latching = {c.topic: c.ext.latching for c in reader.connections}
    assert latching["/map"] == 1 and latching["/tf_static"] == 1 and latching["/scan"] is None


def test_keyboard_interrupt_in_with_block_still_finalises(tmp_path: Path) -> None:
    path = tmp_path / "ctrl_c"
    with pytest.raises(KeyboardInterrupt), BagLogger(path, epoch_offset_ns=EPOCH) as bag:
        bag.static_tf(0.0, MOUNT)
        bag.cmd_vel(0.1, (0.1, 0.0))
        raise KeyboardInterrupt
    assert (path / "metadata.yaml").exists()
    assert recover_bag(path) == path  # already readable: returned as it is
    assert sum(len(v) for v in _read_all(path).values()) == 2
    with pytest.raises(BagError):
        bag.cmd_vel(0.2, (0.0, 0.0))  # closed


def test_refuses_existing_path_and_bad_options(tmp_path: Path) -> None:
    from p3dx_driver.errors import ConfigError

    (tmp_path / "x").mkdir()
    with pytest.raises(BagError, match="already exists"):
        BagLogger(tmp_path / "x").open()
    with pytest.raises(ConfigError):
        BagLogger(tmp_path / "y", fmt="db3")  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        BagLogger(tmp_path / "y", distro="foxy")
    with pytest.raises(ConfigError, match=r"must end in \.bag"):  # the readers would take it for rosbag2
        BagLogger(tmp_path / "y", fmt="ros1")
    bag = BagLogger(tmp_path / "z", epoch_offset_ns=0).open()
    with pytest.raises(ConfigError, match="36"):
        bag.odometry(0.0, (0, 0, 0), pose_covariance=(0.0,) * 9)
    bag.close()


def test_default_epoch_maps_first_stamp_to_wall_time(tmp_path: Path) -> None:
    bag = BagLogger(tmp_path / "e").open()
    before = time.time_ns()
    bag.cmd_vel(5.0, (0.0, 0.0))
    bag.close()
    assert bag.epoch_offset_ns is not None
    assert abs(bag.to_ns(5.0) - before) < 5e8 and bag.to_ns(6.0) - bag.to_ns(5.0) == 1_000_000_000


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_periodic_flush_puts_every_message_on_disk(tmp_path: Path, fmt: str) -> None:
    """Pins the private rosbags hooks: after a flush, a copy of the unclosed file recovers every message."""
    wall = FakeWall()
    path = tmp_path / ("live.bag" if fmt == "ros1" else "live")
    bag = BagLogger(path, fmt=fmt, epoch_offset_ns=EPOCH, wall_clock=wall).open()  # type: ignore[arg-type]
    assert bag._flush_ok
    bag.static_tf(0.0, MOUNT)
    for i in range(11):
        wall.t = 0.1 * i
        bag.scan(Scan(0.1 * i, ANGLES, _ranges(i), 0.02, 30.0))
    assert bag.flushes == 1  # at wall 1.0 s, right after the 11th scan
    wall.t = 1.05
    bag.cmd_vel(1.05, (0.1, 0.0))  # not flushed yet
    snapshot = tmp_path / ("snap.bag" if fmt == "ros1" else "snap")
    if fmt == "ros1":
        shutil.copy(bag.storage_file, snapshot)
    else:
        snapshot.mkdir()
        shutil.copy(bag.storage_file, snapshot / "snap.mcap")
    bag.close()
    assert bag.fsyncs >= 1 and bag._syncer is None  # the fsync thread ran and was joined before the file closed
    recovered = recover_bag(snapshot)
    assert recovered != snapshot
    msgs = _read_all(recovered)
    assert len(msgs["/scan"]) == 11 and len(msgs["/tf_static"]) == 1 and "/cmd_vel" not in msgs
    np.testing.assert_array_equal(np.asarray(msgs["/scan"][-1][1].ranges), _ranges(10).astype(np.float32))  # type: ignore[attr-defined]
    if fmt == "mcap":
        from rosbags.rosbag2 import Reader

        with Reader(recovered) as reader:  # QoS survives recovery
            (q,) = next(c for c in reader.connections if c.topic == "/tf_static").ext.offered_qos_profiles
            assert q.durability == QosDurability.TRANSIENT_LOCAL


CHILD = textwrap.dedent("""
    import math, sys, time
    import numpy as np
    from explorer.bag import BagLogger
    from p3dx_driver.lasers.scan import Scan
    bag = BagLogger(sys.argv[1], fmt=sys.argv[2], epoch_offset_ns=0).open()
    bag.static_tf(0.0, (0.16, 0.0, 0.0))
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    t0 = time.monotonic()
    i = 0
    while True:
        t = time.monotonic() - t0
        bag.scan(Scan(t, angles, np.full(720, 2.0) + 0.001 * i, 0.02, 30.0))
        bag.odometry(t, (t, 0.0, 0.0))
        bag.tf(t, (t, 0.0, 0.0), (0.0, 0.0, 0.0))
        print(f"{i} {t:.6f}", flush=True)
        i += 1
        time.sleep(max(0.0, 0.1 * i - (time.monotonic() - t0)))
""")


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_sigkill_mid_run_loses_at_most_about_a_second(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / ("killed.bag" if fmt == "ros1" else "killed")
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path), fmt], stdout=subprocess.PIPE, text=True,
                            cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)})
    written: list[float] = []
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 15.0
        while len(written) < 30 and time.monotonic() < deadline:  # ~3 s of 10 Hz cycles
            line = proc.stdout.readline()
            if not line:
                break
            written.append(float(line.split()[1]))
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert len(written) >= 30, "the writer did not run"
    last_written = written[-1]
    with pytest.raises(Exception):  # unfinalised as it lies
        _read_all(path)
    recovered = recover_bag(path)
    msgs = _read_all(recovered)
    scan_times = [t / 1e9 for t, _ in msgs["/scan"]]
    assert len(msgs["/tf_static"]) == 1
    assert scan_times == sorted(scan_times) and len(scan_times) >= 15
    assert last_written - scan_times[-1] <= 1.25, (last_written, scan_times[-1])
    # the CLI gives the same answer
    assert recover_main([str(path), "-o", str(tmp_path / ("cli.bag" if fmt == "ros1" else "cli")), "--list"]) == 0


def test_recover_refuses_what_is_not_a_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk.mcap").write_bytes(b"\x89MCAP0\r\nnot really")
    with pytest.raises(BagError):
        recover_bag(junk)
    assert not (tmp_path / "junk_recovered").exists()
    assert recover_main([str(junk)]) == 1
    assert "p3dx-bag-recover" in capsys.readouterr().err
    with pytest.raises(BagError):
        recover_bag(tmp_path / "missing")


def test_a_bag_cut_at_any_byte_recovers_or_says_why(mcap_bag: tuple[Path, BagLogger], tmp_path: Path) -> None:
    """A full disk cuts the file wherever the write stopped. Cut inside a record's length field, the MCAP
    reader fails in ``struct.unpack`` (not a ValueError): recovery must keep what came before, or say in
    a BagError that nothing could be kept, never raise anything else."""
    path, _ = mcap_bag
    (mcap,) = path.glob("*.mcap")
    data = mcap.read_bytes()
    kept = 0
    for k, cut in enumerate(np.linspace(200, len(data) - 1, 40).astype(int)):
        cut_file = tmp_path / f"cut{k}.mcap"
        cut_file.write_bytes(data[:cut])
        try:
            out = recover_bag(cut_file)
        except BagError:
            continue
        with AnyReader([out]) as reader:
            kept += reader.message_count > 0
    assert kept >= 20  # most cuts leave whole chunks before them
