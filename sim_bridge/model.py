"""Pinocchio model of the free-flying robot, built from its URDF (``config/robot.yaml``).

Joint tree: a free-flyer root (the spacecraft, frame ``base`` at its CoM),
then the 7 revolute arm joints ``joint_1`` ... ``joint_7`` (frame ``link_i``
on joint i's axis), as the URDF of :mod:`sim_bridge.robot_description`
describes them. With ``with_vscmg=True`` (the plant's model) each VSCMG
is two more revolute joints, a gimbal on the base about n_g and a wheel on the
gimbal about n_s (Table 2 inertias), so the coupling of base, arm and VSCMGs
is exact. The flight software builds the model without them and accounts for
the VSCMG momentum separately (Eq. 72-73); their masses are in the base mass
(Table 1, Eq. 65 "including the point masses of the VSCMG"). They are added
here, not in the URDF: they are actuators inside the base (``config/actuators.yaml``),
and a wheel spins without end, which in URDF is a ``continuous`` joint, a
unit-circle joint in Pinocchio (two coordinates) that would change the
configuration layout below.

Configuration layout (Pinocchio's): ``q = [p_tb (3), quat R_tb (x, y, z, w),
q_arm (7), (gamma_i, wheel angle_i) per VSCMG]``; velocity ``v = [v_b, omega_b
(in base), qdot_arm (7), (gamma_dot_i, omega_w_i) per VSCMG]``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from sim_bridge.robot_description import robot_urdf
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


def _inertia(principal: np.ndarray) -> pin.Inertia:
    """A massless body's rotational inertia about its frame's origin (a VSCMG's parts)."""
    return pin.Inertia(0.0, np.zeros(3), np.diag(principal))


def _revolute_axis(joint) -> np.ndarray:
    """A revolute joint's axis in its frame, whichever Pinocchio type it is (RX, RY, RZ,
    unaligned): the angular part of its motion subspace."""
    data = joint.createData()
    joint.calc(data, np.zeros(joint.nq))
    return np.array(data.S).reshape(6)[3:]


def _from_urdf(robot: RobotConfig) -> pin.Model:
    """The model Pinocchio's URDF parser reads from :func:`robot_urdf` (with the free-flyer
    root ``base_joint``), each arm joint then a RevoluteUnaligned joint about its axis, and
    its placements, inertias and frames as parsed. The parser makes a joint about a
    coordinate axis RX, RY or RZ, whose kinematics round differently; the native kernels
    know RevoluteUnaligned only (native/model.hpp), and the Python reference must be the
    very model they rebuild."""
    parsed = pin.buildModelFromXML(robot_urdf(robot), pin.JointModelFreeFlyer(), "base_joint")
    model = pin.Model()
    model.name = parsed.name
    for j in range(1, parsed.njoints):
        joint = parsed.joints[j]
        if joint.shortname() != "JointModelFreeFlyer":
            joint = pin.JointModelRevoluteUnaligned(_revolute_axis(joint))
        jid = model.addJoint(parsed.parents[j], joint, parsed.jointPlacements[j],
                             parsed.names[j])
        model.inertias[jid] = parsed.inertias[j]     # as parsed (appending would round again)
    for frame in list(parsed.frames)[1:]:          # the universe frame is in every model
        model.addFrame(frame, False)               # its inertia is in its joint's already
    return model


def build_model(robot: RobotConfig, actuators: ActuatorsConfig | None = None,
                with_vscmg: bool = False) -> RobotModel:
    """Build the model from the robot's URDF (:func:`sim_bridge.robot_description.robot_urdf`);
    ``with_vscmg`` adds the gimbal and wheel joints (needs ``actuators``).

    What the URDF cannot hold is added here: the free-flyer root (``base_joint``), zero
    gravity, and the VSCMG joints (module docstring)."""
    model = _from_urdf(robot)
    model.gravity = pin.Motion.Zero()     # orbit: no gravity, no disturbances (Sect. II.A)
    root = model.getJointId("base_joint")
    link_joints = tuple(model.getJointId(f"joint_{i}") for i in range(1, len(robot.links) + 1))
    link_frames = tuple(model.getFrameId(link.name, pin.FrameType.BODY) for link in robot.links)
    base_frame = model.getFrameId("base", pin.FrameType.BODY)
    ee_frame = model.getFrameId("ee", pin.FrameType.BODY)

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
            model.appendBodyToJoint(gid, _inertia(gimbal_only),
                                    pin.SE3.Identity())
            wid = model.addJoint(gid, pin.JointModelRevoluteUnaligned(np.array([1.0, 0.0, 0.0])),
                                 pin.SE3.Identity(), f"vscmg_{k}_wheel")
            model.appendBodyToJoint(wid, _inertia(vs.I_w), pin.SE3.Identity())
            g_v.append(model.joints[gid].idx_v)
            w_v.append(model.joints[wid].idx_v)
            g_q.append(model.joints[gid].idx_q)
            w_q.append(model.joints[wid].idx_q)
    return RobotModel(model, base_frame, link_frames, ee_frame, link_joints,
                      np.array(g_v, int), np.array(w_v, int), np.array(g_q, int),
                      np.array(w_q, int))
