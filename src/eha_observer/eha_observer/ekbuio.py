"""Extended Kalman-Bucy unknown input observer (EKBUIO) of the EHA: state and position-sensor-fault estimate.

The seed's observer (Nahian et al. 2016, Section 4.1, eqs 33-38) for the augmented state
X = [v m/s, x_p m, P1 Pa, Ph Pa, Pr Pa, d^s m] (eha_observer.uio) and the measurements
y = [x_p + d^s m, P1 Pa, Ph Pa, Pr Pa]; the numerics are in eha_observer.kernels, the derivation and every
departure from the printed equations in docs/observer.md. One call per sample k:

    est = observer.step(y_k, valid_k, u_{k-1})      # u_{k-1}: motor voltage held over [t_{k-1}, t_k]

The first call initialises from y_0 (piston at rest, d^s = 0) and makes no prediction. A sample value that
is not finite or lies outside the configured plausible range is excluded from the update and counted
(`exclusions`); a missing sample (valid False) is simply not used; no valid row = a predict-only step.
Start-up (docs/observer.md "Start-up"): the position starts from the known rest position
(`initial.position`, or the first reading with `initial.position_source: sensor`) and the d^s channel and
detector run from the first sample. For the first `calibration_time` seconds a position reading that is
consistent with a healthy sensor (within `calibration_gate` standard deviations plus the piston's physical
travel, bounded by the plant's top speed) also calibrates the position estimate; afterwards the plant state
is decoupled from the position sensor and the position residual feeds the d^s estimate only (the UIO
property).

Health (docs/safety.md): after every update the covariance must be finite and its normalised trace
tr(N^-1 P N^-1), N = diag(1 m/s, stroke, P_relief, P_relief, P_relief, stroke), at most
`config.max_covariance_trace`; otherwise `step` raises CovarianceError and keeps the previous state (the
caller resets: eha_observer.supervisor re-initialises from the same sample's measurements).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from eha_observer import kernels
from eha_observer.config import ObserverConfig
from eha_observer.errors import CovarianceError, MeasurementError, ObserverError
from eha_observer.uio import DS, NX_AUG, NY, PH, PR, XP, Y_POS, Decoupling, seed_decoupling
from eha_observer.uio import P1 as P1_IDX
from eha_observer.uio import V as V_IDX
from eha_plant_sim.config import PlantParams
from eha_plant_sim.envelope import steady_state
from eha_plant_sim.integrator import mode_for

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class Estimate(NamedTuple):
    """Output of one observer step (sample k). SI units; shapes in brackets.

    state : X_{k|k} [6] = [v, x_p, P1, Ph, Pr, d^s]
    covariance : P_{k|k} [6, 6]
    innovation : y_k - C_k X_{k|k-1} [4], NaN for rows not used
    innovation_covariance : S_k = C_k P_{k|k-1} C_k^T + R_k [4, 4] (all rows)
    nis : normalised innovation squared over the used rows (chi-square with `dof` degrees of freedom if the
          filter is consistent); NaN when no row was used or at initialisation
    used : rows of y_k that entered the update [4]
    calibrating : the start-up calibration was active at this sample (docs/observer.md "Start-up")
    """

    k: int
    state: FloatArray
    covariance: FloatArray
    innovation: FloatArray
    innovation_covariance: FloatArray
    nis: float
    dof: int
    used: BoolArray
    calibrating: bool

    @property
    def sensor_fault(self) -> float:
        """d^s_k, m."""
        return float(self.state[DS])

    @property
    def position(self) -> float:
        return float(self.state[XP])

    @property
    def velocity(self) -> float:
        return float(self.state[V_IDX])

    @property
    def pressures(self) -> FloatArray:
        """[P1, Ph, Pr] in Pa."""
        return self.state[P1_IDX : PR + 1].copy()


@dataclass(frozen=True)
class RunResult:
    """Estimates of a batch run (`Ekbuio.run`), one row per sample; fields as in `Estimate`."""

    k: npt.NDArray[np.int64]  # [n]
    state: FloatArray  # [n, 6]
    covariance: FloatArray  # [n, 6, 6]
    innovation: FloatArray  # [n, 4]
    innovation_covariance: FloatArray  # [n, 4, 4]
    nis: FloatArray  # [n]
    dof: npt.NDArray[np.int64]  # [n]
    used: BoolArray  # [n, 4]
    calibrating: BoolArray  # [n]

    @property
    def sensor_fault(self) -> FloatArray:
        return self.state[:, DS]


@dataclass
class Exclusions:
    """Per-channel counts of samples that did not enter the update, [position, P1, Ph, Pr]."""

    nonfinite: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(NY, dtype=np.int64))
    out_of_range: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(NY, dtype=np.int64))
    missing: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(NY, dtype=np.int64))

    @property
    def total_bad(self) -> int:
        """Samples excluded for their value (non-finite or out of range), all channels."""
        return int(self.nonfinite.sum() + self.out_of_range.sum())


_ALL_VALID = np.ones(NY, dtype=np.bool_)  # writable on purpose: a read-only array is another numba type


def _as_measurement(y: npt.ArrayLike, valid: npt.ArrayLike | None) -> tuple[FloatArray, BoolArray]:
    if (
        isinstance(y, np.ndarray)
        and y.dtype == np.float64
        and y.shape == (NY,)
        and (valid is None or (isinstance(valid, np.ndarray) and valid.dtype == np.bool_ and valid.shape == (NY,)))
    ):
        return y, (_ALL_VALID if valid is None else valid)  # fast path of the per-sample call
    arr = np.asarray(y, dtype=np.float64)
    if arr.shape != (NY,):
        raise MeasurementError(f"measurement y must have shape (4,) [position, P1, Ph, Pr], got {arr.shape}")
    if valid is None:
        v = np.ones(NY, dtype=np.bool_)
    else:
        v = np.asarray(valid, dtype=np.bool_)
        if v.shape != (NY,):
            raise MeasurementError(f"valid must have shape (4,), got {v.shape}")
    return arr, v


@functools.lru_cache(maxsize=16)
def max_speed(params: PlantParams) -> float:
    """The plant's top piston speed |v| (m/s): steady motion at +- command_limit (eha_plant_sim.envelope).

    The relief valve caps the pump pressure, so no command moves the piston faster than this for longer than
    a pressure transient; it bounds the travel the start-up calibration allows between readings.
    """
    lim = params.command_limit
    return max(abs(steady_state(params, lim).velocity), abs(steady_state(params, -lim).velocity))


class Ekbuio:
    """The EKBUIO of the seed (module docstring). Not thread-safe; one instance per measurement stream.

    Parameters
    ----------
    config : ObserverConfig (noise, timing, UIO gain, calibration, validity ranges)
    params : PlantParams, the plant's own parameters (the observer predicts with the plant model)
    decoupling : the UIO matrices; default `uio.seed_decoupling()` (fault on the position sensor)
    """

    def __init__(self, config: ObserverConfig, params: PlantParams, decoupling: Decoupling | None = None) -> None:
        self.params = params
        self._p = params.to_array()
        self.decoupling = decoupling if decoupling is not None else seed_decoupling()
        self._C = np.ascontiguousarray(self.decoupling.C_k, dtype=np.float64)
        self._ebar_col = np.ascontiguousarray(self.decoupling.E_bar[:, self.decoupling.fault_row], dtype=np.float64)
        self.exclusions = Exclusions()
        # 1 / N_i^2 of the normalised trace: velocity per 1 m/s, lengths per stroke, pressures per relief setting.
        norm = np.array([1.0, params.stroke, *([params.relief_pressure] * 3), params.stroke], dtype=np.float64)
        self._inv_norm2 = 1.0 / norm**2
        self.set_config(config)
        self._X = np.zeros(NX_AUG)
        self._Ps = np.zeros((NX_AUG, NX_AUG))
        self._k = -1
        self._from_sensor = False  # the next initialisation starts from the reading even with a known prior
        self._workspace = kernels.observer_workspace()  # scratch of the compiled step, reused every sample

    # ---- configuration ------------------------------------------------------------------------------
    @property
    def config(self) -> ObserverConfig:
        return self._config

    def set_config(self, config: ObserverConfig) -> None:
        """Replace the configuration (runtime tuning); the state and covariance are kept."""
        self._config = config
        self._qs = config.q_array() / kernels.STATE_SCALE**2
        self._rs = config.r_array() / kernels.OUTPUT_SCALE**2
        self._g = config.fault_gain
        self._cal_steps = config.calibration_steps
        self._limits = np.array([*config.position_range, *config.pressure_range], dtype=np.float64)
        self._max_trace = config.max_covariance_trace
        self._set_calibration_bounds(config)

    def _set_calibration_bounds(self, config: ObserverConfig) -> None:
        """Start-up consistency bounds (kernels.calibration_admits), in the kernels' scaled units (mm).

        jump = v_max dt: the piston's travel in one sample; drift = v_max max(tau_d, dt): its travel within the
        memory of the d^s channel. v_max is the plant's top speed (`max_speed`), not a tuned number.
        """
        v_max = max_speed(self.params)
        scale = kernels.OUTPUT_SCALE[Y_POS]
        self._cal_gate = float(config.calibration_gate)
        self._cal_jump = v_max * config.sample_period / scale
        self._cal_drift = v_max * max(config.fault_time_constant, config.sample_period) / scale

    # ---- state --------------------------------------------------------------------------------------
    @property
    def initialized(self) -> bool:
        return self._k >= 0

    @property
    def k(self) -> int:
        """Index of the last processed sample (-1 before initialisation)."""
        return self._k

    @property
    def state(self) -> FloatArray:
        return self._X.copy()

    @property
    def covariance(self) -> FloatArray:
        return kernels.unscale_covariance(self._Ps)

    def normalized_trace(self, P: FloatArray | None = None) -> float:
        """tr(N^-1 P N^-1) of P (default: the current covariance), dimensionless (module docstring)."""
        cov = self.covariance if P is None else P
        return float(kernels.covariance_health(np.ascontiguousarray(cov, dtype=np.float64), self._inv_norm2)[0])

    def calibrating_at(self, k: int) -> bool:
        return k < self._cal_steps

    @property
    def calibration_bounds(self) -> tuple[float, float, float]:
        """(gate in standard deviations, jump allowance m, drift allowance m) of the start-up calibration."""
        scale = float(kernels.OUTPUT_SCALE[Y_POS])
        return self._cal_gate, self._cal_jump * scale, self._cal_drift * scale

    def reset(self, from_sensor: bool = False) -> None:
        """Forget the state: the next step initialises again (exclusion counts are kept).

        from_sensor : start the position from the next reading even when a start-up position is configured
        (a re-initialisation in mid-run: the piston is no longer at its rest position).
        """
        self._k = -1
        self._from_sensor = from_sensor

    def _count(self, reason: npt.NDArray[np.int64]) -> None:
        """Add the exclusion reasons of one or many samples (kernels.screen codes) to the counts."""
        if reason.ndim == 1:  # one sample, the per-sample path: four ints, no array temporaries
            ex = self.exclusions
            for i, code in enumerate(reason.tolist()):
                if code == kernels.REASON_MISSING:
                    ex.missing[i] += 1
                elif code == kernels.REASON_NONFINITE:
                    ex.nonfinite[i] += 1
                elif code == kernels.REASON_OUT_OF_RANGE:
                    ex.out_of_range[i] += 1
            return
        if not reason.any():
            return
        r = reason.reshape(-1, NY)
        self.exclusions.missing += np.count_nonzero(r == kernels.REASON_MISSING, axis=0)
        self.exclusions.nonfinite += np.count_nonzero(r == kernels.REASON_NONFINITE, axis=0)
        self.exclusions.out_of_range += np.count_nonzero(r == kernels.REASON_OUT_OF_RANGE, axis=0)

    def screen(self, y: FloatArray, valid: BoolArray) -> BoolArray:
        """Rows usable in the update: valid, finite and inside the plausible range; counts the rest."""
        used, reason = kernels.screen(y, valid, self._limits)
        self._count(reason)
        return used

    def initialize(self, y: npt.ArrayLike, valid: npt.ArrayLike | None = None, k: int = 0) -> Estimate:
        """Start from sample k: v = 0, d^s = 0, pressures from their readings, x_p from the known start position.

        With a start-up position (`initial.position`, std `initial.position_std`) sample k is then an ordinary
        update (the fault channel sees its reading, so a sensor faulty from the first sample is detectable);
        without one (`initial.position_source: sensor`, or after `reset(from_sensor=True)`) x_p is the reading
        itself (P_xx = R_x) and sample k makes no update: a fault present in it cannot be told from the
        position. P_0 = diag(velocity_std^2, P_xx, R_P1, R_Ph, R_Pr, 0). Raises ObserverError when x_p must
        come from an unusable position reading (an unusable pressure starts at 0 Pa with a 50 bar std; the
        stiff pressure dynamics settle it within a sample period).
        """
        arr, v = _as_measurement(y, valid)
        used = self.screen(arr, v)
        cfg = self._config
        prior = cfg.initial_position is not None and not self._from_sensor
        if not prior and not used[Y_POS]:
            raise ObserverError(f"cannot initialise at sample {k}: the position reading {arr[Y_POS]!r} is unusable")
        X = np.zeros(NX_AUG)
        var = np.zeros(NX_AUG)
        if cfg.initial_position is not None and prior:
            X[XP] = cfg.initial_position
            var[XP] = cfg.initial_position_std**2
        else:
            X[XP] = arr[Y_POS]
            var[XP] = cfg.measurement_noise[Y_POS]
        var[V_IDX] = cfg.initial_velocity_std**2
        for i, s in ((1, P1_IDX), (2, PH), (3, PR)):
            if used[i]:
                X[s] = arr[i]
                var[s] = cfg.measurement_noise[i]
            else:
                X[s] = 0.0
                var[s] = (50e5) ** 2
        self._X = X
        self._Ps = np.diag(var / kernels.STATE_SCALE**2)
        self._k = k
        self._from_sensor = False
        cal = k < self._cal_steps
        nan4 = np.full(NY, np.nan)
        if not prior or not used[Y_POS]:
            return Estimate(k, X.copy(), self.covariance, nan4, np.full((NY, NY), np.nan), math.nan, 0, used, cal)
        # The pressures were just set from their own readings: only the position row carries news.
        pos_only = np.zeros(NY, dtype=np.bool_)
        pos_only[Y_POS] = True
        return self._update_only(k, arr, pos_only, used, cal)

    def _update_only(self, k: int, y: FloatArray, rows: BoolArray, used: BoolArray, cal: bool) -> Estimate:
        """The measurement update of sample k without a prediction (the first sample, from the prior)."""
        Xu, Pu, nu, S, nis, dof, st = kernels.update(
            self._X,
            self._Ps,
            y,
            rows,
            self._rs,
            self._C,
            self._ebar_col,
            self.decoupling.fault_row,
            self._g,
            cal,
            self._cal_gate,
            self._cal_jump,
            self._cal_drift,
        )
        if st != kernels.STATUS_OK:
            raise ObserverError(f"innovation covariance not positive definite at sample {k} (initialisation)")
        self._X, self._Ps = Xu, Pu
        return Estimate(k, Xu.copy(), self.covariance, nu, S, float(nis), int(dof), used, cal)

    def step(
        self, y: npt.ArrayLike, valid: npt.ArrayLike | None = None, voltage: float = 0.0, mode: int | None = None
    ) -> Estimate:
        """Predict over [t_{k-1}, t_k] with `voltage` (V, the command of sample k-1) and update with y_k.

        y : [4] readings [m, Pa, Pa, Pa]; valid : [4] bool (False = sample missing), default all True;
        mode : valve mode of the interval, default from the voltage's sign (eha_plant_sim.integrator.mode_for).
        Raises ObserverError when the prediction fails (non-finite state); the observer then needs `reset()`.
        """
        if not self.initialized:
            return self.initialize(y, valid)
        arr, v = _as_measurement(y, valid)
        if not math.isfinite(voltage):
            raise MeasurementError(f"command voltage {voltage!r} is not finite")
        k = self._k + 1
        cal = k < self._cal_steps
        m = mode_for(voltage) if mode is None else int(mode)
        cfg = self._config
        X, Ps, P = np.empty(NX_AUG), np.empty((NX_AUG, NX_AUG)), np.empty((NX_AUG, NX_AUG))
        nu, S = np.empty(NY), np.empty((NY, NY))
        used, reason = np.zeros(NY, dtype=np.bool_), np.zeros(NY, dtype=np.int64)
        nis, dof, st = kernels.step(
            self._X,
            self._Ps,
            arr,
            v,
            float(voltage),
            m,
            cal,
            cfg.sample_period,
            cfg.substeps,
            self._p,
            self._qs,
            self._rs,
            self._C,
            self._ebar_col,
            self.decoupling.fault_row,
            self._g,
            self._limits,
            self._cal_gate,
            self._cal_jump,
            self._cal_drift,
            X,
            Ps,
            P,
            nu,
            S,
            used,
            reason,
            self._workspace,
        )
        if dof < NY or st != kernels.STATUS_OK:
            self._count(reason)
        if st == kernels.STATUS_PREDICTION_FAILED:
            raise ObserverError(f"prediction to sample {k} failed (non-finite state) from {self._X!r}, {voltage!r} V")
        if st != kernels.STATUS_OK:
            raise ObserverError(f"innovation covariance not positive definite at sample {k}")
        trace, finite = kernels.covariance_health(P, self._inv_norm2)
        if not trace <= self._max_trace or not finite:  # `not <=` is also True for NaN
            raise CovarianceError(
                f"covariance diverged at sample {k}: normalised trace {trace:.4g} (bound {self._max_trace:g}"
                f"{', non-finite entries' if not finite else ''})"
            )
        self._X, self._Ps, self._k = X, Ps, k
        return Estimate(k, X, P, nu, S, float(nis), int(dof), used, cal)

    # ---- access for the isolation bank (eha_observer.isolation) -------------------------------------
    def bank_arguments(
        self,
    ) -> tuple[
        float,
        int,
        FloatArray,
        FloatArray,
        FloatArray,
        FloatArray,
        FloatArray,
        int,
        float,
        FloatArray,
        float,
        float,
        float,
    ]:
        """(dt, substeps, p, qs, rs, C_k, Ebar column, fault row, g, limits, calibration gate, jump and drift
        bounds): the kernel arguments of `step` that a bank member shares with this observer
        (eha_observer.bank.bank_step)."""
        cfg = self._config
        return (
            cfg.sample_period,
            cfg.substeps,
            self._p,
            self._qs,
            self._rs,
            self._C,
            self._ebar_col,
            self.decoupling.fault_row,
            self._g,
            self._limits,
            self._cal_gate,
            self._cal_jump,
            self._cal_drift,
        )

    @property
    def screen_limits(self) -> FloatArray:
        """[x_min, x_max, p_min, p_max] (4,): the plausibility limits a sample is screened with (kernels.screen)."""
        return self._limits

    def current_state(self) -> tuple[FloatArray, FloatArray]:
        """X_{k|k} (6,) SI and P_{k|k} (6, 6) scaled, without copies: a step replaces both arrays (never
        writes into them), so they stay the state of sample k (eha_observer.isolation, the online estimate)."""
        return self._X, self._Ps

    def make_parameters_writable(self) -> None:
        """Give the observer its own writable copy of the parameter vector p (the same values): the online
        parameter estimate (eha_observer.adaptation) rewrites its entries, which the bank shares."""
        if not self._p.flags.writeable:
            self._p = np.array(self._p, dtype=np.float64)

    @property
    def parameter_vector(self) -> FloatArray:
        """The parameter vector p the kernels predict with (the plant model's, or the adapted one)."""
        return self._p

    def scaled_state(self) -> tuple[FloatArray, FloatArray]:
        """Copies of X_{k|k} (6,) SI and P_{k|k} (6, 6) in the kernels' scaled units."""
        return self._X.copy(), self._Ps.copy()

    def load_state(self, state: FloatArray, scaled_covariance: FloatArray) -> None:
        """Replace X_{k|k} and P_{k|k} (scaled units, as `scaled_state`) of the current sample k (a replay taking
        the live observer's recorded estimate: eha_bringup.tuning.sweep.align_to_live_observer)."""
        if not self.initialized:
            raise ObserverError("load_state: the observer is not initialised")
        X = np.array(state, dtype=np.float64)
        P = np.array(scaled_covariance, dtype=np.float64)
        if X.shape != (NX_AUG,) or P.shape != (NX_AUG, NX_AUG) or not (np.isfinite(X).all() and np.isfinite(P).all()):
            raise ObserverError(f"load_state: need a finite state (6,) and covariance (6, 6), got {X.shape}, {P.shape}")
        self._X, self._Ps = X, P

    def predict_only(self, voltage: float, mode: int | None = None) -> Estimate:
        """A step without measurements (every sample of k missing)."""
        return self.step(np.full(NY, np.nan), np.zeros(NY, dtype=np.bool_), voltage, mode)

    def run(
        self,
        Y: npt.ArrayLike,
        u_prev: npt.ArrayLike,
        valid: npt.ArrayLike | None = None,
        modes: npt.ArrayLike | None = None,
    ) -> RunResult:
        """Process n samples in one compiled loop (same arithmetic as n `step` calls).

        Y : [n, 4] readings of consecutive samples; u_prev : [n] voltage held over the interval that ends at
        each sample (u_prev[i] = command of the sample before Y[i]; u_prev[0] is ignored when this run
        initialises the observer from Y[0]); valid : [n, 4] bool; modes : [n] valve modes (default: signs).
        """
        Ya = np.ascontiguousarray(Y, dtype=np.float64)
        if Ya.ndim != 2 or Ya.shape[1] != NY:
            raise MeasurementError(f"Y must have shape (n, 4), got {Ya.shape}")
        n = Ya.shape[0]
        U = np.ascontiguousarray(u_prev, dtype=np.float64)
        if U.shape != (n,):
            raise MeasurementError(f"u_prev must have shape ({n},), got {U.shape}")
        if not np.all(np.isfinite(U)):
            raise MeasurementError("u_prev contains non-finite voltages")
        V = np.ones((n, NY), dtype=np.bool_) if valid is None else np.asarray(valid, dtype=np.bool_)
        if V.shape != (n, NY):
            raise MeasurementError(f"valid must have shape ({n}, 4), got {V.shape}")
        M = np.where(U >= 0.0, 1, -1).astype(np.int64) if modes is None else np.asarray(modes, dtype=np.int64)
        if M.shape != (n,):
            raise MeasurementError(f"modes must have shape ({n},), got {M.shape}")
        start = 0
        rows: list[Estimate] = []
        if not self.initialized:
            rows.append(self.initialize(Ya[0], V[0]))
            start = 1
        cfg = self._config
        k0 = self._k
        Xo, Po, nuo, So, niso, dofo, used, reason, sto, Ps_last = kernels.run(
            self._X,
            self._Ps,
            Ya[start:],
            np.ascontiguousarray(V[start:]),
            U[start:],
            M[start:],
            k0,
            self._cal_steps,
            cfg.sample_period,
            cfg.substeps,
            self._p,
            self._qs,
            self._rs,
            self._C,
            self._ebar_col,
            self.decoupling.fault_row,
            self._g,
            self._limits,
            self._cal_gate,
            self._cal_jump,
            self._cal_drift,
        )
        bad = np.flatnonzero(sto != kernels.STATUS_OK)
        self._count(reason[: bad[0] + 1] if bad.size else reason)
        if bad.size:
            raise ObserverError(f"batch run failed at sample {k0 + 1 + int(bad[0])} (status {int(sto[bad[0]])})")
        if n - start > 0:
            self._X = Xo[-1].copy()
            self._Ps = Ps_last
            self._k = k0 + n - start
        ks = np.arange(k0 + 1, k0 + 1 + n - start, dtype=np.int64)
        cal = ks < self._cal_steps
        if rows:
            e = rows[0]
            return RunResult(
                k=np.concatenate([[e.k], ks]),
                state=np.vstack([e.state[None], Xo]),
                covariance=np.concatenate([e.covariance[None], Po]),
                innovation=np.vstack([e.innovation[None], nuo]),
                innovation_covariance=np.concatenate([e.innovation_covariance[None], So]),
                nis=np.concatenate([[e.nis], niso]),
                dof=np.concatenate([[e.dof], dofo]),
                used=np.vstack([e.used[None], used]),
                calibrating=np.concatenate([[e.calibrating], cal]),
            )
        return RunResult(ks, Xo, Po, nuo, So, niso, dofo, used, cal)


def make_observer(config: ObserverConfig | None = None, params: PlantParams | None = None) -> Ekbuio:
    """An observer with the defaults of config/observer.yaml and the plant's config/plant_sim.yaml."""
    from eha_observer.config import load_plant_params

    cfg = config if config is not None else ObserverConfig.from_config()
    prm = params if params is not None else load_plant_params("", cfg.sample_period)
    return Ekbuio(cfg, prm)
