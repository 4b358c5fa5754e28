"""Sensors node (``freeflyer-sensors``): the plant's truth through the sensor models.

Takes the tick's ``/truth/base_odom``, ``/truth/base_accel``,
``/truth/joint_states`` and ``/truth/vscmg`` (gathered by stamp), samples
``sim_bridge.sensors.SensorSuite`` and publishes ``/sensors/*`` stamped with
the tick: IMU, encoders/joint velocity/torque sensors and VSCMG tachometers at
200 Hz, star tracker and camera at 3 Hz. The sensors node is part of the
simulated world: it is the only consumer of ``/truth/*`` besides the recorder.

The scenario's sensor faults (``sensor_dropout``, ``encoder_stuck``,
``encoder_bias``: :mod:`sim_bridge.faults`) are applied to the samples; a
dropped-out sensor's message still goes out, every value NaN (the invalid
measurement marker), as do all of them when the tick's truth is unusable, so
the lockstep never waits on this node. Active faults are reported on
``/diagnostics`` (WARN).

Parameters: ``sensors.*`` (config/sensors.yaml), ``plant.*`` (the tick rate),
``actuators.*`` (the VSCMG count) and ``scenario.*`` (the seed, mandatory).
"""
from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Imu

from msgs_py import topics as T
from msgs_py.convert import (MessageError, joint_state_arrays, joint_state_msg,
                             odometry_arrays, point_msg, quaternion_msg, stamp, vector3_array)
from nodes.health import WARN, Health, tick_sync_counters, topic_of
from nodes.parameters import config_section
from nodes.process import main as run_main
from nodes.tick_sync import TickSync
from nodes.transport import LocalBus, TickOutputs, subscribe_inputs
from sim_bridge.clock import due
from sim_bridge.faults import SensorFaults
from sim_bridge.schema import (JOINT_NAMES, ActuatorsConfig, PlantConfig, ScenarioConfig,
                               SensorsConfig)
from sim_bridge.sensors import Measurements, SensorSuite, TrueSignals

INPUTS = (T.TRUTH_BASE_ODOM, T.TRUTH_BASE_ACCEL, T.TRUTH_JOINT_STATES, T.TRUTH_VSCMG)


