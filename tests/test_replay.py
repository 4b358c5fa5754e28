"""``freeflyer replay``: the pure parts without DDS, then the regression workflow through DDS.

Without DDS: topic selection, remaps, rates, the QoS taken from a bag's
channel metadata, grouping by log time, the paced loop on an injected clock,
``freeflyer run``'s command line, the one-line errors.

Through DDS (one recorded run shared by the checks): the paper's observer
validation, shortened to 1.8 s (the force starts at 1.5 s), runs with
``freeflyer launch --bag``. Its ``/sensors/*``, ``/estimation/*``
and ``/actuators/thrusters`` (the valve on-times) are then replayed with ``--rate max --sync``
into two fresh observers at once: one with the shipped parameters (its
outputs must equal the recorded ones, message for message) and one with
``config/observer_retuned_example.yaml`` (thresholds doubled; its outputs
remapped under ``/retuned``), both recorded by a recorder.
"""
from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import serialize_message

from graph_harness import BIN, Harness, finish
from msgs_py import bag
from msgs_py import topics as T
from msgs_py.convert import clock_msg, joint_state_msg, vector_msg
from sim_bridge.config import CONFIG_DIR
from tools import cli
from tools.launch import LaunchError, run_command
from tools.playback import (Player, ReplayError, parse_rate, parse_remaps, qos_from_offers,
                            select_topics, tick_groups)
from tools.replay import ReplayOptions, clock_name, make_plan

pytestmark = pytest.mark.graph
TICK = 5_000_000                      # [ns]
OUTPUTS = (T.OBSERVER_RESIDUAL_MOMENTUM, T.OBSERVER_RESIDUAL_JOINTS, T.OBSERVER_RESIDUAL_FORCE,
           T.OBSERVER_STATUS, T.OBSERVER_CONTACT, T.OBSERVER_CONTACT_POINT)
#: The observer's inputs (nodes/observer.py INPUTS and PREVIOUS): each must reach both observers.
INPUTS = tuple(t.name for t in (T.SENSORS_JOINT_STATES, T.SENSORS_VSCMG, T.ESTIMATION_ATTITUDE,
                                T.ESTIMATION_BASE_TWIST, T.ACTUATORS_THRUSTERS))
RETUNED = CONFIG_DIR / "observer_retuned_example.yaml"
PREFIX = "/retuned"
TICKS = set(range(0, 1_800_000_001, TICK))     # the shortened run's 361 ticks [ns]


# ============================================================ without DDS
@pytest.fixture(scope="module")
def small_bag(tmp_path_factory) -> Path:
    """10 ticks of two data topics, /clock, /rosout-like and a latched topic."""
    path = tmp_path_factory.mktemp("replay") / "small.mcap"
    with bag.BagWriter(path) as w:
        js = w.add_topic(T.SENSORS_JOINT_STATES.name, T.SENSORS_JOINT_STATES.type_name,
                         [T.DATA_QOS])
        vec = w.add_topic(T.ESTIMATION_ANGULAR_VELOCITY.name,
                          T.ESTIMATION_ANGULAR_VELOCITY.type_name, [T.DATA_QOS, T.CLOCK_QOS])
        clk = w.add_topic(T.CLOCK.name, T.CLOCK.type_name, [T.CLOCK_QOS])
        mode = w.add_topic(T.CONTROL_MODE.name, T.CONTROL_MODE.type_name, [T.LATCHED_QOS])
        from std_msgs.msg import String
        w.write(mode, 0, serialize_message(String(data="HOLD")))
        for k in range(10):
            ns = 1_000_000_000 + k * TICK
            w.write(clk, ns, serialize_message(clock_msg(ns)))
            w.write(js, ns, serialize_message(joint_state_msg(ns, ["a"], position=[k])))
            w.write(vec, ns, serialize_message(vector_msg(ns, "base", np.full(3, k))))
    return path


