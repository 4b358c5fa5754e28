"""Velocity KF node (``freeflyer-velocity-kf``): p_bt and v_b from IMU and camera (Eq. 75-76).

Each tick it gathers (by stamp) the IMU (``/sensors/imu``), the attitude
EKF's angular velocity of the *previous* tick (its gyro-bias estimate,
:class:`flight.velocity_kf.RateCorrector`: the two estimators run side by
side) and, on the camera's 3 Hz ticks, ``/sensors/camera``; predicts over the
time since the previous sample, updates with the camera, and publishes (once
initialised from the first camera sample) ``/estimation/base_twist`` (v_b and
the bias-corrected ω_b in base, with covariance) and
``/estimation/target_position`` (p_bt in base).

A rejected IMU sample (NaN: the sensor's invalid marker, wrong size, beyond
the filter's limits) is skipped, the estimate held and still published (the
next valid sample predicts over the whole gap), with the covariance diagonal
of the part that is not a fresh estimate set to -1 (ROS: "no estimate"):
``twist.covariance[0, 7, 14]`` when the accelerometer sample was invalid,
``[21, 28, 35]`` when the gyro sample was (the angular velocity is then the
last valid one). A rejected EKF rate keeps the last bias estimate. The
observer and the controller take that marker as an invalid input. A rejected
camera sample is skipped (the filter coasts).
Rejections and stale inputs (``stale_ticks``) are reported on ``/diagnostics``.

Parameters: ``velocity_kf.*`` (config/estimators.yaml), ``sensors.*``, ``plant.*`` (the
tick), ``stale_ticks``.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import TwistWithCovarianceStamped
from rclpy.node import Node

from flight.attitude_ekf import ESTIMATORS_FILE
from flight.velocity_kf import RateCorrector, VelocityKF, VelocityKFConfig
from msgs_py import topics as T
from msgs_py.convert import MessageError, point_msg, stamp, vector3_array
from nodes.health import (INVALID_COVARIANCE, WARN, Health, Watchdog, bounded, finite,
                          poll_clock, tick_sync_counters)
from nodes.parameters import config_section
from nodes.process import main as run_main
from nodes.tick_sync import TickSync
from nodes.transport import LocalBus, TickOutputs, subscribe_inputs
from sim_bridge.clock import due
from sim_bridge.schema import PlantConfig, SensorsConfig

INPUTS = (T.SENSORS_IMU, T.SENSORS_CAMERA)
PREVIOUS = T.ESTIMATION_ANGULAR_VELOCITY   # filed one tick later: the EKF's bias as of k-1


class VelocityKFNode(Node):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("velocity_kf", automatically_declare_parameters_from_overrides=True,
                         **node_options)
        sensors = SensorsConfig.from_fields(config_section(self, "sensors"))
        cfg = VelocityKFConfig.from_fields(config_section(self, "velocity_kf", ESTIMATORS_FILE))
        self.kf = VelocityKF(cfg, sensors)
        self.max_rate, self.max_accel = cfg.max_angular_rate, cfg.max_specific_force
        self.camera_rate = sensors.camera["rate"]
        self.tick = PlantConfig.from_fields(config_section(self, "plant")).tick_ns
        self.gyro_var = sensors.gyro["sigma_noise"] ** 2 * sensors.rate   # per-sample variance
        self.prev_ns: int | None = None
        self.out = TickOutputs(self, (T.ESTIMATION_BASE_TWIST, T.ESTIMATION_TARGET_POSITION),
                               bus)
        self.sync = TickSync(self._required, self._on_tick, self.out.repeat)
        subscribe_inputs(self, INPUTS, self.sync, bus)
        subscribe_inputs(self, (PREVIOUS,), self.sync, bus, delay_ns=self.tick)
        self.rates = RateCorrector()
        self.health = Health(self)
        self.health.add_source(tick_sync_counters(self.sync))
        self.health.add_source(lambda: {f"kf.{k}": v for k, v in self.kf.rejected.items()}
                               | {"kf.reinitialised": self.kf.reinitialised})
        self.watchdog = Watchdog(self, self.health, self.sync, self.tick)
        poll_clock(self, self._on_clock)
        self.omega = np.zeros(3)   # last valid angular velocity (held over invalid samples)
        self.invalid = 0           # consecutive ticks without a valid IMU + rate sample

    def _on_clock(self, ns: int) -> None:
        if self.watchdog.check(ns):
            self.health.tick(ns)

    def _required(self, ns: int) -> tuple[str, ...]:
        names = (T.SENSORS_IMU.name,) + ((PREVIOUS.name,) if ns > 0 else ())
        return names + (T.SENSORS_CAMERA.name,) if due(ns, self.camera_rate, self.tick) else names

    def _sample(self, topic: str, reads) -> list:
        """Validated vectors (None where rejected); one rejection counted per message."""
        out, first = [], None
        for read, limit in reads:
            try:
                out.append(bounded(read(), topic, limit))
            except MessageError as exc:
                out.append(None)
                first = first or exc
        if first is not None:
            self.health.reject(topic, first)
        return out

    def _on_tick(self, ns: int, msgs: dict) -> None:
        health = self.health
        health.begin(ns)
        self.watchdog.completed(ns)
        imu, rate = msgs[T.SENSORS_IMU.name], msgs.get(PREVIOUS.name)
        accel, gyro = self._sample(T.SENSORS_IMU.name, (
            (lambda: vector3_array(imu.linear_acceleration, T.SENSORS_IMU.name), self.max_accel),
            (lambda: vector3_array(imu.angular_velocity, T.SENSORS_IMU.name), self.max_rate)))
        if rate is not None:
            (omega_hat,) = self._sample(PREVIOUS.name, (
                (lambda: vector3_array(rate.vector, PREVIOUS.name), self.max_rate),))
            self.rates.file_ekf_rate(omega_hat)
        omega = self.rates.correct(gyro)
        gyro_ok = omega is not None
        if accel is not None and omega is not None:
            dt = 0.0 if self.prev_ns is None else (ns - self.prev_ns) * 1e-9
            self.prev_ns = ns           # a skipped sample: the next one predicts over the gap
            self.kf.predict(omega, accel, dt)
        if omega is not None:
            self.omega = omega
        self._count_invalid(accel is not None and gyro_ok)
        cam = msgs.get(T.SENSORS_CAMERA.name)
        p_meas = None if cam is None else health.read(
            T.SENSORS_CAMERA.name, lambda: vector3_array(cam.point, T.SENSORS_CAMERA.name))
        if p_meas is not None:
            self.kf.update(p_meas)
        if self.kf.ready and finite(self.kf.v_b, self.kf.p_bt, self.kf.P[3:6, 3:6]):
            self.out.publish(ns, T.ESTIMATION_BASE_TWIST, self._twist(
                ns, self.kf.v_b, self.omega, accel_ok=accel is not None, gyro_ok=gyro_ok))
            self.out.publish(ns, T.ESTIMATION_TARGET_POSITION, point_msg(ns, "base", self.kf.p_bt))
        health.tick(ns)

    def _count_invalid(self, ok: bool) -> None:
        if not ok:
            self.invalid += 1
            self.health.set("imu", WARN, f"IMU or rate invalid for {self.invalid} samples: "
                                         "estimate held, covariance marked -1")
        elif self.invalid:
            self.invalid = 0
            self.health.clear("imu")

    def _twist(self, ns: int, v_b: np.ndarray, omega: np.ndarray, accel_ok: bool = True,
               gyro_ok: bool = True) -> TwistWithCovarianceStamped:
        msg = TwistWithCovarianceStamped()
        msg.header.stamp, msg.header.frame_id = stamp(ns), "base"
        t = msg.twist.twist
        t.linear.x, t.linear.y, t.linear.z = map(float, v_b)
        t.angular.x, t.angular.y, t.angular.z = map(float, omega)
        cov = np.zeros((6, 6))
        cov[0:3, 0:3] = self.kf.P[3:6, 3:6]              # v_b block of the filter
        cov[3:6, 3:6] = np.eye(3) * self.gyro_var        # gyro white noise per sample
        if not accel_ok:                                 # v_b held: not a fresh estimate
            cov[0:3, 0:3] = np.diag([INVALID_COVARIANCE] * 3)
        if not gyro_ok:                                  # omega_b held
            cov[3:6, 3:6] = np.diag([INVALID_COVARIANCE] * 3)
        msg.twist.covariance = cov.ravel()
        return msg


def main(args=None) -> int:
    return run_main(VelocityKFNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
