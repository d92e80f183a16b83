"""Compiled EKBUIO kernels against the plant integrator, finite differences, closed forms and the numpy
reference implementation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eha_observer import kernels, reference
from eha_observer.config import ObserverConfig
from eha_observer.uio import seed_decoupling
from eha_plant_sim.config import PlantParams
from eha_plant_sim.integrator import zoh_step_kernel
from eha_plant_sim.simulator import static_equilibrium

PARAMS = PlantParams.from_config()
P_ARR = PARAMS.to_array()
DT = 1e-3
DEC = seed_decoupling()
C = np.ascontiguousarray(DEC.C_k)
EBAR = np.ascontiguousarray(DEC.E_bar[:, DEC.fault_row])
S6 = kernels.STATE_SCALE
SY = kernels.OUTPUT_SCALE


def _moving_state(voltage: float, seconds: float = 0.4) -> np.ndarray:
    """Plant state after `seconds` at a constant command from rest at mid-stroke (steady motion)."""
    x = static_equilibrium(PARAMS, 0.25)
    mode = 1 if voltage >= 0 else -1
    for _ in range(round(seconds / DT)):
        x = zoh_step_kernel(x, voltage, mode, DT, 2, P_ARR)
    return x


def _spd(rng: np.random.Generator, scale: np.ndarray) -> np.ndarray:
    A = rng.standard_normal((6, 6))
    return (A @ A.T + 6 * np.eye(6)) * np.outer(scale, scale) * 0.1


@pytest.mark.parametrize(("voltage", "substeps"), [(2.0, 2), (-0.6, 2), (6.5, 3), (0.0, 1)])
def test_prediction_is_the_plant_integrator(voltage: float, substeps: int) -> None:
    x = _moving_state(voltage if voltage else 1.0)
    X = np.append(x, 0.01)
    mode = 1 if voltage >= 0 else -1
    Xp, _, st = kernels.predict(X, np.eye(6), voltage, mode, DT, substeps, P_ARR, np.zeros(6), False)
    assert st == kernels.STATUS_OK
    # Bit for bit the plant's own ZOH step: physics lives in one place.
    np.testing.assert_array_equal(Xp[:5], zoh_step_kernel(x, voltage, mode, DT, substeps, P_ARR))
    assert Xp[5] == 0.01  # d^s: random walk, mean unchanged


def test_hold_prediction_is_the_plant_safe_state_step() -> None:
    # The plant's safe state (0 V, every valve closed, mode 0): the observer predicts it bit for bit, and it
    # differs from the prediction with the last command the controller sent (what the observer did before).
    x = _moving_state(2.0)
    X = np.append(x, 0.0)
    Xh, _, st = kernels.predict(X, np.eye(6), 0.0, 0, DT, 2, P_ARR, np.zeros(6), False)
    assert st == kernels.STATUS_OK
    np.testing.assert_array_equal(Xh[:5], zoh_step_kernel(x, 0.0, 0, DT, 2, P_ARR))
    Xc, _, _ = kernels.predict(X, np.eye(6), 2.0, 1, DT, 2, P_ARR, np.zeros(6), False)
    # Valves closed: within 1 ms the piston brakes (0.129 -> 0.067 m/s) and the head pressure drops by 2 bar.
    assert Xc[0] - Xh[0] > 0.03 and Xc[3] - Xh[3] > 1e5


def _fd_jacobian(x: np.ndarray, voltage: float, mode: int, substeps: int) -> np.ndarray:
    """Scaled central-difference Jacobian of the plant's ZOH map over one sample period."""
    Jfd = np.empty((5, 5))
    steps = np.array([1e-6, 1e-7, 2e1, 2e1, 2e1])  # m/s, m, Pa
    for j in range(5):
        e = np.zeros(5)
        e[j] = steps[j]
        fp = zoh_step_kernel(x + e, voltage, mode, DT, substeps, P_ARR)
        fm = zoh_step_kernel(x - e, voltage, mode, DT, substeps, P_ARR)
        Jfd[:, j] = (fp - fm) / (2 * steps[j])
    return Jfd * S6[None, :5] / S6[:5, None]


