"""The start gate's writer-side evidence: `matched_subscriptions` in every node's /diagnostics, and the
runner's reading of it (eha_common.matched, eha_bringup.graph.run._MatchedReports)."""

from __future__ import annotations

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.context import Context
from sensor_msgs.msg import JointState

from eha_bringup.graph.run import _MatchedReports, _required_subscribers, expected_topics
from eha_common import testing, topics
from eha_common.matched import KEY, matched_subscriptions, parse_matched


def test_parse_matched_round_trip_and_errors() -> None:
    assert parse_matched("") == {}
    assert parse_matched("/eha/a=3,/eha/b=0") == {"/eha/a": 3, "/eha/b": 0}
    for bad in ("/eha/a", "/eha/a=x", "=2", "/eha/a=-1"):
        with pytest.raises(ValueError, match="malformed"):
            parse_matched(bad)


@pytest.mark.ros
def test_a_node_reports_what_its_writers_have_matched(ctx: Context) -> None:
    node = rclpy.create_node("writer_under_test", context=ctx)
    reader = rclpy.create_node("reader", context=ctx)
    exe = testing.make_executor(ctx)
    exe.add_node(node)
    exe.add_node(reader)
    try:
        node.create_publisher(JointState, topics.ESTIMATE, topics.RELIABLE_QOS)
        node.create_publisher(JointState, "/not_eha", topics.RELIABLE_QOS)  # not a graph topic: not reported
        kv = matched_subscriptions(node)
        assert kv.key == KEY and parse_matched(kv.value) == {topics.ESTIMATE: 0}
        for _ in range(2):
            reader.create_subscription(JointState, topics.ESTIMATE, lambda _m: None, topics.RELIABLE_QOS)
        assert testing.spin_until(exe, lambda: parse_matched(matched_subscriptions(node).value)[topics.ESTIMATE] == 2)
    finally:
        exe.shutdown()
        node.destroy_node()
        reader.destroy_node()


def _diag(node: str, matched: dict[str, int]) -> DiagnosticArray:
    status = DiagnosticStatus(name=f"{node}: something", values=[KeyValue(key="other", value="1")])
    status.values.append(KeyValue(key=KEY, value=",".join(f"{t}={n}" for t, n in matched.items())))
    return DiagnosticArray(status=[status])


def test_runner_waits_for_every_writer_and_names_what_is_short() -> None:
    want, needed = set(expected_topics()), _required_subscribers()
    nodes = ("plant_sim", "observer")
    reports = _MatchedReports()
    assert reports.short(nodes, want, needed) == {"plant_sim": "no diagnostics yet", "observer": "no diagnostics yet"}
    plant_ok = {topics.POSITION: 3, **dict.fromkeys(topics.PRESSURES, 2), topics.TRUTH: 1}
    reports.on_diagnostics(_diag("plant_sim", {**plant_ok, topics.POSITION: 2}))  # one reader not yet matched
    reports.on_diagnostics(_diag("observer", {topics.ESTIMATE: 2, topics.FAULT_ESTIMATE: 2}))
    short = reports.short(nodes, want, needed)
    assert short == {"plant_sim": f"{topics.POSITION} 2/3"}
    reports.on_diagnostics(_diag("plant_sim", plant_ok))  # the latest report counts
    short = reports.short(nodes, want, needed)
    # Every writer reported is matched, but nobody has reported the other expected /eha topics yet.
    assert list(short) == ["(no publisher reported)"] and topics.COMMAND in short["(no publisher reported)"]
    assert topics.ESTIMATE not in short["(no publisher reported)"]
    everything = {t: needed.get(t, 1) for t in want if t.startswith("/eha/")}
    reports.on_diagnostics(_diag("observer", everything))
    assert reports.short(nodes, want, needed) == {}


def test_a_malformed_report_counts_as_none_and_does_not_stop_the_runner() -> None:
    reports = _MatchedReports()
    reports.on_diagnostics(_diag("observer", {topics.ESTIMATE: 2}))
    bad = DiagnosticArray(status=[DiagnosticStatus(name="observer: x", values=[KeyValue(key=KEY, value="junk")])])
    reports.on_diagnostics(bad)
    assert reports.short(("observer",), {topics.ESTIMATE}, {topics.ESTIMATE: 2}) == {"observer": "no diagnostics yet"}
