"""Driving by hand: the latest ``cmd_vel`` under a deadman, and the sonar limiter that keeps
the robot able to stop before the nearest echo in its direction of travel (as ARIA's
ArActionLimiterForwards and ArActionLimiterBackwards do)."""

from __future__ import annotations

import math

import numpy as np

from fusion_runtime.config import TeleopConfig
from fusion_runtime.records import CmdVelRequest
from p2dx_bridge.robot_state import FloatArray

__all__ = ["Teleop", "stopping_speed", "lane_gap_mm"]


def lane_gap_mm(points: FloatArray, forward: bool, front_mm: float, rear_mm: float,
                half_lane_mm: float) -> float:
    """Free distance (mm) from the body's front (``forward``) or rear to the nearest echo in
    the lane ±``half_lane_mm`` about the robot's x axis; ``points`` are echoes in the robot
    frame (mm, x forward, y left); inf when the lane is clear."""
    if points.size == 0:
        return math.inf
    x = points[:, 0] if forward else -points[:, 0]
    reach = front_mm if forward else rear_mm
    ahead = x[(x > 0.0) & (np.abs(points[:, 1]) <= half_lane_mm)]
    if ahead.size == 0:
        return math.inf
    return float(ahead.min()) - reach


def stopping_speed(gap_mm: float, decel_mm_s2: float, margin_mm: float, lead_s: float) -> float:
    """The highest speed (mm/s) from which the robot, reacting after ``lead_s`` seconds and
    then braking at ``decel_mm_s2``, stops ``margin_mm`` short of an echo ``gap_mm`` away:
    v·lead + v²/(2a) = gap - margin."""
    room = gap_mm - margin_mm
    if room <= 0.0:
        return 0.0
    if math.isinf(room):
        return math.inf
    a = decel_mm_s2
    # the positive root of v^2/(2a) + lead v - room = 0
    return -a * lead_s + math.sqrt((a * lead_s) ** 2 + 2.0 * a * room)


class Teleop:
    """The streamed teleop command and its deadman (host monotonic seconds)."""

    def __init__(self, cfg: TeleopConfig) -> None:
        self.cfg = cfg
        self.v_mm_s = 0.0
        self.w_deg_s = 0.0
        self.received_s = -math.inf
        self.commands = 0
        self.limited = 0  # commands the sonar limiter slowed
        self.deadman_stops = 0

    def take(self, req: CmdVelRequest) -> None:
        """The latest command, clamped to the configured top speeds."""
        c = self.cfg
        self.v_mm_s = max(-c.v_max_mm_s, min(c.v_max_mm_s, req.v_mm_s))
        self.w_deg_s = max(-c.w_max_deg_s, min(c.w_max_deg_s, req.w_deg_s))
        self.received_s = req.received_s
        self.commands += 1

    def alive(self, now_s: float) -> bool:
        """Whether the last command is younger than the deadman's timeout."""
        return now_s - self.received_s <= self.cfg.timeout_s

    def expire(self) -> None:
        """The deadman fired: forget the command (zero speeds)."""
        self.v_mm_s = self.w_deg_s = 0.0
        self.received_s = -math.inf
        self.deadman_stops += 1

    def speeds(self, points: FloatArray, front_mm: float, rear_mm: float, half_width_mm: float,
               decel_mm_s2: float, cycle_s: float) -> tuple[float, float]:
        """The command to send (mm/s, deg/s): the forward or backward speed capped by the
        limiter (when on) from the echoes ``points`` (robot frame, mm)."""
        v, w = self.v_mm_s, self.w_deg_s
        c = self.cfg
        if not c.limiter or v == 0.0:
            return v, w
        forward = v > 0.0
        gap = lane_gap_mm(points, forward, front_mm, rear_mm, half_width_mm + c.side_margin_mm)
        cap = stopping_speed(gap, decel_mm_s2, c.stop_margin_mm, c.reading_age_s + cycle_s)
        if abs(v) > cap:
            self.limited += 1
            v = math.copysign(cap, v)
        return v, w
