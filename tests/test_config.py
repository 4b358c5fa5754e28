"""Config files load, and each kind of bad input fails with a message naming file and field."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sim_bridge.config import CONFIG_DIR, ConfigError
from sim_bridge.schema import (load_actuators, load_plant, load_robot, load_run,
                               load_scenario, load_sensors)

SCENARIOS = sorted((CONFIG_DIR / "scenarios").glob("*.yaml"))


def test_shipped_files_load_with_the_papers_values():
    robot = load_robot()
    assert robot.base_mass == 150.0                                   # Table 1
    assert np.allclose(robot.base_inertia, [15.0, 21.8, 18.8])
    assert [lk.length for lk in robot.links] == [0.2, 0.2, 0.2, 0.2, 0.19, 0.12, 0.0]
    assert [lk.mass for lk in robot.links] == [2.71, 2.71, 2.54, 2.50, 1.30, 1.57, 0.2]
    act = load_actuators()
    th = act.thrusters
    assert (th.f_max, th.pwm_period, th.valve_delay, th.tau_rise, th.tau_fall) == (
        4.0, 0.05, 0.008, 0.0015, 0.003)                               # Table 2
    assert len(th.names) == 12
    assert np.allclose(act.vscmg.I_w, [0.042, 0.024, 0.024])
    assert np.allclose(act.vscmg.I_c, [0.093, 0.054, 0.054])
    sensors = load_sensors()
    assert np.allclose(np.abs(sensors.gyro["bias_initial"]), 0.0017 / 3600.0, rtol=1e-4)  # Table 3
    assert np.allclose(np.abs(sensors.accelerometer["bias_initial"]), 0.003)
    assert sensors.gyro["sigma_noise"] == pytest.approx(0.316e-6, rel=1e-2)
    assert sensors.encoders["sigma"] == 5e-5 and sensors.joint_torque["sigma"] == 0.2
    assert load_plant().substeps == 5


def test_thrusters_come_in_pairs_that_give_pure_forces():
    th = load_actuators().thrusters
    torques = np.cross(th.positions, th.directions)
    for i in range(0, 12, 2):   # each consecutive pair: same direction, opposite torques
        assert np.allclose(th.directions[i], th.directions[i + 1])
        assert np.allclose(torques[i] + torques[i + 1], 0.0)


def test_vscmg_frames_are_right_handed_pyramid():
    vs = load_actuators().vscmg
    U_s, U_t, U_g = vs.axes()
    assert np.allclose(np.cross(U_s, U_t), U_g)
    assert np.allclose(U_g[:, 2], np.cos(np.deg2rad(54.74)))
    assert np.allclose(U_s.sum(axis=0), 0.0)   # zero net wheel momentum at zero gimbal angles


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_every_shipped_scenario_is_valid(path):
    sc = load_scenario(path)
    assert sc.duration > 0 and sc.name == path.stem


# ------------------------------------------------------------------ bad input
def _write(tmp_path: Path, source: Path, edit) -> Path:
    doc = yaml.safe_load(source.read_text())
    edit(doc["/**"]["ros__parameters"])
    out = tmp_path / source.name
    out.write_text(yaml.safe_dump(doc))
    return out


BAD_ROBOT = [
    ("missing field", lambda p: p["robot"]["base"].pop("mass"),
     "robot.base.mass: missing"),
    ("negative mass", lambda p: p["robot"]["arm"]["links"]["link_3"].update(mass=-2.54),
     "robot.arm.links.link_3.mass: must be > 0, got -2.54"),
    ("wrong vector length", lambda p: p["robot"]["base"].update(inertia=[15.0, 21.8]),
     "robot.base.inertia: must have 3 elements, got 2"),
    ("unknown field", lambda p: p["robot"]["base"].update(mas=1.0),
     "robot.base.mas: unknown field (did you mean 'mass'?)"),
    ("mixed int and float", lambda p: p["robot"]["arm"].update(mount_position=[0, 0.0, 0.6]),
     "robot.arm.mount_position: mixes integers and floats"),
    ("text for a number", lambda p: p["robot"]["arm"]["links"]["link_1"].update(length="0.2"),
     "robot.arm.links.link_1.length: must be a number, got str"),
    ("zero joint axis", lambda p: p["robot"]["arm"]["links"]["link_2"].update(
        joint_axis=[0.0, 0.0, 0.0]), "robot.arm.links.link_2.joint_axis: must be a non-zero"),
    ("missing link", lambda p: p["robot"]["arm"]["links"].pop("link_7"),
     "robot.arm.links: must list exactly link_1"),
    ("unknown shape", lambda p: p["robot"]["base"]["shape"].update(type="cone"),
     "robot.base.shape.type: must be one of"),
]


@pytest.mark.parametrize("case,edit,expected", BAD_ROBOT, ids=[c[0] for c in BAD_ROBOT])
def test_bad_robot_config_names_file_and_field(tmp_path, case, edit, expected):
    path = _write(tmp_path, CONFIG_DIR / "robot.yaml", edit)
    with pytest.raises(ConfigError) as err:
        load_robot(path)
    assert str(path) in str(err.value) and expected in str(err.value)


BAD_OTHER = [
    ("actuators.yaml", load_actuators, "delay beyond the PWM period",
     lambda p: p["actuators"]["thrusters"].update(valve_delay=0.06),
     "actuators.thrusters.valve_delay: must be < 0.05"),
    ("actuators.yaml", load_actuators, "asymmetric wheel",
     lambda p: p["actuators"]["vscmg"].update(wheel_inertia=[0.042, 0.024, 0.03]),
     "actuators.vscmg.wheel_inertia: the wheel must be axisymmetric"),
    ("sensors.yaml", load_sensors, "negative sigma",
     lambda p: p["sensors"]["encoders"].update(sigma=-1.0),
     "sensors.encoders.sigma: must be >= 0"),
    ("plant.yaml", load_plant, "integration not a multiple of the tick",
     lambda p: p["plant"].update(integration_rate=1100.0),
     "plant.integration_rate: must be a whole multiple of control_rate"),
    ("plant.yaml", load_plant, "unknown mode",
     lambda p: p["plant"].update(mode="fast"), "plant.mode: must be one of"),
]


@pytest.mark.parametrize("name,loader,case,edit,expected", BAD_OTHER,
                         ids=[c[2] for c in BAD_OTHER])
def test_bad_actuator_sensor_plant_config(tmp_path, name, loader, case, edit, expected):
    src = CONFIG_DIR / name
    doc = yaml.safe_load(src.read_text())
    node_key = next(iter(doc))
    edit(doc[node_key]["ros__parameters"])
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError) as err:
        loader(path)
    assert str(path) in str(err.value) and expected in str(err.value)


BAD_SCENARIO = [
    ("non-unit quaternion", lambda s: s["initial_state"].update(
        base_orientation=[0.0, 0.0, 0.5, 0.5]), "scenario.initial_state.base_orientation"),
    ("unknown link", lambda s: s["external_forces"]["push"].update(link="link_9"),
     "scenario.external_forces.push.link: must be one of"),
    ("wrong joint count", lambda s: s["initial_state"].update(joint_positions=[0.0] * 6),
     "scenario.initial_state.joint_positions: must have 7 elements, got 6"),
    ("negative duration", lambda s: s.update(duration=-1.0), "scenario.duration: must be > 0"),
    ("negative stiffness", lambda s: s["obstacles"]["wall"].update(stiffness=-5.0),
     "scenario.obstacles.wall.stiffness: must be > 0"),
]


@pytest.mark.parametrize("case,edit,expected", BAD_SCENARIO, ids=[c[0] for c in BAD_SCENARIO])
def test_bad_scenario_names_file_and_field(tmp_path, case, edit, expected):
    path = _write(tmp_path, CONFIG_DIR / "scenarios" / "plant_free_drift.yaml",
                  lambda p: edit(p["scenario"]))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert str(path) in str(err.value) and expected in str(err.value)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="nope.yaml: cannot read file"):
        load_robot(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: [unclosed\n")
    with pytest.raises(ConfigError, match="bad.yaml: not valid YAML"):
        load_robot(bad)
    flat = tmp_path / "flat.yaml"
    flat.write_text("robot:\n  base: {}\n")
    with pytest.raises(ConfigError, match="flat.yaml: no 'robot' section"):
        load_robot(flat)


# ------------------------------------------------------- every error at once
def test_a_scenario_reports_every_error_at_once_unknown_fields_first(tmp_path):
    """The misspelt key comes first with its hint, then each missing or bad value once, in
    file order (a missing mapping's own fields and a bad type's other fields are not
    reported again)."""
    def edit(s):
        s["duraton"] = s.pop("duration")
        s.pop("initial_state")
        s["seed"] = -1
        s["obstacles"]["wall"].update(stiffness=-5.0, colour=[1.0, 0.0, 0.0, 1.0])
        s["obstacles"]["blob"] = {"type": "cube", "size": 2.0}
    path = _write(tmp_path, CONFIG_DIR / "scenarios" / "plant_free_drift.yaml",
                  lambda p: edit(p["scenario"]))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert [line.removeprefix(f"{path}: ") for line in err.value.lines] == [
        "scenario.obstacles.wall.colour: unknown field",
        "scenario.duraton: unknown field (did you mean 'duration'?)",
        "scenario.initial_state: missing (required)",
        "scenario.obstacles.blob.type: must be one of ['plane', 'sphere'], got 'cube'",
        "scenario.obstacles.wall.stiffness: must be > 0, got -5",
        "scenario.duration: missing (required)",
        "scenario.seed: must be >= 0, got -1"]
    assert str(err.value) == "\n".join(err.value.lines)


def test_a_bad_value_read_by_a_check_across_fields_gives_one_line(tmp_path):
    """pwm_period bad: valve_delay (< pwm_period) and min_on_time are not reported with it;
    a bad wheel inertia gives no second line from the gimbal+wheel comparison."""
    def edit(p):
        p["actuators"]["thrusters"].update(pwm_period=-0.05, tau_rise=0.0)
        p["actuators"]["vscmg"].update(wheel_inertia=[0.042, -0.024, 0.024])
    path = _write(tmp_path, CONFIG_DIR / "actuators.yaml", edit)
    with pytest.raises(ConfigError) as err:
        load_actuators(path)
    assert [line.removeprefix(f"{path}: ") for line in err.value.lines] == [
        "actuators.thrusters.pwm_period: must be > 0, got -0.05",
        "actuators.thrusters.tau_rise: must be > 0, got 0",
        "actuators.vscmg.wheel_inertia: must be > 0, got -0.024"]


def test_a_launch_reports_the_errors_of_every_file(tmp_path):
    """sim_bridge.schema.load_run (freeflyer launch's pre-flight): scenario and config files
    together, unknown fields of all files first."""
    config = tmp_path / "config"
    config.mkdir()
    for name in ("robot.yaml", "actuators.yaml", "sensors.yaml", "plant.yaml"):
        (config / name).write_text((CONFIG_DIR / name).read_text())
    _write(config, CONFIG_DIR / "plant.yaml", lambda p: p["plant"].update(mode="fast"))
    _write(config, CONFIG_DIR / "robot.yaml", lambda p: p["robot"]["base"].update(mas=1.0))
    scenario = _write(tmp_path, CONFIG_DIR / "scenarios" / "plant_free_drift.yaml",
                      lambda p: p["scenario"].update(duration=0.0))
    with pytest.raises(ConfigError) as err:
        load_run(scenario, config)
    assert err.value.lines == (
        f"{config / 'robot.yaml'}: robot.base.mas: unknown field (did you mean 'mass'?)",
        f"{scenario}: scenario.duration: must be > 0, got 0",
        f"{config / 'plant.yaml'}: plant.mode: must be one of ['lockstep', 'realtime'], "
        "got 'fast'")
