"""What the graph's topics carry, as plain values: the stages' inputs and outputs.

One type per kind of content (arrays float64, SI units, frames as the ICD
gives them; a topic with a fixed frame carries its bare array). A node
decodes a topic's message into one of these (:mod:`msgs_py.codecs`) and
encodes a stage's outputs from them; the one-loop runner hands them from
stage to stage without any message. No ROS here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Joints:
    """sensor_msgs/JointState over a topic's fixed entry names (None: field absent)."""

    position: np.ndarray | None = None
    velocity: np.ndarray | None = None
    effort: np.ndarray | None = None


@dataclass(frozen=True, slots=True)
class Located:
    """A point or vector in a frame that varies (the body in contact, or ``none``)."""

    frame: str
    v: np.ndarray


@dataclass(frozen=True, slots=True)
class Wrench:
    """geometry_msgs/WrenchStamped: force and torque in ``frame``."""

    frame: str
    force: np.ndarray
    torque: np.ndarray


@dataclass(frozen=True, slots=True)
class Odometry:
    """The base's pose in world and twist in base (/truth/base_odom)."""

    p_tb_t: np.ndarray      # [m] base CoM in world
    q_tb: np.ndarray        # (x, y, z, w) R_tb
    v_b: np.ndarray         # [m/s] in base
    omega_b: np.ndarray     # [rad/s] in base


@dataclass(frozen=True, slots=True)
class Accel:
    """geometry_msgs/AccelStamped in base: specific force and angular acceleration."""

    linear: np.ndarray
    angular: np.ndarray


@dataclass(frozen=True, slots=True)
class ImuSample:
    """sensor_msgs/Imu: gyro and accelerometer in base, their per-sample variances."""

    omega: np.ndarray       # [rad/s]
    accel: np.ndarray       # [m/s^2]
    omega_var: float
    accel_var: float


@dataclass(frozen=True, slots=True)
class TwistEstimate:
    """/estimation/base_twist: v_b and omega_b in base with covariance (6, 6); a part that
    is not a fresh estimate is marked held (its covariance diagonal -1 on the wire)."""

    v_b: np.ndarray
    omega_b: np.ndarray
    covariance: np.ndarray
    v_b_held: bool = False
    omega_b_held: bool = False


@dataclass(frozen=True, slots=True)
class ObserverStatus:
    """/observer/status: a contact (residual components above threshold, with their values),
    the isolated body, a sensor fault and what it suppresses, and the status text."""

    contact: bool
    message: str
    components: tuple[tuple[str, float], ...] = ()
    sensor_fault: str | None = None
    suppressed: str | None = None
