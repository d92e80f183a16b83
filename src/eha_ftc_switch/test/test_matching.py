"""Stamp matching of the switch inputs (lockstep and realtime), without ROS."""

from __future__ import annotations

import math

import pytest

from eha_ftc_switch.config import ClockMode, MatchConfig
from eha_ftc_switch.matching import MAX_PENDING, EstimateSample, Republish, Request, StampMatcher

MS = 1_000_000  # ns


def lockstep(timeout: float = 5.0, grace: float = 0.02) -> StampMatcher[str]:
    return StampMatcher(
        MatchConfig(ClockMode.LOCKSTEP, realtime_wait=0.002, lockstep_timeout=timeout, sensor_grace=grace)
    )


def realtime(wait: float = 0.002) -> StampMatcher[str]:
    return StampMatcher(MatchConfig(ClockMode.REALTIME, realtime_wait=wait, lockstep_timeout=5.0))


@pytest.mark.parametrize("order", ["sef", "esf", "fes", "sfe"])
def test_decided_once_all_three_inputs_of_a_stamp_are_in(order: str) -> None:
    m = lockstep()
    feed = {
        "s": lambda: m.add_sensor(3 * MS, 0.11, 0.0, "rod"),
        "e": lambda: m.add_estimate(3 * MS, EstimateSample(0.12, -0.5), 0.0),
        "f": lambda: m.add_fault(3 * MS, True, 0.0),
    }
    outs = [feed[c]() for c in order]
    assert outs[0] == [] and outs[1] == []
    (req,) = outs[2]
    assert req == Request(3 * MS, 0.11, EstimateSample(0.12, -0.5), 0.0, True, 0.0, True, "rod")


def test_duplicate_sensor_stamp_republishes_the_cached_output_only() -> None:
    m = lockstep()
    m.add_estimate(1 * MS, EstimateSample(0.2, None), 0.0)
    m.add_fault(1 * MS, False, 0.0)
    (req,) = m.add_sensor(1 * MS, 0.2, 0.0)
    m.record(req.stamp_ns, "feedback-1")
    assert m.add_sensor(1 * MS, 0.2, 0.1) == [Republish(1 * MS, "feedback-1")]
    assert m.add_estimate(1 * MS, EstimateSample(0.2, None), 0.1) == []  # observer re-publishing
    assert m.add_fault(1 * MS, False, 0.1) == []
    assert m.stats.duplicates == 1 and m.stats.decided == 1


def test_lockstep_waits_then_times_out_and_stops_waiting_for_a_dead_observer() -> None:
    m = lockstep(timeout=5.0)
    m.add_estimate(1 * MS, EstimateSample(0.1, 2.0), 0.0)
    m.add_fault(1 * MS, False, 0.0)
    m.add_sensor(1 * MS, 0.1, 0.0)
    assert m.add_sensor(2 * MS, 0.102, 10.0) == []  # observer output of stamp 2 not in yet
    assert m.poll(14.9) == []
    (req,) = m.poll(15.0)
    assert req.complete is False and req.sensor_position == 0.102
    assert req.estimate == EstimateSample(0.1, 2.0) and req.estimate_age == pytest.approx(0.001)
    assert req.fault_flag is False and req.fault_age == pytest.approx(0.001)
    assert m.lost == {"estimate", "fault"}
    # Later samples no longer wait for the lost inputs ...
    (req3,) = m.add_sensor(3 * MS, 0.104, 15.001)
    assert req3.stamp_ns == 3 * MS and req3.complete is False
    # ... until they are back: the estimate returns first, the fault message is still lost.
    m.add_estimate(4 * MS, EstimateSample(0.108, 2.0), 16.0)
    assert m.lost == {"fault"}
    (req4,) = m.add_sensor(4 * MS, 0.108, 16.0)
    assert req4.estimate == EstimateSample(0.108, 2.0) and req4.estimate_age == 0.0
    assert (req4.fault_flag, req4.fault_age) == (False, pytest.approx(0.003))
    m.add_fault(5 * MS, False, 17.0)
    assert m.lost == set()
    assert m.add_sensor(5 * MS, 0.11, 17.0) == []  # waits for the estimate of stamp 5 again


