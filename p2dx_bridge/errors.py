"""Exception tree of p2dx_bridge: protocol contract violations and link failures.

    P2dxError
    ├── ProtocolError            a packet or command that breaks the ARCOS contract
    │   └── UnknownRobotType     a SYNC2/CONFIG subtype with no parameter table
    ├── TransportError           the byte link failed (wraps OSError / SerialException)
    │   ├── PortOpenError        the port could not be opened (missing, busy, denied)
    │   └── TransportTimeout     a read/write deadline passed (also a TimeoutError)
    ├── ConnectError             the SYNC0/1/2 + OPEN handshake did not complete
    └── LinkLost                 a connected robot stopped talking (SIP timeout, reset packet)

Line noise is *not* an exception: the frame decoder reports it as counted BadFrame events.
"""

from __future__ import annotations

__all__ = [
    "ConnectError",
    "LinkLost",
    "P2dxError",
    "PortOpenError",
    "ProtocolError",
    "TransportError",
    "TransportTimeout",
    "UnknownRobotType",
]


class P2dxError(Exception):
    """Base class of every exception raised by p2dx_bridge."""


class ProtocolError(P2dxError):
    """A packet, command or field value that violates the ARCOS protocol contract."""


class UnknownRobotType(ProtocolError):
    """A robot subtype for which no parameter table exists."""


class TransportError(P2dxError):
    """The underlying byte transport (serial port, pty, socket) failed."""


class PortOpenError(TransportError):
    """The port named by the user could not be opened (a usage problem, not a runtime one)."""


class TransportTimeout(TransportError, TimeoutError):
    """A transport operation did not complete before its deadline."""


class ConnectError(P2dxError):
    """The connection handshake with the robot failed."""


class LinkLost(P2dxError):
    """An established connection to the robot was lost."""
