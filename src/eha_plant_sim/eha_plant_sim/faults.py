"""Sensor fault injector: typed, frozen fault specifications and their sample-by-sample composition.

A fault acts on one sensor channel (`position`, `p1`, `p_head`, `p_rod`; eha_plant_sim.sensors.CHANNELS)
during the window start <= t_k < end (s, sim time from the start of the run; `end` may be +inf = never
ends). Kinds (seed Section 5.2: additive fault from t = 15 s, gain 0 at t = 9 s, gain 0.7 at t = 12 s):

    kind        parameters              term (u = unit of the sensor: m or Pa)
    step        value [u]               additive  a = value
    ramp        rate [u/s]              additive  a = rate (t - start)                          (drift)
    sine        amplitude [u],          additive  a = amplitude sin(2 pi frequency (t - start) + phase)
                frequency [Hz], phase [rad]
    noise       std [u]                 additive  a = std n,  n ~ N(0, 1)                       (noise burst)
    gain        value [1]               multiplicative  g = value   (0 = dead sensor, 0.7 = 30 % degraded)
    nonfinite   replacement             the reading becomes NaN, +Inf or -Inf
    stuck       -                       the reading holds its last value
    dropout     -                       no sample is published on the channel

Composition (per channel, per sample k; y_h = healthy noisy reading of eha_plant_sim.sensors):

    1. y = z + (prod of active gains) * (y_h - z)      the sensor's scale about its zero z (its noise scales
                                                       with it); z = `sensors.position_zero` for the position
                                                       (the sensor measures x - z), 0 for the gauge pressures
    2. y = y + (sum of active additive terms)          bias, drift, interference on the output
    3. y = replacement of the first active nonfinite   corrupted value (ADC / driver)
    4. y = held value while any stuck fault is active  frozen output; held = channel output (after 1-4)
                                                       of the previous sample, latched on the first
                                                       stuck sample (the current one at k = 0)
    5. valid = False while any dropout is active       the sample is not published

This order is fixed (not the configuration order): a stuck sensor shows nothing of a later offset, a dead
(gain 0) sensor still shows an additive offset. The injected fault value of a channel is y - y_h (NaN when
the sample is dropped). Noise-burst draws come from the injector's own generator: one standard normal per
active noise fault per sample, in configuration order, so adding a noise burst never changes the healthy
noise sequence.

Configuration uses ROS-compatible flattened parameter names (docs/plant_sim.md):

    faults.names: ['f1']
    faults.f1.kind: 'gain'        faults.f1.sensor: 'position'     faults.f1.start: 9.0
    faults.f1.end: .inf           faults.f1.value: 0.0
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from eha_common.schema import ParamType
from eha_plant_sim.errors import FaultSpecError
from eha_plant_sim.sensors import CHANNELS, NCH

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

PREFIX = "faults."
NAMES_KEY = "faults.names"
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
REPLACEMENTS: dict[str, float] = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}
ALL_VALID = np.ones(NCH, dtype=np.bool_)
ALL_VALID.setflags(write=False)


@dataclass(frozen=True)
class FaultKey:
    """One configuration key of a fault (`faults.<name>.<key>`): type, range, unit, default."""

    key: str
    type: ParamType
    description: str
    unit: str = ""
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] = ()
    required: bool = True
    default: Any = None
    allow_inf: bool = False  # +inf accepted (open end of the window)


_SENSOR_UNIT = "m or Pa (sensor unit)"


@dataclass(frozen=True, kw_only=True)
class FaultSpec:
    """Base of every fault kind: name, sensor channel and active window [start, end) in s.

    Subclasses add their parameters; `KEYS` lists the configuration keys of the kind (beyond the common
    ones), in the same order and with the same names as the dataclass fields.
    """

    KIND: ClassVar[str] = ""
    KEYS: ClassVar[tuple[FaultKey, ...]] = ()

    name: str
    sensor: str = "position"
    start: float
    end: float = math.inf

    def __post_init__(self) -> None:
        where = f"fault '{self.name}'"
        if type(self) not in FAULT_KINDS.values():
            raise FaultSpecError(f"{where}: build a fault of a concrete kind ({', '.join(FAULT_KINDS)})")
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise FaultSpecError(
                f"fault name {self.name!r} is not allowed: use a letter followed by letters, digits or '_'"
            )
        if self.sensor not in CHANNELS:
            raise FaultSpecError(f"{where}: sensor {self.sensor!r} is unknown; allowed: {', '.join(CHANNELS)}")
        for attr in ("start", "end"):
            value = getattr(self, attr)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise FaultSpecError(f"{where}: {attr} = {value!r} must be a number of seconds")
        if not (math.isfinite(self.start) and self.start >= 0.0):
            raise FaultSpecError(f"{where}: start = {self.start!r} s must be finite and >= 0")
        if math.isnan(self.end) or not self.end > self.start:
            raise FaultSpecError(
                f"{where}: end = {self.end!r} s must be later than start = {self.start!r} s (.inf = never ends)"
            )
        for key in self.KEYS:
            value = getattr(self, key.key)
            if key.type == "double":
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise FaultSpecError(f"{where}: {key.key} = {value!r} must be a number ({key.description})")
                if not math.isfinite(value):
                    raise FaultSpecError(f"{where}: {key.key} = {value!r} must be finite")
                if key.min is not None and value < key.min:
                    raise FaultSpecError(f"{where}: {key.key} = {value!r} must be >= {key.min:g}")
                if key.max is not None and value > key.max:
                    raise FaultSpecError(f"{where}: {key.key} = {value!r} must be <= {key.max:g}")
            if key.choices and value not in key.choices:
                raise FaultSpecError(
                    f"{where}: {key.key} = {value!r} is not allowed; allowed: {', '.join(map(repr, key.choices))}"
                )

    @property
    def kind(self) -> str:
        return self.KIND

    @property
    def channel(self) -> int:
        """Index of the sensor in CHANNELS."""
        return CHANNELS.index(self.sensor)

    def active(self, t: float) -> bool:
        """True at sample time t (s) when start <= t < end."""
        return self.start <= t < self.end

    def to_params(self) -> dict[str, Any]:
        """Flattened parameters `faults.<name>.<key>` of this fault (without `faults.names`)."""
        base = f"{PREFIX}{self.name}."
        out: dict[str, Any] = {base + "kind": self.KIND, base + "sensor": self.sensor}
        out[base + "start"] = self.start
        out[base + "end"] = self.end
        for key in self.KEYS:
            out[base + key.key] = getattr(self, key.key)
        return out


@dataclass(frozen=True, kw_only=True)
class StepFault(FaultSpec):
    """Additive step (bias): reading + value."""

    KIND: ClassVar[str] = "step"
    KEYS: ClassVar[tuple[FaultKey, ...]] = (FaultKey("value", "double", "additive offset", _SENSOR_UNIT),)
    value: float


@dataclass(frozen=True, kw_only=True)
class RampFault(FaultSpec):
    """Additive ramp (drift): reading + rate (t - start)."""

    KIND: ClassVar[str] = "ramp"
    KEYS: ClassVar[tuple[FaultKey, ...]] = (FaultKey("rate", "double", "drift rate", "sensor unit per s"),)
    rate: float


@dataclass(frozen=True, kw_only=True)
class SineFault(FaultSpec):
    """Additive sinusoid: reading + amplitude sin(2 pi frequency (t - start) + phase)."""

    KIND: ClassVar[str] = "sine"
    KEYS: ClassVar[tuple[FaultKey, ...]] = (
        FaultKey("amplitude", "double", "sinusoid amplitude", _SENSOR_UNIT),
        FaultKey("frequency", "double", "sinusoid frequency", "Hz", 0.0, 1e6),
        FaultKey("phase", "double", "phase at the onset", "rad", required=False, default=0.0),
    )
    amplitude: float
    frequency: float
    phase: float = 0.0


@dataclass(frozen=True, kw_only=True)
class NoiseFault(FaultSpec):
    """Noise burst: reading + std n with n ~ N(0, 1) drawn from the injector's generator."""

    KIND: ClassVar[str] = "noise"
    KEYS: ClassVar[tuple[FaultKey, ...]] = (FaultKey("std", "double", "extra noise std", _SENSOR_UNIT, 0.0),)
    std: float


