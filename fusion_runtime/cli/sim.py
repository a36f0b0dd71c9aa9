"""`p2dx sim` and `p2dx worlds`: run the emulated Pioneer on a pty and/or TCP."""

from __future__ import annotations

import argparse
import math
import signal
import threading
from typing import Any

from fusion_runtime.cli.errors import UsageError
from fusion_runtime.telemetry.schema import TelemetryError
from p2dx_bridge.errors import UnknownRobotType
from p2dx_maps.worlds import list_worlds
from sim_device.device import Battery
from sim_device.emulator import Emulator, EmulatorSettings, open_truth
from sim_device.faults import FaultSettings
from sim_device.serve import BAUD_RATES, ServeOptions, Server, parse_hostport
from sim_device.sonar import SONAR_MODELS

__all__ = ["add_sim_arguments", "cmd_sim", "cmd_worlds", "build_server", "parse_battery",
           "parse_pose", "parse_odometry_bias", "kidnap_settings"]


def parse_pose(text: str) -> tuple[float, float, float]:
    """``"X,Y,TH"`` in metres and degrees -> (mm, mm, deg)."""
    parts = text.split(",")
    if len(parts) not in (2, 3):
        raise UsageError(f"--pose: expected X,Y[,TH] in metres and degrees, got {text!r}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise UsageError(f"--pose: not a number in {text!r}") from None
    th = vals[2] if len(vals) == 3 else 0.0
    return vals[0] * 1000.0, vals[1] * 1000.0, th


def parse_battery(text: str) -> Battery:
    """``"V0[,DROP_PER_HOUR]"`` (V, V per simulated hour) -> Battery; UsageError if bad."""
    parts = text.split(",")
    if len(parts) not in (1, 2):
        raise UsageError(f"--battery: expected V0[,DROP_PER_HOUR] in volts, got {text!r}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise UsageError(f"--battery: not a number in {text!r}") from None
    v0, drop = vals[0], (vals[1] if len(vals) == 2 else 0.0)
    if not (math.isfinite(v0) and v0 >= 0.0):
        raise UsageError(f"--battery: the voltage must be a finite number >= 0, got {text!r}")
    if not (math.isfinite(drop) and drop >= 0.0):
        raise UsageError(f"--battery: the drop per hour must be a finite number >= 0, got {text!r}")
    return Battery(v0, drop)


def parse_odometry_bias(text: str) -> tuple[float, float, float]:
    """``"LEFT,RIGHT,TRACK"`` (ratios measured/true) -> the three factors; UsageError if bad."""
    parts = text.split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise UsageError(f"--odometry-bias: not a number in {text!r}") from None
    if len(vals) != 3 or not all(math.isfinite(v) and 0.5 <= v <= 2.0 for v in vals):
        raise UsageError(f"--odometry-bias: expected LEFT,RIGHT,TRACK, three ratios within "
                         f"0.5..2 such as 1.01,0.995,1.02, got {text!r}")
    return vals[0], vals[1], vals[2]


def kidnap_settings(args: argparse.Namespace) -> dict[str, object]:
    """EmulatorSettings fields from --kidnap-at / --kidnap-to; UsageError if bad or alone."""
    at = getattr(args, "kidnap_at", 0.0) or 0.0
    to = getattr(args, "kidnap_to", None)
    if to is not None and at <= 0.0:
        raise UsageError("--kidnap-to does nothing without --kidnap-at S (S > 0)")
    if at and to is None:
        raise UsageError("--kidnap-at needs --kidnap-to X,Y,TH (where the robot is put)")
    if not (math.isfinite(at) and at >= 0.0):
        raise UsageError(f"--kidnap-at: a finite number of seconds >= 0, got {at}")
    if to is None:
        return {}
    try:
        pose = parse_pose(to)
    except UsageError as exc:
        raise UsageError(str(exc).replace("--pose", "--kidnap-to")) from None
    return {"kidnap_at_s": float(at), "kidnap_to": pose}


def add_sonar_model_arguments(p: argparse.ArgumentParser) -> None:
    """--sonar-model and --sonar-throwaway (shared by `sim` and `demo`)."""
    p.add_argument("--sonar-model", choices=SONAR_MODELS, default="single",
                   help="sonar projection as Stage names it: single (one ray per disc, as AMRISim; "
                        "default) or closest (30 deg cone, nearest hit)")
    p.add_argument("--sonar-throwaway", type=float, default=0.0, metavar="PROB",
                   help="closest only: drop a reading whose cone hits spread >= 400 mm with "
                        "this probability (AMRISim's throwaway; seeded by --seed)")


def sonar_model_settings(args: argparse.Namespace) -> dict[str, object]:
    """EmulatorSettings fields from --sonar-model / --sonar-throwaway; UsageError if bad."""
    prob = getattr(args, "sonar_throwaway", 0.0)
    if not 0.0 <= prob <= 1.0:
        raise UsageError(f"--sonar-throwaway must be within 0..1, got {prob}")
    if prob > 0.0 and args.sonar_model != "closest":
        raise UsageError("--sonar-throwaway needs --sonar-model closest")
    return {"sonar_model": args.sonar_model, "sonar_throwaway_prob": prob}


def add_sim_arguments(p: argparse.ArgumentParser) -> None:
    """Emulator options shared by `sim` (and reused by `demo`)."""
    p.add_argument("--world", default="office", help="built-in world name or a .map file")
    p.add_argument("--pose", help="start pose X,Y,TH (m, m, deg); default: the world's start")
    p.add_argument("--model", default="p2dx", help="robot model: p2dx (default), p3dx, p3dx-sh, p2de")
    p.add_argument("--seed", type=int, default=0, help="seed for noise and faults")
    p.add_argument("--sonar-noise", type=float, default=0.0, metavar="MM", help="sonar noise std (mm)")
    add_sonar_model_arguments(p)
    p.add_argument("--odometry-error", type=float, default=0.0, metavar="REL",
                   help="random wheel error: std of each wheel's relative travel error per step")
    p.add_argument("--odometry-bias", metavar="LEFT,RIGHT,TRACK",
                   help="systematic odometry error: measured/true travel of each wheel and "
                        "measured/true track, e.g. 1.01,0.995,1.02 (default 1,1,1)")
    p.add_argument("--kidnap-at", type=float, default=0.0, metavar="S",
                   help="move the robot S simulated s after the first OPEN, without telling "
                        "its odometry (needs --kidnap-to)")
    p.add_argument("--kidnap-to", metavar="X,Y,TH",
                   help="where --kidnap-at puts it (m, m, deg in the world frame)")
    p.add_argument("--no-dynamics", action="store_true", help="turn off the eq. (1) angular dynamics")
    p.add_argument("--no-uc-time", action="store_true",
                   help="SIPs without uC TIME, as AMRISim and older firmware (hosts then use the wall clock)")
    p.add_argument("--battery", metavar="V0[,DROP_PER_HOUR]",
                   help="battery voltage (V) at the first OPEN (default 13.0), dropping "
                        "DROP_PER_HOUR volts per simulated hour (default 0)")
    p.add_argument("--corrupt", type=float, default=0.0, metavar="RATE", help="fraction of bytes flipped")
    p.add_argument("--drop", type=float, default=0.0, metavar="RATE", help="fraction of SIPs not sent")
    p.add_argument("--stall-ms", type=float, default=0.0, help="SIP stream pause (ms)")
    p.add_argument("--stall-every", type=float, default=0.0, metavar="S", help="pause period (s)")
    p.add_argument("--close-after", type=float, default=0.0, metavar="S", help="close the link after S s")
    p.add_argument("--reopen-after", type=float, default=0.0, metavar="S", help="accept again after S s")
    p.add_argument("--reset-after", type=float, default=0.0, metavar="S",
                   help="send a reset notice after S s")
    p.add_argument("--motors-off-at", type=float, default=0.0, metavar="S",
                   help="press the MOTORS button (motors off, ENABLE ignored) S s after OPEN")
    p.add_argument("--motors-on-at", type=float, default=0.0, metavar="S",
                   help="press it again (motors on) S s after OPEN")
    p.add_argument("--jam-at", type=float, default=0.0, metavar="S",
                   help="jam the wheels for forward motion S s after OPEN (stall bits)")
    p.add_argument("--jam-for", type=float, default=0.0, metavar="S",
                   help="jam length (0 = for good)")
    p.add_argument("--truth", metavar="FILE", help="write ground truth (JSON lines) per SIP cycle")


# An option that acts only together with another: (option, attribute, needed option, needed attr).
_NEEDS: tuple[tuple[str, str, str, str], ...] = (
    ("--stall-ms", "stall_ms", "--stall-every", "stall_every"),
    ("--stall-every", "stall_every", "--stall-ms", "stall_ms"),
    ("--reopen-after", "reopen_after", "--close-after", "close_after"),
)


def check_option_pairs(args: argparse.Namespace) -> None:
    """UsageError for an option given without the one it works with (it would do nothing)."""
    for option, attr, needed, needed_attr in _NEEDS:
        if getattr(args, attr, 0.0) and not getattr(args, needed_attr, 0.0):
            raise UsageError(f"{option} does nothing without {needed}")
    if getattr(args, "lockstep_timeout", None) is not None and not getattr(args, "lockstep", False):
        raise UsageError("--lockstep-timeout does nothing without --lockstep")


#: every FaultSettings field and the `p2dx sim` option that sets it (one table: the settings
#: are built from it and their errors name the option)
FAULT_OPTIONS: tuple[tuple[str, str], ...] = (
    ("corrupt_rate", "--corrupt"), ("drop_rate", "--drop"), ("stall_ms", "--stall-ms"),
    ("stall_every_s", "--stall-every"), ("close_after_s", "--close-after"),
    ("reopen_after_s", "--reopen-after"), ("reset_after_s", "--reset-after"),
    ("motors_off_at_s", "--motors-off-at"), ("motors_on_at_s", "--motors-on-at"),
    ("jam_at_s", "--jam-at"), ("jam_for_s", "--jam-for"),
)


def _dest(option: str) -> str:
    """argparse's attribute for ``option``."""
    return option[2:].replace("-", "_")


def emulator_settings(args: argparse.Namespace) -> EmulatorSettings:
    """The emulator's settings from the `p2dx sim` options; UsageError naming a bad one."""
    check_option_pairs(args)
    try:
        faults = FaultSettings(**{name: getattr(args, _dest(option), 0.0)
                                  for name, option in FAULT_OPTIONS})
    except ValueError as exc:
        text = str(exc)
        for name, option in FAULT_OPTIONS:
            text = text.replace(name, option)
        raise UsageError(text) from None
    return EmulatorSettings(
        world=args.world,
        pose=parse_pose(args.pose) if args.pose else None,
        model=args.model,
        seed=args.seed,
        sonar_noise_mm=args.sonar_noise,
        **sonar_model_settings(args),  # type: ignore[arg-type]
        odometry_error=args.odometry_error,
        odometry_bias=(parse_odometry_bias(args.odometry_bias)
                       if getattr(args, "odometry_bias", None) else (1.0, 1.0, 1.0)),
        **kidnap_settings(args),  # type: ignore[arg-type]
        angular_dynamics=not args.no_dynamics,
        faults=faults,
        uc_time=not args.no_uc_time,
        battery=(parse_battery(args.battery) if getattr(args, "battery", None) is not None
                 else None),
    )


def build_server(settings: EmulatorSettings, options: ServeOptions, truth_path: str | None) -> Server:
    """Build emulator + front ends; clear UsageError for a bad world, model or port."""
    try:
        emu = Emulator(settings, truth=open_truth(truth_path))
    except UnknownRobotType as exc:
        raise UsageError(f"--model: {exc}") from None
    except (OSError, ValueError, LookupError) as exc:
        raise UsageError(f"--world {settings.world}: {exc}") from None
    try:
        return Server(emu, options)
    except OSError as exc:
        where = f"{options.tcp[0]}:{options.tcp[1]}" if options.tcp else (options.link or "pty")
        raise UsageError(f"cannot listen on {where}: {exc.strerror or exc}") from None


def cmd_sim(args: argparse.Namespace) -> int:
    """Run the emulator until Ctrl-C / SIGTERM."""
    try:
        tcp = parse_hostport(args.tcp) if args.tcp else None
    except ValueError as exc:
        raise UsageError(f"--tcp: {exc}") from None
    if args.no_pty and tcp is None:
        raise UsageError("--no-pty needs --tcp HOST:PORT (otherwise nothing could connect)")
    if args.no_pty:
        given = [opt for opt, value in (("--link", args.link), ("--baud", args.baud))
                 if value is not None]
        if given:
            raise UsageError(f"{', '.join(given)}: a pty option, but --no-pty opens no pty")
    if args.speed <= 0:
        raise UsageError(f"--speed must be positive, got {args.speed}")
    if args.baud is not None and args.lockstep:
        raise UsageError("--baud paces the pty in real time; it cannot be combined with --lockstep")
    opts = ServeOptions(
        link=args.link,
        pty=not args.no_pty,
        tcp=tcp,
        lockstep=args.lockstep,
        lockstep_timeout_s=0.1 if args.lockstep_timeout is None else args.lockstep_timeout,
        speed=args.speed,
        max_sim_s=args.seconds,
        baud=args.baud,
    )
    server = build_server(emulator_settings(args), opts, args.truth)
    view = _sim_view(server, args.foxglove)
    stop = threading.Event()

    def _on_signal(signum: int, frame: object) -> None:
        server.stop()
        stop.set()

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    w = server.emu.world
    print(f"p2dx sim: world {w.name}, model {server.emu.params.subtype}, "
          f"sonar {server.emu.settings.sonar_model}, "
          f"clock {'lockstep' if opts.lockstep else f'{opts.speed:g}x real time'}", flush=True)
    if server.pty_path:
        line = f", {args.baud} baud (10 bits per byte)" if args.baud else ""
        print(f"serial device: {server.pty_path}" + (f" (link {args.link})" if args.link else "")
              + line, flush=True)
    if server.tcp_port is not None and tcp is not None:
        print(f"tcp: {tcp[0]}:{server.tcp_port}", flush=True)
    if view is not None:
        print(f"foxglove: live view on {view.url}", flush=True)
    try:
        server.run()
    finally:
        if view is not None:
            view.close()
        server.close()
        c = server.emu.device.counters
        print(f"p2dx sim: stopped after {server.emu.t:.1f} s simulated; sessions {c.sessions}, "
              f"SIPs {c.sips}, commands {c.commands}, collisions {server.emu.robot.collisions}", flush=True)
    return 0


def _sim_view(server: Server, text: str | None) -> Any:
    """The emulator's Foxglove view when ``--foxglove`` is given (SDK imported only then)."""
    if text is None:
        return None
    from fusion_runtime.telemetry.foxglove import parse_foxglove_address, require_sdk
    from sim_device.foxglove_view import SimFoxgloveView

    try:
        host, port = parse_foxglove_address(text)
    except ValueError as exc:
        server.close()
        raise UsageError(f"--foxglove: {exc}") from None
    try:
        require_sdk("--foxglove")
        return SimFoxgloveView(server.emu, host, port)
    except Exception as exc:
        server.close()
        if isinstance(exc, UsageError | TelemetryError):
            raise
        raise UsageError(f"--foxglove: cannot serve on {host}:{port}: {exc}") from None


def cmd_worlds(args: argparse.Namespace) -> int:
    """List the built-in worlds."""
    for name, description in list_worlds():
        print(f"{name:12s} {description}")
    return 0


def add_sim_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("sim", help="run the emulated Pioneer on a pty (and TCP)")
    add_sim_arguments(p)
    p.add_argument("--link", help="keep a symlink to the pty slave at this path")
    p.add_argument("--tcp", metavar="HOST:PORT",
                   help="also listen on TCP like MobileSim (e.g. 127.0.0.1:8101)")
    p.add_argument("--no-pty", action="store_true", help="TCP only")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", help="advance one SIP cycle per client cycle")
    clock.add_argument("--speed", type=float, default=1.0, help="run N times faster than real time")
    p.add_argument("--lockstep-timeout", type=float, default=None, metavar="S",
                   help="wall time to wait for the client's cycle in lockstep (default 0.1)")
    p.add_argument("--seconds", type=float, default=None, help="stop after this much simulated time")
    p.add_argument("--baud", type=int, choices=BAUD_RATES, default=None, metavar="N",
                   help="pace what the pty sends as a serial line at N baud, 10 bits per byte "
                        f"({', '.join(map(str, BAUD_RATES))}); default: unpaced")
    p.add_argument("--foxglove", nargs="?", const="", default=None, metavar="[HOST:]PORT",
                   help="live Foxglove view of the truth: pose, walls, sonar rays "
                        "(default 127.0.0.1:8765; needs the viz extra)")
    p.set_defaults(func=cmd_sim)
    w = sub.add_parser("worlds", help="list the built-in worlds")
    w.set_defaults(func=cmd_worlds)

