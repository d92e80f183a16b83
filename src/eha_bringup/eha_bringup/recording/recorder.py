"""Bag recorder: every /eha topic plus /clock and /diagnostics (or an explicit list) into a rosbag2 bag.

Output: a rosbag2 bag directory (metadata version 9, MCAP storage, what Jazzy's rosbag2 reads) written
with rosbags' Writer. Topics and their types are discovered on the live graph and re-discovered every
`discovery_period` s, so topics that appear later are recorded too. Each topic is subscribed in raw
(serialized) mode and the received CDR bytes are written unchanged: rclpy's serialize_message pads
empty sequences with uninitialised bytes that rosbags' deserializer rejects, so re-serialising is unsafe.

QoS: the subscription matches the publishers found (bag.qos.matching_qos, the rosbag2 rule) and the
publishers' offered profiles are stored in the metadata (`offered_qos_profiles`, rosbag2's v9 YAML form).

Durability: rosbags keeps the open MCAP chunk in memory; `flush()` (every `flush_period` s) closes the
chunk and hands the bytes to the OS, so a SIGKILL loses at most the last `flush_period` seconds and
the rest is recoverable with `bag_recovery.recover` (docs/recording.md). `close()` writes the MCAP
summary, footer and metadata.yaml. Message log times are receive times: system time, or ROS time with
`use_sim_time` (rosbag2's behaviour).

In-process use (the graph runner):

    rec = BagRecorder("bags/run1", context=ctx)
    executor.add_node(rec.node)
    ...spin...
    executor.remove_node(rec.node)
    summary = rec.close()   # complete, readable bag
    rec.destroy()
"""

from __future__ import annotations

import shutil
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from eha_bringup.bag import cdr
from eha_bringup.bag import writer as bag_writer
from eha_bringup.bag.message_types import message_class
from eha_bringup.bag.qos import RECORDING_DEPTH, matching_qos, to_rosbags_qos
from eha_bringup.bag.writer_process import WriterProcess
from eha_bringup.errors import BagExistsError, CommandError, RecorderError
from eha_common import wire
from eha_common.input_guard import InputGuard, split_tag
from eha_common.sources import RING_SOURCES

EHA_PREFIX = "/eha/"
ALWAYS_RECORDED = ("/clock", "/diagnostics")
_PUBLISHER_CHECKS_PER_SCAN = 2  # recorded topics whose publishers each discovery scan checks (in turn)


def default_selection(topic: str) -> bool:
    """The recorder's default topic set: every /eha topic plus /clock and /diagnostics."""
    return topic.startswith(EHA_PREFIX) or topic in ALWAYS_RECORDED


def normalize_topic(name: str) -> str:
    """Fully qualified topic name ('eha/x' -> '/eha/x'); CommandError for an empty or malformed name."""
    name = name.strip()
    if not name or name == "/" or " " in name or "//" in name:
        raise CommandError(f"'{name}' is not a valid topic name")
    return name if name.startswith("/") else "/" + name


@dataclass
class TopicRecording:
    """One recorded topic: its bag connection, subscription QoS and message count."""

    topic: str
    msgtype: str
    qos: QoSProfile
    offered: list[QoSProfile]
    connection: Any
    subscription: Subscription | None = None
    count: int = 0
    last: bytes | None = None  # the last message received (raw CDR)
    local: bool = False  # fed by an in-process bus tap (local_tap), no DDS subscription


@dataclass(frozen=True)
class RecordSummary:
    """What a recording holds once closed."""

    path: Path
    received: int  # messages the recorder's subscriptions delivered
    written: int  # messages in the bag (== received: every received message is written)
    per_topic: dict[str, int]
    types: dict[str, str]
    skipped: dict[str, str]  # topic -> why it was not recorded
    missing: tuple[str, ...]  # explicitly requested topics that never had a publisher
    duration_s: float  # wall time from start to close

    def describe(self) -> str:
        lines = [
            f"recorded {self.written} messages (received {self.received}) on {len(self.per_topic)} topics "
            f"in {self.duration_s:.1f} s into {self.path}"
        ]
        lines += [f"  {t}: {n} [{self.types[t]}]" for t, n in sorted(self.per_topic.items())]
        lines += [f"  skipped {t}: {why}" for t, why in sorted(self.skipped.items())]
        lines += [f"  never published: {t}" for t in self.missing]
        return "\n".join(lines)


