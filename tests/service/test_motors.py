"""`p2dx serve`'s motors, battery and malformed queries against the emulator: motors off and
on, the MOTORS button holding them off, the battery levels of the health publication and
schema errors that name the field."""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path
from typing import Any

import pytest

from tests.support.emulated import wait_for
from tests.support.service import QueryError, served_robot


def _wait_seen(box: deque[dict[str, Any]], pred: Any, timeout_s: float, what: str
               ) -> dict[str, Any]:
    """The first payload published after the call for which ``pred`` holds."""
    start = len(box)
    found: list[dict[str, Any]] = []

    def seen() -> bool:
        for item in list(box)[max(0, start - 1):]:
            if pred(item):
                found.append(item)
                return True
        return False

    if not wait_for(seen, timeout=timeout_s, step=0.02):
        last = box[-1] if box else None
        raise AssertionError(f"{what} never matched within {timeout_s} s; last {last}")
    return found[0]


def test_motors_off_then_on(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=("--speed", "2"),
                      subscribe=("nav/result", "state")) as r:
        state = r.received["state"]
        _wait_seen(state, lambda s: s["motors_enabled"], 10.0, "state motors on")
        off = r.query("motors", {"enable": False})
        assert off["ok"] is True, off
        assert off["motors_enabled"] is False and off["enable"] is False
        assert off["tries"] >= 1
        _wait_seen(state, lambda s: not s["motors_enabled"], 5.0, "state motors off")
        assert r.query("status", {})["motors_enabled"] is False
        on = r.query("motors", {"enable": True})
        assert on["ok"] is True, on
        assert on["motors_enabled"] is True and on["enable"] is True
        _wait_seen(state, lambda s: s["motors_enabled"], 5.0, "state motors on again")
        assert r.query("status", {})["motors_enabled"] is True


def test_motors_button_refuses_enable_and_goals(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=("--motors-off-at", "1"),
                      subscribe=("nav/result", "health")) as r:
        r.wait_status(lambda s: s["motors_enabled"] is False, timeout_s=15.0)
        t0 = time.monotonic()
        reply = r.query("motors", {"enable": True})
        took = time.monotonic() - t0
        print(f"motors refused after {took:.2f} s: {reply}")
        assert reply["ok"] is False, reply
        assert reply["tries"] == 3, reply
        assert reply["motors_enabled"] is False
        assert "e-stop" in reply["reason"] and "MOTORS" in reply["reason"], reply
        goal = r.query("nav/goal", {"x": 1, "y": 0})
        assert goal["accepted"] is False, goal
        assert goal["goal_id"] is None
        assert "motors" in goal["reason"], goal
        status = r.query("status", {})
        assert status["counters"]["motors_refused"] == 1, status["counters"]
        assert status["counters"]["goals_refused"] == 1
        assert status["mode"] == "idle"
        health = _wait_seen(r.received["health"], lambda h: h["link"] == "connected", 10.0,
                            "health")
        assert health["motors"] == "off", health


@pytest.mark.parametrize(("volts", "level"), [(11.5, "warning"), (10.8, "error"),
                                               (13.0, "ok")])
def test_battery_level_in_health(tmp_path: Path, volts: float, level: str) -> None:
    with served_robot(tmp_path, "open_room", sim_args=("--speed", "2", "--battery", str(volts)),
                      subscribe=("nav/result", "health", "state")) as r:
        health = _wait_seen(r.received["health"],
                            lambda h: h["link"] == "connected" and h["battery"] != "unknown",
                            10.0, "health")
        assert health["battery"] == level, health
        assert health["battery_v"] == pytest.approx(volts, abs=0.15), health
        state = _wait_seen(r.received["state"], lambda s: True, 5.0, "state")
        assert state["battery_v"] == pytest.approx(volts, abs=0.15), state
        status = r.query("status", {})
        assert status["battery"] == level and status["battery_v"] == pytest.approx(volts,
                                                                                    abs=0.15)


@pytest.mark.parametrize(("suffix", "body", "field"), [
    # a model-level check: its location is "payload", the message names the missing y
    ("nav/goal", {"x": 1}, "x and y"),
    ("motors", {"enable": "yes"}, "enable:"),
    ("motors", {}, "enable:"),
    ("nav/goal", {"x": 1, "y": 0, "speed": 3}, "speed:"),
])
def test_malformed_query_gets_a_schema_error(tmp_path: Path, suffix: str, body: dict[str, Any],
                                             field: str) -> None:
    with served_robot(tmp_path, "open_room", sim_args=("--speed", "2")) as r:
        before = r.query("status", {})["counters"]
        with pytest.raises(QueryError) as info:
            r.query(suffix, body)
        err = info.value.body
        assert err["kind"] == "schema", err
        assert field in err["reason"], err
        assert suffix in err["reason"], err
        status = r.query("status", {})  # still up, nothing reached the loop
        assert status["link"] == "connected"
        assert status["counters"]["rejected_inputs"] == before["rejected_inputs"] + 1
        assert status["counters"]["goals_accepted"] == 0
        assert status["counters"]["goals_refused"] == 0
        assert status["motors_enabled"] is True
        assert r.serve.poll() is None
