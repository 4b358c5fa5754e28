"""Controller node (``freeflyer-controller``): the mode-switching controller of Sect. V.

Each tick it gathers (by stamp) the encoders, the attitude and velocity
estimates and the observer's outputs, runs :class:`flight.controller.Controller`
and publishes the decoupled control inputs on ``/control/generalized_forces``,
its set points on ``/control/setpoint`` and, on every change, ``/control/mode``
(transient local). ``/control/mode_request`` (std_msgs/String: NOMINAL, HOLD,
SAFE) asks for a mode.

SAFE (zero thrust, attitude-rate damping, joints braked) is entered on any
fault, and left only on an explicit request once the inputs are healthy
(:class:`flight.reaction.ModeLogic` refuses otherwise):

* an invalid input (NaN/Inf, wrong size, beyond range, the velocity KF's
  "no estimate" covariance marker): the last valid state with this tick's
  valid parts; the rate of an invalid part counts as zero, so SAFE damps only
  what is measured (a damping torque from a held rate would become a constant
  torque that spins the light wrist up);
* a sensor fault reported by the observer (``sensor_fault`` in
  ``/observer/status``);
* stale inputs (watchdog, nodes/health.py): the clock ``stale_ticks`` ticks
  past the last complete tick; the node then answers every clock tick itself
  with zero commands (no fresh rate to damp with), so that the lockstep goes on.

Parameters: ``controller.*`` (config/controller.yaml), ``robot.*``,
``actuators.*``, ``plant.*`` (the tick), ``scenario.*`` (its ``controller``
section: initial mode, reaction on/off, manoeuvre), ``stale_ticks``.
"""
from __future__ import annotations

import numpy as np
from rclpy.node import Node
from std_msgs.msg import String

from flight.controller import Controller, ControllerConfig, ControllerInputs
from flight.dynamics import FlightDynamics
from flight.reaction import Mode
from msgs_py import topics as T
from msgs_py.convert import (GENERALIZED_FORCE_NAMES, SETPOINT_NAMES, MessageError,
                             joint_state_arrays, joint_state_msg, quaternion_array,
                             vector3_array)
from nodes.health import (WARN, Health, Watchdog, bounded, finite, first_status,
                          observer_contact, observer_sensor_fault, tick_sync_counters,
                          twist_marked_invalid, watch_clock)
from nodes.parameters import config_section
from nodes.process import main as run_main
from nodes.tick_sync import TickSync
from nodes.transport import LocalBus, TickOutputs, subscribe_inputs
from sim_bridge.schema import (JOINT_NAMES, ActuatorsConfig, PlantConfig, RobotConfig,
                               ScenarioConfig)

INPUTS = (T.SENSORS_JOINT_STATES, T.ESTIMATION_ATTITUDE, T.ESTIMATION_BASE_TWIST,
          T.ESTIMATION_TARGET_POSITION, T.OBSERVER_STATUS, T.OBSERVER_CONTACT,
          T.OBSERVER_RESIDUAL_JOINTS)


