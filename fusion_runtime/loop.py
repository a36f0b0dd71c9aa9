"""The real-time cycle: each SIP -> percept -> fuzzy -> controllers -> supervisor -> DIF -> VEL/RVEL.

The loop is driven by SIP arrival and takes its clock as a parameter; it hands records to
listeners (telemetry, recorder, metrics, tests) and never imports Zenoh.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from fusion_runtime.blackout import unseen_motion
from fusion_runtime.config import Config
from fusion_runtime.echo_memory import EchoMemory
from fusion_runtime.envelope import Dynamics, MapEnvelope
from fusion_runtime.fusion.core import FusionCore
from fusion_runtime.gc_pacer import CollectorPacer
from fusion_runtime.poses import compose
from fusion_runtime.records import (
    CommandSample,
    CycleRecord,
    GoalRequest,
    GridSample,
    HealthSample,
    LoopTelemetry,
    PoseCorrector,
    Replanner,
    StateSample,
    StopRequest,
)
from fusion_runtime.recovery import (
    BODY_MARGIN_MM,
    Body,
    GuardStandoff,
    RecoveryTurn,
    clear_behind,
    guard_horizon_s,
    guard_turn,
    is_tight_turn,
    plan_turn,
    sip_gaps_s,
    sweep_is_clear,
)
from fusion_runtime.retrace import Retrace, StuckWatch, Trail
from fusion_runtime.safety import Safety, Verdict, mission_timeout_s
from fusion_runtime.side_guard import guard_arc
from fusion_runtime.waypoints import WaypointFollower
from p2dx_bridge.commands import Command
from p2dx_bridge.config_packet import ConfigPacket
from p2dx_bridge.driver import Driver
from p2dx_bridge.errors import LinkLost, TransportError
from p2dx_bridge.robot_state import FloatArray, RobotState

__all__ = ["LoopListener", "ControlLoop", "RunResult", "GoalRequest", "StopRequest"]

# Echoes farther than this (mm) cannot touch the body in a turn on the spot or a tight arc
# (the recovery turn, the turn guard).
_BODY_SIGHT_MM = 1500.0
# mm: a retrace needs this much trail, and stops for an echo this near behind the rear
_RETRACE_MIN_MM = 200.0
_RETRACE_STOP_MM = 50.0
# mm: the way a grid route leaves the robot is read at its first point this far away
_DEAD_END_LEAD_MM = 1000.0
# Without a map, a route asked for before the window ends, and the check of a grid route
# against what the sonar found since, count only cells above this log odds (two echo arcs
# more than the misses), as a map mission's do: one arc of a box's echo at 3 m is drawn
# across a 2 m corridor, and a route round that phantom wall turns back into rooms the
# robot has not seen.
_SURE_OCCUPIED = 1.5


class LoopListener(Protocol):
    """What the loop calls; every method must return quickly."""

    def on_state(self, sample: StateSample) -> None: ...
    def on_cycle(self, record: CycleRecord) -> None: ...
    def on_command(self, sample: CommandSample) -> None: ...
    def on_health(self, sample: HealthSample) -> None: ...
    def on_grid(self, sample: GridSample) -> None: ...
    def on_connected(self) -> None: ...
    def on_disconnected(self) -> None: ...


#: the LoopListener methods, each an event the loop emits
_EVENTS = ("on_state", "on_cycle", "on_command", "on_health", "on_grid", "on_connected",
           "on_disconnected")


@dataclass(slots=True)
class RunResult:
    """How a mission ended."""

    outcome: str  # a key of fusion_runtime.safety.OUTCOMES ("goal", "link_lost", ...)
    cycles: int
    final_error_mm: float
    message: str = ""
    compute_us: list[float] = field(default_factory=list)
    late_cycles: int = 0
    stale_cycles: int = 0
    reconnects: int = 0
    elapsed_s: float = 0.0  # mission time on the loop's clock (simulated s in lockstep)
    safety: dict[str, object] = field(default_factory=dict)  # SafetyReport.as_dict()


def _sips_lost(sip_times_s: deque[float]) -> bool:
    """Whether a SIP went missing among those received at ``sip_times_s`` (s): a gap half as
    long again as the shortest, the SIP cycle."""
    gaps = sip_gaps_s(sip_times_s)
    return gaps is not None and gaps[1] > 1.5 * gaps[0]


def _turns_back(points: list[tuple[float, float]], at: tuple[float, float],
                goal: tuple[float, float]) -> bool:
    """Whether a route from ``at`` (mm) leaves it more than a right angle away from the
    goal's bearing, read at its first point ``_DEAD_END_LEAD_MM`` away (or its end): the
    way to the goal lies behind what the sonar has seen, where the paper's law, which steers
    at the goal, would not go."""
    x, y = at
    lead = next((p for p in points[1:] if math.hypot(p[0] - x, p[1] - y) >= _DEAD_END_LEAD_MM),
                points[-1])
    off = math.atan2(lead[1] - y, lead[0] - x) - math.atan2(goal[1] - y, goal[0] - x)
    return abs(math.remainder(off, math.tau)) > math.pi / 2


def to_world(st: RobotState, origin: tuple[float, float, float]) -> tuple[float, float, float]:
    """Odometry pose -> world frame, given the world pose of the odometry origin (mm, mm, rad)."""
    x0, y0, th0 = origin
    c, s = math.cos(th0), math.sin(th0)
    th = math.atan2(math.sin(st.heading_rad + th0), math.cos(st.heading_rad + th0))
    return x0 + c * st.x_mm - s * st.y_mm, y0 + s * st.x_mm + c * st.y_mm, th


def _odometry_pose(st: RobotState) -> tuple[float, float, float]:
    """The robot's pose in its own odometry frame (mm, mm, rad)."""
    return st.x_mm, st.y_mm, st.th_unwrapped_rad