@dataclass(frozen=True, kw_only=True)
class GainFault(FaultSpec):
    """Multiplicative gain: value * reading (0 = dead sensor, 0.7 = degraded by 30 %)."""

    KIND: ClassVar[str] = "gain"
    KEYS: ClassVar[tuple[FaultKey, ...]] = (FaultKey("value", "double", "sensor gain factor", "1"),)
    value: float


@dataclass(frozen=True, kw_only=True)
class NonFiniteFault(FaultSpec):
    """The reading is replaced by NaN, +Inf or -Inf (a corrupted value is published)."""

    KIND: ClassVar[str] = "nonfinite"
    KEYS: ClassVar[tuple[FaultKey, ...]] = (
        FaultKey(
            "replacement",
            "string",
            "value published instead of the reading",
            choices=tuple(REPLACEMENTS),
            required=False,
            default="nan",
        ),
    )
    replacement: str = "nan"

    @property
    def replacement_value(self) -> float:
        return REPLACEMENTS[self.replacement]


@dataclass(frozen=True, kw_only=True)
class StuckFault(FaultSpec):
    """Stuck-at: the reading holds the last value before the onset."""

    KIND: ClassVar[str] = "stuck"


@dataclass(frozen=True, kw_only=True)
class DropoutFault(FaultSpec):
    """Dropout: no sample is published on the channel."""

    KIND: ClassVar[str] = "dropout"


