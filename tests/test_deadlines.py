"""Real-time bookkeeping of the plant (sim_bridge/clock.py ``Deadlines``), on made-up wall times.

Period 5 ms from t0 = 100 s: step n is due at 100 + n * 0.005 s.
"""
from __future__ import annotations

import pytest

from sim_bridge.clock import Deadlines

P, T0 = 0.005, 100.0


def due(n: int) -> float:
    return T0 + n * P


def test_steps_on_time_with_answers_before_the_due_time_miss_nothing():
    d = Deadlines(P, T0)
    for n in range(1, 6):
        d.step(now=due(n) + 1e-4, answered_at=due(n) - 1e-3)
    assert (d.missed, d.late_answers, d.skipped_frames) == (0, 0, 0)
    assert d.due == pytest.approx(due(6))


def test_an_answer_after_the_due_time_or_none_is_late_even_if_the_plant_steps_later():
    d = Deadlines(P, T0)
    d.step(now=due(1), answered_at=None)                        # never came
    d.step(now=due(2) + 0.004, answered_at=due(2) + 0.001)     # came late, plant later still
    d.step(now=due(3) + 0.004, answered_at=due(3) - 0.001)     # in time, plant late: not missed
    assert (d.late_answers, d.skipped_frames) == (2, 0)


def test_a_step_a_period_late_or_more_counts_each_skipped_period_and_rebases():
    d = Deadlines(P, T0)
    d.step(now=due(1) + 2.5 * P, answered_at=due(1) - 1e-3)   # periods 2 and 3 dropped
    assert d.skipped_frames == 2 and d.late_answers == 0
    assert d.due == pytest.approx(due(4))                      # the timer's next boundary
    d.step(now=due(4), answered_at=due(4) - 1e-3)              # back on schedule
    assert d.missed == 2
