"""`eha faults`: a shortened catalogue (8 s, onset at 5 s) in-process meets every bound and writes its table
between the markers; the judge fails a run that does not (so the bounds can fail). The catalogue's pressure rows
show every pressure-sensor fault (gain 0.5, step +5 bar, stuck, drift, dropout; each sensor) isolated to the
right sensor (within 100 ms, drift within 1 s), no wrong isolation, no position flag, position estimate error
<= 5 mm; and the position fault after a pressure fault flagged within 20 ms."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.cli import main as eha_main
from eha_bringup.commands.faults import MARKER, default_doc
from eha_bringup.results.fault_catalogue import (
    MAX_ERROR_AFTER_M,
    MAX_ESTIMATE_ERROR_M,
    MAX_ISOLATION_DELAY_S,
    PRESSURE_SENSORS,
    judge,
    load_catalogue,
)
from eha_bringup.scenario.metrics import RunSeries

KINDS = ("step", "ramp", "sine", "gain", "stuck", "dropout", "noise", "nonfinite")


def test_catalogue_covers_every_fault_kind_of_the_injector() -> None:
    from eha_plant_sim.faults import FAULT_KINDS

    sc = load_catalogue()
    params = [sc.node_params(v)["plant_sim"] for v in sc.variant_names()]
    on_position = [p.get("faults.f.kind") for p in params if p.get("faults.f.sensor", "position") == "position"]
    assert set(FAULT_KINDS) == set(KINDS) <= set(on_position)
    assert on_position.count("gain") == 2 and sc.variant_names()[0] == "none"  # gain 0 and 0.7; a fault-free reference
    for sensor in PRESSURE_SENSORS:  # the five kinds of the issue on every pressure sensor
        kinds = {p.get("faults.f.kind") for p in params if p.get("faults.f.sensor") == sensor}
        assert kinds == {"gain", "step", "stuck", "ramp", "dropout"}, sensor


def test_shortened_catalogue_meets_the_bounds_and_writes_the_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    doc = tmp_path / "faults.md"
    doc.write_text(
        default_doc().read_text().split(f"<!-- {MARKER}:begin -->")[0] + f"<!-- {MARKER}:begin -->\nSTALE ROW\n"
        f"<!-- {MARKER}:end -->\ntail\n"
    )
    args = [
        "faults",
        "--duration",
        "8",
        "--onset",
        "5",
        "--jobs",
        "2",
        "--doc",
        str(doc),
        "--json",
        str(tmp_path / "r.json"),
    ]
    rc = eha_main(args)
    out = capsys.readouterr()
    assert rc == 0, out.out + out.err
    rows = {r["variant"]: r for r in json.loads((tmp_path / "r.json").read_text())}
    assert len(rows) == len(load_catalogue().variant_names()) == 26
    assert all(r["ok"] for r in rows.values()), [r["why"] for r in rows.values() if not r["ok"]]
    for name, r in rows.items():
        assert r["false_alarms"] == 0 and r["switches_before_onset"] == 0 and r["wrong_isolations"] == 0
        if r["sensor"] in PRESSURE_SENSORS:
            bound = 1.0 if name.endswith("_drift") else MAX_ISOLATION_DELAY_S
            assert r["isolated_sensor"] == r["sensor"] and 0.0 <= r["isolation_delay_s"] <= bound, r
            assert r["estimate_error_max_after_m"] <= MAX_ESTIMATE_ERROR_M
            if name == "p_head_gain_then_position_step":  # the position fault 2 s later: flagged, switched
                assert r["onset_s"] == pytest.approx(7.0, abs=2e-3) and r["flag_delay_s"] <= 0.02
                assert r["switch_delay_s"] <= 0.02
            else:
                assert r["flag_delay_s"] is None and r["detected_by"] == "-"  # no position flag, no switch
            continue
        if name == "none":
            assert r["isolated_sensor"] is None
            assert r["onset_s"] is None and r["detected_by"] == "-"
            continue
        assert 5.0 <= r["onset_s"] <= 5.002 and r["switch_delay_s"] is not None and r["switch_delay_s"] <= 1.0
        assert r["max_error_after_m"] <= MAX_ERROR_AFTER_M
    assert rows["step"]["detected_by"] == "flag+switch" and rows["step"]["flag_delay_s"] < 0.02
    assert rows["dropout"]["detected_by"] == "switch" and rows["nonfinite_burst"]["switch_delay_s"] == 0.0
    text = doc.read_text()
    assert "STALE ROW" not in text and text.endswith(f"<!-- {MARKER}:end -->\ntail\n")
    assert "Produced by `eha faults --duration 8 --onset 5 --jobs 2`" in text and "| `drift` | ramp 0.05 m/s |" in text


def test_the_judge_fails_a_run_that_keeps_the_faulty_sensor() -> None:
    t = np.arange(0.0, 8.0, 1e-3)
    x = 0.25 + 0.05 * np.sin(t)
    fault = np.where(t >= 5.0, 0.1, 0.0)
    sensor = x + fault
    series = RunSeries(
        t=t,
        reference=x,
        position=x - fault,
        sensor=sensor,
        feedback=sensor,
        estimate=x,
        fault_estimate=fault,
        flag=np.zeros(t.size, dtype=bool),
        command=np.zeros(t.size),
        injected_fault=fault,
    )
    row = judge("step", "step +0.1 m", series)  # no flag, the loop closed on the faulty sensor
    assert not row.ok and math.isnan(row.switch_delay_s)
    assert "switch delay" in row.why and "max |r - x| 100.0 mm > 40 mm" in row.why


def test_readings_lost_on_the_way_to_the_recorder_are_not_switches() -> None:
    t = np.arange(0.0, 8.0, 1e-3)
    x = 0.25 + 0.05 * np.sin(t)
    fault = np.where(t >= 5.0, 0.1, 0.0)
    sensor = x + fault
    feedback = np.where(t >= 5.003, x, sensor)  # the switch takes the estimate 3 ms after the onset
    recorded = sensor.copy()
    recorded[::37] = np.nan  # best-effort messages the recorder missed; the plant published them (fault finite)
    series = RunSeries(
        t=t,
        reference=x,
        position=x,
        sensor=recorded,
        feedback=feedback,
        estimate=x,
        fault_estimate=fault,
        flag=t >= 5.003,
        command=np.zeros(t.size),
        injected_fault=fault,
    )
    row = judge("step", "step +0.1 m", series)
    assert row.ok and row.switches_before_onset == 0, row.why
    assert row.switch_delay_s == pytest.approx(0.003, abs=1e-9)
