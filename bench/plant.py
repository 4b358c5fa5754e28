"""Benchmark: the plant's real-time factor alone (no DDS, no graph).

Runs sim_bridge's PlantSim tick by tick on the shipped plant scenario and on
a contact-free variant and prints, for each, the real-time factor (simulated s
per wall s) and the cost per 5 ms tick and per RK4 dynamics evaluation.
Figures are written to ``bench/results/plant.json`` as well.

    python bench/plant.py [--seconds S]
"""
from __future__ import annotations

import argparse
import dataclasses
import platform
import time

from common import write_results
from sim_bridge.config import CONFIG_DIR
from sim_bridge.plant import PlantSim
from sim_bridge.schema import load_actuators, load_plant, load_robot, load_scenario


def run(scenario, seconds: float) -> dict:
    sc = dataclasses.replace(scenario, duration=seconds)
    sim = PlantSim(load_robot(), load_actuators(), sc, load_plant())
    start = time.perf_counter()
    while not sim.finished:
        sim.step()
        sim.truth()
    wall = time.perf_counter() - start
    evals_per_tick = 4 * sim.substeps + 1          # RK4 stages + the truth() evaluation
    return {"simulated_s": sim.t, "wall_s": wall, "real_time_factor": sim.t / wall,
            "us_per_tick": wall / sim.tick * 1e6,
            "us_per_dynamics_eval": wall / sim.tick / evals_per_tick * 1e6}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per case")
    args = parser.parse_args()
    base = load_scenario(CONFIG_DIR / "scenarios" / "plant_free_drift.yaml")
    cases = {"free flight (no obstacle, no force)": dataclasses.replace(
                 base, obstacles=(), forces=()),
             "plant_free_drift (wall + push)": base}
    results = {name: run(sc, args.seconds) for name, sc in cases.items()}
    print(f"plant alone, {args.seconds:g} simulated s per case, {platform.processor() or platform.machine()}")
    print(f"{'case':<40} {'RTF':>6} {'us/tick':>9} {'us/eval':>9}")
    for name, r in results.items():
        print(f"{name:<40} {r['real_time_factor']:6.2f} {r['us_per_tick']:9.0f} "
              f"{r['us_per_dynamics_eval']:9.1f}")
    write_results("plant", results)


if __name__ == "__main__":
    main()
