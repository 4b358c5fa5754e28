"""``freeflyer launch`` overrides (tools/overrides.py) and namespaces: parsing and checking
without a graph, and their delivery: nodes built here on a private Context from the command
lines the launcher gives each deployment's processes (a node alone, a container)."""
from __future__ import annotations

import re

import pytest
import rclpy
import yaml
from rclpy.context import Context

from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR, ConfigError
from tools import cli, container, launch, overrides
from tools.graph import DEPLOYMENTS, OBSERVER, find_process
from tools.launch import LaunchOptions, command, node_command, ros_args

SCENARIO = CONFIG_DIR / "scenarios" / "collision_reaction.yaml"
RETUNED = CONFIG_DIR / "observer_retuned_example.yaml"


def _check(*args: str) -> list[overrides.Override]:
    parse = {"-p": lambda a: [overrides.parse_param(a)],
             "--set": lambda a: [overrides.parse_set(a)],
             "--params-file": overrides.read_params_file}
    given = [o for kind, arg in zip(args[::2], args[1::2]) for o in parse[kind](arg)]
    return overrides.check(given, SCENARIO, CONFIG_DIR)


@pytest.mark.parametrize("args, message", [
    (("-p", "obsrver:observer.gains.k_f:=8"),
     "-p obsrver:observer.gains.k_f:=8: unknown node 'obsrver' (the graph's: plant,"),
    (("-p", "observer:observer.gains.k_x:=8"),
     "-p observer:observer.gains.k_x:=8: observer.gains.k_x: unknown field (did you mean"),
    (("-p", "observer:observer.gains.k_f:=fast"),
     "-p observer:observer.gains.k_f:=fast: observer.gains.k_f: must be a number, got str"),
    (("-p", "observer:observer.gains.k_f:=-1"),
     "-p observer:observer.gains.k_f:=-1: observer.gains.k_f: must be > 0, got -1"),
    (("-p", "sensors:observer.gains.k_f:=8.0"),
     "observer.gains.k_f: node 'sensors' has no such parameter (its sections: actuators,"),
    (("-p", "plant:stale_ticks:=5"), "stale_ticks: node 'plant' has no such parameter"),
    (("-p", "observer:stale_ticks:=0"), "stale_ticks: must be an integer >= 1, got 0"),
    (("--set", "scenario.sed=3"),
     "--set scenario.sed=3: scenario.sed: unknown field (did you mean 'seed'?)"),
    (("--set", "scenario.seed=3.5"), "scenario.seed: must be an integer, got float 3.5"),
    (("--set", "nothing.x=1"), "nothing.x: no node of the graph reads the section 'nothing'"),
    (("-p", "observer.gains.k_f=8"), "expected NODE:PARAM:=VALUE"),
    (("--set", "seed=3"), "--set seed=3: expected SECTION.FIELD=VALUE"),
    (("--params-file", f"controller={RETUNED}"),
     f"{RETUNED}: no parameters for node 'controller' (its keys: /**/observer"),
])
def test_a_bad_override_stops_the_launch_naming_argument_or_file_and_field(args, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        _check(*args)


def test_a_bad_value_in_a_params_file_names_the_file_and_the_field(tmp_path):
    bad = tmp_path / "observer_bad.yaml"
    bad.write_text("/**/observer:\n  ros__parameters:\n    observer:\n      gains: {k_m: 0.0}\n")
    with pytest.raises(ConfigError, match=re.escape(f"{bad}: observer.gains.k_m: must be > 0")):
        _check("--params-file", f"observer={bad}")


def test_overrides_keep_their_order_and_the_files_number_kinds():
    checked = _check("-p", "observer:observer.gains.k_f:=8", "--params-file", f"observer={RETUNED}",
                     "--set", "scenario.seed=3")
    assert [(o.node, o.name, o.value) for o in checked] == [
        ("observer", "observer.gains.k_f", 8.0),                   # a float, as its file has it
        ("observer", "observer.thresholds.m_ext_c", [1.0, 1.0, 1.0]),
        ("observer", "observer.thresholds.tau_ext_star", [1.0, 1.0, 1.0, 1.0, 0.8, 0.8, 0.6]),
        ("/**", "scenario.seed", 3)]
    assert type(checked[0].value) is float
    assert overrides.scenario(checked, SCENARIO).seed == 3


def test_launch_parses_the_overrides_the_namespace_and_quiet(monkeypatch):
    seen = []
    monkeypatch.setattr(launch, "launch", lambda opts: seen.append(opts) or 0)
    assert cli.main(["launch", str(SCENARIO), "--no-record", "--set", "scenario.seed=3",
                     "-p", "scene:scene.rate:=50", "--namespace", "/robot2", "--quiet"]) == 0
    assert [o.source for o in seen[0].overrides] == ["--set scenario.seed=3",
                                                    "-p scene:scene.rate:=50"]
    assert seen[0].namespace == "/robot2" and not seen[0].progress
    assert cli.main(["launch", str(SCENARIO), "--no-record"]) == 0 and seen[1].progress
    with pytest.raises(SystemExit):                 # argparse: not a namespace
        cli.main(["launch", str(SCENARIO), "--namespace", "robot2"])


# ------------------------------------------------------------------- delivery
@pytest.fixture
def launched(tmp_path):
    """Options as launch() passes them on: checked overrides written to their file, in
    namespace /robot2."""
    checked = _check("-p", "observer:observer.gains.k_f:=8", "--set", "scenario.seed=3")
    path = overrides.write(checked, tmp_path / "overrides.yaml", "/robot2")
    return LaunchOptions(scenario=SCENARIO, namespace="/robot2", overrides=tuple(checked),
                         overrides_file=path)


def test_the_overrides_file_is_keyed_by_node_and_passed_last_to_every_process(launched):
    doc = yaml.safe_load(launched.overrides_file.read_text())
    assert doc == {"/robot2/observer": {"ros__parameters": {"observer.gains.k_f": 8.0}},
                   "/**": {"ros__parameters": {"scenario.seed": 3}}}
    for processes in DEPLOYMENTS.values():
        for process in processes:
            cmd = command(process, launched)
            files = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--params-file"]
            assert files[-1] == str(launched.overrides_file)
            assert cmd[cmd.index("--ros-args") + 1:][:4] == [
                "-r", "__ns:=/robot2", "-r", f"{T.CLOCK.name}:=/robot2{T.CLOCK.name}"]


def _init(ctx: Context, args: list[str]) -> None:
    rclpy.init(context=ctx, args=args)


def test_an_override_reaches_its_node_alone_and_in_a_container_in_the_namespace(launched):
    ctx = Context()                                   # the flight container
    process = find_process("flight")
    _init(ctx, [process.name] + ros_args(process.nodes, launched))
    bus = container.LocalBus(process.local_topics())
    nodes = {n.get_name(): n for n in container.build(process, bus, context=ctx)}
    try:
        observer = nodes["observer"]
        assert observer.get_parameter("observer.gains.k_f").value == 8.0
        assert nodes["controller"].get_parameter("scenario.seed").value == 3
        assert not nodes["controller"].has_parameter("observer.gains.k_f")
        assert observer.get_fully_qualified_name() == "/robot2/observer"
        assert observer.out.pub[T.OBSERVER_STATUS.name].topic_name == "/robot2/observer/status"
        assert T.OBSERVER_STATUS.name in bus.subscribers         # the bus: catalog names
        taken = {s.topic_name for n in nodes.values() for s in n.subscriptions}
        assert taken >= {"/robot2/sensors/joint_states", "/robot2/clock"}   # clock remapped
    finally:
        for node in nodes.values():
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    ctx = Context()                                   # per-node: the observer's own process
    _init(ctx, node_command(OBSERVER, launched))
    from nodes.observer import ObserverNode
    node = ObserverNode(context=ctx)
    try:
        assert node.get_parameter("observer.gains.k_f").value == 8.0
        assert node.get_parameter("scenario.seed").value == 3
        assert node.get_fully_qualified_name() == "/robot2/observer"
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
