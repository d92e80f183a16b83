"""PacedLoop on a real executor (private Context): every deadline ticks once, in order, the final timing report
reaches /diagnostics under 'paced loop: <node>', and a refused publish does not stop the loop. No timing is
asserted on the real clock; the overrun rule is checked on a fake one."""

from __future__ import annotations

import itertools
from typing import Any

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray

from eha_common import testing, topics
from eha_common.errors import ParameterError
from eha_common.paced_loop import LOOP_STATUS_PREFIX, PacedLoop, RCLError

pytestmark = pytest.mark.ros

PERIOD_NS = 1_000_000


def test_ticks_follow_absolute_deadlines_and_report(ctx) -> None:  # type: ignore[no-untyped-def]
    node = rclpy.create_node("looped", context=ctx)
    peer = rclpy.create_node("listener", context=ctx)
    got: list[Any] = []
    peer.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, got.append, topics.RELIABLE_QOS)
    exe = testing.make_executor(ctx)
    exe.add_node(node)
    exe.add_node(peer)
    ticks: list[int] = []
    after: list[int] = []
    fails = [0]

    def tick() -> None:
        ticks.append(loop.pacer.clock())
        if len(ticks) == 3 and not fails[0]:
            fails[0] = 1
            raise RCLError("cannot publish data (test)")  # what Fast DDS raises for a reader that lags

    loop = PacedLoop(exe, node, tick, PERIOD_NS, after_tick=lambda: after.append(len(ticks)), fifo_priority=None)
    loop.prepare()
    t0 = loop.pacer.clock() + 5 * PERIOD_NS
    summary = loop.run(t0, 1, lambda: len(ticks) >= 40)
    assert len(ticks) == 40 and loop.stats.count == 40
    assert all(b > a for a, b in itertools.pairwise(ticks))  # one tick per deadline, in order
    assert ticks[0] >= t0 + PERIOD_NS  # never before its deadline (k = 1 first)
    assert loop.publish_failures == 1 and 3 not in after  # the failing tick skipped its after-work only
    assert summary["ticks"] == 40 and summary["lateness_p50_ms"] >= 0.0
    assert testing.spin_until(exe, lambda: any(s.name == LOOP_STATUS_PREFIX + "looped" for m in got for s in m.status))
    final = [s for m in got for s in m.status if s.name == LOOP_STATUS_PREFIX + "looped" and s.message == "finished"]
    kv = {v.key: v.value for v in final[-1].values}
    assert kv["scope"] == "run" and float(kv["ticks"]) == 40 and kv["publish_failures"] == "1"
    assert "normal scheduling" in kv["setup"]  # fifo_priority=None: not asked for
    node.destroy_node()
    peer.destroy_node()


class _CountingExecutor:
    """Records the timeouts of spin_once (the executor PacedLoop serves while waiting)."""

    def __init__(self) -> None:
        self.spins: list[float] = []

    def spin_once(self, timeout_sec: float) -> None:
        self.spins.append(timeout_sec)


def test_with_spin_min_the_wait_serves_the_executor_only_with_room_for_it_or_when_it_starved(ctx, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from eha_common import paced_loop

    node = rclpy.create_node("idle_rule", context=ctx)
    exe = _CountingExecutor()
    background: list[float] = []
    loop = PacedLoop(
        exe,
        node,
        lambda: None,
        PERIOD_NS,
        background=lambda s: background.append(s) or False,
        spin_min_s=paced_loop.SPIN_MIN_S,
    )
    now = [100.0]
    monkeypatch.setattr(paced_loop.time, "monotonic", lambda: now[0])
    monkeypatch.setattr(paced_loop.time, "sleep", lambda s: None)
    short = paced_loop.SPIN_MIN_S / 2
    loop._idle(0.5e-3)  # room: served with the whole wait as its timeout
    assert exe.spins == [0.5e-3]
    for _ in range(5):  # short waits within MAX_STARVE_S of the last service: not served
        now[0] += paced_loop.MAX_STARVE_S / 10
        loop._idle(short)
    assert exe.spins == [0.5e-3]
    now[0] += paced_loop.MAX_STARVE_S  # starved: a short wait serves it too
    loop._idle(short)
    assert exe.spins == [0.5e-3, short]
    loop._idle(short)  # and the starvation clock restarted
    assert exe.spins == [0.5e-3, short]
    first = min(0.5e-3, paced_loop._BACKGROUND_SLICE_S)  # a background slice is at most _BACKGROUND_SLICE_S
    assert background == [first] + [short] * 7  # background work is offered in every wait, short or not
    default = PacedLoop(exe, node, lambda: None, PERIOD_NS)  # spin_min_s 0: the executor in every wait
    exe.spins.clear()
    default._idle(short)
    default._idle(short)
    assert exe.spins == [short, short]
    with pytest.raises(ParameterError, match="spin_min_s"):
        PacedLoop(exe, node, lambda: None, PERIOD_NS, spin_min_s=-1.0)
    node.destroy_node()


class _FakeClock:
    """ns clock advanced only by the loop's waits (`sleep`) and by the ticks' work."""

    def __init__(self) -> None:
        self.t = 0

    def __call__(self) -> int:
        return self.t

    def sleep(self, timeout_s: float) -> None:
        self.t += max(1, round(timeout_s * 1e9))


@pytest.mark.parametrize(
    ("run_late", "expected_ms"),
    [
        # deadline 1: 0.3 ms of work; 2: 1.2 ms (ends at 3.2 ms); 4: 2.5 ms (ends at 6.5 ms)
        (True, [1.0, 2.0, 3.2, 4.0, 6.5, 7.0]),  # 3 at once, 0.2 ms late; 5 skipped, 6 at once 0.5 ms late
        (False, [1.0, 2.0, 4.0, 5.0, 8.0, 9.0]),  # 3 skipped, 4 on time; 6, 7 skipped after the tick of 5
    ],
)
def test_after_an_overrun_the_loop_runs_late_or_skips_to_the_next_deadline(ctx, run_late, expected_ms) -> None:  # type: ignore[no-untyped-def]
    from eha_common.realtime import DeadlinePacer

    node = rclpy.create_node("overrun_rule", context=ctx)
    clock = _FakeClock()
    work_ms = [0.3, 1.2, 0.3, 2.5, 0.3, 0.3]  # tick work, by tick
    starts: list[int] = []

    def tick() -> None:
        starts.append(clock())
        clock.t += round(work_ms[len(starts) - 1] * 1e6)

    exe = _CountingExecutor()
    loop = PacedLoop(exe, node, tick, PERIOD_NS, run_late=run_late, fifo_priority=None)
    loop.pacer = DeadlinePacer(0.0, clock=clock, idle=clock.sleep)
    loop.prepare()
    loop.run(0, 1, lambda: len(starts) >= len(work_ms))
    assert [t / 1e6 for t in starts] == pytest.approx(expected_ms)
    assert loop.stats.summary()["ticks"] == 6
    # A late tick has had no wait: the executor is served before it once MAX_STARVE_S passed without (the
    # first late tick here; the second comes within 0.1 s of real time). Skipping, every tick has its wait.
    assert exe.spins == ([0.0] if run_late else [])
    node.destroy_node()
