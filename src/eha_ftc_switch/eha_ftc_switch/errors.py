"""Exceptions of the FTC switch package."""

from __future__ import annotations

from eha_common.errors import EhaError, ParameterError


class SwitchConfigError(ParameterError):
    """The switch configuration is inconsistent; the message names the parameter(s)."""


class SwitchInputError(EhaError):
    """An input message cannot be interpreted (e.g. the fault message lacks its 'fault_flag' entry)."""
