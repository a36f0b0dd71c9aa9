"""Every key suffix's schema, and the one function that checks a received payload."""

from __future__ import annotations

from pydantic import BaseModel, ValidationError

from p2dx_interface import keys
from p2dx_interface.control import (
    CmdVelInput,
    GoalInput,
    InitialPoseInput,
    InitialPoseReply,
    MotorsInput,
    MotorsReply,
    StatusInput,
    StatusReply,
    StopInput,
)
from p2dx_interface.errors import PayloadError
from p2dx_interface.nav import (
    NavCancelInput,
    NavCancelReply,
    NavFeedbackPayload,
    NavGoalInput,
    NavGoalReply,
    NavResultPayload,
    NavResultQuery,
)
from p2dx_interface.telemetry import (
    CommandPayload,
    FusionPayload,
    GridPayload,
    HealthPayload,
    StatePayload,
)

__all__ = ["SCHEMAS", "REQUESTS", "REPLIES", "validate_payload", "validate_model"]

#: what is published on each key (and what a recording holds)
SCHEMAS: dict[str, type[BaseModel]] = {
    keys.STATE: StatePayload,
    keys.FUSION: FusionPayload,
    keys.COMMAND: CommandPayload,
    keys.HEALTH: HealthPayload,
    keys.GRID: GridPayload,
    keys.GOAL: GoalInput,
    keys.STOP: StopInput,
    keys.CMD_VEL: CmdVelInput,
    keys.NAV_FEEDBACK: NavFeedbackPayload,
    keys.NAV_RESULT: NavResultPayload,
}

#: what a query on each queryable key carries
REQUESTS: dict[str, type[BaseModel]] = {
    keys.NAV_GOAL: NavGoalInput,
    keys.NAV_CANCEL: NavCancelInput,
    keys.NAV_RESULT: NavResultQuery,
    keys.MOTORS: MotorsInput,
    keys.STATUS: StatusInput,
    keys.INITIAL_POSE: InitialPoseInput,
}

#: what each queryable key answers
REPLIES: dict[str, type[BaseModel]] = {
    keys.NAV_GOAL: NavGoalReply,
    keys.NAV_CANCEL: NavCancelReply,
    keys.NAV_RESULT: NavResultPayload,
    keys.MOTORS: MotorsReply,
    keys.STATUS: StatusReply,
    keys.INITIAL_POSE: InitialPoseReply,
}


def validate_model(model: type[BaseModel], suffix: str, data: bytes, *,
                   max_payload_bytes: int = 4096, goal_bound_m: float = 1000.0) -> BaseModel:
    """Parse and validate ``data`` (JSON bytes) as ``model`` for key ``suffix``.

    Oversized payloads (> max_payload_bytes) are rejected before parsing; goals are bounded by
    goal_bound_m (metres). Raises PayloadError (kinds: oversized, json, schema); its reason
    names the first field at fault.
    """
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


def validate_payload(suffix: str, data: bytes, *, max_payload_bytes: int = 4096,
                     goal_bound_m: float = 1000.0) -> BaseModel:
    """Parse and validate ``data`` against the published/input model for key ``suffix``.

    Raises PayloadError (kinds: oversized, json, schema, unknown_key).
    """
    model = SCHEMAS.get(suffix)
    if model is None:
        raise PayloadError(suffix, "unknown_key", f"no schema for key suffix {suffix!r}")
    return validate_model(model, suffix, data, max_payload_bytes=max_payload_bytes,
                          goal_bound_m=goal_bound_m)