@pytest.mark.parametrize(
    ("start", "voltage", "substeps", "tol"),
    [(2.0, 2.0, 2, 1e-6), (-0.6, -0.6, 2, 1e-5), (3.0, 3.0, 4, 1e-6), (-0.3, -0.5, 2, 1e-3), (6.0, 8.0, 2, 1e-2)],
)
def test_covariance_propagator_is_the_jacobian_of_the_integrator_map(
    start: float, voltage: float, substeps: int, tol: float
) -> None:
    # With Q = 0, P_{k|k-1} = Phi P Phi^T; Phi must be d(ZOH map)/dx (the linearisation eq 36 integrates).
    # Steady motion: exact up to the finite differences; a command step (last two): the interpolated
    # stage-1 Jacobian costs up to ~1 % (docs/observer.md).
    x = _moving_state(start)
    mode = 1 if voltage >= 0 else -1
    Phi_fd = _fd_jacobian(x, voltage, mode, substeps)
    rng = np.random.default_rng(3)
    P0 = _spd(rng, np.ones(6))
    X = np.append(x, 0.0)
    _, Pp, st = kernels.predict(X, P0, voltage, mode, DT, substeps, P_ARR, np.zeros(6), False)
    assert st == kernels.STATUS_OK
    want = Phi_fd @ P0[:5, :5] @ Phi_fd.T
    err = np.linalg.norm(Pp[:5, :5] - want) / np.linalg.norm(want)
    assert err < tol, err
    np.testing.assert_allclose(Pp[:5, 5], Phi_fd @ P0[:5, 5], rtol=0, atol=tol * np.abs(P0[:5, 5]).max())
    assert Pp[5, 5] == P0[5, 5]


def test_process_noise_of_the_integrating_position_is_exact() -> None:
    # x_p' = v: Q on x_p alone adds h q per sub-step (trapezoid of a non-decaying mode), q dt per period.
    x = _moving_state(2.0)
    q = np.zeros(6)
    q[1] = 1.0  # scaled units, mm^2/s
    q[5] = 2.0
    _, Pp, _ = kernels.predict(np.append(x, 0.0), np.zeros((6, 6)), 2.0, 1, DT, 2, P_ARR, q, False)
    assert Pp[1, 1] == pytest.approx(DT, rel=1e-6)
    assert Pp[5, 5] == pytest.approx(2.0 * DT, rel=1e-12)


def _check_against_reference(X: np.ndarray, P_si: np.ndarray, y: np.ndarray, used: np.ndarray, voltage: float) -> None:
    cfg = ObserverConfig()
    qs = cfg.q_array() / S6**2
    rs = cfg.r_array() / SY**2
    mode = 1 if voltage >= 0 else -1
    for cal in (False, True):
        Ps = P_si / np.outer(S6, S6)
        Xk, Pks, st = kernels.predict(X, Ps, voltage, mode, DT, 2, P_ARR, qs, cal)
        assert st == 0
        Xr, Pr = reference.predict(X, P_si, voltage, mode, cfg, P_ARR, cal)
        np.testing.assert_allclose(Xk, Xr, rtol=1e-12, atol=1e-15)
        Pk = kernels.unscale_covariance(Pks)
        norm = np.sqrt(np.outer(np.diag(Pr), np.diag(Pr))) + 1e-300
        assert np.max(np.abs(Pk - Pr) / norm) < 1e-9
        Xu, Pus, nu, S, nis, dof, st = kernels.update(Xk, Pks, y, used, rs, C, EBAR, 0, cfg.fault_gain, cal)
        assert st == 0
        assert dof == int(used.sum())
        Xr2, Pr2, nur, Sr, nisr = reference.update(Xk, Pk, y, used, cfg, DEC, cal)
        np.testing.assert_allclose(Xu / S6, Xr2 / S6, rtol=0, atol=1e-9)
        Pu = kernels.unscale_covariance(Pus)
        norm = np.sqrt(np.outer(np.diag(Pr2), np.diag(Pr2))) + 1e-300
        assert np.max(np.abs(Pu - Pr2) / norm) < 1e-9
        np.testing.assert_allclose(nu, nur, rtol=1e-12)
        np.testing.assert_allclose(S, Sr, rtol=1e-12)
        assert nis == pytest.approx(nisr, rel=1e-10) if used.any() else math.isnan(nis)


@pytest.mark.parametrize(
    "used",
    [[1, 1, 1, 1], [0, 1, 1, 1], [1, 0, 1, 0], [1, 0, 0, 0], [0, 0, 0, 0]],
)
def test_kernels_equal_the_numpy_reference(used: list[int]) -> None:
    rng = np.random.default_rng(5)
    x = _moving_state(1.5)
    X = np.append(x, 0.004)
    P = _spd(rng, S6) * 0.01
    y = np.array([x[1] + 0.01, x[2] + 1e5, x[3] - 2e5, x[4] + 5e4])
    _check_against_reference(X, P, y, np.array(used, dtype=bool), 1.5)


