"""Hokuyo SCIP 2.0 client against the emulated scanner: lockstep (fake clock) throughout, one real-pty run.

Also the emulated device's own replies (GD, MD count/interval, errors, tags) checked with the protocol
module's decoder, so the device cannot drift from the spec's framing and checksums.
"""

from __future__ import annotations

import numpy as np
import pytest

from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig
from p3dx_driver.emulator.hokuyo_device import HokuyoConfig, HokuyoDevice
from p3dx_driver.emulator.rplidar_device import RplidarConfig, RplidarDevice, circular_room
from p3dx_driver.errors import ConfigError, LaserError
from p3dx_driver.lasers.client_base import ScannerStalled
from p3dx_driver.lasers.hokuyo import protocol as scip
from p3dx_driver.lasers.hokuyo.client import HokuyoClient
from p3dx_driver.lasers.open_laser import open_laser, parse_laser_spec
from p3dx_driver.lasers.rplidar import protocol as rp
from p3dx_driver.protocol import commands as cmd
from p3dx_driver.transport.faults import FaultInjector
from p3dx_driver.transport.lockstep import LockstepLink

PARAMS = {"URG-04LX": scip.URG_04LX, "UTM-30LX": scip.UTM_30LX}


def oval_room(t: float, angles: np.ndarray) -> np.ndarray:
    """Asymmetric in angle, so a flipped or shifted step convention shows up as range error."""
    return 2.0 + 0.5 * np.sin(angles) + 0.25 * np.cos(2 * angles)


def lockstep(device, baud: int = 115200) -> LockstepLink:
    return LockstepLink(device, FakeClock(), to_robot=FaultInjector(), to_host=FaultInjector(seed=1), baud=baud)


def make(model: str = "URG-04LX", *, source=oval_room, client_model: str | None = None,
         **config) -> tuple[HokuyoDevice, LockstepLink, HokuyoClient]:
    device = HokuyoDevice(source, HokuyoConfig(model=model, **config))
    link = lockstep(device)
    return device, link, HokuyoClient(link, model=client_model)


def assert_one_line(exc: pytest.ExceptionInfo, *needles: str) -> None:
    text = str(exc.value)
    assert "\n" not in text, text
    for needle in needles:
        assert needle in text, text


# ---------------------------------------------------------------------------------------------- identify
@pytest.mark.parametrize("model", ["URG-04LX", "UTM-30LX"])
def test_connect_reads_version_and_parameters(model: str) -> None:
    device, link, laser = make(model, client_model=model)
    laser.connect()
    assert laser.params == PARAMS[model]
    assert laser.version["PROT"] == "SCIP 2.0" and laser.version["VEND"].startswith("Hokuyo")
    assert link.clock.now() < 1.0


def test_connect_stops_a_stream_left_running() -> None:
    device, link, laser = make()
    device.receive(b"MD0044072501000\n", 0.0)
    link.clock.advance_to(0.55)
    laser.connect()
    assert not device.streaming and laser.params == scip.URG_04LX


# ---------------------------------------------------------------------------------------------- streaming
@pytest.mark.parametrize("model", ["URG-04LX", "UTM-30LX"])
def test_stream_of_scans_matches_truth_within_noise(model: str) -> None:
    noise = 0.01
    device, link, laser = make(model, noise_std_m=noise, seed=5)
    laser.connect()
    laser.start()
    assert device.laser_on and device.streaming
    p = PARAMS[model]
    scans = [laser.read_scan() for _ in range(8)]
    steps = np.arange(p.amin, p.amax + 1)
    for scan in scans:
        assert np.allclose(scan.angles, (steps - p.afrt) * 2 * np.pi / p.ares)
        err = scan.ranges - oval_room(scan.stamp, scan.angles)
        assert np.max(np.abs(err)) < 5 * noise + 0.001  # + mm quantisation
        assert abs(np.std(err) - noise) < 0.2 * noise
        assert scan.range_min == p.dmin_mm / 1000 and scan.range_max == p.dmax_mm / 1000
        assert scan.scan_time == pytest.approx(p.scan_time)
    # the stamp is the first beam's time: turn k starts at k * period, step AMIN comes AMIN/ARES later
    stamps = np.array([s.stamp for s in scans])
    first_beam = np.round(stamps / p.scan_time) * p.scan_time + p.amin / p.ares * p.scan_time
    assert np.allclose(stamps, first_beam, atol=1e-9)
    assert np.allclose(np.diff(stamps), p.scan_time)


