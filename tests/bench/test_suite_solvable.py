"""BARN-style honesty in the scenario suite: each world is checked for a route on its
ground-truth map, and success is given over the solvable worlds beside the overall rate."""

from __future__ import annotations

from typing import Any

from p2dx_benchmarks.suite import format_table, summarize_runs
from p2dx_benchmarks.suite_mission import route_check


def _row(scenario: str, ok: bool, solvable: bool, outcome: str) -> dict[str, Any]:
    return {"scenario": scenario, "method": "dif", "goal_reached": ok, "collisions": 0,
            "outcome": outcome, "solvable": solvable, "safety_mm": 300.0,
            "average_velocity_mm_s": 280.0, "smoothness_deg": 1.0,
            "travelled_distance_m": 20.0, "elapsed_time_s": 70.0}


def test_the_office_has_a_route_for_the_robot_half_width() -> None:
    solvable, gap = route_check("office")
    assert solvable and gap > 100.0


def test_success_is_also_counted_over_the_solvable_worlds_only() -> None:
    rows = [_row("a", True, True, "goal"), _row("b", False, True, "no_progress"),
            _row("c", False, False, "no_progress"), _row("d", True, True, "goal")]
    s = summarize_runs(rows, ["dif"])["dif"]
    assert (s["success"], s["runs"], s["success_solvable"], s["solvable"]) == (2, 4, 2, 3)
    assert s["outcomes"] == {"goal": 2, "no_progress": 2}
    table = format_table({"dif": s})
    assert "2/4 (50.0%)" in table and "2/3 (66.7%)" in table
