"""Online estimation of the slowly varying effective plant parameters beside the EKBUIO (ROS-free).

The observer predicts with a nominal model; a real EHA differs from it (entrained air lowers the effective bulk
modulus, seals wear, the payload changes). Left alone, the difference biases the pressure predictions of the
main observer and of every bank member alike, and the isolation bank accuses a healthy pressure sensor
(docs/observer.md, "Model mismatch"). This module estimates n multiplicative factors theta (default: effective
bulk modulus, friction, external load), each scaling a group of entries of the parameter vector p that the
kernels take, with the recursive prediction-error method of Ljung (1979) — the extended Kalman filter for a
joint state-parameter problem with the sensitivity ("psi") term that makes it converge — run on the main
observer's pressure innovations. Per sample k, after the main observer's step (all of its sensors):

    Psi_j(k|k-1) = d X_(k|k-1) / d theta_j,  Psi_j(k|k) = d X_(k|k) / d theta_j           (6,) per factor
        by a directional derivative of the observer's own step (kernels.step): the step from
        X_(k-1|k-1) + eps Psi_j(k-1|k-1) with theta + eps e_j, minus the nominal step, over eps;
    H = -d nu / d theta  (pressure rows, 3 x n)                                   sensitivity of the prediction
    A = H P_t H^T + S_k,  K_t = P_t H^T A^-1                                      S_k: the innovation covariance
    d = K_t nu_k,  alpha = min(1, max_rate dt / max_j |d_j|)                       trust region of the step
    theta <- clip(theta + alpha d, [min, max]),  P_t <- P_t - (2 alpha - alpha^2) K_t H P_t + Q_t dt
    p[group_j] = p_nominal[group_j] * theta_j                                      for the next prediction

The trust region: the update is a linearisation (H at the current theta and state), good for a small step
only; at a breakaway from the stiction band or through the start-up transient one sample's innovation can
ask for a step of a whole prior standard deviation, which the linearisation does not support (measured: the
bulk-modulus factor 1 -> 0.3 and the load factor 1 -> 2.7 within 10 ms of a breakaway on a plant with 0.6 x
the nominal bulk modulus, then frozen there by the bank's statistics). A rig's effective parameters drift
slowly, so the step is shortened to at most max_rate dt per factor (alpha scales the whole step, keeping its
direction), and the covariance is corrected for the shortened gain alpha K_t (Joseph form of a suboptimal
gain: P - 2 alpha K H P + alpha^2 K A K^T with K A K^T = K H P), as a damped Gauss-Newton step is in
Levenberg-Marquardt.
    mv_c = (H P_t H^T)_cc                                          model variance left in each pressure row

The bank adds mv to the variance its residuals are normalised by (bank.bank_step): the residual test accounts
for the parameter uncertainty that remains (a model-error-aware threshold, Emami-Naeini et al. 1988; Frank &
Ding 1997), large while the estimate is young and during fast transients (where the parameters matter),
vanishing at rest and once the estimate has converged.

Why a pressure-sensor fault is not learnt away (docs/observer.md): (i) the estimate is fed by the pressure
innovations of the main observer only, never by the position row (the position sensor's channel is d^s);
(ii) adaptation is frozen while any bank statistic is above `freeze_ratio` of its threshold, so a residual on
its way to an isolation does not move theta; (iii) the factors act on the physics through the model's flow
and force laws, whose effect is a function of the operating point and vanishes at rest: a constant offset or
a frozen reading of one transducer is no change of bulk modulus, friction or load; (iv) after an isolation the
main observer ignores the isolated sensor, so the estimate continues from the healthy ones only.

The compiled step is `adapt_step`; `ParameterAdapter` keeps its state for the node and the in-process runner,
and the fused closed loop (eha_bringup.scenario.fused_kernels) calls the same kernel with the same arrays.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from eha_common.jit import njit, njit_noalloc
from eha_observer import kernels
from eha_observer.errors import ObserverConfigError
from eha_plant_sim.config import IDX

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Factor name -> the plant parameters (config/plant_sim.yaml model.*) it scales.
GROUPS: dict[str, tuple[str, ...]] = {
    "bulk_modulus": ("bulk_modulus_max",),
    "friction": ("viscous_up", "viscous_down", "coulomb_up", "coulomb_down", "stiction_up", "stiction_down"),
    "load": ("load_force",),
    "valve_area": ("valve_area",),
}
FACTOR_NAMES: tuple[str, ...] = tuple(GROUPS)
_MAX_GROUP = max(len(v) for v in GROUPS.values())
NTH_MAX = len(GROUPS)

# (observer workspace, vectors (4, 6): shadow X, prior X, nu, scratch, matrices (3, 6, 6): Ps, P, S,
#  p (np,) perturbed parameters, used (4,), reason (4,)): the scratch of `adapt_step`.
AdaptWorkspace = tuple[kernels.ObserverWorkspace, FloatArray, FloatArray, FloatArray, npt.NDArray[np.bool_], IntArray]
# (theta (n,), P_t (n, n), Psi (n, 6), H (4, n), mv (4,), p_nominal (np,), groups (n, G) indices (-1 padded),
#  settings (4,) [eps, q_t, min, max]): the state of `adapt_step`.
AdaptState = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, IntArray, FloatArray]

S_EPS = 0
S_Q = 1
S_MIN = 2
S_MAX = 3
S_SCALE = 4
S_FLOOR = 5
S_VMIN = 6
S_INFLATE = 7
S_CAL = 8
S_MAX_STEP = 9


@dataclass(frozen=True)
class AdaptationConfig:
    """Settings of the online parameter estimate (config/observer.yaml `adaptation.*`, docs/observer.md).

    enabled : estimate the factors and feed them to the model of the observer and the bank
    initial_std : prior standard deviation of each factor (1 = nominal) by FACTOR_NAMES; 0 = not estimated
    random_walk : drift intensity of every factor, 1/sqrt(s) (how fast the rig may change: temperature, air)
    perturbation : eps of the directional derivatives (a factor step)
    factor_min, factor_max : the factors are kept inside [min, max] (physically plausible)
    freeze_ratio : adaptation pauses while a bank statistic is above this share of its threshold
    innovation_scale : multiplier of the innovation covariance in the factor update (coloured residuals)
    uncertainty_floor : factor std kept in the bank's model variance however far the estimate converged
    inflate_residuals : add the model variance mv to the bank's residual variance
    during_calibration : update the factors during the start-up calibration as well
    min_speed : the factors are updated only while |v| >= min_speed (m/s): at rest friction and load are not
        identifiable (stiction band)
    max_rate : largest change of a factor per second of updates (trust region of the linearised step, 1/s;
        module docstring)
    """

    enabled: bool = False
    initial_std: tuple[float, ...] = (0.3, 0.3, 0.5, 0.0)
    random_walk: float = 3e-2
    perturbation: float = 1e-3
    factor_min: float = 0.3
    factor_max: float = 3.0
    freeze_ratio: float = 0.5
    innovation_scale: float = 1.0
    uncertainty_floor: float = 0.0
    min_speed: float = 0.005
    max_rate: float = 2.0
    inflate_residuals: bool = False
    during_calibration: bool = True

    def __post_init__(self) -> None:
        if len(self.initial_std) != len(FACTOR_NAMES):
            raise ObserverConfigError(f"adaptation: need one initial std per factor {FACTOR_NAMES}")
        for name, s in zip(FACTOR_NAMES, self.initial_std, strict=True):
            if not (math.isfinite(s) and 0.0 <= s <= 10.0):
                raise ObserverConfigError(f"parameter 'adaptation.{name}_std' = {s!r} must be in [0, 10]")
        for name in (
            "random_walk",
            "perturbation",
            "freeze_ratio",
            "innovation_scale",
            "uncertainty_floor",
            "min_speed",
            "max_rate",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ObserverConfigError(f"parameter 'adaptation.{name}' = {v!r} must be finite and >= 0")
        if not self.max_rate > 0.0:
            raise ObserverConfigError("parameter 'adaptation.max_rate' must be > 0")
        if not self.perturbation > 0.0:
            raise ObserverConfigError("parameter 'adaptation.perturbation' must be > 0")
        if not (0.0 < self.factor_min < 1.0 < self.factor_max and math.isfinite(self.factor_max)):
            raise ObserverConfigError(
                f"parameters 'adaptation.factor_min' = {self.factor_min!r}, 'adaptation.factor_max' = "
                f"{self.factor_max!r}: need 0 < factor_min < 1 < factor_max < inf"
            )

    @property
    def factors(self) -> tuple[str, ...]:
        """Names of the estimated factors (initial_std > 0), in FACTOR_NAMES order."""
        return tuple(n for n, s in zip(FACTOR_NAMES, self.initial_std, strict=True) if s > 0.0)

    @property
    def active(self) -> bool:
        return bool(self.enabled and self.factors)

    def replace(self, **changes: Any) -> AdaptationConfig:
        return replace(self, **changes)

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> AdaptationConfig:
        return cls(
            enabled=bool(values["adaptation.enabled"]),
            initial_std=tuple(float(values[f"adaptation.{n}_std"]) for n in FACTOR_NAMES),
            random_walk=float(values["adaptation.random_walk"]),
            perturbation=float(values["adaptation.perturbation"]),
            factor_min=float(values["adaptation.factor_min"]),
            factor_max=float(values["adaptation.factor_max"]),
            freeze_ratio=float(values["adaptation.freeze_ratio"]),
            innovation_scale=float(values["adaptation.innovation_scale"]),
            uncertainty_floor=float(values["adaptation.uncertainty_floor"]),
            min_speed=float(values["adaptation.min_speed"]),
            max_rate=float(values["adaptation.max_rate"]),
            inflate_residuals=bool(values["adaptation.inflate_residuals"]),
            during_calibration=bool(values["adaptation.during_calibration"]),
        )


@njit
def adapt_workspace(n_params: int) -> AdaptWorkspace:
    """Scratch of `adapt_step` for a parameter vector of n_params entries."""
    return (
        kernels.observer_workspace(),
        np.zeros((4, kernels.NXA)),
        np.zeros((3, kernels.NXA, kernels.NXA)),
        np.zeros(n_params),
        np.zeros(kernels.NYM, dtype=np.bool_),
        np.zeros(kernels.NYM, dtype=np.int64),
    )


def adapt_state(config: AdaptationConfig, p_nominal: FloatArray, dt: float) -> AdaptState:
    """Initial state of `adapt_step`: theta = 1, P_t = diag(initial_std^2) of the estimated factors."""
    names = config.factors
    n = len(names)
    groups = np.full((n, _MAX_GROUP), -1, dtype=np.int64)
    for j, name in enumerate(names):
        for t, pname in enumerate(GROUPS[name]):
            groups[j, t] = IDX[pname]
    std = np.array([config.initial_std[FACTOR_NAMES.index(nm)] for nm in names], dtype=np.float64)
    settings = np.array(
        [
            config.perturbation,
            config.random_walk**2 * dt,
            config.factor_min,
            config.factor_max,
            config.innovation_scale,
            config.uncertainty_floor,
            config.min_speed,
            1.0 if config.inflate_residuals else 0.0,
            1.0 if config.during_calibration else 0.0,
            config.max_rate * dt,
        ],
        dtype=np.float64,
    )
    return (
        np.ones(n),
        np.diag(std**2),
        np.zeros((n, kernels.NXA)),
        np.zeros((kernels.NYM, n)),
        np.zeros(kernels.NYM),
        np.array(p_nominal, dtype=np.float64),
        groups,
        settings,
    )


def copy_state(state: AdaptState) -> AdaptState:
    """An independent copy of an `adapt_state` (the fused loop runs on a copy, the adapter's stays as it is)."""
    theta, Pt, Psi, H, mv, p_nom, groups, settings = state
    return (theta.copy(), Pt.copy(), Psi.copy(), H.copy(), mv.copy(), p_nom.copy(), groups.copy(), settings.copy())


@njit_noalloc
def apply_factors(theta: FloatArray, p_nominal: FloatArray, groups: IntArray, p: FloatArray) -> None:
    """p = p_nominal with p[groups[j]] = p_nominal[groups[j]] * theta[j], in place."""
    for i in range(p.shape[0]):
        p[i] = p_nominal[i]
    for j in range(groups.shape[0]):
        for t in range(groups.shape[1]):
            q = groups[j, t]
            if q >= 0:
                p[q] = p_nominal[q] * theta[j]


@njit_noalloc
def reset_sensitivity(state: AdaptState) -> None:
    """The main observer (re-)initialised: its state no longer depends on the past factors (Psi = 0)."""
    Psi = state[2]
    for j in range(Psi.shape[0]):
        for i in range(Psi.shape[1]):
            Psi[j, i] = 0.0


@njit_noalloc
def adapt_step(
    state: AdaptState,
    freeze: bool,
    X_prev: FloatArray,
    Ps_prev: FloatArray,
    X_post: FloatArray,
    nu: FloatArray,
    S: FloatArray,
    used: np.ndarray,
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
    aw: AdaptWorkspace,
) -> None:
    """One sample of the estimate (module docstring), after a regular step of the main observer.

    X_prev, Ps_prev : the main observer's X_(k-1|k-1) (SI) and P_s (scaled) before its step; X_post, nu, S,
    used : that step's X_(k|k), innovation (4,), innovation covariance (4, 4) SI and used rows; y, valid :
    the sample as the main observer got it; the other inputs as kernels.step with p the observer's parameter
    vector (rewritten in place with the new factors). freeze: skip the factor update (the sensitivities and
    the model variance are still propagated); it is skipped as well while |v| of X_post is below min_speed
    and during the start-up calibration. aw: `adapt_workspace(p.size)`.
    """
    theta, Pt, Psi, H, mv, p_nom, groups, settings = state
    w, vecs, mats, pj, used_j, reason_j = aw
    Xs = vecs[0]
    Xo = vecs[1]
    nuj = vecs[2, : kernels.NYM]
    Pso = mats[0]
    Po = mats[1]
    Sj = mats[2, : kernels.NYM, : kernels.NYM]
    n = theta.shape[0]
    eps = settings[S_EPS]
    for j in range(n):
        theta[j] += eps
        apply_factors(theta, p_nom, groups, pj)
        theta[j] -= eps
        for i in range(kernels.NXA):
            Xs[i] = X_prev[i] + eps * Psi[j, i]
        _nis, _dof, st = kernels.step(
            Xs,
            Ps_prev,
            y,
            valid,
            voltage,
            mode,
            calibrating,
            dt,
            substeps,
            pj,
            qs,
            rs,
            C,
            ebar_col,
            fault_row,
            g,
            limits,
            cal_gate,
            cal_jump,
            cal_drift,
            Xo,
            Pso,
            Po,
            nuj,
            Sj,
            used_j,
            reason_j,
            w,
        )
        if st != kernels.STATUS_OK:
            for i in range(kernels.NXA):
                Psi[j, i] = 0.0
            for c in range(kernels.NYM):
                H[c, j] = 0.0
            continue
        for i in range(kernels.NXA - 1):  # d^s (the position sensor's channel) is no function of the physics
            Psi[j, i] = (Xo[i] - X_post[i]) / eps
        Psi[j, kernels.NXA - 1] = 0.0
        H[0, j] = 0.0
        for c in range(1, kernels.NYM):
            h = -(nuj[c] - nu[c]) / eps if used[c] else 0.0
            H[c, j] = h if math.isfinite(h) else 0.0
    # Rows of the update: the used pressure rows (the position row belongs to d^s).
    rows = reason_j  # reused as an index list
    m = 0
    for c in range(1, kernels.NYM):
        if used[c] and math.isfinite(nu[c]):
            rows[m] = c
            m += 1
    # At rest (|v| below min_speed) friction and load are inside the stiction band: no force within it moves
    # the piston, the linearised friction law (tanh(v / eps)) is no model of the error, and the factors would
    # run away on it. They are updated in motion only; the sensitivities are propagated always.
    # During the start-up calibration the state itself is still converging (from the rest prior, with the
    # position sensor calibrating x_p): its errors are no evidence about the parameters.
    moving = abs(X_post[0]) >= settings[S_VMIN]
    if m > 0 and moving and not freeze and (settings[S_CAL] != 0.0 or not calibrating):
        # A = H P_t H^T + S over the used rows (m x m, SI), Cholesky; K_t = P_t H^T A^-1 column by column.
        A = mats[0, :m, :m]
        L = mats[1, :m, :m]
        HP = mats[2]  # (m, n): H P_t
        for a in range(m):
            for j in range(n):
                s = 0.0
                for t in range(n):
                    s += H[rows[a], t] * Pt[t, j]
                HP[a, j] = s
        for a in range(m):
            for b in range(m):
                s = settings[S_SCALE] * S[rows[a], rows[b]]
                for j in range(n):
                    s += HP[a, j] * H[rows[b], j]
                A[a, b] = s
        if kernels.cholesky(A, m, L):
            v = vecs[3, :m]
            zz = vecs[0, :m]
            for a in range(m):
                v[a] = nu[rows[a]]
            kernels.cho_solve(L, v, zz)  # A^-1 nu
            step = pj[NTH_MAX : NTH_MAX + n]  # pj is free scratch here (n_params > 2 NTH_MAX)
            big = 0.0
            for j in range(n):  # d = P_t H^T A^-1 nu
                s = 0.0
                for a in range(m):
                    s += HP[a, j] * zz[a]
                step[j] = s
                big = max(big, abs(s))
            alpha = 1.0
            if big > settings[S_MAX_STEP]:
                alpha = settings[S_MAX_STEP] / big  # trust region: the whole step shortened, its direction kept
            shrink = alpha * (2.0 - alpha)
            for j in range(n):
                theta[j] = min(max(theta[j] + alpha * step[j], settings[S_MIN]), settings[S_MAX])
            # P_t <- P_t - (H P_t)^T A^-1 (H P_t), one column of A^-1 (H P_t) at a time.
            col = vecs[2, :m]
            sol = vecs[1, :m]
            for j in range(n):
                for a in range(m):
                    col[a] = HP[a, j]
                kernels.cho_solve(L, col, sol)
                for t in range(n):
                    s = 0.0
                    for a in range(m):
                        s += HP[a, t] * sol[a]
                    pj[t] = s  # row j of the correction (pj is free scratch here)
                for t in range(n):
                    Pt[j, t] -= shrink * pj[t]
            for j in range(n):  # symmetric by construction; keep it so against rounding
                for t in range(j + 1, n):
                    s = 0.5 * (Pt[j, t] + Pt[t, j])
                    Pt[j, t] = s
                    Pt[t, j] = s
    for j in range(n):
        Pt[j, j] += settings[S_Q]
    apply_factors(theta, p_nom, groups, p)
    floor2 = settings[S_FLOOR] * settings[S_FLOOR]
    for c in range(kernels.NYM):
        s = 0.0
        for j in range(n):
            s += H[c, j] * floor2 * H[c, j]
            for t in range(n):
                s += H[c, j] * Pt[j, t] * H[c, t]
        mv[c] = settings[S_INFLATE] * s / (kernels.OUTPUT_SCALE[c] * kernels.OUTPUT_SCALE[c])


class ParameterAdapter:
    """The estimate's state for one observer (module docstring); one call per regular main-observer step."""

    def __init__(self, config: AdaptationConfig, p_nominal: FloatArray, dt: float) -> None:
        self.config = config
        self._p_nominal = np.array(p_nominal, dtype=np.float64)
        self._dt = dt
        self.state = adapt_state(config, self._p_nominal, dt)
        self.workspace = adapt_workspace(self._p_nominal.size)
        self.updates = 0
        self.frozen = 0

    @property
    def names(self) -> tuple[str, ...]:
        return self.config.factors

    @property
    def factors(self) -> FloatArray:
        """Current factors (n,) in `names` order."""
        return self.state[0].copy()

    @property
    def std(self) -> FloatArray:
        """Standard deviations of the factors (n,)."""
        return np.sqrt(np.maximum(np.diag(self.state[1]), 0.0))

    @property
    def model_variance(self) -> FloatArray:
        """mv (4,): the residual variance the parameter uncertainty leaves in each row (scaled units)."""
        return self.state[4]

    def effective_values(self) -> dict[str, float]:
        """Each scaled plant parameter's effective value (nominal x factor), SI."""
        out: dict[str, float] = {}
        for j, name in enumerate(self.names):
            for pname in GROUPS[name]:
                out[pname] = float(self._p_nominal[IDX[pname]] * self.state[0][j])
        return out

    def reset_sensitivity(self) -> None:
        reset_sensitivity(self.state)
