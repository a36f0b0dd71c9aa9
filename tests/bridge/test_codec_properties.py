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
    Sip,
    SipTail,
    SonarReading,
    Sync2Reply,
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


@PROFILE
@given(u8, st.binary(max_size=200))
def test_packet_decoders_never_raise(packet_id: int, payload: bytes) -> None:
    frame = Frame(packet_id, payload)
    decode_server_packet(frame, handshake=True)
    decode_server_packet(frame, handshake=False)
    result = decode_command(frame)
    assert isinstance(result, ClientCommand | MalformedCommand)


def test_config_strategy_covers_every_field() -> None:
    assert [f.name for f in dataclasses.fields(ConfigPacket)][:-1] == [n for n, _ in CONFIG_FIELDS]
