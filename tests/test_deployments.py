"""The process groups of ``freeflyer launch --processes`` (tools/graph.py DEPLOYMENTS).

Pure checks of the definition, the command lines and the launcher's naming, and one
container built in this process (a private Context, no graph run) to see which of its
subscriptions are DDS ones and which its bus serves.
"""
from __future__ import annotations

import io
import signal
from contextlib import contextmanager

import pytest
import rclpy
from rclpy.context import Context

from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from tools import cli, container, launch
from tools.graph import DEFAULT_DEPLOYMENT, DEPLOYMENTS, GRAPH, RECORDER, Process, find_process
from tools.launch import LaunchOptions, command, line_prefix, ros_args
from nodes.wiring import WIRING

COMMAND_TOPICS = tuple(p.topic for p in WIRING["plant"].inputs   # what the plant waits for
                       if p.topic.producer == "allocator")      # (and the gripper, with a grasp)

SCENARIO = CONFIG_DIR / "scenarios" / "fault_node_crash.yaml"


@pytest.mark.parametrize("name", sorted(DEPLOYMENTS))
def test_every_deployment_runs_each_node_of_the_graph_once(name):
    nodes = [spec for process in DEPLOYMENTS[name] for spec in process.nodes]
    assert sorted(s.name for s in nodes) == sorted(s.name for s in GRAPH)
    assert len({p.name for p in DEPLOYMENTS[name]}) == len(DEPLOYMENTS[name])


def test_sim_flight_is_the_default_and_splits_the_simulator_from_the_flight_computer():
    assert DEFAULT_DEPLOYMENT == "sim-flight" == LaunchOptions(scenario=SCENARIO).processes
    sim, flight = DEPLOYMENTS["sim-flight"]
    assert [s.name for s in sim.nodes] == ["plant", "sensors", "scene"]
    assert [s.name for s in flight.nodes] == ["attitude_ekf", "velocity_kf", "observer",
                                              "controller", "allocator"]
    assert all(not p.container for p in DEPLOYMENTS["per-node"])


def test_a_container_carries_on_its_bus_exactly_the_topics_its_nodes_produce():
    sim, flight = DEPLOYMENTS["sim-flight"]
    assert {T.CLOCK.name, T.TRUTH_BASE_ODOM.name, T.SENSORS_IMU.name} <= sim.local_topics()
    assert {T.ESTIMATION_ATTITUDE.name, T.ACTUATORS_BASE_WRENCH.name} <= flight.local_topics()
    assert not sim.local_topics() & flight.local_topics()
    for process in (sim, flight):               # produced by a user or by every node: DDS
        assert T.CONTROL_MODE_REQUEST.name not in process.local_topics()
        assert T.DIAGNOSTICS.name not in process.local_topics()
    produced = {t.name for t in T.CATALOG.values() if t.producer not in ("user", "every node")}
    assert DEPLOYMENTS["one"][0].local_topics() == produced


def test_a_containers_command_holds_each_file_once_and_no_global_sim_time():
    opts = LaunchOptions(scenario=SCENARIO, bag=CONFIG_DIR / "unused_bag")
    for process in DEPLOYMENTS["sim-flight"]:
        cmd = command(process, opts)
        assert cmd[2:4] == ["tools.container", process.name]
        files = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--params-file"]
        assert len(files) == len(set(files)) and files[-1] == str(SCENARIO)
        assert {str(CONFIG_DIR / f) for s in process.nodes for f in s.params} == set(files[:-1])
        assert "use_sim_time:=true" not in cmd          # per node, in the container
        assert ("plant.wait_for_recorder:=true" in cmd) == (process.name == "sim")
    plant = command(DEPLOYMENTS["per-node"][0], opts)
    assert plant == launch.node_command(GRAPH[0], opts) and plant[0] == "freeflyer-plant"
    assert ros_args((GRAPH[2],), opts)[-2:] == ["-p", "use_sim_time:=true"]


def test_composed_is_an_alias_of_processes_one_and_one_alone_records_in_process(monkeypatch,
                                                                                 tmp_path):
    seen = []
    monkeypatch.setattr(launch, "launch", lambda opts: seen.append(opts) or 0)
    for argv in (["--composed"], ["--processes", "one"], []):
        assert cli.main(["launch", str(SCENARIO), "--bag", str(tmp_path / "b"), *argv]) == 0
    assert [o.processes for o in seen] == ["one", "one", "sim-flight"]
    assert cli.main(["launch", str(SCENARIO), "--composed", "--record-in-process",
                     "--bag", str(tmp_path / "b")]) == 0
    assert seen[-1].records_in_process
    assert command(DEPLOYMENTS["one"][0], seen[-1])[4:6] == ["--record", str(tmp_path / "b")]


