"""``freeflyer analyze`` (tools/analyze.py) on a synthetic bag of known content (no DDS).

The bag is written with ``msgs_py.bag.BagWriter`` from messages built here: three
contact episodes (two on link 5 separated by one contact-free tick, one on
link 6), an observer that detects 2 ticks after the first contact, isolates
one tick later with a known point and a force 10 % short, a WARN false alarm,
a CoM that moves at constant velocity after detection, an attitude and joint
angles given by closed-form functions, three mode changes and a /clock whose
publish times give a real-time factor of 0.25 (tick 0 re-sent as the plant
does at start-up). Every metric is checked against a value computed here
independently (scipy's trapezoid, scipy's Euler angles, the construction).
"""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import Log
from rclpy.serialization import serialize_message
from scipy.integrate import trapezoid
from scipy.spatial.transform import Rotation
from std_msgs.msg import String

from msgs_py import bag, convert
from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from tools import analyze, cli

TICK = 5_000_000                     # [ns]
DT = TICK * 1e-9
N = 600                              # ticks 0..599 (3 s)
JOINTS = [f"joint_{i}" for i in range(1, 8)]
WALL0 = 1_700_000_000 * 10**9        # [ns] wall clock of tick 0 (its last copy)
WALL_TICK = 20_000_000               # [ns] wall per tick: real-time factor 0.25
STARTUP = 500_000_000                # [ns] the first copy of tick 0 is this much earlier

EP_A = range(100, 200)               # link_5
EP_B = range(201, 211)               # link_5, after one contact-free tick (200)
EP_C = range(300, 310)               # link_6
DETECT = 102                         # first WARN tick
ISO_5 = range(103, 216)              # observer names link_5 (holds 5 ticks after B)
ISO_6 = range(303, 321)              # observer names link_6
WARN = set(range(102, 251)) | set(range(302, 331)) | {400, 401}   # 400, 401: false alarms
F_A = np.array([1.0, -3.0, 0.5])     # [N]
F_C = np.array([0.0, 2.0, 0.0])
P5 = np.array([0.01, 0.02, 0.095])   # [m] true point in link_5
P6 = np.array([0.0, 0.03, 0.05])
V_COM = np.array([0.01, -0.05, 0.002])   # [m/s] CoM velocity after detection
P_COM0 = np.array([0.02, 0.0, 0.079])
Q0 = Rotation.from_euler("xyz", [0.3, -0.2, 1.0])   # initial attitude (not identity)
Q_JOINT0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0])
AMP_JOINT = np.array([0.26, 0.01, 0.14, 0.0, 0.05, -0.02, 0.03])
MODES = ((0, "NOMINAL"), (103, "REACTION"), (450, "HOLD"))
K_M = 20.0                           # config/observer.yaml (transient 5/K_m = 50 ticks)


# ------------------------------------------------------------------ the run
def true_force(k: int) -> tuple[str, np.ndarray]:
    if k in EP_A:
        return "link_5", F_A * (1.0 + 0.5 * math.sin(0.1 * k))
    if k in EP_B:
        return "link_5", 0.5 * F_A
    if k in EP_C:
        return "link_6", F_C * (1.0 + 0.01 * (k - 300))
    return "none", np.zeros(3)


def point_error(k: int) -> np.ndarray:
    """Observer point minus true point on link_5: 2 cm in the transient, then 0..4 mm."""
    if k < 150:
        return np.array([0.02, 0.0, 0.0])
    return np.array([0.0, 0.001 * (k % 5), 0.0])


def observer(k: int) -> tuple[str, np.ndarray, np.ndarray]:
    """(isolated link, estimated force, estimated point)."""
    link, f = true_force(k)
    if k in ISO_5:
        f_hat = 0.9 * f if link != "none" else 0.9 * 0.5 * F_A
        return "link_5", f_hat, P5 + point_error(k)
    if k in ISO_6:
        return "link_6", (0.9 * f if link != "none" else 0.9 * F_C), P6 + [0.01, 0.0, 0.0]
    if k == DETECT:
        return "none", np.array([0.1, 0.2, 0.3]), np.zeros(3)
    return "none", np.zeros(3), np.zeros(3)


def euler_err(k: int) -> np.ndarray:
    """(roll, pitch, yaw) [rad] of R_0^T R(t_k)."""
    return np.array([0.01 * math.sin(0.02 * k), 0.02 * k / N, -0.005 * (k > DETECT)])


def com(k: int) -> np.ndarray:
    return P_COM0 + V_COM * max(0, k - DETECT) * DT


def joints(k: int) -> np.ndarray:
    return Q_JOINT0 + AMP_JOINT * math.sin(0.01 * max(0, k - 50))


def residuals(k: int) -> tuple[np.ndarray, np.ndarray]:
    m = np.array([0.05 * math.sin(0.3 * k), 0.02 * math.cos(0.1 * k), 0.01])
    tau = 0.01 * np.arange(1, 8) * math.sin(0.05 * k)
    return m, tau


