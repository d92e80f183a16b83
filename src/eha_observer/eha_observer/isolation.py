"""Sensor-fault isolation for the four EHA sensors (ROS-free): a bank of EKBUIOs each blind to one pressure sensor.

The generalised observer scheme (GOS, Frank 1990; docs/observer.md "Sensor-fault isolation" for the choice):
member i of the bank is the EKBUIO without pressure sensor i; the main observer (the seed's EKBUIO, whose
estimate feeds the FTC switch) uses every sensor not yet isolated. The numerics are in eha_observer.bank
(all members in one compiled call per sample); this module keeps the bank's state, applies the decision and
reconfigures. Per sample k, after the main observer's step (eha_observer.supervisor):

    out = isolator.step(main_estimate, main_flag, y_k, valid_k, u_{k-1}, kappa)
    out.isolated   (4,) bool   [position, P1, Ph, Pr] isolated at sample k
    out.reason     (4,) int    bank.REASON_* (mean shift, variance collapse, no data, d^s flag)
    out.residual   (4,)        d^s [m] for the position; z of the member blind to the sensor [sigma] for P1, Ph, Pr
    out.statistic  (4,)        test statistic over its threshold (>= 1: alarm): |d^s| / kappa; max CUSUM / h
    out.newly      tuple[int]  sensors isolated at this sample

Position sensor: its residual is d^s, already decoupled from the plant state by the UIO in every member and in
the main observer; it is isolated while the main detector's flag is raised (the seed's rule, unchanged), or
after `dropout_samples` samples without a usable reading. Pressure sensor s: isolated by bank.decide (GOS
signature) or after `dropout_samples` samples without a usable reading; then latched until the stream
restarts. Samples of which nothing arrived at all do not count as "without a usable reading": a gap of the
whole sample (a realtime plant that overran, the transport) is no one sensor's fault. Reconfiguration on
isolating pressure sensor s: the main observer keeps its state (with the seed's Q a faulty pressure reading
hardly moves it, `SensorIsolator._isolate`), every member restarts from it, and all ignore row s from the next
sample on, so the position estimate stays valid and the remaining sensors keep being tested (a second pressure
fault is isolated among the rest; a position fault is still flagged by d^s). The members predict with the
main observer's model but with the pressure dynamics' model uncertainty in their process noise
(`member_process_noise`): with the seed's Q alone every member would be an open-loop simulation of the
pressures, the three the same to the last digit (docs/observer.md "Model mismatch").

`IsolatingObserver` wraps SupervisedObserver + SensorIsolator for the node and the in-process runner: the same
calls in the same order, so both give the same numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from eha_observer import adaptation, bank, kernels
from eha_observer.adaptation import AdaptationConfig, ParameterAdapter
from eha_observer.ekbuio import Ekbuio, Estimate
from eha_observer.errors import ObserverConfigError
from eha_observer.supervisor import SupervisedObserver, SupervisedOutput
from eha_observer.uio import NY, Y_P1, Y_PH, Y_POS, Y_PR
from eha_plant_sim.integrator import mode_for
from eha_plant_sim.sensors import CHANNELS

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

MEMBER_ROWS: tuple[int, ...] = (Y_P1, Y_PH, Y_PR)  # member i is blind to this measurement row
_NAN_ROW = np.full(NY, np.nan)  # copied for the per-sample outputs (cheaper than np.full)
SENSORS: tuple[str, ...] = CHANNELS  # ('position', 'p1', 'p_head', 'p_rod'), measurement row order
REASON_NAMES: dict[int, str] = {
    bank.REASON_NONE: "",
    bank.REASON_MEAN: "mean shift",
    bank.REASON_VARIANCE: "frozen or attenuated",
    bank.REASON_NO_DATA: "no usable samples",
    bank.REASON_FLAG: "d^s above kappa",
}


@dataclass(frozen=True)
class IsolationConfig:
    """Settings of the bank and its tests (config/observer.yaml `isolation.*`, docs/observer.md).

    enabled : run the bank (False: no pressure-sensor isolation; the position entry still follows the flag)
    mean_shift : delta of the mean-shift CUSUM, in standard deviations of the residual
    mean_threshold : h of the mean-shift CUSUM (log-likelihood ratio)
    residual_clip : c, the residual is clipped to [-c, c] sigma in the mean-shift CUSUM (robust CUSUM)
    consistency_ratio : the blind member is consistent when its other rows' statistics stay below this share
        of their thresholds (GOS condition (b), stricter than an alarm)
    variance_ratio : lambda of the variance-collapse CUSUM (variance of a frozen / attenuated output over R)
    variance_threshold : h of the variance-collapse CUSUM (log-likelihood ratio)
    dropout_samples : consecutive samples without a usable reading that isolate a sensor
    pressure_process_noise : Pa^2/s, the members' process noise on the three pressure states (at least the
        main observer's): the model uncertainty of the pressure dynamics (`member_process_noise`)
    """

    enabled: bool = True
    mean_shift: float = 1.0
    mean_threshold: float = 20.0
    residual_clip: float = 4.0
    consistency_ratio: float = 0.5
    variance_ratio: float = 0.25
    variance_threshold: float = 25.0
    dropout_samples: int = 20
    pressure_process_noise: float = 3.0e12

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, (bool, np.bool_)):
            raise ObserverConfigError(f"parameter 'isolation.enabled' = {self.enabled!r} must be a bool")
        for name in ("mean_shift", "mean_threshold", "variance_threshold", "residual_clip"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ObserverConfigError(f"parameter 'isolation.{name}' = {value!r} must be finite and > 0")
        if not (math.isfinite(self.variance_ratio) and 0.0 < self.variance_ratio < 1.0):
            raise ObserverConfigError(
                f"parameter 'isolation.variance_ratio' = {self.variance_ratio!r} must be in (0, 1) "
                "(the variance of a frozen or attenuated output, relative to the healthy one)"
            )
        if not (math.isfinite(self.consistency_ratio) and 0.0 < self.consistency_ratio <= 1.0):
            raise ObserverConfigError(
                f"parameter 'isolation.consistency_ratio' = {self.consistency_ratio!r} must be in (0, 1]"
            )
        if not self.mean_shift < 2.0 * self.residual_clip:
            raise ObserverConfigError(
                f"parameters 'isolation.mean_shift' = {self.mean_shift!r} and 'isolation.residual_clip' = "
                f"{self.residual_clip!r}: need mean_shift < 2 residual_clip, or no clipped residual can raise an alarm"
            )
        q = self.pressure_process_noise
        if not (isinstance(q, (int, float)) and math.isfinite(q) and q >= 0.0):
            raise ObserverConfigError(f"parameter 'isolation.pressure_process_noise' = {q!r} must be finite and >= 0")
        d = self.dropout_samples
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 1:
            raise ObserverConfigError(f"parameter 'isolation.dropout_samples' = {d!r} must be an integer >= 1")

    def replace(self, **changes: Any) -> IsolationConfig:
        return replace(self, **changes)

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> IsolationConfig:
        return cls(
            enabled=bool(values["isolation.enabled"]),
            mean_shift=float(values["isolation.mean_shift"]),
            mean_threshold=float(values["isolation.mean_threshold"]),
            residual_clip=float(values["isolation.residual_clip"]),
            consistency_ratio=float(values["isolation.consistency_ratio"]),
            variance_ratio=float(values["isolation.variance_ratio"]),
            variance_threshold=float(values["isolation.variance_threshold"]),
            dropout_samples=int(values["isolation.dropout_samples"]),
            pressure_process_noise=float(values["isolation.pressure_process_noise"]),
        )


PRESSURE_STATES: tuple[int, ...] = (2, 3, 4)  # P1, Ph, Pr in X = [v, x_p, P1, Ph, Pr, d^s] (eha_observer.uio)


def member_process_noise(qs: FloatArray, config: IsolationConfig, out: FloatArray | None = None) -> FloatArray:
    """The bank members' Q_c^a diagonal (6,), scaled units as `qs` (kernels): the main observer's `qs`, with
    each pressure entry raised to at least `config.pressure_process_noise` (Pa^2/s, scaled by STATE_SCALE^2).

    Why (docs/observer.md "Model mismatch"): with the seed's Q the pressure states are trusted to the model
    (prior std ~0.001 bar against 2 bar sensor noise), so every member is an open-loop simulation of the
    pressures: the three members' residuals are the same to the last digit, blind or not, and a common-mode
    model error (bulk modulus, friction, load) that shows on one row first is taken for that sensor's fault.
    With the pressure dynamics' model uncertainty in Q, a member follows the rows it uses and predicts its
    blind row from them through the model's coupling; the main observer (d^s, the seed's figures) keeps its Q.
    """
    res = np.array(qs, dtype=np.float64) if out is None else out
    if out is not None:
        res[:] = qs
    scale2 = kernels.STATE_SCALE * kernels.STATE_SCALE
    for i in PRESSURE_STATES:
        res[i] = max(float(qs[i]), config.pressure_process_noise / float(scale2[i]))
    return res


@dataclass(frozen=True)
class IsolationOutput:
    """Isolation result of one sample (module docstring); arrays of shape (4,) in measurement row order."""

    isolated: BoolArray
    reason: npt.NDArray[np.int64]
    residual: FloatArray
    statistic: FloatArray
    newly: tuple[int, ...]

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the isolated sensors, in row order."""
        return tuple(SENSORS[i] for i in range(NY) if self.isolated[i])


