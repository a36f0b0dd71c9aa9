"""Foxglove view of a run: the live WebSocket server of the ``foxglove-sdk`` and Foxglove-native
MCAP channels, both fed by one loop listener (``FoxgloveView``).

Theory of operation: the loop calls ``on_*`` with its frozen records; each call is one
``put_nowait`` on a bounded queue (full -> dropped and counted), exactly like
``TelemetryFanout``. A daemon worker turns the records into well-known Foxglove messages
(SceneUpdate, FrameTransforms, PoseInFrame, PosesInFrame, PointCloud, Grid) and small JSON messages
for the Plot panel, and logs them into up to two SDK contexts: the live one (WebSocket server)
and the recording one (MCAP writer). Two contexts, because the map is sent once to the file
but again to every WebSocket client that subscribes late.

The SDK is an optional dependency (the ``viz`` extra): this module imports it only when a view
is opened, and ``VizUnavailable`` (a TelemetryError, exit code 2) names the extra otherwise.

Frames: ``map`` is the world frame, ``odom`` the odometry frame (its world pose is the
``origin`` given at construction), ``base_link`` the robot. Lengths are metres, times the
record's clock in ns (the same log times the JSON MCAP recorder uses).
"""

from __future__ import annotations

import json
import logging
import math
import struct
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fusion_runtime.records import (
    CommandSample,
    CycleRecord,
    GridSample,
    HealthSample,
    StateSample,
)
from fusion_runtime.telemetry.listener import QueuedListener
from fusion_runtime.telemetry.schema import SCHEMAS, TelemetryError, key_suffix
from p2dx_records.worker import IDLE

__all__ = [
    "VizUnavailable",
    "FoxgloveView",
    "SceneSpec",
    "TOPICS",
    "VIZ_EXTRA_HINT",
    "parse_foxglove_address",
    "require_sdk",
    "sdk_available",
    "open_view",
]

_log = logging.getLogger(__name__)

VIZ_EXTRA_HINT = "pip install 'p2dx-fusion[viz]' (the viz extra: foxglove-sdk)"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765

# Stable topic names: what docs/visualization.md tells users to drag into which panel.
TOPICS = {
    "map": "/map",  # foxglove.SceneUpdate: walls and boxes
    "tf": "/tf",  # foxglove.FrameTransforms: map -> odom -> base_link
    "pose": "/pose",  # foxglove.PoseInFrame (map)
    "path": "/path",  # foxglove.PosesInFrame (map)
    "sonar": "/sonar",  # foxglove.PointCloud (base_link): the echoes
    "goal": "/goal",  # foxglove.PoseInFrame (map)
    "truth_pose": "/truth/pose",  # foxglove.PoseInFrame (map): the emulator's true pose
    "truth_path": "/truth/path",  # foxglove.PosesInFrame (map)
    "particles": "/particles",  # foxglove.PosesInFrame (map): the localization's particles
    "grid": "/grid",  # foxglove.Grid (map): the sonar occupancy grid, about once a second
    "fused": "/fusion/fused",  # JSON: fused v, omega, total energy, phase
    "controller": "/fusion/controllers/{name}",  # JSON: v, omega, energy, covariances
    "command": "/command",  # JSON: VEL / RVEL sent
}

_RESEND_SCENE = object()
_PATH_STEP_M = 0.05  # a path point every 5 cm of travel
_PATH_MAX = 4000
_PATH_PERIOD_S = 0.5  # the paths are sent at most twice a (record-clock) second
_GOAL_PERIOD_S = 1.0
_PARTICLES_PERIOD_S = 0.5  # the particle cloud at most twice a (record-clock) second ...
_PARTICLES_MAX = 1000  # ... every k-th particle, so that at most this many are sent
_HOLD_S = 0.02  # longest wait for the cycle that follows a state
_GRID_CELL_BYTES = 5  # a grid cell: red, green, blue, alpha, occupancy

_FUSED_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "p2dx.FusedCommand",
    "properties": {k: {"type": ["number", "null"]} for k in (
        "t", "cycle", "v_mm_s", "w_deg_s", "total_energy", "phase", "d_min_mm", "d_left_mm",
        "d_right_mm", "goal_distance_mm", "compute_us")},
}
_CONTROLLER_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "p2dx.ControllerOutput",
    "properties": {
        **{k: {"type": ["number", "null"]} for k in (
            "t", "v_mm_s", "w_deg_s", "energy", "covariance_v", "covariance_w")},
        "active": {"type": "boolean"}, "in_context": {"type": "boolean"},
        "eliminated": {"type": "boolean"},
    },
}
_COMMAND_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "p2dx.Command",
    "properties": {k: {"type": "number"} for k in ("t", "cycle", "vel_mm_s", "rvel_deg_s")},
}


