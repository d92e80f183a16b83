"""Bag player: publishes a playback.Schedule on the live graph (the ROS layer of `eha play`).

One hidden node (`_eha_play_<pid>`, no parameter services, no /rosout) with one publisher per played
topic, using the QoS the bag's publishers offered (playback.resolve_qos: sensor topics best effort) and
publishing the recorded CDR bytes unchanged (rclpy's publish of `bytes`). /clock: the recorded /clock is
a played topic like any other; with `generate_clock` (a bag without /clock on a graph that uses sim time)
a rosgraph_msgs/Clock equal to each new header stamp is published before the first message carrying it.

Timing: message i is due at t_start + (time_i - time_0) / rate (wall clock, time.monotonic); the player
sleeps until then and publishes. It has no callbacks, so it does not need spinning. Lateness (how far
behind its due time a message went out) is reported in the summary. At the end, `wait_for_acked` holds
the node until its reliable readers have acknowledged every message (a reliable writer destroyed earlier
may take its last messages with it).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from eha_bringup.bag.message_types import message_class
from eha_bringup.bag.reader import QosInfo
from eha_bringup.recording.playback import Schedule
from eha_common import topics
from eha_common.input_guard import TAG_LEN, TAG_SEP, TaggedPublisher

_RELIABILITY = {
    "reliable": ReliabilityPolicy.RELIABLE,
    "best_effort": ReliabilityPolicy.BEST_EFFORT,
    "best_available": ReliabilityPolicy.BEST_AVAILABLE,
}
_DURABILITY = {
    "volatile": DurabilityPolicy.VOLATILE,
    "transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
    "best_available": DurabilityPolicy.BEST_AVAILABLE,
}


def qos_profile(q: QosInfo) -> QoSProfile:
    """rclpy profile of a recorded one (unknown / system-default policies: the system default)."""
    history = HistoryPolicy.KEEP_ALL if q.history == "keep_all" else HistoryPolicy.KEEP_LAST
    return QoSProfile(
        history=history,
        depth=max(int(q.depth), 1),
        reliability=_RELIABILITY.get(q.reliability, ReliabilityPolicy.SYSTEM_DEFAULT),
        durability=_DURABILITY.get(q.durability, DurabilityPolicy.SYSTEM_DEFAULT),
    )


@dataclass
class PlaySummary:
    published: dict[str, int] = field(default_factory=dict)
    passes: int = 0
    wall_s: float = 0.0
    max_late_s: float = 0.0
    late_10ms: int = 0  # messages published more than 10 ms after their due time
    stopped: str = "end of bag"

    @property
    def total(self) -> int:
        return sum(self.published.values())

    def describe(self, schedule: Schedule, rate: float) -> str:
        span = schedule.duration_s * max(self.passes, 1)
        lines = [
            f"published {self.total} messages in {self.wall_s:.2f} s ({self.passes} pass(es), {self.stopped}); "
            f"recorded span {span:.2f} s at rate {rate:g} -> {span / max(self.wall_s, 1e-9):.3g}x real time; "
            f"latest message {self.max_late_s * 1e3:.1f} ms behind schedule, {self.late_10ms} more than 10 ms"
        ]
        lines += [f"  {t}: {n}" for t, n in self.published.items()]
        return "\n".join(lines)


def retag(data: bytes, gid: str) -> bytes:
    """A serialized header-first message (JointState, FluidPressure) with its writer tag replaced by `gid`
    (32 hex digits, eha_common.input_guard); unchanged when it carries no tag. The tag keeps its length, so
    nothing after it moves (CDR alignment)."""
    if len(data) < 16 or len(gid) != TAG_LEN:
        return data
    n = int.from_bytes(data[12:16], "little" if data[1:2] == b"\x01" else "big")
    end = 16 + n - 1  # frame_id bytes end here (before the NUL)
    if n - 1 < TAG_LEN + 1 or end > len(data) or data[end - TAG_LEN - 1 : end - TAG_LEN] != TAG_SEP.encode():
        return data
    return data[: end - TAG_LEN] + gid.encode() + data[end:]


class BagPlayer:
    """Publishes a schedule (module docstring). Call `play()`; `destroy()` when done."""

    def __init__(
        self,
        schedule: Schedule,
        *,
        context: Context | None = None,
        rate: float = 1.0,
        loop: bool = False,
        generate_clock: bool = False,
        node_name: str | None = None,
        rename: Mapping[str, str] | None = None,
    ) -> None:
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate}")
        self.schedule = schedule
        self.rate = float(rate)
        self.loop = loop
        self.node = Node(
            node_name or f"_eha_play_{os.getpid()}",
            context=context,
            start_parameter_services=False,
            enable_rosout=False,
        )
        # `rename`: recorded topic -> topic to publish on (eha play --namespace / --remap).
        self.rename = dict(rename or {})
        # Tagged publishers (eha_common.input_guard): a recorded writer tag in header.frame_id is replaced by this
        # player's own writer GID (same length, the CDR stays aligned), so the replay is attributed to the player.
        self._tagged = [
            TaggedPublisher(self.node, message_class(t.msgtype), self.rename.get(t.name, t.name), qos_profile(t.qos))
            for t in schedule.topics
        ]
        self._pubs: list[Any] = [tp.publisher for tp in self._tagged]
        self._clock_pub = None
        if generate_clock and not any(t.name == topics.CLOCK for t in schedule.topics):
            from rosgraph_msgs.msg import Clock

            self._clock_msg = Clock
            clock_topic = self.rename.get(topics.CLOCK, topics.CLOCK)
            self._clock_pub = self.node.create_publisher(Clock, clock_topic, topics.CLOCK_QOS)

    @property
    def published_topics(self) -> list[str]:
        """The topics this player publishes on (after renaming), /clock included when it generates it."""
        out = [p.topic_name for p in self._pubs]
        if self._clock_pub is not None:
            out.append(self._clock_pub.topic_name)
        return out

    def live_publishers(self, wait_s: float) -> dict[str, list[str]]:
        """Other publishers on the topics this player would publish on: topic -> node names, gathered from the
        graph over `wait_s` (discovery of a live graph takes a moment). A writer whose node is not named yet
        (rmw's `_NODE_NAME_UNKNOWN_`, common on a loaded machine) counts too: an endpoint on the topic is enough
        to refuse, its name is filled in when discovery gives it."""
        me = (self.node.get_name(), self.node.get_namespace())
        deadline = time.monotonic() + wait_s
        named: dict[str, set[str]] = {}
        unnamed: set[str] = set()  # topics with a writer whose node discovery has not named yet
        while True:
            for topic in self.published_topics:
                for i in self.node.get_publishers_info_by_topic(topic):
                    if (i.node_name, i.node_namespace) == me:
                        continue
                    if i.node_name == "_NODE_NAME_UNKNOWN_":
                        unnamed.add(topic)
                    else:
                        named.setdefault(topic, set()).add(i.node_namespace.rstrip("/") + "/" + i.node_name)
            if time.monotonic() >= deadline:
                return {
                    t: sorted(named.get(t) or {"(a node not yet named by discovery)"})
                    for t in sorted(set(named) | unnamed)
                }
            time.sleep(0.05)

    def publisher_qos(self, topic: str) -> QoSProfile:
        for t, p in zip(self.schedule.topics, self._pubs, strict=True):
            if t.name == topic:
                return p.qos_profile  # type: ignore[no-any-return]
        raise KeyError(topic)

    def missing_subscribers(self) -> list[str]:
        """Played topics (except /clock) that have no subscription yet."""
        return [
            t.name
            for t, p in zip(self.schedule.topics, self._pubs, strict=True)
            if t.name != topics.CLOCK and p.get_subscription_count() == 0
        ]

    def wait_for_subscribers(self, timeout_s: float, stop: Callable[[], bool] = lambda: False) -> list[str]:
        """Wait until every played topic has a subscriber (or timeout / stop); returns those still without."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not stop():
            missing = self.missing_subscribers()
            if not missing:
                return []
            time.sleep(0.02)
        return self.missing_subscribers()

    def play(self, stop: Callable[[], bool] = lambda: False) -> PlaySummary:
        """Publish the schedule (repeatedly with `loop`) until its end or `stop()`."""
        s = self.schedule
        summary = PlaySummary(published={t.name: 0 for t in s.topics})
        names = [t.name for t in s.topics]
        counts = [0] * len(names)
        times = s.time_ns.tolist()
        tidx = s.topic_index.tolist()
        stamps = s.stamp_ns.tolist()
        pubs = self._pubs
        tags = [tp.gid for tp in self._tagged]
        clock_pub = self._clock_pub
        inv = 1.0 / (self.rate * 1e9)
        started = time.monotonic()
        last_clock = -1
        while True:
            t_start = time.monotonic()
            t0 = times[0]
            for i in range(len(times)):
                due = t_start + (times[i] - t0) * inv
                now = time.monotonic()
                if due > now:
                    time.sleep(due - now)
                if stop():
                    summary.stopped = "stopped"
                    break
                if clock_pub is not None and stamps[i] > last_clock:
                    last_clock = stamps[i]
                    msg = self._clock_msg()
                    msg.clock.sec, msg.clock.nanosec = divmod(last_clock, 1_000_000_000)
                    clock_pub.publish(msg)
                k = tidx[i]
                pubs[k].publish(retag(s.payload(i), tags[k]))
                counts[k] += 1
                late = time.monotonic() - due
                summary.max_late_s = max(summary.max_late_s, late)
                if late > 0.010:
                    summary.late_10ms += 1
            else:
                summary.passes += 1
                if self.loop and not stop():
                    last_clock = -1  # a new pass starts at the bag's first stamp again
                    continue
            break
        summary.wall_s = time.monotonic() - started
        summary.published = dict(zip(names, counts, strict=True))
        return summary

    def wait_for_acked(self, timeout_s: float) -> list[str]:
        """Wait up to `timeout_s` s in all until every reliable publisher's messages are acknowledged by
        their matched readers (rmw's `wait_for_all_acked`, rosbag2's `--wait-for-all-acked`); returns the
        topics still unacknowledged. Destroying a reliable writer right after its last publish can drop
        messages not yet delivered to a reader that is a few ms behind: the end of a bag would be lost."""
        deadline = time.monotonic() + max(float(timeout_s), 0.0)
        pending = []
        for pub in [*self._pubs, *([self._clock_pub] if self._clock_pub is not None else [])]:
            left = max(deadline - time.monotonic(), 0.0)
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                pending.append(pub.topic_name)
        return pending

    def destroy(self) -> None:
        self.node.destroy_node()
