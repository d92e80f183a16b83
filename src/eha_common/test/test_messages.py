"""eha_common.messages builds the same messages as the generated API, field for field and byte for byte."""

from __future__ import annotations

import array
import math
import struct

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool, Header

from eha_common import messages

# Stamps across the second boundary, zero, and the largest a 32-bit sec field holds.
STAMPS = [0, 1, 999_999_999, 1_000_000_000, 16_001_000_000, 1_234_567_890_123, (2**31 - 1) * 1_000_000_000 + 5]
SPECIAL = [0.0, -0.0, 1e-320, -1.5e308, math.inf, -math.inf, math.nan]


def _reference_joint_state(stamp_ns: int, frame: str, name, position, velocity, effort) -> JointState:
    """Field by field through the generated constructor and property setters (what the nodes did)."""
    m = JointState()
    m.header.stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    m.header.frame_id = frame
    m.name = list(name)
    m.position = list(position)
    m.velocity = list(velocity)
    m.effort = list(effort)
    return m


def _canonical(msg):
    """A message's fields as nested tuples, floats by their bit pattern (NaN payloads and -0.0 told apart)."""
    if hasattr(msg, "get_fields_and_field_types"):
        return tuple((name, _canonical(getattr(msg, name))) for name in msg.get_fields_and_field_types())
    if isinstance(msg, float):
        return ("f", struct.pack("<d", msg))
    if isinstance(msg, (list, tuple, array.array)):
        return (type(msg).__name__, tuple(_canonical(v) for v in msg))
    return (type(msg).__name__, msg)


def _same(a, b) -> None:
    """The same fields bit for bit, before and after a trip through the serialiser, and CDR of the same length
    (the bytes themselves are not compared: rclpy's serialiser leaves alignment padding uninitialised)."""
    assert _canonical(a) == _canonical(b)
    wire_a, wire_b = serialize_message(a), serialize_message(b)
    assert len(wire_a) == len(wire_b)
    assert _canonical(deserialize_message(wire_a, type(a))) == _canonical(b)
    assert _canonical(deserialize_message(wire_b, type(b))) == _canonical(a)


@pytest.fixture(params=[True, False], ids=["direct", "generated"])
def direct(request, monkeypatch):
    """Both paths: the slot layout this rosidl has (DIRECT) and the generated-constructor fallback."""
    if request.param and not messages.DIRECT:
        pytest.fail("the installed rosidl's message layout differs from the one eha_common.messages fills")
    monkeypatch.setattr(messages, "DIRECT", request.param)
    return request.param


def test_the_installed_layout_is_the_fast_one():
    assert messages.DIRECT


@pytest.mark.parametrize("stamp_ns", STAMPS)
def test_stamp_and_header(direct, stamp_ns):
    t = messages.stamp(stamp_ns)
    assert type(t) is Time
    assert (t.sec, t.nanosec) == (stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
    assert t.sec * 1_000_000_000 + t.nanosec == stamp_ns
    h = messages.header(stamp_ns, "eha_p1")
    ref = Header(stamp=Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000), frame_id="eha_p1")
    assert h == ref
    _same(h, ref)
    assert messages.header(stamp_ns).frame_id == ""


def test_joint_state_equals_the_generated_one(direct):
    rng = np.random.default_rng(7)
    for k in range(200):
        stamp_ns = int(rng.integers(0, 2**40))
        n = [int(v) for v in rng.integers(0, 4, size=3)]
        pos, vel, eff = (list(rng.normal(0.0, 10.0 ** rng.integers(-6, 7), size=m)) for m in n)
        if k % 5 == 0 and pos:
            pos[0] = SPECIAL[k % len(SPECIAL)]
        names = [f"j{i}" for i in range(max(n))]
        frame = "eha_frame" if k % 2 else ""
        got = messages.joint_state(messages.header(stamp_ns, frame), names, pos, vel, eff)
        ref = _reference_joint_state(stamp_ns, frame, names, pos, vel, eff)
        assert type(got) is JointState
        _same(got, ref)
        if not any(math.isnan(v) for v in pos):
            assert got == ref  # NaN != NaN in the generated __eq__, so only NaN-free messages compare equal


def test_joint_state_defaults_and_input_kinds(direct):
    h = messages.header(5)
    got = messages.joint_state(h, ["pump_motor"], effort=(np.float64(1.25),))
    ref = _reference_joint_state(5, "", ["pump_motor"], [], [], [1.25])
    assert got == ref
    _same(got, ref)
    assert got.header is h  # shared, as `cmd.header = msg.header` shared it
    got.position.append(1.0)  # every sequence is its own array: appending to one leaves the others empty
    assert len(got.velocity) == 0 and len(messages.joint_state(h, ["a"]).position) == 0


@pytest.mark.parametrize("value", [101325.0, 0.0, 2.5e7, math.inf, math.nan])
def test_fluid_pressure(direct, value):
    got = messages.fluid_pressure(messages.header(1_500_000, "eha_p_head"), value, 4.0e8)
    ref = FluidPressure()
    ref.header.stamp = Time(sec=0, nanosec=1_500_000)
    ref.header.frame_id = "eha_p_head"
    ref.fluid_pressure = value
    ref.variance = 4.0e8
    _same(got, ref)


@pytest.mark.parametrize("value", [True, False])
def test_boolean_and_clock(direct, value):
    _same(messages.boolean(value), Bool(data=value))
    assert messages.boolean(value) == Bool(data=value)
    ref = Clock(clock=Time(sec=16, nanosec=1_000_000))
    assert messages.clock(16_001_000_000) == ref
    _same(messages.clock(16_001_000_000), ref)


def test_key_values_equal_the_generated_ones(direct):
    values = {"sensor_fault [m]": "1.5e-05", "": "", "silent_inputs": "p1,p_rod", "unicode \u00b5s": "\u00e9"}
    got = messages.key_values(values)
    ref = [KeyValue(key=k, value=v) for k, v in values.items()]
    assert got == ref and all(type(v) is KeyValue for v in got)
    for g, r in zip(got, ref, strict=True):
        _same(g, r)
    status = DiagnosticStatus(level=DiagnosticStatus.WARN, name="observer", message="m", hardware_id="eha")
    status.values = got  # what the nodes do: the list goes into a status, which serialises as the generated one
    ref_status = DiagnosticStatus(level=DiagnosticStatus.WARN, name="observer", message="m", hardware_id="eha")
    ref_status.values = ref
    _same(status, ref_status)
    assert messages.key_value("k", "v") == KeyValue(key="k", value="v")
