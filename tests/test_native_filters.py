"""The compiled estimators (native/flight_estimators.cpp) against the Python reference.

A reference and a compiled filter of each kind (attitude MEKF, velocity KF)
get the same inputs, tick by tick, over the 20 s plant trajectory of
tests/estimation_data.py (4001 ticks: the SensorSuite's 200 Hz IMU and 3 Hz
star tracker and camera on PlantSim's truth, seeded), the KF's rate through
a RateCorrector as in the node. Faults are injected as the nodes pass them
(an invalid IMU sample or a 1 s IMU outage is skipped, so the next predict
spans the gap; an invalid 3 Hz sample is not passed) and as the filters'
own guards must take them (NaN, inf, out-of-range and bad-dt IMU samples, a
100 s stamp jump; NaN, not-unit and wrong-size 3 Hz samples; gated
outliers; jumps that last past ``max_consecutive_rejections`` and
re-initialise the filter; the first samples invalid, so that the filter
waits for its initialisation).

The filters run free, never reset to the reference's state: both compute
the same equations in the same order and the filters contract, so what
differs is rounding (measured: at most 1e-11 of the scale, on the 5e-7 rad/s
gyro bias; 1e-15 .. 1e-12 elsewhere). Asserted: every update's accept/reject
decision, readiness and counter equal at every tick; states within 1e-9 of
their scale (the largest |value| of the component over the run), covariances
within 1e-9 in correlation units at every tick (|ΔP_ij| / sqrt(P_ii P_jj)),
the NIS within 1e-9 of the larger of itself and the gate it is compared with.
"""
from __future__ import annotations

import dataclasses
from collections import defaultdict

import numpy as np
import pytest

from estimation_data import SENSORS, measure, plant_trajectory
from flight.attitude_ekf import AttitudeEKF, load_attitude_ekf
from flight.velocity_kf import RateCorrector, VelocityKF, load_velocity_kf
from native_compare import REL_TOL, require
from sim_bridge.rotations import quat_multiply, rotvec_to_quat

require("flight._native")

EKF_CFG, KF_CFG = load_attitude_ekf(), load_velocity_kf()

#: (attitude noise model, velocity noise model, estimate_accel_bias, max_consecutive_rejections):
#: state sizes 9/12 (shipped), 9/9 (ε right after v_b), 6/9, 6/6 (the paper's filters)
CASES = {"shipped": ("augment", "augment", True, EKF_CFG.max_consecutive_rejections),
         "augment_no_bias": ("augment", "augment", False, 3),
         "inflate": ("inflate", "inflate", True, 3),
         "white_paper": ("white", "white", False, 3)}

IMU_OUTAGE = range(2400, 2600)   # [ticks] no valid IMU sample for 1 s: the node skips them
STAMP_JUMP = (2800, 100.0)       # [tick], [s]: a stamp jump (|ω| dt > 0.1: the closed forms);
#                                  the attitude is far off after it and re-initialised
#: 3 Hz sample index -> fault (the same schedule for the star tracker and the camera)
SAMPLE_FAULTS = {0: "nan", 1: "nan", 5: "outlier", 6: "bad_shape", 7: "not_unit",
                 8: "skipped", 9: "outlier", 10: "nan", 55: "outlier", 56: "outlier", 58: "nan"}
JUMP = range(14, 26)             # samples offset by a persistent jump: re-initialised twice


def _imu_fault(rng: np.random.Generator, k: int) -> str | None:
    """About 3 % of the ticks: skipped by the node, or passed with a fault the filter rejects."""
    if k in IMU_OUTAGE:
        return "skipped"
    if k == STAMP_JUMP[0]:
        return "stamp_jump"
    u = rng.uniform()
    for kind, p in (("skipped", 0.01), ("nan", 0.005), ("inf", 0.005), ("out_of_range", 0.005),
                    ("bad_dt", 0.005)):
        if u < p:
            return kind
        u -= p
    return None


def _faulty_vector(kind: str, v: np.ndarray, k: int) -> np.ndarray:
    v = v.copy()
    v[k % 3] = {"nan": np.nan, "inf": -np.inf, "out_of_range": 1e5}[kind]
    return v


def _star_tracker_sample(q: np.ndarray, j: int) -> np.ndarray | None:
    kind = SAMPLE_FAULTS.get(j)
    if j in JUMP:
        q = quat_multiply(q, rotvec_to_quat(np.array([0.05, 0.0, 0.0])))    # 480 σ_Φ
    return {None: q, "skipped": None, "nan": np.array([np.nan, 0.0, 0.0, 1.0]),
            "outlier": quat_multiply(q, rotvec_to_quat(np.array([0.0, 0.02, 0.0]))),
            "bad_shape": q[:3], "not_unit": 2.0 * q}[kind]


