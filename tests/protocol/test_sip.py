"""Standard SIP, SYNC2 identity, ENCODERpac and the 15-bit position unwrapper.

Worked examples: firmware_protocol.md (the SYNC2 reply, the worked example SIP, ENCODERpac and the
15-bit position wrap), after ARIA's ``ArRobot`` and AMRISim's SIP generation.
"""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dx_driver.errors import P3dxError, PacketError
from p3dx_driver.protocol.framing import FrameDecoder, decode_frame
from p3dx_driver.protocol.sip import (
    CONFIG_PACKET,
    ENCODER_PACKET,
    FLAG_ESTALL,
    FLAG_ESTOP,
    FLAG_MOTORS,
    FLAG_SONAR_MASK,
    MAX_SONAR_PER_SIP,
    RESET_PACKETS,
    SIP_MOVING,
    SIP_STOPPED,
    SYNC2_REPLY,
    EncoderPacket,
    PositionUnwrapper,
    RobotIdentity,
    StandardSip,
    encode_encoder,
    encode_identity,
    encode_sip,
    parse_encoder,
    parse_identity,
    parse_sip,
)

FAST = settings(max_examples=60, deadline=None)

FIXED_SIZE = 19  # x y th lvel rvel (5 x 2) battery (1) stall control flags (3 x 2) compass nsonar (2)
BLOCK_SIZE = 5  # grip anport analog digin digout
TAIL = (("battery_x10", 2), ("charge_state", 1), ("rotvel_x10", 2), ("fault_flags", 2))
OPTIONAL = ("grip_state", "anport", "analog", "digin", "digout") + tuple(n for n, _ in TAIL)


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def test_packet_type_constants() -> None:
    assert (SIP_STOPPED, SIP_MOVING, SYNC2_REPLY, CONFIG_PACKET, ENCODER_PACKET) == (0x32, 0x33, 0x02, 0x20, 0x90)
    assert set(RESET_PACKETS) == {0xFE, 0xFF}
    assert FLAG_MOTORS == 0x01 and FLAG_SONAR_MASK == 0x1E and FLAG_ESTOP == 0x20 and FLAG_ESTALL == 0x40


# --------------------------------------------------------------------------------------------------
# The example SIP of §11, field by field
# --------------------------------------------------------------------------------------------------

EXAMPLE_SIP = h(
    "FA FB 28 33 E8 03 00 00 00 00 ED 00 6A 01 7F 00 00 00 00 1F 00 00 02 03 DC 05 04 98 08"
    " 00 00 00 FF 00 7F 00 00 C8 00 00 00 C3 26"
)
EXAMPLE_FIELDS = StandardSip(
    x_raw=1000, y_raw=0, th_raw=0, left_vel_mm_s=237, right_vel_mm_s=362, battery_dv=127,
    stall_bumpers=0, control=0, flags=0x001F, compass=0, sonar=((3, 1500), (4, 2200)),
    grip_state=0, anport=0, analog=0, digin=0xFF, digout=0,
    battery_x10=127, charge_state=0, rotvel_x10=200, fault_flags=0, moving=True,
)


def test_example_sip_decodes_field_by_field() -> None:
    assert len(EXAMPLE_SIP) == 43 and EXAMPLE_SIP[2] == 0x28
    frame = decode_frame(EXAMPLE_SIP)
    assert frame.type == SIP_MOVING
    sip = parse_sip(frame.type, frame.payload)
    assert sip.moving is True
    assert (sip.x_raw, sip.y_raw, sip.th_raw) == (1000, 0, 0)
    assert (sip.left_vel_mm_s, sip.right_vel_mm_s) == (237, 362)
    assert (sip.left_vel_mm_s + sip.right_vel_mm_s) / 2 == pytest.approx(299.5)  # ~0.3 m/s
    assert sip.battery_dv == 127 and sip.battery_v == pytest.approx(12.7)
    assert sip.stall_bumpers == 0 and not sip.left_stall and not sip.right_stall
    assert sip.control == 0
    assert sip.flags == 0x1F and sip.motors_enabled and (sip.flags & FLAG_SONAR_MASK) == 0x1E
    assert not sip.estop_pressed
    assert sip.compass == 0
    assert sip.sonar == ((3, 1500), (4, 2200))
    assert (sip.grip_state, sip.anport, sip.analog, sip.digin, sip.digout) == (0, 0, 0, 0xFF, 0)
    assert sip.battery_x10 == 127
    assert sip.charge_state == 0
    assert sip.rotvel_x10 == 200  # 20.0 deg/s
    assert sip.fault_flags == 0
    assert sip == EXAMPLE_FIELDS


