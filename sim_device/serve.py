"""Front ends of the emulator: a pseudo-terminal (like a serial port) and a MobileSim-style TCP
listener, driven in real time, N times faster, or in lockstep with the client.

One :class:`Server` owns one :class:`~sim_device.emulator.Emulator`; bytes from whichever link is
talking go to the device and its replies go back on that link.
"""

from __future__ import annotations

import errno
import gc
import logging
import os
import selectors
import socket
import threading
import time
import tty
from dataclasses import dataclass

from sim_device.emulator import Emulator
from sim_device.session import EmulatorSession, LinkEvents

__all__ = ["ServeOptions", "Server", "PtyEndpoint", "TcpEndpoint", "parse_hostport", "BAUD_RATES",
           "BITS_PER_BYTE"]

BAUD_RATES = (9600, 19200, 38400, 57600, 115200)
"""Line rates a P2DX serial port runs at (ARCOS.md: ARIA tries these)."""
BITS_PER_BYTE = 10
"""8N1 framing on the wire: start bit + 8 data bits + stop bit."""

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class ServeOptions:
    """How the emulator meets its clients and its clock."""

    link: str | None = None  # symlink kept pointing at the pty slave
    pty: bool = True
    tcp: tuple[str, int] | None = None
    lockstep: bool = False
    lockstep_timeout_s: float = 0.1  # wall time to wait for the client's cycle before advancing
    speed: float = 1.0
    max_sim_s: float | None = None  # stop after this much simulated time
    baud: int | None = None  # pace what the pty sends at this line rate (None: as fast as possible)

    def __post_init__(self) -> None:
        if self.baud is not None:
            if self.baud not in BAUD_RATES:
                raise ValueError(f"baud must be one of {', '.join(map(str, BAUD_RATES))}, "
                                 f"got {self.baud}")
            if self.lockstep:
                raise ValueError("baud pacing runs on the wall clock; it cannot be lockstep")


