"""ROS messages built from the service's records (units converted by :mod:`.units` only).

The message packages (nav_msgs, sensor_msgs, std_msgs, diagnostic_msgs, builtin_interfaces)
are imported inside the functions, so this module imports without the ``ros2`` extra. Every
function runs on the bridge's publishing thread, never on the service loop.

Stamps are host wall-clock seconds (``time.time()`` when the loop handed the record over),
which is what ROS's system clock is.
"""

from __future__ import annotations

import array
import math
import struct
from collections.abc import Sequence
from typing import Any

from fusion_runtime.records import HealthSample, StateSample
from fusion_runtime.ros2.occupancy import Grid
from fusion_runtime.ros2.units import (
    disc_echo_m,
    mm_to_m,
    odom_twist,
    pose_covariance_m,
    range_mm_to_m,
    yaw_to_quaternion,
)
from p2dx_bridge.params import SonarPose

__all__ = [
    "ODOM_FRAME",
    "BASE_FRAME",
    "MAP_FRAME",
    "POSE_COVARIANCE",
    "TWIST_COVARIANCE",
    "SONAR_FOV_RAD",
    "ros_time",
    "odometry",
    "sonar_cloud",
    "sonar_range",
    "diagnostics",
    "occupancy_grid",
    "sip_rate_level",
]

ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
MAP_FRAME = "map"

# Odometry's covariances (row-major 6x6, only the diagonal set): x, y, z, roll, pitch, yaw.
# Nominal values for dead reckoning, not an estimate (it drifts without bound; with
# localization on, its covariance is published instead). x, y: (0.1 m)^2; yaw: (0.17 rad,
# ~10 deg)^2; z, roll, pitch do not move on a planar robot, so a huge variance tells a
# filter to ignore them.
POSE_COVARIANCE = (0.01, 0.01, 1e6, 1e6, 1e6, 0.03)
# Twist (in base_link): vx (0.03 m/s)^2, vy 1e-3 (a differential drive does not slide, but
# a filter should not be told exactly 0), vz, wx, wy ignored, wz (0.05 rad/s)^2.
TWIST_COVARIANCE = (1e-3, 1e-3, 1e6, 1e6, 1e6, 3e-3)

SONAR_FOV_RAD = math.radians(30.0)  # a Polaroid 6500 disc's cone, as ARIA models it

_BATTERY_WARN_V = 11.75  # p2os's thresholds (the service's battery levels use the same)
_BATTERY_ERROR_V = 11.0


def _diagonal(values: Sequence[float]) -> list[float]:
    out = [0.0] * 36
    for i, v in enumerate(values):
        out[i * 7] = float(v)
    return out


_POSE_COV = _diagonal(POSE_COVARIANCE)
_TWIST_COV = _diagonal(TWIST_COVARIANCE)


def ros_time(stamp_s: float) -> Any:
    """builtin_interfaces/Time for ``stamp_s`` wall seconds."""
    from builtin_interfaces.msg import Time

    sec = math.floor(stamp_s)
    nsec = min(999_999_999, int(round((stamp_s - sec) * 1e9)))
    return Time(sec=int(sec), nanosec=nsec)


def odometry(s: StateSample, stamp_s: float) -> Any:
    """nav_msgs/Odometry: pose (m, quaternion) in ``odom`` (the service's frame: the odometry
    at the first connect, or the map's frame with ``--map``), twist (m/s, rad/s) in
    ``base_link``; the pose's covariance from localization (``pose_cov``) when it is on,
    else the nominal diagonal above."""
    from nav_msgs.msg import Odometry

    msg = Odometry()
    msg.header.stamp = ros_time(stamp_s)
    msg.header.frame_id = ODOM_FRAME
    msg.child_frame_id = BASE_FRAME
    pos = msg.pose.pose.position
    pos.x, pos.y = mm_to_m(s.x_mm), mm_to_m(s.y_mm)
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = yaw_to_quaternion(s.th_rad)
    # the localized pose's covariance when localization is on, else the nominal one
    msg.pose.covariance = pose_covariance_m(s.pose_cov) if len(s.pose_cov) == 4 else _POSE_COV
    v, w = odom_twist(s.v_mm_s, s.w_deg_s)
    msg.twist.twist.linear.x = v
    msg.twist.twist.angular.z = w
    msg.twist.covariance = _TWIST_COV
    return msg


_XYZ = struct.Struct("<fff")


def sonar_cloud(s: StateSample, discs: Sequence[SonarPose], stamp_s: float) -> Any:
    """sensor_msgs/PointCloud2 in ``base_link``: one point (x, y, z float32, m) per disc whose
    latest reading is an echo (discs with no echo or never read are left out)."""
    from sensor_msgs.msg import PointCloud2, PointField

    data = bytearray()
    n = 0
    for disc, mm in zip(discs, s.sonar_mm, strict=False):
        p = disc_echo_m(disc.x_mm, disc.y_mm, disc.th_deg, mm)
        if p is not None:
            data += _XYZ.pack(p[0], p[1], 0.0)
            n += 1
    msg = PointCloud2()
    msg.header.stamp = ros_time(stamp_s)
    msg.header.frame_id = BASE_FRAME
    msg.height = 1
    msg.width = n
    msg.fields = [PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, name in enumerate("xyz")]
    msg.is_bigendian = False
    msg.point_step = _XYZ.size
    msg.row_step = _XYZ.size * n
    msg.data = bytes(data)
    msg.is_dense = True
    return msg


