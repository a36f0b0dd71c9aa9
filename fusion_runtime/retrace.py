"""Backing out the way the robot came: the last metre of its own path, driven in reverse.

Where no turn on the spot is clear and the lane straight behind is not either, the one space
known to be free is the one the body has just driven through. :class:`Trail` keeps the axle's
path of the last forward driving (odometry frame, mm), and :class:`Retrace` follows it back
in reverse by pure pursuit: each cycle it steers for the trail point a lookahead behind, on
the arc through it that is tangent to the robot's heading. The body then sweeps nearly the
space it swept on the way in. A robot that has turned on the spot since it drove in first
turns back (:meth:`Retrace.align`), so that the trail lies behind it and the rear does not
swing round. It trusts the odometry for the metre it retraces, and the loop stops it as soon
as the echoes put something in the lane behind (a person who stepped in). :class:`StuckWatch`
tells the loop when a robot is held where it stands.

Lengths mm, angles rad, speeds mm/s and deg/s unless named otherwise.
"""

from __future__ import annotations

import math
from collections import deque

__all__ = ["Trail", "Retrace", "StuckWatch"]

#: mm: a new trail point once the axle has moved this far from the last one
_STEP_MM = 25.0
#: mm/s: slower than this backwards is not backing up (the noise of a turn on the spot)
_REVERSE_MM_S = 10.0
#: mm: backing up farther than this from every trail point leaves the trail
_OFF_TRAIL_MM = 150.0
#: mm: the point steered for lies this far back along the trail
_LOOKAHEAD_MM = 200.0
#: mm: the retrace is over within this distance of the trail's far end
_DONE_MM = 40.0
#: deg/s: the turn rate a retrace commands at most
_MAX_TURN_DEG_S = 25.0
#: mm: an axle this far from every trail point has left the way in: the retrace ends
_LOST_MM = 120.0
#: rad: the point steered for must lie within this of straight behind to start backing out,
#: and within the second to go on (a robot that has turned since it drove in would swing its
#: rear round to follow the trail); a robot turned farther turns back on the spot first, to
#: within the third
_START_OFF_RAD = math.radians(20.0)
_KEEP_OFF_RAD = math.radians(45.0)
_ALIGNED_RAD = math.radians(8.0)
#: deg/s: the turn back on the spot, at most and at least
_ALIGN_DEG_S = 20.0
_ALIGN_MIN_DEG_S = 6.0
#: mm/s, deg/s: the robot is brought to rest before it backs out
_REST_MM_S = 10.0
_REST_DEG_S = 5.0


class Trail:
    """The axle's path of the robot's last forward driving, up to ``keep_mm`` of it."""

    def __init__(self, keep_mm: float = 1500.0) -> None:
        self.keep_mm = keep_mm
        self._points: deque[tuple[float, float]] = deque()
        self._length = 0.0

    def add(self, x_mm: float, y_mm: float, v_mm_s: float) -> None:
        """One SIP's odometry position and speed. Driving forward extends the trail; backing
        up cuts it back to the trail point nearest the axle (the way back of what was driven
        backwards is not behind the robot), or drops it when the axle has left it."""
        pts = self._points
        if v_mm_s < -_REVERSE_MM_S:
            if not pts:
                return
            near = min(range(len(pts)),
                       key=lambda i: (pts[i][0] - x_mm) ** 2 + (pts[i][1] - y_mm) ** 2)
            if math.hypot(pts[near][0] - x_mm, pts[near][1] - y_mm) > _OFF_TRAIL_MM:
                self.clear()
                return
            while len(pts) > near + 1:
                ax, ay = pts.pop()
                self._length -= math.hypot(ax - pts[-1][0], ay - pts[-1][1])
            return
        if not pts:
            pts.append((x_mm, y_mm))
            return
        lx, ly = pts[-1]
        step = math.hypot(x_mm - lx, y_mm - ly)
        if step < _STEP_MM:
            return
        pts.append((x_mm, y_mm))
        self._length += step
        while len(pts) > 2:
            ax, ay = pts[0]
            bx, by = pts[1]
            first = math.hypot(bx - ax, by - ay)
            if self._length - first < self.keep_mm:
                break
            pts.popleft()
            self._length -= first

    @property
    def length_mm(self) -> float:
        """How much path the trail holds (mm)."""
        return self._length

    def back(self, length_mm: float) -> list[tuple[float, float]]:
        """The trail from its newest point back, up to ``length_mm`` of path (mm)."""
        pts = list(reversed(self._points))
        out = pts[:1]
        run = 0.0
        for a, b in zip(pts, pts[1:], strict=False):
            if run >= length_mm:
                break
            run += math.hypot(b[0] - a[0], b[1] - a[1])
            out.append(b)
        return out

    def clear(self) -> None:
        """Forget the trail (after a manoeuvre that left it)."""
        self._points.clear()
        self._length = 0.0


