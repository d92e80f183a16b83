"""Diagnosis on a plant that differs from the observer's nominal model, with the online effective-parameter
estimate on (`observer.adaptation.enabled`, eha_observer.adaptation; docs/observer.md "Model mismatch").

- the fused closed loop with the estimate = the step-by-step runner, bit for bit (mismatched plant, a
  pressure fault with the reconfiguration, and observer resets);
- the estimate converges to the plant's true factor (the test knows the plant: bulk modulus 0.8x and 1.4x,
  load 0.5x and 1.5x) within 0.08 and within 3 of its own reported standard deviations (~0.04: with
  random_walk 0.03/sqrt(s) the factor keeps wandering by about that much) after 20 s of the sine of
  additive_sine, the other factors within 0.1 of 1;
- on the sine, mismatch cases that the estimate handles (listed in the test) give 0 wrong isolations and 0
  position flags over several seeds, where the nominal observer without the estimate isolates healthy
  pressure sensors (asserted too, so the case is one that needs the estimate);
- the trust region of the update (max_rate) keeps a breakaway in the start-up from moving the estimate to a
  bound (a control without it does), and the estimate converges instead;
- a pressure-sensor bias (+5 bar) and a stuck transducer on a mismatched plant (bulk modulus 0.6x) are
  still isolated, first, within the catalogue's bound (100 ms), with no other isolation in the
  second after the onset. (Later, on the reconfigured bank of two members, a healthy sensor may still be
  accused on a strongly mismatched plant: docs/observer.md "Model mismatch", status.)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from eha_bringup.scenario.closed_loop import ClosedLoop, LoopLog, run_inprocess
from eha_bringup.scenario.definition import inprocess_params, load_scenario
from eha_bringup.scenario.fused import run_fused, run_fused_params
from eha_plant_sim.config import PlantParams

NOMINAL = PlantParams.from_config()
FRICTION = ("viscous_up", "viscous_down", "coulomb_up", "coulomb_down", "stiction_up", "stiction_down")
ON = {"adaptation.enabled": True}


def plant(**factors: float) -> dict[str, Any]:
    """plant_sim overrides: each named model parameter (or 'friction' for the six) times its factor."""
    out: dict[str, Any] = {}
    for name, f in factors.items():
        for pname in FRICTION if name == "friction" else (name,):
            out[f"model.{pname}"] = getattr(NOMINAL, pname) * f
    return out


def _faults(**faults: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"faults.names": list(faults)}
    for name, keys in faults.items():
        for key, value in keys.items():
            out[f"faults.{name}.{key}"] = value
    return out


def _assert_identical(a: LoopLog, b: LoopLog) -> None:
    for name in ("truth", "measured", "estimate", "flag", "feedback", "command", "isolated", "isolation_statistic"):
        x = np.asarray(getattr(a, name), dtype=np.float64)
        y = np.asarray(getattr(b, name), dtype=np.float64)
        assert np.array_equal(x, y, equal_nan=True), name
    assert a.source == b.source


@pytest.mark.parametrize(
    "overrides",
    [
        {
            "plant_sim": {
                **plant(bulk_modulus_max=0.7, load_force=1.4),
                **_faults(f={"kind": "step", "sensor": "p_head", "start": 2.5, "value": 5e5}),
            },
            "observer": ON,
        },
        {"plant_sim": plant(friction=1.3), "observer": {**ON, "health.max_covariance_trace": 1e-6}},
        {"plant_sim": plant(load_force=1.5), "observer": {**ON, "adaptation.inflate_residuals": True}},
    ],
    ids=["mismatch_and_pressure_fault", "observer_resets", "residual_inflation"],
)  # fmt: skip
def test_fused_loop_with_the_estimate_is_bit_identical(overrides: dict[str, Any]) -> None:
    sc = load_scenario("catalogue/sensor_faults")
    duration = 1.0 if "health.max_covariance_trace" in overrides["observer"] else 3.5
    fused = run_fused(sc, "none", duration=duration, overrides=overrides)
    step = run_inprocess(sc, "none", duration=duration, overrides=overrides)
    _assert_identical(fused, step)


def _sine_params(plant_overrides: dict[str, Any], seed: int, observer: dict[str, Any], duration: float) -> Any:
    sc = load_scenario("catalogue/sensor_faults")  # variant none: the sine of additive_sine, no fault, FTC on
    ov = {"plant_sim": {**plant_overrides, "seed": seed}, "observer": observer}
    return inprocess_params(sc, "none", duration, ov)


def _factor_history(
    monkeypatch: pytest.MonkeyPatch, params: Any, seconds: float
) -> tuple[np.ndarray, LoopLog, ClosedLoop]:
    """The factors after every update of the estimate (n_updates, n), the run's log and the step-by-step runner."""
    from eha_observer.isolation import IsolatingObserver

    history: list[np.ndarray] = []
    adapt = IsolatingObserver._adapt

    def recording(self: IsolatingObserver, *args: Any, **kwargs: Any) -> None:
        adapt(self, *args, **kwargs)
        assert self.adapter is not None
        history.append(np.array(self.adapter.factors))

    monkeypatch.setattr(IsolatingObserver, "_adapt", recording)
    loop = ClosedLoop(params)
    log = loop.run(seconds)
    return np.array(history), log, loop


