"""EKBUIO on the in-process plant with seeded sensor noise at the seed's R_k (issue acceptance figures).

Noise: position 0.015 m, pressures 2 bar (std). No-fault runs close the loop on the noisy position
reading; fault runs close it on the true position (what a working FTC provides), so that the trajectory
keeps the seed's shape while the observer sees the faulty sensor. Every figure below is printed in the
test output (-s) and tabulated in docs/observer.md.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from scipy.stats import chi2

from eha_observer.config import DetectorConfig, ObserverConfig
from eha_observer.detector import detect, sweep
from eha_observer.ekbuio import Ekbuio, make_observer
from eha_observer.errors import MeasurementError, ObserverError
from eha_observer.testbench import simulate
from eha_plant_sim.config import PlantParams
from eha_plant_sim.simulator import static_equilibrium

from .conftest import Case

NO_FAULT = ("sine", "saw", "multistep")
FAULTS = ("additive", "dead_sensor", "degraded")
CAL = 2000  # samples of the 2 s start-up calibration (config/observer.yaml)


@pytest.mark.parametrize("name", NO_FAULT)
def test_no_fault_sensor_fault_estimate_stays_below_seed_bound(cases: Callable[[str], Case], name: str) -> None:
    # Seed Fig 9b: |d^s| bounded by 0.03 m without a fault.
    c = cases(name)
    dmax = float(np.max(np.abs(c.est.sensor_fault)))
    print(
        f"{name}: max |d^s| = {dmax * 1e3:.1f} mm, std after calibration {c.est.sensor_fault[CAL:].std() * 1e3:.2f} mm"
    )
    assert dmax <= 0.03


@pytest.mark.parametrize("name", NO_FAULT + FAULTS)
def test_pressure_estimates(cases: Callable[[str], Case], name: str) -> None:
    c = cases(name)
    err = c.est.state[1:, 2:5] - c.run.truth[1:, 2:5]
    rms = np.sqrt(np.mean(err**2, axis=0))
    print(f"{name}: pressure RMS error [P1, Ph, Pr] = {np.round(rms / 1e5, 3)} bar (measurement noise 2 bar)")
    assert np.all(rms <= 2e5)
    # The filter does filter: well below the 2 bar of a raw reading.
    assert np.all(rms <= 0.5e5)


@pytest.mark.parametrize("name", NO_FAULT)
def test_time_averaged_nis_is_consistent(cases: Callable[[str], Case], name: str) -> None:
    c = cases(name)
    nis, dof = c.est.nis[1:], c.est.dof[1:]
    n = nis.size
    lo, hi = chi2.ppf([0.025, 0.975], dof.sum()) / n
    print(f"{name}: mean NIS {nis.mean():.4f} with {dof.mean():.0f} dof, 95 % band [{lo:.4f}, {hi:.4f}]")
    assert np.all(dof == 4)
    assert lo <= nis.mean() <= hi


def test_additive_step_fault_is_identified_within_50_ms(cases: Callable[[str], Case]) -> None:
    c = cases("additive")
    assert c.onset is not None
    b = 0.05
    d = c.est.sensor_fault[c.onset :]
    band = np.abs(d - b) <= 0.1 * b
    first = int(np.argmax(band))
    after = band[50:]
    mean_after = float(d[50:1000].mean())
    print(
        f"additive {b} m: first within 10 % after {first} ms, within 10 % at 50 ms: {bool(band[50])}, "
        f"fraction of samples within 10 % from 50 ms on {after.mean():.3f}, "
        f"mean over [50 ms, 1 s] {mean_after * 1e3:.2f} mm, residual std {d[50:].std() * 1e3:.2f} mm"
    )
    assert band.any() and first <= 50
    assert band[50]
    assert abs(mean_after - b) <= 0.02 * b  # unbiased once settled
    # The noise floor: 15 mm readings filtered with tau = 10 ms leave ~3.3 mm std, so not every sample
    # can sit inside +-5 mm; at least 80 % do (docs/observer.md, trade-off table).
    assert after.mean() >= 0.8


@pytest.mark.parametrize(("name", "gain"), [("dead_sensor", 0.0), ("degraded", 0.7)])
def test_gain_fault_tracks_minus_one_minus_gain_times_position(
    cases: Callable[[str], Case], name: str, gain: float
) -> None:
    c = cases(name)
    assert c.onset is not None
    sl = slice(c.onset + 50, None)
    target = (gain - 1.0) * c.run.truth[sl, 1]  # d = (g - 1) x on the noise-free reading
    np.testing.assert_allclose(c.run.nominal_fault[sl], target, rtol=0, atol=1e-12)
    d = c.est.sensor_fault[sl]
    rel = np.sqrt(np.mean((d - target) ** 2)) / np.sqrt(np.mean(target**2))
    bias = abs(np.mean(d - target)) / np.sqrt(np.mean(target**2))
    print(f"{name}: d^s tracks (g - 1) x with RMS error {rel * 100:.2f} % (bias {bias * 100:.2f} %)")
    assert rel <= 0.1
    assert bias <= 0.02


@pytest.mark.parametrize("name", FAULTS)
def test_position_estimate_survives_the_fault(cases: Callable[[str], Case], name: str) -> None:
    c = cases(name)
    assert c.onset is not None
    seg = slice(c.onset, c.onset + 20_000)
    assert c.est.state[seg].shape[0] == 20_000  # the fault is active for 20 s of the run
    err = np.abs(c.est.state[seg, 1] - c.run.truth[seg, 1])
    print(f"{name}: max |x_est - x| over 20 s of fault = {err.max() * 1e3:.2f} mm")
    assert err.max() <= 0.005


def test_kappa_sweep_reproduces_the_seed_shape(cases: Callable[[str], Case]) -> None:
    # Seed Section 5.1.3 / Fig 9a: kappa = 1.2 misses the fault, 0.01 gives false alarms, 0.03 is right.
    c = cases("additive")
    assert c.onset is not None
    res = sweep(c.est.sensor_fault, [1.2, 0.01, 0.03], onset=c.onset)
    assert res.flagged_before is not None and res.first_flag_after is not None
    assert res.detection_delay is not None
    print(
        f"kappa 1.2: flagged {res.flagged[0]}; kappa 0.01: {res.flagged_before[1]} false-alarm samples; "
        f"kappa 0.03: {res.flagged_before[2]} false alarms, detected after {res.detection_delay[2]} ms"
    )
    assert res.flagged[0] == 0
    assert res.flagged_before[1] > 0
    assert res.flagged_before[2] == 0 and res.first_flag_after[2] >= c.onset
    flags = detect(c.est.sensor_fault, DetectorConfig(kappa=0.03))
    assert not flags[: c.onset].any() and flags[c.onset :].any()


def test_state_estimate_is_decoupled_from_the_position_sensor(cases: Callable[[str], Case]) -> None:
    # The same run without the fault (same seed, same truth-fed loop, so identical pressures and commands):
    # after the calibration the plant-state estimate must not depend on the position readings at all.
    c = cases("additive")
    assert c.onset is not None
    twin = simulate("sine", 17.0, seed=4, feedback="truth")
    n = twin.t.size
    np.testing.assert_array_equal(twin.measured[:, 1:], c.run.measured[:n, 1:])
    est = make_observer().run(twin.measured, twin.u_prev, twin.valid)
    np.testing.assert_array_equal(est.state[:, :5], c.est.state[:n, :5])
    assert np.all(est.state[: c.onset, 5] == c.est.state[: c.onset, 5])
    assert np.all(est.state[c.onset + 10 : n, 5] != c.est.state[c.onset + 10 : n, 5])


@pytest.mark.parametrize("source", ["prior", "sensor"])
def test_calibration_averages_the_position_of_a_piston_at_rest(source: str) -> None:
    # At rest the position is a constant measured in white noise. With the known start position x0 +- s0
    # (prior) the estimate after n readings is the precision-weighted mean (x0/s0^2 + sum y/R) / (1/s0^2 + n/R)
    # and P_xx = 1 / (1/s0^2 + n/R); from the first reading (sensor) it is the sample mean, P_xx = R / n
    # (recursive least squares), up to the tiny Q_c[x] and the weak position information in the pressures.
    # Meanwhile the fault channel runs from the first sample: d^s is the first-order filter of y - x^_{k|k-1}.
    params = PlantParams.from_config()
    cfg = ObserverConfig.from_config({"initial.position_source": source, "initial.position": 0.3})
    obs = Ekbuio(cfg, params)
    x = static_equilibrium(params, 0.3)
    rng = np.random.default_rng(8)
    Y = x[[1, 2, 3, 4]] + np.array([0.015, 2e5, 2e5, 2e5]) * rng.standard_normal((2000, 4))
    res = obs.run(Y, np.zeros(2000))
    assert np.all(res.calibrating)
    R, s0 = 0.015**2, cfg.initial_position_std
    if source == "prior":
        info = 1.0 / s0**2 + 2000 / R
        expect = (0.3 / s0**2 + Y[:, 0].sum() / R) / info
    else:
        info = 2000 / R
        expect = Y[:, 0].mean()
    assert res.state[-1, 1] == pytest.approx(expect, abs=2e-5)
    assert res.covariance[-1, 1, 1] == pytest.approx(1.0 / info, rel=0.02)
    g = cfg.fault_gain
    d = np.zeros(2000)
    first = 0 if source == "prior" else 1  # from the sensor, the first reading initialises and is not reused
    prev_x = 0.3 if source == "prior" else Y[0, 0]
    for k in range(first, 2000):
        dk_1 = d[k - 1] if k > 0 else 0.0
        d[k] = dk_1 + g * (Y[k, 0] - prev_x - dk_1)
        prev_x = res.state[k, 1]
    # x^_{k|k-1} is x^_{k-1} moved by v^ dt (v^ ~ mm/s while P_xx is large): a few um in the first samples.
    np.testing.assert_allclose(res.sensor_fault, d, rtol=0, atol=1e-5)
    assert np.max(np.abs(res.sensor_fault)) < 0.03  # armed from the first sample, and quiet


def test_start_up_gate_bounds_come_from_the_plant_speed_limit() -> None:
    # The allowances are the piston's travel at its top speed (steady motion at +-command_limit, relief-
    # limited): per sample and over the fault channel's time constant. ~0.36 m/s on this plant.
    from eha_observer.ekbuio import max_speed
    from eha_plant_sim.envelope import steady_state

    params = PlantParams.from_config()
    obs = Ekbuio(ObserverConfig(), params)
    v = max(abs(steady_state(params, 10.0).velocity), abs(steady_state(params, -10.0).velocity))
    assert max_speed(params) == v
    assert 0.3 < v < 0.4
    gate, jump, drift = obs.calibration_bounds
    assert gate == 4.0
    assert jump == pytest.approx(v * 1e-3, rel=1e-12)
    assert drift == pytest.approx(v * 0.010, rel=1e-12)


def test_a_jump_at_start_up_is_rejected_by_the_calibration() -> None:
    # A piston at rest at its known start position; the reading jumps by 0.1 m at sample 500 (a jump the
    # piston cannot make in 1 ms: 0.36 mm at its top speed). The calibration ignores it (estimate stays within
    # its noise of the truth), the fault channel sees it at once.
    params = PlantParams.from_config()
    cfg = ObserverConfig.from_config({"initial.position": 0.3})
    obs = Ekbuio(cfg, params)
    x = static_equilibrium(params, 0.3)
    rng = np.random.default_rng(9)
    Y = x[[1, 2, 3, 4]] + np.array([0.015, 2e5, 2e5, 2e5]) * rng.standard_normal((2000, 4))
    Y[500:, 0] += 0.1
    res = obs.run(Y, np.zeros(2000))
    assert np.max(np.abs(res.state[:, 1] - 0.3)) < 1.5e-3
    flags = np.abs(res.sensor_fault) > 0.03
    assert not flags[:500].any() and flags[505:].all()
    assert res.sensor_fault[-1] == pytest.approx(0.1, abs=0.012)


def test_step_api_equals_batch_run_with_dropouts_and_bad_samples(cases: Callable[[str], Case]) -> None:
    c = cases("sine")
    n = 2600
    Y = c.run.measured[:n].copy()
    valid = np.ones((n, 4), dtype=bool)
    valid[300:320] = False  # a 20 ms dropout of every channel: predict-only steps
    valid[2100:2130, 0] = False  # position missing after calibration: d^s held
    Y[500, 2] = np.nan
    Y[600, 1] = np.inf
    Y[700, 3] = 5e7  # 500 bar: out of the plausible range
    Y[2200, 0] = 3.0  # 3 m: out of range
    batch_obs = make_observer()
    batch = batch_obs.run(Y, c.run.u_prev[:n], valid)
    obs = make_observer()
    for k in range(n):
        e = obs.step(Y[k], valid[k], float(c.run.u_prev[k]))
        np.testing.assert_array_equal(e.state, batch.state[k])
        np.testing.assert_array_equal(e.covariance, batch.covariance[k])
        np.testing.assert_array_equal(e.used, batch.used[k])
        assert e.nis == batch.nis[k] or (np.isnan(e.nis) and np.isnan(batch.nis[k]))
    assert np.all(np.isnan(batch.nis[300:320])) and np.all(batch.dof[300:320] == 0)
    # d^s is held (random walk) apart from the pressure update's correction through its correlation with x_p.
    assert np.max(np.abs(batch.sensor_fault[2100:2130] - batch.sensor_fault[2099])) < 5e-6
    assert not batch.used[500, 2] and not batch.used[600, 1] and not batch.used[700, 3] and not batch.used[2200, 0]
    assert batch.dof[500] == 3 and np.isnan(batch.innovation[500, 2])
    for o in (obs, batch_obs):
        np.testing.assert_array_equal(o.exclusions.nonfinite, [0, 1, 1, 0])
        np.testing.assert_array_equal(o.exclusions.out_of_range, [1, 0, 0, 1])
        np.testing.assert_array_equal(o.exclusions.missing, [50, 20, 20, 20])
    # The dropouts cost nothing lasting: pressures still within a fraction of a bar afterwards.
    err = np.abs(batch.state[400:n, 2:5] - c.run.truth[400:n, 2:5])
    assert np.sqrt(np.mean(err**2)) < 0.3e5


def test_bad_inputs_raise_clear_errors() -> None:
    obs = make_observer()
    with pytest.raises(MeasurementError, match=r"shape \(4,\)"):
        obs.step(np.zeros(3))
    # Started from the first reading, an unusable position cannot initialise; from the known start position it can.
    from_reading = make_observer(ObserverConfig.from_config({"initial.position_source": "sensor"}))
    with pytest.raises(ObserverError, match="position reading"):
        from_reading.step(np.array([np.nan, 1e5, 1e5, 0.0]))
    assert make_observer().step(np.array([np.nan, 1e5, 1e5, 0.0])).position == 0.25
    obs.step(np.array([0.25, 1.6e5, 1.6e5, 0.0]))
    with pytest.raises(MeasurementError, match="not finite"):
        obs.step(np.array([0.25, 1.6e5, 1.6e5, 0.0]), voltage=float("nan"))
    with pytest.raises(MeasurementError, match="u_prev"):
        make_observer().run(np.zeros((5, 4)), np.zeros(4))


def test_tradeoff_noise_falls_and_delay_grows_with_tau() -> None:
    # docs/observer.md table, one short seed: the raw residual (tau 0, the seed's eq 29) is the noisiest
    # and fastest; a longer time constant is quieter and slower.
    from eha_observer.tradeoff import tradeoff

    rows = tradeoff([0.0, 0.01, 0.03], seeds=[9], duration=4.0, onset=3.0)
    std = [r.std_d for r in rows]
    delay = [r.delay_kappa_003 for r in rows]
    assert std[0] > std[1] > std[2]
    assert std[0] == pytest.approx(0.015, rel=0.1)  # tau 0: the full position noise
    assert 0 <= delay[0] <= delay[1] <= delay[2]
    assert rows[0].above_1cm_before_fault > rows[1].above_1cm_before_fault


def test_covariance_stays_symmetric_and_positive_definite(cases: Callable[[str], Case]) -> None:
    from eha_observer.kernels import STATE_SCALE

    for name in ("sine", "additive"):
        P = cases(name).est.covariance[1:]
        np.testing.assert_array_equal(P, np.swapaxes(P, 1, 2))
        ev = np.linalg.eigvalsh(P / np.outer(STATE_SCALE, STATE_SCALE))
        assert np.all(ev[: CAL - 1, 0] >= 0.0)  # calibration: PSD (P_dd starts at 0)
        assert np.all(ev[CAL:, 0] > 0.0), name  # afterwards positive definite
