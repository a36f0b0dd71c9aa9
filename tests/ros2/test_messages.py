"""The ros2 extra is there (these tests fail, never skip, without it); the messages built from
the service's records; the loop side of the bridge never blocks; ``--ros2`` without rclpy
exits 2 naming the extra, and the room imports without rclpy."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from fusion_runtime.records import HealthSample, StateSample
from fusion_runtime.ros2 import messages
from fusion_runtime.ros2.bridge import RosBridge
from p2dx_bridge.params import params_for

ROOT = Path(__file__).resolve().parents[2]
_BLOCK = ("rclpy", "nav_msgs", "sensor_msgs", "std_msgs", "std_srvs", "geometry_msgs",
          "diagnostic_msgs", "builtin_interfaces")


def test_the_ros2_extra_is_installed() -> None:
    # deliberately an import, not importorskip: the ROS 2 tests must fail without the extra
    import rclpy  # noqa: F401
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: F401
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, Twist  # noqa: F401
    from nav_msgs.msg import OccupancyGrid, Odometry  # noqa: F401
    from sensor_msgs.msg import PointCloud2, Range  # noqa: F401
    from std_srvs.srv import Empty, SetBool, Trigger  # noqa: F401


def _state(**kw: object) -> StateSample:
    base: dict[str, object] = dict(
        t=1.0, x_mm=1500.0, y_mm=-250.0, th_rad=math.pi / 2, v_mm_s=300.0, w_deg_s=-45.0,
        left_mm_s=300.0, right_mm_s=300.0, battery_v=12.5, stall_left=False,
        stall_right=False, motors_enabled=True,
        sonar_mm=(1000.0, math.inf, math.nan) + (math.nan,) * 13, mode="teleop",
        frame="odometry")
    base.update(kw)
    return StateSample(**base)  # type: ignore[arg-type]


def _health(**kw: object) -> HealthSample:
    base: dict[str, object] = dict(
        t=1.0, link="connected", sip_rate_hz=10.0, checksum_errors=0, resyncs=0,
        skipped_bytes=0, cycle_p50_us=300.0, cycle_p99_us=900.0, late_cycles=0, cycles=10,
        telemetry_dropped=0, rejected_inputs=0, mode="idle", battery_v=12.5, battery="ok")
    base.update(kw)
    return HealthSample(**base)  # type: ignore[arg-type]


def test_odometry_in_si_and_rep103() -> None:
    msg = messages.odometry(_state(), 1700000000.25)
    assert msg.header.frame_id == "odom" and msg.child_frame_id == "base_link"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1700000000, 250000000)
    assert msg.pose.pose.position.x == pytest.approx(1.5)
    assert msg.pose.pose.position.y == pytest.approx(-0.25)
    q = msg.pose.pose.orientation
    assert (q.z, q.w) == pytest.approx((math.sin(math.pi / 4), math.cos(math.pi / 4)))
    assert msg.twist.twist.linear.x == pytest.approx(0.3)
    assert msg.twist.twist.angular.z == pytest.approx(math.radians(-45.0))
    cov = list(msg.pose.covariance)
    assert [cov[i * 7] for i in range(6)] == list(messages.POSE_COVARIANCE)
    assert sum(abs(c) for i, c in enumerate(cov) if i % 7) == 0.0  # diagonal only


def test_sonar_cloud_and_ranges() -> None:
    discs = params_for("p2dx").sonar_poses
    cloud = messages.sonar_cloud(_state(), discs, 1.0)
    assert cloud.header.frame_id == "base_link"
    assert cloud.width == 1 and cloud.point_step == 12 and cloud.is_dense
    x, y, z = struct.unpack("<fff", bytes(cloud.data))
    d = discs[0]  # (69, 136) mm at 90 deg: the echo 1 m to its left
    assert (x, y, z) == pytest.approx((d.x_mm / 1000.0, d.y_mm / 1000.0 + 1.0, 0.0), abs=1e-6)
    r0 = messages.sonar_range(0, 1000.0, 1.0, 100.0, 5000.0)
    assert r0.header.frame_id == "sonar_0" and r0.range == pytest.approx(1.0)
    assert r0.radiation_type == 0 and r0.field_of_view == pytest.approx(math.radians(30.0))
    assert (r0.min_range, r0.max_range) == pytest.approx((0.1, 5.0))
    assert messages.sonar_range(1, math.inf, 1.0, 100.0, 5000.0).range == math.inf
    assert messages.sonar_range(2, math.nan, 1.0, 100.0, 5000.0) is None


@pytest.mark.parametrize(("volts", "level", "want"), [(12.5, "ok", 0), (11.5, "warning", 1),
                                                       (10.8, "error", 2),
                                                       (math.nan, "unknown", 3)])
def test_diagnostics_battery_levels(volts: float, level: str, want: int) -> None:
    arr = messages.diagnostics(_health(battery_v=volts, battery=level), (False, False), 1.0,
                               "p2dx", "p2dx")
    by_name = {s.name: s for s in arr.status}
    assert set(by_name) == {"p2dx: link", "p2dx: SIP rate", "p2dx: battery", "p2dx: wheels",
                            "p2dx: loop"}
    assert by_name["p2dx: battery"].level == bytes([want])
    assert by_name["p2dx: link"].level == b"\x00"


def test_diagnostics_stall_link_and_rate() -> None:
    arr = messages.diagnostics(_health(link="lost", sip_rate_hz=0.0, last_error="no SIP"),
                               (True, False), 1.0, "p2dx", "p2dx")
    by_name = {s.name: s for s in arr.status}
    assert by_name["p2dx: link"].level == b"\x02" and "no SIP" in by_name["p2dx: link"].message
    assert by_name["p2dx: SIP rate"].level == b"\x02"
    assert by_name["p2dx: wheels"].level == b"\x02"
    assert "left" in by_name["p2dx: wheels"].message
    assert messages.sip_rate_level(6.0, "connected") == 1


def test_the_loop_side_never_blocks_and_counts_drops() -> None:
    bridge = RosBridge("p2dx", params_for("p2dx").sonar_poses, queue_size=4)
    s = _state()
    t0 = time.perf_counter()
    for _ in range(1000):  # nobody drains the queue (the node is not started)
        bridge.on_state(s)
    took = time.perf_counter() - t0
    assert bridge.dropped == 996
    assert took < 0.5, took
    bridge.close()


_NO_ROS = textwrap.dedent("""
    import sys
    for name in {block!r}:
        sys.modules[name] = None  # import fails as if the extra were not installed
    {body}
