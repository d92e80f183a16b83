"""`eha run` isolation and fault-injection options: localhost discovery by default, a valid domain id, one
domain per parallel run."""

from __future__ import annotations

import argparse

import pytest

from eha_bringup.commands.run import graph_jobs, parse_kill_at
from eha_bringup.errors import CommandError
from eha_bringup.graph.run import graph_env


def test_localhost_discovery_unless_the_environment_says_otherwise() -> None:
    env = graph_env(None, base={})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and env["ROS_DOMAIN_ID"] == "0"
    env = graph_env(57, base={"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_DOMAIN_ID": "3"})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and env["ROS_DOMAIN_ID"] == "57"
    assert graph_env(None, base={"ROS_DOMAIN_ID": "12"})["ROS_DOMAIN_ID"] == "12"


@pytest.mark.parametrize(
    ("domain", "base", "match"),
    [(233, {}, "outside 0..232"), (-1, {}, "outside"), (None, {"ROS_DOMAIN_ID": "abc"}, "not an integer")],
)
def test_bad_domain_ids_are_refused(domain: int | None, base: dict[str, str], match: str) -> None:
    with pytest.raises(CommandError, match=match):
        graph_env(domain, base=base)


def test_kill_at_option() -> None:
    assert parse_kill_at(["observer=1.5", "controller=0"]) == {"observer": 1.5, "controller": 0.0}
    for bad, match in (
        ("observer", "NODE=T"),
        ("recorder=1", "NODE=T"),
        ("observer=soon", "number"),
        ("observer=-1", ">= 0"),
    ):
        with pytest.raises(CommandError, match=match):
            parse_kill_at([bad])


def _args(mode: str = "lockstep", jobs: int | None = None, domain_id: int | None = None) -> argparse.Namespace:
    return argparse.Namespace(mode=mode, jobs=jobs, domain_id=domain_id)


def test_parallel_runs_default_to_the_cpus_in_lockstep_and_one_in_realtime(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("os.sched_getaffinity", lambda _pid: {0, 1, 2})
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    assert graph_jobs(_args(), runs=9) == 3
    assert graph_jobs(_args(), runs=2) == 2  # never more workers than runs
    assert graph_jobs(_args("realtime"), runs=9) == 1  # parallel realtime loops would take each other's CPU
    assert graph_jobs(_args("realtime", jobs=2), runs=9) == 2  # asked for: given
    assert graph_jobs(_args(jobs=1), runs=9) == 1


@pytest.mark.parametrize(
    ("jobs", "domain_id", "env", "match"),
    [
        (0, None, "", "--jobs must be >= 1"),
        (3, 231, "", r"domains 231\.\.233, past 232"),
        (2, None, "232", r"domains 232\.\.233"),
        (2, None, "x1", "not an integer"),
    ],
)
def test_bad_parallel_runs_are_refused(
    monkeypatch: pytest.MonkeyPatch, jobs: int, domain_id: int | None, env: str, match: str
) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", env)
    with pytest.raises(CommandError, match=match):
        graph_jobs(_args(jobs=jobs, domain_id=domain_id), runs=9)