class SensorIsolator:
    """The bank's state (members, CUSUMs, dropout counts, isolations) and the per-sample decision."""

    def __init__(self, config: IsolationConfig | None = None) -> None:
        self._config = config if config is not None else IsolationConfig()
        m = len(MEMBER_ROWS)
        self._rows = np.array(MEMBER_ROWS, dtype=np.int64)
        self._Xb = np.zeros((m, 6))
        self._Psb = np.zeros((m, 6, 6))
        self._blind = np.zeros((m, NY), dtype=np.bool_)
        self._gp = np.zeros((m, NY))
        self._gn = np.zeros((m, NY))
        self._gv = np.zeros((m, NY))
        self._zprev = np.full((m, NY), np.nan)
        self._z = np.full((m, NY), np.nan)
        self._zn = np.full((m, NY), np.nan)  # the residuals in sensor-noise units (bank.bank_step)
        self._nodata = np.zeros(NY, dtype=np.int64)
        self._latched = np.zeros(NY, dtype=np.bool_)  # isolated pressure rows (position: never latched here)
        self._latched_reason = np.zeros(NY, dtype=np.int64)
        self.isolated_at: dict[int, int] = {}  # row -> sample index of its (latest) isolation
        self.member_failures = 0
        self._synced = False
        self._workspace = bank.bank_workspace()  # scratch of the compiled bank step, reused every sample
        self._used = np.zeros(NY, dtype=np.bool_)  # the bank step's outputs, rewritten every sample
        self._status = np.zeros(m, dtype=np.int64)
        self._qs_members = np.zeros(6)  # the members' Q_c^a (member_process_noise), rewritten every sample
        # Model variance per row added to the residual variance (eha_observer.adaptation); the adapter's own
        # array when an IsolatingObserver runs one, else zeros.
        self.model_variance = np.zeros(NY)
        self._cusum_lambda = self._lambda_terms(self._config)

    @property
    def config(self) -> IsolationConfig:
        return self._config

    def set_config(self, config: IsolationConfig) -> None:
        """New settings (runtime set); statistics and isolations are kept."""
        self._config = config
        self._cusum_lambda = self._lambda_terms(config)

    @staticmethod
    def _lambda_terms(config: IsolationConfig) -> tuple[float, float]:
        """(log lambda, 1 / lambda) of the variance CUSUM (bank.cusum_update), once per configuration."""
        lam = config.variance_ratio
        return math.log(lam), 1.0 / lam

    @property
    def ignored(self) -> BoolArray:
        """Measurement rows the main observer must not use (isolated pressure sensors), (4,)."""
        return self._latched.copy()

    @property
    def any_ignored(self) -> bool:
        return bool(np.count_nonzero(self._latched))

    def clear(self) -> None:
        """Forget everything (stream restart): no isolation, the bank re-syncs on the next sample."""
        self._latched[:] = False
        self._latched_reason[:] = 0
        self._blind[:] = False
        self.isolated_at.clear()
        self._nodata[:] = 0
        self._synced = False

    def _sync(self, X: FloatArray, Ps: FloatArray) -> None:
        """Every member takes (X, Ps scaled) and its blind rows; the tests start afresh."""
        for i, row in enumerate(MEMBER_ROWS):
            self._Xb[i] = X
            self._Psb[i] = Ps
            self._blind[i] = self._latched
            self._blind[i, row] = True
        self._gp[:] = 0.0
        self._gn[:] = 0.0
        self._gv[:] = 0.0
        self._zprev[:] = np.nan
        self._synced = True

    def step(
        self,
        observer: Ekbuio,
        est: Estimate,
        flag: bool,
        y: FloatArray,
        valid: BoolArray,
        voltage: float,
        kappa: float,
        hold: bool = False,
    ) -> IsolationOutput:
        """Advance the bank to sample est.k (after the main observer's step) and decide (module docstring).

        observer : the main EKBUIO (its state is replaced on a pressure isolation); est, flag : its output
        of this sample; y, valid : the sample as the main observer got it before masking; voltage : V held
        over [t_{k-1}, t_k]; kappa : the detector's threshold (m), for the position entry's statistic;
        hold : the plant was in its safe state over the interval (every valve closed), as the main observer
        was told, so the bank predicts with the same valve mode.
        """
        cfg = self._config
        newly: list[int] = []
        residual = _NAN_ROW.copy()
        statistic = _NAN_ROW.copy()
        if cfg.enabled:
            if est.k == 0 or not self._synced:  # the main observer (re-)initialised: start from its state
                X0, P0 = observer.scaled_state()
                self._sync(X0, P0)
                used = observer_usable(observer, y, valid)
            else:
                dt, substeps, p, qs, rs, C, ebar, fault_row, g, limits, gate, jump, drift = observer.bank_arguments()
                q_members = member_process_noise(qs, cfg, self._qs_members)
                z = self._z  # rewritten whole by the bank step (NaN where a row is unusable)
                used = self._used
                status = self._status
                bank.bank_step(
                    self._Xb,
                    self._Psb,
                    self._blind,
                    y,
                    valid,
                    float(voltage),
                    mode_for(voltage, hold),
                    est.calibrating,
                    dt,
                    substeps,
                    p,
                    q_members,
                    rs,
                    C,
                    ebar,
                    fault_row,
                    g,
                    limits,
                    gate,
                    jump,
                    drift,
                    self.model_variance,
                    z,
                    self._zn,
                    used,
                    status,
                    self._workspace,
                )
                if np.count_nonzero(status):  # a member failed: it restarts from the main observer's state
                    self.member_failures += int(np.count_nonzero(status))
                    X0, P0 = observer.scaled_state()
                    for failed in np.flatnonzero(status):
                        self._Xb[failed], self._Psb[failed] = X0, P0
                        self._gp[failed] = self._gn[failed] = self._gv[failed] = 0.0
                        self._zprev[failed] = np.nan
                        z[failed] = np.nan
                        self._zn[failed] = np.nan
                log_lambda, inv_lambda = self._cusum_lambda
                bank.cusum_update(
                    z,
                    self._zn,
                    self._zprev,
                    self._gp,
                    self._gn,
                    self._gv,
                    cfg.mean_shift,
                    cfg.residual_clip,
                    log_lambda,
                    inv_lambda,
                )
            self._count_nodata(used, valid)
            found, found_why = bank.decide(
                self._gp,
                self._gn,
                self._gv,
                cfg.mean_threshold,
                cfg.variance_threshold,
                cfg.consistency_ratio,
                self._rows,
                self._latched,
            )
            row = int(found)
            candidates: list[tuple[int, int]] = [] if row < 0 else [(row, int(found_why))]
            for c in MEMBER_ROWS:
                if not self._latched[c] and self._nodata[c] >= cfg.dropout_samples and c != row:
                    candidates.append((c, bank.REASON_NO_DATA))
            for c, why in candidates:
                self._isolate(observer, c, why, est.k)
                newly.append(c)
            bank.member_outputs(
                self._z,
                self._gp,
                self._gn,
                self._gv,
                self._rows,
                cfg.mean_threshold,
                cfg.variance_threshold,
                residual,
                statistic,
            )
        else:
            self._count_nodata(observer_usable(observer, y, valid), valid)
        isolated = self._latched.copy()
        reason = self._latched_reason.copy()
        pos_nodata = self._nodata[Y_POS] >= cfg.dropout_samples
        if flag or pos_nodata:
            isolated[Y_POS] = True
            reason[Y_POS] = bank.REASON_FLAG if flag else bank.REASON_NO_DATA
        d = est.sensor_fault
        residual[Y_POS] = d
        statistic[Y_POS] = abs(d) / kappa if math.isfinite(d) else math.inf
        return IsolationOutput(isolated, reason, residual, statistic, tuple(newly))

    def _count_nodata(self, used: BoolArray, valid: BoolArray) -> None:
        """Consecutive samples without a usable reading, per sensor. A sample of which nothing arrived at all
        (a realtime plant that overran, a transport gap: every channel missing at once) is no sensor's fault
        and leaves the counts as they are; a dropout is one sensor missing while the others report."""
        bank.count_nodata(self._nodata, used, valid)

    def _isolate(self, observer: Ekbuio, row: int, why: int, k: int) -> None:
        """Latch `row` and reconfigure: the main observer drops the row, every member restarts from its state.

        The main observer keeps its own state. With the seed's Q it trusts its pressure model (the Kalman
        gain of a pressure reading is ~1e-6), so the few samples of a faulty reading before the isolation do
        not move it measurably; a member's state follows the readings (`member_process_noise`) and, on a plant
        that is not the model, is inconsistent with the main observer's model: loading it made d^s jump and
        the position flag chatter after the isolation (hundreds of rising edges per run, rig_mismatch)."""
        X, Ps = observer.scaled_state()
        self._latched[row] = True
        self._latched_reason[row] = why
        self.isolated_at[row] = k
        self._sync(X, Ps)


