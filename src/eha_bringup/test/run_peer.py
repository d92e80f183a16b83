"""Test peer run as a subprocess: a stand-in for another run's plant on the same domain.

    python run_peer.py [--node-name plant_sim] [--rate 200]

A node named like the ring's plant (`plant_sim`) publishes `/eha/sensors/position` the way an eha writer does:
sensor QoS, stamps on the 1 ms lockstep grid (k ms for the k-th sample), `header.frame_id` tagged with its own
writer GID (eha_common.input_guard.TaggedPublisher), position = 0.123 m. Prints 'gid <32 hex digits>' (its tag)
and 'ready' once publishing; on SIGINT / SIGTERM prints 'sent <N>' and exits 0.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

import rclpy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from eha_common import topics
from eha_common.input_guard import TaggedPublisher

POSITION_M = 0.123


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--node-name", default="plant_sim")
    ap.add_argument("--rate", type=float, default=200.0)
    args = ap.parse_args()
    stop: list[int] = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda n, _f: stop.append(n))
    node = rclpy.create_node(args.node_name)
    pub = TaggedPublisher(node, JointState, topics.POSITION, topics.SENSOR_QOS)
    print(f"gid {pub.suffix.removeprefix('#')}", flush=True)
    print("ready", flush=True)
    k = 0
    period = 1.0 / args.rate
    while not stop:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
        msg.name = ["piston"]
        msg.position = [POSITION_M]
        pub.publish(msg)
        k += 1
        time.sleep(period)
    print(f"sent {k}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