def parse_hostport(text: str) -> tuple[str, int]:
    """``"127.0.0.1:8101"`` -> ``("127.0.0.1", 8101)``; ValueError with the text otherwise."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


class PtyEndpoint:
    """The master side of a pty; the slave path is what clients open as a serial port.

    With ``baud`` the bytes written are queued and released as a real line would deliver
    them: one byte every BITS_PER_BYTE / baud s (divided by ``speed`` when the emulator runs
    faster than real time), each at the moment its stop bit ends. The server calls
    :meth:`flush` and sleeps no longer than :meth:`next_due`. A queue longer than one second
    of line time overflows (the bytes are dropped and counted in ``overrun_bytes``), as a
    UART's buffer would.
    """

    def __init__(self, link: str | None, baud: int | None = None, speed: float = 1.0) -> None:
        self.link = link
        self.master = -1
        self.slave = -1
        self.path = ""
        self.baud = baud
        self._rate = baud / BITS_PER_BYTE * speed if baud else 0.0  # bytes per wall second
        self._queue = bytearray()
        self._line_t = 0.0  # wall time (monotonic s) at which the line finished its last byte
        self.overrun_bytes = 0
        self.open()

    def open(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        if self.link:
            tmp = f"{self.link}.tmp{os.getpid()}"
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            os.symlink(self.path, tmp)
            os.replace(tmp, self.link)

    @property
    def is_open(self) -> bool:
        return self.master >= 0

    def fileno(self) -> int:
        return self.master

    def read(self) -> bytes:
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:  # EIO: no slave open right now
            if exc.errno == errno.EIO:
                return b""
            raise

    def write(self, data: bytes) -> None:
        """Send ``data`` now, or queue it behind the line when paced."""
        if not self._rate:
            self._raw_write(bytes(data))
            return
        now = time.monotonic()
        if not self._queue:
            self._line_t = max(self._line_t, now)  # an idle line saves up no time
        room = max(0, int(self._rate) - len(self._queue))
        self._queue += data[:room]
        self.overrun_bytes += max(0, len(data) - room)
        self.flush(now)

    def flush(self, now: float | None = None) -> None:
        """Release the queued bytes whose last bit has gone out by ``now`` (monotonic s)."""
        if not self._queue:
            return
        now = time.monotonic() if now is None else now
        n = min(len(self._queue), int((now - self._line_t) * self._rate + 1e-9))
        if n <= 0:
            return
        chunk = bytes(self._queue[:n])
        del self._queue[:n]
        self._line_t += n / self._rate
        self._raw_write(chunk)

    def next_due(self) -> float | None:
        """Monotonic time (s) the next queued byte is complete, or None when idle."""
        if not self._queue:
            return None
        return self._line_t + 1.0 / self._rate

    def _raw_write(self, data: bytes) -> None:
        try:
            os.write(self.master, data)
        except (BlockingIOError, OSError):
            pass  # nobody reading: a serial line drops bytes too

    def close(self) -> None:
        self._queue.clear()
        for fd in (self.master, self.slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = -1
        if self.link:
            try:
                os.unlink(self.link)
            except FileNotFoundError:
                pass


class TcpEndpoint:
    """A listening socket that serves one client at a time, as MobileSim does."""

    def __init__(self, host: str, port: int) -> None:
        self.host = host
        self.port = port
        self.listener: socket.socket | None = None
        self.client: socket.socket | None = None
        self.listen()

    def listen(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, self.port))
        except OSError:
            s.close()
            raise
        s.listen(4)
        s.setblocking(False)
        self.port = s.getsockname()[1]
        self.listener = s

    def accept(self) -> bool:
        if self.listener is None:
            return False
        try:
            conn, _ = self.listener.accept()
        except BlockingIOError:
            return False
        if self.client is not None:
            conn.close()  # busy: one client at a time
            return False
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.client = conn
        return True

    def read(self) -> bytes | None:
        """Bytes from the client; None when it hung up."""
        if self.client is None:
            return b""
        try:
            data = self.client.recv(4096)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:
            self.drop_client()
            return None
        return data

    def write(self, data: bytes) -> None:
        if self.client is None:
            return
        try:
            self.client.sendall(data)
        except (BlockingIOError, OSError):
            self.drop_client()

    def drop_client(self, reset: bool = False) -> None:
        if self.client is not None:
            if reset:
                linger_now = b"\x01\x00\x00\x00\x00\x00\x00\x00"  # l_onoff=1, l_linger=0: RST
                self.client.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, linger_now)
            self.client.close()
            self.client = None

    def close(self) -> None:
        self.drop_client()
        if self.listener is not None:
            self.listener.close()
            self.listener = None


class Server(LinkEvents):
    """Runs an emulator against its links until stopped."""

    def __init__(self, emulator: Emulator, options: ServeOptions) -> None:
        self.emu = emulator
        self.opts = options
        self.pty = (PtyEndpoint(options.link, options.baud, options.speed)
                    if options.pty else None)
        self.tcp = TcpEndpoint(*options.tcp) if options.tcp else None
        self._active: object | None = None  # the endpoint that last sent us bytes
        self._stop = threading.Event()
        self.session = EmulatorSession(emulator, self._write_active, self)
        self.sel = selectors.DefaultSelector()
        self._register()

    # ------------------------------------------------------------ endpoints
    def _register(self) -> None:
        self.sel = selectors.DefaultSelector()
        if self.pty is not None and self.pty.is_open:
            self.sel.register(self.pty.fileno(), selectors.EVENT_READ, "pty")
        if self.tcp is not None:
            if self.tcp.listener is not None:
                self.sel.register(self.tcp.listener, selectors.EVENT_READ, "listen")
            if self.tcp.client is not None:
                self.sel.register(self.tcp.client, selectors.EVENT_READ, "tcp")

    @property
    def pty_path(self) -> str | None:
        return self.pty.path if self.pty is not None else None

    @property
    def tcp_port(self) -> int | None:
        return self.tcp.port if self.tcp is not None else None

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self.sel.close()
        if self.pty is not None:
            self.pty.close()
        if self.tcp is not None:
            self.tcp.close()
        self.emu.close_truth()

    def link_closed(self) -> None:
        """A close fault: both front ends go away until the reopen."""
        if self.pty is not None:
            self.pty.close()
        if self.tcp is not None:
            self.tcp.close()
        self._register()

    def link_reopened(self) -> None:
        if self.pty is not None:
            self.pty.open()
        if self.tcp is not None:
            self.tcp.listen()
        self._register()

    # ----------------------------------------------------------------- I/O
    def _write_active(self, data: bytes) -> None:
        """Bytes for the client, on the link that last spoke to us."""
        if self._active is self.tcp and self.tcp is not None:
            self.tcp.write(data)
        elif self.pty is not None and self.pty.is_open:
            self.pty.write(data)

    def _poll(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for input and feed everything that arrived; a paced pty
        line is served meanwhile (the wait ends early when its next byte is due)."""
        due = self.pty.next_due() if self.pty is not None else None
        if due is not None:
            timeout = min(timeout, due - time.monotonic())
        self._poll_once(timeout)
        if self.pty is not None:
            self.pty.flush()

    def _poll_once(self, timeout: float) -> None:
        for key, _ in self.sel.select(max(0.0, timeout)):
            tag = key.data
            if tag == "listen" and self.tcp is not None:
                if self.tcp.accept():
                    self._register()
                continue
            if tag == "pty" and self.pty is not None:
                data = self.pty.read()
                src: object = self.pty
            elif tag == "tcp" and self.tcp is not None:
                got = self.tcp.read()
                if got is None:  # client hung up: the session ends with it
                    if self._active is self.tcp:
                        self.emu.device.close()
                    self._register()
                    continue
                data, src = got, self.tcp
            else:
                continue
            if data:
                self._active = src
                self.session.feed(data)

    # ---------------------------------------------------------------- run
    def run(self) -> None:
        """Serve until :meth:`stop` (or ``max_sim_s``)."""
        # Everything built so far lives for the whole run: keep it out of the collector's
        # generations so a full collection cannot stall a SIP for milliseconds.
        gc.freeze()
        if self.opts.lockstep:
            self._run_lockstep()
        else:
            self._run_realtime()

    def _done(self) -> bool:
        limit = self.opts.max_sim_s
        return self._stop.is_set() or (limit is not None and self.emu.t >= limit)

    def _physics_step(self) -> None:
        self.session.physics_step()

    def _run_realtime(self) -> None:
        dt_wall = self.emu.settings.physics_dt_s / max(self.opts.speed, 1e-6)
        next_t = time.monotonic()
        while not self._done():
            self._poll(next_t - time.monotonic())
            now = time.monotonic()
            steps = 0
            while now >= next_t and steps < 50:
                self._physics_step()
                next_t += dt_wall
                steps += 1
            if steps == 50:  # far behind (suspended?): do not try to catch up forever
                next_t = now + dt_wall

    def _run_lockstep(self) -> None:
        session = self.session
        per_sip = session.per_sip_steps
        while not self._done():
            dev = self.emu.device
            if not dev.is_open:
                # No session: the world runs in real time (a robot coasting, a link reopening).
                self._poll(self.emu.settings.physics_dt_s)
                if not self.emu.device.is_open:  # an OPEN starts the cycles from this instant
                    self._physics_step()
                continue
            # Wait for the client's command for the previous SIP (or time out). A cycle whose
            # command arrived corrupted ends after a short quiet gap instead of the timeout.
            deadline = time.monotonic() + self.opts.lockstep_timeout_s
            while session.awaiting_reply and not self._done() and dev.is_open:
                if session.client_cycle_done():
                    break
                if session.command_damaged():
                    self._poll(0.005)
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._poll(left)
            self._poll(0.0)
            if not dev.is_open:
                continue
            session.run_steps(per_sip)
