"""The ROS graph adds no error: a lockstep run through the four node processes (and through the composed
process) records the same trajectory, estimate, sensor-fault estimate and commands as the in-process
run of the same cores with the same seed, to 1e-9 (in fact bit for bit: messages carry float64)."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.cli import main as eha_main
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
    ftc_off: {ftc_switch: {enabled: false}}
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
        # /proc/<pid>/environ reads empty for a moment while the entry point's interpreter execs (seen once
        # on a loaded machine): read until it holds something, for at most 5 s.
        deadline = time.monotonic() + 5.0
        raw = b""
        while not raw and time.monotonic() < deadline:
            raw = Path(f"/proc/{self.popen.pid}/environ").read_bytes()
            if not raw:
                time.sleep(0.01)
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
    # Every recorded message carries the tag of the writer that published it (docs/security.md): one tag per
    # topic, a different one for each writer. (The composed bus records the published objects themselves: a
    # header shared between two messages would carry the last writer's tag in both.)
    tags = _recorded_writer_tags(tmp_path / "run")
    assert {"/eha/ftc/feedback", "/eha/command", "/eha/controller/signals", "/eha/sensors/position"} <= set(tags)
    for topic, seen in tags.items():
        assert len(seen) == 1, f"{topic}: tags {sorted(seen)}"
    writers = [next(iter(seen)) for seen in tags.values()]
    assert len(set(writers)) == len(writers), tags


def _recorded_writer_tags(run_dir: Path) -> dict[str, set[str]]:
    """topic -> the writer tags (header.frame_id after '#') of its recorded messages, for the tagged /eha topics."""
    from rosbags.highlevel import AnyReader

    from eha_common.input_guard import split_tag

    (bag,) = {p.parent for p in run_dir.rglob("metadata.yaml")}
    out: dict[str, set[str]] = {}
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            if not conn.topic.startswith("/eha/") or "header" not in reader.typestore.fielddefs[conn.msgtype][1][0]:
                continue
            frame = reader.deserialize(raw, conn.msgtype).header.frame_id
            out.setdefault(conn.topic, set()).add(str(split_tag(frame)[1]))
    return out


@pytest.mark.ros
def test_parallel_runs_on_their_own_domains_equal_the_inprocess_runs(
    scenario, tmp_path: Path, private_domain, capsys: pytest.CaptureFixture[str]
) -> None:  # type: ignore[no-untyped-def]
    """`eha run --jobs 2`: both variants at once, each composed graph in its own worker process on its own ROS
    domain (the environment's and the next), each bag bit-identical to its in-process run: a run's numbers
    do not depend on the other graph running beside it."""
    bags = tmp_path / "bags"
    code = eha_main(
        ["run", str(scenario.path), "--composed", "--jobs", "2", "--bags", str(bags), "--no-report", "--json"]
    )
    out = capsys.readouterr()
    assert code == 0, out.err
    assert f"2 runs, 2 at a time on ROS domains {private_domain}..{int(private_domain) + 1}" in out.err
    rows = json.loads(out.out.strip().splitlines()[-1])
    assert [r["run"] for r in rows] == [scenario.run_name("ftc_on"), scenario.run_name("ftc_off")]
    assert sorted(r["domain_id"] for r in rows) == [int(private_domain), int(private_domain) + 1]
    for row in rows:
        assert row["ok"] and row["sim_time_s"] == pytest.approx(3.5), row
        variant = row["run"].rpartition("__")[2]
        graph = read_run(Path(row["bag"])).series
        ref = run_inprocess(scenario, variant).series()
        np.testing.assert_array_equal(graph.t, ref.t)
        for field in ("position", "estimate", "fault_estimate", "command", "feedback"):
            g, r = getattr(graph, field), getattr(ref, field)
            assert np.array_equal(np.isnan(g), np.isnan(r)), (variant, field)
            assert np.nanmax(np.abs(g - r)) == 0.0, (variant, field)
    # The two variants really differ (FTC off keeps the faulty sensor in the loop): neither bag is the other's.
    a, b = (read_run(Path(r["bag"])).series for r in rows)
    assert np.nanmax(np.abs(a.position - b.position)) > 1e-3
