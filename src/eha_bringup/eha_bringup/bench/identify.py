"""`eha bench identify`: wall time of `eha identify` on a --duration s bag, and the compiled model against a plain
least_squares over scipy solve_ivp of the same model, measured in the same run.

The bag: `eha run identification --composed` (lockstep, through the graph, not timed) on a plant whose bulk
modulus, friction, load and valve area differ from the nominal model, or --bag.

    identify_wall_s     reading the bag + the whole identification (fit, identifiability, held-out windows), as
                        `eha identify` runs it; target <= 60 s for a 30 s bag (docs/identification.md)
    paired comparison   on the first --baseline-seconds of the same bag, the same problem (the default parameters
                        and the initial state, simulation error, scipy least_squares 'trf' with its own 2-point
                        Jacobian, the same start and --baseline-nfev evaluations): once simulated by the compiled
                        ZOH integrator (the model eha identify uses), once by solve_ivp (Radau, analytic Jacobian,
                        restarted on every ZOH interval, rtol --rtol). speedup_vs_solve_ivp = plain / compiled
                        wall time (the compiled one the best of 3); plain_estimated_s = identify_wall_s x
                        speedup_vs_solve_ivp, what the same identification would take over solve_ivp (the
                        simulations are nearly all of its time).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

TARGET_IDENTIFY_WALL_S = 60.0
# The plant of the bench bag (plant_sim only; the identification starts from the nominal model): the default
# parameters of eha identify off their nominal values (coulomb_up is not among them, docs/identification.md).
BENCH_PLANT = {
    "bulk_modulus_max": 1.2e9,
    "viscous_up": 7099.0,
    "viscous_down": 27065.0,
    "coulomb_down": 436.8,
    "load_force": 255.0,
    "valve_area": 2.36e-6,
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=30.0, help="recorded seconds of the bag (default 30)")
    parser.add_argument("--bag", type=Path, help="benchmark on this bag instead of recording one")
    parser.add_argument(
        "--baseline-seconds", type=float, default=0.3, help="slice of the paired comparison (default 0.3 s)"
    )
    parser.add_argument(
        "--baseline-nfev", type=int, default=24, help="residual evaluations of each paired fit (default 24)"
    )
    parser.add_argument("--rtol", type=float, default=1e-6, help="solve_ivp relative tolerance (default 1e-6)")


def _record(out: Path, duration: float) -> Path:
    from eha_bringup.graph.testing import random_domain_id

    cmd = [
        sys.executable,
        "-m",
        "eha_bringup.cli",
        "run",
        "identification",
        "--composed",
        "--no-report",
        "--duration",
        f"{duration:g}",
        "--bags",
        str(out),
        "--domain-id",
        str(random_domain_id()),
    ]
    for name, value in BENCH_PLANT.items():
        cmd += ["-p", f"plant_sim.model.{name}={value!r}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        from eha_bringup.errors import CommandError

        raise CommandError(f"recording the bench bag failed (exit {proc.returncode}): {proc.stderr[-2000:]}")
    return out / "identification__excite"


def _paired_fits(data: Any, seconds: float, nfev: int, rtol: float, substeps: int) -> dict[str, Any]:
    import numpy as np
    from scipy.integrate import solve_ivp
    from scipy.optimize import least_squares

    from eha_bringup.identification.fit import _NODE_SCALE, _initial_node, make_windows, noise_std
    from eha_bringup.identification.model import DEFAULT_PARAMS, Parametrisation, simulate_outputs
    from eha_plant_sim import model
    from eha_plant_sim.config import PlantParams

    win = make_windows([data], seconds)[0]
    sigma = noise_std([data])
    param = Parametrisation.of(PlantParams.from_config(), DEFAULT_PARAMS)
    m = len(param.names)
    mask = np.isfinite(win.y)
    target = np.where(mask, win.y, 0.0) / sigma
    atol = np.array([1e-6, 1e-7, 100.0, 100.0, 100.0])

    def sim_compiled(p: Any, x0: Any) -> Any:
        return simulate_outputs(x0, win.voltage, win.modes, win.dt, substeps, p)

    def sim_ivp(p: Any, x0: Any) -> Any:
        out = np.empty((win.voltage.size + 1, 4))
        x = np.array(x0, dtype=float)
        out[0] = x[1:]
        for k, (v, mode) in enumerate(zip(win.voltage, win.modes, strict=True)):
            u = np.array([v, float(mode)])
            sol = solve_ivp(
                lambda t, y, u=u: model.f(t, y, u, p),
                (0.0, win.dt),
                x,
                method="Radau",
                rtol=rtol,
                atol=atol,
                jac=lambda t, y, u=u: model.jacobian(t, y, u, p),
            )
            x = sol.y[:, -1]
            x[2:] = np.maximum(x[2:], p[model_floor_index()])
            out[k + 1] = x[1:]
        return out

    def residual_fn(sim: Any) -> Any:
        def fun(xv: Any) -> Any:
            x0 = np.zeros(5)
            x0[1:] = xv[m:] * _NODE_SCALE
            yh = sim(param.packed(xv[:m]), x0)
            r = np.where(mask, yh / sigma, 0.0) - target
            r[~np.isfinite(r)] = 1e6
            return r.reshape(-1)

        return fun

    x_start = np.concatenate([param.theta0, _initial_node(win)])
    lo = np.concatenate([param.lower, np.full(4, -np.inf)])
    hi = np.concatenate([param.upper, np.full(4, np.inf)])
    out: dict[str, Any] = {}
    # The compiled fit is short (< 1 s) and the machine shared: its best of 3 (the plain one runs once, ~15 s).
    for name, sim, repeats in (("compiled", sim_compiled, 3), ("plain", sim_ivp, 1)):
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = least_squares(
                residual_fn(sim),
                x_start,
                bounds=(lo, hi),
                method="trf",
                diff_step=1e-2,
                max_nfev=nfev,
                xtol=1e-6,
                ftol=1e-5,
            )
            walls.append(time.perf_counter() - t0)
        out[f"{name}_wall_s"] = min(walls)
        out[f"{name}_nfev"] = int(res.nfev)
        out[f"{name}_cost"] = float(res.cost)
    return out


def _warm_up() -> None:
    import numpy as np

    from eha_bringup.identification.model import simulate_outputs
    from eha_plant_sim.config import PlantParams

    x0 = np.array([0.0, 0.25, 1.0e5, 3.0e5, 1.0e5])
    simulate_outputs(x0, np.zeros(3), np.ones(3, dtype=np.int64), 1e-3, 2, PlantParams.from_config().to_array())


def model_floor_index() -> int:
    from eha_plant_sim.config import IDX

    return IDX["pressure_floor"]


def run(args: argparse.Namespace) -> dict[str, Any]:
    from eha_bringup.errors import CommandError
    from eha_bringup.identification.data import read_id_data
    from eha_bringup.identification.fit import identify
    from eha_bringup.identification.model import DEFAULT_PARAMS
    from eha_bringup.identification.options import FitOptions
    from eha_plant_sim.config import PlantParams

    if not (args.duration > 0 and math.isfinite(args.duration)):
        raise CommandError(f"--duration must be a positive number of seconds, got {args.duration!r}")
    if not 0.01 <= args.baseline_seconds <= args.duration:
        raise CommandError(f"--baseline-seconds must be in [0.01, --duration], got {args.baseline_seconds!r}")
    with tempfile.TemporaryDirectory(prefix="eha_bench_identify_") as tmp:
        bag = args.bag if args.bag is not None else _record(Path(tmp), args.duration)
        _warm_up()  # compile (or load from the cache) the kernels outside the timed part
        t0 = time.perf_counter()
        data = read_id_data(bag)
        res = identify([data], PlantParams.from_config(), DEFAULT_PARAMS, FitOptions())
        wall = time.perf_counter() - t0
        paired = _paired_fits(data, args.baseline_seconds, args.baseline_nfev, args.rtol, FitOptions().substeps)
    speedup = paired["plain_wall_s"] / paired["compiled_wall_s"]
    return {
        "bag": str(args.bag) if args.bag is not None else f"eha run identification --duration {args.duration:g}",
        "bag_s": round(data.duration, 3),
        "identify_wall_s": round(wall, 3),
        "identified": sorted(res.names),
        "not_identifiable": sorted(res.not_identifiable),
        "nrmse": res.nrmse,
        "iterations": res.iterations,
        "baseline_seconds": args.baseline_seconds,
        "baseline_nfev": args.baseline_nfev,
        "compiled_lsq_wall_s": round(paired["compiled_wall_s"], 3),
        "plain_lsq_solve_ivp_wall_s": round(paired["plain_wall_s"], 3),
        "compiled_nfev": paired["compiled_nfev"],
        "plain_nfev": paired["plain_nfev"],
        "speedup_vs_solve_ivp": round(speedup, 2),
        "plain_estimated_s": round(wall * speedup, 1),
        "targets": {"identify_wall_s": {"target": TARGET_IDENTIFY_WALL_S, "met": bool(wall <= TARGET_IDENTIFY_WALL_S)}},
    }
