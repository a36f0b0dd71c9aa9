"""Robot -> host packet dispatch: packet type ids and ``decode_server_packet``, a table from
packet type to decoder that turns any valid frame into a typed packet without raising.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import IntEnum
from types import MappingProxyType

from .config_packet import ConfigPacket, decode_config
from .errors import ProtocolError
from .framing import Frame
from .sip import Sip, decode_sip
from .sync import ResetNotice, Sync2Reply, SyncEcho, decode_sync2

__all__ = [
    "MalformedPacket",
    "PacketType",
    "ServerPacket",
    "UnknownPacket",
    "decode_server_packet",
]


class PacketType(IntEnum):
    """Packet ids sent by the robot."""

    SYNC0 = 0
    SYNC1 = 1
    SYNC2 = 2
    CONFIG = 0x20
    SIP_STOPPED = 0x32
    SIP_MOVING = 0x33
    ENCODER = 0x90
    IO = 0xF0
    BATTERY = 0xFA
    RESET_FE = 0xFE
    RESET_FF = 0xFF


@dataclass(frozen=True, slots=True)
class UnknownPacket:
    """A valid frame whose id has no decoder in the current state."""

    packet_id: int
    payload: bytes


@dataclass(frozen=True, slots=True)
class MalformedPacket:
    """A valid frame of a known type whose content could not be parsed."""

    packet_id: int
    payload: bytes
    reason: str


ServerPacket = (
    Sip | ConfigPacket | Sync2Reply | SyncEcho | ResetNotice | UnknownPacket | MalformedPacket
)
_Decoder = Callable[[Frame], ServerPacket]


def _sync_echo(frame: Frame) -> SyncEcho:
    return SyncEcho(frame.packet_id)


def _reset(frame: Frame) -> ResetNotice:
    return ResetNotice(frame.packet_id)


_CONNECTED: Mapping[int, _Decoder] = MappingProxyType(
    {
        PacketType.CONFIG: decode_config,
        PacketType.SIP_STOPPED: decode_sip,
        PacketType.SIP_MOVING: decode_sip,
        PacketType.RESET_FE: _reset,
        PacketType.RESET_FF: _reset,
    }
)
_HANDSHAKE: Mapping[int, _Decoder] = MappingProxyType(
    {
        **_CONNECTED,
        PacketType.SYNC0: _sync_echo,
        PacketType.SYNC1: _sync_echo,
        PacketType.SYNC2: decode_sync2,
    }
)


def decode_server_packet(frame: Frame, *, handshake: bool) -> ServerPacket:
    """Decode a frame received by the host; never raises.

    ``handshake=True``: ids 0/1 are SyncEcho and 2 a Sync2Reply; otherwise they are
    UnknownPacket. SIPs (0x32/0x33), CONFIG and reset notices decode in both states.
    Content that fails to parse becomes MalformedPacket with the reason.
    """
    decoder = (_HANDSHAKE if handshake else _CONNECTED).get(frame.packet_id)
    if decoder is None:
        return UnknownPacket(frame.packet_id, frame.payload)
    try:
        return decoder(frame)
    except ProtocolError as exc:
        return MalformedPacket(frame.packet_id, frame.payload, str(exc))
