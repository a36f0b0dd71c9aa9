"""`p2dx serve`: the robot service that stays up, commanded over Zenoh (docs/service.md)."""

from __future__ import annotations

import argparse
import os
import re
import sys
import threading
from pathlib import Path
from typing import Any

from fusion_runtime.cli.common import (
    add_localization_args,
    add_zenoh_args,
    foxglove_address,
    install_sigterm,
    load_cfg,
    localization_factory,
)
from fusion_runtime.cli.errors import UsageError
from fusion_runtime.config import Config
from fusion_runtime.fusion.core import engine_line
from fusion_runtime.map_mission import MapMissionError, load_map_world, place_pose
from fusion_runtime.service.service import RobotService
from fusion_runtime.service.zenoh_side import ZenohSide
from fusion_runtime.telemetry.foxglove import open_view
from p2dx_bridge.params import params_for
from p2dx_interface.keys import validate_robot_name

__all__ = ["add_serve_parser", "cmd_serve"]

_NAMESPACE = re.compile(r"^/$|^(/[A-Za-z_][A-Za-z0-9_]*)+$")


def _config(args: argparse.Namespace) -> Config:
    cfg = load_cfg(args)
    if args.robot is not None:
        try:
            validate_robot_name(args.robot)
        except ValueError as exc:
            raise UsageError(f"--robot: {exc}") from None
        cfg = cfg.model_copy(update={"robot": cfg.robot.model_copy(update={"name": args.robot})})
    return cfg


def _ros_options(args: argparse.Namespace) -> None:
    """Check --ros-namespace and --ros-domain, and that the ros2 extra is there for --ros2."""
    if not args.ros2:
        if args.ros_namespace is not None or args.ros_domain is not None:
            raise UsageError("--ros-namespace and --ros-domain need --ros2")
        return
    if args.ros_namespace is not None and not _NAMESPACE.match(args.ros_namespace):
        raise UsageError(f"--ros-namespace {args.ros_namespace!r}: a ROS namespace is / or "
                         "/name[/name...] (letters, digits, _; not starting with a digit)")
    if args.ros_domain is not None and not 0 <= args.ros_domain <= 232:
        raise UsageError(f"--ros-domain {args.ros_domain}: a ROS domain id is 0..232 "
                         "(0..101 are safe on every host)")
    from fusion_runtime.ros2.available import require_rclpy

    require_rclpy("--ros2")


_TEARDOWN_S = 10.0  # wall s the Zenoh and ROS teardown may take after the robot is stopped


def _exit_stuck() -> None:
    """The teardown hung: say so and exit 0 (the robot was stopped before it began)."""
    print(f"p2dx serve: closing the Zenoh/ROS sessions took over {_TEARDOWN_S:g} s; exiting "
          "anyway (the robot was stopped)", file=sys.stderr, flush=True)
    os._exit(0)


