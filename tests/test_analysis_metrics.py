"""tools/analysis/load.py and metrics.py on the synthetic bag of tests/analysis_bag.py (no DDS).

Every metric is checked, in its ``metrics.json`` form (``Metrics.as_dict``), against
a value computed from the construction.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from scipy.integrate import trapezoid
from scipy.spatial.transform import Rotation

from analysis_bag import (DETECT, DT, EP_A, EP_B, EP_C, ISO_5, ISO_6, MODES, STARTUP, TICK,
                          V_COM, WALL_TICK, WARN, N, contact_ticks, euler_err, force_norms,
                          joints, observer, point_error, residuals, t_of, thruster_part,
                          true_force, write_bag)
from msgs_py import bag, convert
from msgs_py import topics as T
from sim_bridge.schema import JOINT_NAMES
from tools.analysis import load, thrusters
from tools.analysis import metrics as M


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp("analysis") / "synthetic")


@pytest.fixture(scope="module")
def run(synthetic) -> load.Run:
    return load.load_run(synthetic)


@pytest.fixture(scope="module")
def computed(run) -> M.Metrics:
    return M.compute_metrics(run, load.observer_params(), load.thruster_geometry())


@pytest.fixture(scope="module")
def metrics(computed) -> dict:
    return computed.as_dict()


def test_reads_the_scenario_and_deduplicates_tick_0(synthetic):
    run = load.load_run(synthetic)
    assert run.scenario == "synthetic"
    assert len(run.clock) == len(run.contact) == len(run.status.ns) == N
    assert run.tick_ns == TICK
    assert [m for _, m in run.modes] == [m for _, m in MODES]


def test_contact_episodes_peak_and_impulse(metrics):
    c = metrics["contact"]
    fn = force_norms()
    t = np.arange(N) * DT
    assert c["episodes"] == 3
    assert c["contact_ticks"] == len(contact_ticks()) == 120
    assert c["peak_force_N"] == pytest.approx(fn.max(), rel=1e-12)
    assert c["peak_time_s"] == pytest.approx(t_of(int(np.argmax(fn))))
    assert c["impulse_Ns"] == pytest.approx(trapezoid(fn, t), rel=1e-12)
    assert c["first_contact_s"] == pytest.approx(t_of(100))
    assert c["links"] == {"link_5": 110, "link_6": 10}
    eps = c["episode_list"]
    assert [e["start_s"] for e in eps] == pytest.approx([t_of(r[0]) for r in (EP_A, EP_B, EP_C)])
    assert [e["end_s"] for e in eps] == pytest.approx([t_of(r[-1]) for r in (EP_A, EP_B, EP_C)])
    assert [e["duration_s"] for e in eps] == pytest.approx(
        [len(r) * DT for r in (EP_A, EP_B, EP_C)])
    assert sum(e["impulse_Ns"] for e in eps) == pytest.approx(c["impulse_Ns"], rel=1e-12)
    # episode C alone: its ticks and the zero ticks either side
    assert eps[2]["impulse_Ns"] == pytest.approx(trapezoid(fn[299:311], t[299:311]), rel=1e-12)
    assert [e["links"] for e in eps] == [["link_5"], ["link_5"], ["link_6"]]


def test_merge_gap_joins_episodes_separated_by_one_tick(synthetic):
    run = load.load_run(synthetic)
    assert len(M.episodes(run, merge_gap=0.0)) == 3
    assert len(M.episodes(run, merge_gap=DT)) == 2           # the one-tick gap at 200
    assert len(M.episodes(run, merge_gap=0.5 * DT)) == 3
    assert len(M.episodes(run, merge_gap=1.0)) == 1


def test_detection_delay_and_false_alarms(metrics):
    d = metrics["detection"]
    assert d["detection_s"] == pytest.approx(t_of(DETECT))
    assert d["delay_s"] == pytest.approx((DETECT - 100) * DT)
    assert d["false_alarm"] is False
    assert d["warn_ticks"] == len(WARN)
    assert d["false_alarm_ticks"] == 2                 # ticks 400 and 401
    assert d["components_at_detection"] == ["m_ext_c.x"]
    assert d["components_during_run"] == ["m_ext_c.x", "tau_ext_star.joint_3"]


def test_isolation_point_and_force_errors(metrics):
    iso = metrics["isolation"]
    assert iso["isolated_links"] == {"link_5": len(ISO_5), "link_6": len(ISO_6)}
    assert iso["first_isolation_s"] == pytest.approx(t_of(103))
    assert iso["first_isolated_link"] == "link_5"
    matched = [k for k in contact_ticks() if k in ISO_5 or k in ISO_6]
    assert iso["correct_link_ticks"] == len(matched)
    # after the transient: episode start + 5/K_m = 50 ticks (A: >= 150; B, C: never)
    after = [k for k in matched if k in EP_A and k >= 150]
    errs = [np.linalg.norm(point_error(k)) for k in after]
    assert iso["point_error_m"]["samples"] == len(after)
    assert iso["point_error_m"]["max"] == pytest.approx(max(errs))
    assert iso["point_error_m"]["mean"] == pytest.approx(np.mean(errs))
    assert iso["point_error_m"]["median"] == pytest.approx(np.median(errs))
    assert iso["point_error_m"]["p95"] == pytest.approx(np.percentile(errs, 95))
    # contact ticks after the transient: A's 150..199 only (B and C are shorter than it),
    # all named link_5 by the observer
    assert iso["contact_ticks_after_transient"] == len([k for k in EP_A if k >= 150])
    assert iso["correct_link_ticks_after_transient"] == len(after)
    all_errs = [np.linalg.norm(point_error(k)) if k in ISO_5 else 0.01 for k in matched]
    assert iso["point_error_m_all_matched"]["max"] == pytest.approx(max(all_errs))
    assert iso["point_error_m_all_matched"]["mean"] == pytest.approx(np.mean(all_errs))
    assert iso["force_error_rel"]["max"] == pytest.approx(0.1)
    assert iso["force_error_rel"]["mean"] == pytest.approx(0.1)
    assert iso["force_error_rel_all_matched"]["samples"] == len(matched)
    # vs the episode's mean true point: observer ticks naming the link in [start, end + 50]
    ep = [np.linalg.norm(point_error(k)) for k in ISO_5 if 100 <= k <= 249]      # A
    ep += [np.linalg.norm(point_error(k)) for k in ISO_5 if 201 <= k <= 260]     # B
    ep += [0.01 for k in ISO_6 if 300 <= k <= 359]                              # C
    assert iso["point_error_m_vs_episode_mean"]["samples"] == len(ep)
    assert iso["point_error_m_vs_episode_mean"]["max"] == pytest.approx(max(ep))
    assert iso["point_error_m_vs_episode_mean"]["mean"] == pytest.approx(np.mean(ep))


def test_com_displacement_and_its_angle_to_the_estimated_force(metrics):
    c = metrics["com"]
    d = V_COM * (N - 1 - DETECT) * DT
    assert c["reference"] == "detection"
    assert c["reference_s"] == pytest.approx(t_of(DETECT))
    assert c["displacement_m"] == pytest.approx(d.tolist(), abs=1e-12)
    assert c["displacement_norm_m"] == pytest.approx(np.linalg.norm(d))
    assert c["max_excursion_m"] == pytest.approx(np.linalg.norm(d))

    def angle(a, b):
        return math.degrees(math.acos(a @ b / np.linalg.norm(a) / np.linalg.norm(b)))

    f_iso = observer(103)[1]                       # first tick naming a link after detection
    assert c["estimated_force_s"] == pytest.approx(t_of(103))
    assert c["angle_to_estimated_force_deg"] == pytest.approx(angle(d, f_iso))
    assert c["angle_to_detection_tick_force_deg"] == pytest.approx(angle(d, observer(DETECT)[1]))
    assert c["angle_to_true_force_deg"] == pytest.approx(angle(d, true_force(100)[1]))


def test_attitude_error_as_euler_angles(metrics):
    a = metrics["attitude"]
    e = np.array([euler_err(k) for k in range(N)])
    assert a["max_abs_rpy_rad"] == pytest.approx(np.abs(e).max(axis=0).tolist(), abs=1e-9)
    assert a["max_abs_rpy_deg"] == pytest.approx(np.degrees(np.abs(e).max(axis=0)).tolist(),
                                                 abs=1e-7)
    angles = [Rotation.from_euler("xyz", x).magnitude() for x in e]
    assert a["max_angle_rad"] == pytest.approx(max(angles), abs=1e-9)
    assert a["max_abs_rpy_after_reference_rad"] == pytest.approx(
        np.abs(e[DETECT:]).max(axis=0).tolist(), abs=1e-9)


def test_joint_excursions_from_detection(metrics):
    j = metrics["joints"]
    q = np.array([joints(k) for k in range(N)])
    dq = q[DETECT:] - q[DETECT]
    assert j["reference_s"] == pytest.approx(t_of(DETECT))
    assert j["max_excursion_rad"] == pytest.approx(np.abs(dq).max(axis=0).tolist(), abs=1e-12)
    assert j["final_change_rad"] == pytest.approx(dq[-1].tolist(), abs=1e-12)


def test_modes_and_real_time_factor(metrics):
    assert [m["mode"] for m in metrics["modes"]] == [m for _, m in MODES]
    assert [m["time_s"] for m in metrics["modes"]] == pytest.approx([t_of(k) for k, _ in MODES])
    tm = metrics["timing"]
    assert tm["sim_span_s"] == pytest.approx((N - 1) * DT)
    assert tm["wall_s"] == pytest.approx((N - 1) * WALL_TICK * 1e-9)
    assert tm["wall_with_startup_s"] == pytest.approx(((N - 1) * WALL_TICK + STARTUP) * 1e-9)
    assert tm["real_time_factor"] == pytest.approx(TICK / WALL_TICK)


def _contact_free_ticks() -> list[int]:
    """Ticks outside every [episode start, episode end + 5/K_m] (50 ticks)."""
    return [k for k in range(N) if not any(r[0] <= k <= r[-1] + 50 for r in (EP_A, EP_B, EP_C))]


def test_thrusters_part_of_the_residual_follows_its_definition(run):
    """tools/analysis/thrusters.py against the docstring's recursion written out from the
    construction (scipy rotations, the wrench map from config/actuators.yaml): equal to
    1e-12 N m, the rounding of two rotation implementations."""
    part = thrusters.thruster_residual(run, load.observer_params(), load.thruster_geometry())
    f_thr, r, f_b = thruster_part()
    assert part.ns.tolist() == [k * TICK for k in range(N)]
    np.testing.assert_allclose(part.f_thr, f_thr, rtol=0, atol=1e-12)
    np.testing.assert_allclose(part.f_b, f_b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(part.thrusters, r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(part.residual, [residuals(k)[0] for k in range(N)], rtol=0,
                               atol=1e-12)
    assert np.abs(r).max() > 0.1                       # the construction's thrust matters


def test_thruster_residual_rms_over_the_contact_free_ticks(metrics):
    free = _contact_free_ticks()
    m = np.array([residuals(k)[0] for k in free])
    rest = m - thruster_part()[1][free]
    tr = metrics["thruster_residual"]
    assert tr["ticks"] == len(free) == 379
    assert tr["rms_residual_Nm"] == pytest.approx(np.sqrt(np.mean(m ** 2, axis=0)).tolist())
    assert tr["rms_without_thruster_part_Nm"] == pytest.approx(
        np.sqrt(np.mean(rest ** 2, axis=0)).tolist())


def _same_runs(a: load.Run, b: load.Run) -> None:
    """Every series of two runs equal: stamps, values (bit for bit, NaN where NaN), frames,
    publish times; and the status, modes and scenario."""
    for name, x in vars(a).items():
        y = getattr(b, name)
        if isinstance(x, load.Series):
            np.testing.assert_array_equal(x.ns, y.ns, err_msg=name)
            np.testing.assert_array_equal(x.v, y.v, err_msg=name)
            assert (x.frames is None) == (y.frames is None) and (
                x.frames is None or list(x.frames) == list(y.frames)), name
            np.testing.assert_array_equal(x.pub_ns, y.pub_ns, err_msg=name)
        elif name != "bag":
            assert repr(x) == repr(y), name


def test_the_series_read_from_bytes_are_the_messages_series(synthetic):
    """load_run parses the series topics' bytes with their codecs (msgs_py/codecs.py): the
    same run as from the deserialized ROS messages (run_from_messages)."""
    _same_runs(load.load_run(synthetic), load.run_from_messages(
        synthetic, bag.iter_messages(synthetic, load.ANALYSIS_TOPICS)))


def test_a_joint_state_the_codec_refuses_is_read_from_its_message(tmp_path):
    """Joint names in another order, one missing: the codec refuses the bytes, the message
    gives each known joint's value and NaN for the missing one, as before."""
    path = tmp_path / "renamed.mcap"
    names = list(reversed(JOINT_NAMES[1:]))           # joint_1 missing, the rest reversed
    with bag.BagWriter(path) as w:
        clock = w.add_topic(T.CLOCK.name, T.CLOCK.type_name)
        js = w.add_topic(T.TRUTH_JOINT_STATES.name, T.TRUTH_JOINT_STATES.type_name)
        for k in range(3):
            w.write(clock, k * TICK, serialize_message(convert.clock_msg(k * TICK)), k)
            w.write(js, k * TICK, serialize_message(convert.joint_state_msg(
                k * TICK, names, [float(j) for j in range(len(names))], [], [])), k)
    run = load.load_run(path)
    _same_runs(run, load.run_from_messages(path, bag.iter_messages(path, load.ANALYSIS_TOPICS)))
    assert math.isnan(run.joints.v[0, 0])
    np.testing.assert_array_equal(run.joints.v[0, 1:], np.arange(len(names))[::-1])


