"""Benchmark: the per-call cost of the two estimators (no DDS, no graph).

Drives the attitude MEKF and the base-velocity KF (config/estimators.yaml,
config/sensors.yaml) as their nodes would, on a synthetic spin-and-drift
trajectory sampled by the SensorSuite's own IMU, star-tracker and camera
models: a predict per 200 Hz IMU sample, an update per 3 Hz sample, the KF's
rate through the RateCorrector, and the outputs the nodes read each tick.
Every call is timed on its own, with the Python reference and the compiled
numerics (native/flight_estimators.cpp) in the same run; the script prints
the median, mean and 99th percentile cost [µs] of each kind, the ratio of
the medians (python / native: the median is what a loaded machine disturbs
least) and the CPU share at 200 Hz (from the means), and writes them to
``bench/results/estimators.json``. The paper's 6-state KF with white camera
noise is timed too, for the cost of the augmentation.

    python bench/estimators.py [--seconds S]
"""
from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import numpy as np

from common import write_results
from flight.attitude_ekf import AttitudeEKF, load_attitude_ekf
from flight.velocity_kf import RateCorrector, VelocityKF, load_velocity_kf
from sim_bridge.clock import due, tick_ns, tick_s
from sim_bridge.rotations import euler_xyz_to_quat, quat_multiply, quat_to_matrix, rotvec_to_quat
from sim_bridge.schema import load_sensors
from sim_bridge.sensors import SensorSuite

RATE = 200.0   # [Hz]
CALLS = ("ekf_predict", "ekf_update", "kf_predict", "kf_update", "rates", "outputs")
NUMERICS = ("python", "native")


def read_outputs(ekf: AttitudeEKF, kf: VelocityKF) -> tuple:
    """What the nodes read from their filters each tick (nodes/attitude_ekf.py, velocity_kf.py)."""
    return ((ekf.omega, ekf.q) if ekf.ready else (),
            (kf.v_b, kf.p_bt, kf.P) if kf.ready else ())


def run(seconds: float, kf_cfg, label: str, numerics: str) -> dict:
    sensors = load_sensors()
    # the reference suite: its gyro and accelerometer are sampled alone
    suite = SensorSuite(sensors, seed=1, control_rate=RATE, numerics_choice="python")
    ekf = AttitudeEKF(load_attitude_ekf(), sensors, numerics)
    kf, rates = VelocityKF(kf_cfg, sensors, numerics), RateCorrector()
    tick, dt = tick_ns(RATE), tick_s(RATE)
    omega_b = np.array([0.01, -0.02, 0.015])                 # [rad/s]
    v_t = np.array([0.01, -0.005, 0.003])                    # [m/s] drift in world
    q_tb = np.array([0.0, 0.0, 0.0, 1.0])
    p_tb_t = np.array([-1.8, 0.9, -0.6])
    dq = rotvec_to_quat(omega_b * dt)
    cost = {k: [] for k in CALLS}
    clock = time.perf_counter
    for k in range(int(seconds * RATE) + 1):
        stamp = k * tick
        R_tb = quat_to_matrix(q_tb)
        omega_m = suite.gyro.measure(omega_b)
        accel_m = suite.accel.measure(np.zeros(3))      # coasting: no specific force
        step = 0.0 if k == 0 else dt
        t0 = clock()
        ekf.predict(omega_m, step)
        t1 = clock()
        if k:
            cost["ekf_predict"].append(t1 - t0)
        if due(stamp, sensors.star_tracker["rate"], tick):
            q_m = quat_multiply(q_tb, euler_xyz_to_quat(suite.star_tracker.sample()))
            t0 = clock()
            ekf.update(q_m)
            t1 = clock()
            if k:
                cost["ekf_update"].append(t1 - t0)
        t0 = clock()
        omega = rates.correct(omega_m)              # the EKF's bias as of the previous tick
        t1 = clock()
        kf.predict(omega, accel_m, step)
        t2 = clock()
        if k:
            cost["rates"].append(t1 - t0)
            cost["kf_predict"].append(t2 - t1)
        if due(stamp, sensors.camera["rate"], tick):
            z = R_tb.T @ (-p_tb_t) + suite.camera.sample()
            t0 = clock()
            kf.update(z)
            t1 = clock()
            if k:
                cost["kf_update"].append(t1 - t0)
        t0 = clock()
        read_outputs(ekf, kf)
        t1 = clock()
        rates.file_ekf_rate(ekf.omega if ekf.ready else omega_m)   # for the next tick
        t2 = clock()
        if k:
            cost["outputs"].append(t1 - t0)
            cost["rates"][-1] += t2 - t1
        q_tb = quat_multiply(q_tb, dq)
        p_tb_t = p_tb_t + v_t * dt
    out = {"label": label, "numerics": numerics, "kf_states": kf.n, "ekf_states": ekf.n,
           "rejected": {"ekf": ekf.rejected, "kf": kf.rejected}}
    for name, c in cost.items():
        us = np.array(c) * 1e6
        out[name] = {"calls": int(us.size), "median_us": float(np.median(us)),
                     "mean_us": float(us.mean()), "p99_us": float(np.percentile(us, 99))}
    per_s = sum(out[n]["mean_us"] * out[n]["calls"] for n in cost) / seconds   # µs per sim s
    out["cpu_share_at_200Hz"] = per_s * 1e-6
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per case")
    args = parser.parse_args()
    shipped = load_velocity_kf()
    paper = dataclasses.replace(shipped, estimate_accel_bias=False, camera_noise="white")
    cases = {"shipped (KF 12 states, MEKF 9)": (shipped, "shipped"),
             "paper-like KF (6 states, white camera)": (paper, "paper")}
    results = {name: {n: run(args.seconds, cfg, label, n) for n in NUMERICS}
               for name, (cfg, label) in cases.items()}
    print(f"estimators alone, {args.seconds:g} simulated s per case and numerics, "
          f"{platform.processor() or platform.machine()}; python | native, cost per call [us]")
    print(f"{'case':<40} {'call':<12} {'calls':>6} {'median':>15} {'mean':>15} {'p99':>15} "
          f"{'ratio':>6}")
    for name, r in results.items():
        py, nat = r["python"], r["native"]
        for call in CALLS:
            cells = " ".join(f"{py[call][s]:7.1f}|{nat[call][s]:<7.1f}"
                             for s in ("median_us", "mean_us", "p99_us"))
            ratio = py[call]["median_us"] / nat[call]["median_us"]
            print(f"{name:<40} {call:<12} {py[call]['calls']:6d} {cells} {ratio:6.1f}")
        print(f"{name:<40} CPU share at 200 Hz: {100 * py['cpu_share_at_200Hz']:.1f} % | "
              f"{100 * nat['cpu_share_at_200Hz']:.2f} %")
    write_results("estimators", results)


if __name__ == "__main__":
    main()
