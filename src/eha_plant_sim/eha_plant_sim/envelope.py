"""Feasible operating envelope of the EHA, computed from the model's steady states.

A steady state at constant command V is a root of eq 8 with dv/dt = dP/dt = 0 at a fixed mid-stroke
position (the chamber volumes only scale the transients). Solved with scipy's hybrid Powell method from a
flow-balance first guess; the simulated trajectory converges to the same point (tests check both).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, root

from eha_common.errors import EhaError
from eha_plant_sim.config import PlantParams
from eha_plant_sim.integrator import ZohIntegrator, mode_for
from eha_plant_sim.model import FloatArray, rhs_jac


@dataclass(frozen=True)
class SteadyState:
    """Steady motion at a constant command: velocity m/s and the three pressures in Pa."""

    voltage: float
    velocity: float
    p1: float
    p_head: float
    p_rod: float


@dataclass(frozen=True)
class Envelope:
    """Speed limits of the actuator and the commands that reach them."""

    max_extension_speed: float  # m/s at +command_limit
    max_retraction_speed: float  # m/s (magnitude) at -command_limit
    extension_relief_voltage: float  # V at which P1 reaches the relief pressure while extending
    retraction_relief_voltage: float  # V (magnitude) at which P1 reaches the relief pressure while retracting
    extension_gain: float  # m/s per V below relief (flow balance D k_s / 60 / A_h)
    retraction_gain: float  # m/s per V below relief (flow balance D k_s / 60 / A_r)


def steady_state(params: PlantParams, voltage: float, position: float | None = None) -> SteadyState:
    """Steady state at constant `voltage` (V), piston held away from the end stops at `position` (m).

    Solves f(x) = 0 for x = [v, P1, Ph, Pr] (eq 8 rows 1, 3, 4, 5). Raises EhaError if it does not converge.
    """
    p = params.to_array()
    mode = mode_for(voltage)
    xp = 0.5 * params.stroke if position is None else position
    area = params.area_head if voltage >= 0 else params.area_rod
    q = params.pump_displacement * params.motor_gain * min(abs(voltage), params.command_limit) / 60.0
    v0 = np.sign(voltage) * q / area if voltage != 0 else 0.0
    scale = np.array([1.0, 1e6, 1e6, 1e6])

    def residual(z: FloatArray) -> FloatArray:
        x = np.array([z[0], xp, z[1] * 1e6, z[2] * 1e6, z[3] * 1e6])
        dx, _ = rhs_jac(x, float(voltage), mode, p, False)
        # Scale rows to comparable magnitudes: accelerations ~ forces / m, pressure rates ~ beta/V * flow.
        return np.array([dx[0] * params.piston_mass, dx[2] * 1e-9, dx[3] * 1e-9, dx[4] * 1e-9])

    # Warm start from a simulation: the root finder alone can stall on the relief / Cv / friction kinks,
    # and where it does, the simulated end point (checked to be at rest in the moving frame) is the answer.
    integ = ZohIntegrator(params, 1e-3, 2)
    x = np.array([v0, xp, 1e6, 5e5, 5e5])
    traj = integ.simulate(x, np.full(1000, float(voltage)))
    x = traj[-1]
    z0 = np.array([x[0], x[2], x[3], x[4]]) / scale
    sol = root(residual, z0, method="hybr", options={"xtol": 1e-12})
    if sol.success and np.max(np.abs(residual(sol.x))) < 1e-6:
        v, p1, ph, pr = sol.x * scale
    else:
        drift = np.abs(traj[-1] - traj[-101])
        if drift[0] > 1e-5 or np.max(drift[2:]) > 1e2:
            raise EhaError(f"steady state at {voltage} V did not converge: {sol.message}")
        v, p1, ph, pr = x[0], x[2], x[3], x[4]
    return SteadyState(float(voltage), float(v), float(p1), float(ph), float(pr))


def envelope(params: PlantParams) -> Envelope:
    """Speed limits and relief-onset commands (bisection on P1(V) = P_rel)."""
    lim = params.command_limit

    def relief_margin(voltage: float) -> float:
        return steady_state(params, voltage).p1 - params.relief_pressure

    v_ext = steady_state(params, lim).velocity
    v_ret = -steady_state(params, -lim).velocity
    ext_v = brentq(relief_margin, 0.3, lim, xtol=1e-4) if relief_margin(lim) > 0 else lim
    ret_v = -brentq(relief_margin, -lim, -0.3, xtol=1e-4) if relief_margin(-lim) > 0 else lim
    q_per_volt = params.pump_displacement * params.motor_gain / 60.0
    return Envelope(
        max_extension_speed=float(v_ext),
        max_retraction_speed=float(v_ret),
        extension_relief_voltage=float(ext_v),
        retraction_relief_voltage=float(ret_v),
        extension_gain=q_per_volt / params.area_head,
        retraction_gain=q_per_volt / params.area_rod,
    )


if __name__ == "__main__":  # pragma: no cover - documentation helper: python -m eha_plant_sim.envelope
    prm = PlantParams.from_config()
    env = envelope(prm)
    print(env)
    for volt in (-10.0, -2.0, -1.0, -0.5, 0.5, 1.0, 3.0, 5.0, 10.0):
        s = steady_state(prm, volt)
        bar = (s.p1 / 1e5, s.p_head / 1e5, s.p_rod / 1e5)
        print(f"{volt:6.1f} V  v = {s.velocity:8.4f} m/s  P1, Ph, Pr = {bar[0]:6.2f}, {bar[1]:6.2f}, {bar[2]:6.2f} bar")
