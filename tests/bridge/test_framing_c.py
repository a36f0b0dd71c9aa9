"""The C framing core (p2dx_bridge/_framing.c) against its Python references in framing.py:
the same checksum, the same wire bytes, the same scan at every position of damaged buffers,
and decoders that give the same events and counters on damaged streams fed in random chunks.
The ARCOS.md byte cases of test_framing.py run on whichever is in use (the C one here).
Under P2DX_PURE_PYTHON=1 the comparisons still run: the fixture puts the built C back in."""

from __future__ import annotations

import random

import pytest

from p2dx_bridge import commands, framing
from p2dx_bridge.framing import (
    SCAN_BAD_CHECKSUM,
    SCAN_BAD_COUNT,
    SCAN_FRAME,
    SCAN_NONE,
    SCAN_PARTIAL,
    FrameDecoder,
    encode_frame,
)
from p2dx_records.accel import built, pure_python

VEL200 = bytes.fromhex("FA FB 06 0B 3B C8 00 D3 3B")  # ARCOS.md 10: VEL 200
_C = built("p2dx_bridge._framing")


@pytest.fixture(autouse=True)
def _c_framing(monkeypatch: pytest.MonkeyPatch) -> None:
    """The built C twins in place, even where P2DX_PURE_PYTHON=1 turned them off."""
    if framing.FRAMING.in_use or _C is None:
        return
    _C.bind_frame(framing.Frame)
    _C.bind_command(commands.ClientCommand)
    for name, value in (("_c_scan", _C.scan), ("_c_frame", _C.frame),
                        ("_c_checksum", _C.checksum), ("_c_frames", _C.frames),
                        ("_scan", _C.scan), ("_frame", _C.frame), ("_checksum", _C.checksum)):
        monkeypatch.setattr(framing, name, value)
    monkeypatch.setattr(commands, "_c_command_decode", _C.command_decode)


def test_the_c_framing_is_built_and_in_use() -> None:
    """The install compiles p2dx_bridge/_framing.c (the Python references would give the same
    bytes, slower): a missing extension fails here rather than going unnoticed. Under
    P2DX_PURE_PYTHON=1 it is built and not in use."""
    assert _C is not None
    if pure_python():
        assert not framing.FRAMING.in_use and "P2DX_PURE_PYTHON" in framing.FRAMING.reason
        return
    assert framing.FRAMING.in_use
    assert framing._c_scan is not None and framing._c_frame is not None
    assert framing._scan is framing._c_scan
    assert framing._frame is framing._c_frame
    assert framing._checksum is framing._c_checksum
    assert encode_frame(0x0B, bytes.fromhex("3B C8 00")) == VEL200


def test_the_c_frame_runs_are_the_scan_loops_frames() -> None:
    """frames() takes the whole valid packets that follow one another from a position and
    stops at the first byte that is not one: a partial packet, a bad count or checksum,
    garbage, or a count above the decoder's limit."""
    assert framing._c_frames is not None
    vel = VEL200
    good = [encode_frame(k, bytes(range(k % 7))) for k in range(12)]
    buf = bytearray(b"".join(good))
    got, end = framing._c_frames(buf, 0, 200)
    assert got == [framing.Frame(k, bytes(range(k % 7))) for k in range(12)] and end == len(buf)
    assert all(type(f) is framing.Frame for f in got)
    # garbage, a partial packet, a bad count, a bad checksum, half a header
    for tail in (b"\x00", vel[:5], b"\xfa\xfb\x02\x00\x00", vel[:-1] + b"\x00", b"\xfa"):
        run, end = framing._c_frames(bytearray(vel + tail + vel), 0, 200)
        assert run == [framing.Frame(0x0B, vel[4:-2])] and end == len(vel)
    big = encode_frame(0x20, bytes(150))
    assert framing._c_frames(bytearray(big), 0, 100) == ([], 0)  # over this decoder's limit
    assert framing._c_frames(bytearray(b"x" + vel), 0, 200) == ([], 0)
    assert framing._c_frames(bytearray(b"x" + vel), 1, 200)[1] == 1 + len(vel)


def test_the_c_checksum_and_frame_equal_the_python_ones() -> None:
    assert framing._c_checksum is not None and framing._c_frame is not None
    rng = random.Random(5)
    for n in range(0, 400):
        body = bytes(rng.getrandbits(8) for _ in range(n))
        want = framing._checksum_python(body)
        assert framing._c_checksum(body) == want
        assert framing._c_checksum(bytearray(body)) == want
        assert framing._c_checksum(memoryview(body)) == want
    for _ in range(3000):
        packet_id = rng.randrange(256)
        payload = bytes(rng.getrandbits(8) for _ in range(rng.randrange(198)))
        assert framing._c_frame(packet_id, payload) == framing._frame_python(packet_id, payload)
    # what validation in encode_frame keeps away from it, it refuses rather than wraps
    with pytest.raises(ValueError):
        framing._c_frame(256, b"")
    with pytest.raises(ValueError):
        framing._c_frame(1, bytes(253))


