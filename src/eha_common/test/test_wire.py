"""eha_common.wire: its CDR bytes are rosbags' serializer's, its messages are rclpy's deserializer's, bit for
bit, and a payload that is not a valid encoding is a WireError naming the field, never another exception.

References: rosbags' CDR serializer (an independent implementation of the format, zero padding as
rmw_fastrtps sends it) and rclpy's own deserialize_message (the C conversion the nodes used before). A
publisher in a private context sends what `encode` gives, and a reader of it gets the message back.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
import rclpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool

from eha_common import messages, testing, topics, wire
from eha_common.errors import WireError

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types["builtin_interfaces/msg/Time"]
H = STORE.types["std_msgs/msg/Header"]
TAG = "#" + "0123456789abcdef" * 2  # a writer tag as the input guard appends it
SPECIAL = [0.0, -0.0, 5e-324, -1.5e308, math.inf, -math.inf, math.nan, 0.1]

stamps = st.integers(min_value=0, max_value=(2**31 - 1) * 1_000_000_000 + 999_999_999)
texts = st.text(alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=12)
floats = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(SPECIAL)
seqs = st.lists(floats, max_size=4)


def _bits(values) -> bytes:  # type: ignore[no-untyped-def]
    return struct.pack(f"<{len(values)}d", *values)


def _canonical_joint(m):  # type: ignore[no-untyped-def]
    """Every field, the floats by their bit patterns (NaN == NaN, -0.0 != 0.0)."""
    st_ = m.header.stamp
    return (
        st_.sec,
        st_.nanosec,
        m.header.frame_id,
        list(m.name),
        _bits(m.position),
        _bits(m.velocity),
        _bits(m.effort),
    )


def _joint(stamp_ns: int, frame: str, names, pos, vel, eff):  # type: ignore[no-untyped-def]
    return messages.joint_state(messages.header(stamp_ns, frame), list(names), pos, vel, eff)


def _rosbags_joint(stamp_ns: int, frame: str, names, pos, vel, eff, little_endian: bool = True) -> bytes:  # type: ignore[no-untyped-def]
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    m = STORE.types["sensor_msgs/msg/JointState"](
        header=H(stamp=T(sec=sec, nanosec=nsec), frame_id=frame),
        name=list(names),
        position=np.array(pos, dtype=np.float64),
        velocity=np.array(vel, dtype=np.float64),
        effort=np.array(eff, dtype=np.float64),
    )
    return bytes(STORE.serialize_cdr(m, "sensor_msgs/msg/JointState", little_endian=little_endian))


@settings(max_examples=300, deadline=None)
@given(stamps, texts, st.lists(texts, max_size=4), seqs, seqs, seqs)
def test_joint_state_encode_is_rosbags_and_decode_is_rclpy(stamp_ns, frame, names, pos, vel, eff) -> None:  # type: ignore[no-untyped-def]
    m = _joint(stamp_ns, frame + TAG, names, pos, vel, eff)
    data = wire.encode(m)
    assert data == _rosbags_joint(stamp_ns, frame + TAG, names, pos, vel, eff)
    ours = wire.decode(data, JointState)
    assert type(ours) is JointState
    assert _canonical_joint(ours) == _canonical_joint(deserialize_message(data, JointState)) == _canonical_joint(m)
    # rclpy's own serializer leaves padding uninitialised and appends bytes after an empty last sequence:
    # its payload decodes to the same message.
    assert _canonical_joint(wire.decode(serialize_message(m), JointState)) == _canonical_joint(m)


@settings(max_examples=200, deadline=None)
@given(stamps, texts, floats, floats)
def test_fluid_pressure_encode_is_rosbags_and_decode_is_rclpy(stamp_ns, frame, value, variance) -> None:  # type: ignore[no-untyped-def]
    m = messages.fluid_pressure(messages.header(stamp_ns, frame), value, variance)
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    ref = STORE.types["sensor_msgs/msg/FluidPressure"](
        header=H(stamp=T(sec=sec, nanosec=nsec), frame_id=frame), fluid_pressure=value, variance=variance
    )
    data = wire.encode(m)
    assert data == bytes(STORE.serialize_cdr(ref, "sensor_msgs/msg/FluidPressure"))
    for payload in (data, serialize_message(m)):
        back = wire.decode(payload, FluidPressure)
        rc = deserialize_message(payload, FluidPressure)
        assert type(back) is FluidPressure
        assert (back.header, _bits([back.fluid_pressure, back.variance])) == (rc.header, _bits([value, variance]))


def test_clock_and_bool_encode_is_rosbags() -> None:
    clk = messages.clock(5 * 1_000_000_000 + 999_999_999)
    ref = STORE.types["rosgraph_msgs/msg/Clock"](clock=T(sec=5, nanosec=999_999_999))
    assert wire.encode(clk) == bytes(STORE.serialize_cdr(ref, "rosgraph_msgs/msg/Clock"))
    assert deserialize_message(wire.encode(clk), Clock) == clk
    for v in (True, False):
        assert wire.encode(messages.boolean(v)) == bytes(
            STORE.serialize_cdr(STORE.types["std_msgs/msg/Bool"](data=v), "std_msgs/msg/Bool")
        )
        assert deserialize_message(wire.encode(messages.boolean(v)), Bool).data is v


def test_big_endian_payloads_go_through_rclpy() -> None:
    args = (1_234_567_890_123, "fr", ["piston", "x"], [0.25, -1.0], [2.0], [])
    data = _rosbags_joint(*args, little_endian=False)
    assert data[:2] == b"\x00\x00"
    back = wire.decode(data, JointState)
    assert _canonical_joint(back) == _canonical_joint(_joint(*args))


# ---- malformed payloads ------------------------------------------------------------------------------

VALID = wire.encode(_joint(16_001_000_000, "eha" + TAG, ["piston", "pump_motor"], [0.25, 1.0], [0.5], [7.0]))
VALID_PRESSURE = wire.encode(messages.fluid_pressure(messages.header(3_000_000, "p" + TAG), 1.5e5, 4e10))


@pytest.mark.parametrize(("cls", "payload"), [(JointState, VALID), (FluidPressure, VALID_PRESSURE)])
def test_every_truncation_is_a_wire_error(cls, payload) -> None:  # type: ignore[no-untyped-def]
    # Every prefix but the whole payload ends inside a field (the last field of both ends the payload).
    for n in range(len(payload)):
        with pytest.raises(WireError, match=cls.__name__):
            wire.decode(payload[:n], cls)
    assert wire.decode(payload + b"\x00" * 7, cls) == wire.decode(payload, cls)  # trailing bytes: ignored


def _with_u32(payload: bytes, offset: int, value: int) -> bytes:
    return payload[:offset] + struct.pack("<I", value) + payload[offset + 4 :]


def test_the_error_names_the_broken_field() -> None:
    frame_len = struct.unpack_from("<I", VALID, 12)[0]
    names_at = 16 + frame_len + (-(16 + frame_len)) % 4
    cases = {
        "length 0": _with_u32(VALID, 12, 0),
        "header.frame_id": _with_u32(VALID, 12, 10_000),
        "not NUL-terminated": VALID[: 16 + frame_len - 1] + b"x" + VALID[16 + frame_len :],
        "not UTF-8": VALID[:16] + b"\xff" + VALID[17:],
        "'name' claims 100000 strings": _with_u32(VALID, names_at, 100_000),
    }
    for what, payload in cases.items():
        with pytest.raises(WireError, match=what):
            wire.decode(payload, JointState)
    # effort's count (1): the last aligned uint32 of value 1 before its one value (and the padding to 8)
    last = max(i for i in range(0, len(VALID) - 11, 4) if struct.unpack_from("<I", VALID, i)[0] == 1)
    with pytest.raises(WireError, match="'effort' claims 3 values"):
        wire.decode(_with_u32(VALID, last, 3), JointState)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=160), st.integers(min_value=0, max_value=len(VALID)))
def test_arbitrary_bytes_decode_or_raise_a_wire_error(noise, cut) -> None:  # type: ignore[no-untyped-def]
    for payload in (b"\x00\x01\x00\x00" + noise, VALID[:cut] + noise):
        for cls in (JointState, FluidPressure):
            try:
                msg = wire.decode(payload, cls)
            except WireError:
                continue
            assert type(msg) is cls


# ---- on the wire ----------------------------------------------------------------------------------


@pytest.mark.ros
def test_publish_encoded_sends_the_encoding_and_readers_get_the_message() -> None:
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=testing.random_domain_id())
    try:
        node = rclpy.create_node("wire_pub", context=ctx)
        exe = rclpy.executors.SingleThreadedExecutor(context=ctx)
        exe.add_node(node)
        pub = node.create_publisher(JointState, "/wire/js", topics.RELIABLE_QOS)
        assert wire.publish_encoded(pub)
        raw: list[bytes] = []
        got: list[JointState] = []
        node.create_subscription(JointState, "/wire/js", raw.append, topics.RELIABLE_QOS, raw=True)
        node.create_subscription(JointState, "/wire/js", got.append, topics.RELIABLE_QOS)
        assert testing.spin_until(exe, lambda: pub.get_subscription_count() >= 2, 10.0)
        sent = [_joint(k * 1_000_000, TAG, ["piston"], [0.1 * k], [], []) for k in range(5)]
        for m in sent:
            pub.publish(m)
        assert testing.spin_until(exe, lambda: len(raw) >= 5 and len(got) >= 5, 10.0)
        assert raw == [wire.encode(m) for m in sent]
        assert [_canonical_joint(m) for m in got] == [_canonical_joint(m) for m in sent]
        # A field out of its wire type's range (sec beyond int32): the encoder refuses it and rclpy's own
        # publish takes it, as it did before (it wraps the value): the reader gets what rclpy makes of it.
        odd = _joint(0, "", ["piston"], [1.0], [], [])
        odd.header.stamp._sec = 2**31
        with pytest.raises(struct.error):
            wire.encode(odd)
        pub.publish(odd)
        assert testing.spin_until(exe, lambda: len(raw) >= 6, 10.0)
        via_rclpy = deserialize_message(serialize_message(odd), JointState)
        assert _canonical_joint(wire.decode(raw[5], JointState)) == _canonical_joint(via_rclpy)
        assert not wire.publish_encoded(node.create_publisher(messages.KeyValue, "/wire/kv", 10))
    finally:
        rclpy.try_shutdown(context=ctx)


class _FakePublisher:
    """What publish_encoded uses of an rclpy Publisher, with a reader count set by the test."""

    def __init__(self, durability) -> None:  # type: ignore[no-untyped-def]
        self.msg_type = JointState
        self.qos_profile = rclpy.qos.QoSProfile(depth=1, durability=durability)
        self.readers = 0
        self.sent: list[bytes] = []
        self.counts = 0

    def get_subscription_count(self) -> int:
        self.counts += 1
        return self.readers

    def publish(self, data: bytes) -> None:
        self.sent.append(data)


def test_nothing_is_sent_while_no_reader_is_matched_except_on_latched_topics() -> None:
    msgs = [_joint(k * 1_000_000, TAG, ["piston"], [0.1 * k], [], []) for k in range(6)]
    now = [100.0]
    pub = _FakePublisher(rclpy.qos.DurabilityPolicy.VOLATILE)
    assert wire.publish_encoded(pub, clock=lambda: now[0])
    pub.publish(msgs[0])
    pub.publish(msgs[1])
    assert pub.sent == [] and pub.counts == 2  # asked on every publish while none is matched
    pub.readers = 1
    pub.publish(msgs[2])  # the first sample after a reader matched is sent
    for m in msgs[3:]:
        pub.publish(m)
    assert pub.sent == [wire.encode(m) for m in msgs[2:]]
    assert pub.counts == 3  # matched: counted again only every RECOUNT_S
    pub.readers = 0
    now[0] += wire.RECOUNT_S * 1.01
    pub.publish(msgs[0])  # the reader left: seen at the next count
    assert len(pub.sent) == 4 and pub.counts == 4
    latched = _FakePublisher(rclpy.qos.DurabilityPolicy.TRANSIENT_LOCAL)
    assert wire.publish_encoded(latched)
    latched.publish(msgs[0])
    assert latched.sent == [wire.encode(msgs[0])] and latched.counts == 0


@pytest.mark.ros
def test_the_input_guard_counts_a_broken_payload_as_malformed_and_delivers_the_rest():
    from rclpy.node import Node

    from eha_common.input_guard import InputGuard
    from eha_common.testing import private_context

    with private_context() as ctx:
        plant = Node("plant_sim", context=ctx)  # the expected source of the position (eha_common.sources)
        node = Node("observer", context=ctx)
        try:
            pub = InputGuard(plant, {"stamps.tolerance": 1.0}, (), dt=1e-3, lockstep=True).create_publisher(
                JointState, topics.POSITION, topics.SENSOR_QOS
            )
            guard = InputGuard(node, {"stamps.tolerance": 1.0}, (topics.POSITION,), dt=1e-3, lockstep=True)
            got: list[JointState] = []
            on_raw = guard.wrap_raw(JointState, topics.POSITION, got.append)
            sent = [pub.tag(_joint(k * 1_000_000, "", ["piston"], [0.25 + k], [], [])) for k in range(3)]
            payloads = [wire.encode(m) for m in sent]
            on_raw(payloads[0])
            # sample 1 with its header intact (tag, stamp) but a name count beyond the payload
            frame_len = struct.unpack_from("<I", payloads[1], 12)[0]
            names_at = 16 + frame_len + (-(16 + frame_len)) % 4
            on_raw(_with_u32(payloads[1], names_at, 1_000_000))
            on_raw(payloads[2])
            assert [m.position[0] for m in got] == [0.25, 2.25]
            assert [m.header.frame_id for m in got] == ["", ""]  # the writer tag is stripped
            assert guard.counters.malformed == {topics.POSITION: 1}
            assert guard.counters.callback_errors == 0 and guard.counters.foreign == {}
        finally:
            node.destroy_node()
            plant.destroy_node()
