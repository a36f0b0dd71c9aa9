"""The four controllers: exact outputs, context, and closed-loop unicycle checks on geometry."""

from __future__ import annotations

import math

import pytest

from fusion_runtime.config import AvoidConfig, ControllersConfig, PerceptionConfig
from fusion_runtime.fusion.controllers import (
    AvoidController,
    CorridorController,
    GoalController,
    Pose,
    WallController,
)
from fusion_runtime.fusion.controllers.base import ControllerCommand, toward_goal, wrap_angle
from fusion_runtime.fusion.perception import (
    CorridorEstimate,
    Percept,
    SonarGeometry,
    WallEstimate,
    perceive,
)
from tests.support.sonar_geometry import P2DX, ray_ranges

CC = ControllersConfig()
# The R3 formulas below are worked out for a 450 mm path band and a 600 mm pass circle;
# pinned so that retuning the defaults does not change the arithmetic under test.
CC_R3 = ControllersConfig(avoid=AvoidConfig(path_half_width_mm=450.0,
                                           pass_clearance_mm=600.0))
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


FAR_AHEAD = (1.0e7, 0.0)  # a goal far along +x: structure controllers travel forward


def test_goal_full_speed_within_full_speed_deg() -> None:
    g = GoalController(CC)
    rho = 2000.0
    for bearing_deg, scale in ((50.0, 1.0), (60.0, 1.0),
                               (70.0, math.cos(math.radians(70)) / math.cos(math.radians(60)))):
        a = math.radians(bearing_deg)
        c = g.command(percept(), Pose(0, 0, 0), (rho * math.cos(a), rho * math.sin(a)))
        v = 300 * math.tanh(rho / 500) * scale
        assert c.v_mm_s == pytest.approx(v, rel=1e-12)
        w = math.degrees(1.5 * a + v * math.sin(a) / rho)
        assert c.w_deg_s == pytest.approx(min(w, 90.0), rel=1e-12)
        assert c.energy == pytest.approx(0.5 * 4.0 + 0.5 * a * a, rel=1e-12)


def test_toward_goal_picks_the_sense_with_hysteresis() -> None:
    o = Pose(0, 0, 0)
    h = toward_goal(0.3, o, (10000.0, 0.0))
    assert (h.psi_rad, h.goal_off_rad, h.rho_mm) == (pytest.approx(0.3), pytest.approx(0.3),
                                                     pytest.approx(10000.0))
    h = toward_goal(0.3, o, (-10000.0, 0.0))  # goal behind: the other sense
    assert h.psi_rad == pytest.approx(0.3 - math.pi)
    assert h.goal_off_rad == pytest.approx(0.3)
    # goal 95 deg off the line: the reverse sense is 85 deg off, not 20 deg better -> keep
    a = math.radians(95.0)
    h = toward_goal(0.0, o, (1000 * math.cos(a), 1000 * math.sin(a)))
    assert h.psi_rad == 0.0 and h.goal_off_rad == pytest.approx(a)
    a = math.radians(101.0)  # reverse 79 deg off: 22 deg better -> switch
    h = toward_goal(0.0, o, (1000 * math.cos(a), 1000 * math.sin(a)))
    assert h.psi_rad == pytest.approx(-math.pi) and h.goal_off_rad == pytest.approx(math.pi - a)


