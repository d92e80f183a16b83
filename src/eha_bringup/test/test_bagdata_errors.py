"""Bad input to the bag reader: not a bag, empty / truncated / corrupt files, missing topics, wrong types,
undecodable messages. Each gives a clear message naming the problem and the file / topic / time; a bag
damaged at the end is read up to where it breaks, and the input files are never modified."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.bag import cdr
from eha_bringup.bag.reader import BagDataError, open_bag, read_recording
from eha_bringup.bag.synthetic import TopicSpec, write_bag
from eha_common import topics

MS = 1_000_000
N = 3000  # 3 s at 1 kHz: ~1.5 MiB of messages, so the writer closes one full chunk and keeps writing


def digest(path: Path) -> dict[str, str]:
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in files if p.is_file()}


def specs(p1_type: str = cdr.FLUID_PRESSURE) -> list[TopicSpec]:
    return [
        TopicSpec(topics.POSITION, cdr.JOINT_STATE, topics.SENSOR_QOS),
        TopicSpec(topics.PRESSURE_P1, p1_type, topics.SENSOR_QOS),
        TopicSpec(topics.PRESSURE_HEAD, cdr.FLUID_PRESSURE, topics.SENSOR_QOS),
        TopicSpec(topics.PRESSURE_ROD, cdr.FLUID_PRESSURE, topics.SENSOR_QOS),
        TopicSpec(topics.COMMAND, cdr.JOINT_STATE, topics.RELIABLE_QOS),
        TopicSpec(topics.TRUTH, cdr.JOINT_STATE, topics.RELIABLE_QOS),
    ]


def messages(n: int = N, skip_topic: str | None = None, bad_at: int | None = None):  # type: ignore[no-untyped-def]
    out = []
    truth = list(topics.TRUTH_NAMES)
    for k in range(n):
        st, log = k * MS, 10**15 + k * MS
        out.append((topics.POSITION, log, cdr.encode_joint_state(st, ["piston"], [0.25 + 1e-6 * k])))
        for i, t in enumerate(topics.PRESSURES):
            if t == skip_topic:
                continue
            data = cdr.encode_fluid_pressure(st, 1.5e5 + k + i, 4e10)
            if k == bad_at and t == topics.PRESSURE_P1:
                data = data[:14]  # cut inside the frame id
            out.append((t, log + 1 + i, data))
        out.append((topics.COMMAND, log + 5, cdr.encode_joint_state(st, ["pump_motor"], effort=[0.5])))
        out.append((topics.TRUTH, log + 6, cdr.encode_joint_state(st, truth, [0.0, 0.25, 0.0, 0.0, 0.0, 0.0])))
    return out


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("bags") / "good"
    write_bag(path, specs(), messages())
    return path


def test_paths_that_are_not_bags(tmp_path: Path) -> None:
    with pytest.raises(BagDataError, match=r"no such file or directory"):
        read_recording(tmp_path / "nope")
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(BagDataError, match=r"not a rosbag2 bag: it has no metadata.yaml and no .mcap or .db3"):
        read_recording(tmp_path / "empty_dir")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(BagDataError, match=r"notes.txt' is not a bag"):
        read_recording(tmp_path / "notes.txt")
    (tmp_path / "zero.mcap").write_bytes(b"")
    with pytest.raises(BagDataError, match=r"zero.mcap' is empty \(0 bytes\)"):
        read_recording(tmp_path / "zero.mcap")
    (tmp_path / "fake.mcap").write_bytes(b"PK\x03\x04 not an mcap at all")
    with pytest.raises(BagDataError, match=r"fake.mcap' is not an MCAP file"):
        read_recording(tmp_path / "fake.mcap")


def test_missing_topic_and_wrong_type_name_the_topic(tmp_path: Path) -> None:
    write_bag(tmp_path / "no_head", specs(), messages(50, skip_topic=topics.PRESSURE_HEAD))
    # the topic exists in the bag but has no messages
    with pytest.raises(BagDataError, match=r"topic\(s\) /eha/sensors/p_head have no messages"):
        read_recording(tmp_path / "no_head")
    write_bag(tmp_path / "two", specs()[:2], [m for m in messages(50) if m[0] in (topics.POSITION, topics.PRESSURE_P1)])
    with pytest.raises(BagDataError, match=r"has no /eha/sensors/p_head, /eha/sensors/p_rod, /eha/command \(topics in"):
        read_recording(tmp_path / "two")
    wrong = [
        (t, log, cdr.encode_joint_state(k * MS, ["p1"], [1.0]) if t == topics.PRESSURE_P1 else d)
        for k, (t, log, d) in enumerate(messages(50))
    ]
    write_bag(tmp_path / "wrong", specs(p1_type=cdr.JOINT_STATE), wrong)
    with pytest.raises(
        BagDataError,
        match=r"topic /eha/sensors/p1 has type sensor_msgs/msg/JointState, expected sensor_msgs/msg/FluidPressure",
    ):
        read_recording(tmp_path / "wrong")


def test_undecodable_message_is_skipped_and_named(tmp_path: Path) -> None:
    write_bag(tmp_path / "bad", specs(), messages(100, bad_at=42))
    rec = read_recording(tmp_path / "bad")
    assert not rec.valid[42, 1] and rec.valid[41, 1] and rec.valid[42, 0]
    text = "\n".join(rec.issues)
    assert "/eha/sensors/p1: 1 of 100 messages cannot be decoded and are skipped; first at log time" in text
    assert "(0.042 s after the topic's first message)" in text and "ends inside 'header.frame_id length'" in text


def test_truncated_bag_uses_the_readable_part_and_says_so(good: Path, tmp_path: Path) -> None:
    full = read_recording(good)
    for keep_metadata in (True, False):
        bag = tmp_path / f"cut_{keep_metadata}"
        shutil.copytree(good, bag)
        mcap = bag / "good.mcap"
        data = mcap.read_bytes()
        mcap.write_bytes(data[: int(len(data) * 0.7)])  # inside the second chunk: no summary, no footer
        if not keep_metadata:
            (bag / "metadata.yaml").unlink()  # a killed recorder leaves no metadata.yaml
        before = digest(bag)
        rec = read_recording(bag)
        assert digest(bag) == before  # read-only: nothing repaired in place
        notes = "\n".join(rec.notes)
        assert "good.mcap is damaged at the end" in notes and "last readable log time" in notes
        assert "eha record --recover" in notes
        if not keep_metadata:
            assert "metadata.yaml is missing" in notes
        # The readable prefix: the whole first chunk plus the complete messages of the cut one.
        assert 1000 < rec.n < N
        np.testing.assert_array_equal(rec.y[: rec.n - 1], full.y[: rec.n - 1])
        np.testing.assert_array_equal(rec.u_prev[: rec.n - 1], full.u_prev[: rec.n - 1])


def test_zstd_chunks_read_and_a_corrupt_chunk_is_skipped_with_its_time_span(tmp_path: Path) -> None:
    bag = tmp_path / "z"
    write_bag(bag, specs(), messages(), zstd=True)
    rec = read_recording(bag)  # what `ros2 bag record` writes by default: zstd chunks
    assert rec.n == N and rec.valid.all()
    with open_bag(bag) as b:
        first_chunk = b.storages[0]._r.chunks[0]  # type: ignore[attr-defined]
    mcap = bag / "z.mcap"
    data = bytearray(mcap.read_bytes())
    mid = first_chunk.chunk_start_offset + 9 + 40 + 4 + first_chunk.compressed_size // 2
    data[mid : mid + 64] = b"\xff" * 64  # corrupt the compressed payload of the first chunk
    mcap.write_bytes(bytes(data))
    rec2 = read_recording(bag)
    notes = "\n".join(rec2.notes)
    assert f"chunk at byte {first_chunk.chunk_start_offset} cannot be read" in notes
    assert f"from log time {first_chunk.message_start_time / 1e9:.3f} s" in notes
    # The samples of the skipped chunk are missing; the rest is intact.
    # Samples 0 .. k_end lie in the skipped chunk; the chunk may end inside sample k_end (its topics split over
    # two chunks): the reader then keeps k_end with the parts of the skipped chunk marked missing.
    lost = round((first_chunk.message_end_time - 10**15) / MS) + 1
    split = int(rec2.n == N - lost + 1)
    assert rec2.n in (N - lost, N - lost + 1)
    assert rec2.valid[split:].all() and (not split or (rec2.valid[0].any() and not rec2.valid[0].all()))
    np.testing.assert_array_equal(rec2.y[split:], rec.y[lost:])
