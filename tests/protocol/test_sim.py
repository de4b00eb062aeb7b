"""The simulator's extension of the robot protocol: SIM_LRF commands, laser chunks 0x60/0x61, SIMSTAT 0x62.

Worked bytes from the layouts AMRISim writes (``EmulatePioneer.cc``: ``LaserPacketGenerator::getPacket``,
``sendSIMSTAT``), as firmware_protocol.md §9.1 records them.
"""

from __future__ import annotations

import math
import struct

import pytest

from p3dx_driver.errors import ConfigError, PacketError
from p3dx_driver.protocol import sim
from p3dx_driver.protocol.framing import FrameDecoder, decode_frame


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def test_fov_start_of_minus_90_deg_is_a_negative_int_argument() -> None:
    # 231 = 0xE7; -90 = 1B 5A 00; checksum 0xE71B + 0x5A00 = 0x411B (mod 2^16), sent high byte first
    assert sim.lrf_configure(-90, 90, 1.0)[:9] == h("FA FB 06 E7 1B 5A 00 41 1B")
    frames = FrameDecoder().feed(sim.lrf_configure(-90, 90, 0.5) + sim.lrf_enable(sim.LRF_EXTENDED))
    assert [(f.type, f.payload) for f in frames] == [
        (231, h("1B 5A 00")), (232, h("3B 5A 00")), (233, h("3B 32 00")), (230, h("3B 02 00"))]


def test_an_extended_chunk_has_five_bytes_per_reading_then_laser_and_flags() -> None:
    # total 181, first 160, 2 readings: 1000 mm (reflectance 1) and no return (32767 mm), laser 0, flags 1
    payload = h("B5 00 A0 00 02") + h("E8 03 01 00 00") + h("FF 7F 00 00 00") + h("00 01")
    chunk = sim.parse_sim_laser(0x61, payload)
    assert (chunk.total, chunk.first, chunk.ranges_mm, chunk.reflectance, chunk.flags) == \
        (181, 160, (1000, 32767), (1, 0), 1)
    assert decode_frame(sim.encode_sim_laser(chunk)).payload == payload


def test_a_standard_chunk_leads_with_the_odometric_pose() -> None:
    payload = struct.pack("<hhhHHB", -1200, 350, -45, 181, 32, 3) + struct.pack("<3H", 500, 600, 700)
    chunk = sim.parse_sim_laser(0x60, payload)
    assert chunk.odometry_mm_deg == (-1200, 350, -45) and chunk.ranges_mm == (500, 600, 700)
    assert (chunk.total, chunk.first) == (181, 32) and not chunk.extended
    assert decode_frame(sim.encode_sim_laser(chunk)).payload == payload


@pytest.mark.parametrize("packet_type, payload, needle", [
    (0x61, h("B5 00 00 00 02 E8 03 01 00"), "truncated"),  # announces 2 readings, carries less than one
    (0x61, h("B5 00 B4 00 02") + bytes(10), "past"),  # readings 180..181 of 181
    (0x60, h("00 00"), "pose"),
    (0x32, bytes(10), "not a simulated laser"),
])
def test_malformed_chunks_are_refused(packet_type: int, payload: bytes, needle: str) -> None:
    with pytest.raises(PacketError, match=needle):
        sim.parse_sim_laser(packet_type, payload)


def test_simstat_carries_the_true_pose_in_mm_and_degrees() -> None:
    # reserved 2 bytes, flags (odometry error present), 3 intervals, x, y, z, th, lat, lon, alt, dop, odom error x3
    payload = struct.pack("<BBIHHHiiiiiiiiiii", 0, 0, 4, 100, 100, 98, 12345, -6789, 0, 270, 0, 0, 0, -1, 5, 6, 7)
    assert len(payload) == 56
    stat = sim.parse_simstat(payload)
    x, y, yaw = stat.pose
    assert (x, y) == (12.345, -6.789) and yaw == pytest.approx(-math.pi / 2)
    assert (stat.flags, stat.last_interval_ms, stat.gps_dop_x100, stat.odom_error_th) == (4, 98, -1, 7)
    assert decode_frame(sim.encode_simstat(stat)).payload == payload
    short = sim.parse_simstat(payload[:28])  # a simulator without the GPS and odometry-error tail
    assert short.pose == stat.pose and short.odom_error_x == 0
    with pytest.raises(PacketError, match="at least 28"):
        sim.parse_simstat(payload[:27])


def test_set_pose_is_three_int32_after_a_type_byte() -> None:
    frame = decode_frame(sim.sim_set_pose(1.5, -2.25, math.pi / 2))
    assert frame.type == 224 and frame.payload == struct.pack("<Biii", 0, 1500, -2250, 90)
    assert sim.decode_set_pose(frame.payload) == pytest.approx((1.5, -2.25, math.pi / 2))
    with pytest.raises(ConfigError):
        sim.sim_set_pose(math.nan, 0.0, 0.0)


def test_stage_spreads_its_samples_a_fov_over_samples_apart() -> None:
    assert sim.stage_sample_count(-90, 90, 1.0) == 181 and sim.stage_sample_count(-90, 90, 0.5) == 361
    angles = sim.stage_beam_angles_deg(-90, 90, 181)
    assert angles[0] == -90 and angles[-1] == pytest.approx(90 - 180 / 181)


@pytest.mark.parametrize("call", [lambda: sim.lrf_configure(90, -90, 1), lambda: sim.lrf_configure(-90, 90, 0),
                                  lambda: sim.lrf_enable(3), lambda: sim.sim_stat(-1)])
def test_out_of_range_builders_are_refused(call) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError):
        call()