def status(ns: int, warn: bool) -> DiagnosticArray:
    st = DiagnosticStatus(name="collision_observer", hardware_id="freeflyer",
                          level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK,
                          message="contact" if warn else "no contact",
                          values=[KeyValue(key="m_ext_c.x", value="0.6")] if warn else [])
    if warn and ns >= 110 * TICK:
        st.values.append(KeyValue(key="tau_ext_star.joint_3", value="0.7"))
    msg = DiagnosticArray(status=[st])
    msg.header.stamp = convert.stamp(ns)
    return msg


def tick_messages(k: int) -> dict[str, object]:
    ns = k * TICK
    link, f = true_force(k)
    iso, f_hat, p_hat = observer(k)
    m, tau = residuals(k)
    q_xyzw = (Q0 * Rotation.from_euler("xyz", euler_err(k))).as_quat()   # scipy: x, y, z, w
    true_point = P5 if link == "link_5" else P6 if link == "link_6" else np.zeros(3)
    return {
        T.CLOCK.name: convert.clock_msg(ns),
        T.TRUTH_CONTACT.name: convert.wrench_msg(ns, link, f),
        T.TRUTH_CONTACT_POINT.name: convert.point_msg(ns, link, true_point),
        T.TRUTH_COM.name: convert.point_msg(ns, "world", com(k)),
        T.TRUTH_BASE_ODOM.name: convert.odometry_msg(ns, np.zeros(3), q_xyzw, np.zeros(3),
                                                     np.zeros(3)),
        T.TRUTH_JOINT_STATES.name: convert.joint_state_msg(ns, JOINTS, joints(k), np.zeros(7),
                                                           np.zeros(7)),
        T.OBSERVER_STATUS.name: status(ns, k in WARN),
        T.OBSERVER_CONTACT.name: convert.wrench_msg(ns, iso, f_hat),
        T.OBSERVER_CONTACT_POINT.name: convert.point_msg(ns, iso, p_hat),
        T.OBSERVER_RESIDUAL_MOMENTUM.name: convert.vector_msg(ns, "base", m),
        T.OBSERVER_RESIDUAL_JOINTS.name: convert.joint_state_msg(ns, JOINTS, effort=tau),
    }


TOPICS = (T.CLOCK, T.TRUTH_CONTACT, T.TRUTH_CONTACT_POINT, T.TRUTH_COM, T.TRUTH_BASE_ODOM,
          T.TRUTH_JOINT_STATES, T.OBSERVER_STATUS, T.OBSERVER_CONTACT, T.OBSERVER_CONTACT_POINT,
          T.OBSERVER_RESIDUAL_MOMENTUM, T.OBSERVER_RESIDUAL_JOINTS, T.CONTROL_MODE)


def write_bag(path: Path, chunk_size: int = bag.DEFAULT_CHUNK_SIZE, scenario: str = "synthetic",
              ticks=None) -> Path:
    ticks = range(N) if ticks is None else ticks
    with bag.BagWriter(path, chunk_size=chunk_size) as w:
        ch = {t.name: w.add_topic(t.name, t.type_name, [t.qos]) for t in TOPICS}
        ch["/rosout"] = w.add_topic("/rosout", "rcl_interfaces/msg/Log")
        log = Log(name="plant", msg=f"scenario '{scenario}' (3 s), mode lockstep, 200 Hz ticks")
        w.write(ch["/rosout"], 0, serialize_message(log), WALL0 - STARTUP)
        modes = dict(MODES)
        for k in ticks:
            wall = WALL0 + k * WALL_TICK
            msgs = tick_messages(k)
            copies = 2 if k == 0 else 1                 # tick 0 re-sent at start-up
            for c in range(copies):
                pub = wall - STARTUP if copies == 2 and c == 0 else wall
                for topic, msg in msgs.items():
                    w.write(ch[topic], k * TICK, serialize_message(msg), pub)
            if k in modes:
                w.write(ch[T.CONTROL_MODE.name], k * TICK, serialize_message(String(data=modes[k])),
                        wall)
    return path


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> Path:
    return write_bag(tmp_path_factory.mktemp("analyze") / "synthetic")


@pytest.fixture(scope="module")
def result(synthetic, tmp_path_factory):
    return analyze.analyze(synthetic, tmp_path_factory.mktemp("out") / "a")


@pytest.fixture(scope="module")
def metrics(result) -> dict:
    return result.metrics


# ------------------------------------------------------------ expected values
def contact_ticks() -> list[int]:
    return [k for k in range(N) if true_force(k)[0] != "none"]


def force_norms() -> np.ndarray:
    return np.array([np.linalg.norm(true_force(k)[1]) for k in range(N)])


def t_of(k: int) -> float:
    return k * DT