FAULT_KINDS: dict[str, type[FaultSpec]] = {
    cls.KIND: cls
    for cls in (StepFault, RampFault, SineFault, NoiseFault, GainFault, NonFiniteFault, StuckFault, DropoutFault)
}

COMMON_KEYS: tuple[FaultKey, ...] = (
    FaultKey("kind", "string", "fault kind", choices=tuple(FAULT_KINDS)),
    FaultKey("sensor", "string", "sensor channel", choices=CHANNELS, required=False, default="position"),
    FaultKey("start", "double", "onset (sim time from the start of the run)", "s", 0.0, None),
    FaultKey(
        "end",
        "double",
        "end of the window, exclusive (.inf = never ends)",
        "s",
        0.0,
        None,
        required=False,
        default=math.inf,
        allow_inf=True,
    ),
)


def keys_of(kind: str) -> tuple[FaultKey, ...]:
    """All configuration keys of a fault kind (common keys first)."""
    cls = FAULT_KINDS.get(kind)
    if cls is None:
        raise FaultSpecError(f"fault kind {kind!r} is unknown; allowed: {', '.join(FAULT_KINDS)}")
    return COMMON_KEYS + cls.KEYS


def _suggest(word: str, options: Sequence[str]) -> str:
    import difflib

    close = difflib.get_close_matches(word, list(options), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def fault_names(params: Mapping[str, Any]) -> tuple[str, ...]:
    """The fault names of a flattened parameter mapping (`faults.names`, empty when absent)."""
    raw = params.get(NAMES_KEY, ())
    if raw is None:
        return ()
    if isinstance(raw, str) or not all(isinstance(n, str) for n in raw):
        raise FaultSpecError(f"parameter '{NAMES_KEY}' must be a list of strings, got {raw!r}")
    names = tuple(raw)
    seen: set[str] = set()
    for n in names:
        if not _NAME_RE.match(n):
            raise FaultSpecError(
                f"fault name {n!r} in '{NAMES_KEY}' is not allowed: use a letter followed by letters, digits or '_'"
            )
        if n in seen:
            raise FaultSpecError(f"fault name {n!r} appears twice in '{NAMES_KEY}'")
        seen.add(n)
    return names


def check_fault_keys(params: Mapping[str, Any]) -> None:
    """Reject every `faults.*` key that belongs to no listed fault or is not a key of its fault's kind.

    The messages name the offending keys, the fault and what is allowed (typos must not pass silently).
    """
    names = fault_names(params)
    kinds: dict[str, str] = {}
    for n in names:
        kind = params.get(f"{PREFIX}{n}.kind")
        if kind is None:
            raise FaultSpecError(f"fault '{n}' (listed in '{NAMES_KEY}') has no '{PREFIX}{n}.kind'")
        if kind not in FAULT_KINDS:
            raise FaultSpecError(
                f"parameter '{PREFIX}{n}.kind' = {kind!r} is unknown{_suggest(str(kind), list(FAULT_KINDS))}; "
                f"allowed: {', '.join(FAULT_KINDS)}"
            )
        kinds[n] = kind
    orphans: list[str] = []
    bad: dict[str, list[str]] = {}
    for full in params:
        if not full.startswith(PREFIX) or full == NAMES_KEY:
            continue
        rest = full[len(PREFIX) :]
        fault, _, key = rest.partition(".")
        if fault not in kinds:
            orphans.append(full)
            continue
        allowed = [k.key for k in keys_of(kinds[fault])]
        if key not in allowed:
            bad.setdefault(fault, []).append(key)
    if orphans:
        raise FaultSpecError(
            f"parameter(s) {', '.join(repr(o) for o in sorted(orphans))} belong to no fault listed in "
            f"'{NAMES_KEY}' ({list(names)}); add the fault's name there or fix the prefix"
        )
    if bad:
        fault, keys = next(iter(bad.items()))
        allowed = [k.key for k in keys_of(kinds[fault])]
        hints = "".join(_suggest(k, allowed) for k in keys[:1])
        raise FaultSpecError(
            f"fault '{fault}' (kind '{kinds[fault]}') has unknown key(s) {', '.join(repr(k) for k in keys)}"
            f"{hints}; allowed: {', '.join(allowed)}"
        )


def fill_fault_defaults(params: Mapping[str, Any]) -> dict[str, Any]:
    """Copy of `params` with the optional keys of every listed fault set to their defaults where absent.

    Raises FaultSpecError naming a missing required key.
    """
    check_fault_keys(params)
    out = dict(params)
    for n in fault_names(params):
        kind = str(params[f"{PREFIX}{n}.kind"])
        for key in keys_of(kind):
            full = f"{PREFIX}{n}.{key.key}"
            if full in out:
                continue
            if key.required:
                raise FaultSpecError(f"fault '{n}' (kind '{kind}') is missing '{full}' ({key.description})")
            out[full] = key.default
    return out


def _number(full: str, value: Any, key: FaultKey) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FaultSpecError(f"parameter '{full}' = {value!r} must be a number ({key.description})")
    x = float(value)
    if math.isnan(x) or (math.isinf(x) and not (key.allow_inf and x > 0)):
        raise FaultSpecError(f"parameter '{full}' = {value!r} must be finite" + (" or .inf" if key.allow_inf else ""))
    return x


def specs_from_params(params: Mapping[str, Any]) -> tuple[FaultSpec, ...]:
    """Typed fault specifications from flattened parameters (`faults.names`, `faults.<name>.<key>`).

    Entries of other prefixes are ignored; missing optional keys take their defaults. Raises
    FaultSpecError naming the fault and key on any problem.
    """
    filled = fill_fault_defaults(params)
    out: list[FaultSpec] = []
    for n in fault_names(filled):
        kind = str(filled[f"{PREFIX}{n}.kind"])
        kwargs: dict[str, Any] = {"name": n}
        for key in keys_of(kind):
            if key.key == "kind":
                continue
            full = f"{PREFIX}{n}.{key.key}"
            value = filled[full]
            if key.type == "double":
                value = _number(full, value, key)
            elif not isinstance(value, str):
                raise FaultSpecError(f"parameter '{full}' = {value!r} must be a string ({key.description})")
            kwargs[key.key] = value
        out.append(FAULT_KINDS[kind](**kwargs))
    return tuple(out)


def specs_to_params(specs: Sequence[FaultSpec]) -> dict[str, Any]:
    """Flattened parameters of a fault list (inverse of `specs_from_params`)."""
    out: dict[str, Any] = {NAMES_KEY: [s.name for s in specs]}
    for s in specs:
        out.update(s.to_params())
    return out


@dataclass(frozen=True)
class FaultedReading:
    """Output of the injector for one sample."""

    values: FloatArray  # shape (4,), the readings to publish [m, Pa, Pa, Pa]
    valid: BoolArray  # shape (4,), False where the sample is dropped
    active: tuple[str, ...]  # names of the faults active at this sample, configuration order


class FaultInjector:
    """Applies fault specifications to healthy readings, one sample at a time (composition: module docstring).

    Parameters
    ----------
    specs : sequence of FaultSpec (names unique)
    rng : numpy Generator of the noise-burst draws
    zeros : the zero of each channel's sensor, shape (4,) [m, Pa, Pa, Pa] (a gain acts about it); default 0
    """

    def __init__(
        self, specs: Sequence[FaultSpec], rng: np.random.Generator, zeros: Sequence[float] | None = None
    ) -> None:
        self._rng = rng
        self._zeros = [0.0] * NCH if zeros is None else [float(z) for z in zeros]
        if len(self._zeros) != NCH or not all(math.isfinite(z) for z in self._zeros):
            raise FaultSpecError(f"sensor zeros must be {NCH} finite values, got {zeros!r}")
        self._last: FloatArray | None = None  # channel outputs of the previous sample
        self._held: list[float | None] = [None] * NCH
        self.set_specs(specs)

    @property
    def specs(self) -> tuple[FaultSpec, ...]:
        return self._specs

    def set_specs(self, specs: Sequence[FaultSpec]) -> None:
        """Replace the fault list (runtime parameter set); latched stuck values are kept."""
        names = [s.name for s in specs]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise FaultSpecError(f"fault name(s) {sorted(dup)} appear more than once")
        self._specs = tuple(specs)

    def reset(self, rng: np.random.Generator) -> None:
        """Forget the history (last and held values) and restart the noise-burst draws."""
        self._rng = rng
        self._last = None
        self._held = [None] * NCH

    def apply(self, t: float, healthy: FloatArray) -> FaultedReading:
        """Faulty readings at sample time t (s) from the healthy readings, shape (4,). Call once per sample."""
        y_h = np.asarray(healthy, dtype=np.float64)
        if not self._specs:
            out0 = y_h.copy()
            self._last = out0
            return FaultedReading(out0, ALL_VALID, ())
        gain = [1.0] * NCH
        add = [0.0] * NCH
        replacement: list[float | None] = [None] * NCH
        stuck = [False] * NCH
        dropped = [False] * NCH
        active: list[str] = []
        for s in self._specs:
            if not s.active(t):
                continue
            active.append(s.name)
            c = s.channel
            if isinstance(s, GainFault):
                gain[c] *= s.value
            elif isinstance(s, StepFault):
                add[c] += s.value
            elif isinstance(s, RampFault):
                add[c] += s.rate * (t - s.start)
            elif isinstance(s, SineFault):
                add[c] += s.amplitude * math.sin(2.0 * math.pi * s.frequency * (t - s.start) + s.phase)
            elif isinstance(s, NoiseFault):
                add[c] += s.std * float(self._rng.standard_normal())
            elif isinstance(s, NonFiniteFault):
                if replacement[c] is None:
                    replacement[c] = s.replacement_value
            elif isinstance(s, StuckFault):
                stuck[c] = True
            elif isinstance(s, DropoutFault):
                dropped[c] = True
        out = np.empty(NCH, dtype=np.float64)
        for c in range(NCH):
            z = self._zeros[c]
            y = (gain[c] * float(y_h[c]) if z == 0.0 else z + gain[c] * (float(y_h[c]) - z)) + add[c]
            rep = replacement[c]
            if rep is not None:
                y = rep
            if stuck[c]:
                held = self._held[c]
                if held is None:
                    held = y if self._last is None else float(self._last[c])
                    self._held[c] = held
                y = held
            else:
                self._held[c] = None
            out[c] = y
        self._last = out
        valid = ~np.array(dropped, dtype=np.bool_) if any(dropped) else ALL_VALID
        return FaultedReading(out, valid, tuple(active))
