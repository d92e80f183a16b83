"""Deadline pacing for a 1 kHz loop in CPython: absolute deadlines, lateness statistics, OS real-time set-up.

ROS-free. The ros2_control way (ros-controls/ros2_control PR 275) of running a control loop: its own thread,
paced to ABSOLUTE deadlines t_k = t0 + k dt (never "sleep dt after the last tick", which accumulates
every wake-up delay), instead of executor timers. In CPython:

    DeadlinePacer.wait_until(t_k, idle)   calls `idle(timeout_s)` (e.g. an executor's spin_once) while more
                                          than `spin_margin` is left, then busy-waits the rest: a sleeping
                                          wake-up costs 50-100 us (more on a loaded machine), a poll does not.
    next_tick(k, end, t0, dt, run_late)   the deadline index of the tick after tick k ended at `end`: k + 1,
                                          or after an overrun the latest deadline already passed (run_late:
                                          at once) or the next one ahead (the passed ones skipped).
    LatenessStats                         lateness l_k = (actual start of tick k) - t_k >= 0 [s] and period
                                          jitter |(s_k - s_{k-1}) - dt| [s] of the actual starts s_k; p50/p99/max.
    realtime_setup(...)                   gc.freeze + gc.disable (no collector pause inside a cycle),
                                          CPU affinity and SCHED_FIFO where the OS allows; every step that is
                                          refused is reported, never raised (the loop still runs, only less
                                          protected), see RealtimeSetup.

Clocks: times are int ns of `clock` (time.time_ns by default: the ROS system clock the plant stamps with).
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from eha_common.errors import ParameterError

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class RealtimeSetup:
    """What `realtime_setup` managed to apply (and why not, where refused)."""

    gc_frozen: bool
    cpus: tuple[int, ...] | None  # affinity applied, None = unchanged
    fifo_priority: int | None  # SCHED_FIFO priority applied, None = normal scheduling
    refused: tuple[str, ...] = field(default=())  # human-readable reasons of the steps the OS refused

    def describe(self) -> str:
        parts = [
            "gc frozen+disabled" if self.gc_frozen else "gc on",
            f"cpus {list(self.cpus)}" if self.cpus is not None else "cpus unchanged",
            f"SCHED_FIFO {self.fifo_priority}" if self.fifo_priority is not None else "normal scheduling",
        ]
        return ", ".join(parts) + (f" (refused: {'; '.join(self.refused)})" if self.refused else "")


def realtime_setup(
    *, freeze_gc: bool = True, cpus: tuple[int, ...] | None = None, fifo_priority: int | None = None
) -> RealtimeSetup:
    """Prepare the calling thread for a paced loop. Each step is optional and falls back cleanly.

    freeze_gc      gc.freeze() (what exists now is never scanned again) then gc.disable(): the cyclic collector
                   cannot pause a cycle; reference counting still frees everything acyclic. `restore_gc`
                   re-enables it after the loop.
    cpus           os.sched_setaffinity of this thread (Linux); refused/unsupported -> unchanged.
    fifo_priority  SCHED_FIFO at this priority (1..99) for this thread; without the privilege (EPERM) or on
                   another OS -> normal scheduling. The kernel's RT throttling (sched_rt_runtime_us) still
                   leaves other processes some CPU, so a busy-wait cannot lock the machine.
    """
    refused: list[str] = []
    if fifo_priority is not None and not 1 <= fifo_priority <= 99:
        raise ParameterError(f"fifo_priority must be in 1..99, got {fifo_priority}")
    if freeze_gc:
        gc.collect()
        gc.freeze()
        gc.disable()
    applied_cpus: tuple[int, ...] | None = None
    if cpus is not None:
        setaff = getattr(os, "sched_setaffinity", None)
        if setaff is None:
            refused.append("CPU affinity: not supported on this OS")
        else:
            try:
                setaff(0, set(cpus))
                applied_cpus = tuple(sorted(cpus))
            except (OSError, ValueError) as exc:
                refused.append(f"CPU affinity {list(cpus)}: {exc}")
    applied_prio: int | None = None
    if fifo_priority is not None:
        setsched = getattr(os, "sched_setscheduler", None)
        if setsched is None:
            refused.append("SCHED_FIFO: not supported on this OS")
        else:
            try:
                setsched(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
                applied_prio = fifo_priority
            except (OSError, ValueError) as exc:
                refused.append(f"SCHED_FIFO {fifo_priority}: {exc}")
    return RealtimeSetup(freeze_gc, applied_cpus, applied_prio, tuple(refused))


def restore_scheduling(setup: RealtimeSetup) -> None:
    """Undo `realtime_setup` for the calling thread: normal scheduling, collector on (affinity stays)."""
    if setup.fifo_priority is not None:
        # Refused: the thread is ending anyway; normal scheduling is only a courtesy to what runs after it.
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    if setup.gc_frozen:
        gc.enable()
        gc.unfreeze()


def next_tick(k: int, end_ns: int, t0_ns: int, period_ns: int, *, run_late: bool) -> int:
    """Deadline index of the tick after tick k (deadline t0 + k dt) whose work ended at `end_ns`.

    k + 1 while the loop keeps up. After an overrun (the work ended past deadline k + 1):

    run_late=True   the tick of the LATEST deadline already passed, floor((end - t0) / dt), runs at once,
                    less than a period late; older passed deadlines are skipped. For a loop whose whole ring
                    runs inside its tick (the composed layout): the late tick has its command, so a 1.1 ms
                    tick costs 0.1 ms of lateness instead of a sample.
    run_late=False  the next deadline still ahead, floor((end - t0) / dt) + 1: every passed deadline is
                    skipped. For a loop whose command comes back through the executor (the plant in its own
                    process): a late tick could not have it yet, and the skipped period is the waiting time in
                    which it arrives.

    ros2_control's controller manager has the same choice (`overruns.manage`: true skips to the next
    deadline ahead, false runs every missed iteration back to back).

    >>> [next_tick(4, end, 0, 1_000_000, run_late=True) for end in (4_900_000, 5_100_000, 7_300_000)]
    [5, 5, 7]
    >>> [next_tick(4, end, 0, 1_000_000, run_late=False) for end in (4_900_000, 5_100_000, 7_300_000)]
    [5, 6, 8]
    """
    return max(k + 1, (end_ns - t0_ns) // period_ns + (0 if run_late else 1))


class LatenessStats:
    """Lateness of each tick's start against its deadline, and the period jitter of the starts (both in s).

    Stores up to `capacity` ticks (a 60 s run at 1 kHz: 60 000) in preallocated arrays: no allocation per tick.
    Lateness l_k = s_k - t_k; period jitter j_k = |(s_k - s_{k-1}) - dt| for consecutive ticks; work w_k =
    (end of tick k's work) - s_k, the loop's own time per cycle.
    """

    def __init__(self, dt_s: float, capacity: int = 600_000) -> None:
        if not dt_s > 0:
            raise ParameterError(f"dt must be positive, got {dt_s}")
        self.dt_ns = round(dt_s * NS_PER_S)
        self._starts = np.zeros(capacity, dtype=np.int64)
        self._late = np.zeros(capacity, dtype=np.int64)
        self._work = np.zeros(capacity, dtype=np.int64)
        self._n = 0
        self.dropped = 0  # ticks beyond the capacity (not in the statistics)

    @property
    def count(self) -> int:
        return self._n

    def add(self, deadline_ns: int, start_ns: int, end_ns: int | None = None) -> None:
        """One tick: its deadline, when it started and (optionally) when its work ended."""
        if self._n >= self._starts.size:
            self.dropped += 1
            return
        self._starts[self._n] = start_ns
        self._late[self._n] = start_ns - deadline_ns
        self._work[self._n] = 0 if end_ns is None else end_ns - start_ns
        self._n += 1

    def summary(self, since: int = 0) -> dict[str, float]:
        """p50 / p99 / max of lateness, period jitter and work over the ticks from index `since` on, in ms
        (NaN without data)."""
        n = self._n
        lo = min(max(since, 0), n)
        out: dict[str, float] = {"ticks": float(n - lo)}
        late = self._late[lo:n] / 1e6
        jit = np.abs(np.diff(self._starts[lo:n]) - self.dt_ns) / 1e6 if n - lo > 1 else np.zeros(0)
        work = self._work[lo:n] / 1e6
        for name, arr in (("lateness", late), ("jitter", jit), ("work", work)):
            for label, q in (("p50", 50.0), ("p99", 99.0)):
                out[f"{name}_{label}_ms"] = float(np.percentile(arr, q)) if arr.size else math.nan
            out[f"{name}_max_ms"] = float(arr.max()) if arr.size else math.nan
        return out


class DeadlinePacer:
    """Waits for absolute deadlines: coarse waiting in `idle`, the last `spin_margin` s busy-polled.

    `idle(timeout_s)` is called repeatedly while more than `spin_margin` remains (it should return after at
    most timeout_s: an executor's spin_once(timeout_sec) handling timers, services and foreign messages in
    the meantime); then the clock is polled until the deadline. With idle=None time.sleep is used.
    """

    def __init__(
        self,
        spin_margin_s: float = 3e-4,
        clock: Callable[[], int] = time.time_ns,
        idle: Callable[[float], object] | None = None,
    ) -> None:
        if not spin_margin_s >= 0:
            raise ParameterError(f"spin margin must be >= 0 s, got {spin_margin_s}")
        self.margin_ns = round(spin_margin_s * NS_PER_S)
        self.clock = clock
        self.idle: Callable[[float], object] = idle if idle is not None else time.sleep

    def wait_until(self, deadline_ns: int) -> int:
        """Return at (or after) `deadline_ns`; returns the clock reading on return."""
        clock = self.clock
        margin = self.margin_ns
        now = clock()
        while deadline_ns - now > margin:
            self.idle((deadline_ns - now - margin) / NS_PER_S)
            now = clock()
        while now < deadline_ns:  # poll: no wake-up latency in the last stretch
            now = clock()
        return now
