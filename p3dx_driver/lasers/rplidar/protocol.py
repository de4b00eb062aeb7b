"""Slamtec RPLIDAR serial protocol (A1/A2/A3/S1): pure codecs for the host and the device side.

The host side (driver) encodes requests and decodes the response stream; the device side (emulator)
decodes requests and encodes responses with the same tables, so the two cannot drift apart. Wire units
live here only, named in the fields (``angle_q6`` = degrees x 64, ``distance_q2`` = mm x 4); the one
conversion to SI is :func:`to_scan`. Facts: Slamtec, *RPLIDAR Interface Protocol and Application Notes*
(LR001) and the Slamtec ``rplidar_sdk`` sources.

Raw RPLIDAR angles run clockwise from the sensor's 0 mark; a :class:`Scan` is REP-103, counter-clockwise,
so its angle is the negated raw angle. A distance of 0 means no return and becomes ``+inf``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from p3dx_driver.errors import ChecksumError, PacketError, ProtocolError
from p3dx_driver.lasers.scan import Scan

SYNC = 0xA5
DESCRIPTOR_SYNC = b"\xa5\x5a"
DESCRIPTOR_LEN = 7
NODE_LEN = 5
CAPSULE_LEN = 84
CABINS_PER_CAPSULE = 16
INFO_LEN, HEALTH_LEN, SAMPLERATE_LEN = 20, 3, 4
MAX_MOTOR_PWM, DEFAULT_MOTOR_PWM = 1023, 660
#: Fixed quality the SDK gives express samples that carry a distance (0x2F << 2, as a 6-bit value).
EXPRESS_QUALITY = 0x2F


class Command(IntEnum):
    """Request codes (``A5 <cmd>``); codes with bit 0x80 carry ``<size> <payload> <xor>``."""

    STOP = 0x25
    RESET = 0x40
    SCAN = 0x20
    FORCE_SCAN = 0x21
    GET_INFO = 0x50
    GET_HEALTH = 0x52
    GET_SAMPLERATE = 0x59
    EXPRESS_SCAN = 0x82
    SET_MOTOR_PWM = 0xF0
    GET_ACC_BOARD_FLAG = 0xFF
    MOTOR_SPEED_CTRL = 0xA8


class AnswerType(IntEnum):
    """Data type byte of a response descriptor."""

    MEASUREMENT = 0x81
    MEASUREMENT_CAPSULED = 0x82
    DEVINFO = 0x04
    DEVHEALTH = 0x06
    SAMPLERATE = 0x15
    ACC_BOARD_FLAG = 0xFF


class HealthStatus(IntEnum):
    OK = 0
    WARNING = 1
    ERROR = 2


@dataclass(frozen=True)
class ModelLimits:
    """Range and link figures per model (fact sheet 1.3; ``unverified`` ones are marked there)."""

    name: str
    range_min: float
    range_max: float
    baudrate: int
    samples_per_s: int


#: Per-model limits. A2 range and S1 figures are unverified in the fact sheet; min ranges for A2/S1 assumed.
MODELS: dict[str, ModelLimits] = {
    "A1": ModelLimits("A1", 0.15, 12.0, 115200, 8000),
    "A2": ModelLimits("A2", 0.15, 12.0, 115200, 8000),
    "A3": ModelLimits("A3", 0.2, 25.0, 256000, 16000),
    "S1": ModelLimits("S1", 0.1, 40.0, 256000, 9200),
}

_SERIES = {1: "A1", 2: "A2", 3: "A3", 4: "C1", 6: "S1", 7: "S2", 8: "S3"}


# ---------------------------------------------------------------------------------------------- requests
@dataclass(frozen=True)
class Request:
    """One host request: command code plus payload (empty for the short form)."""

    command: int
    payload: bytes = b""

    def encode(self) -> bytes:
        """``A5 cmd`` or, for codes with bit 0x80 or a payload, ``A5 cmd size payload xor``."""
        if not (self.command & 0x80 or self.payload):
            return bytes((SYNC, self.command))
        if len(self.payload) > 255:
            raise PacketError(f"RPLIDAR payload of {len(self.payload)} bytes exceeds 255")
        body = bytes((SYNC, self.command, len(self.payload))) + self.payload
        return body + bytes((_xor(body),))


def express_scan_request(working_mode: int = 0, flags: int = 0, param: int = 0) -> Request:
    """EXPRESS_SCAN (0x82); all zero = the legacy express mode."""
    return Request(Command.EXPRESS_SCAN, struct.pack("<BHH", working_mode, flags, param))


def motor_pwm_request(pwm: int) -> Request:
    """SET_MOTOR_PWM (A2/A3 accessory board): 0 stops, 660 is the default speed."""
    if not 0 <= pwm <= MAX_MOTOR_PWM:
        raise PacketError(f"motor PWM {pwm} outside 0..{MAX_MOTOR_PWM}")
    return Request(Command.SET_MOTOR_PWM, struct.pack("<H", pwm))


def motor_speed_request(rpm: int) -> Request:
    """MOTOR_SPEED_CTRL (S-series closed-loop motor): rpm, 0 = idle."""
    if not 0 <= rpm <= 0xFFFF:
        raise PacketError(f"motor speed {rpm} rpm outside 0..65535")
    return Request(Command.MOTOR_SPEED_CTRL, struct.pack("<H", rpm))


def acc_board_flag_request() -> Request:
    return Request(Command.GET_ACC_BOARD_FLAG, b"\x00\x00\x00\x00")


class RequestDecoder:
    """Device side: bytes from the host in, :class:`Request` objects out, across split reads.

    Junk before a sync byte and frames with a bad checksum are skipped (counted in :attr:`discarded`),
    so a noisy line never wedges the emulated device.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        #: Bytes dropped while resynchronising.
        self.discarded = 0

    def feed(self, data: bytes) -> list[Request]:
        self._buf += data
        out: list[Request] = []
        buf = self._buf
        while True:
            start = buf.find(SYNC)
            if start < 0:
                self.discarded += len(buf)
                buf.clear()
                break
            if start:
                self.discarded += start
                del buf[:start]
            if len(buf) < 2:
                break
            cmd = buf[1]
            if not cmd & 0x80:
                out.append(Request(cmd))
                del buf[:2]
                continue
            if len(buf) < 3 or len(buf) < 4 + buf[2]:
                break
            size = buf[2]
            frame = bytes(buf[: 4 + size])
            if _xor(frame[:-1]) != frame[-1]:
                self.discarded += 1
                del buf[:1]
                continue
            out.append(Request(cmd, frame[3:-1]))
            del buf[: 4 + size]
        return out


