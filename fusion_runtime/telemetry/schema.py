"""The runtime's side of the payload models: records -> payloads, inputs -> loop requests.

The models themselves, the key names and the validation live in :mod:`p2dx_interface`, which
the clients import too; this module re-exports them for the telemetry package. No Zenoh
import here: the loop may use the requests.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Callable, Iterable
from typing import Any

from pydantic import BaseModel

from fusion_runtime.records import (
    CommandSample,
    ControllerOutput,
    CycleRecord,
    GoalRequest,
    GridSample,
    HealthSample,
    NavFeedbackSample,
    NavResultSample,
    StateSample,
    StopRequest,
)
from p2dx_interface import keys
from p2dx_interface.control import GoalInput, StopInput
from p2dx_interface.errors import PayloadError, TelemetryConfigError, TelemetryError
from p2dx_interface.keys import key_for, key_suffix, validate_robot_name
from p2dx_interface.nav import NavFeedbackPayload, NavResultPayload
from p2dx_interface.telemetry import (
    CommandPayload,
    ControllerPayload,
    FusionPayload,
    GridPayload,
    HealthPayload,
    StatePayload,
)
from p2dx_interface.validate import SCHEMAS, validate_payload

__all__ = [
    "TelemetryError",
    "TelemetryConfigError",
    "PayloadError",
    "StatePayload",
    "ControllerPayload",
    "FusionPayload",
    "CommandPayload",
    "HealthPayload",
    "GridPayload",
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
    "state_payload",
    "fusion_payload",
    "command_payload",
    "health_payload",
    "grid_payload",
    "nav_feedback_payload",
    "nav_result_payload",
    "to_request",
    "json_safe",
]


def _finite(x: float) -> float | None:
    """``x`` if finite, else None (JSON has no inf/nan)."""
    return x if math.isfinite(x) else None


def _finite_all(xs: Iterable[float]) -> list[float | None]:
    return [_finite(x) for x in xs]


def state_payload(s: StateSample, robot: str) -> StatePayload:
    """``state`` from a StateSample; non-finite sonar ranges become null."""
    return StatePayload(
        robot=robot, t=s.t, x_mm=s.x_mm, y_mm=s.y_mm, th_rad=s.th_rad, v_mm_s=s.v_mm_s,
        w_deg_s=s.w_deg_s, left_mm_s=s.left_mm_s, right_mm_s=s.right_mm_s,
        battery_v=s.battery_v, stall_left=s.stall_left, stall_right=s.stall_right,
        motors_enabled=s.motors_enabled, sonar_mm=_finite_all(s.sonar_mm), mode=s.mode,
        frame=s.frame, pose_source=s.pose_source,  # type: ignore[arg-type]
        pose_cov=_finite_all(s.pose_cov) if s.pose_cov else None,
        odom_x_mm=None if s.odom_x_mm is None else _finite(s.odom_x_mm),
        odom_y_mm=None if s.odom_y_mm is None else _finite(s.odom_y_mm),
    )


def _controller_payload(c: ControllerOutput) -> ControllerPayload:
    return ControllerPayload(
        name=c.name, v_mm_s=_finite(c.v_mm_s), w_deg_s=_finite(c.w_deg_s),
        energy=_finite(c.energy), in_context=c.in_context,
        covariance_v=_finite(c.covariance_v), covariance_w=_finite(c.covariance_w),
        active=c.active,
    )


def fusion_payload(r: CycleRecord, robot: str) -> FusionPayload:
    """``fusion`` from a CycleRecord; ``active`` lists the controllers fused this cycle."""
    return FusionPayload(
        robot=robot, cycle=r.cycle, t=r.t, x_mm=r.x_mm, y_mm=r.y_mm, th_rad=r.th_rad,
        goal_x_mm=r.goal_x_mm, goal_y_mm=r.goal_y_mm, d_min_mm=_finite(r.d_min_mm),
        d_left_mm=_finite(r.d_left_mm), d_right_mm=_finite(r.d_right_mm),
        fuzzy_r=_finite_all(r.fuzzy_r),
        controllers=[_controller_payload(c) for c in r.controllers],
        active=[c.name for c in r.controllers if c.active],
        fused_v_mm_s=_finite(r.fused_v_mm_s), fused_w_deg_s=_finite(r.fused_w_deg_s),
        total_energy=_finite(r.total_energy), phase=r.phase, phase_changed=r.phase_changed,
        eliminated=list(r.eliminated), compute_s=r.compute_s, late=r.late,
        notes=list(r.notes), waypoint=r.waypoint,
    )


def command_payload(c: CommandSample, robot: str) -> CommandPayload:
    """``command`` from a CommandSample."""
    return CommandPayload(robot=robot, t=c.t, cycle=c.cycle, vel_mm_s=c.vel_mm_s,
                          rvel_deg_s=c.rvel_deg_s)


def health_payload(h: HealthSample, robot: str) -> HealthPayload:
    """``health`` from a HealthSample."""
    return HealthPayload(
        robot=robot, t=h.t, link=h.link, sip_rate_hz=_finite(h.sip_rate_hz),
        checksum_errors=h.checksum_errors, resyncs=h.resyncs, skipped_bytes=h.skipped_bytes,
        cycle_p50_us=_finite(h.cycle_p50_us), cycle_p99_us=_finite(h.cycle_p99_us),
        late_cycles=h.late_cycles, cycles=h.cycles, telemetry_dropped=h.telemetry_dropped,
        rejected_inputs=h.rejected_inputs, motors=h.motors, motors_wait_s=h.motors_wait_s,
        stalls=h.stalls, backoffs=h.backoffs, recoveries=h.recoveries,
        turn_guards=h.turn_guards, mode=h.mode, battery_v=_finite(h.battery_v),
        battery=h.battery, link_tries=h.link_tries, next_try_s=_finite(h.next_try_s),
        reconnects=h.reconnects, unobserved_mm=h.unobserved_mm, last_error=h.last_error,
        ros_dropped=h.ros_dropped,
    )


def grid_payload(g: GridSample, robot: str) -> GridPayload:
    """``grid`` from a GridSample (its cells in base64)."""
    return GridPayload(
        robot=robot, t=g.t, frame=g.frame,  # type: ignore[arg-type]
        resolution_mm=g.resolution_mm, origin_x_mm=g.origin_x_mm, origin_y_mm=g.origin_y_mm,
        width=g.width, height=g.height, cells=base64.b64encode(g.cells).decode("ascii"),
        found=g.found,
    )


def nav_feedback_payload(f: NavFeedbackSample, robot: str) -> NavFeedbackPayload:
    """``nav/feedback`` from a NavFeedbackSample."""
    return NavFeedbackPayload(
        robot=robot, t=f.t, goal_id=f.goal_id, x_mm=f.x_mm, y_mm=f.y_mm, th_rad=f.th_rad,
        distance_remaining_m=f.distance_remaining_m, navigation_time_s=f.navigation_time_s,
        estimated_time_remaining_s=_finite(f.estimated_time_remaining_s),
        recoveries=f.recoveries, waypoint=f.waypoint,
    )


def nav_result_payload(r: NavResultSample, robot: str) -> NavResultPayload:
    """``nav/result`` from a NavResultSample (non-finite numbers become null)."""
    return NavResultPayload(
        robot=robot, t=r.t, goal_id=r.goal_id, outcome=r.outcome,  # type: ignore[arg-type]
        message=r.message, x_mm=_finite(r.x_mm), y_mm=_finite(r.y_mm),
        th_rad=_finite(r.th_rad), goal=dict(r.goal), error_m=_finite(r.error_m),
        navigation_time_s=r.navigation_time_s, metrics=dict(r.metrics),
        run_folder=r.run_folder,
    )


# record type -> (key suffix, record -> payload) for the published keys
OUTPUT_SUFFIXES: dict[type, tuple[str, Callable[[Any, str], BaseModel]]] = {
    StateSample: (keys.STATE, state_payload),
    CycleRecord: (keys.FUSION, fusion_payload),
    CommandSample: (keys.COMMAND, command_payload),
    HealthSample: (keys.HEALTH, health_payload),
    GridSample: (keys.GRID, grid_payload),
    NavFeedbackSample: (keys.NAV_FEEDBACK, nav_feedback_payload),
    NavResultSample: (keys.NAV_RESULT, nav_result_payload),
}

INPUT_SUFFIXES: tuple[str, ...] = (keys.GOAL, keys.STOP)


def to_request(model: GoalInput | StopInput) -> GoalRequest | StopRequest:
    """The loop-side request of a ``p2dx run`` input (goals in mm)."""
    if isinstance(model, GoalInput):
        return GoalRequest(x_mm=model.x * 1000.0, y_mm=model.y * 1000.0)
    return StopRequest(reason=model.reason)


def json_safe(value: Any) -> Any:
    """Replace non-finite floats by None, recursively, so json.dumps emits strict JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value
