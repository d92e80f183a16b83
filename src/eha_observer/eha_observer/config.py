"""Parameter schema of the observer node and the typed, frozen configurations of the observer core.

Defaults live in `config/observer.yaml` (`observer: ros__parameters:`); docs/observer.md explains each one
and how the seed's Q_c^a and R_k (Section 5.1.2) were converted to SI units:

    seed Q_c^a = diag(1e-10, 1e-12, 1e-10, 1e-10, 1e-10, 2.25e-7)   rows [v, x, P1, Ph, Pr, d^s]
    seed R_k   = diag(.001^2, .015^2, 2^2, 2^2, 2)                  rows [v (no sensor), x, P1, Ph, Pr]

The seed states pressures in bar (R_k's 2^2 is (2 bar)^2), so the pressure intensities 1e-10 bar^2/s are
1e-10 * (1e5 Pa)^2 / s = 1 Pa^2/s; velocity, position and d^s are SI already (m^2/s^3, m^2/s, m^2/s).
R_k's first row belongs to the zero row of C (velocity is not measured) and is dropped: the observer has
four measurements [x + d^s, P1, Ph, Pr]. The last entry, printed "2", is read as 2^2 like its neighbours.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from eha_common.schema import ParamSchema, ParamSpec, config_dir, default_params, load_params_file
from eha_common.sources import CONTROLLER, PLANT, guard_specs
from eha_observer.errors import DetectorConfigError, ObserverConfigError
from eha_plant_sim.config import PlantParams, model_section

NODE_NAME = "observer"
PLANT_NODE_NAME = "plant_sim"
CLOCK_MODES = ("lockstep", "realtime")

FloatArray = npt.NDArray[np.float64]

SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "plant_params_file",
        "string",
        "ROS params file whose plant_sim 'model.*' block is the observer's plant model; '' = config/plant_sim.yaml",
        read_only=True,
    ),
    ParamSpec(
        "sample_period", "double", "sample period dt of the sensors and the ZOH command", "s", 1e-5, 1.0, read_only=True
    ),
    ParamSpec(
        "integrator.substeps",
        "integer",
        "SDIRK2 sub-steps of the prediction per sample period",
        "",
        1,
        100,
        read_only=True,
    ),
    ParamSpec("noise.q_velocity", "double", "process noise intensity Q_c^a[v] (seed 1e-10)", "m^2/s^3", 0.0, 1e3),
    ParamSpec("noise.q_position", "double", "process noise intensity Q_c^a[x] (seed 1e-12)", "m^2/s", 0.0, 1e3),
    ParamSpec(
        "noise.q_pressure",
        "double",
        "process noise intensity Q_c^a[P1, Ph, Pr] (seed 1e-10 bar^2/s)",
        "Pa^2/s",
        0.0,
        1e16,
    ),
    ParamSpec(
        "noise.q_fault", "double", "random-walk intensity of d^s in the covariance (seed 2.25e-7)", "m^2/s", 0.0, 1e3
    ),
    ParamSpec("noise.position_std", "double", "position sensor noise std, sqrt(R_k[x]) (seed 0.015)", "m", 1e-9, 1.0),
    ParamSpec("noise.p1_std", "double", "pump-line pressure noise std (seed 2 bar)", "Pa", 1.0, 1e7),
    ParamSpec("noise.p_head_std", "double", "head pressure noise std (seed 2 bar)", "Pa", 1.0, 1e7),
    ParamSpec("noise.p_rod_std", "double", "rod pressure noise std (seed 2 bar)", "Pa", 1.0, 1e7),
    ParamSpec("noise.q_scale", "double", "multiplier of every Q_c^a entry (tuning)", "1", 0.0, 1e6),
    ParamSpec("noise.r_scale", "double", "multiplier of every R_k variance (tuning)", "1", 1e-6, 1e6),
    ParamSpec(
        "fault.time_constant",
        "double",
        "time constant of the d^s estimate (UIO gain g = 1 - exp(-dt/tau)); 0 = the seed's eq 29 (g = 1)",
        "s",
        0.0,
        100.0,
    ),
    ParamSpec(
        "calibration_time",
        "double",
        "start-up time in which the position sensor is assumed healthy and calibrates the position estimate",
        "s",
        0.0,
        3600.0,
    ),
    ParamSpec(
        "initial.velocity_std",
        "double",
        "std of the initial velocity estimate (piston assumed at rest)",
        "m/s",
        1e-9,
        10.0,
    ),
    ParamSpec(
        "initial.position_source",
        "string",
        "start-up position: 'prior' = initial.position (the known rest / home position; faults from the first"
        " sample detectable), 'sensor' = the first reading (a fault present from the first sample is not)",
        choices=("prior", "sensor"),
    ),
    ParamSpec(
        "initial.position",
        "double",
        "known piston position at start-up (rest / home position of the rig), used when position_source = prior",
        "m",
        -100.0,
        100.0,
    ),
    ParamSpec(
        "initial.position_std",
        "double",
        "std of initial.position (homing repeatability)",
        "m",
        1e-6,
        1.0,
    ),
    ParamSpec(
        "calibration_gate",
        "double",
        "start-up calibration: a position reading further than this many standard deviations (plus the"
        " piston's physical travel, docs/observer.md) from the no-fault prediction does not calibrate",
        "1",
        1.0,
        100.0,
    ),
    ParamSpec(
        "validity.position_min", "double", "lowest plausible position reading; below: excluded", "m", -100.0, 100.0
    ),
    ParamSpec(
        "validity.position_max", "double", "highest plausible position reading; above: excluded", "m", -100.0, 100.0
    ),
    ParamSpec("validity.pressure_min", "double", "lowest plausible pressure reading; below: excluded", "Pa", -1e9, 1e9),
    ParamSpec(
        "validity.pressure_max", "double", "highest plausible pressure reading; above: excluded", "Pa", -1e9, 1e9
    ),
    ParamSpec(
        "detector.kappa", "double", "fault threshold: flag when |d^s| > kappa (Section 4.2, 5.1.3)", "m", 1e-9, 100.0
    ),
    ParamSpec(
        "detector.persistence",
        "integer",
        "consecutive samples above kappa before the flag rises (1 = seed)",
        "samples",
        1,
        1_000_000,
    ),
    ParamSpec("detector.latch", "bool", "once raised, the flag stays until the observer is reset"),
    ParamSpec(
        "detector.release_ratio",
        "double",
        "hysteresis: the flag clears below release_ratio * kappa (1 = seed)",
        "1",
        1e-6,
        1.0,
    ),
    ParamSpec(
        "detector.release_persistence",
        "integer",
        "consecutive samples below the release level before the flag clears",
        "samples",
        1,
        1_000_000,
    ),
    ParamSpec(
        "isolation.enabled",
        "bool",
        "run the bank of EKBUIOs each blind to one pressure sensor (GOS) that isolates P1, Ph, Pr faults",
    ),
    ParamSpec(
        "isolation.mean_shift",
        "double",
        "reference shift delta of the mean-shift CUSUM on the bank's normalised residuals",
        "sigma",
        0.1,
        100.0,
    ),
    ParamSpec(
        "isolation.mean_threshold",
        "double",
        "threshold h of the mean-shift CUSUM (log-likelihood ratio)",
        "1",
        1.0,
        1e6,
    ),
    ParamSpec(
        "isolation.residual_clip",
        "double",
        "the residual is clipped to +-residual_clip in the mean-shift CUSUM (a short model mismatch is no fault)",
        "sigma",
        0.5,
        100.0,
    ),
    ParamSpec(
        "isolation.consistency_ratio",
        "double",
        "the member blind to a sensor is consistent when its other statistics stay below this share of the thresholds",
        "1",
        0.01,
        1.0,
    ),
    ParamSpec(
        "isolation.variance_ratio",
        "double",
        "variance of a frozen or attenuated sensor output relative to the healthy one, tested by a CUSUM",
        "1",
        1e-6,
        0.99,
    ),
    ParamSpec(
        "isolation.variance_threshold",
        "double",
        "threshold h of the variance-collapse CUSUM (log-likelihood ratio)",
        "1",
        1.0,
        1e6,
    ),
    ParamSpec(
        "isolation.dropout_samples",
        "integer",
        "consecutive samples without a usable reading after which a sensor is isolated",
        "samples",
        1,
        1_000_000,
    ),
    ParamSpec(
        "isolation.pressure_process_noise",
        "double",
        "the bank members' process noise on the three pressure states (model uncertainty of the pressure"
        " dynamics; at least the main observer's): members follow the rows they use (docs/observer.md)",
        "Pa^2/s",
        0.0,
        1e16,
    ),
    ParamSpec(
        "adaptation.enabled",
        "bool",
        "estimate the effective plant parameters online (factors on the nominal model) for the observer and the bank",
        read_only=True,
    ),
    ParamSpec(
        "adaptation.bulk_modulus_std",
        "double",
        "prior std of the effective bulk-modulus factor (0 = not estimated)",
        "1",
        0.0,
        10.0,
        read_only=True,
    ),
    ParamSpec(
        "adaptation.friction_std",
        "double",
        "prior std of the friction factor (viscous, Coulomb, stiction; 0 = not estimated)",
        "1",
        0.0,
        10.0,
        read_only=True,
    ),
    ParamSpec(
        "adaptation.load_std",
        "double",
        "prior std of the external-load factor (0 = not estimated)",
        "1",
        0.0,
        10.0,
        read_only=True,
    ),
    ParamSpec(
        "adaptation.valve_area_std",
        "double",
        "prior std of the valve-area factor (0 = not estimated)",
        "1",
        0.0,
        10.0,
        read_only=True,
    ),
    ParamSpec(
        "adaptation.random_walk",
        "double",
        "drift intensity of every factor (how fast the rig may change)",
        "1/sqrt(s)",
        0.0,
        1.0,
        read_only=True,
    ),
    ParamSpec(
        "adaptation.perturbation",
        "double",
        "factor step of the directional derivatives",
        "1",
        1e-6,
        0.1,
        read_only=True,
    ),
    ParamSpec("adaptation.factor_min", "double", "lowest plausible factor", "1", 0.01, 0.99, read_only=True),
    ParamSpec("adaptation.factor_max", "double", "highest plausible factor", "1", 1.01, 100.0, read_only=True),
    ParamSpec(
        "adaptation.innovation_scale",
        "double",
        "the innovation covariance in the factor update is multiplied by this (>1: the residuals are coloured,"
        " one sample carries less information than a white one)",
        "1",
        1.0,
        1e6,
        read_only=True,
    ),
    ParamSpec(
        "adaptation.uncertainty_floor",
        "double",
        "std of every factor that the residual normalisation keeps however well the estimate has converged"
        " (no model is better than this: stick-slip, unmodelled dynamics)",
        "1",
        0.0,
        10.0,
        read_only=True,
    ),
    ParamSpec(
        "adaptation.during_calibration",
        "bool",
        "update the factors during the start-up calibration too (the state is still converging there)",
        read_only=True,
    ),
    ParamSpec(
        "adaptation.inflate_residuals",
        "bool",
        "add the variance the parameter uncertainty leaves (H P_theta H^T) to the bank's residual variance",
        read_only=True,
    ),
    ParamSpec(
        "adaptation.min_speed",
        "double",
        "the factors are updated only while the estimated piston speed is at least this (at rest friction and load"
        " are inside the stiction band: not identifiable)",
        "m/s",
        0.0,
        1.0,
        read_only=True,
    ),
    ParamSpec(
        "adaptation.max_rate",
        "double",
        "largest change of a factor per second of updates: trust region of the linearised update (a breakaway or"
        " the start-up transient does not move a factor by its prior std in a few samples)",
        "1/s",
        1e-6,
        1e6,
        read_only=True,
    ),
    ParamSpec(
        "adaptation.freeze_ratio",
        "double",
        "adaptation pauses while a bank statistic is above this share of its threshold (a fault is not learnt)",
        "1",
        0.0,
        1.0,
        read_only=True,
    ),
    ParamSpec(
        "clock_mode",
        "string",
        "lockstep: sample k waits for its four parts and the command stamped t_(k-1); realtime: for its parts",
        choices=CLOCK_MODES,
        read_only=True,
    ),
    ParamSpec(
        "sample_timeout",
        "double",
        "wall time an incomplete sample waits for missing parts before it is processed with what arrived",
        "s",
        1e-4,
        10.0,
    ),
    ParamSpec(
        "sample_repeat_grace",
        "double",
        "wall time after a re-published part of an incomplete sample before its missing parts count as dropouts"
        " (the re-published sample's other parts may still be on their way)",
        "s",
        1e-4,
        10.0,
    ),
    ParamSpec(
        "lockstep_command_timeout",
        "double",
        "lockstep: wall time a sample waits for the command stamped t_(k-1) (it exists: the plant stepped on it;"
        " a repeated part or sample_timeout does not end this wait), then the latest earlier one is used",
        "s",
        1e-3,
        60.0,
    ),
    ParamSpec("diagnostics_period", "double", "period of /diagnostics (wall clock)", "s", 0.01, 60.0, read_only=True),
    ParamSpec(
        "health.max_covariance_trace",
        "double",
        "divergence bound: trace of P normalised by the physical ranges (v by 1 m/s, x_p and d^s by the stroke,"
        " pressures by the relief pressure); above it, or non-finite, the filter resets from the measurements",
        "1",
        1e-6,
        1e6,
    ),
    ParamSpec(
        "health.input_timeout",
        "double",
        "wall time without a message on an input (sensor channel, command) before /diagnostics reports it silent",
        "s",
        0.001,
        3600.0,
    ),
    ParamSpec(
        "diagnostics.nis_window",
        "integer",
        "samples in the moving NIS average reported on /diagnostics (WARN outside its 99.9 % chi-square band)",
        "samples",
        10,
        1_000_000,
    ),
    *guard_specs((PLANT, CONTROLLER)),  # sources.*, stamps.tolerance (docs/security.md)
)

SCHEMA = ParamSchema(NODE_NAME, SPECS)


def _positive_finite(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ObserverConfigError(f"parameter '{name}' = {value!r} must be finite and > 0")


@dataclass(frozen=True)
class ObserverConfig:
    """EKBUIO settings in SI units (docs/observer.md).

    process_noise : Q_c^a diagonal, shape (6,) [m^2/s^3, m^2/s, Pa^2/s, Pa^2/s, Pa^2/s, m^2/s]
    measurement_noise : R_k diagonal, shape (4,) [m^2, Pa^2, Pa^2, Pa^2] for [x + d^s, P1, Ph, Pr]
    """

    sample_period: float = 1e-3
    substeps: int = 2
    process_noise: tuple[float, float, float, float, float, float] = (1e-10, 1e-12, 1.0, 1.0, 1.0, 2.25e-7)
    measurement_noise: tuple[float, float, float, float] = (0.015**2, 2e5**2, 2e5**2, 2e5**2)
    fault_time_constant: float = 0.010
    calibration_time: float = 2.0
    initial_velocity_std: float = 0.05
    initial_position: float | None = 0.25  # m; None = start from the first reading (position_source sensor)
    initial_position_std: float = 0.0005  # m
    calibration_gate: float = 4.0  # standard deviations
    position_range: tuple[float, float] = (-0.25, 0.75)
    pressure_range: tuple[float, float] = (-1e6, 1e7)
    max_covariance_trace: float = 100.0  # normalised trace bound (Ekbuio.normalized_trace)

    def __post_init__(self) -> None:
        _positive_finite("sample_period", self.sample_period)
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int) or self.substeps < 1:
            raise ObserverConfigError(f"parameter 'integrator.substeps' = {self.substeps!r} must be an integer >= 1")
        if len(self.process_noise) != 6 or not all(math.isfinite(q) and q >= 0.0 for q in self.process_noise):
            raise ObserverConfigError(f"process noise Q_c^a must be 6 finite values >= 0, got {self.process_noise!r}")
        if len(self.measurement_noise) != 4 or not all(math.isfinite(r) and r > 0.0 for r in self.measurement_noise):
            raise ObserverConfigError(
                f"measurement noise R_k must be 4 finite values > 0, got {self.measurement_noise!r}"
            )
        if not (math.isfinite(self.fault_time_constant) and self.fault_time_constant >= 0.0):
            raise ObserverConfigError(
                f"parameter 'fault.time_constant' = {self.fault_time_constant!r} must be finite and >= 0"
            )
        if not (math.isfinite(self.calibration_time) and self.calibration_time >= 0.0):
            raise ObserverConfigError(
                f"parameter 'calibration_time' = {self.calibration_time!r} must be finite and >= 0"
            )
        _positive_finite("initial.velocity_std", self.initial_velocity_std)
        if self.initial_position is not None and not math.isfinite(self.initial_position):
            raise ObserverConfigError(f"parameter 'initial.position' = {self.initial_position!r} must be finite")
        _positive_finite("initial.position_std", self.initial_position_std)
        if not (math.isfinite(self.calibration_gate) and self.calibration_gate >= 1.0):
            raise ObserverConfigError(
                f"parameter 'calibration_gate' = {self.calibration_gate!r} must be finite and >= 1"
            )
        _positive_finite("health.max_covariance_trace", self.max_covariance_trace)
        for name, (lo, hi) in (("position", self.position_range), ("pressure", self.pressure_range)):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ObserverConfigError(
                    f"parameters 'validity.{name}_min' = {lo!r} and 'validity.{name}_max' = {hi!r}: "
                    "need finite values with min < max"
                )

    @property
    def fault_gain(self) -> float:
        """UIO gain g of the d^s channel: 1 - exp(-dt / tau), 1 for tau = 0 (the seed's eq 29)."""
        if self.fault_time_constant == 0.0:
            return 1.0
        return -math.expm1(-self.sample_period / self.fault_time_constant)

    @property
    def calibration_steps(self) -> int:
        """Number of samples of the start-up calibration (round(calibration_time / dt))."""
        return round(self.calibration_time / self.sample_period)

    def q_array(self) -> FloatArray:
        return np.array(self.process_noise, dtype=np.float64)

    def r_array(self) -> FloatArray:
        return np.array(self.measurement_noise, dtype=np.float64)

    def replace(self, **changes: Any) -> ObserverConfig:
        return replace(self, **changes)

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> ObserverConfig:
        """Build from a validated node parameter mapping (Q and R scaled by noise.q_scale / noise.r_scale)."""
        qs = float(values["noise.q_scale"])
        rs = float(values["noise.r_scale"])
        qp = float(values["noise.q_pressure"])
        return cls(
            sample_period=float(values["sample_period"]),
            substeps=int(values["integrator.substeps"]),
            process_noise=(
                qs * float(values["noise.q_velocity"]),
                qs * float(values["noise.q_position"]),
                qs * qp,
                qs * qp,
                qs * qp,
                qs * float(values["noise.q_fault"]),
            ),
            measurement_noise=(
                rs * float(values["noise.position_std"]) ** 2,
                rs * float(values["noise.p1_std"]) ** 2,
                rs * float(values["noise.p_head_std"]) ** 2,
                rs * float(values["noise.p_rod_std"]) ** 2,
            ),
            fault_time_constant=float(values["fault.time_constant"]),
            calibration_time=float(values["calibration_time"]),
            initial_velocity_std=float(values["initial.velocity_std"]),
            initial_position=(
                float(values["initial.position"]) if values["initial.position_source"] == "prior" else None
            ),
            initial_position_std=float(values["initial.position_std"]),
            calibration_gate=float(values["calibration_gate"]),
            position_range=(float(values["validity.position_min"]), float(values["validity.position_max"])),
            pressure_range=(float(values["validity.pressure_min"]), float(values["validity.pressure_max"])),
            max_covariance_trace=float(values.get("health.max_covariance_trace", 100.0)),
        )

    @classmethod
    def from_config(cls, overrides: Mapping[str, Any] | None = None) -> ObserverConfig:
        """Defaults from `config/observer.yaml`, with optional overrides (validated by the schema)."""
        return cls.from_params(load_params(overrides))


@dataclass(frozen=True)
class DetectorConfig:
    """Fault-flag rule (Section 4.2 plus persistence, latch and hysteresis; docs/observer.md).

    kappa : threshold on |d^s| in m (flag when |d^s| > kappa)
    persistence : consecutive samples above kappa before the flag rises (1 = the seed's rule)
    latch : the flag, once raised, stays raised until `reset()`
    release_ratio : the flag clears when |d^s| <= release_ratio * kappa ... (1 = no hysteresis)
    release_persistence : ... for this many consecutive samples (1 = immediately)
    """

    kappa: float = 0.03
    persistence: int = 1
    latch: bool = False
    release_ratio: float = 1.0
    release_persistence: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.kappa, bool) or not isinstance(self.kappa, (int, float)):
            raise DetectorConfigError(f"parameter 'detector.kappa' = {self.kappa!r} must be a number of metres")
        if not (math.isfinite(self.kappa) and self.kappa > 0.0):
            raise DetectorConfigError(f"parameter 'detector.kappa' = {self.kappa!r} must be finite and > 0 m")
        for name in ("persistence", "release_persistence"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise DetectorConfigError(f"parameter 'detector.{name}' = {value!r} must be an integer >= 1")
        if not isinstance(self.latch, (bool, np.bool_)):
            raise DetectorConfigError(f"parameter 'detector.latch' = {self.latch!r} must be a bool")
        if not (math.isfinite(self.release_ratio) and 0.0 < self.release_ratio <= 1.0):
            raise DetectorConfigError(
                f"parameter 'detector.release_ratio' = {self.release_ratio!r} must be in (0, 1] "
                "(the release level may not lie above kappa)"
            )

    @property
    def is_seed_rule(self) -> bool:
        """True when the flag at sample k depends on |d^s_k| only (the seed's memoryless rule)."""
        return self.persistence == 1 and not self.latch and self.release_ratio == 1.0 and self.release_persistence == 1

    def replace(self, **changes: Any) -> DetectorConfig:
        return replace(self, **changes)

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> DetectorConfig:
        return cls(
            kappa=float(values["detector.kappa"]),
            persistence=int(values["detector.persistence"]),
            latch=bool(values["detector.latch"]),
            release_ratio=float(values["detector.release_ratio"]),
            release_persistence=int(values["detector.release_persistence"]),
        )

    @classmethod
    def from_config(cls, overrides: Mapping[str, Any] | None = None) -> DetectorConfig:
        return cls.from_params(load_params(overrides))


def build_config(values: Mapping[str, Any]) -> tuple[ObserverConfig, DetectorConfig]:
    """Typed core configurations from a validated parameter mapping (raises ParameterError subclasses)."""
    return ObserverConfig.from_params(values), DetectorConfig.from_params(values)


def load_params(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The validated full parameter set: `config/observer.yaml` defaults updated with `overrides`."""
    values = default_params(NODE_NAME)
    values.update(overrides or {})
    return SCHEMA.validate(values)


def plant_params_path(plant_params_file: str) -> Path:
    """The plant parameter file: `plant_params_file`, or config/plant_sim.yaml when it is ''."""
    return Path(plant_params_file) if plant_params_file else config_dir() / f"{PLANT_NODE_NAME}.yaml"


def plant_command_policy(plant_params_file: str = "") -> str:
    """The plant's `command.out_of_range` policy ('clamp' | 'reject', default 'clamp') from its params file.

    The observer filters received commands with the plant's own guard (eha_common.command_guard), so it
    predicts with the voltage the plant applies, also for out-of-range and non-finite commands.
    """
    values = load_params_file(plant_params_path(plant_params_file), PLANT_NODE_NAME)
    policy = values.get("command.out_of_range", "clamp")
    if policy not in ("clamp", "reject"):
        raise ObserverConfigError(f"plant parameter 'command.out_of_range' = {policy!r}; allowed: 'clamp', 'reject'")
    return str(policy)


def load_plant_params(plant_params_file: str = "", sample_period: float | None = None) -> PlantParams:
    """The plant model of the observer: the `model.*` block of the plant_sim section of a params file.

    The observer must predict with exactly the plant's physics, so it reads the plant's own file rather
    than a copy. When that file also sets `sample_period`, it must equal the observer's `sample_period`
    (a mismatch would make every prediction integrate over the wrong interval). Raises ConfigFileError
    (unreadable file) or ParameterError / ObserverConfigError naming the offending value.
    """
    path = plant_params_path(plant_params_file)
    values = load_params_file(path, PLANT_NODE_NAME)
    model = model_section(values)
    if not model:
        raise ObserverConfigError(
            f"plant parameter file {path} has no '{PLANT_NODE_NAME}: ros__parameters: model:' block"
        )
    params = PlantParams.from_mapping(model)
    plant_dt = values.get("sample_period")
    if sample_period is not None and plant_dt is not None and not math.isclose(float(plant_dt), sample_period):
        raise ObserverConfigError(
            f"parameter 'sample_period' = {sample_period!r} s differs from the plant's sample_period = {plant_dt!r} s "
            f"in {path}; the observer must sample like the plant"
        )
    return params
