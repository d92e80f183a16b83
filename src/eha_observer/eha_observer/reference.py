"""Straightforward numpy implementation of the EKBUIO step, the baseline of `eha bench observer`.

Same algorithm and units as eha_observer.kernels (whose docstring states the equations), written with
dense numpy matrix algebra on SI quantities in a Python loop: the state is advanced by the plant's own
SDIRK2 sub-step, P by the sub-step propagator Phi, the update uses scipy-free `np.linalg.cholesky` /
`solve` on the innovation covariance and the Joseph form. It doubles as an independent check of the
compiled kernels (tests compare both on the same inputs).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from eha_observer.config import ObserverConfig
from eha_observer.kernels import OUTPUT_SCALE, STATE_SCALE
from eha_observer.uio import NX_AUG, Decoupling, seed_decoupling
from eha_plant_sim.config import PlantParams
from eha_plant_sim.integrator import GAMMA, robust_substep
from eha_plant_sim.model import rhs_jac

FloatArray = npt.NDArray[np.float64]
_NX = NX_AUG - 1


def predict(
    X: FloatArray, P: FloatArray, voltage: float, mode: int, cfg: ObserverConfig, p: FloatArray, pin_fault: bool
) -> tuple[FloatArray, FloatArray]:
    """X_{k|k-1}, P_{k|k-1} (SI) from X (6,), P (6, 6) SI (seed eq 36; kernels.predict)."""
    h = cfg.sample_period / cfg.substeps
    D = np.diag(STATE_SCALE[:_NX])
    Dinv = np.diag(1.0 / STATE_SCALE[:_NX])
    Q = np.diag(cfg.q_array())
    Ps = np.diag(1.0 / STATE_SCALE) @ P @ np.diag(1.0 / STATE_SCALE)  # scaled, as the kernel
    Qs = np.diag(1.0 / STATE_SCALE) @ Q @ np.diag(1.0 / STATE_SCALE)
    I5 = np.eye(_NX)
    x = X[:_NX].copy()
    J1 = Dinv @ rhs_jac(x, voltage, mode, p, True)[1] @ D
    for _ in range(cfg.substeps):
        xn = robust_substep(x, voltage, mode, h, p)
        J2 = Dinv @ rhs_jac(xn, voltage, mode, p, True)[1] @ D
        J1m = (1.0 - GAMMA) * J1 + GAMMA * J2  # stage-1 Jacobian at t_n + gamma h (kernels docstring)
        M1 = np.linalg.solve(I5 - h * GAMMA * J1m, I5)
        M2 = np.linalg.solve(I5 - h * GAMMA * J2, I5)
        Phi = np.eye(NX_AUG)
        Phi[:_NX, :_NX] = M2 @ (I5 + h * (1.0 - GAMMA) * J1m @ M1)
        Qn = np.zeros((NX_AUG, NX_AUG))
        Qn[:_NX, :_NX] = 0.5 * h * (Phi[:_NX, :_NX] @ Qs[:_NX, :_NX] @ Phi[:_NX, :_NX].T + Qs[:_NX, :_NX])
        Qn[_NX, _NX] = h * Qs[_NX, _NX]
        Ps = Phi @ Ps @ Phi.T + Qn
        x, J1 = xn, J2
    Xn = np.append(x, X[_NX])
    if pin_fault:
        Xn[_NX] = 0.0
        Ps[_NX, :] = 0.0
        Ps[:, _NX] = 0.0
    Ps = 0.5 * (Ps + Ps.T)
    return Xn, np.diag(STATE_SCALE) @ Ps @ np.diag(STATE_SCALE)


def update(
    X: FloatArray,
    P: FloatArray,
    y: FloatArray,
    used: npt.NDArray[np.bool_],
    cfg: ObserverConfig,
    dec: Decoupling,
    calibrating: bool,
    cal_bounds: tuple[float, float, float] = (4.0, 0.0, 0.0),
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float]:
    """Update at t_k (eqs 37-38, UIO fault channel). Returns (X, P, nu, S, nis), SI.

    cal_bounds : (gate, jump, drift) of the start-up calibration, the allowances in scaled units (mm), as
    kernels.update.
    """
    C = dec.C_k
    R = np.diag(cfg.r_array())
    f = dec.fault_row
    # Work in the kernels' scaled units so that the same operations are conditioned alike.
    Ds = np.diag(1.0 / STATE_SCALE)
    Dy = np.diag(1.0 / OUTPUT_SCALE)
    Cs = Dy @ C @ np.diag(STATE_SCALE)
    Rs = Dy @ R @ Dy
    Xs = X / STATE_SCALE
    Ps = Ds @ P @ Ds
    ys = np.where(used, y / OUTPUT_SCALE, 0.0)
    nu = ys - Cs @ Xs
    S = Cs @ Ps @ Cs.T + Rs
    rows = np.flatnonzero(used)
    nis = math.nan
    if rows.size:
        L = np.linalg.cholesky(S[np.ix_(rows, rows)])
        z = np.linalg.solve(L, nu[rows])
        nis = float(z @ z)
    pr = np.array([i for i in rows if i != f], dtype=np.intp)
    if pr.size:
        Cm = Cs[pr]
        Sm = Cm @ Ps @ Cm.T + Rs[np.ix_(pr, pr)]
        K = np.linalg.solve(Sm, Cm @ Ps).T
        Xs = Xs + K @ nu[pr]
        A = np.eye(NX_AUG) - K @ Cm
        Ps = A @ Ps @ A.T + K @ Rs[np.ix_(pr, pr)] @ K.T
    if used[f]:
        c = Cs[f]
        nu_f = ys[f] - c @ Xs
        Kd = cfg.fault_gain * (Ds @ dec.E_bar @ np.diag(OUTPUT_SCALE))[:, f]
        Kx = np.zeros(NX_AUG)
        c0 = np.where(Kd == 0.0, c, 0.0)  # the row under the no-fault hypothesis (d^s = 0)
        if calibrating:
            r = ys[f] - c0 @ Xs
            s0 = c0 @ Ps @ c0 + Rs[f, f]
            gate, jump, drift = cal_bounds
            g = cfg.fault_gain
            d = (c - c0) @ Xs
            if abs(r) <= gate * math.sqrt(s0) + jump and abs(d) <= gate * math.sqrt(g / (2.0 - g) * s0) + drift:
                Kx = np.where(Kd == 0.0, Ps @ c0 / s0, 0.0)
            Xs = Xs + Kx * r
        Xs = Xs + Kd * nu_f
        A = np.eye(NX_AUG) - np.outer(Kx, c0) - np.outer(Kd, c)
        Ps = A @ Ps @ A.T + Rs[f, f] * np.outer(Kx + Kd, Kx + Kd)
    Ps = 0.5 * (Ps + Ps.T)
    nu_si = np.where(used, nu * OUTPUT_SCALE, np.nan)
    S_si = np.diag(OUTPUT_SCALE) @ S @ np.diag(OUTPUT_SCALE)
    return Xs * STATE_SCALE, np.diag(STATE_SCALE) @ Ps @ np.diag(STATE_SCALE), nu_si, S_si, nis


class ReferenceEkbuio:
    """Numpy EKBUIO with the `Ekbuio.step` contract (valid rows assumed screened already)."""

    def __init__(self, config: ObserverConfig, params: PlantParams, decoupling: Decoupling | None = None) -> None:
        self.config = config
        self._p = params.to_array()
        self.dec = decoupling if decoupling is not None else seed_decoupling()
        self.X = np.zeros(NX_AUG)
        self.P = np.zeros((NX_AUG, NX_AUG))
        self.k = -1
        from eha_observer.ekbuio import max_speed  # the same start-up bounds as Ekbuio (in the scaled mm)

        v_max = max_speed(params)
        tau = max(config.fault_time_constant, config.sample_period)
        self.cal_bounds = (config.calibration_gate, v_max * config.sample_period / 1e-3, v_max * tau / 1e-3)

    def initialize(self, X0: FloatArray, P0: FloatArray, k: int = 0) -> None:
        self.X = np.array(X0, dtype=np.float64)
        self.P = np.array(P0, dtype=np.float64)
        self.k = k

    def step(self, y: FloatArray, used: npt.NDArray[np.bool_], voltage: float) -> tuple[FloatArray, FloatArray, float]:
        """One predict + update; returns (X, P, nis)."""
        k = self.k + 1
        cal = k < self.config.calibration_steps
        mode = 1 if voltage >= 0.0 else -1
        Xp, Pp = predict(self.X, self.P, voltage, mode, self.config, self._p, False)
        X, P, _, _, nis = update(
            Xp, Pp, np.asarray(y, dtype=np.float64), np.asarray(used), self.config, self.dec, cal, self.cal_bounds
        )
        self.X, self.P, self.k = X, P, k
        return X, P, nis
