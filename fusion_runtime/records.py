"""Plain records handed from the control loop to its listeners (telemetry, recorder, metrics).

Units: positions mm, headings rad, linear velocity mm/s, angular velocity deg/s, time s
(monotonic clock of the loop, or simulated time in lockstep), ranges mm (``inf`` = no echo,
``nan`` = no fresh reading).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from p2dx_records import quick_init

__all__ = [
    "StateSample",
    "ControllerOutput",
    "CycleRecord",
    "CommandSample",
    "HealthSample",
    "GridSample",
    "GoalRequest",
    "StopRequest",
    "NavFeedbackSample",
    "NavResultSample",
    "Reply",
    "CmdVelRequest",
    "NavGoalRequest",
    "CancelRequest",
    "MotorsRequest",
    "InitialPoseRequest",
    "ServiceRequest",
    "RequestSource",
    "Dropping",
    "LoopTelemetry",
    "PoseCorrector",
]


@quick_init
@dataclass(frozen=True, slots=True)
class StateSample:
    """Robot state as decoded from one SIP."""

    t: float
    x_mm: float
    y_mm: float
    th_rad: float
    v_mm_s: float
    w_deg_s: float
    left_mm_s: float
    right_mm_s: float
    battery_v: float
    stall_left: bool
    stall_right: bool
    motors_enabled: bool
    sonar_mm: tuple[float, ...]
    mode: str = "navigate"  # "idle" | "teleop" | "navigate" (p2dx serve's mode)
    frame: str = "odometry"  # "odometry" (at the first connect) | "map"
    pose_source: str = "odometry"  # "odometry" (dead reckoning) | "mcl" (localized on the map)
    # the localized pose's covariance (xx, xy, yy mm^2; th th rad^2); () without localization
    pose_cov: tuple[float, ...] = ()
    # with localization: where dead reckoning alone would put the robot (mm, same frame)
    odom_x_mm: float | None = None
    odom_y_mm: float | None = None


@quick_init
@dataclass(frozen=True, slots=True)
class ControllerOutput:
    """One controller's contribution in a cycle."""

    name: str  # "corridor" | "goal" | "avoid" | "wall"
    v_mm_s: float
    w_deg_s: float
    energy: float  # normalized Lyapunov energy V >= 0
    in_context: bool
    covariance_v: float  # R as used by the DIF for v (inf = eliminated)
    covariance_w: float  # R as used by the DIF for omega (inf = eliminated)
    active: bool  # contributes to the fusion this cycle


@quick_init
@dataclass(frozen=True, slots=True)
class CycleRecord:
    """Everything one control cycle computed, in the order it computed it."""

    cycle: int
    t: float
    x_mm: float
    y_mm: float
    th_rad: float
    goal_x_mm: float
    goal_y_mm: float
    d_min_mm: float
    d_left_mm: float
    d_right_mm: float
    fuzzy_r: tuple[float, float, float, float]  # R1..R4 from the fuzzy block
    controllers: tuple[ControllerOutput, ...]
    fused_v_mm_s: float
    fused_w_deg_s: float
    total_energy: float
    phase: int
    phase_changed: bool
    eliminated: tuple[str, ...]
    compute_s: float  # wall time spent on this cycle
    late: bool  # missed its deadline
    notes: tuple[str, ...] = field(default=())
    waypoint: int = -1  # active waypoint of a map mission's route (0-based); -1 = no route


@quick_init
@dataclass(frozen=True, slots=True)
class CommandSample:
    """Motion command actually written to the link in one cycle."""

    t: float
    cycle: int
    vel_mm_s: int
    rvel_deg_s: int


