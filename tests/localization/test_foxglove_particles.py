"""The localization's particles in Foxglove: `p2dx run --map --record FILE.mcap` (viz extra)
writes them on /particles as poses in the map frame, a few times a second, around the truth."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from sim_device.emulator import EmulatorSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import running_emulator

pytest.importorskip("foxglove")

P2DX = [sys.executable, "-m", "fusion_runtime.cli.main"]


def test_the_particle_cloud_is_recorded_around_the_true_pose(tmp_path: Path) -> None:
    rec = tmp_path / "run.mcap"
    settings = EmulatorSettings(world="office", model="p3dx", seed=2, sonar_noise_mm=20.0,
                                odometry_error=0.01, odometry_bias=(1.01, 0.99, 1.02))
    with running_emulator(settings, ServeOptions(lockstep=True, lockstep_timeout_s=0.5)) as srv:
        assert srv.pty_path is not None
        run = subprocess.run(P2DX + ["run", "--port", srv.pty_path, "--map", "office",
                                     "--goal", "12,5", "--start", "0,0,0", "--no-telemetry",
                                     "--quiet", "--record", str(rec)],
                             capture_output=True, text=True, timeout=240)
        true_x, true_y, _ = srv.emu.robot.true_pose
    assert run.returncode == 0, run.stderr
    clouds = []
    with rec.open("rb") as fh:
        reader = make_reader(fh)
        for schema, _channel, message in reader.iter_messages(topics=["/particles"]):
            assert schema is not None and schema.name == "foxglove.PosesInFrame"
            clouds.append(message)
    assert len(clouds) >= 5
    from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame

    last = PosesInFrame()
    last.ParseFromString(clouds[-1].data)
    assert last.frame_id == "map" and 10 <= len(last.poses) <= 1000
    xs = [p.position.x for p in last.poses]
    ys = [p.position.y for p in last.poses]
    centre = (sum(xs) / len(xs), sum(ys) / len(ys))
    # the cloud sits on the robot, by the emulator's truth
    assert math.hypot(centre[0] - true_x / 1000, centre[1] - true_y / 1000) < 0.3
