"""Server information packets: the standard SIP (0x32/0x33), the SYNC2 identity, ENCODERpac (0x90).

Fields keep ARCOS units, named in the field (``x_raw`` position counts, ``battery_dv`` decivolts);
SI conversion happens in :mod:`p3dx_driver.robot` with the robot's parameters. Every optional tail
field is read only if bytes remain, exactly as ARIA does (firmware_protocol.md §5).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from p3dx_driver.errors import PacketError
from p3dx_driver.protocol.framing import encode_frame

SIP_STOPPED = 0x32
SIP_MOVING = 0x33
SYNC2_REPLY = 0x02
CONFIG_PACKET = 0x20
ENCODER_PACKET = 0x90
GYRO_PACKET = 0x98
RESET_PACKETS = (0xFE, 0xFF)

#: Sonar readings per SIP that keep it under 200 bytes (MobileSim's limit).
MAX_SONAR_PER_SIP = 16

_FIXED = struct.Struct("<HHhhhBHhHBB")  # x y th lvel rvel battery stall control flags compass nsonar
_SONAR = struct.Struct("<BH")
_BLOCK = struct.Struct("<BBBBB")  # grip anport analog digin digout
_TAIL = (("battery_x10", struct.Struct("<H")), ("charge_state", struct.Struct("<B")),
         ("rotvel_x10", struct.Struct("<h")), ("fault_flags", struct.Struct("<H")))
_ENCODER = struct.Struct("<ii")

# FLAGS bits (firmware_protocol.md §5)
FLAG_MOTORS = 1 << 0
FLAG_SONAR_MASK = 0b11110
FLAG_ESTOP = 1 << 5
FLAG_ESTALL = 1 << 6


@dataclass(frozen=True, slots=True)
class StandardSip:
    """The standard SIP in ARCOS units. ``None`` marks an optional tail field the robot did not send."""

    x_raw: int
    y_raw: int
    th_raw: int
    left_vel_mm_s: int
    right_vel_mm_s: int
    battery_dv: int
    stall_bumpers: int
    control: int
    flags: int
    compass: int
    sonar: tuple[tuple[int, int], ...] = ()
    grip_state: int | None = None
    anport: int | None = None
    analog: int | None = None
    digin: int | None = None
    digout: int | None = None
    battery_x10: int | None = None
    charge_state: int | None = None
    rotvel_x10: int | None = None
    fault_flags: int | None = None
    moving: bool = False

    @property
    def motors_enabled(self) -> bool:
        return bool(self.flags & FLAG_MOTORS)

    @property
    def estop_pressed(self) -> bool:
        return bool(self.flags & FLAG_ESTOP)

    @property
    def left_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0001)

    @property
    def right_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0100)

    @property
    def front_bumpers(self) -> int:
        """Front bumper bits (segment i is bit i)."""
        return (self.stall_bumpers >> 9) & 0x7F

    @property
    def rear_bumpers(self) -> int:
        return (self.stall_bumpers >> 1) & 0x7F

    @property
    def battery_v(self) -> float:
        """Battery voltage, preferring the finer BATTERYX10 field when present."""
        return (self.battery_x10 if self.battery_x10 is not None else self.battery_dv) / 10.0


def parse_sip(type_byte: int, payload: bytes) -> StandardSip:
    """Parse a standard SIP payload (after the type byte).

    :raises PacketError: if the fixed part or a sonar reading is truncated.
    """
    if len(payload) < _FIXED.size:
        raise PacketError(f"SIP too short: {len(payload)} bytes, the fixed part needs {_FIXED.size}", payload)
    x, y, th, lv, rv, bat, stall, control, flags, compass, nsonar = _FIXED.unpack_from(payload, 0)
    pos = _FIXED.size
    if len(payload) < pos + nsonar * _SONAR.size:
        raise PacketError(f"SIP announces {nsonar} sonar readings but is truncated", payload)
    sonar = tuple(_SONAR.unpack_from(payload, pos + k * _SONAR.size) for k in range(nsonar))
    pos += nsonar * _SONAR.size
    extra: dict[str, int] = {}
    if len(payload) - pos >= _BLOCK.size:
        g, ap, an, di, do = _BLOCK.unpack_from(payload, pos)
        extra.update(grip_state=g, anport=ap, analog=an, digin=di, digout=do)
        pos += _BLOCK.size
        for name, st in _TAIL:
            if len(payload) - pos < st.size:
                break
            extra[name] = st.unpack_from(payload, pos)[0]
            pos += st.size
    return StandardSip(x & 0x7FFF, y & 0x7FFF, th, lv, rv, bat, stall, control, flags, compass, sonar,
                       moving=type_byte == SIP_MOVING, **extra)


def encode_sip(sip: StandardSip) -> bytes:
    """The whole packet for ``sip``: the fixed part, sonar, then every optional field up to the first None.

    :raises PacketError: if a field does not fit its wire type.
    """
    try:
        return _encode_sip(sip)
    except struct.error as exc:
        raise PacketError(f"SIP field out of range: {exc}") from None


def _encode_sip(sip: StandardSip) -> bytes:
    sonar = sip.sonar[:MAX_SONAR_PER_SIP]
    out = bytearray(_FIXED.pack(sip.x_raw & 0xFFFF, sip.y_raw & 0xFFFF, sip.th_raw, sip.left_vel_mm_s,
                                sip.right_vel_mm_s, sip.battery_dv, sip.stall_bumpers, sip.control,
                                sip.flags, sip.compass, len(sonar)))
    for number, rng in sonar:
        out += _SONAR.pack(number, rng)
    block = (sip.grip_state, sip.anport, sip.analog, sip.digin, sip.digout)
    if None not in block:
        out += _BLOCK.pack(*block)
        for name, st in _TAIL:
            value = getattr(sip, name)
            if value is None:
                break
            out += st.pack(value)
    return encode_frame(SIP_MOVING if sip.moving else SIP_STOPPED, bytes(out))


@dataclass(frozen=True, slots=True)
class RobotIdentity:
    """The three strings of the SYNC2 reply."""

    name: str
    robot_class: str
    subclass: str


def parse_identity(payload: bytes) -> RobotIdentity:
    """Parse the SYNC2 reply's NUL-terminated name, class and subclass.

    :raises PacketError: if fewer than three strings are present.
    """
    parts = payload.split(b"\x00")
    if len(parts) < 3 or not parts[2]:  # the last string may lack its NUL, but must be there
        raise PacketError("SYNC2 reply does not hold name, class and subclass", payload)
    name, cls, sub = (p.decode("latin-1").strip() for p in parts[:3])
    return RobotIdentity(name, cls, sub)


def encode_identity(identity: RobotIdentity) -> bytes:
    body = b"".join(s.encode("latin-1") + b"\x00" for s in (identity.name, identity.robot_class, identity.subclass))
    return encode_frame(SYNC2_REPLY, body)


@dataclass(frozen=True, slots=True)
class EncoderPacket:
    """ENCODERpac: accumulated wheel encoder ticks."""

    left_ticks: int
    right_ticks: int


def parse_encoder(payload: bytes) -> EncoderPacket:
    if len(payload) < _ENCODER.size:
        raise PacketError(f"ENCODER packet too short: {len(payload)} bytes", payload)
    return EncoderPacket(*_ENCODER.unpack_from(payload, 0))


def encode_encoder(packet: EncoderPacket) -> bytes:
    """:raises PacketError: if a tick count does not fit an int32."""
    try:
        return encode_frame(ENCODER_PACKET, _ENCODER.pack(packet.left_ticks, packet.right_ticks))
    except struct.error as exc:
        raise PacketError(f"ENCODER field out of range: {exc}") from None


#: Gyro ADC counts to deg/s before GyroScaler: 5 V over 1023 counts, 300 deg/s per 2.5 V (ARIA's ArAnalogGyro).
GYRO_DEG_S_PER_COUNT = 5.0 / 1023.0 * 300.0 / 2.5
#: The ADC reading of a gyro at rest, nominally mid-scale.
GYRO_STILL_COUNT = 512
_GYRO_READING = struct.Struct("<hB")


@dataclass(frozen=True, slots=True)
class GyroPacket:
    """GYROpac: the analog gyro's raw readings since the last SIP, each (ADC rate count, temperature)."""

    readings: tuple[tuple[int, int], ...]