@dataclass(frozen=True, slots=True)
class HealthSample:
    """Link and loop health, published about once a second."""

    t: float
    link: str  # "connected" | "stale" | "lost" | "reconnecting" | "closed"
    sip_rate_hz: float
    checksum_errors: int
    resyncs: int
    skipped_bytes: int
    cycle_p50_us: float
    cycle_p99_us: float
    late_cycles: int
    cycles: int
    telemetry_dropped: int
    rejected_inputs: int
    motors: str = "on"  # "on" | "off" (ENABLE being re-sent) | "waiting" (--on-motors-off wait)
    motors_wait_s: float = 0.0  # total time with the motors off while the mission wanted motion
    stalls: int = 0
    backoffs: int = 0
    recoveries: int = 0  # no-progress recovery turns so far
    turn_guards: int = 0  # commands the turn guard changed (a fused turn or a route's turn)
    mode: str = "navigate"  # p2dx serve: "idle" | "teleop" | "navigate"
    battery_v: float = math.nan  # V; nan before the first SIP
    battery: str = "unknown"  # "ok" | "warning" (< 11.75 V) | "error" (< 11.0 V) | "unknown"
    link_tries: int = 0  # connect tries since the link was lost (p2dx serve)
    next_try_s: float = math.nan  # s until the next connect try; nan while connected
    reconnects: int = 0  # links re-established so far
    unobserved_mm: float = 0.0  # how far the robot may have moved unobserved (mm, a bound)
    last_error: str = ""  # why the link went, or why the last connect try failed
    ros_dropped: int = 0  # records the ROS 2 node (serve --ros2) dropped: its queue was full


@dataclass(frozen=True, slots=True)
class GridSample:
    """The mission's sonar occupancy grid (fusion_runtime.mapping), about once a second.

    ``cells``: ``width`` × ``height`` signed bytes, row-major with x fastest, row 0 along the
    grid's lower edge, the corner of cell (0, 0) at (``origin_x_mm``, ``origin_y_mm``) in
    ``frame``; each cell ``resolution_mm`` square. A cell holds -1 where nothing is known,
    else the probability that it is occupied in percent (0–100), as nav_msgs/OccupancyGrid.
    Without a map only the part the sonar has seen is sent. ``found``: cells the sonar found
    occupied that the map does not have (0 without a map)."""

    t: float
    frame: str
    resolution_mm: float
    origin_x_mm: float
    origin_y_mm: float
    width: int
    height: int
    cells: bytes
    found: int = 0


@dataclass(frozen=True, slots=True)
class GoalRequest:
    """A validated new goal for the loop, in mm (world frame)."""

    x_mm: float
    y_mm: float


@dataclass(frozen=True, slots=True)
class StopRequest:
    """A validated stop request for the loop."""

    reason: str = ""


@dataclass(frozen=True, slots=True)
class NavFeedbackSample:
    """One cycle of a navigation goal: pose (mm, rad, the service's frame), distance left
    along the route (m), robot seconds since the goal started and the estimate left (s, nan
    before the robot moved), recovery turns so far, the active waypoint (-1 = none)."""

    t: float
    goal_id: str
    x_mm: float
    y_mm: float
    th_rad: float
    distance_remaining_m: float
    navigation_time_s: float
    estimated_time_remaining_s: float
    recoveries: int
    waypoint: int = -1


@dataclass(frozen=True, slots=True)
class NavResultSample:
    """How one accepted goal ended (``outcome`` one of p2dx_interface.NAV_OUTCOMES); pose mm,
    rad (nan if never seen); ``goal`` as asked; its metrics; its run folder or None."""

    t: float
    goal_id: str
    outcome: str
    message: str
    x_mm: float
    y_mm: float
    th_rad: float
    goal: Mapping[str, Any]
    error_m: float
    navigation_time_s: float
    metrics: Mapping[str, Any]
    run_folder: str | None


class Reply:
    """The answer to a request, set once by the service loop and awaited by the interface
    thread that asked (a query handler): ``send`` never blocks, ``wait`` blocks up to a
    timeout (wall s) and returns None when nothing came."""

    __slots__ = ("_event", "_value")

    def __init__(self) -> None:
        self._event = threading.Event()
        self._value: dict[str, Any] | None = None

    def send(self, value: dict[str, Any]) -> None:
        """Set the answer (the first one wins)."""
        if not self._event.is_set():
            self._value = value
            self._event.set()

    @property
    def done(self) -> bool:
        """Whether an answer was sent."""
        return self._event.is_set()

    def wait(self, timeout_s: float) -> dict[str, Any] | None:
        """The answer, or None after ``timeout_s`` wall seconds without one."""
        return self._value if self._event.wait(timeout_s) else None


@dataclass(frozen=True, slots=True)
class CmdVelRequest:
    """Teleop speeds (mm/s, deg/s) and when they arrived (host monotonic s)."""

    v_mm_s: float
    w_deg_s: float
    received_s: float


