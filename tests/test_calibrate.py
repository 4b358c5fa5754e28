"""``freeflyer calibrate-thresholds`` (tools/calibrate.py) on synthetic bags (no graph).

A bag of known residuals (closed-form, with one spike inside the settling time
that must be ignored and tick 0 re-sent) gives the per-component maxima, the
suggested thresholds (margin x max rounded up to 2 significant digits) and
``--write``'s edit of a copy of config/observer.yaml: only the two threshold
lines change, every comment stays, and the file loads with the new values.
"""
from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from flight.observer import load_observer
from msgs_py import bag, convert
from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from tools import calibrate, cli

TICK = 5_000_000
DT = TICK * 1e-9
N = 400
JOINTS = [f"joint_{i}" for i in range(1, 8)]
SETTLE = 0.5                                     # [s] = 100 ticks


def residuals(k: int) -> tuple[np.ndarray, np.ndarray]:
    m = np.array([0.1 * math.sin(0.05 * k), -0.04 * math.cos(0.03 * k), 0.013 + 0.0 * k])
    tau = 0.02 * np.arange(1, 8) * np.sin(0.02 * k + np.arange(7))
    if k == 20:                                  # start-up spike, inside the settling time
        m, tau = m + 5.0, tau - 5.0
    return m, tau


def write_bag(path, contact_at: int | None = None, joint_names=JOINTS):
    with bag.BagWriter(path) as w:
        cm = w.add_topic(T.OBSERVER_RESIDUAL_MOMENTUM.name, T.OBSERVER_RESIDUAL_MOMENTUM.type_name)
        cj = w.add_topic(T.OBSERVER_RESIDUAL_JOINTS.name, T.OBSERVER_RESIDUAL_JOINTS.type_name)
        cc = w.add_topic(T.TRUTH_CONTACT.name, T.TRUTH_CONTACT.type_name)
        for k in [0] + list(range(N)):           # tick 0 twice, as the plant re-sends it
            ns = k * TICK
            m, tau = residuals(k)
            w.write(cm, ns, serialize_message(convert.vector_msg(ns, "base", m)))
            w.write(cj, ns, serialize_message(convert.joint_state_msg(ns, joint_names,
                                                                      effort=tau)))
            link = "link_5" if contact_at is not None and k >= contact_at else "none"
            w.write(cc, ns, serialize_message(convert.wrench_msg(ns, link, np.ones(3)
                                                                 * (link != "none"))))
    return path


def expected_maxima() -> tuple[np.ndarray, np.ndarray]:
    ks = range(int(round(SETTLE / DT)), N)
    m = np.max([np.abs(residuals(k)[0]) for k in ks], axis=0)
    tau = np.max([np.abs(residuals(k)[1]) for k in ks], axis=0)
    return m, tau


@pytest.fixture
def synthetic(tmp_path):
    return write_bag(tmp_path / "quiet.mcap")


@pytest.fixture
def config(tmp_path):
    path = tmp_path / "observer.yaml"
    shutil.copy(CONFIG_DIR / "observer.yaml", path)
    return path


def test_maxima_after_the_settling_time(synthetic):
    mx = calibrate.residual_maxima(synthetic, SETTLE)
    m, tau = expected_maxima()
    np.testing.assert_allclose(mx.m, m, rtol=1e-12)
    np.testing.assert_allclose(mx.tau, tau, rtol=1e-12)
    assert mx.samples == N - 100
    assert mx.span == pytest.approx((SETTLE, (N - 1) * DT))
    k = [100 + int(np.argmax([abs(residuals(j)[0][i]) for j in range(100, N)])) for i in range(3)]
    np.testing.assert_allclose(mx.t_m, np.array(k) * DT)
    # with no settling time the start-up spike dominates
    assert calibrate.residual_maxima(synthetic, 0.0).m == pytest.approx(np.full(3, 5.0), abs=0.2)


@pytest.mark.parametrize("x, rounded", [(0.1746, 0.18), (0.18, 0.18), (0.4650, 0.47),
                                        (2.001, 2.1), (0.0012341, 0.0013), (12.0, 12.0),
                                        (99.1, 100.0)])
def test_ceil_to_two_significant_digits(x, rounded):
    assert calibrate.ceil_sig(x) == rounded


def test_suggestions_are_margin_times_max_rounded_up(synthetic):
    mx = calibrate.residual_maxima(synthetic, SETTLE)
    for margin in (2.0, 3.5):
        m_thr, tau_thr = calibrate.suggest(mx, margin)
        m, tau = expected_maxima()
        for got, raw in zip(np.concatenate([m_thr, tau_thr]), margin * np.concatenate([m, tau])):
            assert raw <= got <= raw * 1.1 + 1e-12
            assert got == float(f"{got:.2g}")
    with pytest.raises(calibrate.CalibrationError, match="margin"):
        calibrate.suggest(mx, 0.0)


