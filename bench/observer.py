"""Benchmark: cost of the collision observer's residual update and of one isolation (no DDS).

Records the true states of a short PlantSim run with the arm, the VSCMGs and
the thrusters moving, then replays them through MomentumObserver.update and
times it (with its parts: FlightDynamics.update, dT_dq). Times
Isolator.isolate on the residuals of the paper's force on link 5 (Sect.
VI.C.1). Prints microseconds per call and writes ``bench/results/observer.json``.

    python bench/observer.py [--repeat N]
"""
from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import numpy as np

from common import per_call_us, write_results
from flight.dynamics import FlightDynamics
from flight.isolation import Isolator, wrench_map
from flight.observer import MomentumObserver, ObserverInputs, load_observer
from sim_bridge.config import CONFIG_DIR
from sim_bridge.plant import PlantSim
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import BODY_NAMES, load_actuators, load_plant, load_robot, load_scenario

TICKS = 200            # 1 s of plant at 200 Hz


def recorded_inputs(robot, actuators) -> list[tuple[float, ObserverInputs]]:
    """Observer inputs from the true states of a plant run with everything moving."""
    base = load_scenario(CONFIG_DIR / "scenarios" / "plant_free_drift.yaml")
    sim = PlantSim(robot, actuators, dataclasses.replace(base, obstacles=(), forces=()),
                   load_plant())
    samples = []
    for _ in range(TICKS):
        t = sim.t
        sim.commands.joint_torques = np.array([2.0, -1.5, 1.0, 1.0, 0.3, 0.2, 0.05]) * np.sin(t)
        sim.commands.gimbal_rates = 0.3 * np.sin(0.4 * np.pi * t + np.arange(4))
        sim.commands.thruster_on_times = np.full(12, 0.01)
        sim.step()
        tr = sim.truth()
        samples.append((tr.t, ObserverInputs(
            q_arm=tr.q[7:14], qd_arm=tr.v[6:13], omega_b=tr.v[3:6], R_tb=quat_to_matrix(tr.q[3:7]),
            v_b=tr.v[0:3], tau=tr.joint_torques, f_b=np.zeros(3), gamma=tr.gimbal_angles,
            gamma_dot=tr.gimbal_rates, omega_w=tr.wheel_speeds)))
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="replays of the recorded run")
    args = parser.parse_args()
    robot, actuators, cfg = load_robot(), load_actuators(), load_observer()
    samples = recorded_inputs(robot, actuators)
    dyn = FlightDynamics(robot, actuators.vscmg)
    obs = MomentumObserver(dyn, cfg)
    n = args.repeat * len(samples)

    start = time.perf_counter()
    for rep in range(args.repeat):
        obs.reset()
        for t, u in samples:
            obs.update(t, u)
    update_us = (time.perf_counter() - start) / n * 1e6
    u0 = samples[0][1]
    dyn_us = per_call_us(lambda: dyn.update(u0.q_arm, u0.gamma), n)
    dT_us = per_call_us(lambda: dyn.dT_dq(u0.omega_b, u0.qd_arm), n)

    # isolation: residuals of [-4, -10, -6] N at link 5's surface at mid-length
    dyn.update(u0.q_arm, u0.gamma)
    R, p, J = dyn.body_kinematics()
    k = BODY_NAMES.index("link_5")
    point_b = p[k] + R[k] @ np.array([-0.05, 0.0, 0.095])
    f_b = u0.R_tb.T @ np.array([-4.0, -10.0, -6.0])
    r = wrench_map(point_b[None], p[k:k + 1], J[k:k + 1], dyn.p_bc_b, dyn.J_v_bar)[0, :, 0:3] @ f_b
    iso = Isolator(robot, cfg.isolation)
    result = iso.isolate(dyn, u0.R_tb, r[0:3], r[3:])
    iso_us = per_call_us(lambda: iso.isolate(dyn, u0.R_tb, r[0:3], r[3:]), max(200, n // 5))

    results = {"observer_update_us": update_us, "flight_dynamics_update_us": dyn_us,
               "dT_dq_us": dT_us, "isolation_us": iso_us, "isolated_body": result.body,
               "observer_share_of_5ms_tick": update_us / 5000.0, "samples": n}
    print(f"collision observer alone, {n} residual updates, {platform.processor() or platform.machine()}")
    print(f"{'residual update (Eq. 20a, 72, 20c)':<40} {update_us:8.1f} us/step")
    print(f"{'  of which FlightDynamics.update':<40} {dyn_us:8.1f} us")
    print(f"{'  of which dT_dq (RNEA derivatives)':<40} {dT_us:8.1f} us")
    print(f"{'isolation, 8 bodies (Eq. 26-30)':<40} {iso_us:8.1f} us/call  -> {result.body}")
    write_results("observer", results)


if __name__ == "__main__":
    main()
