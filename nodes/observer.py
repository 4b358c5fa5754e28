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

Sensor faults (ours, :mod:`flight.fdir` says what can and cannot be told
apart): before a sample is used, the observer checks that its inputs are valid
(no NaN/Inf, sizes, within range; the base twist not marked "no estimate" by
the velocity KF) and that each encoder agrees with its joint-velocity sensor
(:class:`flight.fdir.EncoderCheck`). While a fault is flagged, detection is
suppressed on the components it affects: an invalid joint sample, gyro, base
twist or commanded force, or an inconsistent encoder, suspends every residual
(held at zero); an invalid VSCMG sample masks m̂_ext,c only (the last valid
VSCMG sample keeps the joint residuals exact). ``/observer/status`` stays as
the ICD has it (WARN = contact detected, with the residual components above
threshold, ``m_ext_c.*`` and ``tau_ext_star.*``, as key/values); a sensor
fault adds ``sensor fault: ...; detection suppressed on ...`` to the message
and the keys ``sensor_fault`` (e.g. ``encoder.joint_3``, ``gyro``) and
``suppressed``, and is WARN on ``/diagnostics``. When the
fault clears the residuals restart from zero (a contact still there is seen
again within ~1/K). The same is reported on ``/diagnostics``.

Parameters: ``observer.*`` (config/observer.yaml), ``robot.*``, ``actuators.*``,
``plant.*`` (the tick), ``stale_ticks``.
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from flight.dynamics import FlightDynamics
from flight.fdir import EncoderCheck
from flight.isolation import ContactTracker, Isolator
from flight.observer import Detection, MomentumObserver, ObserverConfig, ObserverInputs
from msgs_py import topics as T
from msgs_py.convert import (joint_state_arrays, joint_state_msg, point_msg,
                             quaternion_array, stamp, vector3_array, vector_msg,
                             wrench_msg)
from nodes.health import (SENSOR_FAULT_KEY, WARN, Health, Watchdog, bounded, finite,
                          poll_clock, tick_sync_counters, twist_marked_invalid)
from nodes.parameters import config_section
from nodes.process import main as run_main
from nodes.tick_sync import TickSync
from nodes.transport import LocalBus, TickOutputs, subscribe_inputs
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import JOINT_NAMES, ActuatorsConfig, PlantConfig, RobotConfig

INPUTS = (T.SENSORS_JOINT_STATES, T.SENSORS_VSCMG, T.ESTIMATION_ATTITUDE,
          T.ESTIMATION_BASE_TWIST)
PREVIOUS = T.ACTUATORS_BASE_WRENCH   # filed one tick later: the command held over the step


