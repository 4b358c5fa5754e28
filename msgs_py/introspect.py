"""Generic message introspection: type lookup, message -> plain data, field paths.

Used by the tools (``echo``, ``replay``, the analysis) for messages whose type
is only known at run time (``"geometry_msgs/msg/PointStamped"``).
"""
from __future__ import annotations

import importlib
from typing import Any

import numpy as np


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type`` (or ``pkg/Type``); ValueError if unknown."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or parts[1] != "msg":
        raise ValueError(f"not a message type name: '{type_name}'")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError):
        raise ValueError(f"unknown message type '{type_name}'") from None


def to_data(value: Any) -> Any:
    """A message as nested dicts/lists of plain Python values, fields in declaration order."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: to_data(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple)):
        return [to_data(v) for v in value]
    if isinstance(value, np.ndarray) or type(value).__name__ == "array":
        return [v.item() if hasattr(v, "item") else v for v in value]
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    return value


def get_field(msg: Any, path: str) -> Any:
    """``msg.a.b[2]``-style access with ``path = "a.b.2"``; KeyError naming the bad part."""
    value = msg
    for part in path.split("."):
        if part.isdigit() and isinstance(value, (list, tuple, np.ndarray)) or (
                part.isdigit() and type(value).__name__ == "array"):
            index = int(part)
            if index >= len(value):
                raise KeyError(f"field '{path}': index {index} out of range ({len(value)})")
            value = value[index]
        elif hasattr(value, "get_fields_and_field_types") and part in \
                value.get_fields_and_field_types():
            value = getattr(value, part)
        else:
            raise KeyError(f"field '{path}': no '{part}' in {type(value).__name__}")
    return value


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested plain data -> ``{"header.stamp.sec": 1, "position.0": 0.1, ...}`` (CSV columns)."""
    out: dict[str, Any] = {}
    if isinstance(data, dict):
        for k, v in data.items():
            out.update(flatten(v, f"{prefix}{k}."))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out.update(flatten(v, f"{prefix}{i}."))
    else:
        out[prefix[:-1]] = data
    return out
