"""Reference generators: closed-form values, rates, envelope checks, parameter handling."""

from __future__ import annotations

import math

import pytest

from eha_belbic.errors import ReferenceConfigError
from eha_belbic.references import (
    EnvelopeLimits,
    MultiStepConfig,
    MultiStepReference,
    SawConfig,
    SawReference,
    SineConfig,
    SineReference,
    check_envelope,
    default_reference_params,
    reference_from_params,
)
from eha_common.errors import ParameterError, UnknownParameterError

LIMITS = EnvelopeLimits(0.02, 0.48, 0.30, 0.08)


def test_sine_values_and_rate() -> None:
    ref = SineReference(SineConfig(offset=0.25, amplitude=0.08, frequency=0.1, phase=0.0))
    assert ref.value(0.0) == 0.25
    assert ref.value(2.5) == pytest.approx(0.33)  # quarter period: 0.25 + 0.08
    assert ref.value(7.5) == pytest.approx(0.17)
    assert ref.rate(0.0) == pytest.approx(2 * math.pi * 0.1 * 0.08)  # 0.0502655 m/s
    assert ref.peak_rates() == pytest.approx((0.0502655, 0.0502655), rel=1e-6)
    assert ref.bounds() == pytest.approx((0.17, 0.33))


def test_saw_is_a_triangle_with_sine_phase() -> None:
    ref = SawReference(SawConfig(offset=0.25, amplitude=0.10, frequency=0.1, phase=0.0))
    # Period 10 s: mid rising at 0, top at 2.5, mid at 5, bottom at 7.5, mid at 10.
    for t, r in ((0.0, 0.25), (1.25, 0.30), (2.5, 0.35), (5.0, 0.25), (7.5, 0.15), (10.0, 0.25), (12.5, 0.35)):
        assert ref.value(t) == pytest.approx(r, abs=1e-12)
    assert ref.rate(1.0) == pytest.approx(0.04)  # 4 a f = 4 * 0.1 * 0.1
    assert ref.rate(4.0) == pytest.approx(-0.04)
    # Same as (2/pi) asin(sin(2 pi f t)) everywhere.
    for k in range(100):
        t = 0.173 * k
        assert ref.value(t) == pytest.approx(0.25 + 0.1 * 2 / math.pi * math.asin(math.sin(2 * math.pi * 0.1 * t)))
    # Finite-difference check of the rate away from the corners.
    for t in (0.3, 3.3, 8.1):
        fd = (ref.value(t + 1e-6) - ref.value(t - 1e-6)) / 2e-6
        assert ref.rate(t) == pytest.approx(fd, rel=1e-6)


def test_multistep_ideal_steps_and_repeat() -> None:
    ref = MultiStepReference(
        MultiStepConfig(levels=(0.25, 0.30, 0.20), hold_time=4.0, transition_time=0.0, repeat=True)
    )
    assert ref.value(-1.0) == 0.25
    assert ref.value(3.999) == 0.25
    assert ref.value(4.0) == 0.30
    assert ref.value(8.5) == 0.20
    assert ref.value(12.0) == 0.25  # repeats
    assert ref.step_times(13.0) == [(4.0, 0.25, 0.30), (8.0, 0.30, 0.20), (12.0, 0.20, 0.25)]
    assert ref.peak_rates() == (0.0, 0.0)  # ideal steps are exempt from the rate check
    held = MultiStepReference(MultiStepConfig(levels=(0.25, 0.30), hold_time=4.0, transition_time=0.0, repeat=False))
    assert held.value(100.0) == 0.30
    assert held.step_times(100.0) == [(4.0, 0.25, 0.30)]


def test_multistep_raised_cosine_blend() -> None:
    ref = MultiStepReference(MultiStepConfig(levels=(0.25, 0.30), hold_time=4.0, transition_time=1.0, repeat=False))
    assert ref.value(4.0) == pytest.approx(0.25)
    assert ref.value(4.5) == pytest.approx(0.275)  # half way: (1 - cos(pi/2)) / 2 = 0.5
    assert ref.value(5.0) == pytest.approx(0.30)
    # Peak rate pi D / (2 T) = pi * 0.05 / 2 at the middle of the blend.
    assert ref.rate(4.5) == pytest.approx(math.pi * 0.05 / 2)
    assert ref.peak_rates() == pytest.approx((math.pi * 0.05 / 2, 0.0))


def test_seed_sine_is_outside_the_envelope() -> None:
    seed = SineReference(SineConfig(offset=0.25, amplitude=0.2, frequency=0.7, phase=0.0))
    with pytest.raises(ReferenceConfigError, match=r"faster than reference\.max_extension_speed"):
        check_envelope(seed, LIMITS, "sine")
    too_low = SineReference(SineConfig(offset=0.05, amplitude=0.05, frequency=0.01, phase=0.0))
    with pytest.raises(ReferenceConfigError, match="outside the allowed positions"):
        check_envelope(too_low, LIMITS, "sine")
    fast_fall = MultiStepReference(MultiStepConfig((0.3, 0.2), hold_time=4.0, transition_time=0.5, repeat=False))
    # Fall rate pi * 0.1 / (2 * 0.5) = 0.314 m/s > 0.08 m/s.
    with pytest.raises(ReferenceConfigError, match="max_retraction_speed"):
        check_envelope(fast_fall, LIMITS, "multistep")


def test_defaults_are_feasible_and_match_the_docs() -> None:
    d = default_reference_params()
    for kind in ("sine", "saw", "multistep", "hold"):
        ref = reference_from_params({"type": kind})
        lo, hi = ref.bounds()
        assert d["min_position"] <= lo <= hi <= d["max_position"]
    sine = reference_from_params({"type": "sine"})
    assert sine.peak_rates()[0] == pytest.approx(0.0503, abs=1e-4)
    saw = reference_from_params({"type": "saw"})
    assert saw.bounds() == pytest.approx((0.15, 0.35)) and saw.peak_rates()[0] == pytest.approx(0.04)


def test_reference_from_params_prefixed_and_strict() -> None:
    ref = reference_from_params({"reference.type": "sine", "reference.sine.amplitude": 0.05, "belbic.alpha": 1.0})
    assert isinstance(ref, SineReference) and ref.bounds() == pytest.approx((0.20, 0.30))
    with pytest.raises(UnknownParameterError, match=r"did you mean 'sine\.amplitude'"):
        reference_from_params({"type": "sine", "sine.amplitud": 0.05})
    with pytest.raises(ParameterError, match="'type'"):
        reference_from_params({"type": "square"})
    with pytest.raises(ReferenceConfigError, match="transition_time"):
        reference_from_params({"type": "multistep", "multistep.transition_time": 5.0})
    with pytest.raises(ReferenceConfigError, match="at least one level"):
        reference_from_params({"type": "multistep", "multistep.levels": []})
