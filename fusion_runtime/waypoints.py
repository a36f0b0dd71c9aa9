"""The waypoint follower of a map mission: which point of the planned route R2 steers to now.

A route is a polyline from the start to the goal (mm, map frame); its vertices after the start
are the waypoints, the last one being the goal. The loop calls :meth:`WaypointFollower.update`
with the pose of every cycle; the follower moves on when the active waypoint is reached (within
``reach_mm``) or passed (beyond the line through it square to the leg that leads to it, within
``pass_mm`` of it). The goal is never passed: the loop's goal tolerance ends the mission.

When the active waypoint lies behind the robot (more than ``turn_start_deg`` off its heading,
e.g. leaving a dock that faces the wall) :meth:`WaypointFollower.turn_rate` asks for a turn on
the spot until it is within ``turn_stop_deg``: the fused controllers would otherwise drive on
forward (R3 and R4 command forward speed) while R2 slowly brings the heading round.
Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

__all__ = ["RouteSettings", "WaypointFollower"]


class RouteSettings(Protocol):
    """The waypoint settings of a configuration's [route] section (mm, deg, deg/s)."""

    @property
    def waypoint_reach_mm(self) -> float: ...

    @property
    def turn_in_place_deg(self) -> float: ...

    @property
    def turn_w_deg_s(self) -> float: ...


