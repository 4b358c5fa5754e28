"""Decoupled dynamics of the free-flying robot (paper Sect. III, Eq. 9-15, 33, 64-65, 73).

The flight software's own model: ``sim_bridge.model.build_model(robot)``
without the VSCMG joints (their point masses are in the base mass) and its own
``pin.Data``. The VSCMG momentum is added separately (Eq. 64, 72-73).

Frames and notation (paper symbols in snake_case, frame last):

* base frame B at the spacecraft CoM, world frame T; C = CoM of the whole
  robot, axes parallel to B. Every quantity below is in B axes unless its
  name ends in ``_t`` (world).
* Pinocchio velocity ``v = [v_b, omega_b, qd]`` (base twist in B, Eq. 2), and
  ``omega_breve = [omega_b, qd]`` (Eq. 32).
* The kinematics are evaluated with the base at the origin of T with R_tb = E,
  so Pinocchio's "world" placements and Jacobians are in B; R_tb enters only
  where the paper has it (Gamma, Eq. 9, 11).

Eq. 2 blocks: M_t = m E, M_tr = -m [p_bc]^, M_tm = m J_v_bar. Decoupling
(Eq. 13) is the Schur complement of the translational block::

    M* = M[w,w] - M[w,t] M[t,w] / m        (w = rotational + joint rows, Eq. 33)
       = [[I_c, I_c J_w_bar], [J_w_bar^T I_c, M_m_tilde]]       (Eq. 14-15)
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from sim_bridge import numerics
from sim_bridge.model import ARM_Q, build_model
from sim_bridge.rotations import skew
from sim_bridge.schema import BODY_NAMES, N_JOINTS, RobotConfig, VscmgConfig

ARM = slice(6, 6 + N_JOINTS)   # arm columns of Pinocchio's velocity


def decoupled_forces(R_tb: np.ndarray, p_bc_b: np.ndarray, J_v_bar: np.ndarray,
                     f_b: np.ndarray, m_b: np.ndarray, tau: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gamma^-T (Eq. 11-12 inverted): (f_b, m_b, tau) -> (f_t, m_c, tau_star).

    f_t = R_tb f_b (world); m_c = m_b - [p_bc]^ f_b (torque about C); tau_star =
    tau - J_v_bar^T f_b. The same map takes the external forces to
    (f_ext_t, m_ext_c, tau_ext_star), Eq. 12 and 31.
    """
    return R_tb @ f_b, m_b - skew(p_bc_b) @ f_b, tau - J_v_bar.T @ f_b


