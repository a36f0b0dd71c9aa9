"""A run folder as a ROS 2 bag, with RosAria's topic names and standard message types, written
with the pure-Python ``rosbags`` package (CDR, no ROS installation needed).

Topics (``NS`` is the namespace, ``/RosAria`` by default, as the RosAria node publishes them):

    NS/pose               nav_msgs/msg/Odometry      odometry pose (odom frame) and velocities
    NS/sonar_pointcloud2  sensor_msgs/msg/PointCloud2 the fresh echoes of each SIP (base_link)
    NS/cmd_vel            geometry_msgs/msg/Twist    the VEL / RVEL actually sent each cycle
    NS/motors_state       std_msgs/msg/Bool          motors enabled
    NS/battery_voltage    std_msgs/msg/Float64       battery (V)
    /tf                   tf2_msgs/msg/TFMessage     map -> odom -> base_link

Message types come from the ROS 2 Jazzy type store (``Stores.ROS2_JAZZY``); the bag is
rosbag2 format version 8 with the mcap storage plugin by default (Jazzy's default; sqlite3 on
request). Stamps are the run's clock (simulated time in a lockstep demo). The ``rosbags``
package is the ``ros`` extra and is imported only when a bag is written.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fusion_runtime.report.jsonl import Row, read_jsonl

__all__ = ["BagSummary", "RosbagError", "ROS_EXTRA_HINT", "TYPESTORE", "TOPIC_TYPES",
           "export_rosbag2", "odom_pose"]

ROS_EXTRA_HINT = "pip install 'p2dx-fusion[ros]' (the ros extra: rosbags)"
TYPESTORE = "ROS2_JAZZY"

#: topic (relative to the namespace, or absolute) -> ROS 2 message type
TOPIC_TYPES = {
    "pose": "nav_msgs/msg/Odometry",
    "sonar_pointcloud2": "sensor_msgs/msg/PointCloud2",
    "cmd_vel": "geometry_msgs/msg/Twist",
    "motors_state": "std_msgs/msg/Bool",
    "battery_voltage": "std_msgs/msg/Float64",
    "/tf": "tf2_msgs/msg/TFMessage",
}


class RosbagError(ValueError):
    """The bag cannot be written (no rosbags, destination exists, not a run folder)."""


@dataclass(frozen=True, slots=True)
class BagSummary:
    """What was written: the bag folder, the type store and messages per topic."""

    path: Path
    typestore: str
    storage: str
    counts: dict[str, int]


def odom_pose(origin: Sequence[float], x_mm: float, y_mm: float,
              th_rad: float) -> tuple[float, float, float]:
    """A world pose (mm, mm, rad) in the odometry frame whose world pose is ``origin``."""
    x0, y0, th0 = origin
    dx, dy = x_mm - x0, y_mm - y0
    c, s = math.cos(th0), math.sin(th0)
    rel = th_rad - th0
    return c * dx + s * dy, -s * dx + c * dy, math.atan2(math.sin(rel), math.cos(rel))


def _topic(namespace: str, name: str) -> str:
    if name.startswith("/"):
        return name
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name}"


class _Builder:
    """ROS message objects from run rows, for one type store."""

    def __init__(self, store: Any) -> None:
        t = store.types
        self.Time = t["builtin_interfaces/msg/Time"]
        self.Header = t["std_msgs/msg/Header"]
        self.Odometry = t["nav_msgs/msg/Odometry"]
        self.PoseWithCovariance = t["geometry_msgs/msg/PoseWithCovariance"]
        self.TwistWithCovariance = t["geometry_msgs/msg/TwistWithCovariance"]
        self.Pose = t["geometry_msgs/msg/Pose"]
        self.Point = t["geometry_msgs/msg/Point"]
        self.Quaternion = t["geometry_msgs/msg/Quaternion"]
        self.Twist = t["geometry_msgs/msg/Twist"]
        self.Vector3 = t["geometry_msgs/msg/Vector3"]
        self.Transform = t["geometry_msgs/msg/Transform"]
        self.TransformStamped = t["geometry_msgs/msg/TransformStamped"]
        self.TFMessage = t["tf2_msgs/msg/TFMessage"]
        self.PointCloud2 = t["sensor_msgs/msg/PointCloud2"]
        self.PointField = t["sensor_msgs/msg/PointField"]
        self.Bool = t["std_msgs/msg/Bool"]
        self.Float64 = t["std_msgs/msg/Float64"]

    def header(self, ns: int, frame: str) -> Any:
        return self.Header(stamp=self.Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                           frame_id=frame)

    def quat(self, th: float) -> Any:
        return self.Quaternion(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2))

    def twist(self, v_mm_s: float, w_deg_s: float) -> Any:
        return self.Twist(linear=self.Vector3(x=v_mm_s / 1000.0, y=0.0, z=0.0),
                          angular=self.Vector3(x=0.0, y=0.0, z=math.radians(w_deg_s)))

    def odometry(self, ns: int, pose: tuple[float, float, float], v: float, w: float) -> Any:
        import numpy as np

        zero = np.zeros(36, dtype=np.float64)
        p = self.Pose(position=self.Point(x=pose[0] / 1000.0, y=pose[1] / 1000.0, z=0.0),
                      orientation=self.quat(pose[2]))
        return self.Odometry(header=self.header(ns, "odom"), child_frame_id="base_link",
                             pose=self.PoseWithCovariance(pose=p, covariance=zero),
                             twist=self.TwistWithCovariance(twist=self.twist(v, w),
                                                            covariance=zero.copy()))

    def transform(self, ns: int, parent: str, child: str, pose: tuple[float, float, float]) -> Any:
        tr = self.Transform(translation=self.Vector3(x=pose[0] / 1000.0, y=pose[1] / 1000.0, z=0.0),
                            rotation=self.quat(pose[2]))
        return self.TransformStamped(header=self.header(ns, parent), child_frame_id=child,
                                     transform=tr)

    def cloud(self, ns: int, points: list[tuple[float, float, float]]) -> Any:
        import numpy as np

        f32 = 7  # sensor_msgs/PointField FLOAT32
        fields = [self.PointField(name=n, offset=4 * i, datatype=f32, count=1)
                  for i, n in enumerate("xyz")]
        data = np.frombuffer(b"".join(struct.pack("<fff", *p) for p in points), dtype=np.uint8)
        return self.PointCloud2(header=self.header(ns, "base_link"), height=1, width=len(points),
                                fields=fields, is_bigendian=False, point_step=12,
                                row_step=12 * len(points), data=data, is_dense=True)


def _ns(t: float) -> int:
    return max(0, int(round(float(t) * 1e9)))


def _echo_points(sonar_mm: Sequence[float | None],
                 poses: Sequence[Sequence[float]]) -> list[tuple[float, float, float]]:
    pts = []
    for (sx, sy, sth), r in zip(poses, sonar_mm, strict=False):
        if r is None or not math.isfinite(r):
            continue
        a = math.radians(sth)
        pts.append(((sx + r * math.cos(a)) / 1000.0, (sy + r * math.sin(a)) / 1000.0, 0.0))
    return pts


def export_rosbag2(run_dir: Path, dest: Path, *, namespace: str = "/RosAria",
                   storage: str = "mcap") -> BagSummary:
    """Write the run folder ``run_dir`` as a ROS 2 bag folder ``dest`` (must not exist).

    Raises RosbagError when rosbags is missing, ``dest`` exists or the folder has no states.
    """
    try:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise RosbagError(f"--rosbag2 needs rosbags: {ROS_EXTRA_HINT} ({exc})") from None
    run_dir, dest = Path(run_dir), Path(dest)
    if dest.exists():
        raise RosbagError(f"--rosbag2: {dest} exists already; give a new folder")
    if storage not in ("mcap", "sqlite3"):
        raise RosbagError(f"--rosbag2-storage: expected mcap or sqlite3, got {storage!r}")
    if not (run_dir / "states.jsonl").is_file():
        raise RosbagError(f"{run_dir}: not a run folder (no states.jsonl)")
    info: dict[str, Any] = {}
    if (run_dir / "run.json").is_file():
        info = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))
    origin = _origin(info)
    sonar_poses = info.get("sonar_poses") or []
    states = read_jsonl(run_dir / "states.jsonl")
    commands = _commands(run_dir)
    store = get_typestore(getattr(Stores, TYPESTORE))
    b = _Builder(store)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    counts = {(_topic(namespace, k)): 0 for k in TOPIC_TYPES}
    writer = Writer(dest, version=8, storage_plugin=plugin)
    writer.open()
    try:
        conns = {name: writer.add_connection(_topic(namespace, name), msgtype, typestore=store)
                 for name, msgtype in TOPIC_TYPES.items()}

        def put(name: str, ns: int, msg: Any) -> None:
            writer.write(conns[name], ns, store.serialize_cdr(msg, TOPIC_TYPES[name]))
            counts[_topic(namespace, name)] += 1

        for s in states:
            ns = _ns(s["t"])
            pose = odom_pose(origin, s["x_mm"], s["y_mm"], s["th_rad"])
            put("pose", ns, b.odometry(ns, pose, s["v_mm_s"], s["w_deg_s"]))
            put("/tf", ns, b.TFMessage(transforms=[
                b.transform(ns, "map", "odom", (origin[0], origin[1], origin[2])),
                b.transform(ns, "odom", "base_link", pose)]))
            if sonar_poses:
                put("sonar_pointcloud2", ns, b.cloud(ns, _echo_points(s["sonar_mm"], sonar_poses)))
            put("motors_state", ns, b.Bool(data=bool(s["motors_enabled"])))
            put("battery_voltage", ns, b.Float64(data=float(s["battery_v"])))
        for c in commands:
            put("cmd_vel", _ns(c["t"]), b.twist(c["vel_mm_s"], c["rvel_deg_s"]))
    finally:
        writer.close()
    return BagSummary(dest, f"rosbags.typesys.Stores.{TYPESTORE}", storage, counts)


def _origin(info: dict[str, Any]) -> tuple[float, float, float]:
    """World pose of the odometry origin (mm, mm, rad): a demo's start, else the world origin."""
    start = info.get("start")
    if isinstance(start, list) and len(start) == 3:
        return float(start[0]), float(start[1]), math.radians(float(start[2]))
    return 0.0, 0.0, 0.0


def _commands(run_dir: Path) -> list[Row]:
    """The commands sent; the fused outputs of the cycles when no commands file was kept."""
    path = run_dir / "commands.jsonl"
    if path.is_file():
        rows = read_jsonl(path)
        if rows:
            return rows
    return [{"t": c["t"], "vel_mm_s": c["fused_v_mm_s"], "rvel_deg_s": c["fused_w_deg_s"]}
            for c in read_jsonl(run_dir / "cycles.jsonl")] if (run_dir / "cycles.jsonl").is_file() else []
