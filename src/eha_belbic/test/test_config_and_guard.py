"""Controller parameters (schema + cross checks) and the non-finite input guard."""

from __future__ import annotations

import math

import pytest

from eha_belbic import config
from eha_belbic.config import BelbicConfig, PidConfig
from eha_belbic.controller import MAX_ABS_INPUT_M, PositionController
from eha_belbic.errors import ControllerConfigError
from eha_common.errors import ParameterError, UnknownParameterError


def test_defaults_are_the_seed_values() -> None:
    v = config.load()
    b = BelbicConfig.from_params(v)
    assert b.sensory_gains == (180.0, 3.0, 20.0)  # eq 46
    assert b.reward_gains == (100.0, 4.0, 0.2)  # eq 47
    assert (b.alpha, b.beta) == (3e-7, 2e-6)  # Section 5.1.1
    assert (b.length_unit, b.command_unit) == (1e-3, 1e-3)
    # LMS step at nominal inputs: beta (S_u^2 + S_r^2 + S_th^2) dt, S_u = 3 * 1 V s / 1 mV = 3000,
    # S_r = S_th = 20 * 480 mm = 9600 -> 2e-6 * (9e6 + 2 * 9.216e7) * 1e-3 = 0.38664.
    assert b.lms_step_gain() == pytest.approx(0.38664, rel=1e-9)
    p = PidConfig.from_params(v)
    assert (p.kp, p.ki, p.kd) == b.reward_gains  # the PID baseline is BELBIC's reward
    assert v["controller_type"] == "belbic"


def test_bad_values_rejected_with_names() -> None:
    with pytest.raises(ParameterError, match=r"belbic\.alpha"):
        config.load({"belbic.alpha": -1.0})
    with pytest.raises(UnknownParameterError, match=r"did you mean 'belbic\.beta'"):
        config.load({"belbic.betta": 1e-6})
    with pytest.raises(ControllerConfigError, match="sensory_gains"):
        config.load({"belbic.sensory_gains": [1.0, 2.0]})
    with pytest.raises(ControllerConfigError, match="learning step too large"):
        config.load({"belbic.length_unit": 1e-5})  # S 100x larger: beta |S|^2 dt = 3.9e3
    with pytest.raises(ParameterError, match="reference"):
        config.load({"reference.sine.amplitude": 0.2, "reference.sine.frequency": 0.7})


def test_nonfinite_feedback_never_reaches_the_law() -> None:
    ctrl = PositionController.from_params(config.load())
    u1 = ctrl.step(0.26, 0.25).command
    weights = ctrl.core.weights()  # type: ignore[union-attr]
    steps = ctrl.core.steps
    out = ctrl.step(0.26, math.nan)
    assert out.held and out.command == u1
    assert all(math.isnan(s) for s in out.signals)
    assert ctrl.core.weights() == weights  # type: ignore[union-attr]
    assert ctrl.core.steps == steps
    ctrl.step(math.inf, 0.25)
    assert ctrl.counters.nonfinite_feedback == 1
    assert ctrl.counters.nonfinite_reference == 1
    assert ctrl.counters.held == 2
    assert not ctrl.step(0.26, 0.25).held


@pytest.mark.parametrize("controller_type", ["belbic", "pid"])
@pytest.mark.parametrize("bad", [1e308, -1e308, 2e6, -1.0000001e6])
def test_feedback_beyond_any_stroke_never_reaches_the_law(controller_type: str, bad: float) -> None:
    # A finite 1e308 overflowed the law's products to inf and 0 * inf = NaN: the command and the BELBIC weights
    # were NaN from then on (found by test_fuzz_callbacks). Beyond +-MAX_ABS_INPUT_M it is held as a NaN is.
    ctrl = PositionController.from_params(config.load({"controller_type": controller_type}))
    u1 = ctrl.step(0.26, 0.25).command
    steps = ctrl.core.steps
    out = ctrl.step(0.26, bad)
    assert out.held and out.command == u1 and ctrl.core.steps == steps
    assert ctrl.step(bad, 0.25).held
    assert ctrl.counters.nonfinite_feedback == 1 and ctrl.counters.nonfinite_reference == 1
    good = ctrl.step(0.26, 0.25)
    assert not good.held and math.isfinite(good.command)
    if controller_type == "belbic":
        assert ctrl.core.weights_finite()  # type: ignore[union-attr]
    # At the bound the law still runs, and its arithmetic stays finite (saturated command).
    edge = ctrl.step(0.26, MAX_ABS_INPUT_M)
    assert not edge.held and math.isfinite(edge.command)
    assert math.isfinite(ctrl.step(0.26, 0.25).command)
    if controller_type == "belbic":
        assert ctrl.core.weights_finite()  # type: ignore[union-attr]


def test_held_command_is_zero_before_the_first_good_sample() -> None:
    ctrl = PositionController.from_params(config.load({"controller_type": "pid"}))
    assert ctrl.step(0.25, math.nan).command == 0.0


def test_reconfigure_rejects_a_type_change() -> None:
    ctrl = PositionController.from_params(config.load())
    with pytest.raises(ControllerConfigError, match="read-only"):
        ctrl.reconfigure(PidConfig.from_params(config.load()))
