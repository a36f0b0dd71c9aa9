"""Membership functions and every cell of the paper's Tables 1 and 2."""

from __future__ import annotations

import math

import pytest

from fusion_runtime.config import FuzzyConfig
from fusion_runtime.fusion.fuzzy import SETS, TABLE_1, TABLE_2, FuzzyCovariances, memberships

BP = (250.0, 500.0, 900.0, 1500.0, 2500.0)  # ARCHITECTURE.md's example partition
_DEF = FuzzyConfig().breakpoints_mm  # the shipped partition: cores derived from it
CORE = {"TS": _DEF[0] / 2, "S": _DEF[1], "M": _DEF[2], "B": _DEF[3], "TB": _DEF[4] * 1.2}
C = {"TS": 0.01, "S": 0.1, "M": 1.0, "B": 10.0, "TB": 100.0}

# The paper's tables typed again here, independently of the module, as printed.
PAPER_T1 = [
    "TB TB TB TB TB",
    "S M B TB TB",
    "TS TS TS TB TB",
    "TS TS TS TB TB",
    "TS TS TS TB TB",
]
PAPER_T2 = [  # cell = R2/R3/R4
    "TB/TS/TB TB/TS/TB TB/TS/TB TB/TS/TB TB/TS/TB",
    "TB/TS/S TB/TS/M TB/TS/B TB/TS/TB TB/TS/TB",
    "TB/TB/TS TB/TB/TS TB/TB/TS TB/TB/TB TB/TB/TB",
    "TB/TB/TS TB/TB/TS B/TB/TS S/TB/TB TS/TB/TB",
    "TB/TB/TS TB/TB/TS B/TB/TS S/TB/TB TS/TB/TB",
]


def test_tables_are_data_as_printed() -> None:
    assert [" ".join(r) for r in TABLE_1] == PAPER_T1
    assert [" ".join("/".join(c) for c in r) for r in TABLE_2] == PAPER_T2


@pytest.mark.parametrize(
    ("x", "expected"),
    [
        (0.0, ((0, 1.0),)),
        (250.0, ((0, 1.0),)),
        (300.0, ((0, 0.8), (1, 0.2))),
        (500.0, ((1, 1.0),)),
        (800.0, ((1, 0.25), (2, 0.75))),
        (900.0, ((2, 1.0),)),
        (1200.0, ((2, 0.5), (3, 0.5))),
        (2000.0, ((3, 0.5), (4, 0.5))),
        (2500.0, ((4, 1.0),)),
        (math.inf, ((4, 1.0),)),
        (math.nan, ((4, 1.0),)),
    ],
)
def test_memberships(x: float, expected: tuple[tuple[int, float], ...]) -> None:
    got = memberships(x, BP)
    assert [k for k, _ in got] == [k for k, _ in expected]
    assert [m for _, m in got] == pytest.approx([m for _, m in expected], abs=1e-12)


def test_ruspini_sum_is_one() -> None:
    for x in range(0, 4000, 7):
        assert sum(m for _, m in memberships(float(x), BP)) == pytest.approx(1.0)


@pytest.mark.parametrize("row", range(5))
@pytest.mark.parametrize("col", range(5))
def test_every_cell_of_table_1(row: int, col: int) -> None:
    f = FuzzyCovariances(FuzzyConfig())
    d_min = CORE[SETS[row]]
    g = CORE[SETS[col]]  # d_l = d_r = g: geometric mean g and min g
    r1, *_ = f.evaluate(d_min, g, g)
    assert r1 == C[PAPER_T1[row].split()[col]]


@pytest.mark.parametrize("row", range(5))
@pytest.mark.parametrize("col", range(5))
def test_every_cell_of_table_2(row: int, col: int) -> None:
    f = FuzzyCovariances(FuzzyConfig())
    d_min = CORE[SETS[row]]
    m = CORE[SETS[col]]
    # min(d_l, d_r) = m while the product's geometric mean is TB (other side far)
    _, r2, r3, r4 = f.evaluate(d_min, m, 1e9)
    want = PAPER_T2[row].split()[col].split("/")
    assert (r2, r3, r4) == (C[want[0]], C[want[1]], C[want[2]])


def test_table_1_uses_geometric_mean_of_product() -> None:
    f = FuzzyCovariances(FuzzyConfig(breakpoints_mm=BP))
    # d_l = 250, d_r = 1000 -> sqrt = 500 (S column) at d_min S -> R1 = M; min = 250 is TS.
    r1, _, _, r4 = f.evaluate(500.0, 250.0, 1000.0)
    assert r1 == C["M"]
    assert r4 == C["S"]


def test_fuzzy_mean_between_cells() -> None:
    f = FuzzyCovariances(FuzzyConfig(breakpoints_mm=BP))
    # d_min = 1200 (M 0.5, B 0.5), min = 1200 (M 0.5, B 0.5), other side far.
    # R2 cells: (M,M)=TB (M,B)=TB (B,M)=B (B,B)=S, all weights 0.5 -> (100+100+10+0.1)/4
    _, r2, _, _ = f.evaluate(1200.0, 1200.0, 1e9)
    assert r2 == pytest.approx((100 + 100 + 10 + 0.1) / 4)
    # d_min = 300 (TS 0.8, S 0.2), min(d_l, d_r) = 500 (S): R4 = (0.8*TB + 0.2*M)/1.0
    _, _, r3, r4 = f.evaluate(300.0, 500.0, 1e9)
    assert r4 == pytest.approx((0.8 * 100 + 0.2 * 1.0) / 1.0)
    assert r3 == pytest.approx(0.01)


def test_custom_singletons_and_breakpoints() -> None:
    cfg = FuzzyConfig(breakpoints_mm=(100, 200, 300, 400, 500), singletons=(1, 2, 3, 4, 5))
    f = FuzzyCovariances(cfg)
    assert f.evaluate(1000.0, 1000.0, 1000.0) == (5.0, 1.0, 5.0, 5.0)
    assert f.evaluate(200.0, 50.0, 50.0) == (2.0, 5.0, 1.0, 2.0)
