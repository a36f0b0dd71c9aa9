"""Sonar localization on the paper's office by the emulator's truth, over several seeds: the
pose holds where dead reckoning with a biased odometry drifts by metres, a kidnapped robot
finds itself again, and a robot that knows nothing of its pose finds it. Missions run on the
batch link (the driver and the emulator in one process, lockstep), through the same code as
``p2dx run --map`` and ``p2dx serve --map``."""

from __future__ import annotations

from pathlib import Path

import pytest

from p2dx_benchmarks.localization import run_tour
from p2dx_benchmarks.map_missions import run_map_mission

OFFICE = Path("office")
BIAS = (1.01, 0.99, 1.02)
SEEDS = (1, 2, 3, 4)


@pytest.mark.parametrize("seed", SEEDS)
def test_localized_missions_hold_the_pose_that_dead_reckoning_loses(seed: int) -> None:
    mcl = run_map_mission(OFFICE, "12,5", seed, start="0,0,0", localization="mcl",
                          odometry_bias=BIAS)
    off = run_map_mission(OFFICE, "12,5", seed, start="0,0,0", localization="off",
                          odometry_bias=BIAS)
    assert mcl.outcome == "goal" and mcl.collisions == 0
    assert mcl.true_goal_error_mm <= 300.0
    assert mcl.pose_error_max_mm <= 300.0
    # the same bias without localization: the pose is metres off by the truth
    assert off.pose_error_max_mm >= 1000.0


@pytest.mark.parametrize("seed", SEEDS)
def test_a_kidnapped_robot_is_found_again_within_ten_metres(seed: int) -> None:
    run = run_tour(OFFICE, seed, "mcl", kidnap_m=1.5, kidnap_at_s=15.0, goals=("goal",))
    assert run.recovered_after_m <= 10.0, run


@pytest.mark.parametrize("seed", SEEDS)
def test_global_localization_finds_the_pose_within_fifteen_metres(seed: int) -> None:
    run = run_tour(OFFICE, seed, "mcl", global_start=True, goals=("goal",))
    assert run.recovered_after_m <= 15.0, run
