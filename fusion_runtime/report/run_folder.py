"""A loop listener that writes a run folder (cycles, states, metrics, run description) as the
mission goes, and finishes it with metrics.json and the report (docs/metrics.md)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any, cast

import numpy as np

from fusion_runtime.records import (
    CommandSample,
    CycleRecord,
    GridSample,
    HealthSample,
    StateSample,
)
from fusion_runtime.report.jsonl import to_jsonable
from fusion_runtime.report.metrics import MetricsAccumulator
from p2dx_maps.occupancy_file import write_occupancy
from p2dx_records.worker import QueuedWorker

__all__ = ["RunFolderWriter", "MetricsListener", "truth_metrics", "moving_span", "write_metrics"]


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


class RunFolderWriter(QueuedWorker):
    """Streams cycles.jsonl, states.jsonl, commands.jsonl and health.jsonl; ``finish`` writes
    metrics.json. The last sample of the sonar grid is written on close as grid.pgm and
    grid.yaml, the files of ROS's map_server (p2dx_maps.occupancy_file).

    The loop thread only puts the record on a bounded queue (no JSON, no file I/O there); a
    writer thread encodes and writes it. When the queue is full the record is dropped and
    counted in ``dropped``, so a slow disk can never delay a command.
    """

    def __init__(self, run_dir: Path, run_info: Mapping[str, Any], queue_size: int = 4096) -> None:
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "run.json").write_text(json.dumps(to_jsonable(dict(run_info)), indent=2) + "\n",
                                           encoding="utf-8")
        self._files: dict[str, IO[str]] = {
            name: (self.dir / f"{name}.jsonl").open("w", encoding="utf-8")
            for name in ("cycles", "states", "commands", "health")
        }
        super().__init__(queue_size, "run-folder")
        self.write_errors = 0
        self._grid: GridSample | None = None  # the last grid sample, written on close
        self.start_worker()

    def _put(self, name: str, record: object) -> None:
        self.put((name, record))

    def take(self, item: object) -> None:
        """Write one record as a JSON line of its stream (on the writer thread)."""
        name, record = cast(tuple[str, object], item)
        if isinstance(record, GridSample):
            self._grid = record
            return
        try:
            _line(self._files[name], record)
        except (OSError, ValueError, TypeError):
            self.write_errors += 1

    def on_state(self, sample: StateSample) -> None:
        self._put("states", sample)

    def on_cycle(self, record: CycleRecord) -> None:
        self._put("cycles", record)

    def on_command(self, sample: CommandSample) -> None:
        self._put("commands", sample)

    def on_health(self, sample: HealthSample) -> None:
        self._put("health", sample)

    def on_grid(self, sample: GridSample) -> None:
        self._put("grid", sample)

    def close(self) -> None:
        """Write what is queued, stop the writer thread and close the files. Idempotent."""
        if not self.stop_worker(timeout_s=60.0):  # every queued record is written first
            return
        for fh in self._files.values():
            if not fh.closed:
                fh.close()
        g = self._grid
        if g is not None:
            cells = np.frombuffer(g.cells, dtype=np.int8).reshape(g.height, g.width)
            try:
                write_occupancy(self.dir / "grid", cells, g.resolution_mm,
                                (g.origin_x_mm, g.origin_y_mm))
            except OSError:
                self.write_errors += 1

    def finish(self, metrics: Mapping[str, Any]) -> Path:
        """Close the streams and write metrics.json; returns its path."""
        self.close()
        return write_metrics(self.dir, metrics)


def write_metrics(run_dir: Path, metrics: Mapping[str, Any]) -> Path:
    """Write (or rewrite, with what was learnt after the mission) ``run_dir/metrics.json``:
    the one place that file is written. Returns its path."""
    path = run_dir / "metrics.json"
    path.write_text(json.dumps(to_jsonable(dict(metrics)), indent=2, sort_keys=True) + "\n",
                    encoding="utf-8")
    return path


def moving_span(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The truth rows from the last one at the start pose to the first one at the end pose.

    A truth file written by ``p2dx sim --truth`` also covers the time before the runtime
    connected and after it stopped, with the robot at rest; those rows are not the mission.
    """
    def pose(r: Mapping[str, Any]) -> tuple[float, float, float]:
        return float(r["x_mm"]), float(r["y_mm"]), float(r["th_rad"])

    if len(rows) < 2:
        return list(rows)
    first, last = pose(rows[0]), pose(rows[-1])
    i = 0
    while i + 1 < len(rows) and pose(rows[i + 1]) == first:
        i += 1
    j = len(rows) - 1
    while j - 1 > i and pose(rows[j - 1]) == last:
        j -= 1
    return list(rows[i:j + 1])


def truth_metrics(rows: Sequence[Mapping[str, Any]],
                  smoothness_period_s: float) -> tuple[dict[str, Any], int]:
    """Table 3 from the emulator's ground-truth rows alone; returns (indexes, collision count).

    Each row is one SIP cycle of the emulator (simulated time ``t`` s, true pose mm/rad). The
    safety index is the least range the emulator's own sonar reported (``sonar_min_mm``), so
    it is comparable with the host's figure; ``clearance_min_mm`` adds the least true distance
    from the robot's body to any solid. Rows carry their own time, so SIPs lost on the wire
    leave no gap and nothing has to be matched with the host's rows.
    """
    acc = MetricsAccumulator(smoothness_period_s)
    collisions = 0
    clearance = math.inf
    for row in rows:
        sonar_min = row.get("sonar_min_mm")
        d = math.inf if sonar_min is None else float(sonar_min)
        acc.add(float(row["t"]), float(row["x_mm"]), float(row["y_mm"]), float(row["th_rad"]), d)
        collisions = max(collisions, int(row.get("collisions", 0)))
        c = row.get("clearance_mm")
        if c is not None:
            clearance = min(clearance, float(c))
    out = dict(to_jsonable(acc.snapshot()))
    out["clearance_min_mm"] = clearance if math.isfinite(clearance) else None
    return out, collisions