class ControllerNode(Node):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("controller", automatically_declare_parameters_from_overrides=True,
                         **node_options)
        scenario = ScenarioConfig.from_fields(config_section(self, "scenario", ""))
        cfg = ControllerConfig.from_fields(config_section(self, "controller"),
                                           scenario.controller)
        dyn = FlightDynamics(RobotConfig.from_fields(config_section(self, "robot")),
                             ActuatorsConfig.from_fields(config_section(self, "actuators")).vscmg)
        self.controller = Controller(cfg, dyn, scenario.controller)
        self.tick = PlantConfig.from_fields(config_section(self, "plant")).tick_ns
        self.last_good: ControllerInputs | None = None
        self.healthy = False        # the last tick's inputs: all valid, fresh, no sensor fault
        self.answered_ns = -1       # last tick the watchdog answered (inputs stale)
        self.safe_reason = ""

        self.out = TickOutputs(self, (T.CONTROL_GENERALIZED_FORCES, T.CONTROL_SETPOINT), bus)
        self.pub_mode = self.create_publisher(T.CONTROL_MODE.type, T.CONTROL_MODE.name,
                                              T.CONTROL_MODE.qos)
        self.sync = TickSync(lambda ns: tuple(t.name for t in INPUTS), self._on_tick,
                             self.out.repeat)
        subscribe_inputs(self, INPUTS, self.sync, bus)
        self.create_subscription(T.CONTROL_MODE_REQUEST.type, T.CONTROL_MODE_REQUEST.name,
                                 self._on_request, T.CONTROL_MODE_REQUEST.qos)
        self.health = Health(self)
        self.health.add_source(tick_sync_counters(self.sync))
        self.watchdog = Watchdog(self, self.health, self.sync, self.tick)
        watch_clock(self, self._on_clock)
        self._publish_mode()

    # ---------------------------------------------------------------- inputs
    def _inputs(self, ns: int, m: dict) -> tuple[ControllerInputs | None, dict, str | None]:
        """(inputs, rejected inputs by topic, the observer's sensor fault or None).

        With rejected inputs the state is the last valid one with this tick's valid parts,
        and the rates of an invalid part zero (SAFE then damps only what it measures);
        None when there has never been a valid tick.
        """
        bad: dict[str, MessageError] = {}

        def read(topic: str, fn):
            try:
                return fn()
            except MessageError as exc:
                bad[topic] = exc
                return None

        JS, ATT, TW, TP = (T.SENSORS_JOINT_STATES.name, T.ESTIMATION_ATTITUDE.name,
                           T.ESTIMATION_BASE_TWIST.name, T.ESTIMATION_TARGET_POSITION.name)
        ST, CO, RJ = T.OBSERVER_STATUS.name, T.OBSERVER_CONTACT.name, T.OBSERVER_RESIDUAL_JOINTS.name
        joints = read(JS, lambda: [bounded(a, JS) for a in joint_state_arrays(
            m[JS], JOINT_NAMES, ("position", "velocity"), JS)])
        q_tb = read(ATT, lambda: quaternion_array(m[ATT].quaternion, ATT))
        p_bt = read(TP, lambda: bounded(vector3_array(m[TP].point, TP), TP))
        twist = read(TW, lambda: self._twist(m[TW]))
        status = read(ST, lambda: first_status(m[ST], ST))
        f_hat = read(CO, lambda: bounded(vector3_array(m[CO].wrench.force, CO), CO))
        tau_star = read(RJ, lambda: bounded(joint_state_arrays(
            m[RJ], JOINT_NAMES, ("effort",), RJ)[0], RJ))
        fault = observer_sensor_fault(status) if status is not None else None
        if not bad:
            u = ControllerInputs(
                t=ns * 1e-9, q_tb=q_tb, p_bt_b=p_bt, v_b=twist[0], omega_b=twist[1],
                q=joints[0], qd=joints[1], contact=observer_contact(status),
                f_ext_t_hat=f_hat, tau_ext_star_hat=tau_star,
                contact_isolated=m[CO].header.frame_id != "none", inputs_ok=fault is None)
            self.last_good = u
            return u, bad, fault
        if self.last_good is None:
            return None, bad, fault
        g = self.last_good
        return ControllerInputs(
            t=ns * 1e-9, q_tb=g.q_tb if q_tb is None else q_tb,
            p_bt_b=g.p_bt_b if p_bt is None else p_bt,
            v_b=g.v_b if twist is None else twist[0],
            omega_b=np.zeros(3) if twist is None else twist[1],
            q=g.q if joints is None else joints[0],
            qd=np.zeros(len(JOINT_NAMES)) if joints is None else joints[1],
            contact=False, f_ext_t_hat=np.zeros(3), tau_ext_star_hat=np.zeros(len(JOINT_NAMES)),
            contact_isolated=False, inputs_ok=False), bad, fault

    @staticmethod
    def _twist(msg) -> tuple[np.ndarray, np.ndarray]:
        TW = T.ESTIMATION_BASE_TWIST.name
        linear_held, angular_held = twist_marked_invalid(msg)
        if linear_held or angular_held:
            raise MessageError(f"{TW}: invalid marker (covariance -1: "
                               f"{'v_b' if linear_held else ''}{' ' if linear_held and angular_held else ''}"
                               f"{'omega_b' if angular_held else ''} held by the velocity KF)")
        t = msg.twist.twist
        return (bounded(vector3_array(t.linear, TW), TW), bounded(vector3_array(t.angular, TW), TW))

    # ------------------------------------------------------------------ ticks
    def _on_tick(self, ns: int, msgs: dict) -> None:
        if not self.watchdog.open_tick(ns, self.answered_ns):
            return                            # inputs came after the watchdog answered
        health = self.health
        u, bad, fault = self._inputs(ns, msgs)
        for topic, exc in bad.items():
            health.reject(topic, exc)
        self.healthy = not bad and fault is None
        why = (f"invalid input {', '.join(sorted(bad))}" if bad
               else f"observer sensor fault {fault}" if fault else "")
        if u is None:
            self._answer_without_state(ns, why or "no valid input yet")
        else:
            self._step(ns, u, why)
        health.tick(ns)

    def _on_clock(self, ns: int) -> None:
        """Watchdog: inputs stale at this clock tick: SAFE, and answer the tick (zero
        commands: no fresh rate to damp with) so that the lockstep goes on."""
        if not self.watchdog.stale_tick(ns, self.answered_ns):
            return
        self.answered_ns = ns
        self.healthy = False
        self._answer_without_state(ns, "inputs stale")
        self.health.tick(ns)

    def _step(self, ns: int, u: ControllerInputs, why: str) -> None:
        out = self.controller.step(u)
        if not finite(out.f_t, out.m_star, out.p_tc_d, out.q_d):
            self.health.count("nonfinite_outputs")
            self.controller.logic.step(u.t, False, False, False)
            self._publish(ns, np.zeros(3), np.zeros(3 + len(JOINT_NAMES)))
            self._mode_changed(ns, "non-finite control output")
            return
        self._publish(ns, out.f_t, out.m_star, out.p_tc_d, out.q_d)
        if out.mode_changed:
            self._mode_changed(ns, why)

    def _answer_without_state(self, ns: int, why: str) -> None:
        """SAFE with nothing to measure: zero thrust, zero torques."""
        before = self.controller.logic.mode
        self.controller.logic.step(ns * 1e-9, False, False, False)
        c = self.controller
        setpoint = (c.p_tc_d, c.q_d) if c.initialised else (None, None)
        self._publish(ns, np.zeros(3), np.zeros(3 + len(JOINT_NAMES)), *setpoint)
        if self.controller.logic.mode is not before:
            self._mode_changed(ns, why)

    def _publish(self, ns: int, f_t, m_star, p_tc_d=None, q_d=None) -> None:
        self.out.publish(ns, T.CONTROL_GENERALIZED_FORCES, joint_state_msg(
            ns, GENERALIZED_FORCE_NAMES, effort=np.concatenate([f_t, m_star])))
        if p_tc_d is not None and finite(p_tc_d, q_d):
            self.out.publish(ns, T.CONTROL_SETPOINT, joint_state_msg(
                ns, SETPOINT_NAMES, position=np.concatenate([p_tc_d, q_d])))

    def _mode_changed(self, ns: int, why: str) -> None:
        mode = self.controller.logic.mode
        self.get_logger().info(f"mode {mode.value} at t={ns * 1e-9:.3f} s"
                               + (f": {why}" if why and mode is Mode.SAFE else ""))
        if mode is Mode.SAFE:
            self.safe_reason = why
            self.health.set("mode", WARN, f"SAFE since t={ns * 1e-9:.3f} s ({why}); leaves "
                                          "only on request")
        else:
            self.health.clear("mode")
        self._publish_mode()

    # -------------------------------------------------------------- requests
    def _on_request(self, msg: String) -> None:
        healthy = self.healthy and not self.watchdog.stale
        wanted = msg.data.strip().upper() if isinstance(msg.data, str) else ""
        if self.controller.request(wanted, inputs_ok=healthy):
            self.get_logger().info(f"mode request '{msg.data}' granted")
            if self.controller.logic.mode is not Mode.SAFE:
                self.health.clear("mode")
            self._publish_mode()
        else:
            self.health.count("refused_requests")
            self.get_logger().warning(
                f"mode request {msg.data[:40]!r} refused in mode "
                f"{self.controller.logic.mode.value}"
                + ("" if healthy else " (inputs not healthy)"))

    def _publish_mode(self) -> None:
        mode = self.controller.logic.mode.value
        self.health.flags["mode"] = mode
        self.pub_mode.publish(String(data=mode))


def main(args=None) -> int:
    return run_main(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
