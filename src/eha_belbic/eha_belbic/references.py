"""Reference trajectories r(t) for the position loop: the seed's Section 5.2 shapes, scaled to the plant.

Shapes (t in s, r in m, rates in m/s; docs/controller.md "Reference trajectories" explains the scaling):

    hold        r(t) = p
    sine        r(t) = c + a sin(2 pi f t + phi)                      (seed Fig 11: 0.7 Hz x 0.4 m)
    saw         r(t) = c + a tri(2 pi f t + phi),  tri(x) = (2/pi) asin(sin x)   (seed Fig 12, a triangle)
    multistep   r(t) = L_i on [i T_h, (i+1) T_h), a raised-cosine blend of length T_tr from L_(i-1)
                (T_tr = 0: ideal steps, seed Fig 13); after the last level: hold it, or start again.

The triangle has the sine's phase convention (tri(0) = 0 rising, peak at a quarter period), so every
default shape starts at its mid level, where the plant starts at rest: no start-up step.

The seed's 0.7 Hz x 0.4 m sine needs 2 pi f a = 1.76 m/s; this plant retracts at most ~0.092 m/s
(relief-limited) and extends at ~0.36 m/s, so it is infeasible. Every generator is therefore checked
against an envelope (`EnvelopeLimits`): positions inside [min_position, max_position] and peak rates
below the extension / retraction speed limits (ideal steps are set-point changes and exempt from the
rate check; a blended step is not). The scenario runner builds generators from parameter mappings with
`reference_from_params`; the controller node does the same from its `reference.*` parameters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from eha_belbic.errors import ReferenceConfigError
from eha_common.schema import ParamSchema, ParamSpec, default_params

REFERENCE_TYPES: tuple[str, ...] = ("sine", "saw", "multistep", "hold")
REFERENCE_PREFIX = "reference."
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class EnvelopeLimits:
    """What a reference may ask of the actuator (m, m/s)."""

    min_position: float
    max_position: float
    max_extension_speed: float  # largest dr/dt > 0
    max_retraction_speed: float  # largest |dr/dt| for dr/dt < 0

    def __post_init__(self) -> None:
        if not self.min_position < self.max_position:
            raise ReferenceConfigError(
                f"parameter 'reference.min_position' ({self.min_position:g} m) must be below "
                f"'reference.max_position' ({self.max_position:g} m)"
            )
        for name in ("max_extension_speed", "max_retraction_speed"):
            if not getattr(self, name) > 0.0:
                raise ReferenceConfigError(f"parameter 'reference.{name}' must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class HoldConfig:
    position: float  # m


@dataclass(frozen=True)
class SineConfig:
    offset: float  # m
    amplitude: float  # m
    frequency: float  # Hz
    phase: float  # rad


@dataclass(frozen=True)
class SawConfig:
    """Symmetric saw (triangle) with the sine's phase convention."""

    offset: float  # m
    amplitude: float  # m
    frequency: float  # Hz
    phase: float  # rad


@dataclass(frozen=True)
class MultiStepConfig:
    levels: tuple[float, ...]  # m, level i is held on [i hold_time, (i+1) hold_time)
    hold_time: float  # s
    transition_time: float  # s, 0 = ideal steps
    repeat: bool  # after the last level: start again from the first (True) or hold the last (False)

    def __post_init__(self) -> None:
        if len(self.levels) == 0:
            raise ReferenceConfigError("parameter 'reference.multistep.levels' must hold at least one level")
        if not self.hold_time > 0.0:
            raise ReferenceConfigError(f"parameter 'reference.multistep.hold_time' = {self.hold_time!r} must be > 0")
        if not 0.0 <= self.transition_time < self.hold_time:
            raise ReferenceConfigError(
                f"parameter 'reference.multistep.transition_time' = {self.transition_time!r} s must be in "
                f"[0, hold_time = {self.hold_time!r} s)"
            )


ShapeConfig = HoldConfig | SineConfig | SawConfig | MultiStepConfig


class Reference(Protocol):
    """A position reference: value and rate at time t (s), its range and its peak rates."""

    config: ShapeConfig

    def value(self, t: float) -> float: ...

    def rate(self, t: float) -> float: ...

    def bounds(self) -> tuple[float, float]: ...

    def peak_rates(self) -> tuple[float, float]: ...


