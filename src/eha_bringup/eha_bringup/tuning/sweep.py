"""Offline FDI tuning (ROS-free): replay recordings through the observer core, sweep the detector, recommend kappa.

The seed chose kappa by trial and error on the rig (Section 5.1.3): run without a fault, see |d^s| stay
under 0.03 m, set kappa = 0.03 m. This module does the same from recordings, with numbers:

1. Replay (`replay`): the EKBUIO core (eha_observer.ekbuio) over a recording's samples and commands, in
   the order the observer node processes them (initialise each segment from the recording itself
   (`segment_start`: the configured start-up only where the recording starts at the plant's start),
   predict with the command of k-1 after the plant's command guard, update with the samples of k; a
   failure resets and re-initialises from the same sample, eha_observer.supervisor). Same code, same
   float64 inputs: the node driven by `eha play` of the bag gives the same d^s. Only a change of Q_c^a or
   R_k (q_scale, r_scale) needs a new replay.
2. Labels (`label_recording`): fault episodes and fault-free samples, from the ground truth
   (/eha/truth/state 'sensor_fault' != 0, NaN = dropped reading, both faulty) or from time windows the user
   marks. Samples in the start-up calibration (d^s pinned at 0) and within `settle` s after a fault ends
   are neither: they are not evidence of anything.
3. Evaluation (`DetectorEvaluator`) of a detector rule on one d^s series for many thresholds at once.
   With the seed's rule and persistence N (no hysteresis, no latch) the flag is w_k > kappa with
   w_k = min(|d^s_{k-N+1..k}|), so every figure is a count over sorted arrays, answered for m thresholds
   by binary search: O((n + m) log n), independent of m in practice. Other rules run the detector's
   compiled state machine per threshold (eha_observer.detector.detect).

   false alarms   rising edges of the flag inside fault-free samples (a flag already up where a fault-free
                  stretch starts counts once), per recording and per hour of fault-free evidence
   detection      first flag in [onset, end + settle) of each fault; delay = first flag - onset
   missed         faults never flagged; `missed_ge_2kappa`: those whose peak |fault| >= 2 kappa
   bound          max w_k over the fault-free evidence (N = 1: max |d^s|): kappa above it gives no
                  false alarm on the evidence
4. Recommendation (`recommend`):
   seed rule      kappa = bound (1 + margin)
   target rate    the smallest kappa whose false-alarm rate is <= the target (alarms per hour):
                  observed when the evidence is long enough to see >= 5 alarms at the target rate,
                  otherwise extrapolated from the tail of the alarm-rate curve with Rice's formula for a
                  Gaussian process, rate(kappa) = nu0 exp(-kappa^2 / (2 sigma^2)) (a straight line of
                  log rate against kappa^2, weighted least squares over the thresholds with >= 3 alarms);
                  `hours_to_demonstrate` = 3 / target is the fault-free time without an alarm that
                  shows rate <= target at 95 % confidence (Poisson, zero events).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from eha_bringup.bag.reader import SENSOR_TOPICS, Recording
from eha_common.errors import EhaError
from eha_observer import adaptation
from eha_observer.adaptation import FACTOR_NAMES, AdaptationConfig, AdaptState
from eha_observer.config import DetectorConfig, ObserverConfig
from eha_observer.detector import detect
from eha_observer.ekbuio import Ekbuio, Estimate
from eha_observer.errors import ObserverError
from eha_observer.isolation import IsolationConfig
from eha_observer.uio import DS as DS_IDX
from eha_observer.uio import XP as XP_IDX
from eha_observer.uio import V as V_IDX
from eha_plant_sim.config import PlantParams

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

SECONDS_PER_HOUR = 3600.0
MIN_OBSERVED_ALARMS = 5.0  # expected alarms at the target rate needed to read it off the data
MIN_FIT_COUNT = 3  # thresholds with fewer alarms do not enter the rate fit
RATE_GRID = 200  # thresholds of the alarm-rate curve
POISSON_ZERO_95 = -math.log(0.05)  # 2.996: zero events in T => rate < 3/T at 95 %
CHUNK = 8192  # samples per replay call (progress granularity)


class TuningError(EhaError):
    """The tuning cannot be done as asked (no evidence, bad grid, bad windows); the message says why."""


# ---- replay ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StreamStart:
    """Where a segment's replay initialised: sample k (t s since the recording's first sample, its stamp) and
    how (`segment_start`: 'config' or 'recording'); position = the reading x_p started from (recording);
    aligned_k = the sample at which a start from the recording took the live observer's published state
    (`align_to_live_observer`), None when the recording has none there."""

    k: int
    rule: str
    t: float
    stamp_ns: int
    position: float
    aligned_k: int | None = None
    aligned_t: float | None = None  # s since the recording's first sample, of aligned_k
    aligned_factors: dict[str, float] = field(default_factory=dict)  # online-estimate factors taken there


@dataclass(frozen=True)
class Replay:
    """One observer pass over a recording; arrays (n,) aligned with the recording.

    streams: [start, stop) sample ranges of one uninterrupted observer run each (a new one starts at a
    segment start or after a failure re-initialised the observer); the detector restarts with each.
    """

    d: FloatArray  # d^s, m; NaN where not processed
    position: FloatArray  # estimated position, m; NaN where not processed
    processed: BoolArray
    calibrating: BoolArray
    streams: tuple[tuple[int, int], ...]
    failures: tuple[str, ...] = ()
    starts: tuple[StreamStart, ...] = ()  # per segment: where and how the observer started
    isolated: BoolArray | None = None  # (n, 4) sensors the bank isolated; None: replayed without the bank

    @property
    def evaluable(self) -> BoolArray:
        """Samples whose d^s is an estimate (processed, not in the start-up calibration)."""
        out: BoolArray = self.processed & ~self.calibrating
        return out


def scaled_config(config: ObserverConfig, q_scale: float, r_scale: float) -> ObserverConfig:
    """`config` with every Q_c^a entry times q_scale and every R_k variance times r_scale."""
    if not (math.isfinite(q_scale) and q_scale >= 0.0 and math.isfinite(r_scale) and r_scale > 0.0):
        raise TuningError(f"noise scale factors must be finite, q_scale >= 0 and r_scale > 0; got {q_scale}, {r_scale}")
    q = tuple(q_scale * v for v in config.process_noise)
    r = tuple(r_scale * v for v in config.measurement_noise)
    return config.replace(process_noise=q, measurement_noise=r)


def guarded_u_prev(rec: Recording, limit: float, policy: str = "clamp") -> FloatArray:
    """u_prev as the observer node applies it: commands through the plant's guard (eha_common.command_guard).

    Beyond +-limit a command is clamped (policy 'clamp') or rejected (policy 'reject': the last accepted
    one is held, like a missing one); u_prev[k] is the last accepted command at or before t_{k-1} in the
    segment (0 V before the first). Equal to `rec.u_prev` when every command is within the limit.
    """
    if policy not in ("clamp", "reject"):
        raise TuningError(f"command policy must be 'clamp' or 'reject', got {policy!r}")
    c = rec.command
    if not np.any(np.abs(c[np.isfinite(c)]) > limit):
        return rec.u_prev
    v = np.clip(c, -limit, limit) if policy == "clamp" else np.where(np.abs(c) <= limit, c, np.nan)
    out = np.zeros(rec.n)
    for seg in rec.segments:
        s = v[seg.start : seg.stop]
        idx = np.maximum.accumulate(np.where(np.isfinite(s), np.arange(seg.n), -1))
        held = np.where(idx >= 0, s[np.maximum(idx, 0)], 0.0)
        out[seg.start + 1 : seg.stop] = held[:-1]
    return out


class _DivergedError(Exception):
    """A batch chunk produced a covariance the node's `step` would reject (CovarianceError)."""