def test_wall_exact() -> None:
    w = WallController(CC)
    c = w.command(percept(wall_left=WallEstimate(1, 1000.0, 0.0)), Pose(0, 0, 0), FAR_AHEAD)
    assert (c.v_mm_s, c.w_deg_s, c.energy, c.in_context) == (300.0, 0.0, 0.0, True)
    c = w.command(percept(wall_left=WallEstimate(1, 1500.0, 0.0)), Pose(0, 0, 0), FAR_AHEAD)
    assert c.w_deg_s == pytest.approx(math.degrees(300 * math.tanh(1 / 3) / 1500))
    assert c.energy == pytest.approx(math.log(math.cosh(1 / 3)))
    # right wall too far: turn right (negative w)
    c = w.command(percept(wall_right=WallEstimate(-1, 1500.0, 0.0)), Pose(0, 0, 0), FAR_AHEAD)
    assert c.w_deg_s == pytest.approx(-math.degrees(300 * math.tanh(1 / 3) / 1500))
    # nearer wall chosen
    c = w.command(percept(wall_left=WallEstimate(1, 1400.0, 0.0),
                          wall_right=WallEstimate(-1, 1200.0, 0.2)), Pose(0, 0, 0), FAR_AHEAD)
    v = 300 * math.cos(0.2)
    assert c.v_mm_s == pytest.approx(v)
    assert c.w_deg_s == pytest.approx(
        math.degrees(0.4 * math.sin(0.2) - v * math.tanh(200 / 1500) / 1500))
    assert c.energy == pytest.approx(math.log(math.cosh(200 / 1500)) + 1 - math.cos(0.2))


def test_wall_followed_toward_the_goal() -> None:
    w = WallController(CC)
    # goal behind: follow the wall the other way; v = 0 while facing away, turn toward it
    c = w.command(percept(wall_left=WallEstimate(1, 1200.0, 0.3)), Pose(0, 0, 0),
                  (-1.0e7, 0.0))
    psi = 0.3 - math.pi
    assert c.in_context and c.v_mm_s == 0.0
    assert c.w_deg_s == pytest.approx(math.degrees(0.4 * math.sin(psi)))
    assert c.w_deg_s < 0  # the short way round to the sense at 0.3 - pi
    assert c.energy == pytest.approx(math.log(math.cosh(200 / 1500)) + 1 - math.cos(psi))


def test_wall_out_of_context() -> None:
    w = WallController(CC)
    near = percept(wall_left=WallEstimate(1, 1000.0, 0.0))
    assert not w.command(percept(), Pose(0, 0, 0), FAR_AHEAD).in_context
    far = percept(wall_left=WallEstimate(1, 1600.0, 0.0))
    assert not w.command(far, Pose(0, 0, 0), FAR_AHEAD).in_context
    # release: goal 71.6 deg off the wall -> in context, 76.0 deg -> out
    assert w.command(near, Pose(0, 0, 0), (1000.0, 3000.0)).in_context
    assert not w.command(near, Pose(0, 0, 0), (1000.0, 4000.0)).in_context
    # handover: goal nearer than 700 mm
    assert w.command(near, Pose(0, 0, 0), (750.0, 0.0)).in_context
    assert w.command(near, Pose(0, 0, 0), (650.0, 0.0)) == ControllerCommand(0.0, 0.0, 0.0, False)


def test_corridor_exact() -> None:
    c1 = CorridorController(CC)
    assert not c1.command(percept(), Pose(0, 0, 0), FAR_AHEAD).in_context
    c = c1.command(percept(corridor=CorridorEstimate(2000.0, 200.0, 0.0)), Pose(0, 0, 0),
                   FAR_AHEAD)
    assert c.in_context and c.v_mm_s == 300.0
    assert c.w_deg_s == pytest.approx(math.degrees(300 * math.tanh(200 / 1500) / 1500))
    assert c.energy == pytest.approx(math.log(math.cosh(200 / 1500)))
    c = c1.command(percept(corridor=CorridorEstimate(2000.0, -300.0, 0.1)), Pose(0, 0, 0),
                   FAR_AHEAD)
    v = 300 * math.cos(0.1)
    assert c.v_mm_s == pytest.approx(v)
    assert c.w_deg_s == pytest.approx(
        math.degrees(0.4 * math.sin(0.1) + v * math.tanh(-0.2) / 1500))
    # goal behind: travel the axis the other way; the offset keeps its side
    c = c1.command(percept(corridor=CorridorEstimate(2000.0, -300.0, 0.1)), Pose(0, 0, 0),
                   (-1.0e7, 0.0))
    assert c.v_mm_s == 0.0
    assert c.w_deg_s == pytest.approx(math.degrees(0.4 * math.sin(0.1 - math.pi)))
    assert c.energy == pytest.approx(math.log(math.cosh(0.2)) + 1 - math.cos(0.1 - math.pi))


