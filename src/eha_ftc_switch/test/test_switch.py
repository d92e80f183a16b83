"""Rules of the flag switch core (docs/ftc_switch.md), each checked on hand-built input sequences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eha_common.errors import ParameterError, UnknownParameterError
from eha_ftc_switch.config import ReturnPolicy, SwitchConfig, load_params
from eha_ftc_switch.errors import SwitchConfigError
from eha_ftc_switch.switch import FlagSwitch, Mode, Reason, Source

BASE = SwitchConfig.from_config()


def make(**changes: object) -> FlagSwitch:
    return FlagSwitch(BASE.replace(**changes))


# ---- configuration --------------------------------------------------------------------------


def test_defaults_come_from_config_file() -> None:
    # config/ftc_switch.yaml: latch, 500 samples, 0.03 m, 10 samples hold, 5 ms age, extrapolation on.
    assert BASE.enabled is True
    assert BASE.return_policy is ReturnPolicy.LATCH
    assert (BASE.return_after_samples, BASE.max_hold_samples) == (500, 10)
    assert BASE.return_max_deviation == pytest.approx(0.03)
    assert BASE.max_estimate_age == pytest.approx(0.005)


@pytest.mark.parametrize(
    ("name", "value", "fragment"),
    [
        ("return_policy", "sometimes", "return_policy"),
        ("return_after_samples", 0, "return_after_samples"),
        ("max_hold_samples", -1, "max_hold_samples"),
        ("max_estimate_age", math.nan, "not finite"),
        ("enabled", "yes", "enabled"),
    ],
)
def test_bad_parameter_rejected_with_its_name(name: str, value: object, fragment: str) -> None:
    with pytest.raises(ParameterError, match=fragment):
        load_params({name: value})


def test_unknown_parameter_suggests_the_right_name() -> None:
    with pytest.raises(UnknownParameterError, match="did you mean 'max_hold_samples'"):
        load_params({"max_hold_sample": 3})


def test_config_object_checks_itself() -> None:
    with pytest.raises(SwitchConfigError, match="return_after_samples"):
        BASE.replace(return_after_samples=0)


# ---- rule: the seed's flag switch (Section 4, Fig. 6) -----------------------------------------


def test_flag_zero_forwards_sensor_flag_one_forwards_estimate_same_sample() -> None:
    sw = make()
    s = sw.select(0.10, 0.11, False)
    assert (s.position, s.source, s.mode, s.reason) == (0.10, Source.SENSOR, Mode.SENSOR, Reason.SENSOR)
    s = sw.select(0.20, 0.12, True)  # the flag of sample k switches sample k
    assert (s.position, s.source, s.mode, s.reason) == (0.12, Source.ESTIMATE, Mode.ESTIMATE, Reason.FAULT_FLAG)
    assert sw.stats.to_estimate == 1


# ---- rule 2: a non-finite sensor is fault evidence --------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_sensor_switches_to_estimate(bad: float) -> None:
    sw = make()
    s = sw.select(bad, 0.3, False)
    assert (s.position, s.source, s.reason) == (0.3, Source.ESTIMATE, Reason.SENSOR_NON_FINITE)
    assert sw.mode is Mode.ESTIMATE


def test_short_sensor_gap_is_bridged_without_judging_the_sensor() -> None:
    # max_missing_sensor_samples = 3 (config): three missing samples are bridged, the fourth is a fault.
    sw = make()
    sw.select(0.10, 0.10, False)
    for k in range(3):
        s = sw.select(None, 0.11 + 0.001 * k, False)
        assert (s.position, s.source, s.mode, s.reason) == (
            pytest.approx(0.11 + 0.001 * k),
            Source.ESTIMATE,
            Mode.SENSOR,
            Reason.SENSOR_GAP,
        )
    assert sw.select(0.12, 0.12, False).source is Source.SENSOR  # sensor back: the run restarts
    for _ in range(3):
        sw.select(None, 0.13, False)
    s = sw.select(None, 0.14, False)
    assert (s.position, s.mode, s.reason) == (0.14, Mode.ESTIMATE, Reason.SENSOR_MISSING)
    assert sw.stats.sensor_missing == 7 and sw.stats.to_estimate == 1


def test_sensor_gap_without_estimate_is_held_then_empty() -> None:
    sw = make(max_hold_samples=1, max_missing_sensor_samples=5)
    sw.select(0.10, None, None)
    assert sw.select(None, None, None).position == 0.10  # held, still on the sensor
    s = sw.select(None, None, None)
    assert (s.position, s.source, s.mode) == (None, Source.NONE, Mode.SENSOR)


def test_no_gap_tolerance_switches_on_the_first_missing_sample() -> None:
    s = make(max_missing_sensor_samples=0).select(None, 0.3, False)
    assert (s.source, s.mode, s.reason) == (Source.ESTIMATE, Mode.ESTIMATE, Reason.SENSOR_MISSING)


# ---- rule 3: latch and return ------------------------------------------------------------------


def test_latch_stays_on_estimate_after_flag_clears() -> None:
    sw = make()
    sw.select(0.0, 0.0, True)
    for k in range(2000):
        s = sw.select(0.001 * k, 0.001 * k + 0.001, False)
        assert s.source is Source.ESTIMATE and s.reason is Reason.LATCHED
        assert s.position == pytest.approx(0.001 * k + 0.001)


def test_operator_reset_refused_unless_clean() -> None:
    sw = make()
    sw.select(0.5, 0.1, True)
    ok, msg = sw.reset_latch()
    assert not ok and "refused" in msg and sw.mode is Mode.ESTIMATE  # flag still set
    sw.select(0.5, 0.1, False)  # flag clear but sensor 0.4 m away from the estimate
    assert sw.reset_latch()[0] is False
    sw.select(0.1 + 0.02, 0.1, False)  # within 0.03 m
    assert sw.reset_latch() == (True, "switched back to the sensor")
    assert sw.select(0.2, 0.3, False).source is Source.SENSOR
    assert sw.stats.resets == 1


def test_return_after_exactly_n_clean_samples() -> None:
    n = 5
    sw = make(return_policy="return", return_after_samples=n)
    sw.select(0.0, 0.0, True)
    for _ in range(n - 1):
        s = sw.select(0.01, 0.0, False)
        assert (s.source, s.reason) == (Source.ESTIMATE, Reason.RETURN_DWELL)
    s = sw.select(0.01, 0.0, False)  # n-th clean sample: back on the sensor in this very sample
    assert (s.position, s.source, s.reason) == (0.01, Source.SENSOR, Reason.RETURNED)
    assert sw.stats.to_sensor == 1


@pytest.mark.parametrize(
    "interrupt",
    [
        (0.01, 0.0, True),  # flag set again
        (0.05, 0.0, False),  # |sensor - estimate| = 0.05 > 0.03 m: not bumpless
        (math.nan, 0.0, False),  # sensor dropout
        (0.01, 0.0, None),  # flag unknown
        (0.01, None, False),  # no estimate to compare with
    ],
)
def test_dwell_restarts_on_an_unclean_sample(interrupt: tuple[float, float | None, bool | None]) -> None:
    n = 5
    sw = make(return_policy="return", return_after_samples=n)
    sw.select(0.0, 0.0, True)
    for _ in range(n - 1):
        sw.select(0.01, 0.0, False)
    sw.select(*interrupt)
    for _ in range(n - 1):
        assert sw.select(0.01, 0.0, False).source is Source.ESTIMATE
    assert sw.select(0.01, 0.0, False).source is Source.SENSOR  # n clean samples after the interruption


# ---- rule 4: stale / non-finite estimate, extrapolation -----------------------------------------


def test_extrapolation_uses_velocity_times_age() -> None:
    sw = make()
    sw.select(0.0, 0.0, True)
    s = sw.select(9.0, 0.200, True, estimate_age=0.002, estimate_velocity=1.5)
    assert s.position == pytest.approx(0.200 + 1.5 * 0.002, abs=1e-15)
    s = make(extrapolate_estimate=False)
    s.select(0.0, 0.0, True)
    assert s.select(9.0, 0.200, True, estimate_age=0.002, estimate_velocity=1.5).position == 0.200
    # A non-finite velocity is ignored (position used as is), never propagated.
    assert sw.select(9.0, 0.200, True, estimate_age=0.002, estimate_velocity=math.nan).position == 0.200


def test_stale_estimate_is_not_used() -> None:
    sw = make(max_hold_samples=0)
    sw.select(0.0, 0.0, True)
    s = sw.select(0.1, 0.2, True, estimate_age=0.0051)  # older than max_estimate_age = 5 ms
    assert (s.position, s.source, s.reason) == (None, Source.NONE, Reason.NO_FEEDBACK)
    assert sw.select(0.1, 0.2, True, estimate_age=0.005).position == 0.2  # boundary is usable


def test_stale_fault_message_means_flag_unknown() -> None:
    sw = make()
    s = sw.select(0.1, 0.2, True, fault_age=0.006)
    assert (s.source, s.reason) == (Source.SENSOR, Reason.OBSERVER_SILENT)
    assert sw.stats.flag_unknown == 1


# ---- rule 5: hold, then nothing; never back to a faulty sensor ---------------------------------


def test_hold_exactly_max_hold_samples_then_no_feedback() -> None:
    sw = make(max_hold_samples=3)
    sw.select(0.0, 0.25, True)  # on the estimate, last output 0.25
    for _ in range(3):
        s = sw.select(0.9, math.nan, True)
        assert (s.position, s.source, s.held, s.reason) == (0.25, Source.ESTIMATE, True, Reason.HOLD)
    s = sw.select(0.9, None, None)
    assert (s.position, s.source, s.held) == (None, Source.NONE, False)
    # The hold counter restarts after a usable value.
    assert sw.select(0.9, 0.26, True).position == 0.26
    assert sw.select(0.9, None, True).position == 0.26


def test_observer_death_on_estimate_never_falls_back_to_the_sensor() -> None:
    sw = make(max_hold_samples=2)
    sw.select(0.4, 0.1, True)
    outs = [sw.select(0.4, None, None) for _ in range(50)]  # the estimate stream stopped
    assert [o.position for o in outs[:2]] == [0.1, 0.1]
    assert all(o.position is None and o.source is Source.NONE for o in outs[2:])
    assert sw.mode is Mode.ESTIMATE


def test_no_hold_without_a_previous_output() -> None:
    s = make().select(math.nan, None, None)
    assert (s.position, s.source) == (None, Source.NONE)


# ---- rule 6: observer silent while on the sensor -----------------------------------------------


def test_observer_silent_keeps_the_sensor() -> None:
    sw = make()
    for k in range(100):
        s = sw.select(0.002 * k, None, None)
        assert (s.position, s.source, s.reason) == (0.002 * k, Source.SENSOR, Reason.OBSERVER_SILENT)
    assert sw.mode is Mode.SENSOR


# ---- rule 7: FTC disabled ----------------------------------------------------------------------


def test_disabled_always_forwards_the_sensor_and_never_nan() -> None:
    sw = make(enabled=False, max_hold_samples=1)
    s = sw.select(0.3, 0.1, True)
    assert (s.position, s.source, s.reason) == (0.3, Source.SENSOR, Reason.FTC_DISABLED)
    assert sw.select(math.nan, 0.1, True).position == 0.3  # held
    assert sw.select(math.nan, 0.1, True).position is None  # hold expired, estimate never used
    sw.reconfigure(BASE)  # FTC on again: starts from the sensor, the flag decides
    assert sw.select(0.31, 0.1, False).source is Source.SENSOR
    assert sw.select(0.31, 0.1, True).source is Source.ESTIMATE


def test_reconfigure_keeps_the_latch() -> None:
    sw = make()
    sw.select(0.0, 0.1, True)
    sw.reconfigure(BASE.replace(max_hold_samples=3))
    assert sw.mode is Mode.ESTIMATE and sw.config.max_hold_samples == 3


# ---- rule 1 on random input: never a non-finite value, never a flagged sensor -------------------


@pytest.mark.parametrize("policy", ["latch", "return"])
@pytest.mark.parametrize("enabled", [True, False])
def test_random_inputs_never_forward_non_finite(policy: str, enabled: bool) -> None:
    rng = np.random.default_rng(20160101)
    sw = make(return_policy=policy, return_after_samples=3, enabled=enabled, max_hold_samples=2)
    specials = [math.nan, math.inf, -math.inf, None]
    for _ in range(20000):
        y = float(rng.normal(0.2, 0.1)) if rng.random() > 0.1 else specials[rng.integers(4)]
        e = float(rng.normal(0.2, 0.1)) if rng.random() > 0.1 else specials[rng.integers(4)]
        f = [False, True, None][rng.choice(3, p=[0.7, 0.2, 0.1])]
        v = float(rng.normal()) if rng.random() > 0.2 else math.nan
        age = float(rng.choice([0.0, 0.001, 0.01]))
        s = sw.select(y, e, f, estimate_age=age, estimate_velocity=v)
        assert s.position is None or math.isfinite(s.position)
        assert (s.position is None) == (s.source is Source.NONE)
        if f is True and enabled:
            # A sample flagged faulty never forwards its sensor value.
            assert s.source is not Source.SENSOR
        if not enabled:
            assert s.source is not Source.ESTIMATE
        if y is None or not math.isfinite(y):
            assert s.source is not Source.SENSOR or s.held  # an invalid sample is never forwarded as sensor


# ---- the seed's additive-fault experiment, in the small ----------------------------------------


def test_seed_additive_fault_is_masked() -> None:
    """0.7 Hz, 0.4 m sine (Section 5.2.1), additive sensor fault of 0.1 m from t = 15 s.

    Observer stand-in: estimate = truth + N(0, 1 mm); d^s = sensor - estimate; flag = |d^s| > kappa
    (kappa = 0.03 m, Section 5.1.3). With FTC the feedback error stays at the estimate's noise level
    after the fault; without FTC it equals the fault (0.1 m).
    """
    rng = np.random.default_rng(7)
    dt, kappa = 1e-3, 0.03
    t = np.arange(0.0, 20.0, dt)
    truth = 0.4 * np.sin(2 * np.pi * 0.7 * t)
    fault = np.where(t >= 15.0, 0.1, 0.0)
    sensor = truth + fault + rng.normal(0, 2e-4, t.size)
    estimate = truth + rng.normal(0, 1e-3, t.size)
    flags = np.abs(sensor - estimate) > kappa
    with_ftc, without = make(), make(enabled=False)
    fb = np.array([with_ftc.select(sensor[k], estimate[k], bool(flags[k])).position for k in range(t.size)])
    fb_off = np.array([without.select(sensor[k], estimate[k], bool(flags[k])).position for k in range(t.size)])
    after = t >= 15.0
    assert np.max(np.abs(fb[after] - truth[after])) < 5e-3  # 5 sigma of the estimate noise
    assert np.mean(np.abs(fb_off[after] - truth[after])) == pytest.approx(0.1, abs=1e-3)
    assert np.max(np.abs(fb[~after] - truth[~after])) < 1e-3  # sensor before the fault (no false alarm)
    assert with_ftc.stats.to_estimate == 1 and with_ftc.mode is Mode.ESTIMATE