def _camera_sample(z: np.ndarray, j: int) -> np.ndarray | None:
    kind = SAMPLE_FAULTS.get(j)
    if j in JUMP:
        z = z + np.array([0.3, 0.0, 0.0])                                # 60 σ
    return {None: z, "skipped": None, "nan": np.array([z[0], np.nan, z[2]]),
            "outlier": z + np.array([0.0, 0.5, 0.0]), "bad_shape": z[:2],
            "not_unit": z}[kind]                        # (no unit norm for a position)


class Pairs:
    """Outputs of the reference and the compiled filter, tick by tick, by name."""

    def __init__(self) -> None:
        self.rows: dict[str, list] = defaultdict(list)

    def add(self, name: str, ref, nat, k: int) -> None:
        assert (ref is None) == (nat is None), f"tick {k}: {name} is {ref} against {nat}"
        if ref is not None:
            self.rows[name].append((np.asarray(ref, float), np.asarray(nat, float)))

    def check_state(self, name: str) -> None:
        """Each component within REL_TOL of its largest |value| over the run."""
        x, y = (np.array([r[i] for r in self.rows[name]]) for i in (0, 1))
        scale = np.abs(x).max(axis=0)
        err = np.abs(x - y) / (scale + 1e-300)
        assert err.max() <= REL_TOL, f"{name}: differs by {err.max():.3g} of its scale"

    def check_covariance(self, name: str) -> None:
        """Every element within REL_TOL of sqrt(P_ii P_jj) at its tick (correlation units)."""
        for k, (P, Q) in enumerate(self.rows[name]):
            d = np.sqrt(np.diag(P))
            err = np.abs(P - Q) / (np.outer(d, d) + 1e-300)
            assert err.max() <= REL_TOL, f"{name}, row {k}: differs by {err.max():.3g}"

    def check_nis(self, name: str, gate: float) -> None:
        """Within REL_TOL of the larger of the NIS and the gate it is compared with."""
        x, y = (np.array([r[i] for r in self.rows[name]]) for i in (0, 1))
        err = np.abs(x - y) / np.maximum(np.abs(x), gate)
        assert err.max() <= REL_TOL, f"{name}: differs by {err.max():.3g} of its scale"


def _books(f) -> tuple:
    """What the nodes report and decide on: exact in both numerics."""
    return f.ready, dict(f.rejected), f.reinitialised, f.consecutive_rejections


def _record(pairs: Pairs, ekfs, kfs, k: int) -> None:
    (e_ref, e_nat), (v_ref, v_nat) = ekfs, kfs
    assert _books(e_ref) == _books(e_nat), f"tick {k}: attitude EKF books differ"
    assert _books(v_ref) == _books(v_nat), f"tick {k}: velocity KF books differ"
    for name in ("q", "bias", "omega", "P_full"):
        pairs.add(f"ekf.{name}", getattr(e_ref, name), getattr(e_nat, name), k)
    for name in ("x", "p_bt", "v_b", "accel_bias", "P_full"):
        pairs.add(f"kf.{name}", getattr(v_ref, name), getattr(v_nat, name), k)
    pairs.add("ekf.last_nis", e_ref.last_nis, e_nat.last_nis, k)
    pairs.add("kf.last_nis", v_ref.last_nis, v_nat.last_nis, k)


