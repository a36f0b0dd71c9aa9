"""`p2dx run --foxglove --record` against an emulated robot: the live view serves the runtime's
pose (odometry frame = map when no origin is known) and the recording holds the same channels."""

from __future__ import annotations

import math
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from mcap.reader import make_reader

from sim_device.emulator import EmulatorSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import free_port, running_emulator

pytest.importorskip("foxglove")
pytest.importorskip("websockets")
pb_pose = pytest.importorskip("foxglove_schemas_protobuf.PoseInFrame_pb2")

from tests.support.foxglove_ws import Capture, capture  # noqa: E402


def test_run_serves_and_records_the_foxglove_channels(tmp_path: Path) -> None:
    port = free_port()
    rec = tmp_path / "run.mcap"
    with running_emulator(EmulatorSettings(world="open_room"),
                          ServeOptions(link=str(tmp_path / "robot"))):
        got: list[Capture] = []
        th = threading.Thread(target=lambda: got.append(capture(
            f"ws://127.0.0.1:{port}", {"/pose", "/sonar", "/fusion/fused"}, duration_s=60.0)),
            daemon=True)
        th.start()
        res = subprocess.run(
            [sys.executable, "-m", "fusion_runtime.cli", "run", "--port", str(tmp_path / "robot"),
             "--goal", "1,0", "--quiet", "--no-telemetry", "--foxglove", str(port),
             "--record", str(rec)],
            capture_output=True, text=True, timeout=120)
        th.join(30)
    assert res.returncode == 0, res.stderr
    assert f"foxglove: live view on ws://127.0.0.1:{port}" in res.stderr
    cap = got[0]
    poses = [pb_pose.PoseInFrame.FromString(d).pose.position for _t, d in cap.messages["/pose"]]
    assert len(poses) >= 5
    assert math.hypot(poses[-1].x - 1.0, poses[-1].y) < 0.3  # goal 1 m ahead, odometry frame
    with rec.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert counts["/pose"] == counts["p2dx/p2dx/state"] > 0
    assert counts["/fusion/fused"] == counts["p2dx/p2dx/fusion"] > 0
    assert "/map" not in counts  # `p2dx run` knows no map
