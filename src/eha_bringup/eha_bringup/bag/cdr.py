"""CDR (XCDR1) encoding and decoding of the few message types eha bags carry, scalar and vectorised.

ROS-free. A serialized ROS 2 message is a 4-byte encapsulation header (byte 1: 0x01 little endian,
0x00 big endian) followed by the fields, each aligned to its own size relative to the end of that header:

    sensor_msgs/JointState     Header header, string[] name, float64[] position, velocity, effort
    sensor_msgs/FluidPressure  Header header, float64 fluid_pressure, float64 variance
    rosgraph_msgs/Clock        builtin_interfaces/Time clock
    std_msgs/Header            builtin_interfaces/Time stamp (int32 sec, uint32 nanosec), string frame_id

Strings are uint32 length (including the NUL) + bytes + NUL; sequences uint32 count + elements. An empty
float64 sequence is its count alone (the wire format of rmw_fastrtps, checked in the tests; rclpy's
serialize_message appends uninitialised bytes instead, which the decoders ignore as trailing bytes).

Vectorised decoding (`decode_joint_states`, `decode_fluid_pressures`): messages of one topic usually share
one byte layout (same names, same sequence lengths), so the payloads of one length are stacked into a
(m, L) uint8 array; the layout of the first row is parsed once, every row whose structural bytes (counts,
string lengths, names, frame id, encapsulation; not stamps, values or padding) equal the first row's is
decoded by slicing columns, and the rest one by one. Cost: ~100 ns per message instead of ~10 us.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from eha_common.errors import EhaError
from eha_common.wire import joint_struct

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
U8Array = npt.NDArray[np.uint8]

NS_PER_S = 1_000_000_000
ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_HDR = 4  # encapsulation header bytes; alignment is relative to its end

JOINT_STATE = "sensor_msgs/msg/JointState"
FLUID_PRESSURE = "sensor_msgs/msg/FluidPressure"
CLOCK = "rosgraph_msgs/msg/Clock"
BOOL = "std_msgs/msg/Bool"
JOINT_FIELDS = ("position", "velocity", "effort")


class CdrError(EhaError, ValueError):
    """A payload is not a valid CDR encoding of the expected type; the message says where it breaks."""


# ---- encoding --------------------------------------------------------------------------------------


class _Writer:
    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION_LE)

    def align(self, n: int) -> None:
        pad = (-(len(self.buf) - _HDR)) % n
        self.buf += b"\x00" * pad

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack("<I", v)

    def i32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack("<i", v)

    def f64(self, v: float) -> None:
        self.align(8)
        self.buf += struct.pack("<d", v)

    def string(self, s: str) -> None:
        b = s.encode()
        self.u32(len(b) + 1)
        self.buf += b + b"\x00"

    def f64_seq(self, values: Sequence[float]) -> None:
        self.u32(len(values))
        if values:
            self.align(8)
            self.buf += struct.pack(f"<{len(values)}d", *values)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        sec, nsec = divmod(int(stamp_ns), NS_PER_S)
        self.i32(sec)
        self.u32(nsec)
        self.string(frame_id)


def encode_joint_state(
    stamp_ns: int,
    names: Sequence[str],
    position: Sequence[float] = (),
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
    frame_id: str = "",
) -> bytes:
    """CDR bytes of a sensor_msgs/JointState (little endian)."""
    nm = tuple(names)
    st = joint_struct(frame_id, nm, (len(position), len(velocity), len(effort)))
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    args: list[Any] = [ENCAPSULATION_LE, sec, nsec, len(frame_id.encode()) + 1, frame_id.encode() + b"\x00", len(nm)]
    for n in nm:
        b = n.encode()
        args += [len(b) + 1, b + b"\x00"]
    for seq in (position, velocity, effort):
        args.append(len(seq))
        args.extend(float(v) for v in seq)
    return st.pack(*args)


def encode_fluid_pressure(stamp_ns: int, pressure: float, variance: float, frame_id: str = "") -> bytes:
    """CDR bytes of a sensor_msgs/FluidPressure: pressure in Pa, variance in Pa^2."""
    w = _Writer()
    w.header(stamp_ns, frame_id)
    w.f64(pressure)
    w.f64(variance)
    return bytes(w.buf)


def encode_clock(stamp_ns: int) -> bytes:
    """CDR bytes of a rosgraph_msgs/Clock."""
    w = _Writer()
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    w.i32(sec)
    w.u32(nsec)
    return bytes(w.buf)


def encode_bool(value: bool) -> bytes:
    """CDR bytes of a std_msgs/Bool."""
    return ENCAPSULATION_LE + (b"\x01" if value else b"\x00")


# ---- scalar decoding -------------------------------------------------------------------------------


class _Reader:
    """Cursor over one payload; records which bytes are structural (see the module docstring)."""

    def __init__(self, data: bytes | memoryview, what: str) -> None:
        self.data = bytes(data)
        self.what = what
        if len(self.data) < _HDR:
            raise CdrError(f"{what}: payload of {len(self.data)} bytes is shorter than the CDR header")
        rep = self.data[1]
        if self.data[0] != 0 or rep not in (0, 1):
            raise CdrError(f"{what}: unknown CDR representation {self.data[:2].hex()} (expected 0000 or 0001)")
        self.end = "<" if rep == 1 else ">"
        self.pos = _HDR
        self.structural: list[tuple[int, int]] = [(0, 2)]  # representation id

    def _need(self, n: int, field: str) -> None:
        if self.pos + n > len(self.data):
            raise CdrError(f"{self.what}: payload of {len(self.data)} bytes ends inside '{field}' (byte {self.pos})")

    def align(self, n: int) -> None:
        self.pos += (-(self.pos - _HDR)) % n

    def u32(self, field: str, structural: bool = True) -> int:
        self.align(4)
        self._need(4, field)
        v = int(struct.unpack_from(self.end + "I", self.data, self.pos)[0])
        if structural:
            self.structural.append((self.pos, 4))
        self.pos += 4
        return v

    def i32(self, field: str) -> int:
        self.align(4)
        self._need(4, field)
        v = int(struct.unpack_from(self.end + "i", self.data, self.pos)[0])
        self.pos += 4
        return v

    def f64s(self, n: int, field: str) -> tuple[int, tuple[float, ...]]:
        """n doubles (aligned to 8 when n > 0); returns (offset, values)."""
        if n == 0:
            return self.pos, ()
        self.align(8)
        self._need(8 * n, field)
        off = self.pos
        vals = struct.unpack_from(f"{self.end}{n}d", self.data, off)
        self.pos += 8 * n
        return off, tuple(float(v) for v in vals)

    def string(self, field: str) -> str:
        n = self.u32(field + " length")
        if n == 0:
            raise CdrError(f"{self.what}: string '{field}' has length 0 (a CDR string holds at least its NUL)")
        self._need(n, field)
        raw = self.data[self.pos : self.pos + n]
        self.structural.append((self.pos, n))
        self.pos += n
        if raw[-1] != 0:
            raise CdrError(f"{self.what}: string '{field}' is not NUL-terminated")
        try:
            return raw[:-1].decode()
        except UnicodeDecodeError as exc:
            raise CdrError(f"{self.what}: string '{field}' is not UTF-8 ({exc})") from None

    def stamp(self) -> tuple[int, int]:
        """(offset, stamp in ns) of a builtin_interfaces/Time."""
        off = self.pos
        sec = self.i32("stamp.sec")
        nsec = self.u32("stamp.nanosec", structural=False)
        if nsec >= NS_PER_S:
            raise CdrError(f"{self.what}: stamp.nanosec = {nsec} is not below 1e9")
        return off, sec * NS_PER_S + nsec

    def count(self, field: str) -> int:
        n = self.u32(field + " count")
        if n > len(self.data):
            raise CdrError(f"{self.what}: '{field}' claims {n} elements in a payload of {len(self.data)} bytes")
        return n


@dataclass(frozen=True)
class JointStateMsg:
    """A decoded sensor_msgs/JointState (values in the message's units)."""

    stamp_ns: int
    frame_id: str
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]

    def value(self, field: str, joint: str) -> float:
        """`field` ('position', 'velocity', 'effort') of `joint`, or of the only entry of an unlabelled
        message (the observer node's rule); NaN when absent."""
        values: tuple[float, ...] = getattr(self, field)
        if joint in self.name:
            i = self.name.index(joint)
        elif not self.name and len(values) == 1:
            i = 0
        else:
            return math.nan
        return values[i] if i < len(values) else math.nan