def test_no_return_and_too_near_readings_are_inf() -> None:
    def room(t: float, angles: np.ndarray) -> np.ndarray:
        r = np.full(angles.shape, 2.0)
        r[np.abs(angles) < 0.3] = np.inf  # an open door
        r[(angles > 1.0) & (angles < 1.2)] = 8.0  # beyond the URG-04LX's 5.6 m
        r[(angles < -1.0) & (angles > -1.2)] = 0.01  # nearer than DMIN (20 mm)
        return r

    device, link, laser = make(source=room, dropout_prob=0.2, seed=2)
    laser.connect()
    laser.start()
    scans = [laser.read_scan() for _ in range(5)]
    ranges = np.concatenate([s.ranges for s in scans])
    angles = np.concatenate([s.angles for s in scans])
    assert not np.any(ranges < 0.02)
    for mask in (np.abs(angles) < 0.29, (angles > 1.01) & (angles < 1.19), (angles < -1.01) & (angles > -1.19)):
        assert np.all(np.isinf(ranges[mask]))
    walls = ranges[(np.abs(angles) > 0.31) & (np.abs(np.abs(angles) - 1.1) > 0.11)]
    assert 0.15 < np.isinf(walls).mean() < 0.25
    assert np.all(walls[np.isfinite(walls)] == 2.0)


def test_corrupted_lines_cost_scans_not_the_stream() -> None:
    device = HokuyoDevice(oval_room, HokuyoConfig())
    link = LockstepLink(device, FakeClock(), to_host=FaultInjector(flip_prob=2e-5, seed=7), baud=115200)
    laser = HokuyoClient(link)
    laser.connect()
    laser.start()
    scans = [laser.read_scan() for _ in range(40)]
    assert laser.scans_rejected > 0  # checksums caught the flips
    for scan in scans:  # and nothing damaged got through
        assert np.allclose(scan.ranges, oval_room(0, scan.angles), atol=0.001)


def test_stop_turns_the_laser_off() -> None:
    device, link, laser = make()
    laser.connect()
    laser.start()
    laser.read_scan()
    laser.stop()
    assert not device.laser_on and not device.streaming
    assert link.read(0.5) == b""
    with pytest.raises(LaserError, match="not streaming"):
        laser.read_scan()
    laser.start()
    assert laser.read_scan().angles.size == 682
    laser.close()
    laser.close()
    assert not device.laser_on


def test_partial_field_of_view_with_clustering() -> None:
    device = HokuyoDevice(oval_room, HokuyoConfig(model="UTM-30LX"))
    laser = HokuyoClient(lockstep(device), start_step=180, end_step=900, cluster=3)
    laser.connect()
    assert laser.scan_request().encode() == b"MD0180090003000\n"
    laser.start()
    scan = laser.read_scan()
    assert scan.angles.size == 241
    assert scan.angles[0] == pytest.approx(np.radians(-90)) and scan.angles[-1] == pytest.approx(np.radians(90))
    assert np.allclose(scan.ranges, oval_room(0, scan.angles), atol=0.001)


# ---------------------------------------------------------------------------------------------- faults
def test_scanner_that_stops_streaming_is_detected_within_half_a_second_and_recovered() -> None:
    device, link, laser = make()
    laser.connect()
    laser.start()
    laser.read_scan()
    t_fault = link.clock.now()
    device.stop_streaming()
    with pytest.raises(ScannerStalled) as exc:
        laser.read_scan(timeout=2.0)
    assert_one_line(exc, "stopped streaming")
    assert link.clock.now() - t_fault <= 0.5
    t0 = link.clock.now()
    with pytest.raises(ScannerStalled, match="not streaming again"):
        laser.read_scan()
    assert link.clock.now() - t0 <= 0.5
    device.resume_streaming()
    scan = laser.read_scan()
    assert scan.angles.size == 682 and laser.recoveries == 1 and laser.stalls == 1