class HoldReference:
    """r(t) = position."""

    def __init__(self, config: HoldConfig) -> None:
        self.config = config
        self._p = float(config.position)

    def value(self, t: float) -> float:
        return self._p

    def rate(self, t: float) -> float:
        return 0.0

    def bounds(self) -> tuple[float, float]:
        return self._p, self._p

    def peak_rates(self) -> tuple[float, float]:
        """(largest rise rate, largest fall rate magnitude) in m/s."""
        return 0.0, 0.0

    def __call__(self, t: float) -> float:
        return self._p


class SineReference:
    """r(t) = offset + amplitude sin(2 pi f t + phase); dr/dt = 2 pi f amplitude cos(...)."""

    def __init__(self, config: SineConfig) -> None:
        self.config = config
        self._c = float(config.offset)
        self._a = float(config.amplitude)
        self._w = _TWO_PI * float(config.frequency)
        self._phi = float(config.phase)

    def value(self, t: float) -> float:
        return self._c + self._a * math.sin(self._w * t + self._phi)

    def rate(self, t: float) -> float:
        return self._a * self._w * math.cos(self._w * t + self._phi)

    def bounds(self) -> tuple[float, float]:
        a = abs(self._a) if self._w > 0.0 else abs(self._a * math.sin(self._phi))
        return self._c - a, self._c + a

    def peak_rates(self) -> tuple[float, float]:
        peak = abs(self._a) * self._w
        return peak, peak

    def __call__(self, t: float) -> float:
        return self.value(t)


class SawReference:
    """r(t) = offset + amplitude tri(2 pi f t + phase), tri(x) = (2/pi) asin(sin x): |dr/dt| = 4 f amplitude."""

    def __init__(self, config: SawConfig) -> None:
        self.config = config
        self._c = float(config.offset)
        self._a = float(config.amplitude)
        self._f = float(config.frequency)
        self._phi = float(config.phase)

    def _cycle(self, t: float) -> float:
        # Position in the period as a fraction in [0, 1): 0 = mid level rising, 0.25 = top, 0.75 = bottom.
        return (self._f * t + self._phi / _TWO_PI) % 1.0

    def value(self, t: float) -> float:
        s = self._cycle(t)
        if s < 0.25:
            tri = 4.0 * s
        elif s < 0.75:
            tri = 2.0 - 4.0 * s
        else:
            tri = 4.0 * s - 4.0
        return self._c + self._a * tri

    def rate(self, t: float) -> float:
        s = self._cycle(t)
        slope = 4.0 * self._a * self._f
        return -slope if 0.25 <= s < 0.75 else slope

    def bounds(self) -> tuple[float, float]:
        a = abs(self._a)
        return self._c - a, self._c + a

    def peak_rates(self) -> tuple[float, float]:
        peak = 4.0 * abs(self._a) * self._f
        return peak, peak

    def __call__(self, t: float) -> float:
        return self.value(t)