@pytest.mark.parametrize("line, prefix", [
    ("[INFO] [1797.25] [plant]: scenario end\n", "[sim/plant]"),
    ("[WARN] [1797.25] [sensors.rcl]: late\n", "[sim/sensors]"),
    ("[sensors] configuration error: x\n", "[sim/sensors]"),
    ("Traceback (most recent call last):\n", "[sim]"),
    ("[INFO] [1797.25] [someone_else]: hi\n", "[sim]"),
])
def test_a_containers_lines_are_prefixed_with_the_container_and_the_node(line, prefix):
    assert line_prefix(DEPLOYMENTS["sim-flight"][0], line) == prefix
    assert line_prefix(DEPLOYMENTS["per-node"][1], line) == "[sensors]"


class _Ended:
    """A finished process as the launcher sees it (for the summary)."""

    def __init__(self, process: Process, code: int):
        self.process, self.returncode, self.stopped_by_us = process, code, False


def test_a_dead_container_is_named_with_the_node_its_node_crash_fault_kills():
    sim, flight = DEPLOYMENTS["sim-flight"]
    died = [_Ended(flight, -signal.SIGKILL)]
    out = io.StringIO()
    code = launch._summary([_Ended(sim, 0)] + died, died, [], 1.0, out,
                           {"attitude_ekf": "ekf_crash"})
    assert code == 1 and "[launch] FAILED: flight (attitude_ekf: node_crash) died" in out.getvalue()
    out = io.StringIO()                    # another death of the container: just the container
    launch._summary(died, [_Ended(flight, 1)], [], 1.0, out, {"attitude_ekf": "ekf_crash"})
    assert "[launch] FAILED: flight died" in out.getvalue()


def test_find_process_knows_the_containers_only():
    assert find_process("flight") is DEPLOYMENTS["sim-flight"][1]
    with pytest.raises(KeyError, match="unknown container 'plant'"):
        find_process("plant")
    assert RECORDER not in [s for p in DEPLOYMENTS["one"] for s in p.nodes]


# --------------------------------------------------------- a container, built here
@contextmanager
def _container(name: str, tick_bundles: bool):
    """The nodes of a sim-flight container built on a private context, with its bus."""
    process = find_process(name)
    ctx = Context()
    rclpy.init(context=ctx, args=[process.name] + ros_args(
        process.nodes, LaunchOptions(scenario=SCENARIO)))
    bus = container.make_bus(process, tick_bundles)
    nodes = container.build(process, bus, context=ctx)
    try:
        yield {n.get_name(): n for n in nodes}, bus
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def built(request):
    """A container taking the other's topics one by one (started alone, or
    ``--topics-between-containers``)."""
    with _container(request.param, tick_bundles=False) as got:
        yield got


@pytest.fixture
def bundled(request):
    """A container as the launch starts it: with tick bundles."""
    with _container(request.param, tick_bundles=True) as got:
        yield got


def _dds_topics(node) -> set[str]:
    return {s.topic_name for s in node.subscriptions}


@pytest.mark.parametrize("built", ["flight"], indirect=True)
def test_in_the_flight_container_local_topics_come_on_the_bus_and_the_sensors_over_dds(built):
    nodes, bus = built
    # cross-container (the simulator's sensors, its /clock): one DDS subscription each for
    # the container, whose messages go to every reader
    taken = [s.topic_name for n in nodes.values() for s in n.subscriptions]
    for topic in (T.SENSORS_JOINT_STATES, T.SENSORS_VSCMG, T.SENSORS_IMU, T.SENSORS_CAMERA,
                  T.CLOCK):
        assert taken.count(topic.name) == 1, topic.name
    assert len(bus.outside[T.SENSORS_JOINT_STATES.name]) == 3   # observer, controller, allocator
    assert len(bus.outside[T.CLOCK.name]) == 7     # five clocks, two watchdogs that answer
    # produced in the container: on the bus, no DDS subscription of the container
    inside = {T.ESTIMATION_ATTITUDE.name, T.ESTIMATION_BASE_TWIST.name,
              T.ACTUATORS_THRUSTERS.name, T.ESTIMATION_ANGULAR_VELOCITY.name,
              T.CONTROL_GENERALIZED_FORCES.name, T.OBSERVER_STATUS.name}
    assert inside <= set(bus.subscribers)
    assert not inside & set().union(*(_dds_topics(n) for n in nodes.values()))
    # a user's topic stays on DDS; every node is on simulation time
    assert T.CONTROL_MODE_REQUEST.name in _dds_topics(nodes["controller"])
    assert all(n.get_parameter("use_sim_time").value for n in nodes.values())


