"""`p2dx run`, `p2dx demo`, `p2dx report`, `p2dx listen`: missions, the paper's experiment,
reports and live telemetry."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path
from typing import Any

from fusion_runtime.cli_errors import UsageError
from fusion_runtime.config import Config, ConfigError, load_config, with_overrides
from fusion_runtime.records import CycleRecord

__all__ = ["add_run_parsers", "parse_xy"]


def parse_xy(text: str, what: str) -> tuple[float, float]:
    """``"X,Y"`` in metres -> (mm, mm); UsageError naming the option otherwise."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = float(parts[0]), float(parts[1])
    except ValueError:
        raise UsageError(f"{what}: expected X,Y in metres, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)) or abs(x) > 1000 or abs(y) > 1000:
        raise UsageError(f"{what}: {text!r} is not a finite position within 1000 m")
    return x * 1000.0, y * 1000.0


def _load_cfg(args: argparse.Namespace) -> Config:
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    tel = cfg.telemetry
    changes: dict[str, Any] = {}
    if getattr(args, "no_telemetry", False):
        changes["enabled"] = False
    if getattr(args, "zenoh_config", None):
        if not Path(args.zenoh_config).is_file():
            raise UsageError(f"--zenoh-config: no such file {args.zenoh_config}")
        changes["zenoh_config"] = args.zenoh_config
    if getattr(args, "connect", None):
        changes["connect"] = tuple(args.connect)
    if getattr(args, "listen", None):
        changes["listen"] = tuple(args.listen)
    if getattr(args, "accept_commands", False):
        changes["accept_commands"] = True
    if changes:
        cfg = cfg.model_copy(update={"telemetry": tel.model_copy(update=changes)})
    if getattr(args, "on_link_loss", None):
        cfg = cfg.model_copy(update={"loop": cfg.loop.model_copy(update={"on_link_loss": args.on_link_loss})})
    try:
        cfg = with_overrides(
            cfg,
            loop={"on_motors_off": getattr(args, "on_motors_off", None),
                  "on_stall": getattr(args, "on_stall", None),
                  "max_duration_s": getattr(args, "timeout", None)},
            link={"connect_timeout_s": getattr(args, "connect_timeout", None)},
        )
    except ConfigError as exc:
        raise UsageError(str(exc).replace("loop.max_duration_s", "--timeout")
                         .replace("link.connect_timeout_s", "--connect-timeout")) from None
    return cfg


def _install_sigterm() -> None:
    def _raise(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _raise)


class _Progress:
    """A one-line live status on stderr: distance to goal, phase, active controllers."""

    def __init__(self, total_mm: float, enabled: bool, every: int = 5) -> None:
        self.total = max(total_mm, 1.0)
        self.enabled = enabled and sys.stderr.isatty() or enabled == "force"
        self.every = every
        self.last = ""

    def __call__(self, rec: CycleRecord, dist_mm: float) -> None:
        if not self.enabled or rec.cycle % self.every:
            return
        frac = min(1.0, max(0.0, 1.0 - dist_mm / self.total))
        bar = "#" * int(frac * 30)
        active = ",".join(c.name for c in rec.controllers if c.active)
        self.last = (f"\r[{bar:<30s}] {frac * 100:5.1f}%  t={rec.t:6.1f}s  to goal {dist_mm / 1000:5.2f} m  "
                     f"phase {rec.phase}  active {active:<28s}")
        sys.stderr.write(self.last)
        sys.stderr.flush()

    def done(self) -> None:
        if self.enabled and self.last:
            sys.stderr.write("\n")


def _timestamp_dir() -> Path:
    return Path("runs") / time.strftime("%Y%m%d-%H%M%S")


# --------------------------------------------------------------------------------- run
def cmd_run(args: argparse.Namespace) -> int:
    """Connect to a robot and navigate to --goal."""
    from fusion_runtime.mission import MissionOptions, run_mission

    goal = parse_xy(args.goal, "--goal")
    cfg = _load_cfg(args)
    _install_sigterm()
    progress = _Progress(math.hypot(*goal), enabled=not args.quiet)
    out = Path(args.out) if args.out else None
    opts = MissionOptions(port=args.port, goal_mm=goal, cfg=cfg, out_dir=out,
                          record=Path(args.record) if args.record else None, progress=progress)
    try:
        outcome = run_mission(opts)
    except KeyboardInterrupt:
        progress.done()
        print("p2dx run: interrupted; robot stopped (VEL 0, ENABLE 0, CLOSE sent)", file=sys.stderr)
        return 130
    progress.done()
    res = outcome.result
    if out is not None:
        import json

        # Without a map the route-dependent ideals are unknown: only safety and v_max are.
        outcome.metrics["ideal"] = {"safety_mm": cfg.metrics.safety_ideal_mm,
                                    "average_velocity_mm_s": cfg.metrics.v_max_mm_s}
        (out / "metrics.json").write_text(json.dumps(_jsonable(outcome.metrics), indent=2, sort_keys=True) + "\n")
    print(f"p2dx run: {res.outcome}: {res.message}; final error {res.final_error_mm / 1000:.3f} m "
          f"after {res.cycles} cycles")
    if res.outcome == "interrupted":
        print("p2dx run: robot stopped (VEL 0, RVEL 0, ENABLE 0, CLOSE sent)", file=sys.stderr)
    from fusion_runtime.safety import exit_code

    return exit_code(res.outcome)


def _jsonable(obj: Any) -> Any:
    from fusion_runtime.report import to_jsonable

    return to_jsonable(obj)


# -------------------------------------------------------------------------------- demo
def cmd_demo(args: argparse.Namespace) -> int:
    """The paper's experiment on an emulated P2DX over a real pty; Table 3 and a run folder."""
    from fusion_runtime.cli_demo import DemoOptions, run_demo

    cfg = _load_cfg(args)
    _install_sigterm()
    opts = DemoOptions(
        world=args.world,
        start=args.start,
        goal=parse_xy(args.goal, "--goal") if args.goal else None,
        seed=args.seed,
        cfg=cfg,
        out_dir=Path(args.out) if args.out else _timestamp_dir(),
        realtime=args.realtime,
        record=Path(args.record) if args.record else None,
        scenario=args.scenario,
        quiet=args.quiet,
        corrupt=args.corrupt,
        drop=args.drop,
    )
    return run_demo(opts)


# ------------------------------------------------------------------------------ report
def cmd_report(args: argparse.Namespace) -> int:
    """Rebuild report.md and the plots from a run folder or an .mcap recording."""
    from fusion_runtime.report import format_table3, load_run, rebuild_report

    src = Path(args.run)
    if src.suffix == ".mcap":
        from fusion_runtime.mcap_report import run_folder_from_mcap

        if not src.is_file():
            raise UsageError(f"{src}: no such recording")
        dest = Path(args.out) if args.out else src.with_suffix("")
        run_folder_from_mcap(src, dest)
        src = dest
    if not (src / "cycles.jsonl").is_file():
        raise UsageError(f"{src}: not a run folder (no cycles.jsonl)")
    try:
        report = rebuild_report(src)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    data = load_run(src)
    print(format_table3(data.metrics))
    print(f"report: {report}")
    return 0


# ------------------------------------------------------------------------------ listen
def cmd_listen(args: argparse.Namespace) -> int:
    """Print telemetry as it arrives."""
    from fusion_runtime.listen import run_listen

    connect = args.connect or ["tcp/127.0.0.1:7447"]
    return run_listen(args.key, connect, args.json, args.seconds)


def _add_telemetry_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--zenoh-config", metavar="FILE", help="standard Zenoh JSON5 configuration")
    p.add_argument("--connect", action="append", metavar="ENDPOINT", help="Zenoh endpoint to connect to")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help="Zenoh endpoint to listen on")
    p.add_argument("--no-telemetry", action="store_true", help="do not open a Zenoh session")
    p.add_argument("--accept-commands", action="store_true", help="accept goal/stop inputs over Zenoh")
    p.add_argument("--record", metavar="FILE.mcap", help="record every published sample as MCAP")


