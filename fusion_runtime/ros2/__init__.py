"""`p2dx serve --ros2`: the robot service as a ROS 2 node (docs/ros2.md).

The room's modules:

- :mod:`~fusion_runtime.ros2.units`: the project's units (mm, deg) <-> ROS's SI units and
  REP-103 conventions, in one place; no rclpy.
- :mod:`~fusion_runtime.ros2.occupancy`: a map's line segments rasterized into an occupancy
  grid (numpy); no rclpy.
- :mod:`~fusion_runtime.ros2.messages`: the ROS messages built from the service's records
  (the message packages imported inside the functions).
- :mod:`~fusion_runtime.ros2.bridge`: :class:`RosBridge`, the service listener and input source
  that runs the node (rclpy imported when it starts).

Nothing here imports rclpy at module level, so every module imports without the ``ros2`` extra.
"""
