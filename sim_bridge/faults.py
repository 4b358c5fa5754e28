"""Injected faults of the simulated world (ours, beyond the paper): what a scenario's ``faults`` do.

The scenario declares them (``scenario.faults.<name>: {type, start, duration, ...}``,
validated by :class:`sim_bridge.schema.Fault`); the world applies them, the
flight software has to cope:

* :class:`SensorFaults` (the sensors node), applied to each tick's sampled
  :class:`~sim_bridge.sensors.Measurements` after the noise is drawn, so every
  noise stream, and every sample outside the faults, is that of the fault-free
  run with the same seed:

  - ``sensor_dropout`` (``imu``, ``star_tracker``, ``camera``, ``joint_states``,
    ``vscmg``, ``wrist_wrench``): the sensor's samples in the window are published with every
    value NaN, the "invalid measurement" a star tracker that lost lock reports
    (the message still goes out, so the lockstep is never stalled; consumers
    reject it). A 3 Hz sensor is affected only on its own ticks.
  - ``encoder_stuck`` (``joint``): the encoder keeps the value it read at the
    first tick of the window.
  - ``encoder_bias`` (``joint``, ``bias`` [rad]): the encoder reads ``bias`` more.

* :class:`ActuatorFaults` (the plant), applied once per tick or per PWM
  period, outside the RK4 substeps:

  - ``thruster_failed_off`` / ``thruster_failed_on`` (``thruster``): the valve
    stays closed / open whatever the command, from the first PWM period that
    starts in the window (periods are latched at their start, 50 ms);
  - ``gimbal_lock`` (``vscmg``, 1-based): the gimbal-rate command is replaced by
    zero, so the servo stops the gimbal (time constant 10 ms) and holds it.

``node_crash`` is not the world's: the named node kills itself (nodes/health.py).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from sim_bridge.schema import (JOINT_NAMES, ActuatorsConfig, Fault, ScenarioConfig,
                               check_fault_targets)
from sim_bridge.sensors import Measurements

#: Measurements fields each ``sensor_dropout`` target blanks (None = not sampled this tick).
DROPOUT_FIELDS = {
    "imu": ("omega_m", "accel_m"),
    "star_tracker": ("star_tracker",),
    "camera": ("camera",),
    "joint_states": ("q_m", "qd_m", "tau_m"),
    "vscmg": ("gimbal_angles_m", "gimbal_rates_m", "wheel_angles_m", "wheel_speeds_m"),
    "wrist_wrench": ("wrist_force_m", "wrist_torque_m"),
}
SENSOR_FAULTS = ("sensor_dropout", "encoder_stuck", "encoder_bias")
ACTUATOR_FAULTS = ("thruster_failed_off", "thruster_failed_on", "gimbal_lock")


class SensorFaults:
    """The scenario's sensor faults, applied to each tick's measurements in order."""

    def __init__(self, scenario: ScenarioConfig):
        self.faults = tuple(f for f in scenario.faults if f.type in SENSOR_FAULTS)
        self._stuck: dict[str, float] = {}      # fault name -> value held by a stuck encoder

    def active(self, ns: int) -> list[Fault]:
        return [f for f in self.faults if f.active(ns)]

    def apply(self, ns: int, m: Measurements) -> Measurements:
        """The measurements of tick ``ns`` with the faults active then (a new object if any)."""
        active = self.active(ns)
        if not active:
            return m
        out = dataclasses.replace(m)
        for f in active:
            if f.type == "sensor_dropout":
                for name in DROPOUT_FIELDS[f.sensor]:
                    value = getattr(out, name)
                    if value is not None:
                        setattr(out, name, np.full_like(value, np.nan, dtype=float))
                continue
            j = JOINT_NAMES.index(f.joint)
            q = np.array(out.q_m, dtype=float)
            if f.type == "encoder_stuck":
                q[j] = self._stuck.setdefault(f.name, float(q[j]))
            else:
                q[j] += f.bias
            out.q_m = q
        return out


class ActuatorFaults:
    """The scenario's actuator faults, applied to the plant's commands."""

    def __init__(self, scenario: ScenarioConfig, actuators: ActuatorsConfig):
        check_fault_targets(scenario, actuators)
        faults = [f for f in scenario.faults if f.type in ACTUATOR_FAULTS]
        names = actuators.thrusters.names
        self.faults = tuple(faults)
        self._thrusters = tuple((f, names.index(f.thruster)) for f in faults if f.thruster)
        self._gimbals = tuple((f, f.vscmg - 1) for f in faults if f.type == "gimbal_lock")
        self.pwm_period = actuators.thrusters.pwm_period

    def active(self, ns: int) -> list[Fault]:
        return [f for f in self.faults if f.active(ns)]

    def on_times(self, ns: int, on_times: np.ndarray) -> np.ndarray:
        """Valve on-times [s] latched for the PWM period starting at ``ns``."""
        if not self._thrusters:
            return on_times
        out = np.array(on_times, dtype=float)
        for f, i in self._thrusters:
            if f.active(ns):
                out[i] = self.pwm_period if f.type == "thruster_failed_on" else 0.0
        return out

    def gimbal_rates(self, ns: int, rates: np.ndarray) -> np.ndarray:
        """Gimbal-rate commands [rad/s] held over the tick starting at ``ns``."""
        if not self._gimbals:
            return rates
        out = np.array(rates, dtype=float)
        for f, i in self._gimbals:
            if f.active(ns):
                out[i] = 0.0
        return out