def test_no_thruster_topics_no_thruster_part(tmp_path):
    path = tmp_path / "clock_only.mcap"
    with bag.BagWriter(path) as w:
        ch = w.add_topic(T.CLOCK.name, T.CLOCK.type_name)
        for k in range(10):
            w.write(ch, k * TICK, serialize_message(convert.clock_msg(k * TICK)), k)
    run = load.load_run(path)
    assert thrusters.thruster_residual(run, load.observer_params(),
                                       load.thruster_geometry()) is None
    m = M.compute_metrics(run, load.observer_params(), load.thruster_geometry()).as_dict()
    assert m["thruster_residual"] == {"ticks": 0, "rms_residual_Nm": None,
                                      "rms_without_thruster_part_Nm": None}


#: The keys of metrics.json, section by section: users' scripts read them.
JSON_KEYS = {
    "": ["bag", "scenario", "bag_problems", "missing_topics", "coverage", "observer_config",
         "contact", "detection", "isolation", "com", "attitude", "joints", "modes", "timing",
         "thruster_residual", "figures"],
    "observer_config": ["source", "K_m_per_s", "threshold_m_ext_c_Nm",
                        "threshold_tau_ext_star_Nm"],
    "contact": ["merge_gap_s", "tick_s", "episodes", "contact_ticks", "peak_force_N",
                "peak_time_s", "peak_link", "impulse_Ns", "first_contact_s",
                "first_contact_link", "links", "episode_list"],
    "detection": ["detection_s", "first_contact_s", "delay_s", "false_alarm",
                  "components_at_detection", "components_during_run", "message_at_detection",
                  "warn_ticks", "false_alarm_ticks", "decay_window_s"],
    "isolation": ["isolated_links", "first_isolation_s", "first_isolated_link", "true_links",
                  "contact_ticks", "correct_link_ticks", "transient_s",
                  "contact_ticks_after_transient", "correct_link_ticks_after_transient",
                  "buried_contact_ticks",
                  "point_error_m",
                  "force_error_rel", "point_error_m_all_matched", "force_error_rel_all_matched",
                  "point_error_m_vs_episode_mean"],
    "com": ["reference", "reference_s", "displacement_m", "displacement_norm_m",
            "max_excursion_m", "estimated_force_N", "estimated_force_s",
            "angle_to_estimated_force_deg", "detection_tick_force_N",
            "angle_to_detection_tick_force_deg", "true_force_at_first_contact_N",
            "angle_to_true_force_deg"],
    "attitude": ["initial_sample_s", "max_abs_rpy_rad", "max_abs_rpy_deg", "max_angle_rad",
                 "max_angle_deg", "max_abs_rpy_after_reference_rad"],
    "joints": ["reference", "reference_s", "max_excursion_rad", "final_change_rad",
               "q_at_reference_rad"],
    "timing": ["sim_span_s", "wall_s", "wall_with_startup_s", "real_time_factor", "ticks"],
    "thruster_residual": ["ticks", "rms_residual_Nm", "rms_without_thruster_part_Nm"],
}


