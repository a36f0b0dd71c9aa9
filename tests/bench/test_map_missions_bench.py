"""The map-mission benchmark (p2dx_benchmarks/map_missions.py) on the two-room test map: a run is
the same when run again (the batch link), it reaches the goal, and the table and the command
line say what was run."""

from __future__ import annotations

from pathlib import Path

import pytest

from p2dx_benchmarks.map_missions import format_map_suite, main, run_map_mission, run_map_suite

TWO_ROOMS = Path(__file__).resolve().parents[1] / "maps" / "data" / "two_rooms.map"


def test_a_map_mission_on_the_batch_link_is_the_same_run_again() -> None:
    first = run_map_mission(TWO_ROOMS, "desk", 1)
    again = run_map_mission(TWO_ROOMS, "desk", 1)
    assert first.outcome == "goal" and first.collisions == 0
    assert first.final_error_mm < 100.0  # goal_tolerance_mm
    assert (again.elapsed_s, again.final_error_mm, again.turn_guards) == (
        first.elapsed_s, first.final_error_mm, first.turn_guards)


def test_the_summary_counts_goals_and_collisions(tmp_path: Path) -> None:
    s = run_map_suite(TWO_ROOMS, ["desk", "window"], [0], keep=tmp_path)
    assert (s["n"], s["goal"], s["clean_goal"], s["runs_with_collisions"]) == (2, 2, 2, 0)
    assert [r["goal"] for r in s["runs"]] == ["desk", "window"]
    assert not list(tmp_path.iterdir())  # nothing to keep: both reached the goal cleanly
    table = format_map_suite([("defaults", s)])
    assert "| defaults | 2 | 2 | 2 | 0 (0) | goal 2 |" in table


def test_a_missing_map_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--map", "nope.map"])
    assert exc.value.code == 2
    assert "--map nope.map: map file not found" in capsys.readouterr().err


def test_a_run_gives_the_true_body_clearance_least_and_fifth_percentile() -> None:
    r = run_map_mission(TWO_ROOMS, "desk", 0)
    assert 0.0 < r.clearance_min_mm <= r.clearance_p5_mm < 2000.0


def test_set_changes_a_section_and_a_wrong_one_is_named(
        capsys: pytest.CaptureFixture[str]) -> None:
    from p2dx_benchmarks.map_missions import configured

    assert configured({"route.margin_mm": "150"}).route.margin_mm == 150.0
    assert configured({"turn_guard": False}).loop.turn_guard is False
    for bad, says in (("route.margn_mm=150", "[route] has no key 'margn_mm'"),
                      ("rout.margin_mm=150", "no configuration section [rout]"),
                      ("route.margin_mm=-5", "1 validation error"),
                      ("margin_mm", "expected SECTION.KEY=VALUE")):
        with pytest.raises(SystemExit) as exc:
            main(["--map", str(TWO_ROOMS), "--set", bad])
        assert exc.value.code == 2
        assert says in capsys.readouterr().err
