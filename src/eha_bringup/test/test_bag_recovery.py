"""Recovery of killed recordings (ROS-free): what is on disk after flushes, cut at chosen bytes.

The recorder's file is append-only, so the file a SIGKILL leaves behind is a byte prefix of the file
a clean close would have produced. Each case writes a bag with the recorder's writer (bag_writer),
snapshots the bytes on disk after the flushes, finishes the file to learn the chunk offsets from its
summary (mcap reference reader), and recovers prefixes cut at hand-computed places.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.storage_mcap import McapReader
from rosbags.typesys import Stores, get_typestore

from eha_bringup.bag import writer as bag_writer
from eha_bringup.bag.recovery import recover
from eha_bringup.errors import BagExistsError, RecoveryError

STORE = get_typestore(Stores.ROS2_JAZZY)
JointState = STORE.types["sensor_msgs/msg/JointState"]
Header = STORE.types["std_msgs/msg/Header"]
Time = STORE.types["builtin_interfaces/msg/Time"]
INF = QosTime(sec=9223372036, nsec=854775807)
BEST_EFFORT = Qos(
    QosHistory.UNKNOWN,
    0,
    QosReliability.BEST_EFFORT,
    QosDurability.VOLATILE,
    INF,
    INF,
    QosLiveliness.AUTOMATIC,
    INF,
    False,
)
CHUNK1, CHUNK2, UNFLUSHED = 50, 30, 10
MESSAGE_RECORD_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel id, sequence, log and publish time
CHUNK_RECORDS_START = 9 + 8 + 8 + 8 + 4 + 4 + 8  # record head, times, size, crc, '' compression, records length


def cdr(k: int) -> bytes:
    import numpy as np

    msg = JointState(
        header=Header(stamp=Time(sec=0, nanosec=k * 1000), frame_id=""),
        name=["piston"],
        position=np.array([float(k)]),
        velocity=np.array([], dtype=np.float64),
        effort=np.array([], dtype=np.float64),
    )
    return bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


@pytest.fixture(scope="module")
def killed(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list[tuple[int, int]], int]:
    """(bytes on disk after two flushes, [(chunk start, chunk length)], size of one message record)."""
    path = tmp_path_factory.mktemp("src") / "run"
    w = bag_writer.open_writer(path)
    conn = w.add_connection("/eha/sensors/position", "sensor_msgs/msg/JointState", typestore=STORE,
                            offered_qos_profiles=[BEST_EFFORT])  # fmt: skip
    k = 0
    for n in (CHUNK1, CHUNK2):
        for _ in range(n):
            w.write(conn, 1_000_000_000 + k * 1_000_000, cdr(k))
            k += 1
        assert bag_writer.flush(w) is True
    snapshot = (path / "run.mcap").read_bytes()  # what a SIGKILL right now would leave
    for _ in range(UNFLUSHED):  # in memory only: lost by a SIGKILL
        w.write(conn, 1_000_000_000 + k * 1_000_000, cdr(k))
        k += 1
    w.close()
    with (path / "run.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    chunks = [(c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes]
    assert (path / "run.mcap").read_bytes()[: len(snapshot)] == snapshot  # append-only
    return snapshot, chunks, MESSAGE_RECORD_OVERHEAD + len(cdr(0))


def make_bag(root: Path, data: bytes) -> Path:
    bag = root / "run"
    bag.mkdir()
    (bag / "run.mcap").write_bytes(data)
    return bag


def read_positions(bag: Path) -> list[float]:
    with AnyReader([bag]) as reader:
        return [float(reader.deserialize(raw, c.msgtype).position[0]) for c, _t, raw in reader.messages()]


def test_killed_bag_is_unreadable_then_recovered_completely(tmp_path: Path, killed) -> None:  # type: ignore[no-untyped-def]
    snapshot, chunks, _ = killed
    assert len(chunks) == 3  # two flushed chunks + the one close() wrote
    bag = make_bag(tmp_path, snapshot)
    with pytest.raises(FileNotFoundError, match="metadata"):  # no metadata.yaml
        read_positions(bag)
    with pytest.raises(ReaderError, match="end magic"):  # and rosbags refuses a footer-less MCAP
        McapReader(bag / "run.mcap").open()
    report = recover(bag)
    assert report.messages == CHUNK1 + CHUNK2 and report.stats.complete_chunks == 2
    assert report.stats.partial_chunk_messages == 0
    assert read_positions(bag) == [float(k) for k in range(CHUNK1 + CHUNK2)]
    # Independent reader, statistics and the stored QoS survive.
    with (bag / "run.mcap").open("rb") as f:
        r = make_reader(f)
        assert r.get_summary().statistics.message_count == CHUNK1 + CHUNK2
        (channel,) = r.get_summary().channels.values()
        assert yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["reliability"] == "best_effort"
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["version"], meta["message_count"], meta["relative_file_paths"]) == (9, 80, ["run.mcap"])
    assert meta["topics_with_message_count"][0]["topic_metadata"]["type_description_hash"] == STORE.hash_rihs01(
        "sensor_msgs/msg/JointState"
    )
    assert (bag / "run.mcap.damaged").read_bytes() == snapshot  # the original is kept
    with pytest.raises(RecoveryError, match="nothing to recover"):
        recover(bag)


@pytest.mark.parametrize("whole_records", [0, 1, 12, CHUNK2 - 1])
def test_cut_inside_the_last_chunk_salvages_its_complete_messages(tmp_path: Path, killed, whole_records: int) -> None:  # type: ignore[no-untyped-def]
    snapshot, chunks, rec_size = killed
    start2 = chunks[1][0]
    cut = start2 + CHUNK_RECORDS_START + whole_records * rec_size + rec_size // 2  # half a record more
    bag = make_bag(tmp_path, snapshot[:cut])
    report = recover(bag)
    assert report.stats.partial_chunk_messages == whole_records
    assert report.stats.unreadable_tail_bytes == rec_size // 2
    assert read_positions(bag) == [float(k) for k in range(CHUNK1 + whole_records)]


@pytest.mark.parametrize("cut_from_chunk_start", [1, 20, CHUNK_RECORDS_START - 1])
def test_cut_inside_a_chunk_header_keeps_the_earlier_chunks(tmp_path: Path, killed, cut_from_chunk_start: int) -> None:  # type: ignore[no-untyped-def]
    snapshot, chunks, _ = killed
    bag = make_bag(tmp_path, snapshot[: chunks[1][0] + cut_from_chunk_start])
    assert recover(bag).messages == CHUNK1
    assert read_positions(bag) == [float(k) for k in range(CHUNK1)]


def test_last_message_of_the_first_chunk_cut_by_one_byte(tmp_path: Path, killed) -> None:  # type: ignore[no-untyped-def]
    snapshot, chunks, _ = killed
    start1, length1 = chunks[0]
    bag = make_bag(tmp_path, snapshot[: start1 + length1 - 1])
    assert recover(bag).messages == CHUNK1 - 1


def test_bad_inputs_are_named(tmp_path: Path) -> None:
    with pytest.raises(RecoveryError, match="does not exist"):
        recover(tmp_path / "nope")
    bag = make_bag(tmp_path, b"not an mcap file at all")
    with pytest.raises(RecoveryError, match="bad magic"):
        recover(bag)
    assert not (bag / "run").exists() and (bag / "run.mcap").read_bytes() == b"not an mcap file at all"
    shutil.rmtree(bag)
    bag.mkdir()
    with pytest.raises(RecoveryError, match=r"exactly one \.mcap"):
        recover(bag)
    with pytest.raises(BagExistsError, match="exists already"):
        bag_writer.open_writer(bag)
