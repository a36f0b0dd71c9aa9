"""fit_body: waypoints moved where the body's rectangle, not the disc at its axle, comes near
a wall; by hand in the built-in 2 m corridor (walls at y = -1000 and +1000 mm)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from p2dx_maps.route_fit import BodyRect, fit_body
from p2dx_maps.world import World
from p2dx_maps.worlds import load_world

# the Pioneer's rectangle about its axle: 210 mm ahead, 301 mm behind, 212.5 mm each side
PIONEER = BodyRect(210.0, 301.0, 212.5)


def _least_on_route(world: World, points: np.ndarray) -> float:
    """Least clearance (mm) of the body placed every 20 mm along each leg on its heading,
    from the leg's 300 mm past the start to 300 mm short of the goal."""
    least = math.inf
    total = sum(float(np.hypot(*(b - a))) for a, b in zip(points[:-1], points[1:], strict=True))
    done = 0.0
    for a, b in zip(points[:-1], points[1:], strict=True):
        length = float(np.hypot(*(b - a)))
        heading = math.atan2(b[1] - a[1], b[0] - a[0])
        for s in np.arange(0.0, length, 20.0):
            if 300.0 <= done + s <= total - 300.0:
                x, y = a + (b - a) * (s / length)
                least = min(least, world.box_clearance(x, y, heading, 210.0, 301.0, 212.5))
        done += length
    return least


def test_a_waypoint_by_the_wall_moves_into_the_corridor() -> None:
    world = load_world("corridor")
    # the middle waypoint 700 mm up: the body's left side is 87.5 mm from the wall there, and
    # its corners, slanted 13 deg on the legs, come nearer still
    points = np.array([[0.0, 0.0], [3000.0, 700.0], [6000.0, 0.0]])
    before = _least_on_route(world, points)
    assert before < 90.0
    fitted = fit_body(points, world, PIONEER, reach_mm=200.0)
    # the ends stay; the waypoint moves at most 200 mm, down toward the middle
    assert fitted[0] == pytest.approx(points[0]) and fitted[-1] == pytest.approx(points[-1])
    moved = float(np.hypot(*(fitted[1] - points[1])))
    assert 0.0 < moved <= 200.0 + 1e-9
    assert fitted[1][1] < points[1][1]
    after = _least_on_route(world, fitted)
    assert after > before + 100.0


def test_a_route_that_keeps_its_distance_is_left_as_it_is() -> None:
    world = load_world("corridor")
    points = np.array([[0.0, 0.0], [3000.0, 200.0], [6000.0, 0.0]])
    fitted = fit_body(points, world, PIONEER, reach_mm=200.0)
    assert np.array_equal(fitted, points)


def test_no_reach_or_no_interior_waypoint_changes_nothing() -> None:
    world = load_world("corridor")
    points = np.array([[0.0, 0.0], [3000.0, 700.0], [6000.0, 0.0]])
    assert np.array_equal(fit_body(points, world, PIONEER, reach_mm=0.0), points)
    two = np.array([[0.0, 700.0], [6000.0, 700.0]])
    assert np.array_equal(fit_body(two, world, PIONEER), two)
