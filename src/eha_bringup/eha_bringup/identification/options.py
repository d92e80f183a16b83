"""Options of the identification fit (light: `eha --help` imports it without scipy or the kernels)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from eha_bringup.identification.errors import IdentificationError


@dataclass(frozen=True)
class FitOptions:
    window_s: float = 2.0
    holdout_every: int = 4  # every N-th window is held out of the fit (validation)
    max_rel_std_error: float = 0.02
    max_correlation: float = 0.95
    substeps: int = 2
    max_iterations: int = 30
    ftol: float = 1e-5  # least_squares: relative change of the cost
    xtol: float = 1e-6  # least_squares: relative change of the unknowns

    def check(self) -> None:
        if not (self.window_s > 0.0 and math.isfinite(self.window_s)):
            raise IdentificationError(f"--window must be a positive number of seconds, got {self.window_s!r}")
        if self.holdout_every < 2:
            raise IdentificationError(f"--holdout-every must be >= 2, got {self.holdout_every!r}")
        if not self.max_rel_std_error > 0.0:
            raise IdentificationError(f"--max-rel-std-error must be > 0, got {self.max_rel_std_error!r}")
        if not 0.0 < self.max_correlation < 1.0:
            raise IdentificationError(f"--max-correlation must be in (0, 1), got {self.max_correlation!r}")
        if self.substeps < 1:
            raise IdentificationError(f"--substeps must be >= 1, got {self.substeps!r}")
