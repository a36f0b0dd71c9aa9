"""What a client sends the robot and what it answers: goals and stops for ``p2dx run``; teleop
speeds, motors and status for ``p2dx serve``.

Inputs are strict: unknown fields, wrong types, NaN or ±inf and values out of range are
errors (``validate_payload`` turns them into PayloadError). Ints are accepted as floats.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from p2dx_interface.telemetry import BatteryLevel, Mode, Payload

__all__ = [
    "Input", "GoalInput", "StopInput", "CmdVelInput", "MotorsInput", "MotorsReply",
    "StatusInput", "StatusReply", "ErrorReply", "V_LIMIT_MM_S", "W_LIMIT_DEG_S", "bounded",
    "InitialPoseInput", "InitialPoseReply",
]

#: the largest teleop speeds taken (mm/s, deg/s): above any Pioneer's top speeds
V_LIMIT_MM_S = 2000.0
W_LIMIT_DEG_S = 360.0


class Input(BaseModel):
    """Base of every input and request: strict, unknown fields are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, serialize_by_alias=True)


def bounded(value: float | None, info: ValidationInfo) -> float | None:
    """``value`` if |value| is within the validation context's ``goal_bound_m`` (default
    1000 m), else ValueError naming the field."""
    if value is None:
        return value
    ctx = info.context if isinstance(info.context, dict) else {}
    bound = float(ctx.get("goal_bound_m", 1000.0))
    if abs(value) > bound:
        raise ValueError(f"|{info.field_name}| = {abs(value)} m exceeds {bound} m")
    return value


class GoalInput(Input):
    """``p2dx/<robot>/goal`` input of ``p2dx run``: a goal in metres, world (odometry) frame.

    |x|, |y| must not exceed the bound passed as validation context ``goal_bound_m``
    (default 1000 m); NaN and ±inf are rejected.
    """

    schema_: Literal["p2dx.goal/1"] = Field(default="p2dx.goal/1", alias="schema")
    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)

    @field_validator("x", "y")
    @classmethod
    def _within_bound(cls, value: float, info: ValidationInfo) -> float | None:
        return bounded(value, info)


class StopInput(Input):
    """``p2dx/<robot>/stop`` input of ``p2dx run``: ``{}`` or ``{"reason": "..."}`` (≤ 200
    characters)."""

    schema_: Literal["p2dx.stop/1"] = Field(default="p2dx.stop/1", alias="schema")
    reason: str = Field(default="", max_length=200)


class CmdVelInput(Input):
    """``p2dx/<robot>/cmd_vel``, streamed: teleop speeds, mm/s forward and deg/s
    counter-clockwise. The robot stops when none arrives for ``teleop.timeout_s``."""

    schema_: Literal["p2dx.cmd_vel/1"] = Field(default="p2dx.cmd_vel/1", alias="schema")
    v_mm_s: float = Field(allow_inf_nan=False, ge=-V_LIMIT_MM_S, le=V_LIMIT_MM_S)
    w_deg_s: float = Field(allow_inf_nan=False, ge=-W_LIMIT_DEG_S, le=W_LIMIT_DEG_S)


class MotorsInput(Input):
    """``p2dx/<robot>/motors`` query: switch the motors on or off."""

    schema_: Literal["p2dx.motors/1"] = Field(default="p2dx.motors/1", alias="schema")
    enable: bool


class MotorsReply(Payload):
    """The answer to a motors query, sent once the SIPs show the motors as asked (``ok``) or
    with the reason they are not (``ok`` false). ``tries``: ENABLE commands sent."""

    schema_: Literal["p2dx.motors_reply/1"] = Field(default="p2dx.motors_reply/1",
                                                    alias="schema")
    robot: str
    enable: bool
    ok: bool
    motors_enabled: bool | None
    tries: int
    reason: str = ""


class InitialPoseInput(Input):
    """``p2dx/<robot>/initial_pose`` query: the robot is at x, y (m) facing th (deg, map
    frame), give or take std_xy_m and std_th_deg (1 sigma); RViz's "2D Pose Estimate".
    |x|, |y| are bounded as goals are."""

    schema_: Literal["p2dx.initial_pose/1"] = Field(default="p2dx.initial_pose/1",
                                                    alias="schema")
    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)
    th: float = Field(allow_inf_nan=False, ge=-360.0, le=360.0)
    std_xy_m: float = Field(0.25, allow_inf_nan=False, ge=0.0, le=100.0)
    std_th_deg: float = Field(10.0, allow_inf_nan=False, ge=0.0, le=360.0)

    @field_validator("x", "y")
    @classmethod
    def _within_bound(cls, value: float, info: ValidationInfo) -> float | None:
        return bounded(value, info)


class InitialPoseReply(Payload):
    """The answer to an initial pose: ``ok`` once the particles are spread there (pose in
    mm and rad), else ``ok`` false with the reason (localization off, no link)."""

    schema_: Literal["p2dx.initial_pose_reply/1"] = Field(default="p2dx.initial_pose_reply/1",
                                                          alias="schema")
    robot: str
    ok: bool
    x_mm: float | None = None
    y_mm: float | None = None
    th_rad: float | None = None
    reason: str = ""


class StatusInput(Input):
    """``p2dx/<robot>/status`` query: ``{}``."""

    schema_: Literal["p2dx.status_query/1"] = Field(default="p2dx.status_query/1",
                                                    alias="schema")


class StatusReply(Payload):
    """The answer to a status query: connection, mode, pose (mm, rad, in ``frame``), battery,
    the active goal and the service's counters. ``uptime_s`` is host seconds since start."""

    schema_: Literal["p2dx.status/1"] = Field(default="p2dx.status/1", alias="schema")
    robot: str
    link: str
    mode: Mode
    frame: Literal["odometry", "map"]
    uptime_s: float
    connected_s: float
    x_mm: float | None
    y_mm: float | None
    th_rad: float | None
    battery_v: float | None
    battery: BatteryLevel
    motors_enabled: bool | None
    active_goal: str | None
    unobserved_mm: float
    counters: dict[str, Any]


class ErrorReply(Payload):
    """An error reply to a query (``reply_err``): the request was not taken. ``kind``:
    ``oversized``, ``json``, ``schema`` (see PayloadError), ``unknown_goal``, ``active`` (the
    goal has no result yet), ``busy`` (the service did not answer in time) or ``closing``."""

    schema_: Literal["p2dx.error/1"] = Field(default="p2dx.error/1", alias="schema")
    robot: str
    kind: str
    reason: str
