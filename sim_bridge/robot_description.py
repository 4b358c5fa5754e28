"""The robot as a URDF, generated from ``config/robot.yaml``: one description for every user.

:func:`robot_urdf` writes it: links ``base``, ``link_1`` ... ``link_7`` and
``ee``, joints ``joint_1`` ... ``joint_7`` (revolute about the configured axes)
and ``ee_joint`` (fixed), each link's mass and inertia about its CoM (Table
1), its contact shape as collision geometry and the same solids, coloured, as
visual geometry. :func:`sim_bridge.model.build_model` builds the Pinocchio
models from it, the plant publishes it on ``/robot_description``, and the 3D
scene (:mod:`sim_bridge.scene`) draws its visual geometry as Pinocchio reads it.

URDF has no capsule: a capsule is a cylinder between its two end points and a
sphere at each end (:func:`solids`). URDF's unlimited revolute joint
(``continuous``) is a unit-circle joint in Pinocchio (two coordinates), so the
arm joints are ``revolute`` with the largest double as limits: the model has
no joint limits (Pinocchio's default). Numbers are written with ``repr``, so
the parser reads back the very doubles of the config.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from sim_bridge.schema import RobotConfig, Shape

ROBOT_NAME = "freeflyer"
EE_JOINT = "ee_joint"
_UNLIMITED = repr(float(np.finfo(float).max))


@dataclass(frozen=True)
class Solid:
    """One solid of a body's geometry, in the body's frame: ``box`` (``size`` = its three
    edges), ``cylinder`` along its own z (``size`` = radius, length) or ``sphere``
    (``size`` = radius)."""

    kind: str
    center: np.ndarray      # [m] in the body frame
    R: np.ndarray           # orientation in the body frame
    size: tuple[float, ...]


def solids(shape: Shape) -> tuple[Solid, ...]:
    """The solids of a contact shape (a capsule: its cylinder and its two end spheres)."""
    eye = np.eye(3)
    if shape.type == "box":
        return (Solid("box", shape.center, eye, tuple(2.0 * shape.half_extents)),)
    if shape.type == "sphere":
        return (Solid("sphere", shape.center, eye, (shape.radius,)),)
    d = shape.p1 - shape.p0
    ends = tuple(Solid("sphere", p, eye, (shape.radius,)) for p in (shape.p0, shape.p1))
    length = float(np.linalg.norm(d))
    if length == 0.0:
        return ends[:1]
    R = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), d / length).toRotationMatrix()
    return (Solid("cylinder", 0.5 * (shape.p0 + shape.p1), R, (shape.radius, length)),) + ends


def _numbers(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _origin(parent: ET.Element, xyz, R: np.ndarray | None = None) -> None:
    attrs = {"xyz": _numbers(xyz)}
    if R is not None and not np.array_equal(R, np.eye(3)):
        attrs["rpy"] = _numbers(pin.rpy.matrixToRpy(R))
    ET.SubElement(parent, "origin", attrs)


def _geometry(parent: ET.Element, tag: str, solid: Solid, material: str | None) -> None:
    element = ET.SubElement(parent, tag)
    _origin(element, solid.center, solid.R)
    geometry = ET.SubElement(element, "geometry")
    if solid.kind == "box":
        ET.SubElement(geometry, "box", size=_numbers(solid.size))
    elif solid.kind == "cylinder":
        ET.SubElement(geometry, "cylinder", radius=repr(solid.size[0]), length=repr(solid.size[1]))
    else:
        ET.SubElement(geometry, "sphere", radius=repr(solid.size[0]))
    if material is not None:
        ET.SubElement(element, "material", name=material)


def _link(robot_el: ET.Element, name: str, mass: float, inertia, com, shape: Shape,
          material: str) -> None:
    link = ET.SubElement(robot_el, "link", name=name)
    inertial = ET.SubElement(link, "inertial")
    _origin(inertial, com)
    ET.SubElement(inertial, "mass", value=repr(mass))
    ixx, iyy, izz = (repr(float(v)) for v in inertia)
    ET.SubElement(inertial, "inertia", ixx=ixx, ixy="0.0", ixz="0.0", iyy=iyy, iyz="0.0",
                  izz=izz)
    for solid in solids(shape):
        _geometry(link, "visual", solid, material)
    for solid in solids(shape):
        _geometry(link, "collision", solid, None)


def _material(robot_el: ET.Element, name: str, rgba) -> None:
    ET.SubElement(ET.SubElement(robot_el, "material", name=name), "color", rgba=_numbers(rgba))


def robot_urdf(robot: RobotConfig) -> str:
    """The URDF of ``robot`` (module docstring)."""
    root = ET.Element("robot", name=ROBOT_NAME)
    root.append(ET.Comment(" generated from config/robot.yaml (sim_bridge/robot_description.py) "))
    _material(root, "base", robot.base_color)
    _material(root, "link", robot.link_color)
    _link(root, "base", robot.base_mass, robot.base_inertia, np.zeros(3), robot.base_shape,
          "base")
    parent, offset = "base", robot.mount_position
    for i, link in enumerate(robot.links, start=1):
        joint = ET.SubElement(root, "joint", name=f"joint_{i}", type="revolute")
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=link.name)
        _origin(joint, offset)
        ET.SubElement(joint, "axis", xyz=_numbers(link.joint_axis))
        ET.SubElement(joint, "limit", lower="-" + _UNLIMITED, upper=_UNLIMITED,
                      effort=_UNLIMITED, velocity=_UNLIMITED)
        _link(root, link.name, link.mass, link.inertia, link.com, link.shape, "link")
        parent, offset = link.name, np.array([0.0, 0.0, link.length])
    joint = ET.SubElement(root, "joint", name=EE_JOINT, type="fixed")
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link="ee")
    _origin(joint, robot.ee_offset)
    ET.SubElement(root, "link", name="ee")
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