def add_safety_args(p: argparse.ArgumentParser) -> None:
    """Watchdog options of `run` (and `demo`); unset = the configuration's values."""
    p.add_argument("--on-motors-off", choices=("stop", "wait"),
                   help="motors stay off after ENABLE retries: end (default) or hold until back")
    p.add_argument("--on-stall", choices=("stop", "backoff"),
                   help="wheels stalled while driving forward: end (default) or reverse and retry")
    p.add_argument("--timeout", type=float, metavar="S",
                   help="mission time limit (default: 4 x straight-line distance at v_max, "
                        ">= 120 s)")
    p.add_argument("--connect-timeout", type=float, metavar="S",
                   help="give up connecting after S s of retries (default 8)")


def add_run_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    r = sub.add_parser("run", help="navigate a robot to a goal with the fused controllers")
    r.add_argument("--port", required=True, help="serial device, pty path or socket://HOST:PORT")
    r.add_argument("--goal", required=True, help="X,Y in metres (odometry frame at connect)")
    r.add_argument("--config", help="TOML configuration (see config/default.toml)")
    r.add_argument("--out", help="write a run folder here (cycles, states, metrics)")
    r.add_argument("--on-link-loss", choices=("stop", "resume"), help="after a lost link (default from config)")
    r.add_argument("--quiet", action="store_true", help="no live status line")
    add_safety_args(r)
    _add_telemetry_args(r)
    r.set_defaults(func=cmd_run)

    d = sub.add_parser("demo", help="the paper's office experiment on the emulator, with Table 3")
    d.add_argument("--world", default="office")
    d.add_argument("--start", help="X,Y[,TH] (m, m, deg); default: the world's start")
    d.add_argument("--goal", help="X,Y (m); default: the world's goal")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--config", help="TOML configuration")
    d.add_argument("--out", help="run folder (default runs/<timestamp>)")
    d.add_argument("--realtime", action="store_true", help="run at robot speed instead of lockstep")
    d.add_argument("--scenario", choices=("office", "common-objective"), default="office")
    d.add_argument("--corrupt", type=float, default=0.0, help="emulator byte corruption rate")
    d.add_argument("--drop", type=float, default=0.0, help="emulator SIP drop rate")
    d.add_argument("--quiet", action="store_true")
    add_safety_args(d)
    _add_telemetry_args(d)
    d.set_defaults(func=cmd_demo)

    rep = sub.add_parser("report", help="rebuild Table 3 and plots from a run folder or .mcap")
    rep.add_argument("run", help="run folder or FILE.mcap")
    rep.add_argument("--out", help="folder to rebuild an .mcap into")
    rep.set_defaults(func=cmd_report)

    lis = sub.add_parser("listen", help="print live telemetry")
    lis.add_argument("--key", default="p2dx/**", help="key expression (default p2dx/**)")
    lis.add_argument("--connect", action="append", metavar="ENDPOINT")
    lis.add_argument("--json", action="store_true", help="raw JSON lines")
    lis.add_argument("--seconds", type=float, default=None, help="stop after N seconds")
    lis.set_defaults(func=cmd_listen)

    try:
        from benchmarks.cli import add_bench_parser
    except ImportError:  # benchmarks not installed
        return
    add_bench_parser(sub)


