"""What this machine allows a 1 kHz Python loop of a given work per tick: the CPU's own noise, no ROS at all.

The composed realtime loop misses a deadline when one tick's work (the plant's step and the ring of the four
nodes, ~0.5 ms of Python) runs late past the next period. Part of what makes it late is not the loop's:
on a shared or virtualised machine the same fixed work takes 2-3x longer now and then (another tenant on
the core's sibling, the hypervisor, the kernel's memory scanning). This probe measures that alone:

    a fixed chunk of pure-Python arithmetic, calibrated to `work_s` (median) on this machine, is run at
    absolute deadlines t0 + k dt on the same pacing as the plant's loop (eha_common.realtime: SCHED_FIFO
    where allowed, collector frozen, the last 0.2 ms polled); after an overrun the latest passed deadline
    runs at once and older ones are skipped (eha_common.realtime.next_tick, as the composed layout's
    PacedLoop): the skipped deadlines are the probe's missed share.

    python -m eha_bringup.bench.cpu_noise --work-ms 0.47 --duration 20     # one JSON line

`eha bench graph` runs it with the composed realtime run's measured work per tick, so the missed share of
the real loop can be read against what a loop of the same work and no messaging misses in the same run.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence

import numpy as np

from eha_common.errors import ParameterError
from eha_common.realtime import NS_PER_S, DeadlinePacer, next_tick, realtime_setup, restore_scheduling

_CALIBRATION_REPS = 300


def _chunk(n: int) -> float:
    """n iterations of interpreted float arithmetic (the loop's kind of work: bytecode, small objects)."""
    s = 0.0
    for i in range(n):
        s += i * 0.5
    return s


def _median_chunk_s(n: int, reps: int) -> float:
    ds = np.empty(reps)
    for r in range(reps):
        t = time.perf_counter_ns()
        _chunk(n)
        ds[r] = (time.perf_counter_ns() - t) / NS_PER_S
    return float(np.median(ds))


def calibrate(work_s: float, reps: int = _CALIBRATION_REPS) -> int:
    """Iterations of `_chunk` whose median duration is `work_s` here (two refinements from a first guess)."""
    if not work_s > 0:
        raise ParameterError(f"work per tick must be > 0 s, got {work_s}")
    n = 1000
    for _ in range(3):
        n = max(1, round(n * work_s / _median_chunk_s(n, reps // 3)))
    return n


def probe(work_s: float, duration_s: float, period_s: float = 1e-3) -> dict[str, float]:
    """Run the calibrated chunk once per period for `duration_s`; the timing summary (times in ms).

    missed_share       deadlines never started (skipped after an overrun: realtime.next_tick) / deadlines
    slow_share         ticks whose work took more than twice the median
    work_p50_ms, work_p99_ms, work_max_ms, lateness_p99_ms
    """
    if not period_s > 0 or not duration_s > 0:
        raise ParameterError(f"period and duration must be > 0 s, got {period_s}, {duration_s}")
    n = calibrate(work_s)
    period = round(period_s * NS_PER_S)
    deadlines = max(1, round(duration_s / period_s))
    work = np.zeros(deadlines, dtype=np.int64)
    late = np.zeros(deadlines, dtype=np.int64)
    pacer = DeadlinePacer(2e-4, clock=time.perf_counter_ns)
    setup = realtime_setup(fifo_priority=80)
    ticks = 0
    try:
        t0 = time.perf_counter_ns() + period
        k = 0
        while k < deadlines:
            deadline = t0 + k * period
            start = pacer.wait_until(deadline)
            _chunk(n)
            end = time.perf_counter_ns()
            work[ticks] = end - start
            late[ticks] = start - deadline
            ticks += 1
            k = next_tick(k, end, t0, period, run_late=True)
    finally:
        restore_scheduling(setup)
    w = work[:ticks] / 1e6
    med = float(np.median(w))
    return {
        "work_target_ms": work_s * 1e3,
        "work_p50_ms": med,
        "work_p99_ms": float(np.percentile(w, 99)),
        "work_max_ms": float(w.max()),
        "lateness_p99_ms": float(np.percentile(late[:ticks] / 1e6, 99)),
        "slow_share": float(np.mean(w > 2.0 * med)),
        "missed_share": (deadlines - ticks) / deadlines,
        "fifo": 1.0 if setup.fifo_priority is not None else 0.0,
    }


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m eha_bringup.bench.cpu_noise", description=__doc__.split("\n")[0])
    p.add_argument("--work-ms", type=float, default=0.47, help="work per tick in ms (median; default 0.47)")
    p.add_argument("--duration", type=float, default=20.0, help="s of ticks at 1 kHz (default 20)")
    a = p.parse_args(argv)
    if not (math.isfinite(a.work_ms) and 0 < a.work_ms < 1.0):
        p.error(f"--work-ms must be in (0, 1) ms (the period), got {a.work_ms}")
    try:
        out = probe(a.work_ms / 1e3, a.duration)
    except ParameterError as exc:
        p.error(str(exc))
    print(json.dumps({k: round(v, 4) for k, v in out.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