def _run(case: str):
    """Both pairs of filters through the faulty run; (pairs, ekfs, kfs, decisions)."""
    st_noise, cam_noise, bias, max_rej = CASES[case]
    ekf_cfg = dataclasses.replace(EKF_CFG, star_tracker_noise=st_noise,
                                  max_consecutive_rejections=max_rej)
    kf_cfg = dataclasses.replace(KF_CFG, camera_noise=cam_noise, estimate_accel_bias=bias,
                                 max_consecutive_rejections=max_rej)
    ekfs = tuple(AttitudeEKF(ekf_cfg, SENSORS, n) for n in ("python", "native"))
    kfs = tuple(VelocityKF(kf_cfg, SENSORS, n) for n in ("python", "native"))
    traj = plant_trajectory()
    run = measure(traj, 21)
    rng = np.random.default_rng(5)
    rates, pairs, decisions = RateCorrector(), Pairs(), []
    prev_ns, n_st, n_cam = None, 0, 0
    for k in range(traj.t.size):
        ns = k * traj.tick_ns
        fault = _imu_fault(rng, k)
        # the EKF's bias as of the previous tick (the node files no invalid gyro sample)
        omega = rates.correct(None if fault == "skipped" else run.omega_m[k])
        if fault != "skipped":
            dt = 0.0 if prev_ns is None else (ns - prev_ns) * 1e-9
            omega_m, accel_m = run.omega_m[k], run.accel_m[k]
            if fault in ("nan", "inf", "out_of_range"):
                omega_m, omega = (_faulty_vector(fault, v, k) for v in (omega_m, omega))
                accel_m = _faulty_vector(fault, accel_m, k + 1)
            else:
                prev_ns = ns
                bad_dt = -dt if k % 2 else np.nan
                dt = {"stamp_jump": STAMP_JUMP[1], "bad_dt": bad_dt}.get(fault, dt)
            for ekf in ekfs:
                ekf.predict(omega_m, dt)
            for kf in kfs:
                kf.predict(omega, accel_m, dt)
        if run.star_tracker[k] is not None:
            q_meas = _star_tracker_sample(run.star_tracker[k], n_st)
            n_st += 1
            if q_meas is not None:
                decisions.append(("ekf", k, [ekf.update(q_meas) for ekf in ekfs]))
        if run.camera[k] is not None:
            z = _camera_sample(run.camera[k], n_cam)
            n_cam += 1
            if z is not None:
                decisions.append(("kf", k, [kf.update(z) for kf in kfs]))
        rates.file_ekf_rate(ekfs[0].omega if ekfs[0].ready else run.omega_m[k])
        _record(pairs, ekfs, kfs, k)
    return pairs, ekfs, kfs, decisions


@pytest.mark.parametrize("case", sorted(CASES))
def test_native_filters_match_the_reference(case):
    pairs, ekfs, kfs, decisions = _run(case)
    assert all(ref == nat for _, _, (ref, nat) in decisions), (
        [d for d in decisions if d[2][0] != d[2][1]][:3])
    for name in ("ekf.q", "ekf.bias", "ekf.omega", "kf.x", "kf.p_bt", "kf.v_b", "kf.accel_bias"):
        pairs.check_state(name)
    for name in ("ekf.P_full", "kf.P_full"):
        pairs.check_covariance(name)
    pairs.check_nis("ekf.last_nis", ekfs[0].gate)
    pairs.check_nis("kf.last_nis", kfs[0].gate)
    # the run took every branch: each rejection reason, two re-initialisations, the gate
    for f in ekfs[0], kfs[0]:
        untaken = [reason for reason, n in f.rejected.items() if n == 0]
        assert untaken == [], f"{type(f).__name__}: no rejection for {untaken}"
        assert f.reinitialised >= 2                  # into the jump and out of it
    for name in ("ekf", "kf"):
        assert {True, False} == {ref for kind, _, (ref, _) in decisions if kind == name}


def test_state_names_are_the_compiled_state():
    """The reference's state names are the core's state: its arrays, written in place, and its
    scalars through CoreState (read and written)."""
    kf = VelocityKF(KF_CFG, SENSORS, "native")
    assert kf.kf is kf._core and not kf.ready and kf.last_nis is None
    kf.predict(np.zeros(3), np.zeros(3), 0.0)
    assert kf.update(np.array([1.0, -2.0, 0.5])) and kf.ready
    x = kf.kf.x
    kf.predict(np.zeros(3), np.array([0.1, 0.0, 0.0]), 0.005)
    assert kf.v_b[0] > 0.0
    np.testing.assert_array_equal(x[3:6, 0], kf.v_b)         # the array taken before the step
    x[3:6, 0] = [0.01, 0.0, -0.01]                            # in place, as test_velocity_kf does
    np.testing.assert_array_equal(kf.v_b, [0.01, 0.0, -0.01])
    kf._since_sample = 0.7
    assert kf._core.since_sample == 0.7
    ekf = AttitudeEKF(EKF_CFG, SENSORS, "native")
    assert ekf._omega_m_prev is None
    ekf.predict(np.array([1e-3, 0.0, 0.0]), 0.0)
    np.testing.assert_array_equal(ekf._omega_m_prev, [1e-3, 0.0, 0.0])
    assert ekf.update(np.array([0.0, 0.0, 0.0, 1.0])) and ekf._P.shape == (9, 9)
