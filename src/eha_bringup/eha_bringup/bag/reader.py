"""Read a recorded run into aligned numpy arrays by header stamp (ROS-free; rosbags + numpy).

Two layers:

* `open_bag(path)` opens a rosbag2 bag directory (metadata.yaml + .mcap / .db3 files) or a bare .mcap /
  .db3 file and gives the topics (type, count, offered QoS) and their raw CDR payloads (`Bag.read_raw`),
  read-only. MCAP files are read chunk by chunk through their message indexes and the payloads gathered
  with numpy (no per-message Python), about 30x faster than iterating rosbags' reader. A bag damaged at
  the end (recorder killed: no summary / footer / metadata.yaml) is scanned record by record
  (eha_bringup.bag.recovery.scan) and its readable part used; `Bag.notes` says what was lost. A chunk
  that cannot be decompressed is skipped with a note naming its byte offset and time span.
* `read_recording(path, sample_period)` decodes the topics the observer needs and aligns them on the
  sample grid t_k = t_0 + k dt by header stamp (never by arrival order, docs/architecture.md):

      y[k]       [position m, P1 Pa, Ph Pa, Pr Pa]      NaN and valid False where a sample is missing
      command[k] motor voltage stamped t_k (V)          the command answering sample k; NaN if missing
      u_prev[k]  voltage held over [t_{k-1}, t_k]       the last command stamped at or before t_{k-1}
      truth_fault[k]  injected position fault (m)       /eha/truth/state 'sensor_fault' (simulated runs)

  A hole of more than `restart_gap` samples in every sensor topic splits the recording into segments:
  the observer node restarts there (eha_observer.sample_sync), and so does the offline replay.

Problems with the input raise BagDataError naming the file, topic and time; problems that can be worked
around (gaps, duplicates, undecodable messages, a damaged tail) are listed in `Recording.issues`.
"""

from __future__ import annotations

import inspect
import itertools
import struct
from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from eha_bringup.bag import cdr
from eha_common import topics
from eha_common.errors import EhaError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
U8Array = npt.NDArray[np.uint8]

NS_PER_S = 1_000_000_000
SENSOR_TOPICS: tuple[str, str, str, str] = (topics.POSITION, *topics.PRESSURES)  # channel order of y
REQUIRED_TOPICS: tuple[str, ...] = (*SENSOR_TOPICS, topics.COMMAND)
EXPECTED_TYPES: dict[str, str] = {
    topics.POSITION: cdr.JOINT_STATE,
    topics.PRESSURE_P1: cdr.FLUID_PRESSURE,
    topics.PRESSURE_HEAD: cdr.FLUID_PRESSURE,
    topics.PRESSURE_ROD: cdr.FLUID_PRESSURE,
    topics.COMMAND: cdr.JOINT_STATE,
    topics.TRUTH: cdr.JOINT_STATE,
    topics.FAULT_ESTIMATE: cdr.JOINT_STATE,
    topics.ESTIMATE: cdr.JOINT_STATE,
    topics.REFERENCE: cdr.JOINT_STATE,
    topics.MODEL_PARAMETERS: cdr.JOINT_STATE,
    topics.CLOCK: cdr.CLOCK,
}
# The online estimate's factors (eha_observer.adaptation.FACTOR_NAMES) as /eha/observer/model_parameters names them.
FACTOR_NAMES: tuple[str, ...] = ("bulk_modulus", "friction", "load", "valve_area")
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_SQLITE_MAGIC = b"SQLite format 3\x00"
_MSG_HEAD = 31  # opcode (1) + record length (8) + channel id (2) + sequence (4) + log time (8) + publish time (8)


def _decompression_errors() -> tuple[type[BaseException], ...]:
    """Exceptions a corrupt chunk raises in rosbags' decompressors (zstd module differs by Python version)."""
    errs: list[type[BaseException]] = [OSError, ValueError, RuntimeError, EOFError, struct.error]
    try:
        from compression.zstd import ZstdError  # type: ignore[import-not-found]  # Python >= 3.14
    except ImportError:
        try:
            from backports.zstd import ZstdError
        except ImportError:
            ZstdError = None
    if ZstdError is not None:
        errs.append(ZstdError)
    return tuple(errs)


def _default_restart_gap() -> int:
    # The observer node restarts its stream after a jump of more than `max_gap` samples; use its value.
    from eha_observer.sample_sync import SampleAssembler

    return int(inspect.signature(SampleAssembler).parameters["max_gap"].default)


class BagDataError(EhaError):
    """A bag cannot be read, or lacks what is needed; the message names the file, topic and time."""


# ---- raw access ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class QosInfo:
    """One offered QoS profile from the bag's metadata (rosbag2 names, lower case)."""

    reliability: str  # 'reliable' | 'best_effort' | 'system_default' | 'unknown' | 'best_available'
    durability: str  # 'volatile' | 'transient_local' | ...
    history: str  # 'keep_last' | 'keep_all' | ...
    depth: int


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int
    offered_qos: tuple[QosInfo, ...]


