"""`p2dx demo`: the paper's experiment on an emulated P2DX, Table 3 beside the paper's numbers."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fusion_runtime.cli.common import (
    add_safety_args,
    add_telemetry_args,
    foxglove_address,
    install_sigterm,
    load_cfg,
    parse_xy,
    timestamp_dir,
)
from fusion_runtime.cli.errors import UsageError
from fusion_runtime.cli.progress import ProgressLine
from fusion_runtime.cli.sim import add_sonar_model_arguments, sonar_model_settings
from fusion_runtime.experiments.common_objective import run_common_objective
from fusion_runtime.experiments.office import DemoOptions, run_office_mission
from fusion_runtime.fusion.core import engine_line
from fusion_runtime.report.document import format_table3

__all__ = ["add_demo_parser", "cmd_demo", "run_demo"]


def run_demo(opts: DemoOptions) -> int:
    """Run the scenario, print Table 3 and where the run folder is; the mission's exit code."""
    if opts.scenario == "common-objective":
        return run_common_objective(opts)
    if opts.cfg is not None:
        print(engine_line(opts.cfg), file=sys.stderr, flush=True)
    progress = ProgressLine(enabled=not opts.quiet)
    try:
        res = run_office_mission(opts, progress=progress)
    except KeyboardInterrupt:
        print("p2dx demo: interrupted; robot stopped", file=sys.stderr)
        return 130
    finally:
        progress.done()
    m = res.metrics
    print(format_table3(m))
    print(f"goal reached: {m['goal_reached']}  final error: {m['final_error_m']:.3f} m  "
          f"collisions: {m['collisions']}  outcome: {m.get('outcome')}")
    p50, p99 = m.get("cycle_compute_us_p50"), m.get("cycle_compute_us_p99")
    if p50 is not None:
        print(f"cycle compute: p50 {p50:.0f} µs, p99 {p99:.0f} µs")
    print(f"run folder: {res.out_dir}  "
          "(report.md, path.png, energy.png, covariances.png, commands.png)")
    return res.exit_code


# Options of the office mission that the common-objective scenario has no use for.
_OFFICE_ONLY = (("--world", "world", "office"), ("--start", "start", None), ("--goal", "goal", None),
                ("--corrupt", "corrupt", 0.0), ("--drop", "drop", 0.0), ("--record", "record", None),
                ("--zenoh-config", "zenoh_config", None), ("--connect", "connect", None),
                ("--listen", "listen", None), ("--accept-commands", "accept_commands", False),
                ("--realtime", "realtime", False), ("--sonar-noise", "sonar_noise", 0.0),
                ("--sonar-model", "sonar_model", "single"), ("--sonar-throwaway", "sonar_throwaway", 0.0))


def cmd_demo(args: argparse.Namespace) -> int:
    """The paper's experiment on an emulated P2DX over a real pty; Table 3 and a run folder."""
    if args.scenario == "common-objective":
        ignored = [opt for opt, attr, default in _OFFICE_ONLY if getattr(args, attr) != default]
        if ignored:
            raise UsageError(f"{', '.join(ignored)}: not used by --scenario common-objective "
                             "(it runs its own corridor, with no telemetry)")
    cfg = load_cfg(args)
    install_sigterm()
    opts = DemoOptions(
        world=args.world,
        start=args.start,
        goal=parse_xy(args.goal, "--goal") if args.goal else None,
        seed=args.seed,
        cfg=cfg,
        out_dir=Path(args.out) if args.out else timestamp_dir(),
        realtime=args.realtime,
        record=Path(args.record) if args.record else None,
        scenario=args.scenario,
        quiet=args.quiet,
        corrupt=args.corrupt,
        drop=args.drop,
        sonar_noise_mm=args.sonar_noise,
        **sonar_model_settings(args),  # type: ignore[arg-type]
        foxglove=foxglove_address(args),
        # the emulator in a process of its own keeps the GIL to the loop; the Foxglove view of
        # the truth (live, or in the recording's /truth channels) needs it in this one
        link="pty" if args.foxglove is not None or args.record else "process",
    )
    return run_demo(opts)


def add_demo_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register `p2dx demo`."""
    d = sub.add_parser("demo", help="the paper's office experiment on the emulator, with Table 3")
    d.add_argument("--world", default="office")
    d.add_argument("--start", help="X,Y[,TH] (m, m, deg); default: the world's start")
    d.add_argument("--goal", help="X,Y (m); default: the world's goal")
    d.add_argument("--seed", type=int, default=0,
                   help="seed of the emulator's noise and faults (--sonar-noise, --sonar-throwaway, "
                        "--corrupt, --drop); with none of them set every seed gives the same run")
    d.add_argument("--config", help="TOML configuration")
    d.add_argument("--out", help="run folder (default runs/<timestamp>)")
    d.add_argument("--realtime", action="store_true", help="run at robot speed instead of lockstep")
    d.add_argument("--scenario", choices=("office", "common-objective"), default="office")
    d.add_argument("--corrupt", type=float, default=0.0, help="emulator byte corruption rate")
    d.add_argument("--drop", type=float, default=0.0, help="emulator SIP drop rate")
    d.add_argument("--sonar-noise", type=float, default=0.0, metavar="MM",
                   help="emulator sonar noise std (mm)")
    add_sonar_model_arguments(d)
    d.add_argument("--quiet", action="store_true")
    add_safety_args(d)
    add_telemetry_args(d)
    d.set_defaults(func=cmd_demo)