def observer_usable(observer: Ekbuio, y: FloatArray, valid: BoolArray) -> BoolArray:
    """Rows of y usable by the observer (valid, finite, plausible), without counting exclusions."""
    from eha_observer import kernels

    used, _ = kernels.screen(y, valid, observer.screen_limits)
    return used


def make_adapter(config: AdaptationConfig, observer: Ekbuio) -> ParameterAdapter | None:
    """The online parameter estimate of `observer` (eha_observer.adaptation), None when it is off."""
    if not config.active:
        return None
    return ParameterAdapter(config, observer.params.to_array(), observer.config.sample_period)


class IsolatingObserver:
    """SupervisedObserver (EKBUIO + detector + failure handling), the online parameter estimate (optional,
    eha_observer.adaptation) and the SensorIsolator, per sample.

    The main observer gets the sample with the isolated pressure rows removed; the bank gets it whole. After
    each regular step of the main observer the adapter updates the factors from that step (its pressure
    innovations) and rewrites the parameter vector the main observer and the bank share, unless a bank
    statistic of the previous sample was above `freeze_ratio` of its threshold; a (re-)initialisation of the
    main observer resets its sensitivities.
    """

    def __init__(
        self, supervised: SupervisedObserver, isolator: SensorIsolator, adapter: ParameterAdapter | None = None
    ) -> None:
        self.supervised = supervised
        self.isolator = isolator
        self.adapter = adapter
        self.last: IsolationOutput | None = None
        self._pending: tuple[Any, ...] | None = None  # begin's sample, for complete
        if adapter is not None:
            isolator.model_variance = adapter.model_variance  # the same array, updated in place
            supervised.observer.make_parameters_writable()

    def _adapt(
        self,
        k_before: int,
        X_prev: FloatArray,
        Ps_prev: FloatArray,
        est: Estimate,
        y: FloatArray,
        valid: BoolArray,
        voltage: float,
        hold: bool,
    ) -> None:
        adapter = self.adapter
        assert adapter is not None
        if k_before < 0 or est.k != k_before + 1:
            adaptation.reset_sensitivity(adapter.state)
            return
        freeze = False
        if self.last is not None:
            stat = self.last.statistic
            ratio = adapter.config.freeze_ratio
            freeze = bool(stat[Y_P1] >= ratio or stat[Y_PH] >= ratio or stat[Y_PR] >= ratio)
        if freeze:
            adapter.frozen += 1
        else:
            adapter.updates += 1
        observer = self.supervised.observer
        adaptation.adapt_step(
            adapter.state,
            freeze,
            X_prev,
            Ps_prev,
            est.state,
            est.innovation,
            est.innovation_covariance,
            est.used,
            y,
            valid,
            float(voltage),
            mode_for(voltage, hold),
            est.calibrating,
            *observer.bank_arguments(),
            adapter.workspace,
        )

    def process(
        self,
        y: npt.ArrayLike,
        valid: npt.ArrayLike | None,
        voltage: float,
        initialise: bool = False,
        hold: bool = False,
        from_sensor: bool = False,
    ) -> tuple[SupervisedOutput, IsolationOutput | None]:
        """One sample (SupervisedObserver.process arguments); the isolation output is None when the observer
        produced no estimate for this sample. `begin` then `complete`."""
        out = self.begin(y, valid, voltage, initialise, hold, from_sensor)
        return out, self.complete()

    @property
    def pending(self) -> bool:
        """A sample's estimate is out (`begin`) and its online estimate and bank step are not done yet."""
        return self._pending is not None

    def begin(
        self,
        y: npt.ArrayLike,
        valid: npt.ArrayLike | None,
        voltage: float,
        initialise: bool = False,
        hold: bool = False,
        from_sensor: bool = False,
    ) -> SupervisedOutput:
        """The first part of `process`: the main observer's step and the detector, i.e. everything sample k's
        estimate, d^s and flag depend on. The online estimate and the bank only act on the next sample (the
        factors, the isolated rows), so their step (`complete`) may come later, before the next `begin`: a
        node publishes the estimate first. A pending `complete` of the previous sample is done first."""
        if self._pending is not None:
            self.complete()
        if initialise:
            self.isolator.clear()
        ya = np.asarray(y, dtype=np.float64)
        va = np.ones(NY, dtype=np.bool_) if valid is None else np.asarray(valid, dtype=np.bool_)
        main_valid: npt.ArrayLike | None = valid
        if self.isolator.any_ignored:
            main_valid = va & ~self.isolator.ignored
        observer = self.supervised.observer
        k_before = observer.k if observer.initialized and not initialise else -1
        X_prev, Ps_prev = observer.current_state()
        out = self.supervised.process(ya, main_valid, voltage, initialise, hold, from_sensor)
        if out.estimate is not None:
            mv = va if main_valid is None else np.asarray(main_valid, dtype=np.bool_)
            self._pending = (out, k_before, X_prev, Ps_prev, ya, va, mv, float(voltage), bool(hold))
        return out

    def complete(self) -> IsolationOutput | None:
        """The second part of `process` for the sample of the last `begin`: the online estimate's update and
        the bank's step; None when that sample produced no estimate (or it was completed already)."""
        pending = self._pending
        if pending is None:
            return None
        self._pending = None
        out, k_before, X_prev, Ps_prev, ya, va, mv, voltage, hold = pending
        assert out.estimate is not None
        if self.adapter is not None:
            self._adapt(k_before, X_prev, Ps_prev, out.estimate, ya, mv, voltage, hold)
        kappa = self.supervised.detector.config.kappa
        iso = self.isolator.step(self.supervised.observer, out.estimate, out.flag, ya, va, voltage, kappa, hold)
        self.last = iso
        return iso
