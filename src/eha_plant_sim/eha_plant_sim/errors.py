"""Exceptions of the plant package (integration, fault specifications)."""

from __future__ import annotations

from eha_common.errors import EhaError, ParameterError


class IntegrationError(EhaError):
    """The integrator produced a non-finite state."""


class FaultSpecError(ParameterError):
    """A sensor-fault specification is invalid."""
