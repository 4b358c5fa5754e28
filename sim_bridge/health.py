"""A stage's health: what it rejected, counted and flagged, and how bad it is now (no ROS).

Each stage of the graph writes into one :class:`HealthLog`; its node
publishes it on ``/diagnostics`` (nodes/health.py), the one-loop runner keeps
it for the run's report. Its parts:

* rejections by input and reason (:func:`reason`): cumulative counters
  ``rejected.<input>.<reason>`` and a WARN until the next periodic report;
  one log line per input and period;
* counters (``count``) and counter sources (``add_source``: read at each
  report), conditions (``set``/``clear``: hold until cleared), notes (an
  event: WARN or ERROR until the next periodic report), flags (current
  values as text);
* ``level``: the worst of them, OK, WARN or ERROR.

Inputs are named as the node names them (the topic): a stage that refers to
an input by its own field name is given the mapping (``names``).
"""
from __future__ import annotations

import math
from typing import Callable, Mapping, TypeVar

import numpy as np

T_ = TypeVar("T_")
OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}
#: Values whose magnitude exceeds this are not measurements of this robot in SI units
#: (positions, speeds, torques, wheel speeds are all below 1e4): rejected as out of range
#: before they overflow a computation downstream. Wheel angles grow without bound (150 rad/s)
#: and are never used by the flight software, so they are not checked.
MAX_ABS = 1e6


class InputError(ValueError):
    """An input is unusable (non-finite, wrong size or names, out of range, marked invalid)."""


def reason(exc: Exception | str) -> str:
    """Short reason of a rejected input (the kind of :class:`InputError`)."""
    text = str(exc)
    for needle, why in (("non-finite", "nonfinite"), ("out of range", "out_of_range"),
                        ("expected names", "names"), ("values for", "size"),
                        ("unit quaternion", "not_unit"), ("empty", "empty"),
                        ("invalid marker", "invalid_marker")):
        if needle in text:
            return why
    return "invalid"


_F64 = np.dtype(float)       # an array of it needs no np.asarray (the checks' fast path)


def bounded(values, what: str, limit: float = MAX_ABS) -> np.ndarray:
    """``values`` as an array if every entry is finite and within ±limit, else InputError."""
    arr = values if type(values) is np.ndarray and values.dtype is _F64 else \
        np.asarray(values, dtype=float)
    # The good path in plain Python (a few values: cheaper than numpy's reductions): the sum
    # is finite only if every value is, and then the extremes compare as numbers.
    v = arr.tolist() if arr.ndim == 1 else arr.ravel().tolist()
    if v and not (math.isfinite(sum(v)) and max(v) <= limit and min(v) >= -limit):
        if not np.isfinite(arr).all():
            raise InputError(f"{what}: non-finite value {arr.tolist()}")
        raise InputError(f"{what}: out of range (|value| {np.abs(arr).max():.3g} > {limit:g})")
    return arr


def finite(*arrays) -> bool:
    """True if every value of every array is finite (the check before publishing)."""
    for a in arrays:
        arr = a if type(a) is np.ndarray and a.dtype is _F64 else np.asarray(a, dtype=float)
        # A finite sum says all are finite (as in bounded); an infinite one may be an overflow.
        v = arr.tolist() if arr.ndim == 1 else arr.ravel().tolist()
        if not math.isfinite(sum(v)) and not np.isfinite(arr).all():
            return False
    return True


class HealthLog:
    """One stage's rejections, counters, conditions and flags (see the module docstring)."""

    def __init__(self, log: Callable[[str, str], None] | None = None,
                 names: Mapping[str, str] | None = None):
        self._log = log or (lambda level, text: None)    # (level "info"/"warning"/"error", text)
        self.names = dict(names or {})
        self.counts: dict[str, int] = {}
        self.flags: dict[str, str] = {}
        self.conditions: dict[str, tuple[int, str]] = {}   # until cleared
        self.notes: dict[str, tuple[int, str]] = {}        # until the next periodic report
        self.period_rejects: dict[str, int] = {}           # input -> count since that report
        self._sources: list[Callable[[], dict]] = []

    def topic(self, key: str) -> str:
        """An input's name as reported (its topic)."""
        return self.names.get(key, key)

    def log(self, level: str, text: str) -> None:
        self._log(level, text)

    # -------------------------------------------------------------- inputs
    def add_source(self, source: Callable[[], dict]) -> None:
        """A callable giving more counters (read at each report)."""
        self._sources.append(source)

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n

    def reject(self, key: str, exc: Exception | str, log: bool = True) -> str:
        """Count a rejected input (a WARN until the next periodic report)."""
        topic, why = self.topic(key), reason(exc)
        self.count(f"rejected.{topic}.{why}")
        first = topic not in self.period_rejects
        self.period_rejects[topic] = self.period_rejects.get(topic, 0) + 1
        if log and first:     # one log line per input and report period
            self._log("warning", f"rejected {topic} ({why}): {exc}")
        return why

    def read(self, key: str, read: Callable[[], T_]) -> T_ | None:
        """``read()``, or None with the :class:`InputError` it raised counted as a rejection."""
        try:
            return read()
        except InputError as exc:
            self.reject(key, exc)
            return None

    def set(self, key: str, level: int, text: str) -> None:
        """A condition that holds until :meth:`clear` (its level counts in the report's)."""
        self.conditions[key] = (level, text)

    def clear(self, key: str) -> None:
        self.conditions.pop(key, None)

    def note(self, key: str, level: int, text: str) -> None:
        """An event: counts in the level until the next periodic report."""
        self.notes[key] = (level, text)

    def active(self, key: str) -> bool:
        return key in self.conditions

    # ------------------------------------------------------------- reports
    @property
    def level(self) -> int:
        level = WARN if self.period_rejects else OK
        for held in (self.conditions, self.notes):
            for lv, _ in held.values():
                level = max(level, lv)
        return level

    def signature(self) -> tuple:
        """What a report would say, up to the counters: a change means report now."""
        return (self.level, tuple(sorted(self.conditions)), tuple(sorted(self.notes)),
                tuple(sorted(self.flags.items())))

    def message(self) -> str:
        texts = sorted([*self.conditions.values(), *self.notes.values()], key=lambda c: -c[0])
        parts = [text for _, text in texts]
        if self.period_rejects:
            parts.append("rejected inputs: " + ", ".join(
                f"{n} on {topic}" for topic, n in sorted(self.period_rejects.items())))
        return "; ".join(parts) or "ok"

    def counters(self) -> dict:
        out = dict(self.counts)
        for source in self._sources:
            out.update(source())
        return out

    def end_period(self) -> None:
        """A periodic report went out: the period's rejections and notes are forgotten."""
        self.period_rejects.clear()
        self.notes.clear()