class MultiStepReference:
    """Levels held for hold_time each; steps ideal (transition_time = 0) or raised-cosine blends

    r(t) = L_(i-1) + (L_i - L_(i-1)) (1 - cos(pi s)) / 2,   s = (t - i T_h) / T_tr in [0, 1],

    whose peak rate is pi |L_i - L_(i-1)| / (2 T_tr). Before t = 0 the first level holds.
    """

    def __init__(self, config: MultiStepConfig) -> None:
        self.config = config
        self._levels = tuple(float(v) for v in config.levels)
        self._hold = float(config.hold_time)
        self._tr = float(config.transition_time)
        self._repeat = bool(config.repeat)

    def _index(self, t: float) -> tuple[int, float]:
        """Segment number i (unbounded when repeating) and the time since it began."""
        if t <= 0.0:
            return 0, 0.0
        i = int(t // self._hold)
        return i, t - i * self._hold

    def _level(self, i: int) -> float:
        n = len(self._levels)
        if self._repeat:
            return self._levels[i % n]
        return self._levels[min(i, n - 1)]

    def value(self, t: float) -> float:
        i, since = self._index(t)
        new = self._level(i)
        if i == 0 or self._tr <= 0.0 or since >= self._tr:
            return new
        old = self._level(i - 1)
        return old + (new - old) * 0.5 * (1.0 - math.cos(math.pi * since / self._tr))

    def rate(self, t: float) -> float:
        i, since = self._index(t)
        if i == 0 or self._tr <= 0.0 or since >= self._tr:
            return 0.0  # an ideal step's rate is a Dirac: not representable, reported as 0
        old, new = self._level(i - 1), self._level(i)
        return (new - old) * 0.5 * math.pi / self._tr * math.sin(math.pi * since / self._tr)

    def step_times(self, duration: float) -> list[tuple[float, float, float]]:
        """(time, from level, to level) of every level change in [0, duration] (equal levels skipped)."""
        out = []
        i = 1
        while i * self._hold <= duration:
            old, new = self._level(i - 1), self._level(i)
            if new != old:
                out.append((i * self._hold, old, new))
            if not self._repeat and i >= len(self._levels) - 1:
                break
            i += 1
        return out

    def bounds(self) -> tuple[float, float]:
        return min(self._levels), max(self._levels)

    def _jumps(self) -> list[float]:
        lv = self._levels
        jumps = [lv[i] - lv[i - 1] for i in range(1, len(lv))]
        if self._repeat and len(lv) > 1:
            jumps.append(lv[0] - lv[-1])
        return jumps

    def peak_rates(self) -> tuple[float, float]:
        """Peak rates of the blends; ideal steps (transition_time = 0) are set-point jumps and report 0."""
        if self._tr <= 0.0:
            return 0.0, 0.0
        k = 0.5 * math.pi / self._tr
        rise = max((j * k for j in self._jumps() if j > 0.0), default=0.0)
        fall = max((-j * k for j in self._jumps() if j < 0.0), default=0.0)
        return rise, fall

    def __call__(self, t: float) -> float:
        return self.value(t)


AnyReference = HoldReference | SineReference | SawReference | MultiStepReference


def make_reference(config: ShapeConfig) -> AnyReference:
    """The generator of a shape configuration."""
    if isinstance(config, HoldConfig):
        return HoldReference(config)
    if isinstance(config, SineConfig):
        return SineReference(config)
    if isinstance(config, SawConfig):
        return SawReference(config)
    return MultiStepReference(config)


def check_envelope(ref: AnyReference, limits: EnvelopeLimits, kind: str) -> None:
    """Raise ReferenceConfigError naming the violated limit when `ref` leaves the envelope."""
    lo, hi = ref.bounds()
    if lo < limits.min_position or hi > limits.max_position:
        raise ReferenceConfigError(
            f"reference '{kind}' spans [{lo:.4g}, {hi:.4g}] m, outside the allowed positions "
            f"[reference.min_position, reference.max_position] = [{limits.min_position:g}, {limits.max_position:g}] m"
        )
    rise, fall = ref.peak_rates()
    if rise > limits.max_extension_speed:
        raise ReferenceConfigError(
            f"reference '{kind}' rises at up to {rise:.4g} m/s, faster than "
            f"reference.max_extension_speed = {limits.max_extension_speed:g} m/s (the plant cannot follow)"
        )
    if fall > limits.max_retraction_speed:
        raise ReferenceConfigError(
            f"reference '{kind}' falls at up to {fall:.4g} m/s, faster than "
            f"reference.max_retraction_speed = {limits.max_retraction_speed:g} m/s (the plant cannot follow)"
        )


# ---- parameters ------------------------------------------------------------------------------------------

_SHAPE_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("type", "string", "reference shape generated by the controller", choices=REFERENCE_TYPES),
    ParamSpec("hold.position", "double", "hold: constant position", "m", -10.0, 10.0),
    ParamSpec("sine.offset", "double", "sine: mid level c", "m", -10.0, 10.0),
    ParamSpec("sine.amplitude", "double", "sine: amplitude a", "m", 0.0, 10.0),
    ParamSpec("sine.frequency", "double", "sine: frequency f", "Hz", 0.0, 100.0),
    ParamSpec("sine.phase", "double", "sine: phase phi at t = 0", "rad", -100.0, 100.0),
    ParamSpec("saw.offset", "double", "saw (triangle): mid level c", "m", -10.0, 10.0),
    ParamSpec("saw.amplitude", "double", "saw (triangle): amplitude a (half the peak-to-peak)", "m", 0.0, 10.0),
    ParamSpec("saw.frequency", "double", "saw (triangle): frequency f", "Hz", 0.0, 100.0),
    ParamSpec("saw.phase", "double", "saw (triangle): phase at t = 0 (sine convention: 0 = mid, rising)", "rad"),
    ParamSpec("multistep.levels", "double_array", "multi-step: levels held in turn", "m", -10.0, 10.0),
    ParamSpec("multistep.hold_time", "double", "multi-step: time each level is held", "s", 1e-3, 1e4),
    ParamSpec(
        "multistep.transition_time", "double", "multi-step: raised-cosine blend length (0 = ideal)", "s", 0.0, 1e4
    ),
    ParamSpec("multistep.repeat", "bool", "multi-step: start again after the last level (else hold it)"),
    ParamSpec("min_position", "double", "envelope: lowest position a reference may ask for", "m", -10.0, 10.0),
    ParamSpec("max_position", "double", "envelope: highest position a reference may ask for", "m", -10.0, 10.0),
    ParamSpec("max_extension_speed", "double", "envelope: fastest rise a reference may ask for", "m/s", 1e-6, 100.0),
    ParamSpec("max_retraction_speed", "double", "envelope: fastest fall a reference may ask for", "m/s", 1e-6, 100.0),
)
_NODE_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "source",
        "string",
        "internal: generate the reference; topic: follow topics.REFERENCE (matched by stamp)",
        choices=("internal", "topic"),
    ),
    ParamSpec(
        "time_origin",
        "string",
        "reference time: auto (stamp in lockstep, first_sample in realtime) | stamp (t = feedback stamp, sim time"
        " in lockstep) | first_sample (t = stamp - first stamp: t = 0 at the first feedback sample)",
        choices=("auto", "stamp", "first_sample"),
    ),
)
REFERENCE_SPECS: tuple[ParamSpec, ...] = _SHAPE_SPECS + _NODE_SPECS
"""The `reference.*` parameters of the controller node, names without the prefix."""

