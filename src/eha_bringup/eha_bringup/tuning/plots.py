"""Figures of `eha tune` (matplotlib, Agg): outputs for people, never assertions.

fig9_tuning.png   the seed's Fig 9 for recordings: (a) a fault-free recording, (b) a recording with faults;
                  rows: tracking (reference, sensor, estimate, truth), d^s with the no-fault bound shaded and
                  +-kappa for several thresholds (too tight, the seed's configured value, the recommended one,
                  too loose), the fault flag each of them gives (injected fault shaded)
tuning_curves.png false alarms per hour against kappa (with the Rice fit and the target), detection delay and
                  faults missed against kappa, one line per setting
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eha_bringup.bag.reader import Recording
from eha_bringup.tuning.sweep import TuneResult
from eha_observer.detector import detect

_COLORS = ("tab:blue", "k", "tab:green", "tab:red", "tab:purple", "tab:orange", "tab:brown")


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _pick(result: TuneResult, recordings: Sequence[Recording]) -> list[Recording]:
    lab = result.labels
    ff = sorted((r for r in recordings if lab[r.name].fault_free_s > 0), key=lambda r: -lab[r.name].fault_free_s)
    ff_only = [r for r in ff if not lab[r.name].episodes] or ff
    faulty = sorted((r for r in recordings if lab[r.name].episodes), key=lambda r: -len(lab[r.name].episodes))
    chosen = []
    if ff_only:
        chosen.append(ff_only[0])
    if faulty and faulty[0] not in chosen:
        chosen.append(faulty[0])
    return chosen or list(recordings[:1])


def plot_fig9(result: TuneResult, recordings: Sequence[Recording], out: Path) -> Path:
    """Seed Fig 9 layout for the best setting (module docstring)."""
    plt = _plt()
    best = result.best
    rec_best = result.recommendation
    rp_all = result.replays[(best.q_scale, best.r_scale)]
    picks = _pick(result, recordings)
    kappa = rec_best.kappa
    bound = rec_best.bound
    cands = [
        ("too tight (bound / 2)", bound / 2.0),
        (f"configured {result.detector.kappa * 1e3:g} mm", result.detector.kappa),
        ("recommended", kappa),
        ("too loose (4 x recommended)", 4.0 * kappa),
    ]
    kappas = [(label, k) for label, k in cands if math.isfinite(k) and k > 0]
    fig, axes = plt.subplots(3, len(picks), figsize=(7.5 * len(picks), 9.5), sharex="col", squeeze=False)
    for col, rec in enumerate(picks):
        rp = rp_all[rec.name]
        t = rec.t
        ax0, ax1, ax2 = axes[:, col]
        if rec.reference is not None:
            ax0.plot(t, rec.reference * 1e3, color="0.6", lw=2.0, label="reference")
        ax0.plot(t, rec.y[:, 0] * 1e3, color="tab:orange", lw=0.3, alpha=0.6, label="position sensor")
        if rec.truth_position is not None:
            ax0.plot(t, rec.truth_position * 1e3, color="k", lw=0.9, label="true position")
        ax0.plot(t, rp.position * 1e3, color="tab:blue", lw=0.9, ls="--", label="estimate (EKBUIO)")
        ax0.set_ylabel("position [mm]")
        ax0.set_title(f"({'ab'[col]}) {rec.name}: {len(result.labels[rec.name].episodes)} fault(s)")
        ax1.plot(t, rp.d * 1e3, color="k", lw=0.6, label="d^s")
        if rec.truth_fault is not None:
            ax1.plot(t, rec.truth_fault * 1e3, color="tab:orange", lw=1.2, label="injected fault (truth)")
        if math.isfinite(bound):
            ax1.axhspan(
                -bound * 1e3, bound * 1e3, color="tab:green", alpha=0.12, label=f"no-fault bound {bound * 1e3:.2f} mm"
            )
        for i, (label, k) in enumerate(kappas):
            c = _COLORS[i % len(_COLORS)]
            ax1.axhline(k * 1e3, color=c, ls=":", lw=1.1, label=f"kappa {k * 1e3:.2f} mm ({label})")
            ax1.axhline(-k * 1e3, color=c, ls=":", lw=1.1)
            flags = np.zeros(rec.n, dtype=bool)
            cfg = result.detector.replace(kappa=float(k), persistence=best.persistence)
            for a, b in rp.streams:
                flags[a:b] = detect(rp.d[a:b], cfg)
            ax2.step(t, flags + 1.25 * i, where="post", color=c, lw=1.0, label=f"{k * 1e3:.2f} mm")
        for ep in result.labels[rec.name].episodes:
            for ax in (ax1, ax2):
                ax.axvspan(ep.onset_s, ep.end_s, color="tab:red", alpha=0.08)
        lim = 1.15 * max([k for _, k in kappas] + [bound if math.isfinite(bound) else 0.0]) * 1e3
        if lim > 0:
            ax1.set_ylim(-lim, lim)
        ax1.set_ylabel("sensor fault d^s [mm]")
        ax2.set_ylabel("fault flag (offset per kappa)")
        ax2.set_yticks([])
        ax2.set_xlabel("time since the first sample [s]")
        for ax in (ax0, ax1, ax2):
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=6.5)
    fig.suptitle(
        f"Threshold setting from recordings (seed Fig 9): {best.label}, recommended kappa = {kappa * 1e3:.2f} mm"
    )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_curves(result: TuneResult, out: Path) -> Path:
    """False-alarm rate, delay and misses against kappa for every setting (module docstring)."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(8.5, 10), sharex=True)
    target = result.options.target_rate_per_hour
    for i, (s, rec) in enumerate(result.recommendations.items()):
        c = _COLORS[i % len(_COLORS)]
        rows = result.rows_of(s)
        k = np.array([r.kappa for r in rows]) * 1e3
        grid, rate = result.rate_curves[s]
        if grid.size:
            axes[0].semilogy(grid * 1e3, np.where(rate > 0, rate, np.nan), color=c, lw=1.2, label=f"{s.label} observed")
        if rec.fit is not None:
            kk = np.linspace(rec.fit.kappa_lo, max(rec.kappa, rec.bound) * 1.3, 100)
            axes[0].semilogy(
                kk * 1e3, np.exp(rec.fit.a - rec.fit.b * kk**2), color=c, ls="--", lw=0.9, label="Rice fit"
            )
        if math.isfinite(rec.bound):
            for ax in axes:
                ax.axvline(rec.bound * 1e3, color=c, ls=":", lw=0.9)
                ax.axvline(rec.kappa * 1e3, color=c, ls="-.", lw=0.9)
        delay = np.array([r.delay_median_s for r in rows], dtype=float)
        dmax = np.array([r.delay_max_s for r in rows], dtype=float)
        axes[1].plot(k, delay * 1e3, color=c, lw=1.2, label=f"{s.label} median")
        axes[1].plot(k, dmax * 1e3, color=c, lw=0.8, ls="--", label="max")
        axes[2].plot(k, [r.missed for r in rows], color=c, lw=1.2, label=f"{s.label} missed")
        axes[2].plot(k, [r.missed_ge_2kappa for r in rows], color=c, lw=0.8, ls="--", label="missed, peak >= 2 kappa")
    if target is not None:
        axes[0].axhline(target, color="tab:red", lw=1.0, label=f"target {target:g} /h")
    axes[0].set_ylabel("false alarms per hour")
    axes[1].set_ylabel("detection delay [ms]")
    axes[2].set_ylabel("faults missed")
    axes[2].set_xlabel("kappa [mm]  (dotted: no-fault bound, dash-dot: recommended)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle("Detector figures against the threshold")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
