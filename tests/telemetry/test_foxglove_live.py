"""The live Foxglove view of a real `p2dx demo --foxglove`, seen by a WebSocket client speaking
the Foxglove protocol and decoding with the published Foxglove protobuf schemas."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from p2dx_maps.worlds import load_world
from tests.support.emulated import free_port

pytest.importorskip("foxglove")
pytest.importorskip("websockets")
pb_pose = pytest.importorskip("foxglove_schemas_protobuf.PoseInFrame_pb2")
pb_scene = pytest.importorskip("foxglove_schemas_protobuf.SceneUpdate_pb2")
pb_tf = pytest.importorskip("foxglove_schemas_protobuf.FrameTransforms_pb2")
pb_cloud = pytest.importorskip("foxglove_schemas_protobuf.PointCloud_pb2")

from tests.support.foxglove_ws import capture  # noqa: E402

WANTED = {"/map", "/pose", "/goal", "/tf", "/sonar", "/truth/pose", "/fusion/fused",
          "/fusion/controllers/goal"}


@pytest.fixture(scope="module")
def live_demo(tmp_path_factory: pytest.TempPathFactory):
    port = free_port()
    out = tmp_path_factory.mktemp("demo")
    proc = subprocess.Popen(
        [sys.executable, "-m", "fusion_runtime.cli", "demo", "--quiet", "--no-telemetry",
         "--out", str(out / "run"), "--foxglove", f"127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        cap = capture(f"ws://127.0.0.1:{port}", WANTED, duration_s=120.0, connect_timeout_s=60.0)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr
    return cap


def test_channels_are_advertised_with_well_known_schemas(live_demo) -> None:
    ch = live_demo.channels
    assert live_demo.subprotocol is not None
    expect = {"/map": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms",
              "/pose": "foxglove.PoseInFrame", "/path": "foxglove.PosesInFrame",
              "/sonar": "foxglove.PointCloud", "/goal": "foxglove.PoseInFrame",
              "/truth/pose": "foxglove.PoseInFrame"}
    for topic, schema in expect.items():
        assert ch[topic]["schemaName"] == schema
        assert ch[topic]["encoding"] == "protobuf"
    assert ch["/fusion/fused"]["encoding"] == "json"
    assert {f"/fusion/controllers/{n}" for n in ("corridor", "goal", "avoid", "wall")} <= set(ch)


def test_late_joiner_gets_the_walls_of_the_world(live_demo) -> None:
    msgs = live_demo.messages["/map"]
    assert msgs, "the map was not sent to a client that subscribed after the start"
    update = pb_scene.SceneUpdate()
    update.ParseFromString(msgs[0][1])
    entities = {e.id: e for e in update.entities}
    world = load_world("office")
    for ident, segments in (("walls", world.walls), ("boxes", world.obstacles)):
        pts = [(p.x, p.y) for line in entities[ident].lines for p in line.points]
        got = np.array(pts).reshape(-1, 4)
        assert entities[ident].frame_id == "map"
        np.testing.assert_allclose(got, segments / 1000.0, atol=1e-6)


def test_pose_moves_toward_the_goal(live_demo) -> None:
    poses = []
    for _ts, data in live_demo.messages["/pose"]:
        m = pb_pose.PoseInFrame()
        m.ParseFromString(data)
        assert m.frame_id == "map"
        poses.append((m.pose.position.x, m.pose.position.y))
    goal = pb_pose.PoseInFrame()
    goal.ParseFromString(live_demo.messages["/goal"][-1][1])
    gx, gy = goal.pose.position.x, goal.pose.position.y
    world = load_world("office")
    assert world.goal is not None
    assert math.isclose(gx, world.goal[0] / 1000, abs_tol=1e-6)
    assert math.isclose(gy, world.goal[1] / 1000, abs_tol=1e-6)
    assert len(poses) >= 20
    first = math.hypot(gx - poses[0][0], gy - poses[0][1])
    last = math.hypot(gx - poses[-1][0], gy - poses[-1][1])
    assert last < 0.3 and last < first - 0.5, (first, last)
    truth = pb_pose.PoseInFrame()
    truth.ParseFromString(live_demo.messages["/truth/pose"][-1][1])
    assert math.hypot(truth.pose.position.x - poses[-1][0], truth.pose.position.y - poses[-1][1]) < 0.2


def test_transforms_sonar_and_plot_channels_decode(live_demo) -> None:
    tf = pb_tf.FrameTransforms()
    tf.ParseFromString(live_demo.messages["/tf"][-1][1])
    assert [(t.parent_frame_id, t.child_frame_id) for t in tf.transforms] == [
        ("map", "odom"), ("odom", "base_link")]
    clouds = [pb_cloud.PointCloud.FromString(d) for _ts, d in live_demo.messages["/sonar"]]
    assert all(c.frame_id == "base_link" and c.point_stride == 12 for c in clouds)
    assert sum(len(c.data) // 12 for c in clouds) > 0
    fused = [json.loads(d) for _ts, d in live_demo.messages["/fusion/fused"]]
    assert all({"v_mm_s", "w_deg_s", "total_energy"} <= set(f) for f in fused)
    goal_ctl = json.loads(live_demo.messages["/fusion/controllers/goal"][-1][1])
    assert {"energy", "covariance_v", "covariance_w", "v_mm_s", "w_deg_s"} <= set(goal_ctl)
