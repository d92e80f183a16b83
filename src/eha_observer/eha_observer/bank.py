"""Compiled (numba) observer bank for sensor-fault isolation: the generalised observer scheme (GOS, Frank 1990).

Shapes and units follow eha_observer.uio: X = [v, x_p, P1, Ph, Pr, d^s], y = [x_p + d^s, P1, Ph, Pr]. The bank
has m members (m = 3 here: one per pressure sensor); member i is the EKBUIO of eha_observer.kernels with the
measurement rows `blind[i]` removed from its update (its own sensor and every sensor already isolated). Its
plant state is decoupled from the position sensor by the UIO channel like the main observer's, so every
member is blind to the position sensor as far as the plant state goes (docs/observer.md, "Sensor-fault
isolation").

One call per sample k (all members in one compiled loop, the same input as the main observer):

    screen y_k; for each member i:
        X_{k|k-1}, P_{k|k-1} = predict(X_{k-1}, P_{k-1}, u_{k-1})                  (kernels.predict, eq 36)
        z_{i,c} = (y_c - C_c X_{k|k-1}) / sqrt(C_c P_{k|k-1} C_c^T + R_c + mv_c)   every usable row c, (m, 4)
        X_k, P_k = update(X_{k|k-1}, P_{k|k-1}, y_k, usable & ~blind[i])           (kernels.update, eqs 37-38)

mv_c is the variance the remaining uncertainty of the online parameter estimate leaves in row c
(eha_observer.adaptation: H P_theta H^T; 0 without adaptation). z_{i,c} of a row the member does not use
is its prediction of sensor c from the other sensors and the model (an output-estimation residual,
unaffected by a fault of sensor c); z of a row it uses is its innovation.
Without a fault every z_{i,c} is N(0, 1) (the filter is consistent: docs/observer.md, NIS).

Residual tests (Page's CUSUM, Basseville & Nikiforov 1993, sec 2.2), per member and pressure row, in
log-likelihood-ratio units:

    mean shift by +-delta (sigma units), two-sided, on the clipped residual zc_k = min(max(z_k, -c), c):
        g+_k = max(0, g+_{k-1} + delta zc_k - delta^2 / 2),  g-_k = max(0, g-_{k-1} - delta zc_k - delta^2 / 2)
    (Huber-type robust CUSUM: one sample adds at most delta c - delta^2/2, so an alarm needs a persistent
    deviation; a short model mismatch, e.g. one sample predicted with the wrong input, is not a sensor fault)
    variance collapse to lambda (frozen or attenuated output) on the increments of the residual in sensor-noise
    units, zn_k = (y_c - C_c X_{k|k-1}) / sqrt(R_c), e_k = (zn_k - zn_{k-1}) / sqrt 2:
        gv_k = max(0, gv_{k-1} - ln(lambda) / 2 - e_k^2 (1/lambda - 1) / 2)
    (the difference cancels the slowly varying prediction error and keeps the sensor's own noise, so e_k has
    variance >= 1 for a healthy sensor whatever the member's state uncertainty; whitened by sqrt(C P C^T + R)
    instead, the increments of a member's prediction of its blind row had a std of 0.91-0.94 and the
    collapse test drifted towards its threshold on a healthy sensor)

alarm_{i,c} = g+ > h_mean or g- > h_mean or gv > h_var. A missing row leaves its statistics unchanged.
A row is consistent when all three statistics are at most `consistency` times their thresholds.

Decision (single fault at a time, GOS): pressure sensor s is isolated at sample k when
    (a) the member blind to s sees the fault: alarm_{s,s} (its prediction of sensor s disagrees),
    (b) that member is consistent on the rows c it uses (statistics <= consistency * thresholds),
    (c) every other member (which uses sensor s) sees it too: alarm_{j,s} for all j != s not isolated,
and s is the only sensor meeting (a)-(c); or when row s delivered no usable sample for `dropout_samples`
consecutive samples (dropout, non-finite or implausible readings).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from eha_common.jit import njit, njit_noalloc
from eha_observer.kernels import (
    NXA,
    NYM,
    OUTPUT_SCALE,
    STATE_SCALE,
    STATUS_OK,
    ObserverWorkspace,
    observer_workspace,
    predict_into,
    screen_into,
    update_into,
)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

# Why a sensor was isolated (IsolationState.reason): 0 not isolated.
REASON_NONE = 0
REASON_MEAN = 1  # mean-shift CUSUM (bias, gain, drift)
REASON_VARIANCE = 2  # variance-collapse CUSUM (stuck, attenuated)
REASON_NO_DATA = 3  # no usable sample for dropout_samples samples
REASON_FLAG = 4  # position sensor: the EKBUIO's d^s detector flag

# (observer workspace, vectors (4, 6), matrices (3, 6, 6), reasons (4,), row mask (4,)): the scratch of `bank_step`.
BankWorkspace = tuple[ObserverWorkspace, FloatArray, FloatArray, IntArray, BoolArray]


@njit
def bank_workspace() -> BankWorkspace:
    """Scratch of `bank_step`: (an observer workspace, vectors (4, 6), matrices (3, 6, 6), reasons (4,),
    a member's row mask (4,))."""
    return (
        observer_workspace(),
        np.zeros((4, NXA)),
        np.zeros((3, NXA, NXA)),
        np.zeros(NYM, dtype=np.int64),
        np.zeros(NYM, dtype=np.bool_),
    )


@njit_noalloc
def bank_step(
    Xb: FloatArray,
    Psb: FloatArray,
    blind: np.ndarray,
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
    mv: FloatArray,
    z: FloatArray,
    zn: FloatArray,
    used: np.ndarray,
    status: IntArray,
    bw: BankWorkspace,
) -> None:
    """Step every member over [t_{k-1}, t_k] and update it with y_k (module docstring), in place.

    Xb (m, 6) SI states, Psb (m, 6, 6) scaled covariances (kernels), blind (m, 4) rows each member ignores;
    the other inputs as kernels.step (the start-up calibration bounds included, so a member is the main
    observer without its rows, calibration and all); mv (4,) the model variance of each row (scaled units,
    eha_observer.adaptation; zeros without adaptation), added to the residual's variance. Writes z (m, 4)
    the normalised prior residuals (NaN where the row is unusable), zn (m, 4) the same residuals in
    sensor-noise units r / sqrt(R_c) (the variance test's input), used (4,) the usable rows of y_k and
    status (m,) the kernels status of each member (a failed member keeps its state); bw is the caller's
    `bank_workspace()`, kept across steps.
    """
    w, vecs, mats, reason, mask = bw
    m = Xb.shape[0]
    screen_into(y, valid, limits, used, reason)
    Xp = vecs[0]
    Xu = vecs[1]
    nu = vecs[2, :NYM]
    Pp = mats[0]
    Pu = mats[1]
    S = mats[2, :NYM, :NYM]
    for i in range(m):
        status[i] = STATUS_OK
        for c in range(NYM):
            z[i, c] = math.nan
            zn[i, c] = math.nan
        st = predict_into(Xb[i], Psb[i], voltage, mode, dt, substeps, p, qs, False, Xp, Pp, w)  # as kernels.step
        if st != STATUS_OK:
            status[i] = st
            continue
        for c in range(NYM):
            if not used[c]:
                continue
            r = y[c] / OUTPUT_SCALE[c]
            s = rs[c] + mv[c]  # + the model variance the parameter uncertainty leaves (eha_observer.adaptation)
            for j in range(NXA):
                r -= C[c, j] * Xp[j] / STATE_SCALE[j]
                for t in range(NXA):
                    s += C[c, j] * Pp[j, t] * C[c, t]
            z[i, c] = r / math.sqrt(s) if s > 0.0 else math.nan
            zn[i, c] = r / math.sqrt(rs[c]) if rs[c] > 0.0 else math.nan
        for c in range(NYM):
            mask[c] = used[c] and not blind[i, c]
        _nis, _dof, st = update_into(
            Xp, Pp, y, mask, rs, C, ebar_col, fault_row, g, calibrating, cal_gate, cal_jump, cal_drift, Xu, Pu, nu, S, w
        )
        if st != STATUS_OK:
            status[i] = st
            continue
        for j in range(NXA):
            Xb[i, j] = Xu[j]
            for t in range(NXA):
                Psb[i, j, t] = Pu[j, t]


@njit_noalloc
def cusum_update(
    z: FloatArray,
    zn: FloatArray,
    zn_prev: FloatArray,
    g_pos: FloatArray,
    g_neg: FloatArray,
    g_var: FloatArray,
    delta: float,
    clip: float,
    log_lambda: float,
    inv_lambda: float,
) -> None:
    """Advance the CUSUM statistics (m, 4) in place with the residuals z (m, 4) and, for the variance test,
    zn (m, 4) (bank_step; module docstring).

    zn_prev (m, 4) holds the last finite zn of each row (NaN before the first); a NaN z leaves the row's
    statistics unchanged. Row 0 (position) is skipped: the position sensor is tested through d^s.
    """
    m = z.shape[0]
    half_d2 = 0.5 * delta * delta
    for i in range(m):
        for c in range(1, NYM):
            zi = z[i, c]
            if not math.isfinite(zi):
                continue
            zc = max(min(zi, clip), -clip)
            a = g_pos[i, c] + delta * zc - half_d2
            g_pos[i, c] = a if a > 0.0 else 0.0
            b = g_neg[i, c] - delta * zc - half_d2
            g_neg[i, c] = b if b > 0.0 else 0.0
            zni = zn[i, c]
            zp = zn_prev[i, c]
            if math.isfinite(zp) and math.isfinite(zni):
                e2 = 0.5 * (zni - zp) * (zni - zp)
                v = g_var[i, c] - 0.5 * log_lambda - 0.5 * e2 * (inv_lambda - 1.0)
                g_var[i, c] = v if v > 0.0 else 0.0
            zn_prev[i, c] = zni


@njit_noalloc
def member_statistics(
    g_pos: FloatArray,
    g_neg: FloatArray,
    g_var: FloatArray,
    member_row: IntArray,
    h_mean: float,
    h_var: float,
    statistic: FloatArray,
) -> None:
    """Each member's own row r = member_row[i]: statistic[r] = max(g_pos[i, r] / h_mean, g_neg[i, r] / h_mean,
    g_var[i, r] / h_var) (the largest CUSUM over its threshold; >= 1 means the member's test fired), in place;
    the other entries are left as they are. The statistics are finite or +inf and >= +0.0, so max does not
    depend on the order of its arguments."""
    for i in range(member_row.shape[0]):
        r = member_row[i]
        statistic[r] = max(g_pos[i, r] / h_mean, g_neg[i, r] / h_mean, g_var[i, r] / h_var)


@njit_noalloc
def member_outputs(
    z: FloatArray,
    g_pos: FloatArray,
    g_neg: FloatArray,
    g_var: FloatArray,
    member_row: IntArray,
    h_mean: float,
    h_var: float,
    residual: FloatArray,
    statistic: FloatArray,
) -> None:
    """`member_statistics`, and residual[r] = z[i, r] (each member's normalised residual of its own row)."""
    for i in range(member_row.shape[0]):
        residual[member_row[i]] = z[i, member_row[i]]
    member_statistics(g_pos, g_neg, g_var, member_row, h_mean, h_var, statistic)


@njit_noalloc
def count_nodata(nodata: IntArray, used: BoolArray, valid: BoolArray) -> None:
    """Consecutive samples without a usable reading, per sensor, in place: 0 where used, else one more. A sample
    of which nothing arrived at all (valid all False) leaves the counts as they are (SensorIsolator)."""
    if valid.any():
        for c in range(nodata.shape[0]):
            nodata[c] = 0 if used[c] else nodata[c] + 1


@njit_noalloc
def decide(
    g_pos: FloatArray,
    g_neg: FloatArray,
    g_var: FloatArray,
    h_mean: float,
    h_var: float,
    consistency: float,
    member_row: IntArray,
    isolated: np.ndarray,
) -> tuple[int, int]:
    """The GOS decision of the module docstring over the pressure rows: (row, reason) or (-1, 0).

    consistency in (0, 1]: the share of the thresholds below which a used row counts as consistent in (b);
    member_row (m,) the row each member is blind to; isolated (4,) rows already isolated (excluded).
    """
    hm_b = consistency * h_mean
    hv_b = consistency * h_var
    m = member_row.shape[0]
    found = -1
    why = REASON_NONE
    for i in range(m):
        s = member_row[i]
        if isolated[s]:
            continue
        a_mean = g_pos[i, s] > h_mean or g_neg[i, s] > h_mean
        a_var = g_var[i, s] > h_var
        if not (a_mean or a_var):
            continue  # (a)
        consistent = True
        for c in range(1, NYM):
            if c != s and not isolated[c] and (g_pos[i, c] > hm_b or g_neg[i, c] > hm_b or g_var[i, c] > hv_b):
                consistent = False  # (b)
        if not consistent:
            continue
        seen = True
        for j in range(m):
            r = member_row[j]
            if j != i and not isolated[r] and not (g_pos[j, s] > h_mean or g_neg[j, s] > h_mean or g_var[j, s] > h_var):
                seen = False  # (c)
        if not seen:
            continue
        if found >= 0:
            return -1, REASON_NONE  # two candidates: not isolable yet
        found = s
        why = REASON_MEAN if a_mean else REASON_VARIANCE
    return found, why
