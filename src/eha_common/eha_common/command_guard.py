"""Motor-command guard: what the plant does with a command that is not a usable voltage.

    non-finite (NaN, +-Inf)          rejected: the last valid voltage is held            (counted)
    |V| > limit, policy 'clamp'      applied as sign(V) * limit                          (counted)
    |V| > limit, policy 'reject'     rejected: the last valid voltage is held            (counted)

The last valid voltage starts at 0 V. The plant node and the in-process runner use the same guard, so a
bad command has the same effect in both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from eha_common.errors import ParameterError


class CommandStatus(Enum):
    OK = "ok"
    NONFINITE = "nonfinite"
    CLAMPED = "clamped"
    OUT_OF_RANGE = "out_of_range"  # rejected under policy 'reject'


@dataclass
class CommandCounters:
    """How many commands the guard saw, by outcome."""

    received: int = 0
    nonfinite: int = 0
    clamped: int = 0
    out_of_range: int = 0

    @property
    def rejected(self) -> int:
        return self.nonfinite + self.out_of_range


@dataclass
class CommandGuard:
    """Filters motor voltages (V) against a limit (`model.command_limit`) and a policy ('clamp' | 'reject')."""

    limit: float
    policy: str = "clamp"
    last_valid: float = 0.0
    counters: CommandCounters = field(default_factory=CommandCounters)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.limit) and self.limit > 0.0):
            raise ParameterError(f"command limit must be a positive finite voltage, got {self.limit!r}")
        self.set_policy(self.policy)

    def set_policy(self, policy: str) -> None:
        if policy not in ("clamp", "reject"):
            raise ParameterError(f"parameter 'command.out_of_range' = {policy!r}; allowed: 'clamp', 'reject'")
        self.policy = policy

    def filter(self, voltage: float) -> tuple[float, CommandStatus]:
        """The voltage to apply for a received command, and what was done with it."""
        self.counters.received += 1
        v = float(voltage)
        if not math.isfinite(v):
            self.counters.nonfinite += 1
            return self.last_valid, CommandStatus.NONFINITE
        if abs(v) > self.limit:
            if self.policy == "reject":
                self.counters.out_of_range += 1
                return self.last_valid, CommandStatus.OUT_OF_RANGE
            self.counters.clamped += 1
            v = math.copysign(self.limit, v)
            self.last_valid = v
            return v, CommandStatus.CLAMPED
        self.last_valid = v
        return v, CommandStatus.OK

    def reset(self) -> None:
        self.last_valid = 0.0
        self.counters = CommandCounters()
