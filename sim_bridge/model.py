"""Pinocchio model of the free-flying robot, built from ``config/robot.yaml``.

Joint tree: a free-flyer root (the spacecraft, frame ``base`` at its CoM),
then the 7 revolute arm joints ``joint_1`` ... ``joint_7`` (frame ``link_i``
on joint i's axis). With ``with_vscmg=True`` (the plant's model) each VSCMG
is two more revolute joints, a gimbal on the base about n_g and a wheel on the
gimbal about n_s (Table 2 inertias), so the coupling of base, arm and VSCMGs
is exact. The flight software builds the model without them and accounts for
the VSCMG momentum separately (Eq. 72-73); their masses are in the base mass
(Table 1, Eq. 65 "including the point masses of the VSCMG").

Configuration layout (Pinocchio's): ``q = [p_tb (3), quat R_tb (x, y, z, w),
q_arm (7), (gamma_i, wheel angle_i) per VSCMG]``; velocity ``v = [v_b, omega_b
(in base), qdot_arm (7), (gamma_dot_i, omega_w_i) per VSCMG]``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from sim_bridge.schema import ActuatorsConfig, RobotConfig

ARM_Q = slice(7, 14)   # arm joint positions in q
ARM_V = slice(6, 13)   # arm joint velocities in v


@dataclass
class RobotModel:
    """A Pinocchio model plus the indices a user needs (frames, joints)."""

    model: pin.Model
    base_frame: int
    link_frames: tuple[int, ...]       # frame ids of link_1..link_7 (on the joints)
    ee_frame: int
    link_joints: tuple[int, ...]       # joint ids of joint_1..joint_7
    vscmg_gimbal_v: np.ndarray         # velocity indices of the gimbals (empty without VSCMG)
    vscmg_wheel_v: np.ndarray          # velocity indices of the wheels
    vscmg_gimbal_q: np.ndarray
    vscmg_wheel_q: np.ndarray

    @property
    def body_joints(self) -> dict[str, int]:
        """Joint id carrying each body: ``base`` -> root joint, ``link_i`` -> joint_i."""
        return {"base": 1, **{f"link_{i + 1}": j for i, j in enumerate(self.link_joints)}}

    @property
    def total_mass(self) -> float:
        return float(sum(inertia.mass for inertia in self.model.inertias))


def _inertia(mass: float, principal: np.ndarray, com: np.ndarray) -> pin.Inertia:
    return pin.Inertia(mass, np.asarray(com, float), np.diag(principal))


def build_model(robot: RobotConfig, actuators: ActuatorsConfig | None = None,
                with_vscmg: bool = False) -> RobotModel:
    """Build the model; ``with_vscmg`` adds the gimbal and wheel joints (needs ``actuators``)."""
    model = pin.Model()
    model.name = "freeflyer"
    model.gravity = pin.Motion.Zero()     # orbit: no gravity, no disturbances (Sect. II.A)
    root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base_joint")
    model.appendBodyToJoint(root, _inertia(robot.base_mass, robot.base_inertia, np.zeros(3)),
                            pin.SE3.Identity())
    base_frame = model.addFrame(pin.Frame("base", root, 0, pin.SE3.Identity(),
                                          pin.FrameType.BODY))

    parent, placement = root, pin.SE3(np.eye(3), robot.mount_position)
    link_joints, link_frames = [], []
    for i, link in enumerate(robot.links, start=1):
        jid = model.addJoint(parent, pin.JointModelRevoluteUnaligned(link.joint_axis),
                             placement, f"joint_{i}")
        model.appendBodyToJoint(jid, _inertia(link.mass, link.inertia, link.com),
                                pin.SE3.Identity())
        link_frames.append(model.addFrame(pin.Frame(link.name, jid, 0, pin.SE3.Identity(),
                                                    pin.FrameType.BODY)))
        link_joints.append(jid)
        parent, placement = jid, pin.SE3(np.eye(3), np.array([0.0, 0.0, link.length]))
    ee_frame = model.addFrame(pin.Frame("ee", link_joints[-1], 0,
                                        pin.SE3(np.eye(3), robot.ee_offset), pin.FrameType.OP_FRAME))

    g_v, w_v, g_q, w_q = [], [], [], []
    if with_vscmg:
        if actuators is None:
            raise ValueError("with_vscmg=True needs the actuators config")
        vs = actuators.vscmg
        U_s, U_t, U_g = vs.axes()
        gimbal_only = vs.I_c - vs.I_w      # gimbal structure alone, (s, t, g) axes
        for k, (s, t, g, p) in enumerate(zip(U_s, U_t, U_g, vs.positions()), start=1):
            R_bv = np.column_stack([s, t, g])    # VSCMG frame {s, t, g} in base
            gid = model.addJoint(root, pin.JointModelRevoluteUnaligned(np.array([0.0, 0.0, 1.0])),
                                 pin.SE3(R_bv, p), f"vscmg_{k}_gimbal")
            model.appendBodyToJoint(gid, _inertia(0.0, gimbal_only, np.zeros(3)),
                                    pin.SE3.Identity())
            wid = model.addJoint(gid, pin.JointModelRevoluteUnaligned(np.array([1.0, 0.0, 0.0])),
                                 pin.SE3.Identity(), f"vscmg_{k}_wheel")
            model.appendBodyToJoint(wid, _inertia(0.0, vs.I_w, np.zeros(3)), pin.SE3.Identity())
            g_v.append(model.joints[gid].idx_v)
            w_v.append(model.joints[wid].idx_v)
            g_q.append(model.joints[gid].idx_q)
            w_q.append(model.joints[wid].idx_q)
    return RobotModel(model, base_frame, tuple(link_frames), ee_frame, tuple(link_joints),
                      np.array(g_v, int), np.array(w_v, int), np.array(g_q, int),
                      np.array(w_q, int))
