"""Framing: checksum, frame encoder and the resynchronising FrameDecoder (ARCOS.md 1, 10)."""

from __future__ import annotations

import random

import pytest

from p2dx_bridge import (
    BadFrame,
    Frame,
    FrameDecoder,
    ProtocolError,
    checksum,
    encode_frame,
)

VEL200 = bytes.fromhex("FA FB 06 0B 3B C8 00 D3 3B")
VEL100_BAD = bytes.fromhex("FA FB 06 0B 3B C8 00 D3 3C")
POLL_NO_NUL = bytes.fromhex("FA FB 07 03 2B 02 01 04 05 28")
POLL_ADDED = bytes.fromhex("FA FB 07 03 2B 02 01 04 05 30")
SIP_STOPPED = bytes.fromhex(
    "FA FB 26 32 A6 04 AD 7D 00 04 C8 00 C8 00 82 00 00 00 00 1F 00 00 00 00 00 00 FF FF"
    " 82 00 00 00 00 00 00 00 00 81 00 5A E6"
)


def feed_ways(data: bytes) -> list[list[Frame | BadFrame]]:
    """Events from feeding ``data`` whole, byte by byte and split at every offset."""
    results = []
    d = FrameDecoder()
    results.append(d.feed(data))
    d = FrameDecoder()
    results.append([e for i in range(len(data)) for e in d.feed(data[i : i + 1])])
    for cut in range(len(data) + 1):
        d = FrameDecoder()
        results.append(d.feed(data[:cut]) + d.feed(data[cut:]))
    return results


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ("0B 3B C8 00", 0xD33B),
        ("20 41 42", 0x2003),
        ("00", 0x0000),
        ("32", 0x0032),
        ("03 2B 02 01 04", 0x0528),
        ("15 1B 0F 00", 0x241B),
        ("", 0x0000),
        ("FF FF FF FF", 0xFFFE),
    ],
)
def test_checksum_cases(body: str, expected: int) -> None:
    assert checksum(bytes.fromhex(body)) == expected


def test_encode_frame_matches_reference_bytes() -> None:
    assert encode_frame(0x0B, bytes.fromhex("3B C8 00")) == VEL200
    assert encode_frame(0) == bytes.fromhex("FA FB 03 00 00 00")
    assert Frame(0x0B, bytes.fromhex("3B C8 00")).wire == VEL200


def test_encode_frame_limits() -> None:
    assert len(encode_frame(1, bytes(197))) == 203  # count exactly 200
    with pytest.raises(ProtocolError, match="201"):
        encode_frame(1, bytes(198))
    with pytest.raises(ProtocolError, match="256"):
        encode_frame(256)
    with pytest.raises(ProtocolError, match="-1"):
        encode_frame(-1)


def test_decoder_every_way_vel200() -> None:
    for events in feed_ways(VEL200):
        assert events == [Frame(0x0B, bytes.fromhex("3B C8 00"))]


def test_odd_body_xor_accepted_and_added_rejected() -> None:
    for events in feed_ways(POLL_NO_NUL):
        assert events == [Frame(3, bytes.fromhex("2B 02 01 04"))]
    d = FrameDecoder()
    assert d.feed(POLL_ADDED) == [BadFrame("checksum", POLL_ADDED)]
    assert (d.frames, d.bad_checksum, d.bad_count) == (0, 1, 0)


def test_garbage_then_corrupt_then_valid() -> None:
    # ARCOS 10.11: WMS2\r + random bytes, a VEL with a wrong checksum, then a valid packet.
    rng = random.Random(7)
    junk = bytes(rng.choice([b for b in range(256) if b != 0xFA]) for _ in range(40))
    data = b"WMS2\r" + junk + VEL100_BAD + SIP_STOPPED
    for events in feed_ways(data):
        assert events == [BadFrame("checksum", VEL100_BAD), Frame(0x32, SIP_STOPPED[4:-2])]
    d = FrameDecoder()
    d.feed(data)
    assert d.skipped_bytes == 45
    assert d.resyncs == 1
    assert (d.frames, d.bad_checksum, d.pending) == (1, 1, 0)


@pytest.mark.parametrize("count", [0, 1, 2, 201, 255])
def test_length_limits_resync(count: int) -> None:
    bad = bytes((0xFA, 0xFB, count)) + bytes(5)
    for events in feed_ways(bad + VEL200):
        assert events == [BadFrame("count", bytes((0xFA, 0xFB, count))), Frame(0x0B, VEL200[4:-2])]
    d = FrameDecoder()
    d.feed(bad + VEL200)
    assert (d.bad_count, d.frames, d.skipped_bytes, d.resyncs) == (1, 1, 5, 1)


def test_max_count_parameter() -> None:
    d = FrameDecoder(max_count=255)
    wire = bytes.fromhex("FA FB") + bytes((201,)) + bytes(199) + b"\x00\x00"
    assert d.feed(wire) == [Frame(0, bytes(198))]
    with pytest.raises(ValueError, match="max_count"):
        FrameDecoder(max_count=2)


def test_valid_frame_hidden_inside_corrupt_frame_is_recovered() -> None:
    # A header whose count claims 40 bytes swallows a complete VEL 200 packet.
    claim = bytes.fromhex("FA FB 28 0B") + VEL200 + bytes(40 - 1 - len(VEL200))
    assert len(claim) == 43
    d = FrameDecoder()
    events = d.feed(claim)
    assert events == [BadFrame("checksum", claim), Frame(0x0B, VEL200[4:-2])]
    assert d.skipped_bytes == 0  # re-scanned bytes of the bad frame are not garbage
    assert d.resyncs == 0
    assert d.pending == 0


def test_trailing_fa_is_kept_and_pending_counts() -> None:
    d = FrameDecoder()
    assert d.feed(b"xyz\xfa") == []
    assert d.pending == 1
    assert d.skipped_bytes == 3
    assert d.feed(VEL200[1:]) == [Frame(0x0B, VEL200[4:-2])]
    assert d.resyncs == 1


def test_discard_partial() -> None:
    d = FrameDecoder()
    assert d.feed(VEL200[:5]) == []
    assert d.pending == 5
    assert d.discard_partial() == 5
    assert (d.pending, d.dropped_bytes) == (0, 5)
    # The tail of the abandoned packet is garbage now, the next packet decodes.
    assert d.feed(VEL200[5:] + VEL200) == [Frame(0x0B, VEL200[4:-2])]
    assert d.skipped_bytes == 4


def test_discard_partial_keeps_frame_behind_bogus_header() -> None:
    d = FrameDecoder()
    assert d.feed(b"\xfa\xfb\xc8" + VEL200) == []  # count 200 claims the VEL packet
    assert d.pending == 12
    assert d.discard_partial() == 3
    assert d.feed(b"") == [Frame(0x0B, VEL200[4:-2])]
    assert (d.pending, d.dropped_bytes, d.skipped_bytes) == (0, 3, 0)
    assert d.discard_partial() == 0


def test_header_split_across_feeds_with_garbage_runs() -> None:
    d = FrameDecoder()
    d.feed(b"\x00\x01")
    d.feed(b"\x02")
    assert d.feed(VEL200 + b"\x07" + VEL200) == [Frame(0x0B, VEL200[4:-2])] * 2
    assert (d.skipped_bytes, d.resyncs) == (4, 2)
