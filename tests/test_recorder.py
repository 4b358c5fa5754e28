"""The recorder node through DDS: the plant alone, recorded; SIGINT and SIGKILL (short).

One real-time run of the plant (open loop, 6 s) is recorded by two recorders:
one stopped with SIGINT after the run (a rosbag2 directory), one killed with
SIGKILL mid-run (a single file, 0.25 s chunks). DDS discovery of the plant
takes 1.5 to 3 s on this machine, so the first ticks are not recorded;
every tick from MATCHED after the first recorded one must be.
"""
from __future__ import annotations

import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from graph_harness import BIN, finish, node_process, wait_for
from msgs_py import bag
from msgs_py import topics as T
from msgs_py.convert import stamp_ns
from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import JOINT_NAMES
from tools.bag import recover

pytestmark = pytest.mark.graph
DURATION = 6.0                     # [s] simulated, in real time
TICK = 5_000_000                   # [ns]
#: The plant's tick topics (not /robot_description, published once, transient local).
PLANT_TOPICS = [t for t in T.CATALOG.values()        # every tick topic of a run without a grasp
                if t.producer == "plant" and t.rate_hz and not t.only_with]
#: [ns] A volatile reader is matched on both sides of DDS at instants it cannot observe: the
#: first sample can arrive before the plant's writer has matched the recorder, and the writer
#: sends nothing to it until then (seen once in ~15 runs: a 35 ms hole after the first
#: sample). Ticks are asserted complete from this long after the first recorded one. (With
#: ``freeflyer launch`` the plant re-sends tick 0 until a writer of its matches the recorder.)
MATCHED = 200_000_000


def start_recorder(bag_path: Path, log: Path, *ros_args: str) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "freeflyer-recorder"), "--ros-args", "-p",
                             f"recorder.bag:={bag_path}", *ros_args],
                            stdout=log.open("w"), stderr=subprocess.STDOUT)


def chunks_written(path: Path) -> int:
    try:
        return bag.read_info(path).chunk_count
    except bag.BagError:
        return 0


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("recorder")
    params = yaml.safe_load((CONFIG_DIR / "scenarios" / "plant_free_drift.yaml").read_text())
    params["/**"]["ros__parameters"]["scenario"]["duration"] = DURATION
    scenario = tmp / "plant_free_drift_6s.yaml"
    scenario.write_text(yaml.safe_dump(params))
    full, killed = tmp / "full", tmp / "killed.mcap"
    logs = {"full": tmp / "full.log", "killed": tmp / "killed.log"}
    # The full bag as `freeflyer launch` records: subscribed to the catalog before the plant
    # starts. The killed one discovers topics by polling the graph.
    rec_full = start_recorder(full, logs["full"], "-p", "recorder.catalog:=true")
    # The killed bag holds the plant's data topics only (not its 1 Hz /diagnostics report).
    rec_killed = start_recorder(killed, logs["killed"], "-r", "__node:=recorder_killed",
                                "-p", "recorder.chunk_period:=0.25",
                                "-p", "recorder.exclude:=['/rosout', '/parameter_events', "
                                "'/diagnostics']")
    plant = None
    try:
        wait_for(lambda: all("recording to" in p.read_text() for p in logs.values()), 20.0,
                 "the recorders to start")
        plant = node_process("plant", scenario, "-p", "plant.mode:=realtime")
        # 60 s: the plant's start-up alone (imports, the model) took over 20 s on a host
        # running four graphs; the chunks themselves come 0.25 s of simulated time apart.
        wait_for(lambda: chunks_written(killed) >= 3, 60.0, "three chunks of the killed bag")
        rec_killed.send_signal(signal.SIGKILL)
        plant_code, plant_out = finish(plant, timeout=30.0)
        rec_full.send_signal(signal.SIGINT)
        rec_full.wait(timeout=20.0)
        rec_killed.wait(timeout=5.0)
    finally:
        for p in (plant, rec_full, rec_killed):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    return {"full": full, "killed": killed, "plant_code": plant_code, "plant_out": plant_out,
            "full_code": rec_full.returncode, "killed_code": rec_killed.returncode,
            "full_log": logs["full"].read_text(), "tmp": tmp}


