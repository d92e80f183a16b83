"""Exceptions of the observer package."""

from __future__ import annotations

from eha_common.errors import EhaError, ParameterError


class ObserverError(EhaError):
    """The observer cannot proceed (e.g. its prediction produced a non-finite state)."""


class ObserverConfigError(ParameterError):
    """An observer parameter (noise, timing, validity range, plant file) is invalid; the message names it."""


class DetectorConfigError(ParameterError):
    """A fault-detector parameter (kappa, persistence, release) is invalid; the message names it."""


class MeasurementError(ObserverError, ValueError):
    """A measurement or input array has the wrong shape or type (not: a bad sample value, which is excluded)."""


class CovarianceError(ObserverError):
    """The covariance is non-finite or its normalised trace exceeds `health.max_covariance_trace` (diverging)."""