def physical_forces(R_tb: np.ndarray, p_bc_b: np.ndarray, J_v_bar: np.ndarray,
                    f_t: np.ndarray, m_c: np.ndarray, tau_star: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gamma^T (Eq. 11): (f_t, m_c, tau_star) -> (f_b, m_b, tau), the forces to actuate."""
    f_b = R_tb.T @ f_t
    return f_b, m_c + skew(p_bc_b) @ f_b, tau_star + J_v_bar.T @ f_b


class FlightDynamics:
    """Sect. III quantities of the flight model at the configuration given to :meth:`update`.

    Attributes after ``update`` (B axes): ``m`` [kg] total mass; ``M`` (13, 13)
    Eq. 2 inertia; ``p_bc_b`` (3,) [m] CoM of the robot; ``J_v_bar`` (3, 7)
    Eq. 10; ``I_c`` (3, 3) Eq. 13 about C; ``I_c_J_w_bar`` (3, 7) the coupling
    block of M*; ``J_w_bar`` (3, 7) Eq. 14; ``M_m_tilde`` (7, 7) Eq. 15;
    ``M_star`` (10, 10) Eq. 33; VSCMG (k units, paper's column layout):
    ``U_s``, ``U_t``, ``U_g`` (3, k) at the gimbal angles, ``I_c_Omega`` (3, 3)
    Eq. 65/73 (I_c plus the gimbal-wheel structures).

    With the compiled model (:attr:`compiled`) these arrays are read-only views of
    its terms: they show the last update of that model, also one made by a
    compiled kernel that shares it (the observer's, the controller's), so copy
    one to keep it.
    """

    def __init__(self, robot: RobotConfig, vscmg: VscmgConfig,
                 numerics_choice: str | None = None):
        self.rm = build_model(robot)                # no VSCMG joints (module docstring)
        self.model = self.rm.model
        self.data = self.model.createData()
        self._data_dT = self.model.createData()     # RNEA derivatives (dT_dq) write their own
        self._q = pin.neutral(self.model)           # base at the origin, R_tb = E
        self._lower = np.tril_indices(self.model.nv, -1)
        self._body_joints = tuple(self.rm.body_joints[b] for b in BODY_NAMES)
        self._U_s0, self._U_t0, U_g = (U.T for U in vscmg.axes())   # (3, k) at gamma = 0
        self.U_g = U_g
        self.I_ws = vscmg.I_w[0]
        self.I_cs, self.I_ct, self.I_cg = vscmg.I_c
        self._core = None       # the compiled terms (native/flight_dynamics.cpp), if selected
        if numerics.use_native(numerics_choice):
            self._core = numerics.native_module("flight._native").FlightModel(
                **numerics.model_arrays(self.model),
                body_joints=np.array(self._body_joints, np.int32), U_s0=self._U_s0,
                U_t0=self._U_t0, U_g=np.ascontiguousarray(U_g), I_c_vscmg=np.array(vscmg.I_c))
        self.update(np.zeros(N_JOINTS), np.zeros(vscmg.count))

    @property
    def compiled(self):
        """The compiled model (``flight._native.FlightModel``) the compiled kernels share (the
        observer's, isolation's, controller's and allocator's), or None with Python numerics."""
        return self._core

    # ----------------------------------------------------- configuration terms
    def update(self, q_arm: np.ndarray, gamma: np.ndarray) -> None:
        """Evaluate everything that depends on joint angles q_arm and gimbal angles gamma [rad]."""
        if self._core is not None:
            (self.M, self.p_bc_b, self.J_v_bar, self.M_star, self.J_w_bar, self.U_s, self.U_t,
             self.I_c_Omega) = self._core.update(q_arm, gamma)
            self.m = self.M[0, 0]
            self.I_c, self.I_c_J_w_bar = self.M_star[0:3, 0:3], self.M_star[0:3, 3:]
            self.M_m_tilde = self.M_star[3:, 3:]
            return
        q = self._q
        q[ARM_Q] = q_arm
        model, data = self.model, self.data
        M = pin.crba(model, data, q).copy()         # (a copy: data.M is Pinocchio's)
        lower = self._lower
        M[lower] = M.T[lower]                       # crba fills the upper triangle
        pin.computeJointJacobians(model, data, q)   # placements + joint Jacobians, in B
        self.M = M
        self.m = m = M[0, 0]
        M_t_w, M_w_t = M[0:3, 3:], M[3:, 0:3]
        # M_tr^T = m [p_bc]^ ; J_v_bar = M_tm / m (Eq. 10)
        self.p_bc_b = np.array([M_w_t[2, 1], M_w_t[0, 2], M_w_t[1, 0]]) / m
        self.J_v_bar = M[0:3, ARM] / m
        self.M_star = M[3:, 3:] - M_w_t @ M_t_w / m                     # Eq. 33
        self.I_c = self.M_star[0:3, 0:3]                                # Eq. 13
        self.I_c_J_w_bar = self.M_star[0:3, 3:]
        from scipy.linalg.lapack import dgesv   # (here: the compiled kernels need no scipy)
        _, _, self.J_w_bar, info = dgesv(self.I_c, self.I_c_J_w_bar)    # Eq. 14
        if info != 0:
            raise np.linalg.LinAlgError(f"I_c singular (LAPACK info {info})")
        self.M_m_tilde = self.M_star[3:, 3:]                            # Eq. 15

        c, s = np.cos(gamma), np.sin(gamma)
        self.U_s = c * self._U_s0 + s * self._U_t0    # spin axes rotated about g by gamma
        self.U_t = -s * self._U_s0 + c * self._U_t0
        # Eq. 65: U_s I_cs U_s^T + U_t I_ct U_t^T + U_g I_cg U_g^T (massless units: no
        # parallel-axis term, their point masses are in the base), added about C (Eq. 73)
        self.I_c_Omega = self.I_c + (self.I_cs * self.U_s @ self.U_s.T
                                     + self.I_ct * self.U_t @ self.U_t.T
                                     + self.I_cg * self.U_g @ self.U_g.T)

    # ------------------------------------------------------------- Eq. 9, 11
    def Gamma(self, R_tb: np.ndarray) -> np.ndarray:
        """Eq. 9: [v_c (world); omega_b; qd] = Gamma [v_b; omega_b; qd], (13, 13)."""
        G = np.eye(6 + N_JOINTS)
        G[0:3, 0:3] = R_tb
        G[0:3, 3:6] = -R_tb @ skew(self.p_bc_b)
        G[0:3, ARM] = R_tb @ self.J_v_bar
        return G

    def v_c_t(self, R_tb: np.ndarray, v_b: np.ndarray, omega_b: np.ndarray,
              qd: np.ndarray) -> np.ndarray:
        """Eq. 9, first row: velocity of C in world, R_tb (v_b - [p_bc]^ omega_b + J_v_bar qd)."""
        return R_tb @ (v_b - skew(self.p_bc_b) @ omega_b + self.J_v_bar @ qd)

    def forces_to_decoupled(self, R_tb, f_b, m_b, tau):
        """:func:`decoupled_forces` at this configuration: (f_t, m_c, tau_star)."""
        return decoupled_forces(R_tb, self.p_bc_b, self.J_v_bar, f_b, m_b, tau)

    def forces_from_decoupled(self, R_tb, f_t, m_c, tau_star):
        """:func:`physical_forces` at this configuration: (f_b, m_b, tau)."""
        return physical_forces(R_tb, self.p_bc_b, self.J_v_bar, f_t, m_c, tau_star)

    # ---------------------------------------------------------------- momenta
    def h_c_r(self, omega_b: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Eq. 20b: rotational momentum about C without VSCMG, I_c omega_b + I_c J_w_bar qd."""
        return self.I_c @ omega_b + self.I_c_J_w_bar @ qd

    def h_j(self, omega_b: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Eq. 20c: joint momentum dT/dqd = J_w_bar^T I_c omega_b + M_m_tilde qd."""
        return self.I_c_J_w_bar.T @ omega_b + self.M_m_tilde @ qd

    def h_Omega(self, gamma_dot: np.ndarray, omega_w: np.ndarray) -> np.ndarray:
        """Eq. 64: VSCMG momentum U_g I_cg gamma_dot + U_s I_ws omega_w (wheel speed rel. gimbal)."""
        return self.U_g @ (self.I_cg * gamma_dot) + self.U_s @ (self.I_ws * omega_w)

    def h_c_Omega_r(self, omega_b: np.ndarray, qd: np.ndarray, gamma_dot: np.ndarray,
                    omega_w: np.ndarray) -> np.ndarray:
        """Eq. 73: I_c,Omega omega_b + I_c J_w_bar qd + h_Omega.

        The paper's I_c,Omega J_w_bar qd uses J_w_bar of Eq. 14 with the gimbal
        inertia in M_r; that product is the coupling block I_c J_w_bar of M*
        either way (a rotational inertia on the base adds to M_r only).
        """
        return self.I_c_Omega @ omega_b + self.I_c_J_w_bar @ qd + self.h_Omega(gamma_dot, omega_w)

    def dT_dq(self, omega_b: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """dT/dq of T = 1/2 omega_breve^T M*(q) omega_breve (Eq. A.8), the Eq. 20c integrand.

        Equals 1/2 (M_m/q + M_rm/q) qd + 1/2 (J_w/q^T I_c - I_c/q^T I_c) omega_b
        (Eq. 17-18, A.10), computed exactly: M* is the Schur complement of M's
        translational block, so T = min over v_b of 1/2 v^T M(q) v, reached at the
        v_b with v_c = 0. By the envelope theorem dT/dq = 1/2 v*^T (dM/dq) v* at that
        v*, and dM/dq v* = d(M a)/dq at a = v* comes from Pinocchio's RNEA
        derivatives with zero velocity (no gravity in the model).
        """
        if self._core is not None:
            return self._core.dT_dq(omega_b, qd)
        v = np.concatenate([skew(self.p_bc_b) @ omega_b - self.J_v_bar @ qd, omega_b, qd])
        dtau_dq = pin.computeRNEADerivatives(self.model, self._data_dT, self._q,
                                             np.zeros_like(v), v)[0]
        return 0.5 * dtau_dq[:, ARM].T @ v

    # ------------------------------------------------------------ kinematics
    def ee_forces(self, wrench_e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f_b, m_b, tau): the generalized forces J_e^T [R_be f; R_be m] of a wrench on the
        end effector (``wrench_e``: force at the ee origin, then torque, ee axes), with J_e the
        ee's Jacobian in B per Pinocchio velocity [v_b, omega_b, qd] (Eq. 3)."""
        model, data, ee = self.model, self.data, self.rm.ee_frame
        pin.updateFramePlacement(model, data, ee)
        J = pin.getFrameJacobian(model, data, ee, pin.LOCAL_WORLD_ALIGNED)
        R_be = data.oMf[ee].rotation
        g = J.T @ np.concatenate([R_be @ wrench_e[:3], R_be @ wrench_e[3:]])
        return g[0:3], g[3:6], g[6:]

    def body_kinematics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frames of the bodies in ``BODY_NAMES`` order (base, link_1..7), fixed-base arm Jacobians.

        Returns ``R_bi`` (8, 3, 3), ``p_bi_b`` (8, 3) [m] (origin of frame i in B)
        and ``J_i`` (8, 6, 7): [linear; angular] velocity of frame i's origin per
        qd, in B with the base held (the paper's J_p of Eq. 3); zero for the base.
        """
        if self._core is not None:
            R, p, J = self._core.body_kinematics()
            n = len(self._body_joints)
            return R.reshape(n, 3, 3), p, J.reshape(n, 6, N_JOINTS)
        data = self.data
        R = np.array([data.oMi[j].rotation for j in self._body_joints])
        p = np.array([data.oMi[j].translation for j in self._body_joints])
        J = np.array([pin.getJointJacobian(self.model, data, j, pin.LOCAL_WORLD_ALIGNED)[:, ARM]
                      for j in self._body_joints])
        return R, p, J
