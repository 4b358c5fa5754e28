"""The paper's observer validation (Sect. VI.C.1) through the real graph (all noise on).

``config/scenarios/observer_validation.yaml`` run by ``freeflyer launch``: the
robot holds its pose with Eq. 35; a constant force [-4, -10, -6] N acts at the
midsection of link 5 from t = 1.5 s for 1 s. The assertions read the bag of the
run (the default deployment, sim-flight): the observer's outputs and the plant's
truth (for the comparison only). Every deployment must record the same ticks: the
per-node graph (every message over DDS) the same messages on every tick topic as
sim-flight (two containers on their LocalBus, DDS between them: their tick bundles, or the
topics one by one), ``--processes one``
the same bytes as per-node; with ``--record-in-process`` too, but for the trailing
padding Fast DDS's transports add (compared re-encoded by ``msgs_py.cdr``).
"""
from __future__ import annotations


import numpy as np
import pytest
from rclpy.qos import ReliabilityPolicy

from graph_harness import launch
from msgs_py import topics as T
from msgs_py.cdr import decode, encode
from msgs_py.convert import stamp_ns
from sim_bridge.config import CONFIG_DIR
from sim_bridge.robot_description import robot_urdf
from sim_bridge.schema import load_robot
from msgs_py.bag import iter_raw, read_topics
from nodes.recorder import parse_drops