@pytest.mark.parametrize("power_cycle", [False, True], ids=["cable", "cable+power"])
def test_reconnect_after_the_device_goes_away(power_cycle: bool) -> None:
    device, link, laser = make("UTM-30LX")
    laser.connect()
    laser.start()
    laser.read_scan()
    link.to_robot.cut = link.to_host.cut = True
    t_cut = link.clock.now()
    with pytest.raises(ScannerStalled):
        for _ in range(100):
            laser.read_scan()
    assert link.clock.now() - t_cut <= 0.5
    for _ in range(3):
        t0 = link.clock.now()
        with pytest.raises(ScannerStalled):
            laser.read_scan()
        assert link.clock.now() - t0 <= 0.5
    if power_cycle:
        device.power_cycle()
    link.to_robot.cut = link.to_host.cut = False
    scans = [laser.read_scan() for _ in range(3)]
    assert laser.recoveries == 1 and device.streaming
    assert all(s.angles.size == 1081 and s.stamp > t_cut + 0.5 for s in scans)


# ---------------------------------------------------------------------------------------------- wrong devices
def test_rplidar_is_not_a_hokuyo() -> None:
    link = lockstep(RplidarDevice(circular_room(), RplidarConfig(model="A2")))
    with pytest.raises(LaserError) as exc:
        HokuyoClient(link).connect()
    assert_one_line(exc, "no answer", "Hokuyo VV")
    assert link.clock.now() <= 3.0
    # one left streaming answers, but not in SCIP
    device = RplidarDevice(circular_room(), RplidarConfig(model="A2"))
    device.receive(rp.Request(rp.Command.SCAN).encode(), 0.0)
    link = lockstep(device)
    with pytest.raises(LaserError) as exc:
        HokuyoClient(link).connect()
    assert_one_line(exc, "answers, but not as a SCIP 2.0 scanner")
    assert link.clock.now() <= 3.0


def test_arcos_robot_is_not_a_hokuyo() -> None:
    link = lockstep(ArcosEmulator(EmulatorConfig()), baud=9600)
    with pytest.raises(LaserError) as exc:
        HokuyoClient(link).connect()
    assert_one_line(exc, "no answer")
    robot = ArcosEmulator(EmulatorConfig())
    for packet in (cmd.sync(0), cmd.sync(1), cmd.sync(2), cmd.open_connection()):
        robot.receive(packet, robot.now)
    link = lockstep(robot, baud=9600)
    with pytest.raises(LaserError) as exc:
        HokuyoClient(link).connect()
    assert_one_line(exc, "answers, but not as a SCIP 2.0 scanner")
    assert link.clock.now() <= 3.0


def test_named_model_must_match() -> None:
    device, link, laser = make("URG-04LX", client_model="UTM-30LX")
    with pytest.raises(LaserError) as exc:
        laser.connect()
    assert_one_line(exc, "is a Hokuyo URG-04LX", "not the UTM-30LX")


def test_open_laser_hokuyo_specs() -> None:
    assert parse_laser_spec("hokuyo:/dev/ttyACM0") == ("hokuyo", None, False, "/dev/ttyACM0", 115200)
    assert parse_laser_spec("hokuyo-utm-30lx:/dev/ttyACM0")[1] == "UTM-30LX"
    with pytest.raises(ConfigError, match="unknown Hokuyo model"):
        parse_laser_spec("hokuyo-utm-31lx:/dev/ttyACM0")
    clock = FakeClock(2.0)
    laser = open_laser("hokuyo-utm-30lx:lockstep://", clock=clock)
    assert isinstance(laser, HokuyoClient) and laser.params == scip.UTM_30LX
    with laser:
        laser.start()
        assert np.allclose(laser.read_scan().ranges, 3.0)
    assert clock.now() > 2.0


# ---------------------------------------------------------------------------------------------- the device
def exchange(device: HokuyoDevice, data: bytes, until: float) -> list[scip.Reply]:
    device.receive(data, device.now)
    device.advance(until)
    decoder = scip.ReplyDecoder()
    replies = decoder.feed(device.take_output())
    assert decoder.rejected == 0  # every line's checksum right
    return replies


