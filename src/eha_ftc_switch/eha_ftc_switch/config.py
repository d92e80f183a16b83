"""Parameter schema of the ftc_switch node and the typed, frozen configuration of the switch core.

Defaults live in `config/ftc_switch.yaml` (`ftc_switch: ros__parameters:`); docs/ftc_switch.md explains
every rule these parameters tune.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from enum import StrEnum
from typing import Any

from eha_common.errors import UnknownParameterError
from eha_common.schema import ParamSchema, ParamSpec, default_params
from eha_common.sources import OBSERVER, PLANT, guard_specs
from eha_ftc_switch.errors import SwitchConfigError

NODE_NAME = "ftc_switch"
CLOCK_MODE = "clock_mode"
# Parameters renamed since an earlier release: old name -> new name. A user still passing the old name gets
# an error naming the new one (one spelling for the clock setting on every node: `clock_mode`, issue 26).
RENAMED: Mapping[str, str] = {"sync": CLOCK_MODE}


class ReturnPolicy(StrEnum):
    """What the switch does once the fault flag clears after it has switched to the estimate."""

    LATCH = "latch"  # stay on the estimate until an operator reset (seed behaviour, safest)
    RETURN = "return"  # go back to the sensor after a clean, bumpless dwell


class ClockMode(StrEnum):
    """The graph's clock (`clock_mode`, as on every eha node), and so how the node matches its three inputs of
    one sample (docs/architecture.md, lockstep)."""

    LOCKSTEP = "lockstep"  # wait for sensor, estimate and fault message of the same stamp
    REALTIME = "realtime"  # wait at most `realtime_wait`, then use the freshest observer output


SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "enabled",
        "bool",
        "FTC on; false = always the sensor (the seed's 'without FTC' comparison runs)",
    ),
    ParamSpec(
        CLOCK_MODE,
        "string",
        "the graph's clock, as on every eha node: lockstep (sim-time stamps on the sample grid; wait for all "
        "three inputs of a stamp) or realtime (wall-clock stamps; bounded wait). Formerly 'sync'",
        choices=tuple(m.value for m in ClockMode),
        read_only=True,
    ),
    ParamSpec(
        "return_policy",
        "string",
        "after the flag clears: latch (stay on the estimate) or return (sensor after a clean dwell)",
        choices=tuple(p.value for p in ReturnPolicy),
    ),
    ParamSpec(
        "return_after_samples",
        "integer",
        "return policy: consecutive clean samples (flag 0, sensor finite and near the estimate) before returning",
        "samples",
        1,
        10_000_000,
    ),
    ParamSpec(
        "return_max_deviation",
        "double",
        "largest |sensor - estimate| that counts as a clean sample (bumpless return)",
        "m",
        0.0,
        1.0,
    ),
    ParamSpec(
        "max_missing_sensor_samples",
        "integer",
        "consecutive missing sensor samples bridged with the estimate before the sensor counts as faulty",
        "samples",
        0,
        1000,
    ),
    ParamSpec(
        "max_hold_samples",
        "integer",
        "samples the last forwarded feedback is held when the trusted source is unusable; then nothing",
        "samples",
        0,
        1000,
    ),
    ParamSpec(
        "max_estimate_age",
        "double",
        "an observer output older than this (stamp time) is stale and never used",
        "s",
        0.0,
        1.0,
    ),
    ParamSpec(
        "extrapolate_estimate",
        "bool",
        "advance an older estimate to the sample time with its velocity: x + v (t_k - t_est)",
    ),
    ParamSpec(
        "realtime_wait",
        "double",
        "realtime: wall time a sample waits for its missing inputs before it is decided",
        "s",
        0.0,
        1.0,
    ),
    ParamSpec(
        "sensor_grace",
        "double",
        "wall time a sample whose observer outputs are in still waits for its sensor sample (dropout)",
        "s",
        0.0,
        1.0,
    ),
    ParamSpec(
        "lockstep_timeout",
        "double",
        "lockstep: wall time a sample waits for a missing input (observer dead) before it is decided; 0 = forever",
        "s",
        0.0,
        3600.0,
    ),
    ParamSpec("diagnostics_period", "double", "period of the /diagnostics status", "s", 0.01, 60.0),
    ParamSpec(
        "sensor_min",
        "double",
        "lowest plausible sensor position; a reading below is fault evidence like a non-finite one (rule 2)",
        "m",
        -100.0,
        100.0,
    ),
    ParamSpec(
        "sensor_max",
        "double",
        "highest plausible sensor position; a reading above is fault evidence like a non-finite one (rule 2)",
        "m",
        -100.0,
        100.0,
    ),
    ParamSpec(
        "allow_runtime_disable",
        "bool",
        "whether a runtime parameter set may switch `enabled` off (false: only a restart with enabled: false can)",
        read_only=True,
    ),
    ParamSpec(
        "input_timeout",
        "double",
        "wall time without a message on an input (sensor, estimate, fault) before /diagnostics reports it silent",
        "s",
        0.001,
        3600.0,
    ),
    *guard_specs((PLANT, OBSERVER), sample_period=True),  # sources.*, stamps.tolerance (docs/security.md)
)


def check_renamed(names: Iterable[str]) -> None:
    """UnknownParameterError naming the new name when `names` holds a renamed parameter (RENAMED)."""
    for name in names:
        new = RENAMED.get(name)
        if new is not None:
            raise UnknownParameterError(
                f"parameter '{name}' of node '{NODE_NAME}' is now '{new}' (one spelling on every eha node): "
                f"use '{new}' instead, e.g. -p {new}:=realtime or '{new}: realtime' in a params file"
            )


class _SwitchSchema(ParamSchema):
    """The switch's schema: a renamed parameter is refused with its new name before the generic checks."""

    def validate_one(self, name: str, value: Any) -> Any:
        check_renamed((name,))
        return super().validate_one(name, value)

    def validate(self, values: Mapping[str, Any]) -> dict[str, Any]:
        check_renamed(values)
        return super().validate(values)


