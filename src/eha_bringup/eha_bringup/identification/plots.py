"""Measured against simulated on the held-out windows (the figure `eha identify --plot` draws)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from eha_bringup.identification.data import CHANNELS
from eha_bringup.identification.fit import Window

FloatArray = npt.NDArray[np.float64]
_UNIT = {"position": ("m", 1.0), "p1": ("bar", 1e-5), "p_head": ("bar", 1e-5), "p_rod": ("bar", 1e-5)}


def plot_holdout(
    holdout: Sequence[tuple[Window, FloatArray, FloatArray]],
    nrmse: dict[str, float],
    nrmse_base: dict[str, float],
    out: Path,
) -> Path:
    """One row per channel, one column per held-out window (at most 3): measured, identified, base model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = list(holdout)[:3]
    fig, axes = plt.subplots(len(CHANNELS), len(shown), figsize=(5 * len(shown), 9), squeeze=False, sharex="col")
    for j, (w, sim_id, sim_base) in enumerate(shown):
        t = (w.k0 + np.arange(w.n_out)) * w.dt
        for c, name in enumerate(CHANNELS):
            unit, k = _UNIT[name]
            ax = axes[c][j]
            ax.plot(t, w.y[:, c] * k, ".", ms=1.0, color="0.6", label="measured")
            ax.plot(t, sim_base[:, c] * k, "-", lw=0.8, color="tab:red", label="base model")
            ax.plot(t, sim_id[:, c] * k, "-", lw=0.9, color="tab:blue", label="identified")
            if j == 0:
                ax.set_ylabel(f"{name} [{unit}]")
            if c == 0:
                ax.set_title(f"bag {w.bag}, held-out window from {t[0]:.1f} s")
            if c == len(CHANNELS) - 1:
                ax.set_xlabel("t [s]")
    axes[0][0].legend(loc="best", fontsize=7)
    text = ", ".join(f"{n} {nrmse[n]:.3f} (base {nrmse_base[n]:.3f})" for n in CHANNELS)
    fig.suptitle(f"held-out NRMSE: {text}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
