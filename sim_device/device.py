"""The ARCOS server state machine of an emulated Pioneer (ARCOS.md §2.2, §9).

Theory of operation: the device is sans-I/O. ``receive(data)`` feeds client bytes through the
shared :class:`~p2dx_bridge.framing.FrameDecoder`; each valid frame is dispatched through one
table keyed by (state, packet id) during the handshake, and by command number once open. Replies
(sync echoes, SYNC2 strings, CONFIG) are queued; ``sip(now)`` builds the server information
packet of the current cycle. The front end (:mod:`sim_device.serve`) owns the clock and the link.

States: WAIT --SYNC0--> GOT0 --SYNC1--> GOT1 --SYNC2--> READY --OPEN--> OPEN --CLOSE--> WAIT.
Any sync number out of sequence returns to WAIT (GOT0 if it was a SYNC0), as ARCOS does.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from p2dx_bridge.commands import (
    ClientCommand,
    Command,
    MalformedCommand,
    decode_command,
    signed_byte,
    split_two_bytes,
)
from p2dx_bridge.config_packet import ConfigPacket, encode_config
from p2dx_bridge.framing import Frame, FrameDecoder, encode_frame
from p2dx_bridge.params import RobotParams
from p2dx_bridge.sip import (
    FLAG_MOTORS,
    SIP_MOVING,
    SIP_STOPPED,
    SipTail,
    sip_frame,
)
from p2dx_bridge.sync import Sync2Reply
from sim_device.native import sip_values as _sip_values
from sim_device.robot import DiffDriveRobot
from sim_device.sonar import SonarArray

__all__ = ["DeviceState", "DeviceSettings", "ArcosDevice", "Battery", "RESET_NOTICE"]

RESET_NOTICE = encode_frame(0xFF)
_SONAR_ARRAY_FLAGS = 0x0006  # two arrays on a DX: FLAGS bits 1 and 2
_MAX_SONAR_PER_SIP = 32
_INTRA_PACKET_GAP_S = 0.05  # a partial packet older than this (device clock) is abandoned


class DeviceState(enum.Enum):
    """Where the server is in its connection lifecycle."""

    WAIT = "wait"
    GOT0 = "got-sync0"
    GOT1 = "got-sync1"
    READY = "connected"  # SYNC2 answered, waiting for OPEN
    OPEN = "open"


@dataclass(frozen=True, slots=True)
class Battery:
    """An emulated battery (``p2dx sim --battery V0[,DROP_PER_HOUR]``): ``v0`` volts at the
    controller's power-up, dropping linearly by ``drop_v_per_h`` volts per simulated hour of
    the controller's clock (the one uC TIME counts), never below 0 V."""

    v0: float
    drop_v_per_h: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.v0) and self.v0 >= 0.0):
            raise ValueError(f"v0 must be a finite voltage >= 0, got {self.v0}")
        if not (math.isfinite(self.drop_v_per_h) and self.drop_v_per_h >= 0.0):
            raise ValueError(f"drop_v_per_h must be finite and >= 0, got {self.drop_v_per_h}")

    def volts(self, t_s: float) -> float:
        """The voltage ``t_s`` simulated seconds after power-up."""
        return max(0.0, self.v0 - self.drop_v_per_h * t_s / 3600.0)

    def decivolts(self, t_s: float) -> int:
        """The voltage at ``t_s`` in 0.1 V (rounded), clamped to BATTERYX10's 0..65535."""
        return int(round(min(self.volts(t_s) * 10.0, 65535.0)))


@dataclass(frozen=True, slots=True)
class DeviceSettings:
    """What the emulated controller reports about itself (CONFIG, SYNC2)."""

    name: str = "p2dx-sim"
    robot_class: str = "Pioneer"
    subclass: str = "p2dx"
    serial_number: str = "SIM"
    sip_cycle_ms: int = 100
    watchdog_ms: int = 2000
    battery_dv: int = 130  # 0.1 V units, fixed (used while ``battery`` is None)
    battery: Battery | None = None  # a voltage that follows the clock (--battery) instead
    firmware: str = "p2dx-fusion"
    tail: SipTail = SipTail.ARCOS
    # Send uC TIME (newer ARCOS firmware; AMRISim does not): the host's robot clock reads it.
    uc_time: bool = True


@dataclass(slots=True)
class DeviceCounters:
    """Everything the device noticed about its input, for tests and fault reports."""

    commands: int = 0
    malformed: int = 0
    ignored: int = 0
    sips: int = 0
    watchdog_trips: int = 0
    sessions: int = 0
    enable_refused: int = 0  # ENABLE 1 while the motors were held off (button, e-stop)
    by_command: dict[int, int] = field(default_factory=dict)


