"""Attitude EKF node (``freeflyer-attitude-ekf``): multiplicative quaternion EKF (Sect. VI.B).

Each tick it gathers (by stamp) ``/sensors/imu`` and, on the star tracker's
3 Hz ticks (:func:`sim_bridge.clock.due`), ``/sensors/star_tracker``; predicts
with the gyro over the time since the previous IMU sample, updates with the
star tracker, and publishes ``/estimation/attitude`` (R_tb, once initialised
from the first star-tracker sample) and the bias-corrected angular velocity on
``/estimation/angular_velocity`` (the raw gyro until initialised).

Parameters: ``attitude_ekf.*`` (config/estimators.yaml), ``sensors.*``
(the noise model and the star tracker's rate).
"""
from __future__ import annotations

from rclpy.node import Node

from flight.attitude_ekf import ESTIMATORS_FILE, AttitudeEKF, AttitudeEKFConfig
from msgs_py import topics as T
from msgs_py.convert import (MessageError, quaternion_array, quaternion_msg, vector3_array,
                             vector_msg)
from nodes.runtime import (TickOutputs, TickSync, config_section, main as run_main,
                           subscribe_inputs)
from sim_bridge.clock import due
from sim_bridge.schema import SensorsConfig


class AttitudeEKFNode(Node):
    def __init__(self):
        super().__init__("attitude_ekf", automatically_declare_parameters_from_overrides=True)
        sensors = SensorsConfig.from_fields(config_section(self, "sensors"))
        cfg = AttitudeEKFConfig.from_fields(config_section(self, "attitude_ekf",
                                                           ESTIMATORS_FILE))
        self.ekf = AttitudeEKF(cfg, sensors)
        self.st_rate = sensors.star_tracker["rate"]
        self.tick = round(1e9 / sensors.rate)
        self.prev_ns: int | None = None
        self.rejected = 0
        self.out = TickOutputs(self, (T.ESTIMATION_ATTITUDE, T.ESTIMATION_ANGULAR_VELOCITY))
        self.sync = TickSync(self._required, self._on_tick, self.out.repeat)
        subscribe_inputs(self, (T.SENSORS_IMU, T.SENSORS_STAR_TRACKER), self.sync)

    def _required(self, ns: int) -> tuple[str, ...]:
        if due(ns, self.st_rate, self.tick):
            return T.SENSORS_IMU.name, T.SENSORS_STAR_TRACKER.name
        return (T.SENSORS_IMU.name,)

    def _on_tick(self, ns: int, msgs: dict) -> None:
        try:
            omega_m = vector3_array(msgs[T.SENSORS_IMU.name].angular_velocity, T.SENSORS_IMU.name)
        except MessageError as exc:
            self.rejected += 1
            self.get_logger().warning(f"rejected IMU sample at t={ns * 1e-9:.3f} s: {exc}")
            return
        dt = 0.0 if self.prev_ns is None else (ns - self.prev_ns) * 1e-9
        self.prev_ns = ns
        self.ekf.predict(omega_m, dt)
        st = msgs.get(T.SENSORS_STAR_TRACKER.name)
        if st is not None:
            try:
                self.ekf.update(quaternion_array(st.quaternion, T.SENSORS_STAR_TRACKER.name))
            except MessageError as exc:
                self.rejected += 1
                self.get_logger().warning(f"rejected star tracker at t={ns * 1e-9:.3f} s: {exc}")
        ready = self.ekf.ready
        self.out.publish(ns, T.ESTIMATION_ANGULAR_VELOCITY,
                         vector_msg(ns, "base", self.ekf.omega if ready else omega_m))
        if ready:
            self.out.publish(ns, T.ESTIMATION_ATTITUDE, quaternion_msg(ns, "world", self.ekf.q))


def main(args=None) -> int:
    return run_main(AttitudeEKFNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
