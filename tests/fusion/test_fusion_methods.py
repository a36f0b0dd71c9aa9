"""All fusion methods behind make_fuser, with exact numbers."""

from __future__ import annotations

import math

import pytest

from fusion_runtime.config import Config, DifConfig, FusionConfig
from fusion_runtime.fusion.fusion_methods import make_fuser

INF = math.inf
# canonical order: corridor, goal, avoid, wall
OUTS = [
    (200.0, 10.0, 1.0, 1.0),  # corridor
    (300.0, 0.0, 0.1, 10.0),  # goal
    (100.0, -30.0, 10.0, 0.1),  # avoid
    (0.0, 0.0, INF, INF),  # wall: inactive
]


def fuser(method: str, **kw: object) -> object:
    return make_fuser(Config(fusion=FusionConfig(method=method, **kw),  # type: ignore[arg-type]
                             dif=DifConfig(memory=False)))


def test_weighted_and_dif_without_memory_agree() -> None:
    wv = (200 / 1 + 300 / 0.1 + 100 / 10) / (1 + 10 + 0.1)
    ww = (10 / 1 + 0 / 10 - 30 / 0.1) / (1 + 0.1 + 10)
    for m in ("weighted", "dif"):
        v, w = fuser(m).fuse(OUTS)  # type: ignore[attr-defined]
        assert v == pytest.approx(wv)
        assert w == pytest.approx(ww)


def test_winner_per_channel() -> None:
    assert fuser("winner").fuse(OUTS) == (300.0, -30.0)  # type: ignore[attr-defined]


def test_mean_over_active() -> None:
    assert fuser("mean").fuse(OUTS) == (200.0, pytest.approx(-20 / 3))  # type: ignore[attr-defined]


def test_priority_budget() -> None:
    f = fuser("priority")  # avoid > wall > corridor > goal, r_half = 1
    v, w = f.fuse(OUTS)  # type: ignore[attr-defined]
    # v: avoid s=1/11, corridor s=1/2, goal s=1/1.1 capped by the remaining budget
    a_av, a_co = 1 / 11, 1 / 2
    a_go = 1 - a_av - a_co
    assert v == pytest.approx((a_av * 100 + a_co * 200 + a_go * 300) / 1.0)
    # w: avoid s=1/1.1 (R=0.1), corridor takes the rest 1-1/1.1, goal nothing
    b_av = 1 / 1.1
    assert w == pytest.approx(b_av * -30 + (1 - b_av) * 10)


def test_priority_order_matters() -> None:
    f = fuser("priority", priority=("goal", "avoid", "wall", "corridor"))
    v, _ = f.fuse(OUTS)  # type: ignore[attr-defined]
    a_go = 1 / 1.1
    a_av = min(1 / 11, 1 - a_go)
    assert v == pytest.approx((a_go * 300 + a_av * 100) / (a_go + a_av))


@pytest.mark.parametrize("method", ["dif", "weighted", "winner", "mean", "priority"])
def test_nothing_active_holds_last_and_reset(method: str) -> None:
    f = fuser(method)
    off = (999.0, 99.0, INF, INF)
    v0, w0 = f.fuse([off, (120.0, 5.0, 1.0, 1.0), off, off])  # type: ignore[attr-defined]
    assert (v0, w0) == (pytest.approx(120.0), pytest.approx(5.0))
    assert f.fuse([off] * 4) == (v0, w0)  # type: ignore[attr-defined]
    f.reset()  # type: ignore[attr-defined]
    assert f.fuse([off] * 4) == (0.0, 0.0)  # type: ignore[attr-defined]
