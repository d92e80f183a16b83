"""`eha bench closed-loop`: the fused in-process closed loop against the step-by-step runner, in one run.

Runs the scenario variant (default: additive_sine ftc_on, the 30 s sine with the additive fault from 15 s)
through `scenario.fused.run_fused` (best of --repeat) and through `scenario.closed_loop.run_inprocess`
(best of --stepwise-repeat), interleaved, each timed end to end (parameters, construction, run, one core),
and compares every stream of the two logs:

    closed_loop_realtime_factor     simulated s per wall s of the fused run (target >= 25, moonshot 100)
    stepwise_realtime_factor        the same for the step-by-step runner, measured in this run
    speedup_vs_stepwise             stepwise wall / fused wall
    max_difference_m                max |fused - stepwise| over the position streams (truth, measured,
                                    estimate, d^s, feedback, reference), m; must be <= 1e-12
    max_command_difference_v        the same on the command, V; flag / source mismatches counted
    isolation_mismatches            entries of the isolated-sensor matrix (n, 4) that differ; with
    max_isolation_statistic_difference  the isolation statistics' max |difference|
    *_cpu_realtime_factor           the same factors from process CPU time (a busy machine stretches wall
                                    time, not CPU time)
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

TARGET_REALTIME_FACTOR = 25.0
MOONSHOT_REALTIME_FACTOR = 100.0
MAX_DIFFERENCE_M = 1e-12


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="additive_sine", help="scenario (default additive_sine: the sine)")
    parser.add_argument("--variant", default="ftc_on", help="variant (default ftc_on)")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds (default 30)")
    parser.add_argument("--repeat", type=int, default=3, help="timed fused runs, best taken (default 3)")
    parser.add_argument("--stepwise-repeat", type=int, default=1, help="timed stepwise runs, best taken (default 1)")


def _max_abs(a: Any, b: Any) -> float:
    """max |a - b| with NaN = NaN and equal infinities counted as 0; inf where only one side is NaN."""
    import numpy as np

    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    if x.shape != y.shape or not np.array_equal(np.isnan(x), np.isnan(y)):
        return math.inf
    same = np.isnan(x) | (x == y)
    return float(np.max(np.abs(np.where(same, 0.0, x) - np.where(same, 0.0, y)), initial=0.0))


def compare(fused: Any, step: Any) -> dict[str, Any]:
    """Differences between two LoopLogs (fused, stepwise)."""
    import numpy as np

    position_streams = {
        "truth_position": (fused.truth[:, 1], step.truth[:, 1]),
        "truth_state_velocity": (fused.truth[:, 0], step.truth[:, 0]),
        "measured_position": (fused.measured[:, 0], step.measured[:, 0]),
        "estimate_position": (fused.estimate[:, 1], step.estimate[:, 1]),
        "fault_estimate": (fused.estimate[:, 5], step.estimate[:, 5]),
        "feedback": (fused.feedback, step.feedback),
        "reference": (fused.reference, step.reference),
        "injected_fault": (fused.injected_fault, step.injected_fault),
    }
    per = {k: _max_abs(a, b) for k, (a, b) in position_streams.items()}
    per.pop("truth_state_velocity")  # m/s: reported with the full state below
    return {
        "max_difference_m": max(per.values()),
        "max_difference_by_stream_m": per,
        "max_state_difference": _max_abs(fused.truth, step.truth),
        "max_estimate_state_difference": _max_abs(fused.estimate, step.estimate),
        "max_command_difference_v": _max_abs(fused.command, step.command),
        "flag_mismatches": int(np.count_nonzero(fused.flag != step.flag)),
        "source_mismatches": sum(a != b for a, b in zip(fused.source, step.source, strict=True)),
        "valid_mismatches": int(np.count_nonzero(fused.valid != step.valid)),
        "isolation_mismatches": _isolation_mismatches(fused, step),
        "max_isolation_statistic_difference": _max_abs(fused.isolation_statistic, step.isolation_statistic),
    }


def _isolation_mismatches(fused: Any, step: Any) -> int:
    """Entries of the (n, 4) isolated-sensor matrices that differ (all of them when one log has none)."""
    import numpy as np

    if fused.isolated is None or step.isolated is None:
        return 0 if fused.isolated is None and step.isolated is None else int(step.t.shape[0] * 4)
    return int(np.count_nonzero(fused.isolated != step.isolated))


def run(args: argparse.Namespace) -> dict[str, Any]:
    from eha_bringup.errors import CommandError
    from eha_bringup.scenario.closed_loop import run_inprocess
    from eha_bringup.scenario.definition import load_scenario
    from eha_bringup.scenario.fused import run_fused

    if not args.duration > 0 or args.repeat < 1 or args.stepwise_repeat < 1:
        raise CommandError("need --duration > 0, --repeat >= 1 and --stepwise-repeat >= 1")
    sc = load_scenario(args.scenario)
    run_fused(sc, args.variant, duration=min(1.0, args.duration))  # warm-up: numba loads its cached kernels
    run_inprocess(sc, args.variant, duration=min(0.1, args.duration))

    def timed(fn: Any) -> tuple[float, float, Any]:
        w, c = time.perf_counter(), time.process_time()
        out = fn(sc, args.variant, duration=args.duration)
        return time.perf_counter() - w, time.process_time() - c, out

    fused_wall = fused_cpu = step_wall = step_cpu = math.inf
    fused_log = step_log = None
    for i in range(max(args.repeat, args.stepwise_repeat)):  # interleaved: the load drifts between timings
        if i < args.repeat:
            w, c, fused_log = timed(run_fused)
            fused_wall, fused_cpu = min(fused_wall, w), min(fused_cpu, c)
        if i < args.stepwise_repeat:
            w, c, step_log = timed(run_inprocess)
            step_wall, step_cpu = min(step_wall, w), min(step_cpu, c)
    assert fused_log is not None and step_log is not None
    diff = compare(fused_log, step_log)
    sim = float(fused_log.t[-1])
    rtf = sim / fused_wall
    return {
        "scenario": sc.run_name(args.variant),
        "sim_s": round(sim, 6),
        "samples": int(fused_log.t.size),
        "closed_loop_realtime_factor": round(rtf, 2),
        "stepwise_realtime_factor": round(sim / step_wall, 2),
        "speedup_vs_stepwise": round(step_wall / fused_wall, 2),
        "max_difference_m": diff["max_difference_m"],
        "fused_wall_s": round(fused_wall, 4),
        "stepwise_wall_s": round(step_wall, 4),
        "closed_loop_cpu_realtime_factor": round(sim / fused_cpu, 2),
        "stepwise_cpu_realtime_factor": round(sim / step_cpu, 2),
        "speedup_vs_stepwise_cpu": round(step_cpu / fused_cpu, 2),
        **{k: v for k, v in diff.items() if k != "max_difference_m"},
        "target_realtime_factor": TARGET_REALTIME_FACTOR,
        "moonshot_realtime_factor": MOONSHOT_REALTIME_FACTOR,
        "target_max_difference_m": MAX_DIFFERENCE_M,
        "meets_realtime_target": rtf >= TARGET_REALTIME_FACTOR,
        "meets_moonshot": rtf >= MOONSHOT_REALTIME_FACTOR,
        "meets_difference_target": diff["max_difference_m"] <= MAX_DIFFERENCE_M
        and diff["flag_mismatches"] == 0
        and diff["source_mismatches"] == 0
        and diff["isolation_mismatches"] == 0,
    }
