"""An unexpected collision while the end effector holds a planned contact (issue 19, Sect. VII).

The three capture scenarios run through the real graph (``freeflyer launch
SCENARIO --bag --processes one --record-in-process``, all noise and actuator
non-idealities on); the assertions read the bags. Every deployment records the
same messages in lockstep (tests/test_observer_validation.py), so the one
process, a third of the default deployment's CPU, gives these figures too. A fourth run, through the stages in one loop, holds the grasp
while a constant force pushes link 4 for 1 s (tests/scenarios/capture_push_link4.yaml,
as the paper's observer validation pushes link 5): the isolation figures need
a contact that lasts beyond the residual's transient, which an escape ends.

The end effector's pose is computed from the bag as the flight software and
the truth see it: Pinocchio's kinematics of the flight model at the true base
pose and joint angles, and at the estimated base pose (attitude EKF, velocity
KF's p_bt) and encoders.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from msgs_py import topics as T
from msgs_py.bag import read_topics
from test_collision import _series, _xyz, launch
from tools.analysis.command import analyze
from tools.analysis.grasp import ESCAPE_S, EePoses, pose_errors
from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import load_scenario
from tools.loop import Loop

DT = 0.005        # [s] control tick
TOPICS = (T.TRUTH_BASE_ODOM, T.TRUTH_JOINT_STATES, T.TRUTH_COM, T.TRUTH_WRIST_WRENCH,
          T.SENSORS_WRIST_WRENCH, T.SENSORS_JOINT_STATES, T.ESTIMATION_ATTITUDE,
          T.ESTIMATION_TARGET_POSITION, T.CONTROL_GRIPPER, T.OBSERVER_STATUS,
          T.OBSERVER_CONTACT)


class Capture:
    """A capture run's bag: truth and estimated ee poses, wrist wrenches, gripper, status."""

    def __init__(self, bag: Path):
        d = read_topics(bag, [t.name for t in TOPICS])
        series = {t.name: _series(d[t.name]) for t in TOPICS}
        self.t, odom = series[T.TRUTH_BASE_ODOM.name]
        ee = EePoses()
        joints = series[T.TRUTH_JOINT_STATES.name][1]
        self.ee_true = [ee(_xyz(o.pose.pose.position), _quat(o.pose.pose.orientation),
                           np.array(j.position))[0] for o, j in zip(odom, joints)]
        att, p_bt = (series[t.name][1] for t in (T.ESTIMATION_ATTITUDE,
                                                 T.ESTIMATION_TARGET_POSITION))
        enc = series[T.SENSORS_JOINT_STATES.name][1]
        self.ee_est, com_est = [], []
        for a, p, j in zip(att, p_bt, enc):
            q_tb = _quat(a.quaternion)
            R_tb = pin.Quaternion(q_tb[3], *q_tb[:3]).toRotationMatrix()
            pose, com = ee(-R_tb @ _xyz(p.point), q_tb, np.array(j.position))
            self.ee_est.append(pose)
            com_est.append(com)
        self.com_est = np.array(com_est)     # the CoM as the controller estimates it
        self.wrist_true = np.array([_wrench(m) for m in series[T.TRUTH_WRIST_WRENCH.name][1]])
        self.wrist_measured = np.array([_wrench(m)
                                        for m in series[T.SENSORS_WRIST_WRENCH.name][1]])
        self.gripper = np.array([m.position[0] for m in series[T.CONTROL_GRIPPER.name][1]])
        self.com = np.array([_xyz(m.point) for m in series[T.TRUTH_COM.name][1]])
        status = series[T.OBSERVER_STATUS.name][1]
        self.detected = np.array([m.status[0].level != b"\x00" for m in status])
        self.isolated = [m.header.frame_id for m in series[T.OBSERVER_CONTACT.name][1]]

    def ee_errors(self, poses: list, k0: int, k1: int) -> tuple[float, float]:
        """Largest position [m] and orientation [deg] error of ticks k0..k1 from tick k0's."""
        return pose_errors(poses[k0:k1])


def _quat(q) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w])


