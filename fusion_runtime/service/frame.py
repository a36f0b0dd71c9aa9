"""One frame for the whole service session, across reconnects.

ARCOS resets its odometry at every OPEN. The service keeps the world pose of the current
odometry origin (``origin``), so the pose it publishes continues across links: at the first
connect the origin is the start pose (the map's, or (0, 0, 0): the odometry at that connect);
at a reconnect it is the last pose seen plus what the robot is estimated to have driven while
nobody watched it. That estimate and its bound are what the service can say of the gap; the
bound is published (health ``unobserved_mm``) until something re-anchors the frame.
"""

from __future__ import annotations

from fusion_runtime.blackout import Pose, coast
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

    def pose(self, st: RobotState) -> Pose:
        """The robot's pose in the session's frame."""
        return to_world(st, self.origin)

    def lost(self, st: RobotState | None, watchdog_s: float, brake: tuple[float, float],
             weakest: tuple[float, float]) -> None:
        """The link went after the SIP ``st`` showed: remember where the robot was, assume it
        braked from its last speeds at once at ``brake`` (mm/s², deg/s²: what a CLOSE, a
        controller reset or the emulator's close fault do), and add to the bound what it could
        have driven at most: its last speeds until the ARCOS watchdog (``watchdog_s``) stopped
        it (a cut cable), braking at the ``weakest`` deceleration it may have had."""
        if st is None or st.sips == 0:
            return
        self.last_pose = self.pose(st)
        self.estimated_gap, _ = coast(st.v_mm_s, st.w_deg_s, 0.0, *brake)
        _, worst = coast(st.v_mm_s, st.w_deg_s, watchdog_s, *weakest)
        self.unobserved_mm += worst

    def connected(self) -> None:
        """A new OPEN: odometry restarts at (0, 0, 0) where the robot now is; the origin is
        the last pose seen moved by the estimated gap (the start pose at the first connect)."""
        self.connects += 1
        if self.last_pose is not None:
            self.origin = compose(self.last_pose, self.estimated_gap)
            self.last_pose = None
            self.estimated_gap = (0.0, 0.0, 0.0)