REFERENCE_SCHEMA = ParamSchema("controller.reference", REFERENCE_SPECS)


def reference_section(params: Mapping[str, Any], prefix: str = REFERENCE_PREFIX) -> dict[str, Any]:
    """The `reference.*` entries of a node parameter mapping, prefix stripped."""
    return {k[len(prefix) :]: v for k, v in params.items() if k.startswith(prefix)}


def default_reference_params() -> dict[str, Any]:
    """The `reference.*` defaults of config/controller.yaml, prefix stripped."""
    return reference_section(default_params("controller"))


def limits_from_params(values: Mapping[str, Any]) -> EnvelopeLimits:
    return EnvelopeLimits(
        min_position=float(values["min_position"]),
        max_position=float(values["max_position"]),
        max_extension_speed=float(values["max_extension_speed"]),
        max_retraction_speed=float(values["max_retraction_speed"]),
    )


def shape_from_params(values: Mapping[str, Any]) -> ShapeConfig:
    """Typed configuration of the shape named by values['type'] (values already validated)."""
    kind = values["type"]
    if kind == "hold":
        return HoldConfig(position=float(values["hold.position"]))
    if kind == "sine":
        return SineConfig(
            offset=float(values["sine.offset"]),
            amplitude=float(values["sine.amplitude"]),
            frequency=float(values["sine.frequency"]),
            phase=float(values["sine.phase"]),
        )
    if kind == "saw":
        return SawConfig(
            offset=float(values["saw.offset"]),
            amplitude=float(values["saw.amplitude"]),
            frequency=float(values["saw.frequency"]),
            phase=float(values["saw.phase"]),
        )
    return MultiStepConfig(
        levels=tuple(float(v) for v in values["multistep.levels"]),
        hold_time=float(values["multistep.hold_time"]),
        transition_time=float(values["multistep.transition_time"]),
        repeat=bool(values["multistep.repeat"]),
    )


def validate_reference_params(values: Mapping[str, Any]) -> dict[str, Any]:
    """Validate a complete `reference.*` section (prefix stripped): types, ranges, shape and envelope."""
    checked = REFERENCE_SCHEMA.validate(values)
    build_reference(checked)
    return checked


def build_reference(checked: Mapping[str, Any]) -> AnyReference:
    """Generator from a schema-checked section; raises ReferenceConfigError outside the envelope."""
    ref = make_reference(shape_from_params(checked))
    check_envelope(ref, limits_from_params(checked), str(checked["type"]))
    return ref


def reference_from_params(mapping: Mapping[str, Any], *, fill_defaults: bool = True) -> AnyReference:
    """A reference generator from parameters, as the scenario runner and the controller node hold them.

    `mapping` is either a node parameter mapping with `reference.*` names (other names are ignored) or the
    reference section itself (names without the prefix, e.g. {'type': 'sine', 'sine.amplitude': 0.05}).
    Missing names take their defaults from config/controller.yaml unless `fill_defaults` is False.
    Unknown names, wrong types, out-of-range values and references outside the envelope raise a
    ParameterError (ReferenceConfigError for the envelope) naming the parameter.
    """
    section = reference_section(mapping) if any(k.startswith(REFERENCE_PREFIX) for k in mapping) else dict(mapping)
    values = default_reference_params() if fill_defaults else {}
    values.update(section)
    return build_reference(REFERENCE_SCHEMA.validate(values))
