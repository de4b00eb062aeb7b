"""Hokuyo SCIP 2.0 (URG-04LX, UTM-30LX): pure codecs for the host and the device side.

SCIP is line-based ASCII: a command line, then a reply of echo, status+checksum, optional data lines each
ending in a checksum character, and an empty line. The driver encodes commands and decodes replies; an
emulated scanner decodes commands and encodes replies with the same helpers, so both agree by
construction. Facts: Hokuyo, *Communication Protocol Specification For SCIP2.0 Standard* and the URG
library (``urg_library``) sources.

Steps count counter-clockwise from the scanner's back (REP-103 angle = (step - AFRT) * 2 pi / ARES).
Values below DMIN are error codes, never distances: they become ``+inf``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from p3dx_driver.errors import ChecksumError, PacketError, ProtocolError
from p3dx_driver.lasers.scan import Scan

LF = b"\n"
BLOCK_CHARS = 64
STATUS_OK = "00"
STATUS_SCAN = "99"
_TAG = re.compile(r"^[A-Za-z0-9 ._+@]{0,16}$")


# ---------------------------------------------------------------------------------------------- encodings
def checksum(payload: bytes) -> int:
    """SCIP line checksum: (sum of the bytes & 0x3F) + 0x30, as a byte value."""
    return (sum(payload) & 0x3F) + 0x30


def encode_value(value: int, width: int) -> bytes:
    """One integer as ``width`` characters of 6 bits each, MSB first, + 0x30 (1234 -> ``CB``)."""
    if not 0 <= value < 1 << (6 * width):
        raise PacketError(f"{value} does not fit {width} SCIP characters")
    return bytes(((value >> (6 * (width - 1 - i))) & 0x3F) + 0x30 for i in range(width))


def decode_value(chars: bytes) -> int:
    """Inverse of :func:`encode_value` for a 2-, 3- or 4-character field."""
    value = 0
    for c in chars:
        if not 0x30 <= c < 0x70:
            raise PacketError(f"byte 0x{c:02X} is not a SCIP data character", bytes(chars))
        value = (value << 6) | (c - 0x30)
    return value


def encode_values(values: np.ndarray, width: int) -> bytes:
    """Vectorised :func:`encode_value` for a whole scan."""
    v = np.asarray(values, dtype=np.int64)
    if v.size and (v.min() < 0 or v.max() >= 1 << (6 * width)):
        raise PacketError(f"scan value out of range for {width}-character encoding")
    shifts = 6 * np.arange(width - 1, -1, -1)
    return (((v[:, None] >> shifts) & 0x3F) + 0x30).astype(np.uint8).tobytes()


def decode_values(data: bytes, width: int) -> np.ndarray:
    """Vectorised :func:`decode_value`: concatenated block payloads -> int64 array."""
    if len(data) % width:
        raise PacketError(f"{len(data)} data characters are not a multiple of {width}", data)
    raw = np.frombuffer(data, dtype=np.uint8).astype(np.int64) - 0x30
    if raw.size and (raw.min() < 0 or raw.max() > 0x3F):
        raise PacketError("scan data holds a byte outside the SCIP character range", data)
    digits = raw.reshape(-1, width)
    shifts = 6 * np.arange(width - 1, -1, -1)
    return (digits << shifts).sum(axis=1)


def data_lines(payload: bytes) -> list[bytes]:
    """Cut encoded data into 64-character blocks, each a line with its checksum (no LF)."""
    blocks = [payload[i : i + BLOCK_CHARS] for i in range(0, len(payload), BLOCK_CHARS)]
    return [b + bytes((checksum(b),)) for b in blocks]


def checked_payload(line: bytes) -> bytes:
    """A reply line without its checksum character.

    ``KEY:value;C`` info lines are summed without the ``;`` by the spec but with it by some firmware;
    both are accepted, as urg_c does. :raises ChecksumError: neither convention matches.
    """
    if not line:
        raise PacketError("empty SCIP line where a checksummed line was due")
    body, got = line[:-1], line[-1]
    if checksum(body) == got:
        return body
    if body.endswith(b";") and checksum(body[:-1]) == got:
        return body
    raise ChecksumError(line, checksum(body), got)


# ---------------------------------------------------------------------------------------------- commands
@dataclass(frozen=True)
class Command:
    """A command line: two letters (or ``SCIP2.0``), fixed-width decimal parameters, optional tag."""

    name: str
    params: str = ""
    tag: str = ""

    def encode(self) -> bytes:
        if not _TAG.match(self.tag):
            raise PacketError(f"SCIP tag {self.tag!r} is longer than 16 or has invalid characters")
        return (self.name + self.params + (";" + self.tag if self.tag else "")).encode("ascii") + LF

    @classmethod
    def decode(cls, line: bytes) -> Command:
        """Split a command line (no terminator) into name, parameters and tag."""
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            raise PacketError("SCIP command is not ASCII", line) from None
        text, _, tag = text.partition(";")
        if text.startswith("SCIP"):
            return cls(text, "", tag)
        if len(text) < 2 or not text[:2].isalpha():
            raise PacketError(f"not a SCIP command: {text!r}", line)
        return cls(text[:2], text[2:], tag)


def version() -> Command:
    return Command("VV")


def parameters() -> Command:
    return Command("PP")


def status_info() -> Command:
    return Command("II")


def laser_on() -> Command:
    return Command("BM")


def quit_() -> Command:
    """QT: laser off, stops MD/MS streaming."""
    return Command("QT")


def reset() -> Command:
    return Command("RS")


def continuous_scan(
    start: int, end: int, cluster: int = 1, interval: int = 0, count: int = 0, *, three_char: bool = True, tag: str = ""
) -> Command:
    """MD (3-char values) or MS (2-char) streaming; ``count`` 0 = until QT."""
    if not (0 <= start <= end <= 9999 and 0 <= cluster <= 99 and 0 <= interval <= 9 and 0 <= count <= 99):
        raise PacketError(f"MD/MS parameters out of range: {start} {end} {cluster} {interval} {count}")
    return Command("MD" if three_char else "MS", f"{start:04d}{end:04d}{cluster:02d}{interval:01d}{count:02d}", tag)


def single_scan(start: int, end: int, cluster: int = 1, *, three_char: bool = True, tag: str = "") -> Command:
    """GD (3-char values) or GS (2-char): one scan, laser must be on (BM)."""
    if not (0 <= start <= end <= 9999 and 0 <= cluster <= 99):
        raise PacketError(f"GD/GS parameters out of range: {start} {end} {cluster}")
    return Command("GD" if three_char else "GS", f"{start:04d}{end:04d}{cluster:02d}", tag)


@dataclass(frozen=True)
class ScanRequest:
    """The scan geometry named by an MD/MS/GD/GS command or its echo."""

    name: str
    start: int
    end: int
    cluster: int
    interval: int = 0
    count: int = 0

    @property
    def width(self) -> int:
        """Characters per value: 3 for MD/GD, 2 for MS/GS."""
        return 3 if self.name in ("MD", "GD") else 2

    @property
    def n_values(self) -> int:
        return (self.end - self.start) // max(self.cluster, 1) + 1

    @classmethod
    def from_command(cls, command: Command) -> ScanRequest:
        p = command.params
        try:
            if command.name in ("MD", "MS") and len(p) == 13:
                return cls(command.name, int(p[0:4]), int(p[4:8]), int(p[8:10]), int(p[10]), int(p[11:13]))
            if command.name in ("GD", "GS") and len(p) == 10:
                return cls(command.name, int(p[0:4]), int(p[4:8]), int(p[8:10]))
        except ValueError:
            pass
        raise PacketError(f"not a scan command: {command.name}{p}")


class CommandDecoder:
    """Device side: host bytes in, :class:`Command` lines out; LF, CR or CRLF end a command."""

    def __init__(self) -> None:
        self._buf = bytearray()
        #: Lines that were not commands.
        self.rejected = 0

    def feed(self, data: bytes) -> list[Command]:
        self._buf += data
        out: list[Command] = []
        while True:
            ends = [i for i in (self._buf.find(b"\n"), self._buf.find(b"\r")) if i >= 0]
            if not ends:
                return out
            end = min(ends)
            line = bytes(self._buf[:end])
            del self._buf[: end + 1]
            if not line:
                continue
            try:
                out.append(Command.decode(line))
            except ProtocolError:
                self.rejected += 1


# ---------------------------------------------------------------------------------------------- replies
@dataclass(frozen=True)
class Reply:
    """One reply: echo line, two-character status, data line payloads (checksums verified and removed)."""

    echo: bytes
    status: str
    lines: tuple[bytes, ...] = ()

    @property
    def command(self) -> Command:
        return Command.decode(self.echo)

    def encode(self) -> bytes:
        """Device side: echo, status + sum, the given payload lines + sums, blank line."""
        status = self.status.encode("ascii")
        body = [self.echo, status + bytes((checksum(status),))]
        body += [p + bytes((checksum(p),)) for p in self.lines]
        return LF.join(body) + LF + LF

    @classmethod
    def decode(cls, message: bytes) -> Reply:
        """Parse one reply (the bytes before its blank line). :raises ProtocolError: bad status or sum."""
        rows = [r[:-1] if r.endswith(b"\r") else r for r in message.split(LF)]
        if len(rows) < 2:
            raise PacketError("SCIP reply lacks a status line", message)
        echo, status_line = rows[0], rows[1]
        if len(status_line) != 3:
            raise PacketError(f"SCIP status line {status_line!r} is not 2 characters + sum", message)
        status = checked_payload(status_line).decode("ascii", "replace")
        return cls(echo, status, tuple(checked_payload(r) for r in rows[2:]))


class ReplyDecoder:
    """Host side: bytes in, complete :class:`Reply` objects out, across any split of the reads.

    A reply ends at an empty line. One that fails its checksums or framing is dropped and counted in
    :attr:`rejected` (its error kept in :attr:`last_error`): the next blank line resynchronises.
    """

    def __init__(self, max_reply: int = 64 * 1024) -> None:
        self._buf = bytearray()
        self._max = max_reply
        self.rejected = 0
        self.last_error: ProtocolError | None = None

    def feed(self, data: bytes) -> list[Reply]:
        self._buf += data
        out: list[Reply] = []
        while True:
            self._skip_blank_lines()
            end = self._buf.find(b"\n\n")
            if end < 0:
                if len(self._buf) > self._max:
                    self._reject(PacketError("SCIP reply longer than the limit without a blank line"))
                    self._buf.clear()
                return out
            message = bytes(self._buf[:end])
            del self._buf[: end + 2]
            try:
                out.append(Reply.decode(message))
            except ProtocolError as exc:
                self._reject(exc)

    def _skip_blank_lines(self) -> None:
        n = 0
        while n < len(self._buf) and self._buf[n] in (0x0A, 0x0D):
            n += 1
        del self._buf[:n]

    def _reject(self, exc: ProtocolError) -> None:
        self.rejected += 1
        self.last_error = exc


def info_reply(echo: bytes, fields: dict[str, str]) -> bytes:
    """Device side: a VV/PP/II reply, status 00, each field a ``KEY:value;`` line (the sum skips ``;``)."""
    status = STATUS_OK.encode("ascii")
    rows = [echo, status + bytes((checksum(status),))]
    for key, value in fields.items():
        payload = f"{key}:{value}".encode("ascii")
        rows.append(payload + b";" + bytes((checksum(payload),)))
    return LF.join(rows) + LF + LF


def parse_info(reply: Reply) -> dict[str, str]:
    """``KEY:value;`` lines of a VV/PP/II reply as a dict."""
    out: dict[str, str] = {}
    for line in reply.lines:
        text = line.decode("ascii", "replace").rstrip(";")
        key, sep, value = text.partition(":")
        if not sep:
            raise PacketError(f"SCIP info line {text!r} lacks ':'", line)
        out[key] = value
    return out


def scan_reply(request: ScanRequest, echo: bytes, status: str, timestamp_ms: int, values: np.ndarray) -> bytes:
    """Device side: one scan message (echo, status, 4-char timestamp, 64-char blocks, blank line)."""
    stamp = encode_value(timestamp_ms & 0xFFFFFF, 4)
    blocks = data_lines(encode_values(values, request.width))
    status_b = status.encode("ascii")
    rows = [echo, status_b + bytes((checksum(status_b),)), stamp + bytes((checksum(stamp),)), *blocks]
    return LF.join(rows) + LF + LF


@dataclass(frozen=True, eq=False)
class ScanData:
    """Decoded scan message: its geometry, sensor time (ms, 24-bit, wraps) and raw values (mm or codes)."""

    request: ScanRequest
    timestamp_ms: int
    values: np.ndarray


def parse_scan(reply: Reply) -> ScanData:
    """The data of an MD/MS/GD/GS reply with status 00 (one-shot) or 99 (stream).

    :raises PacketError: not a scan reply, an error status, or the wrong number of values.
    """
    request = ScanRequest.from_command(reply.command)
    if reply.status != (STATUS_SCAN if request.name in ("MD", "MS") else STATUS_OK):
        raise PacketError(f"{request.name} reply status {reply.status!r}", reply.echo)
    if not reply.lines or len(reply.lines[0]) != 4:
        raise PacketError("scan reply lacks its 4-character timestamp", reply.echo)
    values = decode_values(b"".join(reply.lines[1:]), request.width)
    if values.size != request.n_values:
        raise PacketError(f"scan holds {values.size} values, the request asked for {request.n_values}")
    return ScanData(request, decode_value(reply.lines[0]), values)


# ---------------------------------------------------------------------------------------------- models
@dataclass(frozen=True)
class SensorParams:
    """The PP block: model, range limits (mm), steps per turn, first/last/front step, motor rpm."""

    model: str
    dmin_mm: int
    dmax_mm: int
    ares: int
    amin: int
    amax: int
    afrt: int
    scan_rpm: int

    def step_angle(self, step: np.ndarray | int) -> np.ndarray:
        """REP-103 angle (rad) of a step."""
        return (np.asarray(step, dtype=np.float64) - self.afrt) * (2 * math.pi / self.ares)

    @property
    def scan_time(self) -> float:
        """Seconds per revolution."""
        return 60.0 / self.scan_rpm

    def pp_fields(self) -> dict[str, str]:
        return {
            "MODL": self.model,
            "DMIN": str(self.dmin_mm),
            "DMAX": str(self.dmax_mm),
            "ARES": str(self.ares),
            "AMIN": str(self.amin),
            "AMAX": str(self.amax),
            "AFRT": str(self.afrt),
            "SCAN": str(self.scan_rpm),
        }

    @classmethod
    def from_pp(cls, fields: dict[str, str]) -> SensorParams:
        try:
            return cls(
                fields["MODL"],
                *(int(fields[k]) for k in ("DMIN", "DMAX", "ARES", "AMIN", "AMAX", "AFRT", "SCAN")),
            )
        except (KeyError, ValueError) as exc:
            raise PacketError(f"PP reply incomplete or non-numeric ({exc})") from None


#: PP values from the spec (fact sheet 2.3 / 7; checksums verified there).
URG_04LX = SensorParams("URG-04LX(Hokuyo Automatic Co.,Ltd.)", 20, 5600, 1024, 44, 725, 384, 600)
#: The -EW PP block from the fact sheet; the USB UTM-30LX is assumed to report the same geometry.
UTM_30LX = SensorParams("UTM-30LX-EW", 23, 60000, 1440, 0, 1080, 540, 2400)


def to_scan(data: ScanData, params: SensorParams, *, stamp: float) -> Scan:
    """A :class:`Scan` in metres: every value below DMIN (an error code) becomes ``+inf``.

    Beam k sits at the angle of its cluster's first step (hokuyo_node's convention), and was measured
    as the mirror passed that step: ``stamp`` is the first requested step's time.
    """
    req = data.request
    steps = req.start + np.arange(req.n_values) * max(req.cluster, 1)
    ranges = np.where(data.values >= params.dmin_mm, data.values / 1000.0, np.inf)
    return Scan(
        stamp,
        params.step_angle(steps),
        ranges,
        params.dmin_mm / 1000.0,
        params.dmax_mm / 1000.0,
        scan_time=params.scan_time,
        beam_times=(steps - req.start) / params.ares * params.scan_time,
    )