def _trace_weights(obs: Ekbuio) -> FloatArray:
    """w with normalized_trace(P) = diag(P) . w (the observer's divergence measure is linear in diag P)."""
    return np.array([obs.normalized_trace(np.diag(np.eye(6)[i])) for i in range(6)])


INITIAL_RULES = ("auto", "config", "recording")
"""How a replay initialises each segment (`segment_start`; `eha tune --initial`)."""


def segment_start(rec: Recording, start: int, rule: str = "auto") -> str:
    """'config' or 'recording': how the observer starts the segment beginning at sample `start`.

    config     the observer's configured start-up (`initial.position_source`: the known rest position
               `initial.position` as a prior, or the first reading), as the live node starts with the plant;
    recording  from the recording itself: x_p = the first usable position *reading* (the sensor, what a rig
               has; never the truth topic), the pressures from their readings, v = 0 with std
               `initial.velocity_std` (the pressures' dynamics pin the velocity within a few samples),
               d^s = 0; the start-up calibration then runs from there. It assumes the first samples are
               healthy: a fault already present then is absorbed into the position (an additive offset is
               a piston that started elsewhere); for a recording known to start at the rest position,
               `config` (the prior) makes such a fault detectable.
    auto       config where the segment starts at the plant's start, i.e. its first sample is stamped 0
               (lockstep sim time starts at 0 with the piston at rest: an `eha run` bag, bit for bit the
               live observer's start); recording otherwise (a recording started on a running graph is in
               mid-motion; wall-clock stamps never tell where the piston was). The observer node applies the
               same stamp-0 rule to a stream restart (observer_node `mid_run`).
    """
    if rule not in INITIAL_RULES:
        raise TuningError(f"initial-state rule must be one of {', '.join(INITIAL_RULES)}; got {rule!r}")
    if rule != "auto":
        return rule
    return "config" if int(rec.stamp_ns[start]) == 0 else "recording"


@dataclass(frozen=True)
class Diagnosis:
    """The parts of the observer node around the EKBUIO that change its d^s (config/observer.yaml):
    the isolation bank (an isolated pressure row leaves the main observer; its statistics pause the
    estimate) and the online parameter estimate (it rewrites the model the observer predicts with). The
    detector's settings act on the flag and the bank's position row only, never on d^s."""

    isolation: IsolationConfig
    adaptation: AdaptationConfig
    detector: DetectorConfig

    @property
    def acts(self) -> bool:
        """The bank or the estimate runs: d^s is the whole stack's, not the bare EKBUIO's."""
        return bool(self.isolation.enabled or self.adaptation.active)

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> Diagnosis:
        return cls(
            IsolationConfig.from_params(values),
            AdaptationConfig.from_params(values),
            DetectorConfig.from_params(values),
        )


def replay(
    rec: Recording,
    config: ObserverConfig,
    plant: PlantParams,
    progress: Callable[[int], None] | None = None,
    command_policy: str = "clamp",
    initial: str = "auto",
    diagnosis: Diagnosis | None = None,
) -> Replay:
    """Run the observer over `rec` as the observer node does (module docstring, step 1).

    Per segment (a stream the node sees without a restart): initialise as `segment_start(rec, seg.start,
    initial)` says, at the first sample where that succeeds (from the recording: the first whose position
    reading is usable), then chunk by chunk. With a `diagnosis` whose bank or online estimate runs
    (`Diagnosis.acts`, the node's defaults) that is the compiled twin of the node's whole stack,
    IsolatingObserver (`_replay_stack`); otherwise the compiled batch `Ekbuio.run`, where a chunk that fails,
    or whose covariance the node's `step` would reject as diverged, is redone sample by sample. Either way
    the node's rule (eha_observer.supervisor) holds: on an ObserverError the filter and the detector reset
    and re-initialise from the same sample's measurements (a new stream). Commands pass the plant's guard
    (`guarded_u_prev`).
    """
    if diagnosis is not None and diagnosis.acts:
        return _replay_stack(rec, config, plant, diagnosis, progress, command_policy, initial)
    n = rec.n
    d = np.full(n, np.nan)
    pos = np.full(n, np.nan)
    processed = np.zeros(n, dtype=np.bool_)
    calibrating = np.zeros(n, dtype=np.bool_)
    streams: list[tuple[int, int]] = []
    failures: list[str] = []
    starts: list[StreamStart] = []
    u_prev = guarded_u_prev(rec, plant.command_limit, command_policy)
    y, valid = rec.y, rec.valid

    def put(k: int, e: Estimate) -> None:
        d[k], pos[k], processed[k], calibrating[k] = e.sensor_fault, e.position, True, e.calibrating

    live = _live_observer_state(rec)
    for seg in rec.segments:
        obs = Ekbuio(config, plant)
        rule = segment_start(rec, seg.start, initial)
        if rule == "recording":
            obs.reset(from_sensor=True)  # x_p from the first usable reading, not the configured rest position
        weights = _trace_weights(obs)
        start: int | None = None  # first sample of the current stream
        align: int | None = None  # sample at which to take the live observer's state (start from the recording)
        i = seg.start
        while i < seg.stop:
            if not obs.initialized:  # the node tries every sample until the position reading is usable
                try:
                    put(i, obs.step(y[i], valid[i], float(u_prev[i])))
                    start = i
                    starts.append(StreamStart(i, rule, float(rec.t[i]), int(rec.stamp_ns[i]), float(y[i, 0])))
                    if rule == "recording" and live is not None:
                        align = _first_live_sample(live, i + config.calibration_steps, seg.stop)
                except ObserverError:
                    pass  # no usable position on this sample: not processed (the node's init_skipped)
                i += 1
                if progress is not None:
                    progress(1)
                continue
            j = min(i + CHUNK, seg.stop)
            if align is not None and i <= align < j:
                j = align + 1  # the chunk ends at the alignment sample
            snapshot = copy.deepcopy(obs)
            try:
                res = obs.run(y[i:j], u_prev[i:j], valid[i:j])
                cov = res.covariance
                trace = np.einsum("kii->ki", cov) @ weights
                if not (np.all(trace <= config.max_covariance_trace) and np.isfinite(cov).all()):
                    raise _DivergedError
            except (ObserverError, _DivergedError):
                obs = snapshot
                for k in range(i, j):
                    was = obs.initialized
                    try:
                        put(k, obs.step(y[k], valid[k], float(u_prev[k])))
                        if not was:
                            start = k
                        continue
                    except ObserverError as exc:
                        if not obs.initialized:
                            continue
                        failures.append(f"{rec.name}: observer failed at t = {rec.t[k]:.3f} s ({exc}); re-initialised")
                        if start is not None:
                            streams.append((start, k))
                        start = None
                        obs.reset(from_sensor=True)  # as SupervisedObserver: mid-run, not at the start position
                    try:  # re-initialise from this sample's measurements (SupervisedObserver)
                        put(k, obs.step(y[k], valid[k], float(u_prev[k])))
                        start = k
                    except ObserverError:
                        pass
            else:
                d[i:j] = res.sensor_fault
                pos[i:j] = res.state[:, 1]
                processed[i:j] = True
                calibrating[i:j] = res.calibrating
            if align is not None and j == align + 1:
                if live is not None and processed[align] and obs.initialized:
                    d[align], pos[align] = align_to_live_observer(obs, live, align)
                    starts[-1] = replace(starts[-1], aligned_k=align, aligned_t=float(rec.t[align]))
                align = None
            if progress is not None:
                progress(j - i)
            i = j
        if start is not None:
            streams.append((start, seg.stop))
    return Replay(d, pos, processed, calibrating, tuple(streams), tuple(failures), tuple(starts))


