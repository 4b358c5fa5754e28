"""The 3D scene stage (sim_bridge/scene.py) and its markers' codec.

The robot's markers are checked against forward kinematics written out here
from the config alone (mount, joint axes, link lengths: a chain of rotations
about the axes), not Pinocchio's nor the URDF's; positions to 1e-12 m (a few
products of O(1) numbers). The contact markers against the payloads'
numbers; the bytes against rclpy's own deserializer.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from visualization_msgs.msg import Marker as MarkerMsg
from visualization_msgs.msg import MarkerArray

from msgs_py import topics as T
from msgs_py.codecs import MarkersCodec
from msgs_py.convert import MessageError
from sim_bridge.config import CONFIG_DIR
from sim_bridge.rotations import quat_to_matrix, rotvec_to_quat
from sim_bridge.scene import SceneInputs, SceneStage, load_scene
from sim_bridge.schema import Obstacle, load_plant, load_robot, load_scenario
from sim_bridge.signals import Joints, Located, Odometry, Wrench

ROBOT, PLANT = load_robot(), load_plant()
CFG = load_scene()
SCENARIO = load_scenario(CONFIG_DIR / "scenarios" / "collision_reaction.yaml")


def _stage(obstacles=None) -> SceneStage:
    sc = SCENARIO if obstacles is None else dataclasses.replace(SCENARIO, obstacles=obstacles)
    return SceneStage(CFG, ROBOT, sc, PLANT)


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    return quat_to_matrix(rotvec_to_quat(axis * angle))


def _link_poses(p_tb, R_tb, q):
    """link_i in world by the chain of the config (independent of the model)."""
    poses, R, p, offset = [], R_tb, p_tb, ROBOT.mount_position
    for link, q_i in zip(ROBOT.links, q):
        p = p + R @ offset
        R = R @ _axis_rotation(link.joint_axis, q_i)
        poses.append((R, p))
        offset = np.array([0.0, 0.0, link.length])
    return poses


def _inputs(rng, **overrides) -> SceneInputs:
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    base = dict(base_odom=Odometry(rng.normal(size=3), quat, np.zeros(3), np.zeros(3)),
                joint_states=Joints(rng.uniform(-2, 2, 7), np.zeros(7), np.zeros(7)),
                com=rng.normal(size=3), contact=Wrench("none", np.zeros(3), np.zeros(3)),
                contact_point=Located("none", np.zeros(3)),
                estimated_contact=Wrench("none", np.zeros(3), np.zeros(3)),
                estimated_point=Located("none", np.zeros(3)),
                setpoint=Joints(position=rng.normal(size=10)))
    return SceneInputs(**{**base, **overrides})


def _by(markers):
    return {(m.ns, m.id): m for m in markers}


def test_the_robot_is_drawn_at_its_true_pose():
    rng = np.random.default_rng(18)
    u = _inputs(rng)
    markers = _by(_stage().step(0, u).markers)
    o = u.base_odom
    box = markers[("base", 0)]
    assert box.kind == "cube"
    np.testing.assert_allclose(box.scale, 2 * ROBOT.base_shape.half_extents)
    np.testing.assert_allclose(box.position, o.p_tb_t, atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(box.orientation), quat_to_matrix(o.q_tb), atol=1e-12)
    for link, (R, p) in zip(ROBOT.links, _link_poses(o.p_tb_t, quat_to_matrix(o.q_tb),
                                                     u.joint_states.position)):
        r, (p0, p1) = link.shape.radius, (link.shape.p0, link.shape.p1)
        cylinder, end0, end1 = (markers[(link.name, k)] for k in range(3))
        np.testing.assert_allclose(cylinder.position, p + R @ (0.5 * (p0 + p1)), atol=1e-12)
        np.testing.assert_allclose(quat_to_matrix(cylinder.orientation)[:, 2], R[:, 2],
                                   atol=1e-12)
        np.testing.assert_allclose(cylinder.scale, [2 * r, 2 * r, np.linalg.norm(p1 - p0)])
        np.testing.assert_allclose(end0.position, p + R @ p0, atol=1e-12)
        np.testing.assert_allclose(end1.position, p + R @ p1, atol=1e-12)
    np.testing.assert_allclose(markers[("com", 0)].position, u.com)
    np.testing.assert_allclose(markers[("com_setpoint", 0)].position, u.setpoint.position[:3])
    assert not any(ns.startswith("contact") for ns, _ in markers)     # no contact: none drawn


def test_true_and_estimated_contacts_are_arrows_ending_at_their_points():
    rng = np.random.default_rng(5)
    u0 = _inputs(rng)
    f_true, f_est = np.array([0.0, -20.0, 5.0]), np.array([1.0, -18.0, 4.0])
    u = _inputs(np.random.default_rng(5), contact=Wrench("link_5", f_true, np.zeros(3)),
                contact_point=Located("link_5", np.array([0.05, 0.0, 0.09])),
                estimated_contact=Wrench("link_5", f_est, np.zeros(3)),
                estimated_point=Located("link_5", np.array([0.04, 0.01, 0.1])))
    markers = _by(_stage().step(0, u).markers)
    R, p = _link_poses(u0.base_odom.p_tb_t, quat_to_matrix(u0.base_odom.q_tb),
                       u0.joint_states.position)[4]
    for role, f, point in (("contact_true", f_true, u.contact_point.v),
                           ("contact_estimated", f_est, u.estimated_point.v)):
        p_w = R @ point + p
        np.testing.assert_allclose(markers[(role, 0)].position, p_w, atol=1e-12)
        arrow = markers[(role, 1)]
        assert arrow.kind == "arrow"
        np.testing.assert_allclose(arrow.points, [p_w - CFG.force_scale * f, p_w], atol=1e-12)
    detected_not_isolated = _inputs(np.random.default_rng(5),
                                    estimated_contact=Wrench("none", f_est, np.zeros(3)))
    assert ("contact_estimated", 1) not in _by(_stage().step(0, detected_not_isolated).markers)


def test_scene_runs_at_its_rate_and_needs_the_pose():
    stage, rng = _stage(), np.random.default_rng(1)
    tick = PLANT.tick_ns
    drawn = [k for k in range(200) if stage.step(k * tick, _inputs(rng)).markers is not None]
    assert len(drawn) == CFG.rate                      # one simulated second
    assert stage.step(0, _inputs(rng, base_odom=None)).markers is None


def test_obstacles_are_drawn_where_they_are():
    plane = Obstacle("wall", "plane", 1.0, 0.0, point=np.array([1.0, 0.0, 0.0]),
                     normal=np.array([-1.0, 0.0, 0.0]))
    ball = Obstacle("ball", "sphere", 1.0, 0.0, center=np.array([0.5, 0.2, 1.0]), radius=0.03)
    markers = _by(_stage((plane, ball)).step(0, _inputs(np.random.default_rng(2))).markers)
    slab, sphere = markers[("obstacles", 0)], markers[("obstacles", 1)]
    np.testing.assert_allclose(quat_to_matrix(slab.orientation)[:, 2], plane.normal, atol=1e-15)
    np.testing.assert_allclose(slab.position, plane.point - 0.5 * CFG.plane_thickness *
                               plane.normal)                       # the slab behind the plane
    np.testing.assert_allclose(sphere.position, ball.center)
    np.testing.assert_allclose(sphere.scale, [0.06] * 3)


def test_markers_bytes_are_a_marker_array_that_replaces_the_last_scene():
    markers = _stage().step(0, _inputs(np.random.default_rng(3), contact=Wrench(
        "base", np.array([3.0, 0.0, 0.0]), np.zeros(3)), contact_point=Located(
        "base", np.array([0.6, 0.0, 0.0])))).markers
    codec = MarkersCodec()
    data = codec.encode(1_234_000_000, markers)
    msg = deserialize_message(data, MarkerArray)            # rclpy's own reader
    assert msg.markers[0].action == MarkerMsg.DELETEALL
    assert len(msg.markers) == len(markers) + 1
    assert all(m.header.frame_id == "world" and m.header.stamp.sec == 1 and
               m.header.stamp.nanosec == 234_000_000 for m in msg.markers)
    ns, back = codec.decode(data, T.SCENE_MARKERS.name)
    assert ns == 1_234_000_000 and len(back) == len(markers)
    for a, b in zip(markers, back):
        assert (a.ns, a.id, a.kind) == (b.ns, b.id, b.kind)
        np.testing.assert_allclose(b.position, a.position)
        np.testing.assert_allclose(b.color, a.color, rtol=1e-7)      # float32 on the wire
        assert (a.points is None) == (b.points is None)
    bad = markers[0].__class__(**{**{f: getattr(markers[0], f) for f in markers[0].__slots__},
                                  "position": np.array([np.nan, 0.0, 0.0])})
    with pytest.raises(MessageError, match="/scene/markers: marker base/0"):
        codec.check((bad,), T.SCENE_MARKERS.name)
