"""Host-side driver: connect to a Pioneer (ARCOS.md §2.3), keep the link alive, read SIPs into
:class:`~p2dx_bridge.robot_state.RobotState`, send motion commands, detect loss, close cleanly.

Single-threaded by design: the caller's loop calls :meth:`Driver.wait_sip`, which also sends a
PULSE whenever nothing was written for ``pulse_interval_s`` (the robot's watchdog is 2 s).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from p2dx_bridge.commands import Command, Sync, encode_command
from p2dx_bridge.config_packet import ConfigPacket
from p2dx_bridge.errors import ConnectError, LinkLost, TransportError
from p2dx_bridge.framing import Frame, FrameDecoder
from p2dx_bridge.packets import decode_server_packet
from p2dx_bridge.params import RobotParams, params_for
from p2dx_bridge.robot_state import RobotState
from p2dx_bridge.sip import Sip
from p2dx_bridge.sync import ResetNotice, Sync2Reply, SyncEcho
from p2dx_bridge.transport import Link, open_link

__all__ = ["DriverSettings", "ConnectInfo", "Driver", "LinkCounters"]

_SIP_IDS = frozenset({0x32, 0x33})
_INTRA_PACKET_GAP_S = 0.1  # ARIA abandons a half-received packet after 100 ms
_POLL_S = 0.02  # read slice while waiting for a frame (a read returns as soon as bytes arrive)


@dataclass(frozen=True, slots=True)
class DriverSettings:
    """Connection behaviour; times in seconds."""

    baud: int = 9600
    sync_timeout_s: float = 1.0
    sync_retries: int = 5  # silent SYNC attempts before giving up
    max_attempts: int = 50
    config_window_s: float = 1.0
    config_resend_s: float = 0.2
    sip_timeout_s: float = 2.0  # no SIP for this long = link lost
    pulse_interval_s: float = 0.5
    enable_motors: bool = True
    sonar: bool = True
    subtype: str | None = None  # override the SYNC2 subclass
    trans_accel_mm_s2: float | None = None  # SETA +value after OPEN
    trans_decel_mm_s2: float | None = None  # SETA -value
    rot_accel_deg_s2: float | None = None  # SETRA +value
    rot_decel_deg_s2: float | None = None  # SETRA -value
    params_overrides: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class ConnectInfo:
    """What the robot told us while connecting."""

    name: str
    robot_class: str
    subclass: str
    config: ConfigPacket | None
    params: RobotParams
    attempts: int


@dataclass(slots=True)
class LinkCounters:
    """Receive-side health counters (mirrors of the frame decoder plus packet kinds)."""

    sips: int = 0
    configs: int = 0
    other_packets: int = 0
    malformed_packets: int = 0
    resets: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    pulses: int = 0


class Driver:
    """One connection to one robot over one link string (device path or pyserial URL)."""

    def __init__(
        self,
        url: str,
        settings: DriverSettings | None = None,
        clock: Callable[[], float] = time.monotonic,
        link_factory: Callable[[str, int], Link] = open_link,
    ) -> None:
        self.url = url
        self.settings = settings or DriverSettings()
        self.clock = clock
        self._link_factory = link_factory
        self.link: Link | None = None
        self.decoder = FrameDecoder()
        self.counters = LinkCounters()
        self.info: ConnectInfo | None = None
        self.state: RobotState | None = None
        self.config: ConfigPacket | None = None
        self._frames: list[Frame] = []
        self._last_write = 0.0
        self._last_rx = 0.0
        self.last_sip_t = 0.0
        self.connected = False
        self._bad_checksum_before = 0
        self._bad_count_before = 0

    # ------------------------------------------------------------ bytes
    def _write(self, data: bytes) -> None:
        if self.link is None:
            raise TransportError(f"{self.url}: not open")
        self.link.write(data)
        self.counters.bytes_out += len(data)
        self._last_write = self.clock()

    def send(self, command: int, value: int | None = None) -> None:
        """Send one command (int argument optional)."""
        self._write(encode_command(command, value))

    def _pump(self, timeout_s: float) -> None:
        """Read what arrives within ``timeout_s`` into the frame queue."""
        if self.link is None:
            raise TransportError(f"{self.url}: not open")
        data = self.link.read(timeout_s)
        now = self.clock()
        if data:
            self.counters.bytes_in += len(data)
            self._last_rx = now
            for ev in self.decoder.feed(data):
                if isinstance(ev, Frame):
                    self._frames.append(ev)
        elif self.decoder.pending and now - self._last_rx > _INTRA_PACKET_GAP_S:
            # A half-received packet went silent: drop its header and rescan what follows.
            self.decoder.discard_partial()
            for ev in self.decoder.feed(b""):
                if isinstance(ev, Frame):
                    self._frames.append(ev)

    def _next_frame(self, deadline: float) -> Frame | None:
        while not self._frames:
            left = deadline - self.clock()
            if left <= 0:
                return None
            # A fixed poll slice: pyserial reconfigures the port whenever its timeout changes.
            self._pump(_POLL_S if left > _POLL_S else left)
        return self._frames.pop(0)

    # ---------------------------------------------------------- connect
    @property
    def sips_total(self) -> int:
        """SIPs decoded over every connection of this driver."""
        return self.counters.sips

    @property
    def bad_checksum_total(self) -> int:
        return self._bad_checksum_before + self.decoder.bad_checksum

    @property
    def bad_count_total(self) -> int:
        return self._bad_count_before + self.decoder.bad_count

    def open(self) -> None:
        """Open the link only (no handshake)."""
        self.link = self._link_factory(self.url, self.settings.baud)
        self._bad_checksum_before += self.decoder.bad_checksum
        self._bad_count_before += self.decoder.bad_count
        self.decoder = FrameDecoder()
        self._frames.clear()

    def connect(self) -> ConnectInfo:
        """Open the link and run SYNC0/1/2, OPEN, CONFIG, ENABLE, SONAR (ARCOS.md §2.3).

        Raises :class:`ConnectError` when no Pioneer answers, :class:`TransportError` when the
        port cannot be opened.
        """
        if self.link is None:
            self.open()
        assert_link = self.link
        if assert_link is None:
            raise TransportError(f"{self.url}: not open")
        self._flush(0.2)
        reply = self._handshake()
        st = self.settings
        params = params_for(st.subtype or reply.subclass, st.params_overrides or None)
        self.state = RobotState(params)
        time.sleep(0.01)
        self.send(Command.OPEN, 1)
        self.config = self._request_config()
        for command, value, sign in (
            (Command.SETA, st.trans_accel_mm_s2, 1), (Command.SETA, st.trans_decel_mm_s2, -1),
            (Command.SETRA, st.rot_accel_deg_s2, 1), (Command.SETRA, st.rot_decel_deg_s2, -1),
        ):
            if value is not None:
                self.send(command, sign * int(round(value)))
        if st.sonar:
            self.send(Command.SONAR, 1)
        if st.enable_motors:
            self.send(Command.ENABLE, 1)
        self.send(Command.PULSE)  # ends the connect burst (a lockstep emulator advances on it)
        self.info = ConnectInfo(
            reply.name, reply.robot_class, reply.subclass, self.config, params, self._attempts
        )
        self.connected = True
        self.last_sip_t = self.clock()
        return self.info

    def _flush(self, window_s: float, quiet_s: float = 0.05) -> None:
        """Discard input for up to ``window_s`` (ARIA's 200 ms), ending early once the line
        has been quiet for ``quiet_s``: a robot still streaming keeps it going to the end."""
        deadline = self.clock() + window_s
        quiet_until = self.clock() + quiet_s
        while self.clock() < min(deadline, quiet_until):
            before = self.counters.bytes_in
            self._pump(min(_POLL_S, max(0.0, deadline - self.clock())))
            if self.counters.bytes_in != before:
                quiet_until = self.clock() + quiet_s
        self._frames.clear()

    def _handshake(self) -> Sync2Reply:
        st = self.settings
        s, silent, self._attempts = 0, 0, 0
        while True:
            self._attempts += 1
            if self._attempts > st.max_attempts:
                raise ConnectError(f"{self.url}: handshake did not complete after {st.max_attempts} attempts")
            self.send(Sync(s))
            start = self.clock()
            frame = self._next_frame(start + st.sync_timeout_s)
            if frame is None:
                silent += 1
                if silent > st.sync_retries:
                    raise ConnectError(
                        f"{self.url}: no Pioneer responding (no reply to SYNC{s} after {silent} tries)"
                    )
                if silent > 3:
                    self.send(Command.OPEN, 1)  # dislodge a robot connected but not open
                s = 0
                continue
            packet = decode_server_packet(frame, handshake=True)
            if isinstance(packet, SyncEcho) and packet.number == s and s < 2:
                s += 1
            elif isinstance(packet, Sync2Reply) and s == 2:
                return packet
            elif frame.packet_id in _SIP_IDS:
                self._close_stale_session(start)
                s = 0
            elif isinstance(packet, ResetNotice):
                self._flush(0.1)
                s = 0
            else:
                s = 0

    def _close_stale_session(self, step_start: float) -> None:
        """A robot still open from an earlier client answers with SIPs: CLOSE it (ARIA)."""
        self.send(Command.CLOSE, 1)
        deadline = step_start + 0.2
        while True:
            frame = self._next_frame(deadline)
            if frame is None:
                break
            if frame.packet_id in _SIP_IDS:
                self.send(Command.CLOSE, 1)
        self._flush(0.15)

    def _request_config(self) -> ConfigPacket | None:
        st = self.settings
        start = self.clock()
        next_send = start
        while self.clock() - start < st.config_window_s:
            if self.clock() >= next_send:
                self.send(Command.CONFIG, 1)
                next_send = self.clock() + st.config_resend_s
            frame = self._next_frame(min(next_send, start + st.config_window_s))
            if frame is None:
                continue
            packet = self._dispatch(frame)
            if isinstance(packet, ConfigPacket):
                return packet
        return None

    # --------------------------------------------------------- running
    def _dispatch(self, frame: Frame) -> object:
        packet = decode_server_packet(frame, handshake=False)
        if isinstance(packet, Sip):
            if self.state is not None:
                self.state.update(packet, self.clock())
            self.counters.sips += 1
            self.last_sip_t = self.clock()
        elif isinstance(packet, ConfigPacket):
            self.counters.configs += 1
            self.config = packet
        elif isinstance(packet, ResetNotice):
            self.counters.resets += 1
            self.connected = False
            raise LinkLost(f"{self.url}: robot sent a reset notice (0x{frame.packet_id:02X})")
        elif type(packet).__name__ == "MalformedPacket":
            self.counters.malformed_packets += 1
        else:
            self.counters.other_packets += 1
        return packet

    def wait_sip(self, timeout_s: float | None = None) -> Sip | None:
        """Block until the next SIP (returned) or ``timeout_s`` (None returned).

        Keeps the watchdog fed with PULSE. Raises :class:`LinkLost` when no SIP arrived for
        ``sip_timeout_s`` or the robot reset, :class:`TransportError` if the port failed.
        """
        st = self.settings
        timeout = st.sip_timeout_s if timeout_s is None else timeout_s
        deadline = self.clock() + timeout
        while True:
            now = self.clock()
            if now - self._last_write >= st.pulse_interval_s:
                self.send(Command.PULSE)
                self.counters.pulses += 1
            frame = self._next_frame(min(deadline, self._last_write + st.pulse_interval_s))
            if frame is not None:
                packet = self._dispatch(frame)
                if isinstance(packet, Sip):
                    return packet
                continue
            now = self.clock()
            if now - self.last_sip_t > st.sip_timeout_s:
                self.connected = False
                raise LinkLost(f"{self.url}: no SIP for {now - self.last_sip_t:.2f} s")
            if now >= deadline:
                return None

    def drive(self, vel_mm_s: int, rvel_deg_s: int) -> None:
        """Send VEL and RVEL together in one write (one cycle's command)."""
        data = encode_command(Command.VEL, int(vel_mm_s)) + encode_command(Command.RVEL, int(rvel_deg_s))
        self._write(data)

    def close(self) -> None:
        """Stop and release the robot: VEL 0, RVEL 0, ENABLE 0, CLOSE; never raises."""
        if self.link is None:
            return
        try:
            if self.connected:
                self.drive(0, 0)
                self.send(Command.ENABLE, 0)
                self.send(Command.CLOSE, 1)
                time.sleep(0.05)
        except (TransportError, OSError):
            pass
        finally:
            self.connected = False
            self.link.close()
            self.link = None

    def __enter__(self) -> Driver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
