"""The CONFIG packet (id 0x20, reply to CONFIG #18): every field of ARCOS.md 5.1, driven
by one field table for both encoding and decoding.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field, fields
from enum import Enum

from .errors import ProtocolError
from .framing import Frame, encode_frame

__all__ = [
    "CONFIG_FIELDS",
    "CONFIG_PACKET_ID",
    "ConfigPacket",
    "FieldType",
    "decode_config",
    "encode_config",
]

CONFIG_PACKET_ID = 0x20


class FieldType(Enum):
    """Wire type of one CONFIG field (integers little-endian, strings NUL-terminated)."""

    STR = "str"
    U8 = "B"
    S8 = "b"
    U16 = "H"
    S16 = "h"
    U32 = "I"


_T = FieldType
# (field name, wire type), in wire order (ARCOS.md 5.1 #1..#67).
CONFIG_FIELDS: tuple[tuple[str, FieldType], ...] = (
    ("robot_type", _T.STR),
    ("subtype", _T.STR),
    ("serial_number", _T.STR),
    ("four_mots", _T.U8),
    ("rot_vel_top", _T.U16),
    ("trans_vel_top", _T.U16),
    ("rot_acc_top", _T.U16),
    ("trans_acc_top", _T.U16),
    ("pwm_max", _T.U16),
    ("name", _T.STR),
    ("sip_cycle", _T.U8),
    ("host_baud", _T.U8),
    ("aux1_baud", _T.U8),
    ("has_gripper", _T.U16),
    ("front_sonar", _T.U16),
    ("rear_sonar", _T.U8),
    ("low_battery", _T.U16),
    ("rev_count", _T.U16),
    ("watchdog", _T.U16),
    ("p2mpacs", _T.U8),
    ("stall_val", _T.U16),
    ("stall_count", _T.U16),
    ("joy_vel", _T.U16),
    ("joy_rvel", _T.U16),
    ("rot_vel_max", _T.U16),
    ("trans_vel_max", _T.U16),
    ("rot_accel", _T.U16),
    ("rot_decel", _T.U16),
    ("rot_kp", _T.U16),
    ("rot_kv", _T.U16),
    ("rot_ki", _T.U16),
    ("trans_accel", _T.U16),
    ("trans_decel", _T.U16),
    ("trans_kp", _T.U16),
    ("trans_kv", _T.U16),
    ("trans_ki", _T.U16),
    ("front_bumps", _T.U8),
    ("rear_bumps", _T.U8),
    ("charger", _T.U8),
    ("sonar_cycle", _T.U8),
    ("autobaud", _T.U8),
    ("has_gyro", _T.U8),
    ("drift_factor", _T.S16),
    ("aux2_baud", _T.U8),
    ("aux3_baud", _T.U8),
    ("ticks_mm", _T.U16),
    ("shutdown_volts", _T.U16),
    ("firmware_version", _T.STR),
    ("gyro_cw", _T.U16),
    ("gyro_ccw", _T.U16),
    ("kinematics_delay", _T.U8),
    ("lat_vel_top", _T.U16),
    ("lat_acc_top", _T.U16),
    ("lat_vel_max", _T.U16),
    ("lat_accel", _T.U16),
    ("lat_decel", _T.U16),
    ("powerbot_charge_threshold", _T.U16),
    ("pdb_port", _T.U8),
    ("gyro_rate_limit", _T.U16),
    ("high_temp_shutdown", _T.S8),
    ("power_bits", _T.U16),
    ("battery_type", _T.U8),
    ("soc_low", _T.U16),
    ("soc_shutdown", _T.U16),
    ("bootloader_version", _T.STR),
    ("config_flags", _T.U32),
    ("gyro_fw_version", _T.S16),
)

_STRUCTS = {t: struct.Struct("<" + t.value) for t in FieldType if t is not FieldType.STR}
_LIMITS = {
    FieldType.U8: (0, 0xFF),
    FieldType.S8: (-0x80, 0x7F),
    FieldType.U16: (0, 0xFFFF),
    FieldType.S16: (-0x8000, 0x7FFF),
    FieldType.U32: (0, 0xFFFFFFFF),
}
# Value a field takes when the packet ends before it (ARIA reads missing bytes as 0;
# ARIA's "absent" high-temperature shutdown is -128).
_MISSING = {"high_temp_shutdown": -128}


@dataclass(frozen=True, slots=True)
class ConfigPacket:
    """Robot FLASH configuration. Speeds mm/s and deg/s, accels mm/s^2 and deg/s^2,
    voltages 0.1 V, times ms, baud as HOSTBAUD codes. Defaults follow AMRISim's column of
    ARCOS.md 5.1, except ``autobaud`` 0 (an emulator that cannot switch baud must not
    report 2) and ``high_temp_shutdown`` -128 (ARIA's "absent").

    ``fields_present`` (not compared) says how many table fields a decoded packet carried;
    fields past it hold 0 / "" (-128 for high_temp_shutdown), as ARIA reads them.
    """

    robot_type: str = "Pioneer"
    subtype: str = "p2dx"
    serial_number: str = "SIM"
    four_mots: int = 0
    rot_vel_top: int = 9999
    trans_vel_top: int = 9999
    rot_acc_top: int = 9999
    trans_acc_top: int = 9999
    pwm_max: int = 400
    name: str = "AMRISim"
    sip_cycle: int = 100
    host_baud: int = 0
    aux1_baud: int = 0
    has_gripper: int = 0
    front_sonar: int = 1
    rear_sonar: int = 1
    low_battery: int = 0
    rev_count: int = 0
    watchdog: int = 2000
    p2mpacs: int = 0
    stall_val: int = 0
    stall_count: int = 0
    joy_vel: int = 0
    joy_rvel: int = 0
    rot_vel_max: int = 150
    trans_vel_max: int = 3000
    rot_accel: int = 100
    rot_decel: int = 100
    rot_kp: int = 0
    rot_kv: int = 0
    rot_ki: int = 0
    trans_accel: int = 300
    trans_decel: int = 300
    trans_kp: int = 0
    trans_kv: int = 0
    trans_ki: int = 0
    front_bumps: int = 0
    rear_bumps: int = 0
    charger: int = 0
    sonar_cycle: int = 0
    autobaud: int = 0
    has_gyro: int = 0
    drift_factor: int = 0
    aux2_baud: int = 0
    aux3_baud: int = 0
    ticks_mm: int = 0
    shutdown_volts: int = 0
    firmware_version: str = "S.0"
    gyro_cw: int = 0
    gyro_ccw: int = 0
    kinematics_delay: int = 0
    lat_vel_top: int = 9999
    lat_acc_top: int = 9999
    lat_vel_max: int = 0
    lat_accel: int = 0
    lat_decel: int = 0
    powerbot_charge_threshold: int = 0
    pdb_port: int = 0
    gyro_rate_limit: int = 0
    high_temp_shutdown: int = -128
    power_bits: int = 0
    battery_type: int = 0
    soc_low: int = 0
    soc_shutdown: int = 0
    bootloader_version: str = ""
    config_flags: int = 0
    gyro_fw_version: int = 0
    fields_present: int = field(default=len(CONFIG_FIELDS), compare=False)

    def __post_init__(self) -> None:
        for name, kind in CONFIG_FIELDS:
            value = getattr(self, name)
            if kind is FieldType.STR:
                if not isinstance(value, str) or "\x00" in value or not value.isascii():
                    raise ProtocolError(
                        f"CONFIG field {name} = {value!r} must be ASCII without NUL"
                    )
                continue
            lo, hi = _LIMITS[kind]
            if not lo <= value <= hi:
                raise ProtocolError(f"CONFIG field {name} = {value} is outside {lo}..{hi}")
        if not 0 <= self.fields_present <= len(CONFIG_FIELDS):
            raise ProtocolError(f"CONFIG fields_present {self.fields_present} out of range")


def encode_config(cfg: ConfigPacket) -> bytes:
    """Whole wire frame (id 0x20) carrying every field of ``cfg`` in table order.

    Raises ProtocolError if the strings make the packet exceed the 200-byte count.
    """
    parts: list[bytes] = []
    for name, kind in CONFIG_FIELDS:
        value = getattr(cfg, name)
        if kind is FieldType.STR:
            parts.append(value.encode("ascii") + b"\x00")
        else:
            parts.append(_STRUCTS[kind].pack(value))
    return encode_frame(CONFIG_PACKET_ID, b"".join(parts))


def decode_config(frame: Frame) -> ConfigPacket:
    """Parse a CONFIG frame field by field.

    Fields missing at the end take 0 / "" (ARIA behaviour) and ``fields_present`` tells how
    many were complete; a final string without its NUL is accepted. Bytes after the last
    field are ignored. Raises ProtocolError for a wrong id or non-ASCII string bytes.
    """
    if frame.packet_id != CONFIG_PACKET_ID:
        raise ProtocolError(f"packet id 0x{frame.packet_id:02X} is not CONFIG (0x20)")
    data = frame.payload
    size = len(data)
    at = 0
    values: dict[str, int | str] = {}
    present = 0
    for name, kind in CONFIG_FIELDS:
        if at >= size:
            break
        if kind is FieldType.STR:
            end = data.find(b"\x00", at)
            raw = data[at:] if end < 0 else data[at:end]
            at = size if end < 0 else end + 1
            try:
                values[name] = raw.decode("ascii")
            except UnicodeDecodeError as exc:
                raise ProtocolError(f"CONFIG field {name} is not ASCII: {raw!r}") from exc
        else:
            codec = _STRUCTS[kind]
            if at + codec.size > size:
                break
            values[name] = codec.unpack_from(data, at)[0]
            at += codec.size
        present += 1
    for name, kind in CONFIG_FIELDS[present:]:
        values[name] = "" if kind is FieldType.STR else _MISSING.get(name, 0)
    return ConfigPacket(fields_present=present, **values)  # type: ignore[arg-type]


def _check_table() -> None:
    """The table and the dataclass must list the same fields in the same order."""
    names = tuple(f.name for f in fields(ConfigPacket))[:-1]
    if names != tuple(n for n, _ in CONFIG_FIELDS):
        raise ProtocolError("CONFIG_FIELDS and ConfigPacket disagree")


_check_table()
