"""The only place where the project's units meet ROS's.

Inside the project: positions mm, headings rad (poses) or deg (sonar discs), linear speed
mm/s, angular speed deg/s, sonar ranges mm with ``inf`` = no echo and ``nan`` = no reading.
On the ROS side (REP-103): metres, radians, m/s, rad/s, x forward, y left, z up, yaw
counter-clockwise; ranges in metres with REP-117's ``+inf`` for "nothing within range".

Pure Python (no rclpy, no numpy), so the conversions are tested without ROS.
"""

from __future__ import annotations

import math

__all__ = [
    "mm_to_m",
    "m_to_mm",
    "deg_s_to_rad_s",
    "rad_s_to_deg_s",
    "yaw_to_quaternion",
    "quaternion_to_yaw",
    "range_mm_to_m",
    "twist_to_cmd_vel",
    "odom_twist",
    "disc_echo_m",
    "pose_covariance_m",
    "pose_spread_mm",
]

# a planar pose says nothing of z, roll and pitch: their variance (m^2, rad^2) tells a
# filter to ignore them
_UNKNOWN_VARIANCE = 1e6


def mm_to_m(mm: float) -> float:
    """Millimetres to metres (nan and inf pass through)."""
    return mm / 1000.0


def m_to_mm(m: float) -> float:
    """Metres to millimetres."""
    return m * 1000.0


def deg_s_to_rad_s(deg_s: float) -> float:
    """Degrees per second to radians per second."""
    return math.radians(deg_s)


def rad_s_to_deg_s(rad_s: float) -> float:
    """Radians per second to degrees per second."""
    return math.degrees(rad_s)


def yaw_to_quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    """A rotation of ``yaw_rad`` about z as a unit quaternion ``(x, y, z, w)``."""
    half = 0.5 * yaw_rad
    return 0.0, 0.0, math.sin(half), math.cos(half)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """The yaw (rad, in (-pi, pi]) of a quaternion ``(x, y, z, w)``; the quaternion need not be
    normalized. Raises ValueError for a zero or non-finite quaternion (RViz never sends one,
    but a hand-written message can)."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(norm) and norm > 0.0):
        raise ValueError(f"not a rotation: quaternion ({x}, {y}, {z}, {w})")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def range_mm_to_m(mm: float) -> float | None:
    """A sonar range for sensor_msgs/Range (m): ``inf`` (no echo) stays ``+inf`` as REP-117
    says; ``nan`` (never read) gives None: nothing to publish."""
    if math.isnan(mm):
        return None
    if math.isinf(mm):
        return math.inf
    return mm / 1000.0


def twist_to_cmd_vel(linear_x_m_s: float, angular_z_rad_s: float,
                     v_max_mm_s: float = 2000.0, w_max_deg_s: float = 360.0
                     ) -> tuple[float, float]:
    """A geometry_msgs/Twist's ``linear.x`` (m/s) and ``angular.z`` (rad/s) as the service's
    ``(v mm/s, w deg/s)``. Raises ValueError for a non-finite value or one beyond the Zenoh
    ``cmd_vel``'s bounds (|v| <= 2000 mm/s, |w| <= 360 deg/s), which a command is refused
    for rather than clamped (the service clamps to its own teleop limits after)."""
    if not (math.isfinite(linear_x_m_s) and math.isfinite(angular_z_rad_s)):
        raise ValueError(f"cmd_vel not finite: linear.x {linear_x_m_s}, angular.z "
                         f"{angular_z_rad_s}")
    v = m_to_mm(linear_x_m_s)
    w = rad_s_to_deg_s(angular_z_rad_s)
    if abs(v) > v_max_mm_s:
        raise ValueError(f"cmd_vel linear.x {linear_x_m_s:g} m/s beyond "
                         f"{v_max_mm_s / 1000.0:g} m/s")
    if abs(w) > w_max_deg_s:
        raise ValueError(f"cmd_vel angular.z {angular_z_rad_s:g} rad/s beyond "
                         f"{math.radians(w_max_deg_s):g} rad/s")
    return v, w


def odom_twist(v_mm_s: float, w_deg_s: float) -> tuple[float, float]:
    """The robot's speeds for nav_msgs/Odometry's twist (in base_link): ``(m/s, rad/s)``."""
    return mm_to_m(v_mm_s), deg_s_to_rad_s(w_deg_s)


def disc_echo_m(disc_x_mm: float, disc_y_mm: float, disc_th_deg: float, range_mm: float
                ) -> tuple[float, float] | None:
    """Where a sonar disc's echo lies in base_link (m, x forward, y left): the disc's position
    plus the range along its axis. None for no echo (inf) or no reading (nan)."""
    if not math.isfinite(range_mm):
        return None
    th = math.radians(disc_th_deg)
    return ((disc_x_mm + range_mm * math.cos(th)) / 1000.0,
            (disc_y_mm + range_mm * math.sin(th)) / 1000.0)


def pose_covariance_m(cov_mm: tuple[float, ...]) -> list[float]:
    """The 6 x 6 row-major covariance of a ROS pose (m^2, m rad, rad^2; x, y, z, roll, pitch,
    yaw) from the project's (xx, xy, yy in mm^2, th th in rad^2)."""
    xx, xy, yy, tt = cov_mm
    out = [0.0] * 36
    out[0], out[1], out[6], out[7] = xx * 1e-6, xy * 1e-6, xy * 1e-6, yy * 1e-6
    out[14] = out[21] = out[28] = _UNKNOWN_VARIANCE
    out[35] = tt
    return out


def pose_spread_mm(covariance: list[float] | tuple[float, ...]) -> tuple[float, float]:
    """(1 sigma of the position in mm, of the heading in rad) of a ROS pose covariance (row
    major 6 x 6, m^2 and rad^2): the larger of x's and y's. ValueError when it is not 36
    finite values of which those three are >= 0."""
    if len(covariance) != 36:
        raise ValueError(f"a pose covariance has 36 values, got {len(covariance)}")
    xx, yy, tt = float(covariance[0]), float(covariance[7]), float(covariance[35])
    if not all(math.isfinite(v) and v >= 0.0 for v in (xx, yy, tt)):
        raise ValueError(f"covariance x {xx}, y {yy}, yaw {tt}: not finite variances >= 0")
    return math.sqrt(max(xx, yy)) * 1000.0, math.sqrt(tt)
