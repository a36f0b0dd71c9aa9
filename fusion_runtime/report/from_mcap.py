"""Turn an MCAP recording of a run (p2dx/<robot>/state, /fusion, ...) back into a run folder,
so `p2dx report FILE.mcap` rebuilds Table 3 and the plots from what was published."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from fusion_runtime.records import StateSample
from fusion_runtime.report.jsonl import write_jsonl
from fusion_runtime.report.run_folder import MetricsListener, write_metrics
from fusion_runtime.telemetry.recorder import read_metadata, read_recording
from p2dx_bridge.params import params_for

__all__ = ["run_folder_from_mcap", "metrics_from_states"]

_DROP = ("schema", "robot", "active")
_DEFAULT_PERIOD_S = 0.2


def _none_to(value: Any, default: float) -> float:
    return default if value is None else float(value)


def _state(p: dict[str, Any]) -> StateSample:
    return StateSample(
        t=float(p["t"]), x_mm=float(p["x_mm"]), y_mm=float(p["y_mm"]), th_rad=float(p["th_rad"]),
        v_mm_s=float(p["v_mm_s"]), w_deg_s=float(p["w_deg_s"]), left_mm_s=float(p["left_mm_s"]),
        right_mm_s=float(p["right_mm_s"]), battery_v=float(p["battery_v"]),
        stall_left=bool(p["stall_left"]), stall_right=bool(p["stall_right"]),
        motors_enabled=bool(p["motors_enabled"]),
        sonar_mm=tuple(_none_to(r, math.inf) for r in p["sonar_mm"]),
    )


def metrics_from_states(states: list[dict[str, Any]], smoothness_period_s: float = 0.2) -> dict[str, Any]:
    """Table 3 indexes from recorded state payloads (the same listener the live run uses)."""
    m = MetricsListener(smoothness_period_s)
    for p in states:
        m.on_state(_state(p))
    return m.snapshot()


def run_folder_from_mcap(path: Path, dest: Path) -> Path:
    """Write cycles.jsonl, states.jsonl, commands.jsonl, metrics.json and run.json into ``dest``.

    The run's description (sonar poses, world, smoothness period, ideals) comes from the
    recording's ``p2dx.run`` metadata; a recording without it gets the p2dx sonar ring, the
    default period and no ideals (the report then shows "—").
    """
    states: list[dict[str, Any]] = []
    cycles: list[dict[str, Any]] = []
    commands: list[dict[str, Any]] = []
    robot = "p2dx"
    for topic, _t, payload in read_recording(path):
        if not topic.startswith("p2dx/"):
            continue  # the Foxglove view's own JSON channels (/fusion/fused, ...)
        suffix = topic.rsplit("/", 1)[-1]
        if suffix == "state":
            states.append(payload)
            robot = str(payload.get("robot", robot))
        elif suffix == "fusion":
            cycles.append({k: v for k, v in payload.items() if k not in _DROP})
        elif suffix == "command":
            commands.append({k: v for k, v in payload.items() if k not in _DROP})
    recorded = read_metadata(path).get("p2dx.run", {}).get("json")
    run: dict[str, Any] = json.loads(recorded) if recorded else {}
    period = float(run.get("config", {}).get("metrics", {}).get("smoothness_period_s",
                                                                 _DEFAULT_PERIOD_S))
    if "sonar_poses" not in run:
        run["sonar_poses"] = [(p.x_mm, p.y_mm, p.th_deg) for p in params_for("p2dx").sonar_poses]
    run.setdefault("world", None)
    run.setdefault("robot", {"name": robot})
    run["source"] = str(path)
    if cycles and "goal" not in run:
        run["goal"] = [cycles[-1]["goal_x_mm"], cycles[-1]["goal_y_mm"]]
    dest.mkdir(parents=True, exist_ok=True)
    write_jsonl(dest / "states.jsonl", ({k: v for k, v in s.items() if k not in _DROP} for s in states))
    write_jsonl(dest / "cycles.jsonl", cycles)
    write_jsonl(dest / "commands.jsonl", commands)
    metrics = metrics_from_states(states, period)
    metrics["smoothness_period_s"] = period
    if "ideal" in run:
        metrics["ideal"] = run["ideal"]
    if cycles:
        last = cycles[-1]
        err = math.hypot(last["goal_x_mm"] - last["x_mm"], last["goal_y_mm"] - last["y_mm"])
        metrics["final_error_m"] = err / 1000.0
    (dest / "run.json").write_text(json.dumps(run, indent=2) + "\n", encoding="utf-8")
    write_metrics(dest, metrics)
    return dest
