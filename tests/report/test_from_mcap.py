"""`p2dx report X.mcap`: the run folder comes from what the recording holds, nothing else."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from fusion_runtime.report.from_mcap import run_folder_from_mcap
from fusion_runtime.telemetry.publisher import TelemetryFanout
from fusion_runtime.telemetry.recorder import McapRecorder, read_metadata
from tests.support.samples import make_cycle, make_state

# A made-up 4-disc ring, unlike p2dx's 16 discs: the report must use what was recorded.
RING = [[100.0, 0.0, 0.0], [0.0, 100.0, 90.0], [-100.0, 0.0, 180.0], [0.0, -100.0, -90.0]]


def _record(path: Path, run_info: dict | None) -> None:
    rec = McapRecorder(path)
    if run_info is not None:
        rec.write_metadata("p2dx.run", {"json": json.dumps(run_info)})
    fan = TelemetryFanout("p2dx", [rec], queue_size=1024, health_period_s=1.0)
    try:
        # a 90° turn over 10 s while driving 1 m, one state every 0.1 s
        for k in range(101):
            state = replace(make_state(t=k * 0.1), x_mm=10.0 * k, y_mm=0.0,
                            th_rad=math.radians(0.9 * k))
            fan.on_state(state)
            fan.on_cycle(make_cycle(cycle=k, t=k * 0.1))
    finally:
        fan.close()


def test_recorded_description_drives_the_rebuilt_folder(tmp_path: Path) -> None:
    ideal = {"safety_mm": 612.0, "average_velocity_mm_s": 300.0}
    info = {"world": "office", "sonar_poses": RING, "ideal": ideal,
            "config": {"metrics": {"smoothness_period_s": 1.0}}}
    src = tmp_path / "run.mcap"
    _record(src, info)
    assert json.loads(read_metadata(src)["p2dx.run"]["json"])["world"] == "office"
    dest = run_folder_from_mcap(src, tmp_path / "run")
    run = json.loads((dest / "run.json").read_text())
    metrics = json.loads((dest / "metrics.json").read_text())
    assert run["sonar_poses"] == RING and run["world"] == "office"
    assert metrics["smoothness_period_s"] == 1.0
    assert metrics["ideal"] == ideal
    # 90° over 10 s sampled every 1.0 s: 9° per interval (0.2 s sampling would give 1.8°)
    assert metrics["smoothness_deg"] == pytest.approx(9.0, abs=0.2)


def test_a_bare_recording_has_no_ideals(tmp_path: Path) -> None:
    src = tmp_path / "bare.mcap"
    _record(src, None)
    dest = run_folder_from_mcap(src, tmp_path / "bare")
    metrics = json.loads((dest / "metrics.json").read_text())
    run = json.loads((dest / "run.json").read_text())
    assert "ideal" not in metrics
    assert run["world"] is None and len(run["sonar_poses"]) == 16
    assert metrics["smoothness_period_s"] == 0.2
