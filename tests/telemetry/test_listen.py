"""`p2dx listen`: line formats, INVALID lines, JSON lines, and a live run against a publisher."""

from __future__ import annotations

import io
import json
import threading
from collections.abc import Iterator

import numpy as np
import pytest

from fusion_runtime.records import GridSample
from fusion_runtime.telemetry.listen import format_sample, run_listen
from fusion_runtime.telemetry.publisher import ZenohTelemetry
from fusion_runtime.telemetry.schema import (
    command_payload,
    fusion_payload,
    grid_payload,
    health_payload,
    state_payload,
)
from fusion_runtime.telemetry.session import TelemetrySettings, open_session
from tests.support.emulated import free_port, wait_for
from tests.support.samples import make_command, make_cycle, make_health, make_state


@pytest.fixture(autouse=True)
def no_leaked_threads() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    assert wait_for(lambda: set(threading.enumerate()) <= before, timeout=3.0)


def _bytes(model: object) -> bytes:
    return model.model_dump_json().encode()  # type: ignore[attr-defined]


def test_text_lines_per_kind() -> None:
    state = _bytes(state_payload(make_state(), "p2dx"))
    assert format_sample("p2dx/p2dx/state", state, False) == (
        "p2dx/p2dx/state p2dx.state/2 t=1.500 x=100 y=-20 th=28.6deg v=250 w=-3.0 "
        "batt=12.6V sonar_min=480 STALL")
    fusion = _bytes(fusion_payload(make_cycle(), "p2dx"))
    assert format_sample("p2dx/p2dx/fusion", fusion, False) == (
        "p2dx/p2dx/fusion p2dx.fusion/1 cycle=7 t=0.700 d_min=- R=[-,10.000,100.000,1000.000] "
        "v=280 w=-2.5 E=2.050 phase=1 active=goal,avoid,wall")
    command = _bytes(command_payload(make_command(), "p2dx"))
    assert format_sample("p2dx/p2dx/command", command, False) == (
        "p2dx/p2dx/command p2dx.command/1 cycle=7 t=0.700 vel=280 rvel=-3")
    health = _bytes(health_payload(make_health(), "p2dx"))
    assert format_sample("p2dx/p2dx/health", health, False) == (
        "p2dx/p2dx/health p2dx.health/1 link=connected sip=10.0Hz p50=400us p99=900us late=0 "
        "checksum=1 dropped=0 rejected=4")
    assert format_sample("p2dx/p2dx/goal", b'{"x": 12, "y": 5}', False) == (
        "p2dx/p2dx/goal p2dx.goal/1 x=12.000m y=5.000m")
    assert format_sample("p2dx/p2dx/stop", b"{}", False) == "p2dx/p2dx/stop p2dx.stop/1 reason=''"


def test_a_grid_line_counts_its_cells_and_a_building_sized_grid_is_not_refused() -> None:
    cells = np.array([-1, 0, 100, 50, 10, -1], dtype=np.int8)
    grid = _bytes(grid_payload(GridSample(2.0, "map", 100.0, -500.0, -200.0, 3, 2,
                                          cells.tobytes(), 1), "p2dx"))
    assert format_sample("p2dx/p2dx/grid", grid, False) == (
        "p2dx/p2dx/grid p2dx.grid/1 t=2.000 frame=map 3x2 of 100mm origin=(-500,-200) "
        "occupied=1 free=2 unknown=2 found=1")
    big = np.full((190, 330), -1, dtype=np.int8)  # AMROffice.map's grid: 84 kB in base64
    data = _bytes(grid_payload(GridSample(0.0, "map", 100.0, 0.0, 0.0, 330, 190, big.tobytes()),
                               "p2dx"))
    assert len(data) > 65536
    assert "unknown=62700" in format_sample("p2dx/p2dx/grid", data, False)


def test_a_payload_without_a_line_of_its_own_shows_its_fields() -> None:
    data = b'{"schema": "p2dx.cmd_vel/1", "v_mm_s": 120, "w_deg_s": -5}'
    assert format_sample("p2dx/p2dx/cmd_vel", data, False) == (
        "p2dx/p2dx/cmd_vel p2dx.cmd_vel/1 v_mm_s=120.0 w_deg_s=-5.0")


def test_invalid_and_unknown_lines() -> None:
    assert format_sample("p2dx/r/command", b'{"schema": "p2dx.command/1"}', False).startswith(
        "INVALID p2dx/r/command: schema: robot: Field required")
    assert format_sample("p2dx/r/goal", b"{oops", False).startswith("INVALID p2dx/r/goal: json:")
    assert format_sample("p2dx/r/other", b"hi", False) == "p2dx/r/other (no schema) hi"
    line = json.loads(format_sample("p2dx/r/goal", b'{"x": NaN, "y": 0}', True))
    assert line["key"] == "p2dx/r/goal" and line["invalid"].startswith("schema: x:")


def test_json_lines_carry_key_and_payload() -> None:
    data = _bytes(command_payload(make_command(), "p2dx"))
    line = json.loads(format_sample("p2dx/p2dx/command", data, True))
    assert line == {"key": "p2dx/p2dx/command", "payload": json.loads(data)}


def test_invalid_key_expression_is_usage_error() -> None:
    assert run_listen("p2dx/**bad**", ["tcp/127.0.0.1:1"], False, 0.1, io.StringIO()) == 2


def test_live_listen_prints_samples_invalid_and_liveliness() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    settings = TelemetrySettings(robot="r1", listen=[endpoint])
    session = open_session(settings)
    telemetry = ZenohTelemetry(settings, dict, dict, session=session)
    out = io.StringIO()
    result: list[int] = []
    thread = threading.Thread(
        target=lambda: result.append(run_listen("p2dx/**", [endpoint], False, 2.5, out)))
    thread.start()
    try:
        telemetry.on_connected()
        assert wait_for(lambda: (telemetry.on_state(make_state()),
                                 "p2dx/r1/state p2dx.state/2" in out.getvalue())[1], step=0.05)
        telemetry.on_cycle(make_cycle())
        telemetry.on_command(make_command())
        session.put("p2dx/r1/health", b'{"schema": "p2dx.health/1"}')
        assert wait_for(lambda: "INVALID p2dx/r1/health" in out.getvalue())
    finally:
        thread.join(5.0)
        telemetry.close()
        session.close()
    text = out.getvalue()
    assert result == [0]
    assert "ALIVE p2dx/r1/alive" in text
    assert "p2dx/r1/fusion p2dx.fusion/1 cycle=7" in text
    assert "p2dx/r1/command p2dx.command/1 cycle=7 t=0.700 vel=280 rvel=-3" in text
    assert "INVALID p2dx/r1/health: schema: robot: Field required" in text


def test_ctrl_c_exits_zero_quietly() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    settings = TelemetrySettings(robot="r1", listen=[endpoint])
    telemetry = ZenohTelemetry(settings, dict, dict)

    class Interrupting(io.StringIO):
        def write(self, s: str) -> int:
            raise KeyboardInterrupt

    result: list[int] = []
    thread = threading.Thread(
        target=lambda: result.append(run_listen("p2dx/r1/*", [endpoint], True, 5.0,
                                                Interrupting())))
    thread.start()
    try:
        assert wait_for(lambda: (telemetry.on_command(make_command()), not thread.is_alive())[1],
                        step=0.05)
    finally:
        thread.join(5.0)
        telemetry.close()
    assert result == [0]