SCHEMA: ParamSchema = _SwitchSchema(NODE_NAME, SPECS)


@dataclass(frozen=True)
class SwitchConfig:
    """Rules of the flag switch (docs/ftc_switch.md). Units: samples, metres, seconds."""

    enabled: bool
    return_policy: ReturnPolicy
    return_after_samples: int
    return_max_deviation: float
    max_missing_sensor_samples: int
    max_hold_samples: int
    max_estimate_age: float
    extrapolate_estimate: bool
    sensor_min: float = -math.inf  # m, plausible sensor range (rule 2): outside = fault evidence
    sensor_max: float = math.inf

    def __post_init__(self) -> None:
        if not isinstance(self.return_policy, ReturnPolicy):
            raise SwitchConfigError(f"return_policy must be a ReturnPolicy, got {self.return_policy!r}")
        if self.return_after_samples < 1:
            raise SwitchConfigError(f"parameter 'return_after_samples' = {self.return_after_samples} must be >= 1")
        if self.max_missing_sensor_samples < 0:
            raise SwitchConfigError(
                f"parameter 'max_missing_sensor_samples' = {self.max_missing_sensor_samples} must be >= 0"
            )
        if self.max_hold_samples < 0:
            raise SwitchConfigError(f"parameter 'max_hold_samples' = {self.max_hold_samples} must be >= 0")
        if not self.return_max_deviation >= 0.0:
            raise SwitchConfigError(f"parameter 'return_max_deviation' = {self.return_max_deviation} must be >= 0")
        if not self.max_estimate_age >= 0.0:
            raise SwitchConfigError(f"parameter 'max_estimate_age' = {self.max_estimate_age} must be >= 0")
        if not self.sensor_min < self.sensor_max:
            raise SwitchConfigError(
                f"parameters 'sensor_min' = {self.sensor_min} and 'sensor_max' = {self.sensor_max}: need min < max"
            )

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> SwitchConfig:
        """Build from a validated node parameter mapping (extra node-only names are ignored)."""
        return cls(
            enabled=bool(values["enabled"]),
            return_policy=ReturnPolicy(values["return_policy"]),
            return_after_samples=int(values["return_after_samples"]),
            return_max_deviation=float(values["return_max_deviation"]),
            max_missing_sensor_samples=int(values["max_missing_sensor_samples"]),
            max_hold_samples=int(values["max_hold_samples"]),
            max_estimate_age=float(values["max_estimate_age"]),
            extrapolate_estimate=bool(values["extrapolate_estimate"]),
            sensor_min=float(values.get("sensor_min", -math.inf)),
            sensor_max=float(values.get("sensor_max", math.inf)),
        )

    @classmethod
    def from_config(cls, overrides: Mapping[str, Any] | None = None) -> SwitchConfig:
        """Defaults from `config/ftc_switch.yaml`, with optional overrides (validated by the schema)."""
        return cls.from_params(load_params(overrides))

    def replace(self, **changes: Any) -> SwitchConfig:
        values = asdict(self)
        values.update(changes)
        if isinstance(values["return_policy"], str):
            values["return_policy"] = ReturnPolicy(values["return_policy"])
        return SwitchConfig(**values)


@dataclass(frozen=True)
class MatchConfig:
    """How the node's stamp matcher waits for inputs (seconds of wall time)."""

    clock_mode: ClockMode
    realtime_wait: float
    lockstep_timeout: float  # 0 = wait forever
    sensor_grace: float = 0.02  # s a sample with both observer outputs waits for its sensor sample

    @property
    def wait_s(self) -> float | None:
        """Wall time a sample may wait for missing inputs; None = forever."""
        if self.clock_mode is ClockMode.REALTIME:
            return self.realtime_wait
        return self.lockstep_timeout if self.lockstep_timeout > 0.0 else None

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> MatchConfig:
        return cls(
            clock_mode=ClockMode(values[CLOCK_MODE]),
            realtime_wait=float(values["realtime_wait"]),
            lockstep_timeout=float(values["lockstep_timeout"]),
            sensor_grace=float(values["sensor_grace"]),
        )


def load_params(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The validated full parameter set: `config/ftc_switch.yaml` defaults updated with `overrides`."""
    values = default_params(NODE_NAME)
    values.update(overrides or {})
    return SCHEMA.validate(values)