def test_example_sip_re_encodes_byte_exactly() -> None:
    assert encode_sip(EXAMPLE_FIELDS) == EXAMPLE_SIP
    frame = decode_frame(EXAMPLE_SIP)
    assert encode_sip(parse_sip(frame.type, frame.payload)) == EXAMPLE_SIP


def test_stopped_sip_uses_type_32() -> None:
    from dataclasses import replace

    raw = encode_sip(replace(EXAMPLE_FIELDS, moving=False))
    assert raw[3] == SIP_STOPPED
    assert parse_sip(raw[3], decode_frame(raw).payload).moving is False


# --------------------------------------------------------------------------------------------------
# SIP errors and corner cases
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("length", [0, 1, 10, FIXED_SIZE - 1])
def test_parse_sip_too_short(length: int) -> None:
    payload = decode_frame(EXAMPLE_SIP).payload[:length]
    with pytest.raises(PacketError):
        parse_sip(SIP_MOVING, payload)


@pytest.mark.parametrize("cut", [FIXED_SIZE, FIXED_SIZE + 1, FIXED_SIZE + 3, FIXED_SIZE + 5])
def test_parse_sip_truncated_sonar(cut: int) -> None:
    # Two readings announced (6 bytes) but fewer present.
    with pytest.raises(PacketError):
        parse_sip(SIP_MOVING, decode_frame(EXAMPLE_SIP).payload[:cut])


def test_parse_sip_masks_position_to_15_bits() -> None:
    payload = bytearray(decode_frame(EXAMPLE_SIP).payload)
    payload[0:4] = struct.pack("<HH", 0x8000 | 1000, 0xFFFF)
    sip = parse_sip(SIP_MOVING, bytes(payload))
    assert (sip.x_raw, sip.y_raw) == (1000, 0x7FFF)


def test_parse_sip_heading_is_signed() -> None:
    payload = bytearray(decode_frame(EXAMPLE_SIP).payload)
    payload[4:6] = struct.pack("<h", -2048)
    assert parse_sip(SIP_MOVING, bytes(payload)).th_raw == -2048


def test_partial_optional_block_reads_as_absent() -> None:
    full = decode_frame(EXAMPLE_SIP).payload
    base = FIXED_SIZE + 6
    for extra in range(1, BLOCK_SIZE):
        sip = parse_sip(SIP_MOVING, full[: base + extra])
        assert all(getattr(sip, name) is None for name in OPTIONAL)


def test_encode_sip_caps_sonar_readings() -> None:
    from dataclasses import replace

    many = tuple((i % 16, 100 + i) for i in range(MAX_SONAR_PER_SIP + 8))
    raw = encode_sip(replace(EXAMPLE_FIELDS, sonar=many))
    assert len(raw) <= 200
    sip = parse_sip(raw[3], decode_frame(raw).payload)
    assert sip.sonar == many[:MAX_SONAR_PER_SIP]


def test_encode_sip_stops_at_first_absent_field() -> None:
    from dataclasses import replace

    raw = encode_sip(replace(EXAMPLE_FIELDS, charge_state=None))
    sip = parse_sip(raw[3], decode_frame(raw).payload)
    assert sip.battery_x10 == 127
    assert sip.charge_state is None and sip.rotvel_x10 is None and sip.fault_flags is None
    # A missing block member drops the whole block and everything after it.
    raw = encode_sip(replace(EXAMPLE_FIELDS, digout=None))
    assert len(decode_frame(raw).payload) == FIXED_SIZE + 6


def test_flag_and_stall_properties() -> None:
    from dataclasses import replace

    sip = replace(EXAMPLE_FIELDS, flags=FLAG_ESTOP, stall_bumpers=0x0100 | (0b10101 << 9) | 0x0001 | (0b00011 << 1))
    assert not sip.motors_enabled and sip.estop_pressed
    assert sip.left_stall and sip.right_stall
    assert sip.front_bumpers == 0b10101
    assert sip.rear_bumpers == 0b00011
    assert replace(EXAMPLE_FIELDS, battery_x10=None, battery_dv=121).battery_v == pytest.approx(12.1)


# --------------------------------------------------------------------------------------------------
# SIP round trips: random fields, random sonar counts, every optional-tail cut-off point
# --------------------------------------------------------------------------------------------------

u8, u16, s16 = st.integers(0, 0xFF), st.integers(0, 0xFFFF), st.integers(-0x8000, 0x7FFF)


