"""Figures in the style of the seed's Figs 9, 11-13 (matplotlib, Agg backend): outputs for people."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eha_bringup.scenario.metrics import RunSeries

_STYLES = ("-", "--", "-.", ":")
_COLORS = ("k", "tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange")


@dataclass(frozen=True)
class LabelledRun:
    label: str
    run: RunSeries
    kappa: float | None = None


def overlay_labels(variants: Sequence[str], names: Sequence[str]) -> list[str]:
    """Legend labels of runs overlaid in one figure, one per run, all distinct.

    A run's label is its variant; a run without one (a by-hand bag: no scenario metadata) is labelled by its
    bag name, and where a variant repeats (two runs of `ftc_on`) each such run is `variant (bag name)`.
    """
    if len(variants) != len(names):
        raise ValueError(f"{len(variants)} variants for {len(names)} bag names")
    counts: dict[str, int] = {}
    for v in variants:
        counts[v] = counts.get(v, 0) + 1
    labels = [n if not v else (f"{v} ({n})" if counts[v] > 1 else v) for v, n in zip(variants, names, strict=True)]
    seen: dict[str, int] = {}
    out = []
    for label in labels:  # two bags of one name (different folders): number them
        seen[label] = seen.get(label, 0) + 1
        out.append(label if labels.count(label) == 1 else f"{label} #{seen[label]}")
    return out


def overlay_title(scenario: str, labels: Sequence[str]) -> str:
    """Figure title: `scenario: label, label`; without a scenario (by-hand bags) the labels (bag names) alone."""
    joined = ", ".join(labels)
    return f"{scenario}: {joined}" if scenario else joined


def _plt():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(plt, fig, axes, ylabels: Sequence[str], title: str, out: Path) -> Path:  # type: ignore[no-untyped-def]
    """Common layout of every figure: y labels, grid, legends, title; saved as PNG at `out`."""
    for ax, label in zip(axes, ylabels, strict=True):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_comparison(runs: Sequence[LabelledRun], title: str, out: Path) -> Path:
    """Seed Fig 11-13 layout: tracking, error, d^s with +-kappa, control effort; one line per run."""
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    first = runs[0].run
    axes[0].plot(first.t, first.reference * 1e3, color="0.55", lw=2.5, label="reference")
    for i, lr in enumerate(runs):
        c, ls = _COLORS[i % len(_COLORS)], _STYLES[i % len(_STYLES)]
        r = lr.run
        axes[0].plot(r.t, r.position * 1e3, color=c, ls=ls, lw=1.2, label=f"position, {lr.label}")
        axes[1].plot(r.t, (r.reference - r.position) * 1e3, color=c, ls=ls, lw=1.0, label=lr.label)
        axes[2].plot(r.t, r.fault_estimate * 1e3, color=c, ls=ls, lw=1.0, zorder=3, label=f"d^s, {lr.label}")
        if lr.kappa is not None:
            for sign in (1, -1):
                axes[2].axhline(sign * lr.kappa * 1e3, color=c, ls=":", lw=0.8)
        axes[3].plot(r.t, r.command, color=c, ls=ls, lw=0.6, label=lr.label)
    sensor = np.where(np.isfinite(first.sensor), first.sensor, np.nan)
    axes[0].plot(first.t, sensor * 1e3, color="tab:orange", lw=0.4, alpha=0.5, label=f"sensor, {runs[0].label}")
    # Under the estimates (it carries the sensor noise, so drawn on top it would hide d^s).
    axes[2].plot(
        first.t,
        first.injected_fault * 1e3,
        color="tab:orange",
        lw=0.8,
        alpha=0.6,
        zorder=1,
        label="injected fault (truth)",
    )
    labels = ("position [mm]", "error [mm]", "sensor fault d^s [mm]", "motor command [V]")
    return _finish(plt, fig, axes, labels, title, out)


def plot_kappa_sweep(runs: Sequence[LabelledRun], title: str, out: Path) -> Path:
    """Seed Fig 9a layout: tracking, error, d^s against each kappa, fault flags, control effort."""
    plt = _plt()
    fig, axes = plt.subplots(5, 1, figsize=(10, 13), sharex=True)
    first = runs[0].run
    axes[0].plot(first.t, first.reference * 1e3, color="0.55", lw=2.5, label="reference")
    for i, lr in enumerate(runs):
        c, ls = _COLORS[i % len(_COLORS)], _STYLES[i % len(_STYLES)]
        r = lr.run
        axes[0].plot(r.t, r.position * 1e3, color=c, ls=ls, lw=1.0, label=lr.label)
        axes[1].plot(r.t, (r.reference - r.position) * 1e3, color=c, ls=ls, lw=1.0, label=lr.label)
        axes[2].plot(r.t, np.abs(r.fault_estimate) * 1e3, color=c, ls=ls, lw=0.8, label=f"|d^s|, {lr.label}")
        if lr.kappa is not None:
            axes[2].axhline(lr.kappa * 1e3, color=c, ls=":", lw=1.2, label=f"kappa = {lr.kappa:g} m")
        axes[3].step(r.t, r.flag.astype(float) + 1.1 * i, color=c, where="post", lw=1.0, label=lr.label)
        axes[4].plot(r.t, r.command, color=c, ls=ls, lw=0.6, label=lr.label)
    axes[2].set_yscale("symlog", linthresh=10.0)
    labels = ("position [mm]", "error [mm]", "|d^s| [mm]", "fault flag (offset)", "motor command [V]")
    return _finish(plt, fig, axes, labels, title, out)
