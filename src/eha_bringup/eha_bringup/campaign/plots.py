"""Figures of `eha campaign` (matplotlib, Agg): outputs for people, never assertions.

roc.png          ROC-style: detection rate against false alarms per hour, one curve per persistence, each point
                 a kappa (95 % intervals as bars; the target rate and the recommended setting marked)
delay_size.png   detection delay (median and 90 % per class and size level) against the fault size at the
                 recommended setting
mismatch.png     false alarms per hour and detection rate against each mismatch group's scale factor
isolation.png    wrong isolations per hour [95 %] against each mismatch group's scale factor, and the
                 isolation delay (median, 90 %) and rate per pressure-sensor fault class (campaigns with isolation)
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "k")


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _v(x: Any) -> float:
    return float("nan") if x is None else float(x)


def plot_roc(summary: Mapping[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 5))
    rows = summary["detector"]
    rec = summary["recommendation"]
    floor = 0.0
    for i, p in enumerate(sorted({r["persistence"] for r in rows})):
        rs = sorted((r for r in rows if r["persistence"] == p), key=lambda r: r["kappa"])
        fa = np.array([_v(r["false_alarms_per_hour"]) for r in rs])
        det = np.array([_v(r["detection_rate"]) for r in rs])
        hours = rs[0]["fault_free_h"] if rs else 0.0
        # Zero alarms on a log axis: drawn at the rate of half an alarm in the evidence.
        floor = 0.5 / hours if hours > 0 else 1e-3
        c = _COLORS[i % len(_COLORS)]
        ax.plot(np.maximum(fa, floor), det, "o-", ms=3, color=c, label=f"N = {p}")
        best = next((e for e in rec["per_persistence"] if e["persistence"] == p and e.get("kappa") is not None), None)
        if best is not None and best.get("at_kappa"):
            at = best["at_kappa"]
            x = max(_v(at["false_alarms_per_hour"]), floor)
            xerr = [[x - max(_v(at["fa_per_hour_lo95"]), floor)], [max(_v(at["fa_per_hour_hi95"]), floor) - x]]
            yerr = [
                [_v(at["detection_rate"]) - _v(at["detection_lo95"])],
                [_v(at["detection_hi95"]) - _v(at["detection_rate"])],
            ]
            ax.errorbar([x], [_v(at["detection_rate"])], xerr=xerr, yerr=yerr, fmt="*", ms=12, color=c, capsize=3)
            ax.annotate(f"kappa {best['kappa'] * 1e3:.3g} mm", (x, _v(at["detection_rate"])), fontsize=8)
    ax.axvline(rec["target_false_alarms_per_hour"], color="grey", ls="--", lw=1, label="target rate")
    ax.set_xscale("log")
    ax.set_xlabel(f"false alarms per hour (0 drawn at {floor:.2g})")
    ax.set_ylabel("detection rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"kappa sweep: {summary['evidence_runs']} runs, {summary['fault_free_h']:.2f} h fault-free")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_delay_size(summary: Mapping[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    by = summary.get("by_fault") or []
    for i, cls in enumerate(sorted({r["fault_class"] for r in by})):
        rs = [r for r in by if r["fault_class"] == cls]
        x = np.array([_v(r["size_m_median"]) * 1e3 for r in rs])
        med = np.array([_v(r["delay_s"]["p50"]) * 1e3 for r in rs])
        p90 = np.array([_v(r["delay_s"]["p90"]) * 1e3 for r in rs])
        o = np.argsort(x)
        c = _COLORS[i % len(_COLORS)]
        ax.plot(x[o], med[o], "o-", color=c, label=f"{cls} median")
        ax.plot(x[o], p90[o], "v--", color=c, alpha=0.6, label=f"{cls} 90 %")
    ax.set_xlabel("fault size: peak |injected fault| (mm, median of the level)")
    ax.set_ylabel("detection delay (ms)")
    ax.grid(True, alpha=0.3)
    if by:
        ax.legend(fontsize=8)
    best = summary["recommendation"]["best"]
    if best is not None:
        ax.set_title(f"recommended setting: kappa {best['kappa'] * 1e3:.3g} mm, N = {best['persistence']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_mismatch(summary: Mapping[str, Any], path: Path) -> Path:
    plt = _plt()
    groups = summary.get("mismatch") or {}
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i, (g, rows) in enumerate(groups.items()):
        c = _COLORS[i % len(_COLORS)]
        xs = np.array([_v(r["scale_value"]) for r in rows])  # the level, or the median of a quartile bin
        fa = np.array([_v(r["false_alarms_per_hour"]) for r in rows])
        lo = np.array([_v(r["fa_per_hour_lo95"]) for r in rows])
        hi = np.array([_v(r["fa_per_hour_hi95"]) for r in rows])
        axes[0].errorbar(xs, fa, yerr=[fa - lo, hi - fa], fmt="o-", color=c, capsize=3, label=g)
        axes[1].plot(xs, [_v(r["detection_rate"]) for r in rows], "o-", color=c, label=g)
    axes[0].set_ylabel("false alarms per hour [95 %]")
    axes[1].set_ylabel("detection rate")
    axes[1].set_xlabel("scale factor of the plant parameter(s); the observer keeps the nominal model")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if groups:
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_isolation(summary: Mapping[str, Any], path: Path) -> Path:
    plt = _plt()
    iso = summary["isolation"]
    fig, axes = plt.subplots(2, 1, figsize=(8, 7))
    ax = axes[0]
    for i, (g, rows) in enumerate((iso.get("mismatch") or {}).items()):
        c = _COLORS[i % len(_COLORS)]
        xs = np.array([_v(r["scale_value"]) for r in rows])
        wi = np.array([_v(r["wrong_isolations_per_hour"]) for r in rows])
        lo = np.array([_v(r["wi_per_hour_lo95"]) for r in rows])
        hi = np.array([_v(r["wi_per_hour_hi95"]) for r in rows])
        ax.errorbar(xs, wi, yerr=[wi - lo, hi - wi], fmt="o-", color=c, capsize=3, label=g)
    o = iso["overall"]
    ax.set_title(
        f"{o['wrong_isolations']} wrong isolations in {o['runs']} runs ({o['monitored_h']:.2f} h monitored); "
        "the observer keeps the nominal model",
        fontsize=9,
    )
    ax.set_xlabel("scale factor of the plant parameter(s) (every run at that level of the group)")
    ax.set_ylabel("wrong isolations per hour [95 %]")
    ax.grid(True, alpha=0.3)
    if iso.get("mismatch"):
        ax.legend(fontsize=8)
    ax = axes[1]
    rows = iso.get("by_pressure_fault") or []
    x = np.arange(len(rows))
    med = np.array([_v(r["delay_s"]["p50"]) * 1e3 for r in rows])
    p90 = np.array([_v(r["delay_s"]["p90"]) * 1e3 for r in rows])
    ax.bar(x - 0.2, med, 0.4, color="tab:blue", label="median")
    ax.bar(x + 0.2, p90, 0.4, color="tab:orange", label="90 %")
    labels = [f"{r['fault_class']} ({_v(r['isolation_rate']):.2g})" for r in rows]
    ax.set_xticks(x, labels, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("isolation delay (ms)")
    ax.set_xlabel("pressure-sensor fault class (isolation rate)", fontsize=8)
    ax.grid(True, axis="y", alpha=0.3)
    if rows:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_all(summary: Mapping[str, Any], out_dir: Path) -> dict[str, Path]:
    out = {
        "roc.png": plot_roc(summary, out_dir / "roc.png"),
        "delay_size.png": plot_delay_size(summary, out_dir / "delay_size.png"),
        "mismatch.png": plot_mismatch(summary, out_dir / "mismatch.png"),
    }
    if "isolation" in summary:
        out["isolation.png"] = plot_isolation(summary, out_dir / "isolation.png")
    return out
