"""The planned contact of a grasp (issue 19, Sect. VII), apart from the unexpected one.

A run with a grasp records ``/truth/wrist_wrench`` (the target's wrench on the
end effector) and ``/sensors/wrist_wrench`` (the wrist F/T sensor, what the
observer takes as the planned contact's estimate). From them:

* the planned contact: the ticks the grasp carried a wrench, its peak, and the
  sensor's error against the truth (RMS and max, force and torque);
* the end effector during the escape: its pose (the flight model's ``ee`` at
  the true base pose and joint angles) over :data:`ESCAPE_S` after the first
  detection, against its pose at the detection (what ``hold_ee`` keeps): the
  largest position and orientation errors.

The unexpected contact stays what the rest of the analysis reports
(``/truth/contact``, the observer's outputs).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from sim_bridge.model import build_model
from sim_bridge.schema import load_robot

#: [s] the escape after the detection: the CoM controller's time constant d_c / k_c
#: (config/controller.yaml: 250 / 100)
ESCAPE_S = 2.0
#: [N] a wrist force above this is a held grasp (the sensor's noise is 0.05 N)
HELD_N = 0.05


class EePoses:
    """The end effector's pose and the robot's CoM from a base pose and joint angles (the
    flight model's kinematics, its own ``pin.Data``)."""

    def __init__(self):
        self.rm = build_model(load_robot())
        self.data = self.rm.model.createData()

    def __call__(self, p_tb_t, q_tb, q_arm) -> tuple[pin.SE3, np.ndarray]:
        """(ee pose in world, CoM in world) at base position, quaternion (x, y, z, w), joints."""
        q = pin.neutral(self.rm.model)
        q[0:3], q[3:7], q[7:14] = p_tb_t, q_tb, q_arm
        pin.framesForwardKinematics(self.rm.model, self.data, q)
        com = pin.centerOfMass(self.rm.model, self.data, q, False)
        return self.data.oMf[self.rm.ee_frame].copy(), com.copy()


def pose_errors(poses: list[pin.SE3]) -> tuple[float, float]:
    """Largest position [m] and orientation [deg] error of ``poses`` from the first."""
    ref = poses[0]
    pos = max(np.linalg.norm(M.translation - ref.translation) for M in poses)
    ori = max(np.linalg.norm(pin.log3(ref.rotation.T @ M.rotation)) for M in poses)
    return float(pos), float(np.degrees(ori))


@dataclass
class GraspMetrics:
    held_ticks: int                      # ticks with |wrist force| > HELD_N
    peak_force_N: float                  # largest |wrist force| (truth)
    peak_torque_Nm: float
    sensor_force_error_rms_N: float      # /sensors/wrist_wrench - /truth/wrist_wrench
    sensor_force_error_max_N: float
    sensor_torque_error_rms_Nm: float
    sensor_torque_error_max_Nm: float
    escape_s: float                      # the window of the two below, from the detection
    ee_position_error_m: float | None    # largest over the escape (None: no detection)
    ee_orientation_error_deg: float | None


def grasp_metrics(run) -> GraspMetrics | None:
    """The planned contact and the ee during the escape of a :class:`~tools.analysis.load.Run`
    (None without a wrist wrench in the bag)."""
    truth, measured = run.wrist, run.wrist_measured
    if not len(truth):
        return None
    force = np.linalg.norm(truth.v[:, :3], axis=1)
    common, i, j = np.intersect1d(truth.ns, measured.ns, return_indices=True)
    err = measured.v[j] - truth.v[i] if len(common) else np.full((1, 6), np.nan)
    f_err, m_err = (np.linalg.norm(err[:, cols], axis=1) for cols in (slice(0, 3), slice(3, 6)))
    pos = ori = None
    detected = run.status.ns[run.status.warn]
    if len(detected) and len(run.joints):
        t0 = detected[0]
        window = (run.base_p.ns >= t0) & (run.base_p.ns <= t0 + round(ESCAPE_S * 1e9))
        ee = EePoses()
        joints = {ns: q for ns, q in zip(run.joints.ns, run.joints.v)}
        poses = [ee(p, q, joints[ns])[0] for ns, p, q in
                 zip(run.base_p.ns[window], run.base_p.v[window], run.base_q.v[window])
                 if ns in joints]
        if poses:
            pos, ori = pose_errors(poses)
    return GraspMetrics(
        held_ticks=int((force > HELD_N).sum()), peak_force_N=float(force.max()),
        peak_torque_Nm=float(np.linalg.norm(truth.v[:, 3:], axis=1).max()),
        sensor_force_error_rms_N=float(np.sqrt(np.mean(f_err ** 2))),
        sensor_force_error_max_N=float(f_err.max()),
        sensor_torque_error_rms_Nm=float(np.sqrt(np.mean(m_err ** 2))),
        sensor_torque_error_max_Nm=float(m_err.max()), escape_s=ESCAPE_S,
        ee_position_error_m=pos, ee_orientation_error_deg=ori)


def report_rows(g: GraspMetrics) -> list[tuple[str, str]]:
    """The report's rows of the planned contact."""
    def f(x, scale: float, fmt: str, unit: str) -> str:
        return "n/a" if x is None else f"{x * scale:{fmt}} {unit}"
    return [
        ("planned contact (grasp): ticks held", str(g.held_ticks)),
        ("planned contact: peak wrist force / torque",
         f"{g.peak_force_N:.3g} N / {g.peak_torque_Nm:.3g} N m"),
        ("wrist F/T sensor against the truth: force RMS / max",
         f"{g.sensor_force_error_rms_N:.3g} / {g.sensor_force_error_max_N:.3g} N"),
        ("wrist F/T sensor against the truth: torque RMS / max",
         f"{g.sensor_torque_error_rms_Nm:.3g} / {g.sensor_torque_error_max_Nm:.3g} N m"),
        (f"end effector over the escape ({g.escape_s:g} s after the detection): position / "
         "orientation error max",
         f"{f(g.ee_position_error_m, 100, '.2f', 'cm')} / "
         f"{f(g.ee_orientation_error_deg, 1, '.2f', 'deg')}"),
    ]