def state_sample(st: RobotState, t: float,
                 origin: tuple[float, float, float] = (0.0, 0.0, 0.0), mode: str = "navigate",
                 frame: str = "odometry", localizer: PoseCorrector | None = None,
                 odometry_origin: tuple[float, float, float] | None = None) -> StateSample:
    """The driver's decoded state as a listener record (pose in the world frame; with a
    ``localizer``, the pose it corrected, its covariance, and the dead-reckoned position
    through ``odometry_origin``, the origin before any correction)."""
    x, y, th = to_world(st, origin)
    cov: tuple[float, ...] = ()
    source = "odometry"
    ox: float | None = None
    oy: float | None = None
    if localizer is not None:
        xx, xy, yy, _, _, tt = localizer.covariance()
        source, cov = localizer.source, (xx, xy, yy, tt)
        if odometry_origin is not None:
            ox, oy, _ = to_world(st, odometry_origin)
    return StateSample(
        t=t,
        x_mm=x,
        y_mm=y,
        th_rad=th,
        v_mm_s=st.v_mm_s,
        w_deg_s=st.w_deg_s,
        left_mm_s=st.left_mm_s,
        right_mm_s=st.right_mm_s,
        battery_v=st.battery_v,
        stall_left=bool(st.stall_left),
        stall_right=bool(st.stall_right),
        motors_enabled=bool(st.motors_enabled),
        sonar_mm=tuple(st.ranges_mm.tolist()),
        mode=mode,
        frame=frame,
        pose_source=source,
        pose_cov=cov,
        odom_x_mm=ox,
        odom_y_mm=oy,
    )


_UNREACHABLE = "the sonar grid leaves no route to the goal wide enough for the body"