pytestmark = pytest.mark.graph
SCENARIO = CONFIG_DIR / "scenarios" / "observer_validation.yaml"
ON, OFF = 1.5, 2.5                 # [s] the force's window
K = 20.0                           # [1/s] residual gains (config/observer.yaml)
WATCH = (T.OBSERVER_STATUS, T.OBSERVER_CONTACT, T.OBSERVER_CONTACT_POINT, T.TRUTH_CONTACT,
         T.TRUTH_CONTACT_POINT)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The launch's exit code and log, and the watched topics from its bag by stamp [s].

    The bag, not a listener of this test's own: the recorder keeps up with the graph
    (tests/test_recorder.py), a Python listener outside the lockstep does not on a loaded
    host (reliable, keep-last: a writer drops what a slow reader has not taken).
    """
    bag = tmp_path_factory.mktemp("observer_validation") / "run"
    code, out = _launch(bag)
    got = {t.name: {} for t in WATCH}
    for name, msgs in read_topics(bag, got).items():
        for m in msgs:
            got[name][stamp_ns(m.msg.header.stamp) * 1e-9] = m.msg
    return code, out, got, bag


@pytest.fixture(scope="module")
def per_node(tmp_path_factory):
    """The bag of the same run with every node its own process (``--processes per-node``)."""
    bag = tmp_path_factory.mktemp("observer_validation") / "per_node"
    code, out = _launch(bag, "--processes", "per-node")
    assert code == 0, out
    assert "[plant] " in out and "[sim/plant]" not in out      # the node's own process
    return bag, parse_drops(out)


def _launch(bag, *options: str) -> tuple[int, str]:
    return launch(str(SCENARIO), "--bag", str(bag), *options)


def _tick_topics(bag, canonical: bool = False) -> dict[str, dict[int, bytes]]:
    """Serialized messages of the catalog's tick topics by topic and log time (the stamp): not
    /diagnostics (counts wall-clock events) nor the on-change topics (no stamp: logged at the
    recorder's time of arrival, see _modes); ``canonical``: decoded and encoded again."""
    wanted = [name for name, t in T.CATALOG.items()
              if name != T.DIAGNOSTICS.name and t.rate_hz is not None]
    out: dict[str, dict[int, bytes]] = {}
    for m in iter_raw(bag, wanted):
        data = bytes(m.data)
        if canonical:
            data = encode(decode(data, T.CATALOG[m.topic].type))
        out.setdefault(m.topic, {})[m.log_time] = data
    return out


def _modes(bag) -> list[str]:
    """The controller's /control/mode messages, in order (on change, no stamp)."""
    return [m.msg.data for m in read_topics(bag, [T.CONTROL_MODE.name])[T.CONTROL_MODE.name]]


def _same_ticks(multi: dict, composed: dict, drops: tuple[dict, dict] = ({}, {})) -> None:
    """Both bags hold the same bytes at every stamp they share, and each misses at most 5 % of
    a topic's messages (or one message). A reliable topic misses only stamps before the first
    one they share (the late-match window at the start: a 3 Hz topic's first sample, or a few
    ticks), or as many as the recorder of the bag that misses them reported dropped
    (``drops``: per bag, by topic; a CPU-starved recorder falls behind the lockstep by design,
    nodes/recorder.py); /clock is best effort (``T.CLOCK_QOS``, as ROS has it): a loaded
    host may lose one anywhere, which the recorder counts dropped too."""
    assert len(multi) >= 30 and set(composed) == set(multi)
    for topic, msgs in multi.items():
        both = sorted(set(msgs) & set(composed[topic]))
        assert both, topic
        missing = set(msgs) ^ set(composed[topic])
        if T.CATALOG[topic].qos.reliability == ReliabilityPolicy.RELIABLE:
            for bag, other, dropped in ((composed[topic], msgs, drops[1]),
                                        (multi[topic], composed[topic], drops[0])):
                late = [s for s in other if s not in bag and s > both[0]]
                assert len(late) <= dropped.get(topic, 0), \
                    f"{topic}: {len(late)} stamps missing after the start, " \
                    f"{dropped.get(topic, 0)} reported dropped"
        reported = drops[0].get(topic, 0) + drops[1].get(topic, 0)
        assert len(missing) <= max(1, 0.05 * len(msgs)) + reported, topic
        differ = [s for s in both if msgs[s] != composed[topic][s]]
        assert not differ, f"{topic}: first difference at stamp {differ[0] * 1e-9:.3f} s"


def _vec(v):
    return np.array([v.x, v.y, v.z])


def test_graph_runs_the_scenario_in_lockstep(run):
    code, out, got, _ = run
    assert code == 0, out
    assert "scenario end at t=4.000 s: 800 ticks" in out and "lockstep timeouts 0" in out
    assert "expected topics matched" in out and "no publisher matched" not in out   # no wait
    # Every tick in the bag from MATCHED on (0.2 s: a volatile DDS match can complete on the
    # writer's side just after the recorder's first sample, see tests/test_recorder.py).
    ticks = sorted(round(t * 200) for t in got[T.OBSERVER_STATUS.name])
    assert ticks[-1] == 800 and set(range(40, 801)) <= set(ticks), ticks[:5]


def test_detected_within_a_few_ticks_and_no_false_alarm(run):
    _, _, got, _ = run
    status = got[T.OBSERVER_STATUS.name]
    detected = sorted(t for t, m in status.items() if m.status[0].level != b"\x00")
    print(f"first detection at t = {detected[0]:.3f} s ({(detected[0] - ON) * 1e3:.0f} ms)")
    assert ON <= detected[0] <= ON + 0.02            # within 4 ticks of the onset
    assert all(t < OFF + 0.3 for t in detected)        # quiet again 0.3 s (6/K) after the end
    assert all(status[t].status[0].name == "collision_observer" for t in status)


def test_isolated_on_link_5_within_the_papers_1_4_cm(run):
    """After the residuals' transient (5/K = 0.25 s) and until the force ends."""
    _, _, got, _ = run
    truth_p = got[T.TRUTH_CONTACT_POINT.name]
    window = [t for t in sorted(got[T.OBSERVER_CONTACT_POINT.name]) if ON + 5 / K <= t < OFF]
    bodies = [got[T.OBSERVER_CONTACT_POINT.name][t].header.frame_id for t in window]
    on_link5 = [t for t, b in zip(window, bodies) if b == "link_5"]
    errors = np.array([np.linalg.norm(_vec(got[T.OBSERVER_CONTACT_POINT.name][t].point)
                                      - _vec(truth_p[t].point)) for t in on_link5])
    forces = np.array([np.linalg.norm(_vec(got[T.OBSERVER_CONTACT.name][t].wrench.force)
                                      - _vec(got[T.TRUTH_CONTACT.name][t].wrench.force))
                       for t in on_link5]) / np.linalg.norm([4.0, 10.0, 6.0])
    print(f"isolated on link_5 in {len(on_link5)}/{len(window)} ticks; contact-point error "
          f"max {errors.max() * 100:.2f} cm, mean {errors.mean() * 100:.2f} cm; force error "
          f"max {forces.max() * 100:.1f} %, mean {forces.mean() * 100:.1f} %")
    assert len(on_link5) >= 0.95 * len(window)
    assert errors.max() <= 0.014                      # the paper's figure (Sect. VI.C.1)
    assert forces.max() <= 0.10                        # 10 % of |f| after the transient


def test_the_bag_holds_the_robot_and_its_scene(run):
    """/robot_description: the URDF of config/robot.yaml, once (transient local: the recorder
    subscribes before or after the plant published it). /scene/markers: every 8th tick
    (25 Hz) from MATCHED on, each the whole scene in world; while the force acts, the true
    contact's arrow ends at the true contact point, on link 5."""
    bag = run[3]
    (description,) = read_topics(bag, [T.ROBOT_DESCRIPTION.name])[T.ROBOT_DESCRIPTION.name]
    assert description.msg.data == robot_urdf(load_robot())
    scenes = {m.log_time: m.msg for m in
              read_topics(bag, [T.SCENE_MARKERS.name])[T.SCENE_MARKERS.name]}
    ticks = sorted(t // 5_000_000 for t in scenes)
    assert all(k % 8 == 0 for k in ticks) and set(range(40, 801, 8)) <= set(ticks), ticks[:5]
    truth = run[2][T.TRUTH_CONTACT_POINT.name]
    for ns, msg in scenes.items():
        assert all(m.header.frame_id == "world" and stamp_ns(m.header.stamp) == ns
                   for m in msg.markers)
        by = {(m.ns, m.id): m for m in msg.markers}
        assert {("base", 0), ("link_5", 0), ("com", 0)} <= set(by)
        assert (("com_setpoint", 0) in by) == (ns > 0)      # the controller's, of the tick before
        if ON + 0.01 <= ns * 1e-9 < OFF:
            assert truth[ns * 1e-9].header.frame_id == "link_5"
            arrow = by[("contact_true", 1)]
            np.testing.assert_allclose(_vec(arrow.points[1]), _vec(by[("contact_true", 0)].pose
                                                                   .position), atol=1e-12)


def _scene_summary(msgs) -> list[tuple]:
    """(log time, the URDF or each marker's ns, id, type, stamp, frame), by attribute access
    only: the same for every reader's objects."""
    out = []
    for log_time, m in msgs:
        if hasattr(m, "data"):
            out.append((log_time, m.data))
        else:
            out.append((log_time, [(k.ns, int(k.id), int(k.type), int(k.header.stamp.sec),
                                    int(k.header.stamp.nanosec), k.header.frame_id,
                                    float(k.pose.position.z)) for k in m.markers]))
    return out


def test_rosbags_and_mcap_ros2_decode_the_new_topics_as_we_do(run):
    """The bag's /robot_description and /scene/markers read by rosbags and by
    mcap-ros2-support (the decoders of other tools) give what our reader gives."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    bag, names = run[3], [T.ROBOT_DESCRIPTION.name, T.SCENE_MARKERS.name]
    ours = {t: _scene_summary((m.log_time, m.msg) for m in msgs)
            for t, msgs in read_topics(bag, names).items()}
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in names]
        by_rosbags = {t: _scene_summary(
            (log_time, reader.deserialize(raw, c.msgtype))
            for c, log_time, raw in reader.messages(connections=conns) if c.topic == t)
            for t in names}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        decoded = list(make_reader(f, decoder_factories=[DecoderFactory()])
                       .iter_decoded_messages(topics=names, log_time_order=True))
    by_mcap = {t: _scene_summary((m.log_time, d) for _, c, m, d in decoded if c.topic == t)
               for t in names}
    assert len(ours[T.SCENE_MARKERS.name]) > 90
    assert by_rosbags == ours == by_mcap


def test_sim_flight_gives_the_per_node_messages_on_every_tick_topic(run, per_node):
    """Lockstep is deterministic (seeded noise, stamps decide): the two containers' buses must
    deliver what DDS delivers, in an order that changes nothing (compared decoded)."""
    assert "processes sim-flight" in run[1] and "[sim/plant] " in run[1]
    _same_ticks(_tick_topics(per_node[0], canonical=True), _tick_topics(run[3], canonical=True),
                (per_node[1], parse_drops(run[1])))
    assert _modes(run[3]) == _modes(per_node[0]) == ["HOLD"]


def test_sim_flight_with_topics_between_its_containers_gives_the_same_ticks(per_node, tmp_path):
    """``--topics-between-containers``: the flight computer takes the simulator's topics one
    by one (as from a simulator of the user's), not in the tick bundle: the same ticks."""
    code, out = _launch(tmp_path / "topics", "--topics-between-containers")
    assert code == 0, out
    _same_ticks(_tick_topics(per_node[0], canonical=True),
                _tick_topics(tmp_path / "topics", canonical=True), (per_node[1], parse_drops(out)))
    assert _modes(tmp_path / "topics") == _modes(per_node[0])


def test_one_process_gives_the_same_bytes_on_every_tick_topic(per_node, tmp_path):
    """``--composed`` (``--processes one``): every node on one LocalBus, DDS to the recorder
    only: the bag holds the per-node graph's bytes."""
    code, out = _launch(tmp_path / "composed", "--composed")
    assert code == 0, out
    _same_ticks(_tick_topics(per_node[0]), _tick_topics(tmp_path / "composed"),
                (per_node[1], parse_drops(out)))
    assert _modes(tmp_path / "composed") == _modes(per_node[0])


def test_one_process_recording_itself_records_every_tick_to_the_last(per_node, tmp_path):
    code, out = _launch(tmp_path / "in_process", "--processes", "one", "--record-in-process")
    assert code == 0, out
    assert not any(line.startswith("[recorder]") for line in out.splitlines())   # no process
    multi = _tick_topics(per_node[0], canonical=True)
    composed = _tick_topics(tmp_path / "in_process", canonical=True)
    _same_ticks(multi, composed, (per_node[1], parse_drops(out)))
    last = max(composed[T.ACTUATORS_JOINT_TORQUES.name])
    assert last == 800 * 5_000_000                  # the final drain: the last tick's answer too
