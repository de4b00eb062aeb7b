"""Argument encodings, command builders and the robot-side command decoder.

Worked examples: firmware_protocol.md (argument encodings, the VEL2 trap, the driver's start-up
sequence and its ready-made packets), checked against ARIA's ``ArRobotPacket`` and ``ArCommands``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dx_driver.errors import ConfigError, PacketError, ProtocolError
from p3dx_driver.protocol import commands as C
from p3dx_driver.protocol.args import (
    ARG_NEGATIVE,
    ARG_POSITIVE,
    ARG_STRING,
    MAX_INT_ARG,
    MAX_STRING_ARG,
    decode_argument,
    encode_int,
    encode_string,
)
from p3dx_driver.protocol.commands import Command, ReceivedCommand, decode_command, decode_vel2
from p3dx_driver.protocol.framing import MAX_SEND_LENGTH, Frame, FrameDecoder, decode_frame

FAST = settings(max_examples=60, deadline=None)
TTY2 = 42  # not in the Command enum; the fact sheet's string example uses it


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def received(raw: bytes) -> ReceivedCommand:
    return decode_command(decode_frame(raw))


# --------------------------------------------------------------------------------------------------
# Command numbers (fact sheet §4)
# --------------------------------------------------------------------------------------------------

def test_command_numbers_match_the_arcos_table() -> None:
    expected = {
        "PULSE": 0, "OPEN": 1, "CLOSE": 2, "POLLING": 3, "ENABLE": 4, "SETA": 5, "SETV": 6, "SETO": 7,
        "MOVE": 8, "ROTATE": 9, "SETRV": 10, "VEL": 11, "HEAD": 12, "DHEAD": 13, "SAY": 15, "CONFIG": 18,
        "ENCODER": 19, "RVEL": 21, "SETRA": 23, "SONAR": 28, "STOP": 29, "DIGOUT": 30, "VEL2": 32,
        "IOREQUEST": 40, "BUMPSTALL": 44, "HOSTBAUD": 50, "ESTOP": 55, "ESTALL": 56, "GYRO": 58,
    }
    assert {c.name: int(c) for c in Command} == expected
    assert (C.SYNC0, C.SYNC1, C.SYNC2) == (Command.PULSE, Command.OPEN, Command.CLOSE)


def test_hostbaud_index_table() -> None:
    assert C.HOSTBAUD_INDEX == {9600: 0, 19200: 1, 38400: 2, 57600: 3, 115200: 4}


# --------------------------------------------------------------------------------------------------
# Builders against every packet the fact sheet spells out
# --------------------------------------------------------------------------------------------------

DRIVER_SEQUENCE: list[tuple[str, Callable[[], bytes], str]] = [
    # §11 driver sequence, step by step
    ("1 SYNC0", lambda: C.sync(0), "FA FB 03 00 00 00"),
    ("2 SYNC1", lambda: C.sync(1), "FA FB 03 01 00 01"),
    ("3 SYNC2", lambda: C.sync(2), "FA FB 03 02 00 02"),
    ("4 OPEN no arg", lambda: C.command(Command.OPEN), "FA FB 03 01 00 01"),
    ("4 OPEN ARIA form", C.open_connection, "FA FB 06 01 3B 01 00 02 3B"),
    ("5 PULSE", C.pulse, "FA FB 03 00 00 00"),
    ("6 CONFIG", C.request_config, "FA FB 06 12 3B 01 00 13 3B"),
    ("7 SONAR 1", lambda: C.sonar(True), "FA FB 06 1C 3B 01 00 1D 3B"),
    ("7 SONAR 0", lambda: C.sonar(False), "FA FB 06 1C 3B 00 00 1C 3B"),
    ("8 ENABLE 1", lambda: C.enable_motors(True), "FA FB 06 04 3B 01 00 05 3B"),
    ("9 VEL 300", lambda: C.vel(300), "FA FB 06 0B 3B 2C 01 37 3C"),
    ("10 RVEL 20", lambda: C.rvel(20), "FA FB 06 15 3B 14 00 29 3B"),
    ("10 RVEL -20", lambda: C.rvel(-20), "FA FB 06 15 1B 14 00 29 1B"),
    ("12 VEL 0", lambda: C.vel(0), "FA FB 06 0B 3B 00 00 0B 3B"),
    ("12 RVEL 0", lambda: C.rvel(0), "FA FB 06 15 3B 00 00 15 3B"),
    ("12 STOP", C.stop, "FA FB 03 1D 00 1D"),
    ("13 ENABLE 0", lambda: C.enable_motors(False), "FA FB 06 04 3B 00 00 04 3B"),
    ("14 CLOSE no arg", lambda: C.command(Command.CLOSE), "FA FB 03 02 00 02"),
    ("14 CLOSE ARIA form", C.close_connection, "FA FB 06 02 3B 01 00 03 3B"),
    # §11 "Other ready-made packets"
    ("HOSTBAUD 2", lambda: C.hostbaud(38400), "FA FB 06 32 3B 02 00 34 3B"),
    ("HOSTBAUD 4", lambda: C.hostbaud(115200), "FA FB 06 32 3B 04 00 36 3B"),
    ("ENCODER 2", lambda: C.request_encoder(2), "FA FB 06 13 3B 02 00 15 3B"),
    ("ENCODER 0", lambda: C.request_encoder(0), "FA FB 06 13 3B 00 00 13 3B"),
    ("IOREQUEST 2", lambda: C.command(Command.IOREQUEST, 2), "FA FB 06 28 3B 02 00 2A 3B"),
    ("SETO", C.reset_odometry, "FA FB 03 07 00 07"),
    ("ESTOP", C.estop, "FA FB 03 37 00 37"),
    ("SETV 500", lambda: C.set_max_vel(500), "FA FB 06 06 3B F4 01 FA 3C"),
    ("SETA 300", lambda: C.set_accel(300), "FA FB 06 05 3B 2C 01 31 3C"),
    ("SETA -300", lambda: C.set_accel(-300), "FA FB 06 05 1B 2C 01 31 1C"),
    ("SETRV 100", lambda: C.set_max_rotvel(100), "FA FB 06 0A 3B 64 00 6E 3B"),
    ("SETRA 100", lambda: C.set_rot_accel(100), "FA FB 06 17 3B 64 00 7B 3B"),
    ("HEAD 90", lambda: C.head(90), "FA FB 06 0C 3B 5A 00 66 3B"),
    ("DHEAD -45", lambda: C.dhead(-45), "FA FB 06 0D 1B 2D 00 3A 1B"),
    ("MOVE 1000", lambda: C.move(1000), "FA FB 06 08 3B E8 03 F0 3E"),
    ("BUMPSTALL 3", lambda: C.bumpstall(3), "FA FB 06 2C 3B 03 00 2F 3B"),
    ("VEL2 L=5 R=3", lambda: C.vel2(5, 3), "FA FB 06 20 3B 03 05 23 40"),
    ("VEL2 L=-5 R=3", lambda: C.vel2(-5, 3), "FA FB 06 20 1B FD 04 1D 1F"),
    ("TTY2 Hi with NUL", lambda: C.string_command(TTY2, b"Hi", nul=True), "FA FB 08 2A 2B 02 48 69 00 95 73"),
    ("TTY2 Hi no NUL", lambda: C.string_command(TTY2, b"Hi"), "FA FB 07 2A 2B 02 48 69 2C 1A"),
]


@pytest.mark.parametrize(("name", "build", "raw"), DRIVER_SEQUENCE, ids=[d[0] for d in DRIVER_SEQUENCE])
def test_builder_bytes_match_fact_sheet(name: str, build: Callable[[], bytes], raw: str) -> None:
    assert build() == h(raw)


# What the robot side decodes from each of those packets: (number, argument).
DECODED = {
    "FA FB 03 00 00 00": (0, None),
    "FA FB 06 01 3B 01 00 02 3B": (1, 1),
    "FA FB 06 02 3B 01 00 03 3B": (2, 1),
    "FA FB 06 15 1B 14 00 29 1B": (21, -20),
    "FA FB 06 05 1B 2C 01 31 1C": (5, -300),
    "FA FB 06 0D 1B 2D 00 3A 1B": (13, -45),
    "FA FB 06 08 3B E8 03 F0 3E": (8, 1000),
    "FA FB 06 20 1B FD 04 1D 1F": (32, -1277),
    "FA FB 06 20 3B 03 05 23 40": (32, 1283),
    "FA FB 08 2A 2B 02 48 69 00 95 73": (42, b"Hi"),
    "FA FB 07 2A 2B 02 48 69 2C 1A": (42, b"Hi"),
}


@pytest.mark.parametrize(("raw", "expected"), DECODED.items())
def test_decode_command_worked_examples(raw: str, expected: tuple[int, object]) -> None:
    cmd = received(h(raw))
    assert (cmd.number, cmd.arg) == expected


def test_vel2_trap_low_byte_right_high_byte_left() -> None:
    # Reading the raw argument bytes FD 04 as (right, left) would give nonsense; rebuild the short first.
    assert decode_vel2(received(h("FA FB 06 20 1B FD 04 1D 1F")).int_arg) == (-5, 3)
    assert decode_vel2(received(h("FA FB 06 20 3B 03 05 23 40")).int_arg) == (5, 3)


def test_open_close_with_or_without_argument_decode_to_the_same_number() -> None:
    for bare, aria in ((C.command(Command.OPEN), C.open_connection()),
                       (C.command(Command.CLOSE), C.close_connection())):
        a, b = received(bare), received(aria)
        assert a.number == b.number
        assert a.arg is None and a.int_arg == 0
        assert b.arg == 1 and b.int_arg == 1


def test_int_arg_of_a_string_argument_is_zero() -> None:
    assert received(C.string_command(TTY2, b"x")).int_arg == 0


# --------------------------------------------------------------------------------------------------
# Argument encodings
# --------------------------------------------------------------------------------------------------

def test_sign_magnitude_not_twos_complement() -> None:
    assert encode_int(-300) == h("1B 2C 01")
    assert encode_int(300) == h("3B 2C 01")
    assert encode_int(0) == h("3B 00 00")
    assert encode_int(32767) == h("3B FF 7F")
    assert encode_int(-32767) == h("1B FF 7F")


def test_every_int_argument_round_trips() -> None:
    # Exhaustive over the whole representable range (65535 values, well under a second).
    for v in range(-MAX_INT_ARG, MAX_INT_ARG + 1):
        raw = encode_int(v)
        assert raw[0] == (ARG_POSITIVE if v >= 0 else ARG_NEGATIVE)
        assert decode_argument(raw) == v


@pytest.mark.parametrize("value", [32768, -32768, 40000, -100000])
def test_int_argument_out_of_range(value: int) -> None:
    with pytest.raises(ConfigError):
        encode_int(value)


def test_negative_zero_decodes_to_zero() -> None:
    assert decode_argument(h("1B 00 00")) == 0


@FAST
@given(st.integers(0, 255), st.integers(-MAX_INT_ARG, MAX_INT_ARG))
def test_int_command_round_trip(number: int, value: int) -> None:
    raw = C.command(number, value)
    assert len(raw) == 9
    cmd = received(raw)
    assert cmd == ReceivedCommand(number, value)
    assert FrameDecoder().feed(raw) == [decode_frame(raw)]


@FAST
@given(st.integers(0, 255))
def test_no_argument_command_round_trip(number: int) -> None:
    assert received(C.command(number)) == ReceivedCommand(number, None)


# Longest string that fits in a 200-byte packet: 200 - header/count/cmd/checksum(6) - 2B/len(2).
MAX_SENDABLE_STRING = MAX_SEND_LENGTH - 8


@FAST
@given(st.binary(max_size=MAX_SENDABLE_STRING - 1), st.booleans(), st.integers(0, 255))
def test_string_command_round_trip(text: bytes, nul: bool, number: int) -> None:
    raw = C.string_command(number, text, nul=nul)
    assert raw[4] == ARG_STRING and raw[5] == len(text)
    assert len(raw) == 8 + len(text) + nul
    assert received(raw) == ReceivedCommand(number, text)


@FAST
@given(st.binary(max_size=MAX_STRING_ARG), st.booleans())
def test_string_argument_round_trip(text: bytes, nul: bool) -> None:
    raw = encode_string(text, nul=nul)
    assert raw[:2] == bytes((ARG_STRING, len(text)))
    assert raw.endswith(b"\x00") or not nul
    assert decode_argument(raw) == text


def test_string_argument_too_long() -> None:
    with pytest.raises(ConfigError):
        encode_string(b"x" * (MAX_STRING_ARG + 1))


def test_longest_sendable_string() -> None:
    assert len(C.string_command(TTY2, b"x" * MAX_SENDABLE_STRING)) == MAX_SEND_LENGTH


@pytest.mark.parametrize("length", [MAX_SENDABLE_STRING + 1, MAX_SENDABLE_STRING + 7])
def test_too_long_string_command_is_a_config_error(length: int) -> None:
    with pytest.raises(ConfigError):
        C.string_command(TTY2, b"x" * length)


# --------------------------------------------------------------------------------------------------
# VEL2: every encodable (left, right) pair
# --------------------------------------------------------------------------------------------------

def aria_com2bytes(left: int, right: int) -> bytes:
    """ARIA's com2Bytes: the two bytes form a C short, which then goes out sign/magnitude."""
    short = ((left & 0xFF) << 8) | (right & 0xFF)
    short = short - 0x10000 if short & 0x8000 else short
    return C.command(Command.VEL2, short)


