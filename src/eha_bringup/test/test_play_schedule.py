"""playback (ROS-free): topic selection, QoS from the recording (rosbag2's rules, the eha contract where the
recording has no history / depth), and the schedule in recorded order paced by log time or header stamp."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eha_bringup.bag import cdr
from eha_bringup.bag.reader import BagDataError, QosInfo, open_bag
from eha_bringup.bag.synthetic import TopicSpec, write_bag
from eha_bringup.recording.playback import build_schedule, resolve_qos, select_topics
from eha_common import topics

MS = 1_000_000
BE = QosInfo("best_effort", "volatile", "keep_last", 5)
REL = QosInfo("reliable", "volatile", "keep_last", 100)


def test_qos_resolution() -> None:
    assert resolve_qos(topics.POSITION, [BE]) == (BE, None)
    # Recorded from the graph's endpoint info: no history / depth -> the eha contract's.
    graph = QosInfo("reliable", "volatile", "unknown", 0)
    assert resolve_qos(topics.COMMAND, [graph])[0] == QosInfo("reliable", "volatile", "keep_last", 100)
    assert resolve_qos(topics.POSITION, [QosInfo("best_effort", "volatile", "unknown", 0)])[0] == BE
    # Mixed publishers: best effort if any was, transient local only if all were, the largest depth.
    latched = QosInfo("reliable", "transient_local", "keep_last", 1)
    q, note = resolve_qos("/x", [REL, latched, QosInfo("best_effort", "volatile", "keep_last", 7)])
    assert q == QosInfo("best_effort", "volatile", "keep_last", 100) and note and "3 publishers" in note
    assert resolve_qos(topics.FAULT_FLAG, [latched, latched])[0] == latched
    q, note = resolve_qos(topics.PRESSURE_P1, [])
    assert q == BE and note and "no offered QoS recorded" in note


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A lockstep recording whose graph ran at half speed: log times 2 ms apart, stamps 1 ms apart."""
    path = tmp_path_factory.mktemp("bags") / "half"
    specs = [
        TopicSpec(topics.CLOCK, cdr.CLOCK, topics.CLOCK_QOS),
        TopicSpec(topics.POSITION, cdr.JOINT_STATE, topics.SENSOR_QOS),
        TopicSpec(topics.COMMAND, cdr.JOINT_STATE, topics.RELIABLE_QOS),
        TopicSpec(topics.FAULT_FLAG, cdr.BOOL, topics.LATCHED_QOS),
    ]
    msgs = []
    for k in range(100):
        log = 10**15 + 2 * k * MS
        msgs.append((topics.CLOCK, log, cdr.encode_clock(k * MS)))
        msgs.append((topics.POSITION, log + 1, cdr.encode_joint_state(k * MS, ["piston"], [0.25])))
        msgs.append((topics.FAULT_FLAG, log + 2, cdr.encode_bool(False)))  # no header
        msgs.append((topics.COMMAND, log + 3, cdr.encode_joint_state(k * MS, ["pump_motor"], effort=[1.0])))
    write_bag(path, specs, msgs)
    return path


def test_default_topics_and_clock_modes(bag: Path) -> None:
    with open_bag(bag) as b:
        names, notes = select_topics(b, None, "auto")
        assert names == [topics.POSITION, topics.COMMAND, topics.CLOCK]
        assert any("not in the bag (not played): /eha/sensors/p1" in n for n in notes)
        assert any("recorded but not played (add with --topics): /eha/observer/fault_flag" in n for n in notes)
        assert select_topics(b, None, "off")[0] == [topics.POSITION, topics.COMMAND]
        assert select_topics(b, ["eha/command"], "off")[0] == [topics.COMMAND]
        with pytest.raises(BagDataError, match=r"has no topic /eha/truth/state \(topics in the bag:"):
            select_topics(b, [topics.TRUTH], "auto")


def test_schedule_order_and_pacing(bag: Path) -> None:
    names = [topics.CLOCK, topics.POSITION, topics.FAULT_FLAG, topics.COMMAND]
    with open_bag(bag) as b:
        log = build_schedule(b, names, "log")
        stamp = build_schedule(b, names, "stamp")
        late = build_schedule(b, names, "stamp", start_s=0.05)
    order = [log.topics[i].name for i in log.topic_index[:4]]
    assert order == names  # the recorded order within a step
    assert log.payload(3) == cdr.encode_joint_state(0, ["pump_motor"], effort=[1.0])  # recorded bytes
    assert log.duration_s == pytest.approx(0.198 + 3e-9)  # log time: the half-speed graph's 2 ms per step
    assert stamp.duration_s == pytest.approx(0.099)  # header stamps: 1 ms per sample
    flag = [i for i, t in enumerate(stamp.topic_index) if stamp.topics[t].name == topics.FAULT_FLAG]
    np.testing.assert_array_equal(stamp.time_ns[flag], stamp.time_ns[np.array(flag) - 1])  # keeps the pace before
    assert late.time_ns[0] == 50 * MS and len(late) == 50 * 4
    q = {t.name: t.qos for t in log.topics}
    assert q[topics.POSITION].reliability == "best_effort" and q[topics.COMMAND].reliability == "reliable"
    assert q[topics.FAULT_FLAG].durability == "transient_local"
