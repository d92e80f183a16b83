"""Parameter schema shared by every eha node: names, types, ranges, descriptions.

ROS-free. A node's schema validates a complete set of values (from `config/<node>.yaml` plus
overrides) and single runtime changes; the ROS layer (`eha_common.ros_params`) turns each
`ParamSpec` into a `ParameterDescriptor`. Defaults are not stored here: they live in `config/`.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from eha_common.errors import ConfigFileError, MissingParameterError, ParameterError, UnknownParameterError
from eha_common.param_names import EHA_NODES, check_section_keys, read_params_document, section_matches, section_node

# libyaml's parser where PyYAML was built with it (the PyPI wheels are): the same documents, several times faster
# to read than the pure-Python one, which took ~20 ms of every in-process run's set-up for the six config files.
_SafeLoaderBase: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Loader(_SafeLoaderBase):  # type: ignore[valid-type,misc]
    """SafeLoader that reads `1.5e9` as a float (YAML 1.2 / rcl), not as a string (YAML 1.1)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)

ParamType = Literal["double", "integer", "bool", "string", "double_array", "string_array"]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its type, inclusive range (numbers) or choices (strings), unit and meaning."""

    name: str
    type: ParamType
    description: str
    unit: str = ""
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False

    def allowed(self) -> str:
        """Human-readable statement of the allowed values."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.type in ("double", "integer", "double_array"):
            lo = "-inf" if self.min is None else f"{self.min:g}"
            hi = "inf" if self.max is None else f"{self.max:g}"
            what = "each element" if self.type == "double_array" else "a value"
            return f"{what} in [{lo}, {hi}]" + (f" {self.unit}" if self.unit else "")
        return f"a {self.type}"

    def _check_range(self, x: float) -> None:
        if not math.isfinite(x):
            raise ParameterError(f"parameter '{self.name}' = {x!r} is not finite; allowed: {self.allowed()}")
        if (self.min is not None and x < self.min) or (self.max is not None and x > self.max):
            raise ParameterError(f"parameter '{self.name}' = {x!r} is out of range; allowed: {self.allowed()}")

    def coerce(self, value: Any) -> Any:
        """Return `value` converted to this parameter's type, or raise `ParameterError` naming it."""
        bad = ParameterError(
            f"parameter '{self.name}' has the wrong type ({type(value).__name__} {value!r}); "
            f"expected {self.type}, {self.allowed()}"
        )
        if self.type == "double":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise bad
            x = float(value)
            self._check_range(x)
            return x
        if self.type == "integer":
            if isinstance(value, bool) or not isinstance(value, int):
                if isinstance(value, float) and value.is_integer():
                    value = int(value)
                else:
                    raise bad
            self._check_range(float(value))
            return int(value)
        if self.type == "bool":
            if not isinstance(value, bool):
                raise bad
            return value
        if self.type == "string":
            if not isinstance(value, str):
                raise bad
            if self.choices and value not in self.choices:
                raise ParameterError(f"parameter '{self.name}' = {value!r} is not allowed; allowed: {self.allowed()}")
            return value
        if self.type == "double_array":
            if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
                raise bad
            out = []
            for v in value:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise bad
                self._check_range(float(v))
                out.append(float(v))
            return tuple(out)
        if self.type == "string_array":
            if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
                raise bad
            items = tuple(value)
            if not all(isinstance(v, str) for v in items):
                raise bad
            if self.choices:
                for v in items:
                    if v not in self.choices:
                        raise ParameterError(
                            f"parameter '{self.name}' element {v!r} is not allowed; allowed: {self.allowed()}"
                        )
            return items
        raise bad  # pragma: no cover - ParamType is closed


class ParamSchema:
    """The parameter set of one node."""

    def __init__(self, node_name: str, specs: Iterable[ParamSpec]) -> None:
        self.node_name = node_name
        self.specs: dict[str, ParamSpec] = {}
        for spec in specs:
            if spec.name in self.specs:
                raise ValueError(f"duplicate parameter spec '{spec.name}' in schema of '{node_name}'")
            self.specs[spec.name] = spec

    def __contains__(self, name: object) -> bool:
        return name in self.specs

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self.specs.values())

    def validate_one(self, name: str, value: Any) -> Any:
        """Validate a single value (runtime parameter set)."""
        spec = self.specs.get(name)
        if spec is None:
            raise UnknownParameterError(
                f"unknown parameter '{name}' for node '{self.node_name}'; known: {', '.join(sorted(self.specs))}"
            )
        return spec.coerce(value)

    def validate(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """Validate a complete parameter set: every name known, every spec given a valid value."""
        for name in values:
            if name not in self.specs:
                raise UnknownParameterError(
                    f"unknown parameter '{name}' for node '{self.node_name}'"
                    f"{_suggest(name, self.specs)}; known: {', '.join(sorted(self.specs))}"
                )
        missing = [n for n in self.specs if n not in values]
        if missing:
            raise MissingParameterError(f"node '{self.node_name}' is missing parameter(s): {', '.join(missing)}")
        return {name: self.specs[name].coerce(values[name]) for name in self.specs}


def _suggest(name: str, specs: Mapping[str, ParamSpec]) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(specs), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _flatten(prefix: str, tree: Mapping[str, Any], out: dict[str, Any]) -> None:
    # ROS params files nest dotted names (a: {b: 1} is parameter 'a.b').
    for key, value in tree.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            _flatten(name, value, out)
        else:
            out[name] = value


def load_params_file(
    path: str | os.PathLike[str], node_name: str, nodes: Collection[str] | None = None
) -> dict[str, Any]:
    """Read the parameters of `node_name` from a ROS 2 params file.

    Sections that apply, in file order (later sections override earlier ones): those rcl applies to the
    node `/<node_name>` (`/**`, `/*`, `<node_name>`, `/<node_name>`, `/**/<node_name>`), and, as this reader
    knows no namespace, any `/ns/<node_name>`. Every section must address a known node (`nodes`, default
    the eha nodes and `node_name`) or be a wildcard: a section such as `obsrver:` is an `UnknownNodeError`
    with a did-you-mean (eha_common.param_names), not a silently skipped block. Raises `ConfigFileError` with
    the path and the reason when the file is missing, is not YAML, or lacks `ros__parameters`.
    """
    p = Path(path)
    doc = read_params_document(p)
    known = tuple(EHA_NODES if nodes is None else nodes)
    check_section_keys(doc, p, known if node_name in known else (*known, node_name))
    out: dict[str, Any] = {}
    for raw_key, section in doc.items():
        key = str(raw_key)
        if not (section_matches(key, f"/{node_name}") or section_node(key) == node_name):
            continue
        _flatten("", section["ros__parameters"], out)
    return out


def config_dir() -> Path:
    """Directory of the default parameter files.

    Order: `$EHA_CONFIG_DIR`; the source tree's top-level `config/` (editable installs, tests);
    the installed `share/eha_common/config` (colcon / ros2 run layout).
    """
    env = os.environ.get("EHA_CONFIG_DIR")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        candidate = parent / "config"
        if (candidate / "plant_sim.yaml").is_file() and (parent / "src").is_dir():
            return candidate
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("eha_common")) / "config"
    except (ImportError, LookupError) as exc:  # PackageNotFoundError subclasses LookupError
        raise ConfigFileError("cannot locate the eha config directory; set EHA_CONFIG_DIR") from exc


def default_params(node_name: str, file_name: str | None = None) -> dict[str, Any]:
    """The defaults of `node_name` from `config/<file_name or node_name>.yaml`."""
    return load_params_file(config_dir() / f"{file_name or node_name}.yaml", node_name)
