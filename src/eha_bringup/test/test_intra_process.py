"""The composed layout's in-process fast path and in-process recording (private Context).

References: the published message objects themselves (direct delivery shares them), rclpy's deserializer
(the bytes decode to the message) and bag/cdr's encoders (the rmw_fastrtps wire format, test_bagdata).
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest
import rclpy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool

from eha_bringup.bag import cdr
from eha_bringup.graph import intra_process
from eha_bringup.graph.intra_process import IntraProcessBus
from eha_bringup.recording.recorder import LOCAL_ENCODERS
from eha_common import testing, topics

pytestmark = pytest.mark.ros


def joint(k: int, names: list[str], pos: list[float], vel: list[float], eff: list[float], frame: str = "") -> Any:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1_000_000 + 7, 1_000_000_000)
    m.header.frame_id = frame
    m.name, m.position, m.velocity, m.effort = names, pos, vel, eff
    return m


def test_local_encoders_equal_cdr_and_decode_with_rclpy() -> None:
    full = joint(12_345, ["a", "bb", "piston"], [1.5, -2.0, 3e-9], [0.25, 1.0, 2.0], [9.0, 8.0, 7.0], "fr")
    sparse = joint(3, ["pump_motor"], [], [], [4.125])
    for m in (full, sparse):
        data = LOCAL_ENCODERS[cdr.JOINT_STATE](m)
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        assert data == cdr.encode_joint_state(stamp, m.name, m.position, m.velocity, m.effort, m.header.frame_id)
        back = deserialize_message(data, JointState)
        assert (back.header, back.name, back.position, back.velocity, back.effort) == (
            m.header,
            m.name,
            m.position,
            m.velocity,
            m.effort,
        )  # float64 bit for bit
    p = FluidPressure()
    p.header.stamp.sec, p.header.frame_id = 2, "eha_p_head"
    p.fluid_pressure, p.variance = 1.234e7, 1e8
    data = LOCAL_ENCODERS[cdr.FLUID_PRESSURE](p)
    assert data == cdr.encode_fluid_pressure(2_000_000_000, 1.234e7, 1e8, "eha_p_head")
    assert deserialize_message(data, FluidPressure) == p
    assert deserialize_message(LOCAL_ENCODERS[cdr.BOOL](Bool(data=True)), Bool).data is True


def test_bus_delivers_in_order_without_recursion_and_keeps_outside_readers(ctx) -> None:  # type: ignore[no-untyped-def]
    a = rclpy.create_node("bus_a", context=ctx)
    b = rclpy.create_node("bus_b", context=ctx)
    outside = rclpy.create_node("bus_outside", context=ctx)
    pub_a = a.create_publisher(JointState, topics.POSITION, topics.RELIABLE_QOS)
    pub_b = b.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
    got_b: list[Any] = []
    got_a: list[Any] = []
    depth = [0]

    def on_b(msg: Any) -> None:  # answers each sample at once: must be queued, not called recursively
        depth[0] += 1
        assert depth[0] == 1
        got_b.append(msg)
        pub_b.publish(joint(len(got_b), ["pump_motor"], [], [], [0.5]))
        depth[0] -= 1

    b.create_subscription(JointState, topics.POSITION, on_b, topics.RELIABLE_QOS)
    a.create_subscription(JointState, topics.COMMAND, lambda m, info: got_a.append((m, info)), topics.RELIABLE_QOS)
    seen_outside: list[Any] = []
    outside.create_subscription(JointState, topics.POSITION, seen_outside.append, topics.RELIABLE_QOS)
    bus = IntraProcessBus()
    tapped: list[tuple[str, int]] = []
    bus.taps.append(lambda topic, msg, t: tapped.append((topic, t)))
    summary = bus.connect([a, b])
    assert summary.routes[topics.POSITION] == 1 and summary.routes[topics.COMMAND] == 1
    assert not list(b.subscriptions) and not list(a.subscriptions)  # taken off DDS: no second delivery
    exe = testing.make_executor(ctx)
    exe.add_node(outside)
    assert testing.spin_until(exe, lambda: pub_a.get_subscription_count() >= 1, 10.0)  # the outside reader

    sent = [joint(k, ["piston"], [0.001 * k], [], []) for k in range(5)]
    for m in sent:
        pub_a.publish(m)
    assert bus.pending() == 5 and not got_b  # queued until drained
    assert bus.drain() == 10  # 5 samples + 5 answers
    assert got_b == sent and all(x is y for x, y in zip(got_b, sent, strict=True))  # same objects, in order
    assert [m.effort[0] for m, _ in got_a] == [0.5] * 5 and all("received_timestamp" in i for _, i in got_a)
    assert bus.drain_taps() and [t for t, _ in tapped] == [topics.POSITION] * 5 + [topics.COMMAND] * 5
    assert all(t1 <= t2 for (_, t1), (_, t2) in itertools.pairwise(tapped))  # publication times in order
    assert testing.spin_until(exe, lambda: len(seen_outside) == 5, 10.0)  # outside readers still get the topic
    assert [m.position[0] for m in seen_outside] == [0.001 * k for k in range(5)]
    stats = bus.stats()
    assert stats[topics.POSITION]["sent_dds"] == 5 and stats[topics.COMMAND]["sent_dds"] == 0  # no outside reader
    for n in (a, b, outside):
        n.destroy_node()


def test_deferred_work_runs_after_the_chain_it_was_deferred_in(ctx) -> None:  # type: ignore[no-untyped-def]
    """`defer` (the observer's online-estimate and bank step): fn runs in `drain` once every queued message
    and what their callbacks publish in turn is delivered, in the order deferred; work deferred by deferred
    work runs too; nothing runs before its drain."""
    a = rclpy.create_node("defer_a", context=ctx)
    b = rclpy.create_node("defer_b", context=ctx)
    pub_a = a.create_publisher(JointState, topics.POSITION, topics.RELIABLE_QOS)
    pub_b = b.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
    order: list[str] = []
    bus = IntraProcessBus()

    def on_position(msg: Any) -> None:  # the observer: publishes, defers its own remaining work
        order.append(f"position {msg.position[0]:g}")
        pub_b.publish(joint(0, ["pump_motor"], [], [], [0.5]))
        bus.defer(lambda: order.append(f"deferred {msg.position[0]:g}"))

    b.create_subscription(JointState, topics.POSITION, on_position, topics.RELIABLE_QOS)
    a.create_subscription(JointState, topics.COMMAND, lambda m: order.append("command"), topics.RELIABLE_QOS)
    bus.connect([a, b])
    pub_a.publish(joint(0, ["piston"], [1.0], [], []))
    pub_a.publish(joint(1, ["piston"], [2.0], [], []))
    bus.defer(lambda: bus.defer(lambda: order.append("nested")))
    assert not order
    assert bus.drain() == 4  # two samples, two answers; the deferred work is no delivery
    assert order == ["position 1", "position 2", "command", "command", "deferred 1", "deferred 2", "nested"]
    for n in (a, b):
        n.destroy_node()


def test_a_full_tap_backlog_is_handed_over_by_publish(ctx, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    # A loop with no time for drain_taps (a realtime loop overrunning every tick): the queue stops at the bound,
    # each publish beyond it hands the oldest message to the taps, in publication order, none lost.
    monkeypatch.setattr(intra_process, "MAX_TAP_BACKLOG", 4)
    a = rclpy.create_node("bus_backlog", context=ctx)
    pub = a.create_publisher(JointState, topics.POSITION, topics.RELIABLE_QOS)
    bus = IntraProcessBus()
    tapped: list[float] = []
    bus.taps.append(lambda topic, msg, t: tapped.append(msg.position[0]))
    bus.connect([a])
    for k in range(10):
        pub.publish(joint(k, ["piston"], [float(k)], [], []))
    assert bus.taps_pending() == 4 and bus.taps_forced == 6
    assert tapped == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert bus.drain_taps() and tapped == [float(k) for k in range(10)]
    a.destroy_node()


def test_writer_process_bag_reads_back_with_two_readers(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from eha_bringup.bag.writer_process import WriterProcess
    from eha_bringup.recording.recorder import _Definitions

    defs = _Definitions()
    msgdef, rihs = defs.lookup(cdr.JOINT_STATE)
    bag = tmp_path / "wp"
    w = WriterProcess(bag)
    conn = w.add_connection(topics.POSITION, cdr.JOINT_STATE, msgdef=msgdef, rihs01=rihs)
    payloads = [cdr.encode_joint_state(k * 1_000_000, ["piston"], [0.01 * k]) for k in range(200)]
    for k, data in enumerate(payloads):
        w.write(conn, 1_000 + k, data)
    w.set_custom_data("eha.test", "yes")
    w.flush()
    w.close()
    assert w.counts == {conn.id: 200}
    with AnyReader([bag]) as reader:
        got = [reader.deserialize(raw, c.msgtype).position[0] for c, _t, raw in reader.messages()]
    assert got == [pytest.approx(0.01 * k) for k in range(200)]
    with (bag / "wp.mcap").open("rb") as f:
        assert [m.data for _s, _c, m in make_reader(f).iter_messages()] == payloads
    assert "eha.test" in (bag / "metadata.yaml").read_text()
