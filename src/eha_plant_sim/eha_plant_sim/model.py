"""Nonlinear EHA plant model (seed eqs 1-8 as corrected in docs/model.md), SI units throughout.

State (shape (5,)):
    x[0] = v    piston velocity              m/s   (positive = extension, "up")
    x[1] = xp   piston position              m     (0 = fully retracted, stroke at full extension)
    x[2] = P1   pump-line pressure           Pa    (gauge)
    x[3] = Ph   head-chamber pressure        Pa    (gauge)
    x[4] = Pr   rod-chamber pressure         Pa    (gauge)
Input:
    voltage     servo-motor command          V     (sign selects the valve mode, |V| the pump speed)
    mode        valve mode: +1 power extraction (a1 = a3 = 1), -1 power retraction (a2 = a4 = 1),
                0 hold (all four on/off valves closed, pump stopped)

The compiled kernels take the packed parameter vector of `PlantParams.to_array()`; `f` and `jacobian`
are the documented public entry points with the `f(t, x, u, params)` form.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from eha_common.jit import njit, njit_noalloc
from eha_plant_sim.config import IDX, PlantParams

NX = 5
V, XP, P1, PH, PR = range(NX)
MODE_EXTEND = 1
MODE_RETRACT = -1
MODE_HOLD = 0

FloatArray = npt.NDArray[np.float64]

# Packed-parameter indices (bound at import so the kernels see compile-time constants).
_AH = IDX["area_head"]
_AR = IDX["area_rod"]
_AV = IDX["valve_area"]
_DISP = IDX["pump_displacement"]
_KS = IDX["motor_gain"]
_VMAX = IDX["command_limit"]
_FLOAD = IDX["load_force"]
_M = IDX["piston_mass"]
_EMAX = IDX["bulk_modulus_max"]
_BA = IDX["bulk_modulus_a"]
_BB = IDX["bulk_modulus_b"]
_RHO = IDX["fluid_density"]
_PREL = IDX["relief_pressure"]
_PREL_OV = IDX["relief_override"]
_L = IDX["stroke"]
_V1 = IDX["volume_pump_line"]
_VH = IDX["volume_head"]
_VR = IDX["volume_rod"]
_SU = IDX["viscous_up"]
_SD = IDX["viscous_down"]
_FCU = IDX["coulomb_up"]
_FCD = IDX["coulomb_down"]
_FSU = IDX["stiction_up"]
_FSD = IDX["stiction_down"]
_CSU = IDX["stribeck_velocity_up"]
_CSD = IDX["stribeck_velocity_down"]
_VEPS = IDX["friction_velocity_eps"]
_DPT = IDX["valve_transition_dp"]
_CVLO = IDX["cv_dp_min"]
_CVHI = IDX["cv_dp_max"]
_KSTOP = IDX["stop_stiffness"]
_CSTOP = IDX["stop_damping"]
_CV0 = IDX["cv_c0"]  # 8 coefficients, highest power first (seed eq 6), argument in MPa


@njit_noalloc
def mode_of(voltage: float) -> int:
    """Valve mode from the command sign: >= 0 power extraction, < 0 power retraction."""
    return 1 if voltage >= 0.0 else -1


@njit_noalloc
def pump_flow(voltage: float, mode: int, p: FloatArray) -> float:
    """Eq 1 with units made explicit: Q = D [m^3/rev] * k_s [rpm/V] * |V| / 60 [m^3/s], |V| clamped."""
    if mode == 0:
        return 0.0
    u = min(abs(voltage), p[_VMAX])
    return p[_DISP] * p[_KS] * u / 60.0


@njit_noalloc
def bulk_modulus(P: float, p: FloatArray) -> tuple[float, float]:
    """Eq 3 (corrected): beta = E_max (1 - exp(-a - b P)), P >= 0 in Pa. Returns (beta, dbeta/dP)."""
    if P <= 0.0:
        return p[_EMAX] * (1.0 - math.exp(-p[_BA])), 0.0
    e = math.exp(-p[_BA] - p[_BB] * P)
    return p[_EMAX] * (1.0 - e), p[_EMAX] * p[_BB] * e


@njit_noalloc
def discharge_coefficient(dp_abs: float, p: FloatArray) -> tuple[float, float]:
    """Eq 6: Cv polynomial in |dP| [MPa], evaluated on its fitted domain [cv_dp_min, cv_dp_max] and held
    constant outside it. Returns (Cv, dCv/d|dP| per Pa)."""
    s = dp_abs * 1e-6
    lo = p[_CVLO] * 1e-6
    hi = p[_CVHI] * 1e-6
    inside = lo < s < hi
    s = min(max(s, lo), hi)
    c = 0.0
    dc = 0.0
    for i in range(8):  # Horner on value and derivative
        dc = dc * s + c
        c = c * s + p[_CV0 + i]
    return c, (dc * 1e-6 if inside else 0.0)


@njit_noalloc
def valve_flow(dp: float, p: FloatArray) -> tuple[float, float]:
    """Eq 4 orifice law Q = Cv A_v sqrt(2|dP|/rho) sign(dP) with sqrt(|dP|) sign(dP) regularised as
    dP (dP^2 + dP_t^2)^(-1/4) (laminar near 0: finite slope). Returns (Q [m^3/s], dQ/d(dP))."""
    k = p[_AV] * math.sqrt(2.0 / p[_RHO])
    dpt2 = p[_DPT] * p[_DPT]
    r = dp * dp + dpt2
    g = dp * r**-0.25
    dg = (0.5 * dp * dp + dpt2) * r**-1.25
    cv, dcv = discharge_coefficient(abs(dp), p)
    sg = abs(dp) * r**-0.25  # sign(dp) * g
    return k * cv * g, k * (dcv * sg + cv * dg)


@njit_noalloc
def friction(v: float, p: FloatArray) -> tuple[float, float]:
    """Eq 7 Stribeck friction with sign(v) regularised as tanh(v / eps). Returns (frc [N], dfrc/dv)."""
    eps = p[_VEPS]
    t = math.tanh(v / eps)
    sech2 = 1.0 - t * t
    if v >= 0.0:
        e = math.exp(-v / p[_CSU])
        fc = p[_FCU] + p[_FSU] * e
        return p[_SU] * v + t * fc, p[_SU] + sech2 / eps * fc - t * p[_FSU] * e / p[_CSU]
    e = math.exp(v / p[_CSD])
    fc = p[_FCD] + p[_FSD] * e
    return p[_SD] * v + t * fc, p[_SD] + sech2 / eps * fc + t * p[_FSD] * e / p[_CSD]


@njit_noalloc
def end_stop_force(xp: float, v: float, p: FloatArray) -> tuple[float, float, float]:
    """Spring-damper contact at both ends of the stroke. Returns (F [N], dF/dx, dF/dv)."""
    if xp < 0.0:
        return -p[_KSTOP] * xp - p[_CSTOP] * v, -p[_KSTOP], -p[_CSTOP]
    if xp > p[_L]:
        return -p[_KSTOP] * (xp - p[_L]) - p[_CSTOP] * v, -p[_KSTOP], -p[_CSTOP]
    return 0.0, 0.0, 0.0


@njit_noalloc
def relief_flow(P: float, p: FloatArray) -> tuple[float, float]:
    """Relief valve (seed eq 4 replaced, see docs/model.md): linear above cracking, passing the full pump
    flow at relief_pressure + relief_override. Returns (Q [m^3/s], dQ/dP)."""
    over = P - p[_PREL]
    if over <= 0.0:
        return 0.0, 0.0
    gain = p[_DISP] * p[_KS] * p[_VMAX] / 60.0 / p[_PREL_OV]
    return gain * over, gain


@njit
def rhs_jac(x: FloatArray, voltage: float, mode: int, p: FloatArray, want_jac: bool) -> tuple[FloatArray, FloatArray]:
    """Eq 8 (corrected) right-hand side dx/dt and, if `want_jac`, its Jacobian d(dx/dt)/dx (5x5)."""
    dx = np.empty(NX)
    J = np.zeros((NX, NX))
    rhs_jac_into(x, voltage, mode, p, want_jac, dx, J)
    return dx, J


@njit_noalloc
def rhs_jac_into(
    x: FloatArray, voltage: float, mode: int, p: FloatArray, want_jac: bool, dx: FloatArray, J: FloatArray
) -> None:
    """`rhs_jac` into caller-owned arrays dx (5,) and, if `want_jac`, J (5, 5) (zeroed first; untouched
    otherwise). The integrator's inner loops call this form: no allocation per evaluation."""
    v, xp, p1, ph, pr = x[0], x[1], x[2], x[3], x[4]
    ah, ar, l = p[_AH], p[_AR], p[_L]

    qp = pump_flow(voltage, mode, p)
    qrel, dqrel = relief_flow(p1, p)
    # Valve-path flows; Q1 into the head chamber, Q2 out of the rod chamber (eq 4).
    q1 = 0.0
    dq1_dp1 = 0.0
    dq1_dph = 0.0
    q2 = 0.0
    dq2_dp1 = 0.0
    dq2_dpr = 0.0
    if mode == 1:  # PE: pump -> valve 1 -> head; rod -> valve 3 -> tank
        qa, dqa = valve_flow(p1 - ph, p)
        q1, dq1_dp1, dq1_dph = qa, dqa, -dqa
        qb, dqb = valve_flow(pr, p)
        q2, dq2_dpr = qb, dqb
    elif mode == -1:  # PR: pump -> valve 4 -> rod; head -> valve 2 -> tank
        qa, dqa = valve_flow(ph, p)
        q1, dq1_dph = -qa, -dqa
        qb, dqb = valve_flow(p1 - pr, p)
        q2, dq2_dp1, dq2_dpr = -qb, -dqb, dqb

    # Momentum (eq 2).
    frc, dfrc = friction(v, p)
    fs, dfs_dx, dfs_dv = end_stop_force(xp, v, p)
    m = p[_M]
    dx[0] = (ah * ph - ar * pr - p[_FLOAD] - frc + fs) / m
    dx[1] = v

    # Pump line (eq 5, first line, with the relief flow in both modes).
    b1, db1 = bulk_modulus(p1, p)
    if mode == 1:
        s1 = qp - qrel - q1
        ds1_dp1, ds1_dph, ds1_dpr = -dqrel - dq1_dp1, -dq1_dph, 0.0
    elif mode == -1:
        s1 = qp - qrel + q2
        ds1_dp1, ds1_dph, ds1_dpr = -dqrel + dq2_dp1, 0.0, dq2_dpr
    else:
        s1 = qp - qrel
        ds1_dp1, ds1_dph, ds1_dpr = -dqrel, 0.0, 0.0
    v1 = p[_V1]
    dx[2] = b1 / v1 * s1

    # Chambers (eq 5 with x_p, beta_cr, V_cr, A_r on the rod side; volumes use the clamped position).
    inside = 0.0 <= xp <= l
    xc = min(max(xp, 0.0), l)
    volh = p[_VH] + xc * ah
    volr = p[_VR] + (l - xc) * ar
    bh, dbh = bulk_modulus(ph, p)
    br, dbr = bulk_modulus(pr, p)
    sh = q1 - v * ah
    sr = v * ar - q2
    dx[3] = bh / volh * sh
    dx[4] = br / volr * sr

    if want_jac:
        for i in range(NX):
            for j in range(NX):
                J[i, j] = 0.0
        J[0, 0] = (-dfrc + dfs_dv) / m
        J[0, 1] = dfs_dx / m
        J[0, 3] = ah / m
        J[0, 4] = -ar / m
        J[1, 0] = 1.0
        c1 = b1 / v1
        J[2, 2] = db1 / v1 * s1 + c1 * ds1_dp1
        J[2, 3] = c1 * ds1_dph
        J[2, 4] = c1 * ds1_dpr
        ch = bh / volh
        J[3, 0] = -ch * ah
        if inside:
            J[3, 1] = -bh * ah / (volh * volh) * sh
        J[3, 2] = ch * dq1_dp1
        J[3, 3] = dbh / volh * sh + ch * dq1_dph
        cr = br / volr
        J[4, 0] = cr * ar
        if inside:
            J[4, 1] = br * ar / (volr * volr) * sr
        J[4, 2] = -cr * dq2_dp1
        J[4, 4] = dbr / volr * sr - cr * dq2_dpr