_Handler = Callable[["ArcosDevice", ClientCommand], None]


class ArcosDevice:
    """One emulated P2DX controller: handshake, command dispatch, watchdog, SIP building."""

    def __init__(
        self,
        params: RobotParams,
        robot: DiffDriveRobot,
        sonar: SonarArray,
        settings: DeviceSettings | None = None,
    ) -> None:
        self.params = params
        self.robot = robot
        self.sonar = sonar
        #: the latest range (mm) each disc reported in a SIP; inf before its first reading
        self.last_ranges_mm: list[float] = [math.inf] * sonar.n_discs
        # the largest raw range a SIP carries: no echo is sent as the sonar's maximum range
        self._max_raw_range = min(0xFFFF, int(round(params.sonar_max_range_mm
                                                    / params.range_conv)))
        self.settings = settings or DeviceSettings()
        self.decoder = FrameDecoder()
        self.state = DeviceState.WAIT
        self.counters = DeviceCounters()
        self._out = bytearray()
        self._last_packet_t = 0.0
        self._last_rx_t = 0.0
        self._watchdog_tripped = False
        self.watchdog_trip_after_s = math.nan
        # Last motion setpoints, re-applied when the watchdog revives (ARCOS.md §2.5).
        self._last_translation: ClientCommand | None = None
        self._last_rotation: ClientCommand | None = None
        self._digout = 0xFF
        self.cycle_commands: list[int] = []  # command numbers seen since the last SIP
        self.motors_locked_out = False  # motors held off (e-stop, MOTORS button): ENABLE ignored

    # ------------------------------------------------------------------ input
    def receive(self, data: bytes, now: float) -> None:
        """Feed raw client bytes received at time ``now`` (s, device clock).

        A half-received packet older than ``_INTRA_PACKET_GAP_S`` is abandoned first (as a
        host does, ARCOS.md 1.6): a corrupted count byte would otherwise swallow the client's
        next packets until the bogus count was filled."""
        if self.decoder.pending and now - self._last_rx_t >= _INTRA_PACKET_GAP_S:
            while self.decoder.pending:
                if not self.decoder.discard_partial():
                    break
                for event in self.decoder.feed(b""):
                    if isinstance(event, Frame):
                        self._on_frame(event, now)
        self._last_rx_t = now
        for event in self.decoder.feed(data):
            if isinstance(event, Frame):
                self._on_frame(event, now)

    def take_output(self) -> bytes:
        """Bytes queued for the client (sync replies, CONFIG) since the last call."""
        out = bytes(self._out)
        self._out.clear()
        return out

    @property
    def is_open(self) -> bool:
        return self.state is DeviceState.OPEN

    def _on_frame(self, frame: Frame, now: float) -> None:
        self._last_packet_t = now
        if self.state is not DeviceState.OPEN:
            self._handshake(frame.packet_id)
            if self.state is not DeviceState.READY or frame.packet_id != Command.OPEN:
                return
        cmd = decode_command(frame)
        if isinstance(cmd, MalformedCommand):
            self.counters.malformed += 1
            return
        command = cmd.command
        if self.state is DeviceState.READY:
            if command == Command.OPEN:
                self._open(now)
            return
        counters = self.counters
        counters.commands += 1
        by_command = counters.by_command
        by_command[command] = by_command.get(command, 0) + 1
        self.cycle_commands.append(command)
        if self._watchdog_tripped:
            self._revive()
        handler = _COMMANDS.get(command)
        if handler is None:
            counters.ignored += 1
            return
        handler(self, cmd)

    # -------------------------------------------------------------- handshake
    def _handshake(self, packet_id: int) -> None:
        nxt = _HANDSHAKE.get((self.state, packet_id))
        if nxt is None:
            # Out-of-sequence sync restarts at SYNC0; non-sync packets are ignored.
            if packet_id in (0, 1, 2) and self.state is not DeviceState.READY:
                self.state = DeviceState.WAIT
            return
        if nxt is DeviceState.GOT0 or nxt is DeviceState.GOT1:
            self._out += encode_frame(packet_id)
        elif nxt is DeviceState.READY and packet_id == 2:
            s = self.settings
            self._out += Sync2Reply(s.name, s.robot_class, s.subclass).encode()
        self.state = nxt

    def _open(self, now: float) -> None:
        self.state = DeviceState.OPEN
        self.counters.sessions += 1
        self.robot.reset_odometry()
        self.robot.motors_enabled = False
        self.robot.stop()
        self.sonar.enabled = True
        self.sonar.reset(now)  # first firing now, not a burst for the idle time
        self.last_ranges_mm = [math.inf] * self.sonar.n_discs
        self.sonar.take_new()
        self._watchdog_tripped = False
        self._last_translation = None
        self._last_rotation = None

    def motors_button(self, on: bool) -> None:
        """The user's MOTORS button (or an e-stop and its release): off stops the wheels and
        keeps ENABLE from working; on enables the motors again."""
        self.motors_locked_out = not on
        self.robot.motors_enabled = on
        if not on:
            self.robot.stop()

    def close(self) -> None:
        """CLOSE: stop motion and sonar, back to the wait state (ARCOS.md §2.2 step 5)."""
        self.robot.motors_enabled = False
        self.robot.stop()
        self.sonar.enabled = False
        self.robot.restore_default_limits()
        self.state = DeviceState.WAIT

    def reset(self) -> bytes:
        """Emulate a controller reset: the 0xFF notice, then the wait state."""
        self.close()
        self.decoder = FrameDecoder()
        return RESET_NOTICE

    # --------------------------------------------------------------- watchdog
    def check_watchdog(self, now: float) -> None:
        """Stop the wheels (keeping session and setpoints) after WATCHDOG ms of silence."""
        if self.state is not DeviceState.OPEN or self._watchdog_tripped:
            return
        if self.settings.watchdog_ms > 0 and now - self._last_packet_t > self.settings.watchdog_ms / 1000:
            self._watchdog_tripped = True
            self.counters.watchdog_trips += 1
            #: silence (simulated s) between the last packet and the trip, for tests and logs
            self.watchdog_trip_after_s = now - self._last_packet_t
            self.robot.stop()

    @property
    def watchdog_tripped(self) -> bool:
        return self._watchdog_tripped

    @property
    def watchdog_armed(self) -> bool:
        """True when silence can still trip the watchdog (enabled and not tripped yet)."""
        return self.settings.watchdog_ms > 0 and not self._watchdog_tripped

    @property
    def last_packet_t(self) -> float:
        """Device time (s) of the last valid packet, from which the watchdog counts."""
        return self._last_packet_t

    def _revive(self) -> None:
        self._watchdog_tripped = False
        for cmd in (self._last_translation, self._last_rotation):
            if cmd is not None:
                handler = _COMMANDS[cmd.command]
                handler(self, cmd)

    # -------------------------------------------------------------- SIP output
    def sip(self, t_s: float = 0.0) -> bytes:
        """The SIP of this cycle, with the sonar readings taken since the previous one;
        ``t_s`` is the controller's clock (s since power-up), sent as uC TIME in ms; a
        :class:`Battery` in the settings gives BATTERY and BATTERYX10 their voltage at ``t_s``."""
        p = self.params
        robot = self.robot
        sonar_on = self.sonar.enabled
        readings = self.sonar.take_new()[:_MAX_SONAR_PER_SIP] if sonar_on else []
        x, y, th = robot.odometry_pose
        left, right = robot.wheel_speeds
        args = (x, y, th, left, right, t_s, p.dist_conv, p.vel_conv, p.diff_conv, p.range_conv,
                self._max_raw_range, readings, self.last_ranges_mm)
        values = _sip_values(*args) if _sip_values is not None else None
        moving, xpos, ypos, thpos, lvel, rvel, rotvel, uc_ms, sonar = (
            values if values is not None else _sip_values_python(*args))
        flags = (FLAG_MOTORS if robot.motors_enabled else 0) | (
            _SONAR_ARRAY_FLAGS if sonar_on else 0)
        stall = (0x0001 if robot.stall_left else 0) | (0x0100 if robot.stall_right else 0)
        settings = self.settings
        if settings.battery is None:
            battery = battery_x10 = settings.battery_dv
        else:  # BATTERYX10 is 16 bits, BATTERY one byte (25.5 V at most)
            battery_x10 = settings.battery.decivolts(t_s)
            battery = battery_x10 if battery_x10 < 0xFF else 0xFF
        # XPOS YPOS THPOS L VEL R VEL BATTERY STALL-AND-BUMPERS CONTROL FLAGS COMPASS: the raw
        # fields straight into the codec's SIP layout (no Sip record: this side computes every
        # value in range, and the layout raises ProtocolError if one is not)
        fixed = (xpos, ypos, thpos, lvel, rvel, battery, stall, 0, flags, 0)
        if self.settings.tail is SipTail.ARCOS:
            # GRIP ANPORT ANALOG DIGIN DIGOUT BATTERYX10 CHARGESTATE ROTVEL FAULTFLAGS LATVEL
            # TEMPERATURE SOC, then uC TIME
            tail: tuple[int, ...] = (0, 0, 0, 0xFF, self._digout, battery_x10, 0, rotvel, 0,
                                     0, -127, 0)
            uc_time = uc_ms if self.settings.uc_time else None
        else:
            tail, uc_time = (0, 0, 0, 0xFF, self._digout), None
        self.counters.sips += 1
        self.cycle_commands.clear()
        return sip_frame(SIP_MOVING if moving else SIP_STOPPED, fixed, sonar, tail, uc_time)

    def config_packet(self) -> bytes:
        """The CONFIG (0x20) reply describing this controller."""
        s, r = self.settings, self.robot
        cfg = ConfigPacket(
            robot_type=s.robot_class,
            subtype=s.subclass,
            serial_number=s.serial_number,
            name=s.name,
            sip_cycle=s.sip_cycle_ms,
            watchdog=s.watchdog_ms,
            rot_vel_top=int(self.params.max_rvel_deg_s),
            trans_vel_top=int(self.params.max_vel_mm_s),
            rot_acc_top=int(self.params.rot_accel_deg_s2) * 3,
            trans_acc_top=int(self.params.trans_accel_mm_s2) * 2,
            pwm_max=400,
            front_sonar=1,
            rear_sonar=1,
            rot_vel_max=int(r.max_rvel_deg_s),
            trans_vel_max=int(r.max_vel_mm_s),
            rot_accel=int(r.rot_accel_deg_s2),
            rot_decel=int(r.rot_decel_deg_s2),
            trans_accel=int(r.trans_accel_mm_s2),
            trans_decel=int(r.trans_decel_mm_s2),
            sonar_cycle=int(round(self.sonar.firing_period_s * 1000)),
            autobaud=0,  # a pty cannot really switch baud: keep ARIA from sending HOSTBAUD
            firmware_version=s.firmware,
        )
        return encode_config(cfg)

    # ----------------------------------------------------------- command table
    def _translation(self, cmd: ClientCommand) -> None:
        self._last_translation = cmd

    def _rotation(self, cmd: ClientCommand) -> None:
        self._last_rotation = cmd