@pytest.mark.parametrize("bundled", ["flight"], indirect=True)
def test_with_tick_bundles_the_flight_computer_takes_the_simulators_topics_from_its_bundle(
        bundled):
    nodes, bus = bundled
    taken = {s.topic_name for n in nodes.values() for s in n.subscriptions}
    assert "/_tick/sim" in taken
    for topic in (T.SENSORS_JOINT_STATES, T.SENSORS_VSCMG, T.SENSORS_IMU, T.SENSORS_CAMERA,
                  T.CLOCK):
        assert topic.name not in taken and bus.outside[topic.name], topic.name
    assert len(bus.outside[T.SENSORS_JOINT_STATES.name]) == 3   # observer, controller, allocator
    assert T.CONTROL_MODE_REQUEST.name in taken                  # a user's: on DDS
    assert bus.exported == {t.name for t in COMMAND_TOPICS} | {
        T.CONTROL_GRIPPER.name, T.CONTROL_SETPOINT.name, T.OBSERVER_CONTACT.name,
        T.OBSERVER_CONTACT_POINT.name}
    published = {p.topic_name for n in nodes.values() for p in n.publishers}
    assert "/_tick/flight" in published and T.ACTUATORS_THRUSTERS.name in published


@pytest.mark.parametrize("bundled", ["sim"], indirect=True)
def test_with_tick_bundles_the_simulator_takes_the_commands_from_the_flight_bundle(bundled):
    nodes, bus = bundled
    taken = {s.topic_name for n in nodes.values() for s in n.subscriptions}
    assert "/_tick/flight" in taken
    assert not taken & ({t.name for t in COMMAND_TOPICS} | {
        T.OBSERVER_CONTACT.name, T.OBSERVER_CONTACT_POINT.name, T.CONTROL_SETPOINT.name})
    assert bus.exported == {T.CLOCK.name} | {t.name for t in T.CATALOG.values()
                                             if t.producer == "sensors"}


def test_the_launch_asks_sim_flight_for_tick_bundles_unless_told_topics():
    opts = LaunchOptions(scenario=SCENARIO)
    for process in DEPLOYMENTS["sim-flight"]:
        assert "--tick-bundles" in command(process, opts)
        assert "--tick-bundles" not in command(
            process, LaunchOptions(scenario=SCENARIO, tick_bundles=False))
    assert "--tick-bundles" not in command(DEPLOYMENTS["one"][0], opts)
    args = cli.build_parser().parse_args(["launch", str(SCENARIO),
                                          "--topics-between-containers"])
    assert args.topics_between_containers


@pytest.mark.parametrize("built", ["sim"], indirect=True)
def test_in_the_sim_container_the_truth_comes_on_the_bus_and_the_commands_over_dds(built):
    nodes, bus = built
    assert not _dds_topics(nodes["sensors"]) - {T.CLOCK.name}
    assert T.TRUTH_BASE_ODOM.name in bus.subscribers
    # the scene: the truth on the bus (no DDS reader of /truth/contact in the graph's
    # processes but the recorder's), the flight computer's outputs over DDS
    assert not any(T.TRUTH_CONTACT.name in _dds_topics(n) for n in nodes.values())
    assert _dds_topics(nodes["scene"]) - {T.CLOCK.name} == {
        T.OBSERVER_CONTACT.name, T.OBSERVER_CONTACT_POINT.name, T.CONTROL_SETPOINT.name}
    assert {t.name for t in COMMAND_TOPICS} <= _dds_topics(nodes["plant"])
    assert not nodes["plant"].get_parameter("use_sim_time").value
    assert nodes["sensors"].get_parameter("use_sim_time").value


def test_run_gives_the_recorder_only_the_users_arguments(tmp_path):
    extra = tmp_path / "rec.yaml"
    extra.write_text("recorder:\n  ros__parameters: {}\n")
    cmd = launch.run_command("freeflyer-recorder", [extra], extra=["-p", "recorder.bag:=x"])
    assert cmd[1:] == ["--ros-args", "--params-file", str(extra), "-p", "recorder.bag:=x"]
    graph = ",".join(spec.producer for spec in GRAPH)     # the topics it waits for
    per_node = ["--ros-args", "-p", f"recorder.bag:={tmp_path}",
                "-p", "recorder.catalog:=true", "-p", f"recorder.expect:=[{graph}]"]
    launched = launch.node_command(RECORDER, LaunchOptions(scenario=SCENARIO, bag=tmp_path,
                                                           processes="per-node"))
    assert launched[1:] == per_node
    # The containers' tick topics come in their bundles (msgs_py/bundle.py).
    launched = launch.node_command(RECORDER, LaunchOptions(scenario=SCENARIO, bag=tmp_path))
    assert launched[1:] == per_node + [
        "-p", "recorder.bundles:=[sim,flight]",
        "-p", "recorder.bundled:=[plant,sensors,scene,attitude-ekf,velocity-kf,observer,"
              "controller,allocator]"]