# ---------------------------------------------------------------------------------------------- responses
@dataclass(frozen=True)
class Descriptor:
    """``A5 5A`` + u32 (30-bit packet length, 2-bit send mode) + data type."""

    length: int
    multi: bool
    data_type: int

    def encode(self) -> bytes:
        word = (self.length & 0x3FFFFFFF) | ((1 if self.multi else 0) << 30)
        return DESCRIPTOR_SYNC + struct.pack("<IB", word, self.data_type)

    @classmethod
    def decode(cls, raw: bytes) -> Descriptor:
        if len(raw) != DESCRIPTOR_LEN or raw[:2] != DESCRIPTOR_SYNC:
            raise PacketError("not an RPLIDAR response descriptor", raw)
        word, data_type = struct.unpack_from("<IB", raw, 2)
        return cls(word & 0x3FFFFFFF, bool((word >> 30) & 0x1), data_type)


#: The descriptor a device sends before each kind of answer.
DESCRIPTORS: dict[int, Descriptor] = {
    Command.SCAN: Descriptor(NODE_LEN, True, AnswerType.MEASUREMENT),
    Command.FORCE_SCAN: Descriptor(NODE_LEN, True, AnswerType.MEASUREMENT),
    Command.EXPRESS_SCAN: Descriptor(CAPSULE_LEN, True, AnswerType.MEASUREMENT_CAPSULED),
    Command.GET_INFO: Descriptor(INFO_LEN, False, AnswerType.DEVINFO),
    Command.GET_HEALTH: Descriptor(HEALTH_LEN, False, AnswerType.DEVHEALTH),
    Command.GET_SAMPLERATE: Descriptor(SAMPLERATE_LEN, False, AnswerType.SAMPLERATE),
    Command.GET_ACC_BOARD_FLAG: Descriptor(4, False, AnswerType.ACC_BOARD_FLAG),
}


