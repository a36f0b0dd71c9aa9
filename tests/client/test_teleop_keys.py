"""The teleop key logic (a pure function) and the screen's lines."""

from __future__ import annotations

import curses

import pytest

from fusion_runtime.cli.teleop import TeleopLimits, key_name, next_speeds, screen_lines
from p2dx_interface import StatePayload

LIMITS = TeleopLimits()


@pytest.mark.parametrize(("key", "before", "after"), [
    ("up", (0.0, 0.0), (50.0, 0.0)),
    ("down", (0.0, 0.0), (-50.0, 0.0)),
    ("left", (0.0, 0.0), (0.0, 10.0)),  # left is counter-clockwise: positive w
    ("right", (0.0, 0.0), (0.0, -10.0)),
    ("up", (580.0, 5.0), (600.0, 5.0)),  # clamped
    ("down", (-600.0, 0.0), (-600.0, 0.0)),
    ("left", (0.0, 55.0), (0.0, 60.0)),
    ("right", (0.0, -60.0), (0.0, -60.0)),
    ("space", (300.0, -20.0), (0.0, 0.0)),
    ("other", (300.0, -20.0), (300.0, -20.0)),
    (None, (300.0, -20.0), (300.0, -20.0)),
])
def test_next_speeds(key: str | None, before: tuple[float, float],
                     after: tuple[float, float]) -> None:
    assert next_speeds(key, *before, LIMITS) == after


def test_quit_and_custom_limits() -> None:
    assert next_speeds("q", 100.0, 0.0, LIMITS) is None
    limits = TeleopLimits(v_step_mm_s=100, w_step_deg_s=15, v_max_mm_s=250, w_max_deg_s=20)
    v, w = 0.0, 0.0
    for _ in range(3):
        speeds = next_speeds("up", v, w, limits)
        assert speeds is not None
        v, w = speeds
    assert (v, w) == (250.0, 0.0)
    assert next_speeds("left", 0.0, 15.0, limits) == (0.0, 20.0)


def test_limits_are_checked() -> None:
    with pytest.raises(ValueError, match="v_step_mm_s"):
        TeleopLimits(v_step_mm_s=0)
    with pytest.raises(ValueError, match="within"):
        TeleopLimits(v_max_mm_s=5000)


def test_key_names() -> None:
    assert key_name(curses.KEY_UP) == "up" and key_name(curses.KEY_LEFT) == "left"
    assert key_name(ord(" ")) == "space" and key_name(ord("Q")) == "q"
    assert key_name(ord("x")) == "other" and key_name(-1) is None


def test_screen_lines() -> None:
    lines = screen_lines(100.0, -10.0, None, LIMITS, False)
    assert "v   +100 mm/s   w   -10 deg/s   (not streaming yet)" in lines[2]
    assert lines[-1] == "robot     no state received yet"
    state = StatePayload(robot="p2dx", t=1.0, x_mm=1200.0, y_mm=-300.0, th_rad=0.0,
                         v_mm_s=98.0, w_deg_s=-9.5, left_mm_s=0, right_mm_s=0, battery_v=12.4,
                         stall_left=False, stall_right=True, motors_enabled=True,
                         sonar_mm=[None, 850.0, 420.0], mode="teleop")
    text = "\n".join(screen_lines(100.0, -10.0, state, LIMITS, True))
    assert "x   +1.200 m   y   -0.300 m" in text and "STALL" in text
    assert "battery   12.4 V   motors on   mode teleop" in text
    assert "sonar     nearest 420 mm" in text and "(streaming)" in text
