"""Test publisher run as a subprocess: JointState samples at a fixed rate, counting what it sends.

position = [k] for the k-th message (k = 0, 1, ...), velocity and effort empty (empty sequences).
Also publishes a latched std_msgs/String once. Every 100 messages it prints 'tick <N> <monotonic ns>' (N sent
so far; CLOCK_MONOTONIC is shared by the processes of this machine), so a test can measure the rate it really
achieved. On SIGINT / SIGTERM it prints 'sent <N>' and exits.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from eha_common import topics


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--topic", default="/eha/test/joint")
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--best-effort", action="store_true")
    ap.add_argument("--node-name", default="eha_test_talker")
    args = ap.parse_args()
    stop: list[int] = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda n, _f: stop.append(n))
    node = rclpy.create_node(args.node_name)
    qos = QoSProfile(
        depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT if args.best_effort else ReliabilityPolicy.RELIABLE
    )
    pub = node.create_publisher(JointState, args.topic, qos)
    latched = node.create_publisher(String, "/eha/test/latched", topics.LATCHED_QOS)
    latched.publish(String(data="hello"))
    print("ready", flush=True)
    sent = 0
    period = 1.0 / args.rate
    next_t = time.monotonic()
    while not stop:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(sent * 1_000_000, 1_000_000_000)
        msg.name = ["piston"]
        msg.position = [float(sent)]
        pub.publish(msg)
        sent += 1
        if sent % 100 == 0:
            print(f"tick {sent} {time.monotonic_ns()}", flush=True)
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    print(f"sent {sent}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
