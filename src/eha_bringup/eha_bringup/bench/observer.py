"""`eha bench observer`: the EKBUIO per sample against a straightforward numpy implementation, same run.

Input: a closed-loop run of the plant simulator (eha_observer.testbench: P controller with feed-forward on
the scaled seed sine, seeded sensor noise at the seed's R_k) with an additive position-sensor fault from
half the duration on, so the run covers the start-up calibration, the UIO fault channel and the detector.

Figures (us = microseconds of wall time per 1 ms sample):
    us_per_step          Ekbuio.step per sample (what the node and the in-process runner call): mean,
                         p50, p99, max over the whole run
    us_per_step_batch    Ekbuio.run over the whole run (one compiled loop), per sample
    plant_zoh_us         the plant's own ZOH step (zoh_step_kernel) on the same states and commands: the
                         part of the prediction the observer shares with the plant (context for p99)
    numpy_us_per_step    eha_observer.reference (numpy, Python loop) per sample on the baseline slice
    speedup_vs_numpy     numpy mean / compiled mean, both on the baseline slice, measured in this run
    sweep                detector.sweep cost for 10 and 1000 thresholds (it should hardly grow)
    bank_us_per_step     the sensor-isolation bank (eha_observer.isolation.SensorIsolator.step: three EKBUIOs
                         each blind to one pressure sensor in one compiled call, CUSUM tests, GOS decision)
                         per sample, after the main observer's step; target <= 100 us (mean)
    observer_with_bank_us_per_step   main observer (SupervisedObserver.process) + bank per sample
and the run's estimation figures (max |d^s| before the fault, detection delay, pressure RMS, mean NIS).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

TARGET_US_PER_STEP = 50.0
TARGET_BANK_US_PER_STEP = 100.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=30.0, help="simulated time [s] (default 30)")
    parser.add_argument(
        "--baseline-seconds",
        type=float,
        default=3.0,
        help="slice [s] from t = 0 on which the numpy implementation is timed (default 3)",
    )
    parser.add_argument("--seed", type=int, default=1, help="sensor-noise seed (default 1)")
    parser.add_argument(
        "--trajectory", default="sine", choices=("sine", "saw", "multistep"), help="reference (default sine)"
    )
    parser.add_argument("--fault", type=float, default=0.05, help="additive position fault [m] from duration/2")


def _stats(us: Any) -> dict[str, float]:
    import numpy as np

    return {
        "mean": round(float(np.mean(us)), 2),
        "p50": round(float(np.percentile(us, 50)), 2),
        "p99": round(float(np.percentile(us, 99)), 2),
        "max": round(float(np.max(us)), 2),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np

    from eha_bringup.errors import CommandError
    from eha_observer.config import DetectorConfig
    from eha_observer.detector import sweep
    from eha_observer.ekbuio import make_observer
    from eha_observer.reference import ReferenceEkbuio
    from eha_observer.testbench import simulate
    from eha_plant_sim.faults import StepFault
    from eha_plant_sim.integrator import mode_for, zoh_step_kernel

    if not args.duration > 1.0:
        raise CommandError(f"--duration must be more than 1 s, got {args.duration!r}")
    if not 0.0 < args.baseline_seconds <= args.duration:
        raise CommandError(f"--baseline-seconds must be in (0, {args.duration:g}], got {args.baseline_seconds!r}")
    onset_t = args.duration / 2.0
    w0 = time.perf_counter()
    sim = simulate(
        args.trajectory,
        args.duration,
        [StepFault(name="bench", start=onset_t, value=args.fault)],
        seed=args.seed,
        feedback="truth",
    )
    wall_sim = time.perf_counter() - w0
    Y, U, valid = sim.measured, sim.u_prev, sim.valid
    n = Y.shape[0]
    nb = max(2, min(n, round(args.baseline_seconds / 1e-3)))

    warm = make_observer()  # numba kernels: compiled or loaded from the cache before any timing
    warm.run(Y[:20], U[:20], valid[:20])
    for k in range(20, 40):  # the same argument types as in the timed loop
        warm.step(Y[k], valid[k], float(U[k]))
    cfg, params = warm.config, warm.params

    # Per-sample API over the whole run.
    obs = make_observer(cfg, params)
    us = np.empty(n)
    d = np.empty(n)
    state = np.empty((n, 6))
    nis = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter_ns()
        est = obs.step(Y[k], valid[k], float(U[k]))
        us[k] = (time.perf_counter_ns() - t0) / 1e3
        d[k] = est.sensor_fault
        state[k] = est.state
        nis[k] = est.nis
    steps = us[1:]  # sample 0 only initialises

    w0 = time.perf_counter()
    batch = make_observer(cfg, params).run(Y, U, valid)
    wall_batch = time.perf_counter() - w0
    if not np.array_equal(batch.state, state):
        raise RuntimeError("Ekbuio.run and Ekbuio.step disagree")

    p = params.to_array()
    zoh = np.empty(n - 1)
    for k in range(1, n):
        v = float(U[k])
        t0 = time.perf_counter_ns()
        zoh_step_kernel(sim.truth[k - 1], v, mode_for(v), cfg.sample_period, cfg.substeps, p)
        zoh[k - 1] = (time.perf_counter_ns() - t0) / 1e3

    ref_obs = make_observer(cfg, params)
    e0 = ref_obs.initialize(Y[0], valid[0])
    ref = ReferenceEkbuio(cfg, params)
    ref.initialize(e0.state, e0.covariance)
    ref_us = np.empty(nb - 1)
    ref_d = np.empty(nb - 1)
    for k in range(1, nb):
        used = valid[k] & np.isfinite(Y[k])
        t0 = time.perf_counter_ns()
        X, _, _ = ref.step(Y[k], used, float(U[k]))
        ref_us[k - 1] = (time.perf_counter_ns() - t0) / 1e3
        ref_d[k - 1] = X[5]
    compiled_slice = steps[: nb - 1]
    speedup = float(np.mean(ref_us) / np.mean(compiled_slice))

    bank_us, total_us, wrong = _time_bank(cfg, params, Y, U, valid)

    kappas_small = np.linspace(0.005, 0.1, 10)
    kappas_large = np.linspace(0.005, 0.1, 1000)
    onset = round(onset_t / cfg.sample_period)
    sweep(d, kappas_small, onset=onset)
    t0 = time.perf_counter_ns()
    sweep(d, kappas_small, onset=onset)
    sweep_small = (time.perf_counter_ns() - t0) / 1e6
    t0 = time.perf_counter_ns()
    sweep(d, kappas_large, onset=onset)
    sweep_large = (time.perf_counter_ns() - t0) / 1e6
    kappa = DetectorConfig.from_config().kappa
    res = sweep(d, [kappa], onset=onset)

    err_p = state[1:, 2:5] - sim.truth[1:, 2:5]
    mean_us = float(np.mean(steps))
    return {
        "duration_s": n * cfg.sample_period,
        "samples": n,
        "substeps": cfg.substeps,
        "us_per_step": _stats(steps),
        "us_per_step_batch": round(wall_batch / n * 1e6, 2),
        "plant_zoh_us": _stats(zoh),
        "numpy_us_per_step": _stats(ref_us),
        "compiled_us_per_step_on_slice": _stats(compiled_slice),
        "speedup_vs_numpy": round(speedup, 1),
        "baseline": {
            "implementation": "eha_observer.reference: numpy matrices, Python loop over sub-steps, same algorithm",
            "seconds": (nb - 1) * cfg.sample_period,
            "max_abs_d_difference_m": float(np.max(np.abs(ref_d - d[1:nb]))),
        },
        "bank_us_per_step": _stats(bank_us),
        "observer_with_bank_us_per_step": _stats(total_us),
        "bank_pressure_isolations": wrong,
        "sweep_ms": {"kappas_10": round(sweep_small, 3), "kappas_1000": round(sweep_large, 3)},
        "estimation": {
            "max_abs_d_before_fault_m": float(np.max(np.abs(d[:onset]))),
            "fault_m": args.fault,
            "kappa_m": kappa,
            "detection_delay_ms": int(res.detection_delay[0]) if res.detection_delay is not None else -1,
            "false_alarm_samples": int(res.flagged_before[0]) if res.flagged_before is not None else -1,
            "pressure_rms_error_bar": [round(float(v), 4) for v in np.sqrt(np.mean(err_p**2, axis=0)) / 1e5],
            "mean_nis_before_fault": round(float(np.nanmean(nis[1:onset])), 4),
        },
        "wall_s": {"simulation": round(wall_sim, 2), "batch": round(wall_batch, 3)},
        "targets": {"us_per_step_mean": TARGET_US_PER_STEP, "bank_us_per_step_mean": TARGET_BANK_US_PER_STEP},
        "met": {
            "us_per_step_mean": mean_us <= TARGET_US_PER_STEP,
            "bank_us_per_step_mean": float(np.mean(bank_us)) <= TARGET_BANK_US_PER_STEP,
        },
    }


def _time_bank(cfg: Any, params: Any, Y: Any, U: Any, valid: Any) -> tuple[Any, Any, int]:
    """Per-sample wall time (us) of the isolation bank and of main observer + bank, samples 1..n-1, and the
    number of pressure sensors the bank isolated on this run (0 expected: the bench's fault is on the position)."""
    import numpy as np

    from eha_observer.detector import FaultDetector
    from eha_observer.ekbuio import Ekbuio
    from eha_observer.isolation import IsolationConfig, SensorIsolator
    from eha_observer.supervisor import SupervisedObserver

    def build() -> tuple[SupervisedObserver, SensorIsolator]:
        return SupervisedObserver(Ekbuio(cfg, params), FaultDetector()), SensorIsolator(IsolationConfig())

    sup, iso = build()
    for k in range(40):  # compile or load the bank's kernels before timing
        o = sup.process(Y[k], valid[k], float(U[k]))
        if o.estimate is not None:
            iso.step(sup.observer, o.estimate, o.flag, Y[k], valid[k], float(U[k]), sup.detector.config.kappa)
    sup, iso = build()
    n = Y.shape[0]
    bank_us = np.empty(n)
    total_us = np.empty(n)
    kappa = sup.detector.config.kappa
    for k in range(n):
        y, v, u = Y[k], valid[k], float(U[k])
        t0 = time.perf_counter_ns()
        o = sup.process(y, v & ~iso.ignored if iso.any_ignored else v, u)
        t1 = time.perf_counter_ns()
        if o.estimate is not None:
            iso.step(sup.observer, o.estimate, o.flag, y, v, u, kappa)
        t2 = time.perf_counter_ns()
        bank_us[k] = (t2 - t1) / 1e3
        total_us[k] = (t2 - t0) / 1e3
    return bank_us[1:], total_us[1:], int(np.count_nonzero(iso.ignored))