@dataclass(frozen=True)
class RawTopic:
    """The messages of one topic in log-time order (ties in file order): payloads concatenated in `buffer`."""

    topic: str
    msgtype: str
    log_time: IntArray  # (m,) ns
    order: IntArray  # (m,) file-order key (merging topics: sort by (log_time, order))
    buffer: U8Array  # all payload bytes
    offsets: IntArray  # (m,) start of each payload in buffer
    lengths: IntArray  # (m,) payload bytes

    def __len__(self) -> int:
        return int(self.log_time.shape[0])

    def payload(self, i: int) -> bytes:
        o = int(self.offsets[i])
        return self.buffer[o : o + int(self.lengths[i])].tobytes()

    def by_length(self) -> Iterator[tuple[IntArray, U8Array]]:
        """(message indices, payload rows (m_L, L)) for each distinct payload length L."""
        for length in unique_sorted(self.lengths):
            idx = np.flatnonzero(self.lengths == length)
            cols = np.arange(int(length), dtype=np.int64)
            yield idx, self.buffer[self.offsets[idx][:, None] + cols[None, :]]


def unique_sorted(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
    """Sorted distinct values (np.unique's hash path is 10x slower on large integer arrays)."""
    s = np.sort(a, kind="stable")
    if s.size == 0:
        return s
    out: npt.NDArray[Any] = s[np.concatenate([[True], s[1:] != s[:-1]])]
    return out


def _qos_info(qos: Sequence[Any]) -> tuple[QosInfo, ...]:
    return tuple(
        QosInfo(q.reliability.name.lower(), q.durability.name.lower(), q.history.name.lower(), int(q.depth))
        for q in qos
    )


@dataclass
class _Batch:
    log_time: IntArray
    order: IntArray
    buffer: U8Array
    lengths: IntArray


def _batch_from_list(items: list[tuple[int, int, bytes]]) -> _Batch:
    return _Batch(
        np.array([i[0] for i in items], dtype=np.int64),
        np.array([i[1] for i in items], dtype=np.int64),
        np.frombuffer(b"".join(i[2] for i in items), dtype=np.uint8),
        np.array([len(i[2]) for i in items], dtype=np.int64),
    )


def _gather(raw: U8Array, starts: IntArray, lengths: IntArray) -> U8Array:
    """raw[starts[i] : starts[i] + lengths[i]] concatenated, by one fancy index."""
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.uint8)
    dest = np.cumsum(lengths) - lengths
    idx = np.repeat(starts - dest, lengths) + np.arange(total, dtype=np.int64)
    out: U8Array = raw[idx]
    return out


def _u64_at(raw: U8Array, pos: IntArray) -> IntArray:
    cols = raw[pos[:, None] + np.arange(8, dtype=np.int64)[None, :]]
    return np.ascontiguousarray(cols).view("<u8").reshape(-1).astype(np.int64)


def _u16_at(raw: U8Array, pos: IntArray) -> IntArray:
    return raw[pos].astype(np.int64) | (raw[pos + 1].astype(np.int64) << 8)


class _Storage:
    """One storage file of a bag."""

    path: Path
    topics: dict[str, TopicInfo]

    def batches(self, wanted: Collection[str]) -> Iterator[tuple[str, _Batch]]:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:
        return None


class _McapIndexed(_Storage):
    """A complete MCAP file read through its chunk and message indexes (rosbags parses the summary)."""

    def __init__(self, path: Path, reader: Any, notes: list[str]) -> None:
        self.path = path
        self._r = reader
        self._notes = notes
        self.topics = {}
        self._channels: dict[str, list[int]] = {}
        for conn in reader.connections:
            info = TopicInfo(conn.topic, conn.msgtype, int(conn.msgcount), _qos_info(conn.ext.offered_qos_profiles))
            prev = self.topics.get(conn.topic)
            if prev is not None:
                info = TopicInfo(
                    conn.topic,
                    prev.msgtype if prev.msgtype == conn.msgtype else f"{prev.msgtype}|{conn.msgtype}",
                    prev.count + info.count,
                    prev.offered_qos + info.offered_qos,
                )
            self.topics[conn.topic] = info
            self._channels.setdefault(conn.topic, []).append(int(conn.id))
        self._conns = {int(c.id): c for c in reader.connections}
        self._indexed = bool(reader.chunks) and any(c.message_index_offsets for c in reader.chunks)

    def close(self) -> None:
        self._r.close()

    def batches(self, wanted: Collection[str]) -> Iterator[tuple[str, _Batch]]:
        ids = {cid: t for t in wanted for cid in self._channels.get(t, [])}
        if not ids:
            return
        if not self._indexed:
            yield from self._generic(ids)
            return
        from rosbags.rosbag2.errors import ReaderError
        from rosbags.rosbag2.storage_mcap import decompress

        bio = self._r.bio
        errors: tuple[type[BaseException], ...] = (ReaderError, *_decompression_errors())
        for chunk in self._r.chunks:
            cids = [c for c in ids if chunk.channel_count.get(c, 0)]
            if not cids:
                continue
            try:
                bio.seek(chunk.chunk_start_offset + 9 + 24)
                (crc,) = struct.unpack("<I", bio.read(4))
                bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
                data = bio.read(chunk.compressed_size)
                raw = np.frombuffer(decompress(data, chunk.compression, chunk.uncompressed_size, crc), dtype=np.uint8)
            except errors as exc:
                self._notes.append(
                    f"{self.path.name}: chunk at byte {chunk.chunk_start_offset} cannot be read ({exc}); its messages "
                    f"from log time {chunk.message_start_time / 1e9:.3f} s to {chunk.message_end_time / 1e9:.3f} s "
                    "are skipped"
                )
                continue
            for cid in cids:
                batch = self._chunk_channel(raw, chunk, cid)
                if batch is not None:
                    yield ids[cid], batch

    def _chunk_channel(self, raw: U8Array, chunk: Any, cid: int) -> _Batch | None:
        bio = self._r.bio
        bio.seek(chunk.message_index_offsets[cid])
        head = bio.read(15)
        if len(head) < 15 or head[0] != 0x07:
            self._notes.append(f"{self.path.name}: message index at byte {chunk.message_index_offsets[cid]} is invalid")
            return None
        (size,) = struct.unpack_from("<I", head, 11)
        pairs = np.frombuffer(bio.read(size), dtype="<u8").astype(np.int64).reshape(-1, 2)
        log_time, off = pairs[:, 0], pairs[:, 1]
        ok = (off >= 0) & (off + _MSG_HEAD <= raw.shape[0])
        if ok.all():
            ok = (raw[off] == 0x05) & (_u16_at(raw, off + 9) == cid)
        if not ok.all():
            self._notes.append(
                f"{self.path.name}: {int((~ok).sum())} index entries of chunk at byte {chunk.chunk_start_offset} do "
                "not point at messages of their channel; those messages are skipped"
            )
            log_time, off = log_time[ok], off[ok]
        lengths = _u64_at(raw, off + 1) - (_MSG_HEAD - 9)
        inside = (lengths >= 0) & (off + _MSG_HEAD + lengths <= raw.shape[0])
        log_time, off, lengths = log_time[inside], off[inside], lengths[inside]
        buffer = _gather(raw, off + _MSG_HEAD, lengths)
        return _Batch(log_time, chunk.chunk_start_offset + off, buffer, lengths)

    def _generic(self, ids: dict[int, str]) -> Iterator[tuple[str, _Batch]]:
        items: dict[str, list[tuple[int, int, bytes]]] = {}
        conns = [self._conns[c] for c in ids]
        for n, (conn, t, data) in enumerate(self._r.messages(conns)):
            items.setdefault(ids[int(conn.id)], []).append((int(t), n, bytes(data)))
        for topic, lst in items.items():
            yield topic, _batch_from_list(lst)


