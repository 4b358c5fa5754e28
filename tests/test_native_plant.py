"""The compiled plant (native/plant.cpp) against the Python reference (sim_bridge/plant.py).

Both run the same scenario under the same random commands (seeded), 1000
ticks (5 s) each, and every tick starts both from the reference's state: the
step map is compared, tick by tick, with the thrusters' valve states, the
contact pairs and the scripted forces evolving in each as in a run. Every
state and output of every tick must agree to 1e-9 of the signal's own scale
over the run (the largest |value| of that field). Both compute the same
equations in the same order; what differs is rounding (Eigen's Cholesky
against LAPACK's), about 1e-14. Free-running trajectories are not compared
over 1000 ticks: under random commands the tumbling robot is chaotic, and a
1e-16 difference grows about 1e4-fold per simulated second in the contact
scenario below (measured), which is the dynamics, not the kernel.

Scenarios: the paper's collision (a sphere obstacle beside link 5), the
observer validation (a scripted force on link 5), the actuator faults
(thrusters failed off and on, a locked gimbal), one made here that keeps
several bodies in contact with a plane and a sphere from the start (every
narrow-phase branch: capsule ends, box corners, the sphere's closest point),
and the capture (a 20 kg target grasped, swung by the random torques and
released: the target's state and the wrist wrench compared too).
"""
from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from sim_bridge.numerics import NumericsError, native_module
from sim_bridge.plant import PlantSim
from sim_bridge.schema import Obstacle, load_actuators, load_plant, load_robot, load_scenario
from sim_bridge.config import CONFIG_DIR

try:
    native_module("sim_bridge._native")
except NumericsError as exc:            # the suite must not pass silently without it
    pytest.fail(str(exc), pytrace=False)

TICKS = 1000
REL_TOL = 1e-9
SCENARIOS = CONFIG_DIR / "scenarios"
FIELDS = ("q", "v", "joint_torques", "com_w", "specific_force_b", "angular_accel_b",
          "thruster_forces", "gimbal_angles", "gimbal_rates", "wheel_angles", "wheel_speeds")


def _contact_rich():
    """The robot pressed against a plane (the base box's +x face 1 cm into it) and a sphere
    overlapping link 4, from t = 0."""
    sc = load_scenario(SCENARIOS / "observer_validation.yaml")
    plane = Obstacle("wall", "plane", 5000.0, 50.0, point=np.array([0.59, 0.0, 0.0]),
                     normal=np.array([-1.0, 0.0, 0.0]))
    ball = Obstacle("ball", "sphere", 3000.0, 30.0, center=np.array([0.0, 0.08, 1.0]),
                    radius=0.1)
    return dataclasses.replace(sc, obstacles=(plane, ball), forces=())


CASES = {
    "collision_reaction": lambda: load_scenario(SCENARIOS / "collision_reaction.yaml"),
    "observer_validation": lambda: load_scenario(SCENARIOS / "observer_validation.yaml"),
    "faults_actuators": lambda: load_scenario(SCENARIOS / "faults_actuators.yaml"),
    "contact_rich": _contact_rich,
    "capture": lambda: load_scenario(SCENARIOS / "capture_no_collision.yaml"),
}
GRASP_FIELDS = ("wrist_force_e", "wrist_torque_e", "target_q", "target_v")


def _commands(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Random commands of the size the allocator sends (some on-times in the dead-zone, some
    gimbal rates beyond the limit)."""
    return {"joint_torques": rng.normal(0.0, 1.5, 7), "gimbal_rates": rng.uniform(-2.0, 2.0, 4),
            "wheel_accelerations": rng.normal(0.0, 5.0, 4),
            "thruster_on_times": rng.uniform(-0.005, 0.06, 12)}


@functools.cache
def _run(name: str) -> tuple[list, list]:
    """Truth of every tick, reference and compiled, each tick started from the reference's state
    (seeded: cached, for test_contact_rich_scenario_touches_with_several_bodies reads it too)."""
    sc = CASES[name]()
    ref, nat = (PlantSim(load_robot(), load_actuators(), sc, load_plant(), numerics)
                for numerics in ("python", "native"))
    rng = np.random.default_rng(7)
    rows_ref, rows_nat = [], []
    for _ in range(TICKS):
        nat.q, nat.v = ref.q.copy(), ref.v.copy()
        if ref.target is not None:
            nat.target.q, nat.target.v = ref.target.q.copy(), ref.target.v.copy()
        for field, value in _commands(rng).items():
            setattr(ref.commands, field, value)
            setattr(nat.commands, field, value.copy())
        ref.step()
        nat.step()
        rows_ref.append(_truth(ref))
        rows_nat.append(_truth(nat))
    return rows_ref, rows_nat


def _truth(sim: PlantSim):
    """The tick's truth, with the target's state when there is one."""
    tr = sim.truth()
    if sim.target is not None:
        tr.target_q, tr.target_v = sim.target.q.copy(), sim.target.v.copy()
    return tr


@pytest.mark.parametrize("name", sorted(CASES))
def test_native_plant_matches_the_reference(name):
    ref, nat = _run(name)
    grasp = GRASP_FIELDS if name == "capture" else ()
    for field in FIELDS + ("force_w", "point_body") + grasp:
        get = ((lambda tr: getattr(tr.contact, field)) if field in ("force_w", "point_body")
               else (lambda tr: getattr(tr, field)))
        x = np.array([get(tr) for tr in ref])
        y = np.array([get(tr) for tr in nat])
        scale = np.abs(x).max()
        assert np.abs(x - y).max() <= REL_TOL * scale + 1e-15, (
            f"{name}: {field} differs by {np.abs(x - y).max():.3g} (scale {scale:.3g})")
    assert [tr.contact.body for tr in ref] == [tr.contact.body for tr in nat]
    if name == "contact_rich":
        assert any(tr.contact.body != "none" for tr in ref), f"{name}: no contact at all"
    if name == "capture":       # grasped, then released, within the run
        wrist = [np.linalg.norm(tr.wrist_force_e) for tr in ref]
        assert max(wrist) > 1.0 and wrist[-1] == 0.0, f"{name}: the grasp never held"


def test_contact_rich_scenario_touches_with_several_bodies():
    """The made-up scenario exercises plane and sphere contacts on more than one body."""
    bodies = {tr.contact.body for tr in _run("contact_rich")[0][:200]}
    assert {"base"} <= bodies and len(bodies - {"none"}) >= 2, bodies
