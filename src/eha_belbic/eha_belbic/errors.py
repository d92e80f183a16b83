"""Exceptions of the controller package."""

from __future__ import annotations

from eha_common.errors import EhaError, ParameterError


class ControllerConfigError(ParameterError):
    """A controller parameter set is inconsistent; the message names the parameter(s) and the reason."""


class ReferenceConfigError(ParameterError):
    """A reference trajectory specification is invalid or leaves the actuator's feasible envelope."""


class ControllerInputError(EhaError):
    """A controller input cannot be used (e.g. a non-finite reference handed to the core)."""
