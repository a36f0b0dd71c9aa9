"""The DIF: textbook predict/update, inverse-variance mean without memory, R = inf, memory."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fusion_runtime.config import DifConfig
from fusion_runtime.fusion.information_filter import (
    DecentralizedInformationFilter,
    InformationFilter,
    local_information,
    predict,
    update,
)

INF = math.inf


def test_predict_update_textbook() -> None:
    assert predict(0.0, 0.0, 1.0) == (0.0, 0.0)
    Y, y = predict(4.0, 8.0, 0.25)  # P = 0.25 + 0.25 = 0.5, x = 2
    assert (Y, y) == (2.0, 4.0)
    assert local_information(3.0, 0.5) == (6.0, 2.0)
    assert local_information(3.0, INF) == (0.0, 0.0)
    assert update(2.0, 4.0, [(6.0, 2.0), (1.0, 1.0)]) == (5.0, 11.0)


def test_no_memory_is_inverse_variance_mean() -> None:
    f = InformationFilter(1.0, memory=False)
    x = f.step([100.0, 200.0, 400.0], [1.0, 0.5, 0.25])
    # (100/1 + 200/0.5 + 400/0.25) / (1 + 2 + 4) = 2100/7 = 300
    assert x == pytest.approx(300.0)
    x = f.step([10.0, -10.0], [0.1, 10.0])
    assert x == pytest.approx((100.0 - 1.0) / (10.0 + 0.1))


@given(
    st.lists(
        st.tuples(st.floats(-300, 300), st.sampled_from([0.01, 0.1, 1.0, 10.0, 100.0])),
        min_size=1, max_size=4,
    )
)
def test_fused_within_range_and_closest_to_lowest_r(pairs: list[tuple[float, float]]) -> None:
    f = InformationFilter(1.0, memory=False)
    z = [p[0] for p in pairs]
    r = [p[1] for p in pairs]
    x = f.step(z, r)
    assert min(z) - 1e-9 <= x <= max(z) + 1e-9



@given(st.floats(-300, 300), st.floats(-300, 300),
       st.sampled_from([0.01, 0.1, 1.0]), st.sampled_from([10.0, 100.0]))
def test_two_outputs_closest_to_lowest_r(z1: float, z2: float, r1: float, r2: float) -> None:
    # With several outputs the fused value is a convex combination whose largest weight is the
    # lowest R's; "closest" holds exactly for two outputs.
    x = InformationFilter(1.0, memory=False).step([z1, z2], [r1, r2])
    assert abs(x - z1) <= abs(x - z2) + 1e-9
    assert abs(x - z1) <= abs(z2 - z1) * r1 / (r1 + r2) + 1e-9


def test_removing_equals_infinite_r() -> None:
    a = InformationFilter(0.5, memory=True)
    b = InformationFilter(0.5, memory=True)
    seq = [([100.0, 50.0, -20.0], [0.1, 1.0, 10.0]), ([120.0, 40.0, 0.0], [1.0, 0.01, 10.0])]
    for z, r in seq:
        xa = a.step(z[:2], r[:2])
        xb = b.step(z, r[:2] + [INF])
        assert xa == xb


def test_memory_converges_to_constant_input() -> None:
    f = InformationFilter(1.0, memory=True)
    assert f.step([100.0], [1.0]) == 100.0  # no prior information at start
    xs = [f.step([200.0], [1.0]) for _ in range(30)]
    # first update: Y- = 1/(1+1) = 0.5, x = (0.5*100 + 200)/1.5
    assert xs[0] == pytest.approx((0.5 * 100 + 200) / 1.5)
    assert all(b >= a for a, b in zip(xs, xs[1:], strict=False))
    assert xs[-1] == pytest.approx(200.0, abs=1e-6)


def test_nothing_active_holds_last_estimate() -> None:
    f = InformationFilter(1.0, memory=True)
    f.step([50.0], [1.0])
    assert f.step([99.0], [INF]) == 50.0
    assert f.Y == pytest.approx(0.5)  # information decays by the prediction
    g = InformationFilter(1.0, memory=False)
    assert g.step([], []) == 0.0
    g.step([7.0], [1.0])
    assert g.step([1.0], [INF]) == 7.0


def test_two_channels_and_reset() -> None:
    d = DecentralizedInformationFilter(DifConfig(memory=False))
    v, w = d.fuse([(100.0, 10.0, 1.0, INF), (200.0, -10.0, 1.0, 1.0)])
    assert (v, w) == (150.0, -10.0)
    d.reset()
    assert d.v.x == 0.0 and d.w.Y == 0.0
    with pytest.raises(ValueError, match="Q must be > 0"):
        InformationFilter(0.0)