def _replay_stack(
    rec: Recording,
    config: ObserverConfig,
    plant: PlantParams,
    diagnosis: Diagnosis,
    progress: Callable[[int], None] | None,
    command_policy: str,
    initial: str,
) -> Replay:
    """`replay` through the node's whole stack: IsolatingObserver (EKBUIO + detector, online estimate,
    isolation bank) over the recording, by its compiled twin (eha_bringup.scenario.fused_kernels.fdi_step,
    proven equal to the Python stack bit for bit by test_tune_core.py)."""
    from eha_bringup.scenario import fused_kernels as fk
    from eha_bringup.scenario.fused import pack_fdi
    from eha_observer.isolation import make_adapter

    n = rec.n
    est = np.full((n, fk.NXA), np.nan)
    processed = np.zeros(n, dtype=np.bool_)
    calibrating = np.zeros(n, dtype=np.bool_)
    event = np.zeros(n, dtype=np.int64)
    isolated = np.zeros((n, fk.NY), dtype=np.bool_)
    streams: list[tuple[int, int]] = []
    failures: list[str] = []
    starts: list[StreamStart] = []
    u_prev = np.ascontiguousarray(guarded_u_prev(rec, plant.command_limit, command_policy), dtype=np.float64)
    y = np.ascontiguousarray(rec.y, dtype=np.float64)
    valid = np.ascontiguousarray(rec.valid, dtype=np.bool_)
    live = _live_observer_state(rec)
    for seg in rec.segments:
        obs = Ekbuio(config, plant)  # a fresh node per segment: filter, bank and estimate start anew
        adapter = make_adapter(diagnosis.adaptation, obs)
        adapter_names = adapter.names if adapter is not None else ()
        fdi = pack_fdi(obs, diagnosis.detector, diagnosis.isolation, adapter)
        fs = fk.fdi_state(fdi.p_obs.size)
        obs_s = cast(IntArray, fs[fk.FS_OBS])
        rule = segment_start(rec, seg.start, initial)
        if rule == "recording":
            obs_s[fk.OS_FROM_SENSOR] = 1  # x_p from the first usable reading, not the configured rest position
        start: int | None = None
        align: int | None = None
        i = seg.start
        while i < seg.stop:
            j = min(i + CHUNK, seg.stop)
            if align is not None and i <= align < j:
                j = align + 1  # the chunk ends at the alignment sample
            stop = fk.fdi_replay_kernel(
                i,
                j,
                y,
                valid,
                u_prev,
                fdi.constants(),
                fdi.ad_on,
                fdi.ad_freeze,
                fdi.ad_state,
                fs,
                est,
                processed,
                calibrating,
                event,
                isolated,
            )
            for k in (np.flatnonzero(event[i:stop]) + i).tolist():
                ev = int(event[k])
                if ev == fk.EV_START:
                    start = k
                    starts.append(StreamStart(k, rule, float(rec.t[k]), int(rec.stamp_ns[k]), float(y[k, 0])))
                    if rule == "recording" and live is not None:
                        align = _first_live_sample(live, k + config.calibration_steps, seg.stop)
                    continue
                failures.append(
                    f"{rec.name}: observer failed at t = {rec.t[k]:.3f} s (prediction or update failed, or the "
                    "covariance diverged); " + ("re-initialised" if ev == fk.EV_RESTART else "not re-initialised")
                )
                if start is not None:
                    streams.append((start, k))
                start = k if ev == fk.EV_RESTART else None
            if align is not None and stop == align + 1:
                if live is not None and processed[align] and obs_s[fk.OS_INIT] != 0:
                    X = cast(FloatArray, fs[fk.FS_X])
                    take_live_state(X, live, align)
                    est[align] = X
                    taken: dict[str, float] = {}
                    if fdi.ad_on:  # and the live estimate's factors: the model the live observer predicted with
                        taken = take_live_factors(fdi.ad_state, adapter_names, live, align, fdi.p_obs)
                    starts[-1] = replace(
                        starts[-1], aligned_k=align, aligned_t=float(rec.t[align]), aligned_factors=taken
                    )
                align = None
            if progress is not None:
                progress(stop - i)
            i = stop
        if start is not None:
            streams.append((start, seg.stop))
    d = est[:, DS_IDX].copy()
    pos = est[:, XP_IDX].copy()
    return Replay(d, pos, processed, calibrating, tuple(streams), tuple(failures), tuple(starts), isolated)


