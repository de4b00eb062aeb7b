"""CONFIGpac (type 0x20): layout, codec, truncation (fact sheet §6.1)."""

from __future__ import annotations

import struct
from dataclasses import astuple, fields, replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dx_driver.errors import P3dxError
from p3dx_driver.protocol.config import LAYOUT, ConfigPacket, encode_config, parse_config
from p3dx_driver.protocol.framing import FrameDecoder, decode_frame
from p3dx_driver.protocol.sip import CONFIG_PACKET

FAST = settings(max_examples=50, deadline=None)

# Fact sheet §6.1 field kinds, numbered 1..51 (the part a P3-DX client reads), written out from the
# table independently of config.LAYOUT.
FACT_SHEET_KINDS = (
    ["str"] * 3 + ["u8"] + ["u16"] * 5 + ["str"] + ["u8"] * 3 + ["u16"] * 2 + ["u8"] + ["u16"] * 3 + ["u8"]
    + ["u16"] * 16 + ["u8"] * 6 + ["s16"] + ["u8"] * 2 + ["u16"] * 2 + ["str"] + ["u16"] * 2 + ["u8"]
)
# Fields whose position in the table the fact sheet pins down by number.
NUMBERED = {
    1: "robot_class", 2: "subclass", 3: "serial_number", 5: "rot_vel_top_deg_s", 6: "trans_vel_top_mm_s",
    10: "name", 11: "sip_cycle_ms", 12: "host_baud", 16: "rear_sonar", 18: "rev_count", 19: "watchdog_ms",
    25: "rot_vel_max_deg_s", 26: "trans_vel_max_mm_s", 32: "trans_accel_mm_s2", 33: "trans_decel_mm_s2",
    37: "front_bumps", 40: "sonar_cycle_ms", 41: "auto_baud", 42: "gyro_type", 43: "drift_factor",
    46: "ticks_mm", 47: "shutdown_voltage_dv", 48: "firmware_version", 51: "kinematics_delay_ms",
}
_PACK = {"u8": "<B", "u16": "<H", "s16": "<h"}


def independent_encode(values: tuple) -> bytes:  # type: ignore[type-arg]
    """CONFIG payload built straight from the fact-sheet kinds, not from config.LAYOUT."""
    out = b""
    for kind, value in zip(FACT_SHEET_KINDS, values):
        out += value.encode("latin-1") + b"\x00" if kind == "str" else struct.pack(_PACK[kind], value)
    return out


def test_layout_matches_fact_sheet() -> None:
    assert len(LAYOUT) == len(FACT_SHEET_KINDS) == 51
    assert [k for _, k in LAYOUT] == FACT_SHEET_KINDS
    for number, name in NUMBERED.items():
        assert LAYOUT[number - 1][0] == name
    assert tuple(f.name for f in fields(ConfigPacket)) == tuple(n for n, _ in LAYOUT)


def test_p3dx_defaults_fit_and_encode_as_the_fact_sheet_orders_them() -> None:
    cfg = ConfigPacket(serial_number="SIM", name="MyP3DX", firmware_version="S.0")
    raw = encode_config(cfg)
    frame = decode_frame(raw)
    assert frame.type == CONFIG_PACKET == 0x20
    assert len(raw) <= 200
    assert frame.payload == independent_encode(astuple(cfg))
    assert frame.payload.startswith(b"Pioneer\x00p3dx-sh\x00SIM\x00\x00")
    parsed = parse_config(frame.payload)
    assert parsed == cfg
    assert (parsed.sip_cycle_ms, parsed.watchdog_ms, parsed.auto_baud) == (100, 2000, 2)


