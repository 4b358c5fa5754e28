"""Loading and validation of the YAML files in ``config/``.

Every file is a ROS 2 parameter file (``ros__parameters`` style) so the same
file can be handed to a node with ``--ros-args --params-file``. Each file keeps
its parameters under one top-level name (``robot``, ``actuators``, ``sensors``,
``plant``, ``scenario``): a node that receives several files finds each under
its own prefix, and :func:`section_from_parameters` rebuilds the nested dict.

Validation happens here, once, for files and for ROS parameters alike. A bad
value is reported in a line that names the source (file or node), the dotted
field and what is allowed, e.g.::

    config/robot.yaml: robot.links.link_3.mass: must be > 0, got -2.54

Every error of a section is reported at once: a loader reads the whole
section, each bad or missing value is recorded and read as a placeholder, and
:meth:`Fields.done` on the section raises one :class:`ConfigError` with every
line, unknown fields first (a misspelt key must not be silently ignored, and
is the likelier cause of a "missing" one), then the missing and invalid ones
in the order read. A placeholder is NaN for a number (each element of a
vector), so a check across fields, written as a comparison, is false on it and
one bad value gives one line; a missing mapping is read as an empty one whose
fields are not reported again.
"""
from __future__ import annotations

import difflib
import math
import operator
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np
import yaml

#: Repository's ``config/`` directory (the project is installed editable).
CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"


class ConfigError(ValueError):
    """Configuration values are missing or invalid: one line per problem, each naming its
    source and field; ``unknown`` (the unknown fields' lines) come first."""

    def __init__(self, *problems: str, unknown: Sequence[str] = ()):
        self.unknown = tuple(unknown)
        self.problems = tuple(problems)
        super().__init__("\n".join(self.lines))

    @property
    def lines(self) -> tuple[str, ...]:
        return self.unknown + self.problems

    @staticmethod
    def combine(errors: Iterable["ConfigError"]) -> "ConfigError":
        """One error holding the lines of ``errors`` (several files), unknown fields first."""
        errors = list(errors)
        return ConfigError(*[p for e in errors for p in e.problems],
                           unknown=[u for e in errors for u in e.unknown])


class MissingSection(ConfigError):
    """A node was given no parameters of a section it has no default file for."""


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
                fields = Fields(params[section], source, section)
                for problem in _ros_array_problems(params[section], section):
                    fields.report.problems.append(f"{source}: {problem}")
                return fields
    raise ConfigError(f"{source}: no '{section}' section under any "
                      f"'<node>: ros__parameters:' key")


