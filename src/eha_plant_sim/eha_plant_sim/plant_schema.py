"""Parameter schema of the `plant_sim` node (and of the plant simulator core), ROS-free.

The fixed part (`BASE_SPECS`) covers the model (`model.*`, eha_plant_sim.config), the sample period,
clock mode, integrator, initial state, command handling, sensor noise and diagnostics. The fault part is
dynamic: ROS parameters cannot hold lists of mappings, so faults are flattened (`faults.names: ['f1']`,
`faults.f1.kind: 'gain'`, `faults.f1.start: 9.0`, ...) and `node_schema(values)` adds the keys of each
listed fault's kind (eha_plant_sim.faults). Keys of unlisted faults and keys foreign to a fault's kind
are rejected with an error naming them.

Runtime changes: `read_only=True` marks what is fixed for a run (physics, timing, seed, initial state,
the fault list and each fault's kind). Noise levels, command handling, the republish timeout and every
other fault key (sensor, window, magnitude) may change while the node runs. Defaults: config/plant_sim.yaml.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from eha_common.schema import ParamSchema, ParamSpec
from eha_common.sources import CONTROLLER, guard_specs
from eha_plant_sim.config import MODEL_SPECS
from eha_plant_sim.faults import NAMES_KEY, PREFIX, check_fault_keys, fault_names, fill_fault_defaults, keys_of

NODE_NAME = "plant_sim"
CLOCK_MODES = ("lockstep", "realtime")
OUT_OF_RANGE_POLICIES = ("clamp", "reject")


@dataclass(frozen=True)
class OpenEndedSpec(ParamSpec):
    """A double that also accepts +inf (an open end, e.g. a fault that never ends)."""

    def _check_range(self, x: float) -> None:
        if x == math.inf:
            return
        super()._check_range(x)

    def allowed(self) -> str:
        return super().allowed() + " or .inf"


def _model_specs() -> tuple[ParamSpec, ...]:
    # The physics is fixed for a run: the observer is built from the same values.
    return tuple(dataclasses.replace(s, name=f"model.{s.name}", read_only=True) for s in MODEL_SPECS)


BASE_SPECS: tuple[ParamSpec, ...] = (
    *_model_specs(),
    ParamSpec(
        "sample_period", "double", "sample / ZOH period dt (a whole number of ns)", "s", 1e-5, 1.0, read_only=True
    ),
    ParamSpec(
        "clock_mode",
        "string",
        "lockstep: the plant owns sim time (/clock) and waits for each command; realtime: wall-clock timer, ZOH",
        choices=CLOCK_MODES,
        read_only=True,
    ),
    ParamSpec(
        "republish_timeout",
        "double",
        "lockstep: wall time without the command of sample k before sample k is published again",
        "s",
        1e-3,
        60.0,
    ),
    ParamSpec(
        "start_mode",
        "string",
        "immediate: publish sample 0 at start-up and step as soon as commands arrive; on_request: publish nothing"
        " until the ~/start service (std_srvs/Trigger) is called, so every subscriber and a recorder are in place",
        choices=("immediate", "on_request"),
        read_only=True,
    ),
    ParamSpec(
        "stop_time",
        "double",
        "sim time of the last sample (0 = run until shut down); the plant then stops stepping: the run is"
        " complete once the command answering that sample is out",
        "s",
        0.0,
        1e6,
        read_only=True,
    ),
    ParamSpec(
        "watchdog.command_timeout",
        "double",
        "realtime: with no valid command (finite, answering a newer sample) for this long the pump command goes"
        " to 0 V and all four valves close (hold, the safe state); stepping resumes only on a fresh valid command",
        "s",
        0.002,
        10.0,
        read_only=True,
    ),
    ParamSpec(
        "watchdog.lockstep_stall_timeout",
        "double",
        "lockstep: wall time the plant may wait for the command of one sample before /diagnostics reports ERROR"
        " (sim time stands still meanwhile: the simulated cylinder does not move)",
        "s",
        0.01,
        3600.0,
        read_only=True,
    ),
    ParamSpec(
        "seed", "integer", "seed of the sensor-noise and noise-burst generators", "", 0, 2**32 - 1, read_only=True
    ),
    ParamSpec("integrator.substeps", "integer", "SDIRK2 sub-steps per sample period", "", 1, 1000, read_only=True),
    ParamSpec(
        "initial.position",
        "double",
        "initial piston position (at rest, pressures in static equilibrium under the load)",
        "m",
        0.0,
        100.0,
        read_only=True,
    ),
    ParamSpec(
        "command.out_of_range",
        "string",
        "a command beyond +-model.command_limit is clamped to the limit, or rejected (last valid held)",
        choices=OUT_OF_RANGE_POLICIES,
    ),
    ParamSpec("sensors.position_std", "double", "position sensor noise std (seed R_k: 0.015 m)", "m", 0.0, 1.0),
    ParamSpec(
        "sensors.position_zero",
        "double",
        "zero of the position sensor: it measures x - zero (the driver adds the zero back), so a gain fault"
        " scales the reading about this point; 0 = full retraction, the seed's Fig 13 = the start of the motion",
        "m",
        -100.0,
        100.0,
        read_only=True,
    ),
    ParamSpec("sensors.p1_std", "double", "pump-line pressure noise std (seed R_k: 2 bar)", "Pa", 0.0, 1e7),
    ParamSpec("sensors.p_head_std", "double", "head pressure noise std (seed R_k: 2 bar)", "Pa", 0.0, 1e7),
    ParamSpec("sensors.p_rod_std", "double", "rod pressure noise std (seed R_k: 2 bar)", "Pa", 0.0, 1e7),
    ParamSpec("diagnostics_period", "double", "period of /diagnostics (wall clock)", "s", 0.01, 60.0, read_only=True),
    ParamSpec("faults.names", "string_array", "names of the sensor faults (keys faults.<name>.*)", read_only=True),
    *guard_specs((CONTROLLER,)),  # sources.controller, stamps.tolerance (docs/security.md)
)


def fault_param_specs(name: str, kind: str) -> tuple[ParamSpec, ...]:
    """ParamSpecs of the keys `faults.<name>.*` of a fault of the given kind."""
    out: list[ParamSpec] = []
    for key in keys_of(kind):
        cls = OpenEndedSpec if key.allow_inf else ParamSpec
        out.append(
            cls(
                name=f"{PREFIX}{name}.{key.key}",
                type=key.type,
                description=f"fault '{name}' ({kind}): {key.description}",
                unit=key.unit,
                min=key.min,
                max=key.max,
                choices=key.choices,
                read_only=key.key == "kind",
            )
        )
    return tuple(out)


def node_schema(params: Mapping[str, Any]) -> ParamSchema:
    """The plant_sim schema for a parameter set: BASE_SPECS plus the keys of every fault in `faults.names`.

    Raises FaultSpecError naming stray or misspelt `faults.*` keys.
    """
    check_fault_keys(params)
    specs = list(BASE_SPECS)
    for n in fault_names(params):
        specs.extend(fault_param_specs(n, str(params[f"{PREFIX}{n}.kind"])))
    return ParamSchema(NODE_NAME, specs)


def prepare(params: Mapping[str, Any]) -> tuple[ParamSchema, dict[str, Any]]:
    """Schema and the parameter mapping with each fault's optional keys filled with their defaults."""
    filled = fill_fault_defaults(params)
    if filled.get(NAMES_KEY) is None:
        filled[NAMES_KEY] = []
    return node_schema(filled), filled


def validate(params: Mapping[str, Any]) -> dict[str, Any]:
    """Type- and range-checked full parameter set (unknown names rejected, fault defaults filled)."""
    schema, filled = prepare(params)
    return schema.validate(filled)


def runtime_changeable(schema: ParamSchema) -> tuple[str, ...]:
    """Names that may be set while the node runs."""
    return tuple(s.name for s in schema if not s.read_only)
