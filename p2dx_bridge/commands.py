"""Client commands (host -> robot): command numbers, argument kinds, encoders and the
device-side decoder (ARCOS.md 1.5 and 3).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum, IntEnum
from types import MappingProxyType

from p2dx_records import quick_init

from .errors import ProtocolError
from .framing import FRAMING, Frame, encode_frame

__all__ = [
    "ARG_KIND",
    "ArgKind",
    "ArgType",
    "ClientCommand",
    "Command",
    "MalformedCommand",
    "Sync",
    "decode_command",
    "decode_sim_pose",
    "encode_command",
    "encode_sim_set_pose",
    "encode_str_command",
    "encode_two_bytes",
    "signed_byte",
    "split_two_bytes",
]

INT16_MIN = -32768
INT16_MAX = 32767
MAX_TEXT = 199


class Command(IntEnum):
    """Client command numbers (ARCOS.md 3). 0/1/2 are SYNC0/1/2 before the connection."""

    PULSE = 0
    OPEN = 1
    CLOSE = 2
    POLLING = 3
    ENABLE = 4
    SETA = 5
    SETV = 6
    SETO = 7
    MOVE = 8
    ROTATE = 9
    SETRV = 10
    VEL = 11
    HEAD = 12
    DHEAD = 13
    SAY = 15
    JOYINFO = 17
    CONFIG = 18
    ENCODER = 19
    SETRVDIR = 20
    RVEL = 21
    DCHEAD = 22
    SETRA = 23
    IMUREQUEST = 26
    SONAR = 28
    STOP = 29
    DIGOUT = 30
    TIMER = 31
    VEL2 = 32
    GRIPPER = 33
    KICK = 34
    ADSEL = 35
    GRIPPERVAL = 36
    GRIPREQUEST = 37
    GYROCALCW = 38
    GYROCALCCW = 39
    IOREQUEST = 40
    PTUPOS = 41
    TTY2 = 42
    GETAUX = 43
    BUMPSTALL = 44
    TCM2 = 45
    DOCK = 46
    JOYDRIVE = 47
    SONARCYCLE = 48
    MOVINGBLINK = 49
    HOSTBAUD = 50
    AUX1BAUD = 51
    AUX2BAUD = 52
    AUX3BAUD = 53
    E_STOP = 55
    E_STALL = 56
    QSTOP = 57
    GYRO = 58
    LCDWRITE = 59
    TTY4 = 60
    GETAUX3 = 61
    BATTERYINFO = 62
    TTY3 = 66
    GETAUX2 = 67
    CHARGE = 68
    ROTKP = 82
    ROTKV = 83
    ROTKI = 84
    TRANSKP = 85
    TRANSKV = 86
    TRANSKI = 87
    REVCOUNT = 88
    DRIFTFACTOR = 89
    SOUNDTOG = 92
    TICKSMM = 93
    LATVEL = 110
    LATACCEL = 113
    SIM_SET_POSE = 224
    SIM_RESET = 225
    SIM_CTRL = 236
    SIM_STAT = 237
    SIM_MESSAGE = 238
    SIM_EXIT = 239
    BATTEST = 250
    RESET = 253
    MAINTENANCE = 255


class Sync(IntEnum):
    """Handshake packet ids (client sends them bare; the robot echoes 0 and 1)."""

    SYNC0 = 0
    SYNC1 = 1
    SYNC2 = 2


class ArgType(IntEnum):
    """Argument-type byte that follows the command number."""

    INT = 0x3B
    NINT = 0x1B
    STR = 0x2B


class ArgKind(Enum):
    """What argument a command takes (ARCOS.md 3, 'Arg' column)."""

    NONE = "none"
    INT = "int"
    STR = "str"
    TWO_BYTES = "2b"
    POSE = "int4x3"  # SIM_SET_POSE: type byte then three int32 LE (x mm, y mm, th deg)


_K = ArgKind
ARG_KIND: Mapping[int, ArgKind] = MappingProxyType(
    {
        Command.PULSE: _K.NONE,
        Command.OPEN: _K.NONE,  # ARIA adds int 1; robots accept both
        Command.CLOSE: _K.NONE,  # ditto
        Command.POLLING: _K.STR,
        Command.ENABLE: _K.INT,
        Command.SETA: _K.INT,
        Command.SETV: _K.INT,
        Command.SETO: _K.NONE,
        Command.MOVE: _K.INT,
        Command.ROTATE: _K.INT,
        Command.SETRV: _K.INT,
        Command.VEL: _K.INT,
        Command.HEAD: _K.INT,
        Command.DHEAD: _K.INT,
        Command.SAY: _K.STR,
        Command.JOYINFO: _K.INT,
        Command.CONFIG: _K.INT,
        Command.ENCODER: _K.INT,
        Command.SETRVDIR: _K.INT,
        Command.RVEL: _K.INT,
        Command.DCHEAD: _K.INT,
        Command.SETRA: _K.INT,
        Command.IMUREQUEST: _K.INT,
        Command.SONAR: _K.INT,
        Command.STOP: _K.NONE,
        Command.DIGOUT: _K.TWO_BYTES,
        Command.TIMER: _K.INT,
        Command.VEL2: _K.TWO_BYTES,
        Command.GRIPPER: _K.INT,
        Command.KICK: _K.INT,
        Command.ADSEL: _K.INT,
        Command.GRIPPERVAL: _K.INT,
        Command.GRIPREQUEST: _K.INT,
        Command.GYROCALCW: _K.INT,
        Command.GYROCALCCW: _K.INT,
        Command.IOREQUEST: _K.INT,
        Command.PTUPOS: _K.TWO_BYTES,
        Command.TTY2: _K.STR,
        Command.GETAUX: _K.INT,
        Command.BUMPSTALL: _K.INT,
        Command.TCM2: _K.INT,
        Command.DOCK: _K.INT,
        Command.JOYDRIVE: _K.INT,
        Command.SONARCYCLE: _K.INT,
        Command.MOVINGBLINK: _K.INT,
        Command.HOSTBAUD: _K.INT,
        Command.AUX1BAUD: _K.INT,
        Command.AUX2BAUD: _K.INT,
        Command.AUX3BAUD: _K.INT,
        Command.E_STOP: _K.NONE,  # ARIA sends an int; robots accept both
        Command.E_STALL: _K.INT,
        Command.QSTOP: _K.NONE,
        Command.GYRO: _K.INT,
        Command.LCDWRITE: _K.STR,
        Command.TTY4: _K.STR,
        Command.GETAUX3: _K.INT,
        Command.BATTERYINFO: _K.INT,
        Command.TTY3: _K.STR,
        Command.GETAUX2: _K.INT,
        Command.CHARGE: _K.INT,
        Command.ROTKP: _K.INT,
        Command.ROTKV: _K.INT,
        Command.ROTKI: _K.INT,
        Command.TRANSKP: _K.INT,
        Command.TRANSKV: _K.INT,
        Command.TRANSKI: _K.INT,
        Command.REVCOUNT: _K.INT,
        Command.DRIFTFACTOR: _K.INT,
        Command.SOUNDTOG: _K.INT,
        Command.TICKSMM: _K.INT,
        Command.LATVEL: _K.INT,
        Command.LATACCEL: _K.INT,
        Command.SIM_SET_POSE: _K.POSE,
        Command.SIM_RESET: _K.NONE,
        Command.SIM_CTRL: _K.INT,
        Command.SIM_STAT: _K.INT,
        Command.SIM_MESSAGE: _K.STR,
        Command.SIM_EXIT: _K.INT,
        Command.BATTEST: _K.INT,
        Command.RESET: _K.NONE,
        Command.MAINTENANCE: _K.NONE,
    }
)

_U16 = struct.Struct("<H")
_POSE = struct.Struct("<iii")


@quick_init
@dataclass(frozen=True, slots=True)
class ClientCommand:
    """A command number with at most one argument: a signed 16-bit int or a byte string.

    Raises ProtocolError on construction if ``command`` is not a byte, ``value`` is outside
    -32768..32767, ``text`` is longer than 199 bytes, or both are given.
    """

    command: int
    value: int | None = None
    text: bytes | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.command <= 0xFF:
            raise ProtocolError(f"command number {self.command} is not a byte (0..255)")
        if self.value is not None and self.text is not None:
            raise ProtocolError(f"command {self.command}: both an int and a string argument")
        if self.value is not None and not INT16_MIN <= self.value <= INT16_MAX:
            raise ProtocolError(
                f"command {self.command}: value {self.value} is outside {INT16_MIN}..{INT16_MAX}"
            )
        if self.text is not None and len(self.text) > MAX_TEXT:
            raise ProtocolError(
                f"command {self.command}: string of {len(self.text)} bytes exceeds {MAX_TEXT}"
            )

    def encode(self, nul: bool = True) -> bytes:
        """Whole wire frame. Strings get ARIA's trailing NUL unless ``nul`` is False.

        Raises ProtocolError if the frame would exceed the 200-byte count limit.
        """
        if self.value is not None:
            return encode_frame(self.command, _int_arg(self.value))
        if self.text is not None:
            tail = b"\x00" if nul else b""
            return encode_frame(
                self.command, bytes((ArgType.STR, len(self.text))) + self.text + tail
            )
        return encode_frame(self.command)


@dataclass(frozen=True, slots=True)
class MalformedCommand:
    """A client packet whose argument bytes could not be decoded (the robot ignores it)."""

    command: int
    payload: bytes
    reason: str


def _int_arg(value: int) -> bytes:
    """ARGINT/ARGNINT encoding of a signed 16-bit value (sign-magnitude, ARIA comInt)."""
    if value >= 0:
        return _INT_ARG.pack(ArgType.INT, value)
    return _INT_ARG.pack(ArgType.NINT, -value & 0xFFFF)


_INT_ARG = struct.Struct("<BH")


def encode_command(command: int, value: int | None = None) -> bytes:
    """Wire bytes of ``command`` bare (``value`` None) or with a signed 16-bit int argument;
    ProtocolError as :class:`ClientCommand` raises it."""
    if value is not None and 0 <= command <= 0xFF and INT16_MIN <= value <= INT16_MAX:
        # a valid int command without building its record: the same bytes as encode()
        return encode_frame(command, _int_arg(value))
    return ClientCommand(command, value).encode()


def encode_str_command(command: int, text: bytes, nul: bool = True) -> bytes:
    """Wire bytes of a string command: ``2B L text`` plus a NUL when ``nul`` (ARIA comStr)."""
    return ClientCommand(command, text=text).encode(nul)


def _to_ubyte(b: int, what: str) -> int:
    if not -128 <= b <= 255:
        raise ProtocolError(f"{what} byte {b} is outside -128..255")
    return b & 0xFF


def encode_two_bytes(command: int, high: int, low: int) -> bytes:
    """Wire bytes of a packed command (VEL2, DIGOUT, PTUPOS), ARIA com2Bytes semantics.

    ``high``/``low`` are signed (-128..127) or unsigned (0..255) bytes; the 16-bit value
    ``high << 8 | low`` is sent as a signed short, i.e. as ARGNINT when high >= 0x80.
    """
    word = _to_ubyte(high, "high") << 8 | _to_ubyte(low, "low")
    return encode_command(command, word - 0x10000 if word & 0x8000 else word)


def split_two_bytes(value: int) -> tuple[int, int]:
    """Split a decoded signed 16-bit argument into (high, low) unsigned bytes."""
    word = value & 0xFFFF
    return word >> 8, word & 0xFF


def signed_byte(b: int) -> int:
    """Reinterpret an unsigned byte 0..255 as a signed byte -128..127."""
    b &= 0xFF
    return b - 0x100 if b & 0x80 else b


def encode_sim_set_pose(x_mm: int, y_mm: int, th_deg: int) -> bytes:
    """Wire bytes of SIM_SET_POSE: ``3B`` then x, y (mm) and th (degrees) as int32 LE."""
    payload = bytes((ArgType.INT,)) + _POSE.pack(x_mm, y_mm, th_deg)
    return encode_frame(Command.SIM_SET_POSE, payload)


def decode_sim_pose(frame: Frame) -> tuple[int, int, int] | None:
    """(x mm, y mm, th deg) of a SIM_SET_POSE frame, or None when the payload is short.

    The type byte is ignored, as AMRISim does.
    """
    if len(frame.payload) < 1 + _POSE.size:
        return None
    x, y, th = _POSE.unpack_from(frame.payload, 1)
    return x, y, th


def _decode_int(command: int, payload: bytes) -> ClientCommand | MalformedCommand:
    if len(payload) < 3:
        return MalformedCommand(command, payload, "truncated int argument")
    magnitude = payload[1] | payload[2] << 8
    value = magnitude if payload[0] == ArgType.INT else -magnitude
    if not INT16_MIN <= value <= INT16_MAX:
        return MalformedCommand(command, payload, f"int argument {value} out of 16-bit range")
    return ClientCommand(command, value)


def _decode_str(command: int, payload: bytes) -> ClientCommand | MalformedCommand:
    if len(payload) < 2:
        return MalformedCommand(command, payload, "missing string length")
    length = payload[1]
    if length > len(payload) - 2:
        return MalformedCommand(
            command, payload, f"string length {length} exceeds the {len(payload) - 2} bytes present"
        )
    return ClientCommand(command, text=payload[2 : 2 + length])


_c_command_decode: Callable[[int, bytes], ClientCommand | None] | None = None
if FRAMING.module is not None:  # the decoder in C (p2dx_bridge/_framing.c) builds these records
    _c_command_decode = FRAMING.module.command_decode
    FRAMING.module.bind_command(ClientCommand)

_ARG_DECODERS: dict[int, Callable[[int, bytes], ClientCommand | MalformedCommand]] = {
    ArgType.INT: _decode_int,
    ArgType.NINT: _decode_int,
    ArgType.STR: _decode_str,
}


def decode_command(frame: Frame) -> ClientCommand | MalformedCommand:
    """Decode a client packet as received by the robot; never raises.

    No payload -> bare command; ``3B``/``1B`` + 2-byte LE magnitude (trailing bytes ignored);
    ``2B L chars`` (trailing NUL or other bytes ignored). A short argument or an unknown
    type byte yields MalformedCommand. Which commands take which argument is not checked.
    In C when the extension is built (the same record); what C refuses is decoded here.
    """
    if _c_command_decode is not None:
        cmd = _c_command_decode(frame.packet_id, frame.payload)
        if cmd is not None:
            return cmd
    payload = frame.payload
    if not payload:
        return ClientCommand(frame.packet_id)
    decoder = _ARG_DECODERS.get(payload[0])
    if decoder is None:
        return MalformedCommand(
            frame.packet_id, payload, f"unknown argument type 0x{payload[0]:02X}"
        )
    return decoder(frame.packet_id, payload)
