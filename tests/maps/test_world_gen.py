"""Random offices: deterministic per seed and always feasible; built-in maps up to date."""

from pathlib import Path

import numpy as np
import pytest

from p2dx_maps.map_format import dump_map
from p2dx_maps.route import ideal_route
from p2dx_maps.world_gen import BUILTIN_BUILDERS, random_office
from p2dx_maps.worlds import WORLDS


@pytest.mark.parametrize("seed", range(20))
def test_random_office_deterministic_and_feasible(seed: int) -> None:
    a = random_office(seed)
    b = random_office(seed)
    np.testing.assert_array_equal(a.walls, b.walls)
    np.testing.assert_array_equal(a.obstacles, b.obstacles)
    assert a.goal == b.goal and a.start == (0.0, 0.0, 0.0)
    assert a.goal is not None
    route = ideal_route(a, a.start[:2], a.goal, 250.0, include_obstacles=True,
                        resolution_mm=50.0)
    assert route.min_clearance_mm >= 300.0
    assert route.length_mm >= 4000.0


def test_seeds_differ() -> None:
    assert not np.array_equal(random_office(1).walls, random_office(2).walls)


def test_committed_maps_match_the_builders() -> None:
    for name, build in BUILTIN_BUILDERS.items():
        assert Path(WORLDS[name]).read_text() == dump_map(build()), name