@dataclass(frozen=True)
class _JointLayout:
    little_endian: bool
    stamp_offset: int
    name: tuple[str, ...]
    fields: dict[str, tuple[int, int]]  # field -> (byte offset, count)
    structural: tuple[tuple[int, int], ...]


def _parse_joint_state(data: bytes | memoryview, what: str) -> tuple[JointStateMsg, _JointLayout]:
    r = _Reader(data, what)
    stamp_off, stamp = r.stamp()
    frame = r.string("header.frame_id")
    names = tuple(r.string(f"name[{i}]") for i in range(r.count("name")))
    fields: dict[str, tuple[int, int]] = {}
    vals: dict[str, tuple[float, ...]] = {}
    for f in JOINT_FIELDS:
        n = r.count(f)
        off, v = r.f64s(n, f)
        fields[f] = (off, n)
        vals[f] = v
    msg = JointStateMsg(stamp, frame, names, vals["position"], vals["velocity"], vals["effort"])
    return msg, _JointLayout(r.end == "<", stamp_off, names, fields, tuple(r.structural))


def decode_joint_state(data: bytes | memoryview, what: str = "JointState") -> JointStateMsg:
    """One sensor_msgs/JointState; CdrError naming the field where the payload breaks. Trailing bytes are ignored."""
    return _parse_joint_state(data, what)[0]


