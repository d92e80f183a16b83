"""Run metrics from aligned time series (ROS-free): tracking, detection, control effort.

All inputs are per-sample arrays on one time grid (s, m, V); `fault_onset` is the first time the injected
sensor fault is non-zero (None for fault-free runs). Errors are against the TRUE position: that is what the
load sees, whatever the sensor says.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

SENSORS: tuple[str, ...] = ("position", "p1", "p_head", "p_rod")  # isolation columns, eha_plant_sim.sensors order
ISOLATION_GRACE_S = 0.1  # s: an isolation this soon after a fault window ended still belongs to that fault
FaultWindow = tuple[str, float, float]  # (sensor, start s, end s) of one injected fault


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
    isolated: BoolArray | None = None  # (n, 4) sensors isolated by the observer [position, P1, Ph, Pr]
    fault_windows: tuple[FaultWindow, ...] = ()  # every injected fault (sensor, start, end), from the plant's faults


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
    isolated_sensor: str | None = None  # first sensor isolated, None if none
    isolation_delay_s: float = math.nan  # first isolation of the first faulty sensor - its fault's start
    wrong_isolations: int = 0  # isolations of a sensor that had no fault then

    def as_dict(self) -> dict[str, float | int | bool | str | None]:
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
    iso = isolation_figures(t, run.isolated, run.fault_windows)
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
        isolated_sensor=iso.isolated_sensor,
        isolation_delay_s=iso.isolation_delay_s,
        wrong_isolations=iso.wrong_isolations,
    )


def fault_windows_from_params(plant_values: Mapping[str, Any]) -> tuple[FaultWindow, ...]:
    """(sensor, start, end) of every fault of a plant_sim parameter mapping (`faults.*`); () without faults."""
    from eha_plant_sim.faults import specs_from_params

    return tuple((f.sensor, f.start, f.end) for f in specs_from_params(plant_values))


@dataclass(frozen=True)
class IsolationFigures:
    """`isolated_sensor`, `isolation_delay_s` and `wrong_isolations` of a run (RunMetrics)."""

    isolated_sensor: str | None
    isolation_delay_s: float
    wrong_isolations: int


def isolation_figures(
    t: FloatArray, isolated: BoolArray | None, windows: Sequence[FaultWindow], grace_s: float = ISOLATION_GRACE_S
) -> IsolationFigures:
    """Isolation figures from the per-sample isolation matrix (n, 4) and the injected fault windows.

    An isolation event is a rising edge of a sensor's column (set at the first sample counts). It is right
    when a fault of that sensor is active then (start <= t < end + grace_s), wrong otherwise. The delay is
    that of the earliest fault: its sensor's first isolation event (rising edge) at or after its start, minus
    the start. A sensor already isolated when its fault starts (wrongly, before it) has no delay (NaN): a latch
    set by something else is no detection of the fault.
    """
    if isolated is None or isolated.size == 0:
        return IsolationFigures(None, math.nan, 0)
    iso = np.asarray(isolated, dtype=bool)
    prev = np.vstack([np.zeros((1, iso.shape[1]), dtype=bool), iso[:-1]])
    rise = iso & ~prev
    first_t = math.inf
    first_sensor: str | None = None
    wrong = 0
    for c in range(iso.shape[1]):
        name = SENSORS[c]
        edges = np.flatnonzero(rise[:, c])
        if edges.size and t[edges[0]] < first_t:
            first_t, first_sensor = float(t[edges[0]]), name
        for e in edges:
            te = float(t[e])
            if not any(s == name and start <= te < end + grace_s for s, start, end in windows):
                wrong += 1
    delay = math.nan
    if windows:
        sensor, start, _end = min(windows, key=lambda w: w[1])
        c = SENSORS.index(sensor)
        hits = np.flatnonzero(rise[:, c] & (t >= start))
        if hits.size:
            delay = float(t[hits[0]] - start)
    return IsolationFigures(first_sensor, delay, wrong)