@dataclass(frozen=True)
class LiveObserverState:
    """The live observer's published estimate in a recording, (n,) each, NaN where not recorded:
    position x_p [m] and velocity v [m/s] (/eha/observer/estimate), d^s [m] (/eha/observer/sensor_fault)."""

    position: FloatArray
    velocity: FloatArray
    sensor_fault: FloatArray
    factors: FloatArray | None = None  # (n, 4) online-estimate factors by FACTOR_NAMES (model_parameters)
    factor_std: FloatArray | None = None  # (n, 4) their std


def _live_observer_state(rec: Recording) -> LiveObserverState | None:
    """The recording's live observer estimate, or None when it holds no position estimate or no d^s."""
    if rec.recorded_estimate is None or rec.recorded_fault_estimate is None:
        return None
    velocity = rec.recorded_velocity if rec.recorded_velocity is not None else np.full(rec.n, np.nan)
    return LiveObserverState(
        rec.recorded_estimate, velocity, rec.recorded_fault_estimate, rec.recorded_factors, rec.recorded_factor_std
    )


def take_live_factors(
    state: AdaptState, names: tuple[str, ...], live: LiveObserverState, k: int, p: FloatArray
) -> dict[str, float]:
    """The online estimate's factors (theta, its covariance diag(std^2)) replaced by the live observer's last
    published ones at or before sample k (/eha/observer/model_parameters, published at the diagnostics
    period), and p (the observer's parameter vector) rewritten with them; the sensitivities restart (Psi = 0:
    not published). Returns what was taken, by factor name ({} when the recording holds none)."""
    if live.factors is None or live.factor_std is None or not names:
        return {}
    cols = [FACTOR_NAMES.index(n) for n in names]
    have = np.isfinite(live.factors[: k + 1, cols]).all(axis=1) & np.isfinite(live.factor_std[: k + 1, cols]).all(
        axis=1
    )
    idx = np.flatnonzero(have)
    if not idx.size:
        return {}
    j = int(idx[-1])
    theta, Pt = state[0], state[1]
    theta[:] = live.factors[j, cols]
    Pt[:, :] = np.diag(live.factor_std[j, cols] ** 2)
    adaptation.reset_sensitivity(state)
    adaptation.apply_factors(theta, state[5], state[6], p)
    return dict(zip(names, (float(v) for v in theta), strict=True))


def _first_live_sample(live: LiveObserverState, lo: int, hi: int) -> int | None:
    """First sample in [lo, hi) with a finite live position estimate and d^s (None if there is none)."""
    ok = np.isfinite(live.position[lo:hi]) & np.isfinite(live.sensor_fault[lo:hi])
    idx = np.flatnonzero(ok)
    return lo + int(idx[0]) if idx.size else None


def align_to_live_observer(obs: Ekbuio, live: LiveObserverState, k: int) -> tuple[float, float]:
    """Replace x_p, d^s (and v where recorded) of the replay's X_{k|k} by the live observer's (d^s, x_p).

    Why: a replay started from the recording knows the position only from its start-up calibration's
    average of noisy readings (0.34 mm std for 2 s at 15 mm noise), which shifts d^s, the no-fault bound
    and so the recommended kappa by as much, differently for every recording start. The live observer
    that ran with the recording started from the known rest position and holds the absolute reference:
    once the replay's own calibration is over (its covariance has the post-calibration shape), taking
    the live x_p and d^s continues the live observer's d^s instead of opening a second, offset one.
    The pressures stay the replay's (their readings pin them within a sample period), and so does the
    covariance (not published).
    """
    X, Ps = obs.scaled_state()
    take_live_state(X, live, k)
    obs.load_state(X, Ps)
    return float(X[DS_IDX]), float(X[XP_IDX])


def take_live_state(X: FloatArray, live: LiveObserverState, k: int) -> None:
    """X (6,) SI with x_p, d^s (and v where recorded) replaced by the live observer's of sample k, in place."""
    X[XP_IDX], X[DS_IDX] = live.position[k], live.sensor_fault[k]
    if math.isfinite(float(live.velocity[k])):
        X[V_IDX] = live.velocity[k]


# ---- labels ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Window:
    """[start, end) in s since the recording's first sample."""

    start: float
    end: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start) and self.end > self.start):
            raise TuningError(f"time window [{self.start}, {self.end}) s: need a finite start before the end")


@dataclass(frozen=True)
class LabelSpec:
    """User labels of one recording; None = not given (then the ground truth labels it, if recorded)."""

    fault_free: tuple[Window, ...] | None = None
    faults: tuple[Window, ...] | None = None


@dataclass(frozen=True)
class FaultEpisode:
    """One fault: samples [start, stop) of the recording; detection counts flags in [start, detect_stop)."""

    start: int
    stop: int
    detect_stop: int
    onset_s: float
    end_s: float
    magnitude: float  # m, peak |injected fault|; NaN when unknown (user window, dropped readings)
    source: str  # 'truth' | 'window'


@dataclass(frozen=True)
class Labels:
    fault_free: BoolArray  # (n,) evaluated fault-free samples
    episodes: tuple[FaultEpisode, ...]
    source: str  # 'truth' | 'windows' | 'none'
    fault_free_s: float
    note: str = ""


