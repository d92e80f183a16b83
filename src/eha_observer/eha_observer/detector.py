"""Fault detector on the estimated sensor fault d^s (seed Section 4.2) and its offline kappa sweep.

The seed's rule, per sample k:  flag_k = |d^s_k| > kappa.  Beyond the seed (DetectorConfig):

    raise    when |d^s| > kappa for `persistence` consecutive samples
    release  when |d^s| <= release_ratio * kappa for `release_persistence` consecutive samples
             (never, if `latch`: the flag then stays until `reset()`)

with persistence = release_persistence = 1, release_ratio = 1 and no latch reproducing the seed exactly.
A non-finite d^s counts as above every threshold (fail safe: a broken estimate must not hide a fault).

`FaultDetector` applies the rule sample by sample (the node); `detect` applies it to a whole series, and
`sweep` evaluates many thresholds on one recorded series without re-running the observer. For the seed rule
with any persistence, with or without latch, the sweep sorts the series once and answers every kappa by
binary search: O((n + m) log n) for n samples and m thresholds. With hysteresis (release_ratio < 1 or
release_persistence > 1) the flag depends on the path and each kappa runs the compiled state machine,
O(n m) (a few ns per sample and threshold).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from eha_common.jit import njit
from eha_observer.config import DetectorConfig
from eha_observer.errors import DetectorConfigError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


class FaultDetector:
    """Stateful flag of one d^s stream (module docstring for the rule)."""

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self._config = config if config is not None else DetectorConfig()
        self.reset()

    @property
    def config(self) -> DetectorConfig:
        return self._config

    @property
    def flag(self) -> bool:
        return self._flag

    def set_config(self, config: DetectorConfig) -> None:
        """New thresholds (runtime set): the flag and the consecutive-sample counts are kept."""
        self._config = config

    def reset(self) -> None:
        """Clear the flag (also a latched one) and the counts."""
        self._flag = False
        self._above = 0
        self._below = 0

    def update(self, d: float) -> bool:
        """Feed d^s_k (m); returns the flag of sample k."""
        c = self._config
        a = abs(d) if math.isfinite(d) else math.inf
        self._above = self._above + 1 if a > c.kappa else 0
        self._below = self._below + 1 if a <= c.release_ratio * c.kappa else 0
        if not self._flag:
            if self._above >= c.persistence:
                self._flag = True
        elif not c.latch and self._below >= c.release_persistence:
            self._flag = False
        return self._flag


def _magnitude(d: npt.ArrayLike) -> FloatArray:
    a = np.abs(np.asarray(d, dtype=np.float64))
    if a.ndim != 1:
        raise ValueError(f"d^s series must be one-dimensional, got shape {a.shape}")
    return np.where(np.isfinite(a), a, np.inf)


@njit
def _state_machine(
    a: FloatArray, kappa: float, persistence: int, latch: bool, release_ratio: float, release_persistence: int
) -> BoolArray:
    n = a.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    flag = False
    above = 0
    below = 0
    rel = release_ratio * kappa
    for i in range(n):
        above = above + 1 if a[i] > kappa else 0
        below = below + 1 if a[i] <= rel else 0
        if not flag:
            if above >= persistence:
                flag = True
        elif not latch and below >= release_persistence:
            flag = False
        out[i] = flag
    return out


def _window_min(a: FloatArray, n: int) -> FloatArray:
    """w_i = min(a_{i-n+1..i}) (-inf for i < n-1): 'n consecutive samples above kappa' <=> w_i > kappa."""
    if n == 1:
        return a.copy()
    w = np.full(a.shape, -np.inf)
    if a.size >= n:
        w[n - 1 :] = np.lib.stride_tricks.sliding_window_view(a, n).min(axis=1)
    return w


def detect(d: npt.ArrayLike, config: DetectorConfig | None = None) -> BoolArray:
    """Flags of a whole d^s series (same result as FaultDetector.update over it), shape (n,)."""
    c = config if config is not None else DetectorConfig()
    a = _magnitude(d)
    if c.release_ratio == 1.0 and c.release_persistence == 1:
        w = _window_min(a, c.persistence)
        if c.latch:
            return np.maximum.accumulate(w) > c.kappa if w.size else np.zeros(0, dtype=np.bool_)
        return w > c.kappa
    return _state_machine(a, c.kappa, c.persistence, c.latch, c.release_ratio, c.release_persistence)


@dataclass(frozen=True)
class SweepResult:
    """Detector figures per threshold, arrays of shape (m,) aligned with `kappa`.

    first_flag : index of the first flagged sample, -1 if never
    flagged : number of flagged samples
    alarms : number of rising edges of the flag (alarm episodes)
    With an `onset` index (first faulty sample), the same figures split at it:
    flagged_before / first_flag_before (false alarms) and flagged_after / first_flag_after (detection);
    detection_delay = first_flag_after - onset in samples, -1 if the fault is never flagged.
    """

    kappa: FloatArray
    first_flag: IntArray
    flagged: IntArray
    alarms: IntArray
    onset: int | None = None
    first_flag_before: IntArray | None = None
    flagged_before: IntArray | None = None
    first_flag_after: IntArray | None = None
    flagged_after: IntArray | None = None
    detection_delay: IntArray | None = None


def _first_above(w: FloatArray, kappas: FloatArray) -> IntArray:
    """Index of the first w_i > kappa for each kappa (prefix maximum + binary search), -1 if none."""
    if w.size == 0:
        return np.full(kappas.shape, -1, dtype=np.int64)
    pm = np.maximum.accumulate(w)
    idx = np.searchsorted(pm, kappas, side="right").astype(np.int64)
    return np.where(idx < w.size, idx, -1)


def _count_above(w: FloatArray, kappas: FloatArray) -> IntArray:
    s = np.sort(w)
    return (s.size - np.searchsorted(s, kappas, side="right")).astype(np.int64)


def _rising_edges(w: FloatArray, kappas: FloatArray) -> IntArray:
    """#{i : w_{i-1} <= kappa < w_i} (w_{-1} = -inf) for each kappa, by two sorted searches."""
    if w.size == 0:
        return np.zeros(kappas.shape, dtype=np.int64)
    lo = np.concatenate([[-np.inf], w[:-1]])
    up = lo < w
    lo_s = np.sort(lo[up])
    hi_s = np.sort(w[up])
    n_lo = np.searchsorted(lo_s, kappas, side="right")
    n_hi = np.searchsorted(hi_s, kappas, side="right")
    return (n_lo - n_hi).astype(np.int64)