_SipValues = tuple[bool, int, int, int, int, int, int, int, list[tuple[int, int]]]


def _sip_values_python(x: float, y: float, th: float, left: float, right: float, t_s: float,
                       dist_conv: float, vel_conv: float, diff_conv: float, range_conv: float,
                       max_raw: int, readings: list[tuple[int, float]],
                       last_ranges: list[float]) -> _SipValues:
    """The raw values of a SIP: (moving, XPOS, YPOS, THPOS, L VEL, R VEL, ROTVEL, uC TIME,
    [(disc, raw range), ...]) from the odometry pose (mm, mm, rad), the wheel speeds (mm/s),
    the controller's clock (s) and the readings (disc, range mm) since the last SIP, which are
    also written into ``last_ranges`` (by disc). A range past the largest raw range is sent as
    that (no echo). In C when the extension is built (sim_device/_emulator.c), the same values."""
    sonar: list[tuple[int, int]] = []
    for disc, rng in readings:
        last_ranges[disc] = rng
        raw = int(round(rng / range_conv))
        sonar.append((disc, raw if raw < max_raw else max_raw))
    thpos = int(round(th / (2 * math.pi / 4096))) % 4096
    w_deg = math.degrees((right - left) / 2 * diff_conv)
    return (abs(left) > 0.5 or abs(right) > 0.5,
            int(round(x / dist_conv)) & 0xFFFF, int(round(y / dist_conv)) & 0xFFFF,
            thpos if thpos < 2048 else thpos - 4096,
            _clamp16(round(left / vel_conv)), _clamp16(round(right / vel_conv)),
            _clamp16(round(w_deg * 10)), int(round(t_s * 1000.0)) & 0xFFFFFFFF, sonar)


