"""Compiled (numba) twins of the per-sample closed loop: one `closed_loop_kernel` call runs all samples.

The step-by-step runner (eha_bringup.scenario.closed_loop) calls the cores of the four nodes once per sample
from Python; this module runs the same sample loop in one nopython function. The physics is not written
twice: the plant is advanced by `eha_plant_sim.integrator.zoh_step_kernel` and the observer by
`eha_observer.kernels.step`/`screen`, the very kernels the nodes call. The pure-Python cores get a numba
twin here, each a transcription of its source with the same float64 operations in the same order (the
equality tests in test_fused_loop.py compare every stream bit for bit):

    twin                      source (the reference)                          state
    compose_reading           eha_plant_sim.faults.FaultInjector.apply       stuck latch, last output
                              (composition 1-5; the time-only terms come
                              precomputed, eha_bringup.scenario.fused)
    observer_process          eha_observer.supervisor.SupervisedObserver      X, P_s, k, initialised, recovering,
                              + Ekbuio.initialize (start-up prior, gated   from_sensor
                              calibration) / step (health check)
    isolator_step             eha_observer.isolation.SensorIsolator.step     bank states, CUSUMs, dropout counts,
                              (+ _isolate / _sync; the main observer's       latched rows, synced
                              valid rows masked as IsolatingObserver.process;
                              numerics: eha_observer.bank, called as is)
    detector_update           eha_observer.detector.FaultDetector.update     flag, above, below
    switch_select             eha_ftc_switch.switch.FlagSwitch.select        mode, counts, last output
                              (lockstep: estimate and flag ages are 0)
    controller_step           eha_belbic.controller.PositionController       held command, stale count,
                              + belbic.Belbic / pid.Pid + conditioning        weights, filters, integrals
    guard_filter              eha_common.command_guard.CommandGuard.filter   last valid voltage

State lives in small float64 / int64 arrays with the index constants below (no allocation per sample). The
`_F*`, `_I*`, `_C*` indices are private to this module and its packer (eha_bringup.scenario.fused).
Python's `min(a, b)` / `max(a, b)` are spelt out (`b if b < a else a`, `b if b > a else a`) because that
is exactly what CPython evaluates.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from eha_belbic.controller import MAX_ABS_INPUT_M
from eha_common.jit import njit, njit_noalloc
from eha_observer import adaptation, bank, kernels
from eha_plant_sim.integrator import forget_evaluation, workspace, zoh_step_into

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

NXA = 6
NY = 4

# Feedback source codes (eha_ftc_switch.switch.Source order).
SOURCE_SENSOR = 0
SOURCE_ESTIMATE = 1
SOURCE_NONE = 2
SOURCE_NAMES: tuple[str, str, str] = ("sensor", "estimate", "none")

# Loop status codes (the packer raises the stepwise runner's exception for each).
STATUS_OK = 0
STATUS_NONFINITE_COMMAND = 1  # PlantSimulator.step: InvalidCommandError
STATUS_INTEGRATION_FAILED = 2  # PlantSimulator.step: IntegrationError

# ---- observer: float parameters (obs_f), int parameters (obs_i), int state (obs_s) ---------------------
OF_DT = 0
OF_G = 1
OF_MAX_TRACE = 2
OF_VAR_V0 = 3  # initial_velocity_std ** 2
OF_VAR_FILL = 4  # (50e5) ** 2: variance of a pressure that is unusable at initialisation
OF_HAS_PRIOR = 5  # 1: a start-up position is configured (initial.position_source prior)
OF_INIT_POS = 6  # initial.position, m
OF_INIT_POS_VAR = 7  # initial.position_std ** 2
OF_CAL_GATE = 8  # start-up calibration bounds (Ekbuio._cal_gate, _cal_jump, _cal_drift; scaled units)
OF_CAL_JUMP = 9
OF_CAL_DRIFT = 10
OF_N = 11
OI_SUBSTEPS = 0
OI_FAULT_ROW = 1
OI_CAL_STEPS = 2
OI_N = 3
OS_INIT = 0  # observer initialised (Ekbuio.initialized)
OS_K = 1  # Ekbuio._k
OS_RECOVERING = 2  # SupervisedObserver.recovering
OS_FROM_SENSOR = 3  # Ekbuio._from_sensor: the next initialisation starts from the reading
OS_N = 4

# ---- sensor isolation (eha_observer.isolation.SensorIsolator): float parameters -----------------------
IF_ENABLED = 0
IF_MEAN_SHIFT = 1
IF_MEAN_THRESHOLD = 2
IF_CLIP = 3
IF_CONSISTENCY = 4
IF_LOG_LAMBDA = 5  # math.log(variance_ratio)
IF_INV_LAMBDA = 6  # 1.0 / variance_ratio
IF_VAR_THRESHOLD = 7
IF_DROPOUT = 8
IF_KAPPA = 9  # detector threshold, m (the position entry's statistic)
IF_N = 10
NM = 3  # bank members, blind to rows 1, 2, 3 (isolation.MEMBER_ROWS)

# ---- detector: float parameters, int state -------------------------------------------------------------
DF_KAPPA = 0
DF_RELEASE_RATIO = 1
DF_PERSISTENCE = 2
DF_RELEASE_PERSISTENCE = 3
DF_LATCH = 4
DF_N = 5
DS_FLAG = 0
DS_ABOVE = 1
DS_BELOW = 2
DS_N = 3

# ---- switch: float parameters, int state ---------------------------------------------------------------
SF_ENABLED = 0
SF_RETURN = 1  # return_policy is RETURN
SF_RETURN_AFTER = 2
SF_RETURN_MAX_DEV = 3
SF_MAX_MISSING = 4
SF_MAX_HOLD = 5
SF_SENSOR_MIN = 6
SF_SENSOR_MAX = 7
SF_N = 8
SS_MODE = 0  # 0 sensor, 1 estimate
SS_CLEAR = 1
SS_HOLD = 2
SS_MISSING = 3
SS_LAST_SET = 4
SS_N = 5

# ---- controller: float parameters (ctl_f), float state (ctl_s) -----------------------------------------
CF_KIND = 0  # 0 BELBIC, 1 PID
CF_STALE_SAMPLES = 1
CF_DT = 2  # conditioning dt (learning, int u)
CF_LIMIT = 3  # output_limit, V
CF_L = 4
CF_C = 5
CF_KE = 6
CF_KU = 7
CF_KR = 8
CF_KP = 9
CF_KI = 10
CF_KD = 11
CF_ALPHA = 12
CF_BETA = 13
CF_VMAX = 14
CF_WLIM = 15
CF_OFC_TH = 16
CF_LEARNING = 17
CF_REW_ZERO = 18
CF_REW_LIMIT = 19
CF_IU_LIMIT = 20
CF_LP_A = 21  # feedback low-pass gain
CF_D_DT = 22  # derivative dt
CF_D_A = 23  # derivative low-pass gain
CF_I_DT = 24  # error integrator dt
CF_I_LIMIT = 25  # error integrator bound
CF_N = 26
CS_LAST = 0  # PositionController._last
CS_UNUSABLE = 1
CS_V = 2  # 4 amygdala weights (BELBIC)
CS_W = 6  # 3 orbitofrontal weights (BELBIC)
CS_LP_SET = 9
CS_LP_Y = 10
CS_D_LP_SET = 11
CS_D_LP_Y = 12
CS_D_PREV_SET = 13
CS_D_PREV = 14
CS_D_VAL = 15
CS_INT = 16
CS_IU = 17
CS_PREV_UNSAT = 18
CS_PREV_REW = 19
CS_N = 20

# ---- command guard: float parameters, float state ------------------------------------------------------
GF_LIMIT = 0
GF_REJECT = 1
GF_N = 2


# Scratch of the observer and bank steps, allocated once per loop (kernels.observer_workspace, bank_workspace).
# (workspace, X, Ps, P (SI), nu, S, used, reason): kernels.step's outputs.
ObserverScratch = tuple[
    kernels.ObserverWorkspace, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, BoolArray, IntArray
]
# (bank workspace, z (3, 4), used (4,), status (3,), reason (4,), candidates (4,)): bank.bank_step's outputs,
# screen's reasons and the candidate rows of an isolation.
BankScratch = tuple[bank.BankWorkspace, FloatArray, FloatArray, BoolArray, IntArray, IntArray, IntArray]


@njit
def observer_scratch() -> ObserverScratch:
    """Scratch of `observer_step`: a `kernels.observer_workspace()` and the outputs of `kernels.step`."""
    return (
        kernels.observer_workspace(),
        np.empty(NXA),
        np.empty((NXA, NXA)),
        np.empty((NXA, NXA)),
        np.empty(NY),
        np.empty((NY, NY)),
        np.zeros(NY, dtype=np.bool_),
        np.zeros(NY, dtype=np.int64),
    )


@njit
def bank_scratch() -> BankScratch:
    """Scratch of `isolator_step`: a `bank.bank_workspace()`, the outputs of `bank.bank_step` (z, zn, used,
    status), a reason row
    and the candidate rows of an isolation."""
    return (
        bank.bank_workspace(),
        np.empty((NM, NY)),
        np.empty((NM, NY)),
        np.zeros(NY, dtype=np.bool_),
        np.zeros(NM, dtype=np.int64),
        np.zeros(NY, dtype=np.int64),
        np.zeros(NY, dtype=np.int64),
    )


@njit_noalloc
def compose_reading(
    healthy: FloatArray,
    has_faults: bool,
    gain: FloatArray,
    add: FloatArray,
    rep_set: BoolArray,
    rep_val: FloatArray,
    stuck: BoolArray,
    held_set: BoolArray,
    held: FloatArray,
    last_set: BoolArray,
    last: FloatArray,
    zeros: FloatArray,
    out: FloatArray,
) -> None:
    """FaultInjector.apply's composition for one sample (eha_plant_sim.faults, steps 1-4), into `out` (4,).

    gain, add, rep_set, rep_val, stuck (4,): the sample's active-fault terms in configuration order
    (product of gains, sum of additive terms, first non-finite replacement, any stuck fault). held_set/held
    are the stuck latches, last_set[0]/last the previous sample's outputs; all updated in place. zeros (4,):
    the sensors' zeros (a gain scales the reading about it: `sensors.position_zero`).
    """
    if not has_faults:
        for c in range(NY):
            out[c] = healthy[c]
            last[c] = out[c]
        last_set[0] = True
        return
    for c in range(NY):
        z = zeros[c]
        y = (gain[c] * healthy[c] if z == 0.0 else z + gain[c] * (healthy[c] - z)) + add[c]
        if rep_set[c]:
            y = rep_val[c]
        if stuck[c]:
            if not held_set[c]:
                held[c] = y if not last_set[0] else last[c]
                held_set[c] = True
            y = held[c]
        else:
            held_set[c] = False
        out[c] = y
    for c in range(NY):
        last[c] = out[c]
    last_set[0] = True


@njit_noalloc
def detector_update(d: float, prm: FloatArray, st: IntArray) -> bool:
    """FaultDetector.update: flag of sample k from d^s_k (m); st = [flag, above, below] updated."""
    a = abs(d) if math.isfinite(d) else math.inf
    kappa = prm[DF_KAPPA]
    st[DS_ABOVE] = st[DS_ABOVE] + 1 if a > kappa else 0
    st[DS_BELOW] = st[DS_BELOW] + 1 if a <= prm[DF_RELEASE_RATIO] * kappa else 0
    if st[DS_FLAG] == 0:
        if st[DS_ABOVE] >= prm[DF_PERSISTENCE]:
            st[DS_FLAG] = 1
    elif prm[DF_LATCH] == 0.0 and st[DS_BELOW] >= prm[DF_RELEASE_PERSISTENCE]:
        st[DS_FLAG] = 0
    return st[DS_FLAG] != 0


@njit
def observer_initialize(
    y: FloatArray,
    valid: BoolArray,
    limits: FloatArray,
    measurement_noise: FloatArray,
    state_scale2: FloatArray,
    rs: FloatArray,
    C: FloatArray,
    ebar_col: FloatArray,
    obs_f: FloatArray,
    obs_i: IntArray,
    obs_s: IntArray,
    X: FloatArray,
    Ps: FloatArray,
) -> int:
    """Ekbuio.initialize (sample k = 0): X, P_s (scaled) in place, then with a start-up position prior and a
    usable position reading the position-only update of Ekbuio._update_only.

    Returns 0 where it raises before initialising (the position must come from an unusable reading), 1 when
    initialised, 2 when initialised but the update raised (innovation covariance not positive definite).
    """
    used, _ = kernels.screen(y, valid, limits)
    prior = obs_f[OF_HAS_PRIOR] != 0.0 and obs_s[OS_FROM_SENSOR] == 0
    if not prior and not used[0]:
        return 0
    var = np.zeros(NXA)
    for i in range(NXA):
        X[i] = 0.0
    if prior:
        X[1] = obs_f[OF_INIT_POS]
        var[1] = obs_f[OF_INIT_POS_VAR]
    else:
        X[1] = y[0]
        var[1] = measurement_noise[0]
    var[0] = obs_f[OF_VAR_V0]
    for i in range(1, NY):
        if used[i]:
            X[i + 1] = y[i]
            var[i + 1] = measurement_noise[i]
        else:
            X[i + 1] = 0.0
            var[i + 1] = obs_f[OF_VAR_FILL]
    for i in range(NXA):
        for j in range(NXA):
            Ps[i, j] = 0.0
        Ps[i, i] = var[i] / state_scale2[i]
    obs_s[OS_INIT] = 1
    obs_s[OS_K] = 0
    obs_s[OS_FROM_SENSOR] = 0
    if not prior or not used[0]:
        return 1
    cal = obs_i[OI_CAL_STEPS] > 0
    pos_only = np.zeros(NY, dtype=np.bool_)
    pos_only[0] = True
    Xu, Pu, _, _, _, _, st = kernels.update(
        X,
        Ps,
        y,
        pos_only,
        rs,
        C,
        ebar_col,
        obs_i[OI_FAULT_ROW],
        obs_f[OF_G],
        cal,
        obs_f[OF_CAL_GATE],
        obs_f[OF_CAL_JUMP],
        obs_f[OF_CAL_DRIFT],
    )
    if st != kernels.STATUS_OK:
        return 2
    X[:] = Xu
    Ps[:, :] = Pu
    return 1


@njit_noalloc
def observer_step(
    y: FloatArray,
    valid: BoolArray,
    voltage: float,
    mode: int,
    p: FloatArray,
    qs: FloatArray,
    rs: FloatArray,
    C: FloatArray,
    ebar_col: FloatArray,
    limits: FloatArray,
    inv_norm2: FloatArray,
    obs_f: FloatArray,
    obs_i: IntArray,
    obs_s: IntArray,
    X: FloatArray,
    Ps: FloatArray,
    fw: ObserverScratch,
) -> bool:
    """Ekbuio.step after initialisation: predict + update, health check; commits X, P_s, k when it succeeds.

    Returns False where Ekbuio.step raises an ObserverError (prediction failed, innovation covariance not
    positive definite, covariance diverged); the state is then unchanged, as there. fw: `observer_scratch()`.
    """
    k = obs_s[OS_K] + 1
    cal = k < obs_i[OI_CAL_STEPS]
    w, Xn, Psn, P, nu, S, used, reason = fw
    _nis, _dof, st = kernels.step(
        X,
        Ps,
        y,
        valid,
        voltage,
        mode,
        cal,
        obs_f[OF_DT],
        obs_i[OI_SUBSTEPS],
        p,
        qs,
        rs,
        C,
        ebar_col,
        obs_i[OI_FAULT_ROW],
        obs_f[OF_G],
        limits,
        obs_f[OF_CAL_GATE],
        obs_f[OF_CAL_JUMP],
        obs_f[OF_CAL_DRIFT],
        Xn,
        Psn,
        P,
        nu,
        S,
        used,
        reason,
        w,
    )
    if st != kernels.STATUS_OK:
        return False
    # Health check (Ekbuio.step, the same kernel): normalised trace of P (SI) and finiteness.
    trace, finite = kernels.covariance_health(P, inv_norm2)
    if not trace <= obs_f[OF_MAX_TRACE] or not finite:
        return False
    for i in range(NXA):
        X[i] = Xn[i]
        for j in range(NXA):
            Ps[i, j] = Psn[i, j]
    obs_s[OS_K] = k
    return True


@njit
def observer_process(
    y: FloatArray,
    valid: BoolArray,
    voltage: float,
    hold: bool,
    p: FloatArray,
    qs: FloatArray,
    rs: FloatArray,
    C: FloatArray,
    ebar_col: FloatArray,
    limits: FloatArray,
    inv_norm2: FloatArray,
    measurement_noise: FloatArray,
    state_scale2: FloatArray,
    obs_f: FloatArray,
    obs_i: IntArray,
    obs_s: IntArray,
    X: FloatArray,
    Ps: FloatArray,
    det_f: FloatArray,
    det_s: IntArray,
    sup_flag: BoolArray,
    fw: ObserverScratch,
) -> tuple[bool, bool, bool, bool]:
    """SupervisedObserver.process (no `initialise` request; `hold`: predict with every valve closed):
    returns (estimate present, flag, usable, calibrating).

    The estimate is X (updated in place), its sample index obs_s[OS_K]. sup_flag[0] is SupervisedObserver.flag.
    """
    calibrating = False
    failed = False
    mode = 0 if hold else (1 if voltage >= 0.0 else -1)  # integrator.mode_for(voltage, hold)
    if obs_s[OS_INIT] == 0:
        code = observer_initialize(
            y, valid, limits, measurement_noise, state_scale2, rs, C, ebar_col, obs_f, obs_i, obs_s, X, Ps
        )
        if code == 0:
            return False, sup_flag[0], False, False  # no usable position to start from: try on the next sample
        if code == 2:
            failed = True  # initialised, then the update raised: the failure path below
        else:
            calibrating = obs_i[OI_CAL_STEPS] > 0
    else:
        ok = observer_step(
            y, valid, voltage, mode, p, qs, rs, C, ebar_col, limits, inv_norm2, obs_f, obs_i, obs_s, X, Ps, fw
        )
        if ok:
            calibrating = obs_s[OS_K] < obs_i[OI_CAL_STEPS]
        else:
            failed = True
    if failed:
        # Failure: reset the filter (from the reading: mid-run) and the detector, re-initialise from this sample.
        obs_s[OS_INIT] = 0
        obs_s[OS_K] = -1
        obs_s[OS_FROM_SENSOR] = 1
        det_s[DS_FLAG] = 0
        det_s[DS_ABOVE] = 0
        det_s[DS_BELOW] = 0
        obs_s[OS_RECOVERING] = 1
        code = observer_initialize(
            y, valid, limits, measurement_noise, state_scale2, rs, C, ebar_col, obs_f, obs_i, obs_s, X, Ps
        )
        if code == 1:
            calibrating = obs_i[OI_CAL_STEPS] > 0
        else:
            sup_flag[0] = False
            return False, False, False, False
    if obs_s[OS_RECOVERING] != 0 and not calibrating:
        obs_s[OS_RECOVERING] = 0
    flag = detector_update(X[NXA - 1], det_f, det_s)
    sup_flag[0] = flag
    return True, flag, obs_s[OS_RECOVERING] == 0, calibrating


@njit_noalloc
def _isolator_sync(
    X: FloatArray,
    Ps: FloatArray,
    Xb: FloatArray,
    Psb: FloatArray,
    blind: BoolArray,
    latched: BoolArray,
    gp: FloatArray,
    gn: FloatArray,
    gv: FloatArray,
    zprev: FloatArray,
) -> None:
    """SensorIsolator._sync: every member takes (X, Ps scaled) and its blind rows; the tests start afresh."""
    for i in range(NM):
        for j in range(NXA):
            Xb[i, j] = X[j]
            for t in range(NXA):
                Psb[i, j, t] = Ps[j, t]
        for c in range(NY):
            blind[i, c] = latched[c]
        blind[i, i + 1] = True
    for i in range(NM):
        for c in range(NY):
            gp[i, c] = 0.0
            gn[i, c] = 0.0
            gv[i, c] = 0.0
            zprev[i, c] = math.nan


@njit_noalloc
def isolator_step(
    k_est: int,
    calibrating: bool,
    flag: bool,
    d: float,
    y: FloatArray,
    valid: BoolArray,
    voltage: float,
    hold: bool,
    p: FloatArray,
    qs: FloatArray,
    rs: FloatArray,
    C: FloatArray,
    ebar_col: FloatArray,
    limits: FloatArray,
    mv: FloatArray,
    obs_f: FloatArray,
    obs_i: IntArray,
    iso_f: FloatArray,
    X: FloatArray,
    Ps: FloatArray,
    Xb: FloatArray,
    Psb: FloatArray,
    blind: BoolArray,
    gp: FloatArray,
    gn: FloatArray,
    gv: FloatArray,
    zprev: FloatArray,
    zlast: FloatArray,
    nodata: IntArray,
    latched: BoolArray,
    rows: IntArray,
    synced: BoolArray,
    isolated_out: BoolArray,
    statistic_out: FloatArray,
    bw: BankScratch,
) -> None:
    """SensorIsolator.step after the main observer's step (estimate of sample k_est, its d^s `d`, `flag`).

    y, valid: the sample before masking; mv (4,): the model variance of the online estimate (bank.bank_step).
    On a pressure isolation the main observer's X, Ps stay and
    every member restarts from them (SensorIsolator._isolate). Writes isolated_out (4,) and
    statistic_out (4,) (IsolationOutput.isolated / .statistic); the bank's state arrays are updated in place.
    bw: `bank_scratch()`.
    """
    bank_w, z, zn, used, status, reason, cand = bw
    dropout = iso_f[IF_DROPOUT]
    for c in range(NY):
        statistic_out[c] = math.nan
    if iso_f[IF_ENABLED] != 0.0:
        if k_est == 0 or not synced[0]:  # the main observer (re-)initialised: start from its state
            _isolator_sync(X, Ps, Xb, Psb, blind, latched, gp, gn, gv, zprev)
            synced[0] = True
            kernels.screen_into(y, valid, limits, used, reason)
        else:
            mode = 0 if hold else (1 if voltage >= 0.0 else -1)  # integrator.mode_for(voltage, hold)
            bank.bank_step(
                Xb,
                Psb,
                blind,
                y,
                valid,
                voltage,
                mode,
                calibrating,
                obs_f[OF_DT],
                obs_i[OI_SUBSTEPS],
                p,
                qs,
                rs,
                C,
                ebar_col,
                obs_i[OI_FAULT_ROW],
                obs_f[OF_G],
                limits,
                obs_f[OF_CAL_GATE],
                obs_f[OF_CAL_JUMP],
                obs_f[OF_CAL_DRIFT],
                mv,
                z,
                zn,
                used,
                status,
                bank_w,
            )
            for i in range(NM):
                if status[i] != 0:  # a member failed: it restarts from the main observer's state
                    for j in range(NXA):
                        Xb[i, j] = X[j]
                        for t in range(NXA):
                            Psb[i, j, t] = Ps[j, t]
                    for c in range(NY):
                        gp[i, c] = 0.0
                        gn[i, c] = 0.0
                        gv[i, c] = 0.0
                        zprev[i, c] = math.nan
                        z[i, c] = math.nan
                        zn[i, c] = math.nan
            for i in range(NM):
                for c in range(NY):
                    zlast[i, c] = z[i, c]
            bank.cusum_update(
                z,
                zn,
                zprev,
                gp,
                gn,
                gv,
                iso_f[IF_MEAN_SHIFT],
                iso_f[IF_CLIP],
                iso_f[IF_LOG_LAMBDA],
                iso_f[IF_INV_LAMBDA],
            )
        bank.count_nodata(nodata, used, valid)
        found, _why = bank.decide(
            gp, gn, gv, iso_f[IF_MEAN_THRESHOLD], iso_f[IF_VAR_THRESHOLD], iso_f[IF_CONSISTENCY], rows, latched
        )
        nc = 0
        if found >= 0:
            cand[nc] = found
            nc += 1
        for c in range(1, NY):
            if not latched[c] and nodata[c] >= dropout and c != found:
                cand[nc] = c
                nc += 1
        for q in range(nc):  # SensorIsolator._isolate, in the candidates' order
            row = cand[q]
            latched[row] = True
            # the main observer keeps its state; every member restarts from it
            _isolator_sync(X, Ps, Xb, Psb, blind, latched, gp, gn, gv, zprev)
            synced[0] = True
        bank.member_statistics(gp, gn, gv, rows, iso_f[IF_MEAN_THRESHOLD], iso_f[IF_VAR_THRESHOLD], statistic_out)
    else:
        kernels.screen_into(y, valid, limits, used, reason)
        bank.count_nodata(nodata, used, valid)
    for c in range(NY):
        isolated_out[c] = latched[c]
    if flag or nodata[0] >= dropout:
        isolated_out[0] = True
    statistic_out[0] = abs(d) / iso_f[IF_KAPPA] if math.isfinite(d) else math.inf


@njit_noalloc
def _switch_emit(position: float, source: int, st: IntArray, last: FloatArray) -> tuple[float, int]:
    st[SS_HOLD] = 0
    last[0] = position
    st[SS_LAST_SET] = 1
    return position, source


@njit_noalloc
def _switch_hold(prm: FloatArray, st: IntArray, last: FloatArray) -> tuple[float, int]:
    st[SS_HOLD] += 1
    if st[SS_LAST_SET] != 0 and st[SS_HOLD] <= prm[SF_MAX_HOLD]:
        return last[0], (SOURCE_SENSOR if st[SS_MODE] == 0 else SOURCE_ESTIMATE)
    return math.nan, SOURCE_NONE


@njit_noalloc
def switch_select(
    sensor_present: bool,
    sensor_position: float,
    estimate_present: bool,
    estimate_position: float,
    flag_known: bool,
    flag: bool,
    prm: FloatArray,
    st: IntArray,
    last: FloatArray,
) -> tuple[float, int]:
    """FlagSwitch.select with estimate_age = fault_age = 0 (lockstep): (position or NaN, source code).

    sensor_present False = None (never arrived); estimate_present False = None; flag_known False = None.
    """
    sensor_ok = sensor_present and math.isfinite(sensor_position)
    if sensor_ok and not prm[SF_SENSOR_MIN] <= sensor_position <= prm[SF_SENSOR_MAX]:
        sensor_ok = False
    y = sensor_position if sensor_present and sensor_ok else math.nan
    missing = not sensor_present
    st[SS_MISSING] = st[SS_MISSING] + 1 if missing else 0
    est_ok = estimate_present and math.isfinite(estimate_position)  # age 0 <= max_estimate_age
    estimate = estimate_position if est_ok else math.nan
    clean = flag_known and not flag and sensor_ok and est_ok and abs(y - estimate) <= prm[SF_RETURN_MAX_DEV]
    flag_true = flag_known and flag
    if prm[SF_ENABLED] == 0.0:
        st[SS_MODE] = 0
        if sensor_ok:
            return _switch_emit(y, SOURCE_SENSOR, st, last)
        return _switch_hold(prm, st, last)
    if st[SS_MODE] == 0:
        too_many_missing = st[SS_MISSING] > prm[SF_MAX_MISSING]
        if flag_true or (not sensor_ok and not missing) or too_many_missing:
            st[SS_MODE] = 1
            st[SS_CLEAR] = 0
        elif missing:
            if est_ok:
                return _switch_emit(estimate, SOURCE_ESTIMATE, st, last)
            return _switch_hold(prm, st, last)
    elif prm[SF_RETURN] != 0.0:
        st[SS_CLEAR] = st[SS_CLEAR] + 1 if clean else 0
        if st[SS_CLEAR] >= prm[SF_RETURN_AFTER]:
            st[SS_MODE] = 0
            st[SS_CLEAR] = 0
    if st[SS_MODE] == 0:
        return _switch_emit(y, SOURCE_SENSOR, st, last)
    if est_ok:
        return _switch_emit(estimate, SOURCE_ESTIMATE, st, last)
    return _switch_hold(prm, st, last)


@njit_noalloc
def _saturate(x: float, limit: float) -> float:
    """conditioning.saturate."""
    if x > limit:
        return limit
    if x < -limit:
        return -limit
    return x


@njit_noalloc
def _windup_freeze(error: float, unsaturated: float, limit: float) -> bool:
    """conditioning.windup_freeze."""
    return (unsaturated > limit and error > 0.0) or (unsaturated < -limit and error < 0.0)


@njit_noalloc
def _lowpass(s: FloatArray, i_set: int, i_y: int, a: float, x: float) -> float:
    """conditioning.LowPass.update on the state slots (set flag, value)."""
    y = x if s[i_set] == 0.0 else s[i_y] + a * (x - s[i_y])
    s[i_set] = 1.0
    s[i_y] = y
    return y


@njit_noalloc
def _derivative(s: FloatArray, prm: FloatArray, x: float) -> float:
    """conditioning.FilteredDerivative.update."""
    z = _lowpass(s, CS_D_LP_SET, CS_D_LP_Y, prm[CF_D_A], x)
    d = 0.0 if s[CS_D_PREV_SET] == 0.0 else (z - s[CS_D_PREV]) / prm[CF_D_DT]
    s[CS_D_VAL] = d
    s[CS_D_PREV] = z
    s[CS_D_PREV_SET] = 1.0
    return d


@njit_noalloc
def _integrate(s: FloatArray, prm: FloatArray, x: float, frozen: bool) -> float:
    """conditioning.ClampedIntegrator.update."""
    if not frozen:
        s[CS_INT] = _saturate(s[CS_INT] + x * prm[CF_I_DT], prm[CF_I_LIMIT])
    return s[CS_INT]


@njit_noalloc
def _restart_filters(s: FloatArray) -> None:
    """Belbic / Pid.restart_filters: low-pass, derivative and anti-windup memory forgotten."""
    s[CS_LP_SET] = 0.0
    s[CS_D_LP_SET] = 0.0
    s[CS_D_PREV_SET] = 0.0
    s[CS_D_VAL] = 0.0
    s[CS_PREV_UNSAT] = 0.0
    s[CS_PREV_REW] = 0.0


@njit_noalloc
def belbic_step(s: FloatArray, prm: FloatArray, reference: float, feedback: float) -> float:
    """eha_belbic.belbic.Belbic.step (eqs 39-47): u_k in V; weights, filters and integrals in `s`."""
    y_f = _lowpass(s, CS_LP_SET, CS_LP_Y, prm[CF_LP_A], feedback)
    e = (reference - y_f) / prm[CF_L]
    lim = prm[CF_REW_LIMIT]
    frozen = _windup_freeze(e, s[CS_PREV_UNSAT], lim) or _windup_freeze(e, s[CS_PREV_REW], lim)
    int_e = _integrate(s, prm, e, frozen)
    de = _derivative(s, prm, e)
    s_e = prm[CF_KE] * e
    s_u = prm[CF_KU] * s[CS_IU]
    s_r = prm[CF_KR] * reference / prm[CF_L]
    s_th = s_e if s_e > s_u else s_u
    s_th = s_r if s_r > s_th else s_th
    v_e, v_u, v_r, v_th = s[CS_V], s[CS_V + 1], s[CS_V + 2], s[CS_V + 3]
    w_e, w_u, w_r = s[CS_W], s[CS_W + 1], s[CS_W + 2]
    sum_aj = s_e * v_e + s_u * v_u + s_r * v_r
    a_th = s_th * v_th
    sum_a = sum_aj + a_th
    sum_o = s_e * w_e + s_u * w_u + s_r * w_r
    out = sum_a - sum_o
    C = prm[CF_C]
    u = _saturate(out * C, prm[CF_LIMIT])
    rew_raw = prm[CF_KP] * e + prm[CF_KI] * int_e + prm[CF_KD] * de
    rew = _saturate(rew_raw, lim)
    if prm[CF_LEARNING] != 0.0:
        dt = prm[CF_DT]
        s2 = s_e * s_e + s_u * s_u + s_r * s_r
        err_a = rew - sum_a
        ka = dt * prm[CF_ALPHA]
        s2a = s2 + s_th * s_th
        if ka * s2a > 1.0:
            ka = 1.0 / s2a
        vmax = prm[CF_VMAX]
        x = s_e * err_a
        if x > 0.0:
            t = v_e + ka * x
            v_e = vmax if vmax < t else t
        x = s_u * err_a
        if x > 0.0:
            t = v_u + ka * x
            v_u = vmax if vmax < t else t
        x = s_r * err_a
        if x > 0.0:
            t = v_r + ka * x
            v_r = vmax if vmax < t else t
        x = s_th * err_a
        if x > 0.0:
            t = v_th + ka * x
            v_th = vmax if vmax < t else t
        sum_a_ofc = sum_a if prm[CF_OFC_TH] != 0.0 else sum_aj
        if abs(rew) > prm[CF_REW_ZERO]:
            excess = sum_a_ofc - rew
            r_o = (excess if excess > 0.0 else 0.0) - sum_o
        else:
            excess = sum_a_ofc - sum_o
            r_o = excess if excess > 0.0 else 0.0
        mu_o = dt * prm[CF_BETA]
        if mu_o * s2 > 1.0:
            mu_o = 1.0 / s2
        kb = mu_o * r_o
        wl = prm[CF_WLIM]
        w_e = _saturate(w_e + kb * s_e, wl)
        w_u = _saturate(w_u + kb * s_u, wl)
        w_r = _saturate(w_r + kb * s_r, wl)
        s[CS_V], s[CS_V + 1], s[CS_V + 2], s[CS_V + 3] = v_e, v_u, v_r, v_th
        s[CS_W], s[CS_W + 1], s[CS_W + 2] = w_e, w_u, w_r
    s[CS_IU] = _saturate(s[CS_IU] + u / C * prm[CF_DT], prm[CF_IU_LIMIT])
    s[CS_PREV_UNSAT] = out
    s[CS_PREV_REW] = rew_raw
    return u


@njit_noalloc
def pid_step(s: FloatArray, prm: FloatArray, reference: float, feedback: float) -> float:
    """eha_belbic.pid.Pid.step: u_k in V."""
    limit = prm[CF_LIMIT]
    y_f = _lowpass(s, CS_LP_SET, CS_LP_Y, prm[CF_LP_A], feedback)
    e = reference - y_f
    i = _integrate(s, prm, e, _windup_freeze(e, s[CS_PREV_UNSAT], limit))
    d = _derivative(s, prm, e)
    p_term = prm[CF_KP] * e
    i_term = prm[CF_KI] * i
    d_term = prm[CF_KD] * d
    unsat = p_term + i_term + d_term
    u = _saturate(unsat, limit)
    s[CS_PREV_UNSAT] = unsat
    return u


@njit_noalloc
def controller_step(s: FloatArray, prm: FloatArray, reference: float, feedback: float) -> float:
    """PositionController.step (missed = 0): the guard, the stale watchdog and the BELBIC / PID core."""
    stale_samples = prm[CF_STALE_SAMPLES]
    if not (abs(feedback) <= MAX_ABS_INPUT_M and abs(reference) <= MAX_ABS_INPUT_M):  # False for NaN too
        s[CS_UNUSABLE] += 1.0
        if stale_samples > 0.0 and s[CS_UNUSABLE] > stale_samples:
            s[CS_LAST] = 0.0
            return 0.0
        return s[CS_LAST]
    if stale_samples > 0.0 and s[CS_UNUSABLE] > stale_samples:
        _restart_filters(s)
    s[CS_UNUSABLE] = 0.0
    u = belbic_step(s, prm, reference, feedback) if prm[CF_KIND] == 0.0 else pid_step(s, prm, reference, feedback)
    s[CS_LAST] = u
    return u


@njit_noalloc
def guard_filter(v: float, prm: FloatArray, last: FloatArray) -> float:
    """CommandGuard.filter: the voltage the observer predicts with; last[0] = last valid voltage."""
    if not math.isfinite(v):
        return last[0]
    if abs(v) > prm[GF_LIMIT]:
        if prm[GF_REJECT] != 0.0:
            return last[0]
        v = math.copysign(prm[GF_LIMIT], v)
        last[0] = v
        return v
    last[0] = v
    return v


# The constants of the FDI part, packed by eha_bringup.scenario.fused.pack_fdi: p_obs (the observer's parameter
# vector, rewritten by the online estimate), qs, qs_members (the bank members' Q), rs, C, ebar_col, limits,
# inv_norm2, measurement_noise, state_scale2 (kernels.STATE_SCALE**2), obs_f (OF_*), obs_i (OI_*), det_f (DF_*),
# iso_f (IF_*).
FdiConstants = tuple[
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    IntArray,
    FloatArray,
    FloatArray,
]

# The state the FDI part (IsolatingObserver: supervised EKBUIO + detector, online estimate, isolation bank)
# keeps between samples, allocated once per loop or replay by `fdi_state` (index names FS_*):
# X (6,), P_s (6, 6) scaled, observer status (OS_N,), detector status (DS_N,), SupervisedObserver.flag (1,),
# the main observer's valid rows (4,), bank states Xb (3, 6), Psb (3, 6, 6), blind rows (3, 4), CUSUMs
# gp, gn, gv (3, 4), previous and last residuals (3, 4), dropout counts (4,), latched rows (4,), candidate rows
# (3,), synced (1,), the last isolation output (4,) and statistic (4,), X and P_s before the step, scratch.
FdiState = tuple[
    FloatArray,
    FloatArray,
    IntArray,
    IntArray,
    BoolArray,
    BoolArray,
    FloatArray,
    FloatArray,
    BoolArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    IntArray,
    BoolArray,
    IntArray,
    BoolArray,
    BoolArray,
    FloatArray,
    FloatArray,
    FloatArray,
    ObserverScratch,
    BankScratch,
    adaptation.AdaptWorkspace,
]
FS_X = 0
FS_PS = 1
FS_OBS = 2
FS_LATCHED = 15
FS_ISOLATED = 18
FS_STATISTIC = 19


@njit
def fdi_state(n_params: int) -> FdiState:
    """A fresh FDI state (FdiState): the observer not initialised, the bank not synced, nothing isolated."""
    return (
        np.zeros(NXA),
        np.zeros((NXA, NXA)),
        np.zeros(OS_N, dtype=np.int64),
        np.zeros(DS_N, dtype=np.int64),
        np.zeros(1, dtype=np.bool_),
        np.empty(NY, dtype=np.bool_),
        np.zeros((NM, NXA)),
        np.zeros((NM, NXA, NXA)),
        np.zeros((NM, NY), dtype=np.bool_),
        np.zeros((NM, NY)),
        np.zeros((NM, NY)),
        np.zeros((NM, NY)),
        np.full((NM, NY), np.nan),
        np.full((NM, NY), np.nan),
        np.zeros(NY, dtype=np.int64),
        np.zeros(NY, dtype=np.bool_),
        np.array([1, 2, 3], dtype=np.int64),
        np.zeros(1, dtype=np.bool_),
        np.zeros(NY, dtype=np.bool_),
        np.full(NY, np.nan),
        np.zeros(NXA),
        np.zeros((NXA, NXA)),
        observer_scratch(),
        bank_scratch(),
        adaptation.adapt_workspace(n_params),
    )


@njit
def fdi_step(
    y: FloatArray,
    valid: BoolArray,
    u_prev: float,
    hold: bool,
    consts: FdiConstants,
    ad_on: bool,
    ad_freeze: float,
    ad_state: adaptation.AdaptState,
    fs: FdiState,
    est_row: FloatArray,
) -> tuple[bool, bool, bool, bool]:
    """IsolatingObserver.process of one sample (y, valid (4,), the command u_prev of k-1; no `initialise`).

    The main observer gets the sample without the isolated pressure rows (SupervisedObserver.process), the
    online estimate updates the factors after a regular step (IsolatingObserver._adapt, p_obs rewritten),
    the bank gets the sample whole (SensorIsolator.step). Returns (estimate present, flag, usable,
    calibrating); where present, est_row (6,) is the estimate X_(k|k) and fs[FS_ISOLATED], fs[FS_STATISTIC]
    the isolation output of the sample.
    """
    (
        p_obs,
        qs,
        qs_members,
        rs,
        C,
        ebar_col,
        limits,
        inv_norm2,
        measurement_noise,
        state_scale2,
        obs_f,
        obs_i,
        det_f,
        iso_f,
    ) = consts
    (
        X,
        Ps,
        obs_s,
        det_s,
        sup_flag,
        mvalid,
        Xb,
        Psb,
        blind,
        gp,
        gn,
        gv,
        zprev,
        zlast,
        nodata,
        latched,
        rows,
        synced,
        iso_row,
        stat_row,
        X_prev,
        Ps_prev,
        fw,
        bw,
        aw,
    ) = fs
    for c in range(NY):
        mvalid[c] = valid[c] and not latched[c]
    k_before = obs_s[OS_K] if obs_s[OS_INIT] != 0 else -1
    if ad_on:
        for i in range(NXA):
            X_prev[i] = X[i]
            for j in range(NXA):
                Ps_prev[i, j] = Ps[i, j]
    present, flag, usable_flag, calibrating = observer_process(
        y,
        mvalid,
        u_prev,
        hold,
        p_obs,
        qs,
        rs,
        C,
        ebar_col,
        limits,
        inv_norm2,
        measurement_noise,
        state_scale2,
        obs_f,
        obs_i,
        obs_s,
        X,
        Ps,
        det_f,
        det_s,
        sup_flag,
        fw,
    )
    if not present:
        return present, flag, usable_flag, calibrating
    for i in range(NXA):
        est_row[i] = X[i]  # the estimate of sample k, before the estimate and the bank act
    if ad_on:  # Online parameter estimate (IsolatingObserver._adapt).
        if k_before >= 0 and obs_s[OS_K] == k_before + 1:
            freeze = stat_row[1] >= ad_freeze or stat_row[2] >= ad_freeze or stat_row[3] >= ad_freeze
            adaptation.adapt_step(
                ad_state,
                freeze,
                X_prev,
                Ps_prev,
                X,
                fw[4],
                fw[5],
                fw[6],
                y,
                mvalid,
                u_prev,
                0 if hold else (1 if u_prev >= 0.0 else -1),
                calibrating,
                obs_f[OF_DT],
                obs_i[OI_SUBSTEPS],
                p_obs,
                qs,
                rs,
                C,
                ebar_col,
                obs_i[OI_FAULT_ROW],
                obs_f[OF_G],
                limits,
                obs_f[OF_CAL_GATE],
                obs_f[OF_CAL_JUMP],
                obs_f[OF_CAL_DRIFT],
                aw,
            )
        else:
            adaptation.reset_sensitivity(ad_state)
    # Sensor isolation (SensorIsolator.step).
    isolator_step(
        obs_s[OS_K],
        calibrating,
        flag,
        X[NXA - 1],
        y,
        valid,
        u_prev,
        hold,
        p_obs,
        qs_members,  # the members' Q (isolation.member_process_noise)
        rs,
        C,
        ebar_col,
        limits,
        ad_state[4],
        obs_f,
        obs_i,
        iso_f,
        X,
        Ps,
        Xb,
        Psb,
        blind,
        gp,
        gn,
        gv,
        zprev,
        zlast,
        nodata,
        latched,
        rows,
        synced,
        iso_row,
        stat_row,
        bw,
    )
    return present, flag, usable_flag, calibrating


@njit
def closed_loop_kernel(
    n_steps: int,
    x0: FloatArray,
    dt: float,
    substeps: int,
    p_plant: FloatArray,
    sensor_std: FloatArray,
    draws: FloatArray,
    has_faults: bool,
    f_gain: FloatArray,
    f_add: FloatArray,
    f_rep_set: BoolArray,
    f_rep_val: FloatArray,
    f_stuck: BoolArray,
    f_drop: BoolArray,
    f_active: BoolArray,
    zeros: FloatArray,
    reference: FloatArray,
    consts: FdiConstants,
    sw_f: FloatArray,
    ctl_f: FloatArray,
    ctl_s: FloatArray,
    guard_f: FloatArray,
    truth: FloatArray,
    measured: FloatArray,
    valid_out: BoolArray,
    injected: FloatArray,
    est: FloatArray,
    flag_out: BoolArray,
    feedback: FloatArray,
    source: IntArray,
    command: FloatArray,
    iso_out: BoolArray,
    iso_stat: FloatArray,
    ad_on: bool,
    ad_freeze: float,
    ad_state: adaptation.AdaptState,
) -> tuple[int, int]:
    """Samples k = 0..n_steps of eha_bringup.scenario.closed_loop.ClosedLoop.run in one compiled loop.

    Inputs per sample (n = n_steps + 1 rows): draws (n, 4) standard normals of the sensor noise; the fault
    terms f_* (n, 4) and f_active (n,) (eha_bringup.scenario.fused.fault_terms); reference (n,) r(t_k).
    Outputs (preallocated, LoopLog's fields): truth (n, 5), measured (n, 4), valid_out (n, 4), injected (n,),
    est (n, 6, NaN-filled), flag_out (n,), feedback (n,), source (n,) codes, command (n,), iso_out (n, 4)
    isolated sensors (False-filled), iso_stat (n, 4) isolation statistics (NaN-filled). ad_on: the online
    parameter estimate runs (IsolatingObserver._adapt, eha_observer.adaptation), its state ad_state (updated
    in place, consts' p_obs rewritten with the factors), ad_freeze its freeze_ratio; consts: FdiConstants.
    Returns (status, k): STATUS_OK, or the failure and the sample it happened at.
    """
    n = n_steps + 1
    x = x0.copy()
    healthy = np.empty(NY)
    y = np.empty(NY)
    valid = np.empty(NY, dtype=np.bool_)
    held_set = np.zeros(NY, dtype=np.bool_)
    held = np.zeros(NY)
    last_set = np.zeros(1, dtype=np.bool_)
    last = np.zeros(NY)
    hold = False  # lockstep in-process loop: the plant is never in its safe state
    sw_s = np.zeros(SS_N, dtype=np.int64)
    sw_last = np.zeros(1)
    guard_last = np.zeros(1)
    u_prev = 0.0
    fs = fdi_state(consts[0].shape[0])
    iso_row = fs[FS_ISOLATED]
    stat_row = fs[FS_STATISTIC]
    pws, pM, pJ, ppiv = workspace()
    xn = np.empty(5)
    for k in range(n):
        # 1. Plant sensors at t_k (SensorModel.read + FaultInjector.apply).
        for c in range(NY):
            healthy[c] = x[1 + c] + sensor_std[c] * draws[k, c]
        compose_reading(
            healthy,
            has_faults,
            f_gain[k],
            f_add[k],
            f_rep_set[k],
            f_rep_val[k],
            f_stuck[k],
            held_set,
            held,
            last_set,
            last,
            zeros,
            y,
        )
        for c in range(NY):
            valid[c] = not f_drop[k, c]
        for i in range(5):
            truth[k, i] = x[i]
        for c in range(NY):
            measured[k, c] = y[c] if valid[c] else math.nan
            valid_out[k, c] = valid[c]
        if f_active[k]:
            injected[k] = y[0] - healthy[0] if valid[0] else math.nan
        else:
            injected[k] = 0.0
        # 2. Observer, online estimate and isolation bank (IsolatingObserver.process, `fdi_step`).
        present, flag, usable_flag, _calibrating = fdi_step(
            y,
            valid,
            u_prev,
            hold,
            consts,
            ad_on,
            ad_freeze,
            ad_state,
            fs,
            est[k],
        )
        x_pos = math.nan
        if present:
            flag_out[k] = flag
            x_pos = est[k, 1]
            for c in range(NY):
                iso_out[k, c] = iso_row[c]
                iso_stat[k, c] = stat_row[c]
        usable = present and usable_flag
        # 3. FTC switch.
        fb, src = switch_select(
            bool(valid[0]), y[0], usable, x_pos, present, flag_out[k] if present else False, sw_f, sw_s, sw_last
        )
        if not math.isfinite(fb):
            fb = math.nan
        feedback[k] = fb
        source[k] = src
        # 4. Controller.
        u = controller_step(ctl_s, ctl_f, reference[k], fb)
        command[k] = u
        # 5. Plant step over [t_k, t_k+1] with u held (PlantSimulator.step).
        if k < n_steps:
            if not math.isfinite(u):
                return STATUS_NONFINITE_COMMAND, k
            mode = 1 if u >= 0.0 else -1
            forget_evaluation(pws)  # as zoh_step_kernel's fresh workspace
            zoh_step_into(x, u, mode, dt, substeps, p_plant, xn, pws, pM, pJ, ppiv)
            for i in range(5):
                if not math.isfinite(xn[i]):
                    return STATUS_INTEGRATION_FAILED, k
            x, xn = xn, x
        u_prev = guard_filter(u, guard_f, guard_last)
    return STATUS_OK, n


# Events of `fdi_replay_kernel` per sample.
EV_NONE = 0
EV_START = 1  # the observer initialised on this sample (a stream starts)
EV_RESTART = 2  # the observer failed on this sample and re-initialised from it (SupervisedObserver)
EV_FAILED = 3  # the observer failed on this sample and could not re-initialise from it


@njit
def fdi_replay_kernel(
    lo: int,
    hi: int,
    y: FloatArray,
    valid: BoolArray,
    u_prev: FloatArray,
    consts: FdiConstants,
    ad_on: bool,
    ad_freeze: float,
    ad_state: adaptation.AdaptState,
    fs: FdiState,
    est: FloatArray,
    processed: BoolArray,
    calibrating: BoolArray,
    event: IntArray,
    isolated: BoolArray,
) -> int:
    """IsolatingObserver.process over recorded samples k in [lo, hi) (`fdi_step` per sample, no hold);
    returns where it stopped: after the first sample the observer initialised on (EV_START: the caller may
    act on the new stream before going on), else hi.

    y (n, 4), valid (n, 4): the samples as the observer node got them; u_prev (n,): the command of k-1 after
    the plant's command guard. fs (`fdi_state`) and ad_state carry the filter, the bank and the estimate from
    one call to the next (a recording is replayed in chunks). Outputs per sample (preallocated): est (n, 6)
    X_(k|k) (NaN-filled), processed (n,) an estimate came out, calibrating (n,), event (n,) EV_* codes,
    isolated (n, 4) the isolation output (False-filled).
    """
    obs_s = fs[FS_OBS]
    iso_row = fs[FS_ISOLATED]
    for k in range(lo, hi):
        was = obs_s[OS_INIT] != 0
        present, _flag, _usable, cal = fdi_step(
            y[k],
            valid[k],
            u_prev[k],
            False,
            consts,
            ad_on,
            ad_freeze,
            ad_state,
            fs,
            est[k],
        )
        if present:
            processed[k] = True
            calibrating[k] = cal
            for c in range(NY):
                isolated[k, c] = iso_row[c]
            if not was:
                event[k] = EV_START
                return k + 1
            if obs_s[OS_K] == 0:
                event[k] = EV_RESTART
        elif was:
            event[k] = EV_FAILED
    return hi