def test_edit_keeps_every_other_line(config):
    before = config.read_text().splitlines()
    m_thr, tau_thr = np.array([0.47, 0.18, 0.12]), np.array([0.3, 0.3, 0.28, 0.28, 0.32, 0.29, 3.0])
    calibrate.write_thresholds(config, m_thr, tau_thr)
    after = config.read_text().splitlines()
    assert len(after) == len(before)
    changed = [i for i, (a, b) in enumerate(zip(before, after)) if a != b]
    assert len(changed) == 2
    assert after[changed[0]].strip() == "m_ext_c: [0.47, 0.18, 0.12]"
    assert after[changed[1]].strip() == "tau_ext_star: [0.3, 0.3, 0.28, 0.28, 0.32, 0.29, 3.0]"
    for i in changed:                                        # same indentation as before
        assert len(after[i]) - len(after[i].lstrip()) == len(before[i]) - len(before[i].lstrip())
    cfg = load_observer(config)
    np.testing.assert_array_equal(cfg.threshold_m, m_thr)
    np.testing.assert_array_equal(cfg.threshold_tau, tau_thr)


def test_edit_keeps_a_trailing_comment_and_rejects_odd_files():
    text = ("observer:\n  ros__parameters:\n    observer:\n      thresholds:  # eps\n"
            "        m_ext_c: [1.0, 1.0, 1.0]   # [N m] keep me\n"
            "        tau_ext_star: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n"
            "      isolation:\n        m_ext_c: [9.0, 9.0, 9.0]\n")
    new = calibrate.edit_thresholds(text, np.array([0.5, 0.25, 1e-5]), np.full(7, 2.0))
    assert "        m_ext_c: [0.5, 0.25, 0.00001]   # [N m] keep me\n" in new
    assert "        tau_ext_star: [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]\n" in new
    assert new.endswith("      isolation:\n        m_ext_c: [9.0, 9.0, 9.0]\n")  # not in the block
    with pytest.raises(calibrate.CalibrationError, match="thresholds"):
        calibrate.edit_thresholds("observer:\n  x: 1\n", np.ones(3), np.ones(7))
    with pytest.raises(calibrate.CalibrationError, match="one-line"):
        calibrate.edit_thresholds(text.replace("[1.0, 1.0, 1.0]   #", "\n  - 1.0 #"),
                                  np.ones(3), np.ones(7))


def test_write_refuses_values_that_do_not_load(config):
    before = config.read_text()
    with pytest.raises(calibrate.CalibrationError, match="would not load"):
        calibrate.write_thresholds(config, np.array([0.5, -1.0, 0.5]), np.ones(7))
    assert config.read_text() == before
    assert not list(config.parent.glob("*.calibrating"))


def test_a_run_with_contact_is_refused(tmp_path):
    path = write_bag(tmp_path / "touch.mcap", contact_at=300)
    with pytest.raises(calibrate.CalibrationError, match="true contact"):
        calibrate.residual_maxima(path, SETTLE)


def test_cli_prints_the_table_and_writes(synthetic, config, capsys):
    code = cli.main(["calibrate-thresholds", "--bag", str(synthetic), "--config", str(config),
                     "--margin", "2", "--write"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "m_ext_c.x" in out and "tau_ext_star.joint_7" in out and "current margin" in out
    m_thr, tau_thr = calibrate.suggest(calibrate.residual_maxima(synthetic, SETTLE), 2.0)
    cfg = load_observer(config)
    np.testing.assert_array_equal(cfg.threshold_m, m_thr)
    np.testing.assert_array_equal(cfg.threshold_tau, tau_thr)
    cur = load_observer(CONFIG_DIR / "observer.yaml").threshold_m[0]
    m, _ = expected_maxima()
    assert f"{cur / m[0]:.1f} x" in out                       # the current value's margin


def test_cli_errors_are_one_line(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello")
    assert cli.main(["calibrate-thresholds", "--bag", str(junk)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and err[1].startswith("freeflyer calibrate-thresholds: ") \
        and "MCAP" in err[1]                                   # err[0]: the progress line
    other = write_bag(tmp_path / "names.mcap", joint_names=[f"j{i}" for i in range(7)])
    assert cli.main(["calibrate-thresholds", "--bag", str(other)]) == 2
    assert "does not carry" in capsys.readouterr().err


def test_shipped_calibration_scenario_is_contact_free():
    from sim_bridge.schema import load_scenario
    cal = load_scenario(CONFIG_DIR / "scenarios" / "calibration_nominal.yaml")
    ref = load_scenario(CONFIG_DIR / "scenarios" / "collision_reaction.yaml")
    assert not cal.obstacles and not cal.forces
    assert cal.controller.initial_mode == ref.controller.initial_mode == "NOMINAL"
    a, b = cal.controller.manoeuvre, ref.controller.manoeuvre   # the same nominal manoeuvre
    np.testing.assert_array_equal(a.axis, b.axis)
    assert (a.distance, a.peak_speed, a.acceleration, a.start) == \
        (b.distance, b.peak_speed, b.acceleration, b.start)
    np.testing.assert_array_equal(cal.initial.joint_positions, ref.initial.joint_positions)
    assert cal.duration == ref.duration
