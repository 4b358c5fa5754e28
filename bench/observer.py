"""Benchmark: cost of the collision observer's calls per tick (no DDS), reference and compiled.

Records the true states of a short PlantSim run with the arm, the VSCMGs and
the thrusters moving, then replays them through MomentumObserver.update and
detect and through EncoderCheck.update, and times them (with the parts the
reference observer calls: FlightDynamics.update, dT_dq). Times
Isolator.isolate and ContactTracker.update on the residuals of the paper's
force on link 5 (Sect. VI.C.1). Each is timed with the Python reference and
the compiled numerics side by side in one run. Prints microseconds per call
and writes ``bench/results/observer.json``. ``--cpu`` times with the process's
CPU time instead of the wall clock (on a shared, loaded machine).

    python bench/observer.py [--repeat N] [--cpu]
"""
from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import numpy as np

from common import per_call_us, write_results
from flight.dynamics import FlightDynamics
from flight.fdir import EncoderCheck
from flight.isolation import ContactTracker, Isolator, wrench_map
from flight.observer import MomentumObserver, ObserverInputs, load_observer
from sim_bridge.config import CONFIG_DIR
from sim_bridge.numerics import CHOICES
from sim_bridge.plant import PlantSim
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import (BODY_NAMES, JOINT_NAMES, load_actuators, load_plant, load_robot,
                               load_scenario)

TICKS = 200            # 1 s of plant at 200 Hz
CALLS = {              # what is timed: label of the printout
    "observer_update_us": "residual update + detection (Eq. 20a, 72, 20c, 22)",
    "flight_dynamics_update_us": "  FlightDynamics.update (reference's part)",
    "dT_dq_us": "  dT_dq (reference's part)",
    "encoder_check_us": "encoder check (flight/fdir.py)",
    "isolation_us": "isolation, 8 bodies (Eq. 26-30)",
    "tracker_detected_us": "tracker tick, contact (Eq. 26-30, 25)",
    "tracker_clear_us": "tracker tick, no contact",
}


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


def replay_us(samples, repeat: int, reset, call, clock) -> float:
    """Mean cost [us] of call(t, u) over ``repeat`` replays of the samples, reset before each."""
    start = clock()
    for _ in range(repeat):
        reset()
        for t, u in samples:
            call(t, u)
    return (clock() - start) / (repeat * len(samples)) * 1e6


def measure(numerics: str, robot, actuators, cfg, samples, repeat: int, clock) -> dict:
    """Per-call costs [us] of one numerics, and the body isolated in the link-5 case."""
    dyn = FlightDynamics(robot, actuators.vscmg, numerics)
    obs = MomentumObserver(dyn, cfg)
    enc = EncoderCheck(cfg.sensor_faults, len(JOINT_NAMES), numerics)
    n = repeat * len(samples)
    out = {"observer_update_us": replay_us(samples, repeat, obs.reset,
                                           lambda t, u: (obs.update(t, u), obs.detect()), clock),
           "encoder_check_us": replay_us(samples, repeat, enc.reset,
                                         lambda t, u: enc.update(t, u.q_arm, u.qd_arm), clock)}
    u0 = samples[0][1]
    out["flight_dynamics_update_us"] = per_call_us(lambda: dyn.update(u0.q_arm, u0.gamma), n,
                                                   clock)
    out["dT_dq_us"] = per_call_us(lambda: dyn.dT_dq(u0.omega_b, u0.qd_arm), n, clock)

    # isolation: residuals of [-4, -10, -6] N at link 5's surface at mid-length
    dyn.update(u0.q_arm, u0.gamma)
    R, p, J = dyn.body_kinematics()
    k = BODY_NAMES.index("link_5")
    point_b = p[k] + R[k] @ np.array([-0.05, 0.0, 0.095])
    f_t = np.array([-4.0, -10.0, -6.0])
    f_b = u0.R_tb.T @ f_t
    r = wrench_map(point_b[None], p[k:k + 1], J[k:k + 1], dyn.p_bc_b, dyn.J_v_bar)[0, :, 0:3] @ f_b
    iso = Isolator(robot, cfg.isolation, numerics)
    tracker = ContactTracker(iso)
    calls = max(200, n // 5)
    out["isolation_us"] = per_call_us(lambda: iso.isolate(dyn, u0.R_tb, r[0:3], r[3:], f_t),
                                      calls, clock)
    out["tracker_detected_us"] = per_call_us(
        lambda: tracker.update(dyn, u0.R_tb, r[0:3], r[3:], True, f_t), calls, clock)
    out["tracker_clear_us"] = per_call_us(
        lambda: tracker.update(dyn, u0.R_tb, r[0:3], r[3:], False, f_t), calls, clock)
    out["isolated_body"] = iso.isolate(dyn, u0.R_tb, r[0:3], r[3:], f_t).body
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="replays of the recorded run")
    parser.add_argument("--cpu", action="store_true",
                        help="the process's CPU time instead of the wall clock")
    args = parser.parse_args()
    clock = time.process_time if args.cpu else time.perf_counter
    robot, actuators, cfg = load_robot(), load_actuators(), load_observer()
    samples = recorded_inputs(robot, actuators)
    results = {numerics: measure(numerics, robot, actuators, cfg, samples, args.repeat, clock)
               for numerics in CHOICES}
    ref, nat = results["python"], results["native"]
    results["speedup"] = {key: ref[key] / nat[key] for key in CALLS}
    results["samples"] = args.repeat * len(samples)
    results["clock"] = "cpu" if args.cpu else "wall"
    for numerics in CHOICES:
        tick = sum(results[numerics][k] for k in ("observer_update_us", "encoder_check_us",
                                                  "tracker_detected_us"))
        results[numerics]["tick_in_contact_us"] = tick
        results[numerics]["share_of_5ms_tick"] = tick / 5000.0
    print(f"collision observer alone, {results['samples']} residual updates, "
          f"{platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d %H:%M')}, "
          f"{results['clock']} time")
    print(f"{'us per call':<52} {'python':>9} {'native':>9} {'ratio':>7}")
    for key, label in CALLS.items():
        print(f"{label:<52} {ref[key]:9.1f} {nat[key]:9.1f} {results['speedup'][key]:6.1f}x")
    label = "per tick in contact (sum of update, check, tracker)"
    print(f"{label:<52} {ref['tick_in_contact_us']:9.1f} {nat['tick_in_contact_us']:9.1f} "
          f"{ref['tick_in_contact_us'] / nat['tick_in_contact_us']:6.1f}x")
    print(f"isolated body (link-5 case): python {ref['isolated_body']}, native {nat['isolated_body']}")
    write_results("observer", results)


if __name__ == "__main__":
    main()
