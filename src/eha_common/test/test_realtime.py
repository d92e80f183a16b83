"""eha_common.realtime: lateness / jitter statistics against hand-computed values, the pacer on a fake clock,
and the real-time set-up's clean fallbacks (no timing is asserted)."""

from __future__ import annotations

import gc
import math

import numpy as np
import pytest

from eha_common.errors import ParameterError
from eha_common.realtime import DeadlinePacer, LatenessStats, next_tick, realtime_setup, restore_scheduling

MS = 1_000_000


def test_stats_match_hand_computed_values() -> None:
    st = LatenessStats(1e-3, capacity=10)
    # deadlines t_k = k ms; starts late by 0, 0.2, 0, 0.5 ms; work 0.1, 0.3, 0.2, 0.4 ms
    late = [0, 200_000, 0, 500_000]
    work = [100_000, 300_000, 200_000, 400_000]
    for k, (lk, wk) in enumerate(zip(late, work, strict=True)):
        st.add(k * MS, k * MS + lk, k * MS + lk + wk)
    s = st.summary()
    # periods s_k - s_{k-1}: 1.2, 0.8, 1.5 ms -> jitter 0.2, 0.2, 0.5 ms
    assert s["ticks"] == 4
    assert s["jitter_max_ms"] == pytest.approx(0.5)
    assert s["jitter_p50_ms"] == pytest.approx(0.2)
    assert s["jitter_p99_ms"] == pytest.approx(float(np.percentile([0.2, 0.2, 0.5], 99)))
    assert s["lateness_max_ms"] == pytest.approx(0.5)
    assert s["lateness_p50_ms"] == pytest.approx(0.1)  # median of 0, 0, 0.2, 0.5
    assert s["work_max_ms"] == pytest.approx(0.4)
    # window from tick 2 on: one period (1.5 ms) -> jitter 0.5 ms; lateness 0 and 0.5 ms
    w = st.summary(since=2)
    assert (w["ticks"], w["jitter_max_ms"], w["lateness_max_ms"]) == (2, pytest.approx(0.5), pytest.approx(0.5))


def test_stats_capacity_and_empty() -> None:
    st = LatenessStats(1e-3, capacity=2)
    assert math.isnan(st.summary()["jitter_p99_ms"])
    for k in range(5):
        st.add(k * MS, k * MS)
    assert st.count == 2 and st.dropped == 3
    with pytest.raises(ParameterError, match="dt"):
        LatenessStats(0.0)


class FakeClock:
    """A clock that advances only when the pacer waits (idle) or reads it (1 us per poll)."""

    def __init__(self) -> None:
        self.t = 0
        self.idles: list[float] = []

    def __call__(self) -> int:
        self.t += 1_000
        return self.t

    def idle(self, timeout_s: float) -> None:
        self.idles.append(timeout_s)
        self.t += int(timeout_s * 1e9)


def test_pacer_waits_coarsely_then_polls_to_the_deadline() -> None:
    clock = FakeClock()
    pacer = DeadlinePacer(spin_margin_s=2e-4, clock=clock, idle=clock.idle)
    now = pacer.wait_until(1 * MS)
    assert now >= 1 * MS  # never early
    assert now - 1 * MS <= 1_000  # the last stretch is polled: at most one poll step late
    # one coarse wait of (deadline - now - margin) = 1 ms - 1 us - 0.2 ms
    assert clock.idles == [pytest.approx((1 * MS - 1_000 - 200_000) / 1e9)]
    clock.idles.clear()
    assert pacer.wait_until(now - 5) == now + 1_000  # a deadline in the past returns at once
    assert clock.idles == []
    with pytest.raises(ParameterError, match="margin"):
        DeadlinePacer(spin_margin_s=-1.0)


@pytest.mark.parametrize(
    ("end_ms", "run_late", "skip"),
    [
        (4.3, 5, 5),  # kept up: the next deadline either way
        (5.0, 5, 6),  # ended exactly at the next deadline: it runs now, on time / it is passed: skipped
        (5.1, 5, 6),  # overran by 0.1 ms: deadline 5 runs at once, 0.1 ms late / skipped, 6 waited for
        (5.99, 5, 6),
        (6.0, 6, 7),  # two deadlines passed: 5 skipped, 6 runs at once (on time) / both skipped
        (7.3, 7, 8),  # 5 and 6 skipped, 7 runs 0.3 ms late / 5, 6, 7 skipped
    ],
)
def test_next_tick_after_an_overrun(end_ms: float, run_late: int, skip: int) -> None:
    # tick k = 4 of a loop with t0 = 3 ms, dt = 1 ms: deadline 4 is at 7 ms
    t0 = 3 * MS
    end = t0 + round(end_ms * MS)
    assert next_tick(4, end, t0, MS, run_late=True) == run_late
    assert next_tick(4, end, t0, MS, run_late=False) == skip


def test_setup_falls_back_cleanly_and_restores_gc() -> None:
    with pytest.raises(ParameterError, match=r"1\.\.99"):
        realtime_setup(fifo_priority=0)
    was_enabled = gc.isenabled()
    setup = realtime_setup(cpus=(10_000,))  # no such CPU: refused, reported, not raised
    try:
        assert setup.cpus is None
        assert any("affinity" in r for r in setup.refused)
        assert setup.gc_frozen and not gc.isenabled()
        assert "refused" in setup.describe()
    finally:
        restore_scheduling(setup)
    assert gc.isenabled() == (was_enabled or setup.gc_frozen)
