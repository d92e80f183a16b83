"""Scenarios: a params-file overlay per experiment, with named variants (e.g. FTC on / off, kappa values).

A scenario file (`config/scenarios/<name>.yaml`) is a ROS 2 params file plus one `scenario:` section that
only the runner reads:

    scenario:
      description: "Seed Fig 11: additive position-sensor fault on the sine"
      duration: 30.0                  # s of sim time
      seed: 1                         # plant noise seed (plant_sim.seed)
      variants:                       # run names -> per-node overrides on top of the base sections
        ftc_on:  {ftc_switch: {enabled: true}}
        ftc_off: {ftc_switch: {enabled: false}}
    plant_sim:
      ros__parameters: {faults: {...}}
    controller:
      ros__parameters: {reference: {...}}

The parameters of node N in variant V are: `config/N.yaml`, then the scenario's `N:` section, then V's
overrides for N, then command-line overrides. Nested keys flatten to dotted names, as rcl does.
"""

from __future__ import annotations

import copy
import functools
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from eha_bringup.errors import CommandError
from eha_bringup.scenario.param_check import check_layers
from eha_common.errors import ConfigFileError
from eha_common.param_names import EHA_NODES, Origin, Overrides, check_node_name, did_you_mean
from eha_common.schema import _flatten, _Loader, config_dir, default_params

NODES: tuple[str, ...] = EHA_NODES
_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario file."""

    name: str
    path: Path
    description: str
    duration: float
    seed: int
    sections: Mapping[str, Mapping[str, Any]]  # node -> flat overrides
    variants: Mapping[str, Mapping[str, Mapping[str, Any]]] = field(default_factory=dict)  # variant -> node -> flat

    def variant_names(self) -> list[str]:
        return list(self.variants) or ["default"]

    def run_name(self, variant: str) -> str:
        return self.name if variant == "default" else f"{self.name}__{variant}"

    def node_params(self, variant: str, overrides: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, dict]:
        """Full flat parameter mapping of every node for `variant` (defaults + scenario + variant + overrides).

        Overrides (`-p`, a params file: eha_common.param_names.Overrides remembers where each came from) are
        checked: an unknown node or parameter name, a stray fault key or a bad value is a ParameterError
        naming the item or file it came from, with a did-you-mean.
        """
        if variant != "default" and variant not in self.variants:
            raise CommandError(
                f"scenario '{self.name}' has no variant '{variant}'; variants: {', '.join(self.variant_names())}"
            )
        if overrides:
            for node in overrides:
                check_node_name(node, NODES, f"override '{node}'")
        out: dict[str, dict] = {}
        for node in NODES:
            layers = self.layers(node, variant, overrides)
            if overrides:  # names (with did-you-mean), fault keys and values, each error naming its layer
                check_layers(node, layers, validate=True)
            values: dict[str, Any] = {}
            for layer, _origin in layers:
                values.update(layer)
            out[node] = values
        return out

    def layers(
        self, node: str, variant: str, overrides: Mapping[str, Mapping[str, Any]] | None = None
    ) -> list[tuple[Mapping[str, Any], Origin]]:
        """The parameter layers of `node` in `variant`, lowest first, each with where it came from."""
        layers: list[tuple[Mapping[str, Any], Origin]] = [(default_params(node), str(config_dir() / f"{node}.yaml"))]
        if node == "plant_sim":  # scenario seed, unless a section below sets plant_sim.seed
            layers.append(({"seed": self.seed}, f"scenario file {self.path}, 'scenario.seed'"))
        layers.append((self.sections.get(node, {}), f"scenario file {self.path}, section '{node}'"))
        layers.append((self.variants.get(variant, {}).get(node, {}), f"scenario file {self.path}, variant '{variant}'"))
        given = (overrides or {}).get(node, {})
        if isinstance(overrides, Overrides):
            layers.append((given, functools.partial(overrides.origin, node)))
        else:
            layers.append((given, lambda name: f"override '{node}.{name}'"))
        return layers


def scenarios_dir() -> Path:
    """`config/scenarios`: beside the default parameter files (source tree, `$EHA_CONFIG_DIR`), else the
    installed `share/eha_bringup/config/scenarios` (colcon / ros2 run layout; eha_bringup installs them)."""
    beside = config_dir() / "scenarios"
    if beside.is_dir():
        return beside
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("eha_bringup")) / "config" / "scenarios"
    except (ImportError, LookupError):  # not installed: report the place that was looked at
        return beside


def available_scenarios() -> list[str]:
    return sorted(p.stem for p in scenarios_dir().glob("*.yaml"))


def resolve_scenario_path(name_or_path: str) -> Path:
    """A scenario by name (`config/scenarios/<name>.yaml`) or by file path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    candidate = scenarios_dir() / f"{name_or_path}.yaml"
    if candidate.is_file():
        return candidate
    raise CommandError(
        f"no scenario '{name_or_path}' (looked for {p} and {candidate}); available: {', '.join(available_scenarios())}"
    )