def test_corridor_released_at_a_junction_and_near_the_goal() -> None:
    c1 = CorridorController(CC)
    p = percept(corridor=CorridorEstimate(2000.0, 0.0, 0.0))
    assert not c1.command(p, Pose(0, 0, 0), (0.0, 5000.0)).in_context  # goal 90 deg off
    assert not c1.command(p, Pose(0, 0, 0), (1000.0, 4000.0)).in_context  # 76.0 deg
    assert c1.command(p, Pose(0, 0, 0), (1000.0, 3000.0)).in_context  # 71.6 deg
    assert not c1.command(p, Pose(0, 0, 0), (0.0, 650.0)).in_context
    assert c1.command(p, Pose(0, 0, 0), (750.0, 0.0)).in_context
    assert not c1.command(p, Pose(0, 0, 0), (650.0, 0.0)).in_context


def _avoid_expect(px: float, py: float, side: float, k: float = 1.0, clear: float = 600.0,
                  ) -> tuple[float, float, float]:
    """(v, w_deg, V) from the R3 docstring formulas, default config."""
    d = math.hypot(px, py)
    phi = math.atan2(py, px)
    psi = phi - side * math.asin(min(clear / d, 1.0))
    if psi * side > 0:
        psi = 0.0
    v = 300 * min(max((d - 300) / 300, 0.0), 1.0)
    w = max(-90.0, min(90.0, math.degrees(k * psi)))
    return v, w, 0.5 * psi * psi * (1000 / d) ** 2


def test_avoid_exact() -> None:
    a = AvoidController(CC_R3)
    for pt in ((1000.0, 200.0), (400.0, -150.0), (250.0, 120.0), (1700.0, 440.0)):
        c = a.command(percept(echoes=(pt,)), Pose(0, 0, 0), FAR_AHEAD)
        v, w, e = _avoid_expect(*pt, side=1.0 if pt[1] > 0 else -1.0)
        assert c.in_context
        assert (c.v_mm_s, c.w_deg_s, c.energy) == (pytest.approx(v), pytest.approx(w),
                                                    pytest.approx(e))
    # left echo: pass it on the right at full speed, psi = phi - asin(600/d)
    c = a.command(percept(echoes=((1000.0, 200.0),)), Pose(0, 0, 0), FAR_AHEAD)
    assert c.v_mm_s == 300.0
    assert c.w_deg_s == pytest.approx(math.degrees(math.atan2(200, 1000)
                                                   - math.asin(600 / math.hypot(1000, 200))))
    assert c.w_deg_s == pytest.approx(-24.730, abs=1e-3)
    # too close: rotate in place, away from the echo (to the left)
    c = a.command(percept(echoes=((250.0, -120.0),)), Pose(0, 0, 0), FAR_AHEAD)
    assert c.v_mm_s == 0.0
    assert c.w_deg_s == pytest.approx(math.degrees(math.atan2(-120, 250) + math.pi / 2))
    # the nearest echo in the path wins
    c = a.command(percept(echoes=((1200.0, 100.0), (900.0, -300.0))), Pose(0, 0, 0), FAR_AHEAD)
    assert c.w_deg_s == pytest.approx(_avoid_expect(900.0, -300.0, -1.0)[1])
    assert c.w_deg_s > 0