class _McapScanned(_Storage):
    """An MCAP file without a usable summary (damaged at the end): scanned record by record, read-only."""

    def __init__(self, path: Path, why: str, notes: list[str]) -> None:
        from eha_bringup.bag.recovery import Channel, Message, ScanStats, Schema, scan
        from eha_bringup.errors import RecoveryError

        self.path = path
        stats = ScanStats()
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str, tuple[QosInfo, ...]]] = {}
        self._items: dict[str, list[tuple[int, int, bytes]]] = {}
        from rosbags.rosbag2.errors import ReaderError
        from rosbags.rosbag2.metadata import parse_qos

        try:
            with path.open("rb") as stream:
                for n, rec in enumerate(scan(stream, stats)):
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Channel):
                        try:
                            qos = _qos_info(parse_qos(rec.metadata.get("offered_qos_profiles", "")))
                        except (ReaderError, KeyError, TypeError, ValueError, AttributeError) as exc:
                            notes.append(f"{path.name}: offered QoS of {rec.topic} unreadable ({exc}); not used")
                            qos = ()
                        channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, "?"), qos)
                    elif isinstance(rec, Message) and rec.channel_id in channels:
                        self._items.setdefault(channels[rec.channel_id][0], []).append((rec.log_time, n, rec.data))
        except RecoveryError as exc:
            raise BagDataError(f"'{path}' cannot be read: {exc}") from None
        except OSError as exc:
            raise BagDataError(f"cannot read '{path}': {exc.strerror}") from None
        self.topics = {}
        for topic, msgtype, qos in channels.values():
            n = len(self._items.get(topic, []))
            self.topics[topic] = TopicInfo(topic, msgtype, n, qos)
        last = max((i[0] for lst in self._items.values() for i in lst), default=None)
        total = sum(len(v) for v in self._items.values())
        if stats.finished:
            notes.append(f"{path.name}: {why}; its data section is complete, {total} messages read by scanning it")
        else:
            tail = f", last readable log time {last / 1e9:.3f} s" if last is not None else ""
            notes.append(
                f"{path.name} is damaged at the end ({why}): using the readable part, {total} messages in "
                f"{stats.complete_chunks} complete chunks + {stats.partial_chunk_messages} salvaged from a "
                f"truncated chunk{tail}; {stats.unreadable_tail_bytes} bytes at the end are unreadable. "
                "`eha record --recover` repairs the bag itself"
            )
        notes.extend(f"{path.name}: {n}" for n in stats.notes)

    def batches(self, wanted: Collection[str]) -> Iterator[tuple[str, _Batch]]:
        for topic in wanted:
            lst = self._items.get(topic)
            if lst:
                yield topic, _batch_from_list(lst)