@dataclass(frozen=True)
class DeviceInfo:
    """GET_INFO payload: model byte (major << 4 | minor), firmware, hardware version, 16-byte serial."""

    model: int
    firmware_major: int
    firmware_minor: int
    hardware: int
    serial: bytes

    @property
    def model_name(self) -> str:
        """e.g. ``"A1M8"`` for model byte 0x18."""
        return f"{_SERIES.get(self.model >> 4, f'?{self.model >> 4}')}M{self.model & 0xF}"

    @property
    def limits(self) -> ModelLimits | None:
        """Range/link figures for the series, when :data:`MODELS` knows it."""
        return MODELS.get(_SERIES.get(self.model >> 4, "")[:2])

    def encode(self) -> bytes:
        if len(self.serial) != 16:
            raise PacketError("RPLIDAR serial number must be 16 bytes")
        return struct.pack("<BBBB", self.model, self.firmware_minor, self.firmware_major, self.hardware) + self.serial

    @classmethod
    def decode(cls, raw: bytes) -> DeviceInfo:
        if len(raw) != INFO_LEN:
            raise PacketError(f"RPLIDAR info payload is {len(raw)} bytes, expected {INFO_LEN}", raw)
        model, fw_minor, fw_major, hw = raw[:4]
        return cls(model, fw_major, fw_minor, hw, bytes(raw[4:]))


@dataclass(frozen=True)
class DeviceHealth:
    status: int
    error_code: int = 0

    def encode(self) -> bytes:
        return struct.pack("<BH", self.status, self.error_code)

    @classmethod
    def decode(cls, raw: bytes) -> DeviceHealth:
        if len(raw) != HEALTH_LEN:
            raise PacketError(f"RPLIDAR health payload is {len(raw)} bytes, expected {HEALTH_LEN}", raw)
        return cls(*struct.unpack("<BH", raw))


@dataclass(frozen=True)
class SampleRate:
    """Microseconds per sample in standard and express mode."""

    standard_us: int
    express_us: int

    def encode(self) -> bytes:
        return struct.pack("<HH", self.standard_us, self.express_us)

    @classmethod
    def decode(cls, raw: bytes) -> SampleRate:
        if len(raw) != SAMPLERATE_LEN:
            raise PacketError(f"RPLIDAR sample-rate payload is {len(raw)} bytes", raw)
        return cls(*struct.unpack("<HH", raw))


@dataclass(frozen=True)
class RawAnswer:
    """A single-shot answer of a type this module does not parse (kept, not dropped)."""

    data_type: int
    payload: bytes


# ---------------------------------------------------------------------------------------------- scan nodes
@dataclass(frozen=True)
class Node:
    """One standard-scan sample (5 bytes on the wire)."""

    start: bool
    quality: int
    angle_q6: int
    distance_q2: int

    def encode(self) -> bytes:
        if not (0 <= self.quality < 64 and 0 <= self.angle_q6 < 1 << 15 and 0 <= self.distance_q2 < 1 << 16):
            raise PacketError(f"RPLIDAR node field out of range: {self}")
        s = 1 if self.start else 0
        return struct.pack("<BHH", (self.quality << 2) | ((1 - s) << 1) | s, (self.angle_q6 << 1) | 1, self.distance_q2)

    @classmethod
    def decode(cls, raw: bytes) -> Node:
        if len(raw) != NODE_LEN:
            raise PacketError(f"RPLIDAR node is {len(raw)} bytes, expected {NODE_LEN}", raw)
        if not _node_ok(raw[0], raw[1]):
            raise PacketError("RPLIDAR node fails the S/!S and C check bits", raw)
        b0, angle, dist = struct.unpack("<BHH", raw)
        return cls(bool(b0 & 1), b0 >> 2, angle >> 1, dist)


@dataclass(frozen=True, eq=False)
class NodeBatch:
    """Consecutive standard nodes decoded at once (arrays of equal length)."""

    start: np.ndarray
    quality: np.ndarray
    angle_q6: np.ndarray
    distance_q2: np.ndarray

    def __len__(self) -> int:
        return int(self.start.size)


