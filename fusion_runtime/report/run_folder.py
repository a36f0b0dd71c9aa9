"""A loop listener that writes a run folder (cycles, states, metrics, run description) as the
mission goes, and finishes it with metrics.json and the report (docs/metrics.md)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from fusion_runtime.records import CommandSample, CycleRecord, HealthSample, StateSample
from fusion_runtime.report.jsonl import to_jsonable
from fusion_runtime.report.metrics import MetricsAccumulator

__all__ = ["RunFolderWriter", "MetricsListener"]


class MetricsListener:
    """Feeds Table 3 indexes from each cycle (pose + least sonar range of the SIP)."""

    def __init__(self, smoothness_period_s: float = 0.2) -> None:
        self.acc = MetricsAccumulator(smoothness_period_s)
        self._last_min = math.inf

    def on_state(self, sample: StateSample) -> None:
        finite = [r for r in sample.sonar_mm if math.isfinite(r)]
        self._last_min = min(finite) if finite else math.inf
        self.acc.add(sample.t, sample.x_mm, sample.y_mm, sample.th_rad, self._last_min)

    def snapshot(self) -> dict[str, Any]:
        return dict(to_jsonable(self.acc.snapshot()))


def _line(fh: IO[str], obj: Any) -> None:
    fh.write(json.dumps(to_jsonable(obj), allow_nan=False, separators=(",", ":")))
    fh.write("\n")


class RunFolderWriter:
    """Streams cycles.jsonl and states.jsonl; ``finish`` writes metrics.json and run.json."""

    def __init__(self, run_dir: Path, run_info: Mapping[str, Any]) -> None:
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "run.json").write_text(json.dumps(to_jsonable(dict(run_info)), indent=2) + "\n",
                                           encoding="utf-8")
        self._cycles = (self.dir / "cycles.jsonl").open("w", encoding="utf-8")
        self._states = (self.dir / "states.jsonl").open("w", encoding="utf-8")
        self._commands = (self.dir / "commands.jsonl").open("w", encoding="utf-8")
        self._health = (self.dir / "health.jsonl").open("w", encoding="utf-8")

    def on_state(self, sample: StateSample) -> None:
        _line(self._states, sample)

    def on_cycle(self, record: CycleRecord) -> None:
        _line(self._cycles, record)

    def on_command(self, sample: CommandSample) -> None:
        _line(self._commands, sample)

    def on_health(self, sample: HealthSample) -> None:
        _line(self._health, sample)

    def close(self) -> None:
        for fh in (self._cycles, self._states, self._commands, self._health):
            if not fh.closed:
                fh.close()

    def finish(self, metrics: Mapping[str, Any]) -> Path:
        """Close the streams and write metrics.json; returns its path."""
        self.close()
        path = self.dir / "metrics.json"
        path.write_text(json.dumps(to_jsonable(dict(metrics)), indent=2, sort_keys=True) + "\n",
                        encoding="utf-8")
        return path


def truth_metrics(rows: Sequence[Mapping[str, Any]], sonar_min_mm: Sequence[float],
                  smoothness_period_s: float) -> tuple[dict[str, Any], int]:
    """Table 3 from the emulator's ground truth rows; returns (indexes, collision count)."""
    acc = MetricsAccumulator(smoothness_period_s)
    collisions = 0
    for i, row in enumerate(rows):
        d = sonar_min_mm[i] if i < len(sonar_min_mm) else math.inf
        acc.add(float(row["t"]), float(row["x_mm"]), float(row["y_mm"]), float(row["th_rad"]), d)
        collisions = max(collisions, int(row.get("collisions", 0)))
    return dict(to_jsonable(acc.snapshot())), collisions
