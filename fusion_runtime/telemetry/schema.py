"""Versioned pydantic models of every telemetry payload, the input requests they yield, and the
error tree of the telemetry package (no Zenoh import here: the loop may use the requests).

Exceptions::

    TelemetryError                      base of everything telemetry raises
    ├── TelemetryConfigError(ValueError) bad robot name, bad endpoint, port already in use
    └── PayloadError(ValueError)         a received payload is oversized, not JSON or off-schema

JSON has no ``inf``/``nan``: wherever a record holds a non-finite float the payload holds
``null`` (sonar: no echo or no fresh reading; covariance: ∞ = eliminated; distances: nothing
in range). Units follow the records: mm, mm/s, deg/s, rad, s.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator

from fusion_runtime.records import (
    CommandSample,
    ControllerOutput,
    CycleRecord,
    GoalRequest,
    HealthSample,
    StateSample,
    StopRequest,
)

__all__ = [
    "TelemetryError",
    "TelemetryConfigError",
    "PayloadError",
    "StatePayload",
    "ControllerPayload",
    "FusionPayload",
    "CommandPayload",
    "HealthPayload",
    "GoalInput",
    "StopInput",
    "GoalRequest",
    "StopRequest",
    "SCHEMAS",
    "OUTPUT_SUFFIXES",
    "INPUT_SUFFIXES",
    "validate_payload",
    "validate_robot_name",
    "key_for",
    "key_suffix",
]


class TelemetryError(Exception):
    """Base of every error raised by the telemetry modules."""


class TelemetryConfigError(TelemetryError, ValueError):
    """Telemetry settings that cannot work (robot name, endpoint, port in use)."""


class PayloadError(TelemetryError, ValueError):
    """A received payload was rejected; ``kind`` says why, ``suffix`` names the key suffix.

    kinds: ``"oversized"`` (more bytes than allowed, not parsed), ``"json"`` (not UTF-8 JSON),
    ``"schema"`` (valid JSON, wrong fields/types/values), ``"unknown_key"`` (no schema).
    """

    def __init__(self, suffix: str, kind: str, reason: str) -> None:
        super().__init__(f"{suffix}: {kind}: {reason}")
        self.suffix = suffix
        self.kind = kind
        self.reason = reason


_ROBOT_RE = re.compile(r"[A-Za-z0-9_-]+")


def validate_robot_name(name: str) -> str:
    """Return ``name`` if it is a valid key segment ([A-Za-z0-9_-]+), else raise
    TelemetryConfigError naming it."""
    if not isinstance(name, str) or _ROBOT_RE.fullmatch(name) is None:
        raise TelemetryConfigError(
            f"telemetry robot name {name!r} is invalid: use letters, digits, '_' or '-'"
        )
    return name


def key_for(robot: str, suffix: str) -> str:
    """Key expression ``p2dx/<robot>/<suffix>``."""
    return f"p2dx/{robot}/{suffix}"


def key_suffix(key: str) -> str:
    """Last segment of a key expression (``p2dx/r1/state`` -> ``state``)."""
    return key.rsplit("/", 1)[-1]


def _finite(x: float) -> float | None:
    """``x`` if finite, else None (JSON has no inf/nan)."""
    return x if math.isfinite(x) else None


def _finite_all(xs: Iterable[float]) -> list[float | None]:
    return [_finite(x) for x in xs]


class _Payload(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, serialize_by_alias=True)


class StatePayload(_Payload):
    """``p2dx/<robot>/state``: one SIP. Pose mm/rad, speeds mm/s and deg/s, battery V."""

    schema_: Literal["p2dx.state/1"] = Field(default="p2dx.state/1", alias="schema")
    robot: str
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
    sonar_mm: list[float | None]

    @classmethod
    def from_record(cls, s: StateSample, robot: str) -> StatePayload:
        """Build from a StateSample; non-finite sonar ranges become null."""
        return cls(
            robot=robot, t=s.t, x_mm=s.x_mm, y_mm=s.y_mm, th_rad=s.th_rad, v_mm_s=s.v_mm_s,
            w_deg_s=s.w_deg_s, left_mm_s=s.left_mm_s, right_mm_s=s.right_mm_s,
            battery_v=s.battery_v, stall_left=s.stall_left, stall_right=s.stall_right,
            motors_enabled=s.motors_enabled, sonar_mm=_finite_all(s.sonar_mm),
        )


class ControllerPayload(_Payload):
    """One controller inside a fusion payload; covariance null = ∞ (eliminated)."""

    name: str
    v_mm_s: float | None
    w_deg_s: float | None
    energy: float | None
    in_context: bool
    covariance_v: float | None
    covariance_w: float | None
    active: bool

    @classmethod
    def from_record(cls, c: ControllerOutput) -> ControllerPayload:
        """Build from a ControllerOutput."""
        return cls(
            name=c.name, v_mm_s=_finite(c.v_mm_s), w_deg_s=_finite(c.w_deg_s),
            energy=_finite(c.energy), in_context=c.in_context,
            covariance_v=_finite(c.covariance_v), covariance_w=_finite(c.covariance_w),
            active=c.active,
        )


class FusionPayload(_Payload):
    """``p2dx/<robot>/fusion``: one control cycle (percept, R1..R4, controllers, fused output)."""

    schema_: Literal["p2dx.fusion/1"] = Field(default="p2dx.fusion/1", alias="schema")
    robot: str
    cycle: int
    t: float
    x_mm: float
    y_mm: float
    th_rad: float
    goal_x_mm: float
    goal_y_mm: float
    d_min_mm: float | None
    d_left_mm: float | None
    d_right_mm: float | None
    fuzzy_r: list[float | None] = Field(min_length=4, max_length=4)
    controllers: list[ControllerPayload]
    active: list[str]
    fused_v_mm_s: float | None
    fused_w_deg_s: float | None
    total_energy: float | None
    phase: int
    phase_changed: bool
    eliminated: list[str]
    compute_s: float
    late: bool
    notes: list[str]
    waypoint: int = -1  # active waypoint of the route (0-based); -1 = no route

    @classmethod
    def from_record(cls, r: CycleRecord, robot: str) -> FusionPayload:
        """Build from a CycleRecord; ``active`` lists the controllers fused this cycle."""
        return cls(
            robot=robot, cycle=r.cycle, t=r.t, x_mm=r.x_mm, y_mm=r.y_mm, th_rad=r.th_rad,
            goal_x_mm=r.goal_x_mm, goal_y_mm=r.goal_y_mm, d_min_mm=_finite(r.d_min_mm),
            d_left_mm=_finite(r.d_left_mm), d_right_mm=_finite(r.d_right_mm),
            fuzzy_r=_finite_all(r.fuzzy_r),
            controllers=[ControllerPayload.from_record(c) for c in r.controllers],
            active=[c.name for c in r.controllers if c.active],
            fused_v_mm_s=_finite(r.fused_v_mm_s), fused_w_deg_s=_finite(r.fused_w_deg_s),
            total_energy=_finite(r.total_energy), phase=r.phase, phase_changed=r.phase_changed,
            eliminated=list(r.eliminated), compute_s=r.compute_s, late=r.late,
            notes=list(r.notes), waypoint=r.waypoint,
        )


class CommandPayload(_Payload):
    """``p2dx/<robot>/command``: the VEL (mm/s) and RVEL (deg/s) actually sent."""

    schema_: Literal["p2dx.command/1"] = Field(default="p2dx.command/1", alias="schema")
    robot: str
    t: float
    cycle: int
    vel_mm_s: int
    rvel_deg_s: int

    @classmethod
    def from_record(cls, c: CommandSample, robot: str) -> CommandPayload:
        """Build from a CommandSample."""
        return cls(robot=robot, t=c.t, cycle=c.cycle, vel_mm_s=c.vel_mm_s,
                   rvel_deg_s=c.rvel_deg_s)


class HealthPayload(_Payload):
    """``p2dx/<robot>/health``: link and loop health (rates Hz, latencies µs, counters)."""

    schema_: Literal["p2dx.health/1"] = Field(default="p2dx.health/1", alias="schema")
    robot: str
    t: float
    link: str
    sip_rate_hz: float | None
    checksum_errors: int
    resyncs: int
    skipped_bytes: int
    cycle_p50_us: float | None
    cycle_p99_us: float | None
    late_cycles: int
    cycles: int
    telemetry_dropped: int
    rejected_inputs: int
    motors: str = "on"
    motors_wait_s: float = 0.0
    stalls: int = 0
    backoffs: int = 0
    recoveries: int = 0
    turn_guards: int = 0

    @classmethod
    def from_record(cls, h: HealthSample, robot: str) -> HealthPayload:
        """Build from a HealthSample."""
        return cls(
            robot=robot, t=h.t, link=h.link, sip_rate_hz=_finite(h.sip_rate_hz),
            checksum_errors=h.checksum_errors, resyncs=h.resyncs, skipped_bytes=h.skipped_bytes,
            cycle_p50_us=_finite(h.cycle_p50_us), cycle_p99_us=_finite(h.cycle_p99_us),
            late_cycles=h.late_cycles, cycles=h.cycles, telemetry_dropped=h.telemetry_dropped,
            rejected_inputs=h.rejected_inputs, motors=h.motors, motors_wait_s=h.motors_wait_s,
            stalls=h.stalls, backoffs=h.backoffs, recoveries=h.recoveries,
            turn_guards=h.turn_guards,
        )


class _Input(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, serialize_by_alias=True)


class GoalInput(_Input):
    """``p2dx/<robot>/goal`` input: a goal in metres, world (odometry) frame.

    |x|, |y| must not exceed the bound passed as validation context ``goal_bound_m``
    (default 1000 m); NaN and ±inf are rejected; ints are accepted as floats.
    """

    schema_: Literal["p2dx.goal/1"] = Field(default="p2dx.goal/1", alias="schema")
    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)

    @field_validator("x", "y")
    @classmethod
    def _within_bound(cls, value: float, info: ValidationInfo) -> float:
        ctx = info.context if isinstance(info.context, dict) else {}
        bound = float(ctx.get("goal_bound_m", 1000.0))
        if abs(value) > bound:
            raise ValueError(f"|{info.field_name}| = {abs(value)} m exceeds {bound} m")
        return value

    def to_request(self) -> GoalRequest:
        """The loop-side request, in mm."""
        return GoalRequest(x_mm=self.x * 1000.0, y_mm=self.y * 1000.0)


class StopInput(_Input):
    """``p2dx/<robot>/stop`` input: ``{}`` or ``{"reason": "..."}`` (at most 200 chars)."""

    schema_: Literal["p2dx.stop/1"] = Field(default="p2dx.stop/1", alias="schema")
    reason: str = Field(default="", max_length=200)

    def to_request(self) -> StopRequest:
        """The loop-side request."""
        return StopRequest(reason=self.reason)


SCHEMAS: dict[str, type[BaseModel]] = {
    "state": StatePayload,
    "fusion": FusionPayload,
    "command": CommandPayload,
    "health": HealthPayload,
    "goal": GoalInput,
    "stop": StopInput,
}

# suffix -> (record -> payload) for the published keys; the record types decide the key.
OUTPUT_SUFFIXES: dict[type, tuple[str, Callable[[Any, str], BaseModel]]] = {
    StateSample: ("state", StatePayload.from_record),
    CycleRecord: ("fusion", FusionPayload.from_record),
    CommandSample: ("command", CommandPayload.from_record),
    HealthSample: ("health", HealthPayload.from_record),
}

INPUT_SUFFIXES: tuple[str, ...] = ("goal", "stop")


def validate_payload(
    suffix: str, data: bytes, *, max_payload_bytes: int = 4096, goal_bound_m: float = 1000.0
) -> BaseModel:
    """Parse and validate ``data`` (JSON bytes) against the model for key ``suffix``.

    Oversized payloads (> max_payload_bytes) are rejected before parsing; goals are bounded by
    goal_bound_m (metres). Raises PayloadError (kinds: oversized, json, schema, unknown_key).
    """
    model = SCHEMAS.get(suffix)
    if model is None:
        raise PayloadError(suffix, "unknown_key", f"no schema for key suffix {suffix!r}")
    if len(data) > max_payload_bytes:
        raise PayloadError(suffix, "oversized", f"{len(data)} bytes > {max_payload_bytes}")
    try:
        return model.model_validate_json(data, context={"goal_bound_m": goal_bound_m})
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        kind = "json" if any(e["type"] == "json_invalid" for e in errors) else "schema"
        first = errors[0] if errors else {"loc": (), "msg": str(exc)}
        where = ".".join(str(p) for p in first["loc"]) or "payload"
        raise PayloadError(suffix, kind, f"{where}: {first['msg']}") from exc
