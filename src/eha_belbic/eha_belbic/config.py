"""Parameter schema of the controller node and the typed, frozen configurations of the controller cores.

Defaults live in config/controller.yaml (`controller: ros__parameters:`); docs/controller.md explains every
value, the unit system of the seed's BELBIC gains and the discretisation. SI units unless a name says
otherwise (`belbic.length_unit` / `belbic.command_unit` define BELBIC's internal units).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from eha_belbic.errors import ControllerConfigError
from eha_belbic.references import REFERENCE_PREFIX, REFERENCE_SPECS, build_reference, reference_section
from eha_common import topics
from eha_common.schema import ParamSchema, ParamSpec, default_params
from eha_common.sources import PLANT, SWITCH, guard_specs

NODE_NAME = "controller"
CONTROLLER_TYPES: tuple[str, ...] = ("belbic", "pid")
LMS_STABILITY_LIMIT = 2.0  # a discrete LMS step x += mu S (T - S.x) diverges for mu |S|^2 >= 2

_CONDITIONING_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "conditioning.feedback_time_constant",
        "double",
        "first-order low-pass of the feedback position (BELBIC: the thalamus' noise reduction); 0 = off",
        "s",
        0.0,
        10.0,
    ),
    ParamSpec(
        "conditioning.derivative_time_constant",
        "double",
        "low-pass applied before the backward-difference derivative of the error; 0 = raw difference",
        "s",
        0.0,
        10.0,
    ),
    ParamSpec(
        "conditioning.error_integral_limit",
        "double",
        "hard bound |integral of e dt| (anti-windup, with conditional integration at saturation)",
        "m s",
        0.0,
        100.0,
    ),
)

_BELBIC_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("belbic.sensory_gains", "double_array", "eq 46 gains [K_e, K_u, K_r]: S = [K_e e, K_u int u, K_r y_r]"),
    ParamSpec(
        "belbic.reward_gains", "double_array", "eq 47 gains [K_p, K_i, K_d]: Rew = K_p e + K_i int e + K_d de/dt"
    ),
    ParamSpec("belbic.alpha", "double", "amygdala learning rate alpha (eq 42)", "1/(S^2 s)", 0.0, 1.0),
    ParamSpec("belbic.beta", "double", "orbitofrontal learning rate beta (eq 43)", "1/(S^2 s)", 0.0, 1.0),
    ParamSpec(
        "belbic.length_unit",
        "double",
        "BELBIC length unit in metres (e, int e, y_r are expressed in it; 1e-3 = mm, the seed's)",
        "m",
        1e-9,
        1e3,
    ),
    ParamSpec(
        "belbic.command_unit",
        "double",
        "BELBIC output unit in volts (E, Rew, int u are expressed in it; 1e-3 = mV, the seed's)",
        "V",
        1e-9,
        1e3,
    ),
    ParamSpec("belbic.amygdala_weight_max", "double", "upper bound of every amygdala weight V_i (>= 0)", "1", 0.0, 1e6),
    ParamSpec(
        "belbic.orbitofrontal_weight_limit", "double", "bound |W_i| of every orbitofrontal weight", "1", 0.0, 1e6
    ),
    ParamSpec(
        "belbic.initial_amygdala_weights",
        "double_array",
        "V at start [V_e, V_u, V_r, V_th] (>= 0)",
        "1",
        0.0,
        1e6,
    ),
    ParamSpec(
        "belbic.initial_orbitofrontal_weights",
        "double_array",
        "W at start [W_e, W_u, W_r]",
        "1",
        -1e6,
        1e6,
    ),
    ParamSpec(
        "belbic.ofc_sees_thalamus",
        "bool",
        "orbitofrontal target includes the thalamic node A_th (true, Moren's model) or not (eq 43 as printed)",
    ),
    ParamSpec("belbic.learning", "bool", "weights adapt (eqs 42-43); false = frozen at their current values"),
    ParamSpec(
        "belbic.command_integral_limit",
        "double",
        "hard bound |integral of u dt| of the sensory input S_2 (anti-windup; keeps the LMS step stable)",
        "V s",
        0.0,
        1e4,
    ),
    ParamSpec(
        "belbic.reward_zero_band",
        "double",
        "|Rew| <= band selects eq 43's Rew = 0 branch (0 = exactly zero, as printed)",
        "V",
        0.0,
        1e3,
    ),
)

_PID_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("pid.kp", "double", "proportional gain", "V/m", 0.0, 1e6),
    ParamSpec("pid.ki", "double", "integral gain", "V/(m s)", 0.0, 1e6),
    ParamSpec("pid.kd", "double", "derivative gain", "V s/m", 0.0, 1e6),
)

_NODE_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "controller_type",
        "string",
        "position controller: belbic (seed Section 4.3) or pid (baseline)",
        choices=CONTROLLER_TYPES,
        read_only=True,
    ),
    ParamSpec(
        "sample_period",
        "double",
        "controller period dt (the plant's; one command per feedback sample)",
        "s",
        1e-6,
        1.0,
        read_only=True,
    ),
    ParamSpec("output_limit", "double", "motor command saturation +-limit (the plant's command range)", "V", 1e-6, 1e3),
    ParamSpec("feedback.topic", "string", "feedback position topic (JointState ['piston'])", read_only=True),
    ParamSpec(
        "feedback.qos",
        "string",
        "feedback subscription reliability: reliable (FTC switch output) | best_effort (raw sensor topic)",
        choices=("reliable", "best_effort"),
        read_only=True,
    ),
    ParamSpec("publish_signals", "bool", "publish the internal signals on topics.CONTROLLER_SIGNALS"),
    ParamSpec("diagnostics_period", "double", "period of the /diagnostics status", "s", 0.01, 60.0, read_only=True),
    ParamSpec(
        "clock_mode",
        "string",
        "lockstep: act on feedback samples only (sim time); realtime: also watch the feedback stream's wall-clock age",
        choices=("lockstep", "realtime"),
        read_only=True,
    ),
    ParamSpec(
        "feedback_timeout",
        "double",
        "stale feedback: with no usable feedback sample for this long (feedback stamps; realtime also wall time)"
        " the command is 0 V (pump stopped) instead of the held one, until a usable sample arrives",
        "s",
        0.001,
        10.0,
        read_only=True,
    ),
    *guard_specs((SWITCH, PLANT)),  # sources.*, stamps.tolerance (docs/security.md)
)

SPECS: tuple[ParamSpec, ...] = (
    _NODE_SPECS
    + _CONDITIONING_SPECS
    + _BELBIC_SPECS
    + _PID_SPECS
    + tuple(
        ParamSpec(REFERENCE_PREFIX + s.name, s.type, s.description, s.unit, s.min, s.max, s.choices, s.read_only)
        for s in REFERENCE_SPECS
    )
)
SCHEMA = ParamSchema(NODE_NAME, SPECS)
DEFAULT_FEEDBACK_TOPIC = topics.FEEDBACK


@dataclass(frozen=True)
class ConditioningConfig:
    """Shared input/output conditioning of both controllers (SI units)."""

    dt: float  # s
    output_limit: float  # V
    feedback_time_constant: float  # s
    derivative_time_constant: float  # s
    error_integral_limit: float  # m s

    def __post_init__(self) -> None:
        if not self.dt > 0.0:
            raise ControllerConfigError(f"parameter 'sample_period' = {self.dt!r} must be > 0")
        if not self.output_limit > 0.0:
            raise ControllerConfigError(f"parameter 'output_limit' = {self.output_limit!r} must be > 0")

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> ConditioningConfig:
        return cls(
            dt=float(values["sample_period"]),
            output_limit=float(values["output_limit"]),
            feedback_time_constant=float(values["conditioning.feedback_time_constant"]),
            derivative_time_constant=float(values["conditioning.derivative_time_constant"]),
            error_integral_limit=float(values["conditioning.error_integral_limit"]),
        )


def _triple(values: Mapping[str, Any], name: str, n: int) -> tuple[float, ...]:
    v = tuple(float(x) for x in values[name])
    if len(v) != n:
        raise ControllerConfigError(f"parameter '{name}' must have {n} entries, got {len(v)}: {list(v)}")
    return v


@dataclass(frozen=True)
class BelbicConfig:
    """BELBIC (seed eqs 39-47) in its internal units: lengths in `length_unit` m, outputs in `command_unit` V.

    sensory_gains = (K_e, K_u, K_r) of eq 46, reward_gains = (K_p, K_i, K_d) of eq 47 (both in internal
    units), alpha / beta the learning rates of eqs 42-43 per second, weights dimensionless in internal units.
    """

    conditioning: ConditioningConfig
    sensory_gains: tuple[float, ...]
    reward_gains: tuple[float, ...]
    alpha: float
    beta: float
    length_unit: float  # m
    command_unit: float  # V
    amygdala_weight_max: float
    orbitofrontal_weight_limit: float
    initial_amygdala_weights: tuple[float, ...]  # (V_e, V_u, V_r, V_th)
    initial_orbitofrontal_weights: tuple[float, ...]  # (W_e, W_u, W_r)
    ofc_sees_thalamus: bool
    learning: bool
    command_integral_limit: float  # V s
    reward_zero_band: float  # V
    max_reference: float  # m, largest |y_r| the reference envelope allows (LMS stability check)

    def __post_init__(self) -> None:
        if len(self.sensory_gains) != 3 or len(self.reward_gains) != 3:
            raise ControllerConfigError("parameters 'belbic.sensory_gains' and 'belbic.reward_gains' need 3 entries")
        if len(self.initial_amygdala_weights) != 4:
            raise ControllerConfigError(
                "parameter 'belbic.initial_amygdala_weights' needs 4 entries [V_e, V_u, V_r, V_th], "
                f"got {len(self.initial_amygdala_weights)}"
            )
        if len(self.initial_orbitofrontal_weights) != 3:
            raise ControllerConfigError(
                "parameter 'belbic.initial_orbitofrontal_weights' needs 3 entries [W_e, W_u, W_r], "
                f"got {len(self.initial_orbitofrontal_weights)}"
            )
        bad_v = [v for v in self.initial_amygdala_weights if not 0.0 <= v <= self.amygdala_weight_max]
        if bad_v:
            raise ControllerConfigError(
                f"parameter 'belbic.initial_amygdala_weights' {list(self.initial_amygdala_weights)} must lie in "
                f"[0, belbic.amygdala_weight_max = {self.amygdala_weight_max:g}] (eq 42 only increases V)"
            )
        lim = self.orbitofrontal_weight_limit
        if any(abs(w) > lim for w in self.initial_orbitofrontal_weights):
            raise ControllerConfigError(
                f"parameter 'belbic.initial_orbitofrontal_weights' {list(self.initial_orbitofrontal_weights)} "
                f"must lie in [-{lim:g}, {lim:g}] (belbic.orbitofrontal_weight_limit)"
            )
        gain = self.lms_step_gain()
        if gain >= LMS_STABILITY_LIMIT:
            raise ControllerConfigError(
                f"learning step too large: max(alpha, beta) |S|^2 dt = {gain:.3g} >= {LMS_STABILITY_LIMIT:g} at "
                f"y_r = {self.max_reference:g} m and |int u| = belbic.command_integral_limit: the discrete "
                "learning laws (eqs 42-43) would diverge; lower belbic.alpha / belbic.beta, "
                "belbic.command_integral_limit, or raise belbic.length_unit / belbic.command_unit"
            )

    def nominal_sensory_norm2(self) -> float:
        """|S|^2 (thalamic node included) at e = 0, y_r = max_reference, |int u| = command_integral_limit."""
        _, k_u, k_r = self.sensory_gains
        s_u = k_u * self.command_integral_limit / self.command_unit
        s_r = k_r * self.max_reference / self.length_unit
        s_th = max(abs(s_u), abs(s_r))
        return s_u * s_u + s_r * s_r + s_th * s_th

    def lms_step_gain(self) -> float:
        """max(alpha, beta) |S|^2 dt: the discrete learning step at nominal sensory inputs (stable < 2)."""
        return max(self.alpha, self.beta) * self.nominal_sensory_norm2() * self.conditioning.dt

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> BelbicConfig:
        ref = reference_section(values)
        return cls(
            conditioning=ConditioningConfig.from_params(values),
            sensory_gains=_triple(values, "belbic.sensory_gains", 3),
            reward_gains=_triple(values, "belbic.reward_gains", 3),
            alpha=float(values["belbic.alpha"]),
            beta=float(values["belbic.beta"]),
            length_unit=float(values["belbic.length_unit"]),
            command_unit=float(values["belbic.command_unit"]),
            amygdala_weight_max=float(values["belbic.amygdala_weight_max"]),
            orbitofrontal_weight_limit=float(values["belbic.orbitofrontal_weight_limit"]),
            initial_amygdala_weights=tuple(float(v) for v in values["belbic.initial_amygdala_weights"]),
            initial_orbitofrontal_weights=tuple(float(v) for v in values["belbic.initial_orbitofrontal_weights"]),
            ofc_sees_thalamus=bool(values["belbic.ofc_sees_thalamus"]),
            learning=bool(values["belbic.learning"]),
            command_integral_limit=float(values["belbic.command_integral_limit"]),
            reward_zero_band=float(values["belbic.reward_zero_band"]),
            max_reference=max(abs(float(ref["min_position"])), abs(float(ref["max_position"]))),
        )


@dataclass(frozen=True)
class PidConfig:
    """PID baseline u = K_p e + K_i int e + K_d de/dt (SI: V/m, V/(m s), V s/m) with the shared conditioning."""

    conditioning: ConditioningConfig
    kp: float
    ki: float
    kd: float

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> PidConfig:
        return cls(
            conditioning=ConditioningConfig.from_params(values),
            kp=float(values["pid.kp"]),
            ki=float(values["pid.ki"]),
            kd=float(values["pid.kd"]),
        )


ControllerConfig = BelbicConfig | PidConfig


def controller_config(values: Mapping[str, Any]) -> ControllerConfig:
    """The active controller's typed configuration from a validated node parameter mapping."""
    if values["controller_type"] == "pid":
        return PidConfig.from_params(values)
    return BelbicConfig.from_params(values)


def check_params(values: Mapping[str, Any]) -> None:
    """Cross-parameter checks of a full candidate set (start-up and every runtime set): both controllers'
    configurations and the reference must build. Raises ParameterError subclasses naming the problem."""
    BelbicConfig.from_params(values)
    PidConfig.from_params(values)
    build_reference(reference_section(values))


def validate(values: Mapping[str, Any]) -> dict[str, Any]:
    """Schema + cross checks of a complete flat parameter set; returns the coerced values."""
    checked = SCHEMA.validate(values)
    check_params(checked)
    return checked


def load(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """config/controller.yaml with optional flat overrides, validated."""
    values = default_params(NODE_NAME)
    values.update(overrides or {})
    return validate(values)
