"""The side guard: a forward fused command on a wide arc or straight, checked against the
echoes for the body's sides (a P2DX: 210 mm ahead of the axle, 301 mm behind, 425 mm wide),
and steered or slowed only as much as keeps them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_runtime.recovery import (
    GUARD_HORIZON_S,
    Body,
    guard_horizon_s,
    guard_turn,
    is_tight_turn,
)
from fusion_runtime.side_guard import guard_arc, path_is_clear

P2DX = Body(front_mm=210.0, rear_mm=301.0, half_width_mm=212.5)
DECEL = 300.0  # mm/s^2, ARCOS's default deceleration


def _points(*xy: tuple[float, float]) -> np.ndarray:
    return np.array(xy, dtype=float).reshape(-1, 2)


def test_driving_straight_past_a_point_beside_the_body_keeps_its_distance() -> None:
    # 30 mm off the right side, 100 mm ahead of the axle, inside the 50 mm margin: a
    # straight line keeps it at 30
    beside = _points((100.0, -242.5))
    assert path_is_clear(beside, 400.0, 0.0, P2DX)
    # the same point 30 mm off the line but ahead of the front comes within the margin
    ahead = _points((500.0, -242.5))
    assert not path_is_clear(ahead, 400.0, 0.0, P2DX)
    # a right turn closes on it; a left one swings the rear corner into it
    assert not path_is_clear(beside, 400.0, math.radians(-10.0), P2DX)
    assert not path_is_clear(beside, 400.0, math.radians(10.0), P2DX)
    # beside the axle a right turn swings the side away from it
    assert path_is_clear(_points((0.0, -242.5)), 400.0, math.radians(-10.0), P2DX)


def test_an_arc_closing_on_a_door_frame_beside_the_body_is_steered_off_it() -> None:
    # a door frame's corner 33 mm off the right side (the geometry of random office 211 at
    # 18.6 s): 270 mm/s turning right at 20 deg/s, a 773 mm radius, not a tight turn
    frame = _points((161.0, -245.5))
    assert not is_tight_turn(270.0, -20.0)
    vel, rvel, note = guard_arc(frame, 270.0, -20.0, P2DX, DECEL)
    assert note == "side guard: steered"
    assert vel == 270.0
    # the least change that keeps the corner: a turn less to the right, not a tight one
    assert -20.0 < rvel <= 10.0
    assert not is_tight_turn(vel, rvel)
    travel = 270.0 * 0.5 + 270.0 ** 2 / (2 * DECEL)
    assert path_is_clear(frame, travel, math.radians(rvel) * travel / vel, P2DX)


def test_a_clear_command_goes_out_unchanged() -> None:
    far = _points((0.0, -600.0), (2000.0, 0.0), (0.0, 700.0))
    assert guard_arc(far, 300.0, -8.0, P2DX, DECEL) == (300.0, -8.0, None)
    assert guard_arc(np.empty((0, 2)), 300.0, 0.0, P2DX, DECEL) == (300.0, 0.0, None)


def test_a_wall_ahead_is_left_to_the_controllers() -> None:
    # a wall 90 mm past the front across the whole lane: no rate within 30 deg/s and no half
    # speed clears it, and the command goes out as fused
    ys = np.arange(-800.0, 801.0, 50.0)
    wall = np.column_stack((np.full_like(ys, 300.0), ys))
    assert guard_arc(wall, 250.0, 5.0, P2DX, DECEL) == (250.0, 5.0, None)


def test_backing_standing_and_tight_turns_are_not_its_own() -> None:
    frame = _points((161.0, -245.5))
    assert guard_arc(frame, -100.0, 0.0, P2DX, DECEL) == (-100.0, 0.0, None)
    assert guard_arc(frame, 0.0, 20.0, P2DX, DECEL) == (0.0, 20.0, None)
    assert is_tight_turn(100.0, -40.0)
    assert guard_arc(frame, 100.0, -40.0, P2DX, DECEL) == (100.0, -40.0, None)


def test_slowing_is_tried_when_no_rate_at_full_speed_keeps_the_margin() -> None:
    # a wall 240 mm past the front: at 300 mm/s half a second and the stop take 300 mm, into
    # the margin for every rate; at 150 mm/s they take 112.5 mm, which keeps it
    ys = np.arange(-800.0, 801.0, 50.0)
    wall = np.column_stack((np.full_like(ys, 450.0), ys))
    assert guard_arc(wall, 300.0, 0.0, P2DX, DECEL) == (150.0, 0.0, "side guard: slowed")


def test_on_a_link_that_loses_sips_the_guards_look_further_ahead() -> None:
    # SIPs every 100 ms: the half second. A gap of 800 ms among them: 700 ms more, since the
    # command sent before it stayed in force until the next SIP got through.
    every = [k * 0.1 for k in range(11)]
    assert guard_horizon_s(every) == pytest.approx(GUARD_HORIZON_S)
    assert guard_horizon_s(every + [1.8, 1.9]) == pytest.approx(GUARD_HORIZON_S + 0.7)
    assert guard_horizon_s([0.0, 0.1]) == GUARD_HORIZON_S  # too few to tell a gap
    # straight at 300 mm/s: 300 mm in half a second and its stop leave a point 400 mm past
    # the front, 30 mm off the right side's line, beyond the margin; 1.2 s bring the side
    # past it within 30 mm
    ahead = _points((610.0, -242.5))
    assert guard_arc(ahead, 300.0, 0.0, P2DX, DECEL) == (300.0, 0.0, None)
    vel, rvel, note = guard_arc(ahead, 300.0, 0.0, P2DX, DECEL, horizon_s=1.2)
    assert note == "side guard: steered" and vel == 300.0 and rvel > 0.0
    # a turn on the spot at 40 deg/s toward a point the front-left corner reaches after 60
    # deg: the half second and the stop (28 deg) pass, 1.2 s (56 deg, and the margin) do not
    r = math.hypot(P2DX.front_mm, P2DX.half_width_mm)
    a = math.atan2(P2DX.half_width_mm, P2DX.front_mm) + math.radians(60.0)
    corner = _points((r * math.cos(a), r * math.sin(a)))
    assert guard_turn(corner, 0.0, 40.0, 0.0, P2DX, 100.0) == (0.0, 40.0, None)
    assert guard_turn(corner, 0.0, 40.0, 0.0, P2DX, 100.0, horizon_s=1.2)[2] is not None
