"""rclpy glue for `ParamSchema`: declare descriptors, reject unknown overrides, validate every set."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from eha_common.errors import ParameterError, UnknownParameterError
from eha_common.schema import ParamSchema, ParamSpec, _suggest

_TYPES = {
    "double": Parameter.Type.DOUBLE,
    "integer": Parameter.Type.INTEGER,
    "bool": Parameter.Type.BOOL,
    "string": Parameter.Type.STRING,
    "double_array": Parameter.Type.DOUBLE_ARRAY,
    "string_array": Parameter.Type.STRING_ARRAY,
}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """ParameterDescriptor with description, unit, allowed values and range of a spec."""
    d = ParameterDescriptor(
        name=spec.name,
        type=_TYPES[spec.type].value,  # Parameter.Type is a plain Enum in Jazzy: int() fails
        description=f"{spec.description}" + (f" [{spec.unit}]" if spec.unit else ""),
        additional_constraints=f"allowed: {spec.allowed()}",
        read_only=spec.read_only,
    )
    if spec.min is not None and spec.max is not None:
        if spec.type == "double":
            d.floating_point_range = [FloatingPointRange(from_value=spec.min, to_value=spec.max, step=0.0)]
        elif spec.type == "integer":
            d.integer_range = [IntegerRange(from_value=int(spec.min), to_value=int(spec.max), step=1)]
    return d


def _plain(value: Any) -> Any:
    # rclpy hands arrays back as array.array / list; the schema wants plain sequences.
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


class NodeParameters:
    """Declares a node's schema, validates it at start-up and on every set.

    Parameters
    ----------
    node : rclpy Node (created with default `allow_undeclared_parameters=False`)
    schema : the node's ParamSchema
    defaults : validated defaults (from `config/<node>.yaml`)
    check : optional cross-parameter check, called with the full candidate mapping; raises ParameterError
    on_change : optional callback with the full mapping after a successful runtime set

    Raises ParameterError (naming the parameter) when an override from --params-file or -p is unknown,
    of the wrong type or out of range.
    """

    def __init__(
        self,
        node: Node,
        schema: ParamSchema,
        defaults: Mapping[str, Any],
        check: Callable[[Mapping[str, Any]], None] | None = None,
        on_change: Callable[[Mapping[str, Any]], None] | None = None,
    ) -> None:
        self._node = node
        self._schema = schema
        self._check = check
        self._on_change = on_change
        # rclpy keeps --params-file / -p values here until a parameter of that name is declared;
        # anything left over that the schema does not know is a typo and must not pass silently.
        overrides = getattr(node, "_parameter_overrides", {})
        for name in overrides:
            if name not in schema and name != "use_sim_time":
                raise UnknownParameterError(
                    f"unknown parameter '{name}' given to node '{node.get_name()}'"
                    f"{_suggest(name, schema.specs)}; known: {', '.join(sorted(s.name for s in schema))}"
                )
        for name, value in overrides.items():
            if name in schema:
                schema.validate_one(name, _plain(value.value))
        values: dict[str, Any] = {}
        for spec in schema:
            default = defaults[spec.name]
            if isinstance(default, tuple):
                default = list(default)
            try:
                p = node.declare_parameter(spec.name, default, descriptor(spec))
            except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
                raise ParameterError(f"parameter '{spec.name}': {exc}; allowed: {spec.allowed()}") from exc
            values[spec.name] = _plain(p.value)
        self.values: dict[str, Any] = schema.validate(values)
        if check is not None:
            check(self.values)
        node.add_on_set_parameters_callback(self._validate_set)
        node.add_post_set_parameters_callback(self._after_set)

    def _validate_set(self, params: list[Parameter]) -> SetParametersResult:
        candidate = dict(self.values)
        try:
            for p in params:
                if p.name == "use_sim_time":
                    continue
                candidate[p.name] = self._schema.validate_one(p.name, _plain(p.value))
            if self._check is not None:
                self._check(candidate)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_set(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name in self._schema:
                self.values[p.name] = self._schema.validate_one(p.name, _plain(p.value))
        if self._on_change is not None:
            self._on_change(self.values)
