"""bagdata / cdr: CDR bytes equal rosbags' serializer, the vectorised decoders equal rosbags' deserializer,
the indexed MCAP reader returns exactly what rosbags' reader returns, and a recorded run comes back aligned
by header stamp with the values it was written from (hand-computed alignment for hand-made bags)."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from eha_bringup.bag import cdr
from eha_bringup.bag.reader import BagDataError, open_bag, read_recording
from eha_bringup.bag.synthetic import TopicSpec, write_bag, write_closed_loop_bag
from eha_common import topics
from eha_plant_sim.faults import FaultSpec
from eha_plant_sim.faults import specs_from_params as _specs

MS = 1_000_000
STORE = get_typestore(Stores.ROS2_JAZZY)


def _ros_joint(stamp_ns: int, names, pos=(), vel=(), eff=(), frame=""):  # type: ignore[no-untyped-def]
    T = STORE.types["builtin_interfaces/msg/Time"]
    H = STORE.types["std_msgs/msg/Header"]
    JS = STORE.types[cdr.JOINT_STATE]
    sec, nsec = divmod(stamp_ns, 10**9)
    m = JS(
        header=H(stamp=T(sec=sec, nanosec=nsec), frame_id=frame),
        name=list(names),
        position=np.array(pos, dtype=np.float64),
        velocity=np.array(vel, dtype=np.float64),
        effort=np.array(eff, dtype=np.float64),
    )
    return bytes(STORE.serialize_cdr(m, cdr.JOINT_STATE))


def dropout(name: str, sensor: str, start: float, end: float) -> FaultSpec:
    return _specs(
        {
            "faults.names": [name],
            f"faults.{name}.kind": "dropout",
            f"faults.{name}.sensor": sensor,
            f"faults.{name}.start": start,
            f"faults.{name}.end": end,
        }
    )[0]


def files_digest(bag: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(bag.iterdir())}


@pytest.mark.parametrize(
    ("names", "pos", "vel", "eff", "frame"),
    [
        (["piston"], [0.25], [], [], ""),
        (["pump_motor"], [], [], [1.5], ""),
        (list(topics.TRUTH_NAMES), [0.01, 0.25, 1.5e5, 1.5e5, 0.0, 0.05], [], [], ""),
        (["a", "bb", "ccc"], [1.0, 2.0, 3.0], [4.0], [], "frame"),
        ([], [], [], [], "xxxxx"),
    ],
)
def test_joint_state_bytes_equal_rosbags_serializer(names, pos, vel, eff, frame) -> None:  # type: ignore[no-untyped-def]
    stamp = 12 * 10**9 + 345_678
    ours = cdr.encode_joint_state(stamp, names, pos, vel, eff, frame)
    assert ours == _ros_joint(stamp, names, pos, vel, eff, frame)
    msg = cdr.decode_joint_state(ours)
    assert (msg.stamp_ns, msg.name, msg.position, msg.velocity, msg.effort, msg.frame_id) == (
        stamp,
        tuple(names),
        tuple(pos),
        tuple(vel),
        tuple(eff),
        frame,
    )


def test_other_types_equal_rosbags_serializer() -> None:
    T = STORE.types["builtin_interfaces/msg/Time"]
    H = STORE.types["std_msgs/msg/Header"]
    fp = STORE.types[cdr.FLUID_PRESSURE](
        header=H(stamp=T(sec=3, nanosec=7), frame_id="eha_p1"), fluid_pressure=1.5e5, variance=4e10
    )
    assert cdr.encode_fluid_pressure(3 * 10**9 + 7, 1.5e5, 4e10, "eha_p1") == bytes(
        STORE.serialize_cdr(fp, cdr.FLUID_PRESSURE)
    )
    clk = STORE.types[cdr.CLOCK](clock=T(sec=5, nanosec=999_999_999))
    assert cdr.encode_clock(5 * 10**9 + 999_999_999) == bytes(STORE.serialize_cdr(clk, cdr.CLOCK))
    b = STORE.types[cdr.BOOL](data=True)
    assert cdr.encode_bool(True) == bytes(STORE.serialize_cdr(b, cdr.BOOL))


def test_vectorised_decoding_equals_the_scalar_rule_on_mixed_payloads() -> None:
    # One length group holding: the common layout, rclpy-style trailing garbage (8 bytes, seen on
    # serialize_message output), another joint name of the same length, and a truncated payload.
    good = [cdr.encode_joint_state(k * MS, ["piston"], [0.1 * k]) for k in range(5)]
    other = cdr.encode_joint_state(7 * MS, ["pistoX"], [9.0])  # same length, other name: slow path, NaN
    padded = cdr.encode_joint_state(8 * MS, ["piston"], [0.8]) + b"\x3a\x56\x00\x00\x70\xd7\x88\xdb"
    payloads = [*good, other]
    rows = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), -1)
    stamps, vals, ok, failures = cdr.decode_joint_states(rows, [("position", "piston"), ("effort", "piston")])
    assert ok.all() and not failures
    np.testing.assert_array_equal(stamps, [k * MS for k in range(5)] + [7 * MS])
    np.testing.assert_array_equal(vals[:5, 0], [0.1 * k for k in range(5)])
    assert math.isnan(vals[5, 0]) and np.isnan(vals[:, 1]).all()  # no effort entries at all
    rows2 = np.frombuffer(padded, dtype=np.uint8)[None, :]
    s2, v2, ok2, _ = cdr.decode_joint_states(rows2, [("position", "piston")])
    assert ok2[0] and s2[0] == 8 * MS and v2[0, 0] == 0.8
    cut = np.frombuffer(good[0][:30], dtype=np.uint8)[None, :]
    _, _, ok3, fail3 = cdr.decode_joint_states(cut, [("position", "piston")])
    assert not ok3[0] and "ends inside" in fail3[0].reason
    # An unlabelled single-entry message is read as that joint (the observer node's rule).
    anon = cdr.encode_joint_state(1, [], effort=[2.5])
    assert cdr.decode_joint_state(anon).value("effort", "pump_motor") == 2.5


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    path = tmp_path_factory.mktemp("bags") / "run"
    faults = [dropout("gone", "p_head", 0.5, 0.55)]
    return write_closed_loop_bag(path, duration=1.5, faults=faults, seed=4)


def test_indexed_reader_returns_what_rosbags_returns(run_bag) -> None:  # type: ignore[no-untyped-def]
    want: dict[str, list[tuple[int, bytes]]] = {}
    with AnyReader([run_bag.path]) as reader:
        for conn, t, raw in reader.messages():
            want.setdefault(conn.topic, []).append((t, bytes(raw)))
    with open_bag(run_bag.path) as bag:
        got = bag.read_raw(list(want))
        assert set(got) == set(want)
        for topic, msgs in want.items():
            assert [int(t) for t in got[topic].log_time] == [t for t, _ in msgs], topic
            assert [got[topic].payload(i) for i in range(len(msgs))] == [b for _, b in msgs], topic
        assert bag.topics[topics.POSITION].offered_qos[0].reliability == "best_effort"
        assert bag.topics[topics.COMMAND].offered_qos[0].reliability == "reliable"
        assert bag.topics[topics.FAULT_FLAG].offered_qos[0].durability == "transient_local"


def test_recording_is_the_simulated_run_aligned_by_stamp(run_bag) -> None:  # type: ignore[no-untyped-def]
    before = files_digest(run_bag.path)
    rec = read_recording(run_bag.path)
    sb = run_bag
    assert rec.n == sb.t.shape[0] and len(rec.segments) == 1
    np.testing.assert_array_equal(rec.stamp_ns, np.arange(rec.n) * MS)
    np.testing.assert_array_equal(rec.valid, sb.valid)
    np.testing.assert_array_equal(rec.y[sb.valid], sb.measured[sb.valid])  # float64 through CDR, bit exact
    np.testing.assert_array_equal(rec.command, sb.voltage)
    np.testing.assert_array_equal(rec.u_prev, np.concatenate([[0.0], sb.voltage[:-1]]))
    assert not rec.command_missing.any()
    np.testing.assert_array_equal(rec.truth_fault, sb.truth_fault)
    np.testing.assert_array_equal(rec.recorded_fault_estimate, sb.fault_estimate)
    # The dropout [0.5, 0.55) s removed 50 p_head samples: reported with topic and time.
    assert (~rec.valid[:, 2]).sum() == 50
    gap = [i for i in rec.issues if i.startswith(topics.PRESSURE_HEAD)]
    assert gap and "50 of 1500 samples missing" in gap[0] and "longest 0.050 s from t = 0.500 s" in gap[0]
    assert files_digest(run_bag.path) == before  # nothing written into the input bag


def test_a_bare_mcap_file_reads_like_its_bag(run_bag) -> None:  # type: ignore[no-untyped-def]
    a = read_recording(run_bag.path)
    b = read_recording(run_bag.path / "run.mcap")
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.u_prev, b.u_prev)


SPECS = [
    TopicSpec(topics.POSITION, cdr.JOINT_STATE, topics.SENSOR_QOS),
    *(TopicSpec(t, cdr.FLUID_PRESSURE, topics.SENSOR_QOS) for t in topics.PRESSURES),
    TopicSpec(topics.COMMAND, cdr.JOINT_STATE, topics.RELIABLE_QOS),
]


def sample_messages(
    ks, t0_ns: int = 0, skip: dict[int, set[str]] | None = None, cmd_skip: set[int] | None = None, jitter_ns: int = 0
):  # type: ignore[no-untyped-def]
    """Messages of samples ks: position k mm, pressures k bar + channel, command k/10 V (log order as recorded)."""
    out = []
    skip = skip or {}
    for k in ks:
        st = t0_ns + k * MS + (jitter_ns if k % 2 else 0)
        log = 10**15 + k * MS
        if topics.POSITION not in skip.get(k, set()):
            out.append((topics.POSITION, log, cdr.encode_joint_state(st, ["piston"], [k * 1e-3])))
        for i, t in enumerate(topics.PRESSURES):
            if t not in skip.get(k, set()):
                out.append((t, log + i + 1, cdr.encode_fluid_pressure(st, k * 1e5 + i, 4e10)))
        if k not in (cmd_skip or set()):
            out.append((topics.COMMAND, log + 10, cdr.encode_joint_state(st, ["pump_motor"], effort=[k / 10])))
    return out


def test_hand_made_bag_alignment_gaps_held_commands_and_segments(tmp_path: Path) -> None:
    # Samples 0..29 and 1200..1239 (a 1171-sample silence > the observer's restart gap of 1000),
    # stamps from t0 = 5 s, odd samples 0.1 ms late (on the grid within dt/4), sample 7's p_rod and
    # sample 8's position lost, commands of samples 10 and 11 lost.
    ks = [*range(30), *range(1200, 1240)]
    msgs = sample_messages(ks, 5 * 10**9, {7: {topics.PRESSURE_ROD}, 8: {topics.POSITION}}, {10, 11}, 100_000)
    write_bag(tmp_path / "b", SPECS, msgs)
    rec = read_recording(tmp_path / "b")
    assert [(s.start, s.stop) for s in rec.segments] == [(0, 30), (30, 70)]
    np.testing.assert_array_equal(rec.stamp_ns[:3], [5 * 10**9, 5 * 10**9 + MS, 5 * 10**9 + 2 * MS])
    assert rec.stamp_ns[30] == 5 * 10**9 + 1200 * MS
    assert rec.t[30] == pytest.approx(1.2)
    assert not rec.valid[7, 3] and not rec.valid[8, 0] and rec.valid[7, :3].all()
    assert rec.y[9, 0] == pytest.approx(9e-3) and rec.y[31, 2] == pytest.approx(1201e5 + 1)
    # u_prev[k] = command of k-1; k = 11, 12: commands 10, 11 lost -> command 9 held.
    assert rec.u_prev[10] == pytest.approx(0.9) and rec.u_prev[11] == pytest.approx(0.9)
    assert rec.u_prev[12] == pytest.approx(0.9) and rec.u_prev[13] == pytest.approx(1.2)
    assert rec.command_missing[11] and rec.command_missing[12] and not rec.command_missing[13]
    assert rec.u_prev[30] == 0.0 and rec.u_prev[31] == pytest.approx(120.0)  # a new segment starts fresh
    text = "\n".join(rec.issues)
    assert "silent for 1.171 s from t = 0.029 s" in text and "restarts there" in text  # 29 is 0.1 ms late
    assert f"{topics.PRESSURE_ROD}: 1 of 30 samples missing" in text
    assert f"{topics.COMMAND}: 2 of 29 samples missing" in text


def test_sample_period_mismatch_and_unstamped_driver_are_errors(tmp_path: Path) -> None:
    write_bag(tmp_path / "two_ms", SPECS, sample_messages(range(0, 100, 2)))
    with pytest.raises(BagDataError, match=r"2 ms apart .* sample_period is 1 ms"):
        read_recording(tmp_path / "two_ms")
    same = [
        (t, log, cdr.encode_joint_state(0, ["piston"], [0.1]) if t == topics.POSITION else b)
        for t, log, b in sample_messages(range(20))
    ]
    write_bag(tmp_path / "same", SPECS, same)
    with pytest.raises(BagDataError, match=r"same header stamp"):
        read_recording(tmp_path / "same")
