"""Who may publish what on the eha ring (ROS-free): the expected publisher of every ring topic.

Every ring topic has one expected publisher, named by its role; each role maps to a ROS node name through
the subscribing node's `sources.<role>` parameter (default in config/<node>.yaml: the eha node of that role;
a hardware driver that replaces the plant sets `sources.plant` to its own node name). Samples from any other
publisher are dropped and counted (eha_common.input_guard, docs/security.md "Source pinning").

`stamps.tolerance` (s) is the tolerance of the stamp discipline (eha_common.stamp_gate) in every node.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping

from eha_common import topics as t
from eha_common.errors import ParameterError
from eha_common.schema import ParamSpec

PLANT, CONTROLLER, OBSERVER, SWITCH = "plant", "controller", "observer", "ftc_switch"
ROLES = (PLANT, CONTROLLER, OBSERVER, SWITCH)
DEFAULT_NODES: Mapping[str, str] = {
    PLANT: "plant_sim",
    CONTROLLER: "controller",
    OBSERVER: "observer",
    SWITCH: "ftc_switch",
}

# Ring topic -> role of its only legitimate publisher (README "Topics").
RING_SOURCES: Mapping[str, str] = {
    t.POSITION: PLANT,
    **dict.fromkeys(t.PRESSURES, PLANT),
    t.TRUTH: PLANT,
    t.COMMAND: CONTROLLER,
    t.ESTIMATE: OBSERVER,
    t.ESTIMATE_PRESSURES: OBSERVER,
    t.FAULT_ESTIMATE: OBSERVER,
    t.FAULT_FLAG: OBSERVER,
    t.FEEDBACK: SWITCH,
    t.FEEDBACK_SOURCE: SWITCH,
    t.CONTROLLER_SIGNALS: CONTROLLER,
}

TOLERANCE_KEY = "stamps.tolerance"
_NAME = re.compile(r"^/?([A-Za-z_][A-Za-z0-9_]*/)*[A-Za-z_][A-Za-z0-9_]*$")


def source_key(role: str) -> str:
    return f"sources.{role}"


def qualified(name: str) -> str:
    """Fully qualified node name ("plant_sim" -> "/plant_sim"; "/lab/driver" unchanged)."""
    return name if name.startswith("/") else "/" + name


def check_node_name(key: str, value: str) -> str:
    """`value` if it is a valid ROS node name (optionally with a namespace), else ParameterError naming `key`."""
    if not _NAME.match(value):
        raise ParameterError(
            f"parameter '{key}' = {value!r} is not a ROS node name (letters, digits, '_', optional /namespace/)"
        )
    return value


def guard_specs(roles: Iterable[str], sample_period: bool = False) -> tuple[ParamSpec, ...]:
    """The ParamSpecs of the input guard for a node reading ring topics of `roles` (`sample_period`: the node
    has no `sample_period` of its own; the stamp grid needs it)."""
    specs = [
        ParamSpec(
            source_key(r),
            "string",
            f"ROS node name of the expected publisher of the {r} topics (a hardware driver sets its own name); "
            "samples from other publishers are dropped and counted (docs/security.md)",
            read_only=True,
        )
        for r in roles
    ]
    if sample_period:
        specs.append(
            ParamSpec(
                "sample_period",
                "double",
                "the plant's sample period dt: lockstep stamps are multiples of it (stamp discipline)",
                "s",
                1e-5,
                1.0,
                read_only=True,
            )
        )
    specs.append(
        ParamSpec(
            TOLERANCE_KEY,
            "double",
            "stamp discipline: a ring input stamped more than this ahead of the expected next stamp (lockstep: "
            "the newest accepted stamp + dt; realtime: this node's clock), or realtime more than this behind "
            "it, is dropped and counted (docs/security.md)",
            "s",
            0.001,
            3600.0,
            read_only=True,
        )
    )
    return tuple(specs)


def check_sources(values: Mapping[str, object]) -> None:
    """Validate every `sources.*` value of a parameter set (ParameterError naming the first bad one)."""
    for key, value in values.items():
        if key.startswith("sources."):
            check_node_name(key, str(value))


def expected_sources(values: Mapping[str, object], topics_read: Iterable[str]) -> dict[str, str]:
    """topic -> fully qualified expected publisher, for the ring topics among `topics_read`.

    The node name of each role comes from `values` (`sources.<role>`), else DEFAULT_NODES. Topics that are
    not ring topics (e.g. an external reference) are not pinned and are left out.
    """
    out: dict[str, str] = {}
    for topic in topics_read:
        role = RING_SOURCES.get(topic)
        if role is None:
            continue
        name = str(values.get(source_key(role), DEFAULT_NODES[role]))
        out[topic] = qualified(check_node_name(source_key(role), name))
    return out
