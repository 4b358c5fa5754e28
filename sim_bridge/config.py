"""Loading and validation of the YAML files in ``config/``.

Every file is a ROS 2 parameter file (``ros__parameters`` style) so the same
file can be handed to a node with ``--ros-args --params-file``. Each file keeps
its parameters under one top-level name (``robot``, ``actuators``, ``sensors``,
``plant``, ``scenario``): a node that receives several files finds each under
its own prefix, and :func:`section_from_parameters` rebuilds the nested dict.

Validation happens here, once, for files and for ROS parameters alike. A bad
value raises :class:`ConfigError` whose message names the source (file or
node), the dotted field and what is allowed, e.g.::

    config/robot.yaml: robot.links.link_3.mass: must be > 0, got -2.54

Unknown fields are errors too (a misspelt key must not be silently ignored).
"""
from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import yaml

#: Repository's ``config/`` directory (the project is installed editable).
CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"


class ConfigError(ValueError):
    """A configuration value is missing or invalid; the message names source and field."""


def load_section(path: str | Path, section: str) -> "Fields":
    """Read ``path`` (a ROS parameter file) and return its ``section`` as :class:`Fields`.

    The parameters may sit under any node key (``/**`` or a node name); the
    first key that holds ``ros__parameters.<section>`` is used.
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read file ({exc.strerror})") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML: {exc}") from None
    if not isinstance(doc, dict) or not doc:
        raise ConfigError(f"{source}: expected a ROS parameter file "
                          f"('<node or /**>: ros__parameters: {section}: ...')")
    for node_key, body in doc.items():
        if isinstance(body, dict) and isinstance(body.get("ros__parameters"), dict):
            params = body["ros__parameters"]
            if section in params:
                _check_ros_arrays(params[section], source, section)
                return Fields(params[section], source, section)
    raise ConfigError(f"{source}: no '{section}' section under any "
                      f"'<node>: ros__parameters:' key")


def _check_ros_arrays(value: Any, source: str, field: str) -> None:
    """rcl's YAML parser rejects arrays that mix ints and floats: catch it here with a name."""
    if isinstance(value, dict):
        for k, v in value.items():
            _check_ros_arrays(v, source, f"{field}.{k}")
    elif isinstance(value, list):
        kinds = {type(v) for v in value}
        if int in kinds and float in kinds:
            raise ConfigError(f"{source}: {field}: mixes integers and floats; ROS parameter "
                              f"arrays must be all floats (write 1.0, not 1)")
        if any(isinstance(v, (list, dict)) for v in value):
            raise ConfigError(f"{source}: {field}: nested lists are not ROS parameters; "
                              f"use a flat list or a mapping")


def section_from_parameters(params: dict[str, Any], section: str, source: str) -> "Fields":
    """Rebuild a nested section from a node's flat ROS parameters (``robot.links.link_1.mass``)."""
    nested: dict[str, Any] = {}
    prefix = section + "."
    for name, value in params.items():
        if not name.startswith(prefix):
            continue
        node = nested
        *parents, leaf = name[len(prefix):].split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = list(value) if isinstance(value, (list, tuple, np.ndarray)) else value
    if not nested:
        raise ConfigError(f"{source}: no '{section}.*' parameters (pass its file with "
                          f"--ros-args --params-file)")
    return Fields(nested, source, section)


