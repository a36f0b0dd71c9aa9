"""WaypointFollower: reached, passed, never past the goal; distance left; turning on the spot."""

from __future__ import annotations

import math

import pytest

from fusion_runtime.waypoints import WaypointFollower

ROUTE = [(0.0, 0.0), (2000.0, 0.0), (2000.0, 2000.0), (4000.0, 2000.0)]


def test_advances_when_a_waypoint_is_reached() -> None:
    f = WaypointFollower(ROUTE, reach_mm=300.0, names=["a", "b", "goal"])
    assert (f.index, f.name, f.target) == (0, "a", (2000.0, 0.0))
    assert not f.update(1000.0, 0.0)
    assert f.update(1800.0, 100.0)  # 224 mm from a
    assert (f.index, f.name) == (1, "b")


def test_advances_when_a_waypoint_is_passed_but_not_when_far_off() -> None:
    f = WaypointFollower(ROUTE, reach_mm=300.0)
    assert not f.update(2400.0, 3000.0)  # beyond a's line but 3 m away: not a pass
    assert f.index == 0
    assert f.update(2500.0, -400.0)  # beyond the line square to the leg, 640 mm off
    assert f.index == 1


def test_the_goal_is_never_passed_and_several_waypoints_go_at_once() -> None:
    f = WaypointFollower([(0.0, 0.0), (2000.0, 0.0), (2200.0, 0.0), (4000.0, 0.0)],
                         reach_mm=100.0)
    assert f.update(2150.0, 0.0)  # the first passed, the second reached in one cycle
    assert f.index == 2 and f.at_goal_leg
    assert not f.update(4200.0, 0.0)  # past the goal: still the goal
    assert f.target == (4000.0, 0.0)


def test_distance_left_runs_along_the_route() -> None:
    f = WaypointFollower(ROUTE, reach_mm=300.0)
    assert f.length_mm == pytest.approx(6000.0)
    assert f.remaining_mm(0.0, 0.0) == pytest.approx(6000.0)
    assert f.remaining_mm(1000.0, 0.0) == pytest.approx(5000.0)
    f.update(2000.0, 100.0)
    assert f.remaining_mm(2000.0, 1000.0) == pytest.approx(3000.0)


def test_turns_on_the_spot_only_while_the_waypoint_is_behind() -> None:
    f = WaypointFollower(ROUTE, reach_mm=300.0, turn_start_deg=100.0, turn_stop_deg=20.0,
                         turn_w_deg_s=45.0)
    assert f.turn_rate(0.0, 0.0, 0.0) is None  # facing it
    w = f.turn_rate(0.0, 0.0, math.radians(-170.0))  # behind, to the left: turn CCW
    assert w == pytest.approx(45.0)
    assert f.turn_rate(0.0, 0.0, math.radians(-60.0)) == pytest.approx(45.0)  # hysteresis
    assert f.turn_rate(0.0, 0.0, math.radians(-15.0)) is None
    assert f.turn_rate(0.0, 0.0, math.radians(-60.0)) is None  # not behind: the fusion drives


def test_bad_routes_are_refused() -> None:
    with pytest.raises(ValueError, match="start and a goal"):
        WaypointFollower([(0.0, 0.0)], reach_mm=300.0)
    with pytest.raises(ValueError, match="names"):
        WaypointFollower(ROUTE, reach_mm=300.0, names=["only"])
    with pytest.raises(ValueError, match="reach_mm"):
        WaypointFollower(ROUTE, reach_mm=0.0)
