"""SICK LMS200 / LMS291: the telegram codec against worked telegrams, and the client against the emulated
scanner in lockstep (real bytes, fake clock, the line's byte timing and the mirror's)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import ArcosEmulator
from p3dx_driver.emulator.lms2xx_device import Lms2xxConfig, Lms2xxDevice
from p3dx_driver.emulator.rplidar_device import circular_room
from p3dx_driver.errors import ConfigError, LaserError, PacketError, ScannerStalled
from p3dx_driver.lasers.lms2xx import protocol as lms
from p3dx_driver.lasers.lms2xx.client import Lms2xxClient
from p3dx_driver.lasers.open_laser import open_laser, parse_laser_spec
from p3dx_driver.transport.faults import FaultInjector
from p3dx_driver.transport.lockstep import LockstepLink


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# ---------------------------------------------------------------------------------------------- codec
@pytest.mark.parametrize("telegram, worked", [
    (lms.set_mode(lms.MODE_STREAM), "02 00 02 00 20 24 34 08"),
    (lms.set_mode(lms.MODE_ON_REQUEST), "02 00 02 00 20 25 35 08"),
    (lms.switch_baud(38400), "02 00 02 00 20 40 50 08"),
    (lms.switch_baud(500000), "02 00 02 00 20 48 58 08"),
    (lms.reset(), "02 00 01 00 10 34 12"),
    (lms.request_status(), "02 00 01 00 31 15 12"),
    (lms.set_variant(180, 1), "02 00 05 00 3B B4 00 64 00 97 49"),
    (lms.set_variant(180, 0.5), "02 00 05 00 3B B4 00 32 00 3B 1F"),
    (lms.installation_mode(), "02 00 0A 00 20 00 53 49 43 4B 5F 4C 4D 53 BE C5"),
    (lms.encode_reply(lms.REPLY_MODE, b"\x00"), "02 80 03 00 A0 00 00 06 0A"),
    (lms.encode_reply(lms.REPLY_VARIANT, h("01 B4 00 64 00")), "02 80 07 00 BB 01 B4 00 64 00 00 4B 30"),
    (lms.encode_reply(lms.REPLY_VALUES, lms.encode_values([1234, 2000, 500])), "02 80 0A 00 B0 03 40 D2 04 D0 07 F4 01 00 67 07"),
])
def test_telegrams_match_the_worked_examples(telegram: bytes, worked: str) -> None:
    assert telegram == h(worked)


def test_sicks_crc_is_not_the_table_crc16() -> None:
    assert lms.crc16(h("02 00 02 00 20 24")) == 0x0834


def test_the_decoder_skips_junk_and_acks_and_drops_a_bad_crc() -> None:
    good = lms.encode_reply(lms.REPLY_VALUES, lms.encode_values([1234, 2000, 500]))
    bad = bytearray(good)
    bad[7] ^= 0x10
    decoder = lms.TelegramDecoder()
    out = decoder.feed(b"\x06\xff\x02" + bytes(bad) + good[:5]) + decoder.feed(good[5:])
    assert len(out) == 1 and out[0].code == lms.REPLY_VALUES and out[0].status == 0
    assert decoder.corrupt == 1 and decoder.acks == 1
    values = lms.parse_values(out[0].data)
    assert values.units_mm and values.distances_mm() == [1234, 2000, 500]


def test_error_codes_and_zero_are_no_distance() -> None:
    values = lms.parse_values(lms.encode_values([0, 0x7FF7, 0x7FFF, 0x8000 | 1500]))
    assert values.distances_mm() == [None, None, None, 1500]  # the top bit is a reflector flag
    with pytest.raises(PacketError, match="announces 5"):
        lms.parse_values(h("05 40") + bytes(4))


def test_interlaced_half_degree_values_come_a_mirror_turn_apart() -> None:
    bearings, times = lms.beam_geometry(180, 0.5)
    assert len(bearings) == 361 and bearings[0] == -90 and bearings[-1] == 90
    turn = 1 / lms.MIRROR_HZ
    assert times[1] - times[0] == pytest.approx(turn + 0.5 / 360 * turn)  # +0.5 deg, next turn
    assert times[2] - times[0] == pytest.approx(1 / 360 * turn)  # +1 deg, same turn


@pytest.mark.parametrize("spec, needle", [("lms200:/dev/x@500000", "38400"), ("lms200-quarter:/dev/x", "half"),
                                          ("lms291:/dev/x@115200", "not 115200")])
def test_bad_lms_specs_are_refused(spec: str, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        parse_laser_spec(spec)


def test_lms_specs() -> None:
    assert parse_laser_spec("lms200:/dev/ttyUSB1") == ("lms200", None, False, "/dev/ttyUSB1", 38400)
    assert parse_laser_spec("lms291-half:/dev/ttyUSB1@500000") == ("lms291", "half", False, "/dev/ttyUSB1", 500000)


# ---------------------------------------------------------------------------------------------- client
class Recorder:
    """A round room of 3 m that records when each beam was measured (the truth of the stamps)."""

    def __init__(self) -> None:
        self.room = circular_room(3.0)
        self.times: list[np.ndarray] = []

    def __call__(self, t, angles):  # type: ignore[no-untyped-def]
        self.times.append(np.broadcast_to(np.asarray(t, dtype=float), np.shape(angles)).copy())
        return self.room(t, angles)


def scanner(config: Lms2xxConfig = Lms2xxConfig(), source=None, **kwargs):  # type: ignore[no-untyped-def]
    device = Lms2xxDevice(source or circular_room(3.0), config)
    link = LockstepLink(device, FakeClock(), baud=lms.POWER_ON_BAUD, **kwargs)
    return device, link


def test_from_power_on_it_streams_at_38400_with_each_beams_own_time() -> None:
    source = Recorder()
    device, link = scanner(source=source)
    client = Lms2xxClient(link)
    client.connect()
    client.start()
    assert link.baudrate == device.baud == 38400 and client.baud_fallbacks == 0
    scans = [client.read_scan(timeout=1.0) for _ in range(12)]
    assert all(len(s.ranges) == 181 and np.allclose(s.ranges, 3.0) for s in scans)
    assert np.degrees(scans[0].angles[[0, 90, -1]]) == pytest.approx([-90, 0, 90])
    rate = (len(scans) - 1) / (scans[-1].stamp - scans[0].stamp)
    assert 8.5 < rate < 10.4  # 372 bytes at 38400 baud (97 ms), sent at the next mirror turn
    measured = source.times[-1]  # the last scan's beams, as the emulator measured them
    assert scans[-1].stamp + scans[-1].beam_times == pytest.approx(measured, abs=1e-6)


def test_half_degree_scans_have_361_values_at_half_the_rate() -> None:
    _, link = scanner()
    client = Lms2xxClient(link, resolution_deg=0.5)
    client.start()
    scans = [client.read_scan(timeout=1.0) for _ in range(6)]
    assert {len(s.ranges) for s in scans} == {361}
    assert 4.0 < 5 / (scans[-1].stamp - scans[0].stamp) < 5.3


def test_a_baud_switch_the_scanner_does_not_follow_falls_back_and_streams_on() -> None:
    device, link = scanner(Lms2xxConfig(honour_baud_switch=False))
    client = Lms2xxClient(link)
    client.start()
    assert client.baud_fallbacks == 1 and link.baudrate == device.baud == 9600
    scans = [client.read_scan(timeout=1.0) for _ in range(3)]
    assert 2.0 < 2 / (scans[-1].stamp - scans[0].stamp) < 2.7  # 388 ms a telegram at 9600 baud


def test_an_lms291_runs_at_500_kbaud_and_an_lms200_refuses_it() -> None:
    device, link = scanner(Lms2xxConfig(model="LMS291"))
    client = Lms2xxClient(link, baud=500000)
    client.start()
    scans = [client.read_scan(timeout=1.0) for _ in range(10)]
    assert device.baud == 500000 and 9 / (scans[-1].stamp - scans[0].stamp) > 60  # mirror-bound: 75 Hz
    device, link = scanner(Lms2xxConfig(model="LMS200"))
    client = Lms2xxClient(link, baud=500000)
    client.start()  # refused, so it stays at 9600 and says so
    assert client.baud_fallbacks == 1 and device.baud == 9600 and len(client.read_scan(timeout=1.0).ranges) == 181


def test_a_scanner_left_at_38400_by_a_crashed_client_is_found() -> None:
    device, link = scanner()
    Lms2xxClient(link).start()  # streaming at 38400 ...
    link.set_baudrate(9600)  # ... and a new client opens the port at the power-on rate
    client = Lms2xxClient(link)
    client.start()
    assert len(client.read_scan(timeout=1.0).ranges) == 181 and device.baud == 38400


def test_a_device_that_answers_at_no_baud_rate_is_named() -> None:
    link = LockstepLink(ArcosEmulator(), FakeClock(), baud=9600)
    with pytest.raises(LaserError, match="no SICK LMS2xx answers .* at any of 9600, 19200, 38400 or 500000 baud"):
        Lms2xxClient(link).connect()


def test_crc_errors_cost_their_telegrams_only() -> None:
    _, link = scanner(to_host=FaultInjector(flip_prob=1e-4, seed=5))
    client = Lms2xxClient(link)
    client.start()
    scans = []
    for _ in range(60):
        try:
            scans.append(client.read_scan(timeout=1.0))
        except ScannerStalled:
            pass
    assert client.corrupt_telegrams > 0 and len(scans) >= 40
    assert all(np.allclose(s.ranges, 3.0) for s in scans)  # no scan was assembled from damaged bytes


def test_after_a_power_cycle_it_is_found_at_9600_and_switched_up_again() -> None:
    device, link = scanner()
    client = Lms2xxClient(link)
    client.start()
    client.read_scan(timeout=1.0)
    device.power_cycle()  # power back at 9600, values on request: the stream stops
    with pytest.raises(ScannerStalled):
        for _ in range(20):  # what was already on its way, then silence
            client.read_scan(timeout=1.0)
    scan = client.read_scan(timeout=1.0)  # recovers: probe, switch, set-up, stream
    assert len(scan.ranges) == 181 and client.recoveries == 1 and device.baud == 38400


def test_open_laser_gives_an_emulated_lms_in_lockstep() -> None:
    client = open_laser("lms200-half:lockstep://")
    client.start()
    scan = client.read_scan(timeout=1.0)
    assert len(scan.ranges) == 361 and math.isclose(float(np.median(scan.ranges)), 3.0)


def test_over_a_real_pty_the_baud_switch_and_stream_work_in_real_time() -> None:
    """The pty server reads the host's rate with each exchange, so the switch 20 ms after the scanner's
    acknowledgement is seen at once (it once judged bytes at the rate from before its wait, and lost them)."""
    from p3dx_driver.emulator.server import PtyServer

    device = Lms2xxDevice(circular_room(3.0))
    server = PtyServer(device)
    server.start()
    try:
        client = open_laser(f"lms200:{server.port}")
        with client:
            client.start()
            scans = [client.read_scan(timeout=1.0) for _ in range(3)]
        assert device.baud == 38400 and client.baud_fallbacks == 0 and {len(s.ranges) for s in scans} == {181}
    finally:
        server.stop()
