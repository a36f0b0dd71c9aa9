"""Option values that start with '-' (negative coordinates) are values, not option names."""

from __future__ import annotations

import pytest

from fusion_runtime.cli.common import join_negative_values, parse_xy
from fusion_runtime.cli.main import build_parser, main
from fusion_runtime.cli.sim import parse_pose


def _parse(argv: list[str]) -> object:
    return build_parser().parse_args(join_negative_values(argv))


def test_sim_pose_negative() -> None:
    args = _parse(["sim", "--pose", "-2.8,-2.9,-92"])
    assert parse_pose(args.pose) == (-2800.0, -2900.0, -92.0)  # type: ignore[attr-defined]


def test_run_goal_negative() -> None:
    args = _parse(["run", "--port", "/dev/null", "--goal", "-12,-5.5"])
    assert parse_xy(args.goal, "--goal") == (-12000.0, -5500.0)  # type: ignore[attr-defined]


@pytest.mark.parametrize(("option", "value"), [("--goal", "-3,2"), ("--start", "-0.5,-1,-90"),
                                               ("--start", "-.5,1")])
def test_demo_positions_negative(option: str, value: str) -> None:
    args = _parse(["demo", option, value])
    assert getattr(args, option.lstrip("-")) == value


def test_plain_options_are_untouched() -> None:
    argv = ["run", "--port", "/dev/null", "--goal", "1,2", "--quiet", "--on-link-loss", "stop"]
    assert join_negative_values(argv) == argv
    # a value that only looks like an option name stays an option name
    assert join_negative_values(["demo", "--goal", "--quiet"]) == ["demo", "--goal", "--quiet"]


def test_main_accepts_negative_goal(capsys: pytest.CaptureFixture[str]) -> None:
    # The goal parses; the run then fails on the missing port, which is what the message names.
    code = main(["run", "--port", "/dev/ttyNOPE7", "--goal", "-1.5,-2", "--no-telemetry", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert "/dev/ttyNOPE7" in err
    assert "expected one argument" not in err
