"""The robot's URDF (sim_bridge/robot_description.py) and the models built from it.

The Pinocchio models are built from the URDF (sim_bridge/model.py); here they
are checked against the models as they were built joint by joint from
``config/robot.yaml`` before the URDF existed (:func:`_hand_built`, kept here
as the independent answer): the same joints (types, parents, placements,
axes), inertias and frames, and the same dynamics, all exactly (tolerance 0):
the URDF holds the config's doubles written with ``repr`` (read back exactly),
and the same joint types with the same doubles take the same operations, so
every recorded run and the native kernels (native/model.hpp) see the model
they saw before.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from sim_bridge.model import build_model
from sim_bridge.robot_description import robot_urdf, solids
from sim_bridge.schema import Shape, load_actuators, load_robot

ROBOT, ACT = load_robot(), load_actuators()


def _hand_built(with_vscmg: bool) -> pin.Model:
    """The model built joint by joint from the config, as before the URDF."""
    model = pin.Model()
    model.gravity = pin.Motion.Zero()
    root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base_joint")
    model.appendBodyToJoint(root, pin.Inertia(ROBOT.base_mass, np.zeros(3),
                                              np.diag(ROBOT.base_inertia)), pin.SE3.Identity())
    model.addFrame(pin.Frame("base", root, 0, pin.SE3.Identity(), pin.FrameType.BODY))
    parent, placement = root, pin.SE3(np.eye(3), ROBOT.mount_position)
    for i, link in enumerate(ROBOT.links, start=1):
        jid = model.addJoint(parent, pin.JointModelRevoluteUnaligned(link.joint_axis),
                             placement, f"joint_{i}")
        model.appendBodyToJoint(jid, pin.Inertia(link.mass, link.com, np.diag(link.inertia)),
                                pin.SE3.Identity())
        model.addFrame(pin.Frame(link.name, jid, 0, pin.SE3.Identity(), pin.FrameType.BODY))
        parent, placement = jid, pin.SE3(np.eye(3), np.array([0.0, 0.0, link.length]))
    model.addFrame(pin.Frame("ee", parent, 0, pin.SE3(np.eye(3), ROBOT.ee_offset),
                             pin.FrameType.OP_FRAME))
    if with_vscmg:
        vs = ACT.vscmg
        for k, (s, t, g, p) in enumerate(zip(*vs.axes(), vs.positions()), start=1):
            gid = model.addJoint(root, pin.JointModelRevoluteUnaligned(np.array([0.0, 0.0, 1.0])),
                                 pin.SE3(np.column_stack([s, t, g]), p), f"vscmg_{k}_gimbal")
            model.appendBodyToJoint(gid, pin.Inertia(0.0, np.zeros(3), np.diag(vs.I_c - vs.I_w)),
                                    pin.SE3.Identity())
            wid = model.addJoint(gid, pin.JointModelRevoluteUnaligned(np.array([1.0, 0.0, 0.0])),
                                 pin.SE3.Identity(), f"vscmg_{k}_wheel")
            model.appendBodyToJoint(wid, pin.Inertia(0.0, np.zeros(3), np.diag(vs.I_w)),
                                    pin.SE3.Identity())
    return model


@pytest.fixture(params=[False, True], ids=["flight", "plant"])
def models(request):
    rm = build_model(ROBOT, ACT, with_vscmg=request.param)
    return rm, _hand_built(request.param)


def test_models_have_the_same_joints_inertias_and_frames(models):
    rm, ref = models
    m = rm.model
    assert (m.njoints, m.nq, m.nv) == (ref.njoints, ref.nq, ref.nv)
    assert list(m.names) == list(ref.names) and list(m.parents) == list(ref.parents)
    np.testing.assert_array_equal(m.gravity.vector, np.zeros(6))
    for j in range(1, m.njoints):
        assert (m.joints[j].idx_q, m.joints[j].idx_v) == (ref.joints[j].idx_q,
                                                          ref.joints[j].idx_v)
        assert m.joints[j].shortname() == ref.joints[j].shortname(), m.names[j]
        np.testing.assert_array_equal(m.jointPlacements[j].homogeneous,
                                      ref.jointPlacements[j].homogeneous)
        np.testing.assert_array_equal(m.inertias[j].toDynamicParameters(),
                                      ref.inertias[j].toDynamicParameters())
        if j > 1:
            np.testing.assert_array_equal(m.joints[j].extract().axis,
                                          ref.joints[j].extract().axis)
    for name in ("base", *(link.name for link in ROBOT.links), "ee"):
        f, g = m.frames[m.getFrameId(name)], ref.frames[ref.getFrameId(name)]
        assert f.parentJoint == g.parentJoint, name
        np.testing.assert_array_equal(f.placement.homogeneous, g.placement.homogeneous)
    assert rm.total_mass == pytest.approx(ROBOT.base_mass + sum(lk.mass for lk in ROBOT.links),
                                          rel=1e-15)     # a sum of 8 masses


def test_models_have_the_same_dynamics(models):
    rm, ref = models
    m = rm.model
    data, ref_data = m.createData(), ref.createData()
    rng = np.random.default_rng(18)
    for _ in range(50):
        q = pin.neutral(m)
        quat = rng.normal(size=4)
        q[0:3], q[3:7], q[7:] = rng.normal(size=3), quat / np.linalg.norm(quat), \
            rng.uniform(-3.0, 3.0, m.nq - 7)
        v, a = rng.normal(size=m.nv), rng.normal(size=m.nv)
        v[13:] *= 100.0                                   # wheel-speed scale, when present
        M, M_ref = pin.crba(m, data, q), pin.crba(ref, ref_data, q)
        tau, tau_ref = pin.rnea(m, data, q, v, a), pin.rnea(ref, ref_data, q, v, a)
        np.testing.assert_array_equal(np.triu(M), np.triu(M_ref))
        np.testing.assert_array_equal(tau, tau_ref)


def test_urdf_names_the_icd_links_and_joints_and_carries_the_contact_shapes():
    root = ET.fromstring(robot_urdf(ROBOT))
    links = {e.get("name"): e for e in root.iter("link")}
    assert list(links) == ["base", *(f"link_{i}" for i in range(1, 8)), "ee"]
    joints = [(e.get("name"), e.get("type")) for e in root.iter("joint")]
    assert joints == [(f"joint_{i}", "revolute") for i in range(1, 8)] + [("ee_joint", "fixed")]
    base = links["base"].find("collision/geometry/box")
    assert [float(x) for x in base.get("size").split()] == list(2 * ROBOT.base_shape.half_extents)
    for link in ROBOT.links:
        collisions = links[link.name].findall("collision")
        visuals = links[link.name].findall("visual")
        assert len(collisions) == len(visuals) == len(solids(link.shape))
        radii = {float(g.get("radius")) for c in collisions for g in c.find("geometry")}
        assert radii == {link.shape.radius}
        assert all(v.find("material") is not None for v in visuals)


def test_a_capsule_is_a_cylinder_between_its_ends_and_two_spheres():
    p0, p1 = np.array([0.1, -0.2, 0.3]), np.array([0.4, 0.2, 0.3])
    cylinder, end0, end1 = solids(Shape("capsule", radius=0.05, p0=p0, p1=p1))
    assert cylinder.kind == "cylinder" and cylinder.size == (0.05, pytest.approx(0.5))
    np.testing.assert_allclose(cylinder.center, 0.5 * (p0 + p1))
    np.testing.assert_allclose(cylinder.R[:, 2], (p1 - p0) / 0.5, atol=1e-15)   # its z axis
    np.testing.assert_array_equal(end0.center, p0)
    np.testing.assert_array_equal(end1.center, p1)
    assert (end0.kind, end0.size) == ("sphere", (0.05,))
    (sphere,) = solids(Shape("capsule", radius=0.04, p0=p0, p1=p0))
    assert sphere.kind == "sphere"
