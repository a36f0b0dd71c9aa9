"""Section III.A common-objective scenario: the pure fusion/statistics helpers and one shortened
emulated run (driver and emulator over a real pty, lockstep)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fusion_runtime.cli.demo import run_demo
from fusion_runtime.config import ControllersConfig, CorridorConfig
from fusion_runtime.experiments.common_objective import (
    ScenarioParams,
    SensedCorridorController,
    SensorSpec,
    delta_eta,
    error_statistics,
    fuse_omega,
    law_omega,
    nominal_ranges,
    run_common_objective,
    summarize,
)
from fusion_runtime.experiments.office import DemoOptions
from fusion_runtime.fusion.controllers import CorridorController
from fusion_runtime.fusion.perception import SonarGeometry
from fusion_runtime.fusion.stability import ultimate_bound
from p2dx_bridge.params import params_for


def _law() -> CorridorController:
    return CorridorController(ControllersConfig(corridor=CorridorConfig(v_mm_s=250.0)))


def _geo() -> SonarGeometry:
    return SonarGeometry(params_for("p2dx").sonar_poses)


def _ideal_offset_mm(duration_s: float) -> float:
    """Offset (mm) of an ideal unicycle at 250 mm/s under the fused-free R1 law, starting as the
    scenario does (300 mm left of the axis, heading 5 deg CCW), w held over each 0.1 s cycle."""
    law = _law()
    y, th, dt = 300.0, math.radians(5.0), 0.01
    w = 0.0
    for k in range(int(round(duration_s / dt))):
        if k % 10 == 0:
            w = math.radians(law_omega(law, -y, -th, 2000.0))
        y += 250.0 * dt * math.sin(th)
        th += w * dt
    return y


def test_fuse_omega_is_inverse_variance_mean() -> None:
    w, var = fuse_omega([10.0, 20.0], [1.0, 4.0])
    assert w == pytest.approx(12.0, abs=1e-12)  # (10/1 + 20/4) / (1 + 1/4)
    assert var == pytest.approx(0.8, abs=1e-12)


def test_fuse_omega_skips_out_of_context_and_reports_none_left() -> None:
    assert fuse_omega([math.nan, 7.0], [1.0, 2.0]) == (7.0, 2.0)
    w, var = fuse_omega([math.nan, math.nan], [1.0, 2.0])
    assert math.isnan(w) and var == math.inf


def test_delta_eta_is_exact_for_a_quadratic() -> None:
    dt = 0.1
    t = np.arange(6) * dt
    e = t**2  # ë = 2, ė = 2t
    got = delta_eta(e, dt, kp=16.0, kd=8.0)
    want = 2.0 + 8.0 * 2.0 * t[1:-1] + 16.0 * t[1:-1] ** 2
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert delta_eta(np.array([1.0, 2.0]), dt, 16.0, 8.0).size == 0


def test_error_statistics_constant_error_and_bound() -> None:
    e = np.array([1.0, 1.0, math.nan, 1.0, 1.0, 1.0])
    s = error_statistics(e, 0.1, kp=16.0, kd=8.0, theta=0.5, predicted_var=4.0)
    assert (s.n, s.mean, s.std, s.max_abs, s.predicted_std) == (5, 1.0, 0.0, 1.0, 2.0)
    assert s.delta_eta_max == pytest.approx(16.0, abs=1e-9)  # kp * 1, derivatives 0
    assert s.b == pytest.approx(ultimate_bound(16.0, 8.0, 0.5, 16.0).b, rel=1e-12)
    with pytest.raises(ValueError, match="no finite"):
        error_statistics(np.array([math.nan]), 0.1, 16.0, 8.0, 0.5, 1.0)


def test_summarize_drops_the_transient() -> None:
    ref = np.zeros(10)
    series = {"a": np.array([100.0] * 4 + [1.0, -1.0] * 3)}
    stats = summarize(series, ref, {"a": 1.0}, 0.1, 0.4, 16.0, 8.0, 0.5)
    assert stats["a"].n == 6
    assert stats["a"].mean == 0.0 and stats["a"].std == 1.0 and stats["a"].max_abs == 1.0


def test_nominal_ranges_and_law_on_the_axis() -> None:
    geo = _geo()
    r = nominal_ranges(geo, 2000.0)
    assert r[0] == pytest.approx(864.0) and r[7] == pytest.approx(864.0)
    assert r[15] == pytest.approx(864.0) and r[8] == pytest.approx(864.0)
    # R1 law: w = k_psi sin(psi) + v cos(psi) tanh(q/e0)/e0 (rad/s) -> deg/s; k_psi 0.4, e0 1500
    want = math.degrees(0.4 * math.sin(0.1) + 250.0 * math.cos(0.1) * math.tanh(-0.2) / 1500.0)
    assert law_omega(_law(), -300.0, 0.1, 2000.0) == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("mode", ["left", "right", "both"])
def test_variance_mapping_matches_monte_carlo(mode: str) -> None:
    geo = _geo()
    spec = SensorSpec(mode, mode, 20.0)
    c = SensedCorridorController(spec, _law(), geo, 2000.0, np.random.default_rng(3), 0.0, 1.0)
    nominal = nominal_ranges(geo, 2000.0)
    assert c.omega_clean(nominal) == pytest.approx(0.0, abs=1e-9)
    samples = np.array([c.omega(nominal) for _ in range(3000)])
    assert np.std(samples) == pytest.approx(math.sqrt(c.R), rel=0.06)
    assert abs(np.mean(samples)) < 4.0 * math.sqrt(c.R / samples.size)


def test_unknown_sensor_mode_is_named() -> None:
    with pytest.raises(ValueError, match="sensor odd: mode"):
        SensedCorridorController(SensorSpec("odd", "front", 1.0), _law(), _geo(), 2000.0,
                                 np.random.default_rng(0), 0.0, 1.0)


def test_scenario_fused_error_beats_every_controller(tmp_path: Path) -> None:
    opts = DemoOptions(scenario="common-objective", out_dir=tmp_path / "run", seed=2, quiet=True)
    rc = run_common_objective(opts, ScenarioParams(duration_s=8.0))
    assert rc == 0
    doc = json.loads((tmp_path / "run" / "common_objective.json").read_text(encoding="utf-8"))
    assert (tmp_path / "run" / "common_objective.png").stat().st_size > 10_000
    # 8 s of SIPs at 10 Hz, read against the emulator's clock when each is handled: up to two
    # SIPs of the connect can still be queued when the trace starts (seen once as 82 on a
    # loaded machine), and a slow start can cost a few
    assert 75 <= doc["cycles"] <= 83
    stats = doc["stats"]
    assert set(stats) == {"left", "right", "both", "fused"}
    for name in ("left", "right", "both"):
        assert stats["fused"]["std"] < stats[name]["std"]
        assert stats["fused"]["b"] < stats[name]["b"]
        # the variance mapping predicts each controller's measured spread
        assert stats[name]["std"] == pytest.approx(stats[name]["predicted_std"], rel=0.3)
    assert doc["fused_std_below_all"] is True
    assert len(doc["series"]["fused"]) == doc["cycles"]
    # the robot moved from 300 mm off the axis towards it, as the R1 law predicts for an ideal
    # unicycle (soft default centring, k_psi 0.4, e0 1500 mm: ~236 mm after 8 s)
    ideal = _ideal_offset_mm(8.0)
    assert ideal == pytest.approx(236.0, abs=1.0)
    assert doc["final_offset_mm"] == pytest.approx(ideal, abs=30.0)


def test_demo_entry_point_dispatches(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    opts = DemoOptions(scenario="common-objective", out_dir=tmp_path / "demo", seed=4)
    # run_demo uses the default (18 s) scenario: still ~1 s of wall time in lockstep
    assert run_demo(opts) == 0
    out = capsys.readouterr().out
    assert "fused" in out and "fused std below every controller's: True" in out
