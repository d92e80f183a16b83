"""A node's periodic work paced to absolute deadlines on the spinning thread (the ros2_control loop, in rclpy).

An executor timer wakes the thread once per period through the middleware's wait set: on this 2-core machine
that wake-up alone makes a 1 kHz ring miss tens of percent of its deadlines. `PacedLoop` instead runs `tick`
at t_k = t0 + k dt (system clock, the plant's stamp clock) from the thread that spins the executor:

    wait:   executor.spin_once(timeout) while more than the spin margin is left (timers, services, messages
            from other processes are served in that time; with `spin_min_s`, only while that much is left,
            or when the executor went unserved for MAX_STARVE_S), then poll the clock to t_k
            (eha_common.realtime);
    tick:   the plant's step and publish of sample k (plant_node.take_tick);
    after:  optional work that must follow the tick at once (the composed layout drains its in-process bus:
            the whole ring runs before the next deadline);
    background(max_s): optional work done in the waiting time in slices (the composed layout's recording),
            returns False when there is none; it never delays a tick beyond its slice.

After an overrun (a tick whose work ended past the next deadline) the passed deadlines are not repeated:
the next tick is the next deadline ahead, or with `run_late` (a loop whose ring runs in `after_tick`) the
latest deadline already passed, at once and less than a period late (eha_common.realtime.next_tick; the
plant's own tick catches skipped samples up and counts them as overruns). While late ticks run back to back
the executor is still served once every MAX_STARVE_S. Each second, and once
at the end, the loop publishes its timing on /diagnostics as status 'paced loop: <node>' (lateness of the
tick starts and period jitter of the starts, p50 / p99 / max in ms, and which real-time settings the OS
granted), so a bag of the run holds them.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

from eha_common import messages, topics
from eha_common.errors import ParameterError
from eha_common.realtime import (
    NS_PER_S,
    DeadlinePacer,
    LatenessStats,
    RealtimeSetup,
    next_tick,
    realtime_setup,
    restore_scheduling,
)

RCLError = _rclpy.RCLError
SPIN_MARGIN_S = 2e-4  # s polled before each deadline (a sleeping wake-up is 50-100 us late, more under load)
FIFO_PRIORITY = 80  # SCHED_FIFO priority of the loop thread where the OS allows it (below the kernel's threads)
SPIN_MIN_S = 3e-4  # s of wait at least for serving the executor, for a loop whose ring does not need it (_idle)
MAX_STARVE_S = 0.1  # s the executor may go unserved then while every period is too full for it
_REPORT_PERIOD_S = 1.0
_BACKGROUND_SLICE_S = 2e-4  # s of background work between two looks at the executor and the clock
LOOP_STATUS_PREFIX = "paced loop: "  # + node name; not "<node>: ...": readers pick a node's status by prefix


def loop_cpus() -> tuple[int, ...] | None:
    """A CPU to pin a loop thread to (`cpus=`): the last one this process may use, or None with a single CPU.
    Not the default: pinned, a SCHED_FIFO thread cannot borrow RT time from the other CPU and a saturated
    loop is throttled by the kernel (50 ms stalls at sched_rt_runtime_us = 950000, measured here)."""
    getaff = getattr(os, "sched_getaffinity", None)
    if getaff is None:
        return None
    cpus = sorted(getaff(0))
    return (cpus[-1],) if len(cpus) > 1 else None


class PacedLoop:
    """Runs `tick` at absolute deadlines on the calling thread while serving `executor` in between."""

    def __init__(
        self,
        executor: Any,
        node: Node,
        tick: Callable[[], object],
        period_ns: int,
        *,
        after_tick: Callable[[], object] | None = None,
        background: Callable[[float], bool] | None = None,
        spin_margin_s: float = SPIN_MARGIN_S,
        spin_min_s: float = 0.0,
        run_late: bool = False,
        fifo_priority: int | None = FIFO_PRIORITY,
        cpus: tuple[int, ...] | None = None,
    ) -> None:
        if not spin_min_s >= 0:
            raise ParameterError(f"spin_min_s must be >= 0 s, got {spin_min_s}")
        self.executor = executor
        self.node = node
        self.tick = tick
        self.after_tick = after_tick
        self.period_ns = int(period_ns)
        self.stats = LatenessStats(self.period_ns / NS_PER_S)
        self.background = background
        self.pacer = DeadlinePacer(spin_margin_s, idle=self._idle)
        self._fifo = fifo_priority
        self._cpus = cpus
        self.setup: RealtimeSetup | None = None
        self._pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.RELIABLE_QOS)
        self._window_from = 0
        self.publish_failures = 0
        self.spin_min_s = float(spin_min_s)
        self.run_late = bool(run_late)  # after an overrun: the latest passed deadline at once (next_tick)
        self._served = 0.0  # time.monotonic() of the last executor service inside the wait

    def _idle(self, timeout_s: float) -> None:
        """Waiting time: background work in short slices, and the executor served (one event).

        With `spin_min_s` > 0 (a loop whose ring does not need the executor: the composed layout's bus) the
        executor is served only when the wait leaves at least spin_min_s for it: a spin_once costs ~60 us even
        with nothing to do and runs a whole callback when there is an event (a /diagnostics report, a graph
        poll: up to ~1 ms), so late in the wait it makes the tick late. It is served anyway once MAX_STARVE_S
        has passed without (a loop busy every period still answers its timers and services, at a lower rate).
        With 0 (the default: a plant node whose command arrives through the executor) it is served whenever
        the loop waits."""
        now = time.monotonic()
        serve = timeout_s >= self.spin_min_s or now - self._served >= MAX_STARVE_S
        if self.background is not None and self.background(min(timeout_s, _BACKGROUND_SLICE_S)):
            if serve:
                self._served = now
                self.executor.spin_once(timeout_sec=0.0)
            return
        if not serve:
            time.sleep(timeout_s)
            return
        self._served = now
        self.executor.spin_once(timeout_sec=timeout_s)

    def prepare(self) -> RealtimeSetup:
        """Real-time set-up of the calling thread (collector frozen, SCHED_FIFO where allowed). Call it before the
        plant starts: gc.collect() takes tens of ms that would otherwise be the first ticks' lateness."""
        if self.setup is None:
            self.setup = realtime_setup(fifo_priority=self._fifo, cpus=self._cpus)
            log = self.node.get_logger()
            (log.warning if self.setup.refused else log.info)(f"paced loop: {self.setup.describe()}")
        return self.setup

    def run(self, t0_ns: int, first_k: int, done: Callable[[], bool]) -> dict[str, float]:
        """Tick at t0 + k dt for k = first_k, first_k + 1, ... until `done()`; returns the timing summary."""
        setup = self.prepare()
        clock = self.pacer.clock
        period = self.period_ns
        k = first_k
        next_report = time.monotonic() + _REPORT_PERIOD_S
        try:
            while not done():
                deadline = t0_ns + k * period
                if deadline <= clock() and time.monotonic() - self._served >= MAX_STARVE_S:
                    # Late ticks back to back (run_late, every one overran): no wait serves the executor;
                    # its timers and services still get one event every MAX_STARVE_S.
                    self._served = time.monotonic()
                    self.executor.spin_once(timeout_sec=0.0)
                start = self.pacer.wait_until(deadline)
                try:
                    self.tick()
                    if self.after_tick is not None:
                        self.after_tick()
                except RCLError as exc:
                    self._publish_failed(exc)
                end = clock()
                self.stats.add(deadline, start, end)
                k = next_tick(k, end, t0_ns, period, run_late=self.run_late)
                if time.monotonic() >= next_report:
                    next_report += _REPORT_PERIOD_S
                    self._report(final=False)
        finally:
            restore_scheduling(setup)
        self._report(final=True)
        return self.stats.summary()

    def _publish_failed(self, exc: Exception) -> None:
        """A publish inside the tick failed: a reliable reader that does not keep up (a recorder in a starved
        process) filled the writer's history and Fast DDS gave up waiting. That reader loses the message; the
        loop must not stop for it (the plant would stop stepping and the ring stall): counted, logged once."""
        self.publish_failures += 1
        if self.publish_failures == 1:
            self.node.get_logger().error(
                f"paced loop: a publish failed ({exc}); a reader does not keep up and misses messages; the loop "
                "goes on (further failures counted: publish_failures on /diagnostics)"
            )

    def _report(self, final: bool) -> None:
        s = self.stats.summary() if final else self._window()
        status = DiagnosticStatus(name=f"{LOOP_STATUS_PREFIX}{self.node.get_name()}", hardware_id="eha")
        status.level = DiagnosticStatus.OK
        status.message = "finished" if final else "running"
        values = {"scope": "run" if final else "last second", **{k: f"{v:.4f}" for k, v in s.items()}}
        values["setup"] = self.setup.describe() if self.setup is not None else ""
        values["publish_failures"] = str(self.publish_failures)
        status.values = messages.key_values(values)
        arr = DiagnosticArray(status=[status])
        now = time.time_ns()
        arr.header.stamp.sec, arr.header.stamp.nanosec = divmod(now, NS_PER_S)
        self._pub.publish(arr)

    def _window(self) -> dict[str, float]:
        """Statistics of the ticks since the last report (~1000 values: cheap inside the loop)."""
        n = self.stats.count
        out = self.stats.summary(since=self._window_from)
        self._window_from = n
        return out
