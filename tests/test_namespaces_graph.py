"""Two robots in one ROS domain: ``freeflyer launch`` twice at once, the second with
``--namespace /robot2``; each bag holds its own robot's data only. The first run's scene
rate is changed by ``-p``, so its bag shows that the override reached the node (in the
simulator's container), and its log shows the progress line."""
from __future__ import annotations

import re
import subprocess
import sys
from collections import Counter

import pytest

from msgs_py import bag
from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from tools.analysis.load import load_run

pytestmark = pytest.mark.graph

SCENARIO = CONFIG_DIR / "scenarios" / "collision_reaction.yaml"
DURATION = 1.0                # [s] simulated
SCENE_TICK_NS = 20_000_000    # -p scene:scene.rate:=50 (config/scene.yaml: 25 Hz, 40 ms)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("two_robots")
    common = ["--set", f"scenario.duration={DURATION}"]
    argv = {"first": ["--bag", str(tmp / "first"), "-p", "scene:scene.rate:=50"],
            "second": ["--bag", str(tmp / "second"), "--namespace", "/robot2",
                       "--set", "scenario.seed=3"]}
    procs = {k: subprocess.Popen([sys.executable, "-m", "tools.cli", "launch", str(SCENARIO)]
                                 + common + a, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 text=True) for k, a in argv.items()}
    out = {k: p.communicate(timeout=240)[0] for k, p in procs.items()}
    return {k: {"code": procs[k].returncode, "log": out[k], "bag": tmp / k} for k in argv}


def test_both_runs_complete(runs):
    for run in runs.values():
        assert run["code"] == 0, run["log"][-3000:]


def test_each_bag_holds_its_own_robots_topics_only(runs):
    first = {t.name for t in bag.read_info(runs["first"]["bag"]).topics}
    second = {t.name for t in bag.read_info(runs["second"]["bag"]).topics}
    assert {t.name for t in T.CATALOG.values()} <= first
    assert {t.resolved("/robot2") for t in T.CATALOG.values()} <= second
    assert not any(n.startswith("/robot2/") for n in first)
    assert not second & {t.name for t in T.CATALOG.values()}
    assert bag.bag_namespace(runs["second"]["bag"], T.CATALOG) == "/robot2"


def test_no_tick_comes_twice_in_either_bag(runs):
    """A node that heard both robots would answer each tick twice (the plant re-sends only
    tick 0 before the graph answers it)."""
    for run, ns in ((runs["first"], "/"), (runs["second"], "/robot2")):
        for topic in (T.ACTUATORS_JOINT_TORQUES, T.OBSERVER_STATUS, T.SENSORS_IMU):
            stamps = Counter(m.log_time for m in bag.iter_raw(run["bag"], [topic.name],
                                                              namespace=ns))
            assert stamps and max(c for t, c in stamps.items() if t > 0) == 1, topic.name


def test_the_p_override_changed_the_first_robots_scene_rate_only(runs):
    def stamps(run, ns):
        return {m.log_time for m in bag.iter_raw(run["bag"], [T.SCENE_MARKERS.name],
                                                 namespace=ns)}
    first, second = stamps(runs["first"], "/"), stamps(runs["second"], "/robot2")
    assert all(t % SCENE_TICK_NS == 0 for t in first)
    assert any(t % (2 * SCENE_TICK_NS) for t in first)           # 50 Hz: every 20 ms
    assert second and not any(t % (2 * SCENE_TICK_NS) for t in second)   # 25 Hz


def test_the_second_robots_bag_is_analysed_under_the_catalogs_names(runs):
    run = load_run(runs["second"]["bag"])
    assert run.scenario == "collision_reaction" and not run.missing
    assert run.clock.ns[-1] == int(DURATION * 1e9)


def test_the_launcher_shows_progress_and_the_recorders_topics_in_one_line(runs):
    log = runs["first"]["log"]
    assert "[launch] overrides: --set scenario.duration=1.0, -p scene:scene.rate:=50" in log
    assert [line for line in log.splitlines()
            if line.startswith("[launch] t ") and f"/ {DURATION:.2f} s" in line]
    assert "recording 1 topic: reliable/volatile truth/contact" in log        # the gate
    summaries = re.findall(r"\]: recording \d+ topics?", log)
    assert len(summaries) == 2, summaries            # the catalog (with discovery), the gate
    assert "robot2.recorder]: recording" in runs["second"]["log"]
