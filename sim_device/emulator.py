"""One emulated robot in simulated time: world, body, sonar and the ARCOS device together.

Nothing here touches a file descriptor; :mod:`sim_device.serve` moves the bytes and owns the
wall clock. Times are simulated seconds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from p2dx_bridge.params import RobotParams, params_for
from p2dx_maps.world import World
from p2dx_maps.worlds import load_world
from sim_device.device import ArcosDevice, Battery, DeviceSettings
from sim_device.faults import FaultInjector, FaultSettings
from sim_device.native import event_steps as _c_event_steps
from sim_device.robot import DiffDriveRobot, OdometryError
from sim_device.sonar import SonarArray

__all__ = ["EmulatorSettings", "Emulator", "SonarObserver", "STEPPINGS"]

#: (t s, true pose (mm, mm, rad), [(disc, range mm), ...]) of each sonar firing, as cast
SonarObserver = Callable[[float, tuple[float, float, float], list[tuple[int, float]]], None]

# Commands that end a client's cycle: in lockstep the emulator advances once one has arrived.
LOCKSTEP_TERMINATORS = frozenset({21, 32, 9, 12, 13, 0})  # RVEL VEL2 ROTATE HEAD DHEAD PULSE

STEPPINGS = ("block", "reference")
"""How a session advances the physics: in blocks between events, or step by step."""


@dataclass(frozen=True, slots=True)
class EmulatorSettings:
    """Everything that defines a reproducible emulated run."""

    world: str = "office"
    pose: tuple[float, float, float] | None = None  # mm, mm, deg; None = the world's start
    model: str = "p2dx"
    seed: int = 0
    physics_dt_s: float = 0.01
    sip_period_s: float = 0.1
    sonar_model: str = "single"  # "single" (one ray per disc, as AMRISim) or "closest" (cone)
    sonar_noise_mm: float = 0.0
    sonar_specular_prob: float = 0.0
    sonar_throwaway_prob: float = 0.0  # closest only: AMRISim-style dropout probability
    sonar_throwaway_thresh_mm: float = 400.0  # closest only: cone spread that allows a dropout
    odometry_error: float = 0.0  # relative random wheel error (std), 0 = exact odometry
    # systematic odometry error: measured/true travel of the left and right wheels and
    # measured/true track (--odometry-bias LEFT,RIGHT,TRACK); (1, 1, 1) = none
    odometry_bias: tuple[float, float, float] = (1.0, 1.0, 1.0)
    # the kidnap: at this many simulated s after the first OPEN (0 = never) the body is moved
    # to kidnap_to (x mm, y mm, heading deg) without the odometry seeing it
    kidnap_at_s: float = 0.0
    kidnap_to: tuple[float, float, float] | None = None
    angular_dynamics: bool = True
    faults: FaultSettings = field(default_factory=FaultSettings)
    name: str = "p2dx-sim"
    uc_time: bool = True  # SIPs carry uC TIME (the simulated clock, ms): the host's robot clock
    # the battery's voltage on that clock (--battery); None = the fixed 13.0 V of DeviceSettings
    battery: Battery | None = None
    # "block": the steps between two events in one go (EmulatorSession.run_steps);
    # "reference": every physics step on its own, as before blocks (tests, the bench's row)
    stepping: str = "block"


class Emulator:
    """World + robot + sonar + ARCOS device, advanced in fixed physics steps."""

    def __init__(self, settings: EmulatorSettings, truth: IO[str] | None = None) -> None:
        if settings.stepping not in STEPPINGS:
            raise ValueError(f"stepping must be one of {', '.join(STEPPINGS)}, "
                             f"got {settings.stepping!r}")
        _check_odometry(settings)
        self.settings = settings
        self.params: RobotParams = params_for(settings.model)
        self.world: World = load_world(settings.world)
        self.world.prepare()  # a large map's index now, not in the middle of the first cycle
        rng = np.random.default_rng(settings.seed)
        if settings.pose is not None:
            x, y, th_deg = settings.pose
            start = (x, y, math.radians(th_deg))
        else:
            start = self.world.start
        self.robot = DiffDriveRobot(
            pose=start,
            radius_mm=self.params.radius_mm,
            max_vel_mm_s=self.params.max_vel_mm_s,
            max_rvel_deg_s=self.params.max_rvel_deg_s,
            angular_dynamics=settings.angular_dynamics,
            odometry_error=OdometryError(*settings.odometry_bias),
            odometry_noise=settings.odometry_error,
            rng=np.random.default_rng(settings.seed + 1),
        )
        poses = [(p.x_mm, p.y_mm, p.th_deg) for p in self.params.sonar_poses]
        self.sonar = SonarArray(
            poses,
            min_range_mm=self.params.sonar_min_range_mm,
            max_range_mm=self.params.sonar_max_range_mm,
            noise_std_mm=settings.sonar_noise_mm,
            specular_miss_prob=settings.sonar_specular_prob,
            rng=rng,
            model=settings.sonar_model,
            throwaway_prob=settings.sonar_throwaway_prob,
            throwaway_thresh_mm=settings.sonar_throwaway_thresh_mm,
        )
        self.device = ArcosDevice(
            self.params,
            self.robot,
            self.sonar,
            DeviceSettings(name=settings.name, subclass=self.params.subtype, uc_time=settings.uc_time,
                           battery=settings.battery),
        )
        self.faults = FaultInjector(settings.faults, settings.seed)
        self.t = 0.0
        self.session_t = 0.0
        self._next_sip = 0.0
        self._first_open_t: float | None = None  # simulated time (s) of the first OPEN
        self._truth = truth
        self._collisions_seen = 0
        self._motors_off_done = False  # button faults happen once per run, like close/reset
        self._motors_on_done = False
        self._jam_done = False
        self._jam_until: float | None = None  # session time the jam ends (inf = never)
        self._kidnapped = settings.kidnap_at_s <= 0.0  # done, or never asked for
        self.kidnaps = 0
        # Observer of the sonar as cast: (t, true pose, [(disc, range mm), ...]); must be quick.
        self.on_sonar: SonarObserver | None = None

    def step(self) -> None:
        """Advance physics and sonar by one physics step."""
        dt = self.settings.physics_dt_s
        self.robot.advance(dt, self.world)
        self.t += dt
        if self.device.is_open:
            self.session_t += dt
            readings = self.sonar.advance(self.t, self.robot.true_pose, self.world)
            if readings and self.on_sonar is not None:
                self.on_sonar(self.t, self.robot.true_pose, readings)
            self._body_faults()
            self._kidnap()
        self.device.check_watchdog(self.t)

    def advance_block(self, max_steps: int, horizon_session_s: float = math.inf) -> int:
        """Up to ``max_steps`` physics steps in one go, the same as that many :meth:`step`
        calls; returns how many ran. The block ends early after the step at which something
        happens: a SIP falls due (:meth:`sip_due` is then True), the watchdog trips, a body
        fault acts, or the session clock reaches ``horizon_session_s`` (s after OPEN, the
        caller's own next fault). The commands are constant within a block, so the robot
        runs it in one call (:meth:`DiffDriveRobot.advance_steps`) and the sonar casts only
        the rays that fire, each at the pose of its firing step. Needs an open session."""
        if not self.device.is_open or max_steps <= 0:
            return 0
        dt = self.settings.physics_dt_s
        body_faults = self.faults.body_faults
        horizon = (min(horizon_session_s, self._next_body_fault_s()) if body_faults
                   else horizon_session_s)
        if not self._kidnapped:
            horizon = min(horizon, self._kidnap_session_s())
        dev = self.device
        watchdog_s = dev.settings.watchdog_ms / 1000 if dev.watchdog_armed else math.inf
        # the clocks accumulated as step() does, up to the first event
        n, t, st = _event_steps(self.t, self.session_t, dt, max_steps, self._next_sip, horizon,
                                dev.last_packet_t, watchdog_s)
        poses = self.robot.advance_steps(n, dt, self.world)
        fired = self.sonar.advance_steps(self.t, dt, poses, self.world)
        if self.on_sonar is not None:
            for t_k, pose, readings in fired:
                self.on_sonar(t_k, pose, readings)
        self.t, self.session_t = t, st
        if body_faults:
            self._body_faults()
        if not self._kidnapped:
            self._kidnap()
        dev.check_watchdog(t)
        return n

    def _kidnap_session_s(self) -> float:
        """The session time (s after this OPEN) at which the kidnap falls due."""
        since_first = self.t - (self._first_open_t if self._first_open_t is not None else self.t)
        return self.session_t + (self.settings.kidnap_at_s - since_first)

    def _kidnap(self) -> None:
        """Move the body to ``kidnap_to`` once ``kidnap_at_s`` s have passed since the first
        OPEN; the odometry goes on as if nothing happened."""
        to = self.settings.kidnap_to
        if self._kidnapped or to is None or self._first_open_t is None:
            return
        if self.t - self._first_open_t + 1e-9 < self.settings.kidnap_at_s:
            return
        self._kidnapped = True
        self.kidnap((to[0], to[1], math.radians(to[2])))

    def kidnap(self, pose: tuple[float, float, float]) -> None:
        """Put the body at ``pose`` (x mm, y mm, heading rad in the world frame) now, the
        odometry none the wiser; counted in ``kidnaps``."""
        self.kidnaps += 1
        self.robot.place(pose)

    def _next_body_fault_s(self) -> float:
        """Session time (s) of the next MOTORS button or wheel jam event; inf when none."""
        f = self.faults.settings
        due = math.inf
        if f.motors_off_at_s > 0 and not self._motors_off_done:
            due = f.motors_off_at_s
        if f.motors_on_at_s > 0 and self._motors_off_done and not self._motors_on_done:
            due = min(due, f.motors_on_at_s)
        if f.jam_at_s > 0 and not self._jam_done:
            due = min(due, f.jam_at_s)
        if self._jam_until is not None:
            due = min(due, self._jam_until)
        return due

    def _body_faults(self) -> None:
        """MOTORS button and wheel jam faults, by session time (s after OPEN), once per run."""
        f = self.faults.settings
        st = self.session_t
        c = self.faults.counters
        if f.motors_off_at_s > 0 and not self._motors_off_done and st >= f.motors_off_at_s:
            self._motors_off_done = True
            c.motors_off += 1
            self.device.motors_button(False)
        if (f.motors_on_at_s > 0 and self._motors_off_done and not self._motors_on_done
                and st >= f.motors_on_at_s):
            self._motors_on_done = True
            c.motors_on += 1
            self.device.motors_button(True)
        if f.jam_at_s > 0 and not self._jam_done and st >= f.jam_at_s:
            self._jam_done = True
            c.jams += 1
            self._jam_until = st + f.jam_for_s if f.jam_for_s > 0 else math.inf
            self.robot.jam_forward = True
        if self._jam_until is not None and st >= self._jam_until:
            self._jam_until = None
            self.robot.jam_forward = False

    def sip_due(self) -> bool:
        """True when the SIP cycle elapsed (call after :meth:`step`)."""
        if self.t + 1e-9 < self._next_sip:
            return False
        self._next_sip += self.settings.sip_period_s
        return True

    def sip_bytes(self) -> bytes | None:
        """The SIP to send now (possibly faulted), or None while closed/dropped/stalled."""
        if not self.device.is_open:
            return None
        # uC TIME counts from the first OPEN: before it the emulator idles on the wall clock,
        # and starting there keeps a lockstep run's bytes the same from one run to the next.
        sip = self.device.sip(self.t - (self._first_open_t or 0.0))
        self.write_truth()
        faults = self.faults
        if faults.sip_faults and (faults.stalled(self.session_t) or faults.drop_sip()):
            return None
        return sip

    def on_open(self) -> None:
        """Called when a session opens: session clock restarts, SIPs phase from now."""
        self.session_t = 0.0
        self._next_sip = self.t + self.settings.sip_period_s
        if self._first_open_t is None:
            self._first_open_t = self.t

    def write_truth(self) -> None:
        """One JSON line of ground truth per SIP cycle, if a truth file was given."""
        if self._truth is None:
            return
        robot = self.robot
        x, y, th = robot.true_pose
        t = round(self.t, 6)
        clearance = robot.clearance_mm(self.world)
        # the least range among the latest reading of every disc (null = no echo yet)
        least = min(self.device.last_ranges_mm, default=math.inf)
        # the line json.dumps gives for the record {"t": ..., ..., "sonar_min_mm": ...}, written
        # directly: the same bytes at a third of the cost (json writes a finite float as its
        # repr, bools as true/false, None as null)
        flags = (robot.collisions, _JSON_BOOL[robot.in_contact],
                 _JSON_BOOL[bool(robot.stall_left or robot.stall_right)])
        if math.isfinite(t + x + y + th + clearance + least):
            line = _TRUTH_FINITE % (t, x, y, th, *flags, round(clearance, 1), round(least, 1))
        else:
            line = _TRUTH_LINE % (_json_number(t), _json_number(x), _json_number(y),
                                  _json_number(th), *flags, _json_rounded(clearance),
                                  _json_rounded(least))
        self._truth.write(line)

    def close_truth(self) -> None:
        if self._truth is not None:
            self._truth.flush()


def _check_odometry(settings: EmulatorSettings) -> None:
    """ValueError naming the field when the odometry bias or the kidnap cannot be used."""
    bias = settings.odometry_bias
    if len(bias) != 3 or not all(math.isfinite(v) and 0.5 <= v <= 2.0 for v in bias):
        raise ValueError(f"odometry_bias: three factors within 0.5..2 (left, right, track), "
                         f"got {bias!r}")
    if not (math.isfinite(settings.kidnap_at_s) and settings.kidnap_at_s >= 0.0):
        raise ValueError(f"kidnap_at_s must be a finite number >= 0, got {settings.kidnap_at_s}")
    if (settings.kidnap_at_s > 0.0) != (settings.kidnap_to is not None):
        raise ValueError("kidnap_at_s and kidnap_to go together: give both or neither")


def _event_steps_py(t: float, session_t: float, dt: float, max_steps: int, next_sip: float,
                    horizon: float, quiet_from: float, watchdog_s: float
                    ) -> tuple[int, float, float]:
    """(steps, t, session_t): both clocks advanced by dt, step by step, up to ``max_steps``,
    stopping after the step at which a SIP falls due, the session clock reaches ``horizon``
    or the silence since ``quiet_from`` exceeds ``watchdog_s`` (all s)."""
    n = 0
    while n < max_steps:
        t += dt
        session_t += dt
        n += 1
        if t + 1e-9 >= next_sip or session_t >= horizon or t - quiet_from > watchdog_s:
            break
    return n, t, session_t


TRUTH_KEYS = ("t", "x_mm", "y_mm", "th_rad", "collisions", "in_contact", "stall",
              "clearance_mm", "sonar_min_mm")
"""The keys of a ground-truth row, in the order they are written."""

_TRUTH_LINE = "{" + ", ".join(f'"{k}": %s' for k in TRUTH_KEYS) + "}\n"
# the same with every number finite: floats as %r (their repr), the three flags as %s
_TRUTH_FINITE = _TRUTH_LINE % ("%r", "%r", "%r", "%r", "%s", "%s", "%s", "%r", "%r")
_JSON_BOOL = {False: "false", True: "true"}


def _json_number(value: float) -> str:
    """``value`` as json.dumps writes a float (repr, or its names for inf and nan)."""
    if math.isfinite(value):
        return repr(value)
    return "NaN" if value != value else ("Infinity" if value > 0 else "-Infinity")


def _json_rounded(value: float) -> str:
    """A distance (mm) rounded to 0.1 mm as json.dumps writes it; null when not finite."""
    return repr(round(value, 1)) if math.isfinite(value) else "null"


_event_steps: Callable[[float, float, float, int, float, float, float, float],
                       tuple[int, float, float]]
_event_steps = _c_event_steps if _c_event_steps is not None else _event_steps_py


def open_truth(path: str | None) -> IO[str] | None:
    """Open the ground-truth JSON-lines file, or None."""
    if not path:
        return None
    return Path(path).open("w", encoding="utf-8")
