"""The per-sample standard messages on the wire: CDR bytes to and from rclpy message objects, fast.

Between processes every sample crosses rclpy's conversion layer twice. Publishing a message object converts
it field by field into a C struct, which rmw then serialises; taking one deserialises into a C struct and
builds the Python message through the generated constructors (a JointState builds two Headers and three
Times on the way). Measured here, with a reader in another process: deserialising a JointState 17-34 us, a
FluidPressure 24-26 us; publishing a JointState object ~53 us against ~44 us for its CDR bytes
(docs/performance.md). The four nodes take ~11 and send ~14 such messages a cycle.

This module does both conversions for the types of the per-sample path (sensor_msgs/JointState,
sensor_msgs/FluidPressure, rosgraph_msgs/Clock, std_msgs/Bool) with cached `struct` layouts:

- `encode(msg)`: the CDR bytes of rmw_fastrtps's wire format (XCDR1, little endian): a 4-byte
  encapsulation header, then each field aligned to its size relative to the end of that header; strings
  are uint32 length (with the NUL) + bytes + NUL, sequences uint32 count + elements, an empty float64
  sequence its count alone. Byte for byte what rmw_fastrtps sends (test_wire; rclpy's serialize_message
  appends uninitialised bytes after an empty trailing sequence instead);
- `decode(data, cls)`: a message object equal (`==`) to rclpy's `deserialize_message(data, cls)`, built
  by `eha_common.messages` as fresh ones are (slots filled directly). Big-endian payloads, other types
  and a rosidl with another class layout go through rclpy's deserialiser. A payload that is not a valid
  encoding raises WireError naming the field where it breaks (trailing bytes are ignored, as rmw does);
- `publish_encoded(publisher)`: makes `publisher.publish(msg)` send `encode(msg)` (rclpy publishes bytes
  as they are), and nothing while no reader is matched on a volatile topic; a message the encoder cannot
  take (a value out of its field's range) goes through rclpy's own publish, as before.

Pure Python; rclpy only for the fallback deserialiser, the QoS enum and the publish itself. The bag codec
(eha_bringup.bag.cdr, ROS-free, decoding into its own records and whole topics at once) shares the
JointState layout (`joint_struct`).
"""

from __future__ import annotations

import array
import math
import struct
import sys
import time
from collections.abc import Callable
from functools import lru_cache
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool

from eha_common import messages
from eha_common.errors import WireError

ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_HDR = 4  # encapsulation header bytes; alignment is relative to its end
RECOUNT_S = 0.1  # s: how often a publisher with matched readers counts them again (publish_encoded)
_STAMP = struct.Struct("<iI")  # stamp.sec, stamp.nanosec
_U32 = struct.Struct("<I")
_TWO_F64 = struct.Struct("<dd")
# Decoding straight into array('d') needs the machine's doubles to be the wire's (little endian, IEEE).
RMWError = _rclpy.RMWError
_FAST_DECODE = messages.DIRECT and sys.byteorder == "little" and array.array("d").itemsize == 8


# ---- encoding ----------------------------------------------------------------------------------------


@lru_cache(maxsize=64)
def joint_struct(frame_id: str, names: tuple[str, ...], counts: tuple[int, int, int]) -> struct.Struct:
    """struct layout of a JointState with these constant parts (frame, names, sequence lengths).

    Packs (encapsulation, sec, nsec, len(frame)+1, frame+NUL, len(names), [len(n)+1, n+NUL]...,
    len(position), *position, len(velocity), *velocity, len(effort), *effort).
    """
    fmt = ["<4s", "i", "I"]
    pos = 8  # relative to the end of the encapsulation header

    def const_string(s: str) -> None:
        nonlocal pos
        b = s.encode()
        fmt.append(f"{(-pos) % 4}xI{len(b) + 1}s")
        pos += (-pos) % 4 + 4 + len(b) + 1

    const_string(frame_id)
    fmt.append(f"{(-pos) % 4}xI")
    pos += (-pos) % 4 + 4
    for n in names:
        const_string(n)
    for c in counts:
        fmt.append(f"{(-pos) % 4}xI")
        pos += (-pos) % 4 + 4
        if c:
            fmt.append(f"{(-pos) % 8}x{c}d")
            pos += (-pos) % 8 + 8 * c
    return struct.Struct("".join(fmt))


def _joint_layout(frame_id: str, names: tuple[str, ...], counts: tuple[int, int, int]) -> tuple[Any, tuple[Any, ...]]:
    """(pack, constant head) of one JointState layout: pack(ENC, sec, nsec, *head, *pos, nv, *vel, ne, *eff)."""
    head: list[Any] = [len(frame_id.encode()) + 1, frame_id.encode() + b"\x00", len(names)]
    for n in names:
        b = n.encode()
        head += [len(b) + 1, b + b"\x00"]
    head.append(counts[0])
    return joint_struct(frame_id, names, counts).pack, tuple(head)