def _window_mask(t: FloatArray, windows: Iterable[Window]) -> BoolArray:
    m = np.zeros(t.shape, dtype=np.bool_)
    for w in windows:
        m |= (t >= w.start) & (t < w.end)
    return m


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    if mask.size == 0:
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def label_recording(
    rec: Recording,
    rep: Replay,
    spec: LabelSpec | None = None,
    settle_s: float = 0.5,
    merge_gap_s: float = 0.1,
    latch: bool = False,
) -> Labels:
    """Fault episodes and fault-free samples of one recording (module docstring, step 2)."""
    spec = spec or LabelSpec()
    dt = rec.sample_period
    n = rec.n
    settle = round(settle_s / dt)
    evaluable = rep.evaluable
    note = ""
    if spec.fault_free is not None or spec.faults is not None:
        source = "windows"
        active = _window_mask(rec.t, spec.faults or ())
        known = np.ones(n, dtype=np.bool_) if spec.fault_free is None else _window_mask(rec.t, spec.fault_free) | active
        fault_value: FloatArray | None = None
        if rec.has_truth:
            note = "user windows given: the recorded ground truth is not used for labels"
    elif rec.truth_fault is not None and rec.truth_known is not None:
        source = "truth"
        f = rec.truth_fault
        active = rec.truth_known & ((f != 0.0) | np.isnan(f))
        known = rec.truth_known.copy()
        fault_value = f
    else:
        return Labels(np.zeros(n, dtype=np.bool_), (), "none", 0.0, "no ground truth and no windows marked")
    # Episodes: runs of active samples per stream, merged over short gaps.
    gap = round(merge_gap_s / dt)
    episodes: list[FaultEpisode] = []
    excluded = np.zeros(n, dtype=np.bool_)
    for a0, b0 in rep.streams:
        runs = [(a + a0, b + a0) for a, b in _runs(active[a0:b0])]
        merged: list[list[int]] = []
        for a, b in runs:
            if merged and a - merged[-1][1] < gap:
                merged[-1][1] = b
            else:
                merged.append([a, b])
        for a, b in merged:
            e = min(b + settle, b0)
            if fault_value is not None:
                seg = np.abs(fault_value[a:b])
                mag = float(np.nanmax(seg)) if np.isfinite(seg).any() else math.nan
            else:
                mag = math.nan
            kind = "truth" if source == "truth" else "window"
            episodes.append(FaultEpisode(a, b, e, float(rec.t[a]), float(rec.t[b - 1] + dt), mag, kind))
            excluded[a:e] = True
        if latch and merged:
            excluded[merged[0][0] : b0] = True  # a latched flag stays up after the first fault
    ff = evaluable & known & ~active & ~excluded
    # Faults that start before the observer produces estimates are not evidence of detection.
    episodes = [ep for ep in episodes if evaluable[ep.start : ep.detect_stop].any()]
    return Labels(ff, tuple(episodes), source, float(ff.sum()) * dt, note)


# ---- evaluation ------------------------------------------------------------------------------------


def window_min(a: FloatArray, n: int) -> FloatArray:
    """w_i = min(a_{i-n+1..i}), -inf for i < n-1 (persistence n: n consecutive samples above kappa)."""
    if n == 1:
        return a.copy()
    w = np.full(a.shape, -np.inf)
    if a.size >= n:
        w[n - 1 :] = np.lib.stride_tricks.sliding_window_view(a, n).min(axis=1)
    return w


@dataclass(frozen=True)
class Figures:
    """Detector figures of one recording for m thresholds (arrays (m,), delays (m, faults) in samples)."""

    kappa: FloatArray
    false_alarms: IntArray
    flagged_ff: IntArray  # flagged fault-free samples
    first_flag: IntArray  # (m, n_faults) samples from onset to the first flag, -1 = missed


class DetectorEvaluator:
    """One recording's d^s series under one detector rule, evaluated for any thresholds (module docstring)."""

    def __init__(self, rep: Replay, labels: Labels, detector: DetectorConfig) -> None:
        self.labels = labels
        self.detector = detector
        self.fast = detector.release_ratio == 1.0 and detector.release_persistence == 1 and not detector.latch
        n = rep.d.shape[0]
        mag = np.abs(rep.d)
        mag = np.where(np.isfinite(mag), mag, np.inf)  # a broken estimate counts as above every threshold
        self._streams = rep.streams
        self._mag = mag
        ff = labels.fault_free
        w = np.full(n, -np.inf)
        if self.fast:
            for a, b in rep.streams:
                w[a:b] = window_min(mag[a:b], detector.persistence)
        self._w = w
        # Predecessor inside the same fault-free stretch and stream (for edge counting).
        prev_ok = np.zeros(n, dtype=np.bool_)
        prev_ok[1:] = ff[1:] & ff[:-1]
        for a, _ in rep.streams:
            prev_ok[a] = False
        self._ff = ff
        self._prev_ok = prev_ok
        self.ff_samples = int(ff.sum())
        wf = w[ff]
        self.bound = float(wf.max()) if self.fast and wf.size else math.nan
        if not self.fast and ff.any():
            # The flag rises once w > kappa whatever the release rule: the bound is the same max.
            w2 = np.full(n, -np.inf)
            for a, b in rep.streams:
                w2[a:b] = window_min(mag[a:b], detector.persistence)
            self.bound = float(w2[ff].max())
        if self.fast:
            self._ff_sorted = np.sort(wf)
            lo = np.where(prev_ok, np.concatenate([[-np.inf], w[:-1]]), -np.inf)[ff]
            up = lo < wf
            self._lo = np.sort(lo[up])
            self._hi = np.sort(wf[up])
            self._pm = [np.maximum.accumulate(w[ep.start : ep.detect_stop]) for ep in labels.episodes]

    def ff_magnitudes(self) -> FloatArray:
        """|d^s| over the fault-free samples (for quantiles), m."""
        out: FloatArray = self._mag[self._ff]
        return out

    def evaluate(self, kappas: npt.ArrayLike) -> Figures:
        k = np.asarray(kappas, dtype=np.float64).ravel()
        if k.size == 0 or not np.all(np.isfinite(k) & (k > 0.0)):
            raise TuningError("thresholds must be a non-empty list of finite values > 0 m")
        if self.fast:
            return self._evaluate_fast(k)
        return self._evaluate_flags(k)

    def _evaluate_fast(self, k: FloatArray) -> Figures:
        flagged = (self._ff_sorted.size - np.searchsorted(self._ff_sorted, k, side="right")).astype(np.int64)
        alarms = (np.searchsorted(self._lo, k, side="right") - np.searchsorted(self._hi, k, side="right")).astype(
            np.int64
        )
        first = np.full((k.size, len(self._pm)), -1, dtype=np.int64)
        for j, pm in enumerate(self._pm):
            idx = np.searchsorted(pm, k, side="right")
            first[:, j] = np.where(idx < pm.size, idx, -1)
        return Figures(k, alarms, flagged, first)

    def _evaluate_flags(self, k: FloatArray) -> Figures:
        m = k.size
        alarms = np.zeros(m, dtype=np.int64)
        flagged = np.zeros(m, dtype=np.int64)
        first = np.full((m, len(self.labels.episodes)), -1, dtype=np.int64)
        n = self._mag.size
        for i, kappa in enumerate(k):
            flags = np.zeros(n, dtype=np.bool_)
            cfg = self.detector.replace(kappa=float(kappa))
            for a, b in self._streams:
                flags[a:b] = detect(self._mag[a:b], cfg)
            prev = np.concatenate([[False], flags[:-1]])
            alarms[i] = int(np.count_nonzero(self._ff & flags & ~(self._prev_ok & prev)))
            flagged[i] = int(np.count_nonzero(self._ff & flags))
            for j, ep in enumerate(self.labels.episodes):
                idx = np.flatnonzero(flags[ep.start : ep.detect_stop])
                first[i, j] = int(idx[0]) if idx.size else -1
        return Figures(k, alarms, flagged, first)


