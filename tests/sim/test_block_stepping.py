"""Block stepping (the steps between two events in one go) gives what stepping every physics
step on its own gives: the same truth rows, SIP bytes, sonar firings, collisions and watchdog
trips, on scripted runs that touch walls, stall, trip the watchdog and meet body faults."""

import math

import pytest

from p2dx_bridge.commands import Command
from sim_device.faults import FaultSettings
from tests.support.c_twins import use_built_c
from tests.support.scripted_run import (
    COLUMNS,
    SCENARIOS,
    Scenario,
    assert_rows_match,
    scripted_rows,
)

# Cruise, go quiet until the watchdog stops the wheels, come back, then drive into a wall.
_WATCHDOG_SCRIPT: tuple[tuple[float, int, int | None], ...] = (
    (0.0, Command.ENABLE, 1),
    (0.0, Command.VEL, 500),
    (0.0, Command.RVEL, 5),
    (7.0, Command.VEL, 700),
    (7.0, Command.RVEL, -8),
)

_EXTRA = (
    Scenario("watchdog", {"world": "office"}, 20.0, _WATCHDOG_SCRIPT,
             silent_from_s=2.0, silent_to_s=7.0),
    Scenario("body_faults", {"world": "office", "faults": FaultSettings(
        motors_off_at_s=3.0, motors_on_at_s=4.5, jam_at_s=12.0, jam_for_s=3.0)},
        24.0, SCENARIOS[0].script),
    Scenario("reset", {"world": "cluttered", "faults": FaultSettings(reset_after_s=9.0)},
             12.0, SCENARIOS[0].script),
)


def _close(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-9)
    return a == b


@pytest.mark.parametrize("scenario", SCENARIOS + _EXTRA, ids=[s.name for s in SCENARIOS + _EXTRA])
def test_block_stepping_matches_stepping_each_step(scenario: Scenario) -> None:
    block = scripted_rows(scenario, "block")
    ref = scripted_rows(scenario, "reference")
    assert_rows_match(block["rows"], ref["rows"], rel_tol=1e-12, abs_tol=1e-9)
    assert block["sip_sha256"] == ref["sip_sha256"]
    assert block["sips"] == ref["sips"]
    assert len(block["firings"]) == len(ref["firings"]) > 0
    for (tb, rb), (tr, rr) in zip(block["firings"], ref["firings"], strict=True):
        assert _close(tb, tr)
        assert [d for d, _ in rb] == [d for d, _ in rr]
        assert all(_close(a, b) for (_, a), (_, b) in zip(rb, rr, strict=True))
    assert block["collisions"] == ref["collisions"]
    assert block["watchdog_trips"] == ref["watchdog_trips"]


def test_the_extra_scenarios_exercise_what_they_are_named_for() -> None:
    watchdog, body, reset = (scripted_rows(s, "block") for s in _EXTRA)
    assert watchdog["watchdog_trips"] == 1
    col = {c: i for i, c in enumerate(COLUMNS)}
    assert any(r[col["stall"]] for r in body["rows"])  # the jam
    assert watchdog["collisions"] + body["collisions"] > 0
    # the reset closes the session at 9 s: no truth rows after it
    assert max(r[col["t"]] for r in reset["rows"]) < 9.1


def test_the_c_free_steps_are_built() -> None:
    """The install compiles sim_device/_steps.c (a missing extension would only make the
    emulator slower, so it is caught here)."""
    import sim_device.robot as robot_module
    from p2dx_records.accel import built, pure_python

    assert built("sim_device._steps") is not None
    assert (robot_module._free_steps is None) is pure_python()  # P2DX_PURE_PYTHON=1: not in use


@pytest.mark.parametrize("scenario", SCENARIOS + _EXTRA, ids=[s.name for s in SCENARIOS + _EXTRA])
def test_the_c_free_steps_give_the_python_loops_bits(scenario: Scenario,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """A block's free steps run in C; the same blocks with every step in Python give the same
    rows and SIP bytes exactly (no tolerance): walls touched, stalls, faults and eq. (1) on."""
    import sim_device.robot as robot_module

    use_built_c(monkeypatch, "steps")
    with_c = scripted_rows(scenario, "block")
    monkeypatch.setattr(robot_module, "_free_steps", None)
    python = scripted_rows(scenario, "block")
    assert with_c["rows"] == python["rows"]
    assert with_c["sip_sha256"] == python["sip_sha256"]
    assert with_c["firings"] == python["firings"]


def test_the_c_block_bookkeeping_is_built() -> None:
    """The install compiles sim_device/_emulator.c (the block's end, its sonar firings, the
    SIP's values)."""
    import sim_device.device as device_module
    import sim_device.emulator as emulator_module
    import sim_device.sonar as sonar_module
    from p2dx_records.accel import built, pure_python

    assert built("sim_device._emulator") is not None
    if pure_python():  # P2DX_PURE_PYTHON=1: built, not in use
        assert sonar_module._firings is None and device_module._sip_values is None
        return
    assert sonar_module._firings is not None
    assert device_module._sip_values is not None
    assert emulator_module._c_event_steps is not None
    assert emulator_module._event_steps is emulator_module._c_event_steps


@pytest.mark.parametrize("scenario", SCENARIOS + _EXTRA, ids=[s.name for s in SCENARIOS + _EXTRA])
def test_the_c_block_bookkeeping_gives_the_python_loops_bits(
        scenario: Scenario, monkeypatch: pytest.MonkeyPatch) -> None:
    """Where each block ends, which discs fire in it and the SIP's values, in C and in
    Python: the same rows, SIP bytes and firings exactly."""
    import sim_device.device as device_module
    import sim_device.emulator as emulator_module
    import sim_device.sonar as sonar_module

    use_built_c(monkeypatch, "emulator")
    with_c = scripted_rows(scenario, "block")
    monkeypatch.setattr(sonar_module, "_firings", None)
    monkeypatch.setattr(emulator_module, "_event_steps", emulator_module._event_steps_py)
    monkeypatch.setattr(device_module, "_sip_values", None)
    python = scripted_rows(scenario, "block")
    assert with_c["rows"] == python["rows"]
    assert with_c["sip_sha256"] == python["sip_sha256"]
    assert with_c["firings"] == python["firings"]
