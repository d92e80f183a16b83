"""`eha bench`: registry of targets, one JSON line; the plant target's figures on a short run."""

from __future__ import annotations

import importlib
import json

import pytest

from eha_bringup.bench.plant import bench_voltage
from eha_bringup.cli import main
from eha_bringup.commands.bench import BENCH_TARGETS


def test_every_registered_target_has_the_interface() -> None:
    assert "plant" in BENCH_TARGETS
    for name, path in BENCH_TARGETS.items():
        module = importlib.import_module(path)
        assert callable(module.run) and callable(module.add_arguments), name


def test_bench_input_covers_both_modes_relief_and_standstill_in_the_first_3_s() -> None:
    v = [bench_voltage(k * 1e-3) for k in range(3000)]
    assert min(v) < 0.0 < max(v) and v[:300] == [0.0] * 300
    assert bench_voltage(0.5) == 6.0 and bench_voltage(30.5) == 6.0  # periodic


def test_plant_bench_prints_one_json_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "plant", "--duration", "1.2", "--baseline-seconds", "1.2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1
    r = json.loads(lines[0])
    assert r["target"] == "plant" and r["substeps"] == 2 and r["duration_s"] == pytest.approx(1.2)
    for key in ("rtf", "rtf_simulator", "speedup_vs_solve_ivp"):
        assert r[key] > 0.0
    # accuracy against Radau per interval (independent reference): a few micrometres, well under 0.1 bar RMS
    assert r["max_pos_err_m"] < 5e-5 and r["p_rms_err_bar"] < 0.1
    assert r["reference"]["rtol"] == 1e-9 and r["reference"]["seconds"] == pytest.approx(1.2)
    # The speed-up is judged against Radau at the loosest ladder tolerance as accurate as the integrator: that
    # rung's error is within the integrator's, every looser rung's is not.
    base, ladder = r["baseline"], r["baseline"]["ladder"]
    assert base["seconds"] == pytest.approx(1.2) and 1e-9 < base["rtol"] <= 1e-4
    assert ladder[-1]["rtol"] == base["rtol"] and base["max_pos_err_m"] <= r["max_pos_err_m"]
    assert all(rung["max_pos_err_m"] > r["max_pos_err_m"] for rung in ladder[:-1])
    cov = r["coverage_baseline"]
    assert cov["extend_s"] > 0.5 and cov["standstill_s"] > 0.2 and cov["relief_s"] > 0.05  # up to the top stop


def test_target_options_are_checked(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "plant", "--duration", "1", "--baseline-seconds", "2"]) == 2
    assert "--baseline-seconds must be in (0, 1]" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["bench", "nosuch"])
    assert exc.value.code == 2
