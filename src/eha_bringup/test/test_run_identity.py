"""Run membership and the pre-flight's picture of a domain (eha_bringup.graph.identity), the recorder's reading
of a writer tag from raw CDR, and `eha run`'s summary table: the pure parts, without a graph (the graph path:
test_one_run_per_domain.py)."""

from __future__ import annotations

import os

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from eha_bringup.commands.run import summary_table
from eha_bringup.graph.identity import RunMembership, _graph_of, new_run_id, run_node_name, writer_pid16
from eha_bringup.recording.recorder import raw_writer_tag
from eha_common.input_guard import TAG_SEP


def fastdds_gid(pid: int, host: bytes = b"\xab\xcd", entity: bytes = b"\x00\x00\x13\x03") -> str:
    """A Fast DDS writer GUID as 32 hex digits: vendor 0x010f, host id, pid (low 16 bits, little endian), two
    random bytes, participant id, entity id (the layout RunMembership reads; RTPS GuidPrefix_t of Fast DDS)."""
    raw = b"\x01\x0f" + host + (pid & 0xFFFF).to_bytes(2, "little") + b"\x5a\x77" + b"\x01\x00\x00\x00" + entity
    assert len(raw) == 16
    return raw.hex()


def test_the_writer_pid_is_read_from_a_fastdds_guid() -> None:
    assert writer_pid16(fastdds_gid(0x1234)) == 0x1234
    assert writer_pid16("#" + fastdds_gid(70000)) == 70000 & 0xFFFF  # a tag's '#' is accepted
    assert writer_pid16(bytes.fromhex(fastdds_gid(7))) == 7
    assert writer_pid16(list(bytes.fromhex(fastdds_gid(9)))) == 9  # the graph API's list of ints
    other_vendor = "0110" + fastdds_gid(7)[4:]  # RTI's vendor id: no pid in the prefix
    assert writer_pid16(other_vendor) is None
    assert writer_pid16("not hex at all") is None and writer_pid16("010f") is None


def test_membership_owns_the_writers_of_its_processes_only() -> None:
    m = RunMembership("abc")
    assert m.owns(fastdds_gid(os.getpid())) is True  # the runner itself
    assert m.owns(fastdds_gid(os.getpid() + 1)) is False
    m.add(os.getpid() + 1)
    m.add(None)  # a process that never started
    assert m.owns(fastdds_gid(os.getpid() + 1)) is True
    assert m.owns("0110" + fastdds_gid(5)[4:]) is None  # cannot be attributed: the name pinning decides


def test_run_ids_are_unique_node_name_safe_and_name_the_runner() -> None:
    ids = {new_run_id() for _ in range(1000)}
    assert len(ids) == 1000 and all(len(i) == 12 and int(i, 16) >= 0 for i in ids)
    assert run_node_name("0123456789ab") == "eha_run_0123456789ab"


@pytest.mark.parametrize("frame", ["", "piston", "a#b"])
def test_the_writer_tag_is_read_from_raw_cdr(frame: str) -> None:
    gid = fastdds_gid(4242)
    msg = JointState()
    msg.header.frame_id = frame + TAG_SEP + gid
    msg.name = ["piston"]
    msg.position = [0.123]
    assert raw_writer_tag(serialize_message(msg)) == gid
    msg.header.frame_id = frame  # untagged
    assert raw_writer_tag(serialize_message(msg)) is None
    assert raw_writer_tag(b"\x00\x01\x00\x00") is None  # too short to hold a header


def test_the_preflight_picture_names_an_eha_graph_and_ignores_tools() -> None:
    ring = {("plant_sim", "/"), ("observer", "/"), ("ftc_switch", "/"), ("controller", "/")}
    runner = ("eha_run_0123456789ab", "/")
    g = _graph_of(5, frozenset(ring | {runner, ("eha_recorder", "/")}), {"/eha/command": ("/controller",)})
    assert g is not None and g.complete and g.run_ids == ("0123456789ab",)
    assert "/eha_recorder" not in g.nodes  # a recorder is not a graph
    text = g.describe()
    assert (
        text.startswith("domain 5: nodes /controller, /eha_run_0123456789ab, /ftc_switch")
        and "(eha run 0123456789ab)" in text
    )
    partial = _graph_of(5, frozenset({("controller", "/")}), {})
    assert partial is not None and not partial.complete  # found, but more of it may still be discovered
    by_hand = _graph_of(5, frozenset(ring), {})
    assert by_hand is not None and not by_hand.complete and by_hand.run_ids == ()  # nodes started one by one
    # A node of another name publishing a ring topic counts; a recorder or `eha topic` alone does not.
    pub = _graph_of(5, frozenset({("my_plant", "/rig")}), {"/eha/sensors/position": ("/rig/my_plant",)})
    assert pub is not None and pub.nodes == ("/rig/my_plant",)
    assert _graph_of(5, frozenset({("eha_recorder", "/"), ("talker", "/")}), {}) is None


def test_summary_table_has_one_row_per_run_and_a_verdict() -> None:
    base = {"mode": "lockstep", "sim_time_s": 3.0, "cycles_per_s": 210.4, "messages": 45000}
    rows = [
        {"run": "a__ftc_on", "ok": True, "bag": "bags/a__ftc_on", "foreign_messages": {"/x": 2, "/y": 1}, **base},
        {"run": "a__ftc_off", "ok": False, "foreign_run_writers": {"/eha/sensors/position": ["w"]}, **base},
        {"run": "a__kill", "ok": False, "dead_node": "observer", **base},
        {"run": "a__int", "ok": False, "interrupted": True, **base},
    ]
    lines = summary_table(rows).splitlines()
    assert lines[0].split() == ["run", "status", "mode", "run", "time", "cycles/s", "messages", "foreign", "bag"]
    assert set(lines[1].replace(" ", "")) == {"-"}
    assert lines[2].split() == ["a__ftc_on", "ok", "lockstep", "3.000", "s", "210", "45000", "3", "bags/a__ftc_on"]
    assert "FAILED: another run's writers" in lines[3]
    assert "FAILED: observer died" in lines[4] and "interrupted" in lines[5]
    assert lines[-1].startswith("1 of 4 runs ok")
    no_ros = summary_table(
        [
            {
                "run": "b",
                "ok": True,
                "mode": "in-process",
                "duration_s": 1.0,
                "rmse_before_fault_m": 0.00291,
                "rmse_after_fault_m": None,
            }
        ]
    )
    assert "RMSE before / after fault 2.91 / - mm" in no_ros
