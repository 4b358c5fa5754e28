"""Tick synchronisation of a node's inputs (pure logic, no rclpy)."""
from __future__ import annotations

from typing import Callable


class TickSync:
    """Gathers one tick's messages from several inputs and fires once the set is complete.

    ``required(stamp_ns)`` names the inputs expected at that stamp (a 3 Hz
    sensor is expected only on its ticks, :func:`sim_bridge.clock.due`), which
    keeps a lockstep run deterministic whatever order DDS delivers topics in.
    Incomplete older ticks are dropped (and counted) once a newer tick completes.

    A repeat of the tick already handled (the plant re-sends tick 0 until the
    graph answers it) calls ``on_repeat`` once per repeat of the first required
    input, so the node can send its outputs again and the repeat travels down
    the chain to whichever node missed it while starting.

    ``trigger`` is the input that completed the last tick, if it is one that
    every tick so far had (two ticks at least): the last to arrive, from the
    upstream node nearest in the chain. :meth:`wakes` tells the spin loop
    which inputs must wake it (:func:`nodes.transport.subscribe_payloads`): the
    trigger alone, or every input while a pending tick holds the trigger but
    misses another one (which then arrived late: the trigger follows whichever
    input completes the ticks).
    """

    def __init__(self, required: Callable[[int], tuple[str, ...]],
                 callback: Callable[[int, dict], None],
                 on_repeat: Callable[[int], None] | None = None):
        self.required, self.callback, self.on_repeat = required, callback, on_repeat
        self.pending: dict[int, dict] = {}
        self._expected: dict[int, tuple[str, ...]] = {}   # required(ns) of each pending tick
        self.last_fired = -1
        self.dropped_ticks = 0
        self.stale = 0
        self.learnt = Trigger()

    def add(self, key: str, ns: int, msg) -> None:
        """File input ``key``'s message for the tick of stamp ``ns`` [ns]."""
        if ns <= self.last_fired:
            self.stale += 1
            if ns == self.last_fired and self.on_repeat and key == self.required(ns)[0]:
                self.on_repeat(ns)
            return
        group = self.pending.get(ns)
        if group is None:
            group = self.pending[ns] = {}
            self._expected[ns] = self.required(ns)
        group[key] = msg
        for k in self._expected[ns]:
            if k not in group:
                return
        if len(self.pending) > 1:
            self.dropped_ticks += sum(1 for s in self.pending if s < ns)
            self.pending = {s: g for s, g in self.pending.items() if s > ns}
            self._expected = {s: e for s, e in self._expected.items() if s > ns}
        else:
            self.pending, self._expected = {}, {}
        self.last_fired = ns
        self.learnt.completed(key, group)
        self.callback(ns, group)

    @property
    def trigger(self) -> str | None:
        return self.learnt.key

    def wakes(self, key: str) -> bool:
        """Must a message of input ``key`` wake the spin loop now? (see the class docstring)"""
        trigger = self.learnt.key
        return self.learnt.wakes(key, lambda: any(trigger in g for g in self.pending.values()))


class Trigger:
    """The input that completes a set of inputs tick after tick (:class:`TickSync`, the
    plant's commands), learnt from the sets completed so far: the one that completed the
    last set, if every set so far had it (two sets at least); else None."""

    def __init__(self) -> None:
        self.key: str | None = None
        self._every: set[str] | None = None    # inputs every completed set had
        self._completed = 0

    def completed(self, key: str, inputs) -> None:
        """A set of ``inputs`` was completed by input ``key``'s message."""
        keys = set(inputs)
        self._every = keys if self._every is None else self._every & keys
        self._completed += 1
        self.key = key if self._completed >= 2 and key in self._every else None

    def wakes(self, key: str, holding: Callable[[], bool]) -> bool:
        """Must a message of input ``key`` wake the spin loop? Yes while nothing is learnt,
        for the trigger, and for every input while ``holding()`` (an incomplete set holds the
        trigger: another input came late, and the trigger follows whichever completes)."""
        return self.key is None or key == self.key or holding()
