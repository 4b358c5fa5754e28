"""``freeflyer calibrate-accel-bias``: the velocity KF's accelerometer-bias prior from a
commissioning run (tools/calibrate_bias.py)."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import yaml

from flight.velocity_kf import load_velocity_kf
from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import load_sensors
from tools import calibrate_bias, cli
from tools.calibrate import CalibrationError, edit_entry

B_A0 = np.asarray(load_sensors().accelerometer["bias_initial"])   # the truth's b_a at t = 0


@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    """The default commissioning scenario cut to its first 10 s (the command runs all 30)."""
    doc = yaml.safe_load((CONFIG_DIR / "scenarios" / "contact_free_long.yaml").read_text())
    doc["/**"]["ros__parameters"]["scenario"]["duration"] = 10.0
    path = tmp_path_factory.mktemp("commissioning") / "contact_free_10s.yaml"
    path.write_text(yaml.safe_dump(doc))
    return calibrate_bias.calibrate(path)


def test_the_calibration_finds_the_true_bias_within_its_sigma(calibration):
    """A 10 s contact-free run, cold: b̂_a within 3 σ of the sensor's initial bias on every
    axis (σ the prior the command writes: the filter's own and the walk over the run, so
    3 σ is a 99.7 % bound per axis), and far inside the cold prior's σ = |b_a,0|."""
    err = calibration.b_a_hat - B_A0
    assert np.all(np.abs(err) < 3 * calibration.sigma), (err, calibration.sigma)
    assert calibration.sigma < 0.2 * np.sqrt(np.mean(B_A0 ** 2))
    assert np.all(calibration.filter_sigma < calibration.sigma)
    assert calibration.duration == 10.0


def test_cold_section_resets_only_the_prior():
    shipped = load_velocity_kf(CONFIG_DIR / "estimators.yaml")
    cold = calibrate_bias.cold_section(CONFIG_DIR / "estimators.yaml", CONFIG_DIR / "sensors.yaml")
    assert cold["accel_bias_prior"] == [0.0, 0.0, 0.0]
    assert cold["accel_bias_prior_sigma"] == pytest.approx(0.003)      # rms of Table 3's b_a,0
    same = {k: v for k, v in cold.items() if not k.startswith("accel_bias_prior")}
    assert same == {k: getattr(shipped, k) for k in same}


def test_a_scenario_with_a_push_is_refused():
    with pytest.raises(CalibrationError, match="contact-free"):
        calibrate_bias.calibrate(CONFIG_DIR / "scenarios" / "observer_validation.yaml")


def test_edit_entry_replaces_one_value_in_its_block_and_keeps_the_comment():
    text = ("/**/velocity_kf:\n  ros__parameters:\n    velocity_kf:\n"
            "      accel_bias_prior: [0.0, 0.0, 0.0]   # [m/s^2] keep me\n"
            "      accel_bias_prior_sigma: 0.003   # sigma\n"
            "/**/attitude_ekf:\n  ros__parameters:\n    attitude_ekf:\n"
            "      accel_bias_prior_sigma: 9.0\n")
    new = edit_entry(text, "velocity_kf", "accel_bias_prior", "[0.1, 0.2, 0.3]")
    new = edit_entry(new, "velocity_kf", "accel_bias_prior_sigma", "0.0004")
    assert "      accel_bias_prior: [0.1, 0.2, 0.3]   # [m/s^2] keep me\n" in new
    assert "      accel_bias_prior_sigma: 0.0004   # sigma\n" in new
    assert new.endswith("      accel_bias_prior_sigma: 9.0\n")          # another block's
    with pytest.raises(CalibrationError, match="no 'gate:' line"):
        edit_entry(text, "velocity_kf", "gate", "1")


def test_cli_writes_a_prior_that_the_filter_starts_from(tmp_path, calibration, capsys,
                                                        monkeypatch):
    config_dir = tmp_path / "config"
    shutil.copytree(CONFIG_DIR, config_dir)
    monkeypatch.setattr(calibrate_bias, "calibrate", lambda scenario, cfg: calibration)
    code = cli.main(["calibrate-accel-bias", "--config", str(config_dir / "estimators.yaml"),
                     "--write"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "b_a_hat" in out and "current prior" in out
    cfg = load_velocity_kf(config_dir / "estimators.yaml")
    np.testing.assert_allclose(cfg.accel_bias_prior, calibration.b_a_hat, rtol=1e-3)  # 4 digits
    assert cfg.accel_bias_prior_sigma == pytest.approx(calibration.sigma, rel=1e-3)
    assert (config_dir / "estimators.yaml").read_text().count("# [m/s^2]") >= 2    # comments