class VizUnavailable(TelemetryError):
    """The Foxglove view was asked for but the viz extra (foxglove-sdk) is not installed."""


def sdk_available() -> bool:
    """True when ``foxglove-sdk`` can be imported."""
    try:
        import foxglove  # noqa: F401
    except ImportError:
        return False
    return True


def require_sdk(what: str = "--foxglove") -> Any:
    """The ``foxglove`` module, or VizUnavailable naming the extra to install."""
    try:
        import foxglove
    except ImportError as exc:
        raise VizUnavailable(f"{what} needs the Foxglove SDK: {VIZ_EXTRA_HINT} ({exc})") from None
    return foxglove


def parse_foxglove_address(text: str | None) -> tuple[str, int]:
    """``[HOST:]PORT`` or ``HOST`` (or empty) -> (host, port); loopback 8765 by default."""
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port = text.rpartition(":")
    if not sep:
        if text.isdigit():
            host, port = DEFAULT_HOST, text
        else:
            host, port = text, str(DEFAULT_PORT)
    host = host.strip("[]") or DEFAULT_HOST
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"expected [HOST:]PORT, got {text!r}") from None
    if not 0 <= number <= 65535:
        raise ValueError(f"port {number} out of range in {text!r}")
    return host, number


@dataclass(frozen=True, slots=True)
class SceneSpec:
    """What the map shows: wall and box segments (mm, x0 y0 x1 y1 rows) and the start pose."""

    walls: Sequence[Sequence[float]] = ()
    boxes: Sequence[Sequence[float]] = ()
    name: str = "world"


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _yaw_quaternion(fg: Any, th: float) -> Any:
    return fg.Quaternion(x=0.0, y=0.0, z=math.sin(th / 2.0), w=math.cos(th / 2.0))


def _compose_inverse(origin: tuple[float, float, float],
                     x: float, y: float, th: float) -> tuple[float, float, float]:
    """The world pose (x, y, th) expressed in the frame whose world pose is ``origin``."""
    x0, y0, th0 = origin
    dx, dy = x - x0, y - y0
    c, s = math.cos(th0), math.sin(th0)
    rel = th - th0
    return c * dx + s * dy, -s * dx + c * dy, math.atan2(math.sin(rel), math.cos(rel))


def _messages_module() -> Any:
    """The well-known message classes: ``foxglove.messages``, or ``foxglove.schemas`` before it."""
    import importlib

    try:
        return importlib.import_module("foxglove.messages")
    except ImportError:  # older SDKs called them schemas
        return importlib.import_module("foxglove.schemas")


