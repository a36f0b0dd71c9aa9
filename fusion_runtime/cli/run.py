"""`p2dx run`: connect to a robot (real or emulated) and navigate to a goal."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from fusion_runtime.cli.common import (
    add_safety_args,
    add_telemetry_args,
    foxglove_address,
    install_sigterm,
    load_cfg,
    parse_xy,
)
from fusion_runtime.cli.progress import LinkRateWarning, ProgressLine
from fusion_runtime.mission import MissionOptions, run_mission
from fusion_runtime.report.jsonl import to_jsonable
from fusion_runtime.safety import exit_code
from fusion_runtime.telemetry.foxglove import VIZ_EXTRA_HINT, open_view
from p2dx_bridge.params import params_for

__all__ = ["add_run_parser", "cmd_run"]


def cmd_run(args: argparse.Namespace) -> int:
    """Connect to a robot and navigate to --goal; 0 when reached, 1 otherwise, 130 on Ctrl-C."""
    goal = parse_xy(args.goal, "--goal")
    cfg = load_cfg(args)
    install_sigterm()
    progress = ProgressLine(enabled=not args.quiet)
    out = Path(args.out) if args.out else None
    record = Path(args.record) if args.record else None
    sonar = [(p.x_mm, p.y_mm, p.th_deg) for p in params_for(cfg.robot.subtype or "p2dx").sonar_poses]
    view = open_view(cfg.robot.name, live=foxglove_address(args), record=record, sonar_poses=sonar)
    if view is None and record is not None:
        print(f"p2dx run: {record} gets the JSON channels only; for Foxglove channels: "
              f"{VIZ_EXTRA_HINT}", file=sys.stderr)
    if view is not None and view.url is not None:
        print(f"foxglove: live view on {view.url}", file=sys.stderr, flush=True)
    # the loop calls only the methods a listener has (LinkRateWarning hears health alone)
    listeners: list[Any] = [LinkRateWarning(), *([view] if view is not None else [])]
    opts = MissionOptions(port=args.port, goal_mm=goal, cfg=cfg, out_dir=out, record=record,
                          progress=progress,
                          extra_listeners=listeners,
                          on_connected=lambda d: print(f"clock: {d.robot_clock.describe()}",
                                                       file=sys.stderr, flush=True),
                          record_sink=view.json_sink() if view is not None and record else None)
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
        # Without a map the route's ideals are unknown: only the robot's top speed is.
        outcome.metrics["ideal"] = {"average_velocity_mm_s": cfg.metrics.v_max_mm_s}
        text = json.dumps(to_jsonable(outcome.metrics), indent=2, sort_keys=True) + "\n"
        (out / "metrics.json").write_text(text, encoding="utf-8")
    print(f"p2dx run: {res.outcome}: {res.message}; final error {res.final_error_mm / 1000:.3f} m "
          f"after {res.cycles} cycles")
    if res.outcome == "interrupted":
        print("p2dx run: robot stopped (VEL 0, RVEL 0, ENABLE 0, CLOSE sent)", file=sys.stderr)
    return exit_code(res.outcome)


def add_run_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register `p2dx run`."""
    r = sub.add_parser("run", help="navigate a robot to a goal with the fused controllers")
    r.add_argument("--port", required=True, help="serial device, pty path or socket://HOST:PORT")
    r.add_argument("--goal", required=True, help="X,Y in metres (odometry frame at connect)")
    r.add_argument("--config", help="TOML configuration (see config/default.toml)")
    r.add_argument("--out", help="write a run folder here (cycles, states, metrics)")
    r.add_argument("--on-link-loss", choices=("stop", "resume"),
                   help="after a lost link (default from config)")
    r.add_argument("--quiet", action="store_true", help="no live status line")
    add_safety_args(r)
    add_telemetry_args(r)
    r.set_defaults(func=cmd_run)
