"""The emulator benchmark runs both steppings and both geometries side by side, and skips
AMROffice.map with a reason when the map is not there; its figures hang together (ratios of
its medians, the summaries' units and counts) and, on a clock that charges a fixed CPU time per
physics step, come out as the exact cost per simulated second."""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import p2dx_benchmarks.emulator_bench as emulator_bench
from fusion_runtime.cli.bench import format_table
from p2dx_benchmarks.emulator_bench import EmulatorBenchOptions, amroffice_map, run_emulator_bench
from sim_device.emulator import Emulator
from sim_device.session import EmulatorSession

TINY = EmulatorBenchOptions(sim_seconds=0.5, amroffice_seconds=0.5, reference_seconds=0.3,
                            repeats=1)
DATA = Path(__file__).resolve().parents[1] / "maps" / "data"
SKIPPED = {"skipped": "AMROffice.map not found: set AMRISIM or P2DX_AMROFFICE_MAP", "map": None}
SIDE_KEYS = {"cost_ms_per_sim_s", "step_by_step_ms_per_sim_s", "ratio_steps_blocks",
             "reference_ms_per_sim_s", "speedup_alone", "ratio_before_after"}
SUMMARY_KEYS = {"median", "p5", "p95", "q1", "q3", "n", "unit"}
UNIT = "ms per simulated s"


def _check_side(side: dict[str, Any], repeats: int) -> None:
    """Keys, units, counts and the relations between a side-by-side run's figures."""
    assert SIDE_KEYS <= set(side)
    runs = {"cost_ms_per_sim_s": repeats, "step_by_step_ms_per_sim_s": repeats,
            "reference_ms_per_sim_s": max(1, repeats // 2)}
    for key, n in runs.items():
        fig = side[key]
        assert set(fig) == SUMMARY_KEYS and fig["unit"] == UNIT and fig["n"] == n
        assert 0.0 < fig["p5"] <= fig["q1"] <= fig["median"] <= fig["q3"] <= fig["p95"]
        assert all(math.isfinite(fig[k]) for k in ("p5", "q1", "median", "q3", "p95"))
    blocks = side["cost_ms_per_sim_s"]["median"]
    assert side["ratio_steps_blocks"] == pytest.approx(
        side["step_by_step_ms_per_sim_s"]["median"] / blocks, rel=1e-12)
    assert side["ratio_before_after"] == pytest.approx(
        side["reference_ms_per_sim_s"]["median"] / blocks, rel=1e-12)
    assert side["speedup_alone"] == pytest.approx(1000.0 / blocks, rel=1e-12)


def test_office_figures_and_a_skipped_map(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("AMRISIM", raising=False)
    monkeypatch.delenv("P2DX_AMROFFICE_MAP", raising=False)
    res = run_emulator_bench(TINY)
    assert set(res) == SIDE_KEYS | {"amroffice"}
    _check_side(res, TINY.repeats)
    assert res["amroffice"] == SKIPPED
    table = format_table({"quick": True, "machine": {"cpus": 2, "python": "3"}, "emulator": res})
    assert "emulator cost office" in table and "skipped" in table
    assert "step by step" in table


CPU_PER_STEP_S = 2e-4  # what the fake clock charges for each physics step run


def test_cost_per_simulated_second_on_a_known_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every run simulates exactly its seconds (steps and SIPs at 10 ms and 100 ms), and with
    CPU time proportional to the steps the cost is that time over the simulated seconds."""
    monkeypatch.delenv("AMRISIM", raising=False)
    monkeypatch.delenv("P2DX_AMROFFICE_MAP", raising=False)
    clock = types.SimpleNamespace(now=0.0)
    runs: list[dict[str, Any]] = []

    class Counted(EmulatorSession):
        def __init__(self, emu: Emulator, send_out: Callable[[bytes], None],
                     *a: Any, **kw: Any) -> None:
            rec: dict[str, Any] = {"stepping": emu.settings.stepping,
                                   "dt": emu.settings.physics_dt_s, "steps": 0, "sips": 0}
            runs.append(rec)

            def count(data: bytes) -> None:
                rec["sips"] += data[:2] == b"\xfa\xfb" and data[3] in (0x32, 0x33)
                send_out(data)
            super().__init__(emu, count, *a, **kw)
            self._rec = rec

        def run_steps(self, n: int, until_closed: bool = True) -> int:
            done = super().run_steps(n, until_closed)
            self._rec["steps"] += done
            clock.now += done * CPU_PER_STEP_S
            return done

    monkeypatch.setattr(emulator_bench, "EmulatorSession", Counted)
    monkeypatch.setattr(emulator_bench, "time",
                        types.SimpleNamespace(process_time=lambda: clock.now))
    opts = EmulatorBenchOptions(sim_seconds=0.5, reference_seconds=0.3, repeats=3)
    res = run_emulator_bench(opts)

    # 3 block runs and 3 step-by-step runs alternated, then 3 // 2 = 1 brute-force run
    assert [r["stepping"] for r in runs] == ["block", "reference"] * 3 + ["block"]
    for r, seconds in zip(runs, [0.5] * 6 + [0.3], strict=True):
        assert r["dt"] == 0.01
        assert r["steps"] == round(seconds / r["dt"])
        assert r["sips"] == round(seconds / 0.1)
    cost = CPU_PER_STEP_S / 0.01 * 1000.0  # ms of CPU per simulated second: 20
    for key, n in (("cost_ms_per_sim_s", 3), ("step_by_step_ms_per_sim_s", 3),
                   ("reference_ms_per_sim_s", 1)):
        fig = res[key]
        assert fig["n"] == n and fig["unit"] == UNIT
        for q in ("p5", "q1", "median", "q3", "p95"):
            assert fig[q] == pytest.approx(cost, rel=1e-9)
    assert res["ratio_steps_blocks"] == pytest.approx(1.0, rel=1e-9)
    assert res["ratio_before_after"] == pytest.approx(1.0, rel=1e-9)
    assert res["speedup_alone"] == pytest.approx(1000.0 / cost, rel=1e-9)
    assert res["amroffice"] == SKIPPED


def test_a_map_named_by_the_environment_is_measured(monkeypatch: pytest.MonkeyPatch) -> None:
    path = DATA / "amroffice_like.map"
    monkeypatch.setenv("P2DX_AMROFFICE_MAP", str(path))
    assert amroffice_map() == path
    res = run_emulator_bench(TINY)["amroffice"]
    assert res["map"] == str(path)
    assert set(res) == SIDE_KEYS | {"map"}
    _check_side(res, TINY.repeats)
    monkeypatch.setenv("P2DX_AMROFFICE_MAP", str(DATA / "missing.map"))
    assert amroffice_map() is None
