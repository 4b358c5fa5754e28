"""Velocity KF node (``freeflyer-velocity-kf``): p_bt and v_b from IMU and camera (Eq. 75-76).

Each tick it gathers (by stamp) the accelerometer (``/sensors/imu``), the
attitude EKF's bias-corrected angular velocity and, on the camera's 3 Hz
ticks, ``/sensors/camera``; predicts over the time since the previous sample,
updates with the camera, and publishes (once initialised from the first camera
sample) ``/estimation/base_twist`` (v_b and ω_b in base, with covariance) and
``/estimation/target_position`` (p_bt in base).

Parameters: ``velocity_kf.*`` (config/estimators.yaml), ``sensors.*``.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import TwistWithCovarianceStamped
from rclpy.node import Node

from flight.attitude_ekf import ESTIMATORS_FILE
from flight.velocity_kf import VelocityKF, VelocityKFConfig
from msgs_py import topics as T
from msgs_py.convert import MessageError, point_msg, stamp, vector3_array
from nodes.runtime import (TickOutputs, TickSync, config_section, main as run_main,
                           subscribe_inputs)
from sim_bridge.clock import due
from sim_bridge.schema import SensorsConfig

INPUTS = (T.SENSORS_IMU, T.ESTIMATION_ANGULAR_VELOCITY, T.SENSORS_CAMERA)


class VelocityKFNode(Node):
    def __init__(self):
        super().__init__("velocity_kf", automatically_declare_parameters_from_overrides=True)
        sensors = SensorsConfig.from_fields(config_section(self, "sensors"))
        cfg = VelocityKFConfig.from_fields(config_section(self, "velocity_kf", ESTIMATORS_FILE))
        self.kf = VelocityKF(cfg, sensors)
        self.camera_rate = sensors.camera["rate"]
        self.tick = round(1e9 / sensors.rate)
        self.gyro_var = sensors.gyro["sigma_noise"] ** 2 * sensors.rate   # per-sample variance
        self.prev_ns: int | None = None
        self.rejected = 0
        self.out = TickOutputs(self, (T.ESTIMATION_BASE_TWIST, T.ESTIMATION_TARGET_POSITION))
        self.sync = TickSync(self._required, self._on_tick, self.out.repeat)
        subscribe_inputs(self, INPUTS, self.sync)

    def _required(self, ns: int) -> tuple[str, ...]:
        names = (T.SENSORS_IMU.name, T.ESTIMATION_ANGULAR_VELOCITY.name)
        return names + (T.SENSORS_CAMERA.name,) if due(ns, self.camera_rate, self.tick) else names

    def _on_tick(self, ns: int, msgs: dict) -> None:
        try:
            accel = vector3_array(msgs[T.SENSORS_IMU.name].linear_acceleration, T.SENSORS_IMU.name)
            omega = vector3_array(msgs[T.ESTIMATION_ANGULAR_VELOCITY.name].vector,
                                  T.ESTIMATION_ANGULAR_VELOCITY.name)
        except MessageError as exc:
            self.rejected += 1
            self.get_logger().warning(f"rejected input at t={ns * 1e-9:.3f} s: {exc}")
            return
        dt = 0.0 if self.prev_ns is None else (ns - self.prev_ns) * 1e-9
        self.prev_ns = ns
        self.kf.predict(omega, accel, dt)
        cam = msgs.get(T.SENSORS_CAMERA.name)
        if cam is not None:
            try:
                self.kf.update(vector3_array(cam.point, T.SENSORS_CAMERA.name))
            except MessageError as exc:
                self.rejected += 1
                self.get_logger().warning(f"rejected camera at t={ns * 1e-9:.3f} s: {exc}")
        if self.kf.ready:
            self.out.publish(ns, T.ESTIMATION_BASE_TWIST, self._twist(ns, self.kf.v_b, omega))
            self.out.publish(ns, T.ESTIMATION_TARGET_POSITION, point_msg(ns, "base", self.kf.p_bt))

    def _twist(self, ns: int, v_b: np.ndarray, omega: np.ndarray) -> TwistWithCovarianceStamped:
        msg = TwistWithCovarianceStamped()
        msg.header.stamp, msg.header.frame_id = stamp(ns), "base"
        t = msg.twist.twist
        t.linear.x, t.linear.y, t.linear.z = map(float, v_b)
        t.angular.x, t.angular.y, t.angular.z = map(float, omega)
        cov = np.zeros((6, 6))
        cov[0:3, 0:3] = self.kf.P[3:6, 3:6]              # v_b block of the filter
        cov[3:6, 3:6] = np.eye(3) * self.gyro_var        # gyro white noise per sample
        msg.twist.covariance = [float(c) for c in cov.ravel()]
        return msg


def main(args=None) -> int:
    return run_main(VelocityKFNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