@dataclass
class _Definitions:
    """Message definitions and RIHS01 hashes from rosbags' Jazzy type store."""

    store: Any = field(default=None)

    def lookup(self, msgtype: str) -> tuple[str, str]:
        if self.store is None:
            from rosbags.typesys import Stores, get_typestore

            self.store = get_typestore(Stores.ROS2_JAZZY)
        if msgtype not in self.store.fielddefs:
            raise KeyError(msgtype)
        msgdef, _ = self.store.generate_msgdef(msgtype, ros_version=2)
        return msgdef, self.store.hash_rihs01(msgtype)


class BagRecorder:
    """Records topics of the live graph into a new rosbag2 (MCAP, v9) bag at `output`.

    Parameters
    ----------
    output : bag directory to create; BagExistsError if it exists (a bag is never overwritten)
    context : rclpy Context of the recorder's node (default: the global one)
    topics : explicit topic names, or None for `default_selection` (every /eha topic, /clock, /diagnostics)
    node_name : name of the recorder node
    discovery_period : s between graph scans for new topics
    flush_period : s between chunk flushes (bounds what a SIGKILL loses)
    use_sim_time : stamp messages with ROS time (/clock) instead of system time
    depth : keep-last depth of the best-effort recording subscriptions (reliable ones read keep-all)
    custom_data : string key/values stored in the bag's metadata (`custom_data`, e.g. the run's scenario)
    local_topics : topic -> (type, offered QoS) recorded from an in-process bus instead of a DDS subscription
        (the composed layout, eha_bringup.graph.intra_process): `local_tap()` returns the bus tap that
        encodes each published message to CDR (`LOCAL_ENCODERS`) and writes it; discovery leaves them alone
    writer_process : run the bag Writer in a child process (bag/writer_process.py): the file work leaves
        this process's CPU time (the control loop's, in the composed layout)
    sources : `sources.*` values (eha_common.sources) when the recorder belongs to a known graph (`eha run`):
        samples of other publishers on ring topics are then not recorded, only counted (`foreign`);
        None (`eha record`): everything on the selected topics is recorded
    membership : the run's processes (eha_bringup.graph.identity.RunMembership, `eha run`): a sample of a tagged
        ring topic (JointState, FluidPressure) is written only when its writer tag is a GID of one of them; an
        untagged sample, or one of another process (another run on the same domain), is not written and is
        counted in `not_of_run` (with `sources`; the runner fails such a run)
    """

    def __init__(
        self,
        output: str | Path,
        *,
        context: Context | None = None,
        topics: Sequence[str] | None = None,
        node_name: str = "eha_recorder",
        discovery_period: float = 0.25,
        flush_period: float = 0.5,
        use_sim_time: bool = False,
        depth: int = RECORDING_DEPTH,
        custom_data: Mapping[str, str] | None = None,
        local_topics: Mapping[str, tuple[str, QoSProfile]] | None = None,
        writer_process: bool = False,
        sources: Mapping[str, Any] | None = None,
        membership: Any = None,
    ) -> None:
        self.path = Path(output)
        self._membership = membership
        self.not_of_run: dict[str, int] = {}  # topic -> samples not written: no writer of this run
        if self.path.exists():
            raise BagExistsError(
                f"output bag directory '{self.path}' exists already; choose another name with -o "
                "(a recorded bag is never overwritten)"
            )
        self._requested: tuple[str, ...] | None = (
            tuple(dict.fromkeys(normalize_topic(t) for t in topics)) if topics is not None else None
        )
        if self._requested is not None and not self._requested:
            raise CommandError("the explicit topic list is empty")
        self._writer: Any = WriterProcess(self.path) if writer_process else bag_writer.open_writer(self.path)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(str(key), str(value))
        if custom_data:
            # metadata.yaml (and its custom_data) is written at close: keep a copy on disk from the start,
            # so that a recovery after a SIGKILL restores the run's description too (bag_recovery).
            bag_writer.write_custom_data_sidecar(self.path, {str(k): str(v) for k, v in custom_data.items()})
        self._lock = threading.Lock()
        self._defs = _Definitions()
        self._recordings: dict[str, TopicRecording] = {}
        self._check_next = 0  # round robin of the publisher QoS checks (_check_some_publishers)
        self._skipped: dict[str, str] = {}
        self._warned: set[str] = set()
        self._closed = False
        self._summary: RecordSummary | None = None
        self._depth = depth
        self._use_sim_time = use_sim_time
        self._started = time.monotonic()
        try:
            self.node = Node(
                node_name,
                context=context,
                start_parameter_services=False,
                parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)],
            )
        except Exception:
            # Nothing has been recorded: remove the empty bag directory we just created.
            self._writer.abort()
            shutil.rmtree(self.path, ignore_errors=True)
            raise
        self._own_names = {(self.node.get_name(), self.node.get_namespace())}
        for topic, (msgtype, offered) in (local_topics or {}).items():
            if self._selected(topic):
                self._add_local(topic, msgtype, offered)
        self._guard: InputGuard | None = None
        if sources is not None:  # source pinning of the ring topics (eha_common.input_guard)
            values = {"stamps.tolerance": 1.0, **sources}
            self._guard = InputGuard(self.node, values, RING_SOURCES, dt=1e-3, lockstep=True)
        self._timers = [
            self.node.create_timer(discovery_period, self.discover),
            self.node.create_timer(flush_period, self.flush),
        ]
        self.discover()

    # ---- state ------------------------------------------------------------------------------
    @property
    def foreign(self) -> dict[str, int]:
        """Samples of foreign publishers not recorded, by topic (pinned recorders only): those the input guard
        dropped plus those of no writer of the run (`not_of_run`)."""
        out = dict(self._guard.counters.foreign) if self._guard is not None else {}
        for topic, n in self.not_of_run.items():
            out[topic] = out.get(topic, 0) + n
        return out

    @property
    def received(self) -> int:
        return sum(r.count for r in self._recordings.values())

    @property
    def requested(self) -> tuple[str, ...] | None:
        """The explicit topic list (normalised), or None for the default selection."""
        return self._requested

    @property
    def topics(self) -> dict[str, str]:
        """Recorded topics and their types."""
        return {t: r.msgtype for t, r in self._recordings.items()}

    def matched_publishers(self, topic: str) -> int:
        """Publishers the recorder's subscription on `topic` has matched (reader side; 0 if not recorded)."""
        rec = self._recordings.get(topic)
        return 0 if rec is None or rec.subscription is None else rec.subscription.get_publisher_count()

    def last_stamp_ns(self, topic: str) -> int | None:
        """Header stamp (ns) of the last message received on `topic`, a type that starts with a
        std_msgs/Header (JointState, FluidPressure, DiagnosticArray, ...); None before the first one."""
        rec = self._recordings.get(topic)
        if rec is None or rec.last is None:
            return None
        return cdr.decode_leading_time(rec.last, topic)

    def _selected(self, topic: str) -> bool:
        return default_selection(topic) if self._requested is None else topic in self._requested

    def _log_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.node.get_logger().warning(text)

    # ---- discovery --------------------------------------------------------------------------
    def discover(self) -> list[str]:
        """Subscribe to selected topics that have appeared on the graph since the last scan."""
        if self._closed:
            return []
        added = []
        recorded = []
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self._recordings:
                recorded.append(topic)
                continue
            if topic in self._skipped or not self._selected(topic):
                continue
            infos = [
                i
                for i in self.node.get_publishers_info_by_topic(topic)
                if (i.node_name, i.node_namespace) not in self._own_names
            ]
            if not infos:
                continue  # only subscribers so far: wait for a publisher (its QoS decides ours)
            if len(types) != 1:
                self._skip(topic, f"several types on the graph ({', '.join(types)})")
                continue
            if self._subscribe(topic, types[0], [i.qos_profile for i in infos], infos[0].topic_type_hash):
                added.append(topic)
        self._check_some_publishers(recorded)
        return added

    def _check_some_publishers(self, recorded: list[str]) -> None:
        """The publisher QoS check of a few recorded topics per scan, in turn: a graph query costs ~50-100 us
        and a scan of every topic ~1-3 ms, which the composed realtime loop would take from one period."""
        if not recorded:
            return
        n = min(_PUBLISHER_CHECKS_PER_SCAN, len(recorded))
        first = self._check_next % len(recorded)
        for i in range(n):
            self._check_new_publishers(recorded[(first + i) % len(recorded)])
        self._check_next = first + n

    def _skip(self, topic: str, why: str) -> None:
        self._skipped[topic] = why
        self.node.get_logger().warning(f"not recording {topic}: {why}")

    def _subscribe(self, topic: str, msgtype: str, offered: list[QoSProfile], graph_hash: Any) -> bool:
        try:
            msgdef, rihs01 = self._defs.lookup(msgtype)
        except KeyError:
            self._skip(topic, f"type {msgtype} is not in rosbags' Jazzy type store (no definition to store)")
            return False
        if graph_hash and str(graph_hash).startswith("RIHS01_") and str(graph_hash) != rihs01:
            self._skip(topic, f"type {msgtype} on the graph has hash {graph_hash}, the stored definition {rihs01}")
            return False
        try:
            cls = message_class(msgtype)
        except CommandError as exc:
            self._skip(topic, str(exc))
            return False
        qos = matching_qos(offered, self._depth)
        with self._lock:
            connection = self._writer.add_connection(
                topic,
                msgtype,
                msgdef=msgdef,
                rihs01=rihs01,
                offered_qos_profiles=[to_rosbags_qos(p) for p in offered],
            )
            rec = TopicRecording(topic, msgtype, qos, offered, connection)
            self._recordings[topic] = rec
        rec.subscription = self.node.create_subscription(cls, topic, self._callback(rec), qos, raw=True)
        if self._guard is not None:
            self._guard.watch(topic, rec.subscription)
        self.node.get_logger().info(
            f"recording {topic} [{msgtype}] ({qos.reliability.name.lower()}, {qos.durability.name.lower()})"
        )
        return True

    def _check_new_publishers(self, topic: str) -> None:
        rec = self._recordings[topic]
        for info in self.node.get_publishers_info_by_topic(topic):
            p = info.qos_profile
            if rec.qos.reliability == ReliabilityPolicy.RELIABLE and p.reliability != ReliabilityPolicy.RELIABLE:
                self._log_once(
                    f"be:{topic}", f"{topic}: a best-effort publisher appeared; the reliable recording misses it"
                )
            if (
                rec.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and p.durability != DurabilityPolicy.TRANSIENT_LOCAL
            ):
                self._log_once(f"vol:{topic}", f"{topic}: a volatile publisher appeared; it does not match")

    def _callback(self, rec: TopicRecording) -> Callable[[bytes], None]:
        # One-argument callbacks: EventsExecutor rejects MessageInfo callbacks in this rclpy build.
        clock = self.node.get_clock()
        write = self._writer.write
        conn = rec.connection
        lock = self._lock
        sim = self._use_sim_time
        # Only header-first types carry the writer tag (std_msgs Bool / String cannot be attributed: recorded).
        tagged = rec.msgtype in ("sensor_msgs/msg/JointState", "sensor_msgs/msg/FluidPressure")
        admit = self._guard.raw_filter(rec.topic) if self._guard is not None and tagged else None
        owns = self._membership.owns if self._membership is not None and admit is not None else None
        not_of_run = self.not_of_run
        topic = rec.topic

        def on_message(data: bytes) -> None:
            if owns is not None:
                tag = raw_writer_tag(data)
                if tag is None or owns(tag) is False:  # untagged, or a writer of another process: not this run's
                    not_of_run[topic] = not_of_run.get(topic, 0) + 1
                    return
            if admit is not None and not admit(data):
                return  # a foreign publisher's sample: counted by the guard, not recorded
            stamp = clock.now().nanoseconds if sim else time.time_ns()
            with lock:
                if self._closed:
                    return
                write(conn, stamp, data)
                rec.count += 1
                rec.last = data

        return on_message

    # ---- in-process recording (composed layout) ------------------------------------------------
    def _add_local(self, topic: str, msgtype: str, offered: QoSProfile) -> None:
        if msgtype not in LOCAL_ENCODERS:
            return  # no encoder: recorded over DDS by discovery, like any other topic
        try:
            msgdef, rihs01 = self._defs.lookup(msgtype)
        except KeyError:
            self._skip(topic, f"type {msgtype} is not in rosbags' Jazzy type store (no definition to store)")
            return
        with self._lock:
            connection = self._writer.add_connection(
                topic, msgtype, msgdef=msgdef, rihs01=rihs01, offered_qos_profiles=[to_rosbags_qos(offered)]
            )
            self._recordings[topic] = TopicRecording(topic, msgtype, offered, [offered], connection, local=True)

    def local_tap(self) -> Callable[[str, Any, int], None]:
        """The bus tap writing the in-process topics: (topic, message object, publication time ns) -> CDR bytes
        into the bag, logged at the publication time."""
        recs = {t: r for t, r in self._recordings.items() if r.local}
        encoders = {t: LOCAL_ENCODERS[r.msgtype] for t, r in recs.items()}
        write = self._writer.write
        lock = self._lock

        def tap(topic: str, msg: Any, stamp: int) -> None:
            rec = recs.get(topic)
            if rec is None:
                return
            data = encoders[topic](msg)
            with lock:
                if self._closed:
                    return
                write(rec.connection, stamp, data)
                rec.count += 1
                rec.last = data

        return tap

    def set_custom_data(self, key: str, value: str) -> None:
        """Add a string key/value to the bag's metadata (`custom_data`), written at close."""
        with self._lock:
            if not self._closed:
                self._writer.set_custom_data(str(key), str(value))

    # ---- durability -------------------------------------------------------------------------
    def flush(self) -> None:
        """Close the open MCAP chunk and hand it to the OS (survives a SIGKILL of this process)."""
        with self._lock:
            if self._closed:
                return
            if isinstance(self._writer, WriterProcess):
                self._writer.flush()
            else:
                bag_writer.flush(self._writer)

    def close(self) -> RecordSummary:
        """Stop recording and finish the bag (MCAP summary + footer, metadata.yaml). Idempotent."""
        if self._summary is not None:
            return self._summary
        for timer in self._timers:
            self.node.destroy_timer(timer)
        with self._lock:
            self._closed = True
            received = sum(r.count for r in self._recordings.values())
            self._writer.set_custom_data("eha.recorder", "eha_bringup.recording.recorder.BagRecorder")
            self._writer.set_custom_data("eha.received_messages", str(received))
            try:
                self._writer.close()
            except OSError as exc:
                raise RecorderError(f"cannot finish bag {self.path}: {exc}") from exc
            written = sum(self._writer.counts.values())
        for rec in self._recordings.values():
            if rec.subscription is not None:
                self.node.destroy_subscription(rec.subscription)
                rec.subscription = None
        missing = tuple(t for t in (self._requested or ()) if t not in self._recordings and t not in self._skipped)
        self._summary = RecordSummary(
            path=self.path,
            received=received,
            written=written,
            per_topic={t: r.count for t, r in self._recordings.items()},
            types=self.topics,
            skipped=dict(self._skipped),
            missing=missing,
            duration_s=time.monotonic() - self._started,
        )
        return self._summary

    def destroy(self) -> None:
        """Close (if not yet) and destroy the recorder's node."""
        self.close()
        self.node.destroy_node()

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.destroy()