def test_metrics_json_keeps_its_keys(metrics, computed):
    for section, keys in JSON_KEYS.items():
        assert list(metrics[section] if section else metrics) == keys, section
    assert list(metrics["contact"]["episode_list"][0]) == ["start_s", "end_s", "duration_s",
                                                          "peak_force_N", "impulse_Ns", "links"]
    assert list(metrics["isolation"]["point_error_m"]) == ["max", "mean", "median", "p95",
                                                           "samples"]
    assert list(metrics["modes"][0]) == ["time_s", "mode"]
    assert list(next(iter(metrics["coverage"].values()))) == ["first_s", "last_s", "samples"]
    assert "compare" not in metrics                           # only with --compare
    assert json.loads(computed.to_json()) == metrics


def test_a_contact_point_inside_another_body_is_a_buried_tick():
    """At the scenario's initial pose: link 5's frame origin (joint 5) lies 6 cm inside link
    4's capsule (radius 0.06 m, ending at joint 5), a point on link 5's side does not. The
    first is a buried contact tick, left out of the counts; the second is not."""
    from types import SimpleNamespace
    from sim_bridge.schema import load_scenario
    from sim_bridge.config import CONFIG_DIR
    ini = load_scenario(CONFIG_DIR / "scenarios" / "observer_validation.yaml").initial
    ns = np.array([0, TICK], dtype=np.int64)
    links = np.array(["link_5", "link_5"])
    run = SimpleNamespace(
        contact=load.Series(ns, np.array([[1.0, 0, 0], [1.0, 0, 0]]), links),
        contact_point=load.Series(ns, np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.095]]), links),
        joints=load.Series(ns, np.tile(ini.joint_positions, (2, 1))),
        base_p=load.Series(ns, np.tile(ini.base_position, (2, 1))),
        base_q=load.Series(ns, np.tile(ini.base_orientation, (2, 1))))
    assert M.buried_contact(run).tolist() == [True, False]
