"""Contact law: k delta + d delta_dot along the obstacle normal, never pulling, no friction."""
from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.contact import ContactModel, normal_force
from sim_bridge.schema import Obstacle, Shape

K, D = 5000.0, 50.0
PLANE = Obstacle("floor", "plane", K, D, point=np.array([0.0, 0.0, 0.0]),
                 normal=np.array([0.0, 0.0, 1.0]))
CAPSULE = Shape("capsule", radius=0.05, p0=np.zeros(3), p1=np.array([0.0, 0.0, 0.2]))


def test_capsule_pressed_into_a_plane_gives_k_delta_plus_d_delta_dot():
    depth, speed = 0.01, 0.2                      # [m], [m/s] moving into the plane
    # Capsule tilted 30 deg; its lower end 1 cm inside the plane z < 0.
    a = np.deg2rad(30.0)
    R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    p = np.array([0.3, 0.1, 0.05 - depth])        # p0 is the lower end: z = r - depth
    model = ContactModel({"link_5": CAPSULE}, (PLANE,))
    poses = {"link_5": (R, p)}
    pairs = model.candidates(poses, margin=0.02)
    contacts = model.contacts(pairs, poses)
    assert len(contacts) == 1
    c = contacts[0]
    assert c.depth == pytest.approx(depth)
    assert np.allclose(c.point_w, [0.3, 0.1, -depth])          # deepest surface point
    f = normal_force(c, np.array([0.1, -0.3, -speed]))         # tangential speed: no friction
    assert np.allclose(f, [0.0, 0.0, K * depth + D * speed])


def test_force_never_pulls_when_separating_fast():
    R, p = np.eye(3), np.array([0.0, 0.0, 0.05 - 0.001])
    model = ContactModel({"link_1": CAPSULE}, (PLANE,))
    poses = {"link_1": (R, p)}
    (c,) = model.contacts(model.candidates(poses, 0.02), poses)
    assert np.all(normal_force(c, np.array([0.0, 0.0, 1.0])) == 0.0)   # k d - d v < 0


def test_capsule_flat_on_plane_touches_at_both_ends_and_far_bodies_are_skipped():
    R = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])            # capsule axis along world -y
    model = ContactModel({"link_3": CAPSULE, "base": Shape(
        "box", center=np.zeros(3), half_extents=np.array([0.6, 0.6, 0.6]))}, (PLANE,))
    poses = {"link_3": (R, np.array([0.0, 0.0, 0.045])),
             "base": (np.eye(3), np.array([0.0, 0.0, 2.0]))}
    pairs = model.candidates(poses, 0.02)
    assert [b.name for b, _ in pairs] == ["link_3"]
    contacts = model.contacts(pairs, poses)
    assert len(contacts) == 2 and all(c.depth == pytest.approx(0.005) for c in contacts)


def test_sphere_obstacle_against_capsule_side():
    ball = Obstacle("ball", "sphere", K, D, center=np.array([0.1, 0.0, 0.1]), radius=0.06)
    model = ContactModel({"link_5": CAPSULE}, (ball,))
    poses = {"link_5": (np.eye(3), np.zeros(3))}
    (c,) = model.contacts(model.candidates(poses, 0.02), poses)
    assert c.depth == pytest.approx(0.06 + 0.05 - 0.1)
    assert np.allclose(c.normal_w, [-1.0, 0.0, 0.0])
    assert np.allclose(c.point_w, [0.05, 0.0, 0.1])