def _wrench(m) -> np.ndarray:
    return np.concatenate([_xyz(m.wrench.force), _xyz(m.wrench.torque)])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("capture")
    out = {}
    for name in ("capture_no_collision", "capture_collision_hold", "capture_collision_release"):
        run = launch(name, tmp, "--processes", "one", "--record-in-process")
        out[name] = (run, Capture(tmp / name), tmp / name)
    return out


@pytest.mark.graph
def test_the_planned_contact_alone_raises_no_alarm(runs):
    """capture_no_collision: grasp at 0.5 s, carried 0.1 m, released at 3.5 s: the wrench is
    there while held (and measured), and the observer never reports a contact."""
    run, cap, _ = runs["capture_no_collision"]
    assert "lockstep timeouts 0" in run.log
    assert run.k_detect is None and not cap.detected.any()
    assert run.modes == ["NOMINAL"] and run.episodes == 0      # /truth/contact: unexpected only
    held = (cap.t >= 0.6) & (cap.t < 3.5)
    force = np.linalg.norm(cap.wrist_true[:, :3], axis=1)
    assert (force[held] > 0.05).mean() > 0.9 and force.max() > 0.5
    assert not cap.wrist_true[(cap.t < 0.5) | (cap.t >= 3.55)].any()
    assert len(cap.wrist_measured) == len(cap.t)                # the F/T sensor every tick
    noise = cap.wrist_measured[:, :3] - cap.wrist_true[:, :3]
    assert 0.03 < noise[cap.t < 0.5].std() < 0.08               # 0.05 N white (and the bias)
    assert (cap.gripper == 1.0).all()


@pytest.mark.graph
def test_hold_ee_escapes_with_the_end_effector_kept(runs):
    """capture_collision_hold: link 4 hits the post while the target is held; detected
    within 50 ms, isolated on link 4; the base and the CoM move away along the isolated
    force while the end effector stays; one contact episode; the grasp kept."""
    run, cap, _ = runs["capture_collision_hold"]
    first = int(np.argmax(run.force > 0.0))
    assert run.modes[:2] == ["NOMINAL", "REACTION"] and run.episodes == 1
    assert 0 <= run.k_detect - first <= 10
    assert "link_4" in cap.isolated and (cap.gripper == 1.0).all()
    k0 = run.k_detect
    k1 = k0 + round(ESCAPE_S / DT) + 1

    def angle(com: np.ndarray) -> float:
        moved = com[-1] - com[k0]
        return float(np.degrees(np.arccos(moved @ run.f_hat / np.linalg.norm(moved)
                                          / np.linalg.norm(run.f_hat))))
    pos_est, ori_est = cap.ee_errors(cap.ee_est, k0, k1)
    pos, ori = cap.ee_errors(cap.ee_true, k0, k1)
    pos_end, ori_end = cap.ee_errors(cap.ee_true, k0, len(cap.t))
    print(f"CoM moved {np.linalg.norm(cap.com[-1] - cap.com[k0]):.3f} m at {angle(cap.com):.1f} "
          f"deg from f_hat ({angle(cap.com_est):.1f} deg estimated); ee error over the escape: "
          f"{pos_est * 100:.2f} cm, {ori_est:.2f} deg estimated, {pos * 100:.2f} cm, "
          f"{ori:.2f} deg true; to the end {pos_end * 100:.2f} cm, {ori_end:.2f} deg true")
    assert np.linalg.norm(cap.com[-1] - cap.com[k0]) > 0.12      # of hold_ee's 0.15 m
    assert angle(cap.com_est) < 20.0
    assert pos_est < 0.01 and ori_est < 1.0 and ori < 1.0
    # The true position also carries the drift of the navigation's base position over the
    # escape, which the controller follows (converged before the grasp: the scenario's
    # 8.5 s); so do the CoM's true direction and the end effector's drift to the end.
    assert pos < 0.01 and angle(cap.com) < 20.0 and pos_end < 0.03
    assert np.abs(cap.wrist_true[k0:, :3]).max() < 20.0         # the target kept, not yanked


