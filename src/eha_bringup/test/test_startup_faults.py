"""Position-sensor faults during the observer's start-up (in-process closed loop, `additive_sine` FTC on).

Onsets 0.0, 0.5 and 1.5 s (inside the 2 s start-up calibration), kinds additive +0.1 m, gain 0 and stuck.
Required (docs/observer.md "Start-up"): flagged within 20 ms of the onset for faults >= 2 kappa, the position
estimate within 5 mm of the truth afterwards, and (additive, gain) tracking RMSE after the onset <= 1.5 x the
fault-free run's over the same window. A stuck sensor's error grows with the motion from 0: it must be flagged
no later than 20 ms after its error (10-sample mean of reading - truth) first reaches 2 kappa. 4 s runs; the
30 s figures are in docs/observer.md.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from eha_bringup.graph.run import graph_params
from eha_bringup.scenario.closed_loop import ClosedLoop, LoopLog
from eha_bringup.scenario.definition import load_scenario

DURATION = 4.0
KAPPA = 0.03  # m, config/observer.yaml


def _run(fault: dict[str, object] | None) -> LoopLog:
    params = graph_params(load_scenario("additive_sine"), "ftc_on", "lockstep", DURATION, None)
    plant = params["plant_sim"]
    for key in [k for k in plant if k.startswith("faults.")]:
        del plant[key]
    plant["faults.names"] = [] if fault is None else ["f"]
    for key, value in (fault or {}).items():
        plant[f"faults.f.{key}"] = value
    return ClosedLoop(params).run(DURATION)


@pytest.fixture(scope="module")
def fault_free() -> LoopLog:
    return _run(None)


def test_fault_free_start_up_raises_no_flag(fault_free: LoopLog) -> None:
    assert not fault_free.flag.any()
    assert np.max(np.abs(fault_free.estimate[:, 1] - fault_free.truth[:, 1])) < 1e-3


@pytest.mark.parametrize("onset", [0.0, 0.5, 1.5])
@pytest.mark.parametrize("kind", ["step", "gain", "stuck"])
def test_fault_in_the_start_up_is_flagged_and_tolerated(fault_free: LoopLog, kind: str, onset: float) -> None:
    extra: dict[str, object] = {"step": {"value": 0.1}, "gain": {"value": 0.0}, "stuck": {}}[kind]  # type: ignore[assignment]
    log = _run({"kind": kind, "sensor": "position", "start": onset, "end": math.inf, **extra})
    t = log.t
    after = t >= onset
    hits = np.flatnonzero(log.flag & after)
    assert hits.size, "never flagged"
    flagged_at = float(t[hits[0]])
    if kind == "stuck":
        err = np.convolve(log.measured[:, 0] - log.truth[:, 1], np.ones(10) / 10, mode="full")[: t.size]
        big = np.flatnonzero((np.abs(err) >= 2 * KAPPA) & (t >= onset + 0.009))
        due = float(t[big[0]]) + 0.020 if big.size else math.inf
    else:
        due = onset + 0.020
    est_err = float(np.max(np.abs(log.estimate[after, 1] - log.truth[after, 1])))
    rmse = float(np.sqrt(np.mean((log.reference - log.truth[:, 1])[after] ** 2)))
    free = float(np.sqrt(np.mean((fault_free.reference - fault_free.truth[:, 1])[after] ** 2)))
    print(
        f"\n{kind} at {onset} s: flagged at {flagged_at:.3f} s (due {due:.3f}), estimate error max {est_err * 1e3:.2f}"
        f" mm, RMSE after {rmse * 1e3:.2f} mm vs fault-free {free * 1e3:.2f} mm"
    )
    assert not log.flag[~after].any()
    assert flagged_at <= due
    assert est_err <= 0.005
    if kind != "stuck":  # a stuck reading is < kappa for a while (blind zone of any kappa detector): reported
        assert rmse <= 1.5 * free
