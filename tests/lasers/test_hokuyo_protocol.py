"""SCIP 2.0 codecs against the spec's worked examples, plus reply assembly under junk and split reads."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dx_driver.errors import ChecksumError, PacketError, ProtocolError
from p3dx_driver.lasers.hokuyo import protocol as sc

WORKED = b"GD0384038601\n00P\n0N90W\n0CB1Dh00Df\n\n"


def test_character_encodings_match_spec() -> None:
    assert sc.encode_value(1234, 2) == b"CB" and sc.decode_value(b"CB") == 1234
    assert sc.encode_value(5432, 3) == b"1Dh" and sc.decode_value(b"1Dh") == 5432
    assert sc.encode_value(16_000_000, 4) == b"m2@0" and sc.decode_value(b"m2@0") == 16_000_000
    np.testing.assert_array_equal(sc.decode_values(b"0CB1Dh00D", 3), [1234, 5432, 20])
    assert sc.encode_values(np.array([1234, 5432, 20]), 3) == b"0CB1Dh00D"
    with pytest.raises(PacketError):
        sc.encode_value(4096, 2)


@pytest.mark.parametrize(
    "line",
    [b"00P", b"99b", b"DMIN:20;4", b"DMAX:5600;_", b"ARES:1024;\\", b"AMIN:44;7", b"AMAX:725;o", b"AFRT:384;6",
     b"SCAN:600;e", b"MODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N", b"MODL:UTM-30LX-EW;I", b"DMIN:23;7",
     b"DMAX:60000;J", b"ARES:1440;^", b"AMIN:0;?", b"AMAX:1080;Z", b"AFRT:540;0", b"SCAN:2400;U"],
)
def test_line_checksums_match_spec(line: bytes) -> None:
    sc.checked_payload(line)
    with pytest.raises(ChecksumError):
        sc.checked_payload(line[:-1] + bytes(((line[-1] - 0x30 + 1) % 64 + 0x30,)))


def test_worked_one_shot_scan_both_directions() -> None:
    cmd = sc.single_scan(384, 386, 1)
    assert cmd.encode() == b"GD0384038601\n"
    assert sc.CommandDecoder().feed(b"GD0384038601\r\n") == [cmd]
    req = sc.ScanRequest.from_command(cmd)
    assert sc.scan_reply(req, b"GD0384038601", "00", 123456, np.array([1234, 5432, 20])) == WORKED
    (reply,) = sc.ReplyDecoder().feed(WORKED)
    data = sc.parse_scan(reply)
    assert data.timestamp_ms == 123456
    np.testing.assert_array_equal(data.values, [1234, 5432, 20])
    scan = sc.to_scan(data, sc.URG_04LX, stamp=2.0)
    np.testing.assert_allclose(scan.ranges, [1.234, 5.432, 0.020])
    np.testing.assert_allclose(scan.angles, np.array([0, 1, 2]) * 2 * np.pi / 1024)
    # each step measured as the mirror passes it, from the first requested step on
    np.testing.assert_allclose(scan.beam_times, np.array([0, 1, 2]) / 1024 * sc.URG_04LX.scan_time)


def test_worked_continuous_scan_and_ack() -> None:
    cmd = sc.continuous_scan(384, 386, 1, 0, 0)
    assert cmd.encode() == b"MD0384038601000\n"
    ack = sc.Reply(b"MD0384038601000", "00").encode()
    assert ack == b"MD0384038601000\n00P\n\n"
    req = sc.ScanRequest.from_command(cmd)
    msg = sc.scan_reply(req, b"MD0384038601000", "99", 123456, np.array([1234, 5432, 20]))
    assert msg == b"MD0384038601000\n99b\n0N90W\n0CB1Dh00Df\n\n"
    replies = sc.ReplyDecoder().feed(ack + msg)
    assert [r.status for r in replies] == ["00", "99"]
    np.testing.assert_array_equal(sc.parse_scan(replies[1]).values, [1234, 5432, 20])


def test_step_angles_and_error_codes_become_inf() -> None:
    p = sc.URG_04LX
    np.testing.assert_allclose(np.degrees(p.step_angle(np.array([44, 384, 725]))), [-119.53, 0.0, 119.88], atol=0.01)
    data = sc.ScanData(sc.ScanRequest("MD", 44, 46, 1), 0, np.array([0, 19, 20]))
    assert np.isinf(sc.to_scan(data, p, stamp=0.0).ranges[:2]).all()


def test_pp_round_trip_and_info_lines_match_spec() -> None:
    wire = sc.info_reply(b"PP", sc.URG_04LX.pp_fields())
    assert b"\nDMIN:20;4\nDMAX:5600;_\n" in wire and b"MODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N" in wire
    (reply,) = sc.ReplyDecoder().feed(wire)
    assert sc.SensorParams.from_pp(sc.parse_info(reply)) == sc.URG_04LX
    utm = sc.info_reply(b"PP", sc.UTM_30LX.pp_fields())
    for line in (b"MODL:UTM-30LX-EW;I", b"DMAX:60000;J", b"AFRT:540;0", b"SCAN:2400;U"):
        assert line in utm


def test_long_scan_spans_64_char_blocks() -> None:
    params = sc.UTM_30LX
    values = np.random.default_rng(0).integers(0, 60001, 1081)
    req = sc.ScanRequest.from_command(sc.continuous_scan(0, 1080))
    wire = sc.scan_reply(req, sc.continuous_scan(0, 1080).encode()[:-1], "99", 5, values)
    lines = wire.split(b"\n")
    assert all(len(x) == 65 for x in lines[3:-4]) and len(lines[-3]) <= 65
    np.testing.assert_array_equal(sc.parse_scan(sc.ReplyDecoder().feed(wire)[0]).values, values)
    assert sc.to_scan(sc.parse_scan(sc.ReplyDecoder().feed(wire)[0]), params, stamp=0).ranges.shape == (1081,)


def test_commands_and_tags() -> None:
    assert sc.version().encode() == b"VV\n" and sc.quit_().encode() == b"QT\n"
    assert sc.Command("BM", tag="abc").encode() == b"BM;abc\n"
    assert sc.Command.decode(b"BM;abc") == sc.Command("BM", "", "abc")
    with pytest.raises(PacketError):
        sc.Command("BM", tag="x" * 17).encode()
    assert [c.name for c in sc.CommandDecoder().feed(b"QT\nRS\rPP\r\nII\n")] == ["QT", "RS", "PP", "II"]


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_split_reads_assemble_whole_replies(data: st.DataObject) -> None:
    wire = WORKED + sc.info_reply(b"PP", sc.URG_04LX.pp_fields()) + WORKED
    cuts = sorted(data.draw(st.lists(st.integers(0, len(wire)), max_size=30)))
    dec = sc.ReplyDecoder()
    out = []
    for a, b in zip([0, *cuts], [*cuts, len(wire)]):
        out += dec.feed(wire[a:b])
    assert [r.echo for r in out] == [b"GD0384038601", b"PP", b"GD0384038601"] and dec.rejected == 0


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200), st.integers(0, len(WORKED)))
def test_garbage_and_truncation_raise_nothing_and_resync(junk: bytes, cut: int) -> None:
    dec = sc.ReplyDecoder()
    dec.feed(junk)
    dec.feed(WORKED[:cut] + b"\n\n")  # a torn reply, then the line goes quiet
    out = dec.feed(WORKED)
    assert out and out[-1].echo == b"GD0384038601"
    np.testing.assert_array_equal(sc.parse_scan(out[-1]).values, [1234, 5432, 20])
    for r in out[:-1]:
        try:
            sc.parse_scan(r)
        except ProtocolError:
            pass
    assert all(isinstance(c, sc.Command) for c in sc.CommandDecoder().feed(junk))