class Fields:
    """Typed, named access to one mapping of a config file.

    Each accessor validates and records the key as used; :meth:`done` then
    rejects any key that was never read (with a "did you mean" hint).
    """

    def __init__(self, data: Any, source: str, path: str):
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: {path}: expected a mapping, got {_show(data)}")
        self._data = data
        self.source = source
        self.path = path
        self._used: set[str] = set()

    # -- helpers -------------------------------------------------------------
    def _where(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, problem: str) -> ConfigError:
        return ConfigError(f"{self.source}: {self._where(key)}: {problem}")

    def has(self, key: str) -> bool:
        return key in self._data

    def keys(self) -> list[str]:
        return list(self._data)

    def _get(self, key: str, default: Any):
        self._used.add(key)
        if key not in self._data or self._data[key] is None:
            if default is _REQUIRED:
                raise self.error(key, "missing (required)")
            return default
        return self._data[key]

    # -- accessors -----------------------------------------------------------
    def sub(self, key: str) -> "Fields":
        return Fields(self._get(key, _REQUIRED), self.source, self._where(key))

    def subs(self, key: str) -> dict[str, "Fields"]:
        """A mapping of named entries (``links: {link_1: {...}, ...}``), in file order."""
        group = self.sub(key)
        out = {name: group.sub(name) for name in group.keys()}
        return out

    def number(self, key: str, default: Any = None, *, gt: float | None = None,
               ge: float | None = None, le: float | None = None, lt: float | None = None) -> float:
        value = self._get(key, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            hint = ""
            if isinstance(value, str) and _looks_numeric(value):
                hint = " (YAML reads it as text: write the exponent with a sign, e.g. 1.0e+4)"
            raise self.error(key, f"must be a number, got {_show(value)}{hint}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value}")
        _check_range(self, key, value, gt, ge, le, lt)
        return value

    def integer(self, key: str, default: Any = None, *, ge: int | None = None) -> int:
        value = self._get(key, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, got {_show(value)}")
        if ge is not None and value < ge:
            raise self.error(key, f"must be >= {ge}, got {value}")
        return value

    def flag(self, key: str, default: Any = None) -> bool:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {_show(value)}")
        return value

    def text(self, key: str, default: Any = None, *, choices: Iterable[str] | None = None) -> str:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {_show(value)}")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {sorted(choices)}, got '{value}'")
        return value

    def items(self, key: str) -> list:
        """A non-empty list of values of any type; the caller checks each (:meth:`error`)."""
        value = self._get(key, _REQUIRED)
        if not isinstance(value, list) or not value:
            raise self.error(key, f"must be a non-empty list, got {_show(value)}")
        return list(value)

    def vector(self, key: str, size: int | None = None, default: Any = None, *,
               gt: float | None = None, ge: float | None = None, le: float | None = None,
               unit: bool = False) -> np.ndarray:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, (list, tuple, np.ndarray)):
            raise self.error(key, f"must be a list of numbers, got {_show(value)}")
        if size is not None and len(value) != size:
            raise self.error(key, f"must have {size} elements, got {len(value)}")
        if any(isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) for v in value):
            raise self.error(key, f"must contain only numbers, got {list(value)}")
        arr = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise self.error(key, f"must be finite, got {list(value)}")
        for v in arr:
            _check_range(self, key, float(v), gt, ge, le, None)
        if unit:
            norm = np.linalg.norm(arr)
            if norm < 1e-9:
                raise self.error(key, "must be a non-zero direction")
            arr = arr / norm
        return arr

    def done(self) -> None:
        """Reject keys that no accessor read (typos, stale fields)."""
        for key in self._data:
            if key not in self._used:
                hint = difflib.get_close_matches(key, sorted(self._used), n=1)
                extra = f" (did you mean '{hint[0]}'?)" if hint else ""
                raise self.error(key, f"unknown field{extra}")


_REQUIRED = object()


def _check_range(f: Fields, key: str, value: float, gt, ge, le, lt) -> None:
    if gt is not None and not value > gt:
        raise f.error(key, f"must be > {gt:g}, got {value:g}")
    if ge is not None and not value >= ge:
        raise f.error(key, f"must be >= {ge:g}, got {value:g}")
    if le is not None and not value <= le:
        raise f.error(key, f"must be <= {le:g}, got {value:g}")
    if lt is not None and not value < lt:
        raise f.error(key, f"must be < {lt:g}, got {value:g}")


def _looks_numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _show(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"