""")


def _run_without_ros(body: str) -> subprocess.CompletedProcess[str]:
    code = _NO_ROS.format(block=_BLOCK, body=textwrap.dedent(body))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, cwd=ROOT)


def test_serve_ros2_without_rclpy_exits_2_naming_the_extra(tmp_path: Path) -> None:
    done = _run_without_ros(f"""
        from fusion_runtime.cli.main import main
        sys.exit(main(["serve", "--port", {str(tmp_path / 'nothing')!r}, "--ros2",
                       "--no-telemetry"]))
    """)
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "pip install 'p2dx-fusion[ros2]'" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


def test_the_room_imports_without_rclpy() -> None:
    done = _run_without_ros("""
        import importlib, pkgutil
        import fusion_runtime.ros2 as room
        for mod in pkgutil.iter_modules(room.__path__):
            importlib.import_module(f"fusion_runtime.ros2.{mod.name}")
        import fusion_runtime.cli.main, fusion_runtime.cli.serve
        from fusion_runtime.ros2.available import rclpy_available
        assert not rclpy_available()
        print("ok")
    """)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


@pytest.mark.parametrize(("args", "message"), [
    (["--ros-domain", "3"], "need --ros2"),
    (["--ros2", "--ros-domain", "300"], "0..232"),
    (["--ros2", "--ros-namespace", "RosAria"], "namespace"),
    (["--ros2", "--ros-namespace", "/1bad"], "namespace"),
])
def test_bad_ros_options_exit_2(tmp_path: Path, args: list[str], message: str) -> None:
    p2dx = str(Path(sys.executable).with_name("p2dx"))
    done = subprocess.run([p2dx, "serve", "--port", str(tmp_path / "nothing"),
                           "--no-telemetry", *args], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert message in done.stderr, done.stderr
