"""Bad bags for `eha report` and the recorder's recovery: truncated, metadata that does not match the data,
unknown message types, not a run bag. (`eha tune`'s own checks are in its tests.)"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from eha_bringup.bag import writer as bag_writer
from eha_bringup.bag.recovery import recover
from eha_bringup.bag.synthetic import write_closed_loop_bag
from eha_bringup.cli import main as eha_main

GAUGE = "acme_msgs/msg/Gauge"  # a type no eha node and no Jazzy type store knows
GAUGE_DEF = "float64 level\nstring label\n"


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("bags")
    return write_closed_loop_bag(root / "run", duration=4.0, seed=3).path


def _copy(bag: Path, dst: Path) -> Path:
    shutil.copytree(bag, dst)
    return dst


def _report(capsys: pytest.CaptureFixture[str], bag: Path, out: Path) -> tuple[int, str, dict]:
    rc = eha_main(["report", str(bag), "-o", str(out)])
    text = capsys.readouterr().out
    metrics = json.loads((out / f"{bag.name}.metrics.json").read_text()) if rc == 0 else {}
    return rc, text, metrics


def _with_unknown_type(src: Path, dst: Path, n: int = 50) -> Path:
    """A copy of `src` plus a topic of a type outside the Jazzy store, written with the recorder's writer."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(GAUGE_DEF, GAUGE))
    gauge = store.types[GAUGE]
    writer = bag_writer.open_writer(dst)
    try:
        conns = {}
        with AnyReader([src]) as reader:
            for c in reader.connections:
                conns[c.topic] = writer.add_connection(
                    c.topic,
                    c.msgtype,
                    msgdef=c.msgdef.data,
                    rihs01=c.digest,
                    offered_qos_profiles=c.ext.offered_qos_profiles,
                )
            extra = writer.add_connection("/acme/gauge", GAUGE, msgdef=GAUGE_DEF, rihs01=store.hash_rihs01(GAUGE))
            first = None
            for c, t, raw in reader.messages():
                first = t if first is None else first
                writer.write(conns[c.topic], t, raw)
        for i in range(n):
            writer.write(extra, first + i * 1_000_000, store.serialize_cdr(gauge(level=float(i), label=f"g{i}"), GAUGE))
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return dst


def test_truncated_bag_is_reported_from_its_readable_part_then_recovered(
    run_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _copy(run_bag, tmp_path / "cut")
    mcap = bag / "cut.mcap" if (bag / "cut.mcap").exists() else next(bag.glob("*.mcap"))
    full = mcap.stat().st_size
    with mcap.open("r+b") as f:
        f.truncate(int(full * 0.6))  # a crash mid-write: no summary, no footer, a cut chunk
    rc, text, m = _report(capsys, bag, tmp_path / "r1")
    assert rc == 0, text
    assert "damaged at the end" in text and "eha record --recover" in text
    assert "metadata.yaml says" in text  # the index (written at the original close) no longer matches the data
    assert 1000 < m["samples"] < 4000
    rep = recover(bag)
    assert rep.messages > 0 and (bag / f"{mcap.name}.damaged").exists()
    rc, text, m2 = _report(capsys, bag, tmp_path / "r2")
    assert rc == 0 and "damaged" not in text and "metadata.yaml says" not in text, text
    assert m2["samples"] == m["samples"]


def test_metadata_that_does_not_match_the_data_is_named(
    run_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _copy(run_bag, tmp_path / "edited")
    meta_path = bag / "metadata.yaml"
    doc = yaml.safe_load(meta_path.read_text())
    info = doc["rosbag2_bagfile_information"]
    truth = next(t for t in info["topics_with_message_count"] if t["topic_metadata"]["name"] == "/eha/truth/state")
    n = truth["message_count"]
    truth["message_count"] += 500
    info["message_count"] += 500
    ghost = {**truth, "topic_metadata": {**truth["topic_metadata"], "name": "/eha/ghost"}, "message_count": 7}
    info["topics_with_message_count"].append(ghost)
    meta_path.write_text(yaml.safe_dump(doc))
    rc, text, _m = _report(capsys, bag, tmp_path / "r")
    assert rc == 0, text
    assert f"metadata.yaml says {n + 500} messages on /eha/truth/state, the data holds {n}" in text
    assert "metadata.yaml lists /eha/ghost (7 messages) but the data holds none" in text
    assert "in all, the data holds" in text


def test_unknown_message_types_are_carried_not_fatal(
    run_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _with_unknown_type(run_bag, tmp_path / "acme")
    rc, text, m = _report(capsys, bag, tmp_path / "r")
    assert rc == 0 and m["samples"] == 4000, text  # the report reads the run topics and leaves the rest alone
    # Recovery after a crash keeps the unknown type's messages and definition.
    mcap = next(bag.glob("*.mcap"))
    (bag / "metadata.yaml").unlink()
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) - 2000])  # summary and footer gone
    rep = recover(bag)
    assert rep.per_topic["/acme/gauge"] == 50
    store = get_typestore(Stores.EMPTY)
    with AnyReader([bag], default_typestore=store) as reader:
        conn = next(c for c in reader.connections if c.topic == "/acme/gauge")
        assert conn.msgtype == GAUGE and "float64 level" in conn.msgdef.data
        levels = [reader.deserialize(raw, GAUGE).level for c, _t, raw in reader.messages([conn])]
    assert levels == [float(i) for i in range(50)]


def test_a_bag_that_is_not_a_run_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "empty.mcap").write_bytes(b"")
    assert eha_main(["report", str(empty)]) == 2
    err = capsys.readouterr().err
    assert "empty" in err and "eha report: error:" in err
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "plain.mcap").write_bytes(b"this is not an mcap file at all")
    assert eha_main(["report", str(plain)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
