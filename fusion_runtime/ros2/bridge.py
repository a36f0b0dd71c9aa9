"""The ROS 2 node of ``p2dx serve --ros2``: RosAria's topics and services on the robot service.

Theory of operation. :class:`RosBridge` is two things to the service:

- **a listener.** The loop calls ``on_state``, ``on_health`` and ``on_grid``; each call is one
  ``put_nowait`` of (record, wall stamp) onto a bounded queue. A full queue drops the record
  and counts it (:attr:`RosBridge.dropped`, published in health as ``ros_dropped``), so a slow
  or absent ROS subscriber, DDS or the message building never delay a SIP's command. One
  publishing thread takes the records, builds the messages (:mod:`.messages`, units in
  :mod:`.units`) and publishes them.
- **an input source.** Subscriptions and services run on an rclpy MultiThreadedExecutor on a
  thread of its own, in a reentrant callback group: a service callback waiting for the loop's
  answer (``Reply.wait``) holds one executor thread, never the others or the publishing. Each
  valid input becomes a :class:`~fusion_runtime.records.ServiceRequest` in a bounded inbox
  that the loop drains with :meth:`RosBridge.poll`, merged with the Zenoh interface's.

Names, under the node's namespace (default ``/RosAria``, node ``p2dx``), as RosAria's:
``pose``, ``sonar_pointcloud2`` (only while subscribed), ``sonar/range_0..15``,
``battery_voltage``, ``motors_state`` (transient local), ``map`` (transient local: the
``--map`` at start, then each goal's sonar grid about once a second), ``cmd_vel``,
``enable_motors``, ``disable_motors``, ``set_motors``, ``cancel_goal``; and the global
``/diagnostics``, ``/goal_pose``, ``/initialpose``.

rclpy and the message packages are imported in :meth:`RosBridge.start` and the callbacks only.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, cast

import numpy as np

from fusion_runtime.records import (
    CancelRequest,
    CmdVelRequest,
    GridSample,
    HealthSample,
    InitialPoseRequest,
    MotorsRequest,
    NavGoalRequest,
    Reply,
    ServiceRequest,
    StateSample,
)
from fusion_runtime.ros2 import messages
from fusion_runtime.ros2.available import Ros2Unavailable, require_rclpy
from fusion_runtime.ros2.occupancy import Grid, rasterize
from fusion_runtime.ros2.units import (
    m_to_mm,
    pose_spread_mm,
    quaternion_to_yaw,
    twist_to_cmd_vel,
)
from p2dx_bridge.params import SonarPose
from p2dx_maps.world import World
from p2dx_records.inbox import Inbox
from p2dx_records.worker import QueuedWorker

__all__ = ["RosBridge", "DEFAULT_NAMESPACE", "NODE_NAME", "GOAL_FRAMES"]

_log = logging.getLogger(__name__)

DEFAULT_NAMESPACE = "/RosAria"
NODE_NAME = "p2dx"
#: frames a /goal_pose or /initialpose may be given in: both name the service's frame (no
#: /tf: with a map the pose published in odom is the localized pose in the map's frame)
GOAL_FRAMES = ("map", "odom", "")

_EXECUTOR_THREADS = 4  # service callbacks waiting at once (a motors request waits for SIPs)


class RosBridge(QueuedWorker):
    """The service's ROS 2 node.

    Args:
        robot: the robot's name (diagnostics' hardware_id).
        sonar_poses: the discs (mm, mm, deg), for the point cloud.
        min_range_mm, max_range_mm: the sonar's range (sensor_msgs/Range's limits).
        namespace: the node's namespace; node_name its name.
        domain_id: ROS_DOMAIN_ID (None: the environment's, else 0).
        world: the service's map, published once on ``map``; None for no map. A goal's sonar
            grid then replaces it there, about once a second, in the service's frame (``map``
            with a map, ``odom`` without), as a mapping node's map would.
        map_resolution_mm: the map's cell size.
        reply_timeout_s: how long a service waits for the loop's answer (wall s).
        queue_size: records held for the publishing thread at most (more are dropped).
        inbox_size: requests held for the loop at most (more are refused and counted).
        goal_bound_m: |x|, |y| of a goal at most (m), as the Zenoh interface.
        log: one line for the operator (stderr by default).
    """

    def __init__(self, robot: str, sonar_poses: Sequence[SonarPose], *,
                 min_range_mm: float = 100.0, max_range_mm: float = 5000.0,
                 namespace: str = DEFAULT_NAMESPACE, node_name: str = NODE_NAME,
                 domain_id: int | None = None, world: World | None = None,
                 map_resolution_mm: float = 50.0, reply_timeout_s: float = 5.0,
                 queue_size: int = 256, inbox_size: int = 256, goal_bound_m: float = 1000.0,
                 log: Callable[[str], None] | None = None) -> None:
        self.robot = robot
        self.discs = tuple(sonar_poses)
        self.min_range_mm = min_range_mm
        self.max_range_mm = max_range_mm
        self.namespace = namespace
        self.node_name = node_name
        self.domain_id = domain_id
        self.world = world
        self.map_resolution_mm = map_resolution_mm
        self.reply_timeout_s = reply_timeout_s
        self.goal_bound_m = goal_bound_m
        self._log_line = log or (lambda line: print(line, file=sys.stderr, flush=True))
        super().__init__(queue_size, "ros2-publisher")
        self._inbox: Inbox[ServiceRequest] = Inbox(inbox_size)
        self.initialpose_refused = 0  # /initialpose the service could not take
        self.published = 0
        self.publish_errors = 0
        self._started = False
        self._motors_shown: bool | None = None
        self._stall = (False, False)
        self._rclpy: Any = None
        self._context: Any = None
        self._node: Any = None
        self._executor: Any = None
        self._pubs: dict[str, Any] = {}
        self._ranges: list[Any] = []
        self._spin_thread: threading.Thread | None = None

    # ------------------------------------------------------------ counters
    @property
    def rejected_total(self) -> int:
        """ROS inputs refused before they reached the loop (bad values, unknown frame, full
        inbox); an ``/initialpose`` the service refused (localization off) is counted in
        :attr:`initialpose_refused`."""
        return self._inbox.rejected_total

    @property
    def rejected(self) -> dict[str, int]:
        """Refusals by kind."""
        return self._inbox.rejected

    @property
    def fully_qualified_name(self) -> str:
        """The node's name with its namespace, e.g. ``/RosAria/p2dx``."""
        return f"{self.namespace.rstrip('/')}/{self.node_name}"

    # ------------------------------------------------------------ start
    def start(self) -> None:
        """Create the node, its publishers, subscriptions and services, and start the executor
        and publishing threads. Ros2Unavailable when rclpy is missing or does not start."""
        rclpy = require_rclpy()
        try:
            from diagnostic_msgs.msg import DiagnosticArray
            from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, Twist
            from nav_msgs.msg import OccupancyGrid, Odometry
            from rclpy.callback_groups import ReentrantCallbackGroup
            from rclpy.executors import MultiThreadedExecutor
            from rclpy.qos import (
                DurabilityPolicy,
                QoSProfile,
                ReliabilityPolicy,
                qos_profile_sensor_data,
            )
            from rclpy.signals import SignalHandlerOptions
            from sensor_msgs.msg import PointCloud2, Range
            from std_msgs.msg import Bool, Float64
            from std_srvs.srv import Empty, SetBool, Trigger
        except ImportError as exc:
            raise Ros2Unavailable(f"--ros2: a message package is missing ({exc}); "
                                  "pip install 'p2dx-fusion[ros2]'") from None
        self._rclpy = rclpy
        context = rclpy.Context()
        try:
            rclpy.init(args=["p2dx"], context=context, domain_id=self.domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
            node = rclpy.create_node(self.node_name, namespace=self.namespace, context=context,
                                     start_parameter_services=False)
        except Exception as exc:  # noqa: BLE001 - rclpy's errors have no common base
            if context.ok():
                context.shutdown()
            raise Ros2Unavailable(f"--ros2: the ROS 2 node did not start: "
                                  f"{type(exc).__name__}: {exc}") from None
        self._context = context
        self._node = node
        group = ReentrantCallbackGroup()
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        pubs = self._pubs
        pubs["pose"] = node.create_publisher(Odometry, "pose", 10)
        pubs["cloud"] = node.create_publisher(PointCloud2, "sonar_pointcloud2", 10)
        pubs["battery"] = node.create_publisher(Float64, "battery_voltage", 10)
        pubs["motors"] = node.create_publisher(Bool, "motors_state", latched)
        pubs["diagnostics"] = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._ranges = [node.create_publisher(Range, f"sonar/range_{i}", 10)
                        for i in range(len(self.discs))]
        # a best-effort subscription matches reliable and best-effort cmd_vel publishers alike
        node.create_subscription(Twist, "cmd_vel", self._on_cmd_vel, qos_profile_sensor_data,
                                 callback_group=group)
        node.create_subscription(PoseStamped, "/goal_pose", self._on_goal_pose, 10,
                                 callback_group=group)
        node.create_subscription(PoseWithCovarianceStamped, "/initialpose",
                                 self._on_initialpose, 10, callback_group=group)
        node.create_service(Empty, "enable_motors", self._motors_service(True),
                            callback_group=group)
        node.create_service(Empty, "disable_motors", self._motors_service(False),
                            callback_group=group)
        node.create_service(SetBool, "set_motors", self._on_set_motors, callback_group=group)
        node.create_service(Trigger, "cancel_goal", self._on_cancel_goal, callback_group=group)
        pubs["map"] = node.create_publisher(OccupancyGrid, "map", latched)
        if self.world is not None:
            grid = rasterize(self.world, self.map_resolution_mm)
            pubs["map"].publish(messages.occupancy_grid(grid, time.time()))
            self._log(f"map {self.world.name!r} published on {self._name('map')} "
                      f"({grid.width} x {grid.height} cells of {grid.resolution_mm:g} mm)")
        executor = MultiThreadedExecutor(num_threads=_EXECUTOR_THREADS, context=context)
        executor.add_node(node)
        self._executor = executor
        self._spin_thread = threading.Thread(target=self._spin, name="ros2-executor",
                                             daemon=True)
        self._spin_thread.start()
        self.start_worker()
        self._started = True
        domain = context.get_domain_id()
        self._log(f"ROS 2 node {self.fully_qualified_name} on domain {domain}: "
                  f"{self._name('pose')}, {self._name('cmd_vel')}, /diagnostics, /goal_pose "
                  "(docs/ros2.md)")

    def _name(self, topic: str) -> str:
        return f"{self.namespace.rstrip('/')}/{topic}"

    def _spin(self) -> None:
        try:
            self._executor.spin()
        except Exception:  # noqa: BLE001 - an executor that ends at shutdown may raise
            if not self._closed:
                _log.exception("p2dx serve: the ROS 2 executor stopped")

    def _log(self, text: str) -> None:
        self._log_line(f"p2dx serve: ros2: {text}")

    # ------------------------------------------------------------ loop side (never blocks)
    def _put(self, item: Any) -> None:
        self.put(item)  # full: dropped and counted (``dropped``), the loop never waits

    def on_state(self, sample: StateSample) -> None:
        """Queue a state sample (every SIP)."""
        self._put((sample, time.time()))

    def on_health(self, sample: HealthSample) -> None:
        """Queue a health sample (about once a second)."""
        self._put((sample, time.time()))

    def on_grid(self, sample: GridSample) -> None:
        """Queue a goal's sonar grid (about once a second)."""
        self._put((sample, time.time()))

    def poll(self) -> list[ServiceRequest]:
        """The requests received from ROS since the last call, oldest first."""
        return self._inbox.drain()

    # ------------------------------------------------------------ publishing thread
    def take(self, item: object) -> None:
        """Publish one state, health or grid record (on the publishing thread)."""
        record, stamp = cast(tuple[object, float], item)
        try:
            if isinstance(record, StateSample):
                self._publish_state(record, stamp)
            elif isinstance(record, HealthSample):
                self._pubs["diagnostics"].publish(messages.diagnostics(
                    record, self._stall, stamp, self.node_name, self.robot))
                self.published += 1
            elif isinstance(record, GridSample):
                cells = np.frombuffer(record.cells, dtype=np.int8).reshape(record.height,
                                                                           record.width)
                grid = Grid(cells, record.resolution_mm, (record.origin_x_mm, record.origin_y_mm))
                frame = messages.MAP_FRAME if record.frame == "map" else messages.ODOM_FRAME
                self._pubs["map"].publish(messages.occupancy_grid(grid, stamp, frame))
                self.published += 1
        except Exception as exc:  # noqa: BLE001 - a bad message must not end publishing
            self.publish_errors += 1
            if self.publish_errors == 1 and not self._closed:
                self._log(f"publishing failed (logged once): {type(exc).__name__}: {exc}")

    def _publish_state(self, s: StateSample, stamp: float) -> None:
        from std_msgs.msg import Bool, Float64

        pubs = self._pubs
        pubs["pose"].publish(messages.odometry(s, stamp))
        pubs["battery"].publish(Float64(data=float(s.battery_v)))
        self._stall = (s.stall_left, s.stall_right)
        if s.motors_enabled != self._motors_shown:
            self._motors_shown = s.motors_enabled
            pubs["motors"].publish(Bool(data=bool(s.motors_enabled)))
        if pubs["cloud"].get_subscription_count() > 0:
            pubs["cloud"].publish(messages.sonar_cloud(s, self.discs, stamp))
        for i, pub in enumerate(self._ranges):
            if i < len(s.sonar_mm) and pub.get_subscription_count() > 0:
                msg = messages.sonar_range(i, s.sonar_mm[i], stamp, self.min_range_mm,
                                           self.max_range_mm)
                if msg is not None:
                    pub.publish(msg)
        self.published += 1

    # ------------------------------------------------------------ executor threads
    def _count(self, kind: str, message: str) -> None:
        if self._inbox.refuse(kind) == 1:
            self._log(f"refused an input ({kind}, logged once per kind): {message}")

    def _push(self, req: ServiceRequest) -> bool:
        if self._closed or not self._inbox.push(req):
            self._count("busy", "the service's inbox is full")
            return False
        return True

    def _ask(self, req: ServiceRequest, reply: Reply) -> dict[str, Any] | None:
        """Hand ``req`` to the loop and wait for its answer; None when the inbox is full or
        no answer came within the reply timeout."""
        if not self._push(req):
            return None
        return reply.wait(self.reply_timeout_s)

    def _on_cmd_vel(self, msg: Any) -> None:
        try:
            v, w = twist_to_cmd_vel(float(msg.linear.x), float(msg.angular.z))
        except ValueError as exc:
            self._count("range", str(exc))
            return
        self._push(CmdVelRequest(v, w, time.monotonic()))

    def _planar_pose(self, topic: str, header: Any, pose: Any) -> tuple[float, float, float] | None:
        """(x m, y m, yaw rad) of a pose message in the service's frame, or None with the
        refusal counted (another frame, a position not finite or out of bounds, no rotation)."""
        frame = str(header.frame_id).lstrip("/")
        if frame not in GOAL_FRAMES:
            self._count("frame", f"{topic} in frame {frame!r}: only map or odom (the "
                                 "service's frame; there is no /tf)")
            return None
        p, q = pose.position, pose.orientation
        x, y = float(p.x), float(p.y)
        if not (math.isfinite(x) and math.isfinite(y)) or max(abs(x), abs(y)) > self.goal_bound_m:
            self._count("range", f"{topic} at ({x}, {y}) m: not finite or beyond "
                                 f"{self.goal_bound_m:g} m")
            return None
        try:
            return x, y, quaternion_to_yaw(float(q.x), float(q.y), float(q.z), float(q.w))
        except ValueError as exc:
            self._count("range", f"{topic}: {exc}")
            return None

    def _on_goal_pose(self, msg: Any) -> None:
        planar = self._planar_pose("/goal_pose", msg.header, msg.pose)
        if planar is None:
            return
        x, y, th = planar
        reply = Reply()
        answer = self._ask(NavGoalRequest(m_to_mm(x), m_to_mm(y), th, None, reply), reply)
        where = f"({x:.3f}, {y:.3f}) m, {math.degrees(th):.1f} deg"
        if answer is None:
            self._log(f"/goal_pose {where}: no answer from the service within "
                      f"{self.reply_timeout_s:g} s")
        elif answer.get("accepted"):
            pre = answer.get("preempted")
            self._log(f"/goal_pose {where}: goal {answer.get('goal_id')} accepted"
                      + (f", preempting {pre}" if pre else ""))
        else:
            self._log(f"/goal_pose {where}: refused: {answer.get('reason')}")

    def _on_initialpose(self, msg: Any) -> None:
        planar = self._planar_pose("/initialpose", msg.header, msg.pose.pose)
        if planar is None:
            return
        x, y, th = planar
        try:
            std_mm, std_rad = pose_spread_mm(list(msg.pose.covariance))
        except ValueError as exc:
            self._count("range", f"/initialpose: {exc}")
            return
        reply = Reply()
        answer = self._ask(InitialPoseRequest(m_to_mm(x), m_to_mm(y), th, std_mm, std_rad,
                                              reply), reply)
        where = f"({x:.3f}, {y:.3f}) m, {math.degrees(th):.1f} deg"
        if answer is None:
            self._log(f"/initialpose {where}: no answer from the service within "
                      f"{self.reply_timeout_s:g} s")
        elif answer.get("ok"):
            self._log(f"/initialpose {where}: localization starts again there")
        else:
            self.initialpose_refused += 1
            self._log(f"/initialpose {where}: refused: {answer.get('reason')}")

    def _motors_service(self, enable: bool) -> Callable[[Any, Any], Any]:
        def serve(request: Any, response: Any) -> Any:
            answer = self._ask_motors(enable)
            if not answer.get("ok"):
                self._log(f"{'enable' if enable else 'disable'}_motors refused: "
                          f"{answer.get('reason')}")
            return response

        return serve

    def _ask_motors(self, enable: bool) -> dict[str, Any]:
        reply = Reply()
        answer = self._ask(MotorsRequest(enable, reply), reply)
        if answer is None:
            return {"ok": False, "reason": f"the service did not answer within "
                                           f"{self.reply_timeout_s:g} s"}
        return answer

    def _on_set_motors(self, request: Any, response: Any) -> Any:
        enable = bool(request.data)
        answer = self._ask_motors(enable)
        response.success = bool(answer.get("ok"))
        response.message = (f"motors {'on' if enable else 'off'}" if response.success
                            else str(answer.get("reason") or "refused"))
        return response

    def _on_cancel_goal(self, request: Any, response: Any) -> Any:
        reply = Reply()
        answer = self._ask(CancelRequest(None, reply), reply)
        if answer is None:
            response.success = False
            response.message = f"the service did not answer within {self.reply_timeout_s:g} s"
            return response
        canceled = answer.get("canceled")
        response.success = canceled is not None
        response.message = str(canceled) if canceled is not None else str(
            answer.get("reason") or "nothing canceled")
        return response

    # ------------------------------------------------------------ the end
    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the publishing thread (after what is queued), the executor and the node.
        Idempotent."""
        if not self._started:
            self._closed = True
            return
        if not self.stop_worker(timeout_s):
            return
        if self._executor is not None:
            self._executor.shutdown(timeout_sec=timeout_s)
        if self._spin_thread is not None:
            self._spin_thread.join(timeout_s)
        try:
            self._node.destroy_node()
        finally:
            if self._context is not None and self._context.ok():
                self._context.shutdown()
