"""In-process fast path between the nodes of one process: what rclcpp calls intra-process communication.

rclpy has none: two nodes in one process exchange every message through the DDS middleware (serialise,
shared-memory transport, take, deserialise, executor dispatch), ~100 us per JointState delivery here. The
composed layout (eha_bringup.graph.composed) connects its nodes through this bus instead:

- every subscription of a node whose topic is published by another node of the process (same type) is
  taken off DDS (destroyed) and served by direct calls with the published message object itself (same
  float64 values: the data path is bit-identical, test/test_graph_equivalence);
- a publish queues (callback, msg) for each local subscriber in a FIFO drained by the loop (`drain`): a
  chain of callbacks never recurses (the plant's answer to a command is published inside the command's
  callback), and per-topic delivery order is publication order, as with DDS;
- the topic is still published on DDS whenever a reader outside the bus is matched (another process, a
  monitoring tool, `ros2 topic echo`): outside readers see the same topic set as before; with none it is
  not serialised at all. A reliable outside reader that does not keep up makes Fast DDS refuse the publish
  after blocking 100 ms; the loop then leaves that topic's outside readers out for 1 s (counted, logged once)
  rather than block again: the loop never waits for a reader outside the process;
- `taps` see every published message with its publication time (system clock, ns), off the critical path:
  a publish only queues (topic, msg, time) and `drain_taps` hands them to the taps later, when the loop
  has time (the in-process recorder: eha_bringup.recording; in realtime between the ring's answer and the
  next deadline, never delaying a tick; at the end of a run everything left is handed over). A loop that has
  no time left at all (a realtime loop overrunning every tick) would grow that queue without bound: beyond
  MAX_TAP_BACKLOG queued messages each publish hands the oldest one over at once, so the recording's memory
  is bounded and the loop pays for the recording it would otherwise postpone (counted: `taps_forced`).

Local delivery is lossless and in order for every QoS (a DDS best-effort/keep-last reader may drop):
stronger than the contract, never weaker. Messages are shared, not copied: subscribers treat them as
read-only (rclcpp's const shared pointer), which every eha node does.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

RCLError = _rclpy.RCLError
Tap = Callable[[str, Any, int], None]  # (topic, message, publication time in ns of time.time_ns)
_RECHECK_S = 0.1  # s (wall): how often a publisher re-counts its readers outside the bus
_SUSPEND_S = 1.0  # s (wall) a topic's outside readers are left out after a refused publish
MAX_TAP_BACKLOG = 30_000  # messages queued for the taps (~2 s of the ring at 1 kHz, ~100 MB) before publish hands over


@dataclass
class _Route:
    topic: str
    publisher: Publisher
    callbacks: list[tuple[Callable[..., None], bool]]  # (callback, wants message_info)
    dds_publish: Callable[[Any], None]
    outside: int = 0  # readers outside the bus matched at the last count
    counted_at: float = -1.0
    published: int = 0
    sent_dds: int = 0
    dds_errors: int = 0
    suspended_until: float = 0.0  # monotonic s: no DDS publish before (after a refused one)


@dataclass
class BusSummary:
    """What `IntraProcessBus.connect` rewired."""

    routes: dict[str, int] = field(default_factory=dict)  # topic -> local subscribers served directly
    kept_on_dds: list[str] = field(default_factory=list)  # subscriptions without a local publisher


class IntraProcessBus:
    """Direct delivery between the nodes of one process (see the module doc)."""

    def __init__(self) -> None:
        self._queue: deque[tuple[Callable[..., None], Any, Any]] = deque()
        self._deferred: deque[Callable[[], None]] = deque()  # `defer`: run once the queue is delivered
        self._tap_queue: deque[tuple[str, Any, int]] = deque()
        self._routes: list[_Route] = []
        self.taps: list[Tap] = []
        self.delivered = 0
        self.taps_forced = 0  # messages handed to the taps by a publish (backlog over MAX_TAP_BACKLOG)

    def connect(self, nodes: Iterable[Node]) -> BusSummary:
        """Serve every subscription of `nodes` that has a publisher among `nodes` through the bus."""
        nodes = list(nodes)
        pubs: dict[str, list[tuple[Node, Publisher]]] = {}
        for node in nodes:
            for pub in list(node.publishers):
                pubs.setdefault(pub.topic_name, []).append((node, pub))
        local: dict[tuple[str, Any], list[tuple[Node, Subscription]]] = {}
        summary = BusSummary()
        for node in nodes:
            for sub in list(node.subscriptions):
                topic = sub.topic_name
                local_ok = not sub.raw or getattr(sub, "local_callback", None) is not None  # guarded raw: see below
                if any(p.msg_type is sub.msg_type for _, p in pubs.get(topic, [])) and local_ok:
                    local.setdefault((topic, sub.msg_type), []).append((node, sub))
                elif topic not in ("/parameter_events",):
                    summary.kept_on_dds.append(f"{node.get_name()}:{topic}")
        for node in nodes:
            for pub in list(node.publishers):
                subs = local.get((pub.topic_name, pub.msg_type), [])
                # A raw subscription of the input guard (eha_common.input_guard) offers a message-object callback
                # for trusted in-process publishers (`local_callback`): the bus calls that one.
                callbacks = [
                    (s.local_callback, False)
                    if s.raw
                    else (s.callback, s._callback_type == Subscription.CallbackType.WithMessageInfo)
                    for _n, s in subs
                ]
                if not callbacks and not self.taps_wanted(pub.topic_name):
                    continue
                route = _Route(pub.topic_name, pub, callbacks, pub.publish)
                pub.publish = self._publisher_for(route)  # type: ignore[method-assign]
                self._routes.append(route)
                summary.routes[pub.topic_name] = summary.routes.get(pub.topic_name, 0) + len(callbacks)
        for subs in local.values():
            for node, sub in subs:
                node.destroy_subscription(sub)  # served by the bus from now on: no second delivery over DDS
        return summary

    @staticmethod
    def taps_wanted(topic: str) -> bool:
        """Every /eha topic is routed (so a tap sees it) even without a local subscriber."""
        return topic.startswith("/eha/") or topic == "/clock"

    def _publisher_for(self, route: _Route) -> Callable[[Any], None]:
        queue = self._queue
        tap_queue = self._tap_queue
        callbacks = route.callbacks
        taps = self.taps
        topic = route.topic
        clock = time.time_ns
        pub = route.publisher
        dds_publish = route.dds_publish

        def publish(msg: Any) -> None:
            route.published += 1
            now = time.monotonic()
            if now - route.counted_at > _RECHECK_S:
                route.outside = pub.get_subscription_count()  # local subscriptions are destroyed: outside only
                route.counted_at = now
            if route.outside and now >= route.suspended_until:
                try:
                    dds_publish(msg)
                    route.sent_dds += 1
                except RCLError as exc:
                    # A reliable reader outside the process that does not keep up fills the writer's history
                    # (Fast DDS gives up after its blocking time): the outside copy is lost, never the loop's.
                    route.dds_errors += 1
                    # Each refusal cost the loop the writer's blocking time (100 ms): leave the outside readers
                    # of this topic out for a while instead of paying it again on every publish.
                    route.suspended_until = now + _SUSPEND_S
                    if route.dds_errors == 1:
                        pub_logger(route).warning(
                            f"{topic}: publish to readers outside the process failed ({exc}); the in-process "
                            "delivery goes on, further failures are counted (bus stats)"
                        )
            if taps:
                tap_queue.append((topic, msg, clock()))
                if len(tap_queue) > MAX_TAP_BACKLOG:
                    self._hand_oldest()
            for cb, with_info in callbacks:
                queue.append((cb, msg, with_info))

        return publish

    def _hand_oldest(self) -> None:
        """The oldest queued message to the taps now (the backlog is full: module docstring)."""
        topic, msg, stamp = self._tap_queue.popleft()
        for tap in self.taps:
            tap(topic, msg, stamp)
        self.taps_forced += 1

    def pending(self) -> int:
        return len(self._queue)

    def drain(self, max_s: float | None = None) -> int:
        """Deliver queued messages (and what their callbacks publish) until the queue is empty or `max_s`
        wall seconds passed; returns the number of deliveries."""
        queue = self._queue
        deferred = self._deferred
        n = 0
        end = None if max_s is None else time.monotonic() + max_s
        while queue or deferred:
            if not queue:  # every queued message delivered: the deferred work (`defer`), in its order
                deferred.popleft()()
                continue
            cb, msg, with_info = queue.popleft()
            if with_info:
                cb(msg, _local_info())
            else:
                cb(msg)
            n += 1
            if end is not None and not n & 63 and time.monotonic() > end:
                break
        self.delivered += n
        return n

    def defer(self, fn: Callable[[], None]) -> None:
        """Run fn in `drain` once every message queued before it (and what their callbacks publish) is delivered:
        work a node owes for a sample that nothing downstream waits for (the observer's online estimate and
        bank step, after the ring's command is out). A node that needs it done earlier does it itself."""
        self._deferred.append(fn)

    def taps_pending(self) -> int:
        return len(self._tap_queue)

    def drain_taps(self, max_s: float | None = None) -> bool:
        """Hand queued messages to the taps for up to `max_s` wall seconds (None: all); True if any was."""
        q = self._tap_queue
        if not q:
            return False
        taps = self.taps
        end = None if max_s is None else time.monotonic() + max_s
        n = 0
        while q:
            topic, msg, stamp = q.popleft()
            for tap in taps:
                tap(topic, msg, stamp)
            n += 1
            if end is not None and not n & 7 and time.monotonic() > end:
                break
        return True

    def stats(self) -> dict[str, dict[str, int]]:
        """topic -> published / sent on DDS (outside readers) / local subscribers."""
        out: dict[str, dict[str, int]] = {}
        for r in self._routes:
            s = out.setdefault(r.topic, {"published": 0, "sent_dds": 0, "dds_errors": 0, "local_subscribers": 0})
            s["published"] += r.published
            s["sent_dds"] += r.sent_dds
            s["dds_errors"] += r.dds_errors
            s["local_subscribers"] += len(r.callbacks)
        return out


def pub_logger(route: _Route) -> Any:
    from rclpy.logging import get_logger

    return get_logger(route.publisher.logger_name)


def _local_info() -> dict[str, int]:
    """message_info of a direct delivery (a callback that takes (msg, info)): source = reception time."""
    now = time.time_ns()
    return {"source_timestamp": now, "received_timestamp": now}
