"""Fault injector semantics: every kind, their composition, parsing of the flattened configuration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eha_common.schema import config_dir, load_params_file
from eha_plant_sim.errors import FaultSpecError
from eha_plant_sim.faults import (
    DropoutFault,
    FaultInjector,
    FaultSpec,
    GainFault,
    NoiseFault,
    NonFiniteFault,
    RampFault,
    SineFault,
    StepFault,
    StuckFault,
    specs_from_params,
    specs_to_params,
)

# Healthy readings used throughout: [position m, P1 Pa, Ph Pa, Pr Pa].
Y = np.array([0.2, 1.0e6, 2.0e6, 3.0e5])


def injector(*specs, seed: int = 0) -> FaultInjector:
    return FaultInjector(specs, np.random.default_rng(seed))


def pos(inj: FaultInjector, t: float, y: np.ndarray = Y) -> float:
    return float(inj.apply(t, y).values[0])


def test_no_fault_passes_readings_through() -> None:
    r = injector().apply(3.0, Y)
    np.testing.assert_array_equal(r.values, Y)
    assert r.valid.all() and r.active == ()


def test_step_window_is_start_inclusive_end_exclusive() -> None:
    inj = injector(StepFault(name="f", start=1.0, end=2.0, value=0.05))
    assert pos(inj, 0.999) == 0.2
    assert pos(inj, 1.0) == pytest.approx(0.25, abs=1e-15)
    assert pos(inj, 1.999) == pytest.approx(0.25, abs=1e-15)
    assert pos(inj, 2.0) == 0.2
    assert inj.apply(1.5, Y).active == ("f",)


def test_step_open_end_and_other_channels_untouched() -> None:
    inj = injector(StepFault(name="f", start=15.0, value=0.1))  # the seed's additive case
    r = inj.apply(1000.0, Y)
    assert r.values[0] == pytest.approx(0.3, abs=1e-15)
    np.testing.assert_array_equal(r.values[1:], Y[1:])


def test_ramp_grows_linearly_from_onset() -> None:
    inj = injector(RampFault(name="d", start=1.0, rate=0.01))
    assert pos(inj, 1.0) == pytest.approx(0.2, abs=1e-15)  # 0.01 * 0
    assert pos(inj, 1.5) == pytest.approx(0.205, abs=1e-15)  # 0.2 + 0.01 * 0.5
    assert pos(inj, 3.0) == pytest.approx(0.22, abs=1e-15)  # 0.2 + 0.01 * 2


def test_sine_amplitude_frequency_phase() -> None:
    inj = injector(SineFault(name="s", start=1.0, amplitude=0.1, frequency=0.5))
    assert pos(inj, 1.0) == pytest.approx(0.2, abs=1e-15)  # sin(0) = 0
    assert pos(inj, 1.5) == pytest.approx(0.3, abs=1e-15)  # sin(2 pi 0.5 0.5) = sin(pi/2) = 1
    assert pos(inj, 2.0) == pytest.approx(0.2, abs=1e-15)  # sin(pi) = 0
    assert pos(inj, 2.5) == pytest.approx(0.1, abs=1e-15)  # sin(3 pi / 2) = -1
    shifted = injector(SineFault(name="s", start=1.0, amplitude=0.1, frequency=0.5, phase=math.pi / 2))
    assert pos(shifted, 1.0) == pytest.approx(0.3, abs=1e-15)  # sin(pi/2)


@pytest.mark.parametrize(("gain", "expected"), [(0.0, 0.0), (0.7, 0.14), (1.0, 0.2), (-1.0, -0.2)])
def test_gain_multiplies_the_reading(gain: float, expected: float) -> None:
    inj = injector(GainFault(name="g", start=9.0, value=gain))
    assert pos(inj, 8.999) == 0.2
    assert pos(inj, 9.0) == pytest.approx(expected, abs=1e-15)


def test_stuck_holds_the_value_of_the_previous_sample() -> None:
    inj = injector(StuckFault(name="s", start=1.5, end=4.0))
    outs = [pos(inj, t, np.array([y, 0.0, 0.0, 0.0])) for t, y in [(0, 0.1), (1, 0.2), (2, 0.3), (3, 0.4), (4, 0.5)]]
    # previous sample before onset (t = 1) read 0.2: held at t = 2 and 3, released at t = 4 (end exclusive)
    assert outs == [0.1, 0.2, 0.2, 0.2, 0.5]


def test_stuck_from_the_first_sample_holds_that_sample() -> None:
    inj = injector(StuckFault(name="s", start=0.0))
    assert [pos(inj, t, np.array([y, 0, 0, 0])) for t, y in [(0, 0.1), (1, 0.2)]] == [0.1, 0.1]


def test_stuck_relatches_after_a_gap() -> None:
    inj = injector(StuckFault(name="a", start=1.0, end=2.0), StuckFault(name="b", start=3.0))
    seq = [(0, 0.1), (1, 0.2), (2, 0.3), (3, 0.4), (4, 0.5)]
    assert [pos(inj, t, np.array([y, 0, 0, 0])) for t, y in seq] == [0.1, 0.1, 0.3, 0.3, 0.3]


def test_dropout_marks_the_channel_invalid_only() -> None:
    inj = injector(DropoutFault(name="d", sensor="p_head", start=1.0, end=2.0))
    assert inj.apply(0.5, Y).valid.tolist() == [True, True, True, True]
    assert inj.apply(1.5, Y).valid.tolist() == [True, True, False, True]
    assert inj.apply(2.0, Y).valid.tolist() == [True, True, True, True]


@pytest.mark.parametrize(("replacement", "check"), [("nan", math.isnan), ("inf", lambda v: v == math.inf)])
def test_nonfinite_replaces_the_reading(replacement: str, check) -> None:
    inj = injector(NonFiniteFault(name="n", start=1.0, replacement=replacement))
    assert pos(inj, 0.0) == 0.2
    assert check(pos(inj, 1.0))


def test_nonfinite_negative_inf() -> None:
    assert pos(injector(NonFiniteFault(name="n", start=0.0, replacement="-inf")), 0.0) == -math.inf


def test_noise_burst_draws_from_the_injector_generator() -> None:
    std = 0.5
    inj = injector(NoiseFault(name="b", start=0.0, end=1.0, std=std), seed=42)
    ref = np.random.default_rng(42)
    t = np.arange(20000) * 5e-5  # all inside [0, 1)
    added = np.array([pos(inj, ti) - 0.2 for ti in t])
    np.testing.assert_allclose(added, std * ref.standard_normal(t.size), rtol=0, atol=1e-15)
    # statistics with the stated tolerances: mean within 4 sigma / sqrt(N), std within 2 % (4 std errors)
    assert abs(added.mean()) < 4 * std / math.sqrt(t.size)
    assert added.std() == pytest.approx(std, rel=0.02)
    assert pos(inj, 1.0) == 0.2  # burst over: nothing added, nothing drawn


def test_pressure_sensor_fault_acts_on_its_channel_only() -> None:
    inj = injector(StepFault(name="p", sensor="p_rod", start=0.0, value=1.0e5))
    r = inj.apply(0.0, Y)
    np.testing.assert_array_equal(r.values, [0.2, 1.0e6, 2.0e6, 4.0e5])


# -- composition -------------------------------------------------------------------------------------


def test_gain_then_additive() -> None:
    specs = [StepFault(name="a", start=0.0, value=0.05), GainFault(name="g", start=0.0, value=0.7)]
    # y = 0.7 * 0.2 + 0.05 = 0.19, whatever the configuration order
    assert pos(injector(*specs), 1.0) == pytest.approx(0.19, abs=1e-15)
    assert pos(injector(*reversed(specs)), 1.0) == pytest.approx(0.19, abs=1e-15)


def test_dead_sensor_still_shows_an_offset() -> None:
    inj = injector(GainFault(name="g", start=0.0, value=0.0), StepFault(name="a", start=0.0, value=0.1))
    assert pos(inj, 0.0) == pytest.approx(0.1, abs=1e-15)


def test_gains_multiply_and_additives_sum() -> None:
    inj = injector(
        GainFault(name="g1", start=0.0, value=0.5),
        GainFault(name="g2", start=0.0, value=0.5),
        StepFault(name="a", start=0.0, value=0.01),
        RampFault(name="r", start=0.0, rate=0.02),
    )
    assert pos(inj, 1.0) == pytest.approx(0.25 * 0.2 + 0.01 + 0.02, abs=1e-15)


def test_nonfinite_overrides_gain_and_offset() -> None:
    inj = injector(GainFault(name="g", start=0.0, value=0.7), NonFiniteFault(name="n", start=1.0))
    assert pos(inj, 0.0) == pytest.approx(0.14, abs=1e-15)
    assert math.isnan(pos(inj, 1.0))


def test_stuck_hides_a_later_offset_and_holds_the_faulty_value() -> None:
    inj = injector(StepFault(name="a", start=1.0, value=0.05), StuckFault(name="s", start=2.0))
    seq = [(0, 0.1), (1, 0.2), (2, 0.3), (3, 0.4)]
    # t = 1 reads 0.2 + 0.05 = 0.25; stuck from t = 2 holds that
    out = [pos(inj, t, np.array([y, 0, 0, 0])) for t, y in seq]
    np.testing.assert_allclose(out, [0.1, 0.25, 0.25, 0.25], atol=1e-15)


def test_dropout_with_offset_keeps_the_value_but_invalid() -> None:
    inj = injector(StepFault(name="a", start=0.0, value=0.05), DropoutFault(name="d", start=0.0))
    r = inj.apply(0.0, Y)
    assert not r.valid[0] and r.values[0] == pytest.approx(0.25, abs=1e-15)
    assert r.active == ("a", "d")


def test_reset_forgets_the_held_value() -> None:
    inj = injector(StuckFault(name="s", start=1.0))
    pos(inj, 0.0, np.array([0.1, 0, 0, 0]))
    assert pos(inj, 1.0, np.array([0.2, 0, 0, 0])) == 0.1
    inj.reset(np.random.default_rng(0))
    assert pos(inj, 1.0, np.array([0.3, 0, 0, 0])) == 0.3


# -- configuration -----------------------------------------------------------------------------------


def test_flattened_parameters_give_typed_specs_with_defaults() -> None:
    specs = specs_from_params(
        {
            "faults.names": ["g", "n"],
            "faults.g.kind": "gain",
            "faults.g.start": 9.0,
            "faults.g.value": 0.0,
            "faults.n.kind": "noise",
            "faults.n.sensor": "p1",
            "faults.n.start": 1.0,
            "faults.n.end": 2.0,
            "faults.n.std": 1e4,
            "model.stroke": 0.5,  # other prefixes are ignored
        }
    )
    assert specs == (
        GainFault(name="g", sensor="position", start=9.0, end=math.inf, value=0.0),
        NoiseFault(name="n", sensor="p1", start=1.0, end=2.0, std=1e4),
    )
    assert specs_from_params(specs_to_params(specs)) == specs


def test_the_base_class_is_not_a_fault() -> None:
    with pytest.raises(FaultSpecError, match="concrete kind"):
        FaultSpec(name="f", start=0.0)


def test_spec_is_frozen() -> None:
    spec = GainFault(name="g", start=0.0, value=0.7)
    with pytest.raises(AttributeError):
        spec.value = 0.5  # type: ignore[misc]


@pytest.mark.parametrize(
    ("params", "needle"),
    [
        (
            {"faults.names": ["f1"], "faults.f1.kind": "gain", "faults.f1.start": 1.0, "faults.f1.valeu": 0.0},
            "unknown key(s) 'valeu' (did you mean 'value'?)",
        ),
        (
            {
                "faults.names": ["f1"],
                "faults.f1.kind": "gain",
                "faults.f1.start": 1.0,
                "faults.f1.value": 0.0,
                "faults.f2.kind": "step",
            },
            "'faults.f2.kind' belong to no fault listed",
        ),
        (
            {"faults.names": ["f1"], "faults.f1.kind": "gian"},
            "'faults.f1.kind' = 'gian' is unknown (did you mean 'gain'?)",
        ),
        ({"faults.names": ["f1"]}, "has no 'faults.f1.kind'"),
        ({"faults.names": ["f1"], "faults.f1.kind": "gain", "faults.f1.start": 1.0}, "missing 'faults.f1.value'"),
        (
            {
                "faults.names": ["f1"],
                "faults.f1.kind": "step",
                "faults.f1.start": 2.0,
                "faults.f1.end": 1.0,
                "faults.f1.value": 0.1,
            },
            "end = 1.0 s must be later than start = 2.0 s",
        ),
        (
            {"faults.names": ["f1"], "faults.f1.kind": "step", "faults.f1.start": 1.0, "faults.f1.value": math.nan},
            "'faults.f1.value' = nan must be finite",
        ),
        (
            {"faults.names": ["f1"], "faults.f1.kind": "step", "faults.f1.start": 1.0, "faults.f1.value": "big"},
            "'faults.f1.value' = 'big' must be a number",
        ),
        (
            {
                "faults.names": ["f1"],
                "faults.f1.kind": "step",
                "faults.f1.sensor": "velocity",
                "faults.f1.start": 1.0,
                "faults.f1.value": 0.1,
            },
            "sensor 'velocity' is unknown",
        ),
        ({"faults.names": ["f1", "f1"]}, "appears twice"),
        ({"faults.names": ["1bad"]}, "'1bad'"),
        (
            {"faults.names": ["f1"], "faults.f1.kind": "noise", "faults.f1.start": 0.0, "faults.f1.std": -1.0},
            "std = -1.0 must be >= 0",
        ),
        (
            {
                "faults.names": ["f1"],
                "faults.f1.kind": "nonfinite",
                "faults.f1.start": 0.0,
                "faults.f1.replacement": "zero",
            },
            "replacement = 'zero' is not allowed",
        ),
    ],
)
def test_bad_specs_are_rejected_with_the_reason(params: dict, needle: str) -> None:
    with pytest.raises(FaultSpecError) as err:
        specs_from_params(params)
    assert needle in str(err.value)


@pytest.mark.parametrize(
    ("file", "expected"),
    [
        ("seed_additive.yaml", StepFault(name="additive", start=15.0, value=0.1)),
        ("seed_gain_zero.yaml", GainFault(name="dead_sensor", start=9.0, value=0.0)),
        ("seed_gain_07.yaml", GainFault(name="degraded", start=12.0, value=0.7)),
    ],
)
def test_seed_fault_files(file: str, expected) -> None:
    specs = specs_from_params(load_params_file(config_dir() / "faults" / file, "plant_sim"))
    assert specs == (expected,)


def test_gain_scales_the_reading_about_the_sensor_zero() -> None:
    # A sensor measuring from z = 0.25 m (seed Fig 13 geometry): y = z + g (y_h - z); an offset adds on top.
    specs = (GainFault(name="g", start=0.0, value=0.7), StepFault(name="b", start=0.0, value=0.01))
    inj = FaultInjector(specs, np.random.default_rng(0), (0.25, 0.0, 0.0, 0.0))
    y = inj.apply(1.0, np.array([0.30, 1.0e6, 2.0e6, 3.0e5])).values
    assert y[0] == pytest.approx(0.25 + 0.7 * 0.05 + 0.01, abs=1e-15)
    np.testing.assert_array_equal(y[1:], [1.0e6, 2.0e6, 3.0e5])  # gauge pressures: zero 0
    # Zero at full retraction (default): the same gain is 0.3 x of error.
    assert pos(injector(GainFault(name="g", start=0.0, value=0.7)), 1.0, np.array([0.30, 0, 0, 0.0])) == 0.7 * 0.30
    with pytest.raises(FaultSpecError, match="zeros"):
        FaultInjector(specs, np.random.default_rng(0), (math.nan, 0.0, 0.0, 0.0))
