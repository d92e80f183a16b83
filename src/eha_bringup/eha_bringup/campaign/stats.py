"""Confidence intervals of the campaign summary (two-sided, default 95 %).

Clopper-Pearson (exact binomial) for k successes in n trials, alpha = 1 - conf:

    lo = B^-1(alpha/2; k, n - k + 1)        (0 when k = 0)
    hi = B^-1(1 - alpha/2; k + 1, n - k)    (1 when k = n)

with B^-1 the beta quantile. Wilson score interval, z = Phi^-1(1 - alpha/2), p = k/n:

    (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)

False alarms per hour: every fault-free sample is a trial "an alarm starts here" (a rising edge of the flag),
so k alarms in n fault-free samples of period dt give the rate k / (n dt) per second with the Clopper-Pearson
interval of k / n scaled by 3600 / dt. For n >> k it is the exact Poisson (Garwood) interval
chi2^-1(alpha/2; 2k) / 2T .. chi2^-1(1 - alpha/2; 2k + 2) / 2T over the fault-free time T.
"""

from __future__ import annotations

import math

SECONDS_PER_HOUR = 3600.0


def clopper_pearson(k: int, n: int, conf: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval of k / n (module docstring); (nan, nan) for n = 0."""
    from scipy.stats import beta

    if n <= 0:
        return math.nan, math.nan
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k = {k}, n = {n}")
    a = 1.0 - conf
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def wilson(k: int, n: int, conf: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of k / n (module docstring); (nan, nan) for n = 0."""
    from scipy.stats import norm

    if n <= 0:
        return math.nan, math.nan
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k = {k}, n = {n}")
    z = float(norm.ppf(1 - (1 - conf) / 2))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def rate_per_hour(k: int, samples: int, dt: float, conf: float = 0.95) -> tuple[float, float, float]:
    """False alarms per hour: (estimate, lo, hi) from k alarms in `samples` fault-free samples of dt s."""
    if samples <= 0:
        return math.nan, math.nan, math.nan
    scale = SECONDS_PER_HOUR / dt
    lo, hi = clopper_pearson(k, samples, conf)
    return k / samples * scale, lo * scale, hi * scale


def garwood(k: int, exposure: float, conf: float = 0.95) -> tuple[float, float]:
    """Exact Poisson interval of a rate: k events in `exposure` (time), per unit of exposure."""
    from scipy.stats import chi2

    a = 1.0 - conf
    lo = 0.0 if k == 0 else float(chi2.ppf(a / 2, 2 * k)) / 2
    hi = float(chi2.ppf(1 - a / 2, 2 * k + 2)) / 2
    return lo / exposure, hi / exposure
