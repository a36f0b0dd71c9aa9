"""One frame for the whole service session, across reconnects.

ARCOS resets its odometry at every OPEN. The service keeps the world pose of the current
odometry origin (``origin``), so the pose it publishes continues across links: at the first
connect the origin is the start pose (the map's, or (0, 0, 0): the odometry at that connect);
at a reconnect it is the last pose seen plus what the robot is estimated to have driven while
nobody watched it. That estimate and its bound are what the service can say of the gap; the
bound is published (health ``unobserved_mm``) until something re-anchors the frame.
"""

from __future__ import annotations

import math

from fusion_runtime.localization import compose
from fusion_runtime.loop import to_world
from p2dx_bridge.robot_state import RobotState

__all__ = ["SessionFrame", "coast"]

Pose = tuple[float, float, float]


def coast(v_mm_s: float, w_deg_s: float, run_s: float, decel_mm_s2: float,
          rot_decel_deg_s2: float) -> tuple[Pose, float]:
    """Where a robot driving at (``v_mm_s``, ``w_deg_s``) ends, in its own frame (mm, mm, rad),
    when it keeps the command for ``run_s`` seconds and then brakes at the given decelerations
    (mm/s², deg/s²), as the ARCOS watchdog makes it; and the path length driven (mm), the bound
    on how far it can be from where it was."""
    brake_s = abs(v_mm_s) / decel_mm_s2 if decel_mm_s2 > 0 else 0.0
    rot_brake_s = abs(w_deg_s) / rot_decel_deg_s2 if rot_decel_deg_s2 > 0 else 0.0
    dist = abs(v_mm_s) * run_s + abs(v_mm_s) * brake_s / 2.0
    # integrate in small steps: the speeds fall linearly while braking
    steps = 50
    total_s = run_s + max(brake_s, rot_brake_s)
    if total_s <= 0.0 or (v_mm_s == 0.0 and w_deg_s == 0.0):
        return (0.0, 0.0, 0.0), 0.0
    dt = total_s / steps
    x = y = th = 0.0
    for k in range(steps):
        tm = (k + 0.5) * dt
        v = v_mm_s if tm <= run_s else math.copysign(
            max(0.0, abs(v_mm_s) - decel_mm_s2 * (tm - run_s)), v_mm_s)
        w = w_deg_s if tm <= run_s else math.copysign(
            max(0.0, abs(w_deg_s) - rot_decel_deg_s2 * (tm - run_s)), w_deg_s)
        x += v * math.cos(th + math.radians(w) * dt / 2.0) * dt
        y += v * math.sin(th + math.radians(w) * dt / 2.0) * dt
        th += math.radians(w) * dt
    return (x, y, th), dist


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
