"""`p2dx run`: connect to a robot (real or emulated) and navigate to a goal."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from fusion_runtime.cli.common import (
    add_localization_args,
    add_safety_args,
    add_telemetry_args,
    foxglove_address,
    install_sigterm,
    load_cfg,
    localization_factory,
    parse_xy,
)
from fusion_runtime.cli.errors import UsageError
from fusion_runtime.cli.progress import LinkRateWarning, ProgressLine, RecoveryNote
from fusion_runtime.config import Config
from fusion_runtime.fusion.core import engine_line
from fusion_runtime.map_mission import MapMission, MapMissionError, plan_map_mission
from fusion_runtime.mission import MissionOptions, run_mission
from fusion_runtime.report.run_folder import write_metrics
from fusion_runtime.safety import exit_code
from fusion_runtime.telemetry.foxglove import VIZ_EXTRA_HINT, open_view
from p2dx_bridge.params import params_for

__all__ = ["add_run_parser", "cmd_run"]


def _map_mission(args: argparse.Namespace, cfg: Config) -> MapMission | None:
    """The planned map mission of --map (None without it); UsageError (exit 2) when the map,
    a name or the route fails, before anything moves."""
    if args.map is None:
        if args.start is not None:
            raise UsageError("--start needs --map (without a map the start is the odometry "
                             "origin)")
        return None
    try:
        mission = plan_map_mission(args.map, args.goal, args.start, cfg)
    except MapMissionError as exc:
        raise UsageError(str(exc)) from None
    r = mission.route
    print(f"p2dx run: route {mission.start_name} -> {mission.goal_name}: "
          f"{r.length_mm / 1000:.2f} m, {len(mission.names)} waypoints "
          f"({', '.join(mission.names)}), clearance {mission.clearance_mm:.0f} mm; expected "
          f"odometry error {mission.expected_drift_mm / 1000:.2f} m", file=sys.stderr)
    return mission


def cmd_run(args: argparse.Namespace) -> int:
    """Connect to a robot and navigate to --goal; 0 when reached, 1 otherwise, 130 on Ctrl-C."""
    cfg = load_cfg(args)
    mission = _map_mission(args, cfg)
    goal = mission.goal if mission is not None else parse_xy(args.goal, "--goal")
    # the options checked before anything opens; the view is given the localizer below
    make_localizer = localization_factory(args, mission.world if mission else None,
                                          mission.start if mission else None, cfg)
    install_sigterm()
    follower = mission.follower(cfg) if mission is not None else None
    progress = ProgressLine(enabled=not args.quiet, route=follower)
    out = Path(args.out) if args.out else None
    record = Path(args.record) if args.record else None
    sonar = [(p.x_mm, p.y_mm, p.th_deg) for p in params_for(cfg.robot.subtype or "p2dx").sonar_poses]
    view = open_view(cfg.robot.name, live=foxglove_address(args), record=record, sonar_poses=sonar)
    if view is None and record is not None:
        print(f"p2dx run: {record} gets the JSON channels only; for Foxglove channels: "
              f"{VIZ_EXTRA_HINT}", file=sys.stderr)
    if view is not None and view.url is not None:
        print(f"foxglove: live view on {view.url}", file=sys.stderr, flush=True)
    if make_localizer is not None:
        make_localizer = localization_factory(args, mission.world if mission else None,
                                              mission.start if mission else None, cfg, view)
        how = ("over the whole map (global)" if args.global_localization
               else f"from {mission.start_name if mission else '?'}")
        print(f"p2dx run: localization: sonar MCL on the map, {how}", file=sys.stderr)
    # the loop calls only the methods a listener has (LinkRateWarning hears health alone)
    listeners: list[Any] = [LinkRateWarning(), RecoveryNote(),
                            *([view] if view is not None else [])]
    opts = MissionOptions(port=args.port, goal_mm=goal, cfg=cfg, out_dir=out, record=record,
                          progress=progress, route=follower,
                          map_world=mission.world if mission is not None else None,
                          origin=mission.start if mission is not None else (0.0, 0.0, 0.0),
                          run_info=mission.run_info(cfg) if mission is not None else {},
                          extra_listeners=listeners,
                          on_connected=lambda d: print(f"clock: {d.robot_clock.describe()}\n"
                                                       f"{engine_line(cfg)}",
                                                       file=sys.stderr, flush=True),
                          record_sink=view.json_sink() if view is not None and record else None,
                          make_localizer=make_localizer)
    try:
        outcome = run_mission(opts)
    except KeyboardInterrupt:
        progress.done()
        print("p2dx run: interrupted; robot stopped (VEL 0, ENABLE 0, CLOSE sent)",
              file=sys.stderr)
        return 130
    finally:
        if view is not None:
            view.close()
    progress.done()
    res = outcome.result
    if out is not None:
        if mission is not None:
            outcome.metrics["ideal"] = mission.ideal(cfg)
            outcome.metrics["odometry_drift_expected_m"] = mission.expected_drift_mm / 1000.0
        else:
            # Without a map the route's ideals are unknown: only the robot's top speed is.
            outcome.metrics["ideal"] = {"average_velocity_mm_s": cfg.metrics.v_max_mm_s}
        write_metrics(out, outcome.metrics)
    print(f"p2dx run: {res.outcome}: {res.message}; final error {res.final_error_mm / 1000:.3f} m "
          f"after {res.cycles} cycles")
    if res.outcome == "interrupted":
        print("p2dx run: robot stopped (VEL 0, RVEL 0, ENABLE 0, CLOSE sent)", file=sys.stderr)
    return exit_code(res.outcome)


def add_run_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register `p2dx run`."""
    r = sub.add_parser("run", help="navigate a robot to a goal with the fused controllers")
    r.add_argument("--port", required=True, help="serial device, pty path or socket://HOST:PORT")
    r.add_argument("--goal", required=True,
                   help="X,Y in metres (odometry frame at connect); with --map: map frame, or "
                        "the name of a Goal/GoalWithHeading/Dock cairn")
    r.add_argument("--map", metavar="FILE.map",
                   help="ARIA/Mapper3 map (or a built-in world): plan a route to the goal and "
                        "follow its waypoints; poses are reported in the map frame")
    r.add_argument("--start", metavar="NAME|X,Y,TH",
                   help="with --map: where the robot stands (m, m, deg, or a cairn name); "
                        "default the map's RobotHome, else its Dock")
    r.add_argument("--config", help="TOML configuration (see config/default.toml)")
    r.add_argument("--out", help="write a run folder here (cycles, states, metrics)")
    r.add_argument("--on-link-loss", choices=("stop", "resume"),
                   help="after a lost link (default from config)")
    r.add_argument("--quiet", action="store_true", help="no live status line")
    add_localization_args(r)
    add_safety_args(r)
    add_telemetry_args(r)
    r.set_defaults(func=cmd_run)
