"""How far the robot drove while the link was down: the one motion model of a gap, used by
the loop's reconnect (``p2dx run``, the fault suite) and by the service's session frame.

What a Pioneer does when its host goes silent depends on why. A controller that closed the
session itself (a CLOSE, a reset, a port shut on its side) brings the wheels down at its
decelerations (``TransDecel`` mm/s², ``RotDecel`` °/s² in CONFIG). One that only lost the
line (a cable pulled, a radio out of range) keeps its session and drives on at the last
commanded speeds until its watchdog has heard nothing for ``Watchdog`` ms (2000 by default),
then slows down the same way (ARCOS.md §2.5). The host tells the two apart when it connects
again: a controller still open answers SYNC with SIPs
(``p2dx_bridge.driver.ConnectInfo.found_open``).

A host that reconnects gets fresh odometry from (0, 0, 0). Without this it would go on from
the last pose it knew, short by the stopping distance (150 mm from 300 mm/s) or by up to two
seconds of driving. Lengths mm, angles rad unless named otherwise.
"""

from __future__ import annotations

import math

from fusion_runtime.poses import Pose

__all__ = ["coast", "unseen_motion", "Pose"]

_STEPS = 50  # the motion is integrated in this many steps: the speeds fall linearly


def coast(v_mm_s: float, w_deg_s: float, run_s: float, decel_mm_s2: float,
          rot_decel_deg_s2: float, gap_s: float = math.inf) -> tuple[Pose, float]:
    """Where a robot driving at (``v_mm_s``, ``w_deg_s``) ends, in its own frame (forward mm,
    left mm, turn rad), when it keeps those speeds for ``run_s`` seconds and then brakes at
    the decelerations (mm/s², deg/s²), translation and rotation each on its own; only the
    first ``gap_s`` seconds count (the link came back then, and new odometry saw the rest).
    Also the path length (mm) the whole stop could take, the bound on how far it can be from
    where it was."""
    brake_s = abs(v_mm_s) / decel_mm_s2 if decel_mm_s2 > 0 else 0.0
    rot_brake_s = abs(w_deg_s) / rot_decel_deg_s2 if rot_decel_deg_s2 > 0 else 0.0
    dist = abs(v_mm_s) * run_s + abs(v_mm_s) * brake_s / 2.0
    total_s = min(run_s + max(brake_s, rot_brake_s), max(gap_s, 0.0))
    if total_s <= 0.0 or (v_mm_s == 0.0 and w_deg_s == 0.0):
        return (0.0, 0.0, 0.0), 0.0
    dt = total_s / _STEPS
    x = y = th = 0.0
    for k in range(_STEPS):
        tm = (k + 0.5) * dt
        v = v_mm_s if tm <= run_s else math.copysign(
            max(0.0, abs(v_mm_s) - decel_mm_s2 * (tm - run_s)), v_mm_s)
        w = w_deg_s if tm <= run_s else math.copysign(
            max(0.0, abs(w_deg_s) - rot_decel_deg_s2 * (tm - run_s)), w_deg_s)
        x += v * math.cos(th + math.radians(w) * dt / 2.0) * dt
        y += v * math.sin(th + math.radians(w) * dt / 2.0) * dt
        th += math.radians(w) * dt
    return (x, y, th), dist


def unseen_motion(v_mm_s: float, w_deg_s: float, found_open: bool, gap_s: float,
                  watchdog_s: float, stop_lag_s: float, open_decel: tuple[float, float],
                  closed_decel: tuple[float, float]) -> Pose:
    """What the robot is taken to have driven, in its own frame (forward mm, left mm, turn
    rad), between the last SIP a host got, at (``v_mm_s``, ``w_deg_s``), and the first SIP of
    a link opened ``gap_s`` seconds later.

    A controller found still open (``found_open``) drove on until its watchdog
    (``watchdog_s``; 0: no watchdog, the whole gap) and then slowed at ``open_decel``, the
    rates in force (mm/s², deg/s²). One that closed kept its speeds for ``stop_lag_s`` after
    that last SIP and slowed at ``closed_decel``, the rates it has after a close or reset."""
    if found_open:
        run_s, decel = (watchdog_s if watchdog_s > 0.0 else gap_s), open_decel
    else:
        run_s, decel = stop_lag_s, closed_decel
    moved, _ = coast(v_mm_s, w_deg_s, run_s, decel[0], decel[1], gap_s)
    return moved
