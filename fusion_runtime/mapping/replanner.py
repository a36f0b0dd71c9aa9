"""A route out of a trap, planned on what the sonar has seen.

A mission without a map steers straight at its goal, and the paper's controllers can settle
in a local minimum: a dead end, a room whose door lies behind the robot. The loop's progress
watchdog notices. :class:`GridReplanner` keeps a :class:`SonarGrid` fed from every SIP, and
when asked plans a route to the goal around every cell the sonar has found occupied. Cells
never seen count as free (the freespace assumption of D* Lite). The route is planned by the
map missions' planner (``p2dx_maps.route.RoutePlanner``), with the occupied cells as small
solid squares, so it keeps the same clearance and goes through the middle of the gaps it
finds. Lengths in mm, angles in rad, the mission's world frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from fusion_runtime.mapping.grid import SonarGrid
from p2dx_maps.route import NoRouteError, RoutePlanner
from p2dx_maps.world import World, box_segments

__all__ = ["GridReplanner"]


class GridReplanner:
    """The sonar grid of a mission, ``half_size_mm`` around its start each way, and routes
    on it for a body of ``robot_radius_mm`` keeping ``margin_mm`` more (grid cells of
    ``resolution_mm``; a cell counts as occupied above ``occupied_log_odds``).

    ``sonar_poses``: each disc's (x mm, y mm, heading deg) on the robot.
    """

    def __init__(self, sonar_poses: Sequence[tuple[float, float, float]],
                 start_xy: tuple[float, float], robot_radius_mm: float, margin_mm: float, *,
                 half_size_mm: float = 30000.0, resolution_mm: float = 100.0,
                 occupied_log_odds: float = 0.5) -> None:
        x, y = start_xy
        self.grid = SonarGrid((x - half_size_mm, y - half_size_mm, x + half_size_mm,
                               y + half_size_mm), resolution_mm)
        self._mounts = [(float(mx), float(my), math.radians(mth)) for mx, my, mth in sonar_poses]
        self.robot_radius_mm = robot_radius_mm
        self.margin_mm = margin_mm
        self.occupied_log_odds = occupied_log_odds
        self.plans = 0

    def observe(self, st: Any, x_mm: float, y_mm: float, th_rad: float) -> None:
        """This SIP's new readings (``st.last_sonar_numbers``, ``st.ranges_mm``: mm, inf for
        no echo) from the robot at world pose (x, y mm, th rad)."""
        numbers = st.last_sonar_numbers
        if not numbers:
            return
        c, s = math.cos(th_rad), math.sin(th_rad)
        ranges = st.ranges_mm
        for i in numbers:
            if i >= len(self._mounts):
                continue
            mx, my, mth = self._mounts[i]
            self.grid.integrate(x_mm + c * mx - s * my, y_mm + s * mx + c * my, th_rad + mth,
                                float(ranges[i]))

    def solids(self) -> World:
        """The occupied cells as a world of small solid squares (one per cell)."""
        g = self.grid
        rows, cols = np.nonzero(g.occupied(self.occupied_log_odds))
        res = g.resolution_mm
        xs = g.x0 + (cols + 0.5) * res
        ys = g.y0 + (rows + 0.5) * res
        squares = [box_segments(float(cx), float(cy), res, res) for cx, cy in zip(xs, ys,
                                                                                  strict=True)]
        walls = np.concatenate(squares) if squares else np.zeros((0, 4))
        return World("sonar grid", walls, np.zeros((0, 4)))

    def plan(self, start_xy: tuple[float, float],
             goal_xy: tuple[float, float]) -> list[tuple[float, float]] | None:
        """A route from start to goal (mm) around what the sonar has found, start first and
        goal last, or None when the grid leaves no way through."""
        self.plans += 1
        solid = self.solids()
        if len(solid.segments) == 0:
            return None
        # the planner's grid covers the solids; the start and the goal must lie on it
        x0, y0, x1, y1 = solid.bounds
        xs = (x0, x1, start_xy[0], goal_xy[0])
        ys = (y0, y1, start_xy[1], goal_xy[1])
        frame = box_segments((min(xs) + max(xs)) / 2.0, (min(ys) + max(ys)) / 2.0,
                             max(xs) - min(xs) + 4000.0, max(ys) - min(ys) + 4000.0)
        world = World("sonar grid", np.concatenate((solid.walls, frame)), np.zeros((0, 4)))
        planner = RoutePlanner(world, self.robot_radius_mm, self.margin_mm,
                               resolution_mm=self.grid.resolution_mm, include_obstacles=False)
        try:
            route = planner.plan(start_xy, goal_xy)
        except NoRouteError:
            return None
        return [(float(px), float(py)) for px, py in route.points.tolist()]