def test_pressure_update_is_the_textbook_kalman_update() -> None:
    rng = np.random.default_rng(9)
    X = np.append(_moving_state(1.0), 0.0)
    Ps = _spd(rng, np.ones(6))
    cfg = ObserverConfig()
    rs = cfg.r_array() / SY**2
    used = np.array([False, True, True, True])
    y = X[1:5] + np.array([0.0, 3e5, -1e5, 2e5])
    Xu, Pu, _nu, _S, nis, dof, _st = kernels.update(X, Ps, y, used, rs, C, EBAR, 0, 0.5, False)
    Cp = (C[1:] * S6[None, :]) / SY[1:, None]  # scaled selection rows
    Sp = Cp @ Ps @ Cp.T + np.diag(rs[1:])
    K = Ps @ Cp.T @ np.linalg.inv(Sp)
    nus = (y[1:] - X[2:5]) / SY[1:]
    np.testing.assert_allclose(Xu / S6, X / S6 + K @ nus, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(Pu, (np.eye(6) - K @ Cp) @ Ps, rtol=1e-9, atol=1e-12)
    assert nis == pytest.approx(nus @ np.linalg.solve(Sp, nus), rel=1e-12)
    assert dof == 3


def test_fault_channel_is_a_first_order_filter_with_joseph_variance() -> None:
    # x known exactly (P_x = 0), pressures missing: d_n = r + (d_0 - r)(1 - g)^n for a constant residual r,
    # and the Joseph recursion P_dd' = (1 - g)^2 P_dd + g^2 R converges to g R / (2 - g).
    cfg = ObserverConfig(fault_time_constant=0.01)
    g = cfg.fault_gain
    assert g == pytest.approx(1 - math.exp(-0.1))
    rs = cfg.r_array() / SY**2
    X = np.array([0.0, 0.2, 1e6, 1e6, 1e5, 0.0])
    Ps = np.zeros((6, 6))
    y = np.array([0.23, 0.0, 0.0, 0.0])
    used = np.array([True, False, False, False])
    for n in range(1, 301):
        X, Ps, *_ = kernels.update(X, Ps, y, used, rs, C, EBAR, 0, g, False)
        if n in (1, 10, 300):
            assert X[5] == pytest.approx(0.03 * (1 - (1 - g) ** n), rel=1e-12)
    np.testing.assert_array_equal(X[:5], [0.0, 0.2, 1e6, 1e6, 1e5])  # the plant state is decoupled
    assert Ps[5, 5] * S6[5] ** 2 == pytest.approx(g * cfg.measurement_noise[0] / (2 - g), rel=1e-9)
    assert np.all(Ps[:5] == 0.0)


def test_seed_eq29_limit() -> None:
    # tau = 0 -> g = 1: d^s = y_pos - x_p exactly (the seed's UIO prior, eqs 28-29).
    cfg = ObserverConfig(fault_time_constant=0.0)
    assert cfg.fault_gain == 1.0
    rng = np.random.default_rng(2)
    X = np.array([0.01, 0.2, 1e6, 1e6, 1e5, 0.05])
    Ps = _spd(rng, np.ones(6))
    y = np.array([0.27, 1.1e6, 0.9e6, 1e5])
    Xu, *_ = kernels.update(X, Ps, y, np.ones(4, dtype=bool), cfg.r_array() / SY**2, C, EBAR, 0, 1.0, False)
    assert Xu[5] == pytest.approx(0.27 - Xu[1], abs=1e-15)


def test_updated_covariance_stays_symmetric_positive_definite() -> None:
    rng = np.random.default_rng(4)
    cfg = ObserverConfig()
    rs = cfg.r_array() / SY**2
    X = np.append(_moving_state(1.0, 0.05), 0.0)
    for trial in range(50):
        Ps = _spd(rng, 10.0 ** rng.uniform(-4, 2, 6))
        y = X[[1, 2, 3, 4]] + rng.standard_normal(4) * SY * 3
        used = rng.random(4) > 0.3
        _, Pu, _, S, _, _, st = kernels.update(X, Ps, y, used, rs, C, EBAR, 0, cfg.fault_gain, bool(trial % 2))
        assert st == 0
        np.testing.assert_array_equal(Pu, Pu.T)
        assert np.linalg.eigvalsh(Pu).min() > -1e-12 * np.abs(Pu).max()
        np.testing.assert_array_equal(S, S.T)