# Message types the in-process recording encodes itself (the wire format of rmw_fastrtps, bag/cdr.py); others
# go through DDS (rclpy's serialize_message is unsafe for empty sequences, see the module doc).
LOCAL_ENCODERS: dict[str, Callable[[Any], bytes]] = {
    cdr.JOINT_STATE: wire.encode_joint_state,
    cdr.FLUID_PRESSURE: wire.encode_fluid_pressure,
    cdr.CLOCK: wire.encode_clock,
    cdr.BOOL: wire.encode_bool,
}


def raw_writer_tag(data: bytes) -> str | None:
    """The eha writer tag (32 hex digits) of a serialized header-first message (CDR: 4 bytes encapsulation,
    int32 sec, uint32 nanosec, uint32 length with the NUL, frame_id), or None when it has none."""
    if len(data) < 16:
        return None
    n = int.from_bytes(data[12:16], "little" if data[1:2] == b"\x01" else "big")
    return split_tag(data[16 : 16 + max(n - 1, 0)].decode("utf-8", "replace"))[1]


def drain(spin_once: Callable[[float], None], recorder: BagRecorder, max_s: float = 1.0) -> int:
    """Take the messages already queued for the recorder (non-blocking spins until one finds nothing).

    Used on SIGINT/SIGTERM before `close()`, so that messages delivered to this process but not yet
    dispatched are written instead of being dropped with the node. Messages still arriving after the
    queue ran dry are not taken (the recording has stopped). Returns the number of messages taken.
    """
    start_count = recorder.received
    deadline = time.monotonic() + max_s
    idle = 0
    while idle < 3 and time.monotonic() < deadline:  # 3 empty spins in a row: a timer event is not "empty"
        before = recorder.received
        spin_once(0.0)
        idle = idle + 1 if recorder.received == before else 0
    return recorder.received - start_count


def topics_arg(values: Iterable[str] | None) -> list[str] | None:
    """Flatten `--topics a b,c` into ['a', 'b', 'c'] (None when not given)."""
    if values is None:
        return None
    out = [t for v in values for t in v.split(",") if t.strip()]
    return out
