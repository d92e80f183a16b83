"""An outside node floods every /eha input topic with hostile, well-typed messages during a graph run
(test/foreign_flood.py: non-finite and huge values, wrong `name` arrays, stamps 0, 5 s past, 1e5 s future and
the current sample, forged writer tags, ~1 kHz on each topic). Source pinning drops all of it
(eha_common.input_guard, docs/security.md):

- lockstep: the run completes its full duration and its truth, estimate, d^s, feedback and commands are bit
  for bit those of the in-process run; every node is alive at the end; the runner's JSON counts the foreign
  messages by topic;
- realtime: every node alive, the switch does not leave the sensor before the fault, the fault is detected.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.graph.run import run_graph
from eha_bringup.graph.testing import PATIENT_LOCKSTEP
from eha_bringup.results.report import read_run
from eha_bringup.scenario.closed_loop import run_inprocess
from eha_bringup.scenario.definition import load_scenario
from eha_common import topics
from eha_common.testing import random_domain_id

FAULT_AT = 2.6
SCENARIO = f"""
scenario:
  description: short additive-fault run under a foreign flood
  duration: 3.5
  seed: 11
  variants:
    ftc_on: {{ftc_switch: {{enabled: true}}}}
plant_sim:
  ros__parameters:
    faults:
      names: [additive]
      additive: {{kind: step, sensor: position, start: {FAULT_AT}, end: .inf, value: 0.1}}
controller:
  ros__parameters:
    reference: {{type: sine}}
