"""Whether the ``ros2`` extra is installed, and the error that names it when it is not."""

from __future__ import annotations

from typing import Any

__all__ = ["ROS2_EXTRA_HINT", "Ros2Unavailable", "require_rclpy", "rclpy_available"]

ROS2_EXTRA_HINT = ("pip install 'p2dx-fusion[ros2]' (the ros2 extra: rclpy, rmw_fastrtps_cpp "
                   "and the message packages)")


class Ros2Unavailable(Exception):
    """``--ros2`` was asked for but rclpy (or its middleware) cannot be imported or started."""


def rclpy_available() -> bool:
    """True when ``rclpy`` can be imported."""
    try:
        import rclpy  # noqa: F401
    except ImportError:
        return False
    return True


def require_rclpy(what: str = "--ros2") -> Any:
    """The ``rclpy`` module, or Ros2Unavailable naming the extra to install."""
    try:
        import rclpy
    except ImportError as exc:
        raise Ros2Unavailable(f"{what} needs rclpy: {ROS2_EXTRA_HINT} ({exc})") from None
    return rclpy
