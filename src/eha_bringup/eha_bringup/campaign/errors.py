"""Exceptions of the campaign package."""

from __future__ import annotations

from eha_common.errors import EhaError


class CampaignError(EhaError):
    """A campaign cannot run as asked; the message says why (exit code 2)."""


class SpecError(CampaignError):
    """A campaign spec is invalid; the message names the file and the offending key."""


class RunFailedError(CampaignError):
    """A run of the campaign raised on its worker; the message names the run and its parameters."""