class SensorsNode(Node):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("sensors", automatically_declare_parameters_from_overrides=True,
                         **node_options)
        cfg = SensorsConfig.from_fields(config_section(self, "sensors"))
        plant = PlantConfig.from_fields(config_section(self, "plant"))
        vscmg = ActuatorsConfig.from_fields(config_section(self, "actuators")).vscmg
        scenario = ScenarioConfig.from_fields(config_section(self, "scenario", ""))
        self.suite = SensorSuite(cfg, scenario.seed, plant.control_rate)
        self.faults = SensorFaults(scenario)
        self.cfg = cfg
        self.encoder_names = vscmg.encoder_names
        self.n_vscmg = vscmg.count
        dt = plant.dt
        self.gyro_var = (cfg.gyro["sigma_noise"] ** 2) / dt        # per-sample variances
        self.accel_var = (cfg.accelerometer["sigma_noise"] ** 2) / dt

        self.out = TickOutputs(self, (T.SENSORS_IMU, T.SENSORS_STAR_TRACKER, T.SENSORS_CAMERA,
                                      T.SENSORS_JOINT_STATES, T.SENSORS_VSCMG), bus)
        self.sync = TickSync(lambda ns: tuple(t.name for t in INPUTS), self._on_tick,
                             self.out.repeat)
        subscribe_inputs(self, INPUTS, self.sync, bus)
        self.health = Health(self)
        self.health.add_source(tick_sync_counters(self.sync))

    def _truth(self, msgs: dict) -> TrueSignals:
        p, q, _v, w = odometry_arrays(msgs[T.TRUTH_BASE_ODOM.name], T.TRUTH_BASE_ODOM.name)
        accel = msgs[T.TRUTH_BASE_ACCEL.name].accel
        qj, qd, tau = joint_state_arrays(msgs[T.TRUTH_JOINT_STATES.name], JOINT_NAMES,
                                         ("position", "velocity", "effort"),
                                         T.TRUTH_JOINT_STATES.name)
        ang, rate = joint_state_arrays(msgs[T.TRUTH_VSCMG.name], self.encoder_names,
                                       ("position", "velocity"), T.TRUTH_VSCMG.name)
        n = self.n_vscmg
        return TrueSignals(q_tb=q, p_tb_t=p, omega_b=w,
                           specific_force_b=vector3_array(accel.linear, T.TRUTH_BASE_ACCEL.name),
                           q=qj, qd=qd, tau=tau, gimbal_angles=ang[:n], gimbal_rates=rate[:n],
                           wheel_angles=ang[n:], wheel_speeds=rate[n:])

    def _on_tick(self, ns: int, msgs: dict) -> None:
        self.health.begin(ns)
        try:
            truth = self._truth(msgs)
        except MessageError as exc:
            # No truth, no measurement: every sensor reports invalid (NaN) for this tick.
            self.health.reject(topic_of(exc, "truth"), exc)
            self._publish(ns, self._invalid(ns))
            self.health.tick(ns)
            return
        m = self.suite.sample(ns, truth)
        active = self.faults.active(ns)
        if active or self.health.active("faults"):
            self._report_faults(active)
            m = self.faults.apply(ns, m)
        self._publish(ns, m)
        self.health.tick(ns)

    def _report_faults(self, active) -> None:
        if active:
            self.health.set("faults", WARN, "injected: " + ", ".join(f.describe() for f in active))
            self.health.flags["injected_faults"] = ",".join(f.name for f in active)
        else:
            self.health.clear("faults")
            self.health.flags.pop("injected_faults", None)

    def _invalid(self, ns: int) -> Measurements:
        """Every sensor's invalid-measurement marker (NaN), 3 Hz sensors on their ticks."""
        nan = np.full(3, np.nan)
        n, k = len(JOINT_NAMES), self.n_vscmg
        tick = self.suite.tick
        return Measurements(
            omega_m=nan, accel_m=nan,
            star_tracker=(np.full(4, np.nan) if due(ns, self.cfg.star_tracker["rate"], tick)
                          else None),
            camera=nan if due(ns, self.cfg.camera["rate"], tick) else None,
            q_m=np.full(n, np.nan), qd_m=np.full(n, np.nan), tau_m=np.full(n, np.nan),
            gimbal_angles_m=np.full(k, np.nan), gimbal_rates_m=np.full(k, np.nan),
            wheel_angles_m=np.full(k, np.nan), wheel_speeds_m=np.full(k, np.nan))

    def _publish(self, ns: int, m: Measurements) -> None:
        out = self.out                      # the attitude EKF's inputs first, then the KF's
        if m.star_tracker is not None:
            out.publish(ns, T.SENSORS_STAR_TRACKER, quaternion_msg(ns, "world", m.star_tracker))
        out.publish(ns, T.SENSORS_IMU, self._imu(ns, m))
        if m.camera is not None:
            out.publish(ns, T.SENSORS_CAMERA, point_msg(ns, "base", m.camera))
        out.publish(ns, T.SENSORS_JOINT_STATES,
                    joint_state_msg(ns, JOINT_NAMES, m.q_m, m.qd_m, m.tau_m))
        out.publish(ns, T.SENSORS_VSCMG, joint_state_msg(
            ns, self.encoder_names, np.concatenate([m.gimbal_angles_m, m.wheel_angles_m]),
            np.concatenate([m.gimbal_rates_m, m.wheel_speeds_m])))

    def _imu(self, ns: int, m: Measurements) -> Imu:
        msg = Imu()
        msg.header.stamp, msg.header.frame_id = stamp(ns), "base"
        msg.orientation_covariance[0] = -1.0                    # no orientation (ICD)
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = map(
            float, m.omega_m)
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = map(
            float, m.accel_m)
        for i in (0, 4, 8):
            msg.angular_velocity_covariance[i] = self.gyro_var
            msg.linear_acceleration_covariance[i] = self.accel_var
        return msg


def main(args=None) -> int:
    return run_main(SensorsNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
