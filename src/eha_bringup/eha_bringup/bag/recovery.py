"""Recovery of a bag whose recorder was killed (SIGKILL, power loss): MCAP without summary / footer.

ROS-free. The recorder writes MCAP incrementally: header, then chunk records (each carrying the Schema
and Channel records of topics first seen in it, then Message records), each followed by its
MessageIndex records. A killed recorder leaves that data section without DataEnd, summary, footer or
metadata.yaml, possibly ending in a partly written record. rosbags refuses such a file (no footer).

`recover(bag_dir)` scans the data section record by record, takes every complete message (also the
complete messages inside a truncated, uncompressed trailing chunk), writes them with rosbags' Writer
into a complete MCAP + metadata.yaml (rosbag2 v9), and swaps it in: the original file is kept next to
it as `<name>.mcap.damaged`, nothing is deleted. MCAP record layout: https://mcap.dev/spec.
"""

from __future__ import annotations

import shutil
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from eha_bringup.bag.writer import open_writer, read_custom_data_sidecar
from eha_bringup.errors import RecoveryError

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = 0x02, 0x03, 0x04, 0x05, 0x06, 0x0F  # opcodes


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True)
class Message:
    channel_id: int
    log_time: int
    data: bytes


@dataclass
class ScanStats:
    complete_chunks: int = 0
    partial_chunk_messages: int = 0  # complete messages salvaged from a truncated trailing chunk
    unreadable_tail_bytes: int = 0  # bytes after the last complete record that held no complete message
    finished: bool = False  # DataEnd or Footer reached: the file was not truncated
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class RecoveryReport:
    bag: Path
    mcap: Path
    damaged_copy: Path
    messages: int
    per_topic: dict[str, int]
    stats: ScanStats

    def describe(self) -> str:
        lines = [
            f"recovered {self.messages} messages on {len(self.per_topic)} topics into {self.mcap} "
            f"(+ metadata.yaml); original kept as {self.damaged_copy}",
            f"  complete chunks: {self.stats.complete_chunks}, messages salvaged from a truncated chunk: "
            f"{self.stats.partial_chunk_messages}, unreadable tail: {self.stats.unreadable_tail_bytes} bytes",
        ]
        lines += [f"  {t}: {n}" for t, n in sorted(self.per_topic.items())]
        lines += [f"  note: {n}" for n in self.stats.notes]
        return "\n".join(lines)


class _Buf:
    """Little-endian MCAP primitive reader over bytes; raises EOFError past the end."""

    def __init__(self, data: bytes | memoryview) -> None:
        self.data = memoryview(data)
        self.pos = 0

    def take(self, n: int) -> memoryview:
        if self.pos + n > len(self.data):
            raise EOFError
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return int(struct.unpack_from("<H", self.take(2))[0])

    def u32(self) -> int:
        return int(struct.unpack_from("<I", self.take(4))[0])

    def u64(self) -> int:
        return int(struct.unpack_from("<Q", self.take(8))[0])

    def string(self) -> str:
        return bytes(self.take(self.u32())).decode()

    def bytes_(self) -> bytes:
        return bytes(self.take(self.u32()))

    def string_map(self) -> dict[str, str]:
        end = self.u32() + self.pos
        out = {}
        while self.pos < end:
            k = self.string()
            out[k] = self.string()
        return out


Record = Schema | Channel | Message


def _parse(op: int, body: memoryview) -> Record | None:
    b = _Buf(body)
    if op == OP_SCHEMA:
        return Schema(b.u16(), b.string(), b.string(), b.bytes_())
    if op == OP_CHANNEL:
        return Channel(b.u16(), b.u16(), b.string(), b.string(), b.string_map())
    if op == OP_MESSAGE:
        channel_id, _seq, log_time, _pub = b.u16(), b.u32(), b.u64(), b.u64()
        return Message(channel_id, log_time, bytes(b.data[b.pos :]))
    return None


