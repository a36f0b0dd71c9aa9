"""Plain records handed from the control loop to its listeners (telemetry, recorder, metrics).

Units: positions mm, headings rad, linear velocity mm/s, angular velocity deg/s, time s
(monotonic clock of the loop, or simulated time in lockstep), ranges mm (``inf`` = no echo,
``nan`` = no fresh reading).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from p2dx_records import quick_init

__all__ = [
    "StateSample",
    "ControllerOutput",
    "CycleRecord",
    "CommandSample",
    "HealthSample",
    "GoalRequest",
    "StopRequest",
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


@dataclass(frozen=True, slots=True)
class GoalRequest:
    """A validated new goal for the loop, in mm (world frame)."""

    x_mm: float
    y_mm: float


@dataclass(frozen=True, slots=True)
class StopRequest:
    """A validated stop request for the loop."""

    reason: str = ""
