"""The four nodes' parameter names, and the check of layered node parameters against them (where a bad
name or value came from: the scenario file and section, the variant, the `-p` item, the params file).

The plant's `faults.<name>.*` keys depend on `faults.names` (eha_plant_sim.plant_schema): they are checked on
the merged set by the plant's own fault-key check, the error then naming the layer that set the key.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from eha_common.errors import ParameterError
from eha_common.param_names import EHA_NODES, Origin, check_node_name, check_param_names

Layer = tuple[Mapping[str, Any], Origin]


@functools.cache
def param_names() -> dict[str, frozenset[str]]:
    """node -> its parameter names (the plant's without the per-fault `faults.<name>.*` keys)."""
    from eha_belbic.config import SCHEMA as CONTROLLER
    from eha_ftc_switch.config import SCHEMA as SWITCH
    from eha_observer.config import SCHEMA as OBSERVER
    from eha_plant_sim.plant_schema import BASE_SPECS

    return {
        "plant_sim": frozenset(s.name for s in BASE_SPECS),
        "observer": frozenset(OBSERVER.specs),
        "ftc_switch": frozenset(SWITCH.specs),
        "controller": frozenset(CONTROLLER.specs),
    }


def _fault_key(node: str, name: str) -> bool:
    from eha_plant_sim.faults import NAMES_KEY, PREFIX

    return node == "plant_sim" and name.startswith(PREFIX) and name != NAMES_KEY


def _where(origin: Origin, name: str) -> str:
    return origin(name) if callable(origin) else origin


def check_layers(node: str, layers: Sequence[Layer], validate: bool = False) -> None:
    """Every name of every layer is a parameter of `node` (UnknownParameterError with a did-you-mean naming the
    layer); the plant's fault keys fit `faults.names` of the merged set; with `validate`, the merged set passes
    the node's schema (types, ranges), an error naming the layer that set the offending parameter."""
    check_node_name(node, EHA_NODES, "parameters")
    known = param_names()[node]
    merged: dict[str, Any] = {}
    renamed = _renamed_check(node)
    for values, origin in layers:
        if renamed is not None:
            for name in values:
                try:
                    renamed((name,))  # a renamed parameter is named with its new name (e.g. the switch's 'sync')
                except ParameterError as exc:
                    raise type(exc)(f"{_where(origin, name)}: {exc}") from exc
        check_param_names(node, [n for n in values if not _fault_key(node, n)], known, origin)
        merged.update(values)
    try:
        if node == "plant_sim":
            from eha_plant_sim import plant_schema

            schema, filled = plant_schema.prepare(merged)  # stray or misspelt fault keys, by name
            if validate:
                schema.validate(filled)
        elif validate:
            _schema(node).validate(merged)
    except ParameterError as exc:
        culprit = _culprit(str(exc), layers)
        if culprit is None:
            raise
        raise type(exc)(f"{culprit}: {exc}") from exc


def _renamed_check(node: str) -> Callable[[Iterable[str]], None] | None:
    """The node's check for renamed parameters (raises naming the new name), if it has renamed any."""
    if node == "ftc_switch":
        from eha_ftc_switch import config

        return getattr(config, "check_renamed", None)
    return None


def _schema(node: str) -> Any:
    from eha_belbic.config import SCHEMA as CONTROLLER
    from eha_ftc_switch.config import SCHEMA as SWITCH
    from eha_observer.config import SCHEMA as OBSERVER

    return {"observer": OBSERVER, "ftc_switch": SWITCH, "controller": CONTROLLER}[node]


def _culprit(message: str, layers: Sequence[Layer]) -> str | None:
    """Where the parameter an error message quotes was set last (`'name'` or, for a fault key, `'key'`)."""
    for values, origin in reversed(layers):
        for name in values:
            leaf = name.rsplit(".", 1)[-1]
            if f"'{name}'" in message or (name.startswith("faults.") and f"'{leaf}'" in message):
                return _where(origin, name)
    return None
