"""Argument helpers shared by the subcommands: coordinates, configuration, telemetry flags."""

from __future__ import annotations

import argparse
import math
import re
import signal
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fusion_runtime.cli.errors import UsageError
from fusion_runtime.config import Config, ConfigError, load_config, with_overrides

__all__ = [
    "add_localization_args",
    "localization_factory",
    "add_safety_args",
    "add_telemetry_args",
    "foxglove_address",
    "install_sigterm",
    "join_negative_values",
    "load_cfg",
    "parse_xy",
    "timestamp_dir",
]

# A value that starts with '-' but is a number list ("-2.8,-2.9,-92"), not an option name.
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d)[\d.eE+-]*(,\s*-?[\d.eE+-]+)*$")


def join_negative_values(argv: Sequence[str]) -> list[str]:
    """Glue ``--opt -1,2`` into ``--opt=-1,2`` so argparse takes negative coordinates as values.

    argparse reads any token that starts with '-' and is not a plain negative number as an option
    name, so ``--pose -2.8,-2.9,-92`` would fail with "expected one argument".
    """
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if (tok.startswith("--") and tok != "--" and "=" not in tok and i + 1 < len(argv)
                and _NEGATIVE_VALUE.match(argv[i + 1])):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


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


def load_cfg(args: argparse.Namespace) -> Config:
    """The configuration file (``--config``) with the command-line overrides applied."""
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    tel = cfg.telemetry
    changes: dict[str, Any] = {}
    if getattr(args, "no_telemetry", False):
        changes["enabled"] = False
        given = [opt for opt, name in (("--listen", "listen"), ("--connect", "connect"),
                                        ("--zenoh-config", "zenoh_config"),
                                        ("--accept-commands", "accept_commands"))
                 if getattr(args, name, None)]
        if given:
            raise UsageError(f"{', '.join(given)}: Zenoh options, but --no-telemetry opens no "
                             "Zenoh session")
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
        loop = cfg.loop.model_copy(update={"on_link_loss": args.on_link_loss})
        cfg = cfg.model_copy(update={"loop": loop})
    try:
        cfg = with_overrides(
            cfg,
            loop={"on_motors_off": getattr(args, "on_motors_off", None),
                  "on_stall": getattr(args, "on_stall", None),
                  "max_duration_s": getattr(args, "timeout", None)},
            link={"connect_timeout_s": getattr(args, "connect_timeout", None),
                  "clock": getattr(args, "clock", None)},
        )
    except ConfigError as exc:
        raise UsageError(str(exc).replace("loop.max_duration_s", "--timeout")
                         .replace("link.connect_timeout_s", "--connect-timeout")) from None
    return cfg


def install_sigterm() -> None:
    """Turn SIGTERM into KeyboardInterrupt so a terminated mission stops the robot cleanly."""

    def _raise(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _raise)


def timestamp_dir() -> Path:
    """``runs/YYYYmmdd-HHMMSS``: the default run folder."""
    return Path("runs") / time.strftime("%Y%m%d-%H%M%S")


def add_safety_args(p: argparse.ArgumentParser) -> None:
    """Watchdog options of `run` and `demo`; unset = the configuration's values."""
    p.add_argument("--on-motors-off", choices=("stop", "wait"),
                   help="motors stay off after ENABLE retries: end (default) or hold until back")
    p.add_argument("--on-stall", choices=("stop", "backoff"),
                   help="wheels stalled while driving forward: end (default) or reverse and retry")
    p.add_argument("--timeout", type=float, metavar="S",
                   help="mission time limit (default: 4 x straight-line distance at v_max, "
                        ">= 120 s)")
    p.add_argument("--connect-timeout", type=float, metavar="S",
                   help="give up connecting after S s of retries (default 8)")
    p.add_argument("--clock", choices=("auto", "wall", "robot"),
                   help="mission time: the robot's uC TIME (robot), the host's (wall), or robot "
                        "when the SIPs carry uC TIME (auto, the default)")


def add_zenoh_args(p: argparse.ArgumentParser) -> None:
    """The Zenoh session's options (`run`, `demo`, `serve`) and the live Foxglove view."""
    p.add_argument("--zenoh-config", metavar="FILE", help="standard Zenoh JSON5 configuration")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on")
    p.add_argument("--no-telemetry", action="store_true", help="do not open a Zenoh session")
    p.add_argument("--foxglove", nargs="?", const="", default=None, metavar="[HOST:]PORT",
                   help="live Foxglove view on a WebSocket server (default 127.0.0.1:8765; "
                        "needs the viz extra)")


def add_telemetry_args(p: argparse.ArgumentParser) -> None:
    """The Zenoh, input and recording options of `run` and `demo`."""
    add_zenoh_args(p)
    p.add_argument("--accept-commands", action="store_true",
                   help="accept goal/stop inputs over Zenoh")
    p.add_argument("--record", metavar="FILE.mcap",
                   help="record every published sample as MCAP (with the viz extra: and the "
                        "Foxglove channels)")


def foxglove_address(args: argparse.Namespace) -> tuple[str, int] | None:
    """``--foxglove [HOST:]PORT`` as (host, port), None when not asked; checks the SDK is there."""
    text = getattr(args, "foxglove", None)
    if text is None:
        return None
    from fusion_runtime.telemetry.foxglove import parse_foxglove_address, require_sdk

    try:
        address = parse_foxglove_address(text)
    except ValueError as exc:
        raise UsageError(f"--foxglove: {exc}") from None
    require_sdk("--foxglove")
    return address


def add_localization_args(p: argparse.ArgumentParser) -> None:
    """--localization and --global-localization (`run` and `serve`, with --map)."""
    p.add_argument("--localization", choices=("mcl", "off"), default=None,
                   help="with --map: sonar Monte Carlo localization on the map (mcl, the "
                        "default with a map) or dead reckoning (off)")
    p.add_argument("--global-localization", action="store_true",
                   help="with --map: the start pose is unknown; spread the particles over the "
                        "map's free space (docs/localization.md)")


def localization_factory(args: argparse.Namespace, world: Any, start: Any,
                         cfg: Config, view: Any = None) -> Any:
    """The localizer factory the options ask for (None: dead reckoning); UsageError for a
    localization option without a map, or --global-localization with it off. With a
    Foxglove ``view``, the localizer it builds shows its particles there."""
    mode = args.localization
    if world is None:
        if mode == "mcl" or args.global_localization:
            given = "--localization mcl" if mode == "mcl" else "--global-localization"
            raise UsageError(f"{given} needs --map (localization is on the map's lines)")
        return None
    if mode == "off":
        if args.global_localization:
            raise UsageError("--global-localization needs localization on "
                             "(not --localization off)")
        return None
    from fusion_runtime.localization import localizer_factory

    make = localizer_factory(world, cfg.localization, None if args.global_localization else start)
    if view is None:
        return make

    def make_shown(params: Any) -> Any:
        loc = make(params)
        view.particle_source = loc.cloud
        return loc

    return make_shown
