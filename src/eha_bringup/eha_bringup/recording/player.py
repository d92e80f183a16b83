"""Bag player: publishes a playback.Schedule on the live graph (the ROS layer of `eha play`).

Who publishes: a ring node pins each ring topic to one expected publisher, a node name (`sources.<role>`,
eha_common.sources, docs/security.md). The player stands in for those publishers: by default each played
ring topic is published by a node named after the eha default of its role (`plant_sim` for /eha/sensors/*
and the truth, `controller` for /eha/command, ...; eha_common.sources.DEFAULT_NODES), so that an observer
started with its default configuration takes the replay. `sources` (role -> node name) changes a role's
node (a bench whose observer expects `lab_driver`), `node_name` puts every topic on one node; topics that
are not ring topics (or are renamed off the ring) and a generated /clock go out from the hidden node
`_eha_play_<pid>`. No node has parameter services or /rosout. Each publisher uses the QoS the bag's
publishers offered (playback.resolve_qos: sensor topics best effort) and publishes the recorded CDR bytes
unchanged (rclpy's publish of `bytes`). The publishers are made by `open()` (at construction unless
`open_publishers=False`: `eha play` first looks for live publishers of the topics, then opens).

Readers that would reject the replay: every eha ring node reports on /diagnostics which publisher it accepts
per topic (`expected_sources` of its `input guard: <node>` status); `ReaderCheck` collects those reports and
names each reader whose expected publisher of a played topic is not the player's node for it.

/clock: the recorded /clock is a played topic like any other; with `generate_clock` (a bag without /clock
on a graph that uses sim time) a rosgraph_msgs/Clock equal to each new header stamp is published before the
first message carrying it.

Timing: message i is due at t_start + (time_i - time_0) / rate (wall clock, time.monotonic); the player
sleeps until then and publishes. Its publishing nodes have no callbacks, so they need no spinning. Lateness (how far
behind its due time a message went out) is reported in the summary. At the end, `wait_for_acked` holds
the node until its reliable readers have acknowledged every message (a reliable writer destroyed earlier
may take its last messages with it).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from eha_bringup.bag.message_types import message_class
from eha_bringup.bag.reader import QosInfo
from eha_bringup.recording.playback import Schedule
from eha_common import topics, wire
from eha_common.errors import WireError
from eha_common.input_guard import TAG_LEN, TAG_SEP, TaggedPublisher, gid_hex, split_tag
from eha_common.sources import DEFAULT_NODES, RING_SOURCES, qualified, source_key

UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw's name for an endpoint whose node discovery has not named yet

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


def split_name(name: str) -> tuple[str, str]:
    """(node name, namespace) of a possibly namespaced node name ("/lab/driver" -> ("driver", "/lab"))."""
    ns, _, base = qualified(name).rpartition("/")
    return base, ns or "/"


def publishing_nodes(
    published: Mapping[str, str], node_name: str | None, sources: Mapping[str, str], hidden: str
) -> dict[str, str]:
    """Recorded topic -> fully qualified name of the node that publishes it (module docstring), given
    `published` (recorded topic -> topic published on), one `node_name` for all, or `sources` (role -> node)."""
    out: dict[str, str] = {}
    for recorded, topic in published.items():
        role = RING_SOURCES.get(topic)
        if node_name:
            out[recorded] = qualified(node_name)
        elif role is not None:
            out[recorded] = qualified(sources.get(role, DEFAULT_NODES[role]))
        else:
            out[recorded] = qualified(hidden)
    return out


def has_header(cls: Any) -> bool:
    return hasattr(cls, "header") or "header" in getattr(cls, "__slots__", ())


def tag_payload(data: bytes, gid: str, cls: Any) -> bytes:
    """A recorded message of type `cls` attributed to writer `gid`: a recorded writer tag is replaced in place
    (`retag`); an untagged header-first message (a hardware driver's or a synthetic recording) is re-encoded
    with `#gid` appended to header.frame_id, every other field as recorded. A payload that does not decode is
    played as recorded (its readers count it as malformed)."""
    out = retag(data, gid)
    if out is not data or len(gid) != TAG_LEN or not has_header(cls):
        return out
    try:
        msg = wire.decode(data, cls)
    except (WireError, RuntimeError, ValueError):
        return data
    head = msg.header
    if split_tag(head.frame_id)[1] is not None:  # tagged, but retag could not place it: leave it
        return data
    head.frame_id = head.frame_id + TAG_SEP + gid
    enc = wire.ENCODERS.get(cls)
    return enc(msg) if enc is not None else bytes(serialize_message(msg))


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
        sources: Mapping[str, str] | None = None,
        rename: Mapping[str, str] | None = None,
        open_publishers: bool = True,
    ) -> None:
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate}")
        self.schedule = schedule
        self.rate = float(rate)
        self.loop = loop
        self._context = context
        self._generate_clock = generate_clock
        self.node = Node(
            f"_eha_play_{os.getpid()}",
            context=context,
            start_parameter_services=False,
            enable_rosout=False,
        )
        # `rename`: recorded topic -> topic to publish on (eha play --namespace / --remap).
        self.rename = dict(rename or {})
        names = [t.name for t in schedule.topics]
        self.targets = {n: self.rename.get(n, n) for n in names}
        hidden = qualified(self.node.get_name())
        self.node_of = publishing_nodes(self.targets, node_name, dict(sources or {}), hidden)
        self._nodes: dict[str, Node] = {hidden: self.node}
        self._tagged: list[TaggedPublisher] = []
        self._pubs: list[Any] = []
        self._clock_pub: Any = None
        if open_publishers:
            self.open()

    def open(self) -> None:
        """Create the publishing nodes and publishers (once)."""
        if self._pubs or not self.schedule.topics:
            return
        for fqn in dict.fromkeys(self.node_of.values()):
            if fqn not in self._nodes:
                base, ns = split_name(fqn)
                self._nodes[fqn] = Node(
                    base, namespace=ns, context=self._context, start_parameter_services=False, enable_rosout=False
                )
        # Tagged publishers (eha_common.input_guard): a recorded writer tag in header.frame_id is replaced by this
        # player's own writer GID (same length, the CDR stays aligned), so the replay is attributed to the player.
        self._tagged = [
            TaggedPublisher(
                self._nodes[self.node_of[t.name]], message_class(t.msgtype), self.targets[t.name], qos_profile(t.qos)
            )
            for t in self.schedule.topics
        ]
        self._pubs = [tp.publisher for tp in self._tagged]
        if self._generate_clock and not any(t.name == topics.CLOCK for t in self.schedule.topics):
            from rosgraph_msgs.msg import Clock

            self._clock_msg = Clock
            clock_topic = self.rename.get(topics.CLOCK, topics.CLOCK)
            self._clock_pub = self.node.create_publisher(Clock, clock_topic, topics.CLOCK_QOS)

    @property
    def published_topics(self) -> list[str]:
        """The topics this player publishes on (after renaming), /clock included when it generates it."""
        out = list(dict.fromkeys(self.targets.values()))
        if self._generate_clock and topics.CLOCK not in self.targets:
            out.append(self.rename.get(topics.CLOCK, topics.CLOCK))
        return out

    def publishing_node(self, topic: str) -> str:
        """Fully qualified name of the node publishing (published) `topic`."""
        for recorded, target in self.targets.items():
            if target == topic:
                return self.node_of[recorded]
        return qualified(self.node.get_name())

    def _own_gids(self) -> set[str]:
        own = {tp.gid for tp in self._tagged}
        if self._clock_pub is not None:
            own |= {
                gid_hex(i.endpoint_gid)
                for i in self.node.get_publishers_info_by_topic(self._clock_pub.topic_name)
                if i.node_name == self.node.get_name()
            }
        return own

    def live_publishers(self, wait_s: float) -> dict[str, list[str]]:
        """Other publishers on the topics this player would publish on: topic -> node names, gathered from the
        graph over `wait_s` (discovery of a live graph takes a moment). A writer whose node is not named yet
        (rmw's `_NODE_NAME_UNKNOWN_`, common on a loaded machine) counts too: an endpoint on the topic is enough
        to refuse, its name is filled in when discovery gives it. The player's own writers (by GID: its nodes
        may bear the names of the live ones) are left out."""
        own = self._own_gids()
        deadline = time.monotonic() + wait_s
        named: dict[str, set[str]] = {}
        unnamed: set[str] = set()  # topics with a writer whose node discovery has not named yet
        while True:
            for topic in self.published_topics:
                for i in self.node.get_publishers_info_by_topic(topic):
                    if gid_hex(i.endpoint_gid) in own:
                        continue
                    if i.node_name == UNKNOWN_NODE:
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
        self.open()
        s = self.schedule
        summary = PlaySummary(published={t.name: 0 for t in s.topics})
        names = [t.name for t in s.topics]
        counts = [0] * len(names)
        times = s.time_ns.tolist()
        tidx = s.topic_index.tolist()
        stamps = s.stamp_ns.tolist()
        pubs = self._pubs
        tags = [tp.gid for tp in self._tagged]
        classes = [message_class(t.msgtype) for t in s.topics]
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
                pubs[k].publish(tag_payload(s.payload(i), tags[k], classes[k]))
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
        for node in self._nodes.values():
            node.destroy_node()


@dataclass(frozen=True)
class Rejection:
    """A reader that accepts a played ring topic only from another node than the player's for it."""

    reader: str  # the reader node's name (from its `input guard: <node>` status)
    topic: str
    expects: str  # fully qualified name of the node it accepts the topic from
    player: str  # fully qualified name of the player's node publishing the topic

    def describe(self) -> str:
        role = RING_SOURCES.get(self.topic, "?")
        key = source_key(role)
        return (
            f"{self.reader} accepts {self.topic} only from {self.expects} (its {key}) but the player publishes "
            f"it as {self.player}: play with --node-name {role}={self.expects.lstrip('/')}, or start "
            f"{self.reader} with -p {key}:={self.player.lstrip('/')}"
        )


def parse_expected(value: str) -> dict[str, str]:
    """{topic: node} of an `expected_sources` value ("topic=node,...") of an input-guard status."""
    out: dict[str, str] = {}
    for item in filter(None, value.split(",")):
        topic, sep, node = item.partition("=")
        if sep and topic and node:
            out[topic] = node
    return out


class ReaderCheck:
    """Which readers of the played ring topics reject the player's nodes (module docstring).

    Subscribes to /diagnostics on the player's hidden node and spins it in a thread of its own (the player's
    publishing loop has no callbacks). `rejected` is updated at every report, so a reader that starts during
    the playback is named as soon as it reports (the nodes report every diagnostics_period, 0.1 s)."""

    def __init__(self, player: BagPlayer) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        self.player = player
        self.ring = {t: player.publishing_node(t) for t in player.published_topics if t in RING_SOURCES}
        self.reports: dict[str, dict[str, str]] = {}  # reader -> topic -> expected node
        self.rejected: list[Rejection] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._sub = player.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, topics.RELIABLE_QOS
        )
        self._executor = SingleThreadedExecutor(context=player.node.context)
        self._executor.add_node(player.node)
        self._thread = threading.Thread(target=self._spin, name="eha-play-readers", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            reader = status.name.removeprefix("input guard: ")
            if reader == status.name:
                continue
            values = {kv.key: kv.value for kv in status.values}
            expected = {t: n for t, n in parse_expected(values.get("expected_sources", "")).items() if t in self.ring}
            with self._lock:
                self.reports[reader] = expected
                self.rejected = sorted(
                    (
                        Rejection(r, t, n, self.ring[t])
                        for r, exp in self.reports.items()
                        for t, n in exp.items()
                        if n != self.ring[t]
                    ),
                    key=lambda x: (x.reader, x.topic),
                )

    def readers(self) -> set[str]:
        """Names of the nodes subscribed to the played ring topics now (the graph)."""
        own = {n.get_name() for n in self.player._nodes.values()}
        return {
            i.node_name
            for t in self.ring
            for i in self.player.node.get_subscriptions_info_by_topic(t)
            if i.node_name != UNKNOWN_NODE and i.node_name not in own
        }

    def wait(self, min_s: float, max_s: float, stop: Callable[[], bool] = lambda: False) -> list[Rejection]:
        """Collect reports for at least `min_s`, then until every reader of a played ring topic has reported
        (readers without an input guard, e.g. a recorder, never do) or `max_s`; the rejections found."""
        start = time.monotonic()
        while not stop():
            elapsed = time.monotonic() - start
            with self._lock:
                reported = set(self.reports)
                if self.rejected:
                    return list(self.rejected)
            if elapsed >= max_s or (elapsed >= min_s and self.readers() <= reported):
                break
            time.sleep(0.05)
        with self._lock:
            return list(self.rejected)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._executor.remove_node(self.player.node)
        self._executor.shutdown(timeout_sec=0.5)
        self.player.node.destroy_subscription(self._sub)
