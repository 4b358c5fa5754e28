"""Collision observer and isolator node (``freeflyer-observer``), Sect. IV.

Each tick it gathers (by stamp) the encoders, joint velocities and torque
sensors, the VSCMG tachometers, the attitude and velocity estimates, and the
base force the allocator commanded for the previous tick (the one applied over
the step just ended), updates :class:`flight.observer.MomentumObserver`
(Eq. 20a, 72, 20c), detects (Eq. 22) and, while a contact is detected,
isolates it (Eq. 26-30, averaged over the contact episode by
:class:`flight.isolation.ContactTracker`) and reconstructs the force (Eq. 25). It publishes
the ICD's ``/observer/*`` topics every tick. Inputs are measurements and
estimates only, never ``/truth/*``.

When a contact is detected but not isolated, ``/observer/contact`` carries the
translational residual f̂_ext,t (Eq. 20a) with ``frame_id=none``.

Parameters: ``observer.*`` (config/observer.yaml), ``robot.*``, ``actuators.*``,
``plant.*`` (the tick).
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from flight.dynamics import FlightDynamics
from flight.isolation import ContactTracker, Isolator
from flight.observer import MomentumObserver, ObserverConfig, ObserverInputs
from msgs_py import topics as T
from msgs_py.convert import (MessageError, joint_state_arrays, joint_state_msg, point_msg,
                             quaternion_array, stamp, stamp_ns, vector3_array, vector_msg,
                             wrench_msg)
from nodes.runtime import (TickOutputs, TickSync, config_section, main as run_main,
                           subscribe_inputs)
from sim_bridge.clock import tick_ns
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import JOINT_NAMES, ActuatorsConfig, PlantConfig, RobotConfig

INPUTS = (T.SENSORS_JOINT_STATES, T.SENSORS_VSCMG, T.ESTIMATION_ATTITUDE,
          T.ESTIMATION_BASE_TWIST)
PREVIOUS = T.ACTUATORS_BASE_WRENCH   # filed one tick later: the command held over the step


class ObserverNode(Node):
    def __init__(self):
        super().__init__("observer", automatically_declare_parameters_from_overrides=True)
        self.cfg = ObserverConfig.from_fields(config_section(self, "observer"))
        robot = RobotConfig.from_fields(config_section(self, "robot"))
        self.vscmg = ActuatorsConfig.from_fields(config_section(self, "actuators")).vscmg
        self.tick = tick_ns(PlantConfig.from_fields(config_section(self, "plant")).control_rate)
        self.dyn = FlightDynamics(robot, self.vscmg)
        self.observer = MomentumObserver(self.dyn, self.cfg)
        self.tracker = ContactTracker(Isolator(robot, self.cfg.isolation))
        self.rejected = 0
        outputs = (T.OBSERVER_RESIDUAL_MOMENTUM, T.OBSERVER_RESIDUAL_JOINTS,
                   T.OBSERVER_RESIDUAL_FORCE, T.OBSERVER_STATUS, T.OBSERVER_CONTACT,
                   T.OBSERVER_CONTACT_POINT)
        self.out = TickOutputs(self, outputs)
        self.sync = TickSync(self._required, self._on_tick, self.out.repeat)
        subscribe_inputs(self, INPUTS, self.sync)
        self.create_subscription(PREVIOUS.type, PREVIOUS.name, self._on_previous, PREVIOUS.qos)

    def _required(self, ns: int) -> tuple[str, ...]:
        names = tuple(t.name for t in INPUTS)
        return names + (PREVIOUS.name,) if ns > 0 else names

    def _on_previous(self, msg) -> None:
        self.sync.add(PREVIOUS.name, stamp(stamp_ns(msg.header.stamp) + self.tick), msg)

    def _inputs(self, m: dict) -> ObserverInputs:
        k = self.vscmg.count
        q, qd, tau = joint_state_arrays(m[T.SENSORS_JOINT_STATES.name], JOINT_NAMES,
                                        ("position", "velocity", "effort"),
                                        T.SENSORS_JOINT_STATES.name)
        angles, rates = joint_state_arrays(m[T.SENSORS_VSCMG.name], self.vscmg.encoder_names,
                                           ("position", "velocity"), T.SENSORS_VSCMG.name)
        twist = m[T.ESTIMATION_BASE_TWIST.name].twist.twist
        wrench = m.get(PREVIOUS.name)
        f_b = (vector3_array(wrench.wrench.force, PREVIOUS.name) if wrench is not None
               else np.zeros(3))
        return ObserverInputs(
            q_arm=q, qd_arm=qd,
            omega_b=vector3_array(twist.angular, T.ESTIMATION_BASE_TWIST.name),
            R_tb=quat_to_matrix(quaternion_array(m[T.ESTIMATION_ATTITUDE.name].quaternion,
                                                 T.ESTIMATION_ATTITUDE.name)),
            v_b=vector3_array(twist.linear, T.ESTIMATION_BASE_TWIST.name),
            tau=tau, f_b=f_b, gamma=angles[:k], gamma_dot=rates[:k], omega_w=rates[k:])

    def _on_tick(self, ns: int, msgs: dict) -> None:
        try:
            u = self._inputs(msgs)
        except MessageError as exc:
            self.rejected += 1
            self.get_logger().error(f"rejected input at t={ns * 1e-9:.3f} s: {exc}")
            return
        obs = self.observer
        obs.update(ns * 1e-9, u)
        detection = obs.detect()
        iso = self.tracker.update(self.dyn, u.R_tb, obs.m_ext_c_hat, obs.tau_ext_star_hat,
                                  detection.collision)
        body, point, force = iso.body, iso.point_i, iso.f_ext_t
        if detection.collision and body == "none":
            force = obs.f_ext_t_hat                  # detected, not isolated: Eq. 20a
        out = self.out
        out.publish(ns, T.OBSERVER_RESIDUAL_MOMENTUM, vector_msg(ns, "base", obs.m_ext_c_hat))
        out.publish(ns, T.OBSERVER_RESIDUAL_JOINTS,
                    joint_state_msg(ns, JOINT_NAMES, effort=obs.tau_ext_star_hat))
        out.publish(ns, T.OBSERVER_RESIDUAL_FORCE, vector_msg(ns, "world", obs.f_ext_t_hat))
        out.publish(ns, T.OBSERVER_STATUS, self._status(ns, detection, body))
        out.publish(ns, T.OBSERVER_CONTACT, wrench_msg(ns, body, force))
        out.publish(ns, T.OBSERVER_CONTACT_POINT, point_msg(ns, body, point))

    def _status(self, ns: int, detection, body: str) -> DiagnosticArray:
        obs = self.observer
        values = {**{f"m_ext_c.{'xyz'[i]}": obs.m_ext_c_hat[i] for i in range(3)},
                  **{f"tau_ext_star.joint_{i + 1}": obs.tau_ext_star_hat[i]
                     for i in range(len(JOINT_NAMES))}}
        status = DiagnosticStatus(name="collision_observer", hardware_id="freeflyer")
        if detection.collision:
            status.level = DiagnosticStatus.WARN
            status.message = (f"contact on {body}" if body != "none"
                              else "contact detected, not isolated")
            status.values = [KeyValue(key=k, value=f"{values[k]:.4g}")
                             for k in detection.components()]
        else:
            status.level = DiagnosticStatus.OK
            status.message = "no contact"
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = stamp(ns)
        return msg


def main(args=None) -> int:
    return run_main(ObserverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