def encode_nodes(start: np.ndarray, quality: np.ndarray, angle_q6: np.ndarray, distance_q2: np.ndarray) -> bytes:
    """Vectorised :meth:`Node.encode` for a device streaming a whole revolution."""
    s = np.asarray(start, dtype=np.uint8) & 1
    q = np.asarray(quality, dtype=np.int64)
    a = np.asarray(angle_q6, dtype=np.int64)
    d = np.asarray(distance_q2, dtype=np.int64)
    if q.min(initial=0) < 0 or q.max(initial=0) > 63 or a.min(initial=0) < 0 or a.max(initial=0) >= 1 << 15:
        raise PacketError("RPLIDAR node quality or angle out of range")
    if d.min(initial=0) < 0 or d.max(initial=0) >= 1 << 16:
        raise PacketError("RPLIDAR node distance out of range")
    out = np.empty((s.size, NODE_LEN), dtype=np.uint8)
    out[:, 0] = (q << 2) | ((1 - s) << 1) | s
    word = (a << 1) | 1
    out[:, 1], out[:, 2] = word & 0xFF, word >> 8
    out[:, 3], out[:, 4] = d & 0xFF, d >> 8
    return out.tobytes()


def _node_ok(b0: int, b1: int) -> bool:
    return ((b0 ^ (b0 >> 1)) & 1) == 1 and (b1 & 1) == 1


# ---------------------------------------------------------------------------------------------- express
@dataclass(frozen=True, eq=False)
class Capsule:
    """One express-scan capsule: start angle, new-scan flag and 16 cabins of two samples each.

    :ivar distances_q2: (32,) raw 16-bit distance words in sample order (low 2 bits carry angle bits).
    :ivar offsets_q3: (32,) angle offsets (1/8 degree, 0..63) in sample order.
    """

    start_angle_q6: int
    start: bool
    distances_q2: np.ndarray
    offsets_q3: np.ndarray

    def encode(self) -> bytes:
        d = np.asarray(self.distances_q2, dtype=np.int64)
        o = np.asarray(self.offsets_q3, dtype=np.int64)
        if d.shape != (32,) or o.shape != (32,) or o.min() < 0 or o.max() > 63 or d.min() < 0 or d.max() > 0xFFFF:
            raise PacketError("RPLIDAR capsule needs 32 distances (u16) and 32 offsets (0..63)")
        d = (d & ~3) | (o >> 4)
        cabins = np.empty((CABINS_PER_CAPSULE, 5), dtype=np.uint8)
        cabins[:, 0], cabins[:, 1] = d[0::2] & 0xFF, d[0::2] >> 8
        cabins[:, 2], cabins[:, 3] = d[1::2] & 0xFF, d[1::2] >> 8
        cabins[:, 4] = (o[0::2] & 0xF) | ((o[1::2] & 0xF) << 4)
        body = struct.pack("<H", (self.start_angle_q6 & 0x7FFF) | (0x8000 if self.start else 0)) + cabins.tobytes()
        check = _xor(body)
        return bytes((0xA0 | (check & 0xF), 0x50 | (check >> 4))) + body

    @classmethod
    def decode(cls, raw: bytes) -> Capsule:
        if len(raw) != CAPSULE_LEN:
            raise PacketError(f"RPLIDAR capsule is {len(raw)} bytes, expected {CAPSULE_LEN}", raw)
        if raw[0] >> 4 != 0xA or raw[1] >> 4 != 0x5:
            raise PacketError("RPLIDAR capsule lacks its 0xA/0x5 sync nibbles", raw)
        expected, actual = _xor(raw[2:]), (raw[0] & 0xF) | ((raw[1] & 0xF) << 4)
        if expected != actual:
            raise ChecksumError(bytes(raw), expected, actual)
        (word,) = struct.unpack_from("<H", raw, 2)
        cab = np.frombuffer(raw, dtype=np.uint8, offset=4).reshape(CABINS_PER_CAPSULE, 5).astype(np.int64)
        d = np.empty(32, dtype=np.int64)
        d[0::2], d[1::2] = cab[:, 0] | (cab[:, 1] << 8), cab[:, 2] | (cab[:, 3] << 8)
        o = np.empty(32, dtype=np.int64)
        o[0::2] = (cab[:, 4] & 0xF) | ((d[0::2] & 3) << 4)
        o[1::2] = (cab[:, 4] >> 4) | ((d[1::2] & 3) << 4)
        return cls(word & 0x7FFF, bool(word & 0x8000), d, o)


