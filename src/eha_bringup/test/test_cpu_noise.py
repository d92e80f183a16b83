"""The CPU-noise probe of `eha bench graph`: its deadline accounting, calibration and argument checks."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from eha_bringup.bench import cpu_noise
from eha_common.errors import ParameterError


def test_work_longer_than_a_period_starts_one_deadline_per_tick_length():
    # Ticks of w > 1 periods run back to back, each at the latest deadline already passed (the composed
    # loop's rule, PacedLoop(run_late=True)): one deadline in w is started, so the missed share is at least
    # 1 - 1/w (stalls only add to it). w is the measured work: the 2.5 ms calibrated under one load can run
    # faster or slower under another (1.7 ms in one full-suite run: missed 0.405 = 1 - 1/1.7).
    out = cpu_noise.probe(2.5e-3, 0.2)
    w = out["work_p50_ms"]  # in periods of 1 ms
    assert w > 1.0  # calibrated near 2.5 ms: never below one period
    assert out["missed_share"] >= 1.0 - 1.0 / w - 0.1
    assert out["work_p50_ms"] <= out["work_p99_ms"] <= out["work_max_ms"]
    assert 0.0 <= out["slow_share"] <= 1.0
    assert out["work_target_ms"] == pytest.approx(2.5)


def test_short_work_starts_almost_every_deadline():
    # 50 us of work in a 1 ms period: a skipped deadline needs a stall of ~1 ms; the share is a fraction.
    out = cpu_noise.probe(5e-5, 0.2)
    assert 0.0 <= out["missed_share"] < 0.5
    assert out["work_p50_ms"] < 1.0


def test_calibration_scales_with_the_target():
    small, large = cpu_noise.calibrate(1e-4), cpu_noise.calibrate(8e-4)
    assert large > 2 * small  # 8x the work: several times the iterations even on a noisy machine


@pytest.mark.parametrize("work_s", [0.0, -1e-4, float("nan")])
def test_bad_work_is_refused(work_s):
    with pytest.raises(ParameterError, match="work per tick"):
        cpu_noise.calibrate(work_s)


def test_cli_refuses_work_beyond_the_period_and_prints_one_json_line():
    cmd = [sys.executable, "-m", "eha_bringup.bench.cpu_noise"]
    bad = subprocess.run([*cmd, "--work-ms", "1.5"], capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and "--work-ms must be in (0, 1) ms" in bad.stderr
    ok = subprocess.run([*cmd, "--work-ms", "0.1", "--duration", "0.2"], capture_output=True, text=True, check=True)
    line = json.loads(ok.stdout.strip().splitlines()[-1])
    assert {"missed_share", "slow_share", "work_p50_ms", "work_p99_ms", "fifo"} <= set(line)
