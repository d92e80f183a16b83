"""The acceptance checks of `eha experiments` can fail: every CHECK against synthetic metric rows that must
pass and rows that must fail (edges of each threshold included), the known-deviation list, and the exit
code of `eha experiments` on a run made to fail (in-process, short)."""

from __future__ import annotations

from typing import Any

import pytest

from eha_bringup.cli import main
from eha_bringup.results.experiments import (
    CHECKS,
    KNOWN_DEVIATIONS,
    Check,
    checks_table,
    evaluate,
    known_deviation,
    unexpected_failures,
)

R = "rmse_ratio_after_before"
END = "hit_end_stop"
DET = "detected"
FA = "false_alarms_before_fault"
DELAY = "detection_delay_s"

# Per kind of check (its `what`): metric rows that must pass, rows that must fail. None = a figure the
# report could not compute (e.g. no sample after the fault), which must never pass as a success.
CASES: dict[str, tuple[list[dict[str, Any]], list[dict[str, Any]]]] = {
    "FTC on: RMSE after fault <= 1.5 x before": (
        [{R: 0.91}, {R: 1.5}],
        [{R: 1.5001}, {R: 26.0}, {R: None}, {}],
    ),
    "FTC off: tracking lost (error >= 10x or end stop)": (
        [{R: 10.0, END: False}, {R: 1.2, END: True}, {R: None, END: True}],
        [{R: 9.99, END: False}, {R: None, END: False}, {R: 1.0}],
    ),
    "FTC off, sensor zero at the start: 30% +- 15% more error": (
        [{R: 1.15}, {R: 1.30}, {R: 1.45}],
        [{R: 1.149}, {R: 1.451}, {R: 1.72}, {R: None}],
    ),
    "FTC off, sensor zero at full retraction: more than 30% + 15% more error": (
        [{R: 1.4501}, {R: 9.11}],
        [{R: 1.45}, {R: 1.30}, {R: None}, {}],
    ),
    "kappa 1.2 never flags": (
        [{DET: False, FA: 0}],
        [{DET: True, FA: 0}, {DET: False, FA: 1}, {DET: False, FA: None}],
    ),
    "kappa 0.01 flags before the fault": (
        [{FA: 1}, {FA: 25}],
        [{FA: 0}, {FA: None}, {}],
    ),
    "kappa 0.03 detects the fault, no false alarm": (
        [{DET: True, FA: 0}],
        [{DET: False, FA: 0}, {DET: True, FA: 2}, {DET: True, FA: None}],
    ),
    "detection delay <= 20 ms (fault >= 2 kappa)": (
        [{DELAY: 0.003}, {DELAY: 0.020}],
        [{DELAY: 0.0201}, {DELAY: None}, {}],
    ),
}


def _result(check: Check, row: dict[str, Any]) -> bool | None:
    (res,) = [r for r in evaluate({check.run: row}) if (r.run, r.what) == (check.run, check.what)]
    return res.passed


def test_checks_are_unique_and_every_kind_has_cases() -> None:
    keys = [(c.run, c.what) for c in CHECKS]
    assert len(set(keys)) == len(keys)
    missing = {c.what for c in CHECKS} - set(CASES)
    assert not missing, f"checks without synthetic pass/fail cases in this test: {missing}"


@pytest.mark.parametrize("check", CHECKS, ids=[f"{c.run}: {c.what}" for c in CHECKS])
def test_check_passes_and_fails(check: Check) -> None:
    passing, failing = CASES[check.what]
    assert passing and failing
    for row in passing:
        assert _result(check, row) is True, row
    for row in failing:
        assert _result(check, row) is False, row


def test_known_deviations_name_real_checks_and_give_a_reason() -> None:
    names = {(c.run, c.what) for c in CHECKS}
    for d in KNOWN_DEVIATIONS:
        assert (d.run, d.what) in names, d
        assert len(d.reason) > 20, d  # a reason a reader can act on, not a placeholder
        assert known_deviation(d.run, d.what) is d
    assert known_deviation("additive_sine__ftc_on", "FTC on: RMSE after fault <= 1.5 x before") is None