def sonar_range(disc: int, range_mm: float, stamp_s: float, min_range_mm: float,
                max_range_mm: float) -> Any | None:
    """sensor_msgs/Range of disc ``disc`` in frame ``sonar_<disc>`` (m); ``+inf`` for no echo
    (REP-117); None when the disc was never read."""
    from sensor_msgs.msg import Range

    value = range_mm_to_m(range_mm)
    if value is None:
        return None
    msg = Range()
    msg.header.stamp = ros_time(stamp_s)
    msg.header.frame_id = f"sonar_{disc}"
    msg.radiation_type = Range.ULTRASOUND
    msg.field_of_view = SONAR_FOV_RAD
    msg.min_range = mm_to_m(min_range_mm)
    msg.max_range = mm_to_m(max_range_mm)
    msg.range = value
    return msg


def sip_rate_level(rate_hz: float, link: str) -> int:
    """0 OK, 1 WARN, 2 ERROR for the SIP rate: ARCOS sends 10 per second; below 8 Hz or
    above 12 Hz is a warning, none (or no link) an error."""
    if link != "connected" or not rate_hz > 0.0:
        return 2
    return 0 if 8.0 <= rate_hz <= 12.0 else 1


def _status(name: str, level: int, message: str, hardware_id: str,
            values: dict[str, Any]) -> Any:
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    st = DiagnosticStatus()
    st.level = bytes([level])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=k, value=_text(v)) for k, v in values.items()]
    return st


def _text(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def diagnostics(h: HealthSample, stall: tuple[bool, bool], stamp_s: float, node: str,
                robot: str) -> Any:
    """diagnostic_msgs/DiagnosticArray from one health sample: link, SIP rate, battery (p2os's
    thresholds: error below 11.0 V, warning below 11.75 V), wheel stall (an error, as in
    p2os; ``stall`` the latest state's left and right flags) and the loop's timing."""
    from diagnostic_msgs.msg import DiagnosticArray

    ok, warn, error, stale = 0, 1, 2, 3
    up = h.link == "connected"
    link = _status(f"{node}: link", ok if up else error,
                   "connected" if up else f"{h.link}: {h.last_error or 'not connected'}", robot,
                   {"link": h.link, "link_tries": h.link_tries, "reconnects": h.reconnects,
                    "next_try_s": h.next_try_s, "unobserved_mm": h.unobserved_mm,
                    "last_error": h.last_error})
    rate_level = sip_rate_level(h.sip_rate_hz, h.link)
    rate = _status(f"{node}: SIP rate", rate_level, f"{h.sip_rate_hz:.1f} Hz", robot,
                   {"sip_rate_hz": h.sip_rate_hz, "checksum_errors": h.checksum_errors,
                    "resyncs": h.resyncs, "skipped_bytes": h.skipped_bytes})
    level = {"ok": ok, "warning": warn, "error": error}.get(h.battery, stale)
    volts = f"{h.battery_v:.2f} V" if math.isfinite(h.battery_v) else "no reading"
    battery = _status(f"{node}: battery", level, f"{h.battery}: {volts}", robot,
                      {"voltage_v": h.battery_v, "warning_below_v": _BATTERY_WARN_V,
                       "error_below_v": _BATTERY_ERROR_V})
    stalled = [side for side, flag in zip(("left", "right"), stall, strict=True) if flag]
    wheels = _status(f"{node}: wheels", error if stalled else (ok if up else stale),
                     f"stalled: {' and '.join(stalled)}" if stalled else
                     ("no stall" if up else "no link"), robot,
                     {"stall_left": stall[0], "stall_right": stall[1], "stalls": h.stalls,
                      "motors": h.motors})
    late = h.cycle_p99_us > 100_000.0  # a cycle longer than a SIP period
    loop = _status(f"{node}: loop", warn if late else ok,
                   f"mode {h.mode}; cycle p99 {h.cycle_p99_us / 1000.0:.1f} ms", robot,
                   {"mode": h.mode, "cycles": h.cycles, "cycle_p50_us": h.cycle_p50_us,
                    "cycle_p99_us": h.cycle_p99_us, "late_cycles": h.late_cycles,
                    "telemetry_dropped": h.telemetry_dropped, "ros_dropped": h.ros_dropped,
                    "rejected_inputs": h.rejected_inputs})
    msg = DiagnosticArray()
    msg.header.stamp = ros_time(stamp_s)
    msg.status = [link, rate, battery, wheels, loop]
    return msg


def occupancy_grid(grid: Grid, stamp_s: float, frame_id: str = MAP_FRAME) -> Any:
    """nav_msgs/OccupancyGrid in ``frame_id`` (resolution m/cell, origin m)."""
    from nav_msgs.msg import OccupancyGrid

    msg = OccupancyGrid()
    msg.header.stamp = ros_time(stamp_s)
    msg.header.frame_id = frame_id
    msg.info.map_load_time = ros_time(stamp_s)
    msg.info.resolution = float(mm_to_m(grid.resolution_mm))
    msg.info.width = grid.width
    msg.info.height = grid.height
    msg.info.origin.position.x = mm_to_m(grid.origin_mm[0])
    msg.info.origin.position.y = mm_to_m(grid.origin_mm[1])
    msg.info.origin.orientation.w = 1.0
    msg.data = array.array("b", grid.cells.tobytes())
    return msg
