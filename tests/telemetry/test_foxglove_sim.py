"""`p2dx sim --foxglove`: the emulator's truth (pose, walls, sonar rays as cast) seen by a
Foxglove WebSocket client while a driver holds a session open."""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from p2dx_bridge.driver import Driver
from p2dx_maps.worlds import load_world
from tests.support.emulated import free_port

pytest.importorskip("foxglove")
pytest.importorskip("websockets")
pb_pose = pytest.importorskip("foxglove_schemas_protobuf.PoseInFrame_pb2")
pb_scene = pytest.importorskip("foxglove_schemas_protobuf.SceneUpdate_pb2")

from tests.support.foxglove_ws import capture  # noqa: E402


def test_sim_serves_true_pose_walls_and_rays() -> None:
    ws_port, tcp_port = free_port(), free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "fusion_runtime.cli", "sim", "--world", "office", "--no-pty",
         "--tcp", f"127.0.0.1:{tcp_port}", "--foxglove", f"127.0.0.1:{ws_port}", "--seconds", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stop = threading.Event()

    def drive() -> None:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not stop.is_set():
            try:
                drv = Driver(f"socket://127.0.0.1:{tcp_port}")
                drv.connect()
                break
            except Exception:  # noqa: BLE001 - the sim is still starting
                time.sleep(0.2)
        else:
            return
        try:
            while not stop.is_set():
                drv.drive(200, 10)
                drv.wait_sip(0.5)
        finally:
            drv.close()

    th = threading.Thread(target=drive, daemon=True)
    th.start()
    try:
        cap = capture(f"ws://127.0.0.1:{ws_port}", {"/sim/map", "/sim/truth/pose", "/sim/sonar/rays",
                                                    "/sim/tf"},
                      duration_s=8.0, connect_timeout_s=40.0)
    finally:
        stop.set()
        th.join(10)
        proc.terminate()
        out, err = proc.communicate(timeout=30)
    assert "foxglove: live view on ws://127.0.0.1:" in out, err
    assert cap.channels["/sim/truth/pose"]["schemaName"] == "foxglove.PoseInFrame"
    assert cap.channels["/sim/sonar/rays"]["schemaName"] == "foxglove.SceneUpdate"
    world = load_world("office")
    scene = pb_scene.SceneUpdate.FromString(cap.messages["/sim/map"][0][1])
    walls = next(e for e in scene.entities if e.id == "walls")
    got = np.array([(p.x, p.y) for line in walls.lines for p in line.points]).reshape(-1, 4)
    np.testing.assert_allclose(got, world.walls / 1000.0, atol=1e-6)
    poses = [pb_pose.PoseInFrame.FromString(d) for _t, d in cap.messages["/sim/truth/pose"]]
    assert len(poses) >= 10
    first, last = poses[0].pose.position, poses[-1].pose.position
    assert math.hypot(last.x - first.x, last.y - first.y) > 0.05  # the driven robot moved
    rays = [pb_scene.SceneUpdate.FromString(d) for _t, d in cap.messages["/sim/sonar/rays"]]
    assert rays
    line = rays[-1].entities[0].lines[0]
    assert 2 <= len(line.points) <= 32 and len(line.points) % 2 == 0
    for start, end in zip(line.points[::2], line.points[1::2], strict=True):
        assert math.hypot(start.x - last.x, start.y - last.y) < 0.5  # rays start on the robot
        assert math.hypot(end.x - start.x, end.y - start.y) <= 5.0 + 1e-6