@pytest.mark.graph
def test_release_opens_the_gripper_then_escapes(runs):
    """capture_collision_release: at the detection the gripper is commanded open (the
    wrench ramps out over the 50 ms closing time), then the paper's escape."""
    run, cap, _ = runs["capture_collision_release"]
    first = int(np.argmax(run.force > 0.0))
    assert run.modes[:2] == ["NOMINAL", "REACTION"] and run.episodes == 1
    assert 0 <= run.k_detect - first <= 10
    opened = int(np.argmax(cap.gripper < 0.5))
    assert opened == run.k_detect and (cap.gripper[opened:] == 0.0).all()
    assert np.abs(cap.wrist_true[opened + 12:]).max() == 0.0   # 50 ms + the command's tick
    moved = cap.com[-1] - cap.com[run.k_detect]
    assert moved @ run.f_hat > 0.8 * np.linalg.norm(moved) * np.linalg.norm(run.f_hat)


def test_a_contact_on_link_4_while_holding_is_isolated_within_the_papers_figures():
    """capture_push_link4 (loop): detected within 50 ms; after the residual's transient
    (5/K_m = 0.25 s) the isolated body is link 4 on at least 95 % of the ticks and the point
    within 1.4 cm (the paper's figures for link 5, Sect. VI.C.1)."""
    rows = []
    Loop(Path(__file__).parent / "scenarios" / "capture_push_link4.yaml").run(
        lambda ns, p: rows.append((ns * 1e-9, p[T.OBSERVER_STATUS.name].contact,
                                   p[T.OBSERVER_CONTACT_POINT.name],
                                   p[T.TRUTH_CONTACT_POINT.name])))
    t = np.array([r[0] for r in rows])
    detected = [r[0] for r in rows if r[1]]
    assert detected and 0.0 <= detected[0] - 1.0 <= 0.05
    after = [r for r in rows if 1.25 <= r[0] < 2.0]
    right = [r for r in after if r[2].frame == "link_4"]
    errors = [np.linalg.norm(r[2].v - r[3].v) for r in right]
    print(f"right body {len(right) / len(after):.1%}, point error median "
          f"{np.median(errors) * 100:.2f} cm, max {max(errors) * 100:.2f} cm")
    assert len(right) >= 0.95 * len(after) and max(errors) < 0.014
    assert not any(r[1] for r in rows if r[0] < 1.0) and t[-1] >= 2.4


@pytest.mark.graph
def test_analyze_reports_the_planned_contact_apart(runs, tmp_path):
    """``freeflyer analyze`` on the hold run: the grasp's rows beside the unexpected contact's,
    the sensor's error as its noise, the ee's errors over the escape as computed here."""
    run, cap, bag = runs["capture_collision_hold"]
    res = analyze(bag, tmp_path / "analysis", figures=False)
    g = res.metrics.grasp
    close = load_scenario(CONFIG_DIR / "scenarios" / "capture_collision_hold.yaml").grasp.close
    assert g is not None and g.held_ticks > 0.95 * (cap.t >= close).sum()   # held to the end
    assert 0.03 < g.sensor_force_error_rms_N < 0.15          # 0.05 N per axis, and the bias
    pos, ori = cap.ee_errors(cap.ee_true, run.k_detect, run.k_detect + round(ESCAPE_S / DT) + 1)
    assert g.ee_position_error_m == pytest.approx(pos, rel=1e-9)
    assert g.ee_orientation_error_deg == pytest.approx(ori, rel=1e-9)
    report = res.report.read_text()
    assert "planned contact (grasp): ticks held" in report and "unexpected contact" in report
    assert res.metrics.contact.episodes == 1                  # /truth/contact: the post only
    no_grasp = analyze(runs["capture_no_collision"][2], tmp_path / "free", figures=False)
    d = no_grasp.metrics.detection
    assert d.warn_ticks == 0 and not d.false_alarm and d.false_alarm_ticks == 0
    assert no_grasp.metrics.grasp is not None and no_grasp.metrics.grasp.ee_position_error_m is None
