"""Fresh standard messages for the per-sample path, at a fifth of the generated constructors' cost.

(And the /diagnostics key/values: a node's report of ~40 is built while the paced loop waits for its next
deadline, so what it costs is taken from the period's room; docs/performance.md.)

A node publishes ~13 messages per 1 ms sample. rclpy's generated constructors (rosidl_generator_py) cost
~8 us for a JointState here: each call imports Header inside `__init__`, builds a Header and a Time
through their own constructors, converts every sequence through a property setter, and the caller then
assigns the fields once more. The messages must be fresh objects, not one reused per topic: the composed
layout's bus hands the published object itself to its subscribers and to the recorder's deferred taps,
and the observer keeps its last messages for re-publishing (eha_bringup.graph.intra_process).

These factories build the same objects directly: `object.__new__` and the generated classes' slots
(`_header`, `_position`, ... and `_check_fields`), the sequences as `array.array('d')` as the setters
store them. The result compares equal (`==`) to the one built field by field through the generated API
and serialises to the same CDR bytes (test_messages). Field checks (`ROS_PYTHON_CHECK_FIELDS=1`) are
skipped: every value here is a float computed by the node. If an installed rosidl lays the classes out
differently (other slot names), the module falls back to the generated constructors at import, so a
layout change costs speed, never correctness.
"""

from __future__ import annotations

import array
from collections.abc import Mapping, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import KeyValue
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool, Header

_NS = 1_000_000_000
_new = object.__new__
_DOUBLES = "d"

# The generated classes' slots these factories fill (rosidl_generator_py, Jazzy).
_LAYOUT: dict[type, tuple[str, ...]] = {
    Time: ("_sec", "_nanosec", "_check_fields"),
    Header: ("_stamp", "_frame_id", "_check_fields"),
    JointState: ("_header", "_name", "_position", "_velocity", "_effort", "_check_fields"),
    FluidPressure: ("_header", "_fluid_pressure", "_variance", "_check_fields"),
    Bool: ("_data", "_check_fields"),
    Clock: ("_clock", "_check_fields"),
    KeyValue: ("_key", "_value", "_check_fields"),
}


def _layout_matches() -> bool:
    return all(sorted(getattr(cls, "__slots__", ())) == sorted(slots) for cls, slots in _LAYOUT.items())


DIRECT = _layout_matches()  # False: each factory calls the generated constructor (same message, slower)


def time_of(sec: int, nanosec: int) -> Time:
    """builtin_interfaces/Time with these two fields as they are (a decoded payload's)."""
    if not DIRECT:
        return Time(sec=sec, nanosec=nanosec)
    t = _new(Time)
    t._check_fields = False
    t._sec = sec
    t._nanosec = nanosec
    return t


def stamp(ns: int) -> Time:
    """builtin_interfaces/Time of an integer time in ns (sec = ns // 1e9, nanosec = the rest)."""
    return time_of(ns // _NS, ns % _NS)


def header_at(t: Time, frame_id: str = "") -> Header:
    """std_msgs/Header with stamp `t` (shared, not copied) and `frame_id`."""
    if not DIRECT:
        return Header(stamp=t, frame_id=frame_id)
    h = _new(Header)
    h._check_fields = False
    h._stamp = t
    h._frame_id = frame_id
    return h


def header(stamp_ns: int, frame_id: str = "") -> Header:
    """std_msgs/Header stamped `stamp_ns` (ns) with `frame_id`."""
    return header_at(stamp(stamp_ns), frame_id)


def joint_state(
    header: Header,
    name: list[str],
    position: Sequence[float] = (),
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
) -> JointState:
    """sensor_msgs/JointState with `header` (shared, not copied), `name` (the list itself, not copied) and
    the three float sequences (copied into array('d'), as the generated setters store them)."""
    if not DIRECT:
        return JointState(header=header, name=name, position=position, velocity=velocity, effort=effort)
    return joint_state_of_arrays(
        header, name, array.array(_DOUBLES, position), array.array(_DOUBLES, velocity), array.array(_DOUBLES, effort)
    )


def joint_state_of_arrays(
    header: Header,
    name: list[str],
    position: array.array[float],
    velocity: array.array[float],
    effort: array.array[float],
) -> JointState:
    """sensor_msgs/JointState holding these arrays('d') themselves, not copies (a decoded payload: eha_common.wire)."""
    if not DIRECT:
        return JointState(header=header, name=name, position=position, velocity=velocity, effort=effort)
    m = _new(JointState)
    m._check_fields = False
    m._header = header
    m._name = name
    m._position = position
    m._velocity = velocity
    m._effort = effort
    return m


def fluid_pressure(header: Header, fluid_pressure: float, variance: float) -> FluidPressure:
    """sensor_msgs/FluidPressure: `fluid_pressure` (Pa) and `variance` (Pa^2), floats."""
    if not DIRECT:
        return FluidPressure(header=header, fluid_pressure=fluid_pressure, variance=variance)
    m = _new(FluidPressure)
    m._check_fields = False
    m._header = header
    m._fluid_pressure = fluid_pressure
    m._variance = variance
    return m


def boolean(value: bool) -> Bool:
    """std_msgs/Bool with `data` = value (a bool)."""
    if not DIRECT:
        return Bool(data=value)
    m = _new(Bool)
    m._check_fields = False
    m._data = value
    return m


def clock(stamp_ns: int) -> Clock:
    """rosgraph_msgs/Clock at `stamp_ns` (ns)."""
    if not DIRECT:
        return Clock(clock=stamp(stamp_ns))
    m = _new(Clock)
    m._check_fields = False
    m._clock = stamp(stamp_ns)
    return m


def key_value(key: str, value: str) -> KeyValue:
    """diagnostic_msgs/KeyValue (two strings)."""
    if not DIRECT:
        return KeyValue(key=key, value=value)
    m = _new(KeyValue)
    m._check_fields = False
    m._key = key
    m._value = value
    return m


def key_values(values: Mapping[str, str]) -> list[KeyValue]:
    """[KeyValue(key, value), ...] of a str -> str mapping, in its order."""
    return [key_value(k, v) for k, v in values.items()]
