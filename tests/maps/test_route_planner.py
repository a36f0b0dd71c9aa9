"""RoutePlanner: the shortest route keeping a clearance, on built-in worlds and on a written
two-room map with a doorway; named places read from cairns."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from p2dx_maps.map_format import load_map, parse_map
from p2dx_maps.route import NoRouteError, RoutePlanner, resample_route
from p2dx_maps.worlds import load_world

TWO_ROOMS = Path(__file__).with_name("data") / "two_rooms.map"


def _crossings_x(points: np.ndarray, x: float) -> list[float]:
    """y where the polyline crosses the vertical line at x (mm)."""
    ys = []
    for (x0, y0), (x1, y1) in zip(points[:-1], points[1:], strict=True):
        if (x0 - x) * (x1 - x) < 0:
            ys.append(y0 + (x - x0) / (x1 - x0) * (y1 - y0))
    return ys


def test_two_room_route_goes_through_the_doorway_with_clearance() -> None:
    world = load_map(TWO_ROOMS)
    planner = RoutePlanner(world, 215.0, 100.0)
    route = planner.plan((1000.0, 1000.0), (7000.0, 3000.0), "desk")
    # the wall between the rooms is at x = 4000 with a door at y = 1500..2500
    (y,) = _crossings_x(route.points, 4000.0)
    assert 1500.0 + 315.0 - 50.0 <= y <= 2500.0 - 315.0 + 50.0
    dense = resample_route(route.points, 25.0)
    # exact distances to the walls: the whole route keeps the clearance to within a cell
    assert float(np.min(world.clearance(dense))) >= 315.0 - 50.0
    assert route.min_clearance_mm >= 100.0 - 50.0
    # a handful of waypoints, not a staircase of grid cells
    assert 3 <= len(route.points) <= 8
    assert route.points[0].tolist() == [1000.0, 1000.0]
    assert route.points[-1].tolist() == [7000.0, 3000.0]
    # nearly as short as the taut string through the door post corner
    assert route.length_mm < 1.15 * (np.hypot(3000, 1000) + np.hypot(3000, 1000))


def test_a_goal_in_a_closed_room_has_no_route_and_the_error_names_it() -> None:
    planner = RoutePlanner(load_map(TWO_ROOMS), 215.0, 100.0)
    with pytest.raises(NoRouteError, match="no route to store"):
        planner.plan((1000.0, 1000.0), (9800.0, 2000.0), "store")
    with pytest.raises(NoRouteError, match="outside map"):
        planner.plan((1000.0, 1000.0), (90000.0, 2000.0), "far")


def test_a_wider_robot_no_longer_fits_through_the_doorway() -> None:
    world = load_map(TWO_ROOMS)
    RoutePlanner(world, 300.0, 100.0).plan((1000.0, 1000.0), (7000.0, 3000.0))
    with pytest.raises(NoRouteError):
        RoutePlanner(world, 450.0, 100.0).plan((1000.0, 1000.0), (7000.0, 3000.0))


def test_map_points_are_kept_clear_of_too() -> None:
    # the DATA points of two_rooms.map form a 50 mm square at (2000..2050, 2000..2050)
    world = load_map(TWO_ROOMS)
    route = RoutePlanner(world, 215.0, 100.0).plan((1000.0, 1000.0), (3000.0, 3000.0))
    dense = resample_route(route.points, 25.0)
    d = np.hypot(dense[:, 0] - 2025.0, dense[:, 1] - 2025.0)
    assert float(np.min(d)) >= 315.0 - 50.0
    assert len(route.points) > 2  # the straight line would run through the points


def test_a_start_against_a_wall_first_leaves_it() -> None:
    world = load_map(TWO_ROOMS)
    route = RoutePlanner(world, 215.0, 100.0).plan((250.0, 1000.0), (3000.0, 1000.0))
    assert route.points[0].tolist() == [250.0, 1000.0]
    assert route.points[1][0] >= 315.0 - 50.0


@pytest.mark.parametrize("name", ["office", "corridor", "open_room", "cluttered"])
def test_builtin_worlds_route_start_to_goal(name: str) -> None:
    world = load_world(name)
    assert world.goal is not None
    route = RoutePlanner(world, 215.0, 100.0).plan(world.start[:2], world.goal)
    straight = float(np.hypot(world.goal[0] - world.start[0], world.goal[1] - world.start[1]))
    assert straight - 1e-6 <= route.length_mm < 1.5 * straight + 2000.0
    dense = resample_route(route.points, 25.0)
    assert float(np.min(world.clearance(dense))) >= 315.0 - 50.0


def test_the_office_route_turns_the_corner_once() -> None:
    world = load_world("office")
    assert world.goal is not None
    route = RoutePlanner(world, 215.0, 100.0).plan(world.start[:2], world.goal)
    d = np.diff(route.points, axis=0)
    heading = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    assert abs(heading[0]) < 15.0 and abs(heading[-1] - 90.0) < 20.0  # east, then north


def test_cairns_become_named_places_and_declared_dock_types_count() -> None:
    world = load_map(TWO_ROOMS)
    assert [(p.kind, p.name) for p in world.places] == [
        ("Dock", "Dock"), ("Goal", "window"), ("GoalWithHeading", "desk"), ("Goal", "store")]
    desk = world.places[2]
    assert (desk.x_mm, desk.y_mm, desk.th_deg) == (7000.0, 3000.0, 90.0)
    text = ("2D-Map\nMapInfo: DockType Name=DockPioneer \"Label=Pioneer dock\"\n"
            'Cairn: DockPioneer 500 -200 45 "" ICON "charger"\n'
            'Cairn: ForbiddenLine 0 0 0 "" ICON "" 0 0 10 10\nLINES\n0 0 1000 0\nDATA\n')
    places = parse_map(text).places
    assert [(p.kind, p.name, p.th_deg) for p in places] == [("DockPioneer", "charger", 45.0)]


def test_a_forbidden_line_is_planned_around_but_is_not_solid() -> None:
    text = TWO_ROOMS.read_text().replace(
        'Cairn: Dock', 'Cairn: ForbiddenLine 0 0 0 "" ICON "" 4000 1500 4000 2500\nCairn: Dock')
    world = parse_map(text, name="two_rooms_closed")
    assert world.forbidden.tolist() == [[4000.0, 1500.0, 4000.0, 2500.0]]
    # the emulator's world is unchanged: the doorway is still open to rays
    assert len(world.segments) == len(load_map(TWO_ROOMS).segments)
    start, desk = (1000.0, 1000.0), (7000.0, 3000.0)
    RoutePlanner(world, 215.0, 100.0).plan(start, desk)
    with pytest.raises(NoRouteError, match="no route to desk"):
        RoutePlanner(world, 215.0, 100.0, extra_solids=world.forbidden).plan(start, desk, "desk")
