"""Scenario files: parsing, layering of defaults / scenario / variant / overrides, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from eha_bringup.errors import CommandError
from eha_bringup.scenario.definition import load_scenario, params_document
from eha_common.errors import ConfigFileError
from eha_common.schema import default_params, load_params_file


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "demo.yaml"
    p.write_text(text)
    return p


def test_layering_and_params_file_round_trip(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        """
scenario:
  description: demo
  duration: 3.5
  seed: 9
  variants:
    a: {plant_sim: {integrator: {substeps: 3}}}
    b: {}
plant_sim:
  ros__parameters:
    integrator: {substeps: 1}
""",
    )
    sc = load_scenario(str(p))
    assert sc.duration == 3.5 and sc.variant_names() == ["a", "b"]
    pa = sc.node_params("a")
    pb = sc.node_params("b", overrides={"plant_sim": {"seed": 4}})
    assert pa["plant_sim"]["integrator.substeps"] == 3
    assert pb["plant_sim"]["integrator.substeps"] == 1
    assert pa["plant_sim"]["seed"] == 9 and pb["plant_sim"]["seed"] == 4
    # Everything else comes from config/plant_sim.yaml.
    assert pa["plant_sim"]["model.area_head"] == default_params("plant_sim")["model.area_head"]
    out = tmp_path / "params.yaml"
    out.write_text(yaml.safe_dump(params_document(pa)))
    assert load_params_file(out, "plant_sim") == pa["plant_sim"]
    assert sc.run_name("a") == "demo__a"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("plant_sim: {ros__parameters: {}}\n", "needs a 'scenario:' section"),
        ("scenario: {duration: -1}\n", "duration"),
        ("scenario: {duration: 1, speed: 2}\n", "unknown key"),
        ("scenario: {duration: 1}\nplanet_sim: {ros__parameters: {}}\n", "unknown section"),
        ("scenario: {duration: 1, variants: {x: {observr: {kappa: 1}}}}\n", "not a node section"),
        ("scenario: {duration: 1\n", "not valid YAML"),
    ],
)
def test_bad_scenario_files_name_the_problem(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ConfigFileError, match=match):
        load_scenario(str(write(tmp_path, text)))


def test_unknown_scenario_and_variant(tmp_path: Path) -> None:
    with pytest.raises(CommandError, match="no scenario"):
        load_scenario("does_not_exist")
    sc = load_scenario(str(write(tmp_path, "scenario: {duration: 1, variants: {on: {}}}\n")))
    with pytest.raises(CommandError, match="no variant 'off'"):
        sc.node_params("off")
