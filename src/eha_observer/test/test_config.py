"""Observer configuration: defaults from config/observer.yaml, seed unit conversion, validation, plant file."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from eha_common.errors import ConfigFileError, ParameterError, UnknownParameterError
from eha_observer.config import SCHEMA, ObserverConfig, load_params, load_plant_params
from eha_observer.errors import ObserverConfigError
from eha_plant_sim.config import PlantParams

CONFIG = Path(__file__).resolve().parents[3] / "config"


def test_defaults_are_the_seed_values_in_si() -> None:
    cfg = ObserverConfig.from_config()
    # Q_c^a (Section 5.1.2): [1e-10, 1e-12, 1e-10 bar^2/s x3, 2.25e-7]; 1 bar^2 = 1e10 Pa^2.
    assert cfg.process_noise == pytest.approx((1e-10, 1e-12, 1e-10 * 1e10, 1e-10 * 1e10, 1e-10 * 1e10, 2.25e-7))
    # R_k rows 2-5: .015^2 m^2, (2 bar)^2 = (2e5 Pa)^2 three times (the last printed "2" read as 2^2).
    assert cfg.measurement_noise == pytest.approx((0.015**2, 4e10, 4e10, 4e10))
    assert cfg.sample_period == 1e-3 and cfg.substeps == 2
    assert cfg.fault_gain == pytest.approx(1.0 - math.exp(-0.1))  # tau_d = 10 ms at 1 kHz
    assert cfg.calibration_steps == 2000
    assert ObserverConfig() == cfg  # the dataclass defaults document the same values


def test_scales_multiply_q_and_r() -> None:
    cfg = ObserverConfig.from_config({"noise.q_scale": 10.0, "noise.r_scale": 4.0})
    assert cfg.process_noise[5] == pytest.approx(2.25e-6)
    assert cfg.measurement_noise[0] == pytest.approx(4 * 0.015**2)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"validity.position_min": 1.0}, "validity.position_min"),
        ({"validity.pressure_max": -2e6}, "validity.pressure_min"),
        ({"detector.release_ratio": 1.5}, "detector.release_ratio"),
        ({"noise.position_std": 0.0}, "noise.position_std"),
        ({"integrator.substeps": 0}, "integrator.substeps"),
        ({"clock_mode": "fast"}, "clock_mode"),
        ({"fault.time_constant": -0.1}, "fault.time_constant"),
    ],
)
def test_bad_values_are_rejected_by_name(overrides: dict[str, object], match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        ObserverConfig.from_params(load_params(overrides))


def test_unknown_parameter_suggests_the_name() -> None:
    with pytest.raises(UnknownParameterError, match=r"did you mean 'detector\.kappa'"):
        load_params({"detector.kapa": 0.02})


def test_every_parameter_has_a_range_or_choices() -> None:
    for spec in SCHEMA:
        if spec.type in ("double", "integer"):
            assert spec.min is not None and spec.max is not None, spec.name
        assert spec.description, spec.name


def test_plant_params_come_from_the_plant_file() -> None:
    assert load_plant_params("") == PlantParams.from_config()


def test_plant_file_sample_period_must_match(tmp_path: Path) -> None:
    text = (CONFIG / "plant_sim.yaml").read_text()
    assert "sample_period: 0.001" in text
    f = tmp_path / "plant.yaml"
    f.write_text(text.replace("sample_period: 0.001", "sample_period: 0.002"))
    with pytest.raises(ObserverConfigError, match="sample_period"):
        load_plant_params(str(f), 1e-3)
    assert load_plant_params(str(f), 2e-3).piston_mass == PlantParams.from_config().piston_mass


def test_plant_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigFileError, match="cannot read"):
        load_plant_params(str(tmp_path / "missing.yaml"))
    f = tmp_path / "empty.yaml"
    f.write_text("plant_sim:\n  ros__parameters:\n    seed: 1\n")
    with pytest.raises(ObserverConfigError, match="model"):
        load_plant_params(str(f))
    g = tmp_path / "bad.yaml"
    g.write_text((CONFIG / "plant_sim.yaml").read_text().replace("piston_mass: 0.43", "piston_mass: -1.0"))
    with pytest.raises(ParameterError, match="piston_mass"):
        load_plant_params(str(g))
