"""`eha node list` and `eha topic info` wait for discovery to settle (docs/recording.md "eha topic and eha
node"): with four nodes (four participants, like the four node processes of a graph) started in another
process just before the command, so that discovery is still going on when the tool starts, the tool names
all four nodes and counts every publisher and subscription; `--spin-time` is honoured."""

from __future__ import annotations

import sys
import time

import pytest

from eha_bringup.commands.discovery import DEFAULT_SPIN_TIME
from eha_bringup.graph.testing import Proc, eha, ros_env

pytestmark = pytest.mark.ros
TOPIC = "/eha/test/position"
NODES = ("insp_plant", "insp_observer", "insp_switch", "insp_controller")

# Four participants (one context each), like plant_sim, observer, ftc_switch and controller: the first
# publishes TOPIC, the three others subscribe to it (the observer, the switch and a recorder read the
# position sensor), each also publishes a topic of its own.
FOUR_NODES = """
import sys, time, rclpy
from rclpy.context import Context
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
topic, names = sys.argv[1], sys.argv[2:]
qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
nodes = []
for i, name in enumerate(names):
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(name, context=ctx)
    if i == 0:
        node.create_publisher(JointState, topic, qos)
    else:
        node.create_subscription(JointState, topic, lambda m: None, qos)
    node.create_publisher(JointState, f"/eha/test/{name}_out", 10)
    nodes.append(node)
print("ready", flush=True)
while True:
    time.sleep(1.0)
"""


def start_nodes(env: dict[str, str]) -> Proc:
    return Proc([sys.executable, "-c", FOUR_NODES, TOPIC, *NODES], env)


def test_node_list_and_topic_info_see_a_graph_that_is_still_being_discovered() -> None:
    env = ros_env()
    graph = start_nodes(env)
    try:
        # The tools start together with the nodes' process: discovery is in progress while they run.
        t0 = time.monotonic()
        listing = eha("node", "list", env=env)
        info = eha("topic", "info", TOPIC, "-v", env=env)
        assert listing.wait(120) == 0, listing.text()
        assert info.wait(120) == 0, info.text()
        graph.wait_line(r"^ready$", 60.0, "out")
        assert time.monotonic() - t0 >= DEFAULT_SPIN_TIME  # both spun at least the default spin time
    finally:
        graph.kill()
    assert [n for n in listing.out if n.startswith("/insp_")] == sorted(f"/{n}" for n in NODES), listing.text()
    assert "Publisher count: 1" in info.out and "Subscription count: 3" in info.out, info.text()
    assert any(line.strip().startswith("/insp_plant: best_effort") for line in info.out), info.text()


def test_spin_time_is_honoured() -> None:
    env = ros_env()  # an empty domain: nothing to discover, the tool answers after the spin time
    for spin in ("0.5", "4"):
        t0 = time.monotonic()
        proc = eha("node", "list", "--spin-time", spin, env=env)
        assert proc.wait(60) == 0, proc.text()
        took = time.monotonic() - t0
        assert took >= float(spin), (spin, took)
    bad = eha("topic", "list", "--spin-time", "-1", env=env)
    assert bad.wait(60) == 2 and "--spin-time must be >= 0 s, got -1" in bad.text(), bad.text()
