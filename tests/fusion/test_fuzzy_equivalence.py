"""Our FuzzyCovariances equals simpful (Sugeno, same Tables 1 and 2, same sets, AND = min)
within 1e-9 on random inputs, exact breakpoints and far readings."""

from __future__ import annotations

import itertools
import math
import random

import pytest

from fusion_runtime.config import FuzzyConfig
from fusion_runtime.fusion.fuzzy import FuzzyCovariances
from p2dx_benchmarks.fuzzy_bench import build_simpful, random_inputs, simpful_evaluate

TOL = 1e-9


def _check(cfg: FuzzyConfig, triples: list[tuple[float, float, float]]) -> int:
    ours = FuzzyCovariances(cfg)
    ref = build_simpful(cfg)
    for d_min, d_l, d_r in triples:
        got = ours.evaluate(d_min, d_l, d_r)
        want = simpful_evaluate(ref, d_min, d_l, d_r)
        for k, (g, w) in enumerate(zip(got, want, strict=False)):
            if abs(g - w) > TOL:
                raise AssertionError(f"R{k + 1} at {(d_min, d_l, d_r)}: ours {g!r}, simpful {w!r}")
    return len(triples)


def test_random_inputs_match_simpful() -> None:
    rng = random.Random(2024)
    xs = random_inputs(rng, 400, (0.0, 6000.0))
    assert _check(FuzzyConfig(), xs) == 400


def test_breakpoints_and_far_match_simpful() -> None:
    cfg = FuzzyConfig()
    pts = [0.0, *cfg.breakpoints_mm, 375.0, 700.0, 1200.0, 2000.0, 9000.0, math.inf]
    xs = [(a, b, c) for a, b, c in itertools.product(pts, pts[::2], pts[1::3])]
    assert _check(cfg, xs) == len(xs)


def test_other_config_matches_simpful() -> None:
    cfg = FuzzyConfig(breakpoints_mm=(100, 300, 600, 1000, 1800), singletons=(0.5, 1, 2, 4, 8))
    xs = random_inputs(random.Random(5), 150, (0.0, 3000.0))
    assert _check(cfg, xs) == 150


def test_known_value_both_sides() -> None:
    # With the example partition 250/500/900/1500/2500 of ARCHITECTURE.md:
    # d_min = 375 mm: TS 0.5 / S 0.5; d_l = d_r = 700 mm: S 0.5 / M 0.5 for both antecedents.
    # Table 1 cells (TS,S)=TB (TS,M)=TB (S,S)=M (S,M)=B, each weight min = 0.5:
    # R1 = (0.5*100 + 0.5*100 + 0.5*1 + 0.5*10) / 2.0 = 52.75
    cfg = FuzzyConfig(breakpoints_mm=(250.0, 500.0, 900.0, 1500.0, 2500.0))
    ours = FuzzyCovariances(cfg).evaluate(375.0, 700.0, 700.0)
    theirs = simpful_evaluate(build_simpful(cfg), 375.0, 700.0, 700.0)
    assert ours[0] == pytest.approx(52.75, abs=1e-12)
    assert theirs[0] == pytest.approx(52.75, abs=1e-12)