# ---- sweep and recommendation ----------------------------------------------------------------------


@dataclass(frozen=True)
class Setting:
    """One point of the noise / persistence grid."""

    q_scale: float = 1.0
    r_scale: float = 1.0
    persistence: int = 1

    @property
    def label(self) -> str:
        return f"q{self.q_scale:g}_r{self.r_scale:g}_N{self.persistence}"


@dataclass(frozen=True)
class Grid:
    """What to sweep. kappas None = automatic: 50 values log-spaced over [bound/4, 4 bound] of the first setting."""

    kappas: tuple[float, ...] | None = None
    persistence: tuple[int, ...] = (1,)
    q_scales: tuple[float, ...] = (1.0,)
    r_scales: tuple[float, ...] = (1.0,)
    auto_count: int = 50

    def __post_init__(self) -> None:
        if self.kappas is not None and (not self.kappas or not all(math.isfinite(k) and k > 0 for k in self.kappas)):
            raise TuningError(f"kappa values must be finite and > 0 m, got {list(self.kappas)}")
        if not self.persistence or not all(isinstance(p, int) and p >= 1 for p in self.persistence):
            raise TuningError(f"persistence values must be integers >= 1 (samples), got {list(self.persistence)}")
        for name in ("q_scales", "r_scales"):
            vals = getattr(self, name)
            if not vals or not all(math.isfinite(v) and v > 0 for v in vals):
                raise TuningError(f"{name.replace('_', ' ')} must be finite values > 0, got {list(vals)}")
        if self.auto_count < 2:
            raise TuningError(f"the automatic kappa grid needs >= 2 values, got {self.auto_count}")

    def noise_settings(self) -> list[tuple[float, float]]:
        return [(q, r) for q in self.q_scales for r in self.r_scales]

    def settings(self) -> list[Setting]:
        return [Setting(q, r, p) for q, r in self.noise_settings() for p in self.persistence]


@dataclass(frozen=True)
class Options:
    margin: float = 0.2  # seed rule: kappa = bound (1 + margin)
    target_rate_per_hour: float | None = None  # false alarms per hour of fault-free operation
    settle_s: float = 0.5
    merge_gap_s: float = 0.1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin) and self.margin >= 0.0):
            raise TuningError(f"margin must be a finite fraction >= 0, got {self.margin}")
        if self.target_rate_per_hour is not None and not (
            math.isfinite(self.target_rate_per_hour) and self.target_rate_per_hour > 0.0
        ):
            raise TuningError(f"target false-alarm rate must be > 0 per hour, got {self.target_rate_per_hour}")
        if not (self.settle_s >= 0.0 and self.merge_gap_s >= 0.0):
            raise TuningError("settle and merge-gap times must be >= 0 s")


@dataclass(frozen=True)
class FaultResult:
    recording: str
    index: int
    onset_s: float
    end_s: float
    magnitude: float
    source: str
    delay_s: float  # NaN if missed


@dataclass(frozen=True)
class Row:
    """Figures of one (setting, kappa) over all recordings."""

    setting: Setting
    kappa: float
    bound: float
    false_alarms: int
    fault_free_s: float
    flagged_ff_fraction: float
    faults: int
    detected: int
    missed_ge_2kappa: int
    delay_median_s: float
    delay_max_s: float
    tags: tuple[str, ...] = ()  # 'seed_rule', 'target_rate', 'configured'
    fault_results: tuple[FaultResult, ...] = ()
    per_recording_false_alarms: dict[str, int] = field(default_factory=dict)

    @property
    def missed(self) -> int:
        return self.faults - self.detected

    @property
    def false_alarms_per_hour(self) -> float:
        return self.false_alarms / (self.fault_free_s / SECONDS_PER_HOUR) if self.fault_free_s > 0 else math.nan

    @property
    def false_alarms_per_hour_upper95(self) -> float:
        """One-sided 95 % Poisson upper limit of the false-alarm rate given the evidence."""
        if self.fault_free_s <= 0:
            return math.nan
        from scipy.stats import chi2

        return float(chi2.ppf(0.95, 2 * (self.false_alarms + 1)) / 2.0) / (self.fault_free_s / SECONDS_PER_HOUR)


@dataclass(frozen=True)
class RateFit:
    """log(rate per hour) = a - b kappa^2 over the tail of the alarm-rate curve (Rice, Gaussian d^s)."""

    a: float
    b: float  # 1/m^2; sigma = 1/sqrt(2 b)
    kappa_lo: float
    kappa_hi: float
    points: int

    def rate(self, kappa: float) -> float:
        return math.exp(self.a - self.b * kappa * kappa)

    def kappa_for(self, rate: float) -> float:
        x = (self.a - math.log(rate)) / self.b
        return math.sqrt(x) if x > 0 else 0.0


@dataclass(frozen=True)
class Recommendation:
    setting: Setting
    bound: float  # m, max over the fault-free evidence (nan without evidence)
    margin: float
    kappa_seed: float  # bound (1 + margin)
    target_rate_per_hour: float | None
    kappa_target: float | None
    target_method: str  # 'observed' | 'extrapolated' | 'unresolved' | 'none'
    fit: RateFit | None
    fault_free_s: float
    hours_to_demonstrate: float | None
    q999: float  # 99.9th percentile of |d^s| over the evidence, m

    @property
    def kappa(self) -> float:
        """The recommended threshold: the target-rate one when a target is given and resolved, else the seed rule."""
        if self.kappa_target is not None and self.target_method in ("observed", "extrapolated"):
            return self.kappa_target
        return self.kappa_seed


@dataclass(frozen=True)
class Evidence:
    recording: str
    duration_s: float
    source: str  # label source
    fault_free_s: float
    faults: int
    note: str = ""


@dataclass(frozen=True)
class ReplayCheck:
    """Offline d^s against the d^s the live observer published into the recording (same parameters assumed)."""

    max_abs_diff: float  # m
    samples: int  # compared (both finite)
    first_diff_t: float | None  # s, first sample differing by more than REPLAY_TOLERANCE
    missing_at_first: tuple[str, ...]  # sensor topics the recording lacks at (or just before) that sample

    @property
    def matches(self) -> bool:
        return self.first_diff_t is None


REPLAY_TOLERANCE = 1e-9  # m


