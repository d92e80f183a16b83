"""Exceptions of the identification core (eha_bringup.identification)."""

from __future__ import annotations

from eha_common.errors import EhaError


class IdentificationError(EhaError):
    """Identification cannot run as asked (bad option, bad parameter name); the message says what was wrong."""


class IdentificationDataError(IdentificationError):
    """A bag lacks what identification needs (topics, samples, applied inputs); the message names it."""


class NotIdentifiableError(IdentificationError):
    """The data do not determine the requested parameters; `reasons` maps each parameter to why."""

    def __init__(self, message: str, reasons: dict[str, str]) -> None:
        super().__init__(message)
        self.reasons = dict(reasons)
