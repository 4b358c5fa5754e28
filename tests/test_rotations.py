"""Rotation helpers against Pinocchio (an independent implementation) and the sensor schedule."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from sim_bridge import rotations as rot
from sim_bridge.clock import due, tick_ns

RNG = np.random.default_rng(7)
QUATS = [q / np.linalg.norm(q) for q in RNG.normal(size=(25, 4))]


@pytest.mark.parametrize("q", QUATS)
def test_quaternion_matrix_round_trip_and_pinocchio_agree(q):
    R = rot.quat_to_matrix(q)
    assert np.allclose(R, pin.Quaternion(q[3], q[0], q[1], q[2]).toRotationMatrix())
    back = rot.matrix_to_quat(R)
    assert np.allclose(back, q if q[3] >= 0 else -q)
    phi = rot.quat_to_rotvec(q)
    assert np.allclose(pin.exp3(phi), R)
    assert np.allclose(rot.quat_to_matrix(rot.rotvec_to_quat(phi)), R)


def test_product_composes_rotations_and_error_is_relative():
    a, b = QUATS[0], QUATS[1]
    assert np.allclose(rot.quat_to_matrix(rot.quat_multiply(a, b)),
                       rot.quat_to_matrix(a) @ rot.quat_to_matrix(b))
    e = rot.attitude_error(a, b)
    assert np.allclose(rot.quat_to_matrix(e), rot.quat_to_matrix(a).T @ rot.quat_to_matrix(b))
    assert np.allclose(rot.skew([1.0, 2.0, 3.0]) @ [4.0, 5.0, 6.0], np.cross([1, 2, 3], [4, 5, 6]))


def test_euler_round_trip():
    for phi in RNG.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(20, 3)):
        assert np.allclose(rot.quat_to_euler_xyz(rot.euler_xyz_to_quat(phi)), phi)


def test_slow_sensor_schedule_on_200_hz_ticks():
    tick = tick_ns(200.0)
    ticks = [k for k in range(401) if due(k * tick, 3.0, tick)]
    assert ticks == [0, 67, 134, 200, 267, 334, 400]
    assert all(due(k * tick, 200.0, tick) for k in range(50))
