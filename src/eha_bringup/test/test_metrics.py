"""Run metrics against hand-computed values on synthetic series."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eha_bringup.scenario.metrics import RunSeries, compute_metrics, fault_onset, isolation_figures, rising_edges


def series(n: int = 1000, dt: float = 0.01) -> dict[str, np.ndarray]:
    t = np.arange(n) * dt
    return {
        "t": t,
        "reference": np.full(n, 0.25),
        "position": np.full(n, 0.25),
        "sensor": np.full(n, 0.25),
        "feedback": np.full(n, 0.25),
        "estimate": np.full(n, 0.25),
        "fault_estimate": np.zeros(n),
        "flag": np.zeros(n, dtype=bool),
        "command": np.zeros(n),
        "injected_fault": np.zeros(n),
    }


def test_rising_edges() -> None:
    assert rising_edges(np.array([0, 1, 1, 0, 1, 0], dtype=bool)) == 2
    assert rising_edges(np.array([1, 1, 0, 1], dtype=bool)) == 2
    assert rising_edges(np.array([], dtype=bool)) == 0


def test_fault_onset_from_injected_value_or_dropout() -> None:
    s = series()
    assert fault_onset(s["t"], s["injected_fault"]) is None
    s["sensor"][300] = np.nan  # lost in transport: not a fault
    assert fault_onset(s["t"], s["injected_fault"]) is None
    s["injected_fault"][500:] = 0.05
    assert fault_onset(s["t"], s["injected_fault"]) == pytest.approx(5.0)
    s = series()
    s["injected_fault"][700] = np.nan  # the plant dropped the sample (dropout fault)
    assert fault_onset(s["t"], s["injected_fault"]) == pytest.approx(7.0)


def test_metrics_hand_values() -> None:
    s = series()
    # Error 1 mm before the fault (t in [2, 5)), 3 mm after (t >= 5); onset at t = 5 s.
    s["position"][:] = 0.25 - 0.001
    s["position"][500:] = 0.25 - 0.003
    s["injected_fault"][500:] = 0.05
    s["flag"][520:] = True  # detected 0.2 s after onset
    s["flag"][300:310] = True  # one false alarm before it
    s["command"][:] = 2.0
    m = compute_metrics(RunSeries(**s))
    assert m.fault_onset_s == pytest.approx(5.0)
    assert m.rmse_before_fault_m == pytest.approx(0.001)
    assert m.rmse_after_fault_m == pytest.approx(0.003)
    assert m.rmse_ratio_after_before == pytest.approx(3.0)
    assert m.detection_delay_s == pytest.approx(0.2)
    assert m.detected and not m.missed_detection
    assert m.false_alarms_before_fault == 1
    assert m.flagged_fraction_before_fault == pytest.approx(10 / 500)
    assert m.control_effort_rms_v == pytest.approx(2.0)
    assert m.control_effort_integral_vs == pytest.approx(2.0 * 1000 * 0.01)
    assert not m.hit_end_stop


def test_missed_detection_and_no_fault_run() -> None:
    s = series()
    s["injected_fault"][500:] = 0.05
    m = compute_metrics(RunSeries(**s))
    assert m.missed_detection and math.isnan(m.detection_delay_s)
    clean = compute_metrics(RunSeries(**series()))
    assert math.isnan(clean.fault_onset_s) and not clean.missed_detection
    assert clean.as_dict()["rmse_after_fault_m"] is None


@pytest.mark.parametrize(
    ("hit_at", "value", "expected"),
    [
        (slice(100, 110), 0.0005, False),  # bottom stop at start-up (t = 1 s), before the onset at 5 s
        (slice(400, 499), 0.4995, False),  # top stop just before the onset
        (slice(500, 501), 0.0015, True),  # 1.5 mm from the bottom at the onset sample itself
        (slice(800, 900), 0.4985, True),  # 1.5 mm from the top (stroke 0.5 m) after the onset
        (slice(800, 900), 0.0025, False),  # 2.5 mm from the bottom: outside the 2 mm margin
    ],
)
def test_end_stop_counted_from_the_fault_onset(hit_at: slice, value: float, expected: bool) -> None:
    s = series()
    s["injected_fault"][500:] = 0.05
    s["position"][hit_at] = value
    assert compute_metrics(RunSeries(**s)).hit_end_stop is expected


def test_end_stop_in_a_fault_free_run_counts_after_the_transient() -> None:
    s = series()
    s["position"][50:60] = 0.0  # start-up excursion at t = 0.5 s: inside the 2 s transient
    assert not compute_metrics(RunSeries(**s)).hit_end_stop
    s["position"][250] = 0.5  # t = 2.5 s
    s["position"][260] = np.nan  # a lost truth sample is not a hit
    assert compute_metrics(RunSeries(**s)).hit_end_stop


def test_isolation_figures_hand_values() -> None:
    # 10 samples at 0.1 s; a p1 fault on [0.5, 0.8) s. Column order: position, p1, p_head, p_rod.
    t = np.arange(10) * 0.1
    iso = np.zeros((10, 4), dtype=bool)
    iso[2:4, 2] = True  # p_head isolated at 0.2 s with no fault of its own: 1 wrong isolation
    iso[7:, 1] = True  # p1 at 0.7 s, inside its fault: right, delay 0.7 - 0.5 = 0.2 s
    fig = isolation_figures(t, iso, [("p1", 0.5, 0.8)], grace_s=0.0)
    assert fig.isolated_sensor == "p_head" and fig.wrong_isolations == 1
    assert fig.isolation_delay_s == pytest.approx(0.2, abs=1e-12)


def test_a_sensor_isolated_before_its_fault_has_no_delay() -> None:
    # p1 isolated at 0.3 s (wrongly: its fault starts at 0.5 s) and latched through the fault: 1 wrong isolation,
    # and no isolation delay (not 0 s): the latch was set by something else, it detected nothing.
    t = np.arange(10) * 0.1
    iso = np.zeros((10, 4), dtype=bool)
    iso[3:, 1] = True
    fig = isolation_figures(t, iso, [("p1", 0.5, 0.8)], grace_s=0.0)
    assert fig.isolated_sensor == "p1" and fig.wrong_isolations == 1
    assert math.isnan(fig.isolation_delay_s)
