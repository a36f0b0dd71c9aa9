"""A real ROS 2 client of `p2dx serve --ros2`, run by the tests in a process of its own.

    python tests/ros2/ros_client.py SCENARIO [ARGS...]     (ROS_DOMAIN_ID from the environment)

Each scenario prints JSON lines on stdout (``{"event": ...}``) and ends with
``{"event": "done"}``; a failure prints ``{"event": "error", "reason": ...}`` and exits 1.
Namespace: ``P2DX_ROS_NS`` (default /RosAria). Only rclpy and the message packages are used,
as a lab's own node would.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, Twist
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, Range
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool, Trigger

NS = os.environ.get("P2DX_ROS_NS", "/RosAria").rstrip("/")
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)


def emit(event: str, **fields: Any) -> None:
    print(json.dumps({"event": event, **fields}), flush=True)


def fail(reason: str) -> None:
    emit("error", reason=reason)
    raise SystemExit(1)


def spin_until(node: Node, pred: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        rclpy.spin_once(node, timeout_sec=0.02)
    return bool(pred())


def spin_for(node: Node, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)


def yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def pose(node: Node, seconds: str) -> None:
    got: list[list[float]] = []
    frames: set[tuple[str, str]] = set()
    covariance: list[float] = []

    def take(msg: Odometry) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        got.append([time.monotonic(), stamp, p.x, p.y, yaw(q), msg.twist.twist.linear.x,
                    msg.twist.twist.angular.z])
        frames.add((msg.header.frame_id, msg.child_frame_id))
        if not covariance:
            covariance.extend(float(c) for c in msg.pose.covariance)

    node.create_subscription(Odometry, f"{NS}/pose", take, 10)
    if not spin_until(node, lambda: bool(got), 20.0):
        fail("no pose within 20 s")
    emit("first_pose")
    got.clear()
    spin_for(node, float(seconds))
    emit("poses", samples=got, frames=sorted(frames), covariance=covariance)


def wait_subscribers(node: Node, pub: Any, what: str, timeout_s: float = 20.0) -> None:
    if not spin_until(node, lambda: pub.get_subscription_count() > 0, timeout_s):
        fail(f"no subscriber on {what} within {timeout_s} s")


def cmd_vel(node: Node, v: str, seconds: str, w: str = "0") -> None:
    pub = node.create_publisher(Twist, f"{NS}/cmd_vel", 10)
    wait_subscribers(node, pub, "cmd_vel")
    emit("matched")
    msg = Twist()
    msg.linear.x, msg.angular.z = float(v), float(w)
    end = time.monotonic() + float(seconds)
    n = 0
    while time.monotonic() < end:
        pub.publish(msg)
        n += 1
        spin_for(node, 0.1)
    emit("sent", count=n)
    stop = Twist()
    for _ in range(10):
        pub.publish(stop)
        spin_for(node, 0.1)


def stream(node: Node, v: str) -> None:
    pub = node.create_publisher(Twist, f"{NS}/cmd_vel", 10)
    wait_subscribers(node, pub, "cmd_vel")
    emit("streaming")
    msg = Twist()
    msg.linear.x = float(v)
    while True:  # until killed
        pub.publish(msg)
        spin_for(node, 0.1)


def call(node: Node, client: Any, request: Any, timeout_s: float = 20.0) -> Any:
    if not client.wait_for_service(timeout_sec=20.0):
        fail(f"service {client.srv_name} not found within 20 s")
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
    if not future.done():
        fail(f"no answer from {client.srv_name} within {timeout_s} s")
    return future.result()


def late_motors_state(timeout_s: float = 10.0) -> bool | None:
    """A subscriber that joins after the change: transient local gives it the last value."""
    late = rclpy.create_node(f"late_joiner_{time.monotonic_ns()}")
    values: list[bool] = []
    late.create_subscription(Bool, f"{NS}/motors_state", lambda m: values.append(m.data),
                             LATCHED)
    spin_until(late, lambda: bool(values), timeout_s)
    late.destroy_node()
    return values[-1] if values else None


def set_motors(node: Node, *values: str) -> None:
    client = node.create_client(SetBool, f"{NS}/set_motors")
    for text in values:
        req = SetBool.Request()
        req.data = text == "true"
        t0 = time.monotonic()
        res = call(node, client, req)
        emit("set_motors", data=req.data, success=bool(res.success), message=str(res.message),
             took_s=time.monotonic() - t0)
        if res.success:
            emit("late_motors_state", data=req.data, value=late_motors_state())


def cancel(node: Node) -> None:
    client = node.create_client(Trigger, f"{NS}/cancel_goal")
    res = call(node, client, Trigger.Request())
    emit("cancel_goal", success=bool(res.success), message=str(res.message))


def goal(node: Node, x: str, y: str, yaw_deg: str, frame: str = "odom",
         grid: str = "") -> None:
    """A /goal_pose; with ``grid`` also the first ``map`` the goal's sonar grid fills (its
    cells of 0.1 m, where the service's map has 0.05 m)."""
    grids: list[OccupancyGrid] = []
    node.create_subscription(OccupancyGrid, f"{NS}/map", lambda m: grids.append(m)
                             if abs(m.info.resolution - 0.1) < 1e-6 else None, LATCHED)
    pub = node.create_publisher(PoseStamped, "/goal_pose", 10)
    wait_subscribers(node, pub, "/goal_pose")
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.pose.position.x, msg.pose.position.y = float(x), float(y)
    half = math.radians(float(yaw_deg)) / 2.0
    msg.pose.orientation.z, msg.pose.orientation.w = math.sin(half), math.cos(half)
    pub.publish(msg)
    emit("goal_sent")
    spin_for(node, 1.0)  # let reliable delivery finish before the process ends
    if grid:
        if not spin_until(node, lambda: bool(grids), 20.0):
            fail("no sonar grid on map within 20 s of the goal")
        m = grids[-1]
        emit("grid", frame=m.header.frame_id, width=m.info.width, height=m.info.height,
             unknown=sum(1 for c in m.data if c == -1), occupied=sum(1 for c in m.data if c > 65),
             free=sum(1 for c in m.data if 0 <= c < 20), messages=len(grids),
             origin=[m.info.origin.position.x, m.info.origin.position.y])


