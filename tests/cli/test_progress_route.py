"""The live status line of a map mission names the active waypoint and the distance left
along the route."""

from __future__ import annotations

import pytest

from fusion_runtime.cli.progress import ProgressLine
from fusion_runtime.records import CycleRecord
from fusion_runtime.waypoints import WaypointFollower


def _record(cycle: int) -> CycleRecord:
    return CycleRecord(cycle=cycle, t=0.1 * cycle, x_mm=0.0, y_mm=0.0, th_rad=0.0,
                       goal_x_mm=0.0, goal_y_mm=0.0, d_min_mm=1000.0, d_left_mm=1000.0,
                       d_right_mm=1000.0, fuzzy_r=(1.0, 1.0, 1.0, 1.0), controllers=(),
                       fused_v_mm_s=0.0, fused_w_deg_s=0.0, total_energy=0.0, phase=2,
                       phase_changed=False, eliminated=(), compute_s=0.0, late=False)


def test_status_line_names_the_waypoint_and_the_distance_left(
        capsys: pytest.CaptureFixture[str]) -> None:
    route = WaypointFollower([(0.0, 0.0), (2000.0, 0.0), (2000.0, 2000.0)], reach_mm=300.0,
                             names=["door", "desk"])
    line = ProgressLine(enabled=True, every=1, force=True, route=route)
    line(_record(0), route.remaining_mm(1000.0, 0.0))
    err = capsys.readouterr().err
    assert "wp 1/2 door  left  3.00 m" in err
    assert "25.0%" in err  # 1 m of the route's 4 m
    route.update(2000.0, 100.0)
    line(_record(1), route.remaining_mm(2000.0, 1000.0))
    assert "wp 2/2 desk  left  1.00 m" in capsys.readouterr().err


def test_without_a_route_the_line_is_as_before(capsys: pytest.CaptureFixture[str]) -> None:
    line = ProgressLine(enabled=True, every=1, force=True)
    line(_record(0), 4000.0)
    line(_record(1), 1000.0)
    err = capsys.readouterr().err
    assert "to goal  1.00 m" in err and "75.0%" in err and "wp " not in err
