"""`eha`: the project's front door. `eha --help` lists the subcommands."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from eha_bringup.commands import COMMAND_MODULES
from eha_bringup.duration_cap import apply_cap, max_duration
from eha_bringup.errors import CommandError
from eha_common.errors import EhaError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="eha",
        description="Sensor-fault-tolerant position control of an electro-hydraulic actuator (ROS 2 Jazzy).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"eha_bringup.commands.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from eha_bringup.graph.run import apply_dds_profile

    apply_dds_profile()  # before any rclpy participant of this process exists
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        for note in apply_cap(args, max_duration()):  # EHA_MAX_DURATION_S (eha_bringup.duration_cap)
            print(f"eha {args.command}: shortened: {note}", file=sys.stderr)
        return int(args.func(args) or 0)
    except CommandError as exc:
        print(f"eha {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except EhaError as exc:
        print(f"eha {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
