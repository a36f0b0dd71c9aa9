"""A route out of a trap, planned on what the sonar has seen.

A mission without a map steers straight at its goal, and the paper's controllers can settle
in a local minimum: a dead end, a room whose door lies behind the robot. The loop's progress
watchdog notices. :class:`GridReplanner` keeps a :class:`SonarGrid` fed from every SIP, and
when asked plans a route to the goal around every cell the sonar has found occupied. Cells
never seen count as free (the freespace assumption of D* Lite). The route is planned by the
map missions' planner (``p2dx_maps.route.RoutePlanner``), with the occupied cells as small
solid squares, so it keeps the same clearance and goes through the middle of the gaps it
finds. While the robot follows such a route, :meth:`GridReplanner.blocking` tells whether
the sonar has since found something on it, and where. When the grid leaves no way through at all,
``plan`` says so (None): the goal cannot be reached for this body, which is what the loop's
``unreachable`` outcome rests on. Lengths in mm, angles in rad, the mission's world frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from fusion_runtime.config import Config
from fusion_runtime.mapping.anchor import match_to_grid
from fusion_runtime.mapping.grid import SonarGrid
from fusion_runtime.records import GridSample
from p2dx_maps.route import NoRouteError, RoutePlanner
from p2dx_maps.world import World, box_segments

__all__ = ["GridReplanner", "replanner_for"]

#: on a map, a cell is found above this log odds (two echo arcs more than the misses):
#: one arc of the cone draws a box half a metre wider at 2 m, too wide for the corridor it
#: leaves passable, and the beams that pass beside the box later take the excess back
_MAP_OCCUPIED = 1.5

#: a correction from the echoes is taken only when it explains them this much better than
#: none (nats) and is larger than the match can resolve: at 100 mm cells and 40-60 echoes
#: its corrections of a pose already within 60 mm scatter by 100-250 mm and 2-5 degrees,
#: while poses 300 mm and 10 degrees off come back to within about 120 mm and 2 degrees
#: (docs/mapping.md, "After a reconnect")
_ANCHOR_GAIN = 10.0
_ANCHOR_MIN_MM = 200.0
_ANCHOR_MIN_RAD = math.radians(5.0)


class GridReplanner:
    """The sonar grid of a mission, ``half_size_mm`` around its start each way, and routes
    on it for a body of ``robot_radius_mm`` keeping ``margin_mm`` more (grid cells of
    ``resolution_mm``; a cell counts as occupied above ``occupied_log_odds``).

    With a ``base`` map the grid covers the map and starts from it, and routes are planned
    on the map (at ``plan_resolution_mm``, ``comfort_mm`` as its route planner) with what the
    sonar found beyond it: cells occupied more than ``base_margin_mm`` from every line of
    the map (nearer ones are the map's own walls, seen with the pose's error), marked by
    echoes the map does not explain (no line within the cone up to ``explained_mm`` past
    the echo).

    ``sonar_poses``: each disc's (x mm, y mm, heading deg) on the robot.
    """

    def __init__(self, sonar_poses: Sequence[tuple[float, float, float]],
                 start_xy: tuple[float, float], robot_radius_mm: float, margin_mm: float, *,
                 half_size_mm: float = 30000.0, resolution_mm: float = 100.0,
                 occupied_log_odds: float = 0.5, base: World | None = None,
                 base_margin_mm: float = 300.0, plan_resolution_mm: float | None = None,
                 comfort_mm: float = 300.0, explained_mm: float = 150.0) -> None:
        if base is None:
            x, y = start_xy
            self.grid = SonarGrid((x - half_size_mm, y - half_size_mm, x + half_size_mm,
                                   y + half_size_mm), resolution_mm)
            self._known = np.zeros_like(self.grid.log_odds, dtype=bool)
        else:
            self.grid = SonarGrid.for_world(base, resolution_mm=resolution_mm)
            # the cells within base_margin_mm of a map cell (centre to centre) are the map's
            map_cells = self.grid.occupied()
            self._known = (ndimage.distance_transform_edt(~map_cells) * resolution_mm
                           <= base_margin_mm) if map_cells.any() else map_cells
        self.base = base
        self._prior = self.grid.log_odds.copy()  # what forget() goes back to
        self._mounts = [(float(mx), float(my), math.radians(mth)) for mx, my, mth in sonar_poses]
        self.robot_radius_mm = robot_radius_mm
        self.margin_mm = margin_mm
        self.occupied_log_odds = occupied_log_odds
        self.plan_resolution_mm = plan_resolution_mm or resolution_mm
        self.comfort_mm = comfort_mm
        self.explained_mm = explained_mm
        self.squeeze = base is not None  # see plan()
        self.plans = 0
        self._held: list[tuple[float, float]] | None = None  # echo ends kept aside, see hold()

    def observe(self, st: Any, x_mm: float, y_mm: float, th_rad: float) -> None:
        """This SIP's new readings (``st.last_sonar_numbers``, ``st.ranges_mm``: mm, inf for
        no echo) from the robot at world pose (x, y mm, th rad)."""
        numbers = st.last_sonar_numbers
        if not numbers:
            return
        c, s = math.cos(th_rad), math.sin(th_rad)
        ranges = st.ranges_mm
        held = self._held
        for i in numbers:
            if i >= len(self._mounts):
                continue
            mx, my, mth = self._mounts[i]
            ox, oy, axis, r = x_mm + c * mx - s * my, y_mm + s * mx + c * my, th_rad + mth, \
                float(ranges[i])
            if held is not None:
                if r <= self.grid.max_range_mm:  # inf (no echo) too is left out
                    held.append((ox + r * math.cos(axis), oy + r * math.sin(axis)))
                continue
            self.grid.integrate(ox, oy, axis, r, mark=not self._explained(ox, oy, axis, r))

    def hold(self) -> None:
        """Keep the echoes of the next readings aside instead of mapping them: the pose they
        are read from is in doubt (after a reconnect) until :meth:`anchor`."""
        self._held = []

    def anchor(self, pivot_xy: tuple[float, float], reach_mm: float,
               reach_rad: float) -> tuple[float, float, float, float] | None:
        """The rigid correction about ``pivot_xy`` (mm) that lays the echoes held since
        :meth:`hold` back on the grid's walls (mapping/anchor.py): (dx mm, dy mm, dth rad,
        and how much better it explains them than no move, nats). None when they do not say
        clearly that the pose should move: too few echoes, a correction the match cannot
        resolve, or one not clearly better than none. Mapping goes on either way."""
        held, self._held = self._held, None
        if not held:
            return None
        g = self.grid
        a = match_to_grid(
            g.occupied(self.occupied_log_odds), (g.x0, g.y0), g.resolution_mm, np.array(held),
            pivot_xy, reach_mm=reach_mm, reach_rad=reach_rad)
        if a is None or a.gain < _ANCHOR_GAIN or (
                math.hypot(a.dx_mm, a.dy_mm) <= _ANCHOR_MIN_MM
                and abs(a.dth_rad) <= _ANCHOR_MIN_RAD):
            return None
        return a.dx_mm, a.dy_mm, a.dth_rad, a.gain

    def forget(self) -> None:
        """Drop every reading: the grid is the map again (or empty without one)."""
        self.grid.log_odds[:] = self._prior

    def _explained(self, ox: float, oy: float, axis_rad: float, range_mm: float) -> bool:
        """Whether the base map explains an echo at ``range_mm`` from a disc at (ox, oy) mm
        facing ``axis_rad``: a line of the map lies within the cone no farther than the echo
        plus ``explained_mm``. Such an echo frees the cells short of it and marks nothing:
        its arc, drawn the cone's width across, would smear the map's own corners and door
        frames into the space beside them."""
        base = self.base
        if base is None or not math.isfinite(range_mm):
            return False
        reach = range_mm + self.explained_mm
        half = self.grid.half_cone
        nearest = min(base.cast_ray(ox, oy, math.cos(a), math.sin(a), reach)[0]
                      for a in (axis_rad - half, axis_rad, axis_rad + half))
        return nearest <= reach

    def found(self, occupied_log_odds: float | None = None) -> NDArray[np.bool_]:
        """The cells the sonar found occupied (log odds above ``occupied_log_odds``, the
        grid's own threshold when None) that the base map does not explain."""
        level = self.occupied_log_odds if occupied_log_odds is None else occupied_log_odds
        return self.grid.occupied(level) & ~self._known  # type: ignore[no-any-return]

    def sample(self, t: float, frame: str) -> GridSample:
        """The grid as it stands at mission time ``t`` (s), in ``frame``: with a map all of
        it, without one the box the sonar has seen (its first cell while it has seen
        nothing)."""
        g = self.grid
        whole = (slice(0, g.nrows), slice(0, g.ncols))
        window = whole if self.base is not None else g.seen() or (slice(0, 1), slice(0, 1))
        cells = g.occupancy(window)
        rows, cols = window
        return GridSample(t, frame, g.resolution_mm, g.x0 + cols.start * g.resolution_mm,
                          g.y0 + rows.start * g.resolution_mm, int(cells.shape[1]),
                          int(cells.shape[0]), cells.tobytes(), int(np.count_nonzero(self.found())))

    def solids(self, occupied_log_odds: float | None = None) -> World:
        """The found cells (see :meth:`found`) as a world of small solid squares (one per
        cell)."""
        g = self.grid
        rows, cols = np.nonzero(self.found(occupied_log_odds))
        res = g.resolution_mm
        xs = g.x0 + (cols + 0.5) * res
        ys = g.y0 + (rows + 0.5) * res
        squares = [box_segments(float(cx), float(cy), res, res) for cx, cy in zip(xs, ys,
                                                                                  strict=True)]
        walls = np.concatenate(squares) if squares else np.zeros((0, 4))
        return World("sonar grid", walls, np.zeros((0, 4)))

    def plan(self, start_xy: tuple[float, float], goal_xy: tuple[float, float],
             occupied_log_odds: float | None = None) -> list[tuple[float, float]] | None:
        """A route from start to goal (mm) around what the sonar has found (and the base map),
        start first and goal last (without a map, the straight line while it has found
        nothing); an empty list when a way is left that is not one to follow; None when the
        grid leaves no way through for the body.

        The route keeps the margin where it can. Where the found cells leave less (a box in
        a corridor, drawn a cell larger than it is), it is planned again for the body alone:
        with a map (``squeeze``), that route is the answer; without one, whose cells may be
        a cell off the walls, it is not followed, and only says that a way is left. Only
        when that fails too is there no way. ``occupied_log_odds``: plan round the cells
        found above this instead of the grid's own threshold."""
        self.plans += 1
        solid = self.solids(occupied_log_odds)
        if self.base is None and len(solid.segments) == 0:
            return [start_xy, goal_xy]
        for margin in dict.fromkeys((self.margin_mm, 0.0)):
            try:
                route = self._planner(solid, start_xy, goal_xy, margin).plan(start_xy, goal_xy)
            except NoRouteError:
                continue
            if margin < self.margin_mm and not self.squeeze:
                return []
            return [(float(px), float(py)) for px, py in route.points.tolist()]
        return None

    def _planner(self, solid: World, start_xy: tuple[float, float],
                 goal_xy: tuple[float, float], margin_mm: float) -> RoutePlanner:
        """The route planner on the base map with ``solid`` added, or on ``solid`` alone in a
        frame round it and the two ends, keeping ``margin_mm`` beyond the body."""
        if self.base is not None:
            base = self.base
            extra = np.concatenate((base.forbidden.reshape(-1, 4), solid.walls))
            return RoutePlanner(base, self.robot_radius_mm, margin_mm, comfort_mm=self.comfort_mm,
                                resolution_mm=self.plan_resolution_mm, extra_solids=extra)
        # the planner's grid covers the solids; the start and the goal must lie on it
        x0, y0, x1, y1 = solid.bounds
        xs = (x0, x1, start_xy[0], goal_xy[0])
        ys = (y0, y1, start_xy[1], goal_xy[1])
        frame = box_segments((min(xs) + max(xs)) / 2.0, (min(ys) + max(ys)) / 2.0,
                             max(xs) - min(xs) + 4000.0, max(ys) - min(ys) + 4000.0)
        world = World("sonar grid", np.concatenate((solid.walls, frame)), np.zeros((0, 4)))
        return RoutePlanner(world, self.robot_radius_mm, margin_mm, comfort_mm=self.comfort_mm,
                            resolution_mm=self.plan_resolution_mm, include_obstacles=False)

    def blocking(self, points: Sequence[tuple[float, float]], beyond_mm: float = 0.0,
                 occupied_log_odds: float | None = None) -> tuple[float, float] | None:
        """The first place (mm) along the polyline ``points``, ``beyond_mm`` or more from its
        first point, where a found cell (see :meth:`found`, above ``occupied_log_odds``)
        lies within the body's radius of it, or None: where the route planned earlier runs
        into something seen since.
        (What lies nearer the robot than ``beyond_mm`` is for the reactive layer: the route
        from the robot is planned from the nearest free cell all the same.)"""
        if len(points) < 2:
            return None
        g = self.grid
        occ = self.found(occupied_log_odds)
        pts = np.asarray(points, dtype=np.float64)
        # the route's cells in order along it, each with the disc of cells round it
        rows, cols = g.segment_cells(np.hstack((pts[:-1], pts[1:])))
        reach = self.robot_radius_mm / g.resolution_mm
        k = int(math.ceil(reach))
        dr, dc = np.mgrid[-k:k + 1, -k:k + 1]
        disc = dr * dr + dc * dc <= reach * reach
        r = rows[:, None] + dr[disc][None, :]
        c = cols[:, None] + dc[disc][None, :]
        inside = (r >= 0) & (r < g.nrows) & (c >= 0) & (c < g.ncols)
        hit = np.zeros(r.shape, dtype=bool)
        hit[inside] = occ[r[inside], c[inside]]
        if beyond_mm > 0.0:
            res = g.resolution_mm
            near = np.hypot(g.x0 + (cols + 0.5) * res - pts[0, 0],
                            g.y0 + (rows + 0.5) * res - pts[0, 1]) < beyond_mm
            hit[near] = False
        along = np.flatnonzero(hit.any(axis=1))
        if len(along) == 0:
            return None
        i = int(along[0])
        return (g.x0 + (cols[i] + 0.5) * g.resolution_mm, g.y0 + (rows[i] + 0.5) * g.resolution_mm)


def replanner_for(sonar_poses: Sequence[tuple[float, float, float]],
                  start_xy: tuple[float, float], cfg: Config,
                  base: World | None = None) -> GridReplanner | None:
    """A mission's replanner: the ``route`` section's body and clearance, started from the
    map ``base`` when the mission has one (planned as the map's own routes are); None when
    ``loop.replans`` is 0."""
    if not cfg.loop.replans:
        return None
    rc = cfg.route
    if base is None:
        return GridReplanner(sonar_poses, start_xy, rc.robot_radius_mm, rc.margin_mm)
    return GridReplanner(sonar_poses, start_xy, rc.robot_radius_mm, rc.margin_mm, base=base,
                         plan_resolution_mm=rc.resolution_mm, comfort_mm=rc.comfort_mm,
                         occupied_log_odds=_MAP_OCCUPIED)
