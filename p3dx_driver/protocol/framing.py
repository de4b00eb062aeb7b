"""ARCOS packet framing, identical in both directions (firmware_protocol.md §2).

A packet is ``FA FB N  type/command  payload...  chk_hi chk_lo``, where N counts the bytes after itself,
checksum included. The checksum sums big-endian byte pairs of type+payload modulo 2**16 and XORs a
trailing odd byte into the low byte. Pure functions, no I/O, no clock.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from p3dx_driver.errors import ChecksumError, PacketError, ProtocolError

HEADER = b"\xfa\xfb"
#: Smallest legal byte count: the type/command byte plus the two checksum bytes.
MIN_COUNT = 3
#: Largest byte count the decoder accepts (the count is one byte; ARIA does not bound it further).
MAX_COUNT = 255
#: Largest whole packet we *send* (MobileSim's and p2os's limit; the manual's 204/249 are less safe).
MAX_SEND_LENGTH = 200


def checksum(body: bytes) -> int:
    """ARCOS checksum of ``body`` (type/command byte plus payload, without header and count)."""
    c = 0
    n = len(body)
    for i in range(0, n - 1, 2):
        c = (c + ((body[i] << 8) | body[i + 1])) & 0xFFFF
    if n & 1:
        c ^= body[-1]
    return c


@dataclass(frozen=True, slots=True)
class Frame:
    """One checksum-verified packet: its type (robot to host) or command number (host to robot)."""

    type: int
    payload: bytes

    def encode(self) -> bytes:
        """The packet's bytes on the wire (a received frame may exceed our own send limit)."""
        return _frame(self.type, self.payload)


def encode_frame(type_byte: int, payload: bytes = b"") -> bytes:
    """Frame ``type_byte`` + ``payload`` with header, count and checksum.

    :raises PacketError: if the packet would exceed :data:`MAX_SEND_LENGTH` bytes.
    """
    if len(payload) + 6 > MAX_SEND_LENGTH:
        raise PacketError(f"packet of {len(payload) + 6} bytes exceeds the {MAX_SEND_LENGTH}-byte limit", payload)
    return _frame(type_byte, payload)


def _frame(type_byte: int, payload: bytes) -> bytes:
    body = bytes((type_byte & 0xFF,)) + bytes(payload)
    c = checksum(body)
    return HEADER + bytes((len(body) + 2,)) + body + bytes((c >> 8, c & 0xFF))


def decode_frame(packet: bytes) -> Frame:
    """Decode exactly one whole packet.

    :raises ProtocolError: bad header or length.
    :raises ChecksumError: the checksum does not match.
    """
    if len(packet) < 6 or packet[:2] != HEADER:
        raise ProtocolError("not an ARCOS packet (no FA FB header or too short)", packet)
    count = packet[2]
    if count < MIN_COUNT or len(packet) != count + 3:
        raise ProtocolError(f"byte count {count} does not match packet length {len(packet)}", packet)
    body = packet[3:-2]
    expected = checksum(body)
    actual = (packet[-2] << 8) | packet[-1]
    if expected != actual:
        raise ChecksumError(packet, expected, actual)
    return Frame(body[0], bytes(body[1:]))


class FrameDecoder:
    """Stream decoder: bytes in, verified frames out, whatever the read boundaries.

    It hunts for ``FA FB``, skips junk (such as ARIA's ``WMS2\\r``), and after a bad checksum or an
    impossible count it resumes the hunt one byte after the rejected header, so ``FA FA FB ...`` and a
    packet cut short by the next one both resynchronise on the next good packet. It never raises: each
    rejected frame is counted and the most recent ones kept for diagnostics.
    """

    def __init__(self, keep_errors: int = 16) -> None:
        self._buf = bytearray()
        #: Number of frames rejected (bad checksum or count) since creation.
        self.rejected = 0
        #: Number of bytes discarded while hunting for a header.
        self.junk_bytes = 0
        #: The most recent rejections, newest last.
        self.recent_errors: deque[ProtocolError] = deque(maxlen=keep_errors)

    def feed(self, data: bytes) -> list[Frame]:
        """Add ``data`` and return every complete, verified frame it finishes."""
        buf = self._buf
        buf += data
        frames: list[Frame] = []
        start = 0
        n = len(buf)
        while True:
            i = buf.find(HEADER, start)
            if i < 0:
                keep = n - 1 if n > start and buf[-1] == 0xFA else n
                self.junk_bytes += keep - start
                start = keep
                break
            self.junk_bytes += i - start
            if i + 3 > n:
                start = i
                break
            count = buf[i + 2]
            if count < MIN_COUNT:
                self._reject(ProtocolError(f"impossible byte count {count}", bytes(buf[i : i + 3])))
                start = i + 1
                continue
            end = i + 3 + count
            if end > n:
                start = i
                break
            body = bytes(buf[i + 3 : end - 2])
            actual = (buf[end - 2] << 8) | buf[end - 1]
            expected = checksum(body)
            if expected != actual:
                self._reject(ChecksumError(bytes(buf[i:end]), expected, actual))
                start = i + 1
                continue
            frames.append(Frame(body[0], body[1:]))
            start = end
        del buf[:start]
        return frames

    def reset(self) -> None:
        """Forget any partial packet (after a reconnect or a baud change)."""
        self._buf.clear()

    def _reject(self, error: ProtocolError) -> None:
        self.rejected += 1
        self.recent_errors.append(error)
