"""The plant: floating-base multibody dynamics of spacecraft, arm and VSCMGs.

Equations of motion (Eq. 2 in Pinocchio's form, VSCMG joints included)::

    M(q) vdot + h(q, v) = S^T u + sum_j J_j^T F_j

with the external wrenches F_j of thrusters, contacts and scripted forces on
their joints (``fext``, in each joint's local frame). The VSCMG joints are
driven kinematically: the gimbals by a first-order rate servo
``gamma_ddot = (gamma_dot_cmd - gamma_dot) / T_g`` and the wheels by the
commanded acceleration; with these accelerations a_p prescribed, the free
accelerations (base and arm) solve ``M_ff a_f = u_f - b_f`` where
``b = rnea(q, v, [0, a_p], fext)``. The motors' reaction on the base is thus
exact and the total momentum is conserved by construction.

A scenario's grasped target (:mod:`sim_bridge.grasp`) is a rigid body of its
own: with one, the integrated state is the robot's (q, v) followed by the
target's (q_g, v_g), and the grasp wrench loads the ee's joint.

No gravity and no environmental disturbances (Sect. II.A). Integration: RK4
on the configuration manifold (``pin.integrate`` keeps the quaternion unit)
at ``integration_rate``; time advances in whole control ticks.

The substeps and the tick's outputs are computed by the compiled
``sim_bridge._native.PlantCore`` (native/plant.cpp, the same equations in the
same order) unless the Python reference is selected (:mod:`sim_bridge.numerics`);
the tick-level logic (commands, actuator faults, PWM periods) is this class's
in both cases.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from sim_bridge import numerics
from sim_bridge.contact import ContactModel, normal_force
from sim_bridge.model import ARM_Q, ARM_V, RobotModel, build_model
from sim_bridge.schema import (ActuatorsConfig, PlantConfig, RobotConfig, ScenarioConfig,
                               N_JOINTS)
from sim_bridge.faults import ActuatorFaults
from sim_bridge.grasp import Target
from sim_bridge.thrusters import ThrusterCluster

FREE_V = slice(0, 6 + N_JOINTS)   # base twist and arm joints: integrated by the dynamics
#: Broad phase: a body-obstacle pair is checked during a control tick when their bounding
#: spheres are closer at its start than a point moving at this speed [m/s] travels in the tick
#: (2 cm at 200 Hz; the robot's points move at a few cm/s, a tumbling link at 1 m/s).
CONTACT_MAX_SPEED = 4.0
#: [s] Tick times are sums of floats: scripted windows [start, end) are compared with this slack.
TIME_EPS = 1e-9


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors: the same products as ``np.cross``, at a tenth of its cost."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _as_index(idx: np.ndarray) -> slice | np.ndarray:
    """A slice for evenly spaced indices (a view instead of a gather), else the indices."""
    idx = np.asarray(idx)
    if idx.size > 1 and np.all(np.diff(idx) == idx[1] - idx[0]) and idx[1] > idx[0]:
        return slice(int(idx[0]), int(idx[-1]) + 1, int(idx[1] - idx[0]))
    return idx


@dataclass
class Commands:
    """Actuator commands, held until replaced (zero by default)."""

    joint_torques: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))  # [Nm]
    gimbal_rates: np.ndarray = field(default_factory=lambda: np.zeros(4))          # [rad/s]
    wheel_accelerations: np.ndarray = field(default_factory=lambda: np.zeros(4))   # [rad/s^2]
    thruster_on_times: np.ndarray = field(default_factory=lambda: np.zeros(12))    # [s] per PWM period


@dataclass
class ExternalWrench:
    """The unexpected external force on the robot at one instant (what /truth/contact reports)."""

    body: str                 # body in contact ("none" without contact)
    force_w: np.ndarray       # [N] total contact + scripted force, in world
    point_body: np.ndarray    # [m] application point, in the body's frame


@dataclass
class Truth:
    """True state and signals at the current tick (the plant's outputs)."""

    t: float
    q: np.ndarray
    v: np.ndarray
    joint_torques: np.ndarray   # [Nm] applied by the arm motors
    com_w: np.ndarray           # [m] CoM of the whole robot in world
    specific_force_b: np.ndarray   # [m/s^2] base acceleration minus gravity (none), in base
    angular_accel_b: np.ndarray    # [rad/s^2] in base
    thruster_forces: np.ndarray    # [N] actual thrust of each thruster
    gimbal_angles: np.ndarray
    gimbal_rates: np.ndarray
    wheel_angles: np.ndarray       # [rad] relative to the gimbal
    wheel_speeds: np.ndarray       # [rad/s] relative to the gimbal
    contact: ExternalWrench
    wrist_force_e: np.ndarray | None = None    # [N] the target's force on the ee, in ee
    wrist_torque_e: np.ndarray | None = None   # [N m] its torque about the ee origin, in ee


_ZERO_FORCE = pin.Force.Zero()


class PlantSim:
    """Integrates the robot through whole control ticks; no ROS here."""

    def __init__(self, robot: RobotConfig, actuators: ActuatorsConfig,
                 scenario: ScenarioConfig, plant: PlantConfig, numerics_choice: str | None = None):
        self.rm: RobotModel = build_model(robot, actuators, with_vscmg=True)
        self.model = self.rm.model
        self.data = self.model.createData()
        self.contact_model = ContactModel(robot.shapes, scenario.obstacles)
        self._pairs: list = []        # broad phase of tick _pairs_tick (body-obstacle pairs)
        self._pairs_tick = -1
        self.vscmg = actuators.vscmg
        self.thrusters = ThrusterCluster(actuators.thrusters)
        self.faults = ActuatorFaults(scenario, actuators)   # injected (sim_bridge/faults.py)
        self.scenario = scenario
        self._begin_substep(0.0)     # the scripted forces acting from t = 0 (_forces_now)
        self.dt = plant.dt
        self._contact_margin = CONTACT_MAX_SPEED * self.dt
        self.tick_ns = plant.tick_ns
        self.substeps = plant.substeps
        self.pwm_ticks = max(1, round(actuators.thrusters.pwm_period * plant.control_rate))
        self.commands = Commands()
        self.tick = 0
        self._p_v = np.concatenate([self.rm.vscmg_gimbal_v, self.rm.vscmg_wheel_v])
        self._gimbal_v = _as_index(self.rm.vscmg_gimbal_v)
        self._wheel_v = _as_index(self.rm.vscmg_wheel_v)
        self._body_joints = self.rm.body_joints
        self._u = np.zeros(6 + N_JOINTS)          # generalized motor forces on the free joints
        self._rate_cmd = np.zeros(4)              # saturated VSCMG commands of this tick
        self._wheel_acc = np.zeros(4)
        # fext as Pinocchio's own vector (rnea takes it without converting a Python list);
        # only the joints loaded by the last evaluation are reset (_loaded).
        self._fext = pin.StdVec_Force()
        for _ in range(self.model.njoints):
            self._fext.append(pin.Force.Zero())
        self._loaded: set[int] = set()
        self._thrust_at: tuple[float, pin.Force] | None = None   # last thruster wrench, by time
        self.q, self.v = self._initial_state(scenario)
        ee = self.model.frames[self.rm.ee_frame]
        self._ee_joint, self._jMe = ee.parentJoint, ee.placement
        self.target: Target | None = None
        if scenario.grasp is not None:
            pin.forwardKinematics(self.model, self.data, self.q)
            self.target = Target(scenario.grasp, plant.grasp, self._ee_motion()[0])
        self._joint_body = {j: body for body, j in self._body_joints.items()}
        self._core = _native_core(self) if numerics.use_native(numerics_choice) else None

    # ------------------------------------------------------------------ state
    def _initial_state(self, sc: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
        ini, rm = sc.initial, self.rm
        q = pin.neutral(self.model)
        v = np.zeros(self.model.nv)
        q[0:3], q[3:7] = ini.base_position, ini.base_orientation
        q[ARM_Q] = ini.joint_positions
        q[rm.vscmg_gimbal_q] = ini.gimbal_angles
        v[0:3], v[3:6] = ini.base_linear_velocity, ini.base_angular_velocity
        v[ARM_V] = ini.joint_velocities
        wheels = (ini.wheel_speeds if ini.wheel_speeds is not None
                  else np.full(4, self.vscmg.nominal_wheel_speed))
        v[rm.vscmg_wheel_v] = wheels
        return q, v

    @property
    def t(self) -> float:
        return self.tick * self.dt

    @property
    def stamp_ns(self) -> int:
        return self.tick * self.tick_ns

    @property
    def finished(self) -> bool:
        return self.t >= self.scenario.duration - 1e-9

    # --------------------------------------------------------------- dynamics
    def _external_wrenches(self, t: float, q: np.ndarray, v: np.ndarray,
                           collect: list | None = None) -> list[pin.Force]:
        """fext per joint (local frames): thrusters, obstacle contacts, scripted forces.

        Needs ``forwardKinematics(q, v)`` done on ``self.data``.
        """
        data, joints = self.data, self._body_joints
        fext, loaded = self._fext, self._loaded
        for j in loaded:
            fext[j] = _ZERO_FORCE
        loaded.clear()
        fext[1] = self._thrust(t)
        loaded.add(1)
        if self._pairs:
            poses = self._poses({b.name for b, _ in self._pairs})
            for c in self.contact_model.contacts(self._pairs, poses):
                j = joints[c.body]
                R, p = poses[c.body]
                p_local = R.T @ (c.point_w - p)
                vel = data.v[j]
                v_point_w = R @ (vel.linear + _cross(vel.angular, p_local))
                force_w = normal_force(c, v_point_w)
                self._add_point_force(j, p_local, force_w, R)
                if collect is not None:
                    collect.append((c.body, p_local, force_w))
        for sf in self._forces_now:
            self._add_point_force(joints[sf.body], sf.point, sf.force)
            if collect is not None:
                collect.append((sf.body, sf.point, sf.force))
        return fext

    def _begin_substep(self, t: float) -> None:
        """Start the substep at ``t``: the scripted forces acting in it. They are held over
        whole substeps (by the substep's start time), so a force that starts on a tick
        boundary gives no impulse to the tick before it (RK4 samples t + h)."""
        self._forces_now = [sf for sf in self.scenario.forces
                            if sf.start - TIME_EPS <= t < sf.start + sf.duration - TIME_EPS]

    def _thrust(self, t: float) -> pin.Force:
        """The thrusters' wrench on the base at ``t``, computed once per distinct time
        (RK4's two midpoint stages share theirs; the cluster's state only moves forward)."""
        cached = self._thrust_at
        if cached is None or cached[0] != t:
            f_b, m_b = self.thrusters.wrench(t)
            cached = self._thrust_at = (t, pin.Force(f_b, m_b))
        return cached[1]

    def _poses(self, bodies=None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World pose (R, p) of the body frames (default: all); needs forward kinematics on
        ``self.data``."""
        oMi, joints = self.data.oMi, self._body_joints
        out = {}
        for body in (joints if bodies is None else bodies):
            M = oMi[joints[body]]
            out[body] = (M.rotation, M.translation)
        return out

    def _broad_phase_due(self) -> bool:
        return bool(self.contact_model.obstacles) and self._pairs_tick != self.tick

    def _update_contact_pairs(self) -> None:
        """Broad phase at the start of the tick, once (``truth`` and ``step`` share it); needs
        the placements at the tick's ``q`` on ``self.data``."""
        if self._broad_phase_due():
            self._pairs = self.contact_model.candidates(self._poses(), self._contact_margin)
            self._pairs_tick = self.tick

    def _add_point_force(self, joint: int, p_local: np.ndarray, force_w: np.ndarray,
                         R: np.ndarray | None = None) -> None:
        """Add a world force at a point (joint frame) to the joint's fext (``R``: its rotation)."""
        f_local = (self.data.oMi[joint].rotation if R is None else R).T @ force_w
        self._fext[joint] = self._fext[joint] + pin.Force(f_local, _cross(p_local, f_local))
        self._loaded.add(joint)

    def _hold_commands(self) -> None:
        """Take this tick's commands: saturate the VSCMG ones, map the joint torques."""
        vs, c = self.vscmg, self.commands
        # np.clip's values, at a third of its cost on four entries
        self._rate_cmd = np.minimum(np.maximum(c.gimbal_rates, -vs.max_gimbal_rate),
                                    vs.max_gimbal_rate)
        self._wheel_acc = np.minimum(np.maximum(c.wheel_accelerations,
                                                -vs.max_wheel_acceleration),
                                     vs.max_wheel_acceleration)
        self._u[6:] = c.joint_torques

    def prescribed_vscmg_accelerations(self, v: np.ndarray) -> np.ndarray:
        """Gimbal-rate servo and commanded wheel acceleration, in v order."""
        gimbal_acc = ((self._rate_cmd - v[self.rm.vscmg_gimbal_v])
                      / self.vscmg.gimbal_servo_time_constant)
        return np.concatenate([gimbal_acc, self._wheel_acc])

    def acceleration(self, t: float, q: np.ndarray, v: np.ndarray,
                     collect: list | None = None, kinematics_done: bool = False) -> np.ndarray:
        """Generalized acceleration vdot at (t, q, v) under the held commands
        (``kinematics_done``: ``forwardKinematics(q, v)`` is already on ``self.data``; it is
        needed only for contact pairs, scripted forces and the grasp, the thrust is in the
        base frame). With a target, q and v and the result are the stacked states."""
        if self.target is not None:
            return self._stacked_acceleration(t, q, v, collect, kinematics_done)
        model, data = self.model, self.data
        if not kinematics_done and (self._pairs or self._forces_now):
            pin.forwardKinematics(model, data, q, v)
        return self._robot_acceleration(q, v, self._external_wrenches(t, q, v, collect))

    def _robot_acceleration(self, q: np.ndarray, v: np.ndarray, fext) -> np.ndarray:
        """The robot's vdot at (q, v) under the held commands and the joint wrenches ``fext``."""
        model, data = self.model, self.data
        a = np.zeros(model.nv)
        # prescribed_vscmg_accelerations, written in place
        a[self._gimbal_v] = ((self._rate_cmd - v[self._gimbal_v])
                             / self.vscmg.gimbal_servo_time_constant)
        a[self._wheel_v] = self._wheel_acc
        b = pin.rnea(model, data, q, v, a, fext)    # h - J^T F + M[:, p] a_p
        M_ff = pin.crba(model, data, q)[FREE_V, FREE_V]   # upper triangle filled
        from scipy.linalg.lapack import dposv   # (here: the compiled plant needs no scipy)
        _, a[FREE_V], info = dposv(M_ff, self._u - b[FREE_V], lower=0)   # Cholesky, upper part
        if info != 0:
            raise np.linalg.LinAlgError(f"mass matrix not positive definite (LAPACK info {info})")
        return a

    def _stacked_acceleration(self, t: float, x_q: np.ndarray, x_v: np.ndarray,
                              collect: list | None, kinematics_done: bool) -> np.ndarray:
        """:meth:`acceleration` with the target: the grasp wrench on the ee's joint, the
        opposite one on the target (``self.wrist``: the last evaluation's, world)."""
        nq, nv = self.model.nq, self.model.nv
        q, v, q_g, v_g = x_q[:nq], x_v[:nv], x_q[nq:], x_v[nv:]
        target = self.target
        if not kinematics_done and (self._pairs or self._forces_now or target.gMh is not None):
            pin.forwardKinematics(self.model, self.data, q, v)
        fext = self._external_wrenches(t, q, v, collect)
        oMe, v_e, w_e = (self._ee_motion() if target.gMh is not None
                         else (None, None, None))
        f, m, a_g = target.wrench_and_acceleration(t, oMe, v_e, w_e, q_g, v_g)
        if target.gMh is not None:
            j, R = self._ee_joint, self.data.oMi[self._ee_joint].rotation
            f_local = R.T @ f
            fext[j] = fext[j] + pin.Force(f_local, R.T @ m + _cross(self._jMe.translation,
                                                                    f_local))
            self._loaded.add(j)
        self.wrist = (f, m)
        return np.concatenate([self._robot_acceleration(q, v, fext), a_g])

    def _ee_motion(self) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
        """The ee pose, its origin's velocity and its angular velocity in world; needs
        ``forwardKinematics`` on ``self.data`` (with v for the velocities)."""
        j, jMe = self._ee_joint, self._jMe
        oMj, vel = self.data.oMi[j], self.data.v[j]
        R = oMj.rotation
        return (oMj * jMe, R @ (vel.linear + _cross(vel.angular, jMe.translation)),
                R @ vel.angular)

    def _integrate(self, x_q: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """``pin.integrate`` on the (stacked) state."""
        if self.target is None:
            return pin.integrate(self.model, x_q, dx)
        nq, nv = self.model.nq, self.model.nv
        return np.concatenate([pin.integrate(self.model, x_q[:nq], dx[:nv]),
                               pin.integrate(self.target.model, x_q[nq:], dx[nv:])])

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        """The integrated state: (q, v), with the target's stacked after the robot's."""
        if self.target is None:
            return self.q, self.v
        return (np.concatenate([self.q, self.target.q]),
                np.concatenate([self.v, self.target.v]))

    def _set_state(self, x_q: np.ndarray, x_v: np.ndarray) -> None:
        if self.target is None:
            self.q, self.v = x_q, x_v
            return
        nq, nv = self.model.nq, self.model.nv
        self.q, self.v = x_q[:nq], x_v[:nv]
        self.target.q, self.target.v = x_q[nq:], x_v[nv:]

    def release(self) -> None:
        """The gripper commanded open now (the ``release`` reaction)."""
        if self.target is not None:
            self.target.release(self.t)
            if self._core is not None:
                self._core.release(self.t)

    def _update_grasp(self) -> None:
        """The scripted grasp state of this tick (the handle taken at the ee pose on closing)."""
        target = self.target
        if target is None or target.held(self.t) == (target.gMh is not None):
            return
        pin.forwardKinematics(self.model, self.data, self.q)
        target.update_grasp(self.t, self._ee_motion()[0])
        if self._core is not None:
            gMh = target.gMh
            self._core.set_grasp(gMh is not None, *((gMh.rotation, gMh.translation)
                                                    if gMh is not None
                                                    else (np.eye(3), np.zeros(3))))

    # ------------------------------------------------------------ integration
    def step(self) -> None:
        """Advance one control tick (PWM periods start on their tick boundary)."""
        if self.tick % self.pwm_ticks == 0:
            on_times = self.faults.on_times(self.stamp_ns, self.commands.thruster_on_times)
            if self._core is not None:
                self._core.latch(self.t, np.asarray(on_times, float))
            else:
                self.thrusters.latch(self.t, on_times)
                self._thrust_at = None
        self._hold_commands()
        self._rate_cmd = self.faults.gimbal_rates(self.stamp_ns, self._rate_cmd)
        self._update_grasp()
        if self._core is not None:
            self._set_state(*self._core.step(self.tick, self.t, *self._state(), self._rate_cmd,
                                             self._wheel_acc, self._u))
        else:
            self._set_state(*self._rk4(self.t, *self._state()))
        self.tick += 1

    def _rk4(self, t0: float, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The tick's RK4 substeps from (t0, q, v) under the held commands."""
        h = self.dt / self.substeps
        model, data = self.model, self.data
        for k in range(self.substeps):
            t = t0 + k * h
            self._begin_substep(t)
            broad_phase = k == 0 and self._broad_phase_due()   # (or done by truth())
            if broad_phase:
                pin.forwardKinematics(model, data, q[:model.nq], v[:model.nv])
                self._update_contact_pairs()
            a1 = self.acceleration(t, q, v, kinematics_done=broad_phase)
            v2 = v + 0.5 * h * a1
            q2 = self._integrate(q, 0.5 * h * v)
            a2 = self.acceleration(t + 0.5 * h, q2, v2)
            v3 = v + 0.5 * h * a2
            q3 = self._integrate(q, 0.5 * h * v2)
            a3 = self.acceleration(t + 0.5 * h, q3, v3)
            v4 = v + h * a3
            q4 = self._integrate(q, h * v3)
            a4 = self.acceleration(t + h, q4, v4)
            q = self._integrate(q, h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4))
            v = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        return q, v

    # ---------------------------------------------------------------- outputs
    def truth(self) -> Truth:
        """The true state and signals at the current tick."""
        t, q, v = self.t, self.q, self.v
        self._update_grasp()
        wrist = None
        if self._core is not None:
            a, com, thrust, joints, points, forces, wrist = self._core.truth(
                self.tick, t, *self._state(), self._rate_cmd, self._wheel_acc, self._u)
            wrist = wrist if self.target is not None else None
            collected = [(self._joint_body[j], p, f) for j, p, f in zip(joints.tolist(), points,
                                                                         forces)]
        else:
            collected = []
            self._begin_substep(t)
            pin.forwardKinematics(self.model, self.data, q, v)
            self._update_contact_pairs()
            a = self.acceleration(t, *self._state(), collected, kinematics_done=True)
            com = pin.centerOfMass(self.model, self.data, q).copy()
            thrust = self.thrusters.forces(t)
            if self.target is not None:
                R_e = self._ee_motion()[0].rotation
                wrist = np.concatenate([R_e.T @ self.wrist[0], R_e.T @ self.wrist[1]])
        rm = self.rm
        return Truth(
            t=t, q=q.copy(), v=v.copy(), joint_torques=self._u[6:].copy(), com_w=com,
            specific_force_b=a[0:3] + _cross(v[3:6], v[0:3]),
            angular_accel_b=a[3:6].copy(), thruster_forces=thrust,
            gimbal_angles=q[rm.vscmg_gimbal_q].copy(), gimbal_rates=v[rm.vscmg_gimbal_v].copy(),
            wheel_angles=q[rm.vscmg_wheel_q].copy(), wheel_speeds=v[rm.vscmg_wheel_v].copy(),
            contact=_resultant(collected),
            wrist_force_e=None if wrist is None else wrist[:3],
            wrist_torque_e=None if wrist is None else wrist[3:])

    def momentum(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear momentum, angular momentum about the CoM (world axes), CoM position."""
        hg = pin.computeCentroidalMomentum(self.model, self.data, self.q, self.v)
        return hg.linear.copy(), hg.angular.copy(), self.data.com[0].copy()

    def kinetic_energy(self) -> float:
        return float(pin.computeKineticEnergy(self.model, self.data, self.q, self.v))


def _resultant(collected: list[tuple[str, np.ndarray, np.ndarray]]) -> ExternalWrench:
    """Total external force; body = the one taking the largest share, point = its force centroid.

    For parallel forces on one body (a link flat on a plane) the force-weighted
    centroid is the torque-free application point of the resultant.
    """
    if not collected:
        return ExternalWrench("none", np.zeros(3), np.zeros(3))
    total = np.sum([f for _, _, f in collected], axis=0)
    per_body: dict[str, float] = {}
    for body, _, f in collected:
        per_body[body] = per_body.get(body, 0.0) + float(np.linalg.norm(f))
    body = max(per_body, key=per_body.get)
    if per_body[body] == 0.0:
        return ExternalWrench("none", np.zeros(3), np.zeros(3))
    w = np.array([np.linalg.norm(f) for b, _, f in collected if b == body])
    pts = np.array([p for b, p, _ in collected if b == body])
    return ExternalWrench(body, total, (w[:, None] * pts).sum(axis=0) / w.sum())


def _native_core(sim: PlantSim):
    """The compiled plant (native/plant.cpp) with ``sim``'s model, actuators, contact shapes,
    obstacles and scripted forces."""
    native = numerics.native_module("sim_bridge._native")
    rm, th = sim.rm, sim.thrusters
    core = native.PlantCore(**numerics.model_arrays(sim.model),
                            gimbal_v=rm.vscmg_gimbal_v.astype(np.int32),
                            wheel_v=rm.vscmg_wheel_v.astype(np.int32), n_free=FREE_V.stop,
                            dt=sim.dt, substeps=sim.substeps,
                            servo_time_constant=sim.vscmg.gimbal_servo_time_constant,
                            contact_margin=sim._contact_margin)
    c = th.cfg
    core.set_thrusters(c.f_max, c.pwm_period, c.valve_delay, c.tau_rise, c.tau_fall,
                       c.min_on_time, np.ascontiguousarray(th.force_map),
                       np.ascontiguousarray(th.torque_map))
    for body in sim.contact_model.bodies:
        s = body.shape
        a, b = {"capsule": (s.p0, s.p1), "sphere": (s.center, np.zeros(3)),
                "box": (s.center, s.half_extents)}[s.type]
        core.add_body(sim._body_joints[body.name], SHAPE_KINDS[s.type],
                      np.ascontiguousarray(body.features, float), body.radius, a, b,
                      body.bound_center, body.bound_radius)
    for ob in sim.contact_model.obstacles:
        core.add_obstacle(OBSTACLE_KINDS[ob.type], ob.point, ob.normal, ob.center, ob.radius,
                          ob.stiffness, ob.damping)
    for sf in sim.scenario.forces:
        core.add_force(sim._body_joints[sf.body], sf.point, sf.force, sf.start, sf.duration)
    if sim.target is not None:
        g, k = sim.target.grasp, sim.target.gains
        core.set_target(g.mass, g.inertia, sim._ee_joint, sim._jMe.rotation,
                        sim._jMe.translation, k.stiffness, k.damping, k.angular_stiffness,
                        k.angular_damping, k.closing_time, g.close,
                        np.nan if g.open is None else g.open)
    return core


#: Shape and obstacle kinds as native/plant.cpp numbers them.
SHAPE_KINDS = {"capsule": 0, "sphere": 1, "box": 2}
OBSTACLE_KINDS = {"plane": 0, "sphere": 1}
