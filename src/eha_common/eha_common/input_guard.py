"""The ROS side of the input guard: source pinning, stamp discipline and the callback boundary of a node.

    guard = InputGuard(node, values, topics_read=(topics.POSITION, topics.COMMAND), dt=1e-3, lockstep=True)
    guard.subscribe(JointState, topics.POSITION, self._on_position, qos)        # instead of create_subscription
    self._pub = guard.create_publisher(JointState, topics.ESTIMATE, qos)         # tags what it publishes

Every subscription made through the guard runs, per message, before the node's callback sees it:

1. **Source pinning.** The expected publisher of each ring topic is a node name (eha_common.sources,
   `sources.<role>`). rclpy 7.1 in these wheels delivers no publisher GID with a message (its MessageInfo has
   none, and the EventsExecutor rejects two-argument callbacks), so every eha publisher made through
   `create_publisher` *tags* its messages: `header.frame_id` ends with `#` + the writer's GID in hex (32 digits;
   the GID the graph shows for that writer, `get_publishers_info_by_topic`). The guard strips the tag before
   the node sees the message, and accepts it only when the tag is the GID of a publisher of the expected node
   on that topic (the first such GID is pinned; another writer of the same name is reported, and takes over only
   when the pinned one left the graph: the node's stamp gate is then reset). An untagged message (a hardware
   driver, a test peer) is accepted only while every publisher on the topic is the expected node (in the graph,
   and in number: no subscription of the topic has matched more writers than the expected node has, so a writer
   whose discovery data has not reached the graph yet cannot slip through), and never once the expected
   source has been seen tagging. Everything else is dropped and counted per topic, with the
   foreign publishers' node names, on /diagnostics (WARN).
2. **Stamp discipline** (eha_common.stamp_gate, `stamps.tolerance`): old, too far ahead, off-grid (lockstep)
   or malformed stamps are dropped and counted.
3. **Validation** (optional per subscription): a function returning why a message is unusable, or None.
4. **Boundary.** An exception out of the node's callback is caught (Exception only: KeyboardInterrupt,
   SystemExit and MemoryError still end the process, docs/safety.md), counted, logged with its traceback once
   per burst (a burst ends at the next callback that returns normally), and the node carries on.

The guard's status (`input guard: <node>`, `status()`) is the second status of each of the node's /diagnostics
arrays; it is also published at once when a graph poll sees a new foreign publisher.

**Systematic drops** (eha_common.drop_watch). The guard counts the samples it delivers per topic; every
`drop_watch.TICK_S` (on the graph poll's timer, never per sample) it judges the last ~0.5 s of counters: a
topic whose samples were all (>= 90 %) dropped for one reason (`off_grid`, `foreign`, `ahead`, ...) makes the
status WARN with one sentence naming the topic, the reason, the likely cause and the fix (e.g. off_grid in
lockstep: "... is the graph in realtime? set clock_mode:=realtime on this node"), published at once and
logged (one line, repeated every SYSTEMATIC_LOG_S while it lasts); it clears when the topic's samples are
delivered again. Each pinned topic is
polled every `GRAPH_POLL_S`, one topic per timer event (a graph query costs ~50-100 us, all of a node's
topics at once up to ~0.5 ms: in a paced loop that is taken from one period's room, docs/performance.md).
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile

from eha_common import messages, topics, wire
from eha_common.drop_watch import (
    FOREIGN,
    MALFORMED,
    NOT_ON_GRAPH,
    TICK_S,
    UNTAGGED,
    DropContext,
    DropWatch,
    explain,
)
from eha_common.errors import WireError
from eha_common.sources import RING_SOURCES, TOLERANCE_KEY, expected_sources, qualified, source_key
from eha_common.stamp_gate import NS_PER_S, StampGate, StampRules, Verdict

TAG_SEP = "#"
TAG_LEN = 32  # hex digits of a 16-byte GID
GRAPH_POLL_S = 0.2  # s (wall) between two graph polls of a pinned topic for new publishers
_REQUERY_S = 0.05  # s (wall): at most one graph query per topic this often for an unknown tag
_MAX_FOREIGN_TAGS = 4096  # cached foreign tags (cleared when full)
_UNKNOWN = "_NODE_NAME_UNKNOWN_"  # rmw's name for a writer whose node info has not arrived yet
SYSTEMATIC_LOG_S = 10.0  # s (wall) between two log lines of a systematic drop that goes on
Validator = Callable[[Any], str | None]


def gid_hex(gid: Iterable[int]) -> str:
    return bytes(gid).hex()


def split_tag(frame_id: str) -> tuple[str, str | None]:
    """(frame without the tag, tag or None) of a header.frame_id."""
    head, sep, tag = frame_id.rpartition(TAG_SEP)
    if sep and len(tag) == TAG_LEN:
        return head, tag
    return frame_id, None


def untagged(frame_id: str) -> str:
    """header.frame_id without the eha writer tag."""
    return split_tag(frame_id)[0]


class TaggedPublisher:
    """A publisher whose messages carry the writer's GID in `header.frame_id` (module docstring).

    Messages without a header (std_msgs/Bool, String) are published unchanged.
    """

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: QoSProfile | int) -> None:
        me = (node.get_name(), node.get_namespace())
        before = {gid_hex(i.endpoint_gid) for i in node.get_publishers_info_by_topic(topic) if _who(i) == me}
        self.publisher: Publisher = node.create_publisher(msg_type, topic, qos)
        wire.publish_encoded(self.publisher)  # over DDS as CDR bytes encoded here (eha_common.wire)
        mine = [gid_hex(i.endpoint_gid) for i in node.get_publishers_info_by_topic(topic) if _who(i) == me]
        new = [g for g in mine if g not in before]
        self.gid = new[0] if new else (mine[0] if mine else "")
        self.suffix = TAG_SEP + self.gid if self.gid else ""
        self.topic_name = self.publisher.topic_name
        self._tags = hasattr(msg_type, "header") or "header" in getattr(msg_type, "__slots__", ())
        self._tagging = bool(self._tags and self.suffix)

    def tag(self, msg: Any) -> Any:
        if self._tagging:
            head = msg.header
            frame = head.frame_id
            if TAG_SEP in frame:  # a frame tagged already (a forwarded header): replace the tag
                frame = split_tag(frame)[0]
            head.frame_id = frame + self.suffix
        return msg

    def publish(self, msg: Any) -> None:
        self.publisher.publish(self.tag(msg))

    def get_subscription_count(self) -> int:
        return self.publisher.get_subscription_count()


def _who(info: Any) -> tuple[str, str]:
    return info.node_name, info.node_namespace


def _fqn(info: Any) -> str:
    ns = info.node_namespace.rstrip("/")
    return f"{ns}/{info.node_name}" if ns else qualified(info.node_name)


@dataclass
class _Pin:
    """Pinning state of one topic."""

    topic: str
    expected: str  # fully qualified node name
    pinned: str | None = None  # the accepted writer's tag
    tagging: bool = False  # the expected source has been seen tagging: untagged messages are foreign
    expected_tags: set[str] = field(default_factory=set)  # GIDs of the expected node's writers (graph)
    foreign_tags: dict[str, str] = field(default_factory=dict)  # tag -> node name ("?" not in the graph)
    foreign_nodes: set[str] = field(default_factory=set)  # non-expected publishers seen in the graph
    unnamed_tags: set[str] = field(default_factory=set)  # GIDs of writers whose node discovery has not named yet
    only_expected: bool = False  # every publisher on the topic is the expected node
    queried: float = -1.0
    publishers: int = -1  # publishers on the topic at the last graph query (-1: none yet)
    subscriptions: list[Any] = field(default_factory=list)  # this node's subscriptions of the topic (`watch`)
    last_foreign: str = ""  # the writer of the last foreign sample dropped (a node name, "(untagged)" or "?")


@dataclass
class GuardCounters:
    foreign: dict[str, int] = field(default_factory=dict)  # topic -> samples dropped (foreign publisher)
    malformed: dict[str, int] = field(default_factory=dict)  # topic -> samples dropped by the validator
    # topic -> samples dropped while their writer was not identified yet (discovery in progress: they wait)
    unidentified: dict[str, int] = field(default_factory=dict)
    callback_errors: int = 0
    source_changes: int = 0  # pinned writer replaced (the expected node restarted)
    delivered: dict[str, int] = field(default_factory=dict)  # topic -> samples handed to the node (or admitted)


class InputGuard:
    """Pinning, stamp gate, validation and exception boundary for one node's subscriptions (module docstring)."""

    def __init__(
        self,
        node: Node,
        values: Mapping[str, Any],
        topics_read: Iterable[str],
        *,
        dt: float,
        lockstep: bool,
    ) -> None:
        self.node = node
        self.rules = StampRules.from_seconds(dt, lockstep, float(values[TOLERANCE_KEY]))
        self.gate = StampGate(self.rules)
        self.counters = GuardCounters()
        self._pins = {t: _Pin(t, n) for t, n in expected_sources(values, topics_read).items()}
        self._burst = 0  # exceptions in the current burst
        self._reported: set[tuple[str, str]] = set()  # (topic, foreign node) already logged
        self._lockstep = lockstep
        self._trusted: dict[str, list[Callable[[Any], None]]] = {}  # topic -> callbacks without pinning (tests)
        self._diag = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.RELIABLE_QOS)
        self._poll_order = list(self._pins.values())
        self._poll_next = 0
        # Systematic drops (eha_common.drop_watch): judged every TICK_S on the graph poll's timer (no timer of
        # its own when the node pins a topic), from the counters only.
        self.drop_watch = DropWatch()
        self._judge_due = 0.0
        self._logged: dict[str, tuple[str, float]] = {}  # topic -> (reason, wall time) of its last log line
        self._malformed_why: dict[str, str] = {}  # topic -> first malformed reason
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self._poll_order:
            period = GRAPH_POLL_S / len(self._poll_order)
            node.create_timer(period, self.protect("graph poll", self._poll_graph), clock=steady)
        else:
            node.create_timer(TICK_S, self.protect("drop watch", self._judge), clock=steady)

    # ---- set-up --------------------------------------------------------------------------------
    def create_publisher(self, msg_type: Any, topic: str, qos: QoSProfile | int) -> TaggedPublisher:
        return TaggedPublisher(self.node, msg_type, topic, qos)

    def subscribe(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], None],
        qos: QoSProfile | int,
        *,
        validate: Validator | None = None,
        stamped: bool = True,
    ) -> Any:
        """create_subscription with the guard in front of `callback` (module docstring).

        A pinned topic with a header is subscribed raw: the writer tag and the stamp are read from the CDR bytes
        and only an admitted sample is decoded (eha_common.wire: a payload that is no valid encoding is counted
        as malformed), so a foreign sample costs a few byte comparisons, not a message conversion (a flood then
        cannot starve the node's executor as easily).
        """
        if stamped and topic in self._pins:
            on_raw = self.wrap_raw(msg_type, topic, callback, validate)
            sub = self.node.create_subscription(msg_type, topic, on_raw, qos, raw=True)
            self.watch(topic, sub)
            # An in-process bus (the composed layout, eha_bringup.graph.intra_process) hands message objects
            # from the nodes of its own process, which are trusted: it calls this instead of the raw callback
            # (stamp discipline, validation and the boundary still apply; no writer tag to check).
            sub.local_callback = self._trusted[topic][-1]  # type: ignore[attr-defined]
            return sub
        sub = self.node.create_subscription(msg_type, topic, self.wrap(topic, callback, validate, stamped), qos)
        if topic in self._pins:
            self.watch(topic, sub)
        return sub

    def watch(self, topic: str, subscription: Any) -> None:
        """Count `subscription`'s matched writers when judging untagged samples on `topic` (module docstring):
        for a subscription made outside the guard whose samples go through `raw_filter` (the recorder)."""
        pin = self._pins.get(topic)
        if pin is not None:
            pin.subscriptions.append(subscription)

    def trust(self, node_name: str) -> None:
        """Tests: take `node_name` as the expected publisher of every pinned topic (a fake peer)."""
        for pin in self._pins.values():
            pin.expected = qualified(node_name)
            pin.pinned, pin.tagging, pin.queried = None, False, -1.0
            pin.expected_tags.clear()
            pin.foreign_tags.clear()

    # ---- per message ---------------------------------------------------------------------------
    def wrap(
        self, topic: str, callback: Callable[[Any], None], validate: Validator | None = None, stamped: bool = True
    ) -> Callable[[Any], None]:
        pin = self._pins.get(topic)
        gate = self.gate
        lockstep = self._lockstep
        delivered = self.counters.delivered
        delivered.setdefault(topic, 0)

        def on_message(msg: Any) -> None:
            deliver(msg, pin)

        def deliver(msg: Any, pin: _Pin | None) -> None:
            try:
                if pin is not None and not self._admit(pin, msg, stamped):
                    return
                if stamped:
                    st = msg.header.stamp
                    ns = int(st.sec) * NS_PER_S + int(st.nanosec) if 0 <= st.nanosec < NS_PER_S else None
                    if gate.check(topic, ns, 0 if lockstep else time.monotonic_ns()) is not Verdict.OK:
                        return
                if validate is not None:
                    why = validate(msg)
                    if why is not None:
                        self._malformed(topic, why)
                        return
                delivered[topic] += 1
                callback(msg)
                if self._burst:
                    self._end_burst()
            except (ExternalShutdownException, MemoryError):
                raise
            except Exception:  # the node's boundary: counted, logged, the node carries on
                self._exception(topic)

        self._trusted.setdefault(topic, []).append(lambda msg: deliver(msg, None))
        return on_message

    def wrap_raw(
        self, msg_type: Any, topic: str, callback: Callable[[Any], None], validate: Validator | None = None
    ) -> Callable[[bytes], None]:
        """The guard for a raw subscription of a pinned, header-first topic (see `subscribe`)."""
        pin = self._pins[topic]
        gate = self.gate
        lockstep = self._lockstep
        decode = wire.decode
        delivered = self.counters.delivered
        inner = self.wrap(topic, callback, validate, stamped=True)  # registers the trusted path for tests
        del inner

        def on_raw(data: bytes) -> None:
            try:
                if len(data) < 16:
                    self._malformed(topic, f"{len(data)} bytes, shorter than a header")
                    return
                order: Literal["little", "big"] = "little" if data[1:2] == b"\x01" else "big"
                n = int.from_bytes(data[12:16], order)
                frame = data[16 : 16 + max(n - 1, 0)]
                tag = frame[-TAG_LEN:].decode("ascii", "replace") if frame[-TAG_LEN - 1 : -TAG_LEN] == b"#" else None
                if not self._admit_tag(pin, tag):
                    return
                sec = int.from_bytes(data[4:8], order, signed=True)
                nsec = int.from_bytes(data[8:12], order)
                ns = sec * NS_PER_S + nsec if sec >= 0 and nsec < NS_PER_S else None
                if gate.check(topic, ns, 0 if lockstep else time.monotonic_ns()) is not Verdict.OK:
                    return
                try:
                    msg = decode(data, msg_type)
                except WireError as exc:
                    self._malformed(topic, str(exc))
                    return
                if tag is not None:
                    head = msg.header
                    head.frame_id = split_tag(head.frame_id)[0]
                if validate is not None:
                    why = validate(msg)
                    if why is not None:
                        self._malformed(topic, why)
                        return
                delivered[topic] += 1
                callback(msg)
                if self._burst:
                    self._end_burst()
            except (ExternalShutdownException, MemoryError):
                raise
            except Exception:  # the node's boundary: counted, logged, the node carries on
                self._exception(topic)

        return on_raw

    def deliver(self, topic: str, msg: Any) -> None:
        """Tests (the fuzz test): hand `msg` to every callback on `topic` as if it came from the pinned source
        (stamp discipline, validation and boundary apply; no graph involved)."""
        for callback in self._trusted.get(topic, []):
            callback(msg)

    def protect(self, what: str, callback: Callable[[], Any]) -> Callable[[], None]:
        """The same exception boundary for a timer or another zero-argument callback."""

        def guarded() -> None:
            try:
                callback()
                if self._burst:
                    self._end_burst()
            except (ExternalShutdownException, MemoryError):
                raise
            except Exception:  # boundary (module docstring)
                self._exception(what)

        return guarded

    def raw_filter(self, topic: str) -> Callable[[bytes], bool] | None:
        """For a raw (CDR) subscription with a std_msgs/Header first (JointState, FluidPressure): a function
        saying whether a serialized message comes from the expected publisher (None: topic not pinned)."""
        pin = self._pins.get(topic)
        if pin is None:
            return None
        delivered = self.counters.delivered
        delivered.setdefault(topic, 0)

        def admit(data: bytes) -> bool:
            # CDR: 4 bytes encapsulation, int32 sec, uint32 nanosec, uint32 length (with the NUL), frame_id
            n = int.from_bytes(data[12:16], "little" if data[1:2] == b"\x01" else "big") if len(data) >= 16 else 0
            frame = data[16 : 16 + max(n - 1, 0)].decode("utf-8", "replace")
            if self._admit_tag(pin, split_tag(frame)[1]):
                delivered[topic] += 1
                return True
            return False

        return admit

    def _admit(self, pin: _Pin, msg: Any, stamped: bool) -> bool:
        tag: str | None = None
        if stamped:
            head = msg.header
            base, tag = split_tag(head.frame_id)
            if tag is not None:
                head.frame_id = base
        return self._admit_tag(pin, tag)

    def _admit_tag(self, pin: _Pin, tag: str | None) -> bool:
        if tag is None:
            if not pin.tagging and pin.only_expected and self._matched_expected_only(pin):
                return True
            if not pin.tagging and pin.queried < 0:
                self._query(pin)
                if pin.only_expected and self._matched_expected_only(pin):
                    return True
            return self._foreign(pin, None)
        if tag == pin.pinned:
            return True
        if tag in pin.foreign_tags:
            return self._foreign(pin, tag)
        if tag not in pin.expected_tags:
            self._query(pin)
        if tag in pin.expected_tags:
            if pin.pinned is not None and pin.pinned in pin.expected_tags:
                return self._foreign(pin, tag)  # a second writer of the expected name: the pinned one stays
            if pin.pinned is not None:
                self.counters.source_changes += 1
                self.gate.reset()  # the expected node was replaced (restarted): its stamps start afresh
                self.node.get_logger().warning(
                    f"{pin.topic}: the expected publisher {pin.expected} has a new writer (restarted?); "
                    "stamp discipline restarted"
                )
            pin.pinned, pin.tagging = tag, True
            return True
        if tag not in pin.foreign_tags and self._unidentified(pin, tag):
            return self._wait(pin)
        return self._foreign(pin, tag)

    @staticmethod
    def _unidentified(pin: _Pin, tag: str) -> bool:
        """The writer of `tag` may still be identified: discovery has matched it but not named it yet (its GID
        is on the graph without a node name, or a subscription of the topic has matched more writers than the
        graph lists). A tag that stays unknown with the graph complete is foreign (e.g. a replayed old tag)."""
        if tag in pin.unnamed_tags:
            return True
        return pin.publishers >= 0 and any(sub.get_publisher_count() > pin.publishers for sub in pin.subscriptions)

    def _wait(self, pin: _Pin) -> bool:
        """A sample of a writer discovery has not identified yet: dropped (a lockstep writer re-publishes), counted
        apart from the foreign ones (docs/security.md: such samples wait)."""
        c = self.counters.unidentified
        c[pin.topic] = c.get(pin.topic, 0) + 1
        return False

    @staticmethod
    def _matched_expected_only(pin: _Pin) -> bool:
        """No subscription of the topic has matched more writers than the graph shows of the expected node (a
        writer matched before its node's name reached the graph would otherwise pass as the expected one)."""
        allowed = len(pin.expected_tags)
        return all(sub.get_publisher_count() <= allowed for sub in pin.subscriptions)

    def _query(self, pin: _Pin, force: bool = False) -> None:
        now = time.monotonic()
        if not force and pin.queried >= 0 and now - pin.queried < _REQUERY_S:
            return
        pin.queried = now
        infos = self.node.get_publishers_info_by_topic(pin.topic)
        pin.publishers = len(infos)
        # A writer whose node is not discovered yet (the graph names it _NODE_NAME_UNKNOWN_) is neither
        # expected nor foreign: its samples wait (dropped, not cached) until its name is known.
        known = [i for i in infos if i.node_name != _UNKNOWN]
        pin.unnamed_tags = {gid_hex(i.endpoint_gid) for i in infos if i.node_name == _UNKNOWN}
        expected = {gid_hex(i.endpoint_gid) for i in known if _fqn(i) == pin.expected}
        others = {gid_hex(i.endpoint_gid): _fqn(i) for i in known if _fqn(i) != pin.expected}
        pin.expected_tags = expected
        pin.only_expected = bool(expected) and not others and len(known) == len(infos)
        new = set(others.values()) - pin.foreign_nodes
        pin.foreign_nodes |= set(others.values())
        if len(pin.foreign_tags) > _MAX_FOREIGN_TAGS:
            pin.foreign_tags.clear()
        pin.foreign_tags.update(others)
        for name in sorted(new):
            self._report(pin.topic, name, "publishes on a ring topic")

    def publisher_count(self, topic: str) -> int:
        """Publishers on `topic`: for a pinned topic as of its last graph poll (at most GRAPH_POLL_S old, no
        graph query: a node's diagnostics report reads it), else counted now."""
        pin = self._pins.get(topic)
        if pin is not None and pin.publishers >= 0:
            return pin.publishers
        return int(self.node.count_publishers(topic))

    def _poll_graph(self) -> None:
        """Query the next pinned topic in turn (round robin); publish the status at once on a new foreign node."""
        pin = self._poll_order[self._poll_next]
        self._poll_next = (self._poll_next + 1) % len(self._poll_order)
        before = len(pin.foreign_nodes)
        self._query(pin, force=True)
        if len(pin.foreign_nodes) != before:  # foreign_nodes only grows
            self.publish_status()
        if time.monotonic() >= self._judge_due:
            self._judge()

    def _foreign(self, pin: _Pin, tag: str | None) -> bool:
        c = self.counters.foreign
        c[pin.topic] = c.get(pin.topic, 0) + 1
        pin.last_foreign = UNTAGGED if tag is None else pin.foreign_tags.get(tag, NOT_ON_GRAPH)
        if tag is not None and tag not in pin.foreign_tags and tag not in pin.expected_tags:
            # A writer not on the graph (a replayed recording's old tag), or not discovered yet: not cached,
            # the next unknown tag queries the graph again (at most every _REQUERY_S).
            self._report(pin.topic, "?", f"sent a sample tagged by writer {tag}, which is not on the graph")
        elif tag is None and (pin.topic, "(untagged)") not in self._reported:
            self._report(pin.topic, "(untagged)", "sent untagged samples while other publishers are on the topic")
        return False

    def _report(self, topic: str, name: str, what: str) -> None:
        if (topic, name) in self._reported:
            return
        self._reported.add((topic, name))
        pin = self._pins[topic]
        self.node.get_logger().warning(
            f"foreign publisher on {topic}: {name} {what}; only samples of {pin.expected} are used, "
            "the others are dropped and counted (docs/security.md)"
        )

    def _malformed(self, topic: str, why: str) -> None:
        c = self.counters.malformed
        n = c[topic] = c.get(topic, 0) + 1
        if n == 1:
            self._malformed_why[topic] = why
            self.node.get_logger().warning(f"{topic}: malformed message dropped ({why}); further ones are counted")

    def _exception(self, where: str) -> None:
        if not self.node.context.ok():
            # SIGINT / SIGTERM shut the context down under a running callback: its RCLError ("context is
            # invalid") is the process stopping, not a fault of the node; the spin loop ends on its own.
            self.node.get_logger().debug(f"callback ({where}) interrupted by the shutdown")
            return
        self.counters.callback_errors += 1
        self._burst += 1
        if self._burst == 1:
            self.node.get_logger().error(
                f"exception in a callback ({where}), caught at the node's boundary; the node carries on "
                f"(further exceptions are counted until a callback succeeds):\n{traceback.format_exc()}"
            )

    def _end_burst(self) -> None:
        self.node.get_logger().warning(
            f"{self._burst} callback exception(s) in the last burst; callbacks succeed again"
        )
        self._burst = 0

    # ---- systematic drops (eha_common.drop_watch) ----------------------------------------------
    def drop_counts(self) -> dict[str, dict[str, int]]:
        """topic -> reason -> samples dropped so far (foreign, malformed and the stamp rules)."""
        c = self.counters
        out: dict[str, dict[str, int]] = {}
        for topic, n in c.foreign.items():
            out.setdefault(topic, {})[FOREIGN] = n
        for topic, n in c.malformed.items():
            out.setdefault(topic, {})[MALFORMED] = n
        for topic, per in self.gate.drops.items():
            into = out.setdefault(topic, {})
            for verdict, n in per.items():
                into[verdict.value] = n
        return out

    def _context(self, topic: str) -> DropContext:
        pin = self._pins.get(topic)
        role = RING_SOURCES.get(topic)
        return DropContext(
            lockstep=self._lockstep,
            dt_s=self.rules.dt_ns / NS_PER_S,
            tolerance_s=self.rules.tolerance_ns / NS_PER_S,
            node=self.node.get_name(),
            expected=pin.expected if pin is not None else "",
            source_key=source_key(role) if pin is not None and role is not None else "",
            foreign=pin.last_foreign if pin is not None else "",
            malformed_why=self._malformed_why.get(topic, ""),
        )

    def systematic(self) -> dict[str, str]:
        """topic -> the explanation of its systematic drop (eha_common.drop_watch.explain), for the topics
        whose input is now all dropped for one reason."""
        return {t: explain(s, self._context(t)) for t, s in sorted(self.drop_watch.active.items())}

    def _judge(self) -> None:
        """Judge the counters of the last window; log and publish the status at once on a change."""
        now = time.monotonic()
        self._judge_due = now + TICK_S
        new, cleared = self.drop_watch.update(now, self.drop_counts(), self.counters.delivered)
        log = self.node.get_logger()
        for s in new:
            log.warning(f"all input dropped on {explain(s, self._context(s.topic))}")
            self._logged[s.topic] = (s.reason, now)
        for topic, s in self.drop_watch.active.items():  # a systematic drop that goes on: one line per 10 s
            if now - self._logged.get(topic, ("", now))[1] >= SYSTEMATIC_LOG_S:
                log.warning(f"still all input dropped on {explain(s, self._context(topic))}")
                self._logged[topic] = (s.reason, now)
        for topic in cleared:
            reason = self._logged.pop(topic, ("?", now))[0]
            log.info(f"{topic}: samples accepted again (no longer all dropped as {reason})")
        if new or cleared:
            self.publish_status()

    # ---- diagnostics ---------------------------------------------------------------------------
    def values(self) -> dict[str, str]:
        c = self.counters
        return {
            "systematic_drops": ",".join(f"{t}:{s.reason}" for t, s in sorted(self.drop_watch.active.items())),
            "foreign_messages": ",".join(f"{t}={n}" for t, n in sorted(c.foreign.items())),
            "foreign_publishers": ",".join(
                f"{t}={'|'.join(sorted(p.foreign_nodes))}" for t, p in sorted(self._pins.items()) if p.foreign_nodes
            ),
            "stamps_dropped": self.gate.summary(),
            "malformed_messages": ",".join(f"{t}={n}" for t, n in sorted(c.malformed.items())),
            "unidentified_messages": ",".join(f"{t}={n}" for t, n in sorted(c.unidentified.items())),
            "callback_errors": str(c.callback_errors),
            "source_changes": str(c.source_changes),
            "expected_sources": ",".join(f"{t}={p.expected}" for t, p in sorted(self._pins.items())),
        }

    def level(self) -> tuple[bytes, str]:
        c = self.counters
        foreign = {t: sorted(p.foreign_nodes) for t, p in self._pins.items() if p.foreign_nodes}
        systematic = self.systematic()
        if systematic:  # the node is starved of an input: the likely cause and the fix come first
            level = DiagnosticStatus.ERROR if c.callback_errors else DiagnosticStatus.WARN
            errors = f"; {c.callback_errors} callback exception(s) caught (see the log)" if c.callback_errors else ""
            return level, "all input dropped on " + "; and on ".join(systematic.values()) + errors
        if c.callback_errors:
            return DiagnosticStatus.ERROR, f"{c.callback_errors} callback exception(s) caught (see the log)"
        if foreign or c.foreign:
            named = "; ".join(f"{t}: {', '.join(n)}" for t, n in sorted(foreign.items()))
            return (
                DiagnosticStatus.WARN,
                f"foreign publishers on ring inputs ({named}); {sum(c.foreign.values())} samples dropped",
            )
        if self.gate.dropped() or c.malformed:
            return DiagnosticStatus.WARN, "inputs dropped by the stamp discipline or as malformed"
        return DiagnosticStatus.OK, "inputs from the expected publishers only"

    def status(self) -> DiagnosticStatus:
        """The guard's status, appended by the node to each of its /diagnostics arrays."""
        level, message = self.level()
        status = DiagnosticStatus(
            level=level, name=f"input guard: {self.node.get_name()}", message=message, hardware_id="eha"
        )
        status.values = messages.key_values(self.values())
        return status

    def publish_status(self) -> None:
        """Publish the guard's status at once (a foreign publisher appeared)."""
        arr = DiagnosticArray(status=[self.status()])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self._diag.publish(arr)


def parse_counts(value: str) -> dict[str, int]:
    """{topic: n} from a "topic=n,..." value of the guard's /diagnostics."""
    out: dict[str, int] = {}
    for item in filter(None, value.split(",")):
        topic, _, n = item.rpartition("=")
        if topic and n.isdigit():
            out[topic] = int(n)
    return out