class WaypointFollower:
    """Walks the waypoints of ``points`` ((x, y) mm, start first, goal last, >= 2 points).

    ``names``: a label per waypoint (len(points) - 1), e.g. ``("wp1", "wp2", "room4")``;
    default ``wpK`` and ``goal``. ``reach_mm`` > 0; ``pass_mm`` >= reach_mm (default 3 x reach).
    Turning on the spot: starts beyond ``turn_start_deg``, stops within ``turn_stop_deg``
    (0 < stop <= start <= 180) at up to ``turn_w_deg_s``. Raises ValueError for fewer than two
    points or bad radii or angles.
    """

    __slots__ = ("points", "names", "reach_mm", "pass_mm", "index", "_tail_mm", "turn_start",
                 "turn_stop", "turn_w_deg_s", "turning")

    def __init__(self, points: Sequence[Sequence[float]], reach_mm: float,
                 names: Sequence[str] | None = None, pass_mm: float | None = None, *,
                 turn_start_deg: float = 100.0, turn_stop_deg: float = 20.0,
                 turn_w_deg_s: float = 45.0) -> None:
        pts = [(float(p[0]), float(p[1])) for p in points]
        if len(pts) < 2:
            raise ValueError(f"a route needs a start and a goal, got {len(pts)} point(s)")
        if reach_mm <= 0:
            raise ValueError(f"reach_mm must be > 0, got {reach_mm}")
        pass_mm = 3.0 * reach_mm if pass_mm is None else pass_mm
        if pass_mm < reach_mm:
            raise ValueError(f"pass_mm ({pass_mm}) must be >= reach_mm ({reach_mm})")
        if not 0.0 < turn_stop_deg <= turn_start_deg <= 180.0 or turn_w_deg_s <= 0:
            raise ValueError("need 0 < turn_stop_deg <= turn_start_deg <= 180, turn_w_deg_s > 0")
        self.turn_start = math.radians(turn_start_deg)
        self.turn_stop = math.radians(turn_stop_deg)
        self.turn_w_deg_s = float(turn_w_deg_s)
        self.turning = False
        n = len(pts) - 1
        labels = list(names) if names is not None else [f"wp{k}" for k in range(1, n)] + ["goal"]
        if len(labels) != n:
            raise ValueError(f"{n} waypoints but {len(labels)} names")
        self.points = tuple(pts)
        self.names = tuple(labels)
        self.reach_mm = float(reach_mm)
        self.pass_mm = float(pass_mm)
        self.index = 0  # active waypoint: points[index + 1]
        # route length from waypoint k to the goal, k = 0 .. n-1
        tail = [0.0] * n
        for k in range(n - 2, -1, -1):
            tail[k] = tail[k + 1] + math.dist(pts[k + 1], pts[k + 2])
        self._tail_mm = tuple(tail)

    @classmethod
    def configured(cls, points: Sequence[Sequence[float]], route: RouteSettings,
                   w_max_deg_s: float, names: Sequence[str] | None = None) -> WaypointFollower:
        """A follower of ``points`` with ``route``'s reach and turn on the spot, turning no
        faster than the controllers' ``w_max_deg_s`` (deg/s)."""
        return cls(points, route.waypoint_reach_mm, names, turn_start_deg=route.turn_in_place_deg,
                   turn_w_deg_s=min(route.turn_w_deg_s, w_max_deg_s))

    @property
    def target(self) -> tuple[float, float]:
        """The active waypoint (mm)."""
        return self.points[self.index + 1]

    @property
    def name(self) -> str:
        """The active waypoint's label."""
        return self.names[self.index]

    @property
    def count(self) -> int:
        """Number of waypoints, the goal included."""
        return len(self.names)

    @property
    def length_mm(self) -> float:
        """Length of the whole route (mm)."""
        return math.dist(self.points[0], self.points[1]) + self._tail_mm[0]

    @property
    def at_goal_leg(self) -> bool:
        """True once the active waypoint is the goal."""
        return self.index == self.count - 1

    def remaining_mm(self, x_mm: float, y_mm: float) -> float:
        """Distance left along the route (mm): to the active waypoint, then along the rest."""
        return math.dist((x_mm, y_mm), self.target) + self._tail_mm[self.index]

    def _done_with_active(self, x_mm: float, y_mm: float) -> bool:
        tx, ty = self.target
        d = math.hypot(x_mm - tx, y_mm - ty)
        if d <= self.reach_mm:
            return True
        fx, fy = self.points[self.index]
        beyond = (x_mm - tx) * (tx - fx) + (y_mm - ty) * (ty - fy) > 0.0
        return beyond and d <= self.pass_mm

    def turn_rate(self, x_mm: float, y_mm: float, th_rad: float) -> float | None:
        """Rotation (deg/s, CCW positive) for a turn on the spot toward the active waypoint
        from pose (x, y mm, th rad), or None when the fused controllers drive."""
        tx, ty = self.target
        bearing = math.atan2(ty - y_mm, tx - x_mm) - th_rad
        alpha = math.atan2(math.sin(bearing), math.cos(bearing))
        limit = self.turn_stop if self.turning else self.turn_start
        self.turning = abs(alpha) > limit
        if not self.turning:
            return None
        # proportional, saturated; at least 10 deg/s so the last degrees do not take forever
        w = max(10.0, min(self.turn_w_deg_s, 2.0 * math.degrees(abs(alpha))))
        return math.copysign(w, alpha)

    def skip_near(self, x_mm: float, y_mm: float, th_rad: float) -> bool:
        """Move on from the active waypoint when it is within ``pass_mm`` of (x, y) mm, not
        the goal, and the next waypoint needs no turn on the spot from heading ``th_rad``
        (rad): the loop's answer to a waypoint the body cannot turn to face. True if it
        moved on."""
        if self.at_goal_leg or math.dist((x_mm, y_mm), self.target) > self.pass_mm:
            return False
        nx, ny = self.points[self.index + 2]
        bearing = math.atan2(ny - y_mm, nx - x_mm) - th_rad
        if abs(math.atan2(math.sin(bearing), math.cos(bearing))) > self.turn_start:
            return False
        self.index += 1
        self.turning = False
        return True

    def update(self, x_mm: float, y_mm: float) -> bool:
        """Advance past every waypoint reached or passed from pose (x, y) mm; True if the
        active waypoint changed."""
        start = self.index
        while not self.at_goal_leg and self._done_with_active(x_mm, y_mm):
            self.index += 1
        return self.index != start
