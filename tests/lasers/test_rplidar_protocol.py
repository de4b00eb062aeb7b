"""RPLIDAR codecs against the fact sheet's worked bytes, plus stream robustness under junk and splits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dx_driver.errors import ChecksumError, PacketError, ProtocolError
from p3dx_driver.lasers.rplidar import protocol as rp

H = bytes.fromhex


@pytest.mark.parametrize(
    ("request_", "wire"),
    [
        (rp.Request(rp.Command.STOP), "a525"),
        (rp.Request(rp.Command.RESET), "a540"),
        (rp.Request(rp.Command.SCAN), "a520"),
        (rp.Request(rp.Command.GET_INFO), "a550"),
        (rp.Request(rp.Command.GET_HEALTH), "a552"),
        (rp.Request(rp.Command.GET_SAMPLERATE), "a559"),
        (rp.express_scan_request(), "a58205000000000022"),
        (rp.motor_pwm_request(660), "a5f0029402c1"),
        (rp.motor_pwm_request(0), "a5f002000057"),
        (rp.acc_board_flag_request(), "a5ff04000000005e"),
        (rp.motor_speed_request(600), "a5a802580255"),
    ],
)
def test_requests_match_fact_sheet(request_: rp.Request, wire: str) -> None:
    assert request_.encode() == H(wire)
    assert rp.RequestDecoder().feed(H(wire)) == [request_]


@pytest.mark.parametrize(
    ("command", "wire"),
    [
        (rp.Command.SCAN, "a55a0500004081"),
        (rp.Command.GET_INFO, "a55a1400000004"),
        (rp.Command.GET_HEALTH, "a55a0300000006"),
        (rp.Command.EXPRESS_SCAN, "a55a5400004082"),
        (rp.Command.GET_SAMPLERATE, "a55a0400000015"),
    ],
)
def test_descriptors_match_fact_sheet(command: int, wire: str) -> None:
    assert rp.DESCRIPTORS[command].encode() == H(wire)
    assert rp.Descriptor.decode(H(wire)) == rp.DESCRIPTORS[command]


def test_nodes_match_fact_sheet() -> None:
    first = rp.Node(True, 47, 90 * 64, 1500 * 4)
    assert first.encode() == H("bd012d7017")
    blank = rp.Node(False, 47, int(90.5 * 64), 0)
    assert blank.encode() == H("be412d0000")
    assert rp.Node.decode(H("bd012d7017")) == first
    with pytest.raises(PacketError):
        rp.Node.decode(H("bf012d7017"))  # S and !S both set
    batch = rp.encode_nodes(np.array([1, 0]), np.array([47, 47]), np.array([5760, 5792]), np.array([6000, 0]))
    assert batch == H("bd012d7017be412d0000")


def test_health_info_samplerate_round_trip_through_stream() -> None:
    info = rp.DeviceInfo(0x18, 1, 29, 7, bytes(range(16)))
    wire = (
        rp.DESCRIPTORS[rp.Command.GET_HEALTH].encode()
        + rp.DeviceHealth(0, 0).encode()
        + rp.DESCRIPTORS[rp.Command.GET_INFO].encode()
        + info.encode()
        + rp.DESCRIPTORS[rp.Command.GET_SAMPLERATE].encode()
        + rp.SampleRate(500, 250).encode()
    )
    assert wire.startswith(H("a55a0300000006000000"))
    got = [a for a in rp.ResponseDecoder().feed(wire) if not isinstance(a, rp.Descriptor)]
    assert got == [rp.DeviceHealth(0, 0), info, rp.SampleRate(500, 250)]
    assert info.model_name == "A1M8" and info.limits == rp.MODELS["A1"]


def _capsule(start_q6: int, seed: int) -> rp.Capsule:
    rng = np.random.default_rng(seed)
    return rp.Capsule(start_q6, False, rng.integers(0, 1 << 14, 32) * 4, rng.integers(0, 64, 32))


def test_capsule_round_trip_checksum_and_angles() -> None:
    cap = _capsule(10 * 64, 1)
    raw = cap.encode()
    assert len(raw) == 84 and raw[0] >> 4 == 0xA and raw[1] >> 4 == 0x5
    back = rp.Capsule.decode(raw)
    np.testing.assert_array_equal(back.offsets_q3, cap.offsets_q3)
    np.testing.assert_array_equal(back.distances_q2 >> 2, cap.distances_q2 >> 2)
    bad = bytearray(raw)
    bad[40] ^= 0x01
    with pytest.raises(ChecksumError):
        rp.Capsule.decode(bytes(bad))
    zero = rp.Capsule(10 * 64, False, np.zeros(32, int), np.zeros(32, int))
    angle, dist, new = rp.express_samples(zero, rp.Capsule(14 * 64, False, np.zeros(32, int), np.zeros(32, int)))
    np.testing.assert_allclose(angle, 10 + np.arange(32) * 4 / 32)
    assert not new.any() and (dist == 0).all()
    _, _, new = rp.express_samples(rp.Capsule(359 * 64, False, zero.distances_q2, zero.offsets_q3), zero)
    assert new.sum() == 1  # crosses 0 degrees once between 359 and 10


def test_scan_conversion_no_return_is_inf_and_ccw() -> None:
    nodes = rp.NodeBatch(
        np.array([True, False, False]),
        np.array([47, 47, 0]),
        np.array([0, 90 * 64, 270 * 64]),
        np.array([4000, 8000, 0]),
    )
    scan = rp.nodes_to_scan(nodes, stamp=1.0, limits=rp.MODELS["A3"])
    # raw clockwise 90 deg = REP-103 -90 deg; raw 270 deg = +90 deg
    np.testing.assert_allclose(scan.angles, [-np.pi / 2, 0.0, np.pi / 2])
    np.testing.assert_allclose(scan.ranges, [2.0, 1.0, np.inf])
    assert scan.range_max == 25.0


def _stream() -> tuple[bytes, int]:
    rng = np.random.default_rng(0)
    n = 50
    nodes = rp.encode_nodes(
        np.arange(n) == 0, rng.integers(0, 64, n), rng.integers(0, 360 * 64, n), rng.integers(0, 1 << 16, n)
    )
    return rp.DESCRIPTORS[rp.Command.SCAN].encode() + nodes, n


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_stream_survives_split_reads(data: st.DataObject) -> None:
    wire, n = _stream()
    cuts = sorted(data.draw(st.lists(st.integers(0, len(wire)), max_size=20)))
    dec = rp.ResponseDecoder()
    out = []
    for a, b in zip([0, *cuts], [*cuts, len(wire)]):
        out += dec.feed(wire[a:b])
    assert sum(len(x) for x in out if isinstance(x, rp.NodeBatch)) == n and dec.discarded == 0


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), st.binary(max_size=40), st.integers(0, 400))
def test_garbage_and_truncation_raise_nothing_and_resync(junk: bytes, tail: bytes, cut: int) -> None:
    wire, n = _stream()
    dec = rp.ResponseDecoder()
    dec.feed(junk)
    dec.feed(wire[:cut])
    out = dec.feed(wire + tail)
    # the full stream after the junk is found again: the descriptor and (nearly) all of its nodes
    assert any(isinstance(a, rp.Descriptor) for a in out)
    assert sum(len(x) for x in out if isinstance(x, rp.NodeBatch)) >= n - 2
    assert all(isinstance(r, rp.Request) for r in rp.RequestDecoder().feed(junk + tail + H("a552")))
    for raw in (junk, tail, junk[:84]):
        for decode in (rp.Node.decode, rp.Capsule.decode, rp.Descriptor.decode, rp.DeviceInfo.decode):
            try:
                decode(raw)
            except ProtocolError:
                pass