def _records(data: memoryview) -> Iterator[tuple[int, memoryview, int]]:
    """(opcode, body, end offset) of each complete record in `data`; stops at a truncated one."""
    b = _Buf(data)
    while True:
        try:
            op = b.take(1)[0]
            body = b.take(b.u64())
        except EOFError:
            return
        yield op, body, b.pos


def _decompress(compression: str, payload: memoryview, size: int) -> bytes:
    out = bytes(payload) if compression == "" else _decompress_codec(compression, payload)
    if len(out) != size:
        raise RecoveryError(f"chunk of {len(out)} bytes, its header says {size}")
    return out


def _decompress_codec(compression: str, payload: memoryview) -> bytes:
    if compression == "zstd":
        from backports import zstd  # rosbags' own zstd dependency on Python < 3.14

        return bytes(zstd.decompress(bytes(payload)))
    if compression == "lz4":
        from lz4.frame import decompress  # type: ignore[import-untyped]

        return bytes(decompress(bytes(payload)))
    raise RecoveryError(f"chunk compression '{compression}' is not supported")


def scan(stream: BinaryIO, stats: ScanStats) -> Iterator[Record]:
    """Schema, Channel and Message records of an MCAP data section, in file order (see module doc)."""
    if stream.read(8) != MAGIC:
        raise RecoveryError("not an MCAP file (bad magic)")
    while True:
        start = stream.tell()
        head = stream.read(9)
        if len(head) < 9:
            stats.unreadable_tail_bytes += len(head)
            return
        op, length = head[0], struct.unpack_from("<Q", head, 1)[0]
        body = stream.read(length)
        if op in (OP_DATA_END, OP_FOOTER):
            stats.finished = True
            return
        if len(body) < length:
            if op == OP_CHUNK:
                yield from _partial_chunk(memoryview(body), stats, start)
            else:
                stats.unreadable_tail_bytes += 9 + len(body)
            return
        if op == OP_CHUNK:
            c = _Buf(body)
            c.take(16)  # message start / end time
            size, _crc, compression = c.u64(), c.u32(), c.string()
            payload = c.take(c.u64())
            stats.complete_chunks += 1
            for inner_op, inner, _ in _records(memoryview(_decompress(compression, payload, size))):
                rec = _parse(inner_op, inner)
                if rec is not None:
                    yield rec
        else:
            rec = _parse(op, memoryview(body))
            if rec is not None:
                yield rec


def _partial_chunk(body: memoryview, stats: ScanStats, offset: int) -> Iterator[Record]:
    """Complete records inside a chunk whose record was cut off (uncompressed chunks only)."""
    c = _Buf(body)
    try:
        c.take(16)  # message start / end time
        c.u64()  # uncompressed size
        c.u32()  # crc
        compression = c.string()
        c.u64()  # records length
    except EOFError:
        stats.unreadable_tail_bytes += 9 + len(body)
        return
    if compression:
        stats.unreadable_tail_bytes += 9 + len(body)
        stats.notes.append(f"truncated {compression} chunk at byte {offset} cannot be salvaged")
        return
    records = body[c.pos :]
    used = 0
    for op, rec_body, end in _records(records):
        used = end
        rec = _parse(op, rec_body)
        if isinstance(rec, Message):
            stats.partial_chunk_messages += 1
        if rec is not None:
            yield rec
    stats.unreadable_tail_bytes += len(records) - used


def has_footer(path: Path) -> bool:
    """True when the file ends with the MCAP footer magic (a finished file)."""
    with path.open("rb") as f:
        f.seek(0, 2)
        if f.tell() < 16 + 37:
            return False
        f.seek(-8, 2)
        return f.read(8) == MAGIC


