"""30 s contact-free: no false alarm, estimates follow the truth.

``config/scenarios/contact_free_long.yaml`` (all noise on, the arm moving for
about 20 s), run by the stages in one loop (:class:`tools.loop.Loop`, compiled
numerics): the stages the graph's nodes run, whose messages a graph run gives
tick for tick (tests/test_observer_validation.py compares a graph's bag with
the loop). Issue 4: no false alarm over 30 s; issue 3: the estimates follow
the truth within their covariance over the run.
"""
from __future__ import annotations


import numpy as np
import pytest

from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from sim_bridge.rotations import attitude_error, quat_to_matrix, quat_to_rotvec
from sim_bridge.schema import load_sensors
from tools.loop import Loop

SCENARIO = CONFIG_DIR / "scenarios" / "contact_free_long.yaml"
TOPICS = (T.OBSERVER_STATUS, T.CONTROL_MODE, T.TRUTH_BASE_ODOM, T.TRUTH_CONTACT,
          T.TRUTH_JOINT_STATES, T.ESTIMATION_ATTITUDE, T.ESTIMATION_BASE_TWIST,
          T.ESTIMATION_TARGET_POSITION)
SETTLE = 3.0     # [s] filters' start-up transient (the first camera/star-tracker samples)


@pytest.fixture(scope="module")
def run() -> dict[str, dict[int, object]]:
    """Each topic's payloads by stamp [ns] (the ticks it was given on; the controller gives
    /control/mode on a change only), and the controller's mode at the end under ``mode``."""
    out: dict = {t.name: {} for t in TOPICS}

    def on_tick(ns: int, payloads: dict) -> None:
        for t in TOPICS:
            if payloads.get(t.name) is not None:
                out[t.name][ns] = payloads[t.name]
    loop = Loop(SCENARIO)
    loop.run(on_tick)
    out["mode"] = loop.stages["controller"].mode
    return out


def test_no_false_alarm_in_30_s_with_a_moving_arm(run):
    status = run[T.OBSERVER_STATUS.name]
    assert len(status) == 6001                                               # every tick, 30 s
    contact = run[T.TRUTH_CONTACT.name]
    assert len(contact) == 6001 and all(np.linalg.norm(c.force) == 0.0
                                        for c in contact.values())          # really no contact
    joints = run[T.TRUTH_JOINT_STATES.name]
    q = np.array([joints[k].position for k in sorted(joints)])
    assert np.abs(q - q[0]).max() > 0.2                                        # the arm moved
    alarms = [k * 1e-9 for k, m in status.items() if m.contact]              # WARN on the wire
    assert alarms == [], f"false alarms at t = {alarms[:5]} s"
    assert run[T.CONTROL_MODE.name] == {} and run["mode"] == "NOMINAL"    # no mode change


def test_estimates_follow_the_truth_within_their_covariance(run):
    """After SETTLE: v_b within 3 sigma of its published covariance on >= 99 % of the ticks
    (per axis); attitude error below 3 sigma_Phi of the star tracker (the EKF fuses it with
    the gyro, so it does better) and p_bt below 3 sigma_p_bt of the camera at all times."""
    sensors = load_sensors()
    odom, att = run[T.TRUTH_BASE_ODOM.name], run[T.ESTIMATION_ATTITUDE.name]
    twist, target = run[T.ESTIMATION_BASE_TWIST.name], run[T.ESTIMATION_TARGET_POSITION.name]
    stamps = [k for k in sorted(twist) if k * 1e-9 >= SETTLE]
    assert len(stamps) == 5401                                  # every tick from SETTLE on
    v_err, v_sig, q_err, p_err = [], [], [], []
    for k in stamps:
        o = odom[k]
        p_true = quat_to_matrix(o.q_tb).T @ -o.p_tb_t          # the target (world origin) in B
        v_err.append(twist[k].v_b - o.v_b)
        v_sig.append(np.sqrt(np.diag(twist[k].covariance)[0:3]))
        q_err.append(np.linalg.norm(quat_to_rotvec(attitude_error(o.q_tb, att[k]))))
        p_err.append(np.linalg.norm(target[k] - p_true))
    v_err, v_sig = np.abs(np.array(v_err)), np.array(v_sig)
    inside = np.mean(v_err <= 3.0 * v_sig, axis=0)
    print(f"v_b within 3 sigma on {inside.round(4)} of the ticks; v_b error rms "
          f"{np.sqrt(np.mean(v_err ** 2, axis=0)).round(5)} m/s; attitude error max "
          f"{max(q_err):.2e} rad; p_bt error max {max(p_err):.4f} m")
    assert np.all(inside >= 0.99)
    assert max(q_err) < 3 * sensors.star_tracker["sigma"]
    assert max(p_err) < 3 * sensors.camera["sigma"] * np.sqrt(3)
