"""`eha topic list | echo | hz | info`: inspect topics of the live graph (there is no ros2cli here).

Subscriptions match the publishers' QoS (bag.qos.matching_qos): a best-effort publisher gets a
best-effort subscriber, a latched (transient-local) one a transient-local subscriber.
ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE are taken from the environment.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
from collections import deque
from typing import Any

from eha_bringup.commands.discovery import DEFAULT_SPIN_TIME, SETTLE_S
from eha_bringup.errors import CommandError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("topic", help="inspect topics of the live graph: list, echo, hz, info")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True

    lst = verbs.add_parser("list", help="list the topics on the graph")
    lst.add_argument("-t", "--show-types", action="store_true", help="show each topic's type")
    _spin_time(lst)
    lst.set_defaults(func=cmd_list)

    echo = verbs.add_parser("echo", help="print messages of a topic as YAML")
    echo.add_argument("topic")
    echo.add_argument("type", nargs="?", help="message type (default: the type on the graph)")
    echo.add_argument("--once", action="store_true", help="print one message and exit")
    echo.add_argument("-n", "--count", type=int, metavar="N", help="print N messages and exit")
    echo.add_argument("--timeout", type=float, metavar="S", help="fail if nothing arrived within S seconds")
    echo.add_argument("--qos-reliability", choices=("reliable", "best_effort"), help="override the matched QoS")
    echo.add_argument("--qos-durability", choices=("volatile", "transient_local"), help="override the matched QoS")
    echo.set_defaults(func=cmd_echo)

    hz = verbs.add_parser("hz", help="receive rate of a topic")
    hz.add_argument("topic")
    hz.add_argument("-w", "--window", type=int, default=10000, metavar="N", help="intervals in the statistics")
    hz.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of measuring")
    hz.add_argument("--period", type=float, default=1.0, metavar="S", help="seconds between reports")
    hz.add_argument("--timeout", type=float, metavar="S", help="fail if no publisher appeared within S seconds")
    hz.set_defaults(func=cmd_hz)

    info = verbs.add_parser("info", help="type, publishers and subscriptions of a topic")
    info.add_argument("topic")
    info.add_argument("-v", "--verbose", action="store_true", help="list every endpoint with its QoS")
    _spin_time(info)
    info.set_defaults(func=cmd_info)


def _spin_time(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--spin-time",
        type=float,
        default=DEFAULT_SPIN_TIME,
        metavar="S",
        help=f"seconds of graph discovery before answering (default {DEFAULT_SPIN_TIME:g}); then until the graph "
        f"is unchanged for {SETTLE_S:g} s, at most as long again (docs/recording.md)",
    )


def _discover(s: Any, spin_time: float, topic: str | None = None, wait_for_topic: bool = False) -> float:
    """Discovery settles (commands.discovery.settle); `wait_for_topic`: a settled picture without `topic`
    keeps waiting up to the 2 x spin_time ceiling. Returns the seconds spent."""
    from eha_bringup.commands.discovery import graph_picture, settle

    if not spin_time >= 0:
        raise CommandError(f"--spin-time must be >= 0 s, got {spin_time}")
    found = None
    if wait_for_topic and topic is not None:
        found = lambda: topic in dict(s.node.get_topic_names_and_types())  # noqa: E731
    return settle(
        lambda t: s.executor.spin_once(timeout_sec=t), lambda: graph_picture(s.node, topic), spin_time, found=found
    )


def _topic(name: str) -> str:
    from eha_bringup.recording.recorder import normalize_topic

    return normalize_topic(name)


def cmd_list(args: argparse.Namespace) -> int:
    from eha_bringup.graph.session import graph_session

    with graph_session("topic") as s:
        _discover(s, args.spin_time)
        for name, types in sorted(s.node.get_topic_names_and_types()):
            print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _resolve_type(s: Any, topic: str, given: str | None, infos: list[Any]) -> str:
    if given:
        return str(given)
    types = sorted({i.topic_type for i in infos})
    if len(types) != 1:
        raise CommandError(f"topic '{topic}' has several types ({', '.join(types)}); give one")
    return types[0]


def cmd_echo(args: argparse.Namespace) -> int:
    import yaml
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from eha_bringup.bag.message_types import message_class, message_to_plain
    from eha_bringup.bag.qos import matching_qos
    from eha_bringup.graph.session import graph_session

    topic = _topic(args.topic)
    limit = 1 if args.once else args.count
    if limit is not None and limit < 1:
        raise CommandError(f"-n/--count must be >= 1, got {limit}")
    with graph_session("topic") as s:
        infos = s.wait_for_publishers(topic, args.timeout)
        cls = message_class(_resolve_type(s, topic, args.type, infos))
        qos = matching_qos([i.qos_profile for i in infos], depth=100)
        if args.qos_reliability:
            qos.reliability = ReliabilityPolicy[args.qos_reliability.upper()]
        if args.qos_durability:
            qos.durability = DurabilityPolicy[args.qos_durability.upper()]
        printed = 0

        def on_message(msg: Any) -> None:
            nonlocal printed
            if limit is not None and printed >= limit:
                return
            text = yaml.safe_dump(message_to_plain(msg), default_flow_style=False, sort_keys=False, width=10**9)
            sys.stdout.write(text + "---\n")
            sys.stdout.flush()
            printed += 1

        s.node.create_subscription(cls, topic, on_message, qos)
        done = s.spin_until(lambda: limit is not None and printed >= limit, args.timeout)
        if not done and limit is not None:
            raise CommandError(f"{printed} of {limit} message(s) on '{topic}' within {args.timeout:g} s")
    return 0


class RateWindow:
    """Receive-time statistics over the last `window` intervals (ros2 topic hz's figures)."""

    def __init__(self, window: int) -> None:
        self.times: deque[int] = deque(maxlen=window + 1)  # ns
        self.total = 0

    def add(self, t_ns: int) -> None:
        self.times.append(t_ns)
        self.total += 1

    def stats(self) -> tuple[float, float, float, float, int] | None:
        """(rate Hz, min period s, max period s, std dev s, intervals) or None below two messages."""
        if len(self.times) < 2:
            return None
        t = list(self.times)
        periods = [(b - a) / 1e9 for a, b in itertools.pairwise(t)]
        n = len(periods)
        mean = sum(periods) / n
        std = math.sqrt(sum((p - mean) ** 2 for p in periods) / n)
        return (1.0 / mean if mean > 0 else math.inf), min(periods), max(periods), std, n


def cmd_hz(args: argparse.Namespace) -> int:
    from eha_bringup.bag.message_types import message_class
    from eha_bringup.bag.qos import matching_qos
    from eha_bringup.graph.session import graph_session

    topic = _topic(args.topic)
    if args.window < 1:
        raise CommandError(f"--window must be >= 1, got {args.window}")
    if not args.period > 0:
        raise CommandError(f"--period must be > 0 s, got {args.period}")
    with graph_session("topic") as s:
        infos = s.wait_for_publishers(topic, args.timeout)
        cls = message_class(_resolve_type(s, topic, None, infos))
        rates = RateWindow(args.window)
        # Raw: no deserialisation, only the arrival time matters.
        s.node.create_subscription(
            cls,
            topic,
            lambda _data: rates.add(time.monotonic_ns()),
            matching_qos([i.qos_profile for i in infos]),
            raw=True,
        )
        start = time.monotonic()
        last_total = 0
        while args.duration is None or time.monotonic() - start < args.duration:
            step = (
                args.period if args.duration is None else min(args.period, args.duration - (time.monotonic() - start))
            )
            s.spin_for(max(step, 0.0))
            st = rates.stats()
            if st is None or rates.total == last_total:
                print("no new messages", flush=True)
                continue
            last_total = rates.total
            rate, lo, hi, std, n = st
            print(
                f"average rate: {rate:.3f}\n\tmin: {lo:.3f}s max: {hi:.3f}s std dev: {std:.5f}s window: {n}", flush=True
            )
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from eha_bringup.bag.qos import describe
    from eha_bringup.graph.session import graph_session

    topic = _topic(args.topic)
    with graph_session("topic") as s:
        spent = _discover(s, args.spin_time, topic, wait_for_topic=True)
        known = dict(s.node.get_topic_names_and_types())
        types = known.get(topic)
        if types is None:
            import difflib

            close = difflib.get_close_matches(topic, list(known), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise CommandError(
                f"unknown topic '{topic}' (not on the graph after {spent:.1f} s of discovery{hint}; a "
                "graph that is still starting may need a longer --spin-time)"
            )
        own = s.node.get_name()
        pubs = [i for i in s.node.get_publishers_info_by_topic(topic) if i.node_name != own]
        subs = [i for i in s.node.get_subscriptions_info_by_topic(topic) if i.node_name != own]
        print(f"Type: {', '.join(types)}")
        for label, infos in (("Publisher", pubs), ("Subscription", subs)):
            print(f"{label} count: {len(infos)}")
            if args.verbose:
                for i in infos:
                    ns = i.node_namespace.rstrip("/")
                    print(f"  {ns}/{i.node_name}: {describe(i.qos_profile)}")
    return 0
