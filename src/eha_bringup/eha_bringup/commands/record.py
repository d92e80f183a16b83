"""`eha record`: record the live graph into a rosbag2 bag (MCAP, metadata v9); `--recover` repairs one.

SIGINT / SIGTERM end the recording cleanly: the recorder takes what is already queued for it, writes
it, closes the bag (summary, footer, metadata.yaml) and prints how many messages it received and
wrote. After a SIGKILL run `eha record --recover BAG` (docs/recording.md).

Exit code (like `eha run`): 0 when `--duration` ended the recording, 130 when SIGINT (Ctrl-C) or SIGTERM did
(the bag is complete either way), 2 on bad arguments or an existing output directory.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from datetime import datetime
from pathlib import Path
from types import FrameType

from eha_bringup.errors import BagExistsError, CommandError

EXIT_INTERRUPTED = 130
DEFAULT_DIR = Path("bags")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "record",
        help="record /eha topics, /clock and /diagnostics into a rosbag2 (MCAP) bag",
        description=(
            "Record topics of the live graph into a rosbag2 bag (MCAP storage, metadata version 9). "
            "Default: every /eha topic plus /clock and /diagnostics, discovered while recording. "
            "Stop with Ctrl-C (SIGINT) or SIGTERM: the bag is complete and holds every message received "
            "(exit code 130; 0 when --duration ended it)."
        ),
    )
    p.add_argument("-o", "--output", metavar="DIR", help="bag directory to create (default: bags/eha_<date-time>)")
    p.add_argument(
        "--topics", nargs="+", metavar="TOPIC", help="record exactly these topics (names, space or comma separated)"
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (wall time)")
    p.add_argument("--use-sim-time", action="store_true", help="stamp messages with /clock time instead of system time")
    p.add_argument(
        "--flush-period",
        type=float,
        default=0.5,
        metavar="S",
        help="seconds between chunk flushes: what a SIGKILL can lose at most (default 0.5)",
    )
    p.add_argument(
        "--recover",
        metavar="BAG",
        help="rebuild the index and metadata.yaml of a bag whose recorder was killed, then exit",
    )
    p.set_defaults(func=run)


def default_output(now: datetime | None = None) -> Path:
    return DEFAULT_DIR / (now or datetime.now()).strftime("eha_%Y_%m_%d-%H_%M_%S")


def run(args: argparse.Namespace) -> int:
    if args.recover:
        from eha_bringup.bag.recovery import recover

        print(recover(args.recover).describe(), flush=True)
        return 0
    if args.duration is not None and not args.duration > 0:
        raise CommandError(f"--duration must be > 0 s, got {args.duration}")
    if not args.flush_period > 0:
        raise CommandError(f"--flush-period must be > 0 s, got {args.flush_period}")
    output = Path(args.output) if args.output else default_output()
    if output.exists():
        raise BagExistsError(
            f"output bag directory '{output}' exists already; choose another name with -o "
            "(a recorded bag is never overwritten)"
        )
    return _record(args, output)


def _record(args: argparse.Namespace, output: Path) -> int:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    from eha_bringup.recording.recorder import BagRecorder, drain, topics_arg

    stop: list[int] = []

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.append(signum)

    # Our handlers, not rclpy's: rclpy's would shut the context down before the queues are drained.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    recorder = None
    try:
        recorder = BagRecorder(
            output,
            topics=topics_arg(args.topics),
            use_sim_time=args.use_sim_time,
            flush_period=args.flush_period,
        )
        executor = EventsExecutor()
        executor.add_node(recorder.node)
        what = ", ".join(recorder.requested) if recorder.requested else "/eha/*, /clock, /diagnostics"
        print(f"eha record: recording {what} into {output} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        deadline = time.monotonic() + args.duration if args.duration is not None else None
        while not stop and (deadline is None or time.monotonic() < deadline):
            executor.spin_once(timeout_sec=0.05)
        drained = drain(lambda t: executor.spin_once(timeout_sec=t), recorder)
        executor.remove_node(recorder.node)
        summary = recorder.close()
        why = signal.Signals(stop[0]).name if stop else "duration reached"
        print(f"eha record: stopped ({why}); {drained} queued messages taken after the stop", flush=True)
        print(summary.describe(), flush=True)
        return EXIT_INTERRUPTED if stop else 0
    finally:
        if recorder is not None:
            recorder.destroy()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
