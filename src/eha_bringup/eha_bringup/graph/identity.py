"""Which writers belong to a run, and which eha graphs are already live on a domain (`eha run`'s pre-flight).

Run membership. Every eha writer tags `header.frame_id` with its GID (docs/security.md "Source pinning"); the
node names of two graphs on one domain are the same (`/plant_sim`, ...), so a name cannot tell this run's
plant from another run's. The GID can: with Fast DDS (rmw_fastrtps_cpp, the RMW of these wheels) a writer's
GID is its RTPS GUID, whose prefix is vendor id 0x01 0x0f, two host bytes, the low 16 bits of the **process
id** of the writer's process (little endian), two random bytes and the participant id. The runner knows the
PIDs of the processes it started (the nodes, or the composed process, and itself), so a writer whose GUID
names another process is not of this run. Writers of another RMW (another vendor id) cannot be attributed
this way: `RunMembership.owns` returns None for them and the name pinning alone decides, as before.

Live graphs. `live_graphs(domains)` opens one short-lived, hidden participant per domain, waits for discovery
to settle and reports the eha graphs it found: nodes named like the ring's (`plant_sim`, `observer`,
`ftc_switch`, `controller`), `eha run` runners (`eha_run_<run id>`) and any node publishing a ring topic.
A recorder (`eha record`) or an inspection tool (`eha topic`, hidden `_eha_*` nodes) alone is not a graph.
"""

from __future__ import annotations

import os
import time
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

FASTDDS_VENDOR = b"\x01\x0f"
RING_NODE_NAMES = ("plant_sim", "observer", "ftc_switch", "controller")
RUN_NODE_PREFIX = "eha_run_"  # the runner's node of every `eha run` graph: eha_run_<run id>
PREFLIGHT_MIN_S = 2.0  # s: how long an empty domain is watched before it counts as free (discovery here: 0.1-3 s)
PREFLIGHT_SETTLE_S = 0.5  # s: an empty domain counts as free once its (empty) picture held this long
# s: a graph found is reported once its picture held this long, or at once when it is complete (a runner and
# the four ring nodes): under load a live graph's nodes are discovered one by one over seconds, and a report
# of the first one alone would not name the run (1.5 s was too short once on a loaded machine: three ring
# nodes reported, neither the plant nor the runner yet). Only the refusal path waits for it.
PREFLIGHT_FOUND_SETTLE_S = 3.0
PREFLIGHT_MAX_S = 6.0  # s: the ceiling of the whole check


def new_run_id() -> str:
    """A unique run id: 12 hex digits (a uuid4's first 48 bits), usable in a ROS node name."""
    return uuid.uuid4().hex[:12]


def run_node_name(run_id: str) -> str:
    return RUN_NODE_PREFIX + run_id


def gid_bytes(gid: str | bytes | Iterable[int]) -> bytes:
    """A GID as bytes: a writer tag's 32 hex digits (with or without the leading '#'), or the graph's int list."""
    if isinstance(gid, str):
        text = gid.removeprefix("#")
        try:
            return bytes.fromhex(text)
        except ValueError:
            return b""
    return bytes(gid)


def writer_pid16(gid: str | bytes | Iterable[int]) -> int | None:
    """The low 16 bits of the writer's process id from a Fast DDS GUID; None when the GID is not one."""
    raw = gid_bytes(gid)
    if len(raw) < 12 or raw[:2] != FASTDDS_VENDOR:
        return None
    return int.from_bytes(raw[4:6], "little")


@dataclass
class RunMembership:
    """The processes of one run (their PIDs); `owns(gid)` says whether a writer is one of theirs."""

    run_id: str
    pids: set[int] = field(default_factory=set)
    _pid16: set[int] = field(default_factory=set, repr=False)

    def __post_init__(self) -> None:
        self.pids.add(os.getpid())
        self._pid16.update(p & 0xFFFF for p in self.pids)

    def add(self, pid: int | None) -> None:
        if pid is not None:
            self.pids.add(int(pid))
            self._pid16.add(int(pid) & 0xFFFF)

    def owns(self, gid: str | bytes | Iterable[int]) -> bool | None:
        """True / False for a Fast DDS writer GID; None when it cannot be attributed (another RMW, a malformed tag)."""
        pid16 = writer_pid16(gid)
        if pid16 is None:
            return None
        return pid16 in self._pid16


