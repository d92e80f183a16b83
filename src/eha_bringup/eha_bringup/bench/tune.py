"""`eha bench tune`: replay speed of `eha tune` and the cost of a kappa sweep relative to one filter pass.

Writes a `--duration` s lockstep bag of the closed-loop sine run with one step fault (eha_bringup.bag.synthetic;
not timed), then measures, in this run:

    read_s          bagdata.read_recording of the bag (decode and align by stamp)
    pass_s          one EKBUIO pass over it (tuning.replay without the node's stack: the batch core, chunked),
                    best of --repeat; what `eha tune` runs when the node's isolation bank and online estimate
                    are off, and the pass the sweeps below are timed with
    stack_pass_s    the replay `eha tune` runs with the node's configured parameters (config/observer.yaml:
                    tuning.replay with tuning.Diagnosis, the compiled twin of IsolatingObserver: EKBUIO, online
                    estimate, isolation bank), best of --repeat; stack_over_pass = stack_pass_s / pass_s
    sweep_s         tuning.tune with --kappas (50) values: the pass + labels + evaluation + recommendation
    sweep_10x       the same with 10 times as many kappa values (sorted search: ~ independent of their number)
    plant_s         the plant's own integrator over the same commands (eha_plant_sim.integrator.simulate_kernel):
                    the floor of any observer that predicts with the plant's physics
    *_cpu_*         the pass and the plant integrator on process CPU time (a shared machine stretches wall time)

    sweep_evaluation_s  the same sweeps given the pass's d^s series (tuning.tune(replays=...)): what a sweep
                    adds to the one pass it needs

Figures: realtime factors (recorded seconds per wall second) of the pass, of read + pass and of the plant
integrator; sweep_over_pass and sweep_10x_kappas_over_pass measured end to end (best of the interleaved
repetitions of each), which the sweep target judges (the figure a user sees: 50-value sweep <= 1.2 x pass;
pass >= 100x real time), and, for the reader, sweep_over_pass_from_parts = (pass + evaluation) / pass from the
best of each (what the sweep would cost without timing noise between its parts).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

TARGET_REALTIME_FACTOR = 100.0
TARGET_SWEEP_RATIO = 1.2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=60.0, help="recorded seconds of the bag (default 60)")
    parser.add_argument("--kappas", type=int, default=50, help="kappa values of the sweep (default 50)")
    parser.add_argument("--repeat", type=int, default=3, help="interleaved timed repetitions, best taken (default 3)")
    parser.add_argument("--bag", help="benchmark on this bag instead of a generated one")


def _best(fn: Any, repeat: int) -> tuple[float, Any]:
    best = float("inf")
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def run(args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np

    from eha_bringup.bag.reader import read_recording
    from eha_bringup.bag.synthetic import write_closed_loop_bag
    from eha_bringup.errors import CommandError
    from eha_bringup.tuning import sweep as tuning
    from eha_observer.config import DetectorConfig, ObserverConfig, load_params, load_plant_params
    from eha_plant_sim.faults import StepFault
    from eha_plant_sim.integrator import simulate_kernel
    from eha_plant_sim.simulator import static_equilibrium

    if args.duration < 5.0 or args.kappas < 2 or args.repeat < 1:
        raise CommandError("need --duration >= 5 s, --kappas >= 2 and --repeat >= 1")
    values = load_params()
    cfg = ObserverConfig.from_params(values)
    det = DetectorConfig.from_params(values)
    diagnosis = tuning.Diagnosis.from_params(values)
    plant = load_plant_params("", cfg.sample_period)
    with tempfile.TemporaryDirectory() as tmp:
        if args.bag:
            bag = Path(args.bag)
        else:
            bag = Path(tmp) / "bench_tune"
            fault = StepFault(name="bench_step", start=round(args.duration * 2 / 3, 3), value=0.05)
            write_closed_loop_bag(bag, duration=args.duration, faults=[fault], observer_outputs=False)
        read_s, rec = _best(lambda: read_recording(bag, cfg.sample_period), args.repeat)
        rep = tuning.replay(rec, cfg, plant)  # warm-up: numba loads its cached kernels on first use
        tuning.replay(rec, cfg, plant, diagnosis=diagnosis)
        bound = float(np.nanmax(np.abs(rep.d[rep.evaluable])))
        k50 = tuple(np.geomspace(bound / 4, bound * 4, args.kappas).tolist())
        k500 = tuple(np.geomspace(bound / 4, bound * 4, 10 * args.kappas).tolist())

        def sweep(ks: tuple[float, ...], done: Any = None) -> tuning.TuneResult:
            grid = tuning.Grid(kappas=ks)
            opts = tuning.Options(target_rate_per_hour=1.0)
            return tuning.tune([rec], cfg, det, plant, grid, opts, replays=done)

        given = {(1.0, 1.0): {rec.name: rep}}

        x0 = static_equilibrium(plant, float(rec.y[0, 0]) if np.isfinite(rec.y[0, 0]) else 0.25)
        u = np.ascontiguousarray(rec.u_prev[1:])
        modes = np.where(u >= 0.0, 1, -1).astype(np.int64)
        p = plant.to_array()
        simulate_kernel(x0, u[:10], modes[:10], cfg.sample_period, cfg.substeps, p)
        # Interleaved repetitions, best of each: the machine is shared, load drifts between timings.
        pass_s = sweep50_s = sweep500_s = plant_s = eval50_s = eval500_s = stack_s = float("inf")
        pass_cpu = plant_cpu = float("inf")  # process CPU time: what a busy machine does not stretch
        result = None
        for _ in range(args.repeat):
            c = time.process_time()
            t, _ = _best(lambda: simulate_kernel(x0, u, modes, cfg.sample_period, cfg.substeps, p), 1)
            plant_s, plant_cpu = min(plant_s, t), min(plant_cpu, time.process_time() - c)
            c = time.process_time()
            t, _ = _best(lambda: tuning.replay(rec, cfg, plant), 1)
            pass_s, pass_cpu = min(pass_s, t), min(pass_cpu, time.process_time() - c)
            t, _ = _best(lambda: tuning.replay(rec, cfg, plant, diagnosis=diagnosis), 1)
            stack_s = min(stack_s, t)
            t, result = _best(lambda: sweep(k50), 1)
            sweep50_s = min(sweep50_s, t)
            t, _ = _best(lambda: sweep(k500), 1)
            sweep500_s = min(sweep500_s, t)
            # The sweep without its pass (the d^s series given): labels, evaluation, recommendation.
            t, _ = _best(lambda: sweep(k50, given), 1)
            eval50_s = min(eval50_s, t)
            t, _ = _best(lambda: sweep(k500, given), 1)
            eval500_s = min(eval500_s, t)
        assert result is not None
    recorded = rec.duration
    pass_ref = pass_s
    rec_best = result.recommendation
    return {
        "recorded_s": round(recorded, 3),
        "samples": rec.n,
        "read_s": round(read_s, 4),
        "pass_s": round(pass_ref, 4),
        "pass_realtime_factor": round(recorded / pass_ref, 1),
        "read_plus_pass_realtime_factor": round(recorded / (read_s + pass_ref), 1),
        "read_realtime_factor": round(recorded / read_s, 1),
        "plant_integrator_realtime_factor": round(recorded / plant_s, 1),
        "pass_cpu_realtime_factor": round(recorded / pass_cpu, 1),
        "plant_integrator_cpu_realtime_factor": round(recorded / plant_cpu, 1),
        "pass_over_plant_integrator": round(pass_ref / plant_s, 3),
        "stack_pass_s": round(stack_s, 4),
        "stack_pass_realtime_factor": round(recorded / stack_s, 1),
        "stack_over_pass": round(stack_s / pass_ref, 3),
        "stack_bank": bool(diagnosis.isolation.enabled),
        "stack_online_estimate": bool(diagnosis.adaptation.active),
        "kappas": args.kappas,
        "sweep_s": round(sweep50_s, 4),
        "sweep_over_pass": round(sweep50_s / pass_ref, 3),
        "sweep_10x_kappas_over_pass": round(sweep500_s / pass_ref, 3),
        "sweep_evaluation_s": round(eval50_s, 4),
        "sweep_10x_kappas_evaluation_s": round(eval500_s, 4),
        "sweep_over_pass_from_parts": round((pass_ref + eval50_s) / pass_ref, 4),
        "recommended_kappa_m": round(rec_best.kappa, 6),
        "target_realtime_factor": TARGET_REALTIME_FACTOR,
        "target_sweep_over_pass": TARGET_SWEEP_RATIO,
        "meets_realtime_target": recorded / pass_ref >= TARGET_REALTIME_FACTOR,
        "meets_sweep_target": sweep50_s / pass_ref <= TARGET_SWEEP_RATIO,
    }
