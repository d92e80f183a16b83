"""The input guard's graph poll: one pinned topic per timer event, every topic in turn, counts kept for reports."""

from __future__ import annotations

import time

import pytest
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState

from eha_common import topics
from eha_common.input_guard import GRAPH_POLL_S, InputGuard
from eha_common.testing import private_context

READ = (topics.POSITION, *topics.PRESSURES, topics.COMMAND)  # the observer's pinned inputs


@pytest.mark.ros
def test_each_poll_queries_one_pinned_topic_in_turn_and_keeps_its_publisher_count():
    with private_context() as ctx:
        node = Node("observer", context=ctx)
        rogue = Node("rogue", context=ctx)
        try:
            guard = InputGuard(node, {"stamps.tolerance": 1.0}, READ, dt=1e-3, lockstep=True)
            timers = list(node.timers)
            assert len(timers) == 1
            assert timers[0].timer_period_ns == pytest.approx(GRAPH_POLL_S / len(READ) * 1e9)  # each topic every 0.2 s
            rogue.create_publisher(FluidPressure, topics.PRESSURES[1], 10)
            rogue.create_publisher(JointState, topics.COMMAND, 10)
            deadline = time.monotonic() + 10.0
            while node.count_publishers(topics.COMMAND) < 1 and time.monotonic() < deadline:
                time.sleep(0.02)
            pins = guard._pins
            for round_ in range(2):
                seen = []
                for _ in READ:
                    before = {t: p.queried for t, p in pins.items()}
                    guard._poll_graph()
                    changed = [t for t, p in pins.items() if p.queried != before[t]]
                    assert len(changed) == 1  # one graph query per event
                    seen += changed
                assert sorted(seen) == sorted(READ), round_  # every topic once per round, in turn
            for t in READ:
                assert guard.publisher_count(t) == node.count_publishers(t)
            assert guard.publisher_count(topics.COMMAND) == 1 and guard.publisher_count(topics.POSITION) == 0
            foreign = {t: sorted(p.foreign_nodes) for t, p in pins.items() if p.foreign_nodes}
            assert foreign == {topics.PRESSURES[1]: ["/rogue"], topics.COMMAND: ["/rogue"]}
            assert guard.publisher_count("/not/pinned") == 0  # a topic it does not pin: counted on the graph
        finally:
            rogue.destroy_node()
            node.destroy_node()