class _Sqlite(_Storage):
    """A rosbag2 sqlite3 (.db3) file through rosbags' reader (per-message iteration)."""

    def __init__(self, path: Path) -> None:
        from rosbags.rosbag2.errors import ReaderError
        from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

        self.path = path
        self._r = Sqlite3Reader(path)
        try:
            self._r.open()
        except (ReaderError, OSError) as exc:
            raise BagDataError(f"'{path}' cannot be read as a rosbag2 sqlite3 file: {exc}") from None
        self.topics = {
            c.topic: TopicInfo(
                c.topic, c.msgtype, int(c.msgcount), _qos_info(getattr(c.ext, "offered_qos_profiles", ()))
            )
            for c in self._r.connections
        }

    def close(self) -> None:
        self._r.close()

    def batches(self, wanted: Collection[str]) -> Iterator[tuple[str, _Batch]]:
        conns = [c for c in self._r.connections if c.topic in wanted]
        items: dict[str, list[tuple[int, int, bytes]]] = {}
        for n, (conn, t, data) in enumerate(self._r.messages(conns)):
            items.setdefault(conn.topic, []).append((int(t), n, bytes(data)))
        for topic, lst in items.items():
            yield topic, _batch_from_list(lst)


def _open_mcap(path: Path, notes: list[str]) -> _Storage:
    from rosbags.rosbag2.errors import ReaderError
    from rosbags.rosbag2.storage_mcap import McapReader

    with path.open("rb") as f:
        magic = f.read(8)
    if not magic:
        raise BagDataError(f"'{path}' is empty (0 bytes): nothing was recorded into it")
    if magic != _MCAP_MAGIC:
        raise BagDataError(f"'{path}' is not an MCAP file (its first bytes are {magic[:8]!r}, not the MCAP magic)")
    reader = McapReader(path)
    try:
        reader.open()
    except (ReaderError, OSError, struct.error, ValueError, AssertionError, KeyError) as exc:
        return _McapScanned(path, f"no valid summary: {exc}".rstrip("."), notes)
    return _McapIndexed(path, reader, notes)


def _storage_files(p: Path, notes: list[str]) -> list[Path]:
    meta = p / "metadata.yaml"
    found = sorted([*p.glob("*.mcap"), *p.glob("*.db3")])
    if not meta.exists():
        if not found:
            raise BagDataError(
                f"'{p}' is not a rosbag2 bag: it has no metadata.yaml and no .mcap or .db3 file "
                f"(contents: {', '.join(sorted(x.name for x in p.iterdir())[:10]) or 'empty'})"
            )
        notes.append(
            f"{p.name}: metadata.yaml is missing (the recording was not closed); reading "
            f"{', '.join(x.name for x in found)} directly"
        )
        return found
    import yaml

    try:
        doc = yaml.load(meta.read_text(), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))  # noqa: S506
        info = doc["rosbag2_bagfile_information"]
        listed = [p / Path(x).name for x in info["relative_file_paths"]]
    except (yaml.YAMLError, KeyError, TypeError, OSError) as exc:
        notes.append(f"{p.name}: metadata.yaml is unreadable ({type(exc).__name__}: {exc}); reading the storage files")
        if not found:
            raise BagDataError(f"'{p}': metadata.yaml is unreadable and there is no .mcap or .db3 file") from None
        return found
    missing = [x for x in listed if not x.exists()]
    if missing:
        notes.append(
            f"{p.name}: storage files listed in metadata.yaml are missing: {', '.join(x.name for x in missing)}"
        )
    present = [x for x in listed if x.exists()]
    if not present:
        raise BagDataError(f"'{p}': none of the storage files listed in metadata.yaml exists")
    return present


class Bag:
    """A read-only view of a recorded bag (module docstring). Use as a context manager or call close()."""

    def __init__(self, path: Path, storages: list[_Storage], notes: list[str]) -> None:
        self.path = path
        self.storages = storages
        self.notes = notes
        self.topics: dict[str, TopicInfo] = {}
        for s in storages:
            for t, info in s.topics.items():
                prev = self.topics.get(t)
                if prev is None:
                    self.topics[t] = info
                else:
                    msgtype = prev.msgtype if prev.msgtype == info.msgtype else f"{prev.msgtype}|{info.msgtype}"
                    self.topics[t] = TopicInfo(t, msgtype, prev.count + info.count, prev.offered_qos + info.offered_qos)

    @property
    def name(self) -> str:
        return self.path.stem if self.path.is_file() else self.path.name

    @property
    def damaged(self) -> bool:
        return any(isinstance(s, _McapScanned) for s in self.storages)

    def close(self) -> None:
        for s in self.storages:
            s.close()

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def batches(self, wanted: Collection[str]) -> Iterator[RawTopic]:
        """The `wanted` topics' messages in pieces (per MCAP chunk), in file order; each piece unsorted."""
        for k, s in enumerate(self.storages):
            for topic, b in s.batches([t for t in wanted if t in self.topics]):
                yield RawTopic(
                    topic,
                    self.topics[topic].msgtype,
                    b.log_time,
                    b.order + (k << 48),  # file order across split files
                    b.buffer,
                    np.cumsum(b.lengths) - b.lengths,
                    b.lengths,
                )

    def read_raw(self, wanted: Collection[str]) -> dict[str, RawTopic]:
        """Payloads of the `wanted` topics present in the bag, each in log-time order."""
        parts: dict[str, list[RawTopic]] = {}
        for b in self.batches(wanted):
            parts.setdefault(b.topic, []).append(b)
        out: dict[str, RawTopic] = {}
        for topic, pieces in parts.items():
            log_time = np.concatenate([b.log_time for b in pieces])
            order = np.concatenate([b.order for b in pieces])
            lengths = np.concatenate([b.lengths for b in pieces])
            buffer = np.concatenate([b.buffer for b in pieces])
            offsets = np.cumsum(lengths) - lengths
            perm = np.lexsort((order, log_time))
            out[topic] = RawTopic(
                topic, self.topics[topic].msgtype, log_time[perm], order[perm], buffer, offsets[perm], lengths[perm]
            )
        return out


