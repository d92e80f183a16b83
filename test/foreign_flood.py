"""An outside node that floods every /eha input topic with hostile but well-typed messages (test helper).

    python test/foreign_flood.py [RATE_HZ]     # until SIGINT / SIGTERM; prints "flooding" once publishing

Each round (RATE_HZ rounds per second, default 1000) publishes one message on every ring input topic of
the nodes: non-finite and huge values, empty, wrong and over-long `name` arrays, and stamps 0, 5 s in the
past, 1e5 s in the future and *exactly the current sample* (the most dangerous: right stamp, wrong value;
the current sample is taken from /clock in lockstep, the wall clock otherwise). Every fourth message carries a
forged writer tag (a GID that is not on the graph), as a replayed recording would.
"""

from __future__ import annotations

import itertools
import math
import signal
import sys
import time

import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from eha_common import topics

NS = 1_000_000_000
VALUES = (math.nan, math.inf, -math.inf, 1e308, -1e308, 0.2, 1e9)
NAMES = ([], ["wrong"], ["piston", "piston", "x"], None)  # None: the right names
FORGED_TAG = "#" + "ab" * 16


def main() -> int:
    rate = float(sys.argv[1]) if len(sys.argv) > 1 else 1000.0
    rclpy.init()
    node = Node("foreign_flood")
    sim = [0]

    def on_clock(msg: Clock) -> None:
        sim[0] = msg.clock.sec * NS + msg.clock.nanosec

    node.create_subscription(Clock, topics.CLOCK, on_clock, topics.CLOCK_QOS)
    joint_topics = {
        topics.POSITION: (topics.SENSOR_QOS, ["piston"], "position"),
        topics.COMMAND: (topics.RELIABLE_QOS, ["pump_motor"], "effort"),
        topics.ESTIMATE: (topics.RELIABLE_QOS, ["piston"], "position"),
        topics.FAULT_ESTIMATE: (topics.RELIABLE_QOS, ["sensor_fault", "fault_flag", "nis"], "position"),
        topics.FEEDBACK: (topics.RELIABLE_QOS, ["piston"], "position"),
    }
    jpubs = {t: (node.create_publisher(JointState, t, q), n, f) for t, (q, n, f) in joint_topics.items()}
    ppubs = [node.create_publisher(FluidPressure, t, topics.SENSOR_QOS) for t in topics.PRESSURES]
    stop = [False]

    def on_signal(*_: object) -> None:
        stop[0] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    failed = [0]

    def send(pub: object, msg: object) -> None:
        try:
            pub.publish(msg)  # type: ignore[attr-defined]
        except Exception:  # a writer that cannot deliver (its readers drop its samples): keep flooding
            failed[0] += 1

    print("flooding", flush=True)
    period = 1.0 / rate
    nxt = time.monotonic()
    for i in itertools.count():
        if stop[0]:
            break
        rclpy.spin_once(node, timeout_sec=0.0)
        now = sim[0] if sim[0] else time.time_ns()
        stamp = (0, now - 5 * NS, now + 100_000 * NS, now)[i % 4]
        sec, nsec = divmod(max(stamp, 0), NS)
        value = VALUES[i % len(VALUES)]
        for pub, names, field in jpubs.values():
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
            m.header.frame_id = FORGED_TAG if i % 4 == 1 else ""
            chosen = NAMES[i % len(NAMES)]
            m.name = list(names) if chosen is None else list(chosen)
            vals = [value, 1.0, value][: max(len(m.name), 1)]
            setattr(m, field, vals)
            send(pub, m)
        for pub in ppubs:
            p = FluidPressure()
            p.header.stamp.sec, p.header.stamp.nanosec = sec, nsec
            p.header.frame_id = FORGED_TAG if i % 4 == 1 else ""
            p.fluid_pressure = value
            send(pub, p)
        nxt += period
        delay = nxt - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:
            nxt = time.monotonic()
    print(f"rounds {i}, failed publishes {failed[0]}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
