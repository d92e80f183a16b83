"""Pressure- and position-sensor fault isolation in the closed loop (in-process runner = the nodes' cores, seeded
noise, BELBIC + FTC switch), and the isolation keys of `eha run --no-ros`.

- a position fault that follows a pressure fault is still flagged within 20 ms and tolerated (the loop runs on
  the estimate of the reconfigured observer), for each pressure sensor;
- 10 fault-free 30 s runs with different seeds: no flag and no isolation of any of the four sensors (slow);
- `eha run --no-ros` prints isolated_sensor, isolation_delay_s and wrong_isolations.
The catalogue test (test_fault_catalogue.py) shows every pressure fault of the catalogue isolated.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.cli import main as eha_main
from eha_bringup.scenario.closed_loop import run_inprocess
from eha_bringup.scenario.definition import load_scenario
from eha_bringup.scenario.fused import run_fused
from eha_bringup.scenario.metrics import compute_metrics


@pytest.fixture(scope="module")
def catalogue():  # type: ignore[no-untyped-def]
    return load_scenario("catalogue/sensor_faults")


def _faults(*specs: dict) -> dict:
    out: dict = {"faults.names": [s["name"] for s in specs]}
    for s in specs:
        for k, v in s.items():
            if k != "name":
                out[f"faults.{s['name']}.{k}"] = v
    return out


@pytest.mark.parametrize("sensor", ["p1", "p_head", "p_rod"])
def test_a_position_fault_after_a_pressure_fault_is_flagged_and_tolerated(catalogue, sensor: str) -> None:  # type: ignore[no-untyped-def]
    faults = _faults(
        {"name": "pr", "kind": "stuck", "sensor": sensor, "start": 3.0},
        {"name": "pos", "kind": "step", "sensor": "position", "start": 4.0, "value": 0.1},
    )
    log = run_inprocess(catalogue, "none", duration=6.0, overrides={"plant_sim": faults})
    t, iso = log.t, log.isolated
    assert iso is not None
    row = ("position", "p1", "p_head", "p_rod").index(sensor)
    k_p = int(np.flatnonzero(iso[:, row])[0])
    assert 3.0 <= t[k_p] <= 3.1, t[k_p]
    assert not log.flag[t < 4.0].any(), "no position flag from the pressure fault"
    k_f = int(np.flatnonzero(log.flag & (t >= 4.0))[0])
    assert t[k_f] - 4.0 <= 0.02
    m = compute_metrics(log.series())
    assert m.isolated_sensor == sensor and m.wrong_isolations == 0
    est_err = np.abs(log.estimate[:, 1] - log.truth[:, 1])
    assert est_err[t >= 3.0].max() <= 0.005
    # Tolerated: from the flag on the loop runs on the estimate and the TRUE position tracks the reference.
    assert all(s == "estimate" for s in log.source[k_f:])
    err = (log.reference - log.truth[:, 1])[t >= 4.0]
    print(
        f"{sensor}: isolated after {t[k_p] - 3.0:.3f} s, flag after {t[k_f] - 4.0:.3f} s, "
        f"RMSE after {np.sqrt(np.mean(err**2)) * 1e3:.2f} mm, max |x^ - x| {est_err[t >= 3.0].max() * 1e3:.2f} mm"
    )
    assert np.sqrt(np.mean(err**2)) <= 0.010 and np.abs(err).max() <= 0.040


@pytest.mark.slow
@pytest.mark.timeout(1800)  # ~20 s on an idle 2-core machine; longer when the cores are shared
def test_ten_fault_free_runs_raise_no_alarm_and_isolate_nothing(catalogue) -> None:  # type: ignore[no-untyped-def]
    worst = np.zeros(4)
    for seed in range(1, 11):
        # The fused loop: bit-identical to run_inprocess (test_fused_loop, with the bank), ~6x faster.
        log = run_fused(catalogue, "none", duration=30.0, overrides={"plant_sim": {"seed": seed}})
        m = compute_metrics(log.series())
        assert log.isolated is not None and log.isolation_statistic is not None
        assert not log.flag.any(), f"seed {seed}: false position flag"
        assert not log.isolated.any(), f"seed {seed}: isolated {np.flatnonzero(log.isolated.any(axis=0)).tolist()}"
        assert m.false_alarms_before_fault == 0 and m.wrong_isolations == 0 and m.isolated_sensor is None
        worst = np.maximum(worst, np.nanmax(log.isolation_statistic[1:], axis=0))
    # The margin: the largest test statistic over its threshold met in the 10 runs (1 = alarm).
    print("largest statistic / threshold [position, P1, Ph, Pr] over 10 x 30 s:", np.round(worst, 3).tolist())
    assert np.all(worst < 1.0)


def test_eha_run_no_ros_reports_the_isolation(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scen = tmp_path / "ph_step.yaml"
    scen.write_text(
        "scenario: {description: p_head step, duration: 3.5, seed: 4}\n"
        "plant_sim:\n  ros__parameters:\n    faults:\n      names: [f]\n"
        "      f: {kind: step, sensor: p_head, start: 3.0, value: 5.0e+5}\n"
        "controller:\n  ros__parameters:\n    reference: {type: sine}\n"
    )
    rc = eha_main(["run", str(scen), "--no-ros", "--no-report", "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    row = json.loads(out.strip().splitlines()[-1])[0]
    assert row["isolated_sensor"] == "p_head" and row["wrong_isolations"] == 0
    assert 0.0 <= row["isolation_delay_s"] <= 0.1
    assert row["false_alarms_before_fault"] == 0
