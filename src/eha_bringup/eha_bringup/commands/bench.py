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
    "identify": "eha_bringup.bench.identify",
}


# What `eha bench --help` says of each target (one line; the target's own --help has the details).
BENCH_SUMMARIES: dict[str, str] = {
    "plant": "the plant's ZOH integrator: speed against scipy Radau at matched accuracy",
    "observer": "the EKBUIO observer step: speed and accuracy",
    "controller": "BELBIC and PID steps against the plant step",
    "graph": "the ROS 2 loop: lockstep cycles/s and realtime timing against the middleware's ceiling",
    "recorder": "the bag recorder's write rate",
    "tune": "eha tune: replay speed and the cost of a kappa sweep",
    "closed-loop": "the fused closed loop against the stepwise in-process loop",
    "safety": "the command watchdog: time to the safe state",
    "stalled-reader": "a reader that stops reading must not stall the loop",
    "identify": "eha identify on a 30 s bag, and against least_squares over solve_ivp",
}

DESCRIPTION = (
    "Run one benchmark and print its figures as one JSON line. Speed figures are ratios against\n"
    "a baseline measured in the same run (the machine is shared). `eha bench TARGET --help` lists\n"
    "a target's options and figures (docs/performance.md)."
)


def register(sub: Any) -> None:
    targets = "\n".join(f"  {name:<15} {BENCH_SUMMARIES[name]}" for name in BENCH_TARGETS)
    p = sub.add_parser(
        "bench",
        help="run a benchmark target, print one JSON line",
        description=DESCRIPTION,
        epilog=f"targets:\n{targets}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        usage="eha bench [-h] TARGET [TARGET OPTIONS]",
    )
    p.add_argument("target", choices=sorted(BENCH_TARGETS), metavar="TARGET", help="what to benchmark (below)")
    p.add_argument("target_args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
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
    from eha_bringup.duration_cap import apply_cap, max_duration

    parser, module = target_parser(args.target)
    targs = parser.parse_args(args.target_args)
    for note in apply_cap(targs, max_duration()):  # the target's own duration options (EHA_MAX_DURATION_S)
        print(f"eha bench {args.target}: shortened: {note}", file=sys.stderr)
    result = module.run(targs)
    if not isinstance(result, dict):
        raise CommandError(f"bench target {args.target!r} returned {type(result).__name__}, not a dict")
    line = json.dumps({"target": args.target, **result}, sort_keys=False, allow_nan=False)
    sys.stdout.write(line + "\n")
    sys.stdout.flush()
    return 0
