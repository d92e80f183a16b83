"""Healthy sensor model: the four plant sensors read the true state plus white Gaussian noise.

Channels, in this order everywhere (arrays of shape (4,), message topics, draw order):

    0  position   piston position x_p      m    (state index 1)
    1  p1         pump-line pressure P1    Pa   (state index 2, gauge)
    2  p_head     head-chamber pressure Ph Pa   (state index 3, gauge)
    3  p_rod      rod-chamber pressure Pr  Pa   (state index 4, gauge)

    y_k = C x_k + v_k,   v_k ~ N(0, diag(sigma^2)),   C selects rows [1, 2, 3, 4] of x   (seed eq 34, d^s = 0)

Default standard deviations come from the seed's measurement covariance (Section 5.1.2)

    R_k = diag(.001^2, .015^2, 2^2, 2^2, 2)

whose rows follow the augmented output C = diag(0, 1, 1, 1, 1) of eq 35: row 0 is the unmeasured velocity
(C's zero row; no sensor), row 1 the position in m^2, rows 2-4 the pressures in bar^2 (the seed works in bar).
The last entry is printed "2"; read as 2^2 like its neighbours (a variance of 2 bar^2 would be the only entry
not written as a square). Hence sigma = [0.015 m, 2 bar, 2 bar, 2 bar] = [0.015 m, 2e5 Pa, 2e5 Pa, 2e5 Pa]
(1 bar = 1e5 Pa, so 2^2 bar^2 = (2e5 Pa)^2). The values live in config/plant_sim.yaml (`sensors.*`).

Noise draws: exactly one `Generator.standard_normal(4)` call per sample, in channel order
[position, P1, Ph, Pr], whatever the standard deviations (a zero std still consumes its draw), so a run's
noise sequence depends only on the seed and the sample index, not on the configuration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from eha_common.errors import ParameterError
from eha_plant_sim.model import P1, PH, PR, XP

FloatArray = npt.NDArray[np.float64]

CHANNELS: tuple[str, str, str, str] = ("position", "p1", "p_head", "p_rod")
CHANNEL_UNITS: tuple[str, str, str, str] = ("m", "Pa", "Pa", "Pa")
NCH = len(CHANNELS)
STATE_INDEX: tuple[int, int, int, int] = (XP, P1, PH, PR)
"""Plant state index (eha_plant_sim.model) read by each channel."""

_STATE_SLICE = slice(STATE_INDEX[0], STATE_INDEX[-1] + 1)  # the channels read x[1:5] in order
assert tuple(range(STATE_INDEX[0], STATE_INDEX[-1] + 1)) == STATE_INDEX


def channel_index(name: str) -> int:
    """Index of a channel name in CHANNELS; ParameterError naming the allowed names otherwise."""
    try:
        return CHANNELS.index(name)
    except ValueError:
        raise ParameterError(f"unknown sensor {name!r}; allowed: {', '.join(CHANNELS)}") from None


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the white measurement noise, per channel (SI units)."""

    position_std: float  # m
    p1_std: float  # Pa
    p_head_std: float  # Pa
    p_rod_std: float  # Pa

    def __post_init__(self) -> None:
        for name in ("position_std", "p1_std", "p_head_std", "p_rod_std"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0.0:
                raise ParameterError(f"parameter 'sensors.{name}' = {value!r} must be finite and >= 0")

    def stds(self) -> FloatArray:
        """sigma, shape (4,), in channel order [m, Pa, Pa, Pa]."""
        return np.array([self.position_std, self.p1_std, self.p_head_std, self.p_rod_std], dtype=np.float64)

    def variances(self) -> FloatArray:
        """sigma^2, shape (4,) [m^2, Pa^2, Pa^2, Pa^2] (the diagonal of R_k rows 1-4 in SI units)."""
        return self.stds() ** 2


class SensorModel:
    """Healthy readings y = C x + v with seeded Gaussian noise (see the module docstring for the order)."""

    def __init__(self, noise: SensorNoise, rng: np.random.Generator) -> None:
        self._rng = rng
        self.set_noise(noise)

    @property
    def noise(self) -> SensorNoise:
        return self._noise

    def set_noise(self, noise: SensorNoise) -> None:
        """Change the standard deviations (runtime parameter set); the draw sequence is unaffected."""
        self._noise = noise
        self._std = noise.stds()

    def reset(self, rng: np.random.Generator) -> None:
        """Restart the noise sequence with a freshly seeded generator."""
        self._rng = rng

    def read(self, x: FloatArray) -> FloatArray:
        """Healthy noisy readings, shape (4,), for the plant state x, shape (5,) [m/s, m, Pa, Pa, Pa]."""
        draws = self._rng.standard_normal(NCH)
        return x[_STATE_SLICE] + self._std * draws
