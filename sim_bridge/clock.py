"""The simulation clock: ticks, nanosecond stamps and the sampling schedule of slow sensors.

Simulation time is an integer number of nanoseconds (``tick * tick_ns``); a
sensor of rate f samples at the ticks where ``floor(t f)`` increments (and at
t = 0), so a 3 Hz camera on a 200 Hz tick samples at ticks 0, 67, 134, 200, ...
Every node that waits for a slow input uses :func:`due` to know whether one is
coming at a given stamp, which keeps lockstep runs deterministic.
"""
from __future__ import annotations

NS_PER_S = 1_000_000_000


def tick_ns(control_rate: float) -> int:
    """Length of one tick [ns]."""
    return round(NS_PER_S / control_rate)


def due(stamp_ns: int, rate: float, tick: int) -> bool:
    """True if a sensor of ``rate`` [Hz] samples at ``stamp_ns`` on a tick of ``tick`` ns."""
    if stamp_ns <= 0:
        return stamp_ns == 0
    return (stamp_ns * rate) // NS_PER_S > ((stamp_ns - tick) * rate) // NS_PER_S