class _Channels:
    """The channels of one SDK context (live or recording)."""

    def __init__(self, fg: Any, ctx: Any, controller_names: Sequence[str]) -> None:
        import foxglove.channels as ch

        self.map = ch.SceneUpdateChannel(TOPICS["map"], context=ctx)
        self.tf = ch.FrameTransformsChannel(TOPICS["tf"], context=ctx)
        self.pose = ch.PoseInFrameChannel(TOPICS["pose"], context=ctx)
        self.path = ch.PosesInFrameChannel(TOPICS["path"], context=ctx)
        self.sonar = ch.PointCloudChannel(TOPICS["sonar"], context=ctx)
        self.goal = ch.PoseInFrameChannel(TOPICS["goal"], context=ctx)
        self.truth_pose = ch.PoseInFrameChannel(TOPICS["truth_pose"], context=ctx)
        self.truth_path = ch.PosesInFrameChannel(TOPICS["truth_path"], context=ctx)
        self.particles = ch.PosesInFrameChannel(TOPICS["particles"], context=ctx)
        self.grid = ch.GridChannel(TOPICS["grid"], context=ctx)
        self.fused = fg.Channel(TOPICS["fused"], schema=_FUSED_SCHEMA, context=ctx)
        self.command = fg.Channel(TOPICS["command"], schema=_COMMAND_SCHEMA, context=ctx)
        self.controllers = {
            name: fg.Channel(TOPICS["controller"].format(name=name), schema=_CONTROLLER_SCHEMA,
                             context=ctx)
            for name in controller_names
        }
        self._fg = fg
        self._ctx = ctx
        self.json: dict[str, Any] = {}

    def controller(self, name: str) -> Any:
        chan = self.controllers.get(name)
        if chan is None:
            chan = self._fg.Channel(TOPICS["controller"].format(name=name),
                                    schema=_CONTROLLER_SCHEMA, context=self._ctx)
            self.controllers[name] = chan
        return chan

    def json_channel(self, key: str) -> Any:
        """A JSON telemetry channel named like the Zenoh key, with its JSON Schema."""
        chan = self.json.get(key)
        if chan is None:
            model = SCHEMAS.get(key_suffix(key))
            schema = None
            if model is not None:
                name = str(model.model_fields["schema_"].default)
                schema = self._fg.Schema(name=name, encoding="jsonschema",
                                         data=json.dumps(model.model_json_schema()).encode())
            chan = self._fg.Channel(key, schema=schema, message_encoding="json", context=self._ctx)
            self.json[key] = chan
        return chan

    def close(self) -> None:
        # the SDK's channel classes share no base type in its stubs
        chans: tuple[Any, ...] = (self.map, self.tf, self.pose, self.path, self.sonar, self.goal,
                                  self.truth_pose, self.truth_path, self.fused, self.command,
                                  *self.controllers.values(), *self.json.values())
        for chan in chans:
            try:
                chan.close()
            except Exception:  # noqa: BLE001 - closing is best effort
                pass


