"""CONFIGpac (type 0x20): the controller's FLASH and working parameters (firmware_protocol.md §6.1).

Read in ARIA's order. A field past the end of the packet reads as 0 (or ""), as ARIA reads it; fields
after KinematicsDelay (Seekur, PowerBot and MTX extras) are not parsed because no P3-DX client uses them.
"""

from __future__ import annotations

import struct
from dataclasses import astuple, dataclass, fields

from p3dx_driver.errors import PacketError
from p3dx_driver.protocol.framing import encode_frame
from p3dx_driver.protocol.sip import CONFIG_PACKET

#: (field, kind) in wire order; kind is "str", "u8", "u16" or "s16".
LAYOUT: tuple[tuple[str, str], ...] = (
    ("robot_class", "str"), ("subclass", "str"), ("serial_number", "str"), ("four_motor", "u8"),
    ("rot_vel_top_deg_s", "u16"), ("trans_vel_top_mm_s", "u16"), ("rot_accel_top_deg_s2", "u16"),
    ("trans_accel_top_mm_s2", "u16"), ("pwm_max", "u16"), ("name", "str"), ("sip_cycle_ms", "u8"),
    ("host_baud", "u8"), ("aux1_baud", "u8"), ("has_gripper", "u16"), ("front_sonar", "u16"),
    ("rear_sonar", "u8"), ("low_battery_dv", "u16"), ("rev_count", "u16"), ("watchdog_ms", "u16"),
    ("normal_mpacs", "u8"), ("stall_val", "u16"), ("stall_count_ms", "u16"), ("joy_vel_mm_s", "u16"),
    ("joy_rvel_deg_s", "u16"), ("rot_vel_max_deg_s", "u16"), ("trans_vel_max_mm_s", "u16"),
    ("rot_accel_deg_s2", "u16"), ("rot_decel_deg_s2", "u16"), ("rot_kp", "u16"), ("rot_kv", "u16"),
    ("rot_ki", "u16"), ("trans_accel_mm_s2", "u16"), ("trans_decel_mm_s2", "u16"), ("trans_kp", "u16"),
    ("trans_kv", "u16"), ("trans_ki", "u16"), ("front_bumps", "u8"), ("rear_bumps", "u8"),
    ("charger_type", "u8"), ("sonar_cycle_ms", "u8"), ("auto_baud", "u8"), ("gyro_type", "u8"),
    ("drift_factor", "s16"), ("aux2_baud", "u8"), ("aux3_baud", "u8"), ("ticks_mm", "u16"),
    ("shutdown_voltage_dv", "u16"), ("firmware_version", "str"), ("gyro_cw", "u16"), ("gyro_ccw", "u16"),
    ("kinematics_delay_ms", "u8"),
)
_STRUCTS = {"u8": struct.Struct("<B"), "u16": struct.Struct("<H"), "s16": struct.Struct("<h")}


@dataclass(frozen=True, slots=True)
class ConfigPacket:
    """The CONFIG packet's fields, in wire order, ARCOS units in the names."""

    robot_class: str = "Pioneer"
    subclass: str = "p3dx-sh"
    serial_number: str = ""
    four_motor: int = 0
    rot_vel_top_deg_s: int = 500
    trans_vel_top_mm_s: int = 2200
    rot_accel_top_deg_s2: int = 500
    trans_accel_top_mm_s2: int = 1000
    pwm_max: int = 1000
    name: str = ""
    sip_cycle_ms: int = 100
    host_baud: int = 0
    aux1_baud: int = 0
    has_gripper: int = 0
    front_sonar: int = 1
    rear_sonar: int = 1
    low_battery_dv: int = 115
    rev_count: int = 16570
    watchdog_ms: int = 2000
    normal_mpacs: int = 0
    stall_val: int = 200
    stall_count_ms: int = 200
    joy_vel_mm_s: int = 300
    joy_rvel_deg_s: int = 60
    rot_vel_max_deg_s: int = 300
    trans_vel_max_mm_s: int = 1200
    rot_accel_deg_s2: int = 100
    rot_decel_deg_s2: int = 100
    rot_kp: int = 40
    rot_kv: int = 20
    rot_ki: int = 0
    trans_accel_mm_s2: int = 300
    trans_decel_mm_s2: int = 300
    trans_kp: int = 30
    trans_kv: int = 20
    trans_ki: int = 0
    front_bumps: int = 5
    rear_bumps: int = 5
    charger_type: int = 0
    sonar_cycle_ms: int = 40
    auto_baud: int = 2
    gyro_type: int = 0
    drift_factor: int = 0
    aux2_baud: int = 0
    aux3_baud: int = 0
    ticks_mm: int = 128
    shutdown_voltage_dv: int = 110
    firmware_version: str = ""
    gyro_cw: int = 0
    gyro_ccw: int = 0
    kinematics_delay_ms: int = 0


assert tuple(f.name for f in fields(ConfigPacket)) == tuple(n for n, _ in LAYOUT)


def parse_config(payload: bytes) -> ConfigPacket:
    """Parse a CONFIG payload; fields past its end read as 0 or "" (ARIA's behaviour)."""
    values: list[int | str] = []
    pos = 0
    n = len(payload)
    for _, kind in LAYOUT:
        if kind == "str":
            end = payload.find(b"\x00", pos)
            end = n if end < 0 else end
            values.append(payload[pos:end].decode("latin-1"))
            pos = min(end + 1, n)
        else:
            st = _STRUCTS[kind]
            if n - pos >= st.size:
                values.append(st.unpack_from(payload, pos)[0])
                pos += st.size
            else:
                values.append(0)
                pos = n
    return ConfigPacket(*values)  # type: ignore[arg-type]


def encode_config(config: ConfigPacket) -> bytes:
    """The whole CONFIG packet, every field in :data:`LAYOUT`.

    :raises PacketError: if a field does not fit its wire type.
    """
    out = bytearray()
    for (name, kind), value in zip(LAYOUT, astuple(config)):
        if kind == "str":
            out += str(value).encode("latin-1") + b"\x00"
        else:
            try:
                out += _STRUCTS[kind].pack(int(value))
            except struct.error:
                raise PacketError(f"CONFIG field {name} = {value} does not fit {kind}") from None
    return encode_frame(CONFIG_PACKET, bytes(out))
