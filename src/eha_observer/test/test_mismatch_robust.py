"""Online effective-parameter estimate (eha_observer.adaptation) against independent references.

- the settings are validated with errors that name the parameter;
- `apply_factors` scales exactly the entries of each group (hand-built reference);
- one `adapt_step` = the extended-Kalman parameter update of Ljung (1979) computed with numpy from the same
  sensitivity H and innovation (tolerance 1e-12 relative: the kernel uses a Cholesky solve, numpy an inverse),
  whole or shortened by the trust region (max_rate) with the covariance of the shortened gain;
- the sensitivity H of the kernel = a central finite difference of the observer's own step in the factor
  (from the same state, Psi = 0: the first sample), within 1 % (eps = 1e-3 forward difference vs central);
- the bank's residual normalisation with a model variance mv: z(mv) = z(0) sqrt(s / (s + mv)) exactly;
- with adaptation on, the isolating observer rewrites the parameter vector the main observer and the bank
  share, and the adapter's model variance is the array the bank reads.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from eha_observer import adaptation, bank, kernels
from eha_observer.adaptation import FACTOR_NAMES, GROUPS, AdaptationConfig, ParameterAdapter
from eha_observer.detector import FaultDetector
from eha_observer.ekbuio import make_observer
from eha_observer.errors import ObserverConfigError
from eha_observer.isolation import IsolatingObserver, SensorIsolator, make_adapter
from eha_observer.supervisor import SupervisedObserver
from eha_plant_sim.config import IDX, PlantParams
from eha_plant_sim.envelope import steady_state

ON = AdaptationConfig(enabled=True, inflate_residuals=True)  # the model variance too (off in the defaults)


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"initial_std": (0.3, -0.1, 0.5, 0.0)}, "adaptation.friction_std"),
        ({"factor_min": 1.2}, "adaptation.factor_min"),
        ({"perturbation": 0.0}, "adaptation.perturbation"),
        ({"random_walk": math.nan}, "adaptation.random_walk"),
        ({"max_rate": 0.0}, "adaptation.max_rate"),
    ],
)
def test_bad_settings_are_refused_by_name(changes: dict[str, object], name: str) -> None:
    with pytest.raises(ObserverConfigError, match=name.replace(".", r"\.")):
        AdaptationConfig(**changes)  # type: ignore[arg-type]


def test_factors_scale_exactly_their_groups() -> None:
    p_nom = PlantParams.from_config().to_array().copy()
    state = adaptation.adapt_state(AdaptationConfig(initial_std=(0.3, 0.3, 0.5, 0.1)), p_nom, 1e-3)
    theta = np.array([0.8, 1.25, 1.5, 0.9])
    p = np.empty_like(p_nom)
    adaptation.apply_factors(theta, p_nom, state[6], p)
    expected = p_nom.copy()
    for j, name in enumerate(FACTOR_NAMES):
        for pname in GROUPS[name]:
            expected[IDX[pname]] = p_nom[IDX[pname]] * theta[j]
    assert np.array_equal(p, expected)
    assert ON.factors == ("bulk_modulus", "friction", "load")  # valve area off by default (std 0)


def _moving_observer(config: AdaptationConfig = ON) -> tuple[IsolatingObserver, ParameterAdapter, float, np.ndarray]:
    """An isolating observer with adaptation, initialised on a steadily extending piston (6 V)."""
    obs = make_observer()
    params = obs.params
    ss = steady_state(params, 6.0)
    y0 = np.array([0.25, ss.p1, ss.p_head, ss.p_rod])
    sup = SupervisedObserver(obs, FaultDetector())
    adapter = make_adapter(config, obs)
    assert adapter is not None
    fdi = IsolatingObserver(sup, SensorIsolator(), adapter)
    fdi.process(y0, None, 6.0)
    return fdi, adapter, 6.0, y0


@pytest.mark.parametrize("max_rate", [1e6, 2.0, 0.5])
def test_one_update_is_the_extended_kalman_parameter_update(max_rate: float) -> None:
    """max_rate 1e6: the full step; 2 and 0.5 per s: the trust region shortens it to max_rate dt on the largest
    factor (alpha), the covariance takes the suboptimal gain alpha K (P - (2 alpha - alpha^2) K H P)."""
    config = ON.replace(max_rate=max_rate)
    fdi, adapter, u, y0 = _moving_observer(config)
    obs = fdi.supervised.observer
    X_prev, Ps_prev = obs.scaled_state()
    theta0 = adapter.factors
    Pt0 = adapter.state[1].copy()
    y = y0 + np.array([0.0, 0.6e5, -0.4e5, 0.3e5])  # an innovation on every pressure row
    out, _ = fdi.process(y, None, u)
    est = out.estimate
    assert est is not None and est.k == 1
    H = adapter.state[3][1:]  # (3, n) SI, the pressure rows
    S = est.innovation_covariance[1:, 1:]
    nu = est.innovation[1:]
    A = H @ Pt0 @ H.T + S
    K = Pt0 @ H.T @ np.linalg.inv(A)
    d = K @ nu
    limit = max_rate * obs.config.sample_period
    alpha = min(1.0, limit / np.max(np.abs(d)))
    assert bool(alpha == 1.0) is (max_rate == 1e6)  # this innovation asks for more than 2e-3 per sample
    theta_ref = np.clip(theta0 + alpha * d, ON.factor_min, ON.factor_max)
    shrink = alpha * (2.0 - alpha)
    Pt_ref = Pt0 - shrink * K @ H @ Pt0 + np.eye(theta0.size) * ON.random_walk**2 * obs.config.sample_period
    if alpha < 1.0:
        assert np.max(np.abs(adapter.factors - theta0)) == pytest.approx(limit, rel=1e-12)
    np.testing.assert_allclose(adapter.factors, theta_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(adapter.state[1], Pt_ref, rtol=1e-9, atol=1e-15)
    # the observer predicts the next sample with the new factors: p = p_nominal * theta on each group
    p = obs.parameter_vector
    p_nom = obs.params.to_array()
    for j, name in enumerate(adapter.names):
        for pname in GROUPS[name]:
            assert p[IDX[pname]] == p_nom[IDX[pname]] * adapter.factors[j]
    # and the bank reads the adapter's model variance (the same array): diag(H P_t H^T) / OUTPUT_SCALE^2
    assert fdi.isolator.model_variance is adapter.model_variance
    mv_ref = np.einsum("ij,jk,ik->i", adapter.state[3], adapter.state[1], adapter.state[3]) / kernels.OUTPUT_SCALE**2
    np.testing.assert_allclose(adapter.model_variance, mv_ref, rtol=1e-12)
    _ = X_prev, Ps_prev


def test_sensitivity_is_the_derivative_of_the_observer_step() -> None:
    fdi, adapter, u, y0 = _moving_observer()
    obs = fdi.supervised.observer
    X_prev, Ps_prev = obs.scaled_state()
    y = y0 + np.array([0.0, 0.6e5, -0.4e5, 0.3e5])
    args = obs.bank_arguments()
    p_nom = obs.params.to_array()
    groups = adapter.state[6]

    def innovation(theta: np.ndarray) -> np.ndarray:
        p = np.empty_like(p_nom)
        adaptation.apply_factors(theta, p_nom, groups, p)
        nu, _ = _step_innovation(obs, X_prev, Ps_prev, y, u, p, args)
        return nu

    fdi.process(y, None, u)
    H = adapter.state[3]
    h = 1e-4
    for j in range(len(adapter.names)):
        e = np.zeros(len(adapter.names))
        e[j] = h
        ref = -(innovation(np.ones(e.size) + e) - innovation(np.ones(e.size) - e)) / (2 * h)
        np.testing.assert_allclose(H[1:, j], ref[1:], rtol=1e-2, atol=1e-3 * np.abs(ref[1:]).max() + 1e-9)


def _step_innovation(obs, X, Ps, y, u, p, args):  # type: ignore[no-untyped-def]
    dt, substeps, _p, qs, rs, C, ebar, frow, g, limits, gate, jump, drift = args
    Xo, Pso, Po = np.empty(6), np.empty((6, 6)), np.empty((6, 6))
    nu, S = np.empty(4), np.empty((4, 4))
    used, reason = np.zeros(4, dtype=np.bool_), np.zeros(4, dtype=np.int64)
    kernels.step(
        X,
        Ps,
        y,
        np.ones(4, dtype=np.bool_),
        u,
        1,
        obs.calibrating_at(1),
        dt,
        substeps,
        p,
        qs,
        rs,
        C,
        ebar,
        frow,
        g,
        limits,
        gate,
        jump,
        drift,
        Xo,
        Pso,
        Po,
        nu,
        S,
        used,
        reason,
        kernels.observer_workspace(),
    )
    return nu, S


def test_model_variance_widens_the_bank_residual_exactly() -> None:
    fdi, _adapter, u, y0 = _moving_observer()
    obs = fdi.supervised.observer
    X, Ps = obs.scaled_state()
    y = y0 + np.array([0.0, 0.6e5, -0.4e5, 0.3e5])
    args = obs.bank_arguments()
    outs = []
    for mv in (np.zeros(4), np.array([0.0, 3.0, 0.5, 7.0])):
        Xb = np.stack([X] * 3)
        Psb = np.stack([Ps] * 3)
        blind = np.zeros((3, 4), dtype=np.bool_)
        for i in range(3):
            blind[i, i + 1] = True
        z = np.empty((3, 4))
        bank.bank_step(
            Xb, Psb, blind, y, np.ones(4, dtype=np.bool_), u, 1, False, *args, mv, z, np.empty((3, 4)),
            np.zeros(4, dtype=np.bool_), np.zeros(3, dtype=np.int64), bank.bank_workspace(),
        )  # fmt: skip
        outs.append(z.copy())
    z0, z1 = outs
    # s of row c = z0 / r: recover it from the residual r = y - C X_prior (the same for both calls)
    _nu, S = _step_innovation(obs, X, Ps, y, u, args[2], args)
    s_scaled = np.diag(S) / kernels.OUTPUT_SCALE**2  # the main observer's prior covariance = each member's
    mv = np.array([0.0, 3.0, 0.5, 7.0])
    for c in (1, 2, 3):
        np.testing.assert_allclose(z1[:, c], z0[:, c] * np.sqrt(s_scaled[c] / (s_scaled[c] + mv[c])), rtol=1e-12)