def _damaged_stream(rng: random.Random, packets: int) -> bytes:
    """Good frames with garbage between them, flipped bytes, bogus counts, cut packets and
    stray header bytes."""
    out = bytearray()
    for _ in range(packets):
        kind = rng.random()
        if kind < 0.15:
            out += bytes(rng.getrandbits(8) for _ in range(rng.randrange(12)))
        elif kind < 0.22:
            out += b"\xfa\xfb" + bytes((rng.choice((0, 1, 2, 201, 255)),))
        elif kind < 0.27:
            out += rng.choice((b"\xfa", b"\xfb", b"\xfa\xfa\xfb"))
        wire = bytearray(framing._frame_python(rng.randrange(256),
                                               bytes(rng.getrandbits(8)
                                                     for _ in range(rng.randrange(60)))))
        damage = rng.random()
        if damage < 0.1:
            wire[rng.randrange(3, len(wire))] ^= 1 << rng.randrange(8)
        elif damage < 0.15:
            del wire[rng.randrange(3, len(wire)):]
        out += wire
    return bytes(out)


def test_the_c_scan_equals_the_python_scan_at_every_position() -> None:
    assert framing._c_scan is not None
    rng = random.Random(9)
    seen = set()
    for _ in range(60):
        buf = bytearray(_damaged_stream(rng, 12))
        for max_count in (200, 255, 3):
            for pos in range(len(buf) + 1):
                want = framing._scan_python(buf, pos, max_count)
                assert framing._c_scan(buf, pos, max_count) == want, (bytes(buf), pos, max_count)
                seen.add(want[0])
    assert framing._c_scan(bytearray(), 0, 200) == framing._scan_python(bytearray(), 0, 200)
    assert framing._c_scan(bytearray(b"\xfa"), 0, 200) == (SCAN_NONE, 0, 0)
    assert seen == {SCAN_NONE, SCAN_PARTIAL, SCAN_BAD_COUNT, SCAN_FRAME, SCAN_BAD_CHECKSUM}


def _decode(stream: bytes, cuts: list[int]) -> tuple[list[object], tuple[int, ...]]:
    dec = FrameDecoder()
    events: list[object] = []
    last = 0
    for cut in [*cuts, len(stream)]:
        events += dec.feed(stream[last:cut])
        last = cut
    dec.discard_partial()
    events += dec.feed(b"")
    counters = (dec.frames, dec.bad_checksum, dec.bad_count, dec.skipped_bytes, dec.resyncs,
                dec.dropped_bytes, dec.pending)
    return events, counters


def test_decoders_on_the_c_and_python_scans_agree_on_damaged_streams(
        monkeypatch: pytest.MonkeyPatch) -> None:
    rng = random.Random(13)
    cases = []
    for _ in range(200):
        stream = _damaged_stream(rng, 40)
        cuts = sorted(rng.sample(range(len(stream)), min(len(stream), rng.randrange(1, 30))))
        cases.append((stream, cuts))
    with_c = [_decode(stream, cuts) for stream, cuts in cases]
    monkeypatch.setattr(framing, "_scan", framing._scan_python)
    monkeypatch.setattr(framing, "_c_frames", None)  # every frame through the scan loop
    with_python = [_decode(stream, cuts) for stream, cuts in cases]
    assert with_c == with_python
    assert all(type(e) is type(w) for c, p in zip(with_c, with_python, strict=True)
               for e, w in zip(c[0], p[0], strict=True))
    frames, bad_checksum, bad_count = (sum(c[1][k] for c in with_c) for k in range(3))
    assert frames > 5000 and bad_checksum > 100 and bad_count > 100


def test_the_c_command_decoder_gives_the_python_records_or_leaves_the_case_to_python() -> None:
    """Random client payloads (bare, ARGINT, ARGNINT, ARGSTR with any length byte, unknown
    types, truncations, magnitudes past int16): C builds the same ClientCommand the Python
    reading does, or returns None exactly where that reading is a MalformedCommand."""
    assert commands._c_command_decode is not None
    rng = random.Random(17)
    built = refused = 0
    for _ in range(20000):
        kind = rng.choice((b"", b"\x3b", b"\x1b", b"\x2b", bytes((rng.getrandbits(8),))))
        payload = kind + bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 8)))
        if kind == b"\x2b" and len(payload) > 1 and rng.random() < 0.5:
            length = max(0, len(payload) - 2 - rng.randrange(0, 2))  # fits, or a byte short
            payload = payload[:1] + bytes((length,)) + payload[2:]
        command = rng.randrange(256)
        got = commands._c_command_decode(command, payload)
        frame = framing.Frame(command, payload)
        in_c = commands._c_command_decode
        commands._c_command_decode = None  # the Python reading of the same frame
        try:
            want = commands.decode_command(frame)
        finally:
            commands._c_command_decode = in_c
        if isinstance(want, commands.MalformedCommand):
            assert got is None
            refused += 1
        else:
            assert got == want and type(got) is commands.ClientCommand
            built += 1
    assert built > 5000 and refused > 2000
