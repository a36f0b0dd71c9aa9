"""The standard Server Information Packet (SIP, ids 0x32/0x33): dataclass, encoder, decoder
(ARCOS.md 4.1). All fields are raw protocol units; conversions live in ``params``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum

from p2dx_records import quick_init

from .errors import ProtocolError
from .framing import FRAMING, MAX_COUNT, Frame, encode_frame

# the layout written in C (p2dx_bridge/_framing.c), when the framing's C twin is in use
_c_sip_frame: Callable[..., bytes] | None = (
    FRAMING.module.sip_frame if FRAMING.module is not None else None)

__all__ = [
    "FLAG_MOTORS",
    "FLAG_SONAR_MASK",
    "SIP_MOVING",
    "SIP_STOPPED",
    "STALL_LEFT",
    "STALL_RIGHT",
    "Sip",
    "SipTail",
    "SonarReading",
    "decode_sip",
    "decode_sip_payload",
    "encode_sip",
    "sip_frame",
    "sip_payload",
]

SIP_STOPPED = 0x32
SIP_MOVING = 0x33
SIP_TYPE_MIN = 0x30
SIP_TYPE_MAX = 0x3F
MAX_SONAR_READINGS = 127

FLAG_MOTORS = 0x0001
FLAG_SONAR_MASK = 0x001E
FLAG_ESTOP = 0x0020
STALL_LEFT = 0x0001
STALL_RIGHT = 0x0100

# XPOS YPOS THPOS LVEL RVEL BATTERY STALL CONTROL FLAGS COMPASS COUNT
_FIXED = struct.Struct("<HHhhhBHhHBB")
# GRIP ANPORT ANALOG DIGIN DIGOUT
_P2OS_TAIL = struct.Struct("<BBBBB")
# ... BATTERYX10 CHARGESTATE ROTVEL FAULTFLAGS LATVEL TEMPERATURE SOC
_ARCOS_TAIL = struct.Struct("<BBBBBHBhHhbb")
# uC TIME, newer ARCOS firmware: the controller's millisecond clock (u32, wraps after 49.7 days)
_UC_TIME = struct.Struct("<I")
_READINGS = tuple(struct.Struct("<" + "BH" * n) for n in range(MAX_SONAR_READINGS + 1))
_P2OS_TAIL_FIELDS = 5
_ARCOS_TAIL_FIELDS = 12


class SipTail(Enum):
    """Which optional block closes the SIP."""

    P2OS = "p2os"  # ends at DIGOUT
    ARCOS = "arcos"  # through STATE OF CHARGE (AMRISim style, count 38 + 3N)


@quick_init
@dataclass(frozen=True, slots=True)
class SonarReading:
    """One sonar echo: 0-based disc ``number`` and range in raw sonar units."""

    number: int
    raw_range: int

    def __post_init__(self) -> None:
        if not 0 <= self.number <= 0xFF:
            raise ProtocolError(f"sonar number {self.number} is not a byte")
        if not 0 <= self.raw_range <= 0xFFFF:
            raise ProtocolError(f"sonar range {self.raw_range} is not a uint16")


_U8 = (0, 0xFF)
_S8 = (-0x80, 0x7F)
_U16 = (0, 0xFFFF)
_S16 = (-0x8000, 0x7FFF)

# field -> (lo, hi) allowed raw range; validation is driven by this table.
_RANGES: tuple[tuple[str, tuple[int, int]], ...] = (
    ("packet_type", (SIP_TYPE_MIN, SIP_TYPE_MAX)),
    ("xpos", _U16),
    ("ypos", _U16),
    ("thpos", _S16),
    ("lvel", _S16),
    ("rvel", _S16),
    ("battery", _U8),
    ("stall", _U16),
    ("control", _S16),
    ("flags", _U16),
    ("compass", _U8),
    ("grip_state", _U8),
    ("anport", _U8),
    ("analog", _U8),
    ("digin", _U8),
    ("digout", _U8),
    ("battery_x10", _U16),
    ("charge_state", _U8),
    ("rotvel", _S16),
    ("fault_flags", _U16),
    ("latvel", _S16),
    ("temperature", _S8),
    ("soc", _S8),
)
# Validation runs for each SIP built or decoded, so the table is compiled once into a single
# chained comparison (about a fifth of the work of a loop over the table); the table itself
# names the field when it fails.
_IN_RANGES: Callable[[Sip], bool] = eval(  # noqa: S307 - built from the constant table above
    "lambda sip: " + " and ".join(f"{lo} <= sip.{name} <= {hi}" for name, (lo, hi) in _RANGES))
# ARCOS-only fields and the value they must keep in a P2OS-tailed SIP.
_ARCOS_DEFAULTS: tuple[tuple[str, int], ...] = (
    ("battery_x10", 0),
    ("charge_state", 0),
    ("rotvel", 0),
    ("fault_flags", 0),
    ("latvel", 0),
    ("temperature", -127),
    ("soc", 0),
)


@quick_init
@dataclass(frozen=True, slots=True)
class Sip:
    """A SIP in raw units: positions in DistConv units (xpos/ypos as sent, 0..65535),
    thpos in 2*pi/4096 rad, wheel speeds in VelConv units, battery in 0.1 V, rotvel in
    0.1 deg/s, temperature in deg C. Validated on construction (ProtocolError).
    """

    packet_type: int
    xpos: int
    ypos: int
    thpos: int
    lvel: int
    rvel: int
    battery: int
    stall: int
    control: int
    flags: int
    compass: int
    sonar: tuple[SonarReading, ...]
    grip_state: int
    anport: int
    analog: int
    digin: int
    digout: int
    tail: SipTail = SipTail.ARCOS
    battery_x10: int = 0
    charge_state: int = 0
    rotvel: int = 0
    fault_flags: int = 0
    latvel: int = 0
    temperature: int = -127
    soc: int = 0
    uc_time_ms: int | None = None  # ARCOS uC TIME (ms), sent after STATE OF CHARGE; None = absent

    def __post_init__(self) -> None:
        if not _IN_RANGES(self):
            for name, (lo, hi) in _RANGES:
                value = getattr(self, name)
                if not lo <= value <= hi:
                    raise ProtocolError(f"SIP field {name} = {value} is outside {lo}..{hi}")
        if len(self.sonar) > MAX_SONAR_READINGS:
            raise ProtocolError(
                f"SIP carries {len(self.sonar)} sonar readings, more than {MAX_SONAR_READINGS}"
            )
        if self.uc_time_ms is not None:
            if self.tail is not SipTail.ARCOS:
                raise ProtocolError("SIP field uc_time_ms needs the ARCOS tail")
            if not 0 <= self.uc_time_ms <= 0xFFFFFFFF:
                raise ProtocolError(f"SIP field uc_time_ms = {self.uc_time_ms} is outside 0..4294967295")
        if self.tail is SipTail.P2OS:
            for name, default in _ARCOS_DEFAULTS:
                if getattr(self, name) != default:
                    raise ProtocolError(
                        f"SIP field {name} = {getattr(self, name)} cannot be sent with a P2OS"
                        f" tail (must stay {default})"
                    )

    @property
    def motors_enabled(self) -> bool:
        """FLAGS bit 0."""
        return bool(self.flags & FLAG_MOTORS)

    @property
    def sonar_enabled(self) -> bool:
        """Any of FLAGS bits 1-4 (sonar arrays)."""
        return bool(self.flags & FLAG_SONAR_MASK)


def sip_payload(fixed: tuple[int, ...], sonar: Sequence[tuple[int, int]], tail: tuple[int, ...],
                uc_time_ms: int | None = None) -> bytes:
    """The SIP body after the id, from raw field values: ``fixed`` = XPOS YPOS THPOS LVEL RVEL
    BATTERY STALL CONTROL FLAGS COMPASS, ``sonar`` = (disc number, raw range) pairs, ``tail``
    = the 5 P2OS values GRIP ANPORT ANALOG DIGIN DIGOUT or the 12 ARCOS values through SOC,
    ``uc_time_ms`` only after an ARCOS tail (ARCOS.md 4.1).

    The one layout of the SIP: :func:`sip_frame` frames it (in C when the extension is built,
    the same bytes), :func:`encode_sip` writes a :class:`Sip` through that, and the emulator
    writes the values it computes, in range by construction, without building the records.
    A value outside its field's width raises ProtocolError.
    """
    arcos = _check_layout(len(sonar), tail, uc_time_ms)
    try:
        parts = [_FIXED.pack(*fixed, len(sonar)),
                 _READINGS[len(sonar)].pack(*[v for reading in sonar for v in reading]),
                 (_ARCOS_TAIL if arcos else _P2OS_TAIL).pack(*tail)]
        if uc_time_ms is not None:
            parts.append(_UC_TIME.pack(uc_time_ms))
    except struct.error as exc:
        raise ProtocolError(f"SIP field out of range: {exc}") from None
    return b"".join(parts)


def _check_layout(count: int, tail: tuple[int, ...], uc_time_ms: int | None) -> bool:
    """Refuse a reading count, tail or uC TIME the layout cannot carry; True for ARCOS."""
    if count > MAX_SONAR_READINGS:
        raise ProtocolError(f"SIP carries {count} sonar readings, more than {MAX_SONAR_READINGS}")
    if len(tail) not in (_P2OS_TAIL_FIELDS, _ARCOS_TAIL_FIELDS):
        raise ProtocolError(f"SIP tail of {len(tail)} values (5 P2OS or 12 ARCOS)")
    arcos = len(tail) == _ARCOS_TAIL_FIELDS
    if uc_time_ms is not None and not arcos:
        raise ProtocolError("SIP field uc_time_ms needs the ARCOS tail")
    return arcos


def _sip_frame_python(packet_type: int, fixed: tuple[int, ...],
                      sonar: Sequence[tuple[int, int]], tail: tuple[int, ...],
                      uc_time_ms: int | None = None) -> bytes:
    return encode_frame(packet_type, sip_payload(fixed, sonar, tail, uc_time_ms))


def _check_frame(packet_type: int, sonar: Sequence[tuple[int, int]], tail: tuple[int, ...],
                 uc_time_ms: int | None) -> None:
    """Raise the ProtocolError that says why a SIP of this shape has no frame."""
    arcos = _check_layout(len(sonar), tail, uc_time_ms)
    if not 0 <= packet_type <= 0xFF:
        raise ProtocolError(f"packet id {packet_type} is not a byte (0..255)")
    count = 3 + _FIXED.size + 3 * len(sonar) + (
        _ARCOS_TAIL.size if arcos else _P2OS_TAIL.size) + (
        _UC_TIME.size if uc_time_ms is not None else 0)
    if count > MAX_COUNT:
        raise ProtocolError(
            f"packet 0x{packet_type:02X}: byte count {count} exceeds the limit {MAX_COUNT}")


def sip_frame(packet_type: int, fixed: tuple[int, ...], sonar: Sequence[tuple[int, int]],
              tail: tuple[int, ...], uc_time_ms: int | None = None) -> bytes:
    """The whole wire frame of a SIP of type ``packet_type`` from raw field values (the
    arguments of :func:`sip_payload`); raises ProtocolError as encode_frame and sip_payload
    do: for a packet id that is not a byte, a byte count over 200, a count, tail or uC TIME
    the layout cannot carry, a value outside its field."""
    if _c_sip_frame is None:
        return _sip_frame_python(packet_type, fixed, sonar, tail, uc_time_ms)
    try:
        return _c_sip_frame(packet_type, fixed, sonar, tail, uc_time_ms)
    except ValueError as exc:  # C checks the shape; the Python checks say what is wrong
        _check_frame(packet_type, sonar, tail, uc_time_ms)
        raise ProtocolError(f"not a SIP layout: {exc}") from None
    except (OverflowError, TypeError) as exc:
        raise ProtocolError(f"SIP field out of range: {exc}") from None


def encode_sip(sip: Sip) -> bytes:
    """Whole wire frame of ``sip`` (raises ProtocolError if it exceeds 200 bytes of count)."""
    fixed = (sip.xpos, sip.ypos, sip.thpos, sip.lvel, sip.rvel, sip.battery, sip.stall,
             sip.control, sip.flags, sip.compass)
    sonar = [(r.number, r.raw_range) for r in sip.sonar]
    if sip.tail is SipTail.ARCOS:
        tail: tuple[int, ...] = (
            sip.grip_state, sip.anport, sip.analog, sip.digin, sip.digout, sip.battery_x10,
            sip.charge_state, sip.rotvel, sip.fault_flags, sip.latvel, sip.temperature, sip.soc)
        return sip_frame(sip.packet_type, fixed, sonar, tail, sip.uc_time_ms)
    return sip_frame(sip.packet_type, fixed, sonar, (sip.grip_state, sip.anport, sip.analog,
                                                     sip.digin, sip.digout))


def decode_sip_payload(packet_type: int, payload: bytes) -> Sip:
    """Parse a SIP body (the bytes after the id).

    Tail detection: >= 16 bytes after the sonar list -> ARCOS tail, and 4 more bytes are
    uC TIME (anything after it, such as FLAGS3, is ignored); >= 5 -> P2OS tail; fewer ->
    ProtocolError. Also raises ProtocolError for a type outside 0x30..0x3F, a truncated fixed
    part or sonar list, or a sonar count above 127.

    In C when the extension is built (the same record); what C refuses is decoded again in
    Python, which names the reason.
    """
    if _c_sip_decode is not None:
        sip = _c_sip_decode(packet_type, payload)
        if sip is not None:
            return sip
    return _decode_sip_payload_python(packet_type, payload)


def _decode_sip_payload_python(packet_type: int, payload: bytes) -> Sip:
    if not SIP_TYPE_MIN <= packet_type <= SIP_TYPE_MAX:
        raise ProtocolError(f"packet type 0x{packet_type:02X} is not a SIP (0x30..0x3F)")
    size = len(payload)
    if size < _FIXED.size:
        raise ProtocolError(f"SIP fixed part truncated: {size} of {_FIXED.size} bytes")
    (xpos, ypos, thpos, lvel, rvel, battery, stall, control, flags, compass,
     count) = _FIXED.unpack_from(payload)
    if count > MAX_SONAR_READINGS:
        raise ProtocolError(f"SIP sonar count {count} exceeds {MAX_SONAR_READINGS}")
    at = _FIXED.size + 3 * count
    if size < at:
        raise ProtocolError(
            f"SIP sonar list truncated: {count} readings need {at} bytes, have {size}"
        )
    flat = _READINGS[count].unpack_from(payload, _FIXED.size)
    sonar = tuple(SonarReading(flat[i], flat[i + 1]) for i in range(0, 2 * count, 2))
    rest = size - at
    if rest >= _ARCOS_TAIL.size:
        (grip, anport, analog, digin, digout, bx10, charge, rotvel, fault, latvel, temp,
         soc) = _ARCOS_TAIL.unpack_from(payload, at)
        uc_at = at + _ARCOS_TAIL.size
        uc_time = _UC_TIME.unpack_from(payload, uc_at)[0] if size - uc_at >= _UC_TIME.size else None
        return Sip(
            packet_type, xpos, ypos, thpos, lvel, rvel, battery, stall, control, flags,
            compass, sonar, grip, anport, analog, digin, digout, SipTail.ARCOS, bx10, charge,
            rotvel, fault, latvel, temp, soc, uc_time,
        )
    if rest >= _P2OS_TAIL.size:
        grip, anport, analog, digin, digout = _P2OS_TAIL.unpack_from(payload, at)
        return Sip(
            packet_type, xpos, ypos, thpos, lvel, rvel, battery, stall, control, flags,
            compass, sonar, grip, anport, analog, digin, digout, SipTail.P2OS,
        )
    raise ProtocolError(f"SIP tail truncated: {rest} bytes after the sonar list, need 5 or 16")


_c_sip_decode: Callable[[int, bytes], Sip | None] | None = None
if FRAMING.module is not None:  # the decoder in C (p2dx_bridge/_framing.c) builds these records
    _c_sip_decode = FRAMING.module.sip_decode
    FRAMING.module.bind_sip(Sip, SonarReading, SipTail.ARCOS, SipTail.P2OS)


def decode_sip(frame: Frame) -> Sip:
    """Parse a SIP frame; see ``decode_sip_payload`` for the rules and ProtocolError cases."""
    return decode_sip_payload(frame.packet_id, frame.payload)
