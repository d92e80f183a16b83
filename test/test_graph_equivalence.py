"""The ROS graph adds no error: a lockstep run through the four node processes (and through the composed
process) records the same trajectory, estimate, sensor-fault estimate and commands as the in-process
run of the same cores with the same seed, to 1e-9 (in fact bit for bit: messages carry float64)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.graph.launcher import EXECUTABLES, NodeProcess
from eha_bringup.graph.run import run_graph
from eha_bringup.results.report import read_run
from eha_bringup.scenario.closed_loop import run_inprocess
from eha_bringup.scenario.definition import load_scenario
from eha_common.testing import random_domain_id

SCENARIO = """
scenario:
  description: short additive-fault run for the equivalence test
  duration: 3.5
  seed: 11
  variants:
    ftc_on: {ftc_switch: {enabled: true}}
plant_sim:
  ros__parameters:
    faults:
      names: [additive]
      additive: {kind: step, sensor: position, start: 2.6, end: .inf, value: 0.1}
controller:
  ros__parameters:
    reference: {type: sine}
"""


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    path = tmp_path_factory.mktemp("scen") / "equiv.yaml"
    path.write_text(SCENARIO)
    return load_scenario(str(path))


@pytest.fixture(autouse=True)
def private_domain(monkeypatch: pytest.MonkeyPatch) -> str:
    domain = str(random_domain_id())
    monkeypatch.setenv("ROS_DOMAIN_ID", domain)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain


@pytest.fixture
def spawned_envs(monkeypatch: pytest.MonkeyPatch) -> dict[str, dict[str, str]]:
    """The environment of every node process the run spawns, read back from /proc/<pid>/environ (Popen
    returns after the exec, so this is the environment the node itself started with)."""
    seen: dict[str, dict[str, str]] = {}
    start = NodeProcess.start

    def spy(self: NodeProcess, env: Mapping[str, str]) -> None:
        start(self, env)
        assert self.popen is not None
        raw = Path(f"/proc/{self.popen.pid}/environ").read_bytes()
        seen[self.name] = dict(item.decode().partition("=")[::2] for item in raw.split(b"\0") if item)

    monkeypatch.setattr(NodeProcess, "start", spy)
    return seen


@pytest.mark.ros
@pytest.mark.parametrize("composed", [False, True], ids=["4-processes", "composed"])
def test_lockstep_graph_equals_inprocess(
    scenario, tmp_path: Path, composed: bool, private_domain, spawned_envs
) -> None:  # type: ignore[no-untyped-def]
    res = run_graph(scenario, "ftc_on", tmp_path / "run", mode="lockstep", composed=composed)
    assert res.ok, res.logs
    # Every spawned node ran on this test's private domain, with discovery kept on this host.
    assert set(spawned_envs) == ({"composed"} if composed else set(EXECUTABLES))
    for name, env in spawned_envs.items():
        assert env.get("ROS_DOMAIN_ID") == private_domain, name
        assert env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST", name
    assert res.sim_time_s == pytest.approx(3.5)
    graph = read_run(tmp_path / "run").series
    ref = run_inprocess(scenario, "ftc_on").series()
    n = ref.t.size  # samples 0..N, t_N = 3.5 s
    assert graph.t.size == n, "every truth sample of the run is in the bag"
    np.testing.assert_array_equal(graph.t, ref.t)
    for field in ("position", "estimate", "fault_estimate", "command", "feedback", "reference"):
        g, r = getattr(graph, field), getattr(ref, field)
        # The last sample's command is computed in both but the plant stops stepping: compare all.
        diff = np.nanmax(np.abs(g - r))
        assert np.array_equal(np.isnan(g), np.isnan(r)), field
        assert diff <= 1e-9, f"{field}: max difference {diff}"
    np.testing.assert_array_equal(graph.flag, ref.flag)
    # The fault really happened and was flagged within the run.
    assert ref.flag[ref.t >= 2.6].any() and not ref.flag[ref.t < 2.6].any()
