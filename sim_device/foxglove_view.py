"""The emulator in Foxglove: its true pose, its walls and boxes, and each sonar ray as cast.

This is what the emulated robot really does and senses, to set beside the runtime's belief
(``p2dx run --foxglove``). The ``foxglove-sdk`` (the viz extra) is imported only when a view
starts. The emulator thread only queues the sonar firings (``Emulator.on_sonar``); one daemon
thread logs them and the true pose (every ``pose_period_s`` of wall time) on the SDK's
WebSocket server.

Topics: ``/sim/map`` (SceneUpdate: walls, boxes; again to each late subscriber),
``/sim/tf`` (FrameTransforms map -> sim_base_link), ``/sim/truth/pose`` (PoseInFrame, map),
``/sim/sonar/rays`` (SceneUpdate: the latest ray of each disc, from the disc to its echo, red
for an echo and grey for none). Lengths in metres, stamps the emulator's simulated time.
"""

from __future__ import annotations

import importlib
import logging
import math
from typing import Any

from p2dx_records.worker import QueuedWorker
from sim_device.emulator import Emulator

__all__ = ["SimFoxgloveView", "SIM_TOPICS"]

_log = logging.getLogger(__name__)

SIM_TOPICS = {
    "map": "/sim/map",
    "tf": "/sim/tf",
    "truth_pose": "/sim/truth/pose",
    "rays": "/sim/sonar/rays",
}
_SCENE = object()