def open_bag(path: str | Path) -> Bag:
    """Open a bag directory or a bare .mcap / .db3 file, read-only (nothing is ever written into it)."""
    p = Path(path)
    if not p.exists():
        raise BagDataError(f"'{p}': no such file or directory")
    notes: list[str] = []
    files = _storage_files(p, notes) if p.is_dir() else [p]
    storages: list[_Storage] = []
    try:
        for f in files:
            with f.open("rb") as fh:
                magic = fh.read(16)
            if f.suffix == ".db3" or magic == _SQLITE_MAGIC:
                storages.append(_Sqlite(f))
            elif f.suffix == ".mcap" or magic[:8] == _MCAP_MAGIC:
                storages.append(_open_mcap(f, notes))
            else:
                raise BagDataError(
                    f"'{f}' is not a bag: expected a rosbag2 directory (metadata.yaml + .mcap/.db3) or an "
                    ".mcap / .db3 file"
                )
    except BaseException:
        for s in storages:
            s.close()
        raise
    return Bag(p, storages, notes)


# ---- aligned recording -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Segment:
    """Samples start .. stop-1 of a recording: one uninterrupted observer stream."""

    start: int
    stop: int

    @property
    def n(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True)
class Recording:
    """One bag's observer inputs on the sample grid (module docstring); arrays of shape (n,) or (n, 4).

    Segments are back to back in the arrays; stamp_ns holds each sample's own stamp (grids of different
    segments are not contiguous in time).
    """

    path: Path
    name: str
    sample_period: float  # s
    stamp_ns: IntArray  # (n,) header stamp of sample k
    t: FloatArray  # (n,) s since the first sample of the recording
    y: FloatArray  # (n, 4) [m, Pa, Pa, Pa], NaN where missing
    valid: BoolArray  # (n, 4) the sample was recorded
    command: FloatArray  # (n,) V stamped t_k, NaN where missing
    u_prev: FloatArray  # (n,) V held over [t_{k-1}, t_k] (0 before the first command)
    command_missing: BoolArray  # (n,) no command stamped t_{k-1} (u_prev is a held one)
    segments: tuple[Segment, ...]
    truth_fault: FloatArray | None = None  # (n,) m, injected position fault; NaN where unknown
    truth_known: BoolArray | None = None  # (n,) a truth message exists for the sample
    truth_position: FloatArray | None = None  # (n,) m
    reference: FloatArray | None = None  # (n,) m
    recorded_fault_estimate: FloatArray | None = None  # (n,) m, d^s the live observer published
    recorded_estimate: FloatArray | None = None  # (n,) m, position estimate the live observer published
    recorded_velocity: FloatArray | None = None  # (n,) m/s, velocity estimate the live observer published
    # (n, 4) the live observer's online-estimate factors and their std by FACTOR_NAMES (NaN: not published at
    # that sample, or not estimated); /eha/observer/model_parameters comes at the diagnostics period only
    recorded_factors: FloatArray | None = None
    recorded_factor_std: FloatArray | None = None
    issues: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()  # reading notes (damaged bag, missing metadata)
    topics: dict[str, TopicInfo] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Recorded sample time in s (sum over segments)."""
        return sum(s.n for s in self.segments) * self.sample_period

    @property
    def has_truth(self) -> bool:
        return self.truth_fault is not None

    def describe(self) -> str:
        seg = f", {len(self.segments)} segments" if len(self.segments) > 1 else ""
        gt = "ground truth" if self.has_truth else "no ground truth"
        return (
            f"{self.name}: {self.duration:.3f} s, {self.n} samples at {self.sample_period * 1e3:g} ms{seg}, {gt}"
            f"{', damaged (readable part used)' if any('damaged' in n for n in self.notes) else ''}"
        )


@dataclass
class _Decoded:
    stamp: IntArray
    values: FloatArray  # (m, c)
    log_time: IntArray


@dataclass
class _Failures:
    """Undecodable messages of one topic: count, total and the earliest (log time, reason)."""

    count: int = 0
    total: int = 0
    first: tuple[int, str] | None = None
    first_log: int | None = None


def _decode_piece(raw: RawTopic, wanted: Sequence[tuple[str, str]], fails: _Failures) -> _Decoded:
    stamps = np.zeros(len(raw), dtype=np.int64)
    values = np.full((len(raw), max(len(wanted), 1)), np.nan)
    ok = np.zeros(len(raw), dtype=np.bool_)
    for idx, rows in raw.by_length():
        if raw.msgtype == cdr.FLUID_PRESSURE:
            st, v, good, bad = cdr.decode_fluid_pressures(rows, raw.topic)
            vals = v[:, None]
        else:
            st, vals, good, bad = cdr.decode_joint_states(rows, wanted, raw.topic)
        stamps[idx], values[idx], ok[idx] = st, vals, good
        for f in bad:
            log = int(raw.log_time[idx[f.index]])
            if fails.first is None or log < fails.first[0]:
                fails.first = (log, f.reason)
        fails.count += len(bad)
    fails.total += len(raw)
    if len(raw):
        lo = int(raw.log_time.min())
        fails.first_log = lo if fails.first_log is None else min(fails.first_log, lo)
    return _Decoded(stamps[ok], values[ok], raw.log_time[ok])


def _decode_topics(bag: Bag, wanted: dict[str, Sequence[tuple[str, str]]], issues: list[str]) -> dict[str, _Decoded]:
    """Decode the wanted topics chunk by chunk (raw payloads never all in memory), each in log-time order."""
    pieces: dict[str, list[_Decoded]] = {t: [] for t in wanted}
    fails = {t: _Failures() for t in wanted}
    for raw in bag.batches(list(wanted)):
        pieces[raw.topic].append(_decode_piece(raw, wanted[raw.topic], fails[raw.topic]))
    out: dict[str, _Decoded] = {}
    for t, lst in pieces.items():
        f = fails[t]
        if f.count and f.first is not None:
            log, why = f.first
            after = (log - f.first_log) / 1e9 if f.first_log is not None else 0.0
            issues.append(
                f"{t}: {f.count} of {f.total} messages cannot be decoded and are skipped; first at log time "
                f"{log / 1e9:.6f} s ({after:.3f} s after the topic's first message): {why}"
            )
        if not lst:
            continue
        stamp = np.concatenate([d.stamp for d in lst])
        values = np.concatenate([d.values for d in lst])
        log_time = np.concatenate([d.log_time for d in lst])
        perm = np.argsort(log_time, kind="stable")  # pieces come in file order: stable keeps ties in it
        out[t] = _Decoded(stamp[perm], values[perm], log_time[perm])
    return out


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    """[start, stop) of the runs of True in a 1-D mask."""
    if mask.size == 0:
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _t_of(stamp_ns: int, first_ns: int) -> str:
    return f"t = {(stamp_ns - first_ns) / 1e9:.3f} s (stamp {stamp_ns / 1e9:.9f})"


def _segments_of(stamps: IntArray, dt_ns: int, restart_gap: int) -> list[tuple[int, int]]:
    """(first stamp, last stamp) of the runs of sorted unique sensor stamps with no jump > restart_gap samples."""
    u = unique_sorted(stamps)
    cut = np.flatnonzero(np.diff(u) > restart_gap * dt_ns)
    starts = np.concatenate([[0], cut + 1])
    stops = np.concatenate([cut, [u.size - 1]])
    return [(int(u[a]), int(u[b])) for a, b in zip(starts, stops, strict=True)]


def _place(
    dec: _Decoded, col: int, seg_t0: list[int], seg_len: list[int], seg_base: list[int], dt_ns: int
) -> tuple[IntArray, FloatArray, int, int, IntArray]:
    """Sample indices (global, -1 outside every segment) of decoded messages; counts off-grid and duplicates."""
    k = np.full(dec.stamp.shape, -1, dtype=np.int64)
    off_grid = 0
    for t0, n, base in zip(seg_t0, seg_len, seg_base, strict=True):
        rel = dec.stamp - t0
        kk = np.floor_divide(rel + dt_ns // 2, dt_ns)
        inside = (kk >= 0) & (kk < n)
        off_grid += int(np.count_nonzero(inside & (np.abs(rel - kk * dt_ns) * 4 > dt_ns)))
        k[inside] = kk[inside] + base
    sel = k >= 0
    ks = k[sel]
    dup = int(ks.size - unique_sorted(ks).size)
    return k, dec.values[:, col], off_grid, dup, np.flatnonzero(sel)


def _gap_issue(
    topic: str, missing: BoolArray, stamp_ns: IntArray, first_ns: int, dt: float, min_gap: int
) -> str | None:
    runs = [r for r in _runs(missing) if r[1] - r[0] >= min_gap]
    total = int(missing.sum())
    if not total:
        return None
    n = missing.size
    text = f"{topic}: {total} of {n} samples missing ({100.0 * total / n:.2g} %)"
    if runs:
        a, b = max(runs, key=lambda r: r[1] - r[0])
        text += (
            f"; {len(runs)} gap(s) of >= {min_gap} samples, longest {(b - a) * dt:.3f} s from "
            f"{_t_of(int(stamp_ns[a]), first_ns)}"
        )
    return text


def read_recording(
    path: str | Path,
    sample_period: float = 1e-3,
    restart_gap: int | None = None,
    min_gap_report: int = 5,
    require_truth: bool = False,
) -> Recording:
    """Decode and align one bag (module docstring). Raises BagDataError naming what is missing or wrong.

    sample_period : the observer's dt (s); the sensor stamps must be this far apart (checked).
    restart_gap : samples of silence in every sensor topic after which a new segment starts
        (default: the observer node's restart gap, eha_observer.sample_sync).
    min_gap_report : shortest run of missing samples listed as a gap in `issues`.
    """
    gap = _default_restart_gap() if restart_gap is None else int(restart_gap)
    dt_ns = round(sample_period * 1e9)
    with open_bag(path) as bag:
        return _assemble(bag, dt_ns, gap, min_gap_report, require_truth)


def _check_topics(bag: Bag, require_truth: bool) -> list[str]:
    where = f"bag '{bag.path}'"
    present = ", ".join(sorted(bag.topics)) or "none"
    missing = [t for t in REQUIRED_TOPICS if t not in bag.topics]
    if require_truth and topics.TRUTH not in bag.topics:
        missing.append(topics.TRUTH)
    if missing:
        raise BagDataError(f"{where} has no {', '.join(missing)} (topics in the bag: {present})")
    issues: list[str] = []
    for t, want in EXPECTED_TYPES.items():
        info = bag.topics.get(t)
        if info is None or info.msgtype == want:
            continue
        text = f"{where}: topic {t} has type {info.msgtype}, expected {want}"
        if t in REQUIRED_TOPICS or (require_truth and t == topics.TRUTH):
            raise BagDataError(text)
        issues.append(text + "; ignored")
    empty = [t for t in REQUIRED_TOPICS if bag.topics[t].count == 0]
    if empty:
        raise BagDataError(f"{where}: topic(s) {', '.join(empty)} have no messages")
    return issues


def _assemble(bag: Bag, dt_ns: int, restart_gap: int, min_gap: int, require_truth: bool) -> Recording:
    issues = _check_topics(bag, require_truth)
    optional = [
        t
        for t in (topics.TRUTH, topics.FAULT_ESTIMATE, topics.ESTIMATE, topics.REFERENCE, topics.MODEL_PARAMETERS)
        if t in bag.topics and bag.topics[t].msgtype == EXPECTED_TYPES[t]
    ]
    wanted: dict[str, Sequence[tuple[str, str]]] = {
        topics.POSITION: [("position", topics.PISTON)],
        **{t: [] for t in topics.PRESSURES},
        topics.COMMAND: [("effort", topics.PUMP_MOTOR)],
        topics.TRUTH: [("position", "sensor_fault"), ("position", "piston_position")],
        topics.FAULT_ESTIMATE: [("position", "sensor_fault")],
        topics.ESTIMATE: [("position", topics.PISTON), ("velocity", topics.PISTON)],
        topics.REFERENCE: [("position", topics.PISTON)],
        topics.MODEL_PARAMETERS: [("position", f) for f in FACTOR_NAMES] + [("velocity", f) for f in FACTOR_NAMES],
    }
    all_decoded = _decode_topics(
        bag, {t: w for t, w in wanted.items() if t in REQUIRED_TOPICS or t in optional}, issues
    )

    def decoded(topic: str, _wanted: Sequence[tuple[str, str]]) -> _Decoded:
        dec = all_decoded.get(topic)
        if dec is None:
            if topic in REQUIRED_TOPICS:
                raise BagDataError(f"bag '{bag.path}': no readable message on {topic}")
            return _Decoded(np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros(0, dtype=np.int64))
        return dec

    sensors = [decoded(topics.POSITION, [("position", topics.PISTON)]), *(decoded(t, []) for t in topics.PRESSURES)]
    for t, d in zip(SENSOR_TOPICS, sensors, strict=True):
        if d.stamp.size == 0:
            raise BagDataError(f"bag '{bag.path}': no message on {t} could be decoded")
    pos = sensors[0].stamp
    upos = unique_sorted(pos)
    if upos.size > 1:
        # Median spacing over 10-sample spans: robust to stamp jitter and to gaps.
        lag = min(10, upos.size - 1)
        step = int(np.median(upos[lag:] - upos[:-lag]) / lag)
        if abs(step - dt_ns) * 100 > dt_ns:
            raise BagDataError(
                f"bag '{bag.path}': {topics.POSITION} samples are {step / 1e6:g} ms apart (median stamp "
                f"difference) but the observer's sample_period is {dt_ns / 1e6:g} ms; set sample_period in the "
                "observer parameters to the recording's rate"
            )
    elif pos.size > 1:
        raise BagDataError(
            f"bag '{bag.path}': all {pos.size} messages on {topics.POSITION} carry the same header stamp "
            f"{pos[0] / 1e9:.9f} s; samples are matched by stamp, so the driver must stamp each sample"
        )
    all_stamps = np.concatenate([d.stamp for d in sensors])
    spans = _segments_of(all_stamps, dt_ns, restart_gap)
    # A "segment" of a few samples is a stray stamp (clock glitch), not a stream: drop it.
    kept = [(a, b) for a, b in spans if (b - a) // dt_ns + 1 >= 10]
    first_ns = kept[0][0] if kept else spans[0][0]
    for a, b in spans:
        if (a, b) not in kept:
            issues.append(
                f"sensor samples at stamps {a / 1e9:.9f}..{b / 1e9:.9f} s are isolated from the rest; ignored"
            )
    if not kept:
        raise BagDataError(f"bag '{bag.path}': fewer than 10 consecutive sensor samples; nothing to replay")
    if len(kept) > 1:
        for (_, b), (a2, _) in itertools.pairwise(kept):
            issues.append(
                f"all sensor topics are silent for {(a2 - b) / 1e9:.3f} s from {_t_of(b, first_ns)}: the observer "
                "restarts there (new segment, calibrated again)"
            )
    seg_t0 = [a for a, _ in kept]
    seg_len = [(b - a) // dt_ns + 1 for a, b in kept]
    seg_base = [int(x) for x in np.cumsum([0, *seg_len[:-1]])]
    n = int(sum(seg_len))
    stamp_ns = np.concatenate(
        [t0 + dt_ns * np.arange(m, dtype=np.int64) for t0, m in zip(seg_t0, seg_len, strict=True)]
    )
    segments = tuple(Segment(b, b + m) for b, m in zip(seg_base, seg_len, strict=True))

    def place(topic: str, dec: _Decoded, col: int = 0) -> tuple[FloatArray, BoolArray]:
        k, vals, off_grid, dup, sel = _place(dec, col, seg_t0, seg_len, seg_base, dt_ns)
        out = np.full(n, np.nan)
        have = np.zeros(n, dtype=np.bool_)
        # Later messages overwrite earlier ones of the same sample (the node keeps the last part received).
        out[k[sel]] = vals[sel]
        have[k[sel]] = True
        if off_grid:
            issues.append(f"{topic}: {off_grid} stamps lie more than dt/4 off the sample grid (rounded to the nearest)")
        if dup:
            issues.append(f"{topic}: {dup} samples recorded twice (same stamp); the later one is used")
        return out, have

    y = np.full((n, 4), np.nan)
    valid = np.zeros((n, 4), dtype=np.bool_)
    for ch, (topic, dec) in enumerate(zip(SENSOR_TOPICS, sensors, strict=True)):
        y[:, ch], valid[:, ch] = place(topic, dec)
        for s in segments:
            text = _gap_issue(
                topic, ~valid[s.start : s.stop, ch], stamp_ns[s.start : s.stop], first_ns, dt_ns / 1e9, min_gap
            )
            if text:
                issues.append(text)

    cmd_dec = decoded(topics.COMMAND, [("effort", topics.PUMP_MOTOR)])
    command, have_cmd = place(topics.COMMAND, cmd_dec)
    bad_cmd = have_cmd & ~np.isfinite(command)
    if bad_cmd.any():
        issues.append(f"{topics.COMMAND}: {int(bad_cmd.sum())} commands without a finite 'pump_motor' effort; ignored")
        command[bad_cmd] = np.nan
        have_cmd &= ~bad_cmd
    u_prev = np.zeros(n)
    command_missing = np.zeros(n, dtype=np.bool_)
    for s in segments:
        c = command[s.start : s.stop]
        idx = np.where(np.isfinite(c), np.arange(s.n), -1)
        last = np.maximum.accumulate(idx)  # index of the last command at or before each sample
        held = np.where(last >= 0, c[np.maximum(last, 0)], 0.0)
        u_prev[s.start + 1 : s.stop] = held[:-1]
        command_missing[s.start + 1 : s.stop] = ~np.isfinite(c[:-1])
        text = _gap_issue(
            topics.COMMAND, ~np.isfinite(c[:-1]), stamp_ns[s.start : s.stop - 1], first_ns, dt_ns / 1e9, min_gap
        )
        if text:
            issues.append(text + " (the last command before is held, as the plant does)")

    extra: dict[str, FloatArray | BoolArray | None] = {}
    if topics.TRUTH in optional:
        dec = decoded(topics.TRUTH, [("position", "sensor_fault"), ("position", "piston_position")])
        if dec.stamp.size and np.isfinite(dec.values[:, 1]).any():
            fault, known = place(topics.TRUTH, dec, 0)
            extra["truth_fault"] = fault
            extra["truth_known"] = known
            extra["truth_position"] = place(topics.TRUTH, dec, 1)[0]
        else:
            issues.append(f"{topics.TRUTH}: no 'sensor_fault' / 'piston_position' entries; ground truth not used")
    if require_truth and "truth_fault" not in extra:
        raise BagDataError(f"bag '{bag.path}': {topics.TRUTH} holds no usable ground truth")
    if topics.FAULT_ESTIMATE in optional:
        dec = decoded(topics.FAULT_ESTIMATE, [("position", "sensor_fault")])
        extra["recorded_fault_estimate"] = place(topics.FAULT_ESTIMATE, dec)[0] if dec.stamp.size else None
    if topics.ESTIMATE in optional:
        dec = decoded(topics.ESTIMATE, [("position", topics.PISTON), ("velocity", topics.PISTON)])
        extra["recorded_estimate"] = place(topics.ESTIMATE, dec)[0] if dec.stamp.size else None
        extra["recorded_velocity"] = place(topics.ESTIMATE, dec, 1)[0] if dec.stamp.size else None
    if topics.REFERENCE in optional:
        dec = decoded(topics.REFERENCE, [("position", topics.PISTON)])
        extra["reference"] = place(topics.REFERENCE, dec)[0] if dec.stamp.size else None
    if topics.MODEL_PARAMETERS in optional:
        # Published at the diagnostics period with the latest sample's stamp (a stamp may repeat): placed on the
        # grid without the duplicate / off-grid notes of the ring topics, the last message of a sample kept.
        dec = decoded(topics.MODEL_PARAMETERS, wanted[topics.MODEL_PARAMETERS])
        if dec.stamp.size:
            nf = len(FACTOR_NAMES)
            cols = np.full((n, 2 * nf), np.nan)
            for col in range(2 * nf):
                kk, vals, _off, _dup, sel = _place(dec, col, seg_t0, seg_len, seg_base, dt_ns)
                cols[kk[sel], col] = vals[sel]
            extra["recorded_factors"] = cols[:, :nf]
            extra["recorded_factor_std"] = cols[:, nf:]
    return Recording(
        path=bag.path,
        name=bag.name,
        sample_period=dt_ns / 1e9,
        stamp_ns=stamp_ns,
        t=(stamp_ns - first_ns) / 1e9,
        y=y,
        valid=valid,
        command=command,
        u_prev=u_prev,
        command_missing=command_missing,
        segments=segments,
        issues=tuple(issues),
        notes=tuple(bag.notes),
        topics=dict(bag.topics),
        **extra,  # type: ignore[arg-type]
    )
