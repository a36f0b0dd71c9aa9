"""How far the robot drove while the link was down.

What a Pioneer does when its host goes silent depends on why. A controller that closed the
session itself (a CLOSE, a reset, a server that shut the port) stops at once: it brings the
wheels down at its deceleration (``TransDecel`` mm/s², ``RotDecel`` °/s² in CONFIG). One that
only lost the line (a cable pulled, a radio out of range) keeps its session and drives on at
the last commanded speeds until its watchdog has heard nothing for ``Watchdog`` ms (2000 by
default), and then slows down the same way (ARCOS.md §2.5). The host tells the two apart when
it connects again: a controller still open answers SYNC with SIPs
(``p2dx_bridge.driver.ConnectInfo.found_open``).

A host that reconnects gets fresh odometry from (0, 0, 0). Without this it would go on from
the last pose it knew, short by the stopping distance (150 mm from 300 mm/s) or by up to
two seconds of driving. The speeds are the last SIP's, the length of the gap is the
controller's clock's (uC TIME counts on across it), and the motion is taken as an arc of
constant curvature; the sonar then refines the pose (fusion_runtime.mapping.anchor).
Lengths mm, angles rad unless named otherwise.
"""

from __future__ import annotations

import math

__all__ = ["coast"]


def coast(v_mm_s: float, w_deg_s: float, gap_s: float, drive_s: float,
          decel_mm_s2: float = 300.0, rot_decel_deg_s2: float = 100.0
          ) -> tuple[float, float, float]:
    """The robot's motion over ``gap_s`` without the host, starting at ``v_mm_s`` and
    ``w_deg_s``: at those speeds for ``drive_s`` (0 for a controller that stopped at once),
    then slowing down at the decelerations for the rest of the gap. Returns (forward mm,
    left mm, turn rad) in the frame it had when the gap began."""
    if gap_s <= 0.0:
        return 0.0, 0.0, 0.0
    drive_s = min(max(drive_s, 0.0), gap_s)
    left_s = gap_s - drive_s  # time to slow down in
    w = math.radians(w_deg_s)
    s = v_mm_s * drive_s + _stopping(v_mm_s, decel_mm_s2, left_s)
    th = w * drive_s + _stopping(w, math.radians(rot_decel_deg_s2), left_s)
    if abs(th) < 1e-9:
        return s, 0.0, 0.0
    return s * math.sin(th) / th, s * (1.0 - math.cos(th)) / th, th


def _stopping(speed: float, decel: float, within_s: float) -> float:
    """Distance (or angle) covered while slowing from ``speed`` at ``decel`` for at most
    ``within_s``."""
    if within_s <= 0.0 or speed == 0.0:
        return 0.0
    if decel <= 0.0:
        return speed * within_s
    t = min(within_s, abs(speed) / decel)
    return speed * t - math.copysign(0.5 * decel * t * t, speed)