def stamps_by_topic(path: Path) -> dict[str, list[tuple[int, int]]]:
    """topic -> [(log time, own stamp)] for the plant's topics."""
    out: dict[str, list[tuple[int, int]]] = {t.name: [] for t in PLANT_TOPICS}
    for m in bag.iter_messages(path, out):
        own = stamp_ns(m.msg.clock) if m.topic == T.CLOCK.name else stamp_ns(m.msg.header.stamp)
        out[m.topic].append((m.log_time, own))
    return out


def assert_contiguous(ticks: list[tuple[int, int]], topic: str) -> None:
    """Log time = the message's stamp, one message per 5 ms tick, no hole.

    /clock is best effort (ROS's clock QoS, ICD): DDS does not re-send a lost sample, and on
    a loaded machine a few are lost before they reach the recorder. For it: every recorded
    message on its own tick, in order, none twice; the holes are printed.
    """
    assert all(log == own for log, own in ticks), topic
    stamps = [own for _, own in ticks if own >= ticks[0][1] + MATCHED]
    grid = list(range(stamps[0], stamps[-1] + TICK, TICK))
    if topic == T.CLOCK.name:
        assert stamps == sorted(set(stamps)) and set(stamps) <= set(grid), topic
        print(f"{topic}: {len(grid) - len(stamps)} of {len(grid)} ticks lost (best effort)")
    else:
        assert stamps == grid, topic


def test_every_plant_topic_is_recorded_with_sensible_counts_and_values(run):
    assert run["plant_code"] == 0, run["plant_out"]
    info = bag.read_info(run["full"])
    assert info.problem is None
    counts = {t.name: t.count for t in info.topics}
    assert set(counts) >= {t.name for t in PLANT_TOPICS}
    assert counts[T.ROBOT_DESCRIPTION.name] == 1      # latched: subscribed before or after
    n_ticks = round(DURATION * T.TICK_RATE) + 1
    plant_counts = [counts[t.name] for t in PLANT_TOPICS if t is not T.CLOCK]
    # At least the last second of the run (DDS matching permitting), at most every tick;
    # all subscriptions existed before the plant, so their counts agree (but best-effort
    # /clock's: assert_contiguous).
    assert T.TICK_RATE <= min(plant_counts) and max(plant_counts) <= n_ticks
    assert max(plant_counts) - min(plant_counts) <= 10
    assert info.end_ns == round(DURATION * 1e9)
    for topic, ticks in stamps_by_topic(run["full"]).items():
        assert_contiguous(ticks, topic)
        assert ticks[-1][1] == round(DURATION * 1e9), topic
    # Values decode to what the plant publishes.
    last = {m.topic: m.msg for m in bag.iter_messages(run["full"], counts)}
    q = last[T.TRUTH_BASE_ODOM.name].pose.pose.orientation
    assert np.isclose(np.linalg.norm([q.x, q.y, q.z, q.w]), 1.0)
    assert last[T.TRUTH_BASE_ODOM.name].header.frame_id == "world"
    js = last[T.TRUTH_JOINT_STATES.name]
    assert list(js.name) == list(JOINT_NAMES) and np.all(np.isfinite(js.position))
    assert len(last[T.TRUTH_THRUSTERS.name].name) == 12
    assert len(last[T.TRUTH_VSCMG.name].name) == 8
    assert last[T.TRUTH_CONTACT.name].header.frame_id in ("none", "base") or \
        last[T.TRUTH_CONTACT.name].header.frame_id.startswith("link_")