def _ros_array_problems(value: Any, field: str) -> Iterator[str]:
    """rcl's YAML parser rejects arrays that mix ints and floats: say so with a name."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _ros_array_problems(v, f"{field}.{k}")
    elif isinstance(value, list):
        kinds = {type(v) for v in value}
        if int in kinds and float in kinds:
            yield (f"{field}: mixes integers and floats; ROS parameter arrays must be all "
                   f"floats (write 1.0, not 1)")
        if any(isinstance(v, (list, dict)) for v in value):
            yield (f"{field}: nested lists are not ROS parameters; use a flat list or a "
                   f"mapping")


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


class Report:
    """The problems found in one section and its mappings, raised together by the section's
    :meth:`Fields.done`."""

    def __init__(self):
        self.unknown: list[str] = []
        self.problems: list[str] = []

    def error(self) -> ConfigError | None:
        """Every problem recorded, or None."""
        if not (self.problems or self.unknown):
            return None
        return ConfigError(*self.problems, unknown=self.unknown)


class Fields:
    """Typed, named access to one mapping of a config file.

    Each accessor validates and records the key as used; a bad or missing
    value is recorded in the section's :class:`Report` and read as a
    placeholder (the module docstring says which). :meth:`done` records every
    key that was never read (with a "did you mean" hint); on the section itself
    (a Fields made without ``parent``) it then raises every problem recorded.
    A *quiet* mapping (missing, or whose ``variant`` is bad: its other fields
    cannot be judged) reads placeholders and records nothing.
    """

    def __init__(self, data: Any, source: str, path: str, parent: "Fields | None" = None,
                 quiet: bool = False):
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: {path}: expected a mapping, got {_show(data)}")
        self._data = data
        self.source = source
        self.path = path
        self.report = parent.report if parent is not None else Report()
        self._is_section = parent is None
        self._quiet = quiet
        self._used: set[str] = set()

    # -- helpers -------------------------------------------------------------
    def _where(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def _line(self, key: str, problem: str) -> str:
        return f"{self.source}: {self._where(key)}: {problem}"

    def fail(self, key: str, problem: str) -> None:
        """Record a problem of ``key`` (a check across fields, made by a loader)."""
        if not self._quiet:
            self.report.problems.append(self._line(key, problem))

    def error(self, key: str, problem: str) -> ConfigError:
        """The error to raise at once for ``key``: every problem recorded so far and this one
        (:meth:`fail` records and goes on; prefer it)."""
        self.fail(key, problem)
        return self.report.error() or ConfigError(self._line(key, problem))

    def _bad(self, key: str, problem: str, placeholder: Any) -> Any:
        self.fail(key, problem)
        return placeholder

    def has(self, key: str) -> bool:
        return key in self._data

    def keys(self) -> list[str]:
        return list(self._data)

    def _get(self, key: str, default: Any):
        """The raw value; the default if absent; :data:`_MISSING` (recorded) if required."""
        self._used.add(key)
        if key not in self._data or self._data[key] is None:
            if default is _REQUIRED:
                return self._bad(key, "missing (required)", _MISSING)
            return default
        return self._data[key]

    # -- accessors -----------------------------------------------------------
    def sub(self, key: str) -> "Fields":
        value = self._get(key, _REQUIRED)
        if value is _MISSING or not isinstance(value, dict):
            if value is not _MISSING:
                self.fail(key, f"expected a mapping, got {_show(value)}")
            return Fields({}, self.source, self._where(key), self, quiet=True)
        return Fields(value, self.source, self._where(key), self, self._quiet)

    def subs(self, key: str) -> dict[str, "Fields"]:
        """A mapping of named entries (``links: {link_1: {...}, ...}``), in file order."""
        group = self.sub(key)
        return {name: group.sub(name) for name in group.keys()}

    def number(self, key: str, default: Any = None, *, gt: float | None = None,
               ge: float | None = None, le: float | None = None, lt: float | None = None) -> float:
        value = self._get(key, _REQUIRED if default is None else default)
        if value is _MISSING:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            hint = ""
            if isinstance(value, str) and _looks_numeric(value):
                hint = " (YAML reads it as text: write the exponent with a sign, e.g. 1.0e+4)"
            return self._bad(key, f"must be a number, got {_show(value)}{hint}", math.nan)
        value = float(value)
        if not math.isfinite(value):
            return self._bad(key, f"must be finite, got {value}", math.nan)
        problem = _range_problem(value, gt, ge, le, lt)
        return self._bad(key, problem, math.nan) if problem else value

    def integer(self, key: str, default: Any = None, *, ge: int | None = None) -> int:
        value = self._get(key, _REQUIRED if default is None else default)
        placeholder = default if isinstance(default, int) else (0 if ge is None else ge)
        if value is _MISSING:
            return placeholder
        if isinstance(value, bool) or not isinstance(value, int):
            return self._bad(key, f"must be an integer, got {_show(value)}", placeholder)
        if ge is not None and value < ge:
            return self._bad(key, f"must be >= {ge}, got {value}", placeholder)
        return value

    def flag(self, key: str, default: Any = None) -> bool:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, bool):
            if value is not _MISSING:
                self.fail(key, f"must be true or false, got {_show(value)}")
            return default if isinstance(default, bool) else False
        return value

    def text(self, key: str, default: Any = None, *, choices: Iterable[str] | None = None) -> str:
        value = self._get(key, _REQUIRED if default is None else default)
        placeholder = default if isinstance(default, str) else ""
        if value is _MISSING:
            return placeholder
        if not isinstance(value, str):
            return self._bad(key, f"must be a string, got {_show(value)}", placeholder)
        if choices is not None and value not in choices:
            return self._bad(key, f"must be one of {sorted(choices)}, got '{value}'",
                             placeholder)
        return value

    def variant(self, key: str, choices: Sequence[str]) -> str:
        """The field that says which other fields the mapping has (a shape's ``type`` ...).
        If it is bad, the others cannot be judged: the mapping turns quiet and the first
        choice is returned."""
        value = self.text(key, choices=choices)
        if value not in choices:
            self._quiet = True
            return choices[0]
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
        if value is _MISSING:
            return np.full(size or 0, math.nan)
        problem = _vector_problem(value, size, gt, ge, le)
        if problem:
            return self._bad(key, problem, np.full(size or _length(value), math.nan))
        arr = np.asarray(value, dtype=float)
        if unit:
            norm = np.linalg.norm(arr)
            if norm < 1e-9:
                return self._bad(key, "must be a non-zero direction", np.full(arr.shape, math.nan))
            arr = arr / norm
        return arr

    def done(self) -> None:
        """Record keys that no accessor read (typos, stale fields); on the section, raise
        every problem recorded (:class:`ConfigError`)."""
        if not self._quiet:
            for key in self._data:
                if key not in self._used:
                    hint = difflib.get_close_matches(key, sorted(self._used), n=1)
                    extra = f" (did you mean '{hint[0]}'?)" if hint else ""
                    self.report.unknown.append(self._line(key, f"unknown field{extra}"))
        error = self.report.error() if self._is_section else None
        if error is not None:
            raise error


_REQUIRED = object()
_MISSING = object()     # a required value that is absent (already recorded)


def _range_problem(value: float, gt, ge, le, lt) -> str:
    """What is wrong with ``value`` against its bounds ("" if nothing); a bound that is
    not finite (another field's placeholder) is no bound."""
    for bound, op, holds in ((gt, ">", operator.gt), (ge, ">=", operator.ge),
                             (le, "<=", operator.le), (lt, "<", operator.lt)):
        if bound is not None and math.isfinite(bound) and not holds(value, bound):
            return f"must be {op} {bound:g}, got {value:g}"
    return ""


def _vector_problem(value: Any, size: int | None, gt, ge, le) -> str:
    """What is wrong with ``value`` as a list of ``size`` numbers within bounds ("" if
    nothing)."""
    if not isinstance(value, (list, tuple, np.ndarray)):
        return f"must be a list of numbers, got {_show(value)}"
    if size is not None and len(value) != size:
        return f"must have {size} elements, got {len(value)}"
    if any(isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) for v in value):
        return f"must contain only numbers, got {list(value)}"
    if not all(math.isfinite(v) for v in value):
        return f"must be finite, got {list(value)}"
    return next(filter(None, (_range_problem(float(v), gt, ge, le, None) for v in value)), "")


def _length(value: Any) -> int:
    return len(value) if isinstance(value, (list, tuple, np.ndarray)) else 0


def _looks_numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _show(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"
