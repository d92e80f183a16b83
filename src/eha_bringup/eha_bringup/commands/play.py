"""`eha play BAG`: publish a recorded run's sensor and command topics on the live graph (a stand-in for the cylinder).

Publishes at the recorded rate (`--rate` to speed up or slow down, `--loop` to repeat), with the QoS the
recording's publishers offered (sensor topics best effort), the recorded bytes unchanged (header stamps
included) and /clock when the graph uses sim time (`--clock`). Default topics: /eha/sensors/* and
/eha/command; `--topics` chooses others. Ctrl-C (SIGINT) or SIGTERM stop it. docs/tuning.md has examples.

The player stands in for the recorded publishers: each ring topic goes out from a node named as the eha
nodes expect by default (`plant_sim` for the sensors, `controller` for the command), so an observer started
with config/observer.yaml takes the replay; `--node-name` changes that. Before playing (and while playing),
it reads the readers' accepted publishers on /diagnostics and refuses (exit 2) naming a reader that would
drop the replay as foreign, and the parameter or option that fixes it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from types import FrameType

from eha_bringup.errors import CommandError
from eha_common.errors import ParameterError
from eha_common.sources import ROLES, check_node_name


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "play",
        help="publish a recorded bag's sensor and command topics on the live graph",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("bag", metavar="BAG", help="bag directory (or .mcap file)")
    p.add_argument("-r", "--rate", type=float, default=1.0, help="playback speed factor (2 = twice as fast)")
    p.add_argument("-l", "--loop", action="store_true", help="play again from the start at the end")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="topics to play (default: sensors and command)")
    p.add_argument(
        "--clock",
        choices=("auto", "on", "off"),
        default="auto",
        help="/clock: auto = play the recorded /clock if there is one; on = also generate it from the header "
        "stamps when the bag has none (for nodes with use_sim_time); off = never",
    )
    p.add_argument(
        "--pace",
        choices=("log", "stamp"),
        default="log",
        help="log: the recorded receive times (rosbag2); stamp: the header stamps (sample times)",
    )
    p.add_argument("--start", type=float, default=0.0, metavar="S", help="skip the first S seconds of the bag")
    p.add_argument("--delay", type=float, default=0.0, metavar="S", help="wait S seconds before publishing")
    p.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=None,
        metavar="S",
        help="wait up to S seconds until every played topic (but /clock) has a subscriber",
    )
    p.add_argument(
        "--wait-for-all-acked",
        type=float,
        default=5.0,
        metavar="S",
        help="at the end, wait up to S seconds until the reliable readers have acknowledged every message "
        "(default 5; 0: exit at once, the last messages may not reach a reader that is behind)",
    )
    p.add_argument(
        "--namespace",
        metavar="NS",
        help="publish every played topic under NS (e.g. /replay: /eha/command -> /replay/eha/command)",
    )
    p.add_argument(
        "--remap",
        action="append",
        default=[],
        metavar="FROM:=TO",
        help="publish recorded topic FROM on TO (repeatable; applied before --namespace)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="play even when a live node publishes the topics played (its subscribers drop the replay as foreign)",
    )
    p.add_argument(
        "--node-name",
        action="append",
        default=[],
        metavar="[ROLE=]NAME",
        help="the node the replay comes from: NAME for every played topic, or ROLE=NAME for the topics of one "
        f"role ({', '.join(ROLES)}; repeatable). Default: the eha node of each topic's role (plant_sim for "
        "/eha/sensors/*, controller for /eha/command), the name a reader's sources.<role> expects by default "
        "(docs/security.md); other topics from _eha_play_<pid>",
    )
    p.add_argument(
        "--reader-check",
        type=float,
        default=2.0,
        metavar="S",
        help="seconds to wait (at most) for the readers' reports of the publishers they accept before playing "
        "(default 2; the check goes on while playing); 0 skips the wait",
    )
    p.add_argument(
        "--live-check",
        type=float,
        default=3.0,
        metavar="S",
        help="seconds of graph discovery before deciding that no live node publishes the played topics",
    )
    p.set_defaults(func=run)


EXIT_LIVE = 2
EXIT_REJECTED = 2


def node_names(values: list[str]) -> tuple[str | None, dict[str, str]]:
    """(one node name for all topics, role -> node name) of the --node-name values (CommandError if bad)."""
    single: str | None = None
    roles: dict[str, str] = {}
    for item in values:
        role, sep, name = item.rpartition("=")
        try:
            if sep:
                if role not in ROLES:
                    raise CommandError(f"--node-name {item!r}: unknown role {role!r} (roles: {', '.join(ROLES)})")
                roles[role] = check_node_name(f"--node-name {role}", name)
            else:
                single = check_node_name("--node-name", name)
        except ParameterError as exc:
            raise CommandError(str(exc)) from exc
    if single is not None and roles:
        raise CommandError("--node-name: give either one NAME for every topic or ROLE=NAME values, not both")
    return single, roles


def topic_mapping(names: list[str], namespace: str | None, remaps: list[str]) -> dict[str, str]:
    """Recorded topic -> published topic for --remap FROM:=TO (first) and --namespace NS (CommandError if bad)."""
    explicit: dict[str, str] = {}
    for item in remaps:
        src, sep, dst = item.partition(":=")
        if not sep or not src.startswith("/") or not dst.startswith("/"):
            raise CommandError(f"--remap {item!r}: expected /from/topic:=/to/topic")
        explicit[src] = dst
    ns = "/" + namespace.strip("/") if namespace else ""
    if namespace is not None and ns == "/":
        raise CommandError("--namespace must name a namespace, e.g. /replay")
    return {n: ns + explicit.get(n, n) for n in names if ns or n in explicit}


def run(args: argparse.Namespace) -> int:
    if not args.rate > 0:
        raise CommandError(f"--rate must be > 0, got {args.rate}")
    for name in ("start", "delay", "wait_for_all_acked", "reader_check"):
        if not getattr(args, name) >= 0:  # NaN too
            raise CommandError(f"--{name.replace('_', '-')} must be >= 0 s")
    from eha_bringup.bag.reader import open_bag
    from eha_bringup.recording.playback import build_schedule, select_topics

    node_names(args.node_name)  # bad names before the bag is read
    with open_bag(args.bag) as bag:
        names, notes = select_topics(bag, args.topics, args.clock)
        schedule = build_schedule(bag, names, args.pace, args.start, notes)
    for note in schedule.notes:
        print(f"eha play: note: {note}", file=sys.stderr)
    return _play(args, schedule)


def _play(args: argparse.Namespace, schedule: object) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from eha_bringup.recording.player import BagPlayer, ReaderCheck, Rejection
    from eha_common import topics

    stop: list[int] = []

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.append(signum)

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    player = None
    check = None

    def refuse(rejected: list[Rejection]) -> int:
        print(
            "eha play: refused: a reader would drop the replay as a foreign publisher (source pinning, "
            "docs/security.md): " + "; ".join(r.describe() for r in rejected),
            file=sys.stderr,
            flush=True,
        )
        return EXIT_REJECTED

    try:
        single, roles = node_names(args.node_name)
        names = [t.name for t in schedule.topics] + [topics.CLOCK]  # type: ignore[attr-defined]
        player = BagPlayer(
            schedule,  # type: ignore[arg-type]
            rate=args.rate,
            loop=args.loop,
            generate_clock=args.clock == "on",
            rename=topic_mapping(names, args.namespace, args.remap),
            node_name=single,
            sources=roles,
            open_publishers=False,
        )
        live = player.live_publishers(args.live_check)
        if live and not args.force:
            named = "; ".join(f"{t} by {', '.join(n)}" for t, n in sorted(live.items()))
            print(
                f"eha play: refused: a live graph publishes the topics this bag would play ({named}). Replaying "
                "into it would mix two sources on one topic. Use --namespace /replay (or --remap) to play "
                "elsewhere, or --force to play anyway (the live nodes drop the replay as a foreign publisher).",
                file=sys.stderr,
            )
            return EXIT_LIVE
        player.open()
        for t in player.schedule.topics:
            q = t.qos
            print(
                f"eha play: {t.name} [{t.msgtype}] {t.count} messages ({q.reliability}, {q.durability}, "
                f"{q.history} {q.depth}) from {player.node_of[t.name]}",
                file=sys.stderr,
            )
        if args.clock == "on" and not any(t.name == topics.CLOCK for t in player.schedule.topics):
            print("eha play: /clock generated from the header stamps", file=sys.stderr)
        if args.wait_for_subscribers is not None:
            missing = player.wait_for_subscribers(args.wait_for_subscribers, lambda: bool(stop))
            if missing:
                print(
                    f"eha play: no subscriber after {args.wait_for_subscribers:g} s on: {', '.join(missing)}",
                    file=sys.stderr,
                )
        if not args.force:
            check = ReaderCheck(player)
            rejected = check.wait(min(0.5, args.reader_check), args.reader_check, lambda: bool(stop))
            if rejected:
                return refuse(rejected)
        deadline = time.monotonic() + args.delay
        while time.monotonic() < deadline and not stop:
            time.sleep(0.01)
        sched = player.schedule
        print(
            f"eha play: playing {len(sched)} messages ({sched.duration_s:.3f} s recorded, pace {sched.pace}) "
            f"at rate {args.rate:g}{' in a loop' if args.loop else ''}",
            file=sys.stderr,
            flush=True,
        )
        reader_check = check
        summary = player.play(lambda: bool(stop) or bool(reader_check is not None and reader_check.rejected))
        if check is not None and check.rejected and not stop:
            print(summary.describe(sched, args.rate), flush=True)
            return refuse(check.rejected)
        if stop:
            summary.stopped = f"stopped by {signal.Signals(stop[0]).name}"
        elif args.wait_for_all_acked > 0:
            pending = player.wait_for_acked(args.wait_for_all_acked)
            if pending:
                print(
                    f"eha play: not acknowledged by every reader after {args.wait_for_all_acked:g} s: "
                    f"{', '.join(pending)} (a reader may lack the last messages)",
                    file=sys.stderr,
                )
        print(summary.describe(sched, args.rate), flush=True)
        return 0
    finally:
        if check is not None:
            check.close()
        if player is not None:
            player.destroy()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
