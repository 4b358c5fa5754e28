"""The 3D scene stage: what a viewer draws on ``/scene/markers``, from the truth and the estimates.

At ``scene.rate`` (config/scene.yaml; 20-50 Hz simulated) it turns one tick's
payloads into the markers of the scene, all in ``world``:

* the robot at its true pose: the visual geometry of the URDF
  (:func:`sim_bridge.robot_description.robot_urdf`: the base box, each link's
  capsule as a cylinder and two spheres, their colours), as Pinocchio reads it
  (``buildGeomFromUrdfString``) and places it by forward kinematics of the
  flight model from ``/truth/base_odom`` and ``/truth/joint_states``;
* the scenario's obstacles (a sphere, or a square slab for a plane);
* the true contact point and force (``/truth/contact_point``, ``/truth/contact``)
  and the isolated point and estimated force (``/observer/contact_point``,
  ``/observer/contact``), each an arrow ending at the point (its length
  ``force_scale`` per newton) and a sphere; the isolated point is drawn on the
  body at its true pose, where a viewer compares it with the true one;
* the CoM (``/truth/com``) and its set point (``/control/setpoint``).

The flight software's outputs (the estimate, the set point) are those of the
tick before (``nodes/wiring.py``): the scene of tick k is drawn as soon as the
plant's truth of k is in, while the flight software computes k, so drawing it
never delays the lockstep; 5 ms behind the truth is nothing a viewer sees. A
part whose input is missing or unusable is left out; without the robot's pose
there is no scene that tick. Only a viewer reads the markers. No ROS here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import coal
import numpy as np
import pinocchio as pin

from sim_bridge.clock import due
from sim_bridge.config import CONFIG_DIR, Fields, load_section
from sim_bridge.health import HealthLog
from sim_bridge.model import build_model
from sim_bridge.robot_description import robot_urdf
from sim_bridge.rotations import matrix_to_quat
from sim_bridge.schema import Obstacle, PlantConfig, RobotConfig, ScenarioConfig
from sim_bridge.signals import Joints, Located, Marker, Odometry, Wrench

_Z = np.array([0.0, 0.0, 1.0])
_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class SceneConfig:
    rate: float                 # [Hz] simulated
    force_scale: float          # [m/N]
    arrow_width: float          # [m]
    point_radius: float         # [m]
    com_radius: float           # [m]
    plane_size: float           # [m]
    plane_thickness: float      # [m]
    colors: dict[str, tuple[float, ...]]    # RGBA by role

    COLORS = ("obstacle", "contact_true", "contact_estimated", "com", "com_setpoint")

    @staticmethod
    def from_fields(f: Fields) -> "SceneConfig":
        colors = f.sub("colors")
        cfg = SceneConfig(
            rate=f.number("rate", ge=20, le=50), force_scale=f.number("force_scale", gt=0),
            arrow_width=f.number("arrow_width", gt=0), point_radius=f.number("point_radius", gt=0),
            com_radius=f.number("com_radius", gt=0), plane_size=f.number("plane_size", gt=0),
            plane_thickness=f.number("plane_thickness", gt=0),
            colors={k: tuple(colors.vector(k, 4, ge=0, le=1).tolist())
                    for k in SceneConfig.COLORS})
        colors.done()
        f.done()
        return cfg


def load_scene(path=CONFIG_DIR / "scene.yaml") -> SceneConfig:
    return SceneConfig.from_fields(load_section(path, "scene"))


@dataclass(frozen=True, slots=True)
class SceneInputs:
    base_odom: Odometry | None          # true base pose
    joint_states: Joints | None         # true q
    com: np.ndarray | None              # [m] true CoM in world
    contact: Wrench | None              # true contact force in world, frame = body or none
    contact_point: Located | None       # true contact point in the body's frame
    estimated_contact: Wrench | None    # the observer's force estimate in world (tick before)
    estimated_point: Located | None     # the isolated point in the body's frame (tick before)
    setpoint: Joints | None             # position: p_tc_d (3, world) then q_d (tick before)


@dataclass(frozen=True, slots=True)
class SceneOutputs:
    markers: tuple[Marker, ...] | None  # on the scene's ticks, else None


@dataclass(frozen=True)
class _Solid:
    """One visual geometry object of the URDF: its marker's name, kind, scale and colour."""

    ns: str                     # the body (base, link_i)
    id: int                     # its index in the body
    kind: str
    scale: np.ndarray           # [m]
    color: tuple[float, ...]


def _solid(ns: str, k: int, obj: pin.GeometryObject) -> _Solid:
    g = obj.geometry
    if isinstance(g, coal.Box):
        kind, scale = "cube", 2.0 * np.asarray(g.halfSide)
    elif isinstance(g, coal.Cylinder):
        kind, scale = "cylinder", np.array([2 * g.radius, 2 * g.radius, 2 * g.halfLength])
    elif isinstance(g, coal.Sphere):
        kind, scale = "sphere", np.full(3, 2 * g.radius)
    else:
        raise ValueError(f"robot visual geometry {obj.name}: {type(g).__name__} is not drawn")
    return _Solid(ns, k, kind, scale, tuple(float(c) for c in obj.meshColor))


