"""numpy <-> message conversions, in one place.

Conventions (ICD): quaternions are ROS order (x, y, z, w), Hamilton, active,
body-to-world; Pinocchio stores its free-flyer quaternion in the same order,
so ``q[3:7]`` maps to a message without reordering. Eigen's *constructor*
takes (w, x, y, z): never build one from message fields, use
:func:`quaternion_array` / :func:`quaternion_msg`.

Times are simulation nanoseconds (int) everywhere in our code; messages carry
``builtin_interfaces/Time``.

Readers raise :class:`MessageError` (a ``ValueError``) on NaN/Inf or wrong
sizes so a node can reject the message and count it.

Every message of a tick passes through here, so the hot paths avoid
per-element Python loops: builders hand a whole array to the message
(``array.array`` from the array's bytes, ``tolist()``), readers check
finiteness with one sum (finite sum <=> every value finite, else the
element-wise check decides) and skip the reordering when the names come in
the expected order.
"""
from __future__ import annotations

import math
from array import array
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import (AccelStamped, PointStamped, QuaternionStamped, Vector3Stamped,
                               WrenchStamped)
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from sim_bridge.health import InputError


#: Entry names of /control/generalized_forces (effort) and /control/setpoint (position).
GENERALIZED_FORCE_NAMES = (("f_t_x", "f_t_y", "f_t_z", "m_c_x", "m_c_y", "m_c_z")
                           + tuple(f"tau_star_{i}" for i in range(1, 8)))
SETPOINT_NAMES = ("p_tc_d_x", "p_tc_d_y", "p_tc_d_z") + tuple(f"q_d_{i}" for i in range(1, 8))


#: A received message is unusable (non-finite values, wrong sizes or names): the stages'
#: InputError, raised while decoding.
MessageError = InputError


# ----------------------------------------------------------------------- time
def stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def stamp_ns(t: Time) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def clock_msg(ns: int) -> Clock:
    return Clock(clock=stamp(ns))


# --------------------------------------------------------------- small pieces
def _finite(values: np.ndarray, what: str) -> np.ndarray:
    # A finite sum means every value is finite (a NaN or an infinity makes it NaN or
    # infinite); a non-finite sum (or an overflow of finite values) is decided element-wise.
    if not math.isfinite(sum(values.ravel().tolist())) and not np.isfinite(values).all():
        raise MessageError(f"{what}: non-finite value {values.tolist()}")
    return values


def vector3_array(v, what: str = "vector") -> np.ndarray:
    return _finite(np.array((v.x, v.y, v.z), dtype=float), what)


def quaternion_array(q, what: str = "quaternion") -> np.ndarray:
    """(x, y, z, w) from a geometry_msgs/Quaternion, normalised; rejects a zero quaternion."""
    arr = _finite(np.array((q.x, q.y, q.z, q.w), dtype=float), what)
    norm = np.linalg.norm(arr)
    if norm < 0.5 or norm > 2.0:
        raise MessageError(f"{what}: not a unit quaternion (norm {norm:.3g})")
    return arr / norm


def _floats(values) -> list[float]:
    """Python floats of a 1-D array or sequence (one conversion, no per-element loop)."""
    return np.asarray(values, dtype=float).tolist()


def _set_xyz(target, v: np.ndarray) -> None:
    target.x, target.y, target.z = _floats(v[0:3])


def _set_quaternion(target, q_xyzw: np.ndarray) -> None:
    target.x, target.y, target.z, target.w = _floats(q_xyzw)


def _header(msg, ns: int, frame: str):
    msg.header.stamp = stamp(ns)
    msg.header.frame_id = frame
    return msg


# ------------------------------------------------------------------- builders
def odometry_msg(ns: int, p_w: np.ndarray, q_xyzw: np.ndarray, v_b: np.ndarray,
                 omega_b: np.ndarray, frame: str = "world", child: str = "base") -> Odometry:
    msg = _header(Odometry(), ns, frame)
    msg.child_frame_id = child
    _set_xyz(msg.pose.pose.position, p_w)
    _set_quaternion(msg.pose.pose.orientation, q_xyzw)
    _set_xyz(msg.twist.twist.linear, v_b)
    _set_xyz(msg.twist.twist.angular, omega_b)
    return msg


def joint_state_msg(ns: int, names: Sequence[str], position=None, velocity=None,
                    effort=None) -> JointState:
    msg = _header(JointState(), ns, "")
    msg.name = list(names)
    if position is not None:
        msg.position = _double_array(position)
    if velocity is not None:
        msg.velocity = _double_array(velocity)
    if effort is not None:
        msg.effort = _double_array(effort)
    return msg


def _double_array(values) -> array:
    """A float64 ``array.array`` (what JointState stores) from an array or sequence."""
    return array("d", np.asarray(values, dtype=float).ravel().tobytes())


def point_msg(ns: int, frame: str, p: np.ndarray) -> PointStamped:
    msg = _header(PointStamped(), ns, frame)
    _set_xyz(msg.point, p)
    return msg


def vector_msg(ns: int, frame: str, v: np.ndarray) -> Vector3Stamped:
    msg = _header(Vector3Stamped(), ns, frame)
    _set_xyz(msg.vector, v)
    return msg


def quaternion_msg(ns: int, frame: str, q_xyzw: np.ndarray) -> QuaternionStamped:
    msg = _header(QuaternionStamped(), ns, frame)
    _set_quaternion(msg.quaternion, q_xyzw)
    return msg


def wrench_msg(ns: int, frame: str, force: np.ndarray,
               torque: np.ndarray = np.zeros(3)) -> WrenchStamped:
    msg = _header(WrenchStamped(), ns, frame)
    _set_xyz(msg.wrench.force, force)
    _set_xyz(msg.wrench.torque, torque)
    return msg


def accel_msg(ns: int, frame: str, linear: np.ndarray, angular: np.ndarray) -> AccelStamped:
    msg = _header(AccelStamped(), ns, frame)
    _set_xyz(msg.accel.linear, linear)
    _set_xyz(msg.accel.angular, angular)
    return msg


# -------------------------------------------------------------------- readers
def odometry_arrays(msg: Odometry, topic: str) -> tuple[np.ndarray, ...]:
    """(p_w, q_xyzw, v_b, omega_b) of an Odometry message (frames as in the ICD)."""
    pose, twist = msg.pose.pose, msg.twist.twist
    return (vector3_array(pose.position, f"{topic}.pose.position"),
            quaternion_array(pose.orientation, f"{topic}.pose.orientation"),
            vector3_array(twist.linear, f"{topic}.twist.linear"),
            vector3_array(twist.angular, f"{topic}.twist.angular"))


def joint_state_arrays(msg: JointState, names: Sequence[str], fields: Sequence[str],
                       topic: str) -> list[np.ndarray]:
    """The requested fields of a JointState as arrays in ``names`` order.

    The message must carry exactly ``names`` (any order) and each requested
    field with one finite value per name.
    """
    got = list(msg.name)
    if got == list(names):
        order = None                               # the usual case: already in order
    elif len(got) != len(names) or set(got) != set(names):
        raise MessageError(f"{topic}: expected names {list(names)}, got {got}")
    else:
        order = [got.index(n) for n in names]
    out = []
    for field_name in fields:
        values = np.array(getattr(msg, field_name), dtype=float)
        if values.shape != (len(names),):
            raise MessageError(f"{topic}: {field_name} has {values.size} values for "
                               f"{len(names)} names")
        out.append(_finite(values if order is None else values[order],
                           f"{topic}.{field_name}"))
    return out