def test_vel2_every_pair_round_trips() -> None:
    for left in range(-128, 128):
        for right in range(-128, 128):
            if (left, right) == (-128, 0):
                continue  # 0x8000 = -32768 has no sign/magnitude form
            raw = C.vel2(left, right)
            assert raw == aria_com2bytes(left, right)
            cmd = received(raw)
            assert cmd.number == Command.VEL2
            assert decode_vel2(cmd.int_arg) == (left, right)


def test_vel2_unencodable_pair() -> None:
    with pytest.raises(ConfigError):
        C.vel2(-128, 0)


def test_vel2_divisor() -> None:
    assert C.VEL2_DIVISOR_MM_S == 20


# --------------------------------------------------------------------------------------------------
# Out-of-range builder arguments raise ConfigError
# --------------------------------------------------------------------------------------------------

OUT_OF_RANGE: list[tuple[str, Callable[[], bytes]]] = [
    ("sync 3", lambda: C.sync(3)),
    ("sync -1", lambda: C.sync(-1)),
    ("vel +32768", lambda: C.vel(32768)),
    ("vel -32768", lambda: C.vel(-32768)),
    ("rvel +32768", lambda: C.rvel(32768)),
    ("rvel -32768", lambda: C.rvel(-32768)),
    ("vel2 left 128", lambda: C.vel2(128, 0)),
    ("vel2 left -129", lambda: C.vel2(-129, 0)),
    ("vel2 right 128", lambda: C.vel2(0, 128)),
    ("vel2 right -129", lambda: C.vel2(0, -129)),
    ("setv -1", lambda: C.set_max_vel(-1)),
    ("setv 32768", lambda: C.set_max_vel(32768)),
    ("seta 32768", lambda: C.set_accel(32768)),
    ("seta -32768", lambda: C.set_accel(-32768)),
    ("setrv -1", lambda: C.set_max_rotvel(-1)),
    ("setra -32768", lambda: C.set_rot_accel(-32768)),
    ("move 32768", lambda: C.move(32768)),
    ("head 360", lambda: C.head(360)),
    ("head -1", lambda: C.head(-1)),
    ("dhead -32768", lambda: C.dhead(-32768)),
    ("encoder 3", lambda: C.request_encoder(3)),
    ("encoder -1", lambda: C.request_encoder(-1)),
    ("bumpstall 4", lambda: C.bumpstall(4)),
    ("hostbaud 4800", lambda: C.hostbaud(4800)),
    ("hostbaud index 2", lambda: C.hostbaud(2)),
]


