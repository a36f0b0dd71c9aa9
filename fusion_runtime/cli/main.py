"""The `p2dx` command: parser and dispatch; every user mistake ends in one line and exit 2."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from fusion_runtime.cli.bench import add_bench_parser
from fusion_runtime.cli.clients import add_client_parsers
from fusion_runtime.cli.common import join_negative_values
from fusion_runtime.cli.demo import add_demo_parser
from fusion_runtime.cli.errors import UsageError
from fusion_runtime.cli.listen import add_listen_parser
from fusion_runtime.cli.report import add_report_parser
from fusion_runtime.cli.robot import add_robot_parsers
from fusion_runtime.cli.run import add_run_parser
from fusion_runtime.cli.serve import add_serve_parser
from fusion_runtime.cli.sim import add_sim_parser
from fusion_runtime.cli.teleop import add_teleop_parser
from fusion_runtime.experiments.office import ScenarioError
from fusion_runtime.ros2.available import Ros2Unavailable
from fusion_runtime.telemetry.schema import TelemetryError
from p2dx_bridge.errors import (
    ConnectError,
    LinkLost,
    PortOpenError,
    TransportError,
    UnknownRobotType,
)

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    """The `p2dx` parser with every subcommand group registered."""
    parser = argparse.ArgumentParser(prog="p2dx",
                                     description="Pioneer 2DX driver, emulator and fusion runtime")
    sub = parser.add_subparsers(dest="command", required=True)
    add_sim_parser(sub)
    add_robot_parsers(sub)
    add_run_parser(sub)
    add_serve_parser(sub)
    add_demo_parser(sub)
    add_report_parser(sub)
    add_listen_parser(sub)
    add_bench_parser(sub)
    add_client_parsers(sub)
    add_teleop_parser(sub)
    return parser


# What each failure means for the user: (exception, exit code, message prefix). Order matters:
# subclasses before their bases.
_FAILURES: tuple[tuple[type[BaseException], int, str], ...] = (
    (UsageError, 2, ""),
    (ScenarioError, 2, ""),
    (PortOpenError, 2, ""),
    (UnknownRobotType, 2, ""),
    (TelemetryError, 2, "telemetry: "),
    (Ros2Unavailable, 2, ""),
    (TransportError, 1, "link failed: "),  # the link failed while in use
    (ConnectError, 1, ""),
    (LinkLost, 1, "link lost: "),
)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; user mistakes and link failures end in one line, never a traceback."""
    parser = build_parser()
    args = parser.parse_args(join_negative_values(sys.argv[1:] if argv is None else argv))
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print(f"p2dx {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        for kind, code, prefix in _FAILURES:
            if isinstance(exc, kind):
                print(f"p2dx {args.command}: {prefix}{exc}", file=sys.stderr)
                return code
        raise


if __name__ == "__main__":
    sys.exit(main())