@pytest.mark.parametrize(
    ("factors", "index", "truth", "tolerance"),
    [
        ({"bulk_modulus_max": 0.8}, 0, 0.8, 0.08),
        ({"bulk_modulus_max": 1.4}, 0, 1.4, 0.08),
        ({"load_force": 0.5}, 2, 0.5, 0.08),
        ({"load_force": 1.5}, 2, 1.5, 0.08),
    ],
    ids=["bulk_modulus_0.8", "bulk_modulus_1.4", "load_0.5", "load_1.5"],
)
def test_estimate_converges_to_the_plant(
    factors: dict[str, float], index: int, truth: float, tolerance: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The factor's mean over the second half of 20 s is within `tolerance` of the plant's; its value at the end
    within 3 of its own standard errors (the random walk keeps the estimate moving by about one std: on the
    load 1.5x plant it was 1.408 at 20 s with std 0.037, 1.437 on the mean over 10-20 s)."""
    params, seconds = _sine_params(plant(**factors), 1, ON, 20.0)
    history, _log, loop = _factor_history(monkeypatch, params, seconds)
    adapter = loop.fdi.adapter
    assert adapter is not None and adapter.names == ("bulk_modulus", "friction", "load")
    late = history[len(history) // 2 :].mean(axis=0)
    assert abs(late[index] - truth) <= tolerance, late
    assert abs(adapter.factors[index] - truth) <= 3.0 * adapter.std[index], (adapter.factors, adapter.std)
    others = [j for j in range(3) if j != index]  # the factors of the parameters that are nominal stay near 1
    assert np.all(np.abs(late[others] - 1.0) <= 0.1), late
    assert np.all(np.abs(adapter.factors[others] - 1.0) <= 0.1), adapter.factors


def test_the_trust_region_keeps_a_breakaway_from_running_the_estimate_away(monkeypatch: pytest.MonkeyPatch) -> None:
    """A rig_mismatch run (bulk modulus 0.6x, sine, seed 6): 43 ms after the start the observer's velocity
    breaks away (-30 mm/s) while the piston is still at rest. Without the trust region (max_rate 1e6) that
    breakaway moves the bulk-modulus factor to its bound 0.3 within 0.1 s (the control); with the default
    (2 per s) the factor never leaves [0.5, 1.1] and is within 0.1 of the plant's 0.6 after 4 s, the
    other two within 0.15 of 1, and no pressure sensor is isolated."""
    params, _ = _sine_params(plant(bulk_modulus_max=0.6), 6, {}, 4.0)
    hist, log, _ = _factor_history(monkeypatch, params, 4.0)
    assert hist.shape[1] == 3
    assert hist[:, 0].min() >= 0.5 and hist[:, 0].max() <= 1.1, (hist[:, 0].min(), hist[:, 0].max())
    assert abs(hist[-1, 0] - 0.6) <= 0.1 and np.all(np.abs(hist[-1, 1:] - 1.0) <= 0.15), hist[-1]
    assert not log.isolated[:, 1:].any()
    control, _ = _sine_params(plant(bulk_modulus_max=0.6), 6, {"adaptation.max_rate": 1e6}, 0.2)
    hist_c, _, _ = _factor_history(monkeypatch, control, 0.2)
    assert hist_c[:, 0].min() <= 0.35, hist_c[:, 0].min()


def _counts(log: LoopLog) -> tuple[int, int]:
    flag = log.flag.astype(np.int64)
    rises = int(np.count_nonzero(np.diff(flag) > 0) + flag[0])
    iso = log.isolated[:, 1:].astype(np.int64)
    return rises, int(np.count_nonzero(np.diff(iso, axis=0) > 0) + np.count_nonzero(iso[0]))


HANDLED = {
    "bulk_modulus_0.6": plant(bulk_modulus_max=0.6),
    "load_1.5": plant(load_force=1.5),
    "combined_worst": plant(bulk_modulus_max=0.6, friction=1.3, load_force=1.5, valve_area=0.9),
}


@pytest.mark.parametrize("case", list(HANDLED))
def test_no_healthy_sensor_accused_under_mismatch(case: str) -> None:
    for seed in (1, 2):
        params, seconds = _sine_params(HANDLED[case], seed, ON, 30.0)
        flags, isolations = _counts(run_fused_params(params, seconds))
        assert (flags, isolations) == (0, 0), (case, seed)
    # The control: the seed's bank (members with the main observer's Q, no estimate) accuses a sensor here.
    seed_bank = {"adaptation.enabled": False, "isolation.pressure_process_noise": 0.0}
    params, seconds = _sine_params(HANDLED[case], 1, seed_bank, 30.0)
    _flags, isolations = _counts(run_fused_params(params, seconds))
    assert isolations > 0, "the seed's bank on the nominal model must accuse a sensor here"


@pytest.mark.parametrize(
    ("variant", "row"),
    [("p1_step", 1), ("p_head_stuck", 2), ("p_rod_step", 3)],
)
def test_pressure_faults_still_isolated_on_a_mismatched_plant(variant: str, row: int) -> None:
    sc = load_scenario("catalogue/sensor_faults")
    ov = {"plant_sim": plant(bulk_modulus_max=0.6), "observer": ON}
    params, seconds = inprocess_params(sc, variant, 11.0, ov)
    log = run_fused_params(params, seconds)
    start = 10.0
    k0 = int(np.searchsorted(log.t, start))
    iso = log.isolated[:, 1:]
    assert not iso[:k0].any(), "isolation before the fault"
    first = [int(np.argmax(iso[:, c])) if iso[:, c].any() else -1 for c in range(3)]
    assert first[row - 1] >= k0, first
    assert log.t[first[row - 1]] - start <= 0.1, first
    others = [first[c] for c in range(3) if c != row - 1]
    assert all(k == -1 for k in others), first
    assert not log.flag.any()