def test_avoid_out_of_context() -> None:
    a = AvoidController(CC_R3)
    o = Pose(0, 0, 0)
    out = ControllerCommand(0.0, 0.0, 0.0, False)
    assert a.command(percept(), o, FAR_AHEAD) == out
    assert a.command(percept(echoes=((-500.0, 0.0),)), o, FAR_AHEAD) == out  # behind
    assert a.command(percept(echoes=((800.0, 450.0),)), o, FAR_AHEAD) == out  # off the path
    assert a.command(percept(echoes=((1800.0, 0.0),)), o, FAR_AHEAD) == out  # beyond influence
    assert a.command(percept(echoes=((1799.0, 0.0),)), o, FAR_AHEAD).in_context
    # the echo lies beyond the goal (by more than 300 mm): nothing to avoid
    assert a.command(percept(echoes=((1000.0, 0.0),)), o, (600.0, 0.0)) == out
    assert a.command(percept(echoes=((1000.0, 0.0),)), o, (800.0, 0.0)).in_context
    # "beyond the goal" is by distance: a goal abeam at 800 mm keeps an echo at 1000 mm
    assert a.command(percept(echoes=((1000.0, 0.0),)), o, (0.0, 800.0)).in_context
    assert a.command(percept(echoes=((1000.0, 0.0),)), o, (0.0, 600.0)) == out


def test_avoid_heading_that_clears_the_circle_goes_straight() -> None:
    cfg = ControllersConfig(avoid=AvoidConfig(path_half_width_mm=800.0, pass_clearance_mm=300.0))
    c = AvoidController(cfg).command(percept(echoes=((1000.0, 700.0),)), Pose(0, 0, 0),
                                     FAR_AHEAD)
    assert (c.v_mm_s, c.w_deg_s, c.energy, c.in_context) == (300.0, 0.0, 0.0, True)
    c = AvoidController(cfg).command(percept(echoes=((1000.0, 200.0),)), Pose(0, 0, 0),
                                     FAR_AHEAD)
    psi = math.atan2(200, 1000) - math.asin(300 / math.hypot(1000, 200))
    assert c.w_deg_s == pytest.approx(math.degrees(psi))


def test_avoid_dead_ahead_turns_to_open_side() -> None:
    a = AvoidController(CC_R3)
    pt = (800.0, 50.0)  # |lateral| < 100 mm: the side comes from the front sonars
    phi = math.atan2(50, 800)
    delta = math.asin(600 / math.hypot(800, 50))
    p = percept(echoes=(pt,), front_left_mm=400.0, front_right_mm=900.0)
    assert a.command(p, Pose(0, 0, 0), FAR_AHEAD).w_deg_s == pytest.approx(
        math.degrees(phi - delta))  # more room right: pass on the right
    p = percept(echoes=(pt,), front_left_mm=900.0, front_right_mm=400.0)
    assert a.command(p, Pose(0, 0, 0), FAR_AHEAD).w_deg_s == pytest.approx(
        math.degrees(phi + delta))
    # equal room: pass on the goal's side
    p = percept(echoes=(pt,), front_left_mm=900.0, front_right_mm=900.0)
    assert a.command(p, Pose(0, 0, 0), (5000.0, 1000.0)).w_deg_s == pytest.approx(
        math.degrees(phi + delta))
    assert a.command(p, Pose(0, 0, 0), (5000.0, -1000.0)).w_deg_s == pytest.approx(
        math.degrees(phi - delta))


def test_avoid_energy_grows_as_obstacle_nears() -> None:
    a = AvoidController(CC_R3)
    e = [a.command(percept(echoes=((d * math.cos(0.1), d * math.sin(0.1)),)), Pose(0, 0, 0),
                   FAR_AHEAD).energy for d in (1700.0, 1000.0, 700.0, 400.0)]
    assert e == sorted(e) and e[0] < e[-1]
    psi = 0.1 - math.asin(600 / 1000)
    assert e[1] == pytest.approx(0.5 * psi * psi)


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
    assert all(b <= a + 1e-12 for a, b in zip(tail, tail[1:], strict=False))
    assert energies[-1] < 1e-3 * energies[0]


def test_wall_following_converges_to_d_ref() -> None:
    w = WallController(CC)
    wall = [(-1e5, 0.0, 1e6, 0.0)]  # wall y = 0 on the robot's right
    pose = Pose(0.0, 1400.0, 0.0)
    goal = (1.0e7, 1000.0)  # far along the wall: R4 stays in context
    energies = []
    for _ in range(400):
        p = perceive(ray_ranges(pose.x_mm, pose.y_mm, pose.th_rad, wall), GEO, PCFG)
        c = w.command(p, pose, goal)
        assert c.in_context
        energies.append(c.energy)
        pose = integrate(pose, c.v_mm_s, c.w_deg_s)
    assert pose.y_mm == pytest.approx(1000.0, abs=15.0)  # d_ref
    assert abs(pose.th_rad) < 0.02
    assert energies[-1] < 0.01 * energies[0]