def _segment_figures(w: FloatArray, kappas: FloatArray, latch: bool, n: int) -> tuple[IntArray, IntArray, IntArray]:
    first = _first_above(w, kappas)
    if latch:
        flagged = np.where(first >= 0, n - first, 0).astype(np.int64)
        alarms = (first >= 0).astype(np.int64)
    else:
        flagged = _count_above(w, kappas)
        alarms = _rising_edges(w, kappas)
    return first, flagged, alarms


def _figures_from_flags(flags: BoolArray) -> tuple[int, int, int]:
    if flags.size == 0:
        return -1, 0, 0
    idx = np.flatnonzero(flags)
    first = int(idx[0]) if idx.size else -1
    edges = int(np.count_nonzero(flags[1:] & ~flags[:-1]) + int(flags[0]))
    return first, int(idx.size), edges


def sweep(
    d: npt.ArrayLike,
    kappas: Sequence[float] | npt.ArrayLike,
    config: DetectorConfig | None = None,
    onset: int | None = None,
) -> SweepResult:
    """Detector figures of one d^s series for many thresholds (kappa of `config` is replaced by each one).

    d : (n,) d^s series in m; kappas : (m,) thresholds > 0 in m; onset : index of the first faulty sample
    (0 <= onset <= n) to split false alarms from detections, or None.
    """
    c = config if config is not None else DetectorConfig()
    k = np.asarray(kappas, dtype=np.float64).ravel()
    if k.size == 0 or not np.all(np.isfinite(k) & (k > 0.0)):
        raise DetectorConfigError("kappa sweep: thresholds must be a non-empty list of finite values > 0 m")
    a = _magnitude(d)
    n = a.size
    if onset is not None and not 0 <= onset <= n:
        raise DetectorConfigError(f"kappa sweep: onset index {onset} outside the series [0, {n}]")
    fast = c.release_ratio == 1.0 and c.release_persistence == 1
    if fast:
        w = _window_min(a, c.persistence)
        first, flagged, alarms = _segment_figures(w, k, c.latch, n)
        if onset is None:
            return SweepResult(k, first, flagged, alarms)
        wb, wa = w[:onset], w[onset:]
        fb, nb, _ = _segment_figures(wb, k, c.latch, onset)
        if c.latch:
            # Latched: flagged after the onset = from max(first flag, onset) to the end.
            fa = np.where(first >= 0, np.maximum(first, onset), -1)
            na = np.where(fa >= 0, n - fa, 0).astype(np.int64)
        else:
            fa_rel, na, _ = _segment_figures(wa, k, False, n - onset)
            fa = np.where(fa_rel >= 0, fa_rel + onset, -1)
    else:
        m = k.size
        first = np.empty(m, dtype=np.int64)
        flagged = np.empty(m, dtype=np.int64)
        alarms = np.empty(m, dtype=np.int64)
        fb = np.empty(m, dtype=np.int64)
        nb = np.empty(m, dtype=np.int64)
        fa = np.empty(m, dtype=np.int64)
        na = np.empty(m, dtype=np.int64)
        for j in range(m):
            flags = _state_machine(a, float(k[j]), c.persistence, c.latch, c.release_ratio, c.release_persistence)
            first[j], flagged[j], alarms[j] = _figures_from_flags(flags)
            if onset is not None:
                fb[j], nb[j], _ = _figures_from_flags(flags[:onset])
                f_rel, na[j], _ = _figures_from_flags(flags[onset:])
                fa[j] = f_rel + onset if f_rel >= 0 else -1
        if onset is None:
            return SweepResult(k, first, flagged, alarms)
    delay = np.where(fa >= 0, fa - onset, -1).astype(np.int64)
    return SweepResult(k, first, flagged, alarms, onset, fb, nb, fa.astype(np.int64), na, delay)
