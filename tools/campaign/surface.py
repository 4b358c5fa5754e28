"""Points on the robot's outer contact surface, for contacts drawn at random.

A body's contact shape (``config/robot.yaml``, :class:`sim_bridge.schema.Shape`)
is a capsule, a sphere or a box in the body's frame. :func:`sample_surface`
draws a point uniformly over its area with the outward normal there;
:func:`outer_contact` keeps drawing until the point lies outside every other
body at the robot's configuration (a point inside a neighbouring link, near a
joint, cannot be touched), and returns the point in the body's frame with the
inward force direction in world, tilted from the normal by up to ``tilt`` (a
frictionless contact pushes along the inward normal: ``tilt`` 0).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from sim_bridge.model import RobotModel, build_model
from sim_bridge.schema import InitialState, RobotConfig, Shape

#: draws of :func:`outer_contact` before it gives up on a body buried in the others
MAX_DRAWS = 1000


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _perpendicular(a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A unit vector perpendicular to the unit ``a``, at a uniform random azimuth."""
    e1 = _unit(np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0]))
    e2 = np.cross(a, e1)
    phi = rng.uniform(0.0, 2.0 * np.pi)
    return np.cos(phi) * e1 + np.sin(phi) * e2


def _sphere_direction(rng: np.random.Generator) -> np.ndarray:
    return _unit(rng.normal(size=3))


def sample_surface(shape: Shape, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A point uniform over the shape's surface and the outward unit normal there (body frame)."""
    if shape.type == "sphere":
        n = _sphere_direction(rng)
        return shape.center + shape.radius * n, n
    if shape.type == "box":
        h = shape.half_extents
        areas = np.array([h[1] * h[2], h[0] * h[2], h[0] * h[1]] * 2)
        face = int(rng.choice(6, p=areas / areas.sum()))
        axis, sign = face % 3, 1.0 if face < 3 else -1.0
        n = np.zeros(3)
        n[axis] = sign
        p = shape.center + rng.uniform(-1.0, 1.0, 3) * h
        p[axis] = shape.center[axis] + sign * h[axis]
        return p, n
    d = shape.p1 - shape.p0
    length, r = float(np.linalg.norm(d)), shape.radius
    side, caps = 2.0 * np.pi * r * length, 4.0 * np.pi * r * r
    if rng.uniform() * (side + caps) < side:            # the cylinder
        a = d / length
        n = _perpendicular(a, rng)
        return shape.p0 + rng.uniform() * d + r * n, n
    n = _sphere_direction(rng)                          # an end cap: the half facing out
    end = shape.p0 if length == 0.0 or n @ d < 0 else shape.p1
    return end + r * n, n


def depth(shape: Shape, x: np.ndarray) -> float:
    """How deep the point ``x`` (shape's frame) lies inside the shape [m]; < 0 outside."""
    if shape.type == "sphere":
        return shape.radius - float(np.linalg.norm(x - shape.center))
    if shape.type == "box":
        return float(np.min(shape.half_extents - np.abs(x - shape.center)))
    d = shape.p1 - shape.p0
    s = float(np.clip((x - shape.p0) @ d / max(d @ d, 1e-300), 0.0, 1.0))
    return shape.radius - float(np.linalg.norm(x - shape.p0 - s * d))


@dataclass(frozen=True)
class SurfaceContact:
    """A contact drawn on the outer surface: where, and the direction of its force."""

    body: str
    point_b: np.ndarray       # [m] on the body's surface, in the body's frame
    normal_b: np.ndarray      # outward unit normal there, body frame
    direction_w: np.ndarray   # unit force direction in world (inward, tilted)


class RobotSurface:
    """The robot's contact shapes at one configuration: the base CoM ``p_tb_t`` in world, its
    orientation ``q_tb`` (x, y, z, w) and the joint angles ``q_arm``; ``rm``: the robot's
    model if built already."""

    def __init__(self, robot: RobotConfig, p_tb_t: np.ndarray, q_tb: np.ndarray,
                 q_arm: np.ndarray, rm: RobotModel | None = None):
        rm = rm if rm is not None else build_model(robot)
        data = rm.model.createData()
        pin.forwardKinematics(rm.model, data, np.concatenate([p_tb_t, q_tb, q_arm]))
        self.shapes = robot.shapes
        #: body -> (R_wb, p_wb): the body frame's pose in world
        self.pose = {name: (data.oMi[j].rotation.copy(), data.oMi[j].translation.copy())
                     for name, j in rm.body_joints.items()}

    @classmethod
    def at_initial(cls, robot: RobotConfig, initial: InitialState,
                   rm: RobotModel | None = None) -> "RobotSurface":
        """The shapes at a scenario's initial state."""
        return cls(robot, initial.base_position, initial.base_orientation,
                   initial.joint_positions, rm)

    def to_world(self, body: str, x_b: np.ndarray) -> np.ndarray:
        R, p = self.pose[body]
        return R @ x_b + p

    def buried(self, body: str, point_b: np.ndarray, margin: float = 0.0) -> bool:
        """Whether the point of ``body`` lies inside another body (deeper than ``margin``)."""
        x_w = self.to_world(body, point_b)
        for other, shape in self.shapes.items():
            R, p = self.pose[other]
            if other != body and depth(shape, R.T @ (x_w - p)) > margin:
                return True
        return False

    def contact(self, body: str, rng: np.random.Generator, tilt_rad: float = 0.0
                ) -> SurfaceContact:
        """A point of ``body``'s outer surface, uniform over its area, and an inward force
        direction at most ``tilt_rad`` from the normal (uniform azimuth). ValueError if
        :data:`MAX_DRAWS` draws all fall inside other bodies."""
        for _ in range(MAX_DRAWS):
            point_b, n_b = sample_surface(self.shapes[body], rng)
            if not self.buried(body, point_b):
                break
        else:
            raise ValueError(f"{body}: no point of its contact shape lies outside the other "
                             f"bodies in {MAX_DRAWS} draws")
        inward = -n_b
        if tilt_rad > 0.0:
            angle = rng.uniform(0.0, tilt_rad)
            inward = np.cos(angle) * inward + np.sin(angle) * _perpendicular(inward, rng)
        R, _ = self.pose[body]
        return SurfaceContact(body, point_b, n_b, _unit(R @ inward))
