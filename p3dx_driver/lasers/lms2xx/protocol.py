"""SICK LMS200 / LMS291 (LMS2xx) serial telegrams: framing, CRC, the commands a driver sends, and the
measured-values telegram. Pure functions and a stream decoder; no I/O.

A telegram is ``STX (02) | address | length (u16 LE) | command or reply code | data [| status] | CRC (u16
LE)``. The host addresses the scanner as 0x00; the scanner answers from 0x80 + its address with a reply
code of command + 0x80 and a status byte after the data. The length counts the bytes from the code to the
end of the data (and the status byte in a reply). The CRC is SICK's own (:func:`crc16`), over everything
from STX to the last byte before it. Sources: SICK's LMS2xx telegram listing as quoted in ARIA
(``ArLMS2xxPacket.cpp``, ``ArLMS2xx.cpp``), sicktoolbox (``SickLMS2xx.cc``) and gearbox (``sickdefines.h``);
docs/lasers.md gives the facts in one place.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from p3dx_driver.errors import ConfigError, PacketError

STX = 0x02
#: The address a host writes to (the default LMS address), and the one a scanner at it replies from.
LMS_ADDRESS = 0x00
REPLY_ADDRESS = 0x80
#: Longest telegram either side sends (sicktoolbox, gearbox: 812 bytes).
MAX_TELEGRAM = 812
#: A lone acknowledge / not-acknowledge byte may come before a reply.
ACK, NAK = 0x06, 0x15

# Command codes (replies are code + 0x80).
RESET = 0x10
SET_MODE = 0x20
REQUEST_VALUES = 0x30
REQUEST_STATUS = 0x31
SET_VARIANT = 0x3B
WRITE_CONFIG = 0x77
#: Reply codes the client waits for.
REPLY_RESET, REPLY_POWER_ON = 0x91, 0x90
REPLY_MODE, REPLY_VALUES, REPLY_STATUS, REPLY_VARIANT, REPLY_CONFIG = 0xA0, 0xB0, 0xB1, 0xBB, 0xF7
REPLY_BAD_COMMAND = 0x92

# SET_MODE operating modes.
MODE_INSTALLATION = 0x00  # needs the password
MODE_STREAM = 0x24  # all values, continuously
MODE_ON_REQUEST = 0x25  # the power-on default
#: SET_MODE baud-rate codes: the scanner acknowledges at the old rate, then changes.
BAUD_CODES = {38400: 0x40, 19200: 0x41, 9600: 0x42, 500000: 0x48}
POWER_ON_BAUD = 9600
PASSWORD = b"SICK_LMS"
#: Measuring mode 0x05: 15 distance bits (32.767 m in mm) and one reflector bit (ARIA's default, 1 bit).
MEASURING_MODE_32M = 0x05
UNITS_MM = 1
#: Bytes in a WRITE_CONFIG block (ARIA sends 32).
CONFIG_BYTES = 32
#: The distance bits of a value in the 32 m modes; values at the very top are error codes (no echo,
#: dazzle...), which ARIA and sicktoolbox treat as invalid.
DISTANCE_MASK_32M = 0x7FFF
FIRST_ERROR_CODE_32M = 0x7FF7

_U16 = struct.Struct("<H")


def crc16(data: bytes) -> int:
    """SICK's CRC-16 (generator 0x8005, shifted before it XORs the word of the previous and this byte);
    not the table-driven CRC-16 of the same polynomial. ``02 00 02 00 20 24`` gives 0x0834."""
    crc, prev = 0, 0
    for b in data:
        crc = (((crc & 0x7FFF) << 1) ^ 0x8005) if crc & 0x8000 else ((crc << 1) & 0xFFFF)
        crc ^= b | (prev << 8)
        prev = b
    return crc & 0xFFFF


def encode_request(code: int, data: bytes = b"", address: int = LMS_ADDRESS) -> bytes:
    """A host-to-scanner telegram."""
    body = bytes((STX, address)) + _U16.pack(1 + len(data)) + bytes((code,)) + bytes(data)
    return body + _U16.pack(crc16(body))


def encode_reply(code: int, data: bytes = b"", status: int = 0, address: int = LMS_ADDRESS) -> bytes:
    """A scanner-to-host telegram (the emulator's side): code, data, then the status byte."""
    body = bytes((STX, REPLY_ADDRESS | address)) + _U16.pack(2 + len(data)) + bytes((code,)) + bytes(data) + bytes((status,))
    return body + _U16.pack(crc16(body))


@dataclass(frozen=True, slots=True)
class Telegram:
    """One decoded telegram. ``status`` is None for a host request (which has none)."""

    address: int
    code: int
    data: bytes
    status: int | None = None


class TelegramDecoder:
    """Bytes in, whole telegrams out, resynchronising on the next STX after any damage.

    :param replies: True to decode what a scanner sends (address 0x80-0x87, a status byte), False for
        what a host sends (address 0x00-0x07).
    :ivar corrupt: telegrams dropped for a bad CRC or an impossible length.
    """

    def __init__(self, *, replies: bool = True) -> None:
        self.replies = replies
        self._buf = bytearray()
        self.corrupt = 0
        self.acks = 0

    def reset(self) -> None:
        self._buf.clear()

    def feed(self, data: bytes) -> list[Telegram]:
        self._buf += data
        out: list[Telegram] = []
        buf = self._buf
        while True:
            start = buf.find(STX)
            if start < 0:
                self.acks += buf.count(ACK) + buf.count(NAK)
                buf.clear()
                break
            if start:
                self.acks += buf[:start].count(ACK) + buf[:start].count(NAK)
                del buf[:start]
            if len(buf) < 4:
                break
            address, length = buf[1], _U16.unpack_from(buf, 2)[0]
            want_reply = address & 0xF8 == REPLY_ADDRESS
            if want_reply != self.replies or address & 0x78 or not (1 + (1 if self.replies else 0)) <= length \
                    or length + 6 > MAX_TELEGRAM:
                del buf[:1]  # not a telegram start after all
                continue
            total = 4 + length + 2
            if len(buf) < total:
                break
            frame = bytes(buf[:total])
            if _U16.unpack_from(frame, total - 2)[0] != crc16(frame[:-2]):
                self.corrupt += 1
                del buf[:1]
                continue
            del buf[:total]
            body = frame[4:-2]
            if self.replies:
                out.append(Telegram(address, body[0], body[1:-1], body[-1]))
            else:
                out.append(Telegram(address, body[0], body[1:]))
        return out


# ---------------------------------------------------------------------------------------------- requests
def set_mode(mode: int) -> bytes:
    """SET_MODE: stream, on request, or a baud-rate code (installation mode: :func:`installation_mode`)."""
    return encode_request(SET_MODE, bytes((mode,)))


def installation_mode() -> bytes:
    """SET_MODE 0x00 with the password, which configuration writes need."""
    return encode_request(SET_MODE, bytes((MODE_INSTALLATION,)) + PASSWORD)


def switch_baud(baud: int) -> bytes:
    if baud not in BAUD_CODES:
        raise ConfigError(f"an LMS2xx runs at {', '.join(map(str, sorted(BAUD_CODES)))} baud, not {baud}")
    return set_mode(BAUD_CODES[baud])


def set_variant(angle_deg: int, resolution_deg: float) -> bytes:
    """SET_VARIANT: field of view (100 or 180 deg) and resolution (1, 0.5 or 0.25 deg)."""
    res = round(resolution_deg * 100)
    if angle_deg not in (100, 180) or res not in (100, 50, 25) or (angle_deg == 180 and res == 25):
        raise ConfigError(f"an LMS2xx scans 180 deg at 1 or 0.5 deg, or 100 deg at 1, 0.5 or 0.25 deg; "
                          f"not {angle_deg} deg at {resolution_deg} deg")
    return encode_request(SET_VARIANT, _U16.pack(angle_deg) + _U16.pack(res))


def write_config(measuring_mode: int = MEASURING_MODE_32M, units: int = UNITS_MM) -> bytes:
    """WRITE_CONFIG: blanking 0, sensitivity 70 (ARIA's values), the measuring mode and the units at data
    offsets 5 and 6; the rest of the block zero."""
    block = bytearray(CONFIG_BYTES)
    block[2] = 70
    block[5], block[6] = measuring_mode, units
    return encode_request(WRITE_CONFIG, bytes(block))


def request_status() -> bytes:
    return encode_request(REQUEST_STATUS)


def reset() -> bytes:
    return encode_request(RESET)


# ---------------------------------------------------------------------------------------------- replies
@dataclass(frozen=True, slots=True)
class MeasuredValues:
    """The data of a measured-values telegram (0xB0).

    :ivar values: the raw values, flag bits included.
    :ivar units_mm: True for mm (bits 14-15 of the count word 01), False for cm (00).
    :ivar partial_index: which interlaced partial scan this is (0-3), when :attr:`partial`.
    """

    values: tuple[int, ...]
    units_mm: bool
    partial: bool = False
    partial_index: int = 0

    def distances_mm(self) -> list[int | None]:
        """Each value's distance in mm (32 m modes), None for an error code (no echo, dazzle) or 0."""
        scale = 1 if self.units_mm else 10
        out: list[int | None] = []
        for v in self.values:
            d = v & DISTANCE_MASK_32M
            out.append(None if d == 0 or d >= FIRST_ERROR_CODE_32M else d * scale)
        return out


def parse_values(data: bytes) -> MeasuredValues:
    """A 0xB0 telegram's data (the status byte already split off).

    :raises PacketError: truncated, or in units other than mm and cm.
    """
    if len(data) < 2:
        raise PacketError("LMS measured-values telegram without its count word", data)
    word = _U16.unpack_from(data, 0)[0]
    n, units = word & 0x3FF, word >> 14
    if len(data) < 2 + 2 * n:
        raise PacketError(f"LMS telegram announces {n} values but carries {(len(data) - 2) // 2}", data)
    if units not in (0, 1):
        raise PacketError(f"LMS values in unit code {units}, neither cm nor mm", data)
    values = struct.unpack_from(f"<{n}H", data, 2)
    return MeasuredValues(values, units == 1, bool(word >> 13 & 1), word >> 11 & 3)


def encode_values(values: list[int], *, units_mm: bool = True) -> bytes:
    """The data of a 0xB0 telegram (the emulator's side)."""
    if len(values) > 0x3FF:
        raise ConfigError(f"{len(values)} values do not fit a measured-values telegram")
    word = len(values) | ((1 if units_mm else 0) << 14)
    return _U16.pack(word) + struct.pack(f"<{len(values)}H", *values)


def telegram_length(n_data: int) -> int:
    """Bytes of a reply telegram with ``n_data`` data bytes: STX, address, length, code, data, status, CRC."""
    return 4 + 1 + n_data + 1 + 2


def telegram_seconds(n_bytes: int, baud: int) -> float:
    """How long ``n_bytes`` take on the line (start bit, 8 data bits, stop bit)."""
    return n_bytes * 10.0 / baud


#: The mirror turns at 75 Hz; a 180 deg field is swept in half a turn.
MIRROR_HZ = 75.0


def beam_geometry(angle_deg: int, resolution_deg: float) -> tuple[list[float], list[float]]:
    """(bearing deg, time after the first beam s) of each value of a scan, in the telegram's order.

    The first value lies at -angle/2 (the scanner's right), the bearings step by the resolution. One
    turn of the mirror measures 1 deg apart; a 0.5 deg (or 0.25 deg) scan is interlaced from 2 (or 4)
    turns, each offset by a fraction of a degree, so neighbouring values were taken a turn apart.
    """
    turns = round(1.0 / resolution_deg)
    n = round(angle_deg / resolution_deg) + 1
    period = 1.0 / MIRROR_HZ
    bearings, times = [], []
    for j in range(n):
        bearing = -angle_deg / 2.0 + j * resolution_deg
        turn = j % turns
        within = (bearing + angle_deg / 2.0) / 360.0  # how far the mirror has turned from the first bearing
        bearings.append(bearing)
        times.append(turn * period + within * period)
    return bearings, times
