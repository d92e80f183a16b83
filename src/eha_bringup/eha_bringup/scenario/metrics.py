"""Run metrics from aligned time series (ROS-free): tracking, detection, control effort.

All inputs are per-sample arrays on one time grid (s, m, V); `fault_onset` is the first time the injected
sensor fault is non-zero (None for fault-free runs). Errors are against the TRUE position: that is what the
load sees, whatever the sensor says.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class RunSeries:
    """Aligned samples of one run; every array has shape (n,)."""

    t: FloatArray  # s
    reference: FloatArray  # m
    position: FloatArray  # m, true piston position
    sensor: FloatArray  # m, position sensor reading (faulty after onset), NaN where dropped
    feedback: FloatArray  # m, what the controller was fed
    estimate: FloatArray  # m, observer's position estimate
    fault_estimate: FloatArray  # m, d^s
    flag: BoolArray  # observer fault flag
    command: FloatArray  # V
    injected_fault: FloatArray  # m, sensor reading minus healthy reading (0 where healthy, NaN where dropped)
    stroke: float = 0.5  # m


@dataclass(frozen=True)
class RunMetrics:
    """Figures of one run (SI units; NaN where not applicable)."""

    samples: int
    duration_s: float
    fault_onset_s: float
    rmse_before_fault_m: float
    rmse_after_fault_m: float
    rmse_ratio_after_before: float
    max_error_m: float
    max_error_after_fault_m: float
    detection_delay_s: float
    detected: bool
    missed_detection: bool
    false_alarms_before_fault: int
    flagged_fraction_before_fault: float
    control_effort_rms_v: float
    control_effort_integral_vs: float
    hit_end_stop: bool
    estimate_error_max_after_fault_m: float

    def as_dict(self) -> dict[str, float | int | bool | None]:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(self).items()}


def _rms(x: FloatArray) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else math.nan


def rising_edges(flag: BoolArray) -> int:
    """Number of 0 -> 1 transitions (a flag already set at the first sample counts as one)."""
    f = flag.astype(np.int8)
    return int(np.count_nonzero(np.diff(f) == 1) + (1 if f.size and f[0] else 0))


def fault_onset(t: FloatArray, injected_fault: FloatArray) -> float | None:
    """First time the plant's ground truth says the reading departs from the healthy one (a non-zero or
    NaN = dropped-sample injected fault); None if never. A message lost in transport is not a fault."""
    bad = np.abs(np.nan_to_num(injected_fault, nan=1.0)) > 0.0
    idx = np.flatnonzero(bad)
    return float(t[idx[0]]) if idx.size else None


END_STOP_MARGIN = 2e-3  # m: a true position this close to either end of the stroke counts as an end-stop hit


def _hit_end_stop(position: FloatArray, stroke: float) -> bool:
    """True if the piston came within END_STOP_MARGIN of 0 or of `stroke` in these samples (NaN ignored)."""
    x = position[np.isfinite(position)]
    return bool(np.any(x < END_STOP_MARGIN) or np.any(x > stroke - END_STOP_MARGIN))


def compute_metrics(run: RunSeries, transient_s: float = 2.0, onset: float | None = None) -> RunMetrics:
    """Metrics of a run; the first `transient_s` seconds (start-up, BELBIC weights at 0) are excluded
    from the tracking figures but not from the false-alarm count. `hit_end_stop` looks at the samples
    from the fault onset on (what the fault did; a start-up excursion is not the fault's), or, in a
    fault-free run, at the samples after the transient."""
    t = run.t
    err = run.reference - run.position
    onset = fault_onset(t, run.injected_fault) if onset is None else onset
    # Samples whose reference or truth was not recorded (a lossy recording) are left out, not counted as 0.
    steady = (t >= t[0] + transient_s) & np.isfinite(err)
    if onset is None:
        before = steady
        after = np.zeros_like(steady)
    else:
        before = steady & (t < onset)
        after = (t >= onset) & np.isfinite(err)
    rmse_b = _rms(err[before])
    rmse_a = _rms(err[after]) if after.any() else math.nan
    pre_flags = run.flag[t < onset] if onset is not None else run.flag
    delay = math.nan
    detected = False
    if onset is not None:
        hits = np.flatnonzero(run.flag & (t >= onset))
        if hits.size:
            detected = True
            delay = float(t[hits[0]] - onset)
    dt = float(np.median(np.diff(t))) if t.size > 1 else math.nan
    est_err_after = np.abs(run.estimate - run.position)[after] if after.any() else np.array([])
    est_err_after = est_err_after[np.isfinite(est_err_after)]
    return RunMetrics(
        samples=int(t.size),
        duration_s=float(t[-1] - t[0]) if t.size else 0.0,
        fault_onset_s=math.nan if onset is None else onset,
        rmse_before_fault_m=rmse_b,
        rmse_after_fault_m=rmse_a,
        rmse_ratio_after_before=rmse_a / rmse_b if rmse_b > 0 and not math.isnan(rmse_a) else math.nan,
        max_error_m=float(np.max(np.abs(err[steady]))) if steady.any() else math.nan,
        max_error_after_fault_m=float(np.max(np.abs(err[after]))) if after.any() else math.nan,
        detection_delay_s=delay,
        detected=detected,
        missed_detection=onset is not None and not detected,
        false_alarms_before_fault=rising_edges(pre_flags),
        flagged_fraction_before_fault=float(np.mean(pre_flags)) if pre_flags.size else 0.0,
        control_effort_rms_v=_rms(run.command[np.isfinite(run.command)]),
        control_effort_integral_vs=float(np.nansum(np.abs(run.command)) * dt),
        hit_end_stop=_hit_end_stop(run.position[after if onset is not None else steady], run.stroke),
        estimate_error_max_after_fault_m=float(np.max(est_err_after)) if est_err_after.size else math.nan,
    )
