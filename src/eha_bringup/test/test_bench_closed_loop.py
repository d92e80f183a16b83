"""`eha bench closed-loop`: registered, one JSON line, fused and stepwise runs of the same scenario compared."""

from __future__ import annotations

import json

import pytest

from eha_bringup.cli import main
from eha_bringup.commands.bench import BENCH_TARGETS


def test_bench_closed_loop_prints_one_json_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert BENCH_TARGETS["closed-loop"] == "eha_bringup.bench.closed_loop"
    assert main(["bench", "closed-loop", "--duration", "2.5", "--repeat", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1
    r = json.loads(lines[0])
    assert r["target"] == "closed-loop" and r["samples"] == 2501 and r["sim_s"] == pytest.approx(2.5)
    for key in ("closed_loop_realtime_factor", "stepwise_realtime_factor", "speedup_vs_stepwise"):
        assert r[key] > 0.0, key
    # Bit-identical streams (the issue allows 1e-12 m).
    assert r["max_difference_m"] == 0.0 and r["max_command_difference_v"] == 0.0
    assert r["flag_mismatches"] == 0 and r["source_mismatches"] == 0 and r["meets_difference_target"] is True
    assert r["isolation_mismatches"] == 0 and r["max_isolation_statistic_difference"] == 0.0
    assert r["target_realtime_factor"] == 25.0 and r["moonshot_realtime_factor"] == 100.0


def test_bench_closed_loop_checks_its_options(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "closed-loop", "--repeat", "0"]) == 2
    assert "--repeat >= 1" in capsys.readouterr().err
