"""A reader that stops reading must not stall the loop (docs/security.md, eha_common.topics.RELIABLE_QOS).

A reliable keep-all subscriber of every reliable ring topic (eha_bringup.bench.stalled_reader_node) is
SIGSTOPped as soon as it has matched every ring writer, and stays stopped for the rest of the run; each run
lasts past `topics.RELIABLE_DEPTH` samples, so every writer's history for it fills and stays full. What must
hold whatever the machine's speed (properties, not rates: the rate and watchdog-trip ratios against a run
without the reader are `eha bench stalled-reader`, docs/performance.md):

- lockstep: the run completes its full duration, and truth, estimate, d^s, feedback, command and flag are
  bit-identical to the in-process run (a writer that reordered a sample for the nodes, or lost one for
  good, would change the numbers; one whose publish failed on the full history would fail the plant). The
  ring's wall-clock give-ups are made patient (graph.testing.PATIENT_LOCKSTEP, as the flood test does): on
  a machine slowed to ~220 cycles/s a part only late by 0.3 s counted as a dropout once and changed the
  result 5 ms after the fault, which is not what this test is about; the plant's re-publishes (parts lost
  or late, repaired) are printed;
- realtime: the run completes with every node alive and, once the plant has published more than
  RELIABLE_DEPTH samples (every writer's history for the reader full), none of its loop's publishes was
  refused (`publish_failures` 0 in its paced-loop status: a keep-all writer would block on the stopped reader
  and fail). A machine too starved to fill the histories in 50 s skips this case, saying so.

Memory (no growth without bound) and the rate / watchdog-trip ratios against a run without the reader are
goals of `eha bench stalled-reader` (docs/security.md, docs/performance.md); this test prints the memory
figures it sampled.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.bench.stalled_reader import run_with_reader, status_values
from eha_bringup.graph.testing import PATIENT_LOCKSTEP
from eha_bringup.results.report import read_run
from eha_bringup.scenario.closed_loop import run_inprocess
from eha_bringup.scenario.definition import load_scenario
from eha_common import topics
from eha_common.paced_loop import LOOP_STATUS_PREFIX
from eha_common.testing import random_domain_id

DT = 1e-3
PAST_DEPTH_S = topics.RELIABLE_DEPTH * DT + 0.5  # s of samples: the history for the reader fills, then 500 more
SCENARIO = f"""
scenario:
  description: additive fault during sine tracking, for the stalled-reader test
  duration: {PAST_DEPTH_S}
  seed: 3
  variants:
    ftc_on: {{ftc_switch: {{enabled: true}}}}
plant_sim:
  ros__parameters:
    faults:
      names: [additive]
      additive: {{kind: step, sensor: position, start: {PAST_DEPTH_S - 0.4}, end: .inf, value: 0.1}}
controller:
  ros__parameters:
    reference: {{type: sine}}
"""


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    path = tmp_path_factory.mktemp("scen") / "stall.yaml"
    path.write_text(SCENARIO)
    return load_scenario(str(path))


@pytest.fixture(autouse=True)
def private_domain(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(random_domain_id()))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


@pytest.mark.ros
@pytest.mark.timeout(1800)
def test_lockstep_run_with_a_stopped_reader_equals_the_inprocess_run(scenario, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    run = run_with_reader(
        scenario,
        "ftc_on",
        tmp_path / "run",
        mode="lockstep",
        duration=PAST_DEPTH_S,
        stall=True,
        overrides=PATIENT_LOCKSTEP,
    )
    summary = {
        "lockstep_cycles_per_s": round(run.rate, 1),
        "rss_growth_mb": round(run.rss_growth_mb, 1),
        "republishes": run.republishes,
    }
    print(json.dumps(summary))
    assert run.reader_stopped and run.result.sim_time_s == pytest.approx(PAST_DEPTH_S)
    graph = read_run(tmp_path / "run").series
    ref = run_inprocess(scenario, "ftc_on").series()
    assert ref.t.size > topics.RELIABLE_DEPTH
    np.testing.assert_array_equal(graph.t, ref.t)
    for name in ("position", "estimate", "fault_estimate", "command", "feedback"):
        np.testing.assert_array_equal(getattr(graph, name), getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(graph.flag, ref.flag)
    assert graph.flag[-1], "the fault near the end (after the history filled) was flagged"


@pytest.mark.ros
@pytest.mark.timeout(1800)
def test_realtime_run_with_a_stopped_reader_keeps_publishing(scenario, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    duration = 50.0  # s (wall): more than 1.2 RELIABLE_DEPTH samples published from ~250 samples/s on
    run = run_with_reader(scenario, "ftc_on", tmp_path / "run", mode="realtime", duration=duration, stall=True)
    print(
        json.dumps(
            {
                "samples_published": run.samples_published,
                "watchdog_trips": run.watchdog_trips,
                "rss_growth_mb_by_node": run.rss_growth_mb_by_node,
                "rss_growth_mb_after_10_s": round(run.growth_after_mb(10.0), 1),
            }
        )
    )
    assert run.reader_stopped and run.result.ok
    # The run's length is the plant's time at 1 kHz, not the wait for the recorder afterwards (catch-up and
    # grace: the wall time holds those).
    res = run.result
    assert res.sim_time_s == pytest.approx(duration, abs=0.15), (res.sim_time_s, res.wall_time_s, res.catch_up_s)
    assert res.wall_time_s >= res.sim_time_s + res.catch_up_s
    if run.samples_published <= topics.RELIABLE_DEPTH:
        # A starved machine (two busy loops beside the suite: ~110 samples/s) does not fill the histories in
        # 50 s: the realtime case is not exercised then (the lockstep test above covers the full history at
        # any speed). Said, not passed silently.
        pytest.skip(f"only {run.samples_published} samples in {duration} s: the writers' histories did not fill")
    # With the histories full, no publish of the plant's loop was refused (a keep-all writer would block on the
    # stopped reader, fail after Fast DDS's blocking time and be counted by the paced loop: publish_failures).
    failures = _loop_publish_failures(tmp_path / "run")
    assert failures and set(failures) == {0}, failures


def _loop_publish_failures(bag: Path) -> list[int]:
    """`publish_failures` of every 'paced loop: plant_sim' status in the bag (eha_common.paced_loop)."""
    statuses = status_values(bag, f"{LOOP_STATUS_PREFIX}plant_sim")
    return [int(kv["publish_failures"]) for kv in statuses if "publish_failures" in kv]
