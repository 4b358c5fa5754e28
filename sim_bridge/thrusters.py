"""Thruster cluster with PWM, valve delay, dead-zone and first-order rise/fall (Table 2).

Each PWM period (50 ms) starts on a tick boundary and latches the commanded
on-time t_on of every thruster. A pulse shorter than ``min_on_time`` is not
fired (dead-zone); a longer one opens the valve at ``period start + delay``
and closes it ``t_on`` later. The force follows the valve with first-order
dynamics, time constant ``tau_rise`` while open and ``tau_fall`` while closed::

    f(t) = f_target + (f(t0) - f_target) exp(-(t - t0) / tau)

evaluated in closed form, so it is exact at any time the integrator asks for.
Forces act on the spacecraft at the thrusters' positions, along their
directions, in ``base``.
"""
from __future__ import annotations

import numpy as np

from sim_bridge.schema import ThrusterConfig

#: [s] valve events closer than this are simultaneous (their times are sums of floats).
EVENT_EPS = 1e-9
_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


def _segment(t, target, f0, t0, tau):
    """The module docstring's f(t) on a segment from (t0, f0) (scalars or arrays)."""
    return target + (f0 - target) * np.exp(-(t - t0) / tau)


def _segment_integral(a, b, target, f0, t0, tau):
    """The integral of :func:`_segment` from ``a`` to ``b`` (within the segment)."""
    return target * (b - a) + (f0 - target) * tau * (np.exp(-(a - t0) / tau)
                                                     - np.exp(-(b - t0) / tau))


class ThrusterCluster:
    """State of the 12 valves and thrust levels; time in seconds since the run start."""

    def __init__(self, cfg: ThrusterConfig):
        self.cfg = cfg
        n = len(cfg.names)
        self._t0 = np.zeros(n)          # start of the current exponential segment [s]
        self._f0 = np.zeros(n)          # force at _t0 [N]
        self._open = np.zeros(n, bool)  # valve state of the current segment
        self._target = np.zeros(n)      # force the segment tends to [N] (f_max open, 0 closed)
        self._tau = np.full(n, cfg.tau_fall)   # its time constant [s]
        self._events: list[tuple[float, int, bool]] = []   # (time, thruster, opens), sorted
        # Wrench map: force and torque about the base origin (the spacecraft CoM), in base.
        self.force_map = cfg.directions.T                                   # (3, n)
        self.torque_map = np.cross(cfg.positions, cfg.directions).T         # (3, n)

    def latch(self, t_period: float, on_times: np.ndarray) -> None:
        """Start a PWM period at ``t_period`` with the commanded on-times [s] (clipped to the period)."""
        cfg = self.cfg
        on = np.clip(np.nan_to_num(np.asarray(on_times, float)), 0.0, cfg.pwm_period)
        on[on < cfg.min_on_time] = 0.0            # dead-zone: no pulse
        opens = t_period + cfg.valve_delay
        for i in np.flatnonzero(on > 0.0):
            # A pulse that runs to the end of the previous period closes when this one opens
            # (full duty): the valve stays open. Compared with a tolerance, since the two
            # times are sums of different floats (the close can fall 1 ulp after the open).
            close = next((e for e in self._events if e[1] == i and not e[2]
                          and abs(e[0] - opens) <= EVENT_EPS), None)
            if close is not None:
                self._events.remove(close)
            else:
                self._events.append((opens, int(i), True))
            self._events.append((opens + on[i], int(i), False))
        self._events.sort()

    def _advance(self, t: float) -> None:
        """Apply the valve events up to ``t``: each starts a new exponential segment."""
        events, cfg = self._events, self.cfg
        while events and events[0][0] <= t:
            te, i, opens = events.pop(0)
            self._f0[i] = self._force_at(te, i)
            self._t0[i] = te
            self._open[i] = opens
            self._target[i] = cfg.f_max if opens else 0.0
            self._tau[i] = cfg.tau_rise if opens else cfg.tau_fall

    def _force_at(self, t: float, i: int) -> float:
        return _segment(t, self._target[i], self._f0[i], self._t0[i], self._tau[i])

    @property
    def idle(self) -> bool:
        """No valve open, no pulse scheduled and every thrust decayed to zero."""
        return not self._events and not self._open.any() and not self._f0.any()

    def forces(self, t: float) -> np.ndarray:
        """Thrust of each thruster [N] at time ``t`` (non-decreasing between calls).

        A closed valve whose thrust fell below 1 uN starts a zero segment: exp(-t/tau_fall)
        no longer matters, and the cluster becomes idle once every valve is so."""
        if self.idle:
            return np.zeros_like(self._f0)
        self._advance(t)
        f = _segment(t, self._target, self._f0, self._t0, self._tau)
        decayed = (f < 1e-6) & ~self._open
        if decayed.any():
            self._f0[decayed] = 0.0
            f[decayed] = 0.0
        return f

    def mean_wrench(self, t_a: float, t_b: float) -> tuple[np.ndarray, np.ndarray]:
        """Mean force and torque about the base origin, in base, over [t_a, t_b] (t_a at or
        after the last time asked): each thruster's force integrated in closed form, segment
        by segment, the valve events in between applied."""
        if self.idle:
            return _ZERO3, _ZERO3
        self._advance(t_a)
        total, t = np.zeros_like(self._f0), t_a
        while self._events and self._events[0][0] <= t_b:
            te = self._events[0][0]
            total += _segment_integral(t, te, self._target, self._f0, self._t0, self._tau)
            self._advance(te)
            t = te
        total += _segment_integral(t, t_b, self._target, self._f0, self._t0, self._tau)
        self.forces(t_b)            # the decayed thrusts zeroed, as the plant's sampling does
        f = total / (t_b - t_a)
        return self.force_map @ f, self.torque_map @ f

    def wrench(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Total force and torque about the base origin, in base, at time ``t``."""
        if self.idle:
            return _ZERO3, _ZERO3
        f = self.forces(t)
        return self.force_map @ f, self.torque_map @ f
