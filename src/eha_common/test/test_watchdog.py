"""Watchdog and StreamMonitor (eha_common.watchdog), driven with hand-made times."""

from __future__ import annotations

import math

import pytest

from eha_common.watchdog import StreamMonitor, Watchdog


def test_trips_once_after_the_timeout_and_latches_until_rearmed() -> None:
    dog = Watchdog(0.05)
    assert not dog.check(100.0)  # not armed: never trips
    dog.arm(1.0)
    dog.feed(1.25)
    assert not dog.check(1.2999)  # 49.9 ms since the feed
    assert dog.check(1.3001)  # 50.1 ms: trips
    assert dog.tripped and dog.trips == 1
    assert dog.trip_delay == pytest.approx(0.0501)
    assert not dog.check(2.0)  # latched: reported once
    dog.feed(2.0)  # a feed alone does not clear the trip
    assert dog.tripped
    dog.rearm(2.0)
    assert not dog.tripped and not dog.check(2.05)
    assert dog.check(2.2) and dog.trips == 2
    assert dog.trip_delay == pytest.approx(0.2) and dog.max_trip_delay == pytest.approx(0.2)


def test_arming_counts_as_the_first_feed() -> None:
    dog = Watchdog(0.1)
    dog.arm(5.0)
    assert dog.age(5.05) == pytest.approx(0.05)
    assert not dog.check(5.1) and dog.check(5.1001)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_timeout_must_be_positive_and_finite(bad: float) -> None:
    with pytest.raises(ValueError, match="watchdog timeout"):
        Watchdog(bad)


def test_stream_monitor_lists_silent_streams_and_counts_each_stop_once() -> None:
    mon = StreamMonitor(("a", "b"), 0.5, start=0.0)
    assert mon.silent(0.4) == []
    mon.seen("a", 0.4)
    assert mon.silent(0.6) == ["b"]  # b never sent: silent from start + timeout
    assert mon.silent(0.7) == ["b"] and mon.stops == 1  # the same silence is not counted again
    assert mon.silent(1.0) == ["a", "b"] and mon.stops == 2
    mon.seen("a", 1.0)
    mon.seen("b", 1.0)
    assert mon.silent(1.2) == [] and mon.stops == 2
    assert mon.silent(1.6) == ["a", "b"] and mon.stops == 4
