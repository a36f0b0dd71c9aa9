"""`p2dx serve`'s loop: one robot, connected until stopped, reconnecting forever.

Theory of operation. One thread owns the driver. While the link is up, every SIP gets exactly
one command, chosen by the mode: ``idle`` (VEL 0, RVEL 0), ``teleop`` (the streamed speeds
under the deadman and the sonar limiter) or ``navigate`` (one cycle of the goal's mission: a
:class:`~fusion_runtime.loop.ControlLoop` driven a SIP at a time). Requests from clients
arrive through ``inputs`` (a callable draining a thread-safe inbox): teleop speeds are taken
before the command, everything else (goals, cancel, motors) after it, so planning a route
never delays a SIP's command. When the link goes, the goal ends ``link_lost``, the robot is
left to stop (the driver closes the link with VEL 0, ENABLE 0, CLOSE where it can) and the
service tries again with capped backoff, answering requests all the while.

Clocks: the deadman and the reconnect backoff run on the host's monotonic clock (they watch a
client and a cable, which live on the host); a goal's watchdogs and timeout run on the robot
clock (they watch the robot's motion, in robot time also when an emulator runs faster); the
motors request counts SIPs. Published times are service seconds: the robot clock since the
first connect.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from fusion_runtime.config import Config, config_to_dict
from fusion_runtime.envelope import map_envelope
from fusion_runtime.fusion.core import FusionCore
from fusion_runtime.gc_pacer import CollectorPacer
from fusion_runtime.loop import ControlLoop, RunResult, state_sample, to_world
from fusion_runtime.map_mission import MapMissionError, place_goal, plan_route, route_planner
from fusion_runtime.mapping import replanner_for
from fusion_runtime.mission import driver_settings, fusion_cycle_info
from fusion_runtime.poses import compose
from fusion_runtime.records import (
    CancelRequest,
    CmdVelRequest,
    CommandSample,
    Dropping,
    HealthSample,
    InitialPoseRequest,
    MotorsRequest,
    NavGoalRequest,
    NavResultSample,
    PoseCorrector,
    RequestSource,
    ServiceRequest,
)
from fusion_runtime.report.run_folder import MetricsListener, RunFolderWriter
from fusion_runtime.service.events import EventLog
from fusion_runtime.service.frame import SessionFrame
from fusion_runtime.service.goals import ActiveGoal, GoalBook
from fusion_runtime.service.motors import MotorsSwitch
from fusion_runtime.service.teleop import Teleop
from p2dx_bridge.commands import Command
from p2dx_bridge.driver import Driver, DriverSettings
from p2dx_bridge.errors import ConnectError, LinkLost, TransportError
from p2dx_bridge.params import RobotParams
from p2dx_maps.route import RoutePlanner
from p2dx_maps.world import World

__all__ = ["RobotService", "battery_level"]

_SIGHT_MM = 5000.0  # echoes the teleop limiter considers (the sonar's reach)
_SIP_PERIOD_S = 0.1  # a command takes effect up to one SIP cycle after its echoes (s)
_WAIT_SLICE_S = 0.1  # while the link is down: answer requests and publish this often (host s)
_BATTERY_WARN_V = 11.75  # p2os's thresholds
_BATTERY_ERROR_V = 11.0


def battery_level(volts: float) -> str:
    """``ok``, ``warning`` (below 11.75 V), ``error`` (below 11.0 V) or ``unknown`` (no SIP
    yet, or the robot reports 0 V)."""
    if not volts > 0.0:
        return "unknown"
    if volts < _BATTERY_ERROR_V:
        return "error"
    if volts < _BATTERY_WARN_V:
        return "warning"
    return "ok"


class _GoalTap:
    """Hands a goal's state, cycle, command and grid records on to the service's listeners
    (its health and link events are the service's own)."""

    def __init__(self, listeners: Sequence[Any]) -> None:
        self._state = _hooks(listeners, "on_state")
        self._cycle = _hooks(listeners, "on_cycle")
        self._command = _hooks(listeners, "on_command")
        self._grid = _hooks(listeners, "on_grid")

    def on_state(self, sample: Any) -> None:
        for fn in self._state:
            fn(sample)

    def on_cycle(self, record: Any) -> None:
        for fn in self._cycle:
            fn(record)

    def on_command(self, sample: Any) -> None:
        for fn in self._command:
            fn(sample)

    def on_grid(self, sample: Any) -> None:
        for fn in self._grid:
            fn(sample)


def _hooks(listeners: Sequence[Any], name: str) -> list[Any]:
    """The listeners' bound methods called ``name`` (listeners may lack it)."""
    return [f for f in (getattr(x, name, None) for x in listeners) if f]


class RobotService:
    """The robot service. ``run`` returns when :meth:`stop` is called or on Ctrl-C/SIGTERM
    (KeyboardInterrupt), with the robot stopped and the link closed.

    Args:
        port: the robot's link (device path, pty, ``socket://HOST:PORT``).
        cfg: the configuration (``teleop`` and ``service`` sections besides the mission's).
        world, map_path: the map the service works in (goals to places, routes), or None.
        start: the robot's pose at the first connect in the service's frame (mm, mm, rad).
        runs_dir: a run folder per goal and ``events.jsonl`` go here (None: nothing written).
        listeners: loop listeners (telemetry, views), also told of feedback and results.
        inputs: drains the requests received since the last call.
        log: one line for the operator (stderr by default).
    """

    def __init__(self, port: str, cfg: Config, *, world: World | None = None,
                 map_path: Path | None = None,
                 start: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 runs_dir: Path | None = None, listeners: Sequence[Any] = (),
                 sources: Sequence[RequestSource] = (),
                 telemetry: Dropping | None = None, ros: Dropping | None = None,
                 make_driver: Callable[[str, DriverSettings], Driver] | None = None,
                 make_localizer: Callable[[RobotParams], PoseCorrector] | None = None,
                 log: Callable[[str], None] | None = None,
                 host_clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.port = port
        self.cfg = cfg
        self.robot = cfg.robot.name
        self.world = world
        self.map_path = map_path
        self.frame = SessionFrame(start, "map" if world is not None else "odometry")
        self.runs_dir = runs_dir
        self.listeners = list(listeners)
        self._tap = _GoalTap(self.listeners)
        self._hooks = {name: _hooks(self.listeners, name)
                       for name in ("on_state", "on_command", "on_health", "on_connected",
                                    "on_disconnected", "on_nav_feedback", "on_nav_result")}
        self.sources = list(sources)
        self.telemetry = telemetry
        self.ros = ros
        self.driver = (make_driver or Driver)(port, driver_settings(cfg))
        # built at the first connect, when the robot's sonar ring is known; fed after every
        # cycle's command in every mode, so the pose stays localized between goals
        self._make_localizer = make_localizer
        self.localizer: PoseCorrector | None = None
        # the origin dead reckoning alone would have (reconnects move it, corrections not)
        self.odometry_origin = start
        self._odometry_pose_lost: tuple[float, float, float] | None = None
        self._log = log or (lambda line: print(line, file=sys.stderr, flush=True))
        self.clock = host_clock
        self.sleep = sleep
        self.events = EventLog(runs_dir / "events.jsonl" if runs_dir is not None else None)
        self.teleop = Teleop(cfg.teleop)
        self.motors = MotorsSwitch(self.robot, cfg.service.motors_tries,
                                   cfg.service.motors_sips_per_try, cfg.link.enable_motors)
        self.book = GoalBook(cfg.service.results_kept)
        self.goal: ActiveGoal | None = None
        self._planner: RoutePlanner | None = None  # the map's, built at the first goal
        self.mode = "idle"
        self._stopping = False
        self._collector = CollectorPacer()
        self._started = host_clock()
        self._connected_at = math.nan
        self._t0: float | None = None  # robot clock at the first connect (s)
        self._tries = 0  # connect tries since the link went
        self._delay = cfg.service.reconnect_min_s
        self._next_try = host_clock()
        self.reconnects = 0
        self.last_error = ""
        self._holding = False
        self._compute = deque[float](maxlen=2000)
        # called with (mode, SIP -> command s) after each cycle's command (a benchmark)
        self.on_compute: Callable[[str, float], None] | None = None
        self._sip_times: deque[float] = deque(maxlen=20)
        self._next_health = -math.inf
        self._next_down_health = -math.inf  # host s: health while the link is down
        self.cycles = 0
        self.late_cycles = 0  # cycles whose command came after loop.cycle_deadline_s

    # ------------------------------------------------------------ the outside
    def add_source(self, source: RequestSource) -> None:
        """Take requests from ``source`` too (one built after the service, on its readers)."""
        self.sources.append(source)

    def _poll(self) -> list[ServiceRequest]:
        """Every source's requests since the last call, source by source."""
        if len(self.sources) == 1:
            return self.sources[0].poll()
        out: list[ServiceRequest] = []
        for source in self.sources:
            out += source.poll()
        return out

    def _rejected(self) -> int:
        """Inputs the sources refused before the loop saw them."""
        return sum(source.rejected_total for source in self.sources)

    def stop(self) -> None:
        """Ask ``run`` to return after the current SIP (thread-safe: one assignment)."""
        self._stopping = True

    @property
    def link_up(self) -> bool:
        """Whether the robot is connected."""
        return self.driver.connected

    def t(self) -> float:
        """Service time (s): the robot clock since the first connect (0 before it)."""
        if self._t0 is None:
            return 0.0
        return self.driver.robot_clock.now() - self._t0

    def status(self) -> dict[str, Any]:
        """The status query's answer (any thread; reads only)."""
        st = self.driver.state if self.link_up else None
        pose = self.frame.pose(st) if st is not None else (None, None, None)
        now = self.clock()
        return {
            "robot": self.robot, "link": "connected" if self.link_up else "lost",
            "mode": self.mode, "frame": self.frame.name, "uptime_s": now - self._started,
            "connected_s": now - self._connected_at if self.link_up else 0.0,
            "x_mm": pose[0], "y_mm": pose[1], "th_rad": pose[2],
            "battery_v": st.battery_v if st is not None else None,
            "battery": battery_level(st.battery_v) if st is not None else "unknown",
            "motors_enabled": bool(st.motors_enabled) if st is not None else None,
            "active_goal": self.goal.goal_id if self.goal is not None else None,
            "unobserved_mm": self.frame.unobserved_mm,
            "counters": {
                "connects": self.frame.connects, "reconnects": self.reconnects,
                "link_tries": self._tries, "goals_accepted": self.book.accepted,
                "goals_refused": self.book.refused, "outcomes": dict(self.book.outcomes),
                "teleop_commands": self.teleop.commands, "teleop_limited": self.teleop.limited,
                "deadman_stops": self.teleop.deadman_stops, "motors_refused": self.motors.refused,
                "sips": self.driver.sips_total, "checksum_errors": self.driver.bad_checksum_total,
                "cycles": self.cycles, "events": self.events.count,
                "telemetry_dropped": _dropped(self.telemetry),
                "rejected_inputs": self._rejected(),
            },
        }

    def result(self, goal_id: str) -> NavResultSample | None:
        """The result of an ended goal (any thread)."""
        return self.book.result(goal_id)

    # ------------------------------------------------------------ the loop
    def run(self) -> None:
        """Serve until :meth:`stop` or Ctrl-C/SIGTERM; the robot is always stopped at the end."""
        self._collector.start()
        try:
            while not self._stopping:
                if self.driver.connected:
                    self._serve_sip()
                else:
                    self._wait_or_connect()
        except KeyboardInterrupt:
            pass
        finally:
            self._collector.stop()
            self._shutdown()

    def _emit(self, name: str, arg: Any) -> None:
        for fn in self._hooks[name]:
            fn(arg) if arg is not None else fn()

    def _wait_or_connect(self) -> None:
        now = self.clock()
        if now < self._next_try:
            self._answer_while_down()
            self._health_while_down(now)
            self.sleep(min(_WAIT_SLICE_S, self._next_try - now))
            return
        self._tries += 1
        self.driver.settings = replace(self.driver.settings, enable_motors=self.motors.wanted)
        try:
            self.driver.close()
            self.driver.open()
            self.driver.connect()
        except (ConnectError, TransportError, OSError) as exc:
            self.driver.close()
            self.last_error = str(exc)
            delay = self._delay
            self._delay = min(self.cfg.service.reconnect_max_s, self._delay * 2.0)
            self._next_try = self.clock() + delay
            self._log(f"p2dx serve: connect try {self._tries} to {self.port} failed: {exc}; "
                      f"next try in {delay:g} s")
            self.events.write(self.t(), "connect_failed", tries=self._tries, error=str(exc),
                              next_try_s=delay)
            self._health_while_down(self.clock(), force=True)
            return
        self._on_connected()

    def _on_connected(self) -> None:
        first = self.frame.connects == 0
        info = self.driver.info
        # No stop lag: on a link in real time a controller's close comes right after the
        # last SIP it sent (loop.stop_lag_s is what the batch link loses: a SIP and a cycle)
        self.frame.connected(info is not None and info.found_open,
                             self.driver.robot_clock.sip_s, 0.0)
        st = self.driver.state
        if self.localizer is None and self._make_localizer is not None and self.driver.info:
            self.localizer = self._make_localizer(self.driver.info.params)
        elif self.localizer is not None and st is not None:
            self.localizer.odometry_restarted(self.frame.origin, st, self.frame.unobserved_mm)
        if self._odometry_pose_lost is not None:
            self.odometry_origin = compose(self._odometry_pose_lost, self.frame.estimated_gap)
            self._odometry_pose_lost = None
        if self._t0 is None:
            self._t0 = self.driver.robot_clock.sip_s
        if not first:
            self.reconnects += 1
        self._poses = [(p.x_mm, p.y_mm, p.th_deg) for p in info.params.sonar_poses] if info else []
        self._connected_at = self.clock()
        self._delay = self.cfg.service.reconnect_min_s
        name = f"{info.name} ({info.robot_class} {info.subclass})" if info else "robot"
        x, y, th = self.frame.origin
        self._log(f"p2dx serve: connected to {name} on {self.port} after {self._tries} "
                  f"tr{'y' if self._tries == 1 else 'ies'}; pose ({x / 1000:.3f}, "
                  f"{y / 1000:.3f}, {math.degrees(th):.1f}) in the {self.frame.name} frame"
                  + ("" if first else f", {self.frame.unobserved_mm:.0f} mm unobserved so far"))
        self.events.write(self.t(), "connected", tries=self._tries, reconnect=not first,
                          origin=[x, y, th], unobserved_mm=self.frame.unobserved_mm)
        self._tries = 0
        self.last_error = ""
        self._set_mode("idle", "connected")
        self._emit("on_connected", None)
        self._next_health = -math.inf

    def _on_lost(self, exc: Exception) -> None:
        st = self.driver.state
        if st is not None:
            self._odometry_pose_lost = to_world(st, self.odometry_origin)
        if self.goal is not None:
            result = self.goal.loop.link_lost(exc)  # without resume: always a result
            assert result is not None
            self._end_goal(result)
        self.motors.cancel(f"link lost: {exc}")
        if self.mode == "teleop":
            self.teleop.expire()
        self._set_mode("idle", "link lost")
        cfg = self.driver.config
        watchdog_s = (cfg.watchdog if cfg is not None else 2000) / 1000.0
        sc = self.cfg.service
        closed = (sc.lost_decel_mm_s2, sc.lost_rot_decel_deg_s2)
        rates = (self._decel(), self._rot_decel())
        self.frame.lost(st, self.driver.robot_clock.sip_s, watchdog_s, rates, closed,
                        (min(closed[0], rates[0]), min(closed[1], rates[1])))
        self.last_error = str(exc)
        self._emit("on_disconnected", None)
        self.driver.close()
        self._log(f"p2dx serve: link lost: {exc}; the robot may have moved up to "
                  f"{self.frame.unobserved_mm:.0f} mm unobserved; reconnecting")
        self.events.write(self.t(), "link_lost", error=str(exc),
                          unobserved_mm=self.frame.unobserved_mm)
        self._tries = 0
        self._delay = self.cfg.service.reconnect_min_s
        self._next_try = self.clock()
        self._health_while_down(self.clock(), force=True)

    def _serve_sip(self) -> None:
        try:
            sip = self.driver.wait_sip(self.cfg.loop.stale_after_s)
        except (LinkLost, TransportError) as exc:
            self._on_lost(exc)
            return
        t_sip = self.clock()
        requests = self._poll()
        later: list[ServiceRequest] = []
        for req in requests:
            if isinstance(req, CmdVelRequest):
                self._take_teleop(req)
            else:
                later.append(req)
        st = self.driver.state
        assert st is not None
        fresh = sip is not None
        t = self.t()
        if self.goal is not None:
            goal = self.goal
            cycles = goal.loop.cycles
            result = goal.loop.step(fresh)
            if goal.loop.cycles > cycles:
                self._record_compute(goal.loop.last_compute_s)
            if result is not None:
                self._end_goal(result)
            elif fresh:
                self._emit("on_nav_feedback", goal.feedback(t))
        elif fresh:
            self._holding = False
            vel, rvel = self._manual_command(st)
            self.driver.drive(vel, rvel)
            self._record_compute(self.clock() - t_sip)
            sample = state_sample(st, t, self.frame.origin, self.mode, self.frame.name,
                                  self.localizer, self.odometry_origin)
            self._emit("on_state", sample)
            if self.mode == "teleop":
                self._emit("on_command", CommandSample(t=t, cycle=self.cycles, vel_mm_s=vel,
                                                       rvel_deg_s=rvel))
        elif not self._holding:
            self.driver.drive(0, 0)  # the SIP stream is late: hold still
            self._holding = True
        if fresh and self.localizer is not None:
            # after this cycle's command: a correction moves the frame and the goal's loop
            corrected = self.localizer.observe(st)
            if corrected is not None:
                self.frame.origin = corrected
                if self.goal is not None:
                    self.goal.loop.origin = corrected
        if fresh:
            self.cycles += 1
            self._sip_times.append(t)
            self.motors.on_sip(bool(st.motors_enabled), self._send_enable)
        for req in later:
            self._handle(req)
        if fresh and t >= self._next_health:
            self._next_health = t + self.cfg.telemetry.health_period_s
            self._emit("on_health", self._health(t, "connected"))
        self._collector.tick()

    def _record_compute(self, compute_s: float) -> None:
        """One cycle's SIP -> command time (host s), for health, the late cycles (past
        ``loop.cycle_deadline_s``) and the ``on_compute`` hook."""
        self._compute.append(compute_s)
        if compute_s > self.cfg.loop.cycle_deadline_s:
            self.late_cycles += 1
        if self.on_compute is not None:
            self.on_compute(self.mode, compute_s)

    def _manual_command(self, st: Any) -> tuple[int, int]:
        """This SIP's command in idle or teleop (mm/s, deg/s): the deadman first."""
        if self.mode != "teleop":
            return 0, 0
        if not self.teleop.alive(self.clock()):
            self.teleop.expire()
            self._set_mode("idle", "deadman: no cmd_vel for "
                                   f"{self.cfg.teleop.timeout_s:g} s")
            return 0, 0
        lp = self.cfg.loop
        p = st.params
        ranges = st.held_ranges(self.driver.robot_clock.sip_s, lp.sonar_max_age_s, lp.sonar_hold_s)
        points = st.echo_points(ranges, _SIGHT_MM)
        v, w = self.teleop.speeds(points, p.length_front_mm, p.length_rear_mm, p.width_mm / 2.0,
                                  self._decel(), _SIP_PERIOD_S)
        return int(round(v)), int(round(w))

    def _decel(self) -> float:
        """The controller's translational deceleration (mm/s²): as set, else as CONFIG says."""
        if self.cfg.link.trans_decel_mm_s2 is not None:
            return float(self.cfg.link.trans_decel_mm_s2)
        cfg = self.driver.config
        return float(cfg.trans_decel) if cfg is not None and cfg.trans_decel > 0 else 300.0

    def _rot_decel(self) -> float:
        """The controller's rotational deceleration (deg/s²)."""
        if self.cfg.link.rot_decel_deg_s2 is not None:
            return float(self.cfg.link.rot_decel_deg_s2)
        cfg = self.driver.config
        value = getattr(cfg, "rot_decel", 0) if cfg is not None else 0
        return float(value) if value > 0 else 100.0

    def _send_enable(self, on: bool) -> None:
        self.driver.send(Command.ENABLE, 1 if on else 0)

    def _set_mode(self, mode: str, why: str) -> None:
        if mode != self.mode:
            self.events.write(self.t(), "mode", mode=mode, was=self.mode, why=why)
            self.mode = mode

    # ------------------------------------------------------------ requests
    def _take_teleop(self, req: CmdVelRequest) -> None:
        if self.goal is not None:
            self._end_goal(self.goal.loop.interrupted("canceled", "canceled: teleop input"))
        self.teleop.take(req)
        self._set_mode("teleop", "cmd_vel")

    def _handle(self, req: ServiceRequest) -> None:
        if isinstance(req, NavGoalRequest):
            self._take_goal(req)
        elif isinstance(req, CancelRequest):
            self._cancel(req)
        elif isinstance(req, MotorsRequest):
            if not req.enable and self.goal is not None:
                self._end_goal(self.goal.loop.interrupted("canceled",
                                                          "canceled: motors switched off"))
            if not req.enable and self.mode == "teleop":
                self.teleop.expire()
                self._set_mode("idle", "motors switched off")
            self.events.write(self.t(), "motors", enable=req.enable)
            self.motors.request(req, self._send_enable)
        elif isinstance(req, InitialPoseRequest):
            self._initial_pose(req)

    def _initial_pose(self, req: InitialPoseRequest) -> None:
        """Start localization again around the pose asked; the frame follows at once."""
        loc = self.localizer
        st = self.driver.state
        if loc is None or st is None:
            why = ("localization is off (p2dx serve --map without --localization off)"
                   if self._make_localizer is None else "not connected yet")
            req.reply.send({"robot": self.robot, "ok": False, "reason": why})
            return
        pose = (req.x_mm, req.y_mm, req.th_rad)
        loc.set_pose(pose, req.std_xy_mm, req.std_th_rad)
        corrected = loc.observe(st)  # the first SIP after a start: the pose is taken at once
        if corrected is not None:
            self.frame.origin = corrected
            if self.goal is not None:
                self.goal.loop.origin = corrected
        self.events.write(self.t(), "initial_pose", x_mm=req.x_mm, y_mm=req.y_mm,
                          th_rad=req.th_rad, std_xy_mm=req.std_xy_mm,
                          std_th_rad=req.std_th_rad)
        self._log(f"p2dx serve: initial pose ({req.x_mm / 1000:.3f}, {req.y_mm / 1000:.3f}, "
                  f"{math.degrees(req.th_rad):.1f}) +- {req.std_xy_mm:.0f} mm, "
                  f"{math.degrees(req.std_th_rad):.1f} deg")
        req.reply.send({"robot": self.robot, "ok": True, "x_mm": req.x_mm, "y_mm": req.y_mm,
                        "th_rad": req.th_rad, "reason": ""})

    def _refuse(self, req: NavGoalRequest, reason: str) -> None:
        self.book.refused += 1
        self.events.write(self.t(), "goal_refused", reason=reason, asked=_asked(req))
        req.reply.send({"robot": self.robot, "goal_id": None, "accepted": False,
                        "reason": reason})

    def _take_goal(self, req: NavGoalRequest) -> None:
        st = self.driver.state
        if not self.link_up or st is None:
            self._refuse(req, f"link lost: {self.last_error or 'not connected'}")
            return
        if not st.motors_enabled:
            self._refuse(req, "motors are off: switch them on first (p2dx motors on)")
            return
        th_goal = req.th_rad
        if req.place is not None:
            if self.world is None:
                self._refuse(req, f"a goal to a place ({req.place!r}) needs p2dx serve --map")
                return
            try:
                gx, gy, th_place = place_goal(self.world, req.place)
            except MapMissionError as exc:
                self._refuse(req, str(exc))
                return
            goal_xy, goal_name = (gx, gy), req.place
            th_goal = th_place
        else:
            assert req.x_mm is not None and req.y_mm is not None
            goal_xy = (req.x_mm, req.y_mm)
            goal_name = f"({req.x_mm / 1000:g}, {req.y_mm / 1000:g})"
        pose = self.frame.pose(st)
        mission = None
        if self.world is not None and self.map_path is not None:
            if self._planner is None:
                self._planner = route_planner(self.world, self.cfg)  # once: its grid is costly
            try:
                mission = plan_route(self.world, self.map_path, pose, "here", goal_xy,
                                     goal_name, self.cfg, self._planner)
            except MapMissionError as exc:
                self._refuse(req, f"unreachable: {exc}")
                return
        preempted = None
        if self.goal is not None:
            preempted = self.goal.goal_id
            self._end_goal(self.goal.loop.interrupted("preempted", "preempted by a new goal"))
        if self.mode == "teleop":
            self.teleop.expire()
        goal_id = self.book.next_id()
        asked = _asked(req) | {"name": goal_name, "x_mm": goal_xy[0], "y_mm": goal_xy[1],
                               "th_rad": th_goal}
        self.goal = self._start_goal(goal_id, goal_xy, asked, mission)
        self.book.accepted += 1
        self.book.active_id = goal_id
        self._set_mode("navigate", f"goal {goal_id}")
        route_m = mission.route.length_mm / 1000.0 if mission is not None else None
        self.events.write(self.t(), "goal_accepted", goal_id=goal_id, asked=asked,
                          preempted=preempted, route_m=route_m)
        req.reply.send({"robot": self.robot, "goal_id": goal_id, "accepted": True,
                        "reason": "", "preempted": preempted, "route_m": route_m})

    def _start_goal(self, goal_id: str, goal_xy: tuple[float, float], asked: dict[str, Any],
                    mission: Any) -> ActiveGoal:
        cfg = self.cfg
        metrics = MetricsListener(cfg.metrics.smoothness_period_s)
        run_dir = self.runs_dir / goal_id if self.runs_dir is not None else None
        follower = mission.follower(cfg) if mission is not None else None
        origin = self.frame.origin
        core = FusionCore(cfg, self._poses)
        run_info: dict[str, Any] = {
            "fusion_cycle": fusion_cycle_info(core),
            "goal": list(goal_xy), "goal_id": goal_id, "asked": asked,
            "config": config_to_dict(cfg), "sonar_poses": self._poses, "frame": self.frame.name,
            "service": {"robot": self.robot, "port": self.port},
        }
        if mission is not None:
            run_info.update(mission.run_info(cfg))
        writer = RunFolderWriter(run_dir, run_info) if run_dir is not None else None
        listeners: list[Any] = [metrics, self._tap]
        if writer is not None:
            listeners.insert(0, writer)
        t = self.t()
        # the goal's own sonar grid, from the map when the service has one: routes round what
        # the map lacks, and "unreachable" when nothing is left
        replanner = replanner_for(self._poses, origin[:2], cfg,
                                  mission.world if mission is not None else None)
        loop = ControlLoop(self.driver, core, cfg, listeners, route=follower, origin=origin,
                           collector=self._collector, stamp_offset_s=t, frame=self.frame.name,
                           localizer=self.localizer, feed_localizer=False, replanner=replanner,
                           envelope=map_envelope(cfg, mission.world if mission is not None
                                                 else None))
        loop.odometry_origin = self.odometry_origin
        loop.begin(goal_xy)
        st = self.driver.state
        assert st is not None
        x, y, _ = self.frame.pose(st)
        left = follower.length_mm if follower is not None else math.hypot(goal_xy[0] - x,
                                                                         goal_xy[1] - y)
        ideal = mission.ideal(cfg) if mission is not None else {}
        return ActiveGoal(goal_id, loop, asked, goal_xy, metrics, writer, run_dir, t, left,
                          ideal)

    def _end_goal(self, result: RunResult) -> None:
        goal = self.goal
        assert goal is not None
        self.goal = None
        self.book.active_id = None
        sample = goal.finish(result, self.t())
        self.book.ended(sample)
        self._emit("on_nav_result", sample)
        self.events.write(self.t(), "goal_result", goal_id=sample.goal_id,
                          outcome=sample.outcome, message=sample.message, error_m=sample.error_m,
                          navigation_time_s=sample.navigation_time_s)
        self._log(f"p2dx serve: goal {sample.goal_id}: {sample.outcome}: {sample.message}")
        if self.mode == "navigate":
            self._set_mode("idle", f"goal {sample.goal_id} {sample.outcome}")

    def _cancel(self, req: CancelRequest) -> None:
        goal = self.goal
        if goal is not None and req.goal_id in (None, goal.goal_id):
            gid = goal.goal_id
            self._end_goal(goal.loop.interrupted("canceled", "canceled by request"))
            req.reply.send({"robot": self.robot, "canceled": gid, "reason": ""})
            return
        if req.goal_id is None:
            reason = "no active goal"
        elif self.book.result(req.goal_id) is not None:
            res = self.book.result(req.goal_id)
            reason = f"goal {req.goal_id} already ended ({res.outcome if res else '?'})"
        else:
            reason = f"no goal {req.goal_id!r}"
        req.reply.send({"robot": self.robot, "canceled": None, "reason": reason})

    def _answer_while_down(self) -> None:
        """While the link is down: refuse goals, motors and initial poses with the reason,
        drop teleop."""
        why = f"link lost: {self.last_error or 'not connected yet'}"
        for req in self._poll():
            if isinstance(req, NavGoalRequest):
                self._refuse(req, why)
            elif isinstance(req, MotorsRequest):
                self.motors.wanted = req.enable
                req.reply.send({"robot": self.robot, "enable": req.enable, "ok": False,
                                "motors_enabled": None, "tries": 0,
                                "reason": f"{why} (the motors will be "
                                          f"{'on' if req.enable else 'off'} after the reconnect)"})
            elif isinstance(req, CancelRequest):
                self._cancel(req)
            elif isinstance(req, InitialPoseRequest):
                req.reply.send({"robot": self.robot, "ok": False,
                                "reason": f"{why} (give the pose again once connected)"})

    # ------------------------------------------------------------ health
    def _health(self, t: float, link: str) -> HealthSample:
        times = self._sip_times
        span = times[-1] - times[0] if len(times) > 1 else 0.0
        rate = (len(times) - 1) / span if span > 0 else 0.0
        comp = self._compute
        p50, p99 = (np.percentile(np.fromiter(comp, float, len(comp)), (50.0, 99.0)) * 1e6
                    if comp else (0.0, 0.0))
        st = self.driver.state if link == "connected" else None
        volts = st.battery_v if st is not None else math.nan
        dec = self.driver.decoder
        report = self.goal.loop.safety.report if self.goal and self.goal.loop.safety else None
        if st is None:
            motors = "unknown"
        else:
            motors = "on" if st.motors_enabled else "off"
        now = self.clock()
        return HealthSample(
            t=t, link=link, sip_rate_hz=rate if link == "connected" else 0.0,
            checksum_errors=dec.bad_checksum, resyncs=dec.resyncs,
            skipped_bytes=dec.skipped_bytes, cycle_p50_us=float(p50), cycle_p99_us=float(p99),
            late_cycles=self.late_cycles, cycles=self.cycles,
            telemetry_dropped=_dropped(self.telemetry),
            rejected_inputs=self._rejected(), motors=motors,
            stalls=report.stalls if report else 0, backoffs=report.backoffs if report else 0,
            recoveries=report.recoveries if report else 0,
            turn_guards=report.turn_guards if report else 0, mode=self.mode,
            battery_v=volts, battery=battery_level(volts) if st is not None else "unknown",
            link_tries=self._tries,
            next_try_s=max(0.0, self._next_try - now) if link != "connected" else math.nan,
            reconnects=self.reconnects, unobserved_mm=self.frame.unobserved_mm,
            last_error=self.last_error, ros_dropped=_dropped(self.ros))

    def _health_while_down(self, now: float, force: bool = False) -> None:
        t = self.t()
        if force or t >= self._next_health or now >= self._next_down_health:
            self._next_down_health = now + self.cfg.telemetry.health_period_s
            self._next_health = t + self.cfg.telemetry.health_period_s
            self._emit("on_health", self._health(t, "lost"))

    # ------------------------------------------------------------ the end
    def _shutdown(self) -> None:
        """End the goal (``interrupted``), answer what waits, stop and release the robot."""
        if self.goal is not None:
            try:
                self._end_goal(self.goal.loop.interrupted())
            except Exception as exc:  # noqa: BLE001 - the robot must still be stopped
                self._log(f"p2dx serve: could not close the goal cleanly: {exc}")
                self.goal = None
        self.motors.cancel("the service is stopping")
        why = "the service is stopping"
        for req in self._poll():
            if isinstance(req, NavGoalRequest):
                self._refuse(req, why)
            elif isinstance(req, MotorsRequest):
                req.reply.send({"robot": self.robot, "enable": req.enable, "ok": False,
                                "motors_enabled": None, "tries": 0, "reason": why})
            elif isinstance(req, CancelRequest):
                req.reply.send({"robot": self.robot, "canceled": None, "reason": why})
        was_up = self.driver.connected
        self.driver.close()  # VEL 0, RVEL 0, ENABLE 0, CLOSE while connected
        self._set_mode("idle", "stopping")
        self.events.write(self.t(), "stopped", robot_stopped=was_up)
        self._emit("on_disconnected", None)
        self.events.close()


def _dropped(listener: Dropping | None) -> int:
    """What ``listener`` dropped (0 without one)."""
    return listener.dropped if listener is not None else 0


def _asked(req: NavGoalRequest) -> dict[str, Any]:
    """The goal as the client asked it (m, m, deg, or the place)."""
    if req.place is not None:
        return {"place": req.place}
    out: dict[str, Any] = {"x": (req.x_mm or 0.0) / 1000.0, "y": (req.y_mm or 0.0) / 1000.0}
    if req.th_rad is not None:
        out["th"] = math.degrees(req.th_rad)
    return out
