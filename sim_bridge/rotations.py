"""Rotation helpers on numpy arrays, one convention everywhere.

Quaternions are arrays ``(x, y, z, w)`` (ROS and Pinocchio storage order),
Hamilton product, active, body-to-world: ``R(q_tb) @ v_b = v_t``. Rotation
vectors and small-angle errors are in the body frame unless named otherwise.
"""
from __future__ import annotations

import numpy as np


def skew(v: np.ndarray) -> np.ndarray:
    """[v]^ such that skew(a) @ b = a x b (the paper's [.]^ operator)."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q.tolist() if isinstance(q, np.ndarray) else q   # floats: numpy scalars are slow
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) with w >= 0 (Shepperd's method)."""
    tr = np.trace(R)
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s,
                      (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
        q[3] = (R[k, j] - R[j, k]) / s
    q /= np.linalg.norm(q)
    return q if q[3] >= 0.0 else -q


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a (x) b: R(a (x) b) = R(a) R(b)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


def rotvec_to_quat(phi: np.ndarray) -> np.ndarray:
    """exp map: rotation vector phi [rad] -> unit quaternion."""
    angle = float(np.linalg.norm(phi))
    if angle < 1e-12:
        q = np.array([0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2], 1.0])
        return q / np.linalg.norm(q)
    axis = phi / angle
    return np.concatenate([np.sin(0.5 * angle) * axis, [np.cos(0.5 * angle)]])


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """log map: unit quaternion -> rotation vector [rad] with angle in [0, pi]."""
    q = q if q[3] >= 0.0 else -q
    s = float(np.linalg.norm(q[:3]))
    if s < 1e-12:
        return 2.0 * q[:3]
    return 2.0 * np.arctan2(s, q[3]) * q[:3] / s


def euler_xyz_to_quat(phi: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw Phi = (roll, pitch, yaw) [rad], R = Rz(yaw) Ry(pitch) Rx(roll)."""
    roll, pitch, yaw = phi
    qx = np.array([np.sin(roll / 2), 0.0, 0.0, np.cos(roll / 2)])
    qy = np.array([0.0, np.sin(pitch / 2), 0.0, np.cos(pitch / 2)])
    qz = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
    return quat_multiply(qz, quat_multiply(qy, qx))


def quat_to_euler_xyz(q: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_xyz_to_quat` (pitch in [-pi/2, pi/2])."""
    R = quat_to_matrix(q)
    pitch = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def attitude_error(q_desired: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Quaternion error q_e = q_desired^* (x) q, i.e. R_bd_b = R_tbd^T R_tb (Eq. 35b), w >= 0."""
    qe = quat_multiply(quat_conjugate(q_desired), q)
    return qe if qe[3] >= 0.0 else -qe