def test_selection_defaults_globs_and_clear_errors():
    names = ["/clock", "/rosout", "/parameter_events", "/sensors/imu", "/sensors/vscmg",
             "/estimation/attitude", "/observer/status"]
    assert select_topics(names, ()) == ["/sensors/imu", "/sensors/vscmg",
                                        "/estimation/attitude", "/observer/status"]
    assert select_topics(names, ("/sensors/*", "/estimation/attitude")) == \
        ["/sensors/imu", "/sensors/vscmg", "/estimation/attitude"]
    assert select_topics(names, ("/clock",)) == ["/clock"]          # asked for by name
    assert select_topics(names, ("*",), clock=True)[0] == "/rosout"  # generated, not replayed
    with pytest.raises(ReplayError, match=r"/sensors/im is not in the bag \(did you mean "
                                          r"/sensors/imu\?\)"):
        select_topics(names, ("/sensors/im",))
    with pytest.raises(ReplayError, match="no topic of the bag matches '/truth/\\*'"):
        select_topics(names, ("/truth/*",))
    with pytest.raises(ReplayError, match="--clock publishes /clock"):
        select_topics(names, ("/clock",), clock=True)


def test_remaps_and_rates():
    replayed = ["/sensors/imu", "/observer/status"]
    assert parse_remaps(["/observer/status:=/old/observer/status"], replayed) == \
        {"/observer/status": "/old/observer/status"}
    for bad, why in (("/observer/status=/x", "expected FROM:=TO"),
                     ("/observer/stat:=/x", "did you mean /observer/status"),
                     ("/observer/status:=x", "absolute"),
                     ("/observer/status:=/sensors/imu", "several replayed topics"),
                     ("/observer/status:=/a b", "invalid topic name")):
        with pytest.raises(ReplayError, match=why):
            parse_remaps([bad], replayed)
    assert parse_rate("max") == parse_rate("0") == 0.0 and parse_rate("2.5") == 2.5
    for bad in ("fast", "-1", "nan"):
        with pytest.raises(ReplayError, match="--rate"):
            parse_rate(bad)


def test_qos_comes_from_the_recorded_offers(small_bag):
    info = {t.name: t for t in bag.read_info(small_bag).topics}
    data = qos_from_offers(info[T.SENSORS_JOINT_STATES.name].offered_qos)
    assert (data.reliability, data.durability, data.depth) == \
        (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 10)
    mixed = qos_from_offers(info[T.ESTIMATION_ANGULAR_VELOCITY.name].offered_qos)
    assert mixed.reliability == ReliabilityPolicy.BEST_EFFORT       # one offer was
    latched = qos_from_offers(info[T.CONTROL_MODE.name].offered_qos, T.LATCHED_QOS)
    assert (latched.reliability, latched.durability, latched.depth) == \
        (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 1)
    assert qos_from_offers([], T.CLOCK_QOS) is T.CLOCK_QOS          # no metadata: catalog
    assert qos_from_offers([]).reliability == ReliabilityPolicy.RELIABLE


def test_plan_groups_by_log_time_from_the_offset(small_bag):
    plan = make_plan(ReplayOptions(small_bag, start_offset=0.02, remap=(
        f"{T.SENSORS_JOINT_STATES.name}:=/old/joint_states",)))
    assert [(t.name, t.out) for t in plan.topics] == [
        (T.SENSORS_JOINT_STATES.name, "/old/joint_states"),
        (T.ESTIMATION_ANGULAR_VELOCITY.name, T.ESTIMATION_ANGULAR_VELOCITY.name),
        (T.CONTROL_MODE.name, T.CONTROL_MODE.name)]                # no /clock by default
    assert plan.start_ns == 20_000_000                              # the bag starts at 0
    groups = list(tick_groups(bag.iter_raw(small_bag, [t.name for t in plan.topics]),
                              1_020_000_000))
    assert [t for t, _ in groups] == [1_000_000_000 + k * TICK for k in range(4, 10)]
    assert all([m.topic for m in g] == [T.SENSORS_JOINT_STATES.name,
                                        T.ESTIMATION_ANGULAR_VELOCITY.name] for _, g in groups)
    with pytest.raises(ReplayError, match="the bag lasts only 1.045 s"):
        make_plan(ReplayOptions(small_bag, start_offset=2.0))
    with pytest.raises(ReplayError, match="--sync /control/mode: that topic is replayed"):
        make_plan(ReplayOptions(small_bag, sync=(T.CONTROL_MODE.name,)))


