"""One navigation mission end to end: connect, run the loop with its listeners (run folder,
metrics, telemetry, recording), stop the robot, and gather the results."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fusion_runtime.config import Config, LinkConfig, config_to_dict
from fusion_runtime.envelope import map_envelope
from fusion_runtime.fusion.core import FusionCore
from fusion_runtime.loop import ControlLoop, LoopListener, RunResult
from fusion_runtime.mapping import replanner_for
from fusion_runtime.records import CycleRecord, PoseCorrector
from fusion_runtime.report.jsonl import to_jsonable
from fusion_runtime.report.run_folder import MetricsListener, RunFolderWriter
from fusion_runtime.safety import exit_code
from fusion_runtime.waypoints import WaypointFollower
from p2dx_bridge.driver import Driver, DriverSettings
from p2dx_bridge.errors import ConnectError, TransportError
from p2dx_bridge.params import RobotParams
from p2dx_maps.world import World

__all__ = ["MissionOptions", "MissionOutcome", "run_mission", "driver_settings", "write_failed_run",
           "clock_info", "fusion_cycle_info", "telemetry_settings"]



@dataclass(slots=True)
class MissionOptions:
    """Where to connect, where to go and what to keep."""

    port: str
    goal_mm: tuple[float, float]
    cfg: Config
    out_dir: Path | None = None
    record: Path | None = None
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)  # world pose of the odometry origin
    route: WaypointFollower | None = None  # a map mission's waypoints (world frame)
    run_info: dict[str, Any] = field(default_factory=dict)
    progress: Callable[[CycleRecord, float], None] | None = None
    extra_listeners: list[LoopListener] = field(default_factory=list)
    # A telemetry sink that records the JSON channels instead of McapRecorder(record), e.g. the
    # Foxglove view's MCAP writer; its owner closes it after the mission.
    record_sink: Any = None
    # The loop keeps no wall-clock pace (lockstep with an emulator): telemetry and recordings
    # wait for their worker rather than drop samples when it falls behind.
    lossless_telemetry: bool = False
    # Builds the driver (default: Driver over the port); a batch run joins it to an emulator.
    make_driver: Callable[[str, DriverSettings], Driver] | None = None
    # Called once connected, before the first cycle (e.g. to tell the user which clock runs).
    on_connected: Callable[[Driver], None] | None = None
    # Builds the localizer once the robot's parameters are known (a map mission's, None =
    # dead reckoning); the loop feeds it after each command.
    make_localizer: Callable[[RobotParams], PoseCorrector] | None = None
    # the map ``route`` was planned on: the sonar grid starts from it, and the route is
    # checked against what the sonar finds and replanned round it
    map_world: World | None = None


@dataclass(slots=True)
class MissionOutcome:
    """What the mission produced."""

    result: RunResult
    metrics: dict[str, Any]
    telemetry_dropped: int = 0
    rejected_inputs: int = 0
    sips: int = 0  # SIPs the driver decoded
    bad_checksum: int = 0
    bad_count: int = 0
    resyncs: int = 0


#: the `link` keys that are DriverSettings fields of the same name and meaning
LINK_TO_DRIVER: tuple[str, ...] = tuple(
    name for name in LinkConfig.model_fields if name in DriverSettings.__dataclass_fields__)


def driver_settings(cfg: Config) -> DriverSettings:
    """Driver behaviour from the `link` section (each key a DriverSettings field of the same
    name) and the `robot` section (the subtype and parameter overrides)."""
    link = {name: getattr(cfg.link, name) for name in LINK_TO_DRIVER}
    return DriverSettings(**link, subtype=cfg.robot.subtype,
                          params_overrides=dict(cfg.robot.params))


def telemetry_settings(cfg: Config) -> Any:
    """The Zenoh session and publisher settings of the ``telemetry`` and ``robot`` sections
    (a TelemetrySettings; zenoh imported only here)."""
    from fusion_runtime.telemetry.session import TelemetrySettings

    t = cfg.telemetry
    return TelemetrySettings(
        robot=cfg.robot.name, mode=t.mode, listen=list(t.listen), connect=list(t.connect),
        multicast_scouting=t.multicast_scouting, zenoh_config=t.zenoh_config,
        accept_commands=t.accept_commands, queue_size=t.queue_size,
        max_payload_bytes=t.max_payload_bytes, health_period_s=t.health_period_s,
    )


def _telemetry(cfg: Config, metrics: MetricsListener, recorder: Any,
               lossless: bool = False) -> tuple[Any, list[Any]]:
    """(inputs-capable telemetry or None, listeners) as configured; zenoh imported only here.
    ``lossless``: samples wait for the publisher thread rather than drop."""
    listeners: list[Any] = []
    sinks: list[Any] = [recorder] if recorder is not None else []
    if cfg.telemetry.enabled:
        from fusion_runtime.telemetry.publisher import ZenohTelemetry

        settings = telemetry_settings(cfg)
        tel = ZenohTelemetry(settings, lambda: config_to_dict(cfg), metrics.snapshot, sinks,
                             lossless=lossless)
        listeners.append(tel)
        return tel, listeners
    if sinks:
        from fusion_runtime.telemetry.publisher import TelemetryFanout

        fan = TelemetryFanout(cfg.robot.name, sinks, queue_size=cfg.telemetry.queue_size,
                              health_period_s=cfg.telemetry.health_period_s, lossless=lossless)
        listeners.append(fan)
        return fan, listeners
    return None, listeners


def run_mission(opts: MissionOptions) -> MissionOutcome:
    """Connect, navigate to the goal, always stop the robot; raises on connect failures."""
    cfg = opts.cfg
    driver = (opts.make_driver or Driver)(opts.port, driver_settings(cfg))
    metrics = MetricsListener(cfg.metrics.smoothness_period_s)
    writer: RunFolderWriter | None = None
    tel: Any = None
    # Telemetry first: a busy port or bad Zenoh file is reported before the robot is touched.
    recorder: Any = opts.record_sink
    if recorder is None and opts.record is not None:
        from fusion_runtime.telemetry.recorder import McapRecorder

        recorder = McapRecorder(opts.record)
    tel, tel_listeners = _telemetry(cfg, metrics, recorder, opts.lossless_telemetry)
    try:
        try:
            info = driver.connect()
        except ConnectError as exc:
            if opts.out_dir is not None:
                write_failed_run(opts.out_dir, opts, "connect_failed", str(exc))
            raise
        poses = [(p.x_mm, p.y_mm, p.th_deg) for p in info.params.sonar_poses]
        core = FusionCore(cfg, poses)
        localizer = opts.make_localizer(info.params) if opts.make_localizer is not None else None
        # a route round what the sonar found: without a map when no progress is made, on a
        # map also when the route runs into something the map does not have
        replanner = (replanner_for(poses, opts.origin[:2], cfg, opts.map_world)
                     if opts.route is None or opts.map_world is not None else None)
        listeners: list[Any] = [metrics, *tel_listeners, *opts.extra_listeners]
        run_info = {"robot": {"name": info.name, "class": info.robot_class, "subclass": info.subclass},
                    "sonar_poses": poses, "goal": list(opts.goal_mm), "config": config_to_dict(cfg),
                    "clock": clock_info(driver), "fusion_cycle": fusion_cycle_info(core),
                    "pose_source": localizer.source if localizer is not None else "odometry",
                    **opts.run_info}
        if opts.on_connected is not None:
            opts.on_connected(driver)
        if recorder is not None:
            # the run's description travels in the recording: `p2dx report X.mcap` needs no more
            recorder.write_metadata("p2dx.run", {"json": json.dumps(to_jsonable(run_info))})
        if opts.out_dir is not None:
            writer = RunFolderWriter(opts.out_dir, run_info)
            listeners.insert(0, writer)

        def reconnect() -> bool:
            return _reconnect(driver, cfg)

        loop = ControlLoop(
            driver, core, cfg, listeners,
            telemetry=tel,
            reconnect=reconnect, progress=opts.progress, origin=opts.origin, route=opts.route,
            frame="map" if opts.run_info.get("frame") == "map" else "odometry",
            localizer=localizer, replanner=replanner,
            envelope=map_envelope(cfg, opts.map_world if opts.route is not None else None),
        )
        result = loop.run(opts.goal_mm)
    finally:
        driver.close()
        if tel is not None:
            tel.close()
        if writer is not None:
            writer.close()
    snap = metrics.snapshot()
    snap["goal_reached"] = result.outcome == "goal"
    snap["final_error_m"] = result.final_error_mm / 1000.0
    snap["outcome"] = result.outcome
    snap["message"] = result.message
    snap["exit_code"] = exit_code(result.outcome)
    snap["mission_elapsed_s"] = result.elapsed_s
    snap["reconnects"] = result.reconnects
    snap["safety"] = dict(result.safety)
    snap["clock"] = clock_info(driver)
    snap["fusion_cycle"] = fusion_cycle_info(core)
    if localizer is not None:
        snap["localization"] = localizer.stats()
    if driver.info is not None:
        snap["connect"] = {"tries": driver.info.tries, "sync_packets": driver.info.attempts,
                           "resent": driver.info.resent, "unverified": list(driver.info.unverified)}
    rejected = tel.rejected_total if tel is not None else 0
    dec = driver.decoder
    return MissionOutcome(result, snap, tel.dropped if tel is not None else 0, rejected,
                          sips=driver.sips_total, bad_checksum=driver.bad_checksum_total,
                          bad_count=driver.bad_count_total, resyncs=dec.resyncs)


def fusion_cycle_info(core: FusionCore) -> dict[str, str]:
    """Which fusion cycle ran the mission (C or Python) and why, for run.json and metrics.json."""
    return {"engine": core.engine, "reason": core.engine_reason}


def clock_info(driver: Driver) -> dict[str, Any]:
    """Which clock ran the mission, for run.json and metrics.json."""
    rc = driver.robot_clock
    return {"requested": rc.requested, "mode": rc.mode, "source": rc.source,
            "restarts": rc.restarts}


def write_failed_run(out_dir: Path, opts: MissionOptions, outcome: str, message: str) -> None:
    """A complete run folder for a mission that never started (connect failed): run.json, the
    empty streams, and metrics.json with the outcome, message and exit code 1."""
    run_info = {"goal": list(opts.goal_mm), "config": config_to_dict(opts.cfg), **opts.run_info}
    writer = RunFolderWriter(out_dir, run_info)
    writer.finish({"outcome": outcome, "message": message, "exit_code": 1,
                   "goal_reached": False})


def _reconnect(driver: Driver, cfg: Config) -> bool:
    """Re-open and re-handshake with bounded exponential backoff; True once connected. Waits
    on the driver's clock (the wall clock, or simulated time on a batch link)."""
    delay = cfg.loop.reconnect_backoff_min_s
    deadline = driver.clock() + max(10.0, cfg.link.sip_timeout_s * 20)
    driver.close()
    while driver.clock() < deadline:
        driver.sleep(delay)
        try:
            driver.open()
            driver.connect()
            return True
        except (ConnectError, TransportError):
            driver.close()
            delay = min(cfg.loop.reconnect_backoff_max_s, delay * 2)
    return False
