"""Host-side driver: connect to a Pioneer (ARCOS.md §2.3), keep the link alive, read SIPs into
:class:`~p2dx_bridge.robot_state.RobotState`, send motion commands, detect loss, close cleanly.

Single-threaded by design: the caller's loop calls :meth:`Driver.wait_sip`, which also sends a
PULSE whenever nothing was written for ``pulse_interval_s`` (the robot's watchdog is 2 s).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from p2dx_bridge.clock import RobotClock
from p2dx_bridge.commands import Command, Sync, encode_command
from p2dx_bridge.config_packet import ConfigPacket
from p2dx_bridge.errors import ConnectError, LinkLost, TransportError
from p2dx_bridge.framing import Frame, FrameDecoder
from p2dx_bridge.packets import decode_server_packet
from p2dx_bridge.params import RobotParams, params_for
from p2dx_bridge.robot_state import RobotState
from p2dx_bridge.sip import FLAG_MOTORS, FLAG_SONAR_MASK, Sip
from p2dx_bridge.sync import ResetNotice, Sync2Reply, SyncEcho
from p2dx_bridge.transport import ByteLink, open_link

__all__ = ["DriverSettings", "ConnectInfo", "Driver", "LinkCounters"]

_SIP_IDS = frozenset({0x32, 0x33})
_INTRA_PACKET_GAP_S = 0.1  # ARIA abandons a half-received packet after 100 ms
_VERIFY_LAG_S = 0.15  # a SIP this long after a command was built after it arrived (robot s)
_NOISE_QUIET_S = 0.03  # quiet after a damaged frame: the reply it was is lost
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
    trans_vel_max_mm_s: float | None = None  # SETV after OPEN
    rot_vel_max_deg_s: float | None = None  # SETRV after OPEN
    params_overrides: dict[str, float] = field(default_factory=dict)
    connect_timeout_s: float = 8.0  # whole connect, retries included (ARIA: 8 s)
    open_timeout_s: float = 1.0  # OPEN -> first SIP before the connect is retried
    connect_backoff_min_s: float = 0.1  # first pause between connect tries, doubling
    connect_backoff_max_s: float = 1.0
    verify_retries: int = 3  # re-sends of a command the robot did not take
    clock: str = "auto"  # mission time: "auto" | "wall" | "robot" (p2dx_bridge.clock)


@dataclass(frozen=True, slots=True)
class ConnectInfo:
    """What the robot told us while connecting."""

    name: str
    robot_class: str
    subclass: str
    config: ConfigPacket | None
    params: RobotParams
    attempts: int  # SYNC packets sent, over every try
    tries: int = 1  # whole connect tries (handshake + OPEN + first SIP)
    motors_enabled: bool = False  # FLAGS bit 0 of the last SIP seen while connecting
    sonar_enabled: bool = False
    unverified: tuple[str, ...] = ()  # commands the robot never confirmed (e.g. "ENABLE")
    resent: int = 0  # commands sent again because the robot had not taken them
    # the robot was still open from an earlier session (it answered SYNC with SIPs) and was
    # closed first: it had kept that session's speeds until its watchdog stopped it
    found_open: bool = False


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


def _setting_taken(cfg: ConfigPacket, field_name: str, wanted: int) -> bool:
    """Whether CONFIG reports ``wanted`` for ``field_name`` (a speed may be capped at its top)."""
    got = int(getattr(cfg, field_name))
    if got == wanted:
        return True
    top = {"trans_vel_max": cfg.trans_vel_top, "rot_vel_max": cfg.rot_vel_top}.get(field_name)
    return top is not None and wanted > int(top) == got


class _TryFailed(Exception):
    """One connect try did not complete; ``silent``: the robot never answered a SYNC."""

    def __init__(self, message: str, silent: bool = False) -> None:
        super().__init__(message)
        self.silent = silent


class Driver:
    """One connection to one robot over one link string (device path or pyserial URL)."""

    def __init__(
        self,
        url: str,
        settings: DriverSettings | None = None,
        clock: Callable[[], float] = time.monotonic,
        link_factory: Callable[[str, int], ByteLink] = open_link,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.url = url
        self.settings = settings or DriverSettings()
        self.clock = clock  # the host's clock for link deadlines (s)
        self.sleep = sleep
        # Mission time, from the SIPs (uC TIME) or the wall clock; it outlives reconnects.
        self.robot_clock = RobotClock(self.settings.clock, wall=clock)
        self._link_factory = link_factory
        self.link: ByteLink | None = None
        self.decoder = FrameDecoder()
        self.counters = LinkCounters()
        self.info: ConnectInfo | None = None
        self.state: RobotState | None = None
        self.config: ConfigPacket | None = None
        self._frames: list[Frame] = []
        self._last_write = 0.0
        self._last_write_robot = 0.0  # robot time of the last write (s)
        self._last_rx = 0.0
        self.last_sip_t = 0.0
        self.connected = False
        self._bad_checksum_before = 0
        self._bad_count_before = 0
        self._attempts = 0
        self._found_open = False  # see ConnectInfo.found_open
        self._pending_sip: Sip | None = None  # the SIP connect() saw last, for wait_sip
        self._write_error: TransportError | None = None  # a failed write, raised by wait_sip
        # SIPs decoded (counters.sips) when a PULSE last went out: equal to counters.sips while
        # that PULSE is the last word of the cycle the robot is in
        self._pulsed_at_sips = -1

    # ------------------------------------------------------------ bytes
    def _write(self, data: bytes) -> None:
        """Write ``data``. While connected a failed write does not raise here: the link is
        marked lost and the next :meth:`wait_sip` raises the error, so a caller's cycle
        (read, compute, write) sees every link failure in one place."""
        if self.link is None:
            raise TransportError(f"{self.url}: not open")
        try:
            self.link.write(data)
        except TransportError as exc:
            if not self.connected:
                raise
            self.connected = False
            self._write_error = exc
            return
        self.counters.bytes_out += len(data)
        self._last_write = self.clock()
        self._last_write_robot = self.robot_clock.sip_s

    def send(self, command: int, value: int | None = None) -> None:
        """Send one command (int argument optional)."""
        if command == Command.PULSE:
            self._write_ending_cycle(encode_command(command, value))
        else:
            self._write(encode_command(command, value))

    def _write_ending_cycle(self, data: bytes) -> None:
        """Write ``data``, which ends with a PULSE (a lockstep robot's cycle ends there), and
        note how many SIPs had been decoded then."""
        self._write(data)
        self._pulsed_at_sips = self.counters.sips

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

    def _next_frame(self, deadline: float, noise_ends: bool = False) -> Frame | None:
        """The next decoded frame, or None at ``deadline``. ``noise_ends``: also None once a
        damaged frame was decoded and the line stayed quiet for ``_NOISE_QUIET_S`` (the
        awaited reply was lost; waiting for the deadline would only waste time)."""
        bad_before = self.decoder.bad_checksum + self.decoder.bad_count
        while not self._frames:
            now = self.clock()
            left = deadline - now
            if left <= 0:
                return None
            if (noise_ends and self.decoder.bad_checksum + self.decoder.bad_count > bad_before
                    and not self.decoder.pending and now - self._last_rx >= _NOISE_QUIET_S):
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
        self._write_error = None
        self.link = self._link_factory(self.url, self.settings.baud)
        self._bad_checksum_before += self.decoder.bad_checksum
        self._bad_count_before += self.decoder.bad_count
        self.decoder = FrameDecoder()
        self._frames.clear()

    def connect(self) -> ConnectInfo:
        """Open the link and connect: SYNC0/1/2, OPEN, CONFIG, settings, SONAR, ENABLE, and the
        first SIP (ARCOS.md §2.3), each checked against what the robot reports.

        A try that does not end with a SIP within ``open_timeout_s`` of OPEN is retried from
        SYNC0 after a pause (``connect_backoff_min_s`` doubling up to ``connect_backoff_max_s``)
        until ``connect_timeout_s`` has passed since the call. Raises :class:`ConnectError`
        when no try succeeded (at once if not a single byte came back: nothing is there),
        :class:`TransportError` when the port cannot be opened or fails.
        """
        if self.link is None:
            self.open()
        st = self.settings
        start = self.clock()
        deadline = start + st.connect_timeout_s
        bytes_before = self.counters.bytes_in
        delay = st.connect_backoff_min_s
        self._attempts = 0
        self._found_open = False
        tries = 0
        while True:
            tries += 1
            try:
                info = self._connect_once(deadline, tries)
            except _TryFailed as exc:
                silent = self.counters.bytes_in == bytes_before
                if silent and exc.silent:
                    raise ConnectError(f"{self.url}: {exc}") from None
                left = deadline - self.clock()
                if left <= delay:
                    raise ConnectError(
                        f"{self.url}: no connection within {st.connect_timeout_s:g} s "
                        f"after {tries} tries (last: {exc})"
                    ) from None
                self.sleep(delay)
                delay = min(st.connect_backoff_max_s, delay * 2)
                continue
            return info

    def _connect_once(self, deadline: float, tries: int) -> ConnectInfo:
        """One try: flush, handshake, OPEN (proved by a SIP), settings checked against CONFIG,
        SONAR and ENABLE checked against the SIP FLAGS. Raises _TryFailed."""
        st = self.settings
        self._pending_sip = None
        self._flush(0.2)
        reply = self._handshake(deadline)
        params = params_for(st.subtype or reply.subclass, st.params_overrides or None)
        self.state = RobotState(params)
        self.config = None
        self.sleep(0.01)
        self._open(deadline)
        for command, value, _ in self._wanted_settings():
            self.send(command, value)
        if st.sonar:
            self.send(Command.SONAR, 1)
        if st.enable_motors:
            self.send(Command.ENABLE, 1)
        resent, unverified_settings = self._check_settings(deadline)
        sip, more, unverified = self._check_flags(deadline)
        self.info = ConnectInfo(
            reply.name, reply.robot_class, reply.subclass, self.config, params, self._attempts,
            tries=tries, motors_enabled=sip.motors_enabled,
            sonar_enabled=bool(sip.flags & FLAG_SONAR_MASK),
            unverified=unverified_settings + unverified, resent=resent + more,
            found_open=self._found_open,
        )
        self.connected = True
        self.last_sip_t = self.clock()
        self._pending_sip = sip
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

    def _handshake(self, deadline: float) -> Sync2Reply:
        """SYNC0/1/2 until the SYNC2 reply; raises _TryFailed (``silent`` when nothing answered)."""
        st = self.settings
        s, silent, sent = 0, 0, 0
        while True:
            if self.clock() >= deadline:
                raise _TryFailed(f"handshake unfinished at SYNC{s}")
            sent += 1
            if sent > st.max_attempts:
                raise _TryFailed(f"handshake did not complete after {st.max_attempts} attempts")
            self._attempts += 1
            self.send(Sync(s))
            start = self.clock()
            bytes_before = self.counters.bytes_in
            frame = self._next_frame(min(start + st.sync_timeout_s, deadline), noise_ends=True)
            if frame is None and self.counters.bytes_in != bytes_before:
                s = 0  # the reply came back damaged: ask again at once, from SYNC0
                continue
            if frame is None:
                silent += 1
                if silent > st.sync_retries:
                    raise _TryFailed(
                        f"no Pioneer responding (no reply to SYNC{s} after {silent} tries)",
                        silent=True,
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
        self._found_open = True
        self.send(Command.CLOSE, 1)
        deadline = step_start + 0.2
        while True:
            frame = self._next_frame(deadline)
            if frame is None:
                break
            if frame.packet_id in _SIP_IDS:
                self.send(Command.CLOSE, 1)
        self._flush(0.15)

    def _connected_frame(self, deadline: float) -> tuple[Frame | None, object]:
        """Next frame after OPEN and its packet; a sync echo means the robot is not open."""
        frame = self._next_frame(deadline)
        if frame is None:
            return None, None
        if frame.packet_id in (0, 1) and not frame.payload:
            raise _TryFailed("the robot answered as if not open (a sync echo after OPEN)")
        try:
            packet = self._dispatch(frame)
        except LinkLost as exc:
            raise _TryFailed(str(exc)) from None
        return frame, packet

    def _open(self, deadline: float) -> Sip:
        """OPEN (int 1) + CONFIG + PULSE, re-sent every ``config_resend_s`` until a SIP proves
        the robot open, within ``open_timeout_s``. The PULSE ends the burst for a lockstep
        robot; a robot that did not take OPEN answers it with a SYNC0 echo (-> _TryFailed)."""
        st = self.settings
        end = min(self.clock() + st.open_timeout_s, deadline)
        next_send = self.clock()
        while True:
            now = self.clock()
            if now >= end:
                raise _TryFailed(f"no SIP within {st.open_timeout_s:g} s of OPEN")
            if now >= next_send:
                # OPEN while open does nothing and CONFIG only asks: both are safe to repeat.
                self._write_ending_cycle(encode_command(Command.OPEN, 1)
                                         + encode_command(Command.CONFIG, 1)
                                         + encode_command(Command.PULSE))
                next_send = self.clock() + max(st.config_resend_s, 0.05)
            _, packet = self._connected_frame(min(next_send, end))
            if isinstance(packet, Sip):
                return packet

    def _wanted_settings(self) -> list[tuple[int, int, str]]:
        """(command, value, CONFIG field) for every configured SETA/SETV/SETRA/SETRV."""
        st = self.settings
        out: list[tuple[int, int, str]] = []
        for command, value, sign, fname in (
            (Command.SETA, st.trans_accel_mm_s2, 1, "trans_accel"),
            (Command.SETA, st.trans_decel_mm_s2, -1, "trans_decel"),
            (Command.SETRA, st.rot_accel_deg_s2, 1, "rot_accel"),
            (Command.SETRA, st.rot_decel_deg_s2, -1, "rot_decel"),
            (Command.SETV, st.trans_vel_max_mm_s, 1, "trans_vel_max"),
            (Command.SETRV, st.rot_vel_max_deg_s, 1, "rot_vel_max"),
        ):
            if value is not None:
                out.append((command, sign * int(round(value)), fname))
        return out

    def _check_settings(self, deadline: float) -> tuple[int, tuple[str, ...]]:
        """Check the configured SETA/SETV/SETRA/SETRV (already sent) against a CONFIG packet,
        re-sending the ones the robot did not take, at most ``verify_retries`` rounds.
        Returns (commands re-sent, names never confirmed). Without a CONFIG reply nothing can
        be checked: the settings count as unconfirmed."""
        wanted = self._wanted_settings()
        resent = 0
        pending = wanted
        for round_no in range(self.settings.verify_retries + 1):
            if round_no:
                for command, value, _ in pending:
                    self.send(command, value)
                resent += len(pending)
            cfg = self._ask_config(deadline)
            if cfg is None:
                break
            pending = [w for w in wanted if not _setting_taken(cfg, w[2], abs(w[1]))]
            if not pending:
                return resent, ()
        names: dict[int, str] = {Command.SETA: "SETA", Command.SETRA: "SETRA",
                                 Command.SETV: "SETV", Command.SETRV: "SETRV"}
        return resent, tuple(dict.fromkeys(names[c] for c, _, _ in pending))

    def _ask_config(self, deadline: float) -> ConfigPacket | None:
        """Ask for CONFIG (with a PULSE, so a lockstep robot keeps its cycle going), re-sent
        every ``config_resend_s`` within ``config_window_s``; the packet or None."""
        st = self.settings
        end = min(self.clock() + st.config_window_s, deadline)
        next_send = self.clock()
        while self.clock() < end:
            if self.clock() >= next_send:
                self._write_ending_cycle(encode_command(Command.CONFIG, 1)
                                         + encode_command(Command.PULSE))
                next_send = self.clock() + st.config_resend_s
            _, packet = self._connected_frame(min(next_send, end))
            if isinstance(packet, ConfigPacket):
                return packet
        return None

    def _sip_after(self, sent_at: float, deadline: float) -> Sip | None:
        """The first SIP that surely reflects what was written at robot time ``sent_at``: the
        second SIP after it, or the first one ``_VERIFY_LAG_S`` later on the robot clock. A
        PULSE follows each SIP so a lockstep robot keeps cycling. None when SIPs stopped."""
        st = self.settings
        end = min(self.clock() + max(st.open_timeout_s, 2 * st.pulse_interval_s), deadline)
        seen = 0
        while True:
            frame, packet = self._connected_frame(end)
            if frame is None:
                return None
            if isinstance(packet, Sip):
                seen += 1
                if seen >= 2 or self.robot_clock.sip_s - sent_at >= _VERIFY_LAG_S:
                    return packet
                self.send(Command.PULSE)

    def _check_flags(self, deadline: float) -> tuple[Sip, int, tuple[str, ...]]:
        """Check SONAR and ENABLE against the SIP FLAGS, re-sending what the robot did not take
        (at most ``verify_retries`` times). Returns (last SIP, commands re-sent, commands
        still not confirmed). Raises _TryFailed when the SIPs stopped altogether."""
        st = self.settings
        # A lockstep robot runs one SIP cycle per cycle-ending command (PULSE here). The CONFIG
        # request's PULSE has usually ended this cycle already, with its SIP not read yet; a
        # second PULSE would end the next cycle early or not, as the race with that SIP went.
        if self._pulsed_at_sips != self.counters.sips:
            self.send(Command.PULSE)
        sip = self._sip_after(self._last_write_robot, deadline)
        if sip is None:
            raise _TryFailed("SIPs stopped right after OPEN")
        resent = 0
        for _ in range(st.verify_retries):
            missing = self._missing_flags(sip)
            if not missing:
                return sip, resent, ()
            for command in missing:
                self.send(command, 1)
            self.send(Command.PULSE)
            resent += len(missing)
            nxt = self._sip_after(self._last_write_robot, deadline)
            if nxt is None:
                break  # SIPs stopped: report what is known; the caller's loop will notice
            sip = nxt
        names: dict[int, str] = {Command.SONAR: "SONAR", Command.ENABLE: "ENABLE"}
        return sip, resent, tuple(names[c] for c in self._missing_flags(sip))

    def _missing_flags(self, sip: Sip) -> list[int]:
        st = self.settings
        missing: list[int] = []
        if st.sonar and not sip.flags & FLAG_SONAR_MASK:
            missing.append(Command.SONAR)
        if st.enable_motors and not sip.flags & FLAG_MOTORS:
            missing.append(Command.ENABLE)
        return missing

    # --------------------------------------------------------- running
    def _dispatch(self, frame: Frame) -> object:
        packet = decode_server_packet(frame, handshake=False)
        if isinstance(packet, Sip):
            t_robot = self.robot_clock.on_sip(packet)
            if self.state is not None:
                self.state.update(packet, t_robot)
            self.counters.sips += 1
            self.last_sip_t = self.clock()
        elif isinstance(packet, ConfigPacket):
            self.counters.configs += 1
            self.config = packet
            if packet.sip_cycle:
                self.robot_clock.sip_cycle_s = packet.sip_cycle / 1000.0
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
        if self._write_error is not None:
            exc, self._write_error = self._write_error, None
            raise exc
        if self._pending_sip is not None:
            sip, self._pending_sip = self._pending_sip, None
            return sip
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
                    if self.robot_clock.sip_s - self._last_write_robot >= st.pulse_interval_s:
                        # Nothing written for a pulse interval of robot time: an emulator run
                        # faster than real time would otherwise trip its watchdog first.
                        self.send(Command.PULSE)
                        self.counters.pulses += 1
                    return packet
                continue
            now = self.clock()
            if now - self.last_sip_t > st.sip_timeout_s:
                self.connected = False
                raise LinkLost(f"{self.url}: no SIP for {now - self.last_sip_t:.2f} s")
            if now >= deadline:
                return None

    def drive(self, vel_mm_s: int, rvel_deg_s: int, copies: int = 1) -> None:
        """Send VEL and RVEL together in one write (one cycle's command), ``copies`` times
        over in that write: on a link that garbles bytes each copy is a fresh chance to
        arrive, and a second one that does sets the same speeds."""
        data = encode_command(Command.VEL, int(vel_mm_s))
        data += encode_command(Command.RVEL, int(rvel_deg_s))
        self._write(data * max(1, copies))

    def close(self) -> None:
        """Stop and release the robot: VEL 0, RVEL 0, ENABLE 0, CLOSE; never raises."""
        if self.link is None:
            return
        try:
            if self.connected:
                self.drive(0, 0)
                self.send(Command.ENABLE, 0)
                self.send(Command.CLOSE, 1)
                self.sleep(0.05)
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