@st.composite
def sips(draw: st.DrawFn) -> StandardSip:
    """A SIP as encode_sip can send it: the optional fields present form a prefix of the tail."""
    level = draw(st.integers(0, 1 + len(TAIL)))  # 0: none, 1: block only, 2..5: block + that many tail fields
    optional: dict[str, int | None] = dict.fromkeys(OPTIONAL)
    if level >= 1:
        optional.update(grip_state=draw(u8), anport=draw(u8), analog=draw(u8), digin=draw(u8), digout=draw(u8))
    kinds = {"battery_x10": u16, "charge_state": u8, "rotvel_x10": s16, "fault_flags": u16}
    for name, _ in TAIL[: max(0, level - 1)]:
        optional[name] = draw(kinds[name])
    return StandardSip(
        x_raw=draw(st.integers(0, 0x7FFF)), y_raw=draw(st.integers(0, 0x7FFF)), th_raw=draw(s16),
        left_vel_mm_s=draw(s16), right_vel_mm_s=draw(s16), battery_dv=draw(u8), stall_bumpers=draw(u16),
        control=draw(s16), flags=draw(u16), compass=draw(u8),
        sonar=tuple(draw(st.lists(st.tuples(u8, u16), max_size=MAX_SONAR_PER_SIP))),
        moving=draw(st.booleans()), **optional,
    )


@FAST
@given(sips())
def test_sip_round_trip(sip: StandardSip) -> None:
    raw = encode_sip(sip)
    assert len(raw) <= 200
    frames = FrameDecoder().feed(raw)
    assert len(frames) == 1
    assert frames[0].type == (SIP_MOVING if sip.moving else SIP_STOPPED)
    assert parse_sip(frames[0].type, frames[0].payload) == sip
    assert encode_sip(parse_sip(frames[0].type, frames[0].payload)) == raw


def _field_end_offsets(nsonar: int) -> dict[str, int]:
    """Payload offset just past each optional field, for a SIP with ``nsonar`` readings."""
    ends, pos = {}, FIXED_SIZE + 3 * nsonar + BLOCK_SIZE
    for name in OPTIONAL[:BLOCK_SIZE]:
        ends[name] = pos
    for name, size in TAIL:
        pos += size
        ends[name] = pos
    return ends


@FAST
@given(sips(), st.data())
def test_sip_every_byte_cut_off_point(sip: StandardSip, data: st.DataObject) -> None:
    """Cut a full SIP after any byte past the sonar: present fields read back, the rest are None."""
    from dataclasses import replace

    full = replace(sip, **{n: 7 if getattr(sip, n) is None else getattr(sip, n) for n in OPTIONAL})
    payload = decode_frame(encode_sip(full)).payload
    base = FIXED_SIZE + 3 * len(full.sonar)
    ends = _field_end_offsets(len(full.sonar))
    assert len(payload) == ends["fault_flags"]
    for cut in range(base, len(payload) + 1):
        got = parse_sip(SIP_MOVING, payload[:cut])
        assert got.sonar == full.sonar and got.x_raw == full.x_raw and got.compass == full.compass
        for name in OPTIONAL:
            expected = getattr(full, name) if ends[name] <= cut else None
            assert getattr(got, name) == expected, (cut, name)


# --------------------------------------------------------------------------------------------------
# SYNC2 identity
# --------------------------------------------------------------------------------------------------

SYNC2_EXAMPLE = h("FA FB 1A 02 4D 79 50 33 44 58 00 50 69 6F 6E 65 65 72 00 70 33 64 78 2D 73 68 00 08 3B")


def test_sync2_reply_example() -> None:
    identity = RobotIdentity("MyP3DX", "Pioneer", "p3dx-sh")
    assert encode_identity(identity) == SYNC2_EXAMPLE
    frame = decode_frame(SYNC2_EXAMPLE)
    assert frame.type == SYNC2_REPLY
    assert parse_identity(frame.payload) == identity


def test_identity_without_final_nul_and_with_trailing_bytes() -> None:
    assert parse_identity(b"AMRISim\x00Pioneer\x00p3dx") == RobotIdentity("AMRISim", "Pioneer", "p3dx")
    assert parse_identity(b"a\x00b\x00c\x00junk\x00") == RobotIdentity("a", "b", "c")


@pytest.mark.parametrize("payload", [b"", b"MyP3DX", b"MyP3DX\x00Pioneer"])
def test_identity_with_too_few_strings(payload: bytes) -> None:
    with pytest.raises(PacketError):
        parse_identity(payload)


def test_identity_with_two_terminated_strings_is_rejected() -> None:
    with pytest.raises(PacketError):
        parse_identity(b"MyP3DX\x00Pioneer\x00")