class ObserverNode(Node):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("observer", automatically_declare_parameters_from_overrides=True,
                         **node_options)
        self.cfg = ObserverConfig.from_fields(config_section(self, "observer"))
        robot = RobotConfig.from_fields(config_section(self, "robot"))
        self.vscmg = ActuatorsConfig.from_fields(config_section(self, "actuators")).vscmg
        self.tick = PlantConfig.from_fields(config_section(self, "plant")).tick_ns
        self.dyn = FlightDynamics(robot, self.vscmg)
        self.observer = MomentumObserver(self.dyn, self.cfg)
        self.tracker = ContactTracker(Isolator(robot, self.cfg.isolation))
        self.encoders = EncoderCheck(self.cfg.sensor_faults, len(JOINT_NAMES))
        self.suspended = False          # a sensor fault holds every residual at zero
        self.m_masked = False           # the VSCMG sample is invalid: m_ext_c not detected
        self._fault_keys: set[str] = set()
        self._last_vscmg = None
        self._last_R_tb = None
        outputs = (T.OBSERVER_RESIDUAL_MOMENTUM, T.OBSERVER_RESIDUAL_JOINTS,
                   T.OBSERVER_RESIDUAL_FORCE, T.OBSERVER_STATUS, T.OBSERVER_CONTACT,
                   T.OBSERVER_CONTACT_POINT)
        self.out = TickOutputs(self, outputs, bus)
        self.sync = TickSync(self._required, self._on_tick, self.out.repeat)
        subscribe_inputs(self, INPUTS, self.sync, bus)
        subscribe_inputs(self, (PREVIOUS,), self.sync, bus, delay_ns=self.tick)
        self.health = Health(self)
        self.health.add_source(tick_sync_counters(self.sync))
        self.watchdog = Watchdog(self, self.health, self.sync, self.tick)
        poll_clock(self, self._on_clock)

    def _on_clock(self, ns: int) -> None:
        if self.watchdog.check(ns):
            self.health.tick(ns)

    def _required(self, ns: int) -> tuple[str, ...]:
        names = tuple(t.name for t in INPUTS)
        return names + (PREVIOUS.name,) if ns > 0 else names

    def _inputs(self, ns: int, m: dict) -> tuple[ObserverInputs | None, dict[str, str], bool]:
        """The tick's inputs; the sensor faults found (key -> text), which suspend every
        residual; and whether m_ext_c is masked (VSCMG sample invalid: the last valid one is
        used, which is exact for the joint residuals, Eq. 20c, and wrong for Eq. 72)."""
        k, faults, masked = self.vscmg.count, {}, False
        JS, VS, TW, ATT = (T.SENSORS_JOINT_STATES.name, T.SENSORS_VSCMG.name,
                           T.ESTIMATION_BASE_TWIST.name, T.ESTIMATION_ATTITUDE.name)
        js = self.health.read(JS, lambda: [bounded(a, JS) for a in joint_state_arrays(
            m[JS], JOINT_NAMES, ("position", "velocity", "effort"), JS)])
        if js is None:
            faults["joint_states"] = "joint sensors invalid"
            self.encoders.reset()
        vs = self.health.read(VS, lambda: joint_state_arrays(
            m[VS], self.vscmg.encoder_names, ("position", "velocity"), VS))
        if vs is not None:
            vs = self.health.read(VS, lambda: (bounded(vs[0][:k], VS), bounded(vs[1], VS)))
        if vs is not None:
            self._last_vscmg = vs
        elif self._last_vscmg is not None:
            masked, vs = True, self._last_vscmg
        else:
            faults["vscmg"] = "VSCMG tachometers invalid"
        twist_msg = m[TW]
        velocity = twist_msg.twist.twist
        twist = self.health.read(TW, lambda: (bounded(vector3_array(velocity.linear, TW), TW),
                                              bounded(vector3_array(velocity.angular, TW), TW)))
        if twist is None:
            faults["base_twist"] = "base rate estimate invalid"
        elif twist_marked_invalid(twist_msg)[1]:
            faults["gyro"] = "gyro invalid (rate held by the estimators)"
        R_tb = self.health.read(
            ATT, lambda: quat_to_matrix(quaternion_array(m[ATT].quaternion, ATT)))
        if R_tb is not None:
            self._last_R_tb = R_tb
        else:
            R_tb = self._last_R_tb          # only Eq. 20a needs it (not used for detection)
            if R_tb is None:
                faults["attitude"] = "attitude estimate invalid"
        wrench = m.get(PREVIOUS.name)
        f_b = np.zeros(3)
        if wrench is not None:
            f_b = self.health.read(PREVIOUS.name, lambda: bounded(
                vector3_array(wrench.wrench.force, PREVIOUS.name), PREVIOUS.name))
            if f_b is None:
                faults["base_wrench"] = "commanded base force invalid"
        if js is not None:
            q, qd, tau = js
            flagged = self.encoders.update(ns * 1e-9, q, qd)
            if flagged.any():
                joints = [JOINT_NAMES[i] for i in np.flatnonzero(flagged)]
                misfit = self.encoders.peak[flagged].max()
                faults["encoder." + ",".join(joints)] = (
                    f"encoder {', '.join(joints)} inconsistent with its joint velocity "
                    f"(|dq - integral of qd| up to {misfit:.2g} rad over "
                    f"{self.cfg.sensor_faults.encoder_window:g} s)")
        if faults:
            return None, faults, masked
        angles, rates = vs
        return ObserverInputs(q_arm=q, qd_arm=qd, omega_b=twist[1], R_tb=R_tb, v_b=twist[0],
                              tau=tau, f_b=f_b, gamma=angles[:k], gamma_dot=rates[:k],
                              omega_w=rates[k:]), faults, masked

    def _on_tick(self, ns: int, msgs: dict) -> None:
        health = self.health
        health.begin(ns)
        self.watchdog.completed(ns)
        u, faults, masked = self._inputs(ns, msgs)
        obs = self.observer
        detection = None
        if faults:                       # suspended: residuals held at zero
            if not self.suspended:
                obs.reset()
                self.tracker.reset()
            self.suspended = True
            health.count("suspended_ticks")
        else:
            if self.m_masked and not masked:   # VSCMG back: Eq. 72's history is wrong, restart
                obs.reset()
                self.tracker.reset()
            self.suspended, self.m_masked = False, masked
            obs.update(ns * 1e-9, u)
            detection = obs.detect()
            if masked:
                detection = Detection(np.zeros(3, dtype=bool), detection.tau_ext_star)
                health.count("masked_ticks")
        self._report_faults(ns, faults, masked)
        body, point, force = "none", np.zeros(3), np.zeros(3)
        if detection is not None and detection.collision:
            if not masked:
                iso = self.tracker.update(self.dyn, u.R_tb, obs.m_ext_c_hat,
                                          obs.tau_ext_star_hat, True)
                body, point, force = iso.body, iso.point_i, iso.f_ext_t
            if body == "none":
                force = obs.f_ext_t_hat              # detected, not isolated: Eq. 20a
        elif detection is not None:
            self.tracker.update(self.dyn, u.R_tb, obs.m_ext_c_hat, obs.tau_ext_star_hat, False)
        m_hat = np.zeros(3) if masked else obs.m_ext_c_hat
        if not finite(m_hat, obs.tau_ext_star_hat, obs.f_ext_t_hat, point, force):
            health.count("nonfinite_outputs")        # last line of defence: restart
            obs.reset()
            self.tracker.reset()
            detection, m_hat, body = None, np.zeros(3), "none"
            point, force = np.zeros(3), np.zeros(3)
        out = self.out                      # the controller's three inputs first
        out.publish(ns, T.OBSERVER_STATUS, self._status(ns, detection, body, faults, masked))
        out.publish(ns, T.OBSERVER_CONTACT, wrench_msg(ns, body, force))
        out.publish(ns, T.OBSERVER_RESIDUAL_JOINTS,
                    joint_state_msg(ns, JOINT_NAMES, effort=obs.tau_ext_star_hat))
        out.publish(ns, T.OBSERVER_RESIDUAL_MOMENTUM, vector_msg(ns, "base", m_hat))
        out.publish(ns, T.OBSERVER_RESIDUAL_FORCE, vector_msg(ns, "world", obs.f_ext_t_hat))
        out.publish(ns, T.OBSERVER_CONTACT_POINT, point_msg(ns, body, point))
        health.tick(ns)

    def _report_faults(self, ns: int, faults: dict[str, str], masked: bool) -> None:
        """Log and count sensor-fault onsets and ends; keep the health condition."""
        keys = set(faults) | ({"vscmg"} if masked else set())
        if keys == self._fault_keys:
            return
        t = ns * 1e-9
        health, log = self.health, self.get_logger()
        for key in sorted(keys - self._fault_keys):
            health.count(f"sensor_fault.{key.split('.')[0]}")
            log.warning(f"sensor fault at t={t:.3f} s: {faults.get(key, 'VSCMG tachometers invalid')}"
                        f"; detection suppressed on {'m_ext_c' if key not in faults else 'all'}")
        if not keys:
            log.info(f"sensor faults cleared at t={t:.3f} s: the residuals restart")
            health.clear("sensor_fault")
            health.flags.pop(SENSOR_FAULT_KEY, None)
        else:
            health.set("sensor_fault", WARN, self._fault_text(faults, masked))
            health.flags[SENSOR_FAULT_KEY] = ",".join(sorted(keys))
        self._fault_keys = keys

    @staticmethod
    def _fault_text(faults: dict[str, str], masked: bool) -> str:
        if faults:
            return ("sensor fault: " + "; ".join(faults[k] for k in sorted(faults))
                    + "; detection suppressed on all components")
        return "sensor fault: VSCMG tachometers invalid; detection suppressed on m_ext_c"

    def _status(self, ns: int, detection, body: str, faults: dict[str, str],
                masked: bool) -> DiagnosticArray:
        obs = self.observer
        status = DiagnosticStatus(name="collision_observer", hardware_id="freeflyer")
        parts, values = [], []
        if detection is not None and detection.collision:
            residual = {**{f"m_ext_c.{'xyz'[i]}": obs.m_ext_c_hat[i] for i in range(3)},
                        **{f"tau_ext_star.joint_{i + 1}": obs.tau_ext_star_hat[i]
                           for i in range(len(JOINT_NAMES))}}
            parts.append(f"contact on {body}" if body != "none"
                         else "contact detected, not isolated")
            values = [KeyValue(key=k, value=f"{residual[k]:.4g}")
                      for k in detection.components()]
        if faults or masked:
            parts.append(self._fault_text(faults, masked))
            keys = sorted(faults) if faults else ["vscmg"]
            values += [KeyValue(key=SENSOR_FAULT_KEY, value=",".join(keys)),
                       KeyValue(key="suppressed", value="m_ext_c,tau_ext_star" if faults
                                else "m_ext_c")]
        # ICD: WARN = contact detected only; a sensor fault (detection suspended) is told in
        # the message and the sensor_fault/suppressed keys, and as WARN on /diagnostics.
        contact = detection is not None and detection.collision
        status.level = DiagnosticStatus.WARN if contact else DiagnosticStatus.OK
        status.message = "; ".join(parts if contact else ["no contact"] + parts)
        status.values = values
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = stamp(ns)
        return msg


def main(args=None) -> int:
    return run_main(ObserverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
