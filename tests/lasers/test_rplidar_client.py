"""RPLIDAR client against the emulated RPLIDAR: lockstep (fake clock) throughout, one real-pty run.

Truth is a synthetic room around the laser; the world/ray-caster integration lives elsewhere.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig
from p3dx_driver.emulator.hokuyo_device import HokuyoDevice
from p3dx_driver.emulator.rplidar_device import RplidarConfig, RplidarDevice, circular_room
from p3dx_driver.errors import ConfigError, LaserError
from p3dx_driver.lasers.client_base import ScannerStalled
from p3dx_driver.lasers.open_laser import open_laser, parse_laser_spec
from p3dx_driver.lasers.rplidar import protocol as rp
from p3dx_driver.lasers.rplidar.client import RplidarClient
from p3dx_driver.protocol import commands as cmd
from p3dx_driver.transport.faults import FaultInjector
from p3dx_driver.transport.lockstep import LockstepLink


def oval_room(t: float, angles: np.ndarray) -> np.ndarray:
    """Asymmetric in angle (sin term), so a flipped or shifted angle convention shows up as range error."""
    return 2.0 + 0.5 * np.sin(angles) + 0.25 * np.cos(2 * angles)




def lockstep(device, baud: int = 115200) -> LockstepLink:
    return LockstepLink(device, FakeClock(), to_robot=FaultInjector(), to_host=FaultInjector(seed=1), baud=baud)


def make(model: str = "A2", *, source=oval_room, express: bool = False, client_model: str | None = None,
         **config) -> tuple[RplidarDevice, LockstepLink, RplidarClient]:
    device = RplidarDevice(source, RplidarConfig(model=model, **config))
    link = lockstep(device, device.baud)
    return device, link, RplidarClient(link, model=client_model, express=express)


def assert_one_line(exc: pytest.ExceptionInfo, *needles: str) -> None:
    text = str(exc.value)
    assert "\n" not in text, text
    for needle in needles:
        assert needle in text, text


# ---------------------------------------------------------------------------------------------- identify
def test_connect_identifies_model_health_and_sample_rate() -> None:
    device, link, laser = make("A2", client_model="A2")
    laser.connect()
    assert laser.info is not None and laser.info.model_name == "A2M8"
    assert laser.health == rp.DeviceHealth(rp.HealthStatus.OK)
    assert laser.sample_rate == rp.SampleRate(500, 250)
    assert laser.limits == rp.MODELS["A2"]
    assert link.clock.now() < 1.0


def test_connect_stops_a_scanner_left_streaming_by_a_dead_client() -> None:
    device, link, laser = make("A1")
    device.receive(rp.Request(rp.Command.SCAN).encode(), 0.0)
    link.clock.advance_to(0.5)  # half a second of nodes waiting in the buffer
    laser.connect()
    assert laser.info.model_name == "A1M8"
    laser.start()
    assert len(laser.read_scan().ranges) == 200


# ---------------------------------------------------------------------------------------------- streaming
@pytest.mark.parametrize("express", [False, True], ids=["standard", "express"])
def test_stream_of_scans_matches_truth_within_noise(express: bool) -> None:
    noise = 0.01
    device, link, laser = make("A2", express=express, noise_std_m=noise, seed=4)
    laser.connect()
    laser.start()
    assert device.scanning and device.motor_running and device.motor_pwm == rp.DEFAULT_MOTOR_PWM
    scans = [laser.read_scan() for _ in range(10)]
    per_rev = 400 if express else 200
    sizes = [s.angles.size for s in scans]
    assert sizes.count(per_rev) >= 8 and min(sizes) >= per_rev - 1, sizes
    for scan in scans:
        assert np.all(np.diff(scan.angles) > 0) and scan.angles[0] >= -math.pi and scan.angles[-1] < math.pi
        assert np.all(np.isfinite(scan.ranges))
        err = scan.ranges - oval_room(scan.stamp, scan.angles)
        assert np.max(np.abs(err)) < 5 * noise + 0.002  # + wire quantisation (0.25 mm / 1 mm, 1/64 deg)
        assert abs(np.std(err) - noise) < 0.3 * noise
        assert scan.range_min == rp.MODELS["A2"].range_min and scan.range_max == rp.MODELS["A2"].range_max
    # A stamp is the first sample's time: revolutions begin when SCAN arrived, then every 0.1 s. It is late
    # by at most one USB burst (10 ms) plus, in express mode, one capsule (32 samples = 8 ms).
    stamps = np.array([s.stamp for s in scans])
    true = device.stream_start + np.round((stamps - device.stream_start) / 0.1) * 0.1
    late = stamps - true
    assert np.all(late >= -1e-9) and np.all(late <= (0.019 if express else 0.011)), late
    assert all(abs(s.scan_time - 0.1) < 0.02 for s in scans[1:])
    assert laser.scans_received == 10 and laser.stalls == 0


def test_a3_streams_360_standard_samples_at_10_hz_but_an_a1_line_cannot() -> None:
    device, link, laser = make("A3", samples_per_rev=360)
    assert device.baud == 256000
    laser.connect()
    laser.start()
    assert laser.read_scan().angles.size == 360
    with pytest.raises(ConfigError, match="more than 115200 baud carries"):
        RplidarConfig(model="A1", samples_per_rev=360)


def test_no_return_readings_are_inf_never_zero() -> None:
    def room_with_doorway(t: float, angles: np.ndarray) -> np.ndarray:
        r = np.full(angles.shape, 2.0)
        r[np.abs(angles) < 0.3] = np.inf  # an open door straight ahead
        r[(angles > 1.0) & (angles < 1.2)] = 20.0  # beyond the A2's 12 m
        return r

    device, link, laser = make("A2", source=room_with_doorway, dropout_prob=0.2, seed=2)
    laser.connect()
    laser.start()
    scans = [laser.read_scan() for _ in range(5)]
    ranges = np.concatenate([s.ranges for s in scans])
    angles = np.concatenate([s.angles for s in scans])
    assert not np.any(ranges == 0)
    assert np.all(np.isinf(ranges[np.abs(angles) < 0.29]))
    assert np.all(np.isinf(ranges[(angles > 1.01) & (angles < 1.19)]))
    walls = (np.abs(angles) > 0.31) & ~((angles > 0.99) & (angles < 1.21))
    dropped = np.isinf(ranges[walls]).mean()
    assert 0.15 < dropped < 0.25
    assert np.allclose(ranges[walls][np.isfinite(ranges[walls])], 2.0, atol=0.001)
    assert np.array_equal(np.concatenate([s.valid for s in scans]), np.isfinite(ranges))


@pytest.mark.parametrize("express", [False, True], ids=["standard", "express"])
def test_line_noise_costs_samples_not_the_stream(express: bool) -> None:
    device = RplidarDevice(oval_room, RplidarConfig(model="A2"))
    link = LockstepLink(device, FakeClock(), to_host=FaultInjector(flip_prob=2e-4, seed=3), baud=115200)
    laser = RplidarClient(link, express=express)
    laser.connect()
    laser.start()
    scans = [laser.read_scan() for _ in range(30)]
    per_rev = 400 if express else 200
    sizes = np.array([s.angles.size for s in scans])
    assert np.median(sizes) == per_rev and sizes.min() >= per_rev // 2
    assert laser._decoder.discarded > 0  # the faults did hit
    # standard nodes carry no checksum, so a flipped distance bit slips through now and then; a lost
    # capsule costs its samples but must not skew its neighbours' angles
    ok = np.concatenate([np.abs(s.ranges - oval_room(0, s.angles)) < 0.002 for s in scans])
    assert ok.mean() > 0.99


def test_stop_ends_the_scan_and_the_motor() -> None:
    device, link, laser = make("A2")
    laser.connect()
    laser.start()
    laser.read_scan()
    laser.stop()
    assert not device.scanning and device.motor_pwm == 0 and not device.motor_running
    link.clock.advance_to(link.clock.now() + 1.0)
    link.read(0.0)
    assert link.read(0.5) == b""  # silent once stopped
    with pytest.raises(LaserError, match="not streaming"):
        laser.read_scan()
    laser.start()  # and it starts again
    assert laser.read_scan().angles.size == 200
    laser.close()
    laser.close()  # idempotent
    assert not device.scanning
    with pytest.raises(LaserError, match="closed"):
        laser.read_scan()


@pytest.mark.parametrize(("model", "motor"), [("A1", None), ("S1", "rpm")])
def test_motor_commands_per_model(model: str, motor: str | None) -> None:
    device, link, laser = make(model)
    with laser:
        laser.connect()
        laser.start()
        laser.read_scan()
        assert device.motor_running
        if motor == "rpm":
            assert device.motor_rpm == 600
        else:
            assert device.motor_pwm is None and device.motor_rpm is None  # A1: DTR only
    assert not device.motor_running and not device.scanning


def test_health_error_is_cured_by_reset_or_reported() -> None:
    device, link, laser = make("A2")
    device.set_health(rp.HealthStatus.ERROR, 0x8001)
    laser.connect()  # RESET clears a protection stop
    assert laser.health.status == rp.HealthStatus.OK
    broken, link2, laser2 = make("A2", health_status=rp.HealthStatus.ERROR, health_error=0x8002)
    with pytest.raises(LaserError) as exc:
        laser2.connect()
    assert_one_line(exc, "health ERROR", "0x8002", "after RESET")


# ---------------------------------------------------------------------------------------------- faults
def read_until_stalled(laser: RplidarClient, clock: FakeClock) -> float:
    """Read scans until ScannerStalled; return the fake time it was raised."""
    for _ in range(100):
        try:
            laser.read_scan()
        except ScannerStalled:
            return clock.now()
    raise AssertionError("never stalled")


def test_scanner_that_stops_streaming_is_detected_within_half_a_second_and_recovered() -> None:
    device, link, laser = make("A2")
    laser.connect()
    laser.start()
    laser.read_scan()
    t_fault = link.clock.now()
    device.stop_streaming()
    with pytest.raises(ScannerStalled) as exc:
        laser.read_scan(timeout=2.0)
    assert_one_line(exc, "stopped streaming")
    assert link.clock.now() - t_fault <= 0.5
    assert laser.lost and laser.stalls == 1
    t0 = link.clock.now()
    with pytest.raises(ScannerStalled, match="not streaming again"):
        laser.read_scan()  # still hung: the restart fails, promptly
    assert link.clock.now() - t0 <= 0.5
    device.resume_streaming()
    scan = laser.read_scan()
    assert scan.angles.size == 200 and not laser.lost and laser.recoveries == 1
    assert np.allclose(scan.ranges, oval_room(0, scan.angles), atol=0.002)


@pytest.mark.parametrize("power_cycle", [False, True], ids=["cable", "cable+power"])
def test_reconnect_after_the_device_goes_away(power_cycle: bool) -> None:
    device, link, laser = make("A2", express=True)
    laser.connect()
    laser.start()
    laser.read_scan()
    link.to_robot.cut = link.to_host.cut = True
    t_cut = link.clock.now()
    assert read_until_stalled(laser, link.clock) - t_cut <= 0.5
    for _ in range(3):  # each attempt while it is away fails quickly
        t0 = link.clock.now()
        with pytest.raises(ScannerStalled):
            laser.read_scan()
        assert link.clock.now() - t0 <= 0.5
    if power_cycle:
        device.power_cycle()
    link.to_robot.cut = link.to_host.cut = False
    scans = [laser.read_scan() for _ in range(3)]
    assert laser.recoveries == 1 and device.mode == "express"
    assert all(s.angles.size >= 400 - 1 for s in scans)
    assert scans[0].stamp > t_cut + 0.5


def test_capsule_with_checksum_a5_survives_the_stream_decoder() -> None:
    rng = np.random.default_rng(0)
    def capsule(check: int | None) -> rp.Capsule:
        while True:
            cap = rp.Capsule(int(rng.integers(0, 23040)), False, rng.integers(0, 4000, 32) << 2,
                             np.zeros(32, dtype=np.int64))
            wire = cap.encode()
            if check is None or (wire[0] & 0xF) | ((wire[1] & 0xF) << 4) == check:
                return cap
    bad = capsule(0xA5)
    assert bad.encode()[:2] == rp.DESCRIPTOR_SYNC
    stream = rp.DESCRIPTORS[rp.Command.EXPRESS_SCAN].encode() + capsule(0x11).encode() + bad.encode() + capsule(0x22).encode()
    decoder = rp.ResponseDecoder()
    capsules = [a for a in decoder.feed(stream) if isinstance(a, rp.Capsule)]
    assert len(capsules) == 3 and decoder.discarded == 0


def test_link_errors_become_stalls_and_reopen_recovers() -> None:
    device, link, laser = make("A2")
    laser.connect()
    laser.start()
    laser.read_scan()
    link.close()  # the port vanished under us
    with pytest.raises(ScannerStalled, match="is gone"):
        laser.read_scan()
    assert laser.read_scan().angles.size == 200  # recover() reopens the link
    assert laser.recoveries == 1


def test_capsule_with_a_bad_checksum_does_not_escape_the_stream_decoder() -> None:
    cap = rp.Capsule(1000, False, np.full(32, 4000), np.zeros(32, dtype=np.int64)).encode()
    bad = cap[:10] + bytes((cap[10] ^ 0x04,)) + cap[11:]
    decoder = rp.ResponseDecoder()
    answers = decoder.feed(rp.DESCRIPTORS[rp.Command.EXPRESS_SCAN].encode() + bad + cap + cap)
    assert sum(isinstance(a, rp.Capsule) for a in answers) == 2


# ---------------------------------------------------------------------------------------------- wrong devices
def test_hokuyo_is_not_an_rplidar() -> None:
    link = lockstep(HokuyoDevice(circular_room()))
    with pytest.raises(LaserError) as exc:
        RplidarClient(link).connect()
    assert_one_line(exc, "no answer", "RPLIDAR GET_INFO")
    assert link.clock.now() <= 3.0


def test_arcos_robot_is_not_an_rplidar() -> None:
    # at power-up it is silent to anything but SYNC packets
    link = lockstep(ArcosEmulator(EmulatorConfig()), baud=9600)
    with pytest.raises(LaserError) as exc:
        RplidarClient(link).connect()
    assert_one_line(exc, "no answer")
    assert link.clock.now() <= 3.0
    # left open by a robot client, it streams SIPs: an answer, but not an RPLIDAR's
    robot = ArcosEmulator(EmulatorConfig())
    for packet in (cmd.sync(0), cmd.sync(1), cmd.sync(2), cmd.open_connection()):
        robot.receive(packet, robot.now)
    link = lockstep(robot, baud=9600)
    with pytest.raises(LaserError) as exc:
        RplidarClient(link).connect()
    assert_one_line(exc, "answers, but not as an RPLIDAR")
    assert link.clock.now() <= 3.0


class JunkDevice:
    """A port that streams random bytes (wrong baud rate, a GPS, line noise)."""

    baud = 115200

    def __init__(self) -> None:
        self._t, self._rng, self._out = 0.0, np.random.default_rng(0), b""

    @property
    def now(self) -> float:
        return self._t

    def receive(self, data: bytes, now: float) -> None:
        self.advance(now)

    def advance(self, now: float) -> None:
        while self._t + 0.01 <= now:
            self._t += 0.01
            self._out += self._rng.integers(0, 256, 100, dtype=np.uint8).tobytes()
        self._t = max(self._t, now)

    def take_output(self) -> bytes:
        out, self._out = self._out, b""
        return out

    def next_event_time(self) -> float:
        return self._t + 0.01

    def rebase_time(self, t: float) -> None:
        self._t = t


def test_garbage_port_is_not_an_rplidar() -> None:
    link = lockstep(JunkDevice())
    with pytest.raises(LaserError) as exc:
        RplidarClient(link).connect()
    assert_one_line(exc, "answers, but not as an RPLIDAR")
    assert link.clock.now() <= 3.0


def test_named_model_must_match() -> None:
    device, link, laser = make("A1", client_model="A2")
    with pytest.raises(LaserError) as exc:
        laser.connect()
    assert_one_line(exc, "is an RPLIDAR A1M8, not the A2")


# ---------------------------------------------------------------------------------------------- open_laser
def test_open_laser_specs() -> None:
    assert parse_laser_spec("rplidar:/dev/ttyUSB1") == ("rplidar", None, False, "/dev/ttyUSB1", 115200)
    assert parse_laser_spec("rplidar-a2:/dev/ttyUSB1") == ("rplidar", "A2", False, "/dev/ttyUSB1", 115200)
    assert parse_laser_spec("rplidar-a3-express:/dev/ttyUSB1") == ("rplidar", "A3", True, "/dev/ttyUSB1", 256000)
    assert parse_laser_spec("rplidar-s1:tcp://10.0.0.2:20108@256000")[3:] == ("tcp://10.0.0.2:20108", 256000)
    for bad in ("rplidar", "rplidar:", "rplidar-a9:/dev/ttyUSB1", "sick:/dev/ttyS0", "hokuyo-express:/dev/x"):
        with pytest.raises(ConfigError) as exc:
            parse_laser_spec(bad)
        assert "\n" not in str(exc.value)
    clock = FakeClock(5.0)
    laser = open_laser("rplidar-a2:lockstep://", clock=clock)
    assert isinstance(laser, RplidarClient) and laser.info.model_name == "A2M8"
    laser.start()
    scan = laser.read_scan()
    assert scan.stamp > 5.0 and np.allclose(scan.ranges, 3.0, atol=0.001)
    laser.close()
    with pytest.raises(ConfigError, match="fake clock"):
        open_laser("rplidar:/dev/ttyUSB1", clock=FakeClock())


def test_open_laser_on_a_missing_port_is_a_link_error() -> None:
    from p3dx_driver.errors import LinkError

    with pytest.raises(LinkError, match="no such port"):
        open_laser("rplidar:/dev/ttyNOPE9")


# ---------------------------------------------------------------------------------------------- real pty
def test_real_pty_session() -> None:
    from p3dx_driver.emulator.server import PtyServer
    from p3dx_driver.transport.serial_link import SerialLink

    device = RplidarDevice(oval_room, RplidarConfig(model="A2"))
    server = PtyServer(device)
    server.start()
    try:
        laser = RplidarClient(SerialLink(server.port, baud=115200))
        laser.connect()
        assert laser.info.model_name == "A2M8"
        laser.start()
        scans = [laser.read_scan(timeout=1.0) for _ in range(3)]
        for scan in scans:
            assert scan.angles.size == 200
            assert np.allclose(scan.ranges, oval_room(0, scan.angles), atol=0.002)
        assert 0.07 < scans[2].stamp - scans[1].stamp < 0.13
        laser.close()
        with server.lock:
            assert not device.scanning
    finally:
        server.stop()


def test_a_scan_that_never_begins_gets_the_spin_up_grace_then_fails_clearly() -> None:
    device, link, laser = make("A2")
    laser.connect()
    laser.start()
    device.motor_pwm = 0  # the motor never turns: the descriptor came, no samples follow
    t0 = link.clock.now()
    with pytest.raises(ScannerStalled) as exc:
        laser.read_scan(timeout=5.0)
    assert_one_line(exc, "sent no data since it was started")
    assert 2.0 <= link.clock.now() - t0 <= 2.1
