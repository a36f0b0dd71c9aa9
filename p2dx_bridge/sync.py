"""Handshake packets sent by the robot: SYNC0/SYNC1 echoes, the SYNC2 identification reply,
and the 0xFE/0xFF reset notice (ARCOS.md 2.2, 5.5).
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import ProtocolError
from .framing import Frame, encode_frame

__all__ = ["RESET_IDS", "ResetNotice", "Sync2Reply", "SyncEcho", "decode_sync2"]

SYNC2_ID = 2
RESET_IDS = (0xFE, 0xFF)


def _check_text(what: str, value: str) -> None:
    if "\x00" in value or not value.isascii():
        raise ProtocolError(f"SYNC2 {what} {value!r} must be ASCII without NUL")


@dataclass(frozen=True, slots=True)
class Sync2Reply:
    """Robot identification: ``name`` (FLASH name), ``robot_class`` ("Pioneer"),
    ``subclass`` (subtype such as "p2dx"; hosts compare it case-insensitively)."""

    name: str
    robot_class: str
    subclass: str

    def __post_init__(self) -> None:
        _check_text("name", self.name)
        _check_text("robot class", self.robot_class)
        _check_text("subclass", self.subclass)

    def encode(self) -> bytes:
        """Whole wire frame: id 2 and three NUL-terminated ASCII strings."""
        texts = (self.name, self.robot_class, self.subclass)
        body = b"".join(s.encode("ascii") + b"\x00" for s in texts)
        return encode_frame(SYNC2_ID, body)


def decode_sync2(frame: Frame) -> Sync2Reply:
    """Parse a SYNC2 reply; missing NULs or missing strings are tolerated (-> "").

    Bytes after the third string are ignored. Raises ProtocolError for another id or
    non-ASCII bytes.
    """
    if frame.packet_id != SYNC2_ID:
        raise ProtocolError(f"packet id 0x{frame.packet_id:02X} is not a SYNC2 reply")
    parts = frame.payload.split(b"\x00", 3)[:3]
    parts += [b""] * (3 - len(parts))
    try:
        name, robot_class, subclass = (p.decode("ascii") for p in parts)
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"SYNC2 reply has non-ASCII bytes: {frame.payload!r}") from exc
    return Sync2Reply(name, robot_class, subclass)


@dataclass(frozen=True, slots=True)
class SyncEcho:
    """The robot's echo of SYNC0 (``number`` 0) or SYNC1 (``number`` 1)."""

    number: int

    def __post_init__(self) -> None:
        if self.number not in (0, 1):
            raise ProtocolError(f"sync echo number {self.number} is not 0 or 1")

    def encode(self) -> bytes:
        """Whole wire frame: the bare sync packet."""
        return encode_frame(self.number)


@dataclass(frozen=True, slots=True)
class ResetNotice:
    """Microcontroller reset notification (id 0xFF or 0xFE); hosts drop the link."""

    packet_id: int

    def __post_init__(self) -> None:
        if self.packet_id not in RESET_IDS:
            raise ProtocolError(f"packet id 0x{self.packet_id:02X} is not a reset notice")

    def encode(self) -> bytes:
        """Whole wire frame: the bare reset packet."""
        return encode_frame(self.packet_id)
