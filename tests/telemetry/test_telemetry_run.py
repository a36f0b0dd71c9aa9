"""Telemetry of a real mission: emulator on a pty, the runtime through the driver, a second
Zenoh session on loopback watching, querying and commanding it."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from fusion_runtime.config import Config
from fusion_runtime.experiments.office import DemoOptions, run_office_mission
from fusion_runtime.report.from_mcap import metrics_from_states
from fusion_runtime.telemetry.recorder import read_recording
from fusion_runtime.telemetry.schema import validate_payload
from fusion_runtime.telemetry.session import TelemetrySettings, build_zenoh_config
from tests.support.emulated import free_port, wait_until


def _cfg(port: int, accept: bool) -> Config:
    base = Config()
    tel = base.telemetry.model_copy(update={"listen": (f"tcp/127.0.0.1:{port}",), "accept_commands": accept,
                                            "queue_size": 4096})
    return base.model_copy(update={"telemetry": tel})


def _observer(port: int) -> zenoh.Session:
    conf = build_zenoh_config(TelemetrySettings(robot="p2dx", listen=[], connect=[f"tcp/127.0.0.1:{port}"]))
    return zenoh.open(conf)


def test_live_mission_publishes_answers_and_obeys(tmp_path: Path) -> None:
    port = free_port()
    record = tmp_path / "run.mcap"
    opts = DemoOptions(world="open_room", goal=(5000.0, 0.0), cfg=_cfg(port, accept=True), realtime=True,
                       out_dir=tmp_path / "run", record=record, quiet=True)
    got: dict[str, list[Any]] = {"state": [], "fusion": [], "command": [], "health": []}
    invalid: list[str] = []
    alive: list[str] = []
    result: dict[str, Any] = {}

    def mission() -> None:
        result["res"] = run_office_mission(opts)

    th = threading.Thread(target=mission, name="mission", daemon=True)
    th.start()
    # The runtime's session comes up after the handshake; connect once it listens.
    time.sleep(1.5)
    obs = _observer(port)
    try:
        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            suffix = key.rsplit("/", 1)[-1]
            if suffix not in got:
                return  # our own inputs
            try:
                got[suffix].append(validate_payload(suffix, sample.payload.to_bytes()))
            except Exception as exc:  # noqa: BLE001 - collected and asserted below
                invalid.append(f"{key}: {exc}")

        def on_alive(sample: zenoh.Sample) -> None:
            alive.append(f"{sample.kind}:{sample.key_expr}")

        sub = obs.declare_subscriber("p2dx/p2dx/*", on_sample)
        live = obs.liveliness().declare_subscriber("p2dx/p2dx/alive", on_alive, history=True)
        assert wait_until(lambda: len(got["fusion"]) > 5, 60.0), "no fusion samples"
        replies = list(obs.get("p2dx/p2dx/config"))
        cfg_reply = json.loads(replies[0].ok.payload.to_bytes())
        assert cfg_reply["telemetry"]["accept_commands"] is True
        def travelled_m() -> float:
            reply = list(obs.get("p2dx/p2dx/metrics"))[0].ok.payload.to_bytes()
            return float(json.loads(reply)["travelled_distance_m"] or 0.0)

        # the queryable answers with the live figures: the distance grows while the robot drives
        assert wait_until(lambda: travelled_m() > 0.05, 60.0)
        assert travelled_m() < 6.0
        obs.put("p2dx/p2dx/goal", b'{"x": "far", "y": 0}')  # wrong type: rejected
        obs.put("p2dx/p2dx/goal", b'{"x": NaN, "y": 0}')  # not JSON / NaN: rejected
        obs.put("p2dx/p2dx/goal", json.dumps({"x": 2.5, "y": 0.0}).encode())  # closer goal
        th.join(timeout=60)
        assert not th.is_alive()
        time.sleep(0.3)
        sub.undeclare()
        live.undeclare()
    finally:
        obs.close()
    res = result["res"]
    assert invalid == []
    assert all(got[k] for k in got), {k: len(v) for k, v in got.items()}
    assert res.metrics["goal_reached"]
    final = got["fusion"][-1]
    assert abs(final.goal_x_mm - 2500.0) < 1e-6  # the accepted goal took effect
    assert got["health"][-1].rejected_inputs >= 2 or max(h.rejected_inputs for h in got["health"]) >= 2
    assert any(a.startswith("SampleKind.PUT") or "PUT" in a for a in alive)
    assert any("DELETE" in a for a in alive), alive  # liveliness gone after the run
    # rates: one state per SIP, one fusion and one command per cycle, health about 1 Hz
    n_fusion, n_cmd = len(got["fusion"]), len(got["command"])
    assert abs(n_fusion - n_cmd) <= 2
    span = got["state"][-1].t - got["state"][0].t
    # 10 Hz state and 1 Hz health nominal; the bounds leave room for a loaded 2-core machine
    # (emulator, runtime and observer share it) while still telling 10 Hz from 1 Hz
    assert len(got["state"]) / span > 5.0
    assert 0.4 <= len(got["health"]) / span <= 2.0
    # the recording yields the same Table 3 as the live run
    states = [p for topic, _t, p in read_recording(record) if topic.endswith("/state")]
    rec = metrics_from_states(states)
    for key in ("safety_mm", "average_velocity_mm_s", "smoothness_deg", "travelled_distance_m",
                "elapsed_time_s"):
        assert rec[key] == res.metrics[key] or abs(rec[key] - res.metrics[key]) < 1e-9, key
