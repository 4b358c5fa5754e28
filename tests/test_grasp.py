"""The grasped target (sim_bridge/grasp.py): physics, integration accuracy, scenario checks.

The plant runs alone (no DDS), Python reference numerics (the compiled plant is
compared with it in tests/test_native_plant.py).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
import yaml

from flight.controller import load_controller
from flight.stages.controller import ControllerStage
from sim_bridge.config import CONFIG_DIR, ConfigError
from sim_bridge.faults import SensorFaults
from sim_bridge.plant import PlantSim
from sim_bridge.schema import Fault, load_actuators, load_plant, load_robot, load_scenario
from sim_bridge.sensors import Measurements

ROBOT, ACT, PLANT = load_robot(), load_actuators(), load_plant()
CAPTURE = CONFIG_DIR / "scenarios" / "capture_no_collision.yaml"


def _sim(plant=PLANT, **scenario) -> PlantSim:
    sc = dataclasses.replace(load_scenario(CAPTURE), **scenario)
    return PlantSim(ROBOT, ACT, sc, plant, "python")


def _drive(sim: PlantSim) -> None:
    """Joint torques that swing the arm with the target (internal forces only)."""
    sim.commands.joint_torques = (np.array([3.0, -3.0, 2.0, 2.0, 0.3, 0.3, 0.05])
                                  * np.sin(2.0 * np.pi * sim.t + np.arange(7)))


def _momentum(sim: PlantSim) -> tuple[np.ndarray, np.ndarray]:
    """Linear momentum and angular momentum about the world origin of robot and target."""
    L, H_c, c = sim.momentum()
    tg = sim.target
    oMg = pin.XYZQUATToSE3(tg.q)
    R_g, p_g = oMg.rotation, oMg.translation
    L_g = tg.grasp.mass * (R_g @ tg.v[:3])
    H_g = R_g @ (np.diag(tg.grasp.inertia) @ tg.v[3:]) + np.cross(p_g, L_g)
    return L + L_g, H_c + np.cross(c, L) + H_g


def _target_momentum(sim: PlantSim) -> np.ndarray:
    """The target's linear momentum and its angular momentum about its CoM, world axes."""
    tg = sim.target
    R_g = pin.XYZQUATToSE3(tg.q).rotation
    return np.concatenate([tg.grasp.mass * (R_g @ tg.v[:3]),
                           R_g @ (np.diag(tg.grasp.inertia) @ tg.v[3:])])


@dataclasses.dataclass
class Swing:
    """The capture scenario from rest, 4 s (the grasp at 0.5 s, the release at 3.5 s), the
    arm swinging the target (_drive): what the tests below read, at each tick k = 0..N."""
    t: np.ndarray               # [s]
    wrench: np.ndarray          # (N+1, 6) the wrist wrench in ee: force [N], torque [N m]
    momentum: np.ndarray        # (N+1,) largest |component| of robot + target momentum
    swing: np.ndarray           # (N+1,) [N s] |the target's linear momentum|
    target: np.ndarray          # (N+1, 6) the target's momentum (_target_momentum)
    handle_error: np.ndarray    # (N+1,) [m] |handle - ee| while held, NaN when not


def _swing(plant) -> Swing:
    sim = _sim(plant, duration=4.0)
    rows = []
    while True:
        tr = sim.truth()                     # (takes this tick's grasp state, as step does)
        error = np.nan
        if sim.target.gMh is not None:
            pin.forwardKinematics(sim.model, sim.data, sim.q)
            oMh = pin.XYZQUATToSE3(sim.target.q) * sim.target.gMh
            error = np.linalg.norm(oMh.translation - sim._ee_motion()[0].translation)
        rows.append((sim.t, np.concatenate([tr.wrist_force_e, tr.wrist_torque_e]),
                     np.abs(np.concatenate(_momentum(sim))).max(),
                     sim.target.grasp.mass * np.linalg.norm(sim.target.v[:3]),
                     _target_momentum(sim), error))
        if sim.finished:
            return Swing(*(np.array(column) for column in zip(*rows)))
        _drive(sim)
        sim.step()


@pytest.fixture(scope="module")
def swings() -> tuple[Swing, Swing]:
    """The swing at the configured 1 kHz substep and at 4 kHz (shared: two runs, not five)."""
    fine = dataclasses.replace(PLANT, integration_rate=4.0 * PLANT.integration_rate)
    return _swing(PLANT), _swing(fine)


def test_momentum_of_robot_and_target_is_conserved_through_grasp_and_release(swings):
    """No thrust, no contact: the grasp wrench and its opposite are internal, so the momentum
    of robot plus target stays zero while the arm swings the target, across the closing and
    the opening. What remains is integration error, which vanishes with h: below 1e-5 N s
    (on 12 N s of swing) at the 1 kHz substep, at least 10x less at 4 kHz (the engagement's
    kinks make it second order there: 16x; a wrench not opposite would not converge)."""
    coarse, fine = swings
    drift, swing = coarse.momentum[1:].max(), coarse.swing[1:].max()
    assert swing > 5.0, "the target was hardly carried"
    assert drift < 1e-5 and fine.momentum[1:].max() < drift / 10.0, (drift, fine.momentum.max())


def test_the_target_follows_the_end_effector_while_held_and_drifts_after_release(swings):
    """Held, the handle stays where the spring's deflection puts it (|f| / k, at most 1.5x with
    the damping's share); released, the target flies free at constant velocity."""
    s = swings[0]
    held = ~np.isnan(s.handle_error) & (s.t > 0.6)
    f_max = np.linalg.norm(s.wrench[held, :3], axis=1).max()
    bound = 1.5 * f_max / PLANT.grasp.stiffness
    err = s.handle_error[held].max()
    assert f_max > 10.0 and err < bound, f"the handle strays {err:.2g} m > {bound:.2g}"
    free = s.t > 3.6
    assert np.allclose(s.wrench[free], 0.0)
    np.testing.assert_allclose(s.target[-1], s.target[free][0], rtol=0, atol=1e-9)