def test_namespace_moves_the_runs_topics_and_the_clock(small_bag):
    plan = make_plan(ReplayOptions(small_bag, namespace="/robot2", clock=True, remap=(
        f"{T.SENSORS_JOINT_STATES.name}:=/old/joint_states",)))
    assert [t.out for t in plan.topics] == ["/old/joint_states",     # a remap wins
                                            T.ESTIMATION_ANGULAR_VELOCITY.resolved("/robot2"),
                                            T.CONTROL_MODE.resolved("/robot2")]
    assert clock_name(ReplayOptions(small_bag, namespace="/robot2")) == "/robot2/clock"
    assert clock_name(ReplayOptions(small_bag)) == T.CLOCK.name


class FakeClock:
    def __init__(self):
        self.t = 100.0
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t += s


def _groups(small_bag):
    return list(tick_groups(bag.iter_raw(small_bag, [T.SENSORS_JOINT_STATES.name,
                                                     T.ESTIMATION_ANGULAR_VELOCITY.name])))


def test_player_paces_by_log_time_clock_first(small_bag):
    clock, events = FakeClock(), []
    player = Player(2.0, lambda m: events.append((clock.t, m.topic, m.log_time)),
                    clock=lambda ns: events.append((clock.t, "/clock", ns)),
                    sleep=clock.sleep, now=clock.now)
    st = player.play(_groups(small_bag))
    assert clock.sleeps == pytest.approx([TICK * 1e-9 / 2.0] * 9)    # rate 2: 2.5 ms apart
    assert [e[1] for e in events[:3]] == ["/clock", T.SENSORS_JOINT_STATES.name,
                                          T.ESTIMATION_ANGULAR_VELOCITY.name]
    assert [e[2] for e in events if e[1] == "/clock"] == \
        [1_000_000_000 + k * TICK for k in range(10)]
    assert all(abs(wall - (100.0 + (ns - 1e9) * 1e-9 / 2.0)) < 1e-9 for wall, _, ns in events)
    assert (st.messages, st.ticks, st.first_ns, st.last_ns) == (20, 10, 1e9, 1e9 + 9 * TICK)


def test_player_paused_waits_and_resumes_the_pacing_where_it_stopped(small_bag):
    """``--start-paused`` and pause requests: nothing goes out while paused; the ticks after
    a pause keep their spacing (the paused wall time is not counted as falling behind)."""
    clock, events = FakeClock(), []
    pause_at = {0: 0.7, 4: 0.3}          # tick index -> paused wall seconds before it
    state = {"k": 0, "until": None}

    def paused() -> bool:
        if state["until"] is None and state["k"] in pause_at:
            state["until"] = clock.t + pause_at.pop(state["k"])
        if state["until"] is not None and clock.t < state["until"] - 1e-12:
            return True
        state["until"] = None
        return False

    def emit(m):
        if m.topic == T.SENSORS_JOINT_STATES.name:
            events.append((clock.t, m.log_time))
            state["k"] += 1

    st = Player(1.0, emit, sleep=clock.sleep, now=clock.now, paused=paused).play(
        _groups(small_bag))
    walls = [w for w, _ in events]
    assert walls[0] == pytest.approx(100.7)                      # after the start pause
    gaps = np.diff(walls)
    assert gaps[3] == pytest.approx(TICK * 1e-9 + 0.3)           # the pause before tick 4
    assert np.delete(gaps, 3) == pytest.approx(TICK * 1e-9)      # paced as recorded
    assert st.behind_max == 0.0 and st.paused_s == pytest.approx(1.0)
    assert len(events) == 10