def test_wall_following_in_the_goal_sense() -> None:
    w = WallController(CC)
    wall = [(-1e5, 0.0, 1e6, 0.0)]  # facing -x the wall y = 0 is on the robot's left
    pose = Pose(5000.0, 1400.0, math.pi)
    goal = (-1.0e7, 1000.0)
    for _ in range(400):
        p = perceive(ray_ranges(pose.x_mm, pose.y_mm, pose.th_rad, wall), GEO, PCFG)
        assert p.wall_left is not None and p.wall_right is None
        c = w.command(p, pose, goal)
        assert c.in_context
        pose = integrate(pose, c.v_mm_s, c.w_deg_s)
    assert pose.y_mm == pytest.approx(1000.0, abs=15.0)
    assert abs(wrap_angle(pose.th_rad - math.pi)) < 0.02
    assert pose.x_mm < -5000.0


def test_corridor_centres_from_400mm_offset() -> None:
    cor = CorridorController(CC)
    walls = [(-1e5, 1000.0, 1e6, 1000.0), (-1e5, -1000.0, 1e6, -1000.0)]
    pose = Pose(0.0, 400.0, 0.0)
    energies = []
    for _ in range(400):
        p = perceive(ray_ranges(pose.x_mm, pose.y_mm, pose.th_rad, walls), GEO, PCFG)
        c = cor.command(p, pose, (1.0e7, 0.0))
        assert c.in_context
        energies.append(c.energy)
        pose = integrate(pose, c.v_mm_s, c.w_deg_s)
    assert abs(pose.y_mm) < 15.0
    assert abs(pose.th_rad) < 0.02
    assert energies[-1] < 0.01 * energies[0]


def _dist_point_segment(px: float, py: float, seg: tuple[float, float, float, float]) -> float:
    x1, y1, x2, y2 = seg
    ex, ey = x2 - x1, y2 - y1
    u = max(0.0, min(1.0, ((px - x1) * ex + (py - y1) * ey) / (ex * ex + ey * ey)))
    return math.hypot(px - x1 - u * ex, py - y1 - u * ey)


@pytest.mark.parametrize(("y0", "side"), [(50.0, 1.0), (-50.0, -1.0), (150.0, 1.0)])
def test_avoid_passes_an_obstacle_without_contact(y0: float, side: float) -> None:
    a = AvoidController(CC)
    g = GoalController(CC)
    box = [(1500.0, -300.0, 1500.0, 300.0), (1500.0, 300.0, 1800.0, 300.0),
           (1800.0, 300.0, 1800.0, -300.0), (1800.0, -300.0, 1500.0, -300.0)]
    goal = (4000.0, 0.0)  # behind the box
    pose = Pose(0.0, y0, 0.0)
    closest = INF
    widest = 0.0
    in_ctx = 0
    for _ in range(250):
        p = perceive(ray_ranges(pose.x_mm, pose.y_mm, pose.th_rad, box), GEO, PCFG)
        c = a.command(p, pose, goal)
        if c.in_context:
            in_ctx += 1
        else:  # nothing in the path: seek the goal
            c = g.command(p, pose, goal)
        pose = integrate(pose, c.v_mm_s, c.w_deg_s)
        closest = min(closest, min(_dist_point_segment(pose.x_mm, pose.y_mm, s) for s in box))
        widest = max(widest, side * pose.y_mm)
    assert in_ctx > 20
    assert closest > 270.0  # the emulator's body disc is 250 mm: no contact
    assert widest > 550.0  # passed on the side the box was offset from
    assert math.hypot(pose.x_mm - goal[0], pose.y_mm - goal[1]) < 50.0  # and got past it
