"""Exceptions of the bring-up package."""

from __future__ import annotations

from eha_common.errors import EhaError


class CommandError(EhaError):
    """A CLI command cannot do what was asked; the message says why (exit code 2)."""


class BagExistsError(CommandError):
    """The output bag directory exists already; a recorded bag is never overwritten."""


class RecorderError(EhaError):
    """The recorder cannot open, write or close its bag; the message says which and why."""


class RecoveryError(EhaError):
    """A damaged bag cannot be recovered (or needs no recovery); the message says why."""
