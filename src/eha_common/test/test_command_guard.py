"""Command guard: non-finite rejected (last valid held), out of range clamped or rejected, all counted."""

from __future__ import annotations

import math

import pytest

from eha_common.command_guard import CommandGuard, CommandStatus
from eha_common.errors import ParameterError


def test_clamp_policy() -> None:
    g = CommandGuard(limit=10.0)
    assert g.filter(2.5) == (2.5, CommandStatus.OK)
    assert g.filter(math.nan) == (2.5, CommandStatus.NONFINITE)
    assert g.filter(-math.inf) == (2.5, CommandStatus.NONFINITE)
    assert g.filter(50.0) == (10.0, CommandStatus.CLAMPED)
    assert g.filter(math.inf) == (10.0, CommandStatus.NONFINITE)  # the clamped value was the last valid
    assert g.filter(-12.0) == (-10.0, CommandStatus.CLAMPED)
    c = g.counters
    assert (c.received, c.nonfinite, c.clamped, c.out_of_range, c.rejected) == (6, 3, 2, 0, 3)


def test_reject_policy_holds_the_last_valid_voltage() -> None:
    g = CommandGuard(limit=10.0, policy="reject")
    assert g.filter(-3.0) == (-3.0, CommandStatus.OK)
    assert g.filter(10.5) == (-3.0, CommandStatus.OUT_OF_RANGE)
    assert g.filter(10.0) == (10.0, CommandStatus.OK)  # the limit itself is in range
    assert g.counters.out_of_range == 1 and g.counters.rejected == 1


def test_first_bad_command_holds_zero_volts() -> None:
    assert CommandGuard(limit=10.0).filter(math.nan) == (0.0, CommandStatus.NONFINITE)


def test_bad_policy_and_limit() -> None:
    with pytest.raises(ParameterError, match=r"command\.out_of_range"):
        CommandGuard(limit=10.0, policy="wrap")
    with pytest.raises(ParameterError, match="limit"):
        CommandGuard(limit=0.0)
