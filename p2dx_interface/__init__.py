"""The robot's Zenoh interface as data: key names, versioned payload models and their
validation. Both sides import it, the service (``fusion_runtime``) and its clients
(``p2dx_client``); it imports nothing of this project but pydantic models of its own."""

from p2dx_interface import keys
from p2dx_interface.control import (
    CmdVelInput,
    ErrorReply,
    GoalInput,
    InitialPoseInput,
    InitialPoseReply,
    MotorsInput,
    MotorsReply,
    StatusInput,
    StatusReply,
    StopInput,
)
from p2dx_interface.errors import PayloadError, TelemetryConfigError, TelemetryError
from p2dx_interface.nav import (
    NAV_OUTCOMES,
    NavCancelInput,
    NavCancelReply,
    NavFeedbackPayload,
    NavGoalInput,
    NavGoalReply,
    NavResultPayload,
    NavResultQuery,
)
from p2dx_interface.telemetry import (
    BATTERY_LEVELS,
    MODES,
    CommandPayload,
    ControllerPayload,
    FusionPayload,
    GridPayload,
    HealthPayload,
    StatePayload,
)
from p2dx_interface.validate import REPLIES, REQUESTS, SCHEMAS, validate_model, validate_payload

__all__ = [
    "keys", "PayloadError", "TelemetryConfigError", "TelemetryError",
    "StatePayload", "ControllerPayload", "FusionPayload", "CommandPayload", "HealthPayload",
    "GridPayload", "MODES", "BATTERY_LEVELS", "ErrorReply", "GoalInput", "StopInput",
    "CmdVelInput", "MotorsInput",
    "MotorsReply", "StatusInput", "StatusReply", "NavGoalInput", "NavGoalReply",
    "NavFeedbackPayload", "NavResultPayload", "NavCancelInput", "NavCancelReply",
    "NavResultQuery", "InitialPoseInput", "InitialPoseReply", "NAV_OUTCOMES", "SCHEMAS",
    "REQUESTS", "REPLIES", "validate_payload", "validate_model",
]
