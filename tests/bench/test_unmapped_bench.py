"""The unmapped benchmark's own pieces: where its box goes, and its command line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_runtime.config import Config
from fusion_runtime.map_mission import route_planner
from p2dx_benchmarks.unmapped import box_across_route, main
from p2dx_maps.world_gen import random_office, walled_in_goal


def test_the_box_sits_on_the_longest_leg_of_the_maps_own_route() -> None:
    office = random_office(5)
    assert office.goal is not None
    cx, cy = box_across_route(office)
    pts = np.asarray(route_planner(office, Config()).plan(office.start[:2], office.goal).points)
    legs = np.hypot(*(pts[1:] - pts[:-1]).T)
    k = int(np.argmax(legs))
    (x0, y0), (x1, y1) = pts[k], pts[k + 1]
    # on the leg, half way along it
    assert math.hypot(cx - (x0 + x1) / 2.0, cy - (y0 + y1) / 2.0) < 1e-6


def test_a_walled_in_goal_has_four_more_walls_round_it() -> None:
    office = random_office(5)
    closed = walled_in_goal(office, 1400.0)
    assert len(closed.walls) == len(office.walls) + 4
    assert closed.goal == office.goal and closed.start == office.start
    gx, gy = office.goal  # type: ignore[misc]
    extra = closed.walls[-4:]
    assert np.allclose(np.abs(extra[:, [0, 2]] - gx).max(), 700.0)
    assert np.allclose(np.abs(extra[:, [1, 3]] - gy).max(), 700.0)
    with pytest.raises(ValueError, match="no goal"):
        walled_in_goal(closed.__class__("empty", closed.walls, closed.obstacles), 1400.0)


@pytest.mark.parametrize("argv, words", [
    (["--cases", "boxes"], "unknown case 'boxes'"),
    (["--offices", "0"], "--offices must be at least 1"),
])
def test_a_wrong_option_is_one_clear_line(argv: list[str], words: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err
