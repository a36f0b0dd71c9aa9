"""One frame for the whole service session, across reconnects.

ARCOS resets its odometry at every OPEN. The service keeps the world pose of the current
odometry origin (``origin``), so the pose it publishes continues across links: at the first
connect the origin is the start pose (the map's, or (0, 0, 0): the odometry at that connect);
at a reconnect it is the last pose seen plus what the robot is estimated to have driven while
nobody watched it (``fusion_runtime.blackout.unseen_motion``, the model ``p2dx run`` uses).
That estimate and its bound are what the service can say of the gap; the bound is published
(health ``unobserved_mm``) until something re-anchors the frame.
"""

from __future__ import annotations

from fusion_runtime.blackout import Pose, coast, unseen_motion
from fusion_runtime.localization import compose
from fusion_runtime.loop import to_world
from p2dx_bridge.robot_state import RobotState

__all__ = ["SessionFrame"]


class SessionFrame:
    """The world pose of the odometry origin, kept across reconnects (mm, mm, rad)."""

    def __init__(self, start: Pose, name: str) -> None:
        self.name = name  # "odometry" | "map"
        self.origin: Pose = start
        self.connects = 0
        self.unobserved_mm = 0.0  # bound on the motion nobody saw, since the last re-anchor
        self.last_pose: Pose | None = None  # world pose at the last SIP of the last link
        self.estimated_gap: Pose = (0.0, 0.0, 0.0)  # the motion assumed for the last gap
        # what the gap's model needs of the last link: the last SIP's speeds (mm/s, deg/s)
        # and robot time (s), its watchdog (s), the rates in force and those after a close
        self._gap: tuple[float, float, float, float, tuple[float, float],
                         tuple[float, float]] | None = None

    def pose(self, st: RobotState) -> Pose:
        """The robot's pose in the session's frame."""
        return to_world(st, self.origin)

    def lost(self, st: RobotState | None, t_s: float, watchdog_s: float,
             rates: tuple[float, float], closed: tuple[float, float],
             weakest: tuple[float, float]) -> None:
        """The link went after the SIP ``st`` showed, at robot time ``t_s`` (s): remember where
        the robot was and how it moved, for :meth:`connected`, and add to the bound what it
        could have driven at most: its last speeds until the ARCOS watchdog (``watchdog_s``)
        stopped it (a cut cable), braking at the ``weakest`` deceleration it may have had.
        ``rates``: the decelerations in force (mm/s², deg/s²); ``closed``: those of a
        controller that closed or reset (its defaults, not the ones the service set)."""
        if st is None or st.sips == 0:
            return
        self.last_pose = self.pose(st)
        self._gap = (st.v_mm_s, st.w_deg_s, t_s, watchdog_s, rates, closed)
        _, worst = coast(st.v_mm_s, st.w_deg_s, watchdog_s, *weakest)
        self.unobserved_mm += worst

    def connected(self, found_open: bool = False, t_s: float = 0.0,
                  stop_lag_s: float = 0.0) -> None:
        """A new OPEN, its first SIP at robot time ``t_s`` (s): odometry restarts at (0, 0, 0)
        where the robot now is; the origin is the last pose seen moved by what the robot
        drove in the gap (``unseen_motion``: on to its watchdog if the controller was
        ``found_open``, else ``stop_lag_s`` and a stop); the start pose at the first connect."""
        self.connects += 1
        if self.last_pose is not None and self._gap is not None:
            v, w, lost_s, watchdog_s, rates, closed = self._gap
            self.estimated_gap = unseen_motion(v, w, found_open, t_s - lost_s, watchdog_s,
                                               stop_lag_s, rates, closed)
            self.origin = compose(self.last_pose, self.estimated_gap)
        self.last_pose = None
        self._gap = None
