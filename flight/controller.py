"""The mode-switching controller (Sect. V, VI.C.2): what ``freeflyer-controller`` runs each tick.

Modes (:class:`flight.reaction.ModeLogic`):

* NOMINAL: the coordinated controller (:mod:`flight.nominal`) holds the CoM and
  the attitude and moves the end effector along the scenario's manoeuvre.
* REACTION: on a detected contact, the compliant controller of Eq. 35 with the
  escape set points of Eq. 59-61: the CoM and joint positions at the detection
  time, moved along the first isolated force estimate (until it comes, a few
  ticks later, the robot holds the detection pose).
* HOLD: Eq. 35 at the current set points (after a reaction, or on request).
* SAFE: zero thrust, attitude rate damping, joints braked (damping only).

Holding a target (a grasp, Sect. VII), the reaction is the scenario's
``grasp_reaction`` (or the last ``RELEASE`` / ``HOLD_EE`` request):

* ``release``: the gripper is commanded open at the detection, then the escape
  above;
* ``hold_ee``: the coordinated controller of NOMINAL (CoM by the thrusters,
  attitude by m_c, the end effector by the arm through the circumcentroidal
  Jacobian, Eq. 62-63, with the arm's redundant motion in its null space) with
  the end effector's set point frozen at its pose at the detection, the CoM's
  moved by ``hold_ee.delta_p`` along the isolated force (Eq. 59) and the gains
  ``hold_ee.gains`` (stiffer at the end effector, which carries the target's
  inertia): the base moves away while the end effector and the target stay put.
  The same law holds in the HOLD that follows.

Inputs are estimates and measurements only (:class:`ControllerInputs`);
outputs are the decoupled control inputs (f_t in world, m* = [m_c; τ*]),
which the allocator maps back with Γ^T (Eq. 11).

The numerics of a tick run compiled (native/flight_controller.cpp) when the
controller's :class:`FlightDynamics` is (its ``numerics_choice``); the mode
logic stays here, and the Python code below is the reference.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from flight.dynamics import FlightDynamics
from flight.nominal import (NominalGains, circumcentroidal_jacobian, nominal_control,
                           orientation_error)
from flight.reaction import (Mode, ModeConfig, ModeLogic, ReactionGains, TrapezoidProfile,
                             escape_setpoints, reaction_control, tau_ext_hat)
from sim_bridge import numerics
from sim_bridge.config import CONFIG_DIR, Fields, load_section
from sim_bridge.rotations import attitude_error, quat_to_matrix
from sim_bridge.schema import ControllerScenario, N_JOINTS


@dataclass(frozen=True)
class ControllerConfig:
    reaction: ReactionGains
    nominal: NominalGains
    delta_p: float          # [m] Δp_tc of Eq. 59 (paper: 0.60)
    delta_q: float          # [rad] Δq of Eq. 60 (paper: 0.26)
    modes: ModeConfig
    safe_d_omega: float     # [N m s/rad] SAFE attitude rate damping
    safe_d_q: np.ndarray    # (7,) [N m s/rad] SAFE joint brake (damping), per joint
    hold_ee_delta_p: float  # [m] hold_ee's Δp_tc of Eq. 59 (ours: within the arm's reach)
    hold_ee: NominalGains   # the coordinated controller's gains while holding the target

    @staticmethod
    def from_fields(f: Fields, scenario: ControllerScenario) -> "ControllerConfig":
        modes = f.sub("modes")
        mode_cfg = ModeConfig(reaction_enabled=scenario.reaction_enabled,
                              clear_time=modes.number("clear_time", ge=0),
                              settle_position=modes.number("settle_position", gt=0),
                              settle_joints=modes.number("settle_joints", gt=0),
                              settle_speed=modes.number("settle_speed", gt=0))
        modes.done()
        safe, hold_ee = f.sub("safe"), f.sub("hold_ee")
        cfg = ControllerConfig(
            reaction=ReactionGains.from_fields(f.sub("reaction")),
            nominal=NominalGains.from_fields(f.sub("nominal")),
            delta_p=f.number("delta_p", ge=0), delta_q=f.number("delta_q", ge=0),
            modes=mode_cfg, safe_d_omega=safe.number("d_omega", gt=0),
            safe_d_q=safe.vector("d_q", N_JOINTS, gt=0),
            hold_ee_delta_p=hold_ee.number("delta_p", ge=0),
            hold_ee=NominalGains.from_fields(hold_ee.sub("gains")))
        safe.done()
        hold_ee.done()
        f.done()
        return cfg


def load_controller(scenario: ControllerScenario,
                    path: str | Path = CONFIG_DIR / "controller.yaml") -> ControllerConfig:
    return ControllerConfig.from_fields(load_section(path, "controller"), scenario)


@dataclass
class ControllerInputs:
    """One tick of estimates and measurements (frames in the names)."""

    t: float                      # [s] simulation time of the tick
    q_tb: np.ndarray              # attitude estimate R_tb, quaternion (x, y, z, w)
    p_bt_b: np.ndarray            # [m] target (world origin) relative to the base, in base
    v_b: np.ndarray               # [m/s] base velocity estimate, in base
    omega_b: np.ndarray           # [rad/s] bias-corrected angular velocity, in base
    q: np.ndarray                 # [rad] encoders
    qd: np.ndarray                # [rad/s] joint velocity sensors
    contact: bool                 # the observer reports a collision
    f_ext_t_hat: np.ndarray       # [N] estimated contact force in world (Eq. 25/27)
    tau_ext_star_hat: np.ndarray  # [N m] Eq. 20c residual
    contact_isolated: bool = False   # the force comes from an isolated contact (Eq. 25)
    inputs_ok: bool = True        # all inputs fresh and valid (watchdog)


@dataclass
class ControllerOutput:
    f_t: np.ndarray          # [N] world
    m_star: np.ndarray       # [m_c (3, base axes); tau_star (7)]
    mode: Mode
    mode_changed: bool
    p_tc_d: np.ndarray       # [m] CoM set point, world
    q_d: np.ndarray          # [rad] joint set points (REACTION/HOLD; NaN-free copy of q else)
    gripper_open: bool = False   # the release reaction opened the gripper


class Controller:
    """State of the mode-switching controller; :meth:`step` once per tick.

    With compiled dynamics, :meth:`step` updates the compiled model, which the
    attributes of ``dyn`` view (:class:`FlightDynamics`) and an allocator sharing
    ``dyn`` reads.
    """

    def __init__(self, cfg: ControllerConfig, dyn: FlightDynamics, scenario: ControllerScenario):
        self.cfg, self.dyn, self.scenario = cfg, dyn, scenario
        self.logic = ModeLogic(cfg.modes, Mode(scenario.initial_mode))
        man = scenario.manoeuvre
        self.profile = (TrapezoidProfile(man.start, man.distance, man.peak_speed,
                                         man.acceleration) if man else None)
        self._ee = dyn.model.getFrameId("ee")
        self._ee_data = dyn.model.createData()
        self._core = None       # the compiled tick (native/flight_controller.cpp), if selected
        self._hold_core = None  # the same with the hold_ee gains
        if dyn.compiled is not None:
            ee = dyn.model.frames[self._ee]
            self._core, self._hold_core = (numerics.native_module("flight._native").ControllerCore(
                dyn.compiled, ee_joint=ee.parentJoint, R_je=ee.placement.rotation,
                p_je=ee.placement.translation, cfg=c,
                axis=man.axis if self.profile else np.zeros(3))
                for c in (cfg, dataclasses.replace(cfg, nominal=cfg.hold_ee)))
        self.initialised = False
        self.p_tc_d = np.zeros(3)
        self.q_d = np.zeros(N_JOINTS)
        self.q_tb_d = np.array([0.0, 0.0, 0.0, 1.0])
        self.p_te_0 = np.zeros(3)
        self.R_te_0 = np.eye(3)
        self.detection_time: float | None = None
        self._escape_pending = False      # REACTION entered, escape direction not known yet
        self._p_tc_td = np.zeros(3)       # CoM and joints at the detection time (Eq. 59-60)
        self._q_td = np.zeros(N_JOINTS)
        self.grasp_reaction = scenario.grasp_reaction   # release | hold_ee (holding a target)
        self.gripper_open = False         # release: opened at a detection, for good
        self.ee_hold: tuple[np.ndarray, np.ndarray] | None = None   # hold_ee: (p_te_d, R_te_d)

    # ------------------------------------------------------------ kinematics
    def _state(self, u: ControllerInputs):
        dyn = self.dyn
        dyn.update(u.q, np.zeros(dyn.U_g.shape[1]))
        R_tb = quat_to_matrix(u.q_tb)
        p_tb_t = -R_tb @ u.p_bt_b                         # target at the world origin
        p_tc_t = p_tb_t + R_tb @ dyn.p_bc_b
        v_c_t = dyn.v_c_t(R_tb, u.v_b, u.omega_b, u.qd)
        return R_tb, p_tb_t, p_tc_t, v_c_t

    def _ee_pose_jacobian(self, u: ControllerInputs, R_tb, p_tb_t):
        """End-effector pose in world and its Jacobian (6, 13) in world axes (Eq. 62)."""
        model, data = self.dyn.model, self._ee_data
        q = pin.neutral(model)
        q[7:7 + N_JOINTS] = u.q
        J_b = pin.computeFrameJacobian(model, data, q, self._ee, pin.LOCAL_WORLD_ALIGNED)
        oMe = data.oMf[self._ee]
        J_t = np.vstack([R_tb @ J_b[0:3], R_tb @ J_b[3:6]])
        return p_tb_t + R_tb @ oMe.translation, R_tb @ oMe.rotation, J_t

    # ------------------------------------------------------------------ step
    def step(self, u: ControllerInputs) -> ControllerOutput:
        if self._core is not None:
            return self._step_compiled(u)
        R_tb, p_tb_t, p_tc_t, v_c_t = self._state(u)
        if not self.initialised:                          # set points of the first tick
            self.p_tc_d, self.q_d, self.q_tb_d = p_tc_t.copy(), u.q.copy(), u.q_tb.copy()
            self.p_te_0, self.R_te_0, _ = self._ee_pose_jacobian(u, R_tb, p_tb_t)
            self.initialised = True
        x_c_err = p_tc_t - self.p_tc_d
        settled = (np.linalg.norm(x_c_err) < self.cfg.modes.settle_position
                   and np.abs(u.q - self.q_d).max() < self.cfg.modes.settle_joints
                   and np.linalg.norm(v_c_t) < self.cfg.modes.settle_speed)
        mode, changed = self._mode(u, p_tc_t, settled)
        q_err = attitude_error(self.q_tb_d, u.q_tb)

        if mode is Mode.NOMINAL or (self.ee_hold is not None and mode is not Mode.SAFE):
            p_te_d, R_te_d, v_te_d = self._ee_setpoint(u.t, mode)
            gains = self.cfg.nominal if mode is Mode.NOMINAL else self.cfg.hold_ee
            f_t, m_star = self._nominal(u, R_tb, p_tb_t, x_c_err, v_c_t, q_err, p_te_d, R_te_d,
                                        v_te_d, gains)
        elif mode is Mode.SAFE:
            f_t = np.zeros(3)
            m_star = np.concatenate([-self.cfg.safe_d_omega * u.omega_b,
                                     -self.cfg.safe_d_q * u.qd])
        else:
            f_t, m_star = reaction_control(self.cfg.reaction, x_c_err, v_c_t, q_err, u.omega_b,
                                           u.q - self.q_d, u.qd)
        return ControllerOutput(f_t, m_star, mode, changed, self.p_tc_d.copy(), self.q_d.copy(),
                                self.gripper_open)

    def _ee_setpoint(self, t: float, mode: Mode) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The end effector's set point (p_te_d, R_te_d) and velocity: the manoeuvre's in
        NOMINAL, the one frozen at the detection with hold_ee."""
        if mode is not Mode.NOMINAL:
            return *self.ee_hold, np.zeros(3)
        s, s_dot = self.profile(t) if self.profile else (0.0, 0.0)
        axis = self.scenario.manoeuvre.axis if self.profile else np.zeros(3)
        return self.p_te_0 + s * axis, self.R_te_0, s_dot * axis

    def _step_compiled(self, u: ControllerInputs) -> ControllerOutput:
        """:meth:`step` on the compiled core: the same sequence, two native calls a tick."""
        core = self._core
        if not self.initialised:                          # set points of the first tick
            self.p_tc_d, self.p_te_0, self.R_te_0 = core.initial_setpoints(u.q_tb, u.p_bt_b, u.q)
            self.q_d, self.q_tb_d = u.q.copy(), u.q_tb.copy()
            self.initialised = True
        p_tc_t, settled = core.state(u.q_tb, u.p_bt_b, u.v_b, u.omega_b, u.q, u.qd,
                                     self.p_tc_d, self.q_d)
        mode, changed = self._mode(u, p_tc_t, settled)
        if self.ee_hold is not None and mode is not Mode.SAFE:    # NOMINAL's law, EE frozen
            self._hold_core.state(u.q_tb, u.p_bt_b, u.v_b, u.omega_b, u.q, u.qd, self.p_tc_d,
                                  self.q_d)
            f_t, m_star = self._hold_core.control(Mode.NOMINAL.value, self.q_d, self.q_tb_d,
                                                  *self.ee_hold, 0.0, 0.0)
        else:
            s, s_dot = (self.profile(u.t) if self.profile and mode is Mode.NOMINAL
                        else (0.0, 0.0))
            f_t, m_star = core.control(mode.value, self.q_d, self.q_tb_d, self.p_te_0,
                                       self.R_te_0, s, s_dot)
        return ControllerOutput(f_t, m_star, mode, changed, self.p_tc_d.copy(), self.q_d.copy(),
                                self.gripper_open)

    def _mode(self, u: ControllerInputs, p_tc_t: np.ndarray, settled: bool) -> tuple[Mode, bool]:
        """The mode of this tick and whether it changed; the set points follow the change."""
        mode, changed = self.logic.step(u.t, u.contact, u.inputs_ok, settled)
        if changed and mode is Mode.REACTION:
            self._detected(u, p_tc_t)
        if mode is Mode.REACTION and self._escape_pending and u.contact_isolated:
            self._freeze_escape(u)
        elif changed and mode is Mode.HOLD and self.detection_time is None:
            self.p_tc_d, self.q_d = p_tc_t.copy(), u.q.copy()
        return mode, changed

    def request(self, wanted: str, inputs_ok: bool = True) -> bool:
        """An explicit mode request (``NOMINAL``, ``HOLD``, ``SAFE``)."""
        granted = self.logic.request(wanted, inputs_ok)
        if granted and self.logic.mode is Mode.HOLD:
            self.detection_time = None
            self._escape_pending = False
            self.initialised = False        # hold where the robot is now
        if granted:
            self.ee_hold = None
        return granted

    def _detected(self, u: ControllerInputs, p_tc_t) -> None:
        """Detection: stop where the robot is (p_tc,td, q_td of Eq. 59-60) until the escape
        direction is known from the first isolated contact force."""
        self.detection_time = u.t
        self._p_tc_td, self._q_td = p_tc_t.copy(), u.q.copy()
        self.p_tc_d, self.q_d = self._p_tc_td.copy(), self._q_td.copy()
        self._escape_pending = True
        if self.scenario.holds_target:
            if self.grasp_reaction == "release":
                self.gripper_open = True
            else:
                self.ee_hold = self._ee_pose(u)

    def _freeze_escape(self, u: ControllerInputs) -> None:
        """Eq. 59-61 with the positions at detection and the first isolated force estimate.

        The first detected ticks may not be isolated yet (the residuals are still
        rising); the translational residual f_ext_t (Eq. 20a) is too slow and noisy
        to give the escape direction (Sect. IV), so the controller waits for Eq. 25.
        """
        # hold_ee: the CoM alone moves (the arm follows from the end effector's task)
        delta_p, delta_q = ((self.cfg.hold_ee_delta_p, 0.0) if self.ee_hold is not None
                            else (self.cfg.delta_p, self.cfg.delta_q))
        if self._core is not None:
            self.p_tc_d, self.q_d = self._core.escape_setpoints(
                self._p_tc_td, self._q_td, u.f_ext_t_hat, u.tau_ext_star_hat, delta_p, delta_q)
        else:
            tau_ext = tau_ext_hat(u.tau_ext_star_hat, self.dyn.J_v_bar, quat_to_matrix(u.q_tb),
                                  u.f_ext_t_hat)
            self.p_tc_d, self.q_d = escape_setpoints(self._p_tc_td, self._q_td, u.f_ext_t_hat,
                                                     tau_ext, delta_p, delta_q)
        self._escape_pending = False

    def _ee_pose(self, u: ControllerInputs) -> tuple[np.ndarray, np.ndarray]:
        """The end effector's pose (p_te, R_te) at this tick."""
        if self._core is not None:
            return tuple(self._core.initial_setpoints(u.q_tb, u.p_bt_b, u.q)[1:])
        R_tb, p_tb_t, _, _ = self._state(u)
        return self._ee_pose_jacobian(u, R_tb, p_tb_t)[:2]

    def _nominal(self, u, R_tb, p_tb_t, x_c_err, v_c_t, q_err, p_te_d, R_te_d, v_te_d, gains):
        p_te, R_te, J_e = self._ee_pose_jacobian(u, R_tb, p_tb_t)
        G_wb, J_plus = circumcentroidal_jacobian(J_e, self.dyn.p_bc_b, self.dyn.J_v_bar)
        return nominal_control(gains, x_c_err, v_c_t, q_err, u.omega_b, u.qd,
                               G_wb, J_plus, p_te - p_te_d, orientation_error(R_te, R_te_d),
                               v_te_d)