def test_lockstep_timeout_zero_waits_forever() -> None:
    m = lockstep(timeout=0.0)
    m.add_sensor(1 * MS, 0.1, 0.0)
    assert m.poll(1e9) == [] and m.pending_count == 1


def test_realtime_bounded_wait_uses_the_newest_older_estimate() -> None:
    m = realtime(wait=0.002)
    m.add_estimate(5 * MS, EstimateSample(0.3, 1.0), 0.0)
    m.add_fault(5 * MS, False, 0.0)
    m.add_sensor(5 * MS, 0.3, 0.0)
    assert m.add_sensor(6 * MS, 0.301, 1.0) == []
    assert m.poll(1.0019) == []
    (req,) = m.poll(1.002)
    assert (req.stamp_ns, req.complete, req.estimate_age) == (6 * MS, False, pytest.approx(0.001))


def test_decisions_stay_in_stamp_order() -> None:
    m = realtime(wait=1.0)
    m.add_sensor(1 * MS, 0.1, 0.0)  # never completed
    m.add_sensor(2 * MS, 0.2, 0.0)
    m.add_estimate(2 * MS, EstimateSample(0.2, None), 0.0)
    out = m.add_fault(2 * MS, False, 0.0)
    assert [(r.stamp_ns, r.complete) for r in out if isinstance(r, Request)] == [(1 * MS, False), (2 * MS, True)]
    assert out[0].estimate is None  # nothing observed at or before stamp 1


def test_silent_sensor_is_decided_with_a_missing_sensor() -> None:
    m = realtime()
    m.add_estimate(7 * MS, EstimateSample(0.4, None), 0.0)
    m.add_fault(7 * MS, True, 0.0)
    (req,) = m.poll(0.01)
    assert req.sensor_position is None and req.fault_flag is True and m.lost == set()  # sensor never "lost"
    # The next sample waits for its sensor again (realtime_wait here).
    m.add_estimate(8 * MS, EstimateSample(0.41, None), 0.02)
    assert m.add_fault(8 * MS, True, 0.02) == []
    (req8,) = m.poll(0.0225)
    assert req8.stamp_ns == 8 * MS


def test_lockstep_dropout_waits_only_the_sensor_grace() -> None:
    # The plant publishes nothing for a dropped-out sensor sample; the observer still answers the stamp.
    m = lockstep(timeout=5.0, grace=0.02)
    m.add_estimate(9 * MS, EstimateSample(0.5, 0.0), 100.0)
    assert m.add_fault(9 * MS, False, 100.005) == []
    assert m.poll(100.0249) == []
    (req,) = m.poll(100.025)  # 20 ms after the observer's second output, not 5 s
    assert req.sensor_position is None and req.estimate == EstimateSample(0.5, 0.0) and not req.complete
    # A sensor sample that comes after all is a duplicate of a decided stamp: re-publish, never re-decide.
    m.record(9 * MS, "fb9")
    assert m.add_sensor(9 * MS, 0.5, 100.03) == [Republish(9 * MS, "fb9")]


def test_nan_sensor_is_passed_through_for_the_switch_to_judge() -> None:
    m = lockstep()
    m.add_estimate(1 * MS, None, 0.0)
    m.add_fault(1 * MS, None, 0.0)
    (req,) = m.add_sensor(1 * MS, math.nan, 0.0)
    assert math.isnan(req.sensor_position) and req.estimate is None and req.fault_flag is None


def test_late_input_for_a_decided_stamp_is_counted_not_decided() -> None:
    m = realtime()
    m.add_sensor(2 * MS, 0.1, 0.0)
    m.poll(1.0)
    assert m.add_sensor(1 * MS, 0.0, 1.0) == []  # older than the last decision, never answered
    assert m.stats.late == 1


def test_pending_is_bounded() -> None:
    m = lockstep(timeout=0.0)
    out = []
    for k in range(MAX_PENDING + 5):
        out += m.add_sensor(k * MS, 0.0, 0.0)
    assert m.pending_count == MAX_PENDING
    assert [r.stamp_ns for r in out] == [k * MS for k in range(5)]
