"""A reliable keep-all subscriber on every reliable ring topic, for `eha bench stalled-reader` to SIGSTOP.

    python -m eha_bringup.bench.stalled_reader_node    # prints "matched" once each topic has matched a publisher

While it is stopped it acknowledges nothing: a keep-all writer would hold every sample for it and block.
"""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from eha_common import topics

TOPICS = (topics.TRUTH, topics.COMMAND, topics.ESTIMATE, topics.FAULT_ESTIMATE, topics.FEEDBACK)
RCLError = _rclpy.RCLError
KEEP_ALL = QoSProfile(
    history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)


def main() -> int:
    rclpy.init()
    node = Node("stalled_reader")
    got = dict.fromkeys(TOPICS, 0)
    subs = []
    for t in TOPICS:

        def cb(_msg: JointState, t: str = t) -> None:
            got[t] += 1

        subs.append(node.create_subscription(JointState, t, cb, KEEP_ALL))
    said = False
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.05)
            if not said and all(s.get_publisher_count() > 0 for s in subs):
                print("matched", flush=True)
                said = True
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # SIGINT / SIGTERM from the bench: the normal end
    except RCLError:
        if rclpy.ok():
            raise
        # SIGTERM shut the context down while spin_once built its wait set: the normal end too
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