def load_scenario(name_or_path: str) -> Scenario:
    """Parse and check a scenario file; errors name the file and the key."""
    path = resolve_scenario_path(name_or_path)
    try:
        doc = yaml.load(path.read_text(), Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except yaml.YAMLError as exc:
        raise ConfigFileError(f"scenario file {path} is not valid YAML: {exc}") from exc
    if not isinstance(doc, Mapping) or not isinstance(doc.get("scenario"), Mapping):
        raise ConfigFileError(f"scenario file {path} needs a 'scenario:' section")
    meta = doc["scenario"]
    unknown_top = [k for k in doc if k != "scenario" and k not in NODES]
    if unknown_top:
        raise ConfigFileError(
            f"scenario file {path}: unknown section(s) {unknown_top}{did_you_mean(str(unknown_top[0]), NODES)}; "
            f"nodes are {list(NODES)}"
        )
    allowed_meta = {"description", "duration", "seed", "variants"}
    bad_meta = sorted(set(meta) - allowed_meta)
    if bad_meta:
        raise ConfigFileError(
            f"scenario file {path}: unknown key(s) {bad_meta} in 'scenario'; allowed {sorted(allowed_meta)}"
        )
    duration = meta.get("duration")
    if not isinstance(duration, (int, float)) or isinstance(duration, bool) or not 0 < duration <= 3600:
        raise ConfigFileError(f"scenario file {path}: 'scenario.duration' must be a number of seconds in (0, 3600]")
    seed = meta.get("seed", 1)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ConfigFileError(f"scenario file {path}: 'scenario.seed' must be a non-negative integer")
    sections: dict[str, dict[str, Any]] = {}
    for node in NODES:
        if node in doc:
            sec = doc[node]
            if not isinstance(sec, Mapping) or not isinstance(sec.get("ros__parameters"), Mapping):
                raise ConfigFileError(f"scenario file {path}: section '{node}' needs 'ros__parameters'")
            flat: dict[str, Any] = {}
            _flatten("", sec["ros__parameters"], flat)
            sections[node] = flat
    variants: dict[str, dict[str, dict[str, Any]]] = {}
    for vname, vdef in (meta.get("variants") or {}).items():
        if not _NAME.match(str(vname)):
            raise ConfigFileError(f"scenario file {path}: variant name {vname!r} must match {_NAME.pattern}")
        if not isinstance(vdef, Mapping):
            raise ConfigFileError(f"scenario file {path}: variant '{vname}' must map node names to overrides")
        per_node: dict[str, dict[str, Any]] = {}
        for node, ov in vdef.items():
            if node not in NODES or not isinstance(ov, Mapping):
                raise ConfigFileError(
                    f"scenario file {path}: variant '{vname}': '{node}' is not a node section"
                    f"{did_you_mean(str(node), NODES)}; nodes are {list(NODES)}"
                )
            flat = {}
            _flatten("", ov, flat)
            per_node[str(node)] = flat
        variants[str(vname)] = per_node
    scenario = Scenario(
        name=path.stem,
        path=path,
        description=str(meta.get("description", "")),
        duration=float(duration),
        seed=int(seed),
        sections=sections,
        variants=variants,
    )
    for variant in scenario.variant_names():  # a misspelt name in a section or variant fails here, by name
        for node in NODES:
            check_layers(node, scenario.layers(node, variant))
    return scenario


def _nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted names back to the nested layout of ROS 2 params files ('a.b' -> {a: {b: ...}})."""
    tree: dict[str, Any] = {}
    for name, value in flat.items():
        node = tree
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = list(value) if isinstance(value, tuple) else copy.deepcopy(value)
    return tree


def params_document(params: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """A ROS 2 params-file document (`node: ros__parameters: {...}`) for the nodes."""
    return {node: {"ros__parameters": _nest(values)} for node, values in params.items()}


class _QuotedStrings(yaml.SafeDumper):
    """Every string double-quoted: rcl's YAML reading types `nan`, `inf`, `yes`, `1e3` etc. by itself, so an
    unquoted string value such as a fault's `replacement: nan` would reach the node as a double."""


_QuotedStrings.add_representer(str, lambda d, v: d.represent_scalar("tag:yaml.org,2002:str", v, style='"'))


def write_params_file(params: Mapping[str, Mapping[str, Any]], path: Path) -> Path:
    """Write the nodes' parameters as one params file (string values quoted, see _QuotedStrings)."""
    path.write_text(yaml.dump(params_document(params), Dumper=_QuotedStrings, sort_keys=True))
    return path


def graph_params(
    scenario: Scenario, variant: str, mode: str, duration: float, overrides: Mapping[str, Mapping[str, Any]] | None
) -> dict[str, dict[str, Any]]:
    """Every node's parameters for a graph run: scenario layers + clock mode + the plant's stop time."""
    params = scenario.node_params(variant, overrides)
    for node in NODES:
        if "clock_mode" in params[node]:  # every node's clock setting has this one name
            params[node]["clock_mode"] = mode
    params["plant_sim"]["stop_time"] = float(duration)
    params["plant_sim"]["start_mode"] = "on_request"  # started once the recorder listens to every topic
    return params


def inprocess_params(
    scenario: Scenario, variant: str, duration: float | None, overrides: Mapping[str, Mapping[str, Any]] | None
) -> tuple[dict[str, dict[str, Any]], float]:
    """(every node's parameters, duration in s) of an in-process run: lockstep, the scenario's duration by default."""
    duration = scenario.duration if duration is None else float(duration)
    return graph_params(scenario, variant, "lockstep", duration, overrides), duration