class ControlLoop:
    """Runs the fusion core against a connected driver until goal, stop, loss or timeout.

    Mission time is the driver's robot clock (``driver.robot_clock``): every record stamp,
    sonar freshness, the watchdogs, the mission timeout and the core's cycle period come from
    it. ``clock`` is the host's clock, used only to measure compute time (s).
    ``route``: a map mission's waypoints; the fusion then steers to the active waypoint, the
    watchdogs and ``progress`` see the distance left along the route, and the goal tolerance
    still applies to the final goal. A goal input drops the route.
    """

    def __init__(
        self,
        driver: Driver,
        core: FusionCore,
        cfg: Config,
        listeners: Sequence[LoopListener] = (),
        clock: Callable[[], float] = time.perf_counter,
        telemetry: LoopTelemetry | None = None,
        reconnect: Callable[[], bool] | None = None,
        progress: Callable[[CycleRecord, float], None] | None = None,
        origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
        route: WaypointFollower | None = None,
        collector: CollectorPacer | None = None,
        stamp_offset_s: float = 0.0,
        frame: str = "odometry",
        localizer: PoseCorrector | None = None,
        feed_localizer: bool = True,
        replanner: Replanner | None = None,
        envelope: MapEnvelope | None = None,
    ) -> None:
        self.origin = origin
        # fed after each cycle's command; asked for a route when there is no progress
        self.replanner = replanner
        # bounds the fused commands by the body's clearance from the map (map missions)
        self.envelope = envelope
        self._dynamics: tuple[ConfigPacket | None, Dynamics] | None = None  # see _rates
        # fed after each cycle's command (unless its owner feeds it, as a service does across
        # its goals); its corrections move ``origin`` (the map pose of the odometry origin)
        self.localizer = localizer
        self._feeds = localizer if feed_localizer else None
        # the origin dead reckoning would have (moved by reconnects, never by corrections)
        self.odometry_origin = origin
        # what the records say: their times are mission time plus this offset (s; a service
        # stamps every goal's records on its own clock), their poses are in this frame
        self.stamp_offset_s = stamp_offset_s
        self.frame = frame
        self.route = route
        self.driver = driver
        self.core = core
        self.cfg = cfg
        self.listeners = list(listeners)
        # each event's hooks, looked up once: the listeners are fixed for the loop's life
        self._hook_table: dict[str, list[Callable[..., None]]] = {
            name: self._hooks(name) for name in _EVENTS}
        self._on_state = self._hook_table["on_state"]
        self._stale = 0  # cycles held for a late SIP stream or stale sonar
        self._last_vel = 0.0  # the VEL sent last (mm/s)
        # the caller's collector pacer (a service that paces it across missions), or our own
        self._owns_collector = collector is None
        self._collector = collector if collector is not None else CollectorPacer()
        self._recovery: RecoveryTurn | None = None  # a no-progress recovery turn under way
        self._replans = 0  # routes taken from the replanner this mission
        self._early_replan_from = -1.0  # the window start (mission s) last asked early about
        self._early_asked_s = -1.0  # when the grid was last asked early (mission s)
        self._grid_route = False  # the route being followed came from the replanner
        self._turn_after_backoff = False  # a recovery backing out of a wedge, turn to follow
        self._trail = Trail()  # the axle's path of the last forward driving (odometry frame)
        self._retrace: Retrace | None = None  # a recovery backing out along that path
        self._stuck = StuckWatch(cfg.loop.retrace_after_s)  # held where it stands: retrace
        self._echo_memory = EchoMemory()  # the last seconds' echoes, for the turn guard
        self._standoff = GuardStandoff()  # thins the turn guard's margin in a standoff
        self.clock = clock
        self.telemetry = telemetry
        self.reconnect = reconnect
        self.progress = progress
        self._stop_requested: str | None = None
        self._unreachable: str | None = None  # why the grid proved the goal unreachable
        self._mapping_sure = True  # the pose was sure enough to map from at the last SIP
        self._next_route_check = 0.0  # robot s: when a map's route is checked next
        # after a reconnect: mission s when the held echoes are matched to the grid (-1: set
        # at the next SIP), None when no match is due
        self._anchor_due: float | None = None
        self._compute = deque[float](maxlen=2000)
        self._goal = [0.0, 0.0]
        self._st: RobotState = driver.state  # type: ignore[assignment]  # set by begin()
        self._t_start = 0.0
        self._t = 0.0
        self._sip_times: deque[float] = deque(maxlen=20)
        self._next_health = 0.0
        self._next_grid = 0.0  # mission s: when the grid goes to its listeners next
        self._holding = False
        self._reconnects = 0
        self.late = 0
        self.cycles = 0
        self.last_compute_s = 0.0  # SIP -> command of the last fused cycle (host s)
        self.safety: Safety | None = None

    def _hooks(self, method: str) -> list[Callable[..., None]]:
        """The listeners' bound ``method``s, in listener order (listeners may lack some)."""
        fns = (getattr(listener, method, None) for listener in self.listeners)
        return [fn for fn in fns if fn is not None]

    def _emit(self, method: str, arg: object) -> None:
        for fn in self._hook_table[method]:
            fn(arg) if arg is not None else fn()

    def _emit_state(self, st: RobotState, t: float) -> None:
        """The SIP's state to the listeners (after the cycle's command is out)."""
        if self._on_state:
            sample = state_sample(st, t + self.stamp_offset_s, self.origin, frame=self.frame,
                                  localizer=self.localizer,
                                  odometry_origin=self.odometry_origin)
            for fn in self._on_state:
                fn(sample)

    def _health(self, t: float, link: str, sip_times: deque[float]) -> HealthSample:
        span = sip_times[-1] - sip_times[0] if len(sip_times) > 1 else 0.0
        rate = (len(sip_times) - 1) / span if span > 0 else 0.0
        comp = self._compute
        p50, p99 = (np.percentile(np.fromiter(comp, float, len(comp)), (50.0, 99.0)) * 1e6
                    if comp else (0.0, 0.0))
        dec = self.driver.decoder
        return HealthSample(
            t=t + self.stamp_offset_s,
            link=link,
            sip_rate_hz=rate,
            checksum_errors=dec.bad_checksum,
            resyncs=dec.resyncs,
            skipped_bytes=dec.skipped_bytes,
            cycle_p50_us=float(p50),
            cycle_p99_us=float(p99),
            late_cycles=self.late,
            cycles=self.cycles,
            telemetry_dropped=self.telemetry.dropped if self.telemetry is not None else 0,
            rejected_inputs=self.telemetry.rejected_total if self.telemetry is not None else 0,
            motors=self.safety.report.motors if self.safety else "on",
            motors_wait_s=self.safety.report.motors_wait_s if self.safety else 0.0,
            stalls=self.safety.report.stalls if self.safety else 0,
            backoffs=self.safety.report.backoffs if self.safety else 0,
            recoveries=self.safety.report.recoveries if self.safety else 0,
            turn_guards=self.safety.report.turn_guards if self.safety else 0,
        )

    def _apply_inputs(self, goal: list[float]) -> None:
        if self.telemetry is None:
            return
        for req in self.telemetry.poll_inputs():
            if isinstance(req, GoalRequest):
                goal[0], goal[1] = req.x_mm, req.y_mm
                self.core.set_goal((req.x_mm, req.y_mm))
                self.route = None  # a new goal from outside: straight to it, as without a map
                self._grid_route = False
            elif isinstance(req, StopRequest):
                self._stop_requested = req.reason or "stop input"

    def run(self, goal_xy_mm: tuple[float, float]) -> RunResult:
        """Navigate to ``goal_xy_mm`` (world frame = odometry frame at connect)."""
        self.begin(goal_xy_mm)
        stale_after_s = self.cfg.loop.stale_after_s
        result: RunResult | None = None
        try:
            while result is None:
                try:
                    sip = self.driver.wait_sip(stale_after_s)
                except (LinkLost, TransportError) as exc:
                    result = self.link_lost(exc, resume=True)
                    continue
                result = self.step(sip is not None)
        except KeyboardInterrupt:
            # Ctrl-C / SIGTERM: hand back what we have; the caller stops and closes the robot.
            result = self.interrupted()
        finally:
            if self._owns_collector:
                self._collector.stop()
        return self.finish(result)

    def begin(self, goal_xy_mm: tuple[float, float]) -> None:
        """Start a mission to ``goal_xy_mm`` on the connected driver: its safety watchdogs, its
        time zero (the SIP ``connect`` ended with, or the last one), its listeners told."""
        goal = [float(goal_xy_mm[0]), float(goal_xy_mm[1])]
        self._goal = goal
        self.core.set_goal((goal[0], goal[1]))
        if self.route is not None:
            self.core.start_leg(self.route.index, new_phase=False)
        st = self.driver.state
        if st is None:
            raise TransportError(f"{self.driver.url}: driver is not connected")
        self._st = st
        self._emit("on_connected", None)
        # collections only after a command, never between a SIP and its command
        if self._owns_collector:
            self._collector.start()
        x0, y0, _ = to_world(st, self.origin)
        enable = self._send_enable if self.cfg.link.enable_motors else None
        route_mm = self.route.length_mm if self.route is not None else None
        timeout_s = mission_timeout_s(self.cfg, (x0, y0), (goal[0], goal[1]), route_mm)
        self.safety = Safety(self.cfg, timeout_s, enable)
        self._t_start = self.driver.robot_clock.sip_s
        self._sip_times = deque(maxlen=20)
        self._next_health = 0.0
        self._next_grid = 0.0
        self._stale = 0
        self._last_vel = 0.0
        self._holding = False
        self._reconnects = 0
        self._t = 0.0

    def _error(self) -> float:
        """Straight-line distance from the last known pose to the goal (mm)."""
        x, y, _ = to_world(self._st, self.origin)
        return math.hypot(self._goal[0] - x, self._goal[1] - y)

    def step(self, fresh: bool) -> RunResult | None:
        """One turn of the loop after ``driver.wait_sip``: ``fresh`` when it returned a SIP
        (one cycle, one command), False when the SIP stream is late (hold still once, and
        end ``timeout`` on a wall clock past the mission's limit). A result ends the mission."""
        robot_clock = self.driver.robot_clock
        safety = self.safety
        assert safety is not None
        goal = self._goal
        if not fresh:
            # SIP stream late: hold still rather than act on stale state, and say so.
            if not self._holding:
                self.driver.drive(0, 0)
                self._holding = True
                self._stale += 1
            # Without SIPs only a wall clock moves; a robot clock waits for the link.
            if robot_clock.mode == "wall" and robot_clock.now() - self._t_start > safety.timeout_s:
                return RunResult("timeout", self.cycles, self._error(),
                                 f"goal not reached in {safety.timeout_s:g} s")
            return None
        self._holding = False
        st = self._st
        t_sip = self.clock()
        t_robot = robot_clock.sip_s
        t = t_robot - self._t_start
        self._t = t
        sip_times = self._sip_times
        sip_times.append(t)
        self._apply_inputs(goal)
        x, y, th = to_world(st, self.origin)
        err = math.hypot(goal[0] - x, goal[1] - y)
        # a health sample only for someone who hears it (none in a batch study)
        health_due = t >= self._next_health and bool(self._hook_table["on_health"])
        if health_due:
            self._next_health = t + self.cfg.telemetry.health_period_s
        try:
            return self._cycle(st, t, t_robot, t_sip, x, y, th, err, goal, safety)
        finally:
            # after this cycle's command, never before it
            self._remember_echoes(st, t_robot)
            if self.cfg.loop.retrace_mm > 0.0:
                self._trail.add(st.x_mm, st.y_mm, st.v_mm_s)
            if self.replanner is not None and self._map_from_pose():
                self.replanner.observe(st, x, y, th)
                # a route on a map, or one the grid gave without a map, is checked against
                # what the sonar found since; a route given from outside on no map is not
                if ((self.replanner.base is not None or self._grid_route)
                        and self.route is not None and self.cfg.loop.replan_check_s > 0.0
                        and t_robot >= self._next_route_check):
                    self._next_route_check = t_robot + self.cfg.loop.replan_check_s
                    self._check_route(t, x, y, safety)
            if self._anchor_due is not None:
                self._anchor_step(t)
            if self._feeds is not None:
                corrected = self._feeds.observe(st)
                if corrected is not None:
                    self.origin = corrected
            if health_due:
                self._emit("on_health", self._health(t, "connected", sip_times))
            if t >= self._next_grid and self.cfg.telemetry.grid_period_s > 0.0:
                self._next_grid = t + self.cfg.telemetry.grid_period_s
                self._emit_grid(t)
            self._collector.tick()

    def link_lost(self, exc: Exception, resume: bool = False) -> RunResult | None:
        """The link failed (``exc``). With ``resume`` and ``loop.on_link_loss = "resume"`` try
        the reconnect hook and go on from the last known pose (None); else end ``link_lost``."""
        self._emit("on_disconnected", None)
        t = self.driver.robot_clock.now() - self._t_start
        self._emit("on_health", self._health(t, "lost", self._sip_times))
        if (resume and self.cfg.loop.on_link_loss == "resume" and self.reconnect is not None
                and self.reconnect()):
            self._reconnects += 1
            st = self.driver.state
            if st is None:
                raise exc
            # The controller reset odometry on OPEN: continue from the last known pose, moved
            # by what the robot drove while the host was away (blackout.py): until its
            # watchdog if it was still open, else it stopped when the SIPs did
            flash = self.driver.config or ConfigPacket()
            info = self.driver.info
            gap_s = self.driver.robot_clock.sip_s - (self._t_start + self._t)
            last = self._st
            rates = (float(flash.trans_decel), float(flash.rot_decel))
            moved = unseen_motion(last.v_mm_s, last.w_deg_s,
                                  info is not None and info.found_open, gap_s,
                                  flash.watchdog / 1000.0, self.cfg.loop.stop_lag_s, rates,
                                  rates)
            self.origin = compose(to_world(last, self.origin), moved)
            self.odometry_origin = compose(to_world(last, self.odometry_origin), moved)
            self._st = st
            if self._feeds is not None:
                self._feeds.odometry_restarted(self.origin, st)
            self.core.reset()
            self.core.set_goal((self._goal[0], self._goal[1]))
            self._echo_memory.clear()
            self._sip_times.clear()  # the outage is not a gap of this link's SIP stream
            if (self.replanner is not None and self.localizer is None
                    and self.cfg.loop.reanchor_s > 0.0):
                # what the robot drove while the link was down is lost: the next echoes
                # say where it is, matched to the grid (docs/mapping.md, "After a reconnect")
                self.replanner.hold()
                self._anchor_due = -1.0
            self._emit("on_connected", None)
            return None
        return RunResult("link_lost", self.cycles, self._error(), str(exc))

    def interrupted(self, outcome: str = "interrupted", message: str = "interrupted") -> RunResult:
        """The mission ended from outside (Ctrl-C, SIGTERM, or the service's cancel or
        preemption): a result from the last known pose."""
        return RunResult(outcome, self.cycles, self._error(), message)

    def finish(self, result: RunResult) -> RunResult:
        """Close the mission with ``result``: its times, safety report and compute figures,
        the last health sample and the listeners told it is over."""
        assert self.safety is not None
        t = self._t
        result.elapsed_s = t
        result.safety = self.safety.report.as_dict()
        self._emit("on_health", self._health(t, "closed", self._sip_times))
        result.compute_us = [c * 1e6 for c in self._compute]
        result.late_cycles = self.late
        result.stale_cycles = self._stale
        result.reconnects = self._reconnects
        self._emit_grid(t)
        self._emit("on_disconnected", None)
        return result

    def _emit_grid(self, t: float) -> None:
        """The sonar grid to the listeners that take it, if the mission has one."""
        if self.replanner is not None and self._hook_table["on_grid"]:
            self._emit("on_grid", self.replanner.sample(t + self.stamp_offset_s, self.frame))

    def _cycle(self, st: RobotState, t: float, t_robot: float, t_sip: float,
               x: float, y: float, th: float, err: float, goal: list[float],
               safety: Safety) -> RunResult | None:
        """One cycle on a fresh SIP (mission time ``t`` s, robot time ``t_robot`` s, host time
        ``t_sip`` s, world pose mm/rad, goal error mm): exactly one command goes out, then the
        listeners hear of the state, the cycle and the command. A result ends the mission."""
        cfg = self.cfg.loop
        if self._stop_requested is not None:
            self.driver.drive(0, 0)
            self._emit_state(st, t)
            return RunResult("stopped", self.cycles, err, self._stop_requested)
        if self._unreachable is not None:
            self.driver.drive(0, 0)
            self._emit_state(st, t)
            return RunResult("unreachable", self.cycles, err, self._unreachable)
        if err <= cfg.goal_tolerance_mm:
            self.driver.drive(0, 0)
            self._emit_state(st, t)
            return RunResult("goal", self.cycles, err, "goal reached")
        target, left = self._follow(x, y, goal, err)
        verdict = safety.check(t, x, y, left, bool(st.motors_enabled),
                               bool(st.stall_left or st.stall_right), self._last_vel)
        early = verdict.action == "drive" and self._early_replan_due(t, safety)
        if verdict.action == "recover" or early:
            self._retrace = None  # a window's answer replaces a retrace under way
            if self._replan(t, x, y, goal, safety, early):
                if self._unreachable is not None:
                    verdict = Verdict("end", "unreachable", self._unreachable)
                else:
                    target, _ = self._follow(x, y, goal, err)
                    verdict = Verdict("drive", note="no progress: replanned")
            elif not early:
                verdict = self._start_recovery(st, t, t_robot, x, y, th, target)
        if verdict.action == "end":
            self.driver.drive(0, 0)
            self._emit_state(st, t)
            return RunResult(verdict.outcome, self.cycles, err, verdict.message)
        if verdict.action in ("hold", "backoff"):
            # No fusion step: zero commands while the motors are off, a straight
            # reverse while backing off. Still one command per SIP (watchdog, lockstep).
            self._stuck.reset()
            self._manoeuvre(st, t, verdict.vel_mm_s, 0.0)
            return None
        if verdict.note == "backoff done":
            self._restart_fusion(goal)
            if self._turn_after_backoff:
                # backed out of a wedge: the recovery turn it had no room for, if there is now
                self._turn_after_backoff = False
                self._plan_recovery_turn(st, t, t_robot, x, y, th, target)
        if self._retrace is None and cfg.retrace_after_s > 0.0 and self._recovery is None:
            ox, oy, _ = _odometry_pose(st)
            if self._stuck.stuck(t, ox, oy):
                self._start_retrace(st, t, t_robot, (x, y, th), safety, "held where it stands")
        if self._retrace is not None:
            self._stuck.reset()
            backing = self._retrace_command(st, t, t_robot, x, y, th, target)
            if backing is not None:
                self._manoeuvre(st, t, *backing)
                return None
        turn = self._recovery_rate(st, t, t_robot, goal) if self._recovery is not None else None
        notes: tuple[str, ...] = ()
        guard_on = cfg.turn_guard
        full = guard_on and self._standoff.active(t_robot)  # else a thin margin, see GuardStandoff
        guards_before = safety.report.turn_guards  # a change by the guard counts one
        if turn is None and self.route is not None:
            turn = self.route.turn_rate(x, y, th)
            if turn is not None and guard_on:
                turn = self._guarded_route_turn(st, t, t_robot, x, y, th, turn, goal, safety)
                if turn is None:
                    notes = ("turn guard: route turn blocked",)
                    # a waypoint close by that the body cannot turn to face: the next one
                    if self.route.skip_near(x, y, th):
                        self.core.start_leg(self.route.index)
                        target = self.route.target
                        notes += ("waypoint skipped: the turn to it is blocked",)
        if turn is not None:
            if full:
                self._standoff.record(t_robot, safety.report.turn_guards > guards_before)
            # A recovery turn, or the active waypoint is behind: turn on the spot, no fusion.
            self._manoeuvre(st, t, 0.0, turn)
            return None
        ranges = st.held_ranges(t_robot, cfg.sonar_max_age_s, cfg.sonar_hold_s)
        record = self.core.step(t, x, y, th, st.v_mm_s, st.w_deg_s, ranges, target)
        vel, rvel = record.fused_v_mm_s, record.fused_w_deg_s
        # every range nan (r != r): a loop over 16 floats that stops at the first number costs
        # a fraction of any numpy reduction on every cycle
        if cfg.hold_on_stale and st.sips > 5 and all(r != r for r in ranges.tolist()):
            # No fresh sonar at all (stalled stream): do not act on stale data.
            vel, rvel = 0.0, 0.0
            self._stale += 1
            self._stuck.reset()
            notes += ("stale sonar: holding",)
        else:
            vel, rvel, notes = self._guarded(st, t_robot, ranges, vel, rvel, notes, safety)
            if self.envelope is not None:
                self.envelope.follow(self.route.points if self.route is not None else None)
                vel, rvel, bounded = self.envelope.limit(
                    x, y, th, vel, rvel, self._body(st), (st.v_mm_s, st.w_deg_s),
                    self._rates(), t_robot)
                if bounded is not None:
                    safety.report.envelope_limits += 1
                    notes += (bounded,)
                    # the map has no word on what it lacks: the echoes check the new turn too
                    vel, rvel, notes = self._guarded(st, t_robot, ranges, vel, rvel, notes,
                                                     safety)
        if full and self._standoff.record(t_robot, safety.report.turn_guards > guards_before):
            notes += ("turn guard: standing aside",)
        vel_i, rvel_i = int(round(vel)), int(round(rvel))
        self._drive(vel_i, rvel_i)
        self._last_vel = float(vel_i)
        compute = self.clock() - t_sip
        self.last_compute_s = compute
        self._emit_state(st, t)
        self._compute.append(compute)
        late = compute > cfg.cycle_deadline_s
        self.late += int(late)
        self.cycles += 1
        # the finished record and the command sample, for whoever hears them
        if self._hook_table["on_cycle"] or self.progress is not None:
            record = replace(record, t=record.t + self.stamp_offset_s, compute_s=compute,
                             late=late, notes=record.notes + notes)
            self._emit("on_cycle", record)
        if self._hook_table["on_command"]:
            self._emit("on_command", CommandSample(t=t + self.stamp_offset_s, cycle=record.cycle,
                                                   vel_mm_s=vel_i, rvel_deg_s=rvel_i))
        if self.progress is not None:
            self.progress(record, left)
        return None

    def _manoeuvre(self, st: RobotState, t: float, vel_mm_s: float, rvel_deg_s: float) -> None:
        """Send a command made without a fusion step (a hold, a backoff, a turn on the spot,
        a retrace: mm/s, deg/s, rounded), and tell the listeners of the state and of it."""
        vel_i, rvel_i = int(round(vel_mm_s)), int(round(rvel_deg_s))
        self._drive(vel_i, rvel_i)
        self._last_vel = float(vel_i)
        self._emit_state(st, t)
        self._emit("on_command", CommandSample(t=t + self.stamp_offset_s, cycle=self.cycles,
                                               vel_mm_s=vel_i, rvel_deg_s=rvel_i))

    def _drive(self, vel_mm_s: int, rvel_deg_s: int) -> None:
        """Send a cycle's command (mm/s, deg/s): ``loop.command_copies_on_loss`` times in one
        write while the link has lost a SIP among the last 20, else once."""
        copies = self.cfg.loop.command_copies_on_loss if _sips_lost(self._sip_times) else 1
        self.driver.drive(vel_mm_s, rvel_deg_s, copies)

    def _rates(self) -> Dynamics:
        """The controller's CONFIG accelerations, built again only when a new CONFIG came."""
        flash = self.driver.config
        if self._dynamics is None or self._dynamics[0] is not flash:
            f = flash or ConfigPacket()
            self._dynamics = (flash, Dynamics(f.trans_accel, f.trans_decel, f.rot_accel,
                                              f.rot_decel))
        return self._dynamics[1]

    def _guarded(self, st: RobotState, t_robot: float, ranges: FloatArray, vel: float,
                 rvel: float, notes: tuple[str, ...],
                 safety: Safety) -> tuple[float, float, tuple[str, ...]]:
        """The command (mm/s, deg/s) after the turn guard (when on: a tight turn) or the side
        guard (a forward arc or a straight drive), and the notes with theirs, for a command
        (``vel``, ``rvel``) about to go out."""
        lp = self.cfg.loop
        if not lp.turn_guard:
            return vel, rvel, notes
        if is_tight_turn(vel, rvel):
            vel, rvel, guarded = guard_turn(self._guard_points(st, t_robot, ranges), vel, rvel,
                                            st.w_deg_s, self._guard_body(st, t_robot),
                                            st.params.rot_accel_deg_s2, guard_horizon_s(self._sip_times))
        elif lp.side_guard and vel > 0.0:
            vel, rvel, guarded = guard_arc(self._guard_points(st, t_robot, ranges), vel, rvel,
                                           self._guard_body(st, t_robot),
                                           self._rates().decel_mm_s2, guard_horizon_s(self._sip_times))
        else:
            return vel, rvel, notes
        if guarded is None:
            return vel, rvel, notes
        safety.report.turn_guards += 1
        return vel, rvel, notes + (guarded,)

    def _remember_echoes(self, st: RobotState, t_robot: float) -> None:
        """Keep this SIP's new sonar echoes for the turn guard (after the command)."""
        if self.cfg.loop.turn_guard and st.last_sonar_numbers:
            self._echo_memory.add(st.latest_echo_points(_BODY_SIGHT_MM), _odometry_pose(st),
                                  t_robot)

    def _guard_points(self, st: RobotState, t_robot: float,
                      ranges: FloatArray | None = None) -> FloatArray:
        """What the turn guard checks a sweep against: the echoes of ``ranges`` (the held
        ranges when None) and those remembered from the last seconds, robot frame, mm."""
        return np.concatenate((self._echoes(st, t_robot, ranges),
                               self._echo_memory.points(_odometry_pose(st), t_robot,
                                                        _BODY_SIGHT_MM)))

    def _guard_body(self, st: RobotState, t_robot: float) -> Body:
        """The body with the margin the turn guard keeps now (thinner in a standoff)."""
        return self._body(st, self._standoff.margin_mm(t_robot, BODY_MARGIN_MM))

    def _guarded_route_turn(self, st: RobotState, t: float, t_robot: float, x: float, y: float,
                            th: float, rate: float, goal: list[float],
                            safety: Safety) -> float | None:
        """The route's turn on the spot (``rate`` deg/s) when the rest of it, to face the
        active waypoint, sweeps clear of the echoes. Otherwise a turn planned as the recovery
        plans one (the long way round, or the open heading nearest the waypoint), followed
        as a recovery turn; or None when no turn is clear, and the fusion drives under the
        turn guard. Each change counts as a turn guard."""
        assert self.route is not None
        tx, ty = self.route.target
        bearing = math.remainder(math.atan2(ty - y, tx - x) - th, math.tau)
        points = self._guard_points(st, t_robot)
        body = self._guard_body(st, t_robot)
        env = self.envelope
        turn = math.copysign(abs(bearing), rate)
        if sweep_is_clear(points, turn, body) and (env is None
                                                   or env.turn_keeps(x, y, th, turn, body)):
            return rate
        safety.report.turn_guards += 1
        planned = plan_turn(points, bearing, body)
        if planned is not None and env is not None and not env.turn_keeps(x, y, th, planned,
                                                                           body):
            planned = None
        if planned is None:
            return None
        self._recovery = RecoveryTurn(st.th_unwrapped_rad, planned, self.cfg.route.turn_w_deg_s,
                                      t, body)
        return self._recovery_rate(st, t, t_robot, goal)

    @staticmethod
    def _body(st: RobotState, margin_mm: float = BODY_MARGIN_MM) -> Body:
        """The robot's footprint about its axle, from its parameters, and the clearance kept
        to the echoes while turning (mm)."""
        p = st.params
        return Body(p.length_front_mm, p.length_rear_mm, p.width_mm / 2.0, margin_mm)

    def _restart_fusion(self, goal: list[float]) -> None:
        """Start the fusion afresh (filters, supervisor) toward ``goal`` after a manoeuvre."""
        self.core.reset()
        self.core.set_goal((goal[0], goal[1]))

    def _echoes(self, st: RobotState, t_robot: float,
                ranges: FloatArray | None = None) -> FloatArray:
        """The sonar echoes of ``ranges`` (the held ranges when None) in the robot frame, mm,
        out to the sight."""
        if ranges is None:
            cfg = self.cfg.loop
            ranges = st.held_ranges(t_robot, cfg.sonar_max_age_s, cfg.sonar_hold_s)
        return st.echo_points(ranges, _BODY_SIGHT_MM)

    def _anchor_step(self, t: float) -> None:
        """After a reconnect: start the window of held echoes at the first SIP, and at its
        end move the origin by the correction the grid gives (after the cycle's command)."""
        assert self._anchor_due is not None and self.replanner is not None
        lp = self.cfg.loop
        if self._anchor_due < 0.0:
            self._anchor_due = t + lp.reanchor_s
            return
        if t < self._anchor_due:
            return
        self._anchor_due = None
        x0, y0, th0 = self.origin
        fix = self.replanner.anchor((x0, y0), lp.reanchor_reach_mm,
                                    math.radians(lp.reanchor_reach_deg))
        if fix is None:
            return
        dx, dy, dth, gain = fix
        # a rotation about the pivot (the origin's position): the origin itself only turns
        th = th0 + dth
        self.origin = (x0 + dx, y0 + dy, math.atan2(math.sin(th), math.cos(th)))
        if self.safety is not None:
            self.safety.reanchored(t, dx, dy, dth, gain)

    def _map_from_pose(self) -> bool:
        """Whether the pose is sure enough to map from (always without a localizer). When a
        localizer stops being sure (a kidnap, a lost robot), what the grid found from the
        pose so far is dropped: it was drawn where the robot was not."""
        sure = self.localizer is None or self.localizer.sure()
        if not sure and self._mapping_sure and self.replanner is not None:
            self.replanner.forget()
        self._mapping_sure = sure
        return sure

    def _early_replan_due(self, t: float, safety: Safety) -> bool:
        """Without a map: whether the robot has gone ``loop.replan_after_s`` without
        progress (mission s ``t``), and the grid has not been asked in the last
        ``replan_after_s``: asked after 10 s without progress, and every 10 s after while none
        comes (the sonar has seen more of the dead end by then). A retrace or a recovery turn
        under way is let finish."""
        after = self.cfg.loop.replan_after_s
        rp = self.replanner
        if (after <= 0.0 or rp is None or rp.base is not None or self._retrace is not None
                or self._recovery is not None):
            return False
        since = safety.progress_since_s
        if t - since < after or (since == self._early_replan_from
                                 and t - self._early_asked_s < after):
            return False
        self._early_replan_from = since
        self._early_asked_s = t
        return True

    def _replan(self, t: float, x: float, y: float, goal: list[float], safety: Safety,
                early: bool = False) -> bool:
        """No progress: a route to the goal round what the sonar has seen (and the map, when
        the grid has one), if the replanner has one that turns somewhere (a straight line is
        what failed), and this mission has replans left. Whether it took one; when the grid
        leaves no route at all, the mission ends ``unreachable`` in this cycle. ``early``:
        asked before the window ends; such a route is not counted, and the window runs on."""
        rp = self.replanner
        if rp is None or not self.cfg.loop.replans or not self._mapping_sure or (
                self.route is not None and not self._grid_route and rp.base is None):
            return False  # a route given from outside on no map, or a pose not to map from
        points = rp.plan((x, y), (goal[0], goal[1]), _SURE_OCCUPIED if early else None)
        if points is None:
            if early:
                return False  # the window asks again, on the grid's own threshold
            self._unreachable = _UNREACHABLE
            return True
        if len(points) < 3:  # [] too: none to take
            return False
        if early and not _turns_back(points, (x, y), (goal[0], goal[1])):
            return False
        if not early:
            if self._replans >= self.cfg.loop.replans:
                return False
            self._replans += 1
        self._take_route(t, x, y, points, safety, rerouted=early)
        self._grid_route = True
        return True

    def _take_route(self, t: float, x: float, y: float, points: list[tuple[float, float]],
                    safety: Safety, rerouted: bool = False) -> None:
        """Follow ``points`` (mm, from the robot's position to the goal) from now on; the
        watchdog told of a replan (a new window) or, ``rerouted``, of a route that only
        replaces one that failed (the same window)."""
        self.route = WaypointFollower.configured(points, self.cfg.route,
                                                 self.cfg.controllers.w_max_deg_s)
        self.core.start_leg(0)
        left = self.route.remaining_mm(x, y)
        (safety.rerouted if rerouted else safety.replanned)(t, left)

    def _check_route(self, t: float, x: float, y: float, safety: Safety) -> None:
        """A route (a map's, or without a map the grid's) that runs into what the sonar has
        found since: plan again from (x, y) mm and take the new route (no replan is counted:
        the way is still being found). Without a map only cells above ``_SURE_OCCUPIED``
        count. No route at all ends the mission ``unreachable`` at the next cycle, once the
        robot is within ``loop.unreachable_sight_mm`` of where its route is blocked: an echo
        seen from afar is drawn across half a metre of cells, and a doorway may look closed
        until the robot sees it from near."""
        rp, route = self.replanner, self.route
        if rp is None or route is None:
            return
        rc = self.cfg.route
        level = None if rp.base is not None else _SURE_OCCUPIED
        block = rp.blocking([(x, y), *route.points[route.index + 1:]],
                            rc.robot_radius_mm + rc.margin_mm, level)
        if block is None:
            return
        points = rp.plan((x, y), (self._goal[0], self._goal[1]), level)
        if points:
            self._take_route(t, x, y, points, safety, rerouted=True)
        elif points == []:
            return  # a way is left, none to follow: the route and the watchdog go on
        elif math.hypot(block[0] - x, block[1] - y) <= self.cfg.loop.unreachable_sight_mm:
            self._unreachable = _UNREACHABLE

    def _start_recovery(self, st: RobotState, t: float, t_robot: float, x: float, y: float,
                        th: float, target: tuple[float, float]) -> Verdict:
        """No progress for a window: plan a turn on the spot to the open heading nearest
        ``target`` (mm) whose sweep clears the sonar echoes and drive on with it; with no
        turn clear, reverse out of the wedge when the way back is clear (the turn is tried
        again after it); else end ``no_progress``."""
        if self._plan_recovery_turn(st, t, t_robot, x, y, th, target):
            return Verdict("drive", note="recovery turn")
        safety = self.safety
        assert safety is not None
        if clear_behind(self._echoes(st, t_robot), self._body(st),
                        self.cfg.loop.backoff_distance_mm):
            self._turn_after_backoff = True
            return safety.back_off(t, x, y, "no progress, no turn clear: backing off")
        if self._start_retrace(st, t, t_robot, (x, y, th), safety,
                               "no progress, no turn clear"):
            return Verdict("drive", note="no progress, no turn clear: retracing the way in")
        return Verdict("end", "no_progress",
                       "no progress toward the goal, and neither a turn to face it nor the way "
                       "back is clear of the sonar echoes")

    def _start_retrace(self, st: RobotState, t: float, t_robot: float,
                       at: tuple[float, float, float], safety: Safety, why: str) -> bool:
        """Back out along the way in (``loop.retrace_mm`` of the trail) from mission time
        ``t`` (s) and map pose ``at`` (mm, mm, rad), if retracing is on, the trail is long
        enough, and it lies behind the robot or the turn back to it is clear; whether it
        started."""
        lp = self.cfg.loop
        if lp.retrace_mm <= 0.0 or self._trail.length_mm < _RETRACE_MIN_MM:
            return False
        retrace = Retrace(self._trail.back(lp.retrace_mm), lp.backoff_speed_mm_s, t)
        pose = _odometry_pose(st)
        if not retrace.starts(*pose):
            # turned since it drove in: the turn back first, if its sweep is clear as a
            # route's turn on the spot must be (the echoes, and on a map the envelope)
            turn = retrace.align_rad(*pose)
            body = self._body(st)
            env = self.envelope
            if not (sweep_is_clear(self._guard_points(st, t_robot), turn, body)
                    and (env is None or env.turn_keeps(*at, turn, body))):
                return False
            retrace.align()
        self._retrace = retrace
        self._recovery = None
        safety.report.retraces += 1
        safety.report.events.append({"t": round(t, 3), "event": "retrace", "why": why,
                                     "path_mm": round(self._retrace.length_mm, 1)})
        return True

    def _retrace_command(self, st: RobotState, t: float, t_robot: float, x: float, y: float,
                         th: float, target: tuple[float, float]) -> tuple[float, float] | None:
        """The retrace's command now (mm/s, deg/s), or None once it is over (the far end of
        the trail, out of time, off the trail, the trail no longer behind, or an echo just
        behind the rear): the fusion then starts afresh, after the recovery turn toward
        ``target`` if one is clear now."""
        rec = self._retrace
        assert rec is not None
        ox, oy, oth = _odometry_pose(st)
        cmd = rec.command(ox, oy, oth, t, (st.v_mm_s, st.w_deg_s))
        body = self._body(st, 0.0)
        if cmd is not None and not clear_behind(self._echoes(st, t_robot), body,
                                                _RETRACE_STOP_MM, 0.0):
            cmd = None
        if cmd is None:
            self._retrace = None
            self._trail.clear()
            self._restart_fusion(self._goal)
            self._plan_recovery_turn(st, t, t_robot, x, y, th, target)
        return cmd

    def _plan_recovery_turn(self, st: RobotState, t: float, t_robot: float, x: float, y: float,
                            th: float, target: tuple[float, float]) -> bool:
        """Plan the recovery turn toward ``target`` (mm) if one is clear now; whether it was."""
        body = self._body(st)
        bearing = math.atan2(target[1] - y, target[0] - x) - th
        turn = plan_turn(self._echoes(st, t_robot), bearing, body)
        if turn is None:
            return False
        self._recovery = RecoveryTurn(st.th_unwrapped_rad, turn, self.cfg.route.turn_w_deg_s,
                                      t, body)
        return True

    def _recovery_rate(self, st: RobotState, t: float, t_robot: float,
                       goal: list[float]) -> float | None:
        """The recovery turn's rotation now (deg/s), or None once it is over (done, out of
        time, or the rest of its sweep no longer clear): the fusion then starts afresh."""
        rec = self._recovery
        assert rec is not None
        rate = rec.rate(st.th_unwrapped_rad, t)
        if rate is not None and not sweep_is_clear(
                self._echoes(st, t_robot), rec.left_rad(st.th_unwrapped_rad), rec.body):
            rate = None
        if rate is None:
            self._recovery = None
            self._restart_fusion(goal)
        return rate

    def _follow(self, x: float, y: float, goal: list[float],
                err: float) -> tuple[tuple[float, float], float]:
        """(where R2 steers, distance left in mm): the active waypoint and the distance along
        the route with a route (a new waypoint starts a new supervisor phase), else the goal
        and the straight-line error."""
        route = self.route
        if route is None:
            return (goal[0], goal[1]), err
        if route.update(x, y):
            self.core.start_leg(route.index)
        return route.target, route.remaining_mm(x, y)

    def _send_enable(self) -> None:
        """ENABLE 1 (the motors watchdog's retry)."""
        self.driver.send(Command.ENABLE, 1)