def cmd_serve(args: argparse.Namespace) -> int:
    """Serve the robot until SIGTERM or Ctrl-C; 0 then (the robot stopped), 2 for a usage or
    configuration error before anything starts."""
    cfg = _config(args)
    _ros_options(args)
    world = None
    start = (0.0, 0.0, 0.0)
    start_name = "odometry origin"
    if args.map is not None:
        try:
            world = load_map_world(args.map)
            start, start_name = place_pose(world, args.start)
        except MapMissionError as exc:
            raise UsageError(str(exc)) from None
    elif args.start is not None:
        raise UsageError("--start needs --map (without a map the frame is the odometry at the "
                         "first connect)")
    make_localizer = localization_factory(args, world, start, cfg)
    runs = Path(args.runs) if args.runs else None
    if runs is not None:
        try:
            runs.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"--runs {runs}: {exc.strerror or exc}") from None
    params = params_for(cfg.robot.subtype or "p2dx")
    sonar = [(p.x_mm, p.y_mm, p.th_deg) for p in params.sonar_poses]
    view = open_view(cfg.robot.name, live=foxglove_address(args), record=None, sonar_poses=sonar)
    if make_localizer is not None and view is not None:
        make_localizer = localization_factory(args, world, start, cfg, view)
    install_sigterm()
    zside: ZenohSide | None = None
    ran = False  # the service ran, and stopped the robot
    ros: Any = None
    listeners: list[Any] = [view] if view is not None else []
    try:
        if cfg.telemetry.enabled:
            from fusion_runtime.telemetry.session import EndpointInUse

            try:
                zside = ZenohSide(cfg)
            except EndpointInUse as exc:
                # not a configuration error: the port may be free again soon (systemd retries)
                print(f"p2dx serve: telemetry: {exc}", file=sys.stderr)
                return 1
            listeners.insert(0, zside.telemetry)
        if args.ros2:
            from fusion_runtime.ros2.bridge import DEFAULT_NAMESPACE, RosBridge

            ros = RosBridge(cfg.robot.name, params.sonar_poses,
                            min_range_mm=params.sonar_min_range_mm,
                            max_range_mm=params.sonar_max_range_mm,
                            namespace=args.ros_namespace or DEFAULT_NAMESPACE,
                            domain_id=args.ros_domain, world=world,
                            reply_timeout_s=cfg.service.reply_timeout_s,
                            queue_size=cfg.telemetry.queue_size,
                            inbox_size=cfg.telemetry.queue_size)
            ros.start()
            listeners.append(ros)
        service = RobotService(args.port, cfg, world=world,
                               map_path=Path(args.map) if args.map else None, start=start,
                               runs_dir=runs, listeners=listeners,
                               sources=[ros] if ros is not None else [],
                               telemetry=zside.telemetry if zside is not None else None, ros=ros,
                               make_localizer=make_localizer)
        if zside is not None:
            zside.attach(service)
        where = ", ".join(cfg.telemetry.listen) if cfg.telemetry.enabled else "off"
        print(f"p2dx serve: robot {cfg.robot.name!r} on {args.port}; zenoh {where}; frame "
              f"{service.frame.name}" + (f" of {args.map} from {start_name}" if world else "")
              + (f"; localization {'global ' if args.global_localization else ''}sonar MCL"
                 if make_localizer is not None else "; dead reckoning")
              + (f"; run folders in {runs}" if runs is not None else ""),
              file=sys.stderr, flush=True)
        if view is not None and view.url is not None:
            print(f"foxglove: live view on {view.url}", file=sys.stderr, flush=True)
        print(engine_line(cfg), file=sys.stderr, flush=True)
        service.run()
        ran = True
    finally:
        # The robot is stopped and its link closed by now; closing the Zenoh and ROS sides
        # must not keep the process from exiting (a query in flight at close was seen to
        # hold it past systemd's stop timeout): past _TEARDOWN_S it exits anyway.
        if ran:
            guard = threading.Timer(_TEARDOWN_S, _exit_stuck)
            guard.daemon = True
            guard.start()
        if ros is not None:
            ros.close()
        if zside is not None:
            zside.close()
        if view is not None:
            view.close()
    print("p2dx serve: stopped; robot stopped (VEL 0, ENABLE 0, CLOSE sent)", file=sys.stderr)
    return 0


def add_serve_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register `p2dx serve`."""
    s = sub.add_parser("serve", help="the robot service: stay connected, take goals, teleop and "
                                     "motors over Zenoh, reconnect forever")
    s.add_argument("--port", required=True, help="serial device, pty path or socket://HOST:PORT")
    s.add_argument("--map", metavar="FILE.map",
                   help="ARIA/Mapper3 map (or a built-in world): goals to its places, routes, "
                        "and the map's frame")
    s.add_argument("--start", metavar="NAME|X,Y,TH",
                   help="with --map: where the robot stands at the first connect (m, m, deg, "
                        "or a place); default the map's RobotHome, else its Dock")
    s.add_argument("--robot", metavar="NAME", help="robot name in the keys (default robot.name)")
    s.add_argument("--config", help="TOML configuration (see config/default.toml)")
    s.add_argument("--runs", metavar="DIR",
                   help="a run folder per goal and events.jsonl go here")
    add_localization_args(s)
    add_zenoh_args(s)
    s.add_argument("--ros2", action="store_true",
                   help="also be a ROS 2 node (RosAria's topics and services; needs the ros2 "
                        "extra; docs/ros2.md)")
    s.add_argument("--ros-namespace", metavar="NS",
                   help="with --ros2: the node's namespace (default /RosAria)")
    s.add_argument("--ros-domain", type=int, metavar="N",
                   help="with --ros2: the ROS domain id (default ROS_DOMAIN_ID, else 0)")
    s.set_defaults(func=cmd_serve)
