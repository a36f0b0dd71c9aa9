"""`p2dx report RUN --rosbag2 DIR`: a run folder (or its .mcap) as a ROS 2 bag with RosAria's
names and standard types, read back with the rosbags reader."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from fusion_runtime.report.jsonl import read_jsonl
from fusion_runtime.report.rosbag import odom_pose

pytest.importorskip("rosbags")

from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

TYPES = {
    "/robot1/pose": "nav_msgs/msg/Odometry",
    "/robot1/sonar_pointcloud2": "sensor_msgs/msg/PointCloud2",
    "/robot1/cmd_vel": "geometry_msgs/msg/Twist",
    "/robot1/motors_state": "std_msgs/msg/Bool",
    "/robot1/battery_voltage": "std_msgs/msg/Float64",
    "/tf": "tf2_msgs/msg/TFMessage",
}


def _p2dx(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fusion_runtime.cli", *args],
                          capture_output=True, text=True, timeout=180)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("bag")
    res = _p2dx("demo", "--quiet", "--no-telemetry", "--out", str(tmp / "run"),
                "--record", str(tmp / "run.mcap"))
    assert res.returncode == 0, res.stderr
    return tmp / "run", tmp / "run.mcap"


def _read(bag: Path) -> tuple[dict[str, str], dict[str, int], dict[str, list[object]]]:
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
        msgs: dict[str, list[object]] = {}
        for conn, _ts, raw in reader.messages():
            msgs.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    return types, counts, msgs


@pytest.mark.parametrize("source", ["folder", "mcap"])
def test_bag_has_rosaria_topics_types_counts_and_the_runs_poses(run: tuple[Path, Path],
                                                                tmp_path: Path, source: str) -> None:
    folder, rec = run
    src = folder if source == "folder" else rec
    extra = ["--out", str(tmp_path / "rebuilt")] if source == "mcap" else []
    bag = tmp_path / "bag"
    res = _p2dx("report", str(src), *extra, "--rosbag2", str(bag), "--rosbag2-namespace", "robot1")
    assert res.returncode == 0, res.stderr
    assert "ROS2_JAZZY" in res.stdout
    types, counts, msgs = _read(bag)
    assert types == TYPES
    states = read_jsonl(folder / "states.jsonl")
    commands = read_jsonl(folder / "commands.jsonl")
    for topic in TYPES:
        want = len(commands) if topic.endswith("cmd_vel") else len(states)
        assert counts[topic] == want == len(msgs[topic]), topic
    start = json.loads((folder / "run.json").read_text())["start"]
    origin = (start[0], start[1], math.radians(start[2])) if source == "folder" else (0.0, 0.0, 0.0)
    for state, odo in ((states[0], msgs["/robot1/pose"][0]), (states[-1], msgs["/robot1/pose"][-1])):
        x, y, th = odom_pose(origin, state["x_mm"], state["y_mm"], state["th_rad"])
        p = odo.pose.pose  # type: ignore[attr-defined]
        assert odo.header.frame_id == "odom" and odo.child_frame_id == "base_link"  # type: ignore[attr-defined]
        assert p.position.x == pytest.approx(x / 1000, abs=1e-9)
        assert p.position.y == pytest.approx(y / 1000, abs=1e-9)
        assert 2 * math.atan2(p.orientation.z, p.orientation.w) == pytest.approx(th, abs=1e-9)
        stamp = odo.header.stamp  # type: ignore[attr-defined]
        assert stamp.sec + stamp.nanosec / 1e9 == pytest.approx(state["t"], abs=1e-6)
    last_cmd = msgs["/robot1/cmd_vel"][-1]
    assert last_cmd.linear.x == pytest.approx(commands[-1]["vel_mm_s"] / 1000)  # type: ignore[attr-defined]
    assert msgs["/robot1/battery_voltage"][0].data == pytest.approx(states[0]["battery_v"])  # type: ignore[attr-defined]
    assert msgs["/robot1/motors_state"][0].data is bool(states[0]["motors_enabled"])  # type: ignore[attr-defined]
    tf = msgs["/tf"][-1]
    assert [(t.header.frame_id, t.child_frame_id) for t in tf.transforms] == [  # type: ignore[attr-defined]
        ("map", "odom"), ("odom", "base_link")]
    clouds = msgs["/robot1/sonar_pointcloud2"]
    assert sum(c.width for c in clouds) > 0  # type: ignore[attr-defined]
    assert all(c.point_step == 12 and len(c.data) == 12 * c.width for c in clouds)  # type: ignore[attr-defined]


def test_existing_destination_is_a_usage_error(run: tuple[Path, Path], tmp_path: Path) -> None:
    folder, _ = run
    res = _p2dx("report", str(folder), "--rosbag2", str(tmp_path))
    assert res.returncode == 2
    assert "exists already" in res.stderr
