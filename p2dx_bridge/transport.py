"""Byte links to a robot: serial ports, ptys, ``socket://`` and ``spy://`` URLs via pyserial.

Transports only move bytes; framing lives in :mod:`p2dx_bridge.framing`.
"""

from __future__ import annotations

import errno
import os
import select
import socket
from dataclasses import dataclass
from typing import Protocol

import serial

from p2dx_bridge.errors import PortOpenError, TransportError

__all__ = ["ByteLink", "Link", "open_link", "LINK_BAUDS"]

LINK_BAUDS = (9600, 19200, 38400, 57600, 115200)

# Bytes asked of the OS per read on a descriptor: many SIPs' worth (a SIP is at most 203).
_READ_CHUNK = 4096


@dataclass(frozen=True, slots=True)
class _Described:
    url: str
    kind: str  # "serial" | "socket" | "spy" | "other"


def _describe(url: str) -> _Described:
    if url.startswith("socket://"):
        return _Described(url, "socket")
    if url.startswith("spy://"):
        return _Described(url, "spy")
    if "://" in url:
        return _Described(url, "other")
    return _Described(url, "serial")


class ByteLink(Protocol):
    """What the driver needs of a link: :class:`Link`, or an in-process one for batch runs."""

    url: str
    kind: str
    baud: int

    @property
    def is_serial(self) -> bool: ...
    def read(self, timeout_s: float = 0.05) -> bytes: ...
    def write(self, data: bytes) -> None: ...
    def close(self) -> None: ...


class Link:
    """A raw 8N1 byte link opened from one string (device path or pyserial URL).

    ``read(timeout_s)`` returns whatever arrived (possibly ``b""``); ``write`` sends all bytes.
    Errors from the OS are wrapped as :class:`TransportError` naming the link.
    """

    def __init__(self, url: str, baud: int = 9600) -> None:
        self.url = url
        self.kind = _describe(url).kind
        self.baud = baud
        try:
            self._port = serial.serial_for_url(
                url,
                baudrate=baud,
                bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_NONE,
                stopbits=serial.STOPBITS_ONE,
                xonxoff=False,
                rtscts=False,
                dsrdtr=False,
                timeout=0.05,
                write_timeout=2.0,
                exclusive=True if self.kind == "serial" else None,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise PortOpenError(_open_message(url, exc)) from exc
        self._timeout: float | None = 0.05
        # the descriptor of a local device or pty, for the read and write fast paths; None for URLs
        fd = getattr(self._port, "fd", None)
        self._fd: int | None = fd if self.kind == "serial" and isinstance(fd, int) else None

    @property
    def is_serial(self) -> bool:
        """True for real serial devices and ptys (where baud switching means something)."""
        return self.kind == "serial"

    def read(self, timeout_s: float = 0.05) -> bytes:
        """Return the bytes available within ``timeout_s`` seconds (``b""`` if none)."""
        fd = self._fd
        if fd is not None:
            return self._read_fd(fd, timeout_s)
        try:
            if timeout_s != self._timeout:  # pyserial reconfigures the port on every set
                self._port.timeout = timeout_s
                self._timeout = timeout_s
            first = self._port.read(1)
            if not first:
                return b""
            waiting = self._port.in_waiting
            return first + (self._port.read(waiting) if waiting else b"")
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            # pyserial raises TypeError/AttributeError from a socket closed under it.
            raise TransportError(f"{self.url}: {exc}") from exc

    def _read_fd(self, fd: int, timeout_s: float) -> bytes:
        """One wait and one read on a local device or pty. pyserial's ``read(1)`` followed by
        ``in_waiting`` and a second ``read`` costs five system calls per SIP (select, read,
        ioctl, select, read); on this path a SIP arrives in two, which takes about 100 µs
        off the time from its last byte to the cycle's command. The descriptor is
        non-blocking (pyserial opens it so), and a wakeup that finds nothing is an empty
        read, as pyserial's timeout is."""
        try:
            ready, _, _ = select.select((fd,), (), (), max(0.0, timeout_s))
            if not ready:
                return b""
            data = os.read(fd, _READ_CHUNK)
        except BlockingIOError:
            return b""
        except (OSError, ValueError) as exc:
            raise TransportError(f"{self.url}: {exc}") from exc
        if not data:
            # readable yet empty: the other end went away (pyserial says the same)
            raise TransportError(f"{self.url}: device reports readiness to read but returned "
                                 "no data (device disconnected?)")
        return data

    def write(self, data: bytes) -> None:
        """Write all of ``data``; a closed or broken link raises :class:`TransportError`."""
        try:
            fd = self._fd
            if fd is not None:
                # One os.write and done: pyserial follows every write with a select() for
                # writability even when all bytes went out, which doubles the cycle's syscalls.
                try:
                    sent = os.write(fd, data)
                except BlockingIOError:
                    sent = 0
                if sent == len(data):
                    return
                data = data[sent:]
            self._port.write(data)
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            raise TransportError(f"{self.url}: {exc}") from exc

    def close(self) -> None:
        """Close the link; never raises."""
        self._fd = None  # the number may be reused by the next file opened
        try:
            self._port.close()
        except (serial.SerialException, OSError, AttributeError):
            pass

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _open_message(url: str, exc: BaseException) -> str:
    """One clear line for a port that cannot be opened."""
    code = getattr(exc, "errno", None)
    text = str(exc)
    missing = "could not open port" in text and not os.path.exists(url)
    if code == errno.ENOENT or "No such file" in text or missing:
        if _describe(url).kind == "serial":
            return f"{url}: no such serial port"
    if code == errno.EACCES or "Permission denied" in text:
        return f"{url}: permission denied (is your user in the dialout group?)"
    if code == errno.EBUSY or "busy" in text.lower() or "exclusively lock" in text:
        return f"{url}: port busy (another program has it open)"
    if isinstance(exc, (ConnectionRefusedError, socket.timeout)) or "refused" in text.lower():
        return f"{url}: connection refused (is the simulator listening?)"
    return f"{url}: cannot open: {text}"


def open_link(url: str, baud: int = 9600) -> Link:
    """Open ``url`` (``/dev/ttyUSB0``, a pty path, ``socket://127.0.0.1:8101``, ``spy://...``)."""
    return Link(url, baud)