def _clamp16(v: int) -> int:
    """A rounded value clamped to int16."""
    return -32768 if v < -32768 else (32767 if v > 32767 else v)


def _value(cmd: ClientCommand, default: int = 0) -> int:
    return default if cmd.value is None else cmd.value


def _motion_allowed(dev: ArcosDevice) -> bool:
    return dev.robot.motors_enabled and not dev._watchdog_tripped


def _vel(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev._last_translation = cmd
    if dev.robot.motors_enabled and not dev._watchdog_tripped:
        dev.robot.set_velocity(float(cmd.value or 0))


def _move(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev._translation(cmd)
    if _motion_allowed(dev):
        dev.robot.move(float(_value(cmd)))


def _rvel(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev._last_rotation = cmd
    if dev.robot.motors_enabled and not dev._watchdog_tripped:
        dev.robot.set_rot_velocity(float(cmd.value or 0))


def _head(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev._rotation(cmd)
    if _motion_allowed(dev):
        dev.robot.set_heading(float(_value(cmd) % 360))


def _dhead(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev._rotation(cmd)
    if _motion_allowed(dev):
        dev.robot.set_delta_heading(float(_value(cmd)))


def _vel2(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev._translation(cmd)
    dev._last_rotation = None
    if _motion_allowed(dev):
        high, low = split_two_bytes(_value(cmd))
        div = dev.params.vel2_divisor
        dev.robot.set_wheels(float(signed_byte(high) * div), float(signed_byte(low) * div))


def _stop(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev._last_translation = ClientCommand(Command.VEL, 0)
    dev._last_rotation = ClientCommand(Command.RVEL, 0)
    dev.robot.stop()


def _e_stop(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev._last_translation = ClientCommand(Command.VEL, 0)
    dev._last_rotation = ClientCommand(Command.RVEL, 0)
    dev.robot.e_stop()


def _enable(dev: ArcosDevice, cmd: ClientCommand) -> None:
    on = _value(cmd) != 0
    if on and dev.motors_locked_out:
        dev.counters.enable_refused += 1
        return
    dev.robot.motors_enabled = on
    if not on:
        dev.robot.stop()


def _seta(dev: ArcosDevice, cmd: ClientCommand) -> None:
    v = _value(cmd)
    if v > 0:
        dev.robot.trans_accel_mm_s2 = float(v)
    elif v < 0:
        dev.robot.trans_decel_mm_s2 = float(-v)


def _setra(dev: ArcosDevice, cmd: ClientCommand) -> None:
    v = _value(cmd)
    if v > 0:
        dev.robot.rot_accel_deg_s2 = float(v)
    elif v < 0:
        dev.robot.rot_decel_deg_s2 = float(-v)


def _setv(dev: ArcosDevice, cmd: ClientCommand) -> None:
    if _value(cmd) > 0:
        dev.robot.max_vel_mm_s = float(min(_value(cmd), dev.params.max_vel_mm_s))


def _setrv(dev: ArcosDevice, cmd: ClientCommand) -> None:
    if _value(cmd) > 0:
        dev.robot.max_rvel_deg_s = float(min(_value(cmd), dev.params.max_rvel_deg_s))


def _seto(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev.robot.reset_odometry()


def _close(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev.close()


def _config(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev._out += dev.config_packet()


def _sonar(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev.sonar.enabled = _value(cmd, 1) != 0


def _polling(dev: ArcosDevice, cmd: ClientCommand) -> None:
    dev.sonar.set_sequence(cmd.text or b"")


def _digout(dev: ArcosDevice, cmd: ClientCommand) -> None:
    mask, bits = split_two_bytes(_value(cmd))
    dev._digout = (dev._digout & ~mask & 0xFF) | (bits & mask)


def _pulse(dev: ArcosDevice, cmd: ClientCommand) -> None:
    """PULSE only feeds the watchdog, which every valid packet already did."""


_COMMANDS: dict[int, _Handler] = {
    Command.PULSE: _pulse,
    Command.OPEN: _pulse,  # already open: nothing to start
    Command.CLOSE: _close,
    Command.POLLING: _polling,
    Command.ENABLE: _enable,
    Command.SETA: _seta,
    Command.SETV: _setv,
    Command.SETO: _seto,
    Command.MOVE: _move,
    Command.ROTATE: _rvel,
    Command.SETRV: _setrv,
    Command.VEL: _vel,
    Command.HEAD: _head,
    Command.DHEAD: _dhead,
    Command.CONFIG: _config,
    Command.RVEL: _rvel,
    Command.SETRA: _setra,
    Command.SONAR: _sonar,
    Command.STOP: _stop,
    Command.DIGOUT: _digout,
    Command.VEL2: _vel2,
    Command.E_STOP: _e_stop,
    Command.QSTOP: _e_stop,
}

_HANDSHAKE: dict[tuple[DeviceState, int], DeviceState] = {
    (DeviceState.WAIT, 0): DeviceState.GOT0,
    (DeviceState.GOT0, 0): DeviceState.GOT0,
    (DeviceState.GOT0, 1): DeviceState.GOT1,
    (DeviceState.GOT1, 0): DeviceState.GOT0,
    (DeviceState.GOT1, 2): DeviceState.READY,
    (DeviceState.READY, 0): DeviceState.GOT0,
    (DeviceState.READY, 1): DeviceState.READY,  # OPEN, handled after the table
    (DeviceState.READY, 2): DeviceState.WAIT,  # CLOSE before OPEN
}
