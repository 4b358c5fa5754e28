"""Unexpected contacts: penetration of the robot's shapes into obstacles (Sect. VI.A).

The normal force is a spring-damper on the penetration delta along the
obstacle's normal n (out of the obstacle), never pulling, without friction::

    f = max(0, k delta + d delta_dot) n

``delta_dot`` is the penetration rate, -n . v_p, with v_p the world velocity of
the robot's material point at the contact. Each penetrating feature (capsule
end, box vertex, closest point to a sphere) is one contact point, so a link
lying flat on a plane gets a force at both ends.

A broad phase (bounding spheres with a margin, once per control tick)
keeps the narrow phase to the body-obstacle pairs that can touch.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np

from sim_bridge.schema import Obstacle, Shape


@dataclass(frozen=True)
class ContactPoint:
    body: str             # base or link_i
    point_w: np.ndarray   # [m] contact point on the robot's surface, in world
    normal_w: np.ndarray  # unit obstacle normal, in world (direction of the force)
    depth: float          # [m] penetration delta > 0
    obstacle: Obstacle


@dataclass(frozen=True)
class _Body:
    name: str
    shape: Shape
    features: np.ndarray   # (k, 3) capsule ends / sphere centre / box corners, body frame
    radius: float          # inflation of the features (0 for a box)
    bound_center: np.ndarray
    bound_radius: float


def _compile(name: str, shape: Shape) -> _Body:
    if shape.type == "capsule":
        feats, r = np.stack([shape.p0, shape.p1]), shape.radius
    elif shape.type == "sphere":
        feats, r = shape.center[None, :], shape.radius
    else:
        corners = np.array(list(product((-1.0, 1.0), repeat=3)))
        feats, r = corners * shape.half_extents + shape.center, 0.0
    center = feats.mean(axis=0)
    bound = float(np.max(np.linalg.norm(feats - center, axis=1))) + r
    return _Body(name, shape, feats, r, center, bound)


def _closest_core_point(b: _Body, x: np.ndarray) -> np.ndarray:
    """Point of the shape's core (segment, centre, solid box) nearest to ``x``, body frame."""
    s = b.shape
    if s.type == "capsule":
        d = s.p1 - s.p0
        u = np.clip(np.dot(x - s.p0, d) / max(float(np.dot(d, d)), 1e-300), 0.0, 1.0)
        return s.p0 + u * d
    if s.type == "sphere":
        return s.center
    return np.clip(x, s.center - s.half_extents, s.center + s.half_extents)


class ContactModel:
    """Contact geometry of the robot's bodies against the scenario's obstacles."""

    def __init__(self, shapes: dict[str, Shape], obstacles: tuple[Obstacle, ...]):
        self.bodies = [_compile(name, shape) for name, shape in shapes.items()]
        self.obstacles = obstacles
        # The broad phase runs every control tick: the bodies' bounding spheres are
        # stacked once, so each obstacle is checked against every body in a few array steps.
        self._centers = np.array([b.bound_center for b in self.bodies]).reshape(-1, 3)
        self._radii = np.array([b.bound_radius for b in self.bodies])

    def candidates(self, poses: dict[str, tuple[np.ndarray, np.ndarray]], margin: float
                   ) -> list[tuple[_Body, Obstacle]]:
        """Body-obstacle pairs whose bounding spheres are within ``margin`` [m] (broad phase),
        body by body in shape order, each body's obstacles in scenario order."""
        if not self.obstacles:
            return []
        R = np.array([poses[b.name][0] for b in self.bodies])
        p = np.array([poses[b.name][1] for b in self.bodies])
        c = (R @ self._centers[:, :, None])[:, :, 0] + p          # bounding centres, world
        hits = []
        for k, ob in enumerate(self.obstacles):
            if ob.type == "plane":
                gap = (c - ob.point) @ ob.normal - self._radii
            else:
                d = c - ob.center
                gap = np.sqrt(np.einsum("ij,ij->i", d, d)) - ob.radius - self._radii
            hits.extend((int(i), k) for i in np.flatnonzero(gap < margin))
        hits.sort()
        return [(self.bodies[i], self.obstacles[k]) for i, k in hits]

    @staticmethod
    def contacts(pairs: list[tuple[_Body, Obstacle]],
                 poses: dict[str, tuple[np.ndarray, np.ndarray]]) -> list[ContactPoint]:
        """Narrow phase: every penetrating point of the candidate pairs."""
        out: list[ContactPoint] = []
        for b, ob in pairs:
            R, p = poses[b.name]
            if ob.type == "plane":
                pts = b.features @ R.T + p
                dist = (pts - ob.point) @ ob.normal - b.radius
                for k in np.flatnonzero(dist < 0.0):
                    out.append(ContactPoint(b.name, pts[k] - b.radius * ob.normal, ob.normal,
                                            float(-dist[k]), ob))
            else:
                core = R @ _closest_core_point(b, R.T @ (ob.center - p)) + p
                gap = core - ob.center
                dist = float(np.linalg.norm(gap))
                depth = ob.radius + b.radius - dist
                if depth > 0.0 and dist > 1e-12:
                    n = gap / dist
                    out.append(ContactPoint(b.name, core - b.radius * n, n, depth, ob))
        return out


def normal_force(c: ContactPoint, v_point_w: np.ndarray) -> np.ndarray:
    """Spring-damper normal force [N] in world on the robot at ``c`` (never pulling)."""
    depth_rate = -float(np.dot(c.normal_w, v_point_w))
    magnitude = c.obstacle.stiffness * c.depth + c.obstacle.damping * depth_rate
    return max(magnitude, 0.0) * c.normal_w
