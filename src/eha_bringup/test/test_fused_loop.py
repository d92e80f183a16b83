"""The fused closed loop (eha_bringup.scenario.fused) against the step-by-step runner (closed_loop), stream by
stream: truth, measurements, validity, injected fault, estimate (incl. d^s), flag, feedback, source,
reference, command, and the sensor isolation (isolated sensors, isolation statistics). The issue allows
1e-12 m; the twins do the same float64 operations in the same order, so the streams are asserted
bit-identical (max |difference| = 0, NaN where the reference has NaN).

The cases cover the seed's scenarios (sine + additive, saw + gain 0, multistep + gain 0.7), no fault, PID,
FTC off, every fault kind of the injector (the fault catalogue, onsets moved after the calibration), several
faults at once on every channel (two noise bursts interleave their draws), the detector's persistence /
latch / hysteresis, the switch's return policy, observer resets (a tiny covariance bound) and the
controller's stale-feedback stop (a long position dropout), the observer's start-up (position prior with the
gated calibration, or from the first reading) and the pressure-sensor isolation with the main observer's
reconfiguration (every pressure fault kind of the catalogue, isolation disabled, two pressure faults).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from eha_bringup.scenario.closed_loop import LoopLog, run_inprocess
from eha_bringup.scenario.definition import load_scenario
from eha_bringup.scenario.fused import (
    FaultTerms,
    FusedLoop,
    UnsupportedByFusedError,
    run_fused,
    sample_times,
)

STREAMS = (
    "t",
    "truth",
    "measured",
    "valid",
    "injected_fault",
    "estimate",
    "flag",
    "feedback",
    "reference",
    "command",
    "isolated",
    "isolation_statistic",
)


def max_difference(a: LoopLog, b: LoopLog) -> dict[str, float]:
    """Per stream max |a - b| (0 where both are NaN or equal infinities; inf where only one is NaN)."""
    out: dict[str, float] = {}
    for name in STREAMS:
        x = np.asarray(getattr(a, name), dtype=np.float64)
        y = np.asarray(getattr(b, name), dtype=np.float64)
        assert x.shape == y.shape, name
        nx, ny = np.isnan(x), np.isnan(y)
        if not np.array_equal(nx, ny):
            out[name] = float("inf")
            continue
        same = nx | (x == y)  # also +-inf on both sides
        out[name] = float(np.max(np.abs(np.where(same, 0.0, x) - np.where(same, 0.0, y)), initial=0.0))
    return out


def assert_same(fused: LoopLog, step: LoopLog) -> None:
    diff = max_difference(fused, step)
    assert all(v == 0.0 for v in diff.values()), diff
    assert fused.source == step.source
    assert fused.fault_windows == step.fault_windows
    for name in STREAMS:  # bit-identical, also the signs of zeros
        x = np.asarray(getattr(fused, name), dtype=np.float64)
        y = np.asarray(getattr(step, name), dtype=np.float64)
        assert np.array_equal(x.view(np.int64), y.view(np.int64)) or np.array_equal(x, y, equal_nan=True), name


def both(name: str, variant: str, duration: float, overrides: dict[str, dict[str, Any]] | None = None) -> LoopLog:
    sc = load_scenario(name)
    fused = run_fused(sc, variant, duration=duration, overrides=overrides)
    step = run_inprocess(sc, variant, duration=duration, overrides=overrides)
    assert_same(fused, step)
    return fused


@pytest.mark.parametrize(
    ("scenario", "variant", "duration", "overrides"),
    [
        ("additive_sine", "ftc_on", 17.0, None),  # step +0.1 m from 15 s
        ("additive_sine", "ftc_off", 16.0, None),
        ("gain_zero_saw", "ftc_on", 11.0, None),  # gain 0 from 9 s
        ("gain_07_multistep", "ftc_on", 14.0, None),  # gain 0.7 from 12 s
        ("catalogue/sensor_faults", "none", 6.0, None),  # no fault
        ("additive_sine", "ftc_on", 16.0, {"controller": {"controller_type": "pid"}}),
        (
            "gain_07_multistep",
            "ftc_on",
            5.0,
            {
                "controller": {"controller_type": "pid", "reference.type": "hold"},
                "plant_sim": {"faults.degraded.start": 3.0},
            },
        ),
    ],
    ids=[
        "sine_additive",
        "sine_additive_ftc_off",
        "saw_gain0",
        "multistep_gain07",
        "no_fault",
        "pid_sine",
        "pid_hold",
    ],
)
def test_seed_scenarios_are_bit_identical(
    scenario: str, variant: str, duration: float, overrides: dict[str, dict[str, Any]] | None
) -> None:
    log = both(scenario, variant, duration, overrides)
    faulty = variant != "none"
    assert log.flag.any() == faulty  # each case reaches its fault (and the fault-free one raises no flag)


def test_seed_zero_variant_is_bit_identical() -> None:
    # gain_07_multistep ftc_off_seed_zero: the gain 0.7 from 12 s scales the reading about the sensor's zero
    # 0.25 m (sensors.position_zero); small readings: no flag within 14 s, but the fault is injected.
    log = both("gain_07_multistep", "ftc_off_seed_zero", 14.0)
    late = log.t >= 12.0
    assert np.all(log.injected_fault[~late] == 0.0) and np.any(np.abs(log.injected_fault[late]) > 1e-3)


CATALOGUE_ONSET = 2.5  # s, after the observer's 2 s calibration


@pytest.mark.parametrize(
    "variant", ["step", "drift", "sinusoid", "gain_0", "stuck", "dropout", "noise_burst", "nonfinite_burst"]
)
def test_every_fault_kind_is_bit_identical(variant: str) -> None:
    sc = load_scenario("catalogue/sensor_faults")
    section = sc.variants[variant]["plant_sim"]
    shift = CATALOGUE_ONSET - float(section["faults.f.start"])
    ov: dict[str, Any] = {"faults.f.start": CATALOGUE_ONSET}
    if "faults.f.end" in section:
        ov["faults.f.end"] = float(section["faults.f.end"]) + shift
    both("catalogue/sensor_faults", variant, 4.0, {"plant_sim": ov})


PRESSURE_ONSET = 2.5  # s


@pytest.mark.parametrize(
    "variant",
    [f"{s}_{k}" for s in ("p1", "p_head", "p_rod") for k in ("gain_0.5", "step", "stuck", "drift", "dropout")],
)
def test_pressure_faults_and_isolation_are_bit_identical(variant: str) -> None:
    """Each pressure fault of the catalogue, moved to 2.5 s: the bank isolates the sensor within 3 s and the main
    observer is reconfigured (its state replaced by the blind member's) bit for bit as in the stepwise runner."""
    sc = load_scenario("catalogue/sensor_faults")
    section = sc.variants[variant]["plant_sim"]
    shift = PRESSURE_ONSET - float(section["faults.f.start"])
    ov: dict[str, Any] = {"faults.f.start": PRESSURE_ONSET}
    if "faults.f.end" in section:
        ov["faults.f.end"] = float(section["faults.f.end"]) + shift
    log = both("catalogue/sensor_faults", variant, 5.5, {"plant_sim": ov})
    row = next(r for name, r in (("p_head", 2), ("p_rod", 3), ("p1", 1)) if variant.startswith(name))
    assert log.isolated is not None
    assert not log.isolated[log.t < PRESSURE_ONSET, row].any()
    assert log.isolated[-1, row]  # isolated (and latched) by the end: the reconfiguration path ran


def test_two_pressure_faults_and_a_position_fault() -> None:
    plant = _faults(
        ph=dict(kind="gain", sensor="p_head", start=2.2, value=0.5),
        pr=dict(kind="step", sensor="p_rod", start=3.5, value=5e5),
        pos=dict(kind="step", sensor="position", start=4.0, value=0.1),
    )
    log = both("catalogue/sensor_faults", "none", 5.5, {"plant_sim": plant})
    assert log.isolated is not None and log.isolated[-1, 2]


@pytest.mark.parametrize(
    "observer",
    [
        {"isolation.enabled": False},
        {"initial.position_source": "sensor"},
        {"initial.position": 0.3, "calibration_gate": 2.0},  # a wrong prior: the gate decides when to calibrate
        {"calibration_time": 0.0},
    ],
    ids=["isolation_off", "start_from_sensor", "wrong_prior", "no_calibration"],
)
def test_observer_start_up_and_isolation_settings_are_bit_identical(observer: dict[str, Any]) -> None:
    plant = _faults(ph=dict(kind="step", sensor="p_head", start=2.5, value=5e5))
    both("catalogue/sensor_faults", "none", 5.0, {"plant_sim": plant, "observer": observer})


def _faults(**faults: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"faults.names": list(faults)}
    for name, keys in faults.items():
        for key, value in keys.items():
            out[f"faults.{name}.{key}"] = value
    return out


def test_many_faults_on_every_channel_at_once() -> None:
    plant = _faults(
        g=dict(kind="gain", sensor="position", start=2.2, value=0.9),
        s=dict(kind="step", sensor="position", start=2.3, end=3.0, value=0.05),
        r=dict(kind="ramp", sensor="position", start=2.6, rate=-0.02),
        n1=dict(kind="noise", sensor="p1", start=2.1, end=3.2, std=3e5),
        n2=dict(kind="noise", sensor="position", start=2.5, end=2.9, std=0.02),
        sn=dict(kind="sine", sensor="p_head", start=2.0, amplitude=2e5, frequency=5.0, phase=0.3),
        st=dict(kind="stuck", sensor="p_rod", start=2.4, end=2.8),
        nf=dict(kind="nonfinite", sensor="p_head", start=2.7, end=2.75, replacement="inf"),
        nf2=dict(kind="nonfinite", sensor="p_head", start=2.72, end=2.8, replacement="-inf"),
        d=dict(kind="dropout", sensor="p1", start=3.0, end=3.3),
        st0=dict(kind="stuck", sensor="p1", start=0.0, end=0.5),
    )
    observer = {"detector.persistence": 3, "detector.release_ratio": 0.5, "detector.release_persistence": 20}
    switch = {"return_policy": "return", "return_after_samples": 50}
    both("catalogue/sensor_faults", "none", 3.6, {"plant_sim": plant, "observer": observer, "ftc_switch": switch})


def test_latched_detector_and_ftc_off() -> None:
    both("additive_sine", "ftc_off", 15.5, {"observer": {"detector.latch": True, "detector.kappa": 0.02}})


def test_observer_resets_are_bit_identical() -> None:
    # A covariance bound below the initial covariance's: every step fails, the filter resets and
    # re-initialises from the same sample's reading (SupervisedObserver: mid-run, from the sensor), so from
    # sample 1 on the estimate is the position reading (sample 0 starts from the start-up prior, no check).
    log = both("additive_sine", "ftc_on", 1.0, {"observer": {"health.max_covariance_trace": 1e-6}})
    assert np.array_equal(log.estimate[1:, 1], log.measured[1:, 0])


def test_stale_feedback_stops_the_controller() -> None:
    # A long position dropout with FTC off: the switch holds 10 samples, then forwards nothing; the
    # controller holds its command, then commands 0 V (stale) and restarts its filters when feedback returns.
    plant = _faults(d=dict(kind="dropout", sensor="position", start=2.5, end=2.6))
    log = both("catalogue/sensor_faults", "none", 3.0, {"plant_sim": plant, "ftc_switch": {"enabled": False}})
    k = int(np.argmax(log.t >= 2.58))
    assert log.command[k] == 0.0 and np.isnan(log.feedback[k])


def test_sensor_noise_block_draw_equals_per_sample_draws() -> None:
    a = np.random.default_rng(np.random.SeedSequence(5).spawn(2)[0])
    b = np.random.default_rng(np.random.SeedSequence(5).spawn(2)[0])
    per_sample = np.array([a.standard_normal(4) for _ in range(1000)])
    assert np.array_equal(per_sample, b.standard_normal((1000, 4)))
    scalars = np.array([a.standard_normal() for _ in range(100)])
    assert np.array_equal(scalars, b.standard_normal(100))


def test_fault_terms_equal_the_injector() -> None:
    """FaultTerms + the composition rule give FaultInjector.apply's readings (all kinds, overlapping)."""
    from eha_plant_sim.faults import FaultInjector, specs_from_params

    params = _faults(
        g=dict(kind="gain", sensor="position", start=0.01, value=0.7),
        g2=dict(kind="gain", sensor="position", start=0.02, end=0.05, value=1.3),
        s=dict(kind="step", sensor="p1", start=0.0, value=1e5),
        r=dict(kind="ramp", sensor="p1", start=0.015, rate=2e6),
        sn=dict(kind="sine", sensor="position", start=0.005, amplitude=0.01, frequency=30.0, phase=1.0),
        n1=dict(kind="noise", sensor="p_rod", start=0.01, end=0.04, std=1e4),
        n2=dict(kind="noise", sensor="p_head", start=0.02, std=2e4),
        nf=dict(kind="nonfinite", sensor="p_rod", start=0.03, end=0.035),
        d=dict(kind="dropout", sensor="p_head", start=0.045),
    )
    specs = specs_from_params(params)
    n = 60
    t = sample_times(n, 1_000_000)
    healthy = np.random.default_rng(3).normal(size=(n, 4))
    inj = FaultInjector(specs, np.random.default_rng(9))
    terms = FaultTerms(specs, t, np.random.default_rng(9))
    for k in range(n):
        ref = inj.apply(float(t[k]), healthy[k])
        y = terms.gain[k] * healthy[k] + terms.add[k]
        y = np.where(terms.rep_set[k], terms.rep_val[k], y)
        assert np.array_equal(y, ref.values, equal_nan=True), k
        assert np.array_equal(~terms.drop[k], ref.valid), k
        assert bool(terms.active[k]) == bool(ref.active), k


def test_unknown_parameters_and_kinds_are_refused_by_name() -> None:
    from eha_bringup.scenario.definition import graph_params

    sc = load_scenario("additive_sine")
    params = graph_params(sc, "ftc_on", "lockstep", 1.0, None)
    params["observer"]["pressure_bank.enabled"] = True
    with pytest.raises(UnsupportedByFusedError, match=r"observer\.pressure_bank\.enabled"):
        FusedLoop(params)