class _JsonRecordingSink:
    """A TelemetryFanout sink: the JSON telemetry channels, logged into the recording context."""

    def __init__(self, view: FoxgloveView) -> None:
        self._view = view

    def write(self, key: str, data: bytes, t: float) -> None:
        self._view.log_json(key, data, t)

    def write_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A named string map (the run's description) into the recording."""
        self._view.write_metadata(name, data)

    def close(self) -> None:
        """The view owns the file: closing it is the view's job."""


class FoxgloveView(QueuedListener):
    """Loop listener publishing a run in Foxglove's well-known schemas, live and/or to MCAP.

    Args:
        robot: robot name (used in the JSON topic names of the recording).
        live: (host, port) of the WebSocket server to start, or None.
        record: MCAP file to write the Foxglove channels into (created or overwritten), or None.
        scene: walls and boxes of the map, if known.
        sonar_poses: (x mm, y mm, heading deg) of each sonar disc on the robot.
        origin: world pose (mm, mm, rad) of the odometry origin.
        truth: optional callable giving the true pose (x mm, y mm, th rad) or None, polled on
            the worker thread once per state sample.
        controller_names: controllers to declare up front (others are added when seen).
        queue_size: bound of the loop -> worker queue.
        lossless: the loop waits for room in that queue rather than drop records (for a loop
            in lockstep with an emulator, which keeps no wall-clock pace).

    Raises VizUnavailable without the SDK, TelemetryError if the port or file cannot be used.
    """

    def __init__(
        self,
        robot: str = "p2dx",
        *,
        live: tuple[str, int] | None = None,
        record: Path | None = None,
        scene: SceneSpec | None = None,
        sonar_poses: Sequence[tuple[float, float, float]] = (),
        origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
        truth: Callable[[], tuple[float, float, float] | None] | None = None,
        controller_names: Sequence[str] = ("corridor", "goal", "avoid", "wall"),
        queue_size: int = 512,
        server_name: str = "p2dx-fusion",
        lossless: bool = False,
    ) -> None:
        fg = require_sdk("--foxglove" if live is not None else "--record with Foxglove channels")
        self._fg: Any = _messages_module()
        self.robot = robot
        self.scene = scene
        self.origin = origin
        self._sonar = [(x / 1000.0, y / 1000.0, math.radians(th)) for x, y, th in sonar_poses]
        m = self._fg
        # built once: the constant parts of every state's messages
        self._odom_translation = m.Vector3(x=origin[0] / 1000.0, y=origin[1] / 1000.0, z=0.0)
        self._odom_rotation = _yaw_quaternion(m, origin[2])
        f32 = m.PackedElementFieldNumericType.Float32
        self._cloud_fields = [m.PackedElementField(name=n, offset=4 * i, type=f32)
                              for i, n in enumerate("xyz")]
        self._identity = self._pose(0.0, 0.0, 0.0)
        self._truth = truth
        # the localization's particles (N, 3: x mm, y mm, heading rad), set once a localizer
        # exists; polled on the worker thread
        self.particle_source: Callable[[], Any] | None = None
        self._last_particles_t = -math.inf
        super().__init__(queue_size, lossless, name="foxglove-view")
        self._logged = 0
        self._errors = 0
        self._server: Any = None
        self._writer: Any = None
        self._live: _Channels | None = None
        self._rec: _Channels | None = None
        # path points (x m, y m) and their Pose messages, built once each
        self._path: list[tuple[float, float, Any]] = []
        self._truth_path: list[tuple[float, float, Any]] = []
        self._last_path_t = -math.inf
        self._last_goal: tuple[float, float] | None = None
        self._last_goal_t = -math.inf
        self._last_t: float | None = None  # clock of the latest record; None before the first
        self._scene_wanted = False  # the map was asked for before any record gave it a stamp
        self._lock = threading.Lock()  # guards the recording context against the JSON sink
        self.port: int | None = None
        self._host = live[0] if live is not None else DEFAULT_HOST
        self._scene_sent = False
        try:
            if record is not None:
                ctx = fg.Context()
                try:
                    opts = fg.mcap.MCAPWriteOptions(chunk_size=64 * 1024, profile="p2dx")
                    self._writer = fg.open_mcap(str(record), allow_overwrite=True, context=ctx,
                                                writer_options=opts)
                except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
                    raise TelemetryError(f"cannot create recording {record}: {exc}") from exc
                self._rec = _Channels(fg, ctx, controller_names)
            if live is not None:
                ctx = fg.Context()
                self._live = _Channels(fg, ctx, controller_names)
                try:
                    self._server = fg.start_server(
                        name=server_name, host=live[0], port=live[1], context=ctx,
                        server_listener=_resender(self),
                    )
                except Exception as exc:  # noqa: BLE001
                    raise TelemetryError(
                        f"--foxglove: cannot listen on {live[0]}:{live[1]}: {exc}") from exc
                self.port = int(self._server.port)
        except Exception:
            self._shutdown_sdk()
            raise
        self._held: StateSample | None = None
        self.start_worker()
        if scene is not None:
            self._put(_RESEND_SCENE)

    # --- loop side ---------------------------------------------------------------------------
    @property
    def logged(self) -> int:
        """Records turned into messages."""
        return self._logged

    @property
    def url(self) -> str | None:
        """ws:// address of the live server, or None."""
        if self._server is None or self.port is None:
            return None
        return f"ws://{self._host}:{self.port}"

    def on_health(self, sample: HealthSample) -> None:
        """Health goes to the JSON channels only."""

    def on_connected(self) -> None:
        """Nothing to do: the view has no link state."""

    def on_disconnected(self) -> None:
        """Nothing to do: the view has no link state."""

    def json_sink(self) -> _JsonRecordingSink:
        """A TelemetryFanout sink writing the JSON telemetry channels into this view's MCAP."""
        return _JsonRecordingSink(self)

    def resend_scene(self) -> None:
        """Send the map again (a late WebSocket subscriber); never blocks."""
        self._put(_RESEND_SCENE)

    def write_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Store a named string map in the MCAP file (an MCAP Metadata record), if recording."""
        with self._lock:
            if self._writer is not None:
                self._writer.write_metadata(name, dict(data))

    # --- worker side -------------------------------------------------------------------------
    def log_json(self, key: str, data: bytes, t: float) -> None:
        """Log one JSON telemetry sample into the recording (called by the fanout's worker)."""
        if self._rec is None:
            return
        with self._lock:
            if self._writer is None:
                return
            self._rec.json_channel(key).log(data, log_time=max(0, int(round(t * 1e9))))

    # A state arrives before the loop computes and sends its command: holding it until the
    # cycle record (sent after the command) keeps this thread off the GIL while the loop
    # works. A state with no cycle after it (a held or stale cycle) waits _HOLD_S at most.
    def wait_s(self) -> float | None:
        """Wait at most _HOLD_S while a state is held, else for the next item."""
        return _HOLD_S if self._held is not None else None

    def take(self, item: object) -> None:
        """Hold a state until the next item, then build the messages of both."""
        if isinstance(item, StateSample) and self._held is None:
            self._held = item
            return
        if self._held is not None:
            held, self._held = self._held, None
            self._handle(held)
            if isinstance(item, StateSample):
                self._held = item
                return
        if item is not IDLE:
            self._handle(item)

    def at_stop(self) -> None:
        """The state still held, at the end."""
        if self._held is not None:
            held, self._held = self._held, None
            self._handle(held)

    def _handle(self, item: object) -> None:
        try:
            if item is _RESEND_SCENE:
                self._emit_scene()
            elif isinstance(item, StateSample):
                self._emit_state(item)
            elif isinstance(item, CycleRecord):
                self._emit_cycle(item)
            elif isinstance(item, CommandSample):
                self._emit_command(item)
            elif isinstance(item, GridSample):
                self._emit_grid(item)
            self._logged += 1
        except Exception:  # noqa: BLE001 - a bad record must not kill the worker
            self._errors += 1
            if self._errors == 1:
                _log.exception("foxglove view could not log %r (logged once)", type(item).__name__)

    def _targets(self) -> list[_Channels]:
        return [c for c in (self._live, self._rec) if c is not None]

    def _stamp(self, t: float) -> tuple[Any, int]:
        ns = max(0, int(round(t * 1e9)))
        return self._fg.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000), ns

    def _pose(self, x_m: float, y_m: float, th: float) -> Any:
        fg = self._fg
        return fg.Pose(position=fg.Vector3(x=x_m, y=y_m, z=0.0), orientation=_yaw_quaternion(fg, th))

    def _emit_scene(self) -> None:
        if self.scene is None:
            return
        fg = self._fg
        if self._last_t is None:
            self._scene_wanted = True  # stamped with the first record's time, not 0
            return
        self._scene_wanted = False
        initial = not self._scene_sent
        stamp, ns = self._stamp(self._last_t)
        entities = []
        for ident, segments, color, height in (
            ("walls", self.scene.walls, fg.Color(r=0.55, g=0.55, b=0.6, a=1.0), 0.0),
            ("boxes", self.scene.boxes, fg.Color(r=0.9, g=0.55, b=0.15, a=1.0), 0.0),
        ):
            points = []
            for x0, y0, x1, y1 in segments:
                points.append(fg.Point3(x=x0 / 1000.0, y=y0 / 1000.0, z=height))
                points.append(fg.Point3(x=x1 / 1000.0, y=y1 / 1000.0, z=height))
            line = fg.LinePrimitive(type=fg.LinePrimitiveLineType.LineList, thickness=0.04,
                                    points=points, color=color)
            entities.append(fg.SceneEntity(timestamp=stamp, frame_id="map", id=ident,
                                           frame_locked=True, lines=[line]))
        update = fg.SceneUpdate(entities=entities)
        if initial and self._rec is not None:
            with self._lock:
                self._rec.map.log(update, log_time=ns)
        if self._live is not None:
            self._live.map.log(update, log_time=ns)
        self._scene_sent = True

    def _emit_state(self, s: StateSample) -> None:
        fg = self._fg
        self._last_t = s.t
        if self._scene_wanted:
            self._emit_scene()
        stamp, ns = self._stamp(s.t)
        x, y = s.x_mm / 1000.0, s.y_mm / 1000.0
        ox, oy, oth = _compose_inverse(self.origin, s.x_mm, s.y_mm, s.th_rad)
        tf = fg.FrameTransforms(transforms=[
            fg.FrameTransform(timestamp=stamp, parent_frame_id="map", child_frame_id="odom",
                              translation=self._odom_translation, rotation=self._odom_rotation),
            fg.FrameTransform(timestamp=stamp, parent_frame_id="odom", child_frame_id="base_link",
                              translation=fg.Vector3(x=ox / 1000.0, y=oy / 1000.0, z=0.0),
                              rotation=_yaw_quaternion(fg, oth)),
        ])
        pose = fg.PoseInFrame(timestamp=stamp, frame_id="map", pose=self._pose(x, y, s.th_rad))
        self._extend(self._path, x, y, s.th_rad)
        path = truth_path = None
        if s.t - self._last_path_t >= _PATH_PERIOD_S or s.t < self._last_path_t:
            self._last_path_t = s.t
            path = self._poses(self._path, stamp)
        cloud = self._sonar_cloud(s.sonar_mm, stamp)
        particles = None
        source = self.particle_source
        if source is not None and (s.t - self._last_particles_t >= _PARTICLES_PERIOD_S
                                   or s.t < self._last_particles_t):
            self._last_particles_t = s.t
            particles = self._particles(source(), stamp)
        truth = self._truth() if self._truth is not None else None
        truth_pose = None
        if truth is not None:
            tx, ty, tth = truth[0] / 1000.0, truth[1] / 1000.0, truth[2]
            self._extend(self._truth_path, tx, ty, tth)
            truth_pose = fg.PoseInFrame(timestamp=stamp, frame_id="map", pose=self._pose(tx, ty, tth))
            if path is not None:
                truth_path = self._poses(self._truth_path, stamp)
        with self._lock:
            for c in self._targets():
                c.tf.log(tf, log_time=ns)
                c.pose.log(pose, log_time=ns)
                if path is not None:
                    c.path.log(path, log_time=ns)
                if cloud is not None:
                    c.sonar.log(cloud, log_time=ns)
                if truth_pose is not None:
                    c.truth_pose.log(truth_pose, log_time=ns)
                if truth_path is not None:
                    c.truth_path.log(truth_path, log_time=ns)
                if particles is not None:
                    c.particles.log(particles, log_time=ns)

    def _extend(self, path: list[tuple[float, float, Any]], x: float, y: float, th: float) -> None:
        if path and math.hypot(x - path[-1][0], y - path[-1][1]) < _PATH_STEP_M:
            return
        path.append((x, y, self._pose(x, y, th)))
        if len(path) > _PATH_MAX:
            del path[: len(path) - _PATH_MAX]

    def _poses(self, path: list[tuple[float, float, Any]], stamp: Any) -> Any:
        return self._fg.PosesInFrame(timestamp=stamp, frame_id="map", poses=[p for _x, _y, p in path])

    def _particles(self, poses: Any, stamp: Any) -> Any:
        """The particles (N, 3: mm, mm, rad) as poses in the map frame, every k-th of them."""
        if poses is None or len(poses) == 0:
            return None
        step = max(1, -(-len(poses) // _PARTICLES_MAX))
        return self._fg.PosesInFrame(timestamp=stamp, frame_id="map", poses=[
            self._pose(x / 1000.0, y / 1000.0, th) for x, y, th in poses[::step].tolist()])

    def _sonar_cloud(self, ranges: Sequence[float], stamp: Any) -> Any:
        if not self._sonar:
            return None
        fg = self._fg
        data = bytearray()
        for (sx, sy, sth), r in zip(self._sonar, ranges, strict=False):
            if not math.isfinite(r):
                continue  # no echo (inf) or no fresh reading (nan)
            rm = r / 1000.0
            data += struct.pack("<fff", sx + rm * math.cos(sth), sy + rm * math.sin(sth), 0.0)
        return fg.PointCloud(timestamp=stamp, frame_id="base_link", pose=self._identity,
                             point_stride=12, fields=self._cloud_fields, data=bytes(data))

    def _emit_cycle(self, r: CycleRecord) -> None:
        fg = self._fg
        stamp, ns = self._stamp(r.t)
        goal = (r.goal_x_mm, r.goal_y_mm)
        goal_msg = None
        if goal != self._last_goal or r.t - self._last_goal_t >= _GOAL_PERIOD_S:
            self._last_goal, self._last_goal_t = goal, r.t
            heading = math.atan2(goal[1] - r.y_mm, goal[0] - r.x_mm)
            goal_msg = fg.PoseInFrame(timestamp=stamp, frame_id="map",
                                      pose=self._pose(goal[0] / 1000.0, goal[1] / 1000.0, heading))
        fused = json.dumps({
            "t": r.t, "cycle": r.cycle, "v_mm_s": r.fused_v_mm_s, "w_deg_s": r.fused_w_deg_s,
            "total_energy": _finite_or_none(r.total_energy), "phase": r.phase,
            "d_min_mm": _finite_or_none(r.d_min_mm), "d_left_mm": _finite_or_none(r.d_left_mm),
            "d_right_mm": _finite_or_none(r.d_right_mm),
            "goal_distance_mm": math.hypot(goal[0] - r.x_mm, goal[1] - r.y_mm),
            "compute_us": r.compute_s * 1e6,
        }).encode()
        per = [(c.name, json.dumps({
            "t": r.t, "v_mm_s": c.v_mm_s, "w_deg_s": c.w_deg_s,
            "energy": _finite_or_none(c.energy),
            "covariance_v": _finite_or_none(c.covariance_v),
            "covariance_w": _finite_or_none(c.covariance_w),
            "active": c.active, "in_context": c.in_context, "eliminated": c.name in r.eliminated,
        }).encode()) for c in r.controllers]
        with self._lock:
            for c in self._targets():
                if goal_msg is not None:
                    c.goal.log(goal_msg, log_time=ns)
                c.fused.log(fused, log_time=ns)
                for name, data in per:
                    c.controller(name).log(data, log_time=ns)

    def _emit_command(self, s: CommandSample) -> None:
        _, ns = self._stamp(s.t)
        data = json.dumps({"t": s.t, "cycle": s.cycle, "vel_mm_s": s.vel_mm_s,
                           "rvel_deg_s": s.rvel_deg_s}).encode()
        with self._lock:
            for c in self._targets():
                c.command.log(data, log_time=ns)

    def _emit_grid(self, g: GridSample) -> None:
        """The grid as RGBA cells (unknown clear, free pale, occupied dark) with the
        occupancy itself (int8: -1 unknown, else percent) beside them."""
        fg = self._fg
        stamp, ns = self._stamp(g.t)
        occ = np.frombuffer(g.cells, dtype=np.int8)
        cells = np.empty((occ.size, _GRID_CELL_BYTES), dtype=np.uint8)
        shade = (255.0 - 2.3 * np.clip(occ, 0, 100)).astype(np.uint8)  # 255 free .. 25 occupied
        cells[:, 0] = cells[:, 1] = cells[:, 2] = shade
        cells[:, 3] = np.where(occ < 0, 0, 160 + (occ.astype(np.int16) * 95) // 100)
        cells[:, 4] = occ.view(np.uint8)
        res = g.resolution_mm / 1000.0
        u8, i8 = fg.PackedElementFieldNumericType.Uint8, fg.PackedElementFieldNumericType.Int8
        fields = [fg.PackedElementField(name=name, offset=i, type=u8)
                  for i, name in enumerate(("red", "green", "blue", "alpha"))]
        fields.append(fg.PackedElementField(name="occupancy", offset=4, type=i8))
        msg = fg.Grid(timestamp=stamp, frame_id="map",
                      pose=self._pose(g.origin_x_mm / 1000.0, g.origin_y_mm / 1000.0, 0.0),
                      column_count=g.width, cell_size=fg.Vector2(x=res, y=res),
                      row_stride=g.width * _GRID_CELL_BYTES, cell_stride=_GRID_CELL_BYTES,
                      fields=fields, data=cells.tobytes())
        with self._lock:
            for c in self._targets():
                c.grid.log(msg, log_time=ns)

    # --- end ---------------------------------------------------------------------------------
    def close(self, timeout_s: float = 5.0) -> None:
        """Log what is queued, stop the server, finish the MCAP file. Idempotent."""
        if not self.stop_worker(timeout_s):
            return
        self._shutdown_sdk()
        if self._dropped:
            _log.warning("foxglove view dropped %d records (its queue was full)", self._dropped)

    def _shutdown_sdk(self) -> None:
        with self._lock:
            if self._server is not None:
                try:
                    self._server.stop()
                except Exception:  # noqa: BLE001
                    _log.exception("stopping the Foxglove server failed")
                self._server = None
            if self._writer is not None:
                try:
                    self._writer.close()
                except Exception:  # noqa: BLE001
                    _log.exception("finishing the Foxglove MCAP writer failed")
                self._writer = None
            for c in self._targets():
                c.close()

    def __enter__(self) -> FoxgloveView:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _resender(view: FoxgloveView) -> Any:
    """WebSocket server listener: a client subscribing to the map gets it again."""
    from foxglove.websocket import ServerListener

    class Resender(ServerListener):
        def on_subscribe(self, client: Any, channel: Any) -> None:
            if getattr(channel, "topic", None) == TOPICS["map"]:
                view.resend_scene()

    return Resender()


def open_view(robot: str, *, live: tuple[str, int] | None, record: Path | None,
              **kwargs: Any) -> FoxgloveView | None:
    """A FoxgloveView when a live server is asked for, or a recording and the SDK is installed.

    ``--foxglove`` without the SDK raises VizUnavailable; a recording without it returns None
    (the caller keeps the JSON-only recorder and says so).
    """
    if live is None and (record is None or not sdk_available()):
        return None
    return FoxgloveView(robot, live=live, record=record, **kwargs)
