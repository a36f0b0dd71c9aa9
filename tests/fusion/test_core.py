"""FusionCore.step end to end on synthetic sonar geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_runtime.config import (
    Config,
    DifConfig,
    FusionConfig,
    InverseDynamicsConfig,
)
from fusion_runtime.fusion.core import FusionCore, InverseDynamics
from tests.support.sonar_geometry import P2DX, ray_ranges

INF = math.inf




def by_name(rec: object) -> dict[str, object]:
    return {c.name: c for c in rec.controllers}  # type: ignore[attr-defined]


def test_open_space_follows_goal_controller() -> None:
    core = FusionCore(Config(), P2DX)
    rec = core.step(0.0, 0.0, 0.0, 0.3, 0.0, 0.0, np.full(16, INF), (5000.0, 2000.0))
    goal = by_name(rec)["goal"]
    assert rec.fused_v_mm_s == pytest.approx(goal.v_mm_s)  # type: ignore[attr-defined]
    assert rec.fused_w_deg_s == pytest.approx(goal.w_deg_s)  # type: ignore[attr-defined]
    assert rec.eliminated == ("corridor", "avoid", "wall")
    assert rec.fuzzy_r == (100.0, 0.01, 100.0, 100.0)
    assert rec.total_energy == goal.energy  # type: ignore[attr-defined]
    assert (rec.cycle, rec.compute_s, rec.late, rec.phase) == (0, 0.0, False, 0)
    # with DIF memory the fused command stays within 1 % of the goal controller's
    for k in range(1, 20):
        rec = core.step(0.1 * k, 100.0 * k, 0.0, 0.3, 200.0, 0.0, np.full(16, INF), None)
        g = by_name(rec)["goal"]
        assert rec.fused_v_mm_s == pytest.approx(g.v_mm_s, rel=1e-2)  # type: ignore[attr-defined]
        assert rec.fused_w_deg_s == pytest.approx(g.w_deg_s, rel=2e-2, abs=0.2)  # type: ignore
    assert rec.cycle == 19 and rec.goal_x_mm == 5000.0


def test_obstacle_ahead_avoidance_dominates() -> None:
    core = FusionCore(Config(dif=DifConfig(memory=False)), P2DX)
    x_face = 166 + 400 * math.cos(math.radians(10))
    ranges = ray_ranges(0, 0, 0, [(x_face, -300, x_face, 300)])
    rec = core.step(0.0, 0.0, 0.0, 0.0, 300.0, 0.0, ranges, (5000.0, 0.0))
    assert rec.d_min_mm == pytest.approx(400.0)
    assert rec.fuzzy_r == pytest.approx((100.0, 100.0, 0.01, 100.0))
    avoid = by_name(rec)["avoid"]
    goal = by_name(rec)["goal"]
    assert avoid.active  # type: ignore[attr-defined]
    assert goal.v_mm_s == pytest.approx(300.0, abs=1e-5)  # type: ignore[attr-defined]
    # R3: discs 3/4 echo at lateral +-96 mm (< 100 mm, dead ahead) and the front sonars tie,
    # so the goal side decides; the goal is straight ahead (not left): pass on the right.
    # The echo is nearer than the clearance: psi = phi - pi/2; v = 300 (d - 300)/300.
    px, py = x_face, 27 + 400 * math.sin(math.radians(10))
    d = math.hypot(px, py)
    psi = math.atan2(py, px) - math.pi / 2
    assert avoid.v_mm_s == pytest.approx(d - 300.0)  # type: ignore[attr-defined]
    assert avoid.w_deg_s == pytest.approx(math.degrees(psi))  # type: ignore[attr-defined]
    assert avoid.energy == pytest.approx(0.5 * psi * psi * (1000 / d) ** 2)  # type: ignore
    # R = 0.01 against 100: the fused command is the avoider's to 1e-4
    assert rec.fused_v_mm_s == pytest.approx(avoid.v_mm_s, rel=1e-3)  # type: ignore
    assert rec.fused_w_deg_s == pytest.approx(avoid.w_deg_s, rel=1e-3)  # type: ignore
    assert rec.fused_w_deg_s < -75.0


def test_corridor_gives_lowest_r1() -> None:
    core = FusionCore(Config(), P2DX)
    walls = [(-1e5, 800, 1e5, 800), (-1e5, -800, 1e5, -800)]
    rec = core.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, ray_ranges(0, 0, 0, walls), (20000.0, 0.0))
    r1, r2, r3, r4 = rec.fuzzy_r
    # d_min = 1444 mm: S 0.0933, M 0.9067; sqrt(d_l d_r) = 664 mm: TS 0.59, S 0.41
    # (partition 500/900/1500/2500/4000). Table 1: (S,TS)=S, (S,S)=M, (M,TS)=(M,S)=TS.
    s_, m_ = (1500 - 1444) / 600, (1444 - 900) / 600
    ts, sm = (900 - 664) / 400, (664 - 500) / 400
    w = (min(s_, ts), min(s_, sm), min(m_, ts), min(m_, sm))
    want = (w[0] * 0.1 + w[1] * 1.0 + (w[2] + w[3]) * 0.01) / sum(w)
    assert r1 == pytest.approx(want, rel=1e-12)
    assert r1 == pytest.approx(0.094944, abs=1e-6)
    assert r2 == pytest.approx(100.0) and r3 > 10.0
    assert r1 < r2 and r1 < r3
    # Tables 1 and 2 give R4 the same value as R1 whenever d_l = d_r (rows coincide).
    assert r4 == r1
    assert by_name(rec)["corridor"].active  # type: ignore[attr-defined]
    assert by_name(rec)["wall"].active  # type: ignore[attr-defined]
    assert not by_name(rec)["avoid"].active  # type: ignore[attr-defined]


def test_winner_method_and_reset() -> None:
    core = FusionCore(Config(fusion=FusionConfig(method="winner")), P2DX)
    x_face = 166 + 400 * math.cos(math.radians(10))
    ranges = ray_ranges(0, 0, 0, [(x_face, -300, x_face, 300)])
    rec = core.step(0.0, 0.0, 0.0, 0.0, 300.0, 0.0, ranges, (5000.0, 0.0))
    avoid = by_name(rec)["avoid"]
    assert (rec.fused_v_mm_s, rec.fused_w_deg_s) == (avoid.v_mm_s, avoid.w_deg_s)  # type: ignore
    core.step(0.1, 0.0, 0.0, 0.0, 300.0, 0.0, ranges, None)
    core.reset()
    assert core.step(0.2, 0.0, 0.0, 0.0, 0.0, 0.0, ranges, None).cycle == 0


def test_set_goal_used_when_step_has_none() -> None:
    core = FusionCore(Config(), P2DX)
    core.set_goal((1000.0, -2000.0))
    rec = core.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.full(16, INF))
    assert (rec.goal_x_mm, rec.goal_y_mm) == (1000.0, -2000.0)
    assert rec.fused_w_deg_s < 0


def test_inverse_dynamics_law() -> None:
    cfg = InverseDynamicsConfig(enabled=True, k=16, a=8, b=16, kp=16, kd=8)
    inv = InverseDynamics(cfg)
    assert inv.command(0.0, 20.0, 20.0) == pytest.approx(20.0)  # tracking, k = b: w_r = w
    # t=0.1: w_d 20 -> 30, w 20 -> 22: wd' = 100, wd'' = 1000, w' = 20
    eta = 1000 + 8 * (100 - 20) + 16 * (30 - 22)
    assert inv.command(0.1, 30.0, 22.0) == pytest.approx((eta + 8 * 20 + 16 * 22) / 16)


def test_inverse_dynamics_in_core_is_clipped() -> None:
    core = FusionCore(Config(inverse_dynamics=InverseDynamicsConfig(enabled=True)), P2DX)
    core.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.full(16, INF), (0.0, 3000.0))
    rec = core.step(0.1, 0.0, 0.0, 0.0, 0.0, 0.0, np.full(16, INF), None)
    assert rec.fused_w_deg_s == 90.0
