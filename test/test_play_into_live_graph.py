"""`eha play BAG` while a graph runs (docs/tuning.md, docs/security.md): refused with exit code 2 naming the
live publisher; with `--namespace /replay` it plays, and the live lockstep run is unchanged (bit for bit the
in-process run)."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.bag.synthetic import write_closed_loop_bag
from eha_bringup.graph.run import run_graph
from eha_bringup.graph.testing import PATIENT_LOCKSTEP, Proc
from eha_bringup.results.report import read_run
from eha_bringup.scenario.closed_loop import run_inprocess
from eha_bringup.scenario.definition import load_scenario
from eha_common.testing import random_domain_id

SCENARIO = """
scenario:
  description: short run that a replay must not disturb
  duration: 2.0
  seed: 4
  variants:
    ftc_on: {ftc_switch: {enabled: true}}
controller:
  ros__parameters:
    reference: {type: sine}
"""


@pytest.mark.ros
def test_play_refuses_a_live_graph_and_plays_under_a_namespace(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(random_domain_id()))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    (tmp_path / "s.yaml").write_text(SCENARIO)
    scenario = load_scenario(str(tmp_path / "s.yaml"))
    bag = tmp_path / "old"
    write_closed_loop_bag(bag, duration=1.0, seed=5)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    procs: list[Proc] = []

    def progress(_t: float) -> None:  # called once the run has started: the plant publishes
        if not procs:
            cli = [sys.executable, "-m", "eha_bringup.cli", "play", str(bag)]
            procs.append(Proc(cli, env))
            procs.append(Proc([*cli, "--namespace", "/replay"], env))

    # Two players start (imports, discovery) while the live run goes: patient, so that a sensor part only late
    # or lost once on the loaded machine is not taken for a dropout (the observer's `dropped_parts`).
    res = run_graph(
        scenario, "ftc_on", tmp_path / "live", mode="lockstep", progress=progress, overrides=PATIENT_LOCKSTEP
    )
    assert res.ok, res.logs
    refused, replay = procs
    assert refused.wait(60) == 2, refused.text()
    # It names a live publisher of a topic it would play: whichever ring node its discovery saw first (the
    # plant's sensors or the controller's command; under load the controller was seen first).
    assert "refused" in refused.text(), refused.text()
    assert re.search(r"/eha/\S+ by /(plant_sim|controller|observer|ftc_switch)\b", refused.text()), refused.text()
    assert replay.wait(120) == 0, replay.text()
    assert "playing" in replay.text(), replay.text()
    # The live run saw nothing of the replay.
    graph = read_run(tmp_path / "live").series
    ref = run_inprocess(scenario, "ftc_on").series()
    for field in ("position", "estimate", "fault_estimate", "command", "feedback"):
        assert np.array_equal(getattr(graph, field), getattr(ref, field), equal_nan=True), field