def replay_check(rec: Recording, rep: Replay) -> ReplayCheck | None:
    """Compare the replay with the recorded /eha/observer/sensor_fault (None when the bag has none).

    A difference starting where the recording lacks sensor messages usually means the recorder lost them
    (best effort) while the live observer received them: the bag is not exactly what the node saw.
    """
    if rec.recorded_fault_estimate is None:
        return None
    both = np.isfinite(rec.recorded_fault_estimate) & np.isfinite(rep.d)
    diff = np.where(both, np.abs(rec.recorded_fault_estimate - rep.d), 0.0)
    bad = np.flatnonzero(diff > REPLAY_TOLERANCE)
    if not bad.size:
        return ReplayCheck(float(diff.max()) if both.any() else math.nan, int(both.sum()), None, ())
    k = int(bad[0])
    lost: BoolArray = np.asarray(~rec.valid[max(k - 1, 0) : k + 1].all(axis=0), dtype=np.bool_)
    missing = tuple(t for t, m in zip(SENSOR_TOPICS, lost.tolist(), strict=True) if m)
    return ReplayCheck(float(diff.max()), int(both.sum()), float(rec.t[k]), missing)


@dataclass
class TuneResult:
    grid: Grid
    options: Options
    detector: DetectorConfig
    kappas: FloatArray  # the swept thresholds
    rows: list[Row]
    recommendations: dict[Setting, Recommendation]
    best: Setting
    evidence: list[Evidence]
    replays: dict[tuple[float, float], dict[str, Replay]]
    labels: dict[str, Labels]
    replay_checks: dict[str, ReplayCheck]  # recordings that carry the live observer's d^s
    failures: list[str]
    rate_curves: dict[Setting, tuple[FloatArray, FloatArray]]  # kappa grid, alarms per hour

    def rows_of(self, setting: Setting) -> list[Row]:
        return [r for r in self.rows if r.setting == setting]

    def row(self, setting: Setting, kappa: float) -> Row:
        return min(self.rows_of(setting), key=lambda r: abs(r.kappa - kappa))

    @property
    def recommendation(self) -> Recommendation:
        return self.recommendations[self.best]


def fit_alarm_rate(kappas: FloatArray, alarms: FloatArray, hours: float, tail_from: float) -> RateFit | None:
    """Weighted LS fit of log(alarms / hours) = a - b kappa^2 over kappa >= tail_from with >= 3 alarms."""
    sel = (alarms >= MIN_FIT_COUNT) & (kappas >= tail_from)
    if np.count_nonzero(sel) < 3 or np.unique(alarms[sel]).size < 3 or hours <= 0:
        return None
    x = kappas[sel] ** 2
    y = np.log(alarms[sel] / hours)
    wgt = alarms[sel]  # var(log count) ~ 1 / count
    A = np.stack([np.ones_like(x), -x], axis=1) * np.sqrt(wgt)[:, None]
    coef, *_ = np.linalg.lstsq(A, y * np.sqrt(wgt), rcond=None)
    a, b = float(coef[0]), float(coef[1])
    if not b > 0:
        return None
    return RateFit(a, b, float(kappas[sel].min()), float(kappas[sel].max()), int(sel.sum()))


def _aggregate(
    setting: Setting,
    names: Sequence[str],
    evals: Sequence[DetectorEvaluator],
    figs: Sequence[Figures],
    bound: float,
    dt: Sequence[float],
) -> list[Row]:
    rows = []
    ff_s = sum(e.ff_samples * h for e, h in zip(evals, dt, strict=True))
    ff_n = sum(e.ff_samples for e in evals)
    for i, kappa in enumerate(figs[0].kappa):
        fa = {name: int(f.false_alarms[i]) for name, f in zip(names, figs, strict=True)}
        flagged = sum(int(f.flagged_ff[i]) for f in figs)
        results: list[FaultResult] = []
        for name, e, f, h in zip(names, evals, figs, dt, strict=True):
            for j, ep in enumerate(e.labels.episodes):
                first = int(f.first_flag[i, j])
                delay = first * h if first >= 0 else math.nan
                results.append(FaultResult(name, j, ep.onset_s, ep.end_s, ep.magnitude, ep.source, delay))
        delays = np.array([r.delay_s for r in results if math.isfinite(r.delay_s)])
        rows.append(
            Row(
                setting=setting,
                kappa=float(kappa),
                bound=bound,
                false_alarms=sum(fa.values()),
                fault_free_s=ff_s,
                flagged_ff_fraction=flagged / ff_n if ff_n else math.nan,
                faults=len(results),
                detected=int(delays.size),
                missed_ge_2kappa=sum(
                    1 for r in results if not math.isfinite(r.delay_s) and r.magnitude >= 2.0 * float(kappa)
                ),
                delay_median_s=float(np.median(delays)) if delays.size else math.nan,
                delay_max_s=float(delays.max()) if delays.size else math.nan,
                fault_results=tuple(results),
                per_recording_false_alarms=fa,
            )
        )
    return rows


def recommend(
    setting: Setting,
    evals: Sequence[DetectorEvaluator],
    dt: Sequence[float],
    options: Options,
) -> tuple[Recommendation, tuple[FloatArray, FloatArray]]:
    """Seed-rule and target-rate thresholds of one setting (module docstring, step 4) and its rate curve."""
    with_ff = [(e, h) for e, h in zip(evals, dt, strict=True) if e.ff_samples]
    ff_s = sum(e.ff_samples * h for e, h in with_ff)
    if not with_ff:
        empty = (np.zeros(0), np.zeros(0))
        none = Recommendation(
            setting,
            math.nan,
            options.margin,
            math.nan,
            options.target_rate_per_hour,
            None,
            "none",
            None,
            0.0,
            None,
            math.nan,
        )
        return none, empty
    bound = max(e.bound for e, _ in with_ff)
    mags = np.concatenate([e.ff_magnitudes() for e, _ in with_ff])
    q999 = float(np.quantile(mags, 0.999))
    hours = ff_s / SECONDS_PER_HOUR
    finite = mags[np.isfinite(mags)]
    lo = max(float(np.quantile(finite, 0.5)) if finite.size else bound / 10, bound / 20, 1e-9)
    hi = bound if math.isfinite(bound) and bound > lo else lo * 2
    grid = np.geomspace(lo, hi, RATE_GRID)
    alarms = np.sum([e.evaluate(grid).false_alarms for e, _ in with_ff], axis=0).astype(np.float64)
    curve = (grid, alarms / hours)
    kappa_seed = bound * (1.0 + options.margin)
    target = options.target_rate_per_hour
    tail = float(np.quantile(finite, 0.9)) if finite.size else lo
    fit = fit_alarm_rate(grid, alarms, hours, tail_from=tail)
    k_target: float | None = None
    method = "none"
    needed: float | None = None
    if target is not None:
        needed = POISSON_ZERO_95 / target
        if target * hours >= MIN_OBSERVED_ALARMS:
            method = "observed"
            above = np.flatnonzero(alarms / hours > target)
            # From the last threshold above the target on, the rate stays at or below it (0 at the bound).
            k_target = float(grid[above[-1] + 1]) if above.size and above[-1] + 1 < grid.size else float(grid[0])
        elif fit is not None:
            method = "extrapolated"
            k_target = max(fit.kappa_for(target), 1e-9)
        else:
            method = "unresolved"
            k_target = None
    rec = Recommendation(setting, bound, options.margin, kappa_seed, target, k_target, method, fit, ff_s, needed, q999)
    return rec, curve


