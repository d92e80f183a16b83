"""ZOH integrator accuracy against a tight-tolerance scipy Radau solution, and its error handling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eha_plant_sim import model
from eha_plant_sim.config import PlantParams
from eha_plant_sim.errors import IntegrationError
from eha_plant_sim.integrator import ZohIntegrator

P = PlantParams.from_config()
DT = 1e-3


def exercising_input(duration: float, hold_ms: int) -> np.ndarray:
    """Both valve modes, relief at both end stops, standstill; piecewise constant over `hold_ms` ms."""
    t = np.arange(int(duration / DT)) * DT
    T = duration
    u = np.where(t < 0.15 * T, 4.0 * np.sin(2 * np.pi * 0.3 * t), 0.0)
    u = np.where((t >= 0.15 * T) & (t < 0.32 * T), 8.0, u)  # extend into the top stop: relief
    u = np.where((t >= 0.32 * T) & (t < 0.40 * T), 0.0, u)  # standstill
    u = np.where((t >= 0.40 * T) & (t < 0.65 * T), -6.0, u)  # retract into the bottom stop: relief
    late = 3 * np.sign(np.sin(2 * np.pi * 0.5 * t)) + 1.5 * np.sin(2 * np.pi * 2 * t)
    u = np.where(t >= 0.65 * T, late, u)
    # Hold each value for hold_ms so the reference can integrate whole pieces in one call.
    return np.repeat(u[::hold_ms], hold_ms)[: t.size]


def radau_reference(x0: np.ndarray, u: np.ndarray, hold_ms: int) -> np.ndarray:
    """solve_ivp Radau at rtol 1e-9 over each constant piece, pressures projected onto the floor."""
    pa = P.to_array()
    out = [x0]
    x = x0.copy()
    atol = np.array([1e-9, 1e-10, 1e-2, 1e-2, 1e-2])
    for k in range(0, u.size, hold_ms):
        uk = float(u[k])
        t_eval = np.arange(1, hold_ms + 1) * DT
        sol = solve_ivp(
            lambda _t, xx, uk=uk: model.f(0.0, xx, uk, pa),
            (0.0, hold_ms * DT),
            x,
            method="Radau",
            rtol=1e-9,
            atol=atol,
            t_eval=t_eval,
            jac=lambda _t, xx, uk=uk: model.jacobian(0.0, xx, uk, pa),
        )
        assert sol.success, sol.message
        ys = sol.y.T.copy()
        ys[:, 2:] = np.maximum(ys[:, 2:], P.pressure_floor)
        out.extend(ys)
        x = ys[-1]
    return np.array(out)


@pytest.mark.slow
def test_accuracy_against_radau_30s() -> None:
    # Issue target: over 30 s, max position error <= 1 mm and pressure RMS error <= 1 bar.
    hold_ms = 20
    u = exercising_input(30.0, hold_ms)
    x0 = np.array([0.0, 0.25, 2e5, 1.6e5, 0.0])
    ref = radau_reference(x0, u, hold_ms)
    X = ZohIntegrator(P, DT, 2).simulate(x0, u)
    assert ref.shape == X.shape
    pos_err = np.max(np.abs(X[:, 1] - ref[:, 1]))
    p_rms = np.sqrt(np.mean((X[:, 2:] - ref[:, 2:]) ** 2, axis=0)) / 1e5
    print(f"max position error {pos_err * 1e3:.4f} mm, pressure RMS error {p_rms} bar")
    assert pos_err <= 1e-3
    assert np.all(p_rms <= 1.0)
    # The input really exercised relief (both stops) and standstill.
    assert np.max(ref[:, 2]) > P.relief_pressure
    assert np.max(ref[:, 1]) > P.stroke - 1e-3 and np.min(ref[:, 1]) < 1e-3


def test_step_and_simulate_agree_and_are_deterministic() -> None:
    integ = ZohIntegrator(P, DT, 2)
    u = exercising_input(1.0, 5)
    x0 = np.array([0.0, 0.25, 2e5, 1.6e5, 0.0])
    X = integ.simulate(x0, u)
    x = x0
    for k in range(50):
        x = integ.step(x, float(u[k]))
    np.testing.assert_array_equal(x, X[50])
    np.testing.assert_array_equal(X, integ.simulate(x0, u))


def test_invalid_arguments_and_non_finite_state() -> None:
    with pytest.raises(ValueError, match="dt"):
        ZohIntegrator(P, 0.0, 2)
    with pytest.raises(ValueError, match="substeps"):
        ZohIntegrator(P, DT, 0)
    integ = ZohIntegrator(P, DT, 1)
    with pytest.raises(IntegrationError, match="non-finite"):
        integ.step(np.array([np.nan, 0.25, 2e5, 1.6e5, 0.0]), 1.0)


def test_a_valve_switch_in_the_stiction_band_is_solved_not_taken_from_a_failed_newton() -> None:
    """A state of a closed-loop run (multi-step reference, friction 0.72x, bulk modulus 1.08x, load 1.11x):
    retracting at 24 mm/s when the command crosses 0 V, so the valves switch to extension while the piston
    enters the stiction band. Full Newton steps cycle across v = 0 there down to h / 256; the integrator used
    to take the last iterate (v = -5.5 m/s, P_r = 990 bar after 1 ms: a state no EHA reaches). The damped
    fallback solves it: one ZOH interval (2 sub-steps, the default) agrees with Radau at rtol 1e-10 within
    1 mm/s in velocity, 1 um in position and 0.5 bar in every pressure (the SDIRK2 truncation error over a
    stiff transient; the old result was off by 5.5 m/s and 980 bar)."""
    import dataclasses

    from eha_plant_sim.integrator import mode_for, zoh_step_kernel

    friction = 0.7240559373210537
    plant = dataclasses.replace(
        P,
        load_force=218.64511718373896,
        bulk_modulus_max=1615450907.0242226,
        **{n: getattr(P, n) * friction for n in ("viscous_up", "viscous_down", "coulomb_up", "coulomb_down")},
        **{n: getattr(P, n) * friction for n in ("stiction_up", "stiction_down")},
    )
    p = plant.to_array()
    x0 = np.array([-2.3829044537502196e-02, 2.4813212060096176e-01, 1.4130408336449165e06, 4.0357608912944992e05,
                   1.0947197265007994e06])  # fmt: skip
    voltage = 2.2959284080690395e-02
    mode = mode_for(voltage)
    got = zoh_step_kernel(x0, voltage, mode, DT, 2, p)
    sol = solve_ivp(
        lambda t, y: model.rhs_jac(y, voltage, mode, p, False)[0],
        (0.0, DT),
        x0,
        method="Radau",
        rtol=1e-10,
        atol=[1e-9, 1e-12, 1e-3, 1e-3, 1e-3],
        jac=lambda t, y: model.rhs_jac(y, voltage, mode, p, True)[1],
    )
    assert sol.status == 0
    ref = sol.y[:, -1]
    assert abs(got[0] - ref[0]) <= 1e-3
    assert abs(got[1] - ref[1]) <= 1e-6
    np.testing.assert_allclose(got[2:], ref[2:], rtol=0.0, atol=0.5e5)
