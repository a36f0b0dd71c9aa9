"""A mission on a map (``p2dx run --map``): named or numeric goal and start in the map frame,
the global route keeping the configured clearance, its waypoints, the ideal Table 3 column
and the expected odometry error. Everything here happens before the robot is touched.

Coordinates: the map frame of the .map file, mm and degrees inside, metres and degrees on
the command line. The robot's odometry origin is the start pose, so the loop reports poses in
the map frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fusion_runtime.config import Config
from fusion_runtime.report.metrics import ideal_metrics
from fusion_runtime.waypoints import WaypointFollower
from p2dx_maps.map_format import MapFormatError
from p2dx_maps.route import NoRouteError, Route, RoutePlanner, route_smoothness_deg
from p2dx_maps.route_fit import BodyRect
from p2dx_maps.world import Place, World
from p2dx_maps.worlds import UnknownWorldError, load_world

__all__ = ["MapMissionError", "MapMission", "plan_map_mission", "plan_route", "route_planner",
           "resolve_place",
           "load_map_world", "place_goal", "place_pose"]

# A goal NAME is any Goal / GoalWithHeading / Dock cairn (or a kind a MapInfo DockType or
# GoalType line declares): every place but the robot's home.
_NOT_GOALS = ("RobotHome",)
_START_ORDER = ("RobotHome", "Dock")


class MapMissionError(ValueError):
    """The map, goal or start cannot be used, or there is no route; the message names which."""


@dataclass(frozen=True, slots=True)
class MapMission:
    """A planned map mission. start (x mm, y mm, th rad) and goal (x mm, y mm) in the map frame;
    route.points start -> waypoints -> goal; names label the waypoints (the goal's name last)."""

    map_path: Path
    world: World
    start: tuple[float, float, float]
    start_name: str
    goal: tuple[float, float]
    goal_name: str
    route: Route
    names: tuple[str, ...]
    clearance_mm: float
    expected_drift_mm: float

    def follower(self, cfg: Config) -> WaypointFollower:
        """The waypoint follower the loop consults each cycle."""
        return WaypointFollower.configured(self.route.points.tolist(), cfg.route,
                                           cfg.controllers.w_max_deg_s, self.names)

    def ideal(self, cfg: Config) -> dict[str, float]:
        """The ideal column of Table 3 for the planned route."""
        m = cfg.metrics
        smooth = route_smoothness_deg(self.route.points, m.v_max_mm_s, m.smoothness_period_s)
        return ideal_metrics(self.route.length_mm, smooth, self.route.min_clearance_mm,
                             m.v_max_mm_s, m.smoothness_period_s)

    def run_info(self, cfg: Config) -> dict[str, Any]:
        """run.json entries: map, frame, start, goal, the route and the expected drift."""
        return {
            "world": self.world.name,
            "map": str(self.map_path.resolve()),
            "frame": "map",
            "start": [self.start[0], self.start[1], math.degrees(self.start[2])],
            "start_name": self.start_name,
            "goal": list(self.goal),
            "goal_name": self.goal_name,
            "route": {"points": self.route.points.tolist(), "names": list(self.names),
                      "length_mm": self.route.length_mm, "clearance_mm": self.clearance_mm,
                      "min_clearance_mm": self.route.min_clearance_mm},
            "odometry_drift_expected_mm": self.expected_drift_mm,
            "ideal": self.ideal(cfg),
        }


def _numbers(text: str) -> list[float] | None:
    try:
        values = [float(p) for p in text.split(",")]
    except ValueError:
        return None
    return values if all(math.isfinite(v) for v in values) else None


def resolve_place(world: World, name: str, exclude: tuple[str, ...] = ()) -> Place:
    """The place called ``name`` (exact, then case-insensitive) whose kind is not in
    ``exclude``. Raises MapMissionError listing the names the map has."""
    places = [p for p in world.places if p.kind not in exclude]
    for match in (lambda p: p.name == name, lambda p: p.name.lower() == name.lower()):
        found = [p for p in places if match(p)]
        if found:
            return found[0]
    known = ", ".join(repr(p.name) for p in places if p.name) or "none"
    raise MapMissionError(f"no place {name!r} in map {world.name!r}; its places: {known}")


def _goal(world: World, text: str) -> tuple[tuple[float, float], str]:
    values = _numbers(text)
    if values is not None:
        if len(values) != 2:
            raise MapMissionError(f"--goal: expected NAME or X,Y in metres, got {text!r}")
        return (values[0] * 1000.0, values[1] * 1000.0), f"({values[0]:g}, {values[1]:g})"
    try:
        p = resolve_place(world, text, _NOT_GOALS)
    except MapMissionError as exc:
        raise MapMissionError(f"--goal: {exc}") from None
    return (p.x_mm, p.y_mm), p.name


def _start(world: World, text: str | None) -> tuple[tuple[float, float, float], str]:
    if text is None:
        for kind in _START_ORDER:
            for p in world.places:
                if p.kind == kind:
                    return (p.x_mm, p.y_mm, math.radians(p.th_deg)), p.name or kind
        raise MapMissionError(f"--start: map {world.name!r} has no RobotHome or Dock; give "
                              "--start NAME or X,Y,TH")
    values = _numbers(text)
    if values is not None:
        if len(values) != 3:
            raise MapMissionError(f"--start: expected NAME or X,Y,TH (m, m, deg), got {text!r}")
        return (values[0] * 1000.0, values[1] * 1000.0, math.radians(values[2])), "start"
    try:
        p = resolve_place(world, text)
    except MapMissionError as exc:
        raise MapMissionError(f"--start: {exc}") from None
    return (p.x_mm, p.y_mm, math.radians(p.th_deg)), p.name


def load_map_world(map_path: str | Path) -> World:
    """The world of ``map_path`` (a .map file or a built-in world's name); MapMissionError
    names the file when it cannot be read."""
    try:
        return load_world(str(map_path))
    except (OSError, UnknownWorldError, MapFormatError) as exc:
        raise MapMissionError(f"--map {map_path}: {exc}") from None


def place_goal(world: World, name: str) -> tuple[float, float, float]:
    """The pose (mm, mm, rad) of the goal place ``name`` (any place but the robot's home);
    MapMissionError lists the map's places when there is none."""
    p = resolve_place(world, name, _NOT_GOALS)
    return p.x_mm, p.y_mm, math.radians(p.th_deg)


def place_pose(world: World, text: str | None) -> tuple[tuple[float, float, float], str]:
    """Where the robot stands: ``text`` a place name, "X,Y,TH" (m, m, deg), or None for the
    map's RobotHome, else its Dock; (pose mm, mm, rad; its name)."""
    return _start(world, text)


def plan_map_mission(map_path: str | Path, goal: str, start: str | None,
                     cfg: Config) -> MapMission:
    """Read the map, resolve ``goal`` (NAME or "X,Y" m) and ``start`` (NAME, "X,Y,TH" in m, m,
    deg, or None = the map's RobotHome, else its Dock) and plan the route.

    Raises MapMissionError for an unreadable or malformed map, an unknown name, a bad number
    list, or no route (the message names the goal).
    """
    path = Path(map_path)
    world = load_map_world(map_path)
    goal_xy, goal_name = _goal(world, goal)
    start_pose, start_name = _start(world, start)
    try:
        return plan_route(world, path, start_pose, start_name, goal_xy, goal_name, cfg)
    except MapMissionError as exc:
        raise MapMissionError(f"--goal {goal}: {exc}") from None


def route_planner(world: World, cfg: Config) -> RoutePlanner:
    """The planner of ``world`` keeping the ``route`` section's clearance (its grid is built
    here: a service that plans goal after goal builds it once)."""
    rc = cfg.route
    return RoutePlanner(world, rc.robot_radius_mm, rc.margin_mm, comfort_mm=rc.comfort_mm,
                        resolution_mm=rc.resolution_mm, extra_solids=world.forbidden,
                        body=route_body(cfg), body_fit_mm=rc.body_fit_mm)


def route_body(cfg: Config) -> BodyRect:
    """The body's rectangle about its axle (mm) that map routes are fitted to."""
    rc = cfg.route
    return BodyRect(rc.body_front_mm, rc.body_rear_mm, rc.robot_radius_mm)


def plan_route(world: World, map_path: Path, start_pose: tuple[float, float, float],
               start_name: str, goal_xy: tuple[float, float], goal_name: str,
               cfg: Config, planner: RoutePlanner | None = None) -> MapMission:
    """The mission from ``start_pose`` (mm, mm, rad) to ``goal_xy`` (mm) on a loaded map,
    keeping the configured clearance (``planner``: one already built for ``world`` and
    ``cfg``). Raises MapMissionError when there is no route."""
    rc = cfg.route
    if planner is None:
        planner = route_planner(world, cfg)
    try:
        route = planner.plan(start_pose[:2], goal_xy, goal_name)
    except NoRouteError as exc:
        raise MapMissionError(str(exc)) from None
    n = len(route.points) - 1
    names = tuple(f"wp{k}" for k in range(1, n)) + (goal_name,)
    return MapMission(map_path, world, start_pose, start_name, goal_xy, goal_name, route, names,
                      planner.clearance_mm, rc.odometry_error_ratio * route.length_mm)
