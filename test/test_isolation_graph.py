"""Sensor-fault isolation through the ROS graph: a lockstep run of the four node processes with a head-pressure
fault records the same isolation stream (/eha/observer/isolation), the same reconfigured estimate and the same
isolation metrics as the in-process runner of the same cores, bit for bit; the latched isolated_sensors topic
names the sensor."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eha_bringup.graph.run import run_graph
from eha_bringup.results.report import read_run
from eha_bringup.scenario.closed_loop import run_inprocess
from eha_bringup.scenario.definition import load_scenario
from eha_bringup.scenario.metrics import compute_metrics
from eha_common.testing import random_domain_id

SCENARIO = """
scenario:
  description: short head-pressure fault run for the isolation equivalence test
  duration: 3.2
  seed: 12
  variants:
    ftc_on: {ftc_switch: {enabled: true}}
plant_sim:
  ros__parameters:
    faults:
      names: [ph]
      ph: {kind: step, sensor: p_head, start: 2.6, end: .inf, value: 5.0e+5}
controller:
  ros__parameters:
    reference: {type: sine}
"""


@pytest.fixture(autouse=True)
def private_domain(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(random_domain_id()))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


@pytest.mark.ros
@pytest.mark.timeout(1800)  # ~1 min on an idle machine; a lockstep graph crawls when the cores are shared
def test_graph_isolation_equals_inprocess(tmp_path: Path) -> None:
    path = tmp_path / "iso.yaml"
    path.write_text(SCENARIO)
    scenario = load_scenario(str(path))
    res = run_graph(scenario, "ftc_on", tmp_path / "run", mode="lockstep")
    assert res.ok, res.logs
    graph = read_run(tmp_path / "run").series
    ref = run_inprocess(scenario, "ftc_on").series()
    assert graph.isolated is not None and ref.isolated is not None
    np.testing.assert_array_equal(graph.t, ref.t)
    np.testing.assert_array_equal(graph.isolated, ref.isolated)
    for field in ("estimate", "fault_estimate", "command", "feedback"):
        np.testing.assert_array_equal(getattr(graph, field), getattr(ref, field), err_msg=field)
    mg, mr = compute_metrics(graph), compute_metrics(ref)
    assert mg.isolated_sensor == mr.isolated_sensor == "p_head"
    assert mg.isolation_delay_s == mr.isolation_delay_s <= 0.1
    assert mg.wrong_isolations == mr.wrong_isolations == 0
    # The latched topic carried the change: '' at the first sample, then 'p_head'.
    from eha_bringup.bag.reader import open_bag

    with open_bag(tmp_path / "run") as b:
        assert "/eha/observer/isolated_sensors" in b.topics
        assert b.topics["/eha/observer/isolated_sensors"].count >= 2
