"""The four controllers: exact outputs, context, and closed-loop unicycle checks on geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_runtime.config import ControllersConfig, PerceptionConfig
from fusion_runtime.controllers import (
    AvoidController,
    CorridorController,
    GoalController,
    Pose,
    WallController,
)
from fusion_runtime.controllers.base import wrap_angle
from fusion_runtime.perception import (
    CorridorEstimate,
    Percept,
    SonarGeometry,
    WallEstimate,
    perceive,
)

CC = ControllersConfig()
P2DX = (
    (69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10),
    (166, -27, -10), (148, -78, -30), (114, -119, -50), (69, -136, -90),
    (-157, -136, -90), (-203, -119, -130), (-237, -78, -150), (-255, -27, -170),
    (-255, 27, 170), (-237, 78, 150), (-203, 119, 130), (-157, 136, 90),
)
GEO = SonarGeometry(P2DX)
PCFG = PerceptionConfig()
INF = math.inf


def percept(**kw: object) -> Percept:
    base: dict[str, object] = dict(
        d_min_mm=INF, d_left_mm=INF, d_right_mm=INF, front_left_mm=INF, front_right_mm=INF,
        obstacle_mm=INF, obstacle_bearing_rad=0.0, wall_left=None, wall_right=None, corridor=None,
    )
    base.update(kw)
    return Percept(**base)  # type: ignore[arg-type]


def ray_ranges(x: float, y: float, th: float,
               segs: list[tuple[float, float, float, float]]) -> np.ndarray:
    """Exact ray distances from each transducer along its axis to segments (mm; inf beyond 5 m)."""
    out = np.full(16, INF)
    c, s = math.cos(th), math.sin(th)
    for k, (sx, sy, sth) in enumerate(P2DX):
        ox, oy = x + c * sx - s * sy, y + s * sx + c * sy
        a = th + math.radians(sth)
        dx, dy = math.cos(a), math.sin(a)
        best = INF
        for x1, y1, x2, y2 in segs:
            ex, ey = x2 - x1, y2 - y1
            den = dx * ey - dy * ex
            if abs(den) < 1e-12:
                continue
            t = ((x1 - ox) * ey - (y1 - oy) * ex) / den
            u = ((x1 - ox) * dy - (y1 - oy) * dx) / den
            if t > 0 and 0 <= u <= 1:
                best = min(best, t)
        out[k] = best if best < 5000 else INF
    return out


def integrate(pose: Pose, v: float, w_deg: float, dt: float = 0.1) -> Pose:
    """Unicycle, exact for constant (v, w) over dt."""
    w = math.radians(w_deg)
    th2 = pose.th_rad + w * dt
    if abs(w) < 1e-9:
        return Pose(pose.x_mm + v * dt * math.cos(pose.th_rad),
                    pose.y_mm + v * dt * math.sin(pose.th_rad), th2)
    r = v / w
    return Pose(pose.x_mm + r * (math.sin(th2) - math.sin(pose.th_rad)),
                pose.y_mm - r * (math.cos(th2) - math.cos(pose.th_rad)), wrap_angle(th2))


# --------------------------------------------------------------------------- exact outputs


def test_goal_exact() -> None:
    g = GoalController(CC)
    c = g.command(percept(), Pose(0, 0, 0), (1000.0, 0.0))
    assert c.v_mm_s == pytest.approx(300 * math.tanh(2.0))
    assert c.w_deg_s == 0.0
    assert c.energy == pytest.approx(0.5)
    assert c.in_context
    c = g.command(percept(), Pose(0, 0, 0), (0.0, 1000.0))  # goal abeam left
    assert c.v_mm_s == pytest.approx(0.0, abs=1e-9)
    assert c.w_deg_s == 90.0  # 1.5*pi/2 rad/s = 135 deg/s clipped to w_max
    assert c.energy == pytest.approx(0.5 + 0.5 * (math.pi / 2) ** 2)
    c = g.command(percept(), Pose(995, 0, 0), (1000.0, 0.0))
    assert (c.v_mm_s, c.w_deg_s, c.in_context) == (0.0, 0.0, True)


def test_goal_behind_does_not_reverse() -> None:
    c = GoalController(CC).command(percept(), Pose(0, 0, 0), (-1000.0, 1.0))
    assert c.v_mm_s == 0.0
    assert c.w_deg_s == 90.0


def test_wall_exact() -> None:
    w = WallController(CC)
    c = w.command(percept(wall_left=WallEstimate(1, 600.0, 0.0)), Pose(0, 0, 0), (0, 0))
    assert (c.v_mm_s, c.w_deg_s, c.energy, c.in_context) == (300.0, 0.0, 0.0, True)
    c = w.command(percept(wall_left=WallEstimate(1, 1100.0, 0.0)), Pose(0, 0, 0), (0, 0))
    assert c.w_deg_s == pytest.approx(math.degrees(300 * math.tanh(1.0) / 500))
    assert c.energy == pytest.approx(math.log(math.cosh(1.0)))
    # right wall too far: turn right (negative w)
    c = w.command(percept(wall_right=WallEstimate(-1, 1100.0, 0.0)), Pose(0, 0, 0), (0, 0))
    assert c.w_deg_s == pytest.approx(-math.degrees(300 * math.tanh(1.0) / 500))
    # nearer wall chosen
    c = w.command(percept(wall_left=WallEstimate(1, 900.0, 0.0),
                          wall_right=WallEstimate(-1, 700.0, 0.2)), Pose(0, 0, 0), (0, 0))
    assert c.v_mm_s == pytest.approx(300 * math.cos(0.2))
    v = 300 * math.cos(0.2)
    assert c.w_deg_s == pytest.approx(math.degrees(math.sin(0.2) - v * math.tanh(0.2) / 500))


def test_wall_out_of_context() -> None:
    w = WallController(CC)
    assert not w.command(percept(), Pose(0, 0, 0), (0, 0)).in_context
    far = percept(wall_left=WallEstimate(1, 1600.0, 0.0))
    assert not w.command(far, Pose(0, 0, 0), (0, 0)).in_context


def test_corridor_exact() -> None:
    c1 = CorridorController(CC)
    assert not c1.command(percept(), Pose(0, 0, 0), (0, 0)).in_context
    c = c1.command(percept(corridor=CorridorEstimate(1600.0, 200.0, 0.0)), Pose(0, 0, 0), (0, 0))
    assert c.in_context and c.v_mm_s == 300.0
    assert c.w_deg_s == pytest.approx(math.degrees(300 * math.tanh(0.4) / 500))
    assert c.energy == pytest.approx(math.log(math.cosh(0.4)))


def test_avoid_exact() -> None:
    a = AvoidController(CC)
    assert not a.command(percept(), Pose(0, 0, 0), (0, 0)).in_context
    assert not a.command(percept(obstacle_mm=math.nan), Pose(0, 0, 0), (0, 0)).in_context
    assert not a.command(percept(obstacle_mm=1600.0), Pose(0, 0, 0), (0, 0)).in_context
    c = a.command(percept(obstacle_mm=600.0, obstacle_bearing_rad=0.8), Pose(0, 0, 0), (0, 0))
    v = 300 * 300 / 700
    psi = 0.8 - math.pi / 2
    assert c.v_mm_s == pytest.approx(v)
    assert c.w_deg_s == pytest.approx(math.degrees(1.5 * psi + v * math.sin(0.8) / 600))
    assert c.w_deg_s < 0  # obstacle on the left: turn right
    assert c.energy == pytest.approx(0.5 * psi * psi * (1000 / 600) ** 2)
    c = a.command(percept(obstacle_mm=250.0, obstacle_bearing_rad=-0.1), Pose(0, 0, 0), (0, 0))
    assert c.v_mm_s == 0.0 and c.w_deg_s > 0  # too close: rotate in place, away (left)


def test_avoid_dead_ahead_turns_to_open_side() -> None:
    a = AvoidController(CC)
    p = percept(obstacle_mm=500.0, obstacle_bearing_rad=0.0, front_left_mm=400.0,
                front_right_mm=900.0)
    assert a.command(p, Pose(0, 0, 0), (0, 0)).w_deg_s < 0
    p = percept(obstacle_mm=500.0, obstacle_bearing_rad=0.0, front_left_mm=900.0,
                front_right_mm=400.0)
    assert a.command(p, Pose(0, 0, 0), (0, 0)).w_deg_s > 0


def test_avoid_energy_grows_as_obstacle_nears() -> None:
    a = AvoidController(CC)
    e = [a.command(percept(obstacle_mm=d, obstacle_bearing_rad=0.1), Pose(0, 0, 0), (0, 0)).energy
         for d in (1400.0, 1000.0, 700.0, 400.0)]
    assert e == sorted(e) and e[0] < e[-1]


# --------------------------------------------------------------------------- closed loop


def test_goal_reaches_3m_with_decreasing_energy() -> None:
    g = GoalController(CC)
    pose = Pose(0.0, 0.0, 1.0)
    goal = (3000.0, 0.0)
    energies = []
    for _ in range(300):
        c = g.command(percept(), pose, goal)
        energies.append(c.energy)
        pose = integrate(pose, c.v_mm_s, c.w_deg_s)
    assert math.hypot(pose.x_mm - goal[0], pose.y_mm - goal[1]) < 50.0
    tail = energies[3:]
    assert all(b <= a + 1e-12 for a, b in zip(tail, tail[1:]))
    assert energies[-1] < 1e-3 * energies[0]


def test_wall_following_converges_to_d_ref() -> None:
    w = WallController(CC)
    wall = [(-1e5, 0.0, 1e6, 0.0)]  # wall y = 0 on the robot's right
    pose = Pose(0.0, 1200.0, 0.0)
    energies = []
    for _ in range(400):
        p = perceive(ray_ranges(pose.x_mm, pose.y_mm, pose.th_rad, wall), GEO, PCFG)
        c = w.command(p, pose, (0, 0))
        assert c.in_context
        energies.append(c.energy)
        pose = integrate(pose, c.v_mm_s, c.w_deg_s)
    assert pose.y_mm == pytest.approx(600.0, abs=15.0)
    assert abs(pose.th_rad) < 0.02
    assert energies[-1] < 0.01 * energies[0]


def test_corridor_centres_from_400mm_offset() -> None:
    cor = CorridorController(CC)
    walls = [(-1e5, 1000.0, 1e6, 1000.0), (-1e5, -1000.0, 1e6, -1000.0)]
    pose = Pose(0.0, 400.0, 0.0)
    for _ in range(300):
        p = perceive(ray_ranges(pose.x_mm, pose.y_mm, pose.th_rad, walls), GEO, PCFG)
        c = cor.command(p, pose, (0, 0))
        assert c.in_context
        pose = integrate(pose, c.v_mm_s, c.w_deg_s)
    assert abs(pose.y_mm) < 15.0
    assert abs(pose.th_rad) < 0.02


def _dist_point_segment(px: float, py: float, seg: tuple[float, float, float, float]) -> float:
    x1, y1, x2, y2 = seg
    ex, ey = x2 - x1, y2 - y1
    u = max(0.0, min(1.0, ((px - x1) * ex + (py - y1) * ey) / (ex * ex + ey * ey)))
    return math.hypot(px - x1 - u * ex, py - y1 - u * ey)


def test_avoid_turns_away_without_contact() -> None:
    a = AvoidController(CC)
    box = [(1500.0, -300.0, 1500.0, 300.0), (1500.0, 300.0, 1800.0, 300.0),
           (1800.0, 300.0, 1800.0, -300.0), (1800.0, -300.0, 1500.0, -300.0)]
    pose = Pose(0.0, 50.0, 0.0)
    closest = INF
    max_turn = 0.0
    in_ctx = 0
    for _ in range(150):
        p = perceive(ray_ranges(pose.x_mm, pose.y_mm, pose.th_rad, box), GEO, PCFG)
        c = a.command(p, pose, (0, 0))
        if c.in_context:
            in_ctx += 1
            v, w = c.v_mm_s, c.w_deg_s
        else:
            v, w = 300.0, 0.0  # nothing to avoid: drive straight on
        pose = integrate(pose, v, w)
        closest = min(closest, min(_dist_point_segment(pose.x_mm, pose.y_mm, s) for s in box))
        max_turn = max(max_turn, abs(pose.th_rad))
    assert in_ctx > 5
    assert closest > 400.0  # robot radius ~ 260 mm: no contact, with margin
    assert max_turn > math.radians(45)
