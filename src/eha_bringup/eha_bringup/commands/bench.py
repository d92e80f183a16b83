"""`eha bench TARGET [options]`: run one benchmark and print its figures as exactly one JSON line.

Targets live in BENCH_TARGETS (name -> module path). A target module defines

    add_arguments(parser: argparse.ArgumentParser) -> None     its options (`eha bench TARGET --help`)
    run(args: argparse.Namespace) -> dict                        JSON-serialisable figures

and keeps heavy imports inside `run`. Speed figures are ratios against a baseline measured in the same run
(the machine is shared), never absolute timings compared with a constant.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from typing import Any

from eha_bringup.errors import CommandError

# Add a target by adding a line (module path under eha_bringup.bench or anywhere importable).
BENCH_TARGETS: dict[str, str] = {
    "plant": "eha_bringup.bench.plant",
    "graph": "eha_bringup.bench.graph",
    "recorder": "eha_bringup.bench.recorder",
    "observer": "eha_bringup.bench.observer",
    "controller": "eha_bringup.bench.controller",
    "safety": "eha_bringup.bench.safety",
    "tune": "eha_bringup.bench.tune",
    "closed-loop": "eha_bringup.bench.closed_loop",
    "stalled-reader": "eha_bringup.bench.stalled_reader",
}


def register(sub: Any) -> None:
    p = sub.add_parser(
        "bench",
        help="run a benchmark target, print one JSON line",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        add_help=True,
    )
    p.add_argument("target", choices=sorted(BENCH_TARGETS), help="what to benchmark")
    p.add_argument("target_args", nargs=argparse.REMAINDER, help="options of the target (TARGET --help)")
    p.set_defaults(func=run)


def target_parser(name: str) -> tuple[argparse.ArgumentParser, Any]:
    """The option parser and module of a bench target."""
    try:
        path = BENCH_TARGETS[name]
    except KeyError:
        raise CommandError(f"unknown bench target {name!r}; known: {', '.join(sorted(BENCH_TARGETS))}") from None
    module = importlib.import_module(path)
    parser = argparse.ArgumentParser(prog=f"eha bench {name}", description=module.__doc__)
    module.add_arguments(parser)
    return parser, module


def run(args: argparse.Namespace) -> int:
    parser, module = target_parser(args.target)
    targs = parser.parse_args(args.target_args)
    result = module.run(targs)
    if not isinstance(result, dict):
        raise CommandError(f"bench target {args.target!r} returned {type(result).__name__}, not a dict")
    line = json.dumps({"target": args.target, **result}, sort_keys=False, allow_nan=False)
    sys.stdout.write(line + "\n")
    sys.stdout.flush()
    return 0