def test_rk4_at_the_plant_substep_resolves_the_grasp(swings):
    """omega h well below 1: the wrist wrench at the configured 1 kHz agrees with a 4 kHz run
    to 1 % of its peak over the first 2 s, the grasp's engagement and the swing (RK4's error
    falls as h^4: the 1 kHz run is within 1/256 of it)."""
    first = swings[0].t < 2.0 - 1e-9
    coarse, ref = (s.wrench[first] for s in swings)
    for part, what in ((slice(0, 3), "force"), (slice(3, 6), "torque")):
        peak = np.abs(ref[:, part]).max()
        assert peak > 0.0
        assert np.abs(coarse[:, part] - ref[:, part]).max() < 0.01 * peak, what


def test_grasp_gains_keep_omega_h_below_a_tenth():
    """The configured stiffnesses against the ee's lightest directions at the scenario's pose
    (operational-space inertia with the base free, the target's mass and inertia in series):
    omega h <= 0.1 at the substep."""
    sim = _sim()
    model, data, q = sim.model, sim.data, sim.q
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, sim.rm.ee_frame, pin.LOCAL)[:, :13]
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    Lam = np.linalg.inv(J @ np.linalg.inv(M[:13, :13]) @ J.T)
    g, k = sim.target.grasp, PLANT.grasp
    m_r = 1.0 / (1.0 / np.linalg.eigvalsh(Lam[:3, :3]).min() + 1.0 / g.mass)
    I_r = 1.0 / (1.0 / np.linalg.eigvalsh(Lam[3:, 3:]).min() + 1.0 / g.inertia.min())
    h = 1.0 / PLANT.integration_rate
    assert np.sqrt(k.stiffness / m_r) * h <= 0.1
    assert np.sqrt(k.angular_stiffness / I_r) * h <= 0.1


def test_the_unexpected_contact_topics_ignore_the_grasp():
    sim = _sim(duration=1.5)
    held = 0
    while not sim.finished:
        _drive(sim)
        tr = sim.truth()
        assert tr.contact.body == "none" and not tr.contact.force_w.any()
        held += bool(np.linalg.norm(tr.wrist_force_e) > 0.1)
        sim.step()
    assert held > 100


@pytest.mark.parametrize("edit,expected", [
    (lambda g: g.update(open=0.4), "scenario.grasp.open: must be > grasp.close (0.5 s), got 0.4"),
    (lambda g: g.update(close=9.0), "scenario.grasp.close: must be < the scenario duration"),
    (lambda g: g["target"].update(mass=-20.0), "scenario.grasp.target.mass: must be > 0"),
    (lambda g: g["target"].pop("inertia"), "scenario.grasp.target.inertia"),
    (lambda g: g.update(opne=3.0), "scenario.grasp.opne"),
], ids=["open before close", "close after the end", "negative mass", "no inertia", "misspelt"])
def test_bad_grasp_fields_name_the_file_and_field(tmp_path, edit, expected):
    doc = yaml.safe_load(CAPTURE.read_text())
    edit(doc["/**"]["ros__parameters"]["scenario"]["grasp"])
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert any(line.startswith(f"{path}: {expected}") for line in err.value.lines), err.value


def test_a_bad_grasp_reaction_names_the_file_and_field(tmp_path):
    doc = yaml.safe_load(CAPTURE.read_text())
    doc["/**"]["ros__parameters"]["scenario"]["controller"]["grasp_reaction"] = "drop"
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert any(line.startswith(f"{path}: scenario.controller.grasp_reaction: must be one of")
               for line in err.value.lines), err.value


def test_the_reaction_while_holding_is_switched_by_a_request():
    """RELEASE / HOLD_EE on /control/mode_request choose the reaction of a scenario with a
    grasp; without one they are no mode, and refused."""
    holding = ControllerStage(load_controller(load_scenario(CAPTURE).controller), ROBOT,
                              ACT.vscmg, load_scenario(CAPTURE).controller, numerics="python")
    assert holding.controller.grasp_reaction == "release"
    assert holding.request("HOLD_EE") and holding.controller.grasp_reaction == "hold_ee"
    assert holding.request("release") and holding.controller.grasp_reaction == "release"
    free = load_scenario(CONFIG_DIR / "scenarios" / "collision_reaction.yaml").controller
    assert not ControllerStage(load_controller(free), ROBOT, ACT.vscmg, free,
                               numerics="python").request("HOLD_EE")


def test_a_wrist_dropout_blanks_the_wrist_sample_only():
    sc = dataclasses.replace(load_scenario(CAPTURE), faults=(
        Fault("wrist_out", "sensor_dropout", start=1.0, duration=0.1, sensor="wrist_wrench"),))
    faults = SensorFaults(sc)
    m = Measurements(*(np.zeros(3) for _ in range(4)), *(np.zeros(7) for _ in range(3)),
                     *(np.zeros(4) for _ in range(4)), wrist_force_m=np.ones(3),
                     wrist_torque_m=np.ones(3))
    out = faults.apply(1_050_000_000, m)
    assert np.isnan(out.wrist_force_m).all() and np.isnan(out.wrist_torque_m).all()
    assert not np.isnan(out.q_m).any() and not np.isnan(out.omega_m).any()
    assert faults.apply(1_100_000_000, m) is m
