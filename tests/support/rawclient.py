"""A bare-bytes client for conformance tests: writes literal wire bytes from ARCOS.md to a pty
or TCP emulator and collects what comes back, frame by frame."""

from __future__ import annotations

import os
import select
import socket
import time

from p2dx_bridge.framing import Frame, FrameDecoder
from p2dx_bridge.sip import Sip, decode_sip

SYNC0 = bytes.fromhex("FA FB 03 00 00 00")
SYNC1 = bytes.fromhex("FA FB 03 01 00 01")
SYNC2 = bytes.fromhex("FA FB 03 02 00 02")
OPEN_BARE = bytes.fromhex("FA FB 03 01 00 01")
OPEN_INT1 = bytes.fromhex("FA FB 06 01 3B 01 00 02 3B")
CLOSE_BARE = bytes.fromhex("FA FB 03 02 00 02")
CLOSE_INT1 = bytes.fromhex("FA FB 06 02 3B 01 00 03 3B")
ENABLE_1 = bytes.fromhex("FA FB 06 04 3B 01 00 05 3B")
ENABLE_0 = bytes.fromhex("FA FB 06 04 3B 00 00 04 3B")
SONAR_1 = bytes.fromhex("FA FB 06 1C 3B 01 00 1D 3B")
CONFIG_1 = bytes.fromhex("FA FB 06 12 3B 01 00 13 3B")
VEL_200 = bytes.fromhex("FA FB 06 0B 3B C8 00 D3 3B")
RVEL_M15 = bytes.fromhex("FA FB 06 15 1B 0F 00 24 1B")
RVEL_P15 = bytes.fromhex("FA FB 06 15 3B 0F 00 24 3B")
HEAD_M90 = bytes.fromhex("FA FB 06 0C 1B 5A 00 66 1B")
STOP = bytes.fromhex("FA FB 03 1D 00 1D")
PULSE = SYNC0
VEL2_M1_P5 = bytes.fromhex("FA FB 06 20 1B FB 00 1B 1B")
DIGOUT_CLEAR_ALL = bytes.fromhex("FA FB 06 1E 1B 00 01 1E 1C")
DIGOUT_SET_1 = bytes.fromhex("FA FB 06 1E 3B 01 01 1F 3C")
POLLING_NUL = bytes.fromhex("FA FB 08 03 2B 02 01 02 00 07 2C")
POLLING_NO_NUL = bytes.fromhex("FA FB 07 03 2B 02 01 04 05 28")
POLLING_BAD_ADD = bytes.fromhex("FA FB 07 03 2B 02 01 04 05 30")
SYNC2_REPLY_PREFIX = bytes.fromhex("FA FB")


class RawClient:
    """Writes bytes, reads frames; works on a pty path or a (host, port) TCP address."""

    def __init__(self, path: str | None = None, tcp: tuple[str, int] | None = None) -> None:
        self.sock: socket.socket | None = None
        self.fd = -1
        if tcp is not None:
            self.sock = socket.create_connection(tcp, timeout=2)
            self.sock.setblocking(False)
        elif path is not None:
            self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self.decoder = FrameDecoder()
        self.frames: list[tuple[float, Frame]] = []

    def fileno(self) -> int:
        return self.sock.fileno() if self.sock is not None else self.fd

    def write(self, data: bytes) -> None:
        if self.sock is not None:
            self.sock.sendall(data)
        else:
            os.write(self.fd, data)

    def pump(self, seconds: float) -> list[Frame]:
        """Collect frames arriving within ``seconds``; returns the new ones."""
        deadline = time.monotonic() + seconds
        new: list[Frame] = []
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            r, _, _ = select.select([self.fileno()], [], [], left)
            if not r:
                continue
            try:
                data = self.sock.recv(4096) if self.sock is not None else os.read(self.fd, 4096)
            except (BlockingIOError, OSError):
                continue
            now = time.monotonic()
            for ev in self.decoder.feed(data):
                if isinstance(ev, Frame):
                    self.frames.append((now, ev))
                    new.append(ev)
        return new

    def expect(self, seconds: float, pred) -> Frame | None:  # type: ignore[no-untyped-def]
        """First frame within ``seconds`` for which ``pred(frame)`` holds."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            for f in self.pump(min(0.05, max(0.0, deadline - time.monotonic()))):
                if pred(f):
                    return f
        return None

    def sips(self, seconds: float) -> list[Sip]:
        return [decode_sip(f) for f in self.pump(seconds) if f.packet_id in (0x32, 0x33)]

    def handshake(self) -> bytes:
        """SYNC0/1/2 with exact replies; returns the SYNC2 reply frame bytes."""
        for pkt in (SYNC0, SYNC1):
            self.write(pkt)
            f = self.expect(1.0, lambda fr: True)
            if f is None or f.wire != pkt:
                raise AssertionError(f"no echo of {pkt.hex(' ')}: {f}")
        self.write(SYNC2)
        f = self.expect(1.0, lambda fr: True)
        if f is None or f.packet_id != 2:
            raise AssertionError(f"no SYNC2 reply: {f}")
        return f.wire

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
        if self.fd >= 0:
            os.close(self.fd)