def _obstacle_marker(k: int, ob: Obstacle, cfg: SceneConfig) -> Marker:
    color = cfg.colors["obstacle"]
    if ob.type == "sphere":
        return Marker("obstacles", k, "sphere", ob.center, _IDENTITY, np.full(3, 2 * ob.radius),
                      color)
    R = pin.Quaternion.FromTwoVectors(_Z, ob.normal).toRotationMatrix()   # z along the normal
    return Marker("obstacles", k, "cube", ob.point - 0.5 * cfg.plane_thickness * ob.normal,
                  matrix_to_quat(R), np.array([cfg.plane_size, cfg.plane_size,
                                               cfg.plane_thickness]), color)


class SceneStage:
    """The scene's markers from one tick's payloads (module docstring)."""

    def __init__(self, cfg: SceneConfig, robot: RobotConfig, scenario: ScenarioConfig,
                 plant: PlantConfig):
        self.cfg, self.tick = cfg, plant.tick_ns
        self.rm = build_model(robot)
        self.data = self.rm.model.createData()
        self.geometry = pin.buildGeomFromUrdfString(self.rm.model, robot_urdf(robot),
                                                    pin.GeometryType.VISUAL)
        self.geometry_data = self.geometry.createData()
        frames = self.rm.model.frames
        self.solids: list[_Solid] = []
        for obj in self.geometry.geometryObjects:
            body = frames[obj.parentFrame].name
            self.solids.append(_solid(body, sum(s.ns == body for s in self.solids), obj))
        self.obstacles = tuple(_obstacle_marker(k, ob, cfg)
                               for k, ob in enumerate(scenario.obstacles))
        #: ticks between two scenes, at most (the watchdog's unit: nodes/stage_node.py)
        self.period_ticks = math.ceil(plant.control_rate / cfg.rate)

    @classmethod
    def from_config(cls, section: Callable[[str], Fields], health: HealthLog | None = None,
                    numerics: str | None = None) -> "SceneStage":
        """Built from the config sections ``scene``, ``robot``, ``scenario`` and ``plant``
        (a stage's interface: the scene logs nothing of its own, its node counts the
        unusable inputs; no numerics choice, it runs no dynamics)."""
        return cls(SceneConfig.from_fields(section("scene")),
                   RobotConfig.from_fields(section("robot")),
                   ScenarioConfig.from_fields(section("scenario")),
                   PlantConfig.from_fields(section("plant")))

    def runs_at(self, ns: int) -> bool:
        """Is tick ``ns`` one of the scene's (the node takes no input of the others)?"""
        return due(ns, self.cfg.rate, self.tick)

    def step(self, ns: int, u: SceneInputs) -> SceneOutputs:
        if not self.runs_at(ns) or u.base_odom is None or u.joint_states is None:
            return SceneOutputs(None)
        model, data = self.rm.model, self.data
        pin.forwardKinematics(model, data, np.concatenate(
            [u.base_odom.p_tb_t, u.base_odom.q_tb, u.joint_states.position]))
        pin.updateGeometryPlacements(model, data, self.geometry, self.geometry_data)
        markers = []
        for s, M in zip(self.solids, self.geometry_data.oMg):
            pose = pin.SE3ToXYZQUAT(M)          # position, orientation (x, y, z, w)
            markers.append(Marker(s.ns, s.id, s.kind, pose[:3], pose[3:], s.scale, s.color))
        markers += self.obstacles
        markers += self._contact("contact_true", u.contact, u.contact_point)
        markers += self._contact("contact_estimated", u.estimated_contact, u.estimated_point)
        markers += self._point("com", u.com)
        markers += self._point("com_setpoint", None if u.setpoint is None
                               else u.setpoint.position[0:3])
        return SceneOutputs(tuple(markers))

    def _contact(self, role: str, force: Wrench | None, point: Located | None) -> list[Marker]:
        """The point (a sphere) and the force (an arrow ending at it) of a contact, if any;
        the point placed by the body's pose of the last forward kinematics."""
        joint = None if point is None else self.rm.body_joints.get(point.frame)
        if force is None or joint is None:
            return []
        p_w = self.data.oMi[joint].act(point.v)
        cfg, color = self.cfg, self.cfg.colors[role]
        out = [Marker(role, 0, "sphere", p_w, _IDENTITY, np.full(3, 2 * cfg.point_radius), color)]
        if force.frame == point.frame and np.any(force.force):
            w = cfg.arrow_width
            out.append(Marker(role, 1, "arrow", np.zeros(3), _IDENTITY, np.array([w, 2 * w, 3 * w]),
                              color, np.stack([p_w - cfg.force_scale * force.force, p_w])))
        return out

    def _point(self, role: str, p_w: np.ndarray | None) -> list[Marker]:
        if p_w is None:
            return []
        return [Marker(role, 0, "sphere", p_w, _IDENTITY, np.full(3, 2 * self.cfg.com_radius),
                       self.cfg.colors[role])]