def _definition(schema: Schema, store: Any) -> tuple[str, str]:
    """Message definition text and RIHS01 hash of a recorded schema."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    text = schema.data.decode()
    if schema.name in store.fielddefs and store.generate_msgdef(schema.name, ros_version=2)[0] == text:
        return text, str(store.hash_rihs01(schema.name))
    own = get_typestore(Stores.EMPTY)
    own.register(get_types_from_msg(text, schema.name))
    return text, str(own.hash_rihs01(schema.name))


def find_mcap(bag: Path) -> Path:
    if not bag.is_dir():
        raise RecoveryError(f"bag directory '{bag}' does not exist")
    files = sorted(p for p in bag.glob("*.mcap"))
    if len(files) != 1:
        raise RecoveryError(f"bag '{bag}' must hold exactly one .mcap file, found {len(files)}")
    return files[0]


def recover(bag: str | Path) -> RecoveryReport:
    """Rebuild a complete bag (MCAP summary + metadata.yaml) from the data a killed recorder left.

    Raises RecoveryError when the bag is complete already, when `<name>.mcap.damaged` exists from an
    earlier recovery, or when nothing can be read. The original file is kept as `<name>.mcap.damaged`.
    """
    from rosbags.rosbag2.metadata import parse_qos
    from rosbags.typesys import Stores, get_typestore

    bag = Path(bag)
    mcap = find_mcap(bag)
    metadata = bag / "metadata.yaml"
    if metadata.exists() and has_footer(mcap):
        raise RecoveryError(f"bag '{bag}' is complete (metadata.yaml and MCAP footer present): nothing to recover")
    damaged = mcap.with_name(mcap.name + ".damaged")
    for leftover in (damaged, bag / "metadata.yaml.damaged"):
        if leftover.exists():
            raise RecoveryError(f"'{leftover}' exists from an earlier recovery; move it away first")
    tmp = bag / mcap.stem  # rosbags names its file <dir name>.mcap: the original file name
    if tmp.exists():
        raise RecoveryError(f"'{tmp}' exists; move it away first")

    store = get_typestore(Stores.ROS2_JAZZY)
    stats = ScanStats()
    schemas: dict[int, Schema] = {}
    connections: dict[int, Any] = {}
    topics: dict[int, str] = {}
    per_topic: dict[str, int] = {}
    writer = open_writer(tmp)
    try:
        with mcap.open("rb") as stream:
            for rec in scan(stream, stats):
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    if rec.id in connections or rec.schema_id not in schemas:
                        continue
                    msgdef, rihs01 = _definition(schemas[rec.schema_id], store)
                    qos = parse_qos(rec.metadata.get("offered_qos_profiles", ""))
                    connections[rec.id] = writer.add_connection(
                        rec.topic,
                        schemas[rec.schema_id].name,
                        msgdef=msgdef,
                        rihs01=rihs01,
                        serialization_format=rec.message_encoding,
                        offered_qos_profiles=qos,
                    )
                    topics[rec.id] = rec.topic
                    per_topic.setdefault(rec.topic, 0)
                elif rec.channel_id in connections:
                    writer.write(connections[rec.channel_id], rec.log_time, rec.data)
                    per_topic[topics[rec.channel_id]] += 1
        if stats.finished:
            stats.notes.append("the data section was complete (DataEnd/footer reached); only the index was rebuilt")
        for key, value in read_custom_data_sidecar(bag).items():  # the run's description, saved at the start
            writer.set_custom_data(key, value)
        writer.set_custom_data("eha.recovered_from", damaged.name)
        writer.close()
    except BaseException:
        writer.abort()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    # Swap in: keep the original, then move the rebuilt file and metadata into place.
    mcap.rename(damaged)
    (tmp / mcap.name).rename(mcap)
    if metadata.exists():
        metadata.rename(bag / "metadata.yaml.damaged")
    (tmp / "metadata.yaml").rename(metadata)
    tmp.rmdir()
    return RecoveryReport(bag, mcap, damaged, sum(per_topic.values()), per_topic, stats)
