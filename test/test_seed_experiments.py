"""The seed's Section 5 experiments, in-process (the same cores as the graph; test_graph_equivalence.py
proves the graph gives the same trajectory): the acceptance figures of the end-to-end issue.

Full 30 s runs through the fused loop (bit-identical to the step-by-step runner for every seed scenario,
src/eha_bringup/test/test_fused_loop.py; about 1 s of wall time each): shortening them would cut the
after-fault windows the checks compare.
"""

from __future__ import annotations

import pytest

from eha_bringup.results.experiments import CHECKS, SEED_SCENARIOS, evaluate
from eha_bringup.scenario.definition import load_scenario
from eha_bringup.scenario.fused import run_fused
from eha_bringup.scenario.metrics import compute_metrics

# The figures this model does not reproduce are listed, with the reason, in one place:
# eha_bringup.results.experiments.KNOWN_DEVIATIONS (docs/experiments.md); they are kept visible as xfails.


@pytest.fixture(scope="module")
def metrics() -> dict[str, dict]:
    rows = {}
    for name in SEED_SCENARIOS:
        sc = load_scenario(name)
        for variant in sc.variant_names():
            log = run_fused(sc, variant)
            rows[sc.run_name(variant)] = compute_metrics(log.series()).as_dict()
    return rows


@pytest.mark.slow
@pytest.mark.parametrize("check", CHECKS, ids=[f"{c.run}: {c.what}" for c in CHECKS])
def test_acceptance_figure(metrics: dict[str, dict], check) -> None:  # type: ignore[no-untyped-def]
    (result,) = [r for r in evaluate(metrics) if r.run == check.run and r.what == check.what]
    print(f"{check.run}: {check.what}: {result.measured}")
    if result.known_deviation is not None:
        assert not result.passed, "a known deviation now passes: update KNOWN_DEVIATIONS and docs/experiments.md"
        pytest.xfail(f"known deviation: {result.measured} ({result.known_deviation})")
    assert result.passed, result.measured


@pytest.mark.slow
def test_fault_free_start_and_estimate_quality(metrics: dict[str, dict]) -> None:
    for name, m in metrics.items():
        if name.endswith("ftc_on") or name.endswith("0.03"):
            assert m["false_alarms_before_fault"] == 0, name
            # With FTC the controller is fed the estimate after the fault: it must stay close to the truth.
            assert m["estimate_error_max_after_fault_m"] < 5e-3, name