def _split_input(u: float | FloatArray) -> tuple[float, int]:
    arr = np.atleast_1d(np.asarray(u, dtype=float))
    voltage = float(arr[0])
    mode = int(arr[1]) if arr.size > 1 else (1 if voltage >= 0.0 else -1)
    if mode not in (-1, 0, 1):
        raise ValueError(f"valve mode must be -1, 0 or 1, got {mode}")
    return voltage, mode


def _packed(params: PlantParams | FloatArray) -> FloatArray:
    return params.to_array() if isinstance(params, PlantParams) else np.asarray(params, dtype=float)


def f(t: float, x: FloatArray, u: float | FloatArray, params: PlantParams | FloatArray) -> FloatArray:
    """dx/dt of the EHA (eq 8 corrected).

    Parameters
    ----------
    t : float
        Time in s (the model is autonomous; kept for the f(t, x, u, params) form).
    x : ndarray, shape (5,)
        [v m/s, xp m, P1 Pa, Ph Pa, Pr Pa].
    u : float or ndarray, shape (1,) or (2,)
        [voltage V] (mode from its sign) or [voltage V, mode in {-1, 0, 1}].
    params : PlantParams or packed ndarray

    Returns
    -------
    ndarray, shape (5,)
        dx/dt in [m/s^2, m/s, Pa/s, Pa/s, Pa/s].
    """
    voltage, mode = _split_input(u)
    dx, _ = rhs_jac(np.asarray(x, dtype=float), voltage, mode, _packed(params), False)
    return dx


def jacobian(t: float, x: FloatArray, u: float | FloatArray, params: PlantParams | FloatArray) -> FloatArray:
    """Analytic Jacobian d f / d x, shape (5, 5), same arguments as `f`."""
    voltage, mode = _split_input(u)
    _, J = rhs_jac(np.asarray(x, dtype=float), voltage, mode, _packed(params), True)
    return J
