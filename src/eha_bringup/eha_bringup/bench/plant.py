"""`eha bench plant`: the plant's SDIRK2 ZOH integrator against per-interval scipy Radau, same input, same run.

Input (30 s, repeated for longer runs): standstill, +6 V into the top end stop (pump-line relief),
standstill, -4 V retraction, fast and slow sinusoids (mode changes), a +-3 V square wave, a staircase,
-6 V into the bottom end stop (relief in retraction), standstill. The first 3 s alone already contain
both valve modes, relief and standstill, so the Radau runs may be confined to that slice.

Figures: rtf = simulated s / wall s of the integrator (ZohIntegrator.simulate) over --duration; rtf_simulator
the same for PlantSimulator.measure + step (noise, faults, Python per sample: what the node and runner pay).

Accuracy: the integrator's states against a tight Radau reference (rtol --rtol = 1e-9, atol ATOL) at every
sample of the slice [0, --baseline-seconds] (max_pos_err_m, p_rms_err_bar, ...).

Speed-up: a user replacing the integrator with solve_ivp would ask for the accuracy they get now, not for
1e-9. So Radau is run at a tolerance matched to the integrator's MEASURED error: the loosest rtol of the
ladder --loosest-rtol, /10, ... (atol scaled with it) whose position error against the tight reference is no
larger than the integrator's. speedup_vs_solve_ivp = matched Radau wall / integrator wall, both on the same
slice (no scaling); speedup_vs_tight_radau the same against the tight reference (for the reader).
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

TARGET_RTF = 40.0
TARGET_SPEEDUP = 30.0
CYCLE_S = 30.0
STANDSTILL_VELOCITY = 1e-4  # m/s: |v| below this counts as standstill
RELIEF_OPEN = 0.01  # fraction of the full pump flow through the relief valve that counts as "open"
ATOL = (1e-9, 1e-12, 1e-3, 1e-3, 1e-3)  # Radau absolute tolerances [m/s, m, Pa, Pa, Pa]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=30.0, help="simulated time [s] (default 30)")
    parser.add_argument(
        "--baseline-seconds",
        type=float,
        default=3.0,
        help="slice [s] from t = 0 of the Radau runs, the errors and the speed-up (default 3; = duration for all)",
    )
    parser.add_argument("--substeps", type=int, help="SDIRK2 sub-steps per sample (default: config)")
    parser.add_argument("--rtol", type=float, default=1e-9, help="tight Radau reference's rtol (default 1e-9)")
    parser.add_argument(
        "--loosest-rtol",
        type=float,
        default=1e-4,
        help="first rtol of the matched-tolerance ladder (x0.1 per rung, default 1e-4)",
    )


def bench_voltage(t: float) -> float:
    """Motor voltage [V] of the benchmark input at time t [s] (period CYCLE_S)."""
    t = t % CYCLE_S
    if t < 0.3:
        return 0.0
    if t < 1.2:
        return 6.0
    if t < 1.5:
        return 0.0
    if t < 2.4:
        return -4.0
    if t < 3.0:
        return 3.0 * math.sin(2.0 * math.pi * 2.0 * (t - 2.4))
    if t < 13.0:
        return 4.0 * math.sin(2.0 * math.pi * 0.5 * (t - 3.0))
    if t < 19.0:
        return 3.0 if math.sin(2.0 * math.pi * (t - 13.0)) >= 0.0 else -3.0
    if t < 25.0:
        return (2.0, 0.0, -2.0, 0.0, 1.0, -1.0)[min(int(t - 19.0), 5)]
    if t < 27.0:
        return -6.0
    return 0.0


def coverage(states: Any, voltages: Any, params: Any, dt: float) -> dict[str, float]:
    """Seconds spent extending (V > 0), retracting (V < 0), at standstill and with the relief open.

    "Relief open" means passing more than RELIEF_OPEN of the full pump flow: P1 > P_rel + RELIEF_OPEN
    * relief_override (the relief law is linear above cracking), so a pressure merely trapped at the
    cracking pressure does not count.
    """
    import numpy as np

    x = states[: len(voltages)]
    relief_open = params.relief_pressure + RELIEF_OPEN * params.relief_override
    return {
        "extend_s": round(float(np.sum(voltages > 0.0)) * dt, 3),
        "retract_s": round(float(np.sum(voltages < 0.0)) * dt, 3),
        "standstill_s": round(float(np.sum(np.abs(x[:, 0]) < STANDSTILL_VELOCITY)) * dt, 3),
        "relief_s": round(float(np.sum(x[:, 2] > relief_open)) * dt, 3),
    }


def radau_reference(params: Any, x0: Any, voltages: Any, dt: float, rtol: float, atol_scale: float = 1.0) -> Any:
    """States at every sample from scipy Radau restarted on each ZOH interval, shape (n + 1, 5);
    absolute tolerances ATOL * `atol_scale`."""
    import numpy as np
    from scipy.integrate import solve_ivp

    from eha_plant_sim import model
    from eha_plant_sim.integrator import mode_for

    p = params.to_array()
    atol = np.array(ATOL) * atol_scale
    out = np.empty((len(voltages) + 1, model.NX))
    out[0] = x = np.array(x0, dtype=float)
    for k, v in enumerate(voltages):
        u = np.array([v, mode_for(float(v))], dtype=float)
        sol = solve_ivp(
            lambda t, y, u=u: model.f(t, y, u, p),
            (0.0, dt),
            x,
            method="Radau",
            rtol=rtol,
            atol=atol,
            jac=lambda t, y, u=u: model.jacobian(t, y, u, p),
        )
        if not sol.success:
            raise RuntimeError(f"Radau failed on interval {k}: {sol.message}")
        out[k + 1] = x = sol.y[:, -1]
    return out


def matched_radau(
    params: Any, x0: Any, voltages: Any, dt: float, ref: Any, target_pos_err: float, loosest: float, tight: float
) -> dict[str, Any]:
    """Radau on the ladder rtol = loosest, loosest/10, ... (> tight; atol = ATOL * rtol / tight): the first rung
    whose max position error against `ref` is <= `target_pos_err`, timed; every rung tried is listed."""
    import numpy as np

    rungs: list[dict[str, Any]] = []
    rtol = loosest
    while rtol > tight * 1.0001:
        w0 = time.perf_counter()
        x = radau_reference(params, x0, voltages, dt, rtol, rtol / tight)
        wall = time.perf_counter() - w0
        err = float(np.max(np.abs(x[:, 1] - ref[:, 1])))
        rungs.append({"rtol": rtol, "max_pos_err_m": err, "wall_s": round(wall, 3)})
        if err <= target_pos_err:
            return {
                "rtol": rtol,
                "atol": [a * rtol / tight for a in ATOL],
                "max_pos_err_m": err,
                "wall_s": wall,
                "ladder": rungs,
            }
        rtol /= 10.0
    # No rung is as accurate as the integrator: the tight reference itself is the matched baseline.
    return {"rtol": tight, "atol": list(ATOL), "max_pos_err_m": 0.0, "wall_s": math.nan, "ladder": rungs}


def run(args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np

    from eha_bringup.errors import CommandError
    from eha_plant_sim.integrator import ZohIntegrator
    from eha_plant_sim.simulator import PlantSimulator, SimulatorConfig

    if not args.duration > 0.0:
        raise CommandError(f"--duration must be positive, got {args.duration!r}")
    if not 0.0 < args.baseline_seconds <= args.duration:
        raise CommandError(f"--baseline-seconds must be in (0, {args.duration:g}], got {args.baseline_seconds!r}")
    if not 0.0 < args.rtol < args.loosest_rtol < 1.0:
        raise CommandError(f"need 0 < --rtol < --loosest-rtol < 1, got {args.rtol!r} and {args.loosest_rtol!r}")
    overrides: dict[str, Any] = {}
    if args.substeps is not None:
        overrides["integrator.substeps"] = args.substeps
    config = SimulatorConfig.from_config(overrides)
    params, dt, substeps = config.plant, config.sample_period, config.substeps
    n = round(args.duration / dt)
    nb = round(args.baseline_seconds / dt)
    volts = np.array([bench_voltage(k * dt) for k in range(n)])
    sim = PlantSimulator(config)
    x0 = sim.initial_state.copy()
    integ = ZohIntegrator(params, dt, substeps)

    # Warm-up: numba kernels (cached on disk, still loaded on first call) and scipy's Radau path.
    integ.simulate(x0, volts[:20])
    radau_reference(params, x0, volts[:2], dt, args.rtol)

    w0 = time.perf_counter()
    states = integ.simulate(x0, volts)
    wall = time.perf_counter() - w0
    # The slice is short: best of 3, so that its wall is not one scheduling hiccup.
    wall_slice = math.inf
    for _ in range(3):
        w0 = time.perf_counter()
        integ.simulate(x0, volts[:nb])
        wall_slice = min(wall_slice, time.perf_counter() - w0)

    w0 = time.perf_counter()
    for k in range(n):
        sim.measure(k)
        sim.step(float(volts[k]))
    wall_sim = time.perf_counter() - w0
    if not np.array_equal(sim.state, states[-1]):
        raise RuntimeError("PlantSimulator and ZohIntegrator.simulate disagree on the final state")

    w0 = time.perf_counter()
    ref = radau_reference(params, x0, volts[:nb], dt, args.rtol)
    wall_radau = time.perf_counter() - w0

    err = states[: nb + 1] - ref
    max_pos_err = float(np.max(np.abs(err[:, 1])))
    matched = matched_radau(params, x0, volts[:nb], dt, ref, max_pos_err, args.loosest_rtol, args.rtol)
    if math.isnan(matched["wall_s"]):
        matched["wall_s"] = wall_radau
    rtf = n * dt / wall
    speedup = matched["wall_s"] / wall_slice
    return {
        "duration_s": n * dt,
        "dt_s": dt,
        "substeps": substeps,
        "rtf": round(rtf, 2),
        "rtf_simulator": round(n * dt / wall_sim, 2),
        "speedup_vs_solve_ivp": round(speedup, 2),
        "speedup_vs_tight_radau": round(wall_radau / wall_slice, 2),
        "max_pos_err_m": max_pos_err,
        "p_rms_err_bar": float(np.sqrt(np.mean(err[:, 2:] ** 2)) / 1e5),
        "p_max_err_bar": float(np.max(np.abs(err[:, 2:])) / 1e5),
        "max_vel_err_m_s": float(np.max(np.abs(err[:, 0]))),
        "errors_over_s": nb * dt,
        "wall_s": {
            "integrator": round(wall, 4),
            "integrator_slice": round(wall_slice, 4),
            "simulator": round(wall_sim, 4),
            "radau_tight": round(wall_radau, 3),
            "radau_matched": round(matched["wall_s"], 3),
        },
        "baseline": {
            "method": "scipy.integrate.solve_ivp Radau, restarted on every ZOH interval, analytic Jacobian",
            "rtol": matched["rtol"],
            "atol": matched["atol"],
            "max_pos_err_m": matched["max_pos_err_m"],
            "seconds": nb * dt,
            "note": (
                f"Radau at the loosest tolerance of the ladder as accurate in position as the integrator "
                f"(<= {max_pos_err:.3g} m against the tight reference), timed with the integrator on the same "
                f"first {nb * dt:g} s of the input"
            ),
            "ladder": matched["ladder"],
        },
        "reference": {"rtol": args.rtol, "atol": list(ATOL), "seconds": nb * dt},
        "coverage": coverage(states, volts, params, dt),
        "coverage_baseline": coverage(states[: nb + 1], volts[:nb], params, dt),
        "targets": {"rtf": TARGET_RTF, "speedup_vs_solve_ivp": TARGET_SPEEDUP},
        "met": {"rtf": rtf >= TARGET_RTF, "speedup_vs_solve_ivp": speedup >= TARGET_SPEEDUP},
    }