def test_exclude_and_playback_until(small_bag):
    """``--exclude`` takes topics out (a pattern matching nothing is an error naming it);
    ``--playback-until T`` ends after the messages logged T s after the bag's first log
    time (here 1.0 s: the latched mode at 0 s, then ticks at 1.000 ... 1.045 s)."""
    names = ["/clock", "/sensors/imu", "/sensors/vscmg", "/observer/status"]
    assert select_topics(names, [], exclude=["/sensors/*"]) == ["/observer/status"]
    assert select_topics(names, ["/sensors/*"], exclude=["/sensors/vscmg"]) == ["/sensors/imu"]
    with pytest.raises(ReplayError, match=r"--exclude: no topic of the bag matches "
                                          r"'/sensors/imuu' \(did you mean /sensors/imu\?\)"):
        select_topics(names, [], exclude=["/sensors/imuu"])
    plan = make_plan(ReplayOptions(small_bag, until=1.02, exclude=(T.CONTROL_MODE.name,)))
    assert T.CONTROL_MODE.name not in [t.name for t in plan.topics]
    assert plan.until_ns == 1_020_000_000
    raw = bag.iter_raw(small_bag, [t.name for t in plan.topics])
    ticks = [t for t, _ in tick_groups(raw, plan.start_ns, plan.until_ns)]
    assert ticks == [1_000_000_000 + k * TICK for k in range(5)]     # 1.000 ... 1.020 s
    with pytest.raises(ReplayError, match="--playback-until 0.5 s: before the start"):
        make_plan(ReplayOptions(small_bag, start_offset=0.9, until=0.5))