@pytest.mark.parametrize("build", [b for _, b in OUT_OF_RANGE], ids=[n for n, _ in OUT_OF_RANGE])
def test_out_of_range_builder_argument(build: Callable[[], bytes]) -> None:
    with pytest.raises(ConfigError):
        build()


def test_builders_round_fractional_units() -> None:
    assert C.vel(299.6) == C.vel(300)
    assert C.rvel(-19.7) == C.rvel(-20)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_builder_argument_is_a_config_error(value: float) -> None:
    with pytest.raises(ConfigError):
        C.vel(value)


# --------------------------------------------------------------------------------------------------
# decode_command on malformed arguments
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "payload",
    [
        "3B",  # int type byte, no magnitude
        "3B 2C",  # magnitude cut to one byte
        "1B 14",
        "2B",  # string with no length
        "2B 05 48 69",  # string shorter than its length
        "2B FF",
        "07 00 00",  # unknown argument type
    ],
)
def test_decode_command_truncated_or_malformed_argument(payload: str) -> None:
    with pytest.raises(PacketError) as info:
        decode_command(Frame(Command.VEL, h(payload)))
    assert isinstance(info.value, ProtocolError)
    assert "command 11" in str(info.value)


@FAST
@given(st.integers(0, 255), st.integers(-MAX_INT_ARG, MAX_INT_ARG), st.integers(1, 2))
def test_decode_command_any_int_truncation_raises_packet_error(number: int, value: int, cut: int) -> None:
    payload = encode_int(value)[:-cut]
    with pytest.raises(PacketError):
        decode_command(Frame(number, payload))


@FAST
@given(st.integers(0, 255), st.binary(max_size=60))
def test_decode_command_never_raises_outside_the_tree(number: int, payload: bytes) -> None:
    try:
        cmd = decode_command(Frame(number, payload))
    except PacketError:
        return
    assert cmd.number == number
    assert cmd.arg is None or isinstance(cmd.arg, (int, bytes))
