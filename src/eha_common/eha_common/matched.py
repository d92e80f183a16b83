"""Writer-side matching of a node's publishers, reported in its /diagnostics.

`rclpy`'s graph queries (`count_subscribers`) say which readers exist, not whether this node's writer has
matched them: on a loaded machine discovery can take a second or more, and a reliable, volatile writer
sends nothing to a reader it has not matched yet (those samples are never repaired). So every eha node
reports, per /eha publisher, how many subscriptions its writer has matched (`Publisher.
get_subscription_count()`, rmw's matched count), and `eha run` starts the plant only once the recorder and
every ring node are matched from the writers' side too.

    status.values.append(matched_subscriptions(node))   # key "matched_subscriptions"
    parse_matched(value) -> {"/eha/sensors/position": 3, ...}
"""

from __future__ import annotations

from diagnostic_msgs.msg import KeyValue
from rclpy.node import Node

from eha_common import messages

KEY = "matched_subscriptions"
_PREFIX = "/eha/"  # the graph's own topics (not /rosout, /parameter_events, /diagnostics)


def matched_subscriptions(node: Node) -> KeyValue:
    """KeyValue `matched_subscriptions` = "topic=count,..." over the node's publishers on /eha topics."""
    pairs = sorted(
        (p.topic_name, p.get_subscription_count()) for p in node.publishers if p.topic_name.startswith(_PREFIX)
    )
    return messages.key_value(KEY, ",".join(f"{t}={n}" for t, n in pairs))


def parse_matched(value: str) -> dict[str, int]:
    """{topic: matched subscriptions} from the value of a `matched_subscriptions` KeyValue ("" -> {})."""
    out: dict[str, int] = {}
    for item in filter(None, value.split(",")):
        topic, _, count = item.rpartition("=")
        if not topic or not count.isdigit():
            raise ValueError(f"malformed {KEY} entry {item!r} (expected topic=count)")
        out[topic] = int(count)
    return out
