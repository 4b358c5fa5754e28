"""The grasped target (beyond the paper, Sect. VII): a rigid body the end effector holds.

The target is a rigid body of its own (mass, principal inertia about its CoM,
frame g at the CoM) integrated by the plant beside the robot, so the robot's
Pinocchio model is unchanged. While the grasp is closed a stiff spring-damper
ties the end-effector frame ``ee`` to a handle frame fixed on the target: the
handle is where ``ee`` was, relative to the target, at the instant the grasp
closed (the gripper closes on the target where it is, with no jump in force).
The grasp wrench on the robot, at the ee origin, world axes::

    f = k (p_h - p_e) + d (v_h - v_e)
    m = k_r R_e log3(R_e^T R_h) + d_r (omega_g - omega_e)

scaled by the gripper's engagement e(t) in [0, 1], which ramps up over
``closing_time`` from ``close`` and down over it from ``open`` (fingers take
time to close and open: the wrench never jumps, which a 200 Hz sensor could
not follow). Its opposite acts on the target at the same point, so momentum
is conserved exactly. ``/truth/wrist_wrench`` is this wrench in ``ee``.

The target starts at rest in world with its CoM at ``com`` in ``ee`` at t = 0,
axes those of ``ee`` then; the grasp closes at ``close`` and opens at ``open``
(scripted) or when the controller commands it open (``/control/gripper``, the
``release`` reaction), whichever comes first. Stiffness and damping are the plant's (``plant.grasp``): stiff
against the held mass, and slow enough for RK4 at the plant's substep
(``omega h`` well below 1, README "Values that are ours").
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from sim_bridge.schema import Grasp, GraspGains

#: [s] slack on the scripted grasp times, as on the scripted forces' windows.
TIME_EPS = 1e-9


def target_model(grasp: Grasp) -> pin.Model:
    """The target as a free-flyer Pinocchio model (velocity in its own frame, as the base's)."""
    model = pin.Model()
    model.gravity = pin.Motion.Zero()
    joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "target")
    model.appendBodyToJoint(joint, pin.Inertia(grasp.mass, np.zeros(3), np.diag(grasp.inertia)),
                            pin.SE3.Identity())
    return model


def grasp_wrench(gains: GraspGains, e: float, oMe: pin.SE3, v_e: np.ndarray, w_e: np.ndarray,
                 oMh: pin.SE3, v_h: np.ndarray, w_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(f, m) [N, N m] on the robot at the ee origin, world axes (module docstring), at
    engagement ``e``: ``oMe``, ``oMh`` the ee and handle poses, ``v_e``/``v_h`` their
    origins' velocities and ``w_e``/``w_g`` the angular velocities of the ee and the target,
    all in world."""
    R_e = oMe.rotation
    f = e * (gains.stiffness * (oMh.translation - oMe.translation) + gains.damping * (v_h - v_e))
    m = e * (gains.angular_stiffness * (R_e @ pin.log3(R_e.T @ oMh.rotation))
             + gains.angular_damping * (w_g - w_e))
    return f, m


class Target:
    """The target's state and dynamics; the grasp's handle while it is closed."""

    def __init__(self, grasp: Grasp, gains: GraspGains, oMe: pin.SE3):
        """``oMe``: the ee pose at t = 0 (the target's initial pose follows from it)."""
        self.grasp, self.gains = grasp, gains
        self.model = target_model(grasp)
        self.data = self.model.createData()
        self._fext = pin.StdVec_Force()
        for _ in range(self.model.njoints):
            self._fext.append(pin.Force.Zero())
        self.q = pin.SE3ToXYZQUAT(oMe * pin.SE3(np.eye(3), grasp.com))
        self.v = np.zeros(6)
        self.gMh: pin.SE3 | None = None    # the handle in the target's frame, while closed
        self.open_at = grasp.open          # [s] scripted, or commanded earlier (release)

    def release(self, t: float) -> None:
        """The gripper commanded open at ``t`` (from a scripted opening only brought forward)."""
        if self.open_at is None or t < self.open_at:
            self.open_at = t

    def held(self, t: float) -> bool:
        """Is the handle held over the tick starting at ``t`` (from closing until opened)?"""
        return self.grasp.close - TIME_EPS <= t and (
            self.open_at is None or t < self.open_at + self.gains.closing_time - TIME_EPS)

    def engagement(self, t: float) -> float:
        """e(t) in [0, 1]: up over the closing time from ``close``, down from the opening."""
        ramp = self.gains.closing_time
        e = min(max((t - self.grasp.close) / ramp, 0.0), 1.0)
        if self.open_at is not None:
            e = min(e, 1.0 - min(max((t - self.open_at) / ramp, 0.0), 1.0))
        return e

    def update_grasp(self, t: float, oMe: pin.SE3) -> None:
        """The grasp state of the tick starting at ``t`` (``oMe``: the ee pose then); on closing,
        the handle is the ee's pose relative to the target."""
        self.gMh = pin.XYZQUATToSE3(self.q).actInv(oMe) if self.held(t) else None

    def wrench_and_acceleration(self, t: float, oMe: pin.SE3, v_e: np.ndarray, w_e: np.ndarray,
                                q_g: np.ndarray, v_g: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, m) on the robot at the ee origin in world at time ``t`` (zero when open) and the
        target's acceleration (its Pinocchio velocity's derivative) under the opposite wrench."""
        oMg = pin.XYZQUATToSE3(q_g)
        if self.gMh is None:
            f = m = np.zeros(3)
            self._fext[1] = pin.Force.Zero()
        else:
            R_g = oMg.rotation
            oMh = oMg * self.gMh
            w_g = R_g @ v_g[3:]
            v_h = R_g @ v_g[:3] + np.cross(w_g, oMh.translation - oMg.translation)
            f, m = grasp_wrench(self.gains, self.engagement(t), oMe, v_e, w_e, oMh, v_h, w_g)
            f_g = R_g.T @ -f
            lever = R_g.T @ (oMe.translation - oMg.translation)
            self._fext[1] = pin.Force(f_g, R_g.T @ -m + np.cross(lever, f_g))
        a_g = pin.aba(self.model, self.data, q_g, v_g, np.zeros(6), self._fext)
        return f, m, a_g