def express_samples(capsule: Capsule, following: Capsule) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw angles (degrees, clockwise, [0, 360)), distances (mm) and new-scan flags of ``capsule``'s 32
    samples; the angular step needs the ``following`` capsule's start angle (SDK rule)."""
    a0 = capsule.start_angle_q6 / 64.0
    delta = (following.start_angle_q6 / 64.0 - a0) % 360.0
    i = np.arange(32)
    raw = a0 + i * delta / 32.0
    angle = (raw - capsule.offsets_q3 / 8.0) % 360.0
    new_scan = np.floor(raw / 360.0) > np.floor((raw - delta / 32.0) / 360.0)
    distance = (capsule.distances_q2 >> 2).astype(np.float64)
    return angle, distance, new_scan


# ---------------------------------------------------------------------------------------------- stream
_KNOWN_TYPES = frozenset(int(t) for t in AnswerType)
Answer = Descriptor | DeviceInfo | DeviceHealth | SampleRate | RawAnswer | NodeBatch | Capsule


class ResponseDecoder:
    """Host side: device bytes in, descriptors and answers out, across split reads and line noise.

    After a descriptor, packets of its length follow (repeating in multi mode). Standard nodes are checked
    by their S/!S and C bits and capsules by their sync nibbles and checksum; a packet that fails is
    resynchronised past one byte at a time and counted in :attr:`discarded`. A new descriptor is recognised
    even mid-stream (``A5 5A`` is never a valid node start). Nothing here raises on bad input.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._current: Descriptor | None = None
        #: Bytes dropped while resynchronising.
        self.discarded = 0

    def feed(self, data: bytes) -> list[Answer]:
        self._buf += data
        out: list[Answer] = []
        while self._step(out):
            pass
        return out

    def _drop(self, n: int) -> None:
        self.discarded += n
        del self._buf[:n]

    def _step(self, out: list[Answer]) -> bool:
        buf = self._buf
        cur = self._current
        if (cur is not None and cur.multi and cur.data_type == AnswerType.MEASUREMENT_CAPSULED
                and len(buf) >= CAPSULE_LEN and buf[:2] == DESCRIPTOR_SYNC):
            # One capsule in 256 has checksum 0xA5 and so starts with the descriptor's A5 5A: while capsules
            # stream, a packet that is a valid capsule (sync nibbles and checksum) is taken as one.
            try:
                out.append(Capsule.decode(bytes(buf[:CAPSULE_LEN])))
                del buf[:CAPSULE_LEN]
                return True
            except ProtocolError:
                pass
        if len(buf) >= 2 and buf[:2] == DESCRIPTOR_SYNC:
            if len(buf) < DESCRIPTOR_LEN:
                return False
            desc = Descriptor.decode(bytes(buf[:DESCRIPTOR_LEN]))
            if 0 < desc.length <= 1024 and desc.data_type in _KNOWN_TYPES:
                del buf[:DESCRIPTOR_LEN]
                self._current = desc
                out.append(desc)
                return True
            self._drop(1)
            return True
        desc = self._current
        if desc is None:
            at = buf.find(DESCRIPTOR_SYNC)
            if at < 0:
                keep = 1 if buf[-1:] == b"\xa5" else 0
                self._drop(len(buf) - keep)
                return False
            self._drop(at)
            return True
        if desc.multi:
            # A scan stream restarted mid-packet: a known descriptor further on wins over the weak
            # node check bits, and the torn packet before it is dropped.
            limit = _next_descriptor(buf)
            if limit < desc.length:
                if limit == len(buf):
                    return False
                self._drop(limit)
                return True
            if desc.data_type == AnswerType.MEASUREMENT and desc.length == NODE_LEN:
                return self._nodes(out, limit)
            if desc.data_type == AnswerType.MEASUREMENT_CAPSULED and desc.length == CAPSULE_LEN:
                try:
                    out.append(Capsule.decode(bytes(buf[:CAPSULE_LEN])))
                except ProtocolError:  # bad sync nibbles or checksum: resynchronise
                    self._drop(1)
                    return True
                del buf[:CAPSULE_LEN]
                return True
        if len(buf) < desc.length:
            return False
        raw = bytes(buf[: desc.length])
        del buf[: desc.length]
        if not desc.multi:
            self._current = None
        out.append(_single_answer(desc.data_type, raw))
        return True

    def _nodes(self, out: list[Answer], limit: int) -> bool:
        """Decode the longest run of valid nodes before ``limit`` at once; drop one byte at a bad one."""
        buf = self._buf
        n = limit // NODE_LEN
        arr = np.frombuffer(bytes(buf[: n * NODE_LEN]), dtype=np.uint8).reshape(n, NODE_LEN)
        ok = (((arr[:, 0] ^ (arr[:, 0] >> 1)) & 1) == 1) & ((arr[:, 1] & 1) == 1)
        good = n if ok.all() else int(np.argmin(ok))
        if good:
            run = arr[:good].astype(np.uint16)
            out.append(
                NodeBatch(
                    (run[:, 0] & 1).astype(bool),
                    (run[:, 0] >> 2).astype(np.uint8),
                    ((run[:, 1] | (run[:, 2] << 8)) >> 1).astype(np.uint16),
                    (run[:, 3] | (run[:, 4] << 8)).astype(np.uint16),
                )
            )
            del buf[: good * NODE_LEN]
            return True
        self._drop(1)
        return True


_DESCRIPTOR_BYTES = tuple(d.encode() for d in DESCRIPTORS.values())


def _next_descriptor(buf: bytearray) -> int:
    """Offset of the first complete known descriptor in ``buf`` (``len(buf)`` if none)."""
    hits = [at for at in (buf.find(d) for d in _DESCRIPTOR_BYTES) if at >= 0]
    return min(hits, default=len(buf))


def _single_answer(data_type: int, raw: bytes) -> Answer:
    parsers = {AnswerType.DEVINFO: DeviceInfo, AnswerType.DEVHEALTH: DeviceHealth, AnswerType.SAMPLERATE: SampleRate}
    parser = parsers.get(data_type)  # type: ignore[call-overload]
    try:
        return parser.decode(raw) if parser else RawAnswer(data_type, raw)
    except PacketError:
        return RawAnswer(data_type, raw)


# ---------------------------------------------------------------------------------------------- to SI
def to_scan(
    angle_deg: np.ndarray,
    distance_mm: np.ndarray,
    *,
    stamp: float,
    limits: ModelLimits,
    quality: np.ndarray | None = None,
    scan_time: float = 0.1,
) -> Scan:
    """One revolution of raw samples (clockwise degrees, mm, 0 = no return) as a REP-103 :class:`Scan`.

    Angles become counter-clockwise radians in [-pi, pi), sorted; distance 0 becomes ``+inf``. Samples
    come in the order measured, and ``stamp`` is the first one's time: each beam's time is the clockwise
    angle swept since that sample as a share of the revolution (the motor turns at a steady rate), so lost
    samples do not shift the others, and a revolution starting just before the seam is unwrapped.
    """
    raw = np.asarray(angle_deg, dtype=np.float64)
    dist = np.asarray(distance_mm, dtype=np.float64)
    theta = np.mod(-np.radians(raw) + math.pi, 2 * math.pi) - math.pi
    order = np.argsort(theta, kind="stable")
    ranges = np.where(dist > 0, dist / 1000.0, np.inf)[order]
    q = np.zeros_like(dist) if quality is None else np.asarray(quality, dtype=np.float64)
    # arrival order is clockwise: unwrapped, the angle swept since the first sample (``stamp``) gives the time
    swept = np.unwrap(np.radians(raw)) - (np.radians(raw[0]) if raw.size else 0.0)
    times = np.clip(swept / (2 * math.pi), 0.0, None) * scan_time
    return Scan(stamp, theta[order], ranges, limits.range_min, limits.range_max, q[order], scan_time,
                beam_times=times[order])


def nodes_to_scan(nodes: NodeBatch, *, stamp: float, limits: ModelLimits, scan_time: float = 0.1) -> Scan:
    """Standard nodes of one revolution as a :class:`Scan` (quality as intensity)."""
    return to_scan(
        nodes.angle_q6 / 64.0,
        nodes.distance_q2 / 4.0,
        stamp=stamp,
        limits=limits,
        quality=nodes.quality,
        scan_time=scan_time,
    )


def _xor(data: bytes | bytearray) -> int:
    value = 0
    for b in data:
        value ^= b
    return value