def test_a_known_deviation_is_reported_as_such_and_other_failures_are_not() -> None:
    dev = KNOWN_DEVIATIONS[0]
    (check,) = [c for c in CHECKS if (c.run, c.what) == (dev.run, dev.what)]
    other = next(c for c in CHECKS if known_deviation(c.run, c.what) is None)
    bad_dev, good_dev = CASES[check.what][1][0], CASES[check.what][0][0]
    bad_other = CASES[other.what][1][0]

    res = {(r.run, r.what): r for r in evaluate({dev.run: bad_dev, other.run: bad_other})}
    r_dev, r_other = res[(dev.run, dev.what)], res[(other.run, other.what)]
    assert r_dev.passed is False and r_dev.verdict == "known deviation" and r_dev.known_deviation == dev.reason
    assert r_other.passed is False and r_other.verdict == "FAIL"
    failed = unexpected_failures(list(res.values()))
    assert (other.run, other.what) in {(c.run, c.what) for c in failed}
    assert (dev.run, dev.what) not in {(c.run, c.what) for c in failed}
    # Runs that were not given are "not run", never failures.
    assert all(r.passed is None for r in res.values() if r.run not in (dev.run, other.run))
    table = checks_table(list(res.values()))
    assert f"| {dev.run} | {dev.what} | {r_dev.measured} | known deviation [1] |" in table
    assert f"[1] Known deviation: {dev.reason}." in table
    assert f"| {r_other.measured} | **FAIL** |" in table

    # A listed check that passes is reported (the list must be corrected), and is no failure.
    (r_good,) = [r for r in evaluate({dev.run: good_dev}) if (r.run, r.what) == (dev.run, dev.what)]
    assert r_good.passed is True and r_good.verdict == "pass (listed as a known deviation)"
    assert not r_good.unexpected_failure


def test_evaluate_reads_tagged_run_names() -> None:
    check = CHECKS[0]
    row = CASES[check.what][1][0]
    (res,) = [r for r in evaluate({check.run + "_x": row}, tag="_x") if r.run == check.run and r.what == check.what]
    assert res.passed is False


# Short in-process runs: the fault moved to t = 10 s (8 s of tracking before it, after the 2 s transient),
# 16 s simulated.
SHORT = ["--no-ros", "--scenarios", "additive_sine", "--variant", "ftc_on", "--duration", "16"]
EARLY_FAULT = ["-p", "plant_sim.faults.additive.start=10.0"]


@pytest.mark.slow
def test_experiments_exit_code(capsys: pytest.CaptureFixture[str]) -> None:
    # With FTC and the default kappa the short run passes its checks: exit 0.
    assert main(["experiments", *SHORT, *EARLY_FAULT]) == 0
    out = capsys.readouterr()
    assert "| additive_sine__ftc_on | FTC on: RMSE after fault <= 1.5 x before |" in out.out
    assert "0 failed" in out.out and "FAIL" not in out.err
    # Made to fail: a threshold (1 m) the +0.1 m fault never reaches, so FTC never switches and tracking is lost.
    assert main(["experiments", *SHORT, *EARLY_FAULT, "-p", "observer.detector.kappa=1.0"]) == 1
    out = capsys.readouterr()
    assert "FAIL additive_sine__ftc_on: FTC on: RMSE after fault <= 1.5 x before" in out.err
    assert "FAIL additive_sine__ftc_on: detection delay <= 20 ms" in out.err
    assert "| **FAIL** |" in out.out
    # A failing check that is a listed known deviation is reported as such and does not fail the command.
    dev = [
        "--scenarios",
        "gain_07_multistep",
        "--variant",
        "ftc_off_seed_zero",
        "-p",
        "plant_sim.faults.degraded.start=8.0",
    ]
    assert main(["experiments", "--no-ros", "--duration", "16", *dev]) == 0
    out = capsys.readouterr()
    assert (
        "| gain_07_multistep__ftc_off_seed_zero | FTC off, sensor zero at the start: 30% +- 15% more error |" in out.out
    )
    assert "known deviation [1] |" in out.out and "[1] Known deviation: even with the sensor's zero" in out.out
    assert "1 known deviation(s), 0 failed" in out.out and "FAIL" not in out.err
