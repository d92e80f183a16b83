"""`eha run` isolation and fault-injection options: localhost discovery by default, a valid domain id."""

from __future__ import annotations

import pytest

from eha_bringup.commands.run import parse_kill_at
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
