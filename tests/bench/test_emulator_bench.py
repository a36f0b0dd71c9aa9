"""The emulator benchmark runs both steppings and both geometries side by side, and skips
AMROffice.map with a reason when the map is not there (figures, not thresholds)."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.emulator_bench import EmulatorBenchOptions, amroffice_map, run_emulator_bench
from fusion_runtime.cli.bench import format_table

TINY = EmulatorBenchOptions(sim_seconds=0.5, amroffice_seconds=0.5, reference_seconds=0.3,
                            repeats=1)
DATA = Path(__file__).resolve().parents[1] / "maps" / "data"


def test_office_figures_and_a_skipped_map(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("AMRISIM", raising=False)
    monkeypatch.delenv("P2DX_AMROFFICE_MAP", raising=False)
    res = run_emulator_bench(TINY)
    assert res["cost_ms_per_sim_s"]["median"] > 0.0
    assert res["reference_ms_per_sim_s"]["median"] > 0.0
    assert res["ratio_before_after"] > 0.0
    assert res["step_by_step_ms_per_sim_s"]["median"] > 0.0
    assert res["ratio_steps_blocks"] > 0.0
    assert "AMRISIM" in res["amroffice"]["skipped"]
    table = format_table({"quick": True, "machine": {"cpus": 2, "python": "3"}, "emulator": res})
    assert "emulator cost office" in table and "skipped" in table
    assert "step by step" in table


def test_a_map_named_by_the_environment_is_measured(monkeypatch: pytest.MonkeyPatch) -> None:
    path = DATA / "amroffice_like.map"
    monkeypatch.setenv("P2DX_AMROFFICE_MAP", str(path))
    assert amroffice_map() == path
    res = run_emulator_bench(TINY)["amroffice"]
    assert res["map"] == str(path)
    assert res["cost_ms_per_sim_s"]["median"] > 0.0
    monkeypatch.setenv("P2DX_AMROFFICE_MAP", str(DATA / "missing.map"))
    assert amroffice_map() is None