_JOINT_LAYOUTS: dict[tuple[Any, ...], tuple[Any, tuple[Any, ...]]] = {}
_PRESSURE_LAYOUTS: dict[str, tuple[Any, int, bytes]] = {}
_MAX_LAYOUTS = 4096  # distinct (frame, names, lengths) kept; a stream of ever-new frames must not grow memory


def encode_joint_state(m: Any) -> bytes:
    """CDR bytes of a sensor_msgs/JointState object; its layout (frame, names, lengths) cached."""
    h = m.header
    st = h.stamp
    pos, vel, eff = m.position, m.velocity, m.effort
    key = (h.frame_id, len(pos), len(vel), len(eff), *m.name)
    hit = _JOINT_LAYOUTS.get(key)
    if hit is None:
        if len(_JOINT_LAYOUTS) >= _MAX_LAYOUTS:
            _JOINT_LAYOUTS.clear()
        hit = _JOINT_LAYOUTS[key] = _joint_layout(key[0], tuple(key[4:]), (key[1], key[2], key[3]))
    pack, head = hit
    return pack(ENCAPSULATION_LE, st.sec, st.nanosec, *head, *pos, len(vel), *vel, len(eff), *eff)  # type: ignore[no-any-return]


def encode_fluid_pressure(m: Any) -> bytes:
    """CDR bytes of a sensor_msgs/FluidPressure object (header, fluid_pressure, variance), layout cached."""
    h = m.header
    frame = h.frame_id
    hit = _PRESSURE_LAYOUTS.get(frame)
    if hit is None:
        if len(_PRESSURE_LAYOUTS) >= _MAX_LAYOUTS:
            _PRESSURE_LAYOUTS.clear()
        b = frame.encode() + b"\x00"
        pad = (-(8 + 4 + len(b))) % 8
        hit = _PRESSURE_LAYOUTS[frame] = (struct.Struct(f"<4siII{len(b)}s{pad}xdd").pack, len(b), b)
    pack, n, b = hit
    st = h.stamp
    return pack(ENCAPSULATION_LE, st.sec, st.nanosec, n, b, m.fluid_pressure, m.variance)  # type: ignore[no-any-return]


_CLOCK = struct.Struct("<4siI")


def encode_clock(m: Any) -> bytes:
    """CDR bytes of a rosgraph_msgs/Clock object."""
    c = m.clock
    return _CLOCK.pack(ENCAPSULATION_LE, c.sec, c.nanosec)


def encode_bool(m: Any) -> bytes:
    """CDR bytes of a std_msgs/Bool object."""
    return ENCAPSULATION_LE + (b"\x01" if m.data else b"\x00")


ENCODERS: dict[type, Callable[[Any], bytes]] = {
    JointState: encode_joint_state,
    FluidPressure: encode_fluid_pressure,
    Clock: encode_clock,
    Bool: encode_bool,
}


def encode(msg: Any) -> bytes:
    """CDR bytes of `msg` (one of ENCODERS' types; KeyError otherwise); struct.error or UnicodeEncodeError
    when a field does not fit its wire type (a stamp out of int32 / uint32, a name with a lone surrogate)."""
    return ENCODERS[type(msg)](msg)


def publish_encoded(publisher: Any, *, clock: Callable[[], float] = time.monotonic) -> bool:
    """Make `publisher.publish(msg)` send `encode(msg)`, and nothing while no reader is matched (volatile
    topics); False (publisher left as it is) for a type without an encoder. See the module docstring.

    Whoever wraps `publish` afterwards (the composed layout's in-process bus) calls this one for what goes
    out over DDS. A volatile writer with no matched reader delivers to no one, so skipping it changes
    nothing a reader can see; it saves the encoding and Fast DDS's write (~13 us). The count is asked on
    every publish while it is 0 (~2 us) and every RECOUNT_S while readers are matched, so a new reader is
    served from its first sample on. A transient-local (latched) writer keeps its last samples for readers
    still to come: it is never skipped.
    """
    enc = ENCODERS.get(publisher.msg_type)
    if enc is None:
        return False
    send = publisher.publish  # rclpy's: publishes bytes as serialised data
    latched = publisher.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    count = publisher.get_subscription_count
    counted_at = [-math.inf]  # when readers were last seen matched (-inf: none at the last count)

    def publish(msg: Any) -> None:
        if not latched:
            now = clock()
            if now - counted_at[0] > RECOUNT_S:
                if count() == 0:
                    counted_at[0] = -math.inf
                    return
                counted_at[0] = now
        if isinstance(msg, bytes):
            send(msg)
            return
        try:
            data = enc(msg)
        except (struct.error, UnicodeEncodeError, AttributeError, TypeError):
            send(msg)  # rclpy's conversion says what is wrong with the message
            return
        send(data)

    publisher.publish = publish
    return True


# ---- decoding ----------------------------------------------------------------------------------------


