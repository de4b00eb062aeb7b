"""The simulator's extension of the robot protocol: its laser and its truth on the robot link
(firmware_protocol.md §9.1).

MobileSim and AMRISim carry a simulated laser and the simulator's true pose on the very connection the
robot protocol uses, with command numbers and packet types a real ARCOS controller never uses:

* the laser is configured and started with ``SIM_LRF_*`` (commands 230-233), or with the older SRISim
  commands 35-38 that ARIA's ``ArSimulatedLaser`` still sends; its readings come in chunks of at most
  32 readings, packet ``0x60`` (with the odometric pose) or ``0x61`` (extended: a reflectance per
  reading, a flags byte), one scan per SIP cycle, right after the SIP;
* ``SIM_STAT`` (237) asks for ``SIMSTAT`` packets (``0x62``), once or before every SIP, carrying the
  true pose in the simulator's world (mm, degrees);
* ``SIM_SET_POSE`` (224) moves the simulated robot, ``SIM_RESET`` (225) puts it back where it started.

Everything here is pure: builders return bytes, parsers take a frame's payload. Sources: AMRISim
``EmulatePioneer.cc`` (``handleCommand``, ``LaserPacketGenerator::getPacket``, ``sendSIMSTAT``), Stage's
``model_laser.c`` (``laser_update``) and ARIA's ``ArSimulatedLaser.cpp`` (``simPacketHandler``,
``blockingConnect``).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

from p3dx_driver.errors import ConfigError, PacketError
from p3dx_driver.protocol.args import encode_int
from p3dx_driver.protocol.framing import encode_frame


class SimCommand(IntEnum):
    """Simulator-only command numbers (ARIA ``ArCommands.h``; the OLD_* ones are AMRISim's SRISim names)."""

    SIM_SET_POSE = 224
    SIM_RESET = 225
    SIM_LRF_ENABLE = 230
    SIM_LRF_SET_FOV_START = 231
    SIM_LRF_SET_FOV_END = 232
    SIM_LRF_SET_RES = 233
    SIM_CTRL = 236
    SIM_STAT = 237
    SIM_MESSAGE = 238
    SIM_EXIT = 239
    #: SRISim compatibility, on by default in AMRISim, and what ARIA's ArSimulatedLaser sends (they share
    #: their numbers with ADSEL, GRIPPERVAL and GRIPPERPACREQUEST, which a simulator does not have).
    OLD_LRF_ENABLE = 35
    OLD_LRF_CFG_START = 36
    OLD_LRF_CFG_END = 37
    OLD_LRF_CFG_INC = 38


#: Laser chunk with the odometric pose, laser chunk with reflectances and flags, and the truth packet.
SIM_LASER_PACKET = 0x60
SIM_LASER_EXTENDED_PACKET = 0x61
SIMSTAT_PACKET = 0x62
SIM_LASER_PACKETS = frozenset({SIM_LASER_PACKET, SIM_LASER_EXTENDED_PACKET})

#: Where the simulated LMS200 sits on the robot (x m, y m, yaw rad): AMRISim's ``p3dx`` and ``p3dx-sh``
#: models mount their ``sicklms200`` at pose [0 0 0], the turning centre (``PioneerRobotModels.world.inc``),
#: not at the 18 / 21 mm ahead that ARIA's parameter files give a real robot's laser.
SIM_LASER_MOUNT = (0.0, 0.0, 0.0)
#: Readings per laser packet (AMRISim ``MaxReadingsPerPacket``).
MAX_READINGS_PER_PACKET = 32
#: Range a simulated LMS200 reports for "no return": its range_max, 32.767 m, in mm (Stage writes
#: range_max when a beam hits nothing; AMRISim's sicklms200 model has range_max 32.767).
NO_RETURN_MM = 32767
#: SIMSTAT flag: odometry-error fields present (bit 2); georeferenced map (bit 1).
SIMSTAT_HAVE_ODOM_ERROR = 0x4
SIMSTAT_GEOREFERENCED = 0x2
#: SIM_STAT arguments.
SIMSTAT_STOP, SIMSTAT_ONCE, SIMSTAT_CONTINUOUS = 0, 1, 2
#: SIM_LRF_ENABLE arguments: off, 0x60 chunks, 0x61 chunks.
LRF_OFF, LRF_STANDARD, LRF_EXTENDED = 0, 1, 2

_CHUNK_HEAD = struct.Struct("<HHB")  # total readings, index of the first here, readings here
_POSE = struct.Struct("<hhh")  # x mm, y mm, th deg (0x60 only)
_SIMSTAT = struct.Struct("<BBIHHHiiiiiiiiiii")
_SET_POSE = struct.Struct("<Biii")


def lrf_configure(start_deg: float, end_deg: float, resolution_deg: float) -> bytes:
    """SIM_LRF_SET_FOV_START, _END (whole degrees) and SIM_LRF_SET_RES (hundredths of a degree).

    :raises ConfigError: for a field of view outside -180..180 or a resolution outside (0, 180].
    """
    if not (-180 <= start_deg < end_deg <= 180):
        raise ConfigError(f"simulated laser field of view {start_deg}..{end_deg} deg is not within -180..180")
    if not (0 < resolution_deg <= 180):
        raise ConfigError(f"simulated laser resolution {resolution_deg} deg is not in (0, 180]")
    return (encode_frame(SimCommand.SIM_LRF_SET_FOV_START, encode_int(round(start_deg)))
            + encode_frame(SimCommand.SIM_LRF_SET_FOV_END, encode_int(round(end_deg)))
            + encode_frame(SimCommand.SIM_LRF_SET_RES, encode_int(round(resolution_deg * 100))))


def lrf_enable(mode: int) -> bytes:
    """SIM_LRF_ENABLE: :data:`LRF_OFF`, :data:`LRF_STANDARD` (0x60) or :data:`LRF_EXTENDED` (0x61)."""
    if mode not in (LRF_OFF, LRF_STANDARD, LRF_EXTENDED):
        raise ConfigError(f"SIM_LRF_ENABLE mode {mode!r} is not 0, 1 or 2")
    return encode_frame(SimCommand.SIM_LRF_ENABLE, encode_int(mode))


def sim_stat(mode: int) -> bytes:
    """SIM_STAT: :data:`SIMSTAT_STOP`, :data:`SIMSTAT_ONCE` or :data:`SIMSTAT_CONTINUOUS` (before every SIP)."""
    if mode not in (SIMSTAT_STOP, SIMSTAT_ONCE, SIMSTAT_CONTINUOUS):
        raise ConfigError(f"SIM_STAT mode {mode!r} is not 0, 1 or 2")
    return encode_frame(SimCommand.SIM_STAT, encode_int(mode))


def sim_set_pose(x_m: float, y_m: float, th_rad: float) -> bytes:
    """SIM_SET_POSE: the simulated robot to (x, y, th) in the simulator's world; its odometry is kept.

    AMRISim reads a type byte (ignored) and three signed 32-bit integers, mm, mm and degrees (not the
    usual sign-and-magnitude int16 argument)."""
    values = (x_m * 1000.0, y_m * 1000.0, math.degrees(th_rad))
    if not all(math.isfinite(v) and abs(v) < 2**31 for v in values):
        raise ConfigError(f"SIM_SET_POSE ({x_m}, {y_m}, {th_rad}) is not a finite pose in range")
    return encode_frame(SimCommand.SIM_SET_POSE, _SET_POSE.pack(0, *(round(v) for v in values)))


def sim_reset() -> bytes:
    """SIM_RESET: odometry to zero and the simulated robot back to its start pose."""
    return encode_frame(SimCommand.SIM_RESET)


def decode_set_pose(payload: bytes) -> tuple[float, float, float]:
    """The (x m, y m, th rad) of a SIM_SET_POSE payload. :raises PacketError: when truncated."""
    if len(payload) < _SET_POSE.size:
        raise PacketError(f"SIM_SET_POSE needs {_SET_POSE.size} bytes, got {len(payload)}", payload)
    _, x, y, th = _SET_POSE.unpack_from(payload)
    return x / 1000.0, y / 1000.0, math.radians(th)


@dataclass(frozen=True, slots=True)
class SimLaserChunk:
    """One laser packet: readings ``first .. first + len(ranges_mm) - 1`` of a scan of ``total``.

    :ivar ranges_mm: the readings (mm); :data:`NO_RETURN_MM` or more means no return.
    :ivar reflectance: one per reading (0x61), empty for 0x60.
    :ivar odometry_mm_deg: the odometric pose AMRISim sends with 0x60 (x mm, y mm, th deg), else None.
    :ivar flags: the 0x61 flags byte (bit 0: the robot was moved by SIM_SET_POSE), 0 for 0x60.
    """

    total: int
    first: int
    ranges_mm: tuple[int, ...]
    reflectance: tuple[int, ...] = ()
    odometry_mm_deg: tuple[int, int, int] | None = None
    flags: int = 0

    @property
    def extended(self) -> bool:
        return self.odometry_mm_deg is None


def parse_sim_laser(packet_type: int, payload: bytes) -> SimLaserChunk:
    """A 0x60 or 0x61 payload. :raises PacketError: truncated, or readings past the scan's end."""
    pos, odometry = 0, None
    if packet_type == SIM_LASER_PACKET:
        if len(payload) < _POSE.size:
            raise PacketError("simulated laser packet truncated in its pose", payload)
        odometry = _POSE.unpack_from(payload)
        pos = _POSE.size
    elif packet_type != SIM_LASER_EXTENDED_PACKET:
        raise PacketError(f"packet type 0x{packet_type:02X} is not a simulated laser packet", payload)
    if len(payload) < pos + _CHUNK_HEAD.size:
        raise PacketError("simulated laser packet truncated in its header", payload)
    total, first, n = _CHUNK_HEAD.unpack_from(payload, pos)
    pos += _CHUNK_HEAD.size
    size = 2 if odometry is not None else 5  # 0x61: range, reflectance and two reserved bytes
    if len(payload) < pos + n * size:
        raise PacketError(f"simulated laser packet announces {n} readings but is truncated", payload)
    if first + n > total:
        raise PacketError(f"simulated laser readings {first}..{first + n - 1} lie past a scan of {total}", payload)
    if odometry is not None:
        ranges = struct.unpack_from(f"<{n}H", payload, pos)
        return SimLaserChunk(total, first, tuple(ranges), (), tuple(odometry))  # type: ignore[arg-type]
    rows = [struct.unpack_from("<HB", payload, pos + k * size) for k in range(n)]
    flags = payload[pos + n * size + 1] if len(payload) >= pos + n * size + 2 else 0
    return SimLaserChunk(total, first, tuple(r for r, _ in rows), tuple(f for _, f in rows), None, flags)


def encode_sim_laser(chunk: SimLaserChunk) -> bytes:
    """The whole packet for ``chunk``: 0x60 when it carries the odometric pose, else 0x61."""
    n = len(chunk.ranges_mm)
    if n > MAX_READINGS_PER_PACKET or chunk.first + n > chunk.total:
        raise ConfigError(f"a laser chunk of {n} readings from {chunk.first} does not fit a scan of {chunk.total}")
    head = _CHUNK_HEAD.pack(chunk.total, chunk.first, n)
    ranges = [min(max(int(r), 0), 0xFFFF) for r in chunk.ranges_mm]
    if chunk.odometry_mm_deg is not None:
        return encode_frame(SIM_LASER_PACKET, _POSE.pack(*chunk.odometry_mm_deg) + head + struct.pack(f"<{n}H", *ranges))
    refl = chunk.reflectance or (0,) * n
    body = b"".join(struct.pack("<HBBB", r, f, 0, 0) for r, f in zip(ranges, refl))
    return encode_frame(SIM_LASER_EXTENDED_PACKET, head + body + bytes((0, chunk.flags)))


def stage_beam_angles_deg(start_deg: float, end_deg: float, total: int) -> list[float]:
    """The bearing (deg, laser frame) of each of a scan's ``total`` readings, as Stage casts them.

    Stage spreads ``samples`` beams over the field of view at fov / samples apart from its start, so the
    last beam falls one step short of the end: 181 readings over -90..90 deg lie 0.9945 deg apart, the last
    at +89.0 deg (``model_laser.c``, ``laser_update``). ARIA places them at exactly the configured
    increment, which puts the far end of the scan a degree off; we follow Stage, which made the readings.
    """
    step = (end_deg - start_deg) / total if total > 0 else 0.0
    return [start_deg + k * step for k in range(total)]


def stage_sample_count(start_deg: float, end_deg: float, resolution_deg: float) -> int:
    """Readings per scan for a field of view and a resolution: ceil(ceil(fov) / res) + 1, AMRISim's
    ``Laser::setResolution`` (181 for 180 deg at 1 deg, 361 at 0.5 deg)."""
    return int(math.ceil(math.ceil(end_deg - start_deg) / resolution_deg - 1e-9)) + 1


@dataclass(frozen=True, slots=True)
class SimStat:
    """A SIMSTAT packet: the simulator's timing and its true pose of the robot.

    :ivar flags: :data:`SIMSTAT_GEOREFERENCED`, :data:`SIMSTAT_HAVE_ODOM_ERROR`.
    :ivar sim_interval_ms: simulated time per update; :ivar real_interval_ms: wall time it aims for;
        :ivar last_interval_ms: wall time the last update took.
    :ivar x_mm, y_mm, z_mm, th_deg: the true pose in the simulator's world (z is always 0).
    :ivar latitude_e7, longitude_e7, altitude_cm, gps_dop_x100: simulated GPS (0 without a georeference).
    :ivar odom_error_x, odom_error_y, odom_error_th: the simulator's odometry error terms (scaled integers).
    """

    flags: int
    sim_interval_ms: int
    real_interval_ms: int
    last_interval_ms: int
    x_mm: int
    y_mm: int
    z_mm: int
    th_deg: int
    latitude_e7: int = 0
    longitude_e7: int = 0
    altitude_cm: int = 0
    gps_dop_x100: int = -1
    odom_error_x: int = 0
    odom_error_y: int = 0
    odom_error_th: int = 0

    @property
    def pose(self) -> tuple[float, float, float]:
        """The true pose (x m, y m, yaw rad, wrapped to [-pi, pi)) in the simulator's world."""
        th = math.radians(self.th_deg)
        return self.x_mm / 1000.0, self.y_mm / 1000.0, (th + math.pi) % (2 * math.pi) - math.pi


def parse_simstat(payload: bytes) -> SimStat:
    """A 0x62 payload (two reserved bytes, then the fields of :class:`SimStat`, little-endian).

    :raises PacketError: shorter than the true pose; the GPS and odometry-error tail may be absent (MobileSim
        builds before the odometry-error fields), and read as their defaults.
    """
    need = _SIMSTAT.size - 7 * 4
    if len(payload) < need:
        raise PacketError(f"SIMSTAT needs at least {need} bytes, got {len(payload)}", payload)
    padded = bytes(payload[:_SIMSTAT.size]) + bytes(max(0, _SIMSTAT.size - len(payload)))
    v = _SIMSTAT.unpack(padded)
    return SimStat(*v[2:]) if len(payload) >= _SIMSTAT.size else SimStat(*v[2:10])


def encode_simstat(stat: SimStat) -> bytes:
    """The whole 0x62 packet for ``stat``."""
    return encode_frame(SIMSTAT_PACKET, _SIMSTAT.pack(0, 0, stat.flags, stat.sim_interval_ms, stat.real_interval_ms,
                                                      stat.last_interval_ms, stat.x_mm, stat.y_mm, stat.z_mm,
                                                      stat.th_deg, stat.latitude_e7, stat.longitude_e7,
                                                      stat.altitude_cm, stat.gps_dop_x100, stat.odom_error_x,
                                                      stat.odom_error_y, stat.odom_error_th))
