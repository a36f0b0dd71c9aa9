"""CONFIG packet (0x20): table/dataclass agreement, layout, round trip, truncation."""

from __future__ import annotations

import dataclasses
import struct

import pytest

from p2dx_bridge import (
    CONFIG_FIELDS,
    ConfigPacket,
    FieldType,
    Frame,
    FrameDecoder,
    ProtocolError,
    decode_config,
    decode_server_packet,
    encode_config,
)


def _frame(wire: bytes) -> Frame:
    events = FrameDecoder().feed(wire)
    assert len(events) == 1 and isinstance(events[0], Frame)
    return events[0]


def test_table_has_every_field_in_order() -> None:
    names = [n for n, _ in CONFIG_FIELDS]
    assert len(names) == 67
    assert names[0] == "robot_type" and names[-1] == "gyro_fw_version"
    assert dict(CONFIG_FIELDS)["rear_sonar"] is FieldType.U8  # the 1-byte oddity
    assert dict(CONFIG_FIELDS)["drift_factor"] is FieldType.S16
    assert dict(CONFIG_FIELDS)["config_flags"] is FieldType.U32


def test_defaults() -> None:
    cfg = ConfigPacket()
    assert (cfg.sip_cycle, cfg.watchdog, cfg.autobaud) == (100, 2000, 0)
    assert (cfg.trans_vel_max, cfg.rot_vel_max, cfg.trans_accel) == (3000, 150, 300)
    assert cfg.fields_present == 67


def test_layout_of_head_and_sip_cycle() -> None:
    wire = encode_config(ConfigPacket())
    assert wire[:4] == bytes.fromhex("FA FB") + bytes((len(wire) - 3, 0x20))
    body = wire[4:-2]
    head = b"Pioneer\x00p2dx\x00SIM\x00" + b"\x00" + struct.pack("<5H", 9999, 9999, 9999, 9999, 400)
    assert body.startswith(head + b"AMRISim\x00" + bytes((100, 0, 0)))
    # HASGRIPPER u16, FRONTSONAR u16, REARSONAR u8, LOWBATTERY, REVCOUNT, WATCHDOG u16
    rest = body[len(head) + 8 + 3 :]
    assert rest[:11] == struct.pack("<HHBHHH", 0, 1, 1, 0, 0, 2000)


def test_round_trip_default_and_custom() -> None:
    cfg = dataclasses.replace(
        ConfigPacket(), name="p2dx-emu", drift_factor=-5, high_temp_shutdown=60,
        config_flags=0xDEADBEEF, gyro_fw_version=-2, bootloader_version="B1", autobaud=2,
    )
    for c in (ConfigPacket(), cfg):
        got = decode_config(_frame(encode_config(c)))
        assert got == c
        assert got.fields_present == 67
    assert decode_server_packet(_frame(encode_config(cfg)), handshake=False) == cfg


def test_truncated_config() -> None:
    payload = encode_config(ConfigPacket())[4:-2]
    # Cut in the middle of WATCHDOG (field 19): 18 fields survive.
    idx = payload.index(struct.pack("<H", 2000))
    got = decode_config(Frame(0x20, payload[: idx + 1]))
    assert got.fields_present == 18
    assert got.rev_count == 0 and got.front_sonar == 1
    assert got.watchdog == 0 and got.sip_cycle == 100
    assert got.firmware_version == "" and got.high_temp_shutdown == -128
    assert got.lat_vel_top == 0  # missing -> 0 as ARIA reads it, not the default 9999


def test_truncated_inside_string() -> None:
    got = decode_config(Frame(0x20, b"Pioneer\x00p2d"))
    assert (got.robot_type, got.subtype, got.fields_present) == ("Pioneer", "p2d", 2)
    assert got.sip_cycle == 0
    empty = decode_config(Frame(0x20, b""))
    assert empty.fields_present == 0 and empty.robot_type == ""


def test_errors() -> None:
    with pytest.raises(ProtocolError, match="0x21"):
        decode_config(Frame(0x21, b""))
    with pytest.raises(ProtocolError, match="not ASCII"):
        decode_config(Frame(0x20, b"Pio\xffneer\x00"))
    with pytest.raises(ProtocolError, match="watchdog"):
        ConfigPacket(watchdog=70000)
    with pytest.raises(ProtocolError, match="name"):
        ConfigPacket(name="a\x00b")
    with pytest.raises(ProtocolError, match="200"):
        encode_config(ConfigPacket(serial_number="x" * 100))
    bad = decode_server_packet(Frame(0x20, b"Pio\xffneer\x00"), handshake=False)
    assert type(bad).__name__ == "MalformedPacket"
