"""Client commands and the ARCOS.md 8 wire table (both directions), plus 10.3/10.12."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from p2dx_bridge import (
    ARG_KIND,
    ArgKind,
    ClientCommand,
    Command,
    Frame,
    FrameDecoder,
    MalformedCommand,
    ProtocolError,
    Sip,
    SipTail,
    SonarReading,
    Sync,
    Sync2Reply,
    decode_command,
    decode_server_packet,
    decode_sim_pose,
    encode_command,
    encode_sim_set_pose,
    encode_sip,
    encode_str_command,
    encode_two_bytes,
    signed_byte,
    split_two_bytes,
)

C = ClientCommand
SIP_MOVING_OBJ = Sip(
    0x33, 1190, 0x7DAD, 1024, 200, 200, 130, 0, 0, 0x1F, 0,
    (SonarReading(3, 5597), SonarReading(12, 14925)), 0, 0, 0, 0xFF, 0xFF,
    SipTail.ARCOS, 130, 0, 0, 0, 0, -127, 0,
)
SIP_STOPPED_OBJ = Sip(
    0x32, 1190, 0x7DAD, 1024, 200, 200, 130, 0, 0, 0x1F, 0, (), 0, 0, 0, 0xFF, 0xFF,
    battery_x10=130,
)

# (object, wire hex, nul flag for strings) -- every byte string copied from ARCOS.md 8.
WIRE_TABLE: list[tuple[object, str, bool]] = [
    (C(Sync.SYNC0), "FA FB 03 00 00 00", True),
    (C(Sync.SYNC1), "FA FB 03 01 00 01", True),
    (C(Sync.SYNC2), "FA FB 03 02 00 02", True),
    (C(Command.OPEN, 1), "FA FB 06 01 3B 01 00 02 3B", True),
    (C(Command.CLOSE, 1), "FA FB 06 02 3B 01 00 03 3B", True),
    (C(Command.ENABLE, 1), "FA FB 06 04 3B 01 00 05 3B", True),
    (C(Command.ENABLE, 0), "FA FB 06 04 3B 00 00 04 3B", True),
    (C(Command.SONAR, 1), "FA FB 06 1C 3B 01 00 1D 3B", True),
    (C(Command.CONFIG, 1), "FA FB 06 12 3B 01 00 13 3B", True),
    (C(Command.VEL, 200), "FA FB 06 0B 3B C8 00 D3 3B", True),
    (C(Command.VEL, -200), "FA FB 06 0B 1B C8 00 D3 1B", True),
    (C(Command.RVEL, -15), "FA FB 06 15 1B 0F 00 24 1B", True),
    (C(Command.RVEL, 15), "FA FB 06 15 3B 0F 00 24 3B", True),
    (C(Command.HEAD, -90), "FA FB 06 0C 1B 5A 00 66 1B", True),
    (C(Command.SETA, -300), "FA FB 06 05 1B 2C 01 31 1C", True),
    (C(Command.SETV, 400), "FA FB 06 06 3B 90 01 96 3C", True),
    (C(Command.STOP), "FA FB 03 1D 00 1D", True),
    (C(Command.E_STOP), "FA FB 03 37 00 37", True),
    (C(Command.HOSTBAUD, 2), "FA FB 06 32 3B 02 00 34 3B", True),
    (C(Command.BATTERYINFO, 1), "FA FB 06 3E 3B 01 00 3F 3B", True),
    (C(Command.ENCODER, 2), "FA FB 06 13 3B 02 00 15 3B", True),
    (C(Command.VEL2, -251), "FA FB 06 20 1B FB 00 1B 1B", True),
    (C(Command.DIGOUT, 0x0101), "FA FB 06 1E 3B 01 01 1F 3C", True),
    (C(Command.POLLING, text=b"\x01\x02"), "FA FB 08 03 2B 02 01 02 00 07 2C", True),
    (C(Command.POLLING, text=b"\x01\x04"), "FA FB 07 03 2B 02 01 04 05 28", False),
    (
        Sync2Reply("AMRISim", "Pioneer", "p2dx"),
        "FA FB 18 02 41 4D 52 49 53 69 6D 00 50 69 6F 6E 65 65 72 00 70 32 64 78 00 EA BD",
        True,
    ),
    (
        Sync2Reply("Pioneer", "Pioneer", "P2DX"),
        "FA FB 18 02 50 69 6F 6E 65 65 72 00 50 69 6F 6E 65 65 72 00 50 32 44 58 00 07 C0",
        True,
    ),
    (
        SIP_MOVING_OBJ,
        (
            "FA FB 2C 33 A6 04 AD 7D 00 04 C8 00 C8 00 82 00 00 00 00 1F 00 00 02 03 DD 15 0C"
            " 4D 3A 00 00 00 FF FF 82 00 00 00 00 00 00 00 00 81 00 C2 0B"
        ),
        True,
    ),
    (
        SIP_STOPPED_OBJ,
        (
            "FA FB 26 32 A6 04 AD 7D 00 04 C8 00 C8 00 82 00 00 00 00 1F 00 00 00 00 00 00 FF"
            " FF 82 00 00 00 00 00 00 00 00 81 00 5A E6"
        ),
        True,
    ),
]

_ENCODERS: dict[type, Callable[[object, bool], bytes]] = {
    ClientCommand: lambda o, nul: o.encode(nul),  # type: ignore[attr-defined]
    Sync2Reply: lambda o, nul: o.encode(),  # type: ignore[attr-defined]
    Sip: lambda o, nul: encode_sip(o),  # type: ignore[arg-type]
}
_DECODERS: dict[type, Callable[[Frame], object]] = {
    ClientCommand: decode_command,
    Sync2Reply: lambda f: decode_server_packet(f, handshake=True),
    Sip: lambda f: decode_server_packet(f, handshake=False),
}


def _one_frame(wire: bytes) -> Frame:
    d = FrameDecoder()
    events = d.feed(wire)
    assert len(events) == 1 and isinstance(events[0], Frame), events
    return events[0]


@pytest.mark.parametrize(("obj", "hexbytes", "nul"), WIRE_TABLE)
def test_wire_table_encode(obj: object, hexbytes: str, nul: bool) -> None:
    assert _ENCODERS[type(obj)](obj, nul) == bytes.fromhex(hexbytes)


@pytest.mark.parametrize(("obj", "hexbytes", "nul"), WIRE_TABLE)
def test_wire_table_decode(obj: object, hexbytes: str, nul: bool) -> None:
    wire = bytes.fromhex(hexbytes)
    garbage = b"WMS2\r\x00\xfa\x13" + wire + b"\xfa"
    for data in (wire, garbage):
        d = FrameDecoder()
        frames = [e for i in range(len(data)) for e in d.feed(data[i : i + 1])]
        assert len(frames) == 1 and isinstance(frames[0], Frame)
        assert _DECODERS[type(obj)](frames[0]) == obj


def test_rvel_sign() -> None:
    assert decode_command(_one_frame(bytes.fromhex("FA FB 06 15 1B 0F 00 24 1B"))) == C(21, -15)
    assert decode_command(_one_frame(bytes.fromhex("FA FB 06 15 3B 0F 00 24 3B"))) == C(21, 15)


def test_vel2_packed_negative() -> None:
    cmd = decode_command(_one_frame(bytes.fromhex("FA FB 06 20 1B FB 00 1B 1B")))
    assert isinstance(cmd, ClientCommand) and cmd.value == -251
    high, low = split_two_bytes(cmd.value)
    assert (high, low) == (0xFF, 0x05)
    assert (signed_byte(high) * 20, signed_byte(low) * 20) == (-20, 100)
    assert encode_two_bytes(Command.VEL2, -1, 5) == bytes.fromhex("FA FB 06 20 1B FB 00 1B 1B")
    assert encode_two_bytes(Command.VEL2, 0xFF, 5) == bytes.fromhex("FA FB 06 20 1B FB 00 1B 1B")


def test_digout_minus_256() -> None:
    wire = bytes.fromhex("FA FB 06 1E 1B 00 01 1E 1C")
    cmd = decode_command(_one_frame(wire))
    assert cmd == C(Command.DIGOUT, -256)
    assert split_two_bytes(-256) == (0xFF, 0x00)
    assert encode_two_bytes(Command.DIGOUT, 0xFF, 0x00) == wire
    assert encode_two_bytes(Command.DIGOUT, 1, 1) == bytes.fromhex("FA FB 06 1E 3B 01 01 1F 3C")


def test_int16_extremes() -> None:
    assert encode_command(Command.VEL, -32768)[4:7] == bytes.fromhex("1B 00 80")
    assert encode_command(Command.VEL, 32767)[4:7] == bytes.fromhex("3B FF 7F")
    assert decode_command(Frame(11, bytes.fromhex("1B 00 80"))) == C(11, -32768)
    assert encode_two_bytes(Command.VEL2, -128, 0)[4:7] == bytes.fromhex("1B 00 80")


def test_builders_equal_dataclass_encoding() -> None:
    assert encode_command(Command.VEL, 200) == bytes.fromhex("FA FB 06 0B 3B C8 00 D3 3B")
    assert encode_command(Command.STOP) == bytes.fromhex("FA FB 03 1D 00 1D")
    assert encode_str_command(Command.POLLING, b"\x01\x04", nul=False) == bytes.fromhex(
        "FA FB 07 03 2B 02 01 04 05 28"
    )


def test_int_commands_match_the_wire_and_refuse_what_does_not_fit() -> None:
    """encode_command's int forms against ARCOS.md's bytes (RVEL +-15, DIGOUT -256); outside a
    byte or int16, ProtocolError."""
    assert encode_command(Command.RVEL, -15) == bytes.fromhex("FA FB 06 15 1B 0F 00 24 1B")
    assert encode_command(Command.RVEL, 15) == bytes.fromhex("FA FB 06 15 3B 0F 00 24 3B")
    assert encode_command(Command.DIGOUT, -256) == bytes.fromhex("FA FB 06 1E 1B 00 01 1E 1C")
    for command, value in ((256, 0), (-1, 0), (11, 32768), (11, -32769)):
        with pytest.raises(ProtocolError):
            encode_command(command, value)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"command": 256}, "256"),
        ({"command": 11, "value": 32768}, "32768"),
        ({"command": 11, "value": -32769}, "-32769"),
        ({"command": 3, "text": bytes(200)}, "200"),
        ({"command": 3, "value": 1, "text": b"x"}, "both"),
    ],
)
def test_client_command_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ProtocolError, match=match):
        ClientCommand(**kwargs)  # type: ignore[arg-type]


def test_string_too_long_for_frame() -> None:
    assert len(encode_str_command(Command.SAY, bytes(194))) == 203
    with pytest.raises(ProtocolError, match="201"):
        encode_str_command(Command.SAY, bytes(195))
    with pytest.raises(ProtocolError, match="-129"):
        encode_two_bytes(Command.VEL2, -129, 0)


@pytest.mark.parametrize(
    ("payload", "expected"),
    [
        ("", C(5)),
        ("3B 01 00 FF EE", C(5, 1)),  # trailing bytes ignored
        ("1B 00 00", C(5, 0)),
        ("2B 00", C(5, text=b"")),
        ("2B 03 41 42 43 00 99", C(5, text=b"ABC")),
        ("3B 01", MalformedCommand(5, bytes.fromhex("3B 01"), "truncated int argument")),
        ("2B", MalformedCommand(5, b"\x2b", "missing string length")),
        ("3B FF FF", MalformedCommand(5, bytes.fromhex("3B FF FF"),
                                      "int argument 65535 out of 16-bit range")),
        ("1B 01 80", MalformedCommand(5, bytes.fromhex("1B 01 80"),
                                      "int argument -32769 out of 16-bit range")),
    ],
)
def test_decode_command_cases(payload: str, expected: object) -> None:
    assert decode_command(Frame(5, bytes.fromhex(payload))) == expected


def test_decode_command_bad_string_and_type() -> None:
    bad = decode_command(Frame(3, bytes.fromhex("2B 05 01 02")))
    assert isinstance(bad, MalformedCommand) and "length 5" in bad.reason
    unknown = decode_command(Frame(3, bytes.fromhex("44 01 00")))
    assert isinstance(unknown, MalformedCommand) and unknown.reason == "unknown argument type 0x44"


def test_arg_kind_table() -> None:
    assert ARG_KIND[Command.VEL] is ArgKind.INT
    assert ARG_KIND[Command.POLLING] is ArgKind.STR
    assert ARG_KIND[Command.VEL2] is ArgKind.TWO_BYTES
    assert ARG_KIND[Command.DIGOUT] is ArgKind.TWO_BYTES
    assert ARG_KIND[Command.PTUPOS] is ArgKind.TWO_BYTES
    assert ARG_KIND[Command.STOP] is ArgKind.NONE
    assert set(ARG_KIND) == set(Command)
    assert (Command.ROTKP, Command.TRANSKI, Command.MAINTENANCE) == (82, 87, 255)


def test_sim_set_pose() -> None:
    wire = encode_sim_set_pose(1000, -2000, 90)
    frame = _one_frame(wire)
    assert frame.packet_id == 224
    assert frame.payload == bytes.fromhex("3B E8 03 00 00 30 F8 FF FF 5A 00 00 00")
    assert decode_sim_pose(frame) == (1000, -2000, 90)
    assert decode_sim_pose(Frame(224, b"\x3b\x01")) is None
