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

from eha_bringup.results.startup_faults import KINDS, ONSETS, evaluate, run_loop
from eha_bringup.scenario.closed_loop import LoopLog

DURATION = 4.0


@pytest.fixture(scope="module")
def fault_free() -> LoopLog:
    return run_loop(DURATION, None)


def test_fault_free_start_up_raises_no_flag(fault_free: LoopLog) -> None:
    assert not fault_free.flag.any()
    assert np.max(np.abs(fault_free.estimate[:, 1] - fault_free.truth[:, 1])) < 1e-3


@pytest.mark.parametrize("onset", ONSETS)
@pytest.mark.parametrize("kind", list(KINDS))
def test_fault_in_the_start_up_is_flagged_and_tolerated(fault_free: LoopLog, kind: str, onset: float) -> None:
    fault = {"kind": kind, "sensor": "position", "start": onset, "end": math.inf, **KINDS[kind]}
    r = evaluate(kind, onset, run_loop(DURATION, fault), fault_free)
    print(
        f"\n{kind} at {onset} s: flagged at {r.flagged_s:.3f} s (due {r.due_s:.3f}), estimate error max "
        f"{r.estimate_error_m * 1e3:.2f} mm, RMSE after {r.rmse_m * 1e3:.2f} mm vs fault-free "
        f"{r.rmse_free_m * 1e3:.2f} mm"
    )
    assert r.flags_before == 0
    assert r.in_time
    assert r.estimate_error_m <= 0.005
    if kind != "stuck":  # a stuck reading is < kappa for a while (blind zone of any kappa detector): reported
        assert r.rmse_m <= 1.5 * r.rmse_free_m
