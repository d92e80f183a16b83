"""Node and parameter names typed by users: one check for `-p` items, params files and scenario sections.

ROS-free. Every place a user names node parameters goes through here, so a typo is an error with a
did-you-mean wherever it is made, never a silently ignored override:

- `-p` items: `NAME=VALUE` and the ROS spelling `NAME:=VALUE` are the same (`split_assignment`); the
  node-keyed form `NODE.PARAM=VALUE` of `eha run` refuses an unknown NODE (`parse_node_overrides`);
- parameter names of a known node are checked against its schema (`check_param_names`), the message
  saying where the name came from (the `-p` item, or the params file and its section);
- params files: every section key must address a known node or be an rcl wildcard (`check_section_keys`).
  rcl's rules are kept: a key without a leading `/` gets one, `/*` stands for one name token and `/**` for
  any number of them (`section_matches`, the regex rclpy and rclcpp build), so `/**`, `node`, `/node`,
  `/ns/node`, `/**/node` and `/*` are all valid; a file holding several nodes' sections is normal;
- ROS arguments of a node executable (`check_ros_args`): each `--params-file` as above, and the node prefix
  of `-p NODE:NAME:=VALUE`; `-p NAME=VALUE` (no `:`) gets the ROS spelling as the fix.

Errors are `UnknownNodeError` (a node name) and `UnknownParameterError` (a parameter name): both
`ParameterError`s, so the CLI exits 2 with one line and a node exits 2 naming it.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from eha_common.errors import (
    ConfigFileError,
    ParameterError,
    RosArgumentError,
    UnknownNodeError,
    UnknownParameterError,
)

#: The eha nodes (their default names; `config/<node>.yaml` holds each one's defaults).
EHA_NODES: tuple[str, ...] = ("plant_sim", "observer", "ftc_switch", "controller")

_WILDCARDS = ("*", "**")
_ROS_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

Origin = str | Callable[[str], str]


def did_you_mean(word: str, options: Iterable[str]) -> str:
    """` (did you mean 'x'?)` for the closest of `options` (difflib, as the schema's messages), else ``."""
    close = difflib.get_close_matches(str(word), list(options), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def split_assignment(item: str) -> tuple[str, str] | None:
    """`NAME=VALUE` or `NAME:=VALUE` -> (NAME, VALUE text); None when `item` has no `=`.

    The first `=` separates; a `:` right before it belongs to the ROS spelling `:=` (a ROS name never ends
    in `:`), so `a.b:=1` and `a.b=1` give the same pair. The value text may hold `=` itself.
    """
    name, sep, raw = item.partition("=")
    if not sep:
        return None
    if name.endswith(":"):
        name = name[:-1]
    return name.strip(), raw


def parse_value(text: str, where: str) -> Any:
    """A `-p` value as ROS reads it (YAML: `0.02` a double, `true` a bool, `[1, 2]` a list, else a string)."""
    from eha_common.schema import _Loader

    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except yaml.YAMLError as exc:
        raise ParameterError(f"{where}: value is not valid YAML: {exc}") from exc


class Overrides(dict[str, dict[str, Any]]):
    """Node-keyed parameter overrides `{node: {param: value}}` that remember where each value came from."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.origins: dict[tuple[str, str], str] = {}

    def put(self, node: str, name: str, value: Any, origin: str) -> None:
        self.setdefault(node, {})[name] = value
        self.origins[(node, name)] = origin

    def origin(self, node: str, name: str) -> str:
        return self.origins.get((node, name), f"override {node}.{name}")

    def __reduce__(self) -> Any:  # pickled into spawn workers with the origins
        return (_rebuild_overrides, (dict(self), dict(self.origins)))


def _rebuild_overrides(values: dict[str, dict[str, Any]], origins: dict[tuple[str, str], str]) -> Overrides:
    out = Overrides(values)
    out.origins.update(origins)
    return out


def check_node_name(node: str, nodes: Collection[str], where: str) -> None:
    """UnknownNodeError naming `where`, the known nodes and the closest one, unless `node` is one of `nodes`."""
    if node not in nodes:
        raise UnknownNodeError(
            f"{where}: unknown node '{node}'{did_you_mean(node, nodes)}; nodes: {', '.join(sorted(nodes))}"
        )


def parse_node_overrides(
    items: Iterable[str],
    nodes: Collection[str] | Mapping[str, Collection[str]] = EHA_NODES,
    option: str = "-p",
    into: Overrides | None = None,
) -> Overrides:
    """`NODE.PARAM=VALUE` / `NODE.PARAM:=VALUE` items -> Overrides; the value is YAML (as ROS reads `-p`).

    ParameterError naming the item when it has no `=`, no `NODE.` or no PARAM; UnknownNodeError (with the
    known nodes and a did-you-mean) when NODE is not one of `nodes`, e.g. `obsrver.detector.kappa=0.02`, or
    `detector.kappa=0.02` where the node name was left out: when `nodes` maps each node to its parameter
    names, that case names the node(s) that have the parameter (`did you mean 'observer.detector.kappa'?`).
    """
    out = Overrides() if into is None else into
    for item in items:
        where = f"{option} {item!r}"
        pair = split_assignment(item)
        full = pair[0] if pair else item
        node, dot, param = full.partition(".")
        if pair is None or not dot or not param or not node:
            raise ParameterError(
                f"{where} must look like NODE.PARAM=VALUE or NODE.PARAM:=VALUE (e.g. observer.detector.kappa=0.05)"
            )
        if node not in nodes and isinstance(nodes, Mapping):
            owners = [n for n, names in nodes.items() if full in names]
            if owners:
                raise UnknownNodeError(
                    f"{where}: unknown node '{node}' (did you mean '{owners[0]}.{full}'? the item starts with the "
                    f"node name); nodes: {', '.join(sorted(nodes))}"
                )
        check_node_name(node, nodes, where)
        out.put(node, param, parse_value(pair[1], where), where)
    return out


def parse_param_items(items: Iterable[str], option: str = "-p") -> dict[str, tuple[Any, str]]:
    """`NAME=VALUE` / `NAME:=VALUE` items of one node -> {NAME: (value, origin)}; ParameterError naming a bad item."""
    out: dict[str, tuple[Any, str]] = {}
    for item in items:
        where = f"{option} {item!r}"
        pair = split_assignment(item)
        if pair is None or not pair[0]:
            raise ParameterError(f"{where} must be NAME=VALUE or NAME:=VALUE (e.g. detector.kappa=0.05)")
        out[pair[0]] = (parse_value(pair[1], where), where)
    return out


def check_param_names(node: str, names: Iterable[str], known: Collection[str], origin: Origin) -> None:
    """UnknownParameterError for the first of `names` that `node` does not have (not in `known`).

    The message keeps the schema's wording (`unknown parameter 'x' for node 'n' (did you mean 'y'?)`) and
    starts with where the name came from: `origin` itself, or `origin(name)`.
    """
    for name in names:
        if name in known:
            continue
        where = origin(name) if callable(origin) else origin
        raise UnknownParameterError(
            f"{where}: unknown parameter '{name}' for node '{node}'{did_you_mean(name, known)}; "
            f"known: {', '.join(sorted(known))}"
        )


# ---- params files (rcl's section rules) -------------------------------------------------------------


def _fqn_key(key: str) -> str:
    return key if key.startswith("/") else "/" + key


def section_matches(key: str, node_fqn: str) -> bool:
    """Whether params-file section `key` applies to the node `node_fqn` (`/ns/name`), by rcl's rule.

    rclpy and rclcpp give a key without a leading `/` one, turn each `/*` into `(/\\w+)` (so `/**` becomes
    `(/\\w+)*`) and match the whole fully qualified node name against that regex.
    """
    pattern = _fqn_key(key).replace("/*", r"(/\w+)")  # unescaped, as rcl: a ROS name holds [A-Za-z0-9_/] only
    try:
        return re.fullmatch(pattern, node_fqn) is not None
    except re.error:  # not a name rcl could match either (e.g. '/***')
        return False


def section_node(key: str) -> str | None:
    """The node name a section key addresses (its last token), or None for a wildcard (`/**`, `/*`, `/ns/*`)."""
    last = _fqn_key(key).rstrip("/").rsplit("/", 1)[-1]
    return None if last in _WILDCARDS else last


def check_section_keys(doc: Mapping[Any, Any], path: str | Path, nodes: Collection[str] = EHA_NODES) -> None:
    """UnknownNodeError for a section of params file `path` whose key addresses no node of `nodes`.

    Wildcard keys (`/**`, `/*`, `/ns/*`) address every node; `obsrver`, `/obsrver`, `/ns/obsrver` and
    `/**/obsrver` address a node that does not exist, which rcl would silently skip.
    """
    for raw in doc:
        key = str(raw)
        name = section_node(key)
        if name is None or name in nodes:
            continue
        hint = did_you_mean(name, nodes)
        if not hint and not _ROS_NAME.match(name):
            hint = " (a node name is letters, digits and '_'; wildcards are '/*' and '/**')"
        raise UnknownNodeError(
            f"parameter file {path}: section '{key}' names no known node{hint}; nodes: {', '.join(sorted(nodes))}"
        )


def read_params_document(path: str | Path) -> dict[Any, Any]:
    """The YAML document of a ROS 2 params file, checked for the `node: ros__parameters:` layout.

    ConfigFileError with the path and the reason (unreadable, not YAML, not that layout).
    """
    from eha_common.schema import _Loader

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigFileError(f"cannot read parameter file {p}: {exc.strerror}") from exc
    try:
        doc = yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except yaml.YAMLError as exc:
        raise ConfigFileError(f"parameter file {p} is not valid YAML: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigFileError(f"parameter file {p} must map node names to 'ros__parameters'")
    for key, section in doc.items():
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise ConfigFileError(f"parameter file {p}: section '{key}' must hold a 'ros__parameters' mapping")
    return doc


def params_file_overrides(
    path: str | Path, nodes: Collection[str] = EHA_NODES, into: Overrides | None = None
) -> Overrides:
    """Every node's parameters from params file `path`, by rcl's section rules (a node at the root: `/**`,
    `/*`, `node`, `/node`, `/**/node`), later sections overriding earlier ones, each value remembering its
    file and section. UnknownNodeError (did-you-mean) for a section that addresses no node of `nodes`."""
    from eha_common.schema import _flatten

    out = Overrides() if into is None else into
    doc = read_params_document(path)
    check_section_keys(doc, path, nodes)
    for raw, section in doc.items():
        key = str(raw)
        flat: dict[str, Any] = {}
        _flatten("", section["ros__parameters"], flat)
        for node in nodes:
            if section_matches(key, f"/{node}"):
                for name, value in flat.items():
                    out.put(node, name, value, f"parameter file {path}, section '{key}'")
    return out


# ---- a node executable's ROS arguments ---------------------------------------------------------------


def _ros_arg_values(argv: Sequence[str], flags: Collection[str]) -> list[str]:
    """Values of `flags` (e.g. `-p`, `--param`) inside the `--ros-args` part(s) of `argv`."""
    out: list[str] = []
    inside = False
    args = list(argv)
    i = 0
    while i < len(args):
        arg = args[i]
        if arg == "--ros-args":
            inside = True
        elif arg == "--":
            inside = False
        elif inside and arg in flags and i + 1 < len(args):
            out.append(args[i + 1])
            i += 1
        i += 1
    return out


def node_names_of_args(argv: Sequence[str], nodes: Collection[str] = EHA_NODES) -> tuple[str, ...]:
    """`nodes` plus every name given by a node-name remap (`-r __node:=NAME`, `-r old:__node:=NAME`)."""
    extra = []
    for rule in _ros_arg_values(argv, ("-r", "--remap")):
        lhs, sep, rhs = rule.partition(":=")
        if sep and (lhs in ("__node", "__name") or lhs.endswith((":__node", ":__name"))):
            extra.append(rhs)
    return tuple(nodes) + tuple(n for n in extra if n not in nodes)


def check_ros_args(argv: Sequence[str], nodes: Collection[str] = EHA_NODES) -> None:
    """Check a node executable's ROS arguments before rcl reads them (rcl would skip a typo silently).

    Every `--params-file` (`read_params_document` + `check_section_keys`); every `-p`/`--param`: the ROS
    form is `NAME:=VALUE` or `NODE:NAME:=VALUE` (NODE must be a known node); `NAME=VALUE` is refused with
    the ROS spelling as the fix (rcl cannot parse it). Raises ConfigFileError (UnknownNodeError,
    RosArgumentError: both also ParameterErrors) naming the file, section or item.
    """
    known = node_names_of_args(argv, nodes)
    for path in _ros_arg_values(argv, ("--params-file",)):
        check_section_keys(read_params_document(path), path, known)
    for rule in _ros_arg_values(argv, ("-p", "--param")):
        lhs, sep, _ = rule.partition(":=")
        if not sep:
            pair = split_assignment(rule)
            fix = f" (ROS arguments take ':=': -p {pair[0]}:={pair[1]})" if pair else ""
            raise RosArgumentError(f"-p {rule!r} must be NAME:=VALUE or NODE:NAME:=VALUE{fix}")
        node, colon, _name = lhs.rpartition(":")
        target = section_node(node) if colon else None
        if target is not None:
            check_node_name(target, known, f"-p {rule!r}")
