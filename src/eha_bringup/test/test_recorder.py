"""BagRecorder in-process (private Context): record test publishers, read back with two independent readers.

Readers: rosbags' AnyReader (with the definitions stored in the bag) and the `mcap` reference reader
(make_reader), whose bytes are decoded once more with rclpy's own deserialize_message.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from eha_bringup.errors import BagExistsError
from eha_bringup.recording.recorder import BagRecorder
from eha_common import testing, topics

pytestmark = pytest.mark.ros

N_POSITION = 150  # best effort, like the plant's sensor topic
N_DIAG = 20  # reliable
N_CLOCK = 50  # best effort, depth 1 (CLOCK_QOS)


def joint(k: int) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    msg.name = ["piston"]
    msg.position = [0.001 * k]
    # velocity / effort left empty: the empty-sequence case serialize_message gets wrong
    return msg


def diag(k: int) -> DiagnosticArray:
    st = DiagnosticStatus(level=DiagnosticStatus.WARN, name="ftc_switch", message=f"m{k}", hardware_id="eha")
    st.values = [KeyValue(key="k", value=str(k))]
    return DiagnosticArray(status=[st])


def test_record_and_read_back_with_two_readers(ctx, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    peer = rclpy.create_node("test_publishers", context=ctx)
    pos_pub = peer.create_publisher(JointState, topics.POSITION, topics.SENSOR_QOS)
    src_pub = peer.create_publisher(String, topics.FEEDBACK_SOURCE, topics.LATCHED_QOS)
    diag_pub = peer.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
    clock_pub = peer.create_publisher(Clock, topics.CLOCK, topics.CLOCK_QOS)
    other_pub = peer.create_publisher(String, "/not_eha/chatter", 10)
    src_pub.publish(String(data="sensor"))  # before the recorder exists: must arrive as latched history
    exe = testing.make_executor(ctx)
    exe.add_node(peer)
    bag = tmp_path / "run1"
    rec = BagRecorder(bag, context=ctx, discovery_period=0.05)
    exe.add_node(rec.node)
    want = {topics.POSITION, topics.FEEDBACK_SOURCE, topics.DIAGNOSTICS, topics.CLOCK}
    assert testing.spin_until(exe, lambda: want <= set(rec.topics), 10.0), rec.topics
    assert testing.spin_until(exe, lambda: rec.received >= 1, 5.0)  # the latched sample
    for pub in (pos_pub, diag_pub, clock_pub):
        assert testing.spin_until(exe, lambda p=pub: p.get_subscription_count() >= 1, 5.0)

    for k in range(N_POSITION):
        pos_pub.publish(joint(k))
        if k < N_DIAG:
            diag_pub.publish(diag(k))
        if k < N_CLOCK:
            c = Clock()
            c.clock.nanosec = k * 1_000_000
            clock_pub.publish(c)
        other_pub.publish(String(data="not recorded"))
        exe.spin_once(timeout_sec=0.0)
        if k % 10 == 0:
            testing.spin_until(exe, lambda: False, 0.005)  # pace the best-effort topics
    expected_total = 1 + N_POSITION + N_DIAG + N_CLOCK
    testing.spin_until(exe, lambda: rec.received >= expected_total, 5.0)
    exe.remove_node(rec.node)
    summary = rec.close()
    rec.destroy()
    peer.destroy_node()

    assert summary.received == summary.written == sum(summary.per_topic.values())
    assert set(summary.per_topic) == want  # /not_eha/chatter not selected
    assert summary.per_topic[topics.FEEDBACK_SOURCE] == 1
    assert summary.per_topic[topics.DIAGNOSTICS] == N_DIAG  # reliable: every message
    # Best effort may drop under load; locally at this pace nearly nothing is lost.
    assert summary.per_topic[topics.POSITION] >= 0.9 * N_POSITION
    assert summary.per_topic[topics.CLOCK] >= 0.9 * N_CLOCK

    # ---- metadata.yaml: rosbag2 v9, MCAP, offered QoS of the publishers ---------------------------
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["version"], meta["storage_identifier"]) == (9, "mcap")
    assert meta["relative_file_paths"] == ["run1.mcap"]
    assert meta["message_count"] == summary.written
    by_topic = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    src_qos = by_topic[topics.FEEDBACK_SOURCE]["topic_metadata"]["offered_qos_profiles"]
    assert [(q["reliability"], q["durability"]) for q in src_qos] == [("reliable", "transient_local")]
    pos_meta = by_topic[topics.POSITION]["topic_metadata"]
    assert [(q["reliability"], q["durability"]) for q in pos_meta["offered_qos_profiles"]] == [
        ("best_effort", "volatile")
    ]
    assert pos_meta["type_description_hash"].startswith("RIHS01_")
    assert by_topic[topics.POSITION]["message_count"] == summary.per_topic[topics.POSITION]

    # ---- reader 1: rosbags AnyReader ------------------------------------------------------------
    from rosbags.highlevel import AnyReader

    got: dict[str, list[object]] = {t: [] for t in want}
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            got[conn.topic].append(reader.deserialize(raw, conn.msgtype))
    positions = [m.position.tolist() for m in got[topics.POSITION]]
    ks = [round(p[0] / 0.001) for p in positions]
    assert ks == sorted(set(ks)) and all(0 <= k < N_POSITION for k in ks)  # in order, no duplicates
    assert all(p == [pytest.approx(0.001 * k)] for p, k in zip(positions, ks, strict=True))
    assert all(m.velocity.size == 0 and m.effort.size == 0 for m in got[topics.POSITION])
    assert [m.status[0].message for m in got[topics.DIAGNOSTICS]] == [f"m{k}" for k in range(N_DIAG)]
    assert {m.status[0].level for m in got[topics.DIAGNOSTICS]} == {1}
    assert [m.data for m in got[topics.FEEDBACK_SOURCE]] == ["sensor"]

    # ---- reader 2: the mcap reference implementation + rclpy's deserializer ------------------------
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    with (bag / "run1.mcap").open("rb") as f:
        r = make_reader(f)
        assert r.get_header().profile == "ros2"
        for schema, channel, message in r.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == topics.POSITION:
                assert schema.name == "sensor_msgs/msg/JointState" and channel.message_encoding == "cdr"
                msg = deserialize_message(message.data, JointState)
                assert list(msg.velocity) == [] and msg.name == ["piston"]
                assert msg.position[0] == pytest.approx(0.001 * round(msg.position[0] / 0.001))
            if channel.topic == topics.FEEDBACK_SOURCE:
                assert deserialize_message(message.data, String).data == "sensor"
                qos = yaml.safe_load(channel.metadata["offered_qos_profiles"])
                assert qos[0]["durability"] == "transient_local"
        stats = r.get_summary().statistics
        assert stats.message_count == summary.written
    assert counts == summary.per_topic


def test_explicit_topic_list_and_existing_bag_is_never_overwritten(ctx, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    existing = tmp_path / "old"
    existing.mkdir()
    (existing / "keep.txt").write_text("recorded earlier")
    with pytest.raises(BagExistsError, match="exists already"):
        BagRecorder(existing, context=ctx)
    assert (existing / "keep.txt").read_text() == "recorded earlier" and len(list(existing.iterdir())) == 1

    peer = rclpy.create_node("test_publishers", context=ctx)
    chatter = peer.create_publisher(String, "/not_eha/chatter", 10)
    pos = peer.create_publisher(JointState, topics.POSITION, topics.RELIABLE_QOS)
    exe = testing.make_executor(ctx)
    exe.add_node(peer)
    rec = BagRecorder(tmp_path / "explicit", context=ctx, topics=["not_eha/chatter", "/never/published"])
    exe.add_node(rec.node)
    assert rec.requested == ("/not_eha/chatter", "/never/published")
    assert testing.spin_until(exe, lambda: chatter.get_subscription_count() >= 1, 10.0)
    for k in range(30):
        chatter.publish(String(data=str(k)))
        pos.publish(joint(k))  # an /eha topic, but not in the explicit list
    assert testing.spin_until(exe, lambda: rec.received >= 30, 5.0)
    exe.remove_node(rec.node)
    summary = rec.close()
    rec.destroy()
    peer.destroy_node()
    assert summary.per_topic == {"/not_eha/chatter": 30}
    assert summary.missing == ("/never/published",)
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "explicit"]) as reader:
        data = [reader.deserialize(raw, c.msgtype).data for c, _t, raw in reader.messages()]
    assert data == [str(k) for k in range(30)]