class SimFoxgloveView(QueuedWorker):
    """Serve an emulator's truth on a Foxglove WebSocket server until close().

    Raises ImportError without the SDK; the SDK's own error if the port is taken.
    """

    def __init__(self, emu: Emulator, host: str = "127.0.0.1", port: int = 8765, *,
                 pose_period_s: float = 0.05, queue_size: int = 256) -> None:
        fg = importlib.import_module("foxglove")
        try:
            self._m: Any = importlib.import_module("foxglove.messages")
        except ImportError:  # older SDKs called the well-known messages schemas
            self._m = importlib.import_module("foxglove.schemas")
        ch: Any = importlib.import_module("foxglove.channels")
        ws: Any = importlib.import_module("foxglove.websocket")
        self.emu = emu
        poses = emu.params.sonar_poses
        self._discs = [(p.x_mm, p.y_mm, math.radians(p.th_deg)) for p in poses]
        self._max_range = float(emu.params.sonar_max_range_mm)
        self._rays: dict[int, tuple[float, float, float, float, bool]] = {}
        super().__init__(queue_size, "sim-foxglove")
        self._period = pose_period_s
        self._ctx = fg.Context()
        self._map = ch.SceneUpdateChannel(SIM_TOPICS["map"], context=self._ctx)
        self._tf = ch.FrameTransformsChannel(SIM_TOPICS["tf"], context=self._ctx)
        self._pose = ch.PoseInFrameChannel(SIM_TOPICS["truth_pose"], context=self._ctx)
        self._ray_chan = ch.SceneUpdateChannel(SIM_TOPICS["rays"], context=self._ctx)
        view = self

        class Resend(ws.ServerListener):  # type: ignore[misc]
            def on_subscribe(self, client: Any, channel: Any) -> None:
                if getattr(channel, "topic", None) == SIM_TOPICS["map"]:
                    view._put(_SCENE)

        self._server = fg.start_server(name="p2dx-sim", host=host, port=port, context=self._ctx,
                                       server_listener=Resend())
        self.host = host
        self.port = int(self._server.port)
        self.put(_SCENE)  # the map first, once the worker starts
        self.start_worker()
        emu.on_sonar = self._on_sonar

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _put(self, item: object) -> None:
        self.put(item)

    def _on_sonar(self, t: float, pose: tuple[float, float, float],
                  readings: list[tuple[int, float]]) -> None:
        self._put((t, pose, list(readings)))

    # ---------------------------------------------------------------- worker
    def wait_s(self) -> float:
        """The true pose is sent at least this often (s)."""
        return self._period

    def take(self, item: object) -> None:
        """The map, a firing's rays or nothing new, then the true pose (worker thread)."""
        try:
            if item is _SCENE:
                self._emit_scene()
            elif isinstance(item, tuple):
                self._emit_rays(*item)
            self._emit_pose()
        except Exception:  # noqa: BLE001 - the view must not take the emulator down
            _log.exception("sim foxglove view failed to log")

    def _stamp(self, t: float) -> tuple[Any, int]:
        ns = max(0, int(round(t * 1e9)))
        return self._m.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000), ns

    def _quat(self, th: float) -> Any:
        return self._m.Quaternion(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2))

    def _lines(self, ident: str, segments: Any, color: Any, stamp: Any) -> Any:
        m = self._m
        pts = [m.Point3(x=v[0] / 1000.0, y=v[1] / 1000.0, z=0.0)
               for x0, y0, x1, y1 in segments for v in ((x0, y0), (x1, y1))]
        line = m.LinePrimitive(type=m.LinePrimitiveLineType.LineList, thickness=0.04, points=pts,
                               color=color)
        return m.SceneEntity(timestamp=stamp, frame_id="map", id=ident, frame_locked=True,
                             lines=[line])

    def _emit_scene(self) -> None:
        m = self._m
        w = self.emu.world
        stamp, ns = self._stamp(self.emu.t)
        self._map.log(m.SceneUpdate(entities=[
            self._lines("walls", w.walls.tolist(), m.Color(r=0.55, g=0.55, b=0.6, a=1.0), stamp),
            self._lines("boxes", w.obstacles.tolist(), m.Color(r=0.9, g=0.55, b=0.15, a=1.0), stamp),
        ]), log_time=ns)

    def _emit_pose(self) -> None:
        m = self._m
        x, y, th = self.emu.robot.true_pose
        stamp, ns = self._stamp(self.emu.t)
        pose = m.Pose(position=m.Vector3(x=x / 1000.0, y=y / 1000.0, z=0.0), orientation=self._quat(th))
        self._pose.log(m.PoseInFrame(timestamp=stamp, frame_id="map", pose=pose), log_time=ns)
        self._tf.log(m.FrameTransforms(transforms=[m.FrameTransform(
            timestamp=stamp, parent_frame_id="map", child_frame_id="sim_base_link",
            translation=m.Vector3(x=x / 1000.0, y=y / 1000.0, z=0.0), rotation=self._quat(th))]),
            log_time=ns)

    def _emit_rays(self, t: float, pose: tuple[float, float, float],
                   readings: list[tuple[int, float]]) -> None:
        m = self._m
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        for disc, rng in readings:
            if not 0 <= disc < len(self._discs):
                continue
            dx, dy, dth = self._discs[disc]
            ox, oy = x + c * dx - s * dy, y + s * dx + c * dy
            heading = th + dth
            ex, ey = ox + rng * math.cos(heading), oy + rng * math.sin(heading)
            self._rays[disc] = (ox, oy, ex, ey, rng < self._max_range)
        stamp, ns = self._stamp(t)
        red, grey = m.Color(r=0.9, g=0.1, b=0.1, a=1.0), m.Color(r=0.6, g=0.6, b=0.6, a=0.5)
        pts, colors = [], []
        for _disc, (ox, oy, ex, ey, echo) in sorted(self._rays.items()):
            pts += [m.Point3(x=ox / 1000.0, y=oy / 1000.0, z=0.05),
                    m.Point3(x=ex / 1000.0, y=ey / 1000.0, z=0.05)]
            colors += [red if echo else grey] * 2
        line = m.LinePrimitive(type=m.LinePrimitiveLineType.LineList, thickness=0.01, points=pts,
                               colors=colors)
        self._ray_chan.log(m.SceneUpdate(entities=[m.SceneEntity(
            timestamp=stamp, frame_id="map", id="sonar_rays", frame_locked=True, lines=[line])]),
            log_time=ns)

    def close(self) -> None:
        """Stop observing, flush, stop the server. Idempotent."""
        if self._closed:
            return
        if self.emu.on_sonar == self._on_sonar:
            self.emu.on_sonar = None
        self.stop_worker(2.0)
        self._server.stop()
