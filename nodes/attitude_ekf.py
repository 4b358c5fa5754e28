"""Attitude EKF node (``freeflyer-attitude-ekf``): multiplicative quaternion EKF (Sect. VI.B).

Each tick it gathers (by stamp) ``/sensors/imu`` and, on the star tracker's
3 Hz ticks (:func:`sim_bridge.clock.due`), ``/sensors/star_tracker``; predicts
with the gyro over the time since the previous IMU sample, updates with the
star tracker, and publishes ``/estimation/attitude`` (R_tb, once initialised
from the first star-tracker sample) and the bias-corrected angular velocity on
``/estimation/angular_velocity`` (the raw gyro until initialised).

A rejected IMU sample (NaN: the sensor's invalid marker, wrong size, beyond
``max_angular_rate``) is skipped: no propagation, and the next valid sample
propagates over the whole gap; the node still publishes, the estimate held
(the angular velocity is the last valid one), so the lockstep goes on. A
rejected star-tracker sample is skipped (the filter coasts on the gyro).
Rejections (by input and reason, and the filter's own counters) and stale
inputs (``stale_ticks``, nodes/health.py) are reported on ``/diagnostics``.

Parameters: ``attitude_ekf.*`` (config/estimators.yaml), ``sensors.*``
(the noise model and the star tracker's rate), ``plant.*`` (the tick),
``stale_ticks``.
"""
from __future__ import annotations

import numpy as np
from rclpy.node import Node

from flight.attitude_ekf import ESTIMATORS_FILE, AttitudeEKF, AttitudeEKFConfig
from msgs_py import topics as T
from msgs_py.convert import (quaternion_array, quaternion_msg, vector3_array,
                             vector_msg)
from nodes.health import WARN, Health, Watchdog, bounded, finite, poll_clock, tick_sync_counters
from nodes.parameters import config_section
from nodes.process import main as run_main
from nodes.tick_sync import TickSync
from nodes.transport import LocalBus, TickOutputs, subscribe_inputs
from sim_bridge.clock import due
from sim_bridge.schema import PlantConfig, SensorsConfig


class AttitudeEKFNode(Node):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("attitude_ekf", automatically_declare_parameters_from_overrides=True,
                         **node_options)
        sensors = SensorsConfig.from_fields(config_section(self, "sensors"))
        cfg = AttitudeEKFConfig.from_fields(config_section(self, "attitude_ekf",
                                                           ESTIMATORS_FILE))
        self.ekf = AttitudeEKF(cfg, sensors)
        self.max_rate = cfg.max_angular_rate
        self.st_rate = sensors.star_tracker["rate"]
        self.tick = PlantConfig.from_fields(config_section(self, "plant")).tick_ns
        self.prev_ns: int | None = None
        self.out = TickOutputs(self, (T.ESTIMATION_ATTITUDE, T.ESTIMATION_ANGULAR_VELOCITY), bus)
        self.sync = TickSync(self._required, self._on_tick, self.out.repeat)
        subscribe_inputs(self, (T.SENSORS_IMU, T.SENSORS_STAR_TRACKER), self.sync, bus)
        self.health = Health(self)
        self.health.add_source(tick_sync_counters(self.sync))
        self.health.add_source(lambda: {f"ekf.{k}": v for k, v in self.ekf.rejected.items()}
                               | {"ekf.reinitialised": self.ekf.reinitialised})
        self.watchdog = Watchdog(self, self.health, self.sync, self.tick)
        poll_clock(self, self._on_clock)
        self.invalid_imu = 0      # consecutive rejected IMU samples

    def _on_clock(self, ns: int) -> None:
        if self.watchdog.check(ns):
            self.health.tick(ns)

    def _required(self, ns: int) -> tuple[str, ...]:
        if due(ns, self.st_rate, self.tick):
            return T.SENSORS_IMU.name, T.SENSORS_STAR_TRACKER.name
        return (T.SENSORS_IMU.name,)

    def _on_tick(self, ns: int, msgs: dict) -> None:
        health = self.health
        health.begin(ns)
        self.watchdog.completed(ns)
        omega_m = health.read(T.SENSORS_IMU.name, lambda: bounded(
            vector3_array(msgs[T.SENSORS_IMU.name].angular_velocity, T.SENSORS_IMU.name),
            T.SENSORS_IMU.name, self.max_rate))
        if omega_m is not None:
            dt = 0.0 if self.prev_ns is None else (ns - self.prev_ns) * 1e-9
            self.prev_ns = ns           # a skipped sample: the next one propagates over the gap
            self.ekf.predict(omega_m, dt)
            self._last_omega_m = omega_m
        self._count_invalid_imu(ns, omega_m is None)
        st = msgs.get(T.SENSORS_STAR_TRACKER.name)
        q_meas = None if st is None else health.read(
            T.SENSORS_STAR_TRACKER.name,
            lambda: quaternion_array(st.quaternion, T.SENSORS_STAR_TRACKER.name))
        if q_meas is not None:
            self.ekf.update(q_meas)
        ready = self.ekf.ready
        omega = self.ekf.omega if ready else getattr(self, "_last_omega_m", None)
        if omega is None or not finite(omega):
            omega = np.zeros(3)         # no valid gyro sample yet: nothing better to say
        self.out.publish(ns, T.ESTIMATION_ANGULAR_VELOCITY, vector_msg(ns, "base", omega))
        if ready and finite(self.ekf.q):
            self.out.publish(ns, T.ESTIMATION_ATTITUDE, quaternion_msg(ns, "world", self.ekf.q))
        health.tick(ns)

    def _count_invalid_imu(self, ns: int, invalid: bool) -> None:
        if invalid:
            self.invalid_imu += 1
            self.health.set("imu", WARN, f"IMU invalid for {self.invalid_imu} samples: "
                                         "attitude and rate held")
        elif self.invalid_imu:
            self.invalid_imu = 0
            self.health.clear("imu")


def main(args=None) -> int:
    return run_main(AttitudeEKFNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
