"""Plant simulator core: initial equilibrium, determinism, sample protocol, faults end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eha_common.errors import InvalidCommandError, ParameterError
from eha_plant_sim import model
from eha_plant_sim.config import PlantParams
from eha_plant_sim.errors import FaultSpecError
from eha_plant_sim.faults import GainFault
from eha_plant_sim.integrator import ZohIntegrator
from eha_plant_sim.simulator import PlantSimulator, SimulatorConfig, static_equilibrium

PARAMS = PlantParams.from_config()


def quiet(**overrides) -> SimulatorConfig:
    noise_off = {f"sensors.{c}_std": 0.0 for c in ("position", "p1", "p_head", "p_rod")}
    return SimulatorConfig.from_config({**noise_off, **overrides})


def test_static_equilibrium_is_computed_from_the_load() -> None:
    x0 = static_equilibrium(PARAMS, 0.25)
    ph = 196.133 / 1.26e-3  # F_load / A_h = 155 661.1 Pa (20 kgf on the head area)
    np.testing.assert_allclose(x0, [0.0, 0.25, ph, ph, 0.0], rtol=1e-12)
    r = model.f(0.0, x0, 0.0, PARAMS)
    assert abs(r[0]) < 1e-9 and np.all(r[1:] == 0.0)


def test_equilibrium_holds_against_an_independent_stiff_solution() -> None:
    x0 = static_equilibrium(PARAMS, 0.25)
    ref = solve_ivp(
        lambda t, x: model.f(t, x, 0.0, PARAMS),
        (0.0, 1.0),
        x0,
        method="Radau",
        rtol=1e-10,
        atol=1e-12,
        jac=lambda t, x: model.jacobian(t, x, 0.0, PARAMS),
    )
    assert abs(ref.y[1, -1] - 0.25) < 1e-9
    sim = PlantSimulator(quiet())
    rec = sim.run(np.zeros(1000))
    assert np.max(np.abs(rec.truth[:, 1] - 0.25)) < 1e-9
    assert np.max(np.abs(rec.truth[:, 2:] - x0[2:])) < 1e-3  # Pa


def test_no_equilibrium_is_a_clear_error() -> None:
    with pytest.raises(ParameterError, match=r"initial\.position.*stroke"):
        static_equilibrium(PARAMS, 0.6)
    with pytest.raises(ParameterError, match=r"model\.load_force"):
        static_equilibrium(PARAMS.replace(load_force=-10.0), 0.25)
    with pytest.raises(ParameterError, match="relief pressure"):
        static_equilibrium(PARAMS.replace(load_force=6000.0), 0.25)  # 6000 N / A_h = 47.6 bar > 40 bar


def test_step_response_matches_radau_per_interval() -> None:
    """0.2 s at +3 V then 0.1 s at -3 V, against solve_ivp Radau restarted every 1 ms (rtol 1e-9)."""
    u = np.r_[np.full(200, 3.0), np.full(100, -3.0)]
    sim = PlantSimulator(quiet())
    rec = sim.run(u)
    x = sim.initial_state.copy()
    ref = [x]
    atol = np.array([1e-9, 1e-12, 1e-3, 1e-3, 1e-3])
    for v in u[:-1]:
        ua = np.array([v, 1 if v >= 0 else -1])
        x = solve_ivp(
            lambda t, y, ua=ua: model.f(t, y, ua, PARAMS),
            (0, 1e-3),
            x,
            method="Radau",
            rtol=1e-9,
            atol=atol,
            jac=lambda t, y, ua=ua: model.jacobian(t, y, ua, PARAMS),
        ).y[:, -1]
        ref.append(x)
    ref = np.array(ref)
    assert np.max(np.abs(rec.truth[:, 1] - ref[:, 1])) < 2e-5  # m (2 SDIRK2 substeps, docs/model.md)
    assert rec.truth[200, 1] > 0.25 + 0.02 and rec.truth[-1, 1] < rec.truth[200, 1]  # up, then down


def test_truth_equals_the_integrator_kernel() -> None:
    u = np.sin(np.arange(500) * 0.02) * 4.0
    sim = PlantSimulator(SimulatorConfig.from_config())
    rec = sim.run(u)
    direct = ZohIntegrator(PARAMS, 1e-3, 2).simulate(sim.initial_state, u)
    np.testing.assert_array_equal(rec.truth, direct[:-1])
    np.testing.assert_array_equal(sim.state, direct[-1])


def test_same_seed_same_numbers_other_seed_other_noise() -> None:
    u = np.r_[np.full(150, 2.0), np.full(150, -1.0)]
    a = PlantSimulator(SimulatorConfig.from_config({"seed": 5})).run(u)
    b = PlantSimulator(SimulatorConfig.from_config({"seed": 5})).run(u)
    c = PlantSimulator(SimulatorConfig.from_config({"seed": 6})).run(u)
    np.testing.assert_array_equal(a.measured, b.measured)
    np.testing.assert_array_equal(a.truth, c.truth)
    assert not np.array_equal(a.measured, c.measured)


def test_first_sample_draws_from_the_first_spawned_generator() -> None:
    sim = PlantSimulator(SimulatorConfig.from_config({"seed": 11}))
    s = sim.measure(0)
    rng = np.random.default_rng(np.random.SeedSequence(11).spawn(2)[0])
    expected = sim.initial_state[1:] + np.array([0.015, 2e5, 2e5, 2e5]) * rng.standard_normal(4)
    np.testing.assert_array_equal(s.values(), expected)
    assert s.t == 0.0 and s.k == 0 and s.valid == (True, True, True, True) and s.position_fault == 0.0


def test_measure_is_cached_and_stepping_without_it_keeps_the_stream_aligned() -> None:
    a = PlantSimulator(SimulatorConfig.from_config())
    b = PlantSimulator(SimulatorConfig.from_config())
    for k in range(10):
        assert a.measure(k) is a.measure(k)
        a.step(1.0)
        b.step(1.0)  # b never measures samples 0..9 explicitly
    np.testing.assert_array_equal(a.measure(10).values(), b.measure(10).values())
    with pytest.raises(ValueError, match="simulator is at sample 10"):
        a.measure(3)


def test_reset_reproduces_the_run() -> None:
    sim = PlantSimulator(SimulatorConfig.from_config())
    first = sim.run(np.full(50, 1.5))
    sim.reset()
    again = sim.run(np.full(50, 1.5))
    np.testing.assert_array_equal(first.measured, again.measured)
    np.testing.assert_array_equal(first.truth, again.truth)


def test_non_finite_command_is_refused_by_the_core() -> None:
    sim = PlantSimulator(quiet())
    with pytest.raises(InvalidCommandError):
        sim.step(math.nan)
    assert sim.k == 0


def test_hold_closes_the_valves() -> None:
    sim = PlantSimulator(quiet())
    sim.run(np.full(100, 3.0))
    x = sim.state
    for _ in range(100):
        sim.step(5.0, hold=True)
    assert abs(sim.state[1] - x[1]) < 1e-3  # valves closed: the pump cannot move the piston


def test_gain_fault_end_to_end_and_injected_value() -> None:
    cfg = SimulatorConfig.from_config(
        {
            "faults.names": ["dead", "drop"],
            "faults.dead.kind": "gain",
            "faults.dead.start": 0.010,
            "faults.dead.value": 0.0,
            "faults.drop.kind": "dropout",
            "faults.drop.sensor": "p1",
            "faults.drop.start": 0.020,
            "faults.drop.end": 0.025,
        }
    )
    assert cfg.faults[0] == GainFault(name="dead", start=0.010, value=0.0)
    sim = PlantSimulator(cfg)
    rec = sim.run(np.full(30, 2.0))
    healthy = PlantSimulator(SimulatorConfig.from_config()).run(np.full(30, 2.0))
    np.testing.assert_array_equal(rec.measured[:10, 0], healthy.measured[:10, 0])
    assert np.all(rec.measured[10:, 0] == 0.0)  # gain 0 from t = 10 ms: the sensor reads 0
    np.testing.assert_array_equal(rec.fault[10:, 0], -healthy.measured[10:, 0])  # faulty - healthy
    np.testing.assert_array_equal(rec.valid[:, 1], (rec.t < 0.020 - 1e-12) | (rec.t >= 0.025 - 1e-12))
    assert np.all(np.isnan(rec.measured[20:25, 1])) and np.all(np.isnan(rec.fault[20:25, 1]))
    np.testing.assert_array_equal(rec.truth, healthy.truth)  # sensor faults never touch the plant


def test_seed_time_grid_hits_the_onsets_exactly() -> None:
    sim = PlantSimulator(SimulatorConfig.from_config())
    assert sim.time_of(9000) == 9.0 and sim.time_of(12000) == 12.0 and sim.time_of(15000) == 15.0
    assert sim.stamp_ns(9000) == 9_000_000_000


def test_bad_configuration_names_the_parameter() -> None:
    with pytest.raises(ParameterError, match=r"sensors\.position_std"):
        SimulatorConfig.from_config({"sensors.position_std": -1.0})
    with pytest.raises(ParameterError, match="whole number of nanoseconds"):
        SimulatorConfig.from_config({"sample_period": 1.0000005e-3})
    with pytest.raises(ParameterError, match=r"did you mean 'integrator\.substeps'"):
        SimulatorConfig.from_config({"integrator.substep": 3})
    with pytest.raises(FaultSpecError, match=r"'faults\.x\.kind' belong to no fault"):
        SimulatorConfig.from_config({"faults.x.kind": "gain"})
