"""The no-progress recovery: which turns on the spot the P2DX body can sweep past the sonar
echoes (its rear corners reach 368 mm from the axle, its front corners 299 mm), the turn
followed on the heading, and the watchdog that asks for it once before it ends the mission."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_runtime.config import Config, with_overrides
from fusion_runtime.echo_memory import EchoMemory
from fusion_runtime.recovery import (
    Body,
    GuardStandoff,
    RecoveryTurn,
    guard_turn,
    open_ahead,
    plan_turn,
    sweep_is_clear,
)
from fusion_runtime.safety import Safety

# P2DX: 210 mm from the axle to the front, 301 mm to the rear, 425 mm wide (ARCOS.md).
P2DX = Body(front_mm=210.0, rear_mm=301.0, half_width_mm=212.5)


def _wall_right(distance_mm: float) -> np.ndarray:
    """Echo points every 50 mm along a wall parallel to the robot, ``distance_mm`` to its
    right (robot frame: x forward, y left)."""
    xs = np.arange(-1000.0, 1001.0, 50.0)
    return np.column_stack((xs, np.full_like(xs, -distance_mm)))


def test_a_wall_372_mm_to_the_right_blocks_the_rear_swinging_into_it() -> None:
    pts = _wall_right(372.0)
    # turning left (CCW) swings the rear to the right: its corner passes 368 mm from the
    # axle, 4 mm from the wall, inside the 50 mm margin
    assert not sweep_is_clear(pts, math.radians(90.0), P2DX)
    # turning right swings the front toward the wall: 299 mm, 73 mm clear
    assert sweep_is_clear(pts, math.radians(-90.0), P2DX)
    assert sweep_is_clear(pts, math.radians(-179.0), P2DX)


def test_the_wall_farther_off_leaves_both_senses_clear() -> None:
    pts = _wall_right(450.0)
    assert sweep_is_clear(pts, math.radians(90.0), P2DX)
    assert sweep_is_clear(pts, math.radians(-90.0), P2DX)


def test_points_beyond_the_bodys_reach_never_change_the_answer() -> None:
    # the rear corner reaches hypot(301, 212.5) = 368.5 mm: with the 50 mm margin nothing
    # beyond 418.5 mm from the axle can come within the margin on the spot
    rng = np.random.default_rng(7)
    a = rng.uniform(-math.pi, math.pi, 400)
    r = rng.uniform(420.0, 3000.0, 400)
    far = np.column_stack((r * np.cos(a), r * np.sin(a)))
    for turn in (math.radians(90.0), math.radians(-179.0)):
        assert sweep_is_clear(far, turn, P2DX)
        for wall in (_wall_right(372.0), _wall_right(450.0)):
            alone = sweep_is_clear(wall, turn, P2DX)
            assert sweep_is_clear(np.concatenate((far, wall)), turn, P2DX) == alone
    # on an arc the axle moves too: a point 600 mm ahead on the left is reached
    ahead = np.array([[600.0, 300.0]])
    assert not sweep_is_clear(ahead, math.radians(60.0), P2DX, radius_mm=500.0)


def test_a_point_already_inside_the_margin_blocks_only_turns_that_close_on_it() -> None:
    near = np.array([[-250.0, -240.0]])  # 27.5 mm off the right side, 347 mm from the axle
    assert sweep_is_clear(near, math.radians(-60.0), P2DX)  # the side turns away from it
    assert not sweep_is_clear(near, math.radians(60.0), P2DX)  # the rear corner sweeps it


def test_plan_turn_takes_the_long_way_round_when_the_short_one_is_blocked() -> None:
    near = np.array([[-250.0, -240.0]])
    turn = plan_turn(near, math.radians(120.0), P2DX)  # short way: left, into the point
    assert turn == pytest.approx(math.radians(120.0 - 360.0))
    assert plan_turn(_wall_right(450.0), math.radians(120.0), P2DX) == pytest.approx(
        math.radians(120.0))
    # 372 mm from a wall a P2DX cannot turn 240 deg either way (the rear corner meets it), nor
    # 120 deg left: the nearest heading it can reach is 40 deg further on, turning right.
    assert not sweep_is_clear(_wall_right(372.0), math.radians(-240.0), P2DX)
    assert plan_turn(_wall_right(372.0), math.radians(120.0), P2DX) == pytest.approx(
        math.radians(-200.0))


def test_a_heading_into_a_near_wall_is_not_open() -> None:
    wall = _wall_right(372.0)
    assert not open_ahead(wall, math.radians(-90.0), P2DX, 1000.0)
    assert not open_ahead(wall, math.radians(-30.0), P2DX, 1000.0)  # the lane meets it
    assert open_ahead(wall, 0.0, P2DX, 1000.0)  # along it
    assert open_ahead(_wall_right(2000.0), math.radians(-90.0), P2DX, 1000.0)  # 2 m off
    # the goal right behind the wall: the nearest open heading is the one it has
    assert plan_turn(wall, math.radians(-90.0), P2DX) == pytest.approx(0.0)


def test_plan_turn_refuses_when_boxed_in() -> None:
    angles = np.radians(np.arange(0.0, 360.0, 10.0))
    ring = np.column_stack((330.0 * np.cos(angles), 330.0 * np.sin(angles)))
    assert plan_turn(ring, math.radians(90.0), P2DX) is None
    assert plan_turn(np.empty((0, 2)), math.radians(90.0), P2DX) == pytest.approx(math.pi / 2)


def test_recovery_turn_rate_saturates_finishes_and_never_turns_back() -> None:
    rec = RecoveryTurn(start_th_rad=1.0, turn_rad=math.radians(-150.0), max_rate_deg_s=45.0,
                       started_s=10.0, body=P2DX)
    assert rec.rate(1.0, 10.0) == -45.0
    near = 1.0 + math.radians(-140.0)  # 10 deg left: 2 x 10 = 20 deg/s
    assert rec.rate(near, 12.0) == pytest.approx(-20.0)
    assert rec.rate(1.0 + math.radians(-147.0), 12.0) is None  # within 6 deg: done
    assert rec.rate(1.0 + math.radians(-170.0), 12.0) is None  # past it: no turning back
    assert rec.rate(1.0, 10.0 + rec.limit_s + 0.1) is None  # out of time


def _safety(recoveries: int) -> Safety:
    cfg = with_overrides(Config(), loop={"progress_window_s": 5.0,
                                         "progress_recoveries": recoveries})
    return Safety(cfg, timeout_s=1000.0)


def _first(actions: list[tuple[float, str]], action: str) -> float:
    return next(t for t, a in actions if a == action)


def test_the_watchdog_asks_for_each_recovery_then_ends_no_progress() -> None:
    s = _safety(1)
    ticks = [0.1 * k for k in range(1, 120)]
    actions = [(t, s.check(t, 0, 0, 5000.0, True, False, 0.0).action) for t in ticks]
    assert [a for _, a in actions].count("recover") == 1
    t_recover, t_end = _first(actions, "recover"), _first(actions, "end")
    assert 5.0 <= t_recover - ticks[0] <= 5.11  # the first window
    assert 5.0 <= t_end - t_recover <= 5.11  # a whole window later
    assert s.report.recoveries == 1
    assert [e["event"] for e in s.report.events] == ["no_progress_recovery"]


def test_no_recoveries_ends_at_the_first_window() -> None:
    s = _safety(0)
    ticks = [0.1 * k for k in range(1, 60)]
    actions = [(t, s.check(t, 0, 0, 5000.0, True, False, 0.0).action) for t in ticks]
    assert "recover" not in [a for _, a in actions]
    assert 5.0 <= _first(actions, "end") - ticks[0] <= 5.11


def test_stall_bits_within_the_window_leave_no_recovery() -> None:
    s = _safety(1)
    t = 0.0
    for k in range(1, 60):
        t = 0.1 * k
        # the wheels stalled for a moment at 2 s (too short for the stall watchdog)
        v = s.check(t, 0, 0, 5000.0, True, 1.95 < t < 2.25, 0.0)
        if v.action == "end":
            break
    assert v.action == "end" and v.outcome == "no_progress"
    assert "the wheels stalled in that time, so no recovery turn" in v.message
    assert s.report.recoveries == 0


# The turn guard on the fused command. The door corner of the office's corrupt seed 504, in
# the robot frame where it met the body: ahead and to the right, 260 mm forward, 167 mm right,
# 50 mm from the front-right corner's outline.
DOOR_CORNER = np.array([[260.0, -167.0]])
ROT_ACCEL = 100.0  # deg/s^2, ARIA's p2dx.p


def test_a_tight_left_turn_into_the_corner_goes_right_instead() -> None:
    # Turning left swings the front-right corner (299 mm from the axle) through the point
    # (309 mm away, at -33 deg); turning right brings the point round to the front face.
    assert not sweep_is_clear(DOOR_CORNER, math.radians(20.0), P2DX)
    assert sweep_is_clear(DOOR_CORNER, math.radians(-20.0), P2DX)
    vel, rvel, note = guard_turn(DOOR_CORNER, 20.0, 61.0, 0.0, P2DX, ROT_ACCEL)
    assert (vel, rvel, note) == (20.0, -61.0, "turn guard: reversed")


def test_a_turn_under_way_that_cannot_stop_clear_is_not_reversed_the_robot_backs_off() -> None:
    # Turning left at 80 deg/s the robot needs 32 deg to stop (80^2 / 200): that sweep meets
    # the corner whatever is commanded, so reversing would only promise what it cannot keep;
    # backing straight away from the corner, ahead of it, is what is left.
    vel, rvel, note = guard_turn(DOOR_CORNER, 20.0, 61.0, 80.0, P2DX, ROT_ACCEL)
    assert (vel, rvel, note) == (-100.0, 0.0, "turn guard: backing")
    # already turning right, the reversal needs no stop first
    assert guard_turn(DOOR_CORNER, 20.0, 61.0, -40.0, P2DX, ROT_ACCEL)[2] == "turn guard: reversed"


def test_with_neither_sense_clear_the_robot_backs_away_or_stops() -> None:
    # walls 320 mm to either side: 20 deg either way swings a rear corner (368 mm from the
    # axle, at 145 deg) to 300 mm across, 20 mm from a wall
    sides = np.vstack((_wall_right(320.0), _wall_right(320.0) * [1.0, -1.0]))
    # the lane behind (262.5 mm either side of the axis) is open: back straight away
    assert guard_turn(sides, 0.0, 30.0, 0.0, P2DX, ROT_ACCEL) == (-100.0, 0.0,
                                                                  "turn guard: backing")
    # a wall 250 mm behind the rear (551 mm from the axle) closes it: stop
    behind = np.column_stack((np.full(9, -551.0), np.linspace(-200.0, 200.0, 9)))
    boxed = np.vstack((sides, behind))
    assert guard_turn(boxed, 0.0, 30.0, 0.0, P2DX, ROT_ACCEL) == (0.0, 0.0, "turn guard: held")
    # 350 mm behind the rear is outside the 300 mm it looks: back away
    assert guard_turn(np.vstack((sides, behind - [100.0, 0.0])), 0.0, 30.0, 0.0, P2DX,
                      ROT_ACCEL)[2] == "turn guard: backing"


def test_with_neither_sense_clear_a_forward_command_goes_on_straight_while_the_lane_is_open(
        ) -> None:
    sides = np.vstack((_wall_right(320.0), _wall_right(320.0) * [1.0, -1.0]))
    # the walls run along the lane, 57.5 mm outside it: on straight, at most 150 mm/s
    assert guard_turn(sides, 200.0, 61.0, 0.0, P2DX, ROT_ACCEL) == (150.0, 0.0,
                                                                    "turn guard: straight")
    assert guard_turn(sides, 80.0, 61.0, 0.0, P2DX, ROT_ACCEL) == (80.0, 0.0,
                                                                   "turn guard: straight")
    # a wall 250 mm past the front (460 mm from the axle) closes the lane: back away instead
    ahead = np.column_stack((np.full(9, 460.0), np.linspace(-200.0, 200.0, 9)))
    assert guard_turn(np.vstack((sides, ahead)), 200.0, 61.0, 0.0, P2DX,
                      ROT_ACCEL)[2] == "turn guard: backing"


def test_the_guard_stands_aside_after_changing_most_commands_for_a_window() -> None:
    watch = GuardStandoff(window_s=3.0, share=0.8, aside_s=2.0)
    t = 0.0
    while watch.active(t) and not watch.record(t, changed=True):  # 10 Hz, every one changed
        t = round(t + 0.1, 6)
    assert t == pytest.approx(2.7)  # the first whole window (90 % of it seen)
    assert not watch.active(3.0) and not watch.active(4.69) and watch.active(4.7)
    assert watch.margin_mm(3.0, 50.0) == 10.0 and watch.margin_mm(4.7, 50.0) == 50.0
    # back on: a fresh window, and three changes in four are not a standoff
    t = 4.7
    while t < 12.0:
        assert not watch.record(t, changed=round(t * 10) % 4 != 0)
        t = round(t + 0.1, 6)
    assert watch.active(12.0) and watch.margin_mm(12.0, 50.0) == 50.0


def test_clear_turns_wide_arcs_and_straight_driving_pass_unchanged() -> None:
    far = _wall_right(450.0)
    assert guard_turn(far, 0.0, 40.0, 0.0, P2DX, ROT_ACCEL) == (0.0, 40.0, None)
    # 300 mm/s at 30 deg/s is an arc of 573 mm radius: not a turn for the guard
    assert guard_turn(DOOR_CORNER, 300.0, 30.0, 0.0, P2DX, ROT_ACCEL) == (300.0, 30.0, None)
    assert guard_turn(DOOR_CORNER, 300.0, 0.0, 0.0, P2DX, ROT_ACCEL) == (300.0, 0.0, None)


def test_an_arc_carries_the_body_forward_as_it_turns() -> None:
    ahead = np.array([[330.0, 0.0]])  # 120 mm in front of the front face
    # on the spot the front face only turns past the point
    assert sweep_is_clear(ahead, math.radians(30.0), P2DX)
    # on a 300 mm arc, 30 deg carries the axle 155 mm forward: the face reaches the point
    assert not sweep_is_clear(ahead, math.radians(30.0), P2DX, radius_mm=300.0)
    # the same arc backwards (negative radius) moves away from it
    assert sweep_is_clear(ahead, math.radians(30.0), P2DX, radius_mm=-300.0)


def test_echo_memory_gives_back_points_where_they_were_seen() -> None:
    mem = EchoMemory(keep_s=3.0, capacity=8)
    # seen 500 mm ahead and 200 mm to the left from the origin, heading 0
    mem.add([(500.0, 0.0), (0.0, 200.0)], (0.0, 0.0, 0.0), t=10.0)
    # the robot has since driven 300 mm forward and turned left 90 deg
    pts = mem.points((300.0, 0.0, math.pi / 2), t=11.0, max_mm=1500.0)
    np.testing.assert_allclose(pts, [[0.0, -200.0], [200.0, 300.0]], atol=1e-9)
    assert len(mem.points((300.0, 0.0, 0.0), t=11.0, max_mm=250.0)) == 1  # reach
    assert len(mem.points((0.0, 0.0, 0.0), t=13.5, max_mm=1500.0)) == 0  # forgotten
    # the ring overwrites its oldest points
    for k in range(5):
        mem.add([(100.0 + k, 0.0), (0.0, 100.0 + k)], (0.0, 0.0, 0.0), t=11.0)
    assert len(mem.points((0.0, 0.0, 0.0), t=11.0, max_mm=1500.0)) == 8
    mem.clear()
    assert len(mem.points((0.0, 0.0, 0.0), t=11.0, max_mm=1500.0)) == 0