def test_the_recorder_reports_its_health_on_diagnostics_and_records_it(run):
    """A report at the first simulation time the recorder sees and in every simulated second
    after it (within 0.25 s: it reports between its 10 ms drains, and this VM stalls a thread
    for up to 0.1 s, bench/wakeup.py), counters that grow
    (the killed recorder reports as ``recorder_killed``: its node is renamed)."""
    msgs = [m.msg for m in bag.iter_messages(run["full"], [T.DIAGNOSTICS.name]) if m.msg.status]
    statuses = [msg.status[0] for msg in msgs]
    reports = [st for st in statuses if st.name == "recorder"]
    assert any(st.name == "recorder_killed" for st in statuses)
    at = sorted(stamp_ns(msg.header.stamp) for msg in msgs if msg.status[0].name == "recorder")
    ticks = [own for _, own in stamps_by_topic(run["full"])[T.TRUTH_BASE_ODOM.name]]
    seconds = range(ticks[0] // 10**9 + 1, ticks[-1] // 10**9)   # whole seconds inside the run
    assert at[0] <= ticks[0] + 250_000_000 and len(seconds) >= 2
    assert all(any(s * 10**9 <= t < s * 10**9 + 250_000_000 for t in at) for s in seconds), at
    # (reports at one simulation time share a log time: their order in the bag is arbitrary)
    values = sorted(({kv.key: kv.value for kv in st.values} for st in reports),
                    key=lambda v: int(v["messages_taken"]))
    taken = [int(v["messages_taken"]) for v in values]
    written = [int(v["messages_written"]) for v in values]          # in closed chunks
    assert taken[-1] > taken[0] > 0
    assert written == sorted(written) and written[-1] > 0
    assert all(w <= t for w, t in zip(written, taken))
    assert all(st.level == b"\x00" and st.message == "ok" for st in reports), \
        sorted({(st.level, st.message) for st in reports})
    assert all(int(v["topics"]) >= len(PLANT_TOPICS) for v in values)


def test_qos_and_type_hashes_come_from_the_publishers(run):
    topics = {t.name: t for t in bag.read_info(run["full"]).topics}
    assert topics[T.CLOCK.name].offered_qos[0]["reliability"] == "best_effort"
    for t in PLANT_TOPICS:
        rec = topics[t.name]
        assert rec.type_name == t.type_name
        assert rec.type_hash == bag.type_hash(t.type_name), t.name
        if t is not T.CLOCK:
            assert rec.offered_qos[0]["reliability"] == "reliable"
            assert rec.offered_qos[0]["durability"] == "volatile"
    # the recorder's one-line summaries (nodes/recorder.py summary): the QoS it subscribed with
    assert re.search(r"recording \d+ topics?: best_effort/volatile clock", run["full_log"])
    assert re.search(r"reliable/volatile [^;]*truth/", run["full_log"])


def test_the_topics_subscribed_at_once_are_summarised_in_one_line():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from nodes.recorder import summary
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    best = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    recorded = [(T.CLOCK.resolved("/r2"), best), (T.CONTROL_MODE.resolved("/r2"), latched),
                ("/rosout", latched)] + [
        (t.resolved("/r2"), T.DATA_QOS) for t in (T.TRUTH_COM, T.TRUTH_CONTACT, T.TRUTH_BASE_ODOM,
                                                  T.SENSORS_IMU)]
    assert summary(recorded, "/r2") == (
        "recording 7 topics in /r2: best_effort/volatile clock; reliable/transient_local "
        "/rosout, control/mode; reliable/volatile sensors/imu, truth/* (3)")
    assert summary(recorded[:1]) == "recording 1 topic: best_effort/volatile r2/clock"


def test_sigint_finalizes_the_bag(run):
    from rosbags.rosbag2 import Reader
    assert run["full_code"] == 0, run["full_log"]
    assert "bag closed:" in run["full_log"]
    with bag.McapFile(bag.layout_for_writing(run["full"]).mcap) as mf:
        assert mf.summary is not None and mf.problem is None and mf.summary.chunk_indexes
        assert "rosbag2" in mf.metadata()
    with Reader(run["full"]) as reader:                    # metadata.yaml, rosbags' reader
        info = bag.read_info(run["full"])
        assert reader.message_count == info.message_count
        assert {c.topic: c.msgcount for c in reader.connections} == \
            {t.name: t.count for t in info.topics}


def test_sigkill_leaves_a_bag_readable_up_to_its_last_chunk(run):
    from rosbags.highlevel import AnyReader
    assert run["killed_code"] == -signal.SIGKILL
    killed = run["killed"]
    info = bag.read_info(killed)
    assert info.problem and "truncated" in info.problem
    assert info.chunk_count >= 3 and info.message_count > 0
    assert {t.name for t in info.topics} == \
        {t.name for t in PLANT_TOPICS} | {T.ROBOT_DESCRIPTION.name}        # excluded: logs
    stamps = stamps_by_topic(killed)
    for topic, ticks in stamps.items():
        assert_contiguous(ticks, topic)
    report = recover(killed, run["tmp"] / "recovered.mcap")
    assert report.message_count == info.message_count
    assert bag.read_info(report.output).problem is None
    with AnyReader([report.output]) as reader:
        assert reader.message_count == info.message_count


def test_the_gate_waits_for_every_expected_publisher(tmp_path):
    """With ``recorder.expect`` the recorder subscribes to the plant's gate topic only once the
    expected producers' topics are matched and each topic of every tick has delivered a
    message (the match seen from both sides: a late-discovered process loses no tick), and
    at ``expect_timeout`` anyway, naming what never matched."""
    from graph_harness import Harness
    ekf_topics = [t for t in T.CATALOG.values() if t.producer == "attitude-ekf"]
    log_ekf, log_sensors = tmp_path / "ekf.log", tmp_path / "sensors.log"
    # 60 s: this recorder must still be waiting when the test's publishers match and send
    # (seconds apart on a loaded host); the other one shows the time-out.
    ekf = start_recorder(tmp_path / "ekf", log_ekf, "-p", "recorder.catalog:=true",
                         "-p", "recorder.expect:=[attitude-ekf]",
                         "-p", "recorder.expect_timeout:=60.0")
    sensors = start_recorder(tmp_path / "sensors", log_sensors, "-r", "__node:=recorder_s",
                             "-p", "recorder.catalog:=true", "-p", "recorder.expect:=[sensors]",
                             "-p", "recorder.expect_timeout:=3.0")
    h = Harness()

    def gate(recorder: str = "recorder") -> int:
        """The recorder's subscriptions to the gate topic (the other opens at its timeout)."""
        return sum(i.node_name == recorder
                   for i in h.node.get_subscriptions_info_by_topic(T.TRUTH_CONTACT.name))
    try:
        wait_for(lambda: "waiting for the publishers" in log_ekf.read_text(), 20.0,
                 "the recorder to start")
        h.spin_until(lambda: False, 1.0)
        assert gate() == 0                                # nothing published yet: shut
        pubs = [h.node.create_publisher(t.type, t.name, t.qos) for t in ekf_topics]
        assert h.spin_until(lambda: all(p.get_subscription_count() for p in pubs), 20.0)
        h.spin_until(lambda: False, 1.0)
        assert gate() == 0                                # matched, nothing delivered: shut
        sent = [0.0]

        def tick0_sent_and_matched() -> bool:
            """Tick 0, as the EKF sends it, again every 0.25 s as the graph re-sends it (a
            reader that matches the writer later than the writer matched it misses a sample)."""
            if time.monotonic() - sent[0] > 0.25:
                for p, t in zip(pubs, ekf_topics):
                    p.publish(t.type())
                sent[0] = time.monotonic()
            return "all 2 expected topics matched" in log_ekf.read_text()
        assert h.spin_until(tick0_sent_and_matched, 20.0)
        assert h.spin_until(lambda: gate() >= 1, 10.0)
        # The other recorder expects the sensors, which never come: open at its timeout.
        assert h.spin_until(lambda: gate("recorder_s") == 1, 20.0)
        text = log_sensors.read_text()
        assert "no publisher matched, or no message of every tick, after 3 s on " \
               "/sensors/camera" in text
        del pubs
    finally:
        h.close()
        for p in (ekf, sensors):
            p.send_signal(signal.SIGINT)
            p.wait(timeout=20.0)


@pytest.mark.parametrize("param, message", [
    ("expect:=[plantt]", "recorder.expect: unknown producers ['plantt']"),
    ("expect_with:=[grap]", "recorder.expect_with: unknown scenario features ['grap']")])
def test_an_unknown_expected_producer_or_feature_is_named(tmp_path, param, message):
    res = subprocess.run([str(BIN / "freeflyer-recorder"), "--ros-args", "-p",
                          f"recorder.bag:={tmp_path / 'b'}", "-p", f"recorder.{param}"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode != 0
    assert message in res.stdout + res.stderr
