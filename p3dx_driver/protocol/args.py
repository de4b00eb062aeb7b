"""Command argument encodings (firmware_protocol.md §2): 0x3B positive int, 0x1B negative int, 0x2B string.

Integers travel as sign and magnitude, not two's complement: -300 is ``1B 2C 01``.
"""

from __future__ import annotations

import struct

from p3dx_driver.errors import ConfigError, PacketError

ARG_POSITIVE = 0x3B
ARG_NEGATIVE = 0x1B
ARG_STRING = 0x2B
#: Largest magnitude an int argument can carry.
MAX_INT_ARG = 0x7FFF
#: Longest string argument that fits the 200-byte send limit: 200 - header(3) - command(1) - 2B+length(2) - checksum(2).
#: (ARIA itself accepts up to 199, which the frame limit would then refuse.)
MAX_STRING_ARG = 192

_U16 = struct.Struct("<H")


def encode_int(value: int) -> bytes:
    """Encode a signed integer argument.

    :raises ConfigError: if ``|value|`` exceeds 32767.
    """
    value = int(value)
    if abs(value) > MAX_INT_ARG:
        raise ConfigError(f"integer argument {value} is outside +-{MAX_INT_ARG}")
    kind = ARG_POSITIVE if value >= 0 else ARG_NEGATIVE
    return bytes((kind,)) + _U16.pack(abs(value))


def encode_string(text: bytes, *, nul: bool = False) -> bytes:
    """Encode a string argument: 0x2B, length, bytes (plus a NUL the length does not count, as ARIA does)."""
    if len(text) + (1 if nul else 0) > MAX_STRING_ARG:
        raise ConfigError(f"string argument of {len(text)} bytes{' plus NUL' if nul else ''} exceeds {MAX_STRING_ARG}")
    return bytes((ARG_STRING, len(text))) + bytes(text) + (b"\x00" if nul else b"")


def decode_argument(payload: bytes) -> int | bytes | None:
    """Decode a command's argument: ``None`` for none, an ``int`` or the string's ``bytes``.

    :raises PacketError: for an unknown argument type or a truncated argument.
    """
    if not payload:
        return None
    kind = payload[0]
    if kind in (ARG_POSITIVE, ARG_NEGATIVE):
        if len(payload) < 3:
            raise PacketError("integer argument truncated", payload)
        magnitude = _U16.unpack_from(payload, 1)[0]
        return magnitude if kind == ARG_POSITIVE else -magnitude
    if kind == ARG_STRING:
        if len(payload) < 2 or len(payload) < 2 + payload[1]:
            raise PacketError("string argument truncated", payload)
        return bytes(payload[2 : 2 + payload[1]])
    raise PacketError(f"unknown argument type 0x{kind:02X}", payload)