latin1_names = st.text(
    alphabet=st.characters(min_codepoint=1, max_codepoint=255), max_size=30
).filter(lambda s: s == s.strip())


@FAST
@given(latin1_names, latin1_names, latin1_names.filter(bool))
def test_identity_round_trip(name: str, cls: str, sub: str) -> None:
    identity = RobotIdentity(name, cls, sub)
    raw = encode_identity(identity)
    assert parse_identity(decode_frame(raw).payload) == identity


# --------------------------------------------------------------------------------------------------
# ENCODERpac
# --------------------------------------------------------------------------------------------------

def test_encoder_packet_example() -> None:
    raw = encode_encoder(EncoderPacket(1000, -1000))
    # left +1000 = E8 03 00 00, right -1000 = 18 FC FF FF (int32 LE, two's complement here).
    # Checksum: 90E8 + 0300 + 0018 + FCFF = 1_90FF -> 90FF; odd trailing FF: 90FF ^ 00FF = 9000.
    assert raw == h("FA FB 0B 90 E8 03 00 00 18 FC FF FF 90 00")
    frame = decode_frame(raw)
    assert frame.type == ENCODER_PACKET
    assert parse_encoder(frame.payload) == EncoderPacket(1000, -1000)


@FAST
@given(st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1))
def test_encoder_round_trip(left: int, right: int) -> None:
    raw = encode_encoder(EncoderPacket(left, right))
    assert len(raw) == 14
    assert parse_encoder(decode_frame(raw).payload) == EncoderPacket(left, right)


@pytest.mark.parametrize("length", [0, 4, 7])
def test_encoder_too_short(length: int) -> None:
    with pytest.raises(PacketError):
        parse_encoder(bytes(length))


@pytest.mark.parametrize(
    "encode",
    [
        lambda: encode_sip(StandardSip(0, 0, 0, 0, 0, 300, 0, 0, 0, 0)),  # battery byte 300
        lambda: encode_sip(StandardSip(0, 0, 40000, 0, 0, 0, 0, 0, 0, 0)),  # th int16 overflow
        lambda: encode_encoder(EncoderPacket(2**31, 0)),
    ],
    ids=["sip-battery", "sip-th", "encoder"],
)
def test_out_of_range_fields_raise_inside_the_error_tree(encode) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(P3dxError):
        encode()


# --------------------------------------------------------------------------------------------------
# PositionUnwrapper
# --------------------------------------------------------------------------------------------------

def test_unwrapper_first_sip_is_the_origin() -> None:
    assert PositionUnwrapper().update(12345, 678) == (0, 0)


def test_unwrapper_forward_across_the_wrap() -> None:
    u = PositionUnwrapper()
    u.update(32760, 100)
    assert u.update(5, 100) == (13, 0)  # 32760 -> 32767 -> 0 -> 5
    assert u.update(200, 100) == (208, 0)


def test_unwrapper_backward_across_the_wrap() -> None:
    u = PositionUnwrapper()
    u.update(5, 3)
    assert u.update(32760, 32767) == (-13, -4)
    assert u.update(32000, 32767) == (-773, -4)


def test_unwrapper_y_wraps_independently() -> None:
    u = PositionUnwrapper()
    u.update(0, 32700)
    assert u.update(10, 50) == (10, 118)


def test_unwrapper_threshold_is_4096_counts() -> None:
    u = PositionUnwrapper()
    u.update(0, 0)
    assert u.update(4096, 0) == (4096, 0)  # exactly 4096 is a real move
    u = PositionUnwrapper()
    u.update(0, 0)
    assert u.update(4097, 0) == (4097 - 32768, 0)  # more is taken as a wrap backwards


def test_unwrapper_many_turns_forward() -> None:
    u = PositionUnwrapper()
    true_x = 0
    u.update(0, 0)
    for _ in range(100):
        true_x += 4000
        u.update(true_x % 32768, 0)
    assert u.x == true_x == 400000


@FAST
@given(st.integers(0, 0x7FFF), st.integers(0, 0x7FFF),
       st.lists(st.tuples(st.integers(-4096, 4096), st.integers(-4096, 4096)), max_size=60))
def test_unwrapper_recovers_any_walk_with_small_steps(x0: int, y0: int, steps: list[tuple[int, int]]) -> None:
    u = PositionUnwrapper()
    x, y = x0, y0
    assert u.update(x % 32768, y % 32768) == (0, 0)
    for dx, dy in steps:
        x, y = x + dx, y + dy
        assert u.update(x % 32768, y % 32768) == (x - x0, y - y0)