def test_start_paused_replay_waits_for_the_resume_service(small_bag, tmp_path):
    """``freeflyer replay --start-paused``: nothing is published until the replay node's
    ~/resume service is called (std_srvs/srv/Trigger); then the bag plays to its end."""
    import rclpy
    from std_srvs.srv import Trigger
    proc = subprocess.Popen([str(BIN / "freeflyer"), "replay", str(small_bag), "--rate", "max",
                             "--start-paused"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, text=True)
    rclpy.init()
    node = rclpy.create_node("resume_caller")
    try:
        service = f"/freeflyer_replay_{proc.pid}/resume"
        client = node.create_client(Trigger, service)
        assert client.wait_for_service(timeout_sec=30.0), service
        time.sleep(0.5)
        assert proc.poll() is None                    # still paused: not done
        # rmw_fastrtps sends a response only once the service has matched the client's
        # response reader, waiting 100 ms at most (ros2/rmw_fastrtps#390, #467): on a loaded
        # host the answer can be lost. The call is asked again then (resume is idempotent);
        # that the replay resumed is its own line, asserted below.
        for _ in range(3):
            future = client.call_async(Trigger.Request())
            rclpy.spin_until_future_complete(node, future, timeout_sec=5.0)
            if future.result() is not None or proc.poll() is not None:
                break
        assert future.result() is None or future.result().success
        out, _ = proc.communicate(timeout=30.0)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "resumed (service)" in out and "done: 21 messages" in out, out


def test_player_max_rate_waits_for_each_tick_only_with_sync(small_bag):
    clock, synced = FakeClock(), []

    def sync(ns):                     # the node under test answers all but one tick
        synced.append(ns)
        clock.t += 0.001
        return ns != 1_000_000_000 + 3 * TICK

    player = Player(0.0, lambda m: None, sync=sync, sleep=clock.sleep, now=clock.now)
    st = player.play(_groups(small_bag))
    assert clock.sleeps == [] and len(synced) == 10
    assert (st.sync_waits, st.sync_timeouts, st.sync_timeout_ns) == \
        (10, 1, [1_000_000_000 + 3 * TICK])
    st = player.play(_groups(small_bag))                             # --loop: a second pass
    assert (st.loops, st.messages) == (2, 40)


def test_a_replay_that_falls_behind_does_not_sleep(small_bag):
    clock = FakeClock()

    def slow_emit(_m):
        clock.t += 0.004              # 8 ms per tick of 5 ms at rate 1

    st = Player(1.0, slow_emit, sleep=clock.sleep, now=clock.now).play(_groups(small_bag))
    assert clock.sleeps == [] and st.behind_max == pytest.approx(9 * 0.003)


def test_bad_bag_and_unknown_topic_are_one_line_errors(tmp_path, small_bag, capsys):
    not_a_bag = tmp_path / "notes.mcap"
    not_a_bag.write_text("hello")
    for argv, why in ((["replay", str(not_a_bag)], "not an MCAP file"),
                      (["replay", str(tmp_path / "missing")], "no such file or directory"),
                      (["replay", str(small_bag), "--topics", "/sensors/joint_state"],
                       "did you mean /sensors/joint_states?"),
                      (["replay", str(small_bag), "--rate", "fast"], "--rate")):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("freeflyer replay: ") and why in err and err.count("\n") == 1


def test_run_builds_the_launchers_command_plus_the_users_files():
    cmd = run_command("observer", [RETUNED], extra=["--ros-args", "-p", "a:=1"])
    files = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--params-file"]
    assert Path(cmd[0]).name == "freeflyer-observer"
    assert [Path(f).name for f in files] == ["observer.yaml", "robot.yaml", "actuators.yaml",
                                             "plant.yaml", RETUNED.name]   # overlay last
    assert cmd[-4:] == ["-p", "use_sim_time:=true", "-p", "a:=1"]
    assert run_command("freeflyer-observer") == run_command("observer")
    with pytest.raises(LaunchError, match="unknown node 'observr'"):
        run_command("observr")
    robot2 = run_command("observer", namespace="/robot2")      # as launch --namespace has it
    assert robot2[2:6] == ["-r", "__ns:=/robot2", "-r", "/clock:=/robot2/clock"]
    with pytest.raises(LaunchError, match="--namespace"):
        run_command("observer", namespace="robot 2")


# ============================================================ through DDS
def _level(status) -> int:
    v = status.status[0].level
    return v[0] if isinstance(v, (bytes, bytearray)) else int(v)


def _outputs(path: Path, prefix: str = "") -> dict[str, dict[int, object]]:
    """Observer outputs by topic (without prefix) and stamp; the first of a repeated stamp."""
    names = {prefix + t.name: t.name for t in OUTPUTS}
    out: dict[str, dict[int, object]] = {t.name: {} for t in OUTPUTS}
    for m in bag.iter_messages(path, names):
        out[names[m.topic]].setdefault(m.log_time, m.msg)
    return out


def _detection_ns(outputs) -> list[int]:
    status = outputs[T.OBSERVER_STATUS.name]
    return [ns for ns in sorted(status) if _level(status[ns]) != 0]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("replay_graph")
    params = yaml.safe_load((CONFIG_DIR / "scenarios" / "observer_validation.yaml").read_text())
    params["/**"]["ros__parameters"]["scenario"]["duration"] = 1.8
    scenario = tmp / "observer_validation_short.yaml"
    scenario.write_text(yaml.safe_dump(params))
    path = tmp / "original"
    proc = subprocess.run([str(BIN / "freeflyer"), "launch", str(scenario), "--bag", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    stamps = {t: set() for t in INPUTS + tuple(t.name for t in OUTPUTS)}
    for m in bag.iter_raw(path, stamps):
        stamps[m.topic].add(m.log_time)
    gaps = {t: len(TICKS - s) for t, s in stamps.items() if s != TICKS}
    assert not gaps, f"the recorder missed ticks of the original run (not a replay issue): {gaps}"
    return path


@pytest.fixture(scope="module")
def replayed(recorded, tmp_path_factory):
    """Both fresh observers fed by one ``replay --rate max --sync``, their outputs recorded."""
    tmp = tmp_path_factory.mktemp("replay_out")
    out = tmp / "replayed"
    remaps = [a for t in OUTPUTS for a in ("-r", f"{t.name}:={PREFIX}{t.name}")]
    procs = []
    h = Harness("replay_test")

    def start(cmd, log):
        procs.append(subprocess.Popen(cmd, stdout=(tmp / log).open("w"),
                                      stderr=subprocess.STDOUT))

    try:
        start([str(BIN / "freeflyer"), "record", "--bag", str(out), "--include", "/observer/*",
               f"{PREFIX}/observer/*"], "recorder.log")
        start(run_command("observer"), "observer.log")
        start(run_command("observer", [RETUNED], extra=["--ros-args", *remaps]),
              "observer_retuned.log")
        recorded_topics = [p + t.name for t in OUTPUTS for p in ("", PREFIX)]

        def recorder_ready() -> bool:
            return all(any(i.node_name == "recorder"
                           for i in h.node.get_subscriptions_info_by_topic(name))
                       for name in recorded_topics)

        assert h.spin_until(recorder_ready, timeout=30.0), "the recorder did not subscribe"
        t0 = time.monotonic()
        replay = subprocess.run(
            [str(BIN / "freeflyer"), "replay", str(recorded), "--topics", *INPUTS,
             "--rate", "max", "--clock", "--wait-subscribers", "2", "--delay", "0.5",
             "--sync", T.OBSERVER_STATUS.name, PREFIX + T.OBSERVER_STATUS.name],
            capture_output=True, text=True, timeout=60)
        wall = time.monotonic() - t0
    finally:
        h.close()
        for p in procs[:0:-1] + procs[:1]:          # the observers first, the recorder last
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            finish(p, timeout=20.0)
    return replay, wall, out


def test_replay_answers_every_tick(replayed):
    replay, wall, _ = replayed
    print(replay.stdout, f"(replay {wall:.1f} s wall)")
    assert replay.returncode == 0, replay.stdout + replay.stderr
    assert "sync: 361/361 ticks answered" in replay.stdout
    assert all(f"[replay]   {t} [" in replay.stdout for t in INPUTS)


def test_unchanged_observer_reproduces_the_recorded_outputs(recorded, replayed):
    """Message for message equal (decoded: the CDR alignment padding after a string holds
    whatever the serializer's buffer held, so the raw bytes may differ there)."""
    original, again = _outputs(recorded), _outputs(replayed[2])
    for t in OUTPUTS:
        assert len(original[t.name]) == 361 and sorted(again[t.name]) == sorted(
            original[t.name]), t.name
        differing = [ns for ns in original[t.name] if again[t.name][ns] != original[t.name][ns]]
        assert differing == [], f"{t.name}: {len(differing)} ticks differ"
    res = np.array([[m.vector.x, m.vector.y, m.vector.z]
                    for _, m in sorted(again[T.OBSERVER_RESIDUAL_MOMENTUM.name].items())])
    ref = np.array([[m.vector.x, m.vector.y, m.vector.z]
                    for _, m in sorted(original[T.OBSERVER_RESIDUAL_MOMENTUM.name].items())])
    assert np.max(np.abs(res - ref)) == 0.0
    first, first_again = _detection_ns(original)[0], _detection_ns(again)[0]
    print(f"detection at {first * 1e-9:.3f} s recorded, {first_again * 1e-9:.3f} s replayed")
    assert abs(first_again - first) <= TICK and 1.5e9 <= first <= 1.52e9


def test_retuned_observer_same_residuals_later_detection(recorded, replayed):
    original, retuned = _outputs(recorded), _outputs(replayed[2], PREFIX)
    for t in (T.OBSERVER_RESIDUAL_MOMENTUM, T.OBSERVER_RESIDUAL_JOINTS,
              T.OBSERVER_RESIDUAL_FORCE):                 # thresholds do not enter Eq. 20
        assert all(retuned[t.name][ns] == m for ns, m in original[t.name].items()), t.name
    d0, d1 = _detection_ns(original), _detection_ns(retuned)
    print(f"detection: {d0[0] * 1e-9:.3f} s with the shipped thresholds, {d1[0] * 1e-9:.3f} s "
          f"doubled; {len(d0)} vs {len(d1)} ticks in contact")
    assert d0[0] <= d1[0] <= d0[0] + 10 * TICK and set(d1) <= set(d0)
