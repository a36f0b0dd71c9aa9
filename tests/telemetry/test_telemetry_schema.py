"""Payload models: construction from records, JSON round trip, strict input validation."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fusion_runtime.telemetry.schema import (
    SCHEMAS,
    GoalInput,
    GoalRequest,
    PayloadError,
    StopInput,
    StopRequest,
    TelemetryConfigError,
    command_payload,
    fusion_payload,
    health_payload,
    state_payload,
    to_request,
    validate_payload,
    validate_robot_name,
)
from tests.support.samples import make_command, make_cycle, make_health, make_state

INF = math.inf


def test_state_payload_maps_fields_and_non_finite_to_null() -> None:
    p = state_payload(make_state(), "r1")
    d = json.loads(p.model_dump_json())
    assert d["schema"] == "p2dx.state/2"
    assert d["robot"] == "r1"
    assert d["sonar_mm"][:3] == [None, None, 480.0]
    assert d["stall_right"] is True and d["battery_v"] == 12.6
    assert "schema_" not in d


def test_fusion_payload_active_set_and_eliminated_covariance_is_null() -> None:
    d = json.loads(fusion_payload(make_cycle(), "p2dx").model_dump_json())
    assert d["schema"] == "p2dx.fusion/1"
    assert d["active"] == ["goal", "avoid", "wall"]
    assert d["controllers"][0]["covariance_v"] is None
    assert d["controllers"][1]["covariance_w"] == 20.0
    assert d["fuzzy_r"] == [None, 10.0, 100.0, 1000.0]
    assert d["d_min_mm"] is None and d["eliminated"] == ["corridor"]


@pytest.mark.parametrize(("suffix", "payload"), [
    ("state", state_payload(make_state(), "p2dx")),
    ("fusion", fusion_payload(make_cycle(), "p2dx")),
    ("command", command_payload(make_command(), "p2dx")),
    ("health", health_payload(make_health(), "p2dx")),
])
def test_outputs_round_trip_through_validate_payload(suffix: str, payload: object) -> None:
    data = payload.model_dump_json().encode()  # type: ignore[attr-defined]
    assert validate_payload(suffix, data, max_payload_bytes=1 << 16) == payload


def test_every_schema_has_a_version_and_a_json_schema() -> None:
    versions = {s: m.model_fields["schema_"].default for s, m in SCHEMAS.items()}
    assert versions == {"state": "p2dx.state/2", "fusion": "p2dx.fusion/1",
                        "command": "p2dx.command/1", "health": "p2dx.health/1",
                        "grid": "p2dx.grid/1",
                        "goal": "p2dx.goal/1", "stop": "p2dx.stop/1",
                        "cmd_vel": "p2dx.cmd_vel/1", "nav/feedback": "p2dx.nav_feedback/1",
                        "nav/result": "p2dx.nav_result/1"}
    for model in SCHEMAS.values():
        schema = model.model_json_schema()
        assert schema["additionalProperties"] is False
        assert "schema" in schema["properties"]


def test_good_goal_becomes_request_in_mm() -> None:
    model = validate_payload("goal", b'{"x": 12, "y": 5.5}')
    assert isinstance(model, GoalInput)
    assert to_request(model) == GoalRequest(x_mm=12000.0, y_mm=5500.0)


@pytest.mark.parametrize(("data", "kind"), [
    (b'{"x": 1, "y"', "json"),
    (b"\xff\xfe", "json"),
    (b'{"x": NaN, "y": 1}', "schema"),
    (b'{"x": Infinity, "y": 1}', "schema"),
    (b'{"x": 1e999, "y": 1}', "schema"),
    (b'{"x": "1", "y": 1}', "schema"),
    (b'{"x": true, "y": 1}', "schema"),
    (b'{"x": 1}', "schema"),
    (b'{"x": 1, "y": 1, "z": 0}', "schema"),
    (b'{"x": 1000.5, "y": 0}', "schema"),
    (b'{"schema": "p2dx.goal/2", "x": 1, "y": 1}', "schema"),
    (b'[1, 2]', "schema"),
    (b'{"x": 1, "y": 1, "pad": "' + b"a" * 5000 + b'"}', "oversized"),
])
def test_bad_goals_rejected_with_kind(data: bytes, kind: str) -> None:
    with pytest.raises(PayloadError) as info:
        validate_payload("goal", data)
    assert info.value.kind == kind
    assert info.value.suffix == "goal"


def test_goal_bound_is_configurable() -> None:
    assert isinstance(validate_payload("goal", b'{"x": 50, "y": 0}'), GoalInput)
    with pytest.raises(PayloadError, match="exceeds 20.0 m"):
        validate_payload("goal", b'{"x": 50, "y": 0}', goal_bound_m=20.0)


def test_oversize_checked_before_parsing() -> None:
    # Not JSON at all, but too long: reported as oversized, so it was never parsed.
    with pytest.raises(PayloadError) as info:
        validate_payload("stop", b"x" * 11, max_payload_bytes=10)
    assert info.value.kind == "oversized"


def test_stop_inputs() -> None:
    empty = validate_payload("stop", b"{}")
    assert isinstance(empty, StopInput) and to_request(empty) == StopRequest("")
    reason = validate_payload("stop", b'{"reason": "operator"}')
    assert isinstance(reason, StopInput) and to_request(reason) == StopRequest("operator")
    for bad in (b'{"reason": 3}', b'{"why": "x"}', b'{"reason": "' + b"a" * 201 + b'"}'):
        with pytest.raises(PayloadError):
            validate_payload("stop", bad)


def test_unknown_suffix_is_named_error() -> None:
    with pytest.raises(PayloadError) as info:
        validate_payload("bogus", b"{}")
    assert info.value.kind == "unknown_key"


@pytest.mark.parametrize("name", ["p2dx", "robot_1", "A-b-9"])
def test_valid_robot_names(name: str) -> None:
    assert validate_robot_name(name) == name


@pytest.mark.parametrize("name", ["", "a/b", "a*", "rob ot", "é", "x$"])
def test_invalid_robot_names(name: str) -> None:
    with pytest.raises(TelemetryConfigError, match="robot name"):
        validate_robot_name(name)


@given(st.binary(max_size=300))
def test_any_bytes_give_a_goal_or_a_payload_error(data: bytes) -> None:
    try:
        model = validate_payload("goal", data)
    except PayloadError as exc:
        assert exc.kind in {"json", "schema"}
    else:
        assert isinstance(model, GoalInput)
        assert math.isfinite(model.x) and abs(model.x) <= 1000.0