class Retrace:
    """Reversing along ``path`` (odometry frame, newest point first) at ``speed_mm_s``,
    started at ``started_s`` (robot s)."""

    def __init__(self, path: list[tuple[float, float]], speed_mm_s: float,
                 started_s: float) -> None:
        self.path = path
        self.speed_mm_s = speed_mm_s
        self.started_s = started_s
        length = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(path, path[1:],
                                                                          strict=False))
        self.length_mm = length
        # a bound on its time (s): twice the path at the speed, and slack for lost SIPs
        self.limit_s = 2.0 * length / speed_mm_s + 3.0
        self._next = 1  # the first path point not yet passed
        self._backing = False  # the robot was at rest and backing out has begun
        self._aligning = False  # turning back on the spot until the trail lies behind

    def starts(self, x_mm: float, y_mm: float, th_rad: float) -> bool:
        """Whether the trail lies behind the robot at odometry pose (x, y, th): within
        ``_START_OFF_RAD`` of straight behind, so that backing out does not swing the rear."""
        return abs(self.align_rad(x_mm, y_mm, th_rad)) <= _START_OFF_RAD

    def align_rad(self, x_mm: float, y_mm: float, th_rad: float) -> float:
        """The turn on the spot (rad, CCW positive) that puts the trail straight behind the
        robot at odometry pose (x, y, th): the turn back of one made since it drove in."""
        dx, dy = self._target(x_mm, y_mm, th_rad)
        return math.remainder(math.atan2(dy, dx) - math.pi, math.tau)

    def align(self) -> None:
        """Turn back on the spot first, until the trail lies behind (see :meth:`command`)."""
        self._aligning = True
        self.limit_s += 180.0 / _ALIGN_DEG_S  # the time of a half turn more

    def command(self, x_mm: float, y_mm: float, th_rad: float, t_s: float,
                now: tuple[float, float] = (0.0, 0.0)) -> tuple[float, float] | None:
        """(vel mm/s, rvel deg/s) for the odometry pose (x, y, th) at robot time ``t_s``
        while the robot moves at ``now`` (mm/s, deg/s), or None when the far end is reached,
        the time is up, the axle has left the trail or the trail no longer lies behind it.
        A robot still moving forward or turning is first brought to rest (0, 0)."""
        path = self.path
        end = path[-1]
        if (math.hypot(end[0] - x_mm, end[1] - y_mm) <= _DONE_MM
                or t_s - self.started_s > self.limit_s
                or min(math.hypot(px - x_mm, py - y_mm) for px, py in path) > _LOST_MM):
            return None
        if self._aligning:
            turn = self.align_rad(x_mm, y_mm, th_rad)
            if abs(turn) > _ALIGNED_RAD:
                rate = min(_ALIGN_DEG_S, max(_ALIGN_MIN_DEG_S, 2.0 * math.degrees(abs(turn))))
                return 0.0, math.copysign(rate, turn)
            self._aligning = False
        dx, dy = self._target(x_mm, y_mm, th_rad)
        d2 = dx * dx + dy * dy
        off = abs(math.atan2(dy, -dx))  # how far from straight behind
        if d2 <= 0.0 or off > (_KEEP_OFF_RAD if self._backing else _START_OFF_RAD):
            return None  # the trail does not lie behind the robot: not a way back
        if not self._backing:
            if now[0] > _REST_MM_S or abs(now[1]) > _REST_DEG_S:
                return 0.0, 0.0
            self._backing = True
        v = -self.speed_mm_s
        # the arc through the origin tangent to the heading and through the target
        w = math.degrees(v * 2.0 * dy / d2)
        if abs(w) > _MAX_TURN_DEG_S:
            v *= _MAX_TURN_DEG_S / abs(w)
            w = math.copysign(_MAX_TURN_DEG_S, w)
        return v, w

    def _target(self, x_mm: float, y_mm: float, th_rad: float) -> tuple[float, float]:
        """The point steered for in the robot frame (ahead mm, left mm): the first trail
        point beyond the lookahead (the nearer ones count as passed)."""
        path = self.path
        k = self._next
        while k < len(path) - 1 and math.hypot(path[k][0] - x_mm,
                                               path[k][1] - y_mm) < _LOOKAHEAD_MM:
            k += 1
        self._next = k
        tx, ty = path[k]
        c, s = math.cos(th_rad), math.sin(th_rad)
        return c * (tx - x_mm) + s * (ty - y_mm), -s * (tx - x_mm) + c * (ty - y_mm)


class StuckWatch:
    """Whether the robot has stayed within ``reach_mm`` of one spot for ``after_s`` (robot s)
    of cycles in which it was to move: held where it stands, by the guard, the envelope or
    controllers that ask for what neither lets through."""

    def __init__(self, after_s: float, reach_mm: float = 350.0) -> None:
        self.after_s = after_s
        self.reach_mm = reach_mm
        self._since: float | None = None
        self._at = (0.0, 0.0)

    def reset(self) -> None:
        """Start afresh at the next cycle (the robot was held on purpose, or is manoeuvring)."""
        self._since = None

    def stuck(self, t_s: float, x_mm: float, y_mm: float) -> bool:
        """One cycle at robot time ``t_s`` with the axle at (x, y) mm; True once the robot has
        been held that long (the watch then starts afresh)."""
        if self._since is None or math.hypot(x_mm - self._at[0],
                                             y_mm - self._at[1]) > self.reach_mm:
            self._since, self._at = t_s, (x_mm, y_mm)
            return False
        if t_s - self._since < self.after_s:
            return False
        self._since = None
        return True
