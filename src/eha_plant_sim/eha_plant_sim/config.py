"""Typed, frozen plant parameters (seed Tables 1-2 in SI units) and their schema.

Values come from `config/plant_sim.yaml` (`plant_sim: ros__parameters: model: ...`); this module holds
names, units, ranges and meanings only. `PlantParams.to_array()` packs the values for the compiled
kernels in the order of `FIELDS` (the Cv polynomial takes eight consecutive slots).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from functools import cached_property
from typing import Any

import numpy as np
import numpy.typing as npt

from eha_common.errors import ParameterError
from eha_common.schema import ParamSchema, ParamSpec, default_params

_POS = 1e-300  # "strictly positive" lower bound

MODEL_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("area_head", "double", "head-side piston area A_h (Table 1)", "m^2", _POS, 1.0),
    ParamSpec("area_rod", "double", "rod-side annulus area A_r (Table 1)", "m^2", _POS, 1.0),
    ParamSpec("valve_area", "double", "on/off valve opening area A_v (Table 1, value is m^2)", "m^2", _POS, 1e-2),
    ParamSpec("pump_displacement", "double", "pump displacement D (Table 1: 16.3 cm^3/rev)", "m^3/rev", _POS, 1e-2),
    ParamSpec("motor_gain", "double", "servo motor speed per volt k_s (Table 2)", "rpm/V", _POS, 1e5),
    ParamSpec("command_limit", "double", "motor command range +-limit", "V", _POS, 1e3),
    ParamSpec("load_force", "double", "constant load opposing extension F_load (Table 1: 20 kgf)", "N", -1e6, 1e6),
    ParamSpec("piston_mass", "double", "moving mass m (Table 1)", "kg", _POS, 1e5),
    ParamSpec("bulk_modulus_max", "double", "fluid bulk modulus E_max (Table 1)", "Pa", _POS, 1e11),
    ParamSpec("bulk_modulus_a", "double", "eq 3 offset a in 1 - exp(-a - b P)", "1", 0.0, 50.0),
    ParamSpec("bulk_modulus_b", "double", "eq 3 slope b in 1 - exp(-a - b P)", "1/Pa", 0.0, 1e-3),
    ParamSpec("fluid_density", "double", "fluid density rho (Table 1)", "kg/m^3", _POS, 1e5),
    ParamSpec("relief_pressure", "double", "relief valve cracking pressure P_rel (Table 1: 40 bar)", "Pa", _POS, 1e9),
    ParamSpec("relief_override", "double", "pressure rise above cracking at full pump flow (assumed)", "Pa", _POS, 1e8),
    ParamSpec("stroke", "double", "cylinder stroke l (Table 1: 500 mm)", "m", _POS, 100.0),
    ParamSpec("volume_pump_line", "double", "dead volume of chamber 1 V_c1 (Table 2: 0.1996 L)", "m^3", _POS, 1.0),
    ParamSpec("volume_head", "double", "head-side dead volume V_ch (Table 2: 0.0394 L)", "m^3", _POS, 1.0),
    ParamSpec("volume_rod", "double", "rod-side dead volume V_cr (Table 2: 0.201 L)", "m^3", _POS, 1.0),
    ParamSpec("viscous_up", "double", "viscous friction sigma_u, extension (Table 2)", "N s/m", 0.0, 1e8),
    ParamSpec("viscous_down", "double", "viscous friction sigma_d, retraction (Table 2)", "N s/m", 0.0, 1e8),
    ParamSpec("coulomb_up", "double", "Coulomb friction F_cu (Table 2)", "N", 0.0, 1e7),
    ParamSpec("coulomb_down", "double", "Coulomb friction F_cd (Table 2)", "N", 0.0, 1e7),
    ParamSpec("stiction_up", "double", "static friction F_su (Table 2)", "N", 0.0, 1e7),
    ParamSpec("stiction_down", "double", "static friction F_sd (missing in Table 2; assumed = F_su)", "N", 0.0, 1e7),
    ParamSpec("stribeck_velocity_up", "double", "Stribeck velocity C_su (Table 2)", "m/s", _POS, 10.0),
    ParamSpec("stribeck_velocity_down", "double", "Stribeck velocity C_sd (Table 2)", "m/s", _POS, 10.0),
    ParamSpec("friction_velocity_eps", "double", "tanh(v/eps) width replacing sign(v) (assumed)", "m/s", _POS, 1.0),
    ParamSpec(
        "valve_transition_dp", "double", "laminar transition dP_t of the regularised orifice law", "Pa", _POS, 1e7
    ),
    ParamSpec("cv_dp_min", "double", "lower end of the Cv fit domain (eq 6); Cv held below", "Pa", 0.0, 1e8),
    ParamSpec("cv_dp_max", "double", "upper end of the Cv fit domain (eq 6); Cv held above", "Pa", 0.0, 1e8),
    ParamSpec("cv_coefficients", "double_array", "eq 6 polynomial, highest power first, dP in MPa", "1"),
    ParamSpec("stop_stiffness", "double", "end-stop contact stiffness (assumed)", "N/m", _POS, 1e12),
    ParamSpec("stop_damping", "double", "end-stop contact damping (assumed)", "N s/m", 0.0, 1e10),
    ParamSpec(
        "pressure_floor", "double", "lowest gauge pressure a chamber can reach (cavitation)", "Pa", -1.0e5, 1.0e6
    ),
)

MODEL_SCHEMA = ParamSchema("plant_sim.model", MODEL_SPECS)


@dataclass(frozen=True)
class PlantParams:
    """Physical and model parameters of the EHA, SI units (see docs/model.md for each source)."""

    area_head: float
    area_rod: float
    valve_area: float
    pump_displacement: float
    motor_gain: float
    command_limit: float
    load_force: float
    piston_mass: float
    bulk_modulus_max: float
    bulk_modulus_a: float
    bulk_modulus_b: float
    fluid_density: float
    relief_pressure: float
    relief_override: float
    stroke: float
    volume_pump_line: float
    volume_head: float
    volume_rod: float
    viscous_up: float
    viscous_down: float
    coulomb_up: float
    coulomb_down: float
    stiction_up: float
    stiction_down: float
    stribeck_velocity_up: float
    stribeck_velocity_down: float
    friction_velocity_eps: float
    valve_transition_dp: float
    cv_dp_min: float
    cv_dp_max: float
    cv_coefficients: tuple[float, ...]
    stop_stiffness: float
    stop_damping: float
    pressure_floor: float

    def __post_init__(self) -> None:
        if len(self.cv_coefficients) != 8:
            raise ParameterError(
                f"parameter 'cv_coefficients' must have 8 entries (eq 6 is a 7th-order polynomial), "
                f"got {len(self.cv_coefficients)}"
            )
        if not self.cv_dp_min < self.cv_dp_max:
            raise ParameterError(
                f"parameter 'cv_dp_min' ({self.cv_dp_min:g} Pa) must be below 'cv_dp_max' ({self.cv_dp_max:g} Pa)"
            )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> PlantParams:
        """Validate and build from a flat mapping of the `model.*` names (prefix stripped)."""
        checked = MODEL_SCHEMA.validate(values)
        return cls(**checked)

    @classmethod
    def from_config(cls, overrides: Mapping[str, Any] | None = None) -> PlantParams:
        """Defaults from `config/plant_sim.yaml`, with optional `model.*`-stripped overrides."""
        values = model_section(default_params("plant_sim"))
        values.update(overrides or {})
        return cls.from_mapping(values)

    def replace(self, **changes: Any) -> PlantParams:
        values = asdict(self)
        values.update(changes)
        return PlantParams.from_mapping(values)

    @cached_property
    def _array(self) -> npt.NDArray[np.float64]:
        out: list[float] = []
        for fld in fields(self):
            value = getattr(self, fld.name)
            out.extend(value if isinstance(value, tuple) else [value])
        arr = np.array(out, dtype=np.float64)
        arr.setflags(write=False)
        return arr

    def to_array(self) -> npt.NDArray[np.float64]:
        """Packed parameter vector for the compiled kernels (read-only)."""
        return self._array

    @property
    def max_pump_flow(self) -> float:
        """Pump flow at the command limit, m^3/s."""
        return self.pump_displacement * self.motor_gain * self.command_limit / 60.0


def model_section(params: Mapping[str, Any]) -> dict[str, Any]:
    """The `model.*` entries of a node parameter mapping, prefix stripped."""
    return {k[len("model.") :]: v for k, v in params.items() if k.startswith("model.")}


def _index() -> dict[str, int]:
    idx: dict[str, int] = {}
    i = 0
    for fld in fields(PlantParams):
        if fld.name == "cv_coefficients":
            idx["cv_c0"] = i
            i += 8
        else:
            idx[fld.name] = i
            i += 1
    return idx


IDX: dict[str, int] = _index()
