"""Host-to-robot command numbers and builders (firmware_protocol.md §4).

Builders take ARCOS units (mm, mm/s, deg, deg/s) named in their arguments, check their range, and
return the packet's bytes. Conversion from SI happens once, in :mod:`p3dx_driver.robot`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from p3dx_driver.errors import ConfigError, PacketError
from p3dx_driver.protocol.args import decode_argument, encode_int, encode_string
from p3dx_driver.protocol.framing import Frame, encode_frame


class Command(IntEnum):
    """ARCOS command numbers a P3-DX client uses (ARIA's ArCommands names)."""

    PULSE = 0  # also SYNC0 before the connection is open
    OPEN = 1  # also SYNC1
    CLOSE = 2  # also SYNC2
    POLLING = 3
    ENABLE = 4
    SETA = 5
    SETV = 6
    SETO = 7
    MOVE = 8
    ROTATE = 9
    SETRV = 10
    VEL = 11
    HEAD = 12
    DHEAD = 13
    SAY = 15
    CONFIG = 18
    ENCODER = 19
    RVEL = 21
    SETRA = 23
    SONAR = 28
    STOP = 29
    DIGOUT = 30
    VEL2 = 32
    GYRO = 58
    IOREQUEST = 40
    BUMPSTALL = 44
    HOSTBAUD = 50
    ESTOP = 55
    ESTALL = 56


SYNC0, SYNC1, SYNC2 = Command.PULSE, Command.OPEN, Command.CLOSE

#: HOSTBAUD argument index for each baud rate the controller accepts.
HOSTBAUD_INDEX = {9600: 0, 19200: 1, 38400: 2, 57600: 3, 115200: 4}
#: mm/s per VEL2 unit (Vel2Divisor in the P3-DX parameter files).
VEL2_DIVISOR_MM_S = 20


def command(cmd: int, arg: int | None = None) -> bytes:
    """A command with no argument or one integer argument."""
    payload = b"" if arg is None else encode_int(arg)
    return encode_frame(int(cmd), payload)


def string_command(cmd: int, text: bytes, *, nul: bool = False) -> bytes:
    """A command with a string argument."""
    return encode_frame(int(cmd), encode_string(text, nul=nul))


def _bounded(name: str, value: float, low: int, high: int) -> int:
    if not math.isfinite(value):
        raise ConfigError(f"{name} = {value} is not a finite number")
    v = int(round(value))
    if not low <= v <= high:
        raise ConfigError(f"{name} = {value} is outside [{low}, {high}]")
    return v


def sync(step: int) -> bytes:
    """SYNC0, SYNC1 or SYNC2, with no argument (the form real ARCOS echoes)."""
    return command(_bounded("sync step", step, 0, 2))


def pulse() -> bytes:
    return command(Command.PULSE)


def open_connection() -> bytes:
    """OPEN with int 1, as ARIA sends it (the manual's no-argument form is equivalent)."""
    return command(Command.OPEN, 1)


def close_connection() -> bytes:
    """CLOSE with int 1, as ARIA sends it."""
    return command(Command.CLOSE, 1)


def enable_motors(on: bool) -> bytes:
    return command(Command.ENABLE, 1 if on else 0)


def sonar(on: bool) -> bytes:
    return command(Command.SONAR, 1 if on else 0)


def request_config() -> bytes:
    return command(Command.CONFIG, 1)


def request_encoder(mode: int) -> bytes:
    """ENCODER: 0 stop, 1 one packet, 2 continuous."""
    return command(Command.ENCODER, _bounded("encoder mode", mode, 0, 2))


def vel(mm_s: float) -> bytes:
    """Translational velocity setpoint, mm/s, + forward."""
    return command(Command.VEL, _bounded("VEL mm/s", mm_s, -32767, 32767))


def rvel(deg_s: float) -> bytes:
    """Rotational velocity setpoint, deg/s, + counter-clockwise."""
    return command(Command.RVEL, _bounded("RVEL deg/s", deg_s, -32767, 32767))


def vel2(left: int, right: int) -> bytes:
    """Independent wheel velocities in Vel2Divisor units (20 mm/s), each a signed byte.

    The two bytes form one signed 16-bit value (high byte left, low byte right) that is then sent with
    the usual sign/magnitude rule, exactly as ARIA's ``com2Bytes`` does.
    """
    left = _bounded("VEL2 left", left, -128, 127)
    right = _bounded("VEL2 right", right, -128, 127)
    raw = ((left & 0xFF) << 8) | (right & 0xFF)
    signed = raw - 0x10000 if raw & 0x8000 else raw
    if signed == -0x8000:  # not representable in sign/magnitude
        raise ConfigError("VEL2 left=-128 right=0 cannot be encoded")
    return command(Command.VEL2, signed)


def decode_vel2(arg: int) -> tuple[int, int]:
    """Inverse of :func:`vel2` on the robot side: (left, right) in Vel2Divisor units."""
    raw = arg & 0xFFFF
    left, right = raw >> 8, raw & 0xFF
    return (left - 256 if left & 0x80 else left), (right - 256 if right & 0x80 else right)


def set_max_vel(mm_s: float) -> bytes:
    return command(Command.SETV, _bounded("SETV mm/s", mm_s, 0, 32767))


def set_accel(mm_s2: float) -> bytes:
    """Trans acceleration if positive, deceleration if negative."""
    return command(Command.SETA, _bounded("SETA mm/s2", mm_s2, -32767, 32767))


def set_max_rotvel(deg_s: float) -> bytes:
    return command(Command.SETRV, _bounded("SETRV deg/s", deg_s, 0, 32767))


def set_rot_accel(deg_s2: float) -> bytes:
    """Rot acceleration if positive, deceleration if negative."""
    return command(Command.SETRA, _bounded("SETRA deg/s2", deg_s2, -32767, 32767))


def reset_odometry() -> bytes:
    return command(Command.SETO)


def move(mm: float) -> bytes:
    return command(Command.MOVE, _bounded("MOVE mm", mm, -32767, 32767))


def head(deg: float) -> bytes:
    return command(Command.HEAD, _bounded("HEAD deg", deg, 0, 359))


def dhead(deg: float) -> bytes:
    return command(Command.DHEAD, _bounded("DHEAD deg", deg, -32767, 32767))


def stop() -> bytes:
    return command(Command.STOP)


def estop() -> bytes:
    return command(Command.ESTOP)


def request_gyro(on: bool) -> bytes:
    """GYRO: 1 streams a GYROpac before every SIP, 0 stops it."""
    return command(Command.GYRO, 1 if on else 0)


def hostbaud(baud: int) -> bytes:
    if baud not in HOSTBAUD_INDEX:
        raise ConfigError(f"HOSTBAUD {baud} is not one of {sorted(HOSTBAUD_INDEX)}")
    return command(Command.HOSTBAUD, HOSTBAUD_INDEX[baud])


def bumpstall(mode: int) -> bytes:
    """0 none, 1 front, 2 rear, 3 both."""
    return command(Command.BUMPSTALL, _bounded("BUMPSTALL", mode, 0, 3))


@dataclass(frozen=True, slots=True)
class ReceivedCommand:
    """A command as the robot side decodes it: number plus its argument (None, int or bytes)."""

    number: int
    arg: int | bytes | None

    @property
    def int_arg(self) -> int:
        """The integer argument, 0 when absent (ARCOS treats a missing int as 0)."""
        return self.arg if isinstance(self.arg, int) else 0


def decode_command(frame: Frame) -> ReceivedCommand:
    """Decode a host command frame.

    :raises PacketError: for a malformed argument.
    """
    try:
        arg = decode_argument(frame.payload)
    except PacketError as exc:
        raise PacketError(f"command {frame.type}: {exc}", frame.encode()) from None
    return ReceivedCommand(frame.type, arg)
