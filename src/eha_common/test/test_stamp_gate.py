"""Stamp discipline (ROS-free): hand-derived cases of every rule of eha_common.stamp_gate."""

from __future__ import annotations

import pytest

from eha_common.errors import ParameterError
from eha_common.sources import expected_sources, qualified
from eha_common.stamp_gate import StampGate, StampRules, Verdict, stamp_ns

MS = 1_000_000


def lockstep(tolerance_s: float = 0.5) -> StampGate:
    return StampGate(StampRules.from_seconds(1e-3, True, tolerance_s))


def test_module_example_lockstep() -> None:
    g = lockstep()
    assert g.check("a", 0) is Verdict.OK
    assert g.check("a", 1 * MS) is Verdict.OK
    assert g.check("a", 0) is Verdict.OLD  # older than the last accepted on "a"
    assert g.check("a", 1 * MS) is Verdict.OK  # equal: a re-publish passes
    assert g.check("b", 502 * MS) is Verdict.OK  # expected 2 ms, 500 ms ahead = the tolerance
    assert g.check("a", 1003 * MS + 1) is Verdict.OFF_GRID
    assert g.check("a", 1004 * MS) is Verdict.AHEAD  # expected 503 ms: 501 ms ahead
    assert g.check("a", 1003 * MS) is Verdict.OK  # exactly 500 ms past 502 ms + dt
    assert g.last == {"a": 1003 * MS, "b": 502 * MS}
    assert g.dropped("a") == 3 and g.dropped("b") == 0 and g.dropped() == 3
    assert g.summary() == "a:old=1,a:off_grid=1,a:ahead=1"


def test_a_dropped_stamp_changes_nothing() -> None:
    g = lockstep()
    g.check("x", 5 * MS)
    g.check("x", 10**14)  # 1e5 s in the future: dropped, the ring time stays at 5 ms
    assert g.ring_ns == 5 * MS and g.last["x"] == 5 * MS
    assert g.check("x", 6 * MS) is Verdict.OK


def test_invalid_stamps() -> None:
    assert stamp_ns(1, 5) == 1_000_000_005
    assert stamp_ns(-1, 0) is None and stamp_ns(0, 1_000_000_000) is None
    g = lockstep()
    assert g.check("x", None) is Verdict.INVALID and g.check("x", -MS) is Verdict.INVALID
    assert g.ring_ns is None


def test_realtime_expected_stamp_follows_the_receivers_clock() -> None:
    g = StampGate(StampRules.from_seconds(1e-3, False, 0.1))
    t0 = 1_797_000_000 * 10**9
    assert g.check("s", t0 + 7, now_ns=50) is Verdict.OK  # anchor: any first stamp, off-grid allowed in realtime
    # 2 s of receiver time later the expected stamp is t0 + 2 s + 1 ms; 100 ms more is still within tolerance
    assert g.check("s", t0 + 7 + 2_101 * MS, now_ns=50 + 2000 * MS) is Verdict.OK
    assert g.check("s", t0 + 7 + 2_204 * MS, now_ns=50 + 2001 * MS) is Verdict.AHEAD  # expected +2103 ms: 101 ms ahead
    assert g.check("s", t0, now_ns=50 + 2001 * MS) is Verdict.OLD


def test_a_horizon_drops_stamps_the_receiver_knows_cannot_exist() -> None:
    # The plant's commands: it published samples up to 5 ms, so a command stamped 6 ms (inside the 0.5 s
    # tolerance) answers nothing; without the horizon it would be accepted and hide the real 5 ms answer.
    g = lockstep()
    assert g.check("c", 4 * MS) is Verdict.OK
    g.bound("c", 5 * MS)
    assert g.check("c", 6 * MS) is Verdict.AHEAD and g.check("c", 8 * MS) is Verdict.AHEAD
    assert g.last["c"] == 4 * MS and g.ring_ns == 4 * MS  # nothing moved
    assert g.check("c", 5 * MS) is Verdict.OK  # the real answer still gets through
    assert g.check("other", 400 * MS) is Verdict.OK  # other streams keep the tolerance
    g.reset()
    assert g.horizon == {"c": 5 * MS}  # the receiver's knowledge survives a change of publisher
    assert g.check("c", 6 * MS) is Verdict.AHEAD
    assert g.summary() == "c:ahead=3"


def test_reset_re_anchors() -> None:
    g = lockstep()
    g.check("x", 9000 * MS)
    g.reset()
    assert g.check("x", 0) is Verdict.OK and g.resets == 1


def test_rules_are_checked() -> None:
    with pytest.raises(ValueError, match="dt_ns"):
        StampRules(0, True, 1)
    with pytest.raises(ValueError, match="tolerance_ns"):
        StampRules(MS, True, 0)


def test_expected_sources_from_parameters() -> None:
    values = {"sources.plant": "lab/driver", "sources.controller": "controller"}
    out = expected_sources(values, ("/eha/sensors/position", "/eha/command", "/eha/controller/reference"))
    assert out == {"/eha/sensors/position": "/lab/driver", "/eha/command": "/controller"}
    assert qualified("/a/b") == "/a/b"
    with pytest.raises(ParameterError, match=r"sources\.plant"):
        expected_sources({"sources.plant": "bad name!"}, ("/eha/sensors/p1",))
