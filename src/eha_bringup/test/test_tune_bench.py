"""`eha bench tune`: registered, one JSON line with the replay speed and the sweep / pass ratio (short run)."""

from __future__ import annotations

import json

import pytest

from eha_bringup.cli import main
from eha_bringup.commands.bench import BENCH_TARGETS


def test_bench_tune_prints_one_json_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert BENCH_TARGETS["tune"] == "eha_bringup.bench.tune"
    assert main(["bench", "tune", "--duration", "6", "--repeat", "1", "--kappas", "20"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1
    r = json.loads(lines[0])
    assert r["target"] == "tune" and r["samples"] == 6000 and r["recorded_s"] == pytest.approx(6.0)
    for key in ("pass_realtime_factor", "read_realtime_factor", "plant_integrator_realtime_factor"):
        assert r[key] > 0.0, key
    # The pass cannot beat the plant integrator it predicts with (it integrates the same model, plus P).
    assert r["pass_over_plant_integrator"] > 1.0
    # The node's stack (the bank's members and the estimate's sensitivities are observer steps of their own)
    # costs more than the bare EKBUIO pass; which parts it ran is reported with it.
    assert r["stack_pass_realtime_factor"] > 0.0 and r["stack_over_pass"] > 1.0
    assert r["stack_bank"] is True and isinstance(r["stack_online_estimate"], bool)
    assert 0.5 < r["sweep_over_pass"] < 10.0 and 0.5 < r["sweep_10x_kappas_over_pass"] < 10.0 and r["kappas"] == 20
    # what the sweep adds to its one pass (d^s given): some time, a fraction of a pass
    assert 1.0 < r["sweep_over_pass_from_parts"] < 2.0
    # The verdict is on the end-to-end sweep / pass ratio, the figure the JSON line reports.
    assert r["meets_sweep_target"] is (r["sweep_over_pass"] <= r["target_sweep_over_pass"])
    assert 0.003 < r["recommended_kappa_m"] < 0.05
    assert r["target_realtime_factor"] == 100.0 and r["target_sweep_over_pass"] == 1.2
