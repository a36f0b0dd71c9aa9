"""`p2dx serve` against the emulator: two goals in a row land in one frame."""

from __future__ import annotations

import math
from pathlib import Path

from tests.support.service import served_robot, stop_process, truth_rows


def test_two_goals_in_a_row_share_one_frame(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", sim_args=("--speed", "4")) as r:
        first = r.query("nav/goal", {"x": 1.5, "y": 0})
        assert first["accepted"], first
        res1 = r.wait_result(first["goal_id"])
        assert res1["outcome"] == "goal"
        second = r.query("nav/goal", {"x": 1.5, "y": 1.0})
        res2 = r.wait_result(second["goal_id"])
        assert res2["outcome"] == "goal"
        assert math.hypot(res2["x_mm"] - 1500.0, res2["y_mm"] - 1000.0) < 200.0
        code, _, err = stop_process(r.serve)
        assert code == 0, err
        stop_process(r.sim)  # the truth file is complete once the emulator has stopped
        rows = truth_rows(r.truth)
        start = rows[0]
        # by the emulator's truth the robot moved 1.5 m, then 1 m sideways: not 1.5 m further
        assert abs(rows[-1]["x_mm"] - start["x_mm"] - 1500.0) < 250.0
        assert abs(rows[-1]["y_mm"] - start["y_mm"] - 1000.0) < 250.0
