"""Compiled EKBUIO step (numba, nopython): prediction over one sample period and the measurement update.

Shapes and units follow eha_observer.uio (X = [v, x_p, P1, Ph, Pr, d^s], y = [x_p + d^s, P1, Ph, Pr]).
Inside the kernels covariances are kept in scaled units, P_s = S^-1 P S^-1 with

    S = diag(1e-3 m/s, 1e-3 m, 1e5 Pa, 1e5 Pa, 1e5 Pa, 1e-3 m)      (mm/s, mm, bar, bar, bar, mm)

so that R_k = diag(225 mm^2, 4 bar^2, 4 bar^2, 4 bar^2) and the entries of P_s span a few decades instead
of twenty (1e-10 m^2 next to 4e10 Pa^2). States and the inputs/outputs of the public kernels are SI.

Prediction (seed eq 36, continuous-discrete): the plant state is advanced with the plant's own SDIRK2
sub-step (`eha_plant_sim.integrator.robust_substep`, the code the plant runs), and the covariance with the
same scheme applied to the linearised error dynamics over each sub-step h:

    Phi = M2 (I + h (1 - gamma) J1 M1),   M_i = (I - h gamma J_i)^-1,
    J1 = (1 - gamma) J(x_n) + gamma J(x_{n+1}),   J2 = J(x_{n+1})
    P  <- Phi P Phi^T + h/2 (Phi Q Phi^T + Q)                       (5x5 plant block, trapezoidal Q)
    P_xd <- Phi P_xd,   P_dd <- P_dd + h q_d                        (d^s: random walk, d' = psi)

Phi is the derivative of the SDIRK2 step map (stage 2 ends at x_{n+1}: stiffly accurate, so J2 is exact;
the stage-1 Jacobian at Y1, a point the plant kernel does not return, is interpolated to the stage time
gamma h). It is L-stable like the state step, so the stiff pressure modes (1e4-1e8 1/s) are damped in P
as they are in the state.

Update (eqs 37-38, sequential because R_k is diagonal):
  1. the pressure rows that are valid: Kalman gain by Cholesky solve, Joseph-form covariance;
  2. the fault row (position) through the UIO channel: X <- Gbar_g X + g Ebar y, i.e. gain K = g Ebar[:, i]
     (only d^s moves; the plant state is decoupled from the faulty sensor), Joseph form
     P <- Gbar_g P Gbar_g^T + g^2 Ebar R Ebar^T, with Gbar_g = I - g Ebar C_k. g = 1 is the seed's eq 29.
     During the start-up calibration the same channel runs (the detector is armed from the first sample)
     and, when the reading is consistent with a healthy sensor and the plant's speed limit, an EKF row of
     the no-fault hypothesis calibrates x_p as well (`calibration_row`).
The innovation, its covariance and the NIS are those of the joint prior (all valid rows, before 1-2).

The per-sample kernels (`step`, `predict_into`, `update_into`, eha_observer.bank.bank_step) write into
caller-owned arrays and take their scratch from an `observer_workspace()` the caller keeps: a step allocates
nothing, and they are compiled without numba's runtime (`eha_common.jit.njit_noalloc`: no reference counting
of the arrays they touch), so the filter loops `run` and the fused closed loop run at the speed of their
arithmetic. `predict`
and `update` are allocating conveniences over them, with the same operations in the same order.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from eha_common.jit import njit, njit_noalloc
from eha_plant_sim.integrator import (
    GAMMA,
    eval_into,
    forget_evaluation,
    lu_factor_into,
    lu_inverse_into,
    robust_substep_into,
    workspace,
)
from eha_plant_sim.model import FloatArray

NXA = 6
NXP = 5
NYM = 4
STATE_SCALE = np.array([1e-3, 1e-3, 1e5, 1e5, 1e5, 1e-3])
OUTPUT_SCALE = np.array([1e-3, 1e5, 1e5, 1e5])

STATUS_OK = 0
STATUS_PREDICTION_FAILED = 1
STATUS_NOT_POSITIVE_DEFINITE = 2

# Phi = M2 (a I + b M1): uses J1 M1 = (M1 - I) / (h gamma), so no product with the raw Jacobian is needed.
_PHI_B = (1.0 - GAMMA) / GAMMA
_PHI_A = 1.0 - _PHI_B


@njit
def resolvent(J: FloatArray, hg: float) -> FloatArray:
    """(I - hg J_s)^-1 with J_s = S^-1 J S the scaled 5x5 Jacobian (LU factors, then the columns' solves)."""
    out = np.empty((NXP, NXP))
    resolvent_into(J, hg, out, np.empty((NXP, NXP)), np.zeros(NXP, dtype=np.int64))
    return out


@njit_noalloc
def resolvent_into(J: FloatArray, hg: float, out: FloatArray, A: FloatArray, piv: np.ndarray) -> None:
    """`resolvent` into out (5, 5) with caller-owned scratch A (5, 5), piv (5,)."""
    for i in range(NXP):
        for j in range(NXP):
            A[i, j] = -hg * J[i, j] * STATE_SCALE[j] / STATE_SCALE[i]
        A[i, i] += 1.0
    lu_factor_into(A, piv)
    lu_inverse_into(A, piv, out)


# (matrix slots, vector slots, int slots, integrator rows, M, J, pivots): the type of `observer_workspace()`.
ObserverWorkspace = tuple[
    FloatArray, FloatArray, npt.NDArray[np.int64], FloatArray, FloatArray, FloatArray, npt.NDArray[np.int64]
]

# ---- observer workspace (`observer_workspace()`): scratch of the `*_into` kernels, no allocation per step ----
# 6 x 6 matrix slots (a 5 x 5 or m x n block is a view of one).
_M_JA = 0  # J(x_n) of the sub-step
_M_JB = 1  # J(x_{n+1})
_M_J1 = 2  # stage-1 Jacobian
_M_PHI = 3
_M_T = 4
_M_B = 5
_M_M1 = 6
_M_M2 = 7
_M_A = 8  # resolvent LU
_M_CP = 9  # update: C P (4, 6)
_M_S = 10  # update: S (4, 4)
_M_SV = 11  # update: S of the valid rows
_M_L = 12  # Cholesky factor
_M_SM = 13  # S of the pressure rows
_M_K = 14  # gain (6, m)
_M_CM = 15  # C of the pressure rows (m, 6)
_M_JA2 = 16  # Joseph / calibration A
_M_JB2 = 17  # Joseph / calibration B
_M_PP = 18  # step: the prior covariance P_{k|k-1}
_M_N = 19
# vector slots (6,)
_V_X = 0  # predict: plant state
_V_XN = 1
_V_DX = 2
_V_COL = 3
_V_XS = 4  # update: scaled state
_V_YS = 5
_V_NU = 6
_V_NV = 7
_V_Z = 8
_V_RM = 9
_V_RHS = 10
_V_COL2 = 11
_V_KD = 12
_V_C0 = 13
_V_PC0 = 14
_V_KX = 15
_V_XP = 16  # step: the prior state X_{k|k-1}
_V_N = 17
# int slots (6,): valid-row indices, pressure-row indices
_I_IDX = 0
_I_ROWS = 1
_I_N = 2


@njit
def observer_workspace() -> ObserverWorkspace:
    """Scratch of `predict_into` / `update_into` / `step`: (matrices (19, 6, 6), vectors (17, 6),
    ints (2, 6), and the integrator workspace rows, M, J, piv of `integrator.workspace()`).

    Allocate once per filter loop (or per bank) and pass it on; one workspace serves one call at a time.
    The integrator's model cache is invalidated at the start of every prediction, so a reused workspace
    gives bit for bit what a fresh one gives."""
    ws, Mw, Jw, piv = workspace()
    return (
        np.zeros((_M_N, NXA, NXA)),
        np.zeros((_V_N, NXA)),
        np.zeros((_I_N, NXA), dtype=np.int64),
        ws,
        Mw,
        Jw,
        piv,
    )


@njit
def predict(
    X: FloatArray,
    Ps: FloatArray,
    voltage: float,
    mode: int,
    dt: float,
    substeps: int,
    p: FloatArray,
    qs: FloatArray,
    pin_fault: bool,
) -> tuple[FloatArray, FloatArray, int]:
    """X_{k|k-1}, P_{k|k-1} (scaled) from X_{k-1|k-1} (6,), P (6, 6) scaled, input held over dt (eq 36).

    qs : Q_c^a diagonal in scaled units (6,); mode : valve mode of the interval (+1, -1, or 0 = hold: every
    valve closed, what the plant applies in its safe state); pin_fault : d^s known to be 0 (its row and
    column of P zeroed; the observer's own step no longer uses it, the start-up calibration runs the fault
    channel from the first sample). Returns (X, Ps, status); status != 0 leaves the inputs unchanged.
    """
    Xn = np.empty(NXA)
    Pn = np.empty((NXA, NXA))
    st = predict_into(X, Ps, voltage, mode, dt, substeps, p, qs, pin_fault, Xn, Pn, observer_workspace())
    if st != STATUS_OK:
        return X, Ps, st
    return Xn, Pn, STATUS_OK


@njit_noalloc
def predict_into(
    X: FloatArray,
    Ps: FloatArray,
    voltage: float,
    mode: int,
    dt: float,
    substeps: int,
    p: FloatArray,
    qs: FloatArray,
    pin_fault: bool,
    Xout: FloatArray,
    P: FloatArray,
    w: ObserverWorkspace,
) -> int:
    """`predict` into Xout (6,), P (6, 6) (neither may be X or Ps) with a workspace (`observer_workspace`).

    Returns the status; where it is not STATUS_OK, Xout and P hold nothing meaningful."""
    wm, wv, _wi, ws, Mw, Jw, piv = w
    forget_evaluation(ws)
    h = dt / substeps
    hg = h * GAMMA
    x = wv[_V_X, :NXP]
    xn = wv[_V_XN, :NXP]
    dx = wv[_V_DX, :NXP]
    col = wv[_V_COL, :NXP]
    for i in range(NXP):
        x[i] = X[i]
    Ja = wm[_M_JA, :NXP, :NXP]
    Jb = wm[_M_JB, :NXP, :NXP]
    J1 = wm[_M_J1, :NXP, :NXP]
    Phi = wm[_M_PHI, :NXP, :NXP]
    T = wm[_M_T, :NXP, :NXP]
    B = wm[_M_B, :NXP, :NXP]
    M1 = wm[_M_M1, :NXP, :NXP]
    M2 = wm[_M_M2, :NXP, :NXP]
    A = wm[_M_A, :NXP, :NXP]
    eval_into(x, voltage, mode, p, dx, ws, Jw)  # J(x_n); cached: the first Newton iterate of the step is x_n
    for i in range(NXP):
        for j in range(NXP):
            Ja[i, j] = Jw[i, j]
    for i in range(NXA):
        for j in range(NXA):
            P[i, j] = Ps[i, j]
    for _ in range(substeps):
        robust_substep_into(x, voltage, mode, h, p, xn, ws, Mw, Jw, piv)
        for i in range(NXP):
            if not math.isfinite(xn[i]):
                return STATUS_PREDICTION_FAILED
        # J(x_{n+1}): the integrator's last Newton evaluation is at x_{n+1} unless the pressure floor or a
        # halving moved it; the workspace cache (integrator.eval_into) answers it then, else it is evaluated.
        eval_into(xn, voltage, mode, p, dx, ws, Jw)
        for i in range(NXP):
            for j in range(NXP):
                Jb[i, j] = Jw[i, j]
        # Stage 1 sits at t_n + gamma h: its Jacobian interpolated between the sub-step's ends.
        for i in range(NXP):
            for j in range(NXP):
                J1[i, j] = (1.0 - GAMMA) * Ja[i, j] + GAMMA * Jb[i, j]
        resolvent_into(J1, hg, M1, A, piv)
        resolvent_into(Jb, hg, M2, A, piv)
        for i in range(NXP):
            for j in range(NXP):
                T[i, j] = _PHI_B * M1[i, j]
            T[i, i] += _PHI_A
        for i in range(NXP):
            for j in range(NXP):
                s = 0.0
                for m in range(NXP):
                    s += M2[i, m] * T[m, j]
                Phi[i, j] = s
        # B = Phi P55
        for i in range(NXP):
            for j in range(NXP):
                s = 0.0
                for m in range(NXP):
                    s += Phi[i, m] * P[m, j]
                B[i, j] = s
        # P55 <- B Phi^T + h/2 (Phi Q Phi^T + Q)
        for i in range(NXP):
            for j in range(i, NXP):
                s = 0.0
                sq = 0.0
                for m in range(NXP):
                    s += B[i, m] * Phi[j, m]
                    sq += Phi[i, m] * qs[m] * Phi[j, m]
                if i == j:
                    sq += qs[i]
                v = s + 0.5 * h * sq
                P[i, j] = v
                P[j, i] = v
        # P_xd <- Phi P_xd
        for i in range(NXP):
            s = 0.0
            for m in range(NXP):
                s += Phi[i, m] * P[m, NXP]
            col[i] = s
        for i in range(NXP):
            P[i, NXP] = col[i]
            P[NXP, i] = col[i]
        P[NXP, NXP] += h * qs[NXP]
        for i in range(NXP):
            x[i] = xn[i]
        for i in range(NXP):
            for j in range(NXP):
                Ja[i, j] = Jb[i, j]
    for i in range(NXP):
        Xout[i] = x[i]
    Xout[NXP] = X[NXP]
    if pin_fault:  # d^s known to be 0
        Xout[NXP] = 0.0
        for i in range(NXA):
            P[i, NXP] = 0.0
            P[NXP, i] = 0.0
    return STATUS_OK


@njit_noalloc
def cholesky(A: FloatArray, n: int, L: FloatArray) -> bool:
    """Lower Cholesky factor of the leading n x n block of a symmetric A into L (n, n) (its lower triangle,
    the only part `cho_solve` reads); False if A is not positive definite."""
    for j in range(n):
        s = A[j, j]
        for m in range(j):
            s -= L[j, m] * L[j, m]
        if not s > 0.0:
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            t = A[i, j]
            for m in range(j):
                t -= L[i, m] * L[j, m]
            L[i, j] = t / L[j, j]
    return True


@njit_noalloc
def cho_solve(L: FloatArray, b: FloatArray, z: FloatArray) -> None:
    """Solve (L L^T) z = b into z (n,) (z must not be b)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for m in range(i):
            s -= L[i, m] * z[m]
        z[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = z[i]
        for m in range(i + 1, n):
            s -= L[m, i] * z[m]
        z[i] = s / L[i, i]


@njit_noalloc
def joseph_update(
    P: FloatArray, K: FloatArray, C: FloatArray, Rd: FloatArray, A: FloatArray, B: FloatArray, out: FloatArray
) -> None:
    """Joseph form (I - K C) P (I - K C)^T + K diag(Rd) K^T into out (6, 6) (may be P; symmetric);
    K (6, m), C (m, 6), Rd (m,); A, B (6, 6) scratch."""
    m = C.shape[0]
    for i in range(NXA):
        for j in range(NXA):
            s = 0.0
            for r in range(m):
                s += K[i, r] * C[r, j]
            A[i, j] = (1.0 if i == j else 0.0) - s
    for i in range(NXA):
        for j in range(NXA):
            s = 0.0
            for t in range(NXA):
                s += A[i, t] * P[t, j]
            B[i, j] = s
    for i in range(NXA):
        for j in range(i, NXA):
            s = 0.0
            for t in range(NXA):
                s += B[i, t] * A[j, t]
            for r in range(m):
                s += K[i, r] * Rd[r] * K[j, r]
            out[i, j] = s
            out[j, i] = s


@njit_noalloc
def calibration_admits(r: float, s0: float, d: float, g: float, gate: float, jump: float, drift: float) -> bool:
    """Is a position reading consistent with a healthy sensor during the start-up calibration?

    r = y - x^_p (the residual under the no-fault hypothesis d^s = 0), s0 = its variance P_xx + R, d = the
    prior fault estimate d^s_{k-1} (all scaled, mm / mm^2). Both tests are "noise bound + the most the piston
    can physically do" (docs/observer.md "Start-up"):

        jump:  |r| <= gate sqrt(s0) + jump          jump = v_max dt, the piston's travel in one sample
        drift: |d| <= gate sqrt(g / (2 - g) s0) + drift   g/(2-g) s0 = variance of the filtered residual
                                                          under H0; drift = v_max tau_d, the travel
                                                          within the fault channel's memory
    """
    if not abs(r) <= gate * math.sqrt(s0) + jump:
        return False
    return abs(d) <= gate * math.sqrt(g / (2.0 - g) * s0) + drift


@njit_noalloc
def calibration_row(
    Xs: FloatArray,
    P: FloatArray,
    y: float,
    r_var: float,
    c: FloatArray,
    ebar_col: FloatArray,
    f: int,
    g: float,
    gate: float,
    jump: float,
    drift: float,
    wm: FloatArray,
    wv: FloatArray,
) -> None:
    """Position row during the start-up calibration (scaled units; Xs (6,), P (6, 6) updated in
    place, y and r_var scalars; wm, wv the matrix and vector slots of an `observer_workspace`).

    Two gains on the same reading, c = C_k[f] = e_x + e_d:
      fault channel (always, armed from the first sample): d^s += g (y - x^_p - d^s), K_d = g Ebar[:, f];
      calibration (only when `calibration_admits`): the EKF row of the no-fault hypothesis,
        c0 = c without its d^s entry, r = y - c0 X, S0 = c0 P c0^T + R, K_x = P c0^T / S0 on the plant rows.
    X <- X + K_x r + K_d (y - c X); for any two gains the exact covariance is
        P <- A P A^T + R (K_x + K_d)(K_x + K_d)^T,   A = I - K_x c0^T - K_d c^T.
    """
    kd = wv[_V_KD]
    c0 = wv[_V_C0]
    pc0 = wv[_V_PC0]
    kx = wv[_V_KX]
    for j in range(NXA):
        kd[j] = g * ebar_col[j] * OUTPUT_SCALE[f] / STATE_SCALE[j]
        c0[j] = c[j] if ebar_col[j] == 0.0 else 0.0
    r = y
    cx = 0.0
    for j in range(NXA):
        r -= c0[j] * Xs[j]
        cx += c[j] * Xs[j]
    nu = y - cx
    d = (y - nu) - (y - r)  # c X - c0 X: the prior fault estimate seen by this row
    s0 = r_var
    for i in range(NXA):
        s = 0.0
        for j in range(NXA):
            s += P[i, j] * c0[j]
        pc0[i] = s
    for j in range(NXA):
        s0 += c0[j] * pc0[j]
    for j in range(NXA):
        kx[j] = 0.0
    if calibration_admits(r, s0, d, g, gate, jump, drift):
        for j in range(NXA):
            if ebar_col[j] == 0.0:
                kx[j] = pc0[j] / s0
    for j in range(NXA):
        Xs[j] += kx[j] * r + kd[j] * nu
    A = wm[_M_JA2]
    B = wm[_M_JB2]
    for i in range(NXA):
        for j in range(NXA):
            A[i, j] = (1.0 if i == j else 0.0) - (kx[i] * c0[j] + kd[i] * c[j])
    for i in range(NXA):
        for j in range(NXA):
            s = 0.0
            for t in range(NXA):
                s += A[i, t] * P[t, j]
            B[i, j] = s
    for i in range(NXA):
        for j in range(i, NXA):
            s = 0.0
            for t in range(NXA):
                s += B[i, t] * A[j, t]
            s += r_var * (kx[i] + kd[i]) * (kx[j] + kd[j])
            P[i, j] = s
            P[j, i] = s


@njit
def update(
    X: FloatArray,
    Ps: FloatArray,
    y: FloatArray,
    valid: np.ndarray,
    rs: FloatArray,
    C: FloatArray,
    ebar_col: FloatArray,
    fault_row: int,
    g: float,
    calibrating: bool,
    cal_gate: float = 4.0,
    cal_jump: float = 0.0,
    cal_drift: float = 0.0,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float, int, int]:
    """Measurement update at t_k (eqs 37-38 with the UIO fault channel; module docstring).

    X (6,) SI prior, Ps (6, 6) scaled prior, y (4,) SI, valid (4,) bool, rs (4,) R_k scaled,
    C (4, 6) = C_k, ebar_col (6,) = column `fault_row` of Ebar (SI), g = UIO gain in (0, 1].
    calibrating : the start-up calibration is on (`calibration_row`, with its gate in standard deviations
    and its physical allowances in scaled units, mm: `cal_jump` per sample, `cal_drift` on d^s).
    Returns (X, Ps, nu, S, nis, dof, status): nu (4,) SI prior innovation (NaN where invalid), S (4, 4) SI
    prior innovation covariance (all rows), NIS = nu^T S^-1 nu over the `dof` valid rows.
    """
    Xo = np.empty(NXA)
    Po = np.empty((NXA, NXA))
    nu = np.empty(NYM)
    S = np.empty((NYM, NYM))
    nis, dof, st = update_into(
        X, Ps, y, valid, rs, C, ebar_col, fault_row, g, calibrating, cal_gate, cal_jump, cal_drift,
        Xo, Po, nu, S, observer_workspace(),
    )  # fmt: skip
    if st != STATUS_OK:
        return X, Ps, nu, S, nis, dof, st
    return Xo, Po, nu, S, nis, dof, st


@njit_noalloc
def update_into(
    X: FloatArray,
    Ps: FloatArray,
    y: FloatArray,
    valid: np.ndarray,
    rs: FloatArray,
    C: FloatArray,
    ebar_col: FloatArray,
    fault_row: int,
    g: float,
    calibrating: bool,
    cal_gate: float,
    cal_jump: float,
    cal_drift: float,
    Xout: FloatArray,
    Pout: FloatArray,
    nu_si: FloatArray,
    S_si: FloatArray,
    w: ObserverWorkspace,
) -> tuple[float, int, int]:
    """`update` into Xout (6,), Pout (6, 6) (neither may be X or Ps), nu_si (4,), S_si (4, 4) with a
    workspace (`observer_workspace`). Returns (nis, dof, status); where status != 0, Xout and Pout hold
    nothing meaningful, nu_si and S_si are as `update` returns them then (scaled, NaN-free)."""
    wm, wv, wi, _ws, _Mw, _Jw, _piv = w
    Xs = wv[_V_XS]
    for j in range(NXA):
        Xs[j] = X[j] / STATE_SCALE[j]
    ys = wv[_V_YS, :NYM]
    for i in range(NYM):
        ys[i] = y[i] / OUTPUT_SCALE[i] if valid[i] else 0.0
    # Joint prior innovation and its covariance (for NIS and the outputs).
    nu = wv[_V_NU, :NYM]
    for i in range(NYM):
        s = 0.0
        for j in range(NXA):
            s += C[i, j] * Xs[j]
        nu[i] = ys[i] - s
    CP = wm[_M_CP, :NYM, :]
    for i in range(NYM):
        for j in range(NXA):
            s = 0.0
            for t in range(NXA):
                s += C[i, t] * Ps[t, j]
            CP[i, j] = s
    S = wm[_M_S, :NYM, :NYM]
    for i in range(NYM):
        for j in range(i, NYM):
            s = 0.0
            for t in range(NXA):
                s += CP[i, t] * C[j, t]
            S[i, j] = s
            S[j, i] = s
        S[i, i] += rs[i]
    idx = wi[_I_IDX]
    dof = 0
    for i in range(NYM):
        if valid[i]:
            idx[dof] = i
            dof += 1
    nis = math.nan
    if dof > 0:
        Sv = wm[_M_SV, :dof, :dof]
        nv = wv[_V_NV, :dof]
        for a in range(dof):
            nv[a] = nu[idx[a]]
            for b in range(dof):
                Sv[a, b] = S[idx[a], idx[b]]
        L = wm[_M_L, :dof, :dof]
        if not cholesky(Sv, dof, L):
            _copy_prior_outputs(nu, S, nu_si, S_si)
            return nis, dof, STATUS_NOT_POSITIVE_DEFINITE
        z = wv[_V_Z, :dof]
        cho_solve(L, nv, z)
        nis = 0.0
        for a in range(dof):
            nis += nv[a] * z[a]

    # 1. Pressure (non-fault) rows: optimal gain K = P C^T S^-1 via Cholesky, Joseph covariance.
    m = 0
    for i in range(NYM):
        if valid[i] and i != fault_row:
            m += 1
    P = Pout
    for i in range(NXA):
        for j in range(NXA):
            P[i, j] = Ps[i, j]
    if m > 0:
        Cm = wm[_M_CM, :m, :]
        Rm = wv[_V_RM, :m]
        rows = wi[_I_ROWS, :m]
        a = 0
        for i in range(NYM):
            if valid[i] and i != fault_row:
                rows[a] = i
                Rm[a] = rs[i]
                for j in range(NXA):
                    Cm[a, j] = C[i, j]
                a += 1
        Sm = wm[_M_SM, :m, :m]
        for a in range(m):
            for b in range(m):
                Sm[a, b] = S[rows[a], rows[b]]
        L = wm[_M_L, :m, :m]
        if not cholesky(Sm, m, L):
            _copy_prior_outputs(nu, S, nu_si, S_si)
            return nis, dof, STATUS_NOT_POSITIVE_DEFINITE
        # K^T = S^-1 (C P): solve column by column of C P (P symmetric).
        K = wm[_M_K, :, :m]
        rhs = wv[_V_RHS, :m]
        col = wv[_V_COL2, :m]
        for j in range(NXA):
            for a in range(m):
                rhs[a] = CP[rows[a], j]
            cho_solve(L, rhs, col)
            for a in range(m):
                K[j, a] = col[a]
        for j in range(NXA):
            s = 0.0
            for a in range(m):
                s += K[j, a] * nu[rows[a]]
            Xs[j] += s
        joseph_update(P, K, Cm, Rm, wm[_M_JA2], wm[_M_JB2], P)

    # 2. Fault row: UIO channel; during the start-up calibration also the gated position calibration.
    f = fault_row
    if valid[f] and calibrating:
        calibration_row(Xs, P, ys[f], rs[f], C[f], ebar_col, f, g, cal_gate, cal_jump, cal_drift, wm, wv)
    elif valid[f]:
        s = 0.0
        for j in range(NXA):
            s += C[f, j] * Xs[j]
        nu_f = ys[f] - s
        Kf = wm[_M_K, :, :1]
        for j in range(NXA):
            Kf[j, 0] = g * ebar_col[j] * OUTPUT_SCALE[f] / STATE_SCALE[j]
        for j in range(NXA):
            Xs[j] += Kf[j, 0] * nu_f
        Cf = C[f : f + 1, :]
        Rf = rs[f : f + 1]
        joseph_update(P, Kf, Cf, Rf, wm[_M_JA2], wm[_M_JB2], P)

    for j in range(NXA):
        Xout[j] = Xs[j] * STATE_SCALE[j]
    for i in range(NYM):
        nu_si[i] = nu[i] * OUTPUT_SCALE[i] if valid[i] else math.nan
        for j in range(NYM):
            S_si[i, j] = S[i, j] * (OUTPUT_SCALE[i] * OUTPUT_SCALE[j])
    return nis, dof, STATUS_OK


@njit_noalloc
def _copy_prior_outputs(nu: FloatArray, S: FloatArray, nu_out: FloatArray, S_out: FloatArray) -> None:
    """What `update` returns as (nu, S) when it fails: the scaled prior innovation and covariance."""
    for i in range(NYM):
        nu_out[i] = nu[i]
        for j in range(NYM):
            S_out[i, j] = S[i, j]


@njit
def unscale_covariance(Ps: FloatArray) -> FloatArray:
    """P in SI units from its scaled form."""
    out = np.empty((NXA, NXA))
    unscale_covariance_into(Ps, out)
    return out


@njit_noalloc
def unscale_covariance_into(Ps: FloatArray, out: FloatArray) -> None:
    """`unscale_covariance` into out (6, 6)."""
    for i in range(NXA):
        for j in range(NXA):
            out[i, j] = Ps[i, j] * (STATE_SCALE[i] * STATE_SCALE[j])


REASON_USED = 0
REASON_MISSING = 1
REASON_NONFINITE = 2
REASON_OUT_OF_RANGE = 3


@njit_noalloc
def covariance_health(P: FloatArray, inv_norm2: FloatArray) -> tuple[float, bool]:
    """(normalised trace sum_i P_ii inv_norm2_i, every entry finite) of an SI covariance P (6, 6), for the
    divergence check after each step (Ekbuio.step and its fused twin). The trace is summed in index order."""
    trace = 0.0
    finite = True
    for i in range(NXA):
        trace += P[i, i] * inv_norm2[i]
        for j in range(NXA):
            if not math.isfinite(P[i, j]):
                finite = False
    return trace, finite


@njit
def screen(y: FloatArray, valid: np.ndarray, limits: FloatArray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of y (4,) usable in the update and why not: limits = [x_min, x_max, p_min, p_max] (m, Pa).

    Returns (used (4,) bool, reason (4,) int: 0 used, 1 missing, 2 not finite, 3 out of range).
    """
    used = np.zeros(NYM, dtype=np.bool_)
    reason = np.zeros(NYM, dtype=np.int64)
    screen_into(y, valid, limits, used, reason)
    return used, reason


@njit_noalloc
def screen_into(y: FloatArray, valid: np.ndarray, limits: FloatArray, used: np.ndarray, reason: np.ndarray) -> None:
    """`screen` into used (4,) bool and reason (4,) int."""
    for i in range(NYM):
        used[i] = False
        reason[i] = REASON_USED
        lo = limits[0] if i == 0 else limits[2]
        hi = limits[1] if i == 0 else limits[3]
        if not valid[i]:
            reason[i] = REASON_MISSING
        elif not math.isfinite(y[i]):
            reason[i] = REASON_NONFINITE
        elif y[i] < lo or y[i] > hi:
            reason[i] = REASON_OUT_OF_RANGE
        else:
            used[i] = True


@njit_noalloc
def step(
    X: FloatArray,
    Ps: FloatArray,
    y: FloatArray,
    valid: np.ndarray,
    voltage: float,
    mode: int,
    calibrating: bool,
    dt: float,
    substeps: int,
    p: FloatArray,
    qs: FloatArray,
    rs: FloatArray,
    C: FloatArray,
    ebar_col: FloatArray,
    fault_row: int,
    g: float,
    limits: FloatArray,
    cal_gate: float,
    cal_jump: float,
    cal_drift: float,
    Xout: FloatArray,
    Psout: FloatArray,
    P: FloatArray,
    nu: FloatArray,
    S: FloatArray,
    used: np.ndarray,
    reason: np.ndarray,
    w: ObserverWorkspace,
) -> tuple[float, int, int]:
    """One observer step: screen y_k, predict over [t_{k-1}, t_k] with the held input (valve `mode`, 0 = hold),
    update (the calibration bounds as in `update`).

    Writes the new state into Xout (6,), Psout (6, 6) scaled (neither may be X or Ps), P (6, 6) SI, nu (4,)
    and S (4, 4) SI (as `update`), used and reason (4,) (as `screen`); w is the caller's
    `observer_workspace()`, kept across steps (no allocation per step). Returns (nis, dof, status).

    Where status != 0, Xout and Psout hold nothing meaningful and P is the SI form of the input Ps; nu and
    S are NaN after a failed prediction and as `update` returns them after a failed update."""
    screen_into(y, valid, limits, used, reason)
    wm = w[0]
    Xp = w[1][_V_XP]
    Pp = wm[_M_PP]
    st = predict_into(X, Ps, voltage, mode, dt, substeps, p, qs, False, Xp, Pp, w)
    if st != STATUS_OK:
        unscale_covariance_into(Ps, P)
        for i in range(NYM):
            nu[i] = math.nan
            for j in range(NYM):
                S[i, j] = math.nan
        return math.nan, 0, st
    nis, dof, st = update_into(
        Xp,
        Pp,
        y,
        used,
        rs,
        C,
        ebar_col,
        fault_row,
        g,
        calibrating,
        cal_gate,
        cal_jump,
        cal_drift,
        Xout,
        Psout,
        nu,
        S,
        w,
    )
    if st != STATUS_OK:
        unscale_covariance_into(Ps, P)
        return nis, dof, st
    unscale_covariance_into(Psout, P)
    return nis, dof, STATUS_OK


@njit
def run(
    X0: FloatArray,
    Ps0: FloatArray,
    Y: FloatArray,
    valid: np.ndarray,
    voltages: FloatArray,
    modes: np.ndarray,
    k0: int,
    calibration_steps: int,
    dt: float,
    substeps: int,
    p: FloatArray,
    qs: FloatArray,
    rs: FloatArray,
    C: FloatArray,
    ebar_col: FloatArray,
    fault_row: int,
    g: float,
    limits: FloatArray,
    cal_gate: float = 4.0,
    cal_jump: float = 0.0,
    cal_drift: float = 0.0,
) -> tuple[
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    FloatArray,
]:
    """n observer steps in one loop (the same `step` as per-sample calls): step i predicts over
    [t_{k-1}, t_k] with voltages[i] / modes[i] and updates with Y[i] (n, 4) / valid[i], k = k0 + 1 + i.

    Returns (X (n, 6), P (n, 6, 6) SI, nu (n, 4), S (n, 4, 4), nis (n,), dof (n,), used (n, 4),
    reason (n, 4), status (n,), Ps_last). It stops at the first failure; later rows are NaN, status set.
    """
    n = Y.shape[0]
    Xo = np.full((n, NXA), np.nan)
    Po = np.full((n, NXA, NXA), np.nan)
    nuo = np.full((n, NYM), np.nan)
    So = np.full((n, NYM, NYM), np.nan)
    niso = np.full(n, np.nan)
    dofo = np.zeros(n, dtype=np.int64)
    usedo = np.zeros((n, NYM), dtype=np.bool_)
    reasono = np.zeros((n, NYM), dtype=np.int64)
    sto = np.zeros(n, dtype=np.int64)
    X = X0.copy()
    Ps = Ps0.copy()
    Xn = np.empty(NXA)
    Psn = np.empty((NXA, NXA))
    P = np.empty((NXA, NXA))
    nu = np.empty(NYM)
    S = np.empty((NYM, NYM))
    w = observer_workspace()
    for i in range(n):
        k = k0 + 1 + i
        cal = k < calibration_steps
        nis, dof, st = step(
            X, Ps, Y[i], valid[i], voltages[i], modes[i], cal, dt, substeps, p, qs, rs, C, ebar_col, fault_row, g,
            limits, cal_gate, cal_jump, cal_drift, Xn, Psn, P, nu, S, usedo[i], reasono[i], w,
        )  # fmt: skip
        if st != STATUS_OK:
            sto[i:] = st
            break
        X, Xn = Xn, X  # the new state becomes the next step's input; its buffer is reused
        Ps, Psn = Psn, Ps
        Xo[i] = X
        Po[i] = P
        nuo[i] = nu
        So[i] = S
        niso[i] = nis
        dofo[i] = dof
    return Xo, Po, nuo, So, niso, dofo, usedo, reasono, sto, Ps
