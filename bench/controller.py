"""Benchmark: per-step cost of the controllers and of the allocator (no DDS).

Drives the flight software's controller and allocator on the exact states of
a short closed-loop PlantSim run (the collision scenario's nominal manoeuvre,
no obstacle), then times, per call: the controller step in NOMINAL (the
coordinated controller, Eq. 62-63), in HOLD/REACTION (Eq. 35-37), and the
allocator (Eq. 11, thruster NNLS and PWM, VSCMG steering Eq. 67-71), with
FlightDynamics.update on its own for reference. Each is timed with the Python
reference numerics and the compiled ones side by side, in one run (the ratio
is what carries over between days on a shared machine). Prints microseconds
per call (median of repeats) and writes ``bench/results/controller.json``.

    python bench/controller.py [--repeat N]
"""
from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import numpy as np

from common import write_results
from flight.allocation import Allocator, load_steering
from flight.controller import Controller, ControllerInputs, load_controller
from flight.dynamics import FlightDynamics
from sim_bridge.config import CONFIG_DIR
from sim_bridge.plant import PlantSim
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import load_actuators, load_plant, load_robot, load_scenario

TICKS = 400            # 2 s of the closed loop at 200 Hz


def inputs_of(tr) -> tuple[ControllerInputs, np.ndarray]:
    R = quat_to_matrix(tr.q[3:7])
    return ControllerInputs(t=tr.t, q_tb=tr.q[3:7], p_bt_b=-R.T @ tr.q[0:3], v_b=tr.v[0:3],
                            omega_b=tr.v[3:6], q=tr.q[7:14], qd=tr.v[6:13], contact=False,
                            f_ext_t_hat=np.zeros(3), tau_ext_star_hat=np.zeros(7)), R


def recorded_states():
    robot, act = load_robot(), load_actuators()
    sc = load_scenario(CONFIG_DIR / "scenarios" / "collision_reaction.yaml")
    sc = dataclasses.replace(sc, obstacles=(), duration=TICKS / 200.0)
    sim = PlantSim(robot, act, sc, load_plant())
    dyn = FlightDynamics(robot, act.vscmg)
    ctrl = Controller(load_controller(sc.controller), dyn, sc.controller)
    alloc = Allocator(act, load_steering(), dyn)
    states = []
    while not sim.finished:
        tr = sim.truth()
        u, R = inputs_of(tr)
        out = ctrl.step(u)
        cmd = alloc.allocate(R, out.f_t, out.m_star, tr.v[3:6], tr.gimbal_angles,
                             tr.wheel_speeds, period_start=sim.tick % sim.pwm_ticks == 0)
        states.append((u, R, out, tr.gimbal_angles.copy(), tr.wheel_speeds.copy()))
        sim.commands.joint_torques = cmd.joint_torques
        sim.commands.gimbal_rates = cmd.gimbal_rates
        sim.commands.wheel_accelerations = cmd.wheel_accelerations
        sim.commands.thruster_on_times = cmd.thruster_on_times
        sim.step()
    return robot, act, sc, states


def per_call(fn, items, repeat: int) -> float:
    """Median over repeats of the mean time per call [us]."""
    runs = []
    for _ in range(repeat):
        start = time.perf_counter()
        for item in items:
            fn(item)
        runs.append((time.perf_counter() - start) / len(items) * 1e6)
    return float(np.median(runs))


def timings(robot, act, sc, states, numerics: str, repeat: int) -> dict[str, float]:
    """Per-call cost [us] of each measured call with ``numerics`` (python or native)."""
    dyn = FlightDynamics(robot, act.vscmg, numerics)

    def controller(mode: str):
        scenario = dataclasses.replace(sc.controller, initial_mode=mode) \
            if mode != "NOMINAL" else sc.controller
        ctrl = Controller(load_controller(scenario), dyn, scenario)
        return lambda s: ctrl.step(s[0])

    alloc = Allocator(act, load_steering(), dyn)

    def allocate(s):
        u, R, out, gamma, omega_w = s
        dyn.update(u.q, gamma)
        alloc.allocate(R, out.f_t, out.m_star, u.omega_b, gamma, omega_w)

    return {
        "FlightDynamics.update": per_call(lambda s: dyn.update(s[0].q, s[3]), states, repeat),
        "controller NOMINAL (Eq. 62-63)": per_call(controller("NOMINAL"), states, repeat),
        "controller HOLD/REACTION (Eq. 35-37)": per_call(controller("HOLD"), states, repeat),
        "allocator (Eq. 11, PWM, Eq. 67-71)": per_call(allocate, states, repeat),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    robot, act, sc, states = recorded_states()
    python, native = (timings(robot, act, sc, states, n, args.repeat) for n in ("python", "native"))
    print(f"controller and allocator, {len(states)} recorded ticks, median of {args.repeat} "
          f"repeats, {platform.machine()}")
    print(f"{'us per call':<40} {'python':>8} {'native':>8} {'ratio':>7}")
    for name in python:
        ratio = python[name] / native[name]
        print(f"{name:<40} {python[name]:8.1f} {native[name]:8.1f} {ratio:6.1f}x")
    write_results("controller", {name: {"us_per_call": python[name],
                                        "us_per_call_native": native[name],
                                        "ratio": python[name] / native[name]} for name in python})


if __name__ == "__main__":
    main()