# =================================================================== tests
def test_reads_the_scenario_and_deduplicates_tick_0(synthetic):
    run = analyze.load_run(synthetic)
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
    run = analyze.load_run(synthetic)
    assert len(analyze.episodes(run, merge_gap=0.0)) == 3
    assert len(analyze.episodes(run, merge_gap=DT)) == 2           # the one-tick gap at 200
    assert len(analyze.episodes(run, merge_gap=0.5 * DT)) == 3
    assert len(analyze.episodes(run, merge_gap=1.0)) == 1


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


def test_outputs_written(result):
    out = result.out
    m = json.loads((out / "metrics.json").read_text())
    assert m["contact"]["episodes"] == 3 and m["scenario"] == "synthetic"
    report = (out / "report.md").read_text()
    assert "synthetic" in report and "| peak contact force |" in report
    for name in analyze.FIGURES.values():
        png = out / name
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert 5_000 < png.stat().st_size < 300_000, name
        assert f"]({name})" in report
    thresholds = analyze.observer_params(CONFIG_DIR / "observer.yaml")
    assert m["observer_config"]["K_m_per_s"] == K_M == thresholds.K_m


def test_compare_overlays_a_second_run(synthetic, tmp_path):
    other = write_bag(tmp_path / "other", scenario="other_run", ticks=range(0, 250))
    res = analyze.analyze(synthetic, tmp_path / "cmp", compare=other)
    assert res.metrics["compare"]["scenario"] == "other_run"
    assert res.metrics["compare"]["contact"]["episodes"] == 2      # bag ends at tick 249
    assert (tmp_path / "cmp" / analyze.FIGURES["fig6"]).is_file()
    assert "Compared run" in res.report.read_text()


def test_cli_default_out_and_summary(synthetic, tmp_path, capsys):
    copy = tmp_path / "run"
    shutil.copytree(synthetic, copy)
    assert cli.main(["analyze", str(copy)]) == 0
    out, err = capsys.readouterr()
    assert (tmp_path / "run_analysis" / "metrics.json").is_file()
    assert "3 contact episode(s)" in out and "delay 10.0 ms" in out
    assert "[analyze] computing metrics" in err               # progress per stage


def test_truncated_bag_is_analysed_up_to_the_cut(tmp_path, capsys):
    full = write_bag(tmp_path / "full.mcap", chunk_size=4096)
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[:int(len(data) * 0.6)])
    code = cli.main(["analyze", str(cut), "--out", str(tmp_path / "cut_out")])
    out, err = capsys.readouterr()
    assert code == 1
    lines = [ln for ln in err.splitlines() if not ln.startswith("[analyze]")]
    assert len(lines) == 1 and lines[0].startswith("freeflyer analyze: ") and \
        "truncated" in lines[0], err
    assert "Traceback" not in err
    m = json.loads((tmp_path / "cut_out" / "metrics.json").read_text())
    assert m["bag_problems"] and 0 < m["timing"]["ticks"] < N
    assert "Bag problem" in (tmp_path / "cut_out" / "report.md").read_text()


@pytest.mark.parametrize("content", [b"not a bag at all\n", b""])
def test_non_mcap_file_gives_one_line_error(tmp_path, capsys, content):
    path = tmp_path / "junk.mcap"
    path.write_bytes(content)
    assert cli.main(["analyze", str(path), "--out", str(tmp_path / "o")]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("[analyze]")]
    assert len(err) == 1 and err[0].startswith("freeflyer analyze: ") and "MCAP" in err[0]


def test_missing_path_gives_one_line_error(tmp_path, capsys):
    assert cli.main(["analyze", str(tmp_path / "nope")]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("[analyze]")]
    assert err == [f"freeflyer analyze: {tmp_path / 'nope'}: no such file or directory"]


def test_bag_without_contact_or_observer(tmp_path):
    """Only /clock and truth without contact: metrics are null, no crash, fewer figures."""
    path = tmp_path / "quiet.mcap"
    with bag.BagWriter(path) as w:
        ch = w.add_topic(T.CLOCK.name, T.CLOCK.type_name)
        cc = w.add_topic(T.TRUTH_CONTACT.name, T.TRUTH_CONTACT.type_name)
        for k in range(50):
            w.write(ch, k * TICK, serialize_message(convert.clock_msg(k * TICK)), WALL0 + k)
            w.write(cc, k * TICK, serialize_message(convert.wrench_msg(k * TICK, "none",
                                                                       np.zeros(3))), WALL0 + k)
    res = analyze.analyze(path, tmp_path / "q")
    m = res.metrics
    assert m["contact"]["episodes"] == 0 and m["contact"]["impulse_Ns"] == 0.0
    assert m["detection"]["detection_s"] is None and m["com"]["displacement_m"] is None
    assert T.OBSERVER_STATUS.name in m["missing_topics"]
    assert set(res.figures) == {"fig6"}
    json.loads((tmp_path / "q" / "metrics.json").read_text())
