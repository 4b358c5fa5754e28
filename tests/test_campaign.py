"""``freeflyer campaign`` on Dask: a real scheduler and workers, a killed worker, a killed
campaign resumed, bad campaign files, and a kept bag's figures recomputed with rosbags.

The campaign is ``tests/campaigns/short.yaml`` (8 runs of 0.8 s). Its rows are a
function of the campaign file alone, so every campaign here must give the
reference's figures exactly (timing columns apart): on other workers, after a
worker died, after a resume.
"""
from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from graph_harness import wait_for
from sim_bridge.schema import load_robot
from tools.campaign.engine import RESULT_COLUMNS, CampaignOptions, run_campaign
from tools.campaign.spec import load_campaign, run_inputs
from tools.campaign.surface import RobotSurface, depth
from tools.cli import main as cli_main
from tools.loop import scenario_section

HERE = Path(__file__).parent
SHORT = HERE / "campaigns" / "short.yaml"
BIN = Path(sys.executable).parent
TIMING = ("setup_s", "wall_s", "analysis_s", "total_s")
START_TIMEOUT = 60.0     # [s] for the scheduler and workers to come up on a loaded machine


def figures(rows: dict[int, dict]) -> dict[int, dict]:
    """The rows without their timing columns."""
    return {run: {k: v for k, v in row.items() if k not in TIMING} for run, row in rows.items()}


def read_rows(out: Path) -> dict[int, dict]:
    return {(row := json.loads(p.read_text()))["run"]: row
            for p in sorted((out / "runs").glob("*.json"))}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def short_campaign(tmp_path: Path, old: str, new: str) -> Path:
    """tests/campaigns/short.yaml with one line changed, in ``tmp_path``."""
    text = SHORT.read_text()
    assert old in text
    path = tmp_path / "changed.yaml"
    path.write_text(text.replace(old, new).replace("../../config", str(HERE.parent / "config")))
    return path


# ------------------------------------------------------------------- inputs
def test_run_inputs_depend_on_the_seed_and_the_run_alone():
    c = load_campaign(SHORT)
    a, b = run_inputs(c, 5), run_inputs(c, 5)
    assert a.values == b.values and a.document == b.document
    assert run_inputs(c, 6).values != a.values
    assert run_inputs(c, 5).values["contact_body"] == "link_4"        # the cycle: 5 mod 4 = 1


@pytest.mark.parametrize("run", range(8))
def test_the_contact_is_on_the_outer_surface_and_pushes_in(run):
    """The drawn point lies on its body's shape (1e-12 m: one rotation and its inverse) and
    outside every other body; the force points into the body, within the tilt range."""
    c = load_campaign(SHORT)
    inp = run_inputs(c, run)
    force = inp.document["/**"]["ros__parameters"]["scenario"]["external_forces"][
        "campaign_contact"]
    body, p_b = force["link"], np.array(force["point"])
    robot = load_robot()
    q0 = inp.document["/**"]["ros__parameters"]["scenario"]["initial_state"]["joint_positions"]
    surface = RobotSurface.at_initial(robot, replace(c.scenario.initial,
                                                     joint_positions=np.array(q0)))
    assert abs(depth(robot.shapes[body], p_b)) < 1e-12
    assert not surface.buried(body, p_b, margin=1e-12)
    R, _ = surface.pose[body]
    f_b = R.T @ np.array(force["force"])
    assert np.linalg.norm(f_b) == pytest.approx(inp.values["magnitude_N"], rel=1e-12)
    # the outward normal at the point: the shape's depth decreases along it
    n = np.array([depth(robot.shapes[body], p_b - 1e-6 * e) - depth(robot.shapes[body],
                  p_b + 1e-6 * e) for e in np.eye(3)]) / 2e-6
    cos = -(f_b @ n) / (np.linalg.norm(f_b) * np.linalg.norm(n))
    assert cos >= np.cos(np.radians(20.0)) - 1e-6


def test_obstacle_offsets_stay_within_their_range():
    c = load_campaign(HERE.parent / "config" / "campaigns" / "reaction_dispersion.yaml")
    center = np.array([0.51, 0.22, 1.06])
    for run in range(6):
        v = run_inputs(c, run).values
        moved = np.array([v[f"obstacle_pole_{a}_m"] for a in "xyz"])
        assert np.all(np.abs(moved - center) <= 0.02 + 1e-12)
        assert v["reaction"] == (run % 2 == 0)


# --------------------------------------------------------------- bad files
BAD = {
    "magnitude: {uniform: [8.0, 12.0]}": ("magnitude: {uniform: [-8.0, 12.0]}",
                                          "campaign.dispersions.contact.magnitude.uniform: "
                                          "must be > 0, got -8"),
    "body: {cycle: [link_5, link_4, base, link_7]}": (
        "body: {cycle: [link_5, link_9]}",
        "campaign.dispersions.contact.body.cycle[1]: must be one of"),
    "noise_seed: true": ("noise_sed: true", "campaign.dispersions.noise_sed: unknown field "
                                            "(did you mean 'noise_seed'?)"),
    "start: {uniform: [0.3, 0.35]}": ("start: {uniform: [0.3, 0.9]}",
                                      "campaign.dispersions.contact.start.uniform: must be "
                                      "[lo, hi] with lo <= hi < 0.8"),
    "k_tau: {choice: [18.0, 20.0]}": ("k_tau: {normal: [18.0, 2.0]}",
                                      "campaign.dispersions.observer.k_tau: must hold exactly "
                                      "one of uniform, choice, cycle"),
}


