"""The seed's Section 5 experiments, in-process (the same cores as the graph; test_graph_equivalence.py
proves the graph gives the same trajectory): the acceptance figures of the end-to-end issue.

Full 30 s runs (about 5 s of wall time each): shortening them would cut the after-fault windows the
checks compare.
"""

from __future__ import annotations

import pytest

from eha_bringup.results.experiments import CHECKS, SEED_SCENARIOS, evaluate
from eha_bringup.results.metrics import compute_metrics
from eha_bringup.scenario.closed_loop import run_inprocess
from eha_bringup.scenario.definition import load_scenario

# The one figure this model cannot reproduce, kept visible as a strict xfail (docs/experiments.md): even with
# the sensor's zero at the start of the motion (the seed's geometry) gain 0.7 leaves the piston 21 mm off on
# the 0.30 / 0.20 m plateaus, +72 % error against the seed's 30 % (at full retraction: ~9x).
KNOWN_UNMET = {("gain_07_multistep__ftc_off_seed_zero", "FTC off, sensor zero at the start: 30% +- 15% more error")}


@pytest.fixture(scope="module")
def metrics() -> dict[str, dict]:
    rows = {}
    for name in SEED_SCENARIOS:
        sc = load_scenario(name)
        for variant in sc.variant_names():
            log = run_inprocess(sc, variant)
            rows[sc.run_name(variant)] = compute_metrics(log.series()).as_dict()
    return rows


@pytest.mark.slow
@pytest.mark.parametrize("check", CHECKS, ids=[f"{c.run}: {c.what}" for c in CHECKS])
def test_acceptance_figure(metrics: dict[str, dict], check) -> None:  # type: ignore[no-untyped-def]
    (result,) = [r for r in evaluate(metrics) if r.run == check.run and r.what == check.what]
    print(f"{check.run}: {check.what}: {result.measured}")
    if (check.run, check.what) in KNOWN_UNMET:
        assert not result.passed, "a known-unmet figure now passes: update KNOWN_UNMET and docs/experiments.md"
        pytest.xfail(f"known unmet: {result.measured}")
    assert result.passed, result.measured


@pytest.mark.slow
def test_fault_free_start_and_estimate_quality(metrics: dict[str, dict]) -> None:
    for name, m in metrics.items():
        if name.endswith("ftc_on") or name.endswith("0.03"):
            assert m["false_alarms_before_fault"] == 0, name
            # With FTC the controller is fed the estimate after the fault: it must stay close to the truth.
            assert m["estimate_error_max_after_fault_m"] < 5e-3, name