@dataclass(frozen=True, slots=True)
class NavGoalRequest:
    """A navigation goal: x, y in mm and th in rad (None: any heading) in the service's frame,
    or a place of its map; answered through ``reply``."""

    x_mm: float | None
    y_mm: float | None
    th_rad: float | None
    place: str | None
    reply: Reply


@dataclass(frozen=True, slots=True)
class CancelRequest:
    """Cancel the active goal, or only the goal ``goal_id``."""

    goal_id: str | None
    reply: Reply


@dataclass(frozen=True, slots=True)
class MotorsRequest:
    """Switch the motors on (True) or off; answered once the SIPs show it, or with why not."""

    enable: bool
    reply: Reply


@dataclass(frozen=True, slots=True)
class InitialPoseRequest:
    """Where the robot is (map frame: x, y mm, th rad), give or take std_xy_mm and
    std_th_rad (1 sigma): localization starts again there."""

    x_mm: float
    y_mm: float
    th_rad: float
    std_xy_mm: float
    std_th_rad: float
    reply: Reply


ServiceRequest = (CmdVelRequest | NavGoalRequest | CancelRequest | MotorsRequest | StopRequest
                  | InitialPoseRequest)


class RequestSource(Protocol):
    """Where a service's requests come from (the Zenoh interface, the ROS 2 node): drained
    once per SIP, with the count of what it refused before the loop saw it."""

    def poll(self) -> list[ServiceRequest]: ...

    @property
    def rejected_total(self) -> int: ...


class Dropping(Protocol):
    """A listener with a bounded queue: how many records it dropped."""

    @property
    def dropped(self) -> int: ...


class PoseCorrector(Protocol):
    """A localizer the loop feeds after each cycle's command (fusion_runtime.localization):
    it answers the map pose (mm, mm, rad) of the odometry origin when it has a new estimate."""

    source: str

    def observe(self, st: Any) -> tuple[float, float, float] | None: ...

    def odometry_restarted(self, origin: tuple[float, float, float], st: Any,
                           unobserved_mm: float = 0.0) -> None: ...

    def set_pose(self, pose: tuple[float, float, float], std_xy_mm: float,
                 std_th_rad: float) -> None: ...

    def covariance(self) -> tuple[float, float, float, float, float, float]: ...

    def sure(self) -> bool: ...

    def stats(self) -> dict[str, Any]: ...


class Replanner(Protocol):
    """What the loop feeds after each cycle's command and asks for a route when it makes no
    progress (fusion_runtime.mapping): readings at a world pose (mm, mm, rad); a route start
    first, goal last (mm), an empty one when a way is left but none to follow, or None when
    there is no way through; whether a route (mm) runs into something found since, and
    where; ``forget`` drops what the sonar found (read from a pose that proved wrong);
    ``sample`` the grid as it stands, for the listeners; ``hold`` keeps the next readings
    aside (the pose is in doubt after a reconnect) until ``anchor`` matches them to the grid
    and says how to move the pose (dx mm, dy mm, dth rad, and its gain in nats), if it
    should.
    ``base``: the map the grid started from, if any (its routes are the grid's to check and
    replace). ``occupied_log_odds``: the level above which a cell counts as found, the
    grid's own when None."""

    base: Any

    def observe(self, st: Any, x_mm: float, y_mm: float, th_rad: float) -> None: ...

    def forget(self) -> None: ...

    def blocking(self, points: Sequence[tuple[float, float]], beyond_mm: float = 0.0,
                 occupied_log_odds: float | None = None) -> tuple[float, float] | None: ...

    def plan(self, start_xy: tuple[float, float], goal_xy: tuple[float, float],
             occupied_log_odds: float | None = None) -> list[tuple[float, float]] | None: ...

    def sample(self, t: float, frame: str) -> GridSample: ...

    def hold(self) -> None: ...

    def anchor(self, pivot_xy: tuple[float, float], reach_mm: float,
               reach_rad: float) -> tuple[float, float, float, float] | None: ...


class LoopTelemetry(Dropping, Protocol):
    """What a mission's loop asks of its telemetry: the goal and stop inputs received since
    the last call, what it refused, and what it dropped."""

    def poll_inputs(self) -> list[GoalRequest | StopRequest]: ...

    @property
    def rejected_total(self) -> int: ...
