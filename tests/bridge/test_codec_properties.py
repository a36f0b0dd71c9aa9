"""Property tests: decode(encode(x)) == x for every codec, and the frame decoder's
behaviour on arbitrary byte streams (only Frame/BadFrame, consistent counters, recovery).
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any

from hypothesis import example, given, settings
from hypothesis import strategies as st

from p2dx_bridge import (
    CONFIG_FIELDS,
    BadFrame,
    ClientCommand,
    ConfigPacket,
    FieldType,
    Frame,
    FrameDecoder,
    MalformedCommand,
    MalformedPacket,
    ResetNotice,
    Sip,
    SipTail,
    SonarReading,
    Sync2Reply,
    SyncEcho,
    UnknownPacket,
    decode_command,
    decode_config,
    decode_server_packet,
    decode_sip,
    decode_sync2,
    encode_config,
    encode_frame,
    encode_sip,
)

u8 = st.integers(0, 0xFF)
s8 = st.integers(-0x80, 0x7F)
u16 = st.integers(0, 0xFFFF)
s16 = st.integers(-0x8000, 0x7FFF)
ascii_text = st.text(st.characters(min_codepoint=1, max_codepoint=127), max_size=12)

PROFILE = settings(max_examples=150, deadline=None)


def _only_frame(wire: bytes) -> Frame:
    events = FrameDecoder().feed(wire)
    assert len(events) == 1 and isinstance(events[0], Frame)
    return events[0]


@st.composite
def sips(draw: st.DrawFn) -> Sip:
    tail = draw(st.sampled_from(SipTail))
    arcos = tail is SipTail.ARCOS
    sonar = draw(st.lists(st.builds(SonarReading, u8, u16), max_size=16))
    return Sip(
        draw(st.sampled_from([0x32, 0x33])), draw(u16), draw(u16), draw(s16), draw(s16),
        draw(s16), draw(u8), draw(u16), draw(s16), draw(u16), draw(u8), tuple(sonar),
        draw(u8), draw(u8), draw(u8), draw(u8), draw(u8), tail,
        draw(u16) if arcos else 0, draw(u8) if arcos else 0, draw(s16) if arcos else 0,
        draw(u16) if arcos else 0, draw(s16) if arcos else 0,
        draw(s8) if arcos else -127, draw(s8) if arcos else 0,
    )


_CFG_VALUES = {
    FieldType.STR: ascii_text,
    FieldType.U8: u8,
    FieldType.S8: s8,
    FieldType.U16: u16,
    FieldType.S16: s16,
    FieldType.U32: st.integers(0, 0xFFFFFFFF),
}


@st.composite
def configs(draw: st.DrawFn) -> ConfigPacket:
    values: dict[str, Any] = {name: draw(_CFG_VALUES[kind]) for name, kind in CONFIG_FIELDS}
    return ConfigPacket(**values)


commands = st.one_of(
    st.builds(ClientCommand, u8),
    st.builds(ClientCommand, u8, s16),
    st.builds(lambda c, t: ClientCommand(c, text=t), u8, st.binary(max_size=194)),
)


@PROFILE
@given(sips())
def test_sip_round_trip(sip: Sip) -> None:
    frame = _only_frame(encode_sip(sip))
    assert decode_sip(frame) == sip
    assert decode_server_packet(frame, handshake=True) == sip


@PROFILE
@given(configs())
def test_config_round_trip(cfg: ConfigPacket) -> None:
    assert decode_config(_only_frame(encode_config(cfg))) == cfg


@PROFILE
@given(commands, st.booleans())
def test_command_round_trip(cmd: ClientCommand, nul: bool) -> None:
    assert decode_command(_only_frame(cmd.encode(nul))) == cmd


@PROFILE
@given(ascii_text, ascii_text, ascii_text)
def test_sync2_round_trip(name: str, robot_class: str, subclass: str) -> None:
    reply = Sync2Reply(name, robot_class, subclass)
    frame = _only_frame(reply.encode())
    assert decode_sync2(frame) == reply
    assert decode_server_packet(frame, handshake=True) == reply


def _arcos_checksum(body: bytes) -> int:
    """ARCOS.md 1.2 written out: big-endian pairs summed mod 65536, an odd last byte XORed."""
    acc = 0
    for i in range(0, len(body) - 1, 2):
        acc = (acc + (body[i] << 8 | body[i + 1])) & 0xFFFF
    return acc ^ body[-1] if len(body) % 2 else acc


def test_reference_checksum_matches_the_arcos_examples() -> None:
    assert _arcos_checksum(bytes.fromhex("0B 3B C8 00")) == 0xD33B
    assert _arcos_checksum(bytes.fromhex("20 41 42")) == 0x2003
    assert _arcos_checksum(b"\x00") == 0 and _arcos_checksum(b"\x32") == 0x0032


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    bounds = [0, *points, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(bounds)]


@PROFILE
@given(st.binary(max_size=600), st.lists(st.integers(0, 10_000), max_size=20))
def test_any_stream_yields_only_counted_events(data: bytes, cuts: list[int]) -> None:
    d = FrameDecoder()
    events = [e for chunk in _chunks(data, cuts) for e in d.feed(chunk)]
    assert all(isinstance(e, Frame | BadFrame) for e in events)
    assert d.frames + d.bad_checksum + d.bad_count == len(events)
    assert d.frames == sum(isinstance(e, Frame) for e in events)
    assert d.bad_count == sum(isinstance(e, BadFrame) and e.reason == "count" for e in events)
    assert d.pending <= 258
    assert d.resyncs <= d.skipped_bytes <= len(data)
    tally = (
        sum(len(e.wire) for e in events if isinstance(e, Frame))
        + d.bad_checksum + d.bad_count + d.skipped_bytes + d.dropped_bytes + d.pending
    )
    assert tally <= len(data)
    if d.bad_checksum + d.bad_count == 0:
        assert tally == len(data)
    # Every frame is a well-formed packet of the stream (ARCOS.md 1.1/1.2, checked here by
    # hand): FA FB, count = payload + 3, checksum high byte first; found in order in the input.
    at = 0
    for e in events:
        if isinstance(e, Frame):
            body = bytes([e.packet_id]) + e.payload
            raw = b"\xfa\xfb" + bytes([len(body) + 2]) + body
            raw += _arcos_checksum(body).to_bytes(2, "big")
            at = data.index(raw, at) + len(raw)
    # Chunking never changes what is decoded.
    assert FrameDecoder().feed(data) == events


@PROFILE
@given(
    st.binary(max_size=300),
    st.lists(st.integers(0, 10_000), max_size=10),
    st.integers(0, 0xFF),
    st.binary(max_size=40),
)
@example(garbage=b"WMS2\r\xfa\xfb\xc8", cuts=[], packet_id=11, payload=b"\x3b\xc8\x00")
@example(garbage=b"\xfa\xfb\x00\xfa", cuts=[3], packet_id=0xFA, payload=b"\xfb")
def test_valid_frame_after_garbage_is_recovered(
    garbage: bytes, cuts: list[int], packet_id: int, payload: bytes
) -> None:
    wire = encode_frame(packet_id, payload)
    d = FrameDecoder()
    events = [e for chunk in _chunks(garbage + wire, cuts) for e in d.feed(chunk)]
    # Garbage ending in a header with a large count holds the stream until the caller
    # gives up on the partial packet (the 100 ms gap rule).
    while d.pending:
        assert d.discard_partial() > 0
        events += d.feed(b"")
    assert [e for e in events if isinstance(e, Frame)][-1] == Frame(packet_id, payload)


# --- reference decoders written from ARCOS.md alone (int.from_bytes, no struct, no codec) ---

def _le(data: bytes, at: int, size: int, signed: bool = False) -> int:
    return int.from_bytes(data[at:at + size], "little", signed=signed)


def _ref_sip(packet_id: int, p: bytes) -> Sip | None:
    """ARCOS.md 4.1, offsets shifted by the 4 bytes before the payload; None = malformed.

    Our rules where ARCOS.md leaves it open (sip.py): a count above 127, a cut fixed part or
    sonar list, or fewer than 5 bytes after the list are refused; 16 or more bytes after the
    list are the ARCOS tail, and 4 more are uC TIME."""
    if len(p) < 19 or p[18] > 127 or len(p) < 19 + 3 * p[18]:
        return None
    n = p[18]
    sonar = tuple(SonarReading(p[19 + 3 * i], _le(p, 20 + 3 * i, 2)) for i in range(n))
    k = 19 + 3 * n
    rest = len(p) - k
    if rest < 5:
        return None
    common: dict[str, Any] = dict(
        packet_type=packet_id, xpos=_le(p, 0, 2), ypos=_le(p, 2, 2),
        thpos=_le(p, 4, 2, True), lvel=_le(p, 6, 2, True), rvel=_le(p, 8, 2, True),
        battery=p[10], stall=_le(p, 11, 2), control=_le(p, 13, 2, True), flags=_le(p, 15, 2),
        compass=p[17], sonar=sonar, grip_state=p[k], anport=p[k + 1], analog=p[k + 2],
        digin=p[k + 3], digout=p[k + 4])
    if rest < 16:
        return Sip(**common, tail=SipTail.P2OS)
    return Sip(**common, tail=SipTail.ARCOS, battery_x10=_le(p, k + 5, 2),
               charge_state=p[k + 7], rotvel=_le(p, k + 8, 2, True),
               fault_flags=_le(p, k + 10, 2), latvel=_le(p, k + 12, 2, True),
               temperature=_le(p, k + 14, 1, True), soc=_le(p, k + 15, 1, True),
               uc_time_ms=_le(p, k + 16, 4) if rest >= 20 else None)


# ARCOS.md 5.1, fields 1..67: s = NUL-terminated string, B/b = u8/s8, H/h = u16/s16, I = u32
_REF_CONFIG_TYPES = "sssBHHHHHsBBBHHBHHHBHHHHHHHHHHHHHHHHBBBBBBhBBHHsHHBHHHHHHBHbHBHHsIh"
_REF_SIZES = {"B": (1, False), "b": (1, True), "H": (2, False), "h": (2, True), "I": (4, False)}


def _ref_config(p: bytes) -> tuple[list[int | str], int] | None:
    """(values, fields present) with ARIA's zeros for missing fields (high temp -128), or
    None when a string is not ASCII."""
    values: list[int | str] = []
    at = 0
    for kind in _REF_CONFIG_TYPES:
        if at >= len(p):
            break
        if kind == "s":
            end = p.find(b"\x00", at)
            raw = p[at:] if end < 0 else p[at:end]
            if not raw.isascii():
                return None
            values.append(raw.decode("ascii"))
            at = len(p) if end < 0 else end + 1
            continue
        size, signed = _REF_SIZES[kind]
        if at + size > len(p):
            break
        values.append(_le(p, at, size, signed))
        at += size
    present = len(values)
    for i, kind in enumerate(_REF_CONFIG_TYPES[present:], present):
        values.append("" if kind == "s" else -128 if i == 59 else 0)
    return values, present


def _ref_command(packet_id: int, p: bytes) -> ClientCommand | None:
    """ARCOS.md 1.5: bare, 3B/1B + LE16 magnitude (sign-magnitude), 2B L chars; None =
    malformed (short argument, +32768 or beyond -32768, unknown type byte)."""
    if not p:
        return ClientCommand(packet_id)
    if p[0] in (0x3B, 0x1B):
        if len(p) < 3 or _le(p, 1, 2) > (0x7FFF if p[0] == 0x3B else 0x8000):
            return None
        return ClientCommand(packet_id, _le(p, 1, 2) * (1 if p[0] == 0x3B else -1))
    if p[0] == 0x2B and len(p) >= 2 and p[1] <= len(p) - 2:
        return ClientCommand(packet_id, text=p[2:2 + p[1]])
    return None


_ARCOS_SIP_EXAMPLE = bytes.fromhex(  # ARCOS.md 8: moving, 2 sonar readings, ARCOS tail
    "A6 04 AD 7D 00 04 C8 00 C8 00 82 00 00 00 00 1F 00 00 02 03 DD 15 0C 4D 3A"
    " 00 00 00 FF FF 82 00 00 00 00 00 00 00 00 81 00")


def test_reference_sip_reads_the_arcos_worked_example() -> None:
    sip = _ref_sip(0x33, _ARCOS_SIP_EXAMPLE)
    assert sip is not None and sip.tail is SipTail.ARCOS
    assert (sip.xpos, sip.ypos, sip.thpos, sip.lvel, sip.rvel) == (1190, 0x7DAD, 1024, 200, 200)
    assert (sip.battery, sip.flags, sip.battery_x10, sip.temperature) == (130, 0x1F, 130, -127)
    assert sip.sonar == (SonarReading(3, 5597), SonarReading(12, 14925))
    assert (sip.digin, sip.digout, sip.uc_time_ms) == (0xFF, 0xFF, None)


_IDS = st.one_of(st.sampled_from([0, 1, 2, 0x20, 0x32, 0x33, 0xFE, 0xFF]), u8)


@PROFILE
@given(_IDS, st.binary(max_size=200))
@example(packet_id=0x33, payload=_ARCOS_SIP_EXAMPLE)
@example(packet_id=0x32, payload=_ARCOS_SIP_EXAMPLE[:18] + b"\x00" + _ARCOS_SIP_EXAMPLE[25:])
@example(packet_id=0x33, payload=_ARCOS_SIP_EXAMPLE[:25] + b"\x00\x00\x00\xff")  # 4 after
@example(packet_id=0x0B, payload=bytes.fromhex("1B C8 00"))  # VEL -200
@example(packet_id=0x0B, payload=bytes.fromhex("3B 00 80"))  # +32768: not a short
@example(packet_id=0x0B, payload=bytes.fromhex("1B 00 80"))  # -32768
@example(packet_id=0x00, payload=bytes.fromhex("1B 00 81"))  # -33024: beyond 16 bits
@example(packet_id=0x03, payload=bytes.fromhex("2B 02 01 02 00"))  # POLLING, comStr
@example(packet_id=0x02, payload=b"AMRISim\x00Pioneer\x00p2dx\x00")
@example(packet_id=0x02, payload=b"caf\xe9\x00")
@example(packet_id=0x20, payload=b"Pioneer\x00p2dx\x00SIM\x00\x00\x0f\x27")
def test_packet_decoders_match_the_protocol(packet_id: int, payload: bytes) -> None:
    frame = Frame(packet_id, payload)
    handshake = decode_server_packet(frame, handshake=True)
    connected = decode_server_packet(frame, handshake=False)

    def malformed(packet: object) -> bool:
        return (isinstance(packet, MalformedPacket) and packet.packet_id == packet_id
                and packet.payload == payload and bool(packet.reason))

    if packet_id in (0x32, 0x33):
        want = _ref_sip(packet_id, payload)
        assert handshake == connected
        assert connected == want if want is not None else malformed(connected)
    elif packet_id == 0x20:
        ref = _ref_config(payload)
        assert handshake == connected
        if ref is None:
            assert malformed(connected)
        else:
            assert isinstance(connected, ConfigPacket)
            values, present = ref
            assert [getattr(connected, f.name) for f in dataclasses.fields(ConfigPacket)][:-1] \
                == values
            assert connected.fields_present == present
    elif packet_id in (0xFE, 0xFF):
        assert handshake == connected == ResetNotice(packet_id)
    else:
        assert connected == UnknownPacket(packet_id, payload)
        if packet_id in (0, 1):
            assert handshake == SyncEcho(packet_id)
        elif packet_id == 2:
            texts = (payload.split(b"\x00", 3)[:3] + [b"", b""])[:3]
            if all(t.isascii() for t in texts):
                assert handshake == Sync2Reply(*(t.decode("ascii") for t in texts))
            else:
                assert malformed(handshake)
        else:
            assert handshake == connected

    command = decode_command(frame)
    want_cmd = _ref_command(packet_id, payload)
    if want_cmd is not None:
        assert command == want_cmd
    else:
        assert isinstance(command, MalformedCommand)
        assert (command.command, command.payload) == (packet_id, payload) and command.reason


def test_config_strategy_covers_every_field() -> None:
    assert [f.name for f in dataclasses.fields(ConfigPacket)][:-1] == [n for n, _ in CONFIG_FIELDS]