@dataclass(frozen=True)
class FluidPressureMsg:
    stamp_ns: int
    frame_id: str
    fluid_pressure: float  # Pa
    variance: float  # Pa^2


@dataclass(frozen=True)
class _PressureLayout:
    little_endian: bool
    stamp_offset: int
    value_offset: int
    structural: tuple[tuple[int, int], ...]


def _parse_fluid_pressure(data: bytes | memoryview, what: str) -> tuple[FluidPressureMsg, _PressureLayout]:
    r = _Reader(data, what)
    stamp_off, stamp = r.stamp()
    frame = r.string("header.frame_id")
    off, v = r.f64s(2, "fluid_pressure")
    return FluidPressureMsg(stamp, frame, v[0], v[1]), _PressureLayout(
        r.end == "<", stamp_off, off, tuple(r.structural)
    )


def decode_fluid_pressure(data: bytes | memoryview, what: str = "FluidPressure") -> FluidPressureMsg:
    """One sensor_msgs/FluidPressure; CdrError naming the field where the payload breaks."""
    return _parse_fluid_pressure(data, what)[0]


def decode_leading_time(data: bytes | memoryview, what: str = "message") -> int:
    """The builtin_interfaces/Time at the start of a message (Header-first types and rosgraph_msgs/Clock), ns."""
    return _Reader(data, what).stamp()[1]


# ---- vectorised decoding ---------------------------------------------------------------------------


def _mask(length: int, spans: Sequence[tuple[int, int]]) -> npt.NDArray[np.bool_]:
    m = np.zeros(length, dtype=np.bool_)
    for off, n in spans:
        m[off : off + n] = True
    return m


def _matching_rows(rows: U8Array, structural: Sequence[tuple[int, int]]) -> npt.NDArray[np.bool_]:
    """Rows whose structural bytes equal row 0's (and are little endian, which the column reads assume)."""
    mask = _mask(rows.shape[1], structural)
    ok: npt.NDArray[np.bool_] = np.all(rows[:, mask] == rows[0, mask], axis=1)
    return ok


def _stamps(rows: U8Array, off: int) -> tuple[IntArray, npt.NDArray[np.bool_]]:
    """Stamps (ns) of the Time at byte `off` of each row, and which rows have a valid nanosec (< 1e9)."""
    t = np.ascontiguousarray(rows[:, off : off + 8]).view("<i4").reshape(-1, 2).astype(np.int64)
    nsec = t[:, 1] & 0xFFFFFFFF  # uint32 on the wire
    return t[:, 0] * NS_PER_S + nsec, nsec < NS_PER_S


def _bad_stamp(what: str) -> str:
    return f"{what}: stamp.nanosec is not below 1e9"


