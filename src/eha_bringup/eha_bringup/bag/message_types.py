"""Message types by name (`pkg/msg/Type`), without rosidl_runtime_py (not in these wheels)."""

from __future__ import annotations

import importlib
from typing import Any

from eha_bringup.errors import CommandError


def message_class(type_name: str) -> Any:
    """The rosidl Python class of `type_name` ('sensor_msgs/msg/JointState'); CommandError if unknown."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise CommandError(f"message type '{type_name}' is not of the form 'package/msg/Type'")
    try:
        module = importlib.import_module(f"{parts[0]}.msg")
        return getattr(module, parts[2])
    except (ImportError, AttributeError) as exc:
        raise CommandError(f"message type '{type_name}' is not installed ({exc})") from exc


def message_to_plain(msg: Any) -> Any:
    """A message as nested dicts / lists / scalars in field order (for YAML output).

    Single bytes (DiagnosticStatus.level, 'byte' fields) become ints; byte arrays lists of ints.
    """
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: message_to_plain(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, bytes):
        return msg[0] if len(msg) == 1 else list(msg)
    if isinstance(msg, (list, tuple)):
        return [message_to_plain(v) for v in msg]
    if hasattr(msg, "tolist"):  # array.array and numpy arrays of numeric sequences
        return msg.tolist()
    return msg