def _string(data: bytes, p: int, end: int, what: str, field: str) -> tuple[str, int]:
    """(string, position after it) of the CDR string at `p` (aligned to 4 already)."""
    if p + 4 > end:
        raise WireError(f"{what}: payload of {end} bytes ends inside '{field}' length (byte {p})")
    n = _U32.unpack_from(data, p)[0]
    p += 4
    if n == 0:
        raise WireError(f"{what}: string '{field}' has length 0 (a CDR string holds at least its NUL)")
    if p + n > end:
        raise WireError(f"{what}: payload of {end} bytes ends inside '{field}' (byte {p}, {n} bytes)")
    if data[p + n - 1] != 0:
        raise WireError(f"{what}: string '{field}' is not NUL-terminated")
    try:
        s = data[p : p + n - 1].decode()
    except UnicodeDecodeError as exc:
        raise WireError(f"{what}: string '{field}' is not UTF-8 ({exc.reason})") from None
    return s, p + n


def _header(data: bytes, what: str) -> tuple[Any, int]:
    """(std_msgs/Header, position after it) of a Header-first payload."""
    end = len(data)
    if end < 16:
        raise WireError(f"{what}: payload of {end} bytes is shorter than a header")
    sec, nsec = _STAMP.unpack_from(data, 4)
    frame, p = _string(data, 12, end, what, "header.frame_id")
    return messages.header_at(messages.time_of(sec, nsec), frame), p


def _doubles(data: bytes, p: int, end: int, what: str, field: str) -> tuple[array.array[float], int]:
    """(array('d') of the float64 sequence at `p`, position after it)."""
    p += (-p) % 4  # (p - 4) % 4 == p % 4
    if p + 4 > end:
        raise WireError(f"{what}: payload of {end} bytes ends inside '{field}' count (byte {p})")
    n = _U32.unpack_from(data, p)[0]
    p += 4
    a = array.array("d")
    if n:
        p += (-(p - _HDR)) % 8
        if 8 * n > end - p:
            raise WireError(f"{what}: '{field}' claims {n} values, the payload has {max(end - p, 0)} bytes left")
        a.frombytes(data[p : p + 8 * n])
        p += 8 * n
    return a, p


def decode_joint_state(data: bytes) -> JointState:
    """sensor_msgs/JointState object of a little-endian CDR payload (WireError if it is not one)."""
    what = "JointState"
    header, p = _header(data, what)
    end = len(data)
    p += (-p) % 4
    if p + 4 > end:
        raise WireError(f"{what}: payload of {end} bytes ends inside 'name' count (byte {p})")
    count = _U32.unpack_from(data, p)[0]
    p += 4
    if 5 * count > end - p:  # a string takes at least 5 bytes
        raise WireError(f"{what}: 'name' claims {count} strings, the payload has {max(end - p, 0)} bytes left")
    names = []
    for i in range(count):
        p += (-p) % 4
        s, p = _string(data, p, end, what, f"name[{i}]")
        names.append(s)
    position, p = _doubles(data, p, end, what, "position")
    velocity, p = _doubles(data, p, end, what, "velocity")
    effort, p = _doubles(data, p, end, what, "effort")
    return messages.joint_state_of_arrays(header, names, position, velocity, effort)


def decode_fluid_pressure(data: bytes) -> FluidPressure:
    """sensor_msgs/FluidPressure object of a little-endian CDR payload (WireError if it is not one)."""
    what = "FluidPressure"
    header, p = _header(data, what)
    p += (-(p - _HDR)) % 8
    if p + 16 > len(data):
        raise WireError(f"{what}: payload of {len(data)} bytes ends inside 'fluid_pressure' (byte {p})")
    value, variance = _TWO_F64.unpack_from(data, p)
    return messages.fluid_pressure(header, value, variance)


DECODERS: dict[type, Callable[[bytes], Any]] = {JointState: decode_joint_state, FluidPressure: decode_fluid_pressure}


def decode(data: bytes, cls: Any) -> Any:
    """Message object of type `cls` from its CDR bytes; equal to rclpy's deserialize_message(data, cls).

    For a DECODERS type, WireError when `data` is not a valid encoding (big-endian payloads go through
    rclpy's deserialiser, whose refusal becomes a WireError too); other types go through rclpy's deserialiser
    (and raise what it raises).
    """
    dec = DECODERS.get(cls)
    if dec is None:
        return deserialize_message(data, cls)
    rep = data[:2]
    if rep == ENCAPSULATION_LE[:2] and len(data) >= _HDR and _FAST_DECODE:
        return dec(data)
    if rep in (b"\x00\x00", b"\x00\x01") and len(data) >= _HDR:  # big endian, or no fast path on this machine
        try:
            return deserialize_message(data, cls)
        except RMWError as exc:
            raise WireError(f"{cls.__name__}: {exc}") from None
    raise WireError(f"{cls.__name__}: payload of {len(data)} bytes has no CDR header (representation {rep.hex()})")