def auto_kappas(bound: float, count: int, fallback: float) -> FloatArray:
    """`count` thresholds log-spaced over [bound / 4, 4 bound] (or around `fallback` without evidence)."""
    centre = bound if math.isfinite(bound) and bound > 0 else fallback
    return np.geomspace(centre / 4.0, centre * 4.0, count)


def _best(recs: dict[Setting, Recommendation], rows: list[Row]) -> Setting:
    """Fewest faults missed at the recommended kappa, then shortest median delay, then smallest kappa."""

    def key(s: Setting) -> tuple[float, float, float, float]:
        r = recs[s]
        if not math.isfinite(r.kappa):
            return (math.inf, math.inf, math.inf, math.inf)
        row = min((x for x in rows if x.setting == s), key=lambda x: abs(x.kappa - r.kappa))
        delay = row.delay_median_s if math.isfinite(row.delay_median_s) else math.inf
        return (float(row.missed), float(row.false_alarms), delay, r.kappa)

    return min(recs, key=key)


def tune(
    recordings: Sequence[Recording],
    config: ObserverConfig,
    detector: DetectorConfig,
    plant: PlantParams,
    grid: Grid | None = None,
    options: Options | None = None,
    labels: dict[str, LabelSpec] | None = None,
    progress: Callable[[int], None] | None = None,
    command_policy: str = "clamp",
    replays: dict[tuple[float, float], dict[str, Replay]] | None = None,
    initial: str = "auto",
    diagnosis: Diagnosis | None = None,
) -> TuneResult:
    """Replay every recording once per (q_scale, r_scale), sweep kappa x persistence, recommend (module docstring).

    labels : per recording name, user windows (LabelSpec); others are labelled by their ground truth.
    progress : called with the number of samples replayed since the last call (for a progress bar).
    command_policy : the plant's `command.out_of_range` ('clamp' | 'reject'), as the observer node reads it.
    replays : d^s series computed before ((q_scale, r_scale) -> recording name -> Replay), e.g.
        `result.replays` of an earlier call with the same observer settings: a new kappa / persistence sweep
        over them runs no filter at all. Missing ones are replayed.
    initial : how each replay starts ('auto' | 'config' | 'recording', `segment_start`).
    diagnosis : the node's isolation bank and online estimate (`Diagnosis.from_params` of the observer's
        parameters): the replays run the node's whole stack; None replays the bare EKBUIO.
    """
    grid = grid or Grid()
    options = options or Options()
    labels = labels or {}
    if not recordings:
        raise TuningError("no recordings given")
    names = [r.name for r in recordings]
    if len(set(names)) != len(names):
        raise TuningError(f"recordings need distinct names (bag directory names): {names}")
    unknown = set(labels) - set(names)
    if unknown:
        raise TuningError(f"labels for unknown recording(s) {sorted(unknown)}; recordings: {names}")
    dts = [r.sample_period for r in recordings]
    given = replays or {}
    replays = {}
    for q, r in grid.noise_settings():
        cfg = scaled_config(config, q, r)
        have = given.get((q, r), {})
        replays[(q, r)] = {
            rec.name: have[rec.name]
            if rec.name in have
            else replay(rec, cfg, plant, progress, command_policy, initial, diagnosis)
            for rec in recordings
        }
    base = replays[grid.noise_settings()[0]]
    lab = {
        rec.name: label_recording(
            rec, base[rec.name], labels.get(rec.name), options.settle_s, options.merge_gap_s, detector.latch
        )
        for rec in recordings
    }
    if not any(lb.fault_free.any() or lb.episodes for lb in lab.values()):
        raise TuningError(
            "no recording has labelled evidence: none has ground truth (/eha/truth/state) and no fault-free or "
            "fault windows were marked (--fault-free / --fault-window)"
        )
    evaluators: dict[Setting, list[DetectorEvaluator]] = {}
    recs: dict[Setting, Recommendation] = {}
    curves: dict[Setting, tuple[FloatArray, FloatArray]] = {}
    for s in grid.settings():
        det = detector.replace(persistence=s.persistence)
        evs = [DetectorEvaluator(replays[(s.q_scale, s.r_scale)][rec.name], lab[rec.name], det) for rec in recordings]
        evaluators[s] = evs
        recs[s], curves[s] = recommend(s, evs, dts, options)
    first = grid.settings()[0]
    kappas = (
        np.asarray(grid.kappas, dtype=np.float64)
        if grid.kappas is not None
        else auto_kappas(recs[first].bound, grid.auto_count, detector.kappa)
    )
    rows: list[Row] = []
    for s in grid.settings():
        rec_s = recs[s]
        extra = {detector.kappa: "configured"}
        if math.isfinite(rec_s.kappa_seed):
            extra[rec_s.kappa_seed] = "seed_rule"
        if rec_s.kappa_target is not None:
            extra[rec_s.kappa_target] = (extra.get(rec_s.kappa_target, "") + " target_rate").strip()
        ks = np.unique(np.concatenate([kappas, np.array(sorted(extra))]))
        figs = [e.evaluate(ks) for e in evaluators[s]]
        bound = rec_s.bound
        for row in _aggregate(s, names, evaluators[s], figs, bound, dts):
            tag = extra.get(row.kappa)
            rows.append(replace(row, tags=tuple(tag.split()) if tag else ()))
    best = _best(recs, rows)
    evidence = [
        Evidence(
            rec.name,
            rec.duration,
            lab[rec.name].source,
            lab[rec.name].fault_free_s,
            len(lab[rec.name].episodes),
            lab[rec.name].note,
        )
        for rec in recordings
    ]
    checks: dict[str, ReplayCheck] = {}
    if (1.0, 1.0) in replays:
        for rec in recordings:
            chk = replay_check(rec, replays[(1.0, 1.0)][rec.name])
            if chk is not None:
                checks[rec.name] = chk
    failures = [f for per in replays.values() for rp in per.values() for f in rp.failures]
    return TuneResult(
        grid, options, detector, kappas, rows, recs, best, evidence, replays, lab, checks, failures, curves
    )
