"""The plant_sim parameter schema: dynamic fault keys, open ends, runtime-changeable set, docs coverage."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from eha_common.errors import ParameterError
from eha_common.schema import default_params
from eha_plant_sim import plant_schema
from eha_plant_sim.errors import FaultSpecError
from eha_plant_sim.faults import FAULT_KINDS, keys_of

GAIN = {"faults.names": ["f1"], "faults.f1.kind": "gain", "faults.f1.start": 9.0, "faults.f1.value": 0.0}


def test_defaults_validate() -> None:
    values = plant_schema.validate(default_params("plant_sim"))
    assert values["faults.names"] == () and values["integrator.substeps"] == 2
    assert values["sample_period"] == 0.001 and values["clock_mode"] == "lockstep"


def test_fault_keys_extend_the_schema_with_defaults_filled() -> None:
    values = plant_schema.validate({**default_params("plant_sim"), **GAIN})
    assert values["faults.f1.end"] == math.inf and values["faults.f1.sensor"] == "position"
    schema = plant_schema.node_schema(values)
    assert schema.specs["faults.f1.kind"].read_only
    assert not schema.specs["faults.f1.value"].read_only


def test_end_accepts_inf_but_not_nan_or_minus_inf() -> None:
    spec = plant_schema.node_schema(GAIN).specs["faults.f1.end"]
    assert spec.coerce(math.inf) == math.inf and spec.coerce(12.0) == 12.0
    for bad in (math.nan, -math.inf, -1.0):
        with pytest.raises(ParameterError, match=r"faults\.f1\.end"):
            spec.coerce(bad)
    assert "or .inf" in spec.allowed()


def test_typo_in_a_fault_key_is_named() -> None:
    with pytest.raises(FaultSpecError, match=r"fault 'f1' \(kind 'gain'\) has unknown key\(s\) 'strat'"):
        plant_schema.node_schema({**GAIN, "faults.f1.strat": 1.0})


def test_runtime_changeable_set() -> None:
    schema = plant_schema.node_schema(GAIN)
    changeable = set(plant_schema.runtime_changeable(schema))
    assert {"sensors.position_std", "sensors.p1_std", "republish_timeout", "command.out_of_range"} <= changeable
    assert {"faults.f1.value", "faults.f1.start", "faults.f1.end", "faults.f1.sensor"} <= changeable
    fixed = {"seed", "sample_period", "clock_mode", "integrator.substeps", "initial.position", "faults.names"}
    assert not (fixed | {"faults.f1.kind", "model.stroke"}) & changeable


def test_docs_cover_every_parameter_and_fault_key() -> None:
    doc = (Path(__file__).resolve().parents[3] / "docs" / "plant_sim.md").read_text()
    for spec in plant_schema.BASE_SPECS:
        if not spec.name.startswith("model."):
            assert f"`{spec.name}`" in doc, spec.name
    for kind in FAULT_KINDS:
        assert f"`{kind}`" in doc, kind
        for key in keys_of(kind):
            assert f"`{key.key}`" in doc, (kind, key.key)
