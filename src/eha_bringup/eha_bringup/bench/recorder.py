"""`eha bench recorder`: BagRecorder throughput against a count-only raw subscriber, same process, same run.

A publisher node sends `--messages` JointState samples on each of `--topics` /eha topics (reliable,
keep last 1000) in bursts; first a baseline node whose raw subscriptions only count, then a BagRecorder,
both spun by one EventsExecutor on a private Context. The graph at 1 kHz produces about 12 topics x 1000
messages/s, so `recorder_msgs_per_s / 12000` tells how much of one core recording the whole graph takes.

Figures: recorder_msgs_per_s, baseline_msgs_per_s, overhead_ratio = baseline rate / recorder rate
(cost of writing relative to merely receiving), messages recorded, bag bytes per message.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

GRAPH_MSGS_PER_S = 12_000  # ~12 topics at 1 kHz in the full graph


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--messages", type=int, default=3000, help="messages per topic (default 3000)")
    parser.add_argument("--topics", type=int, default=4, help="number of topics (default 4)")
    parser.add_argument("--burst", type=int, default=200, help="messages per topic between spins (default 200)")


def _pump(exe: Any, pubs: list[Any], msg: Any, n: int, burst: int, received: Any, timeout_s: float = 120.0) -> float:
    """Publish n messages on every publisher in bursts; wall seconds until all are received."""
    total = n * len(pubs)
    start = time.perf_counter()
    sent = 0
    while sent < n:
        for _ in range(min(burst, n - sent)):
            for p in pubs:
                p.publish(msg)
        sent += min(burst, n - sent)
        # Let the subscriber catch up so reliable queues (depth 1000) never overflow.
        while received() < sent * len(pubs) - 200 and time.perf_counter() - start < timeout_s:
            exe.spin_once(timeout_sec=0.01)
    while received() < total and time.perf_counter() - start < timeout_s:
        exe.spin_once(timeout_sec=0.01)
    if received() < total:
        raise RuntimeError(f"received {received()} of {total} messages within {timeout_s} s")
    return time.perf_counter() - start


def run(args: argparse.Namespace) -> dict[str, Any]:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from eha_bringup.errors import CommandError
    from eha_bringup.recording.recorder import BagRecorder
    from eha_common import testing

    for name in ("messages", "topics", "burst"):
        if getattr(args, name) < 1:
            raise CommandError(f"--{name} must be >= 1, got {getattr(args, name)}")

    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    names = [f"/eha/bench/topic{i}" for i in range(args.topics)]
    msg = JointState(name=["piston"], position=[0.1], velocity=[0.2])
    with testing.private_context() as ctx, tempfile.TemporaryDirectory() as tmp:
        pub_node = rclpy.create_node("bench_publisher", context=ctx)
        pubs = [pub_node.create_publisher(JointState, t, qos) for t in names]
        exe = testing.make_executor(ctx)
        exe.add_node(pub_node)

        base = rclpy.create_node("bench_baseline", context=ctx)
        count = [0]

        def on_raw(_data: bytes) -> None:
            count[0] += 1

        subs = [base.create_subscription(JointState, t, on_raw, qos, raw=True) for t in names]
        exe.add_node(base)
        testing.spin_until(exe, lambda: all(p.get_subscription_count() >= 1 for p in pubs), 10.0)
        t_base = _pump(exe, pubs, msg, args.messages, args.burst, lambda: count[0])
        for s in subs:
            base.destroy_subscription(s)
        exe.remove_node(base)
        base.destroy_node()

        bag = Path(tmp) / "bench"
        rec = BagRecorder(bag, context=ctx, discovery_period=0.05)
        exe.add_node(rec.node)
        testing.spin_until(exe, lambda: len(rec.topics) == len(names), 10.0)
        testing.spin_until(exe, lambda: all(p.get_subscription_count() >= 1 for p in pubs), 10.0)
        t_rec = _pump(exe, pubs, msg, args.messages, args.burst, lambda: rec.received)
        exe.remove_node(rec.node)
        summary = rec.close()
        rec.destroy()
        size = (bag / "bench.mcap").stat().st_size
        pub_node.destroy_node()
    total = args.messages * len(names)
    rec_rate = total / t_rec
    return {
        "messages": summary.written,
        "recorder_msgs_per_s": round(rec_rate, 1),
        "baseline_msgs_per_s": round(total / t_base, 1),
        "overhead_ratio": round(t_rec / t_base, 3),
        "graph_load_fraction": round(GRAPH_MSGS_PER_S / rec_rate, 3),
        "bag_bytes_per_message": round(size / max(summary.written, 1), 1),
    }
