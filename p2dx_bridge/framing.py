"""ARCOS framing, sans-I/O: checksum, frame encoder, and a resynchronising stream decoder.

Wire layout (ARCOS.md 1.1): ``FA FB count id payload chk_hi chk_lo`` where ``count`` is the
number of bytes after itself (id + payload + 2 checksum bytes) and must be 3..200.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

from p2dx_records import quick_init
from p2dx_records.accel import load

from .errors import ProtocolError

__all__ = [
    "FRAMING",
    "PYTHON_FRAMING",
    "HEADER",
    "MAX_COUNT",
    "MIN_COUNT",
    "BadFrame",
    "Frame",
    "FrameDecoder",
    "checksum",
    "encode_frame",
]

HEADER = b"\xfa\xfb"
MIN_COUNT = 3
MAX_COUNT = 200

_HEADER_FIRST = HEADER[0]
# Largest count a single byte can carry; decoders never need more buffered than this + 3.
_COUNT_LIMIT = 255
# One pre-built big-endian "n words" parser per body length (a packet layout constant).
_WORDS = tuple(struct.Struct(f">{n // 2}H") for n in range(_COUNT_LIMIT + 1))


def _checksum_python(body: bytes | bytearray | memoryview) -> int:
    """The checksum of ``body`` in Python: the reference of the C ``checksum``."""
    n = len(body)
    if n <= _COUNT_LIMIT:
        words: tuple[int, ...] = _WORDS[n].unpack_from(body)
    else:
        words = struct.unpack_from(f">{n // 2}H", body)
    total = sum(words) & 0xFFFF
    if n & 1:
        total ^= body[n - 1]
    return total


def _frame_python(packet_id: int, payload: bytes) -> bytes:
    """The wire bytes of a validated packet in Python: the reference of the C ``frame``."""
    body = bytes((packet_id,)) + payload
    chk = _checksum_python(body)
    return HEADER + bytes((len(payload) + 3,)) + body + bytes((chk >> 8, chk & 0xFF))


# What _scan reports, the next event of a decoder's buffer from a position on.
SCAN_NONE = 0  # no header: (code, where the unscanned tail starts, the same)
SCAN_PARTIAL = 1  # a header whose packet is not all here yet: (code, header, its end or header)
SCAN_BAD_COUNT = 2  # a count outside 3..max_count: (code, header, header + 3)
SCAN_FRAME = 3  # a whole packet with a good checksum: (code, header, end)
SCAN_BAD_CHECKSUM = 4  # a whole packet with a wrong one: (code, header, end)


def _scan_python(buf: bytearray, pos: int, max_count: int) -> tuple[int, int, int]:
    """The next decoder event in ``buf`` from ``pos`` on (the SCAN_* codes above), in Python:
    the reference of the C ``scan``. A lone ``FA`` at the very end is left unscanned: it may
    be the first half of a header."""
    idx = buf.find(HEADER, pos)
    n = len(buf)
    if idx < 0:
        keep_from = n - 1 if n > pos and buf[n - 1] == _HEADER_FIRST else n
        return SCAN_NONE, keep_from, keep_from
    if n < idx + 3:
        return SCAN_PARTIAL, idx, idx
    count = buf[idx + 2]
    if count < MIN_COUNT or count > max_count:
        return SCAN_BAD_COUNT, idx, idx + 3
    end = idx + 3 + count
    if n < end:
        return SCAN_PARTIAL, idx, end
    chk_at = end - 2
    body = memoryview(buf)[idx + 3 : chk_at]
    ok = _checksum_python(body) == (buf[chk_at] << 8 | buf[chk_at + 1])
    body.release()
    return (SCAN_FRAME if ok else SCAN_BAD_CHECKSUM), idx, end


#: the codec's byte work in C (p2dx_bridge/_framing.c), built by the install if it can; None
#: without it or with P2DX_PURE_PYTHON=1 (or P2DX_PYTHON_FRAMING=1): the Python references run,
#: and the SIP and command codecs follow it too
FRAMING = load("p2dx_bridge._framing", alias="P2DX_PYTHON_FRAMING")
#: the codec's Python references run
PYTHON_FRAMING = FRAMING.module is None
_c_checksum: Callable[[bytes | bytearray | memoryview], int] | None = None
_c_frame: Callable[[int, bytes], bytes] | None = None
_c_scan: Callable[[bytearray, int, int], tuple[int, int, int]] | None = None
if FRAMING.module is not None:
    _c_checksum = FRAMING.module.checksum
    _c_frame = FRAMING.module.frame
    _c_scan = FRAMING.module.scan
_USE_C = _c_scan is not None
_frame: Callable[[int, bytes], bytes] = _c_frame if _USE_C and _c_frame else _frame_python
_scan: Callable[[bytearray, int, int], tuple[int, int, int]] = (
    _c_scan if _USE_C and _c_scan else _scan_python)
_checksum: Callable[[bytes | bytearray | memoryview], int] = (
    _c_checksum if _USE_C and _c_checksum else _checksum_python)


def checksum(body: bytes | bytearray | memoryview) -> int:
    """Return the 16-bit ARCOS checksum of ``body`` (id byte through last payload byte).

    Pairs of bytes form big-endian words summed modulo 65536; an odd trailing byte is
    XORed into the low byte (ARCOS.md 1.2). Bodies longer than 255 bytes are accepted too.
    """
    return _checksum(body)


def encode_frame(packet_id: int, payload: bytes = b"") -> bytes:
    """Build the whole wire packet for ``packet_id`` and ``payload``.

    Raises:
        ProtocolError: ``packet_id`` is not 0..255 or the byte count would exceed 200.
    """
    if not 0 <= packet_id <= 0xFF:
        raise ProtocolError(f"packet id {packet_id} is not a byte (0..255)")
    count = len(payload) + 3
    if count > MAX_COUNT:
        raise ProtocolError(
            f"packet 0x{packet_id:02X}: byte count {count} exceeds the limit {MAX_COUNT}"
        )
    return _frame(packet_id, payload)


@quick_init
@dataclass(frozen=True, slots=True)
class Frame:
    """One packet that passed the count and checksum checks."""

    packet_id: int
    payload: bytes

    @property
    def wire(self) -> bytes:
        """The packet as sent on the wire (header, count, id, payload, checksum)."""
        return encode_frame(self.packet_id, self.payload)


_c_frames: Callable[[bytearray, int, int], tuple[list[Frame], int]] | None = None
if FRAMING.module is not None:  # whole valid packets in a row, as Frame records built in C
    _c_frames = FRAMING.module.frames
    FRAMING.module.bind_frame(Frame)


@dataclass(frozen=True, slots=True)
class BadFrame:
    """A rejected packet: ``reason`` is ``"checksum"`` or ``"count"``.

    ``raw`` holds the rejected bytes: the whole packet for a checksum failure, the three
    bytes ``FA FB count`` for a count failure.
    """

    reason: str
    raw: bytes


class FrameDecoder:
    """Turn an arbitrary chunked byte stream into ``Frame`` / ``BadFrame`` events.

    Theory of operation: the buffer is scanned with ``find(HEADER)``. A header whose count
    byte is < 3 or > ``max_count`` yields ``BadFrame("count")``; a complete packet with a
    wrong checksum yields ``BadFrame("checksum")``. After *any* bad frame hunting resumes at
    the byte right after that frame's ``FA``, so a valid packet hidden inside or right after
    a corrupt one is always recovered. ``feed`` never raises.

    Counters:
        frames: valid frames returned.
        bad_checksum, bad_count: bad frames returned, by reason.
        skipped_bytes: input bytes thrown away while hunting for a header that are not
            part of any returned Frame or BadFrame ``raw`` (pure garbage such as ``WMS2\\r``).
            Bytes inside a bad frame that are re-scanned and passed over are not counted.
        resyncs: how many times a header was found after at least one byte had been
            counted in ``skipped_bytes`` since the previous header (one per garbage run).
        dropped_bytes: bytes thrown away by ``discard_partial``.

    Each input byte is counted at most once among: the wire bytes of returned Frames, the
    ``FA`` that starts each BadFrame, ``skipped_bytes``, ``dropped_bytes`` and ``pending``.
    With no bad frames the tally is exact; bytes of a bad frame after its ``FA`` are
    re-scanned and either land in a later event or are passed over uncounted.
    """

    def __init__(self, max_count: int = MAX_COUNT) -> None:
        """Create a decoder accepting byte counts ``MIN_COUNT..max_count`` (3..255)."""
        if not MIN_COUNT <= max_count <= _COUNT_LIMIT:
            raise ValueError(f"max_count {max_count} must be within {MIN_COUNT}..{_COUNT_LIMIT}")
        self.max_count = max_count
        self._buf = bytearray()
        # Buffer offset up to which bytes belong to a reported bad frame (not garbage).
        self._covered = 0
        self._garbage_run = False
        self.frames = 0
        self.bad_checksum = 0
        self.bad_count = 0
        self.skipped_bytes = 0
        self.resyncs = 0
        self.dropped_bytes = 0

    @property
    def pending(self) -> int:
        """Number of bytes buffered (a partial packet, or a trailing ``FA``)."""
        return len(self._buf)

    def discard_partial(self) -> int:
        """Abandon the half-received packet at the head of the buffer (call it after a
        100 ms intra-packet gap, ARCOS.md 1.6).

        Drops the stale header and the bytes after it up to the next ``FA FB`` (or all
        buffered bytes if there is none); the rest stays buffered and is decoded by the
        next ``feed`` (``feed(b"")`` works), so a valid packet hidden behind a bogus
        header with a large count is not lost. Returns the number of bytes dropped; they
        are added to ``dropped_bytes``.
        """
        buf = self._buf
        if not buf:
            return 0
        nxt = buf.find(HEADER, 1)
        cut = nxt if nxt > 0 else len(buf)
        del buf[:cut]
        self._covered = max(0, self._covered - cut)
        self.dropped_bytes += cut
        return cut

    def _skip(self, start: int, end: int) -> None:
        """Account for bytes start..end discarded while hunting."""
        garbage = end - max(start, self._covered)
        if garbage > 0:
            self.skipped_bytes += garbage
            self._garbage_run = True

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame | BadFrame]:
        """Append ``data`` and return every event that is now complete, in stream order."""
        buf = self._buf
        buf += data
        events: list[Frame | BadFrame] = []
        pos = 0
        max_count = self.max_count
        scan = _scan
        run = _c_frames
        while True:
            if run is not None and not self._garbage_run:
                # the packets that follow one another from pos in one call: the same frames
                # and counters as the loop below gives them one by one
                got, pos = run(buf, pos, max_count)
                if got:
                    self.frames += len(got)
                    events += got
                if pos == len(buf):
                    break  # all taken: the scan would find no header
            code, idx, end = scan(buf, pos, max_count)
            if idx > pos:
                self._skip(pos, idx)
            if code == SCAN_NONE:
                pos = idx
                break
            if self._garbage_run:
                self.resyncs += 1
                self._garbage_run = False
            pos = idx
            if code == SCAN_FRAME:
                self.frames += 1
                events.append(Frame(buf[idx + 3], bytes(buf[idx + 4 : end - 2])))
                pos = end
            elif code == SCAN_PARTIAL:
                break
            elif code == SCAN_BAD_COUNT:
                self.bad_count += 1
                events.append(BadFrame("count", bytes(buf[idx:end])))
                self._covered = max(self._covered, end)
                pos = idx + 1
            else:
                self.bad_checksum += 1
                events.append(BadFrame("checksum", bytes(buf[idx:end])))
                self._covered = max(self._covered, end)
                pos = idx + 1
        if pos:
            del buf[:pos]
            self._covered = max(0, self._covered - pos)
        return events
