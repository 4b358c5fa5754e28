"""30 s contact-free through the real graph: no false alarm, estimates follow the truth.

``config/scenarios/contact_free_long.yaml`` (all noise on, the arm moving for
about 20 s). Issue 4: no false alarm over 30 s; issue 3: the estimates follow
the truth within their covariance over the run.
"""
from __future__ import annotations


import numpy as np
import pytest

from graph_harness import launch
from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from sim_bridge.rotations import attitude_error, quat_to_matrix, quat_to_rotvec
from sim_bridge.schema import load_sensors
from msgs_py.bag import read_topics

pytestmark = pytest.mark.graph
SCENARIO = CONFIG_DIR / "scenarios" / "contact_free_long.yaml"
TOPICS = (T.OBSERVER_STATUS, T.CONTROL_MODE, T.TRUTH_BASE_ODOM, T.TRUTH_CONTACT,
          T.TRUTH_JOINT_STATES, T.ESTIMATION_ATTITUDE, T.ESTIMATION_BASE_TWIST,
          T.ESTIMATION_TARGET_POSITION)
SETTLE = 3.0     # [s] filters' start-up transient (the first camera/star-tracker samples)


def _by_stamp(messages) -> dict:
    return {m.log_time: m.msg for m in messages}


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("contact_free") / "run"
    code, out = launch(str(SCENARIO), "--bag", str(path), timeout=1800)
    assert code == 0, out[-5000:]
    assert "scenario end at t=30.000 s: 6000 ticks" in out
    return {name: _by_stamp(msgs) for name, msgs in read_topics(path, [t.name for t in TOPICS]).items()}


def test_no_false_alarm_in_30_s_with_a_moving_arm(bag):
    status = bag[T.OBSERVER_STATUS.name]
    assert len(status) == 6001
    assert all(np.linalg.norm([c.wrench.force.x, c.wrench.force.y, c.wrench.force.z]) == 0.0
               for c in bag[T.TRUTH_CONTACT.name].values())                # really no contact
    joints = bag[T.TRUTH_JOINT_STATES.name]
    q = np.array([joints[k].position for k in sorted(joints)])
    assert np.abs(q - q[0]).max() > 0.2                                        # the arm moved
    alarms = [k * 1e-9 for k, m in status.items() if m.status[0].level != b"\x00"]
    assert alarms == [], f"false alarms at t = {alarms[:5]} s"
    assert [m.data for m in bag[T.CONTROL_MODE.name].values()] == ["NOMINAL"]


def test_estimates_follow_the_truth_within_their_covariance(bag):
    """After SETTLE: v_b within 3 sigma of its published covariance on >= 99 % of the ticks
    (per axis); attitude error below 3 sigma_Phi of the star tracker (the EKF fuses it with
    the gyro, so it does better) and p_bt below 3 sigma_p_bt of the camera at all times."""
    sensors = load_sensors()
    odom, att = bag[T.TRUTH_BASE_ODOM.name], bag[T.ESTIMATION_ATTITUDE.name]
    twist, target = bag[T.ESTIMATION_BASE_TWIST.name], bag[T.ESTIMATION_TARGET_POSITION.name]
    stamps = [k for k in sorted(twist) if k * 1e-9 >= SETTLE]
    v_err, v_sig, q_err, p_err = [], [], [], []
    for k in stamps:
        o = odom[k]
        q_true = np.array([o.pose.pose.orientation.x, o.pose.pose.orientation.y,
                           o.pose.pose.orientation.z, o.pose.pose.orientation.w])
        v_true = np.array([o.twist.twist.linear.x, o.twist.twist.linear.y, o.twist.twist.linear.z])
        p_true = quat_to_matrix(q_true).T @ -np.array([o.pose.pose.position.x,
                                                       o.pose.pose.position.y,
                                                       o.pose.pose.position.z])
        t = twist[k].twist
        v_err.append(np.array([t.twist.linear.x, t.twist.linear.y, t.twist.linear.z]) - v_true)
        v_sig.append(np.sqrt(np.diag(np.array(t.covariance).reshape(6, 6))[0:3]))
        a = att[k].quaternion
        q_err.append(np.linalg.norm(quat_to_rotvec(attitude_error(
            q_true, np.array([a.x, a.y, a.z, a.w])))))
        p = target[k].point
        p_err.append(np.linalg.norm(np.array([p.x, p.y, p.z]) - p_true))
    v_err, v_sig = np.abs(np.array(v_err)), np.array(v_sig)
    inside = np.mean(v_err <= 3.0 * v_sig, axis=0)
    print(f"v_b within 3 sigma on {inside.round(4)} of the ticks; v_b error rms "
          f"{np.sqrt(np.mean(v_err ** 2, axis=0)).round(5)} m/s; attitude error max "
          f"{max(q_err):.2e} rad; p_bt error max {max(p_err):.4f} m")
    assert np.all(inside >= 0.99)
    assert max(q_err) < 3 * sensors.star_tracker["sigma"]
    assert max(p_err) < 3 * sensors.camera["sigma"] * np.sqrt(3)
