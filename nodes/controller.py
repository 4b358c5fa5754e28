"""Controller node (``freeflyer-controller``): the mode-switching controller of Sect. V.

Each tick it gathers (by stamp) the encoders, the attitude and velocity
estimates and the observer's outputs, runs :class:`flight.controller.Controller`
and publishes the decoupled control inputs on ``/control/generalized_forces``,
its set points on ``/control/setpoint`` and, on every change, ``/control/mode``
(transient local). ``/control/mode_request`` (std_msgs/String: NOMINAL, HOLD,
SAFE) asks for a mode; a malformed input drives it to SAFE, which it leaves
only on request.

Parameters: ``controller.*`` (config/controller.yaml), ``robot.*``,
``actuators.*``, ``scenario.*`` (its ``controller`` section: initial mode,
reaction on/off, manoeuvre).
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from std_msgs.msg import String

from flight.controller import Controller, ControllerConfig, ControllerInputs
from flight.dynamics import FlightDynamics
from msgs_py import topics as T
from msgs_py.convert import (GENERALIZED_FORCE_NAMES, SETPOINT_NAMES, MessageError,
                             joint_state_arrays, joint_state_msg, quaternion_array,
                             vector3_array)
from nodes.runtime import (TickOutputs, TickSync, config_section, main as run_main,
                           subscribe_inputs)
from sim_bridge.schema import JOINT_NAMES, ActuatorsConfig, RobotConfig, ScenarioConfig

INPUTS = (T.SENSORS_JOINT_STATES, T.ESTIMATION_ATTITUDE, T.ESTIMATION_BASE_TWIST,
          T.ESTIMATION_TARGET_POSITION, T.OBSERVER_STATUS, T.OBSERVER_CONTACT,
          T.OBSERVER_RESIDUAL_JOINTS)


class ControllerNode(Node):
    def __init__(self):
        super().__init__("controller", automatically_declare_parameters_from_overrides=True)
        scenario = ScenarioConfig.from_fields(config_section(self, "scenario", ""))
        cfg = ControllerConfig.from_fields(config_section(self, "controller"),
                                           scenario.controller)
        dyn = FlightDynamics(RobotConfig.from_fields(config_section(self, "robot")),
                             ActuatorsConfig.from_fields(config_section(self, "actuators")).vscmg)
        self.controller = Controller(cfg, dyn, scenario.controller)
        self.last_good: ControllerInputs | None = None
        self.rejected = 0

        self.out = TickOutputs(self, (T.CONTROL_GENERALIZED_FORCES, T.CONTROL_SETPOINT))
        self.pub_mode = self.create_publisher(T.CONTROL_MODE.type, T.CONTROL_MODE.name,
                                              T.CONTROL_MODE.qos)
        self.sync = TickSync(lambda ns: tuple(t.name for t in INPUTS), self._on_tick,
                             self.out.repeat)
        subscribe_inputs(self, INPUTS, self.sync)
        self.create_subscription(T.CONTROL_MODE_REQUEST.type, T.CONTROL_MODE_REQUEST.name,
                                 self._on_request, T.CONTROL_MODE_REQUEST.qos)
        self._publish_mode()

    def _inputs(self, ns: int, m: dict) -> ControllerInputs:
        q, qd = joint_state_arrays(m[T.SENSORS_JOINT_STATES.name], JOINT_NAMES,
                                   ("position", "velocity"), T.SENSORS_JOINT_STATES.name)
        twist = m[T.ESTIMATION_BASE_TWIST.name].twist.twist
        status = m[T.OBSERVER_STATUS.name].status
        (tau_star,) = joint_state_arrays(m[T.OBSERVER_RESIDUAL_JOINTS.name], JOINT_NAMES,
                                         ("effort",), T.OBSERVER_RESIDUAL_JOINTS.name)
        return ControllerInputs(
            t=ns * 1e-9,
            q_tb=quaternion_array(m[T.ESTIMATION_ATTITUDE.name].quaternion,
                                  T.ESTIMATION_ATTITUDE.name),
            p_bt_b=vector3_array(m[T.ESTIMATION_TARGET_POSITION.name].point,
                                 T.ESTIMATION_TARGET_POSITION.name),
            v_b=vector3_array(twist.linear, T.ESTIMATION_BASE_TWIST.name),
            omega_b=vector3_array(twist.angular, T.ESTIMATION_BASE_TWIST.name),
            q=q, qd=qd,
            contact=bool(status) and status[0].level != DiagnosticStatus.OK,
            f_ext_t_hat=vector3_array(m[T.OBSERVER_CONTACT.name].wrench.force,
                                      T.OBSERVER_CONTACT.name),
            tau_ext_star_hat=tau_star,
            contact_isolated=m[T.OBSERVER_CONTACT.name].header.frame_id != "none")

    def _on_tick(self, ns: int, msgs: dict) -> None:
        try:
            u = self._inputs(ns, msgs)
            self.last_good = u
        except MessageError as exc:
            self.rejected += 1
            self.get_logger().error(f"invalid input at t={ns * 1e-9:.3f} s: {exc}; going SAFE")
            if self.last_good is None:
                return
            u = ControllerInputs(**{**self.last_good.__dict__, "t": ns * 1e-9,
                                    "inputs_ok": False})
        out = self.controller.step(u)
        self.out.publish(ns, T.CONTROL_GENERALIZED_FORCES, joint_state_msg(
            ns, GENERALIZED_FORCE_NAMES, effort=np.concatenate([out.f_t, out.m_star])))
        self.out.publish(ns, T.CONTROL_SETPOINT, joint_state_msg(
            ns, SETPOINT_NAMES, position=np.concatenate([out.p_tc_d, out.q_d])))
        if out.mode_changed:
            self.get_logger().info(f"mode {out.mode.value} at t={ns * 1e-9:.3f} s")
            self._publish_mode()

    def _on_request(self, msg: String) -> None:
        healthy = self.last_good is not None
        if self.controller.request(msg.data.strip().upper(), inputs_ok=healthy):
            self.get_logger().info(f"mode request '{msg.data}' granted")
            self._publish_mode()
        else:
            self.get_logger().warning(f"mode request '{msg.data}' refused in mode "
                                      f"{self.controller.logic.mode.value}")

    def _publish_mode(self) -> None:
        self.pub_mode.publish(String(data=self.controller.logic.mode.value))


def main(args=None) -> int:
    return run_main(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