"""
# The flood costs every receiver CPU (one guard check per foreign sample) on 2 shared cores: the lockstep run is
# made patient (PATIENT_LOCKSTEP), so that the ring's wall-clock give-ups cannot change its result for a reason
# that is not the flood's content.
FLOODED = (topics.POSITION, *topics.PRESSURES, topics.COMMAND, topics.ESTIMATE, topics.FAULT_ESTIMATE, topics.FEEDBACK)


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    path = tmp_path_factory.mktemp("scen") / "flood.yaml"
    path.write_text(SCENARIO)
    return load_scenario(str(path))


@pytest.fixture(autouse=True)
def private_domain(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(random_domain_id()))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _first_truth_s(bag: Path) -> float:
    """Header stamp (s) of the first truth sample in a bag (t = 0 of a realtime run)."""
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topics.TRUTH]
        for conn, _t, raw in reader.messages(connections=conns):
            st = reader.deserialize(raw, conn.msgtype).header.stamp
            return st.sec + st.nanosec * 1e-9
    raise AssertionError("no truth sample in the bag")


class Flood:
    """test/foreign_flood.py as a subprocess on the test's domain."""

    def __init__(self, log: Path) -> None:
        self.log = log

    def __enter__(self) -> Flood:
        script = Path(__file__).with_name("foreign_flood.py")
        self.out = self.log.open("w")
        self.p = subprocess.Popen([sys.executable, str(script), "1000"], stdout=self.out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60.0
        while "flooding" not in self.text() and time.monotonic() < deadline:  # its publishers exist
            assert self.p.poll() is None, self.text()
            time.sleep(0.05)
        time.sleep(0.5)
        return self

    def text(self) -> str:
        return self.log.read_text()

    def __exit__(self, *exc: object) -> None:
        self.p.terminate()
        try:
            self.p.wait(timeout=10)
        except subprocess.TimeoutExpired:  # stuck in a publish on a loaded machine: it must not outlive the test
            self.p.kill()
            self.p.wait(timeout=10)
        self.out.close()


@pytest.mark.ros
def test_lockstep_run_under_a_flood_equals_the_inprocess_run(scenario, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    with Flood(tmp_path / "flood.log") as flood:
        res = run_graph(scenario, "ftc_on", tmp_path / "run", mode="lockstep", overrides=PATIENT_LOCKSTEP)
        assert flood.p.poll() is None, f"the flood ran through the whole run: {flood.text()}"
    assert res.ok, res.logs
    assert all(code == 0 for code in res.exit_codes.values()), res.exit_codes  # every node alive to the end
    assert res.sim_time_s == pytest.approx(3.5)  # the full duration: no forged stamp ended it
    # Every flooded topic that a node or the runner reads: foreign samples counted (>= 1 s of ~1 kHz floods).
    for topic in FLOODED:
        assert res.foreign_messages.get(topic, 0) > 100, (topic, res.foreign_messages)
    graph = read_run(tmp_path / "run").series
    ref = run_inprocess(scenario, "ftc_on").series()
    np.testing.assert_array_equal(graph.t, ref.t)
    for field in ("position", "estimate", "fault_estimate", "command", "feedback"):
        g, r = getattr(graph, field), getattr(ref, field)
        assert np.array_equal(g, r, equal_nan=True), field  # bit for bit
    np.testing.assert_array_equal(graph.flag, ref.flag)
    assert ref.flag[ref.t >= FAULT_AT].any() and not ref.flag[ref.t < FAULT_AT].any()


@pytest.mark.ros
@pytest.mark.xfail(
    strict=False,
    reason="not on this machine: the realtime 4-process graph does not keep 1 kHz on 2 cores (docs/performance.md; its "
    "minimal ring misses most deadlines); flooded, the observer may not finish its start-up before the fault. The "
    "realtime flood on this machine's realtime layout is the composed test below",
)
def test_realtime_run_under_a_flood_keeps_the_nodes_and_detects_the_fault(scenario, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    with Flood(tmp_path / "flood.log") as flood:
        res = run_graph(scenario, "ftc_on", tmp_path / "run", mode="realtime")
        assert flood.p.poll() is None, flood.text()
    assert res.dead_node is None and not res.stalled, res.logs
    assert all(code == 0 for code in res.exit_codes.values()), res.exit_codes
    s = read_run(tmp_path / "run").series
    assert not s.flag[s.t < FAULT_AT].any(), "no forged flag raised the fault flag"
    # No latch onto the estimate by a forged sample: the switch's log names the stamp of every change of source
    # (realtime stamps are wall-clock epochs; the run starts at its first truth sample).
    t0 = _first_truth_s(tmp_path / "run")
    changes = [float(x) - t0 for x in re.findall(r"-> estimate at stamp ([\d.]+) s", res.logs.get("ftc_switch", ""))]
    assert all(t >= FAULT_AT for t in changes), changes
    assert s.flag[s.t >= FAULT_AT].any(), "the scenario's fault is still detected"
    assert res.foreign_messages.get(topics.COMMAND, 0) > 100


@pytest.mark.ros
def test_realtime_composed_run_under_a_flood_keeps_the_loop_and_detects_the_fault(scenario, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # The realtime layout of this machine (docs/performance.md): the ring's subscriptions are served by the
    # in-process bus (no DDS reader on a ring topic), so a flood reaches none of the nodes' inputs and only costs
    # CPU; the loop keeps running, nothing forged raises the flag or latches the switch, the fault is found.
    with Flood(tmp_path / "flood.log") as flood:
        res = run_graph(scenario, "ftc_on", tmp_path / "run", mode="realtime", composed=True)
        assert flood.p.poll() is None, flood.text()
    assert res.ok and all(code == 0 for code in res.exit_codes.values()), (res.exit_codes, res.logs)
    s = read_run(tmp_path / "run").series
    assert not s.flag[s.t < FAULT_AT].any(), "no forged flag raised the fault flag"
    t0 = _first_truth_s(tmp_path / "run")
    log = "\n".join(res.logs.values())
    changes = [float(x) - t0 for x in re.findall(r"-> estimate at stamp ([\d.]+) s", log)]
    assert all(t >= FAULT_AT for t in changes), changes
    assert s.flag[s.t >= FAULT_AT].any(), "the scenario's fault is still detected"