def initialpose(node: Node, x: str, y: str, yaw_deg: str) -> None:
    """RViz's "2D Pose Estimate": /initialpose in map, its default covariance, then the first
    pose published near it (within 0.3 m)."""
    pub = node.create_publisher(PoseWithCovarianceStamped, "/initialpose", 10)
    wait_subscribers(node, pub, "/initialpose")
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = "map"
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(x), float(y)
    half = math.radians(float(yaw_deg)) / 2.0
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(half), math.cos(half)
    cov = [0.0] * 36
    cov[0] = cov[7] = 0.25
    cov[35] = 0.06853891909122467
    msg.pose.covariance = cov
    seen: list[Odometry] = []

    def take(odom: Odometry) -> None:
        p = odom.pose.pose.position
        if math.hypot(p.x - float(x), p.y - float(y)) < 0.3:
            seen.append(odom)

    node.create_subscription(Odometry, f"{NS}/pose", take, 10)
    pub.publish(msg)
    emit("initialpose_sent")
    if not spin_until(node, lambda: bool(seen), 15.0):
        fail("no pose near the initial pose within 15 s")
    p = seen[0].pose.pose.position
    emit("pose_there", x=p.x, y=p.y, cov_xx=seen[0].pose.covariance[0],
         cov_yaw=seen[0].pose.covariance[35])


def observe(node: Node, seconds: str) -> None:
    """One message of each published topic, the names the node shows, and its services."""
    firsts: dict[str, Any] = {}

    def keep(name: str, fn: Any) -> Any:
        def take(msg: Any) -> None:
            if name not in firsts:
                firsts[name] = fn(msg)
        return take

    node.create_subscription(DiagnosticArray, "/diagnostics", keep("diagnostics", lambda m: [
        {"name": s.name, "level": s.level[0] if isinstance(s.level, bytes) else int(s.level),
         "message": s.message} for s in m.status]), 10)
    node.create_subscription(Float64, f"{NS}/battery_voltage",
                             keep("battery_voltage", lambda m: m.data), 10)
    node.create_subscription(PointCloud2, f"{NS}/sonar_pointcloud2", keep(
        "sonar_pointcloud2", lambda m: {"frame": m.header.frame_id, "width": m.width,
                                        "point_step": m.point_step,
                                        "fields": [f.name for f in m.fields]}), 10)
    for i in (0, 3, 4):
        node.create_subscription(Range, f"{NS}/sonar/range_{i}", keep(f"range_{i}", lambda m: {
            "frame": m.header.frame_id, "range": m.range, "min": m.min_range,
            "max": m.max_range, "fov": m.field_of_view, "type": m.radiation_type}), 10)
    node.create_subscription(OccupancyGrid, f"{NS}/map", keep("map", lambda m: {
        "frame": m.header.frame_id, "width": m.info.width, "height": m.info.height,
        "resolution": m.info.resolution, "occupied": sum(1 for c in m.data if c == 100),
        "origin": [m.info.origin.position.x, m.info.origin.position.y]}), LATCHED)
    want = {"diagnostics", "battery_voltage", "sonar_pointcloud2", "range_0", "range_3",
            "range_4"}
    spin_until(node, lambda: want <= set(firsts), float(seconds))
    spin_for(node, 0.5)
    emit("observed", firsts=firsts,
         topics=sorted(n for n, _ in node.get_topic_names_and_types()),
         services=sorted(n for n, _ in node.get_service_names_and_types()))


SCENARIOS = {"pose": pose, "cmd_vel": cmd_vel, "stream": stream, "set_motors": set_motors,
             "cancel": cancel, "goal": goal, "observe": observe, "initialpose": initialpose}


def main() -> None:
    name, args = sys.argv[1], sys.argv[2:]
    rclpy.init()
    node = rclpy.create_node(f"p2dx_test_{name}_{os.getpid()}")
    try:
        SCENARIOS[name](node, *args)
        emit("done")
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
