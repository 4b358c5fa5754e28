"""The simulation clock: ticks, nanosecond stamps and the sampling schedule of slow sensors.

Simulation time is an integer number of nanoseconds (``tick * tick_ns``); a
sensor of rate f samples at the ticks where ``floor(t f)`` increments (and at
t = 0), so a 3 Hz camera on a 200 Hz tick samples at ticks 0, 67, 134, 200, ...
Every node that waits for a slow input uses :func:`due` to know whether one is
coming at a given stamp, which keeps lockstep runs deterministic.

:class:`Deadlines` keeps the books of the plant's real-time mode: wall-clock
schedule, late answers and skipped frames.
"""
from __future__ import annotations

NS_PER_S = 1_000_000_000


def tick_ns(control_rate: float) -> int:
    """Length of one tick [ns]: the one definition of the tick period."""
    return round(NS_PER_S / control_rate)


def tick_s(control_rate: float) -> float:
    """Length of one tick [s], exactly the :func:`tick_ns` tick (a whole number of ns)."""
    return tick_ns(control_rate) / NS_PER_S


def due(stamp_ns: int, rate: float, tick: int) -> bool:
    """True if a sensor of ``rate`` [Hz] samples at ``stamp_ns`` on a tick of ``tick`` ns."""
    if stamp_ns <= 0:
        return stamp_ns == 0
    return (stamp_ns * rate) // NS_PER_S > ((stamp_ns - tick) * rate) // NS_PER_S


class Deadlines:
    """Missed deadlines of a real-time run (wall seconds, one clock throughout).

    The plant steps on a periodic timer of ``period`` from ``t0`` (the first step
    is due at ``t0 + period``). A step misses its deadline when

    * the graph's answer to the tick being left was not complete at the step's
      due time (``late_answers``: also when the plant itself steps later than
      due, an answer after the due time counts), or
    * it comes one period or more after its due time (``skipped_frames``):
      a periodic timer then drops the periods it missed (rcl's do), so each
      is a tick the emulation did not run in real time, counted once; the
      schedule goes on from the next period boundary.
    """

    def __init__(self, period: float, t0: float):
        self.period = period
        self.due = t0 + period      # when the next step is due
        self.late_answers = 0
        self.skipped_frames = 0

    @property
    def missed(self) -> int:
        return self.late_answers + self.skipped_frames

    def step(self, now: float, answered_at: float | None) -> None:
        """Book a step at ``now``; ``answered_at``: when the tick's answer was complete
        (None: it is not)."""
        if answered_at is None or answered_at > self.due:
            self.late_answers += 1
        behind = int((now - self.due) // self.period) if now > self.due else 0
        self.skipped_frames += behind
        self.due += (1 + behind) * self.period