@pytest.mark.parametrize("good", BAD)
def test_a_bad_campaign_file_names_file_and_field(good, tmp_path, capsys):
    bad, message = BAD[good]
    path = short_campaign(tmp_path, good, bad)
    assert cli_main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{path}: {message}" in err, err
    assert not (tmp_path / "out").exists()                # nothing started


# ------------------------------------------------------------------ cluster
@pytest.fixture(scope="module")
def cluster():
    """A ``dask scheduler`` and two ``dask worker`` processes on loopback, stopped after."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    common = ["--no-dashboard"]
    procs = [subprocess.Popen([BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), *common], stderr=subprocess.DEVNULL)]
    workers = [subprocess.Popen([BIN / "dask", "worker", address, "--nthreads", "1",
                                 "--no-nanny", "--host", "127.0.0.1", *common],
                                stderr=subprocess.DEVNULL) for _ in range(2)]
    procs += workers
    from distributed import Client
    try:
        with Client(address, timeout=START_TIMEOUT) as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT)
        yield address, workers
    finally:
        # the workers first, while the scheduler still answers their goodbye (stopped together,
        # a worker could wait for the gone scheduler until the 20 s below: seen under load)
        for group in (workers, procs[:1]):
            for p in group:
                p.terminate()
            for p in group:
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


@pytest.fixture(scope="module")
def reference(cluster, tmp_path_factory):
    """The short campaign on the real scheduler and its two workers, bags kept."""
    out = tmp_path_factory.mktemp("reference")
    code = run_campaign(CampaignOptions(SHORT, out, scheduler=cluster[0], keep_bags=True))
    return code, out, read_rows(out)


def test_a_campaign_on_a_real_scheduler_and_two_workers(reference):
    code, out, rows = reference
    assert code == 0
    assert sorted(rows) == list(range(8)) and all(r["status"] == "ok" for r in rows.values())
    with open(out / "runs.csv") as f:
        table = list(csv.DictReader(f))
    assert [int(r["run"]) for r in table] == list(range(8))
    assert set(RESULT_COLUMNS) | {"contact_body", "magnitude_N", "threshold_scale", "k_tau_per_s",
                                  "reaction", "noise_seed", "joint_offset_7_rad"} <= set(table[0])
    for row in rows.values():      # a 8-12 N push held 0.3 s is seen, on its body
        assert row["body"] == row["contact_body"] and row["detected"] and row["episodes"] == 1
    report = (out / "report.md").read_text()
    for name in ("isolation_error_per_body.png", "detection_delay.png", "right_body_rate.png",
                 "force_error_vs_magnitude.png", "reaction_on_off.png", "roc.png"):
        assert f"]({name})" in report and (out / name).stat().st_size > 0, name
    assert sorted(p.name for p in (out / "bags").iterdir()) == [f"{r:04d}" for r in range(8)]


def test_kept_bag_figures_recomputed_with_rosbags(reference):
    """Run 0's bag read with rosbags, its figures recomputed here from the definitions of
    tools/analysis/metrics.py, equal to the row (1e-9 relative: the sums run in another
    order; the rest is exact)."""
    from rosbags.highlevel import AnyReader
    _, out, rows = reference
    row = rows[0]
    topics: dict[str, list] = {}
    with AnyReader([out / "bags" / "0000"]) as reader:
        for conn, _, raw in reader.messages():
            topics.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    ns = lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec   # noqa: E731
    contact = topics["/truth/contact"]
    t = np.array([ns(m) for m in contact]) * 1e-9
    on = np.array([m.header.frame_id != "none" for m in contact])
    f = np.array([np.linalg.norm([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z])
                  for m in contact]) * on
    assert row["episodes"] == int(on[0]) + int(np.sum(on[1:] & ~on[:-1]))
    assert row["peak_force_N"] == pytest.approx(f.max(), rel=1e-12)
    assert row["impulse_Ns"] == pytest.approx(np.trapezoid(f, t), rel=1e-9)
    t_c = t[np.argmax(on)]
    def detection(m) -> bool:     # a WARN naming residual components (or none at all)
        st = m.status[0]
        keys = [kv.key for kv in st.values]
        return int(st.level) != 0 and (not keys or any(
            k.startswith(("m_ext_c.", "tau_ext_star.")) for k in keys))
    warn = [ns(m) * 1e-9 for m in topics["/observer/status"] if detection(m)]
    assert row["detected"] and row["detection_delay_s"] == pytest.approx(warn[0] - t_c, abs=1e-12)
    named = [m.header.frame_id for m in topics["/observer/contact_point"]
             if m.header.frame_id != "none"]
    assert row["isolated_body"] == max(set(named), key=named.count)
    k_m = row.get("k_m_per_s", 20.0)          # short.yaml keeps config/observer.yaml's K_m
    t_after, t_end = t_c + 5.0 / k_m - 1e-12, t[len(on) - 1 - np.argmax(on[::-1])]
    assert row["false_alarm"] == any(w < t_c or w > t_end + 5.0 / k_m + 1e-12 for w in warn)
    observed = {ns(m): m.header.frame_id for m in topics["/observer/contact_point"]}
    after = [m for m, tk, c in zip(contact, t, on) if c and tk >= t_after]
    right = [m for m in after if observed.get(ns(m)) == m.header.frame_id]
    assert row["right_body_fraction"] == pytest.approx(len(right) / len(after), rel=1e-12)
    truth = {ns(m): m for m in topics["/truth/contact_point"]}
    errors = [np.linalg.norm([m.point.x - truth[ns(m)].point.x, m.point.y - truth[ns(m)].point.y,
                              m.point.z - truth[ns(m)].point.z])
              for m in topics["/observer/contact_point"]
              if ns(m) * 1e-9 >= t_after and ns(m) in truth
              and m.header.frame_id == truth[ns(m)].header.frame_id != "none"]
    assert row["isolation_error_median_m"] == pytest.approx(np.median(errors), rel=1e-12)
    assert row["isolation_error_p95_m"] == pytest.approx(np.percentile(errors, 95), rel=1e-12)


def test_a_run_past_its_time_limit_fails_and_is_retried_once(cluster, tmp_path):
    path = short_campaign(tmp_path, "time_limit: 120.0", "time_limit: 0.01")
    out = tmp_path / "out"
    assert run_campaign(CampaignOptions(path, out, runs=2, scheduler=cluster[0])) == 1
    rows = read_rows(out)
    for run, row in rows.items():
        assert row["status"] == "failed" and row["attempts"] == 2
        assert row["error"].startswith(f"RunTimeLimit: run {run}: past its time limit of 0.01 s")
    with open(out / "runs.csv") as f:
        assert [r["status"] for r in csv.DictReader(f)] == ["failed", "failed"]
    assert "## Failed runs" in (out / "report.md").read_text()


def test_a_worker_killed_mid_campaign_loses_nothing(cluster, reference, tmp_path):
    """SIGKILL one of the two workers once the first result is in: Dask gives its runs to the
    other, every run is ok on its first attempt and equal to the reference."""
    address, workers = cluster
    out = tmp_path / "killed"
    proc = subprocess.Popen([BIN / "freeflyer", "campaign", str(SHORT), "--out", str(out),
                             "--scheduler", address], stderr=subprocess.PIPE, text=True)
    wait_for(lambda: len(list((out / "runs").glob("*.json"))) >= 1 if out.exists() else False,
             START_TIMEOUT, "the first result")
    workers[0].send_signal(signal.SIGKILL)
    assert len(list((out / "runs").glob("*.json"))) < 8          # killed while runs were left
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "[campaign] 8/8 runs done, 0 failed" in err           # the progress line
    rows = read_rows(out)
    assert all(r["status"] == "ok" and r["attempts"] == 1 for r in rows.values())
    assert figures(rows) == figures(reference[2])


def test_a_killed_campaign_resumes_with_the_same_results(reference, tmp_path):
    """The campaign on its LocalCluster, SIGKILLed with its workers (a machine stop) after two
    results; ``--resume`` runs only the rest, and every row equals the reference."""
    out = tmp_path / "resumed"
    cmd = [str(BIN / "freeflyer"), "campaign", str(SHORT), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stderr=subprocess.DEVNULL, start_new_session=True)
    wait_for(lambda: len(list((out / "runs").glob("*.json"))) >= 2 if out.exists() else False,
             START_TIMEOUT + 60, "two results")
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {p.name: p.read_text() for p in (out / "runs").glob("*.json")}
    assert len(before) < 8
    with open(out / "runs.csv") as f:                       # whole: written atomically
        assert len(list(csv.DictReader(f))) >= len(before) - 1
    done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{len(before)} done before" in done.stderr
    assert {p: (out / "runs" / p).read_text() for p in before} == before   # not rerun
    assert figures(read_rows(out)) == figures(reference[2])


@pytest.mark.parametrize("path", sorted((HERE.parent / "config" / "campaigns").glob("*.yaml")),
                         ids=lambda p: p.stem)
def test_every_shipped_campaign_file_loads_and_builds_its_first_runs(path):
    c = load_campaign(path)
    for run in range(min(c.runs, 8)):
        doc = run_inputs(c, run).document          # draws and builds, or raises ConfigError
        assert scenario_section(doc)["duration"] == (c.duration or c.scenario.duration)


def test_the_manoeuvre_sweep_pushes_while_the_arm_moves_with_the_reaction_off():
    c = load_campaign(HERE.parent / "config" / "campaigns" / "isolation_sweep_manoeuvre.yaml")
    m = c.scenario.controller.manoeuvre
    for run in range(16):
        v = run_inputs(c, run).values
        assert v["reaction"] is False
        assert m.start < v["contact_start_s"] < c.duration