def test_device_single_scan_needs_the_laser_on() -> None:
    device = HokuyoDevice(circular_room(1.234))
    (off,) = exchange(device, b"GD0384038601\n", 0.2)
    assert off.status == "10"
    bm, gd = exchange(device, b"BM\nGD0384038601;t1\n", 0.4)
    assert (bm.status, gd.echo, gd.status) == ("00", b"GD0384038601;t1", "00")
    data = scip.parse_scan(gd)
    assert list(data.values) == [1234, 1234, 1234]
    # a GD waits for the next whole turn: issued at 0.2 s, turn 2 begins then, answered once it reached step 725
    assert data.timestamp_ms == int((0.2 + 726 / 1024 * 0.1) * 1000)
    assert exchange(device, b"BM\n", 0.5)[0].status == "02"  # already on


def test_device_md_count_interval_and_tag() -> None:
    device = HokuyoDevice(circular_room())
    replies = exchange(device, b"MD0044072501103;abc\n", 1.0)
    assert replies[0].echo == b"MD0044072501103;abc" and replies[0].status == "00"
    scans = replies[1:]
    assert [r.echo for r in scans] == [b"MD0044072501102;abc", b"MD0044072501101;abc", b"MD0044072501100;abc"]
    stamps = [scip.parse_scan(r).timestamp_ms for r in scans]
    assert np.allclose(np.diff(stamps), 200, atol=1)  # interval 1: every other turn
    assert not device.streaming and device.laser_on


@pytest.mark.parametrize(("command", "status"), [
    (b"MD0044080001000\n", "04"), (b"MD0300020001000\n", "05"), (b"MD0010072501000\n", "01"),
    (b"MDxx44072501000\n", "01"), (b"MD00440725\n", "0C"), (b"ZZ\n", "0E"), (b"SCIP2.0\n", "0E"),
])
def test_device_errors(command: bytes, status: str) -> None:
    (reply,) = exchange(HokuyoDevice(circular_room()), command, 0.5)
    assert reply.echo == command.rstrip(b"\n") and reply.status == status


def test_device_status_info_and_reset() -> None:
    device = HokuyoDevice(circular_room(), HokuyoConfig(model="UTM-30LX", scan_rate_hz=20.0), now=10.0)
    (pp,) = exchange(device, b"PP\n", 10.0)
    assert scip.SensorParams.from_pp(scip.parse_info(pp)).scan_rpm == 1200
    replies = exchange(device, b"BM\nII\n", 10.0)
    info = scip.parse_info(replies[1])
    assert info["LASR"] == "ON" and info["MODL"] == "UTM-30LX-EW"
    (rs,) = exchange(device, b"RS\n", 11.0)
    assert rs.status == "00" and not device.laser_on
    with pytest.raises(ConfigError):
        HokuyoConfig(model="UST-10LX")


def test_device_ms_two_character_values_cap_at_4095() -> None:
    device = HokuyoDevice(circular_room(5.0), HokuyoConfig(model="UTM-30LX"))
    replies = exchange(device, b"MS0540054001001\n", 0.1)
    assert scip.parse_scan(replies[1]).values.tolist() == [1]  # 5 m does not fit 2 characters: "no object"


# ---------------------------------------------------------------------------------------------- real pty
def test_real_pty_session() -> None:
    from p3dx_driver.emulator.server import PtyServer
    from p3dx_driver.transport.serial_link import SerialLink

    device = HokuyoDevice(oval_room, HokuyoConfig(model="UTM-30LX"))
    server = PtyServer(device)
    server.start()
    try:
        laser = HokuyoClient(SerialLink(server.port, baud=115200), model="UTM-30LX")
        laser.connect()
        laser.start()
        scans = [laser.read_scan(timeout=1.0) for _ in range(4)]
        for scan in scans:
            assert scan.angles.size == 1081
            assert np.allclose(scan.ranges, oval_room(0, scan.angles), atol=0.001)
        assert 0.01 < scans[3].stamp - scans[2].stamp < 0.05
        laser.close()
        with server.lock:
            assert not device.laser_on
    finally:
        server.stop()