@dataclass(frozen=True)
class LiveGraph:
    """An eha graph found live on a domain."""

    domain: int
    nodes: tuple[str, ...]  # fully qualified node names
    run_ids: tuple[str, ...]  # ids of the `eha run` runners among them
    publishers: dict[str, tuple[str, ...]]  # ring topic -> fully qualified publishing nodes

    @property
    def complete(self) -> bool:
        """A runner (`eha_run_<id>`) and the four ring nodes: nothing more of an `eha run` graph to discover."""
        names = {n.rsplit("/", 1)[-1] for n in self.nodes}
        return bool(self.run_ids) and set(RING_NODE_NAMES) <= names

    def describe(self) -> str:
        runs = f" (eha run {', '.join(self.run_ids)})" if self.run_ids else ""
        pubs = "; ".join(f"{t} by {', '.join(n)}" for t, n in sorted(self.publishers.items())[:3])
        more = f" (+{len(self.publishers) - 3} topics)" if len(self.publishers) > 3 else ""
        return f"domain {self.domain}: nodes {', '.join(self.nodes)}{runs}" + (
            f"; publishing {pubs}{more}" if pubs else ""
        )


def _fqn(name: str, namespace: str) -> str:
    return (namespace.rstrip("/") + "/" + name) if namespace not in ("", "/") else "/" + name


def _snapshot(
    node: object, ring_topics: Sequence[str]
) -> tuple[frozenset[tuple[str, str]], dict[str, tuple[str, ...]]]:
    names = frozenset(
        (n, ns)
        for n, ns in node.get_node_names_and_namespaces()  # type: ignore[attr-defined]
        if not n.startswith("_")
    )
    topics = {t for t, _types in node.get_topic_names_and_types()}  # type: ignore[attr-defined]
    pubs: dict[str, tuple[str, ...]] = {}
    for topic in ring_topics:
        if topic not in topics:
            continue
        who = sorted(
            {
                _fqn(i.node_name, i.node_namespace)
                for i in node.get_publishers_info_by_topic(topic)  # type: ignore[attr-defined]
                if not i.node_name.startswith("_")
            }
        )
        if who:
            pubs[topic] = tuple(who)
    return names, pubs


def _graph_of(domain: int, names: frozenset[tuple[str, str]], pubs: dict[str, tuple[str, ...]]) -> LiveGraph | None:
    publishing = {n for who in pubs.values() for n in who}
    eha = sorted(
        _fqn(n, ns)
        for n, ns in names
        if n in RING_NODE_NAMES or n.startswith(RUN_NODE_PREFIX) or _fqn(n, ns) in publishing
    )
    eha = sorted(set(eha) | publishing)
    if not eha:
        return None
    runs = tuple(sorted(n.removeprefix(RUN_NODE_PREFIX) for n, _ns in names if n.startswith(RUN_NODE_PREFIX)))
    return LiveGraph(domain, tuple(eha), runs, pubs)


def live_graphs(
    domains: Sequence[int],
    *,
    min_s: float = PREFLIGHT_MIN_S,
    settle_s: float = PREFLIGHT_SETTLE_S,
    found_settle_s: float = PREFLIGHT_FOUND_SETTLE_S,
    max_s: float = PREFLIGHT_MAX_S,
) -> list[LiveGraph]:
    """The eha graphs live on each of `domains` (one hidden participant per domain, all watched at once).

    A domain with an eha graph is reported as soon as that graph is complete (`LiveGraph.complete`) or its
    picture has been stable for `found_settle_s`; an empty one is watched `min_s` and until its picture held
    `settle_s` (discovery of a running participant takes 0.1-3 s on this machine); never longer than `max_s`
    in all. Discovery range: the environment's ROS_AUTOMATIC_DISCOVERY_RANGE (the caller sets it).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from eha_common.sources import RING_SOURCES

    ring = tuple(RING_SOURCES)
    opened: list[tuple[int, Context, Node]] = []
    found: dict[int, LiveGraph] = {}
    try:
        for domain in domains:
            ctx = Context()
            rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
            node = rclpy.create_node(
                f"_eha_preflight_{os.getpid()}", context=ctx, enable_rosout=False, start_parameter_services=False
            )
            opened.append((domain, ctx, node))
        start = time.monotonic()
        last: dict[int, tuple[object, float]] = {}
        pending = {d for d, _c, _n in opened}
        while pending and (now := time.monotonic()) - start < max_s:
            for domain, _ctx, node in opened:
                if domain not in pending:
                    continue
                snap = _snapshot(node, ring)
                graph = _graph_of(domain, *snap)
                key = (snap[0], tuple(sorted(snap[1].items())))
                prev = last.get(domain)
                if prev is None or prev[0] != key:
                    last[domain] = (key, now)
                    continue
                stable = now - prev[1]
                if graph is not None and (graph.complete or stable >= found_settle_s):
                    found[domain] = graph
                    pending.discard(domain)
                elif graph is None and now - start >= min_s and stable >= settle_s:
                    pending.discard(domain)
            time.sleep(0.05)
        for domain, _ctx, node in opened:  # at the ceiling: whatever is known
            if domain in pending:
                graph = _graph_of(domain, *_snapshot(node, ring))
                if graph is not None:
                    found[domain] = graph
    finally:
        for _domain, ctx, node in opened:
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    return [found[d] for d in domains if d in found]