def test_hand_built_config_payload() -> None:
    # A packet assembled field by field: key values a driver reads, everything else distinct.
    values = []
    for i, kind in enumerate(FACT_SHEET_KINDS, start=1):
        values.append(f"s{i}" if kind == "str" else (-i if kind == "s16" else i))
    values[0], values[1], values[9] = "Pioneer", "p3dx", "robbie"
    values[10], values[18], values[40], values[45] = 50, 1500, 2, 131
    cfg = parse_config(independent_encode(tuple(values)))
    assert cfg.robot_class == "Pioneer" and cfg.subclass == "p3dx" and cfg.name == "robbie"
    assert cfg.sip_cycle_ms == 50 and cfg.watchdog_ms == 1500 and cfg.auto_baud == 2 and cfg.ticks_mm == 131
    assert cfg.drift_factor == -43
    assert cfg.firmware_version == "s48"
    assert astuple(cfg) == tuple(values)


def test_empty_config_reads_as_zeros() -> None:
    cfg = parse_config(b"")
    for (name, kind), value in zip(LAYOUT, astuple(cfg)):
        assert value == ("" if kind == "str" else 0), name


def test_trailing_fields_past_kinematics_delay_are_ignored() -> None:
    cfg = ConfigPacket(name="x")
    payload = decode_frame(encode_config(cfg)).payload
    # MobileSim goes on to LatVelTop ... PowerbotChargeThreshold (fields 52-57, u16 each).
    assert parse_config(payload + struct.pack("<6H", 1, 2, 3, 4, 5, 6)) == cfg


# --------------------------------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------------------------------

_STRATEGY = {
    "str": st.text(alphabet=st.characters(min_codepoint=1, max_codepoint=255), max_size=12),
    "u8": st.integers(0, 0xFF),
    "u16": st.integers(0, 0xFFFF),
    "s16": st.integers(-0x8000, 0x7FFF),
}
configs = st.builds(ConfigPacket, *[_STRATEGY[kind] for _, kind in LAYOUT])


@FAST
@given(configs)
def test_config_round_trip(cfg: ConfigPacket) -> None:
    raw = encode_config(cfg)
    assert len(raw) <= 200
    frames = FrameDecoder().feed(raw)
    assert len(frames) == 1 and frames[0].type == CONFIG_PACKET
    assert frames[0].payload == independent_encode(astuple(cfg))
    assert parse_config(frames[0].payload) == cfg


def _spans(cfg: ConfigPacket) -> list[tuple[int, int]]:
    """(start, end) payload offsets of each field, end including a string's NUL."""
    spans, pos = [], 0
    for (_, kind), value in zip(LAYOUT, astuple(cfg)):
        size = len(value.encode("latin-1")) + 1 if kind == "str" else struct.calcsize(_PACK[kind])
        spans.append((pos, pos + size))
        pos += size
    return spans


@FAST
@given(configs, st.data())
def test_config_truncated_anywhere(cfg: ConfigPacket, data: st.DataObject) -> None:
    """ARIA's rule: a field past the end reads as 0 / ""; a field wholly present reads back exactly."""
    payload = decode_frame(encode_config(cfg)).payload
    cut = data.draw(st.integers(0, len(payload)))
    got = astuple(parse_config(payload[:cut]))
    for (name, kind), (start, end), want, value in zip(LAYOUT, _spans(cfg), astuple(cfg), got):
        if end <= cut or (kind == "str" and end - 1 <= cut):  # a string cut just before its NUL is whole
            assert value == want, name
        elif start >= cut:
            assert value == ("" if kind == "str" else 0), name
        elif kind == "str":
            assert value == want[: cut - start], name  # partly present string: what is there
        else:
            assert value == 0, name  # a partly present number is not read


@FAST
@given(st.binary(max_size=200))
def test_parse_config_of_garbage_never_raises(payload: bytes) -> None:
    cfg = parse_config(payload)
    assert isinstance(cfg, ConfigPacket)


def test_out_of_range_config_field_raises_inside_the_error_tree() -> None:
    with pytest.raises(P3dxError):
        encode_config(replace(ConfigPacket(), sip_cycle_ms=300))
