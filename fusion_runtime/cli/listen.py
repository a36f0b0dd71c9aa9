"""`p2dx listen`: print live telemetry as it arrives."""

from __future__ import annotations

import argparse

from fusion_runtime.telemetry.listen import run_listen

__all__ = ["add_listen_parser", "cmd_listen"]


def cmd_listen(args: argparse.Namespace) -> int:
    """Subscribe to ``--key`` and print each sample (a line, or raw JSON with ``--json``)."""
    connect = args.connect or ["tcp/127.0.0.1:7447"]
    return run_listen(args.key, connect, args.json, args.seconds)


def add_listen_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register `p2dx listen`."""
    lis = sub.add_parser("listen", help="print live telemetry")
    lis.add_argument("--key", default="p2dx/**", help="key expression (default p2dx/**)")
    lis.add_argument("--connect", action="append", metavar="ENDPOINT")
    lis.add_argument("--json", action="store_true", help="raw JSON lines")
    lis.add_argument("--seconds", type=float, default=None, help="stop after N seconds")
    lis.set_defaults(func=cmd_listen)