def parse_gyro(payload: bytes) -> GyroPacket:
    """:raises PacketError: if the packet is shorter than its reading count says."""
    if not payload or len(payload) < 1 + payload[0] * _GYRO_READING.size:
        raise PacketError("GYRO packet truncated", payload)
    n = payload[0]
    return GyroPacket(tuple(_GYRO_READING.unpack_from(payload, 1 + k * _GYRO_READING.size) for k in range(n)))


def encode_gyro(packet: GyroPacket) -> bytes:
    body = bytes((len(packet.readings),)) + b"".join(_GYRO_READING.pack(r, t) for r, t in packet.readings)
    return encode_frame(GYRO_PACKET, body)


@dataclass
class PositionUnwrapper:
    """Turns the SIP's wrapping 15-bit position counters into a continuous pose in counts.

    ARIA's rule: a jump of more than 4096 counts in one SIP is a wrap of the 32768-count counter. The
    heading needs no unwrapping beyond angle normalisation, done by the caller in radians.
    """

    x: int = 0
    y: int = 0
    _last: tuple[int, int] | None = field(default=None, repr=False)

    def update(self, x_raw: int, y_raw: int) -> tuple[int, int]:
        """Feed one SIP's counters; return the accumulated (x, y) in counts since the first SIP."""
        if self._last is not None:
            self.x += wrap_delta(x_raw - self._last[0])
            self.y += wrap_delta(y_raw - self._last[1])
        self._last = (x_raw, y_raw)
        return self.x, self.y


def wrap_delta(d: int) -> int:
    """A change of a 15-bit position counter, taking a jump of more than 4096 counts as a wrap (ARIA)."""
    if d > 0x1000:
        d -= 0x8000
    elif d < -0x1000:
        d += 0x8000
    return d