def _doubles(rows: U8Array, off: int, n: int) -> FloatArray:
    return np.ascontiguousarray(rows[:, off : off + 8 * n]).view("<f8").reshape(-1, n).astype(np.float64)


@dataclass(frozen=True)
class DecodeFailure:
    """A payload that could not be decoded: its index in the input and why."""

    index: int
    reason: str


def decode_joint_states(
    rows: U8Array, wanted: Sequence[tuple[str, str]], what: str = "JointState"
) -> tuple[IntArray, FloatArray, npt.NDArray[np.bool_], list[DecodeFailure]]:
    """Stamps and selected values of m JointState payloads of one length L, rows (m, L) uint8.

    wanted : (field, joint) pairs, e.g. [('position', 'piston')]; a value is NaN where the message does not
    carry it (JointStateMsg.value's rule). Returns (stamp_ns (m,), values (m, len(wanted)), ok (m,),
    failures): rows that are not valid JointStates have ok False, NaN values and an entry in failures.
    """
    m = rows.shape[0]
    stamps = np.zeros(m, dtype=np.int64)
    values = np.full((m, len(wanted)), np.nan)
    ok = np.zeros(m, dtype=np.bool_)
    failures: list[DecodeFailure] = []
    if m == 0:
        return stamps, values, ok, failures
    try:
        _, layout = _parse_joint_state(rows[0].tobytes(), what)
        fast = _matching_rows(rows, layout.structural) if layout.little_endian else np.zeros(m, dtype=np.bool_)
    except CdrError:
        fast = np.zeros(m, dtype=np.bool_)
    if fast.any():
        sel = rows[fast]
        stamps[fast], good = _stamps(sel, layout.stamp_offset)
        for j, (field, joint) in enumerate(wanted):
            off, n = layout.fields[field]
            if joint in layout.name:
                i = layout.name.index(joint)
            elif not layout.name and n == 1:
                i = 0
            else:
                continue
            if i < n:
                values[fast, j] = _doubles(sel, off + 8 * i, 1)[:, 0]
        ok[fast] = good
        failures += [DecodeFailure(int(r), _bad_stamp(what)) for r in np.flatnonzero(fast)[~good]]
    for r in np.flatnonzero(~fast):
        try:
            msg = decode_joint_state(rows[r].tobytes(), what)
        except CdrError as exc:
            failures.append(DecodeFailure(int(r), str(exc)))
            continue
        stamps[r] = msg.stamp_ns
        values[r] = [msg.value(f, j) for f, j in wanted]
        ok[r] = True
    return stamps, values, ok, failures


def decode_fluid_pressures(
    rows: U8Array, what: str = "FluidPressure"
) -> tuple[IntArray, FloatArray, npt.NDArray[np.bool_], list[DecodeFailure]]:
    """Stamps and fluid_pressure (Pa) of m FluidPressure payloads of one length, rows (m, L) uint8."""
    m = rows.shape[0]
    stamps = np.zeros(m, dtype=np.int64)
    values = np.full(m, np.nan)
    ok = np.zeros(m, dtype=np.bool_)
    failures: list[DecodeFailure] = []
    if m == 0:
        return stamps, values, ok, failures
    try:
        _, layout = _parse_fluid_pressure(rows[0].tobytes(), what)
        fast = _matching_rows(rows, layout.structural) if layout.little_endian else np.zeros(m, dtype=np.bool_)
    except CdrError:
        fast = np.zeros(m, dtype=np.bool_)
    if fast.any():
        sel = rows[fast]
        stamps[fast], good = _stamps(sel, layout.stamp_offset)
        values[fast] = _doubles(sel, layout.value_offset, 1)[:, 0]
        ok[fast] = good
        failures += [DecodeFailure(int(r), _bad_stamp(what)) for r in np.flatnonzero(fast)[~good]]
    for r in np.flatnonzero(~fast):
        try:
            msg = decode_fluid_pressure(rows[r].tobytes(), what)
        except CdrError as exc:
            failures.append(DecodeFailure(int(r), str(exc)))
            continue
        stamps[r] = msg.stamp_ns
        values[r] = msg.fluid_pressure
        ok[r] = True
    return stamps, values, ok, failures
