"""Every entry point keeps DDS on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE set before rclpy.init) and
takes the project's Fast DDS profile."""
from __future__ import annotations

import importlib
import io
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import rclpy

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
NODE_SCRIPTS = {name: target for name, target in SCRIPTS.items() if target.startswith("nodes.")}


class _Stop(Exception):
    pass


def _stop_at_init(monkeypatch) -> dict:
    """Unset the discovery range; make rclpy.init record the one it sees, then stop."""
    monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    seen = {}

    def fake_init(*args, **kwargs):
        seen["range"] = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
        raise _Stop

    monkeypatch.setattr(rclpy, "init", fake_init)
    return seen


@pytest.mark.parametrize("script", sorted(NODE_SCRIPTS))
def test_node_entry_point_sets_localhost_before_init(script, monkeypatch):
    module_name, func = NODE_SCRIPTS[script].split(":")
    main = getattr(importlib.import_module(module_name), func)
    seen = _stop_at_init(monkeypatch)
    with pytest.raises(_Stop):
        main([])
    assert seen["range"] == "LOCALHOST"


def test_a_console_script_ends_its_process_with_mains_code_and_its_output_flushed():
    """nodes.signals.script: main's code is the process's, what it printed is out (the
    interpreter's teardown skipped: os._exit)."""
    code = ("from nodes.signals import script\n"
            "def main(args):\n"
            "    print('done', args, end='')\n"
            "    return 3\n"
            "script(main)(['a'])\n"
            "print('not reached')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, timeout=60)
    assert (out.returncode, out.stdout) == (3, "done ['a']"), out


def test_an_explicit_choice_is_respected(monkeypatch):
    from msgs_py.topics import DDS_PROFILE
    from nodes.process import PROFILES_VAR, ensure_dds_environment
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", PROFILES_VAR: "/mine.xml"}
    ensure_dds_environment(env)
    assert env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", PROFILES_VAR: "/mine.xml"}
    env = {}
    ensure_dds_environment(env)
    assert env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", PROFILES_VAR: str(DDS_PROFILE)}


def test_fast_dds_reads_the_projects_profile_without_an_error():
    """A process that creates a reliable publisher with the profile (msgs_py/fastdds.xml):
    Fast DDS parses it without its XMLPARSER errors (which a broken profile prints, and is
    then ignored: the writers would keep their 3 s heartbeat)."""
    from msgs_py.topics import DDS_PROFILE
    from nodes.process import PROFILES_VAR
    code = ("import rclpy; from rclpy.node import Node; from std_msgs.msg import String; "
            "rclpy.init(); n = Node('profile_check'); n.create_publisher(String, 'p', 10); "
            "n.destroy_node(); rclpy.shutdown(); print('created')")
    env = {**os.environ, PROFILES_VAR: str(DDS_PROFILE)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "created", out.stderr
    assert "XMLPARSER" not in out.stderr and "Error" not in out.stderr, out.stderr


def test_launcher_gives_children_localhost_and_the_dds_profile(monkeypatch):
    from msgs_py.topics import DDS_PROFILE
    from nodes.process import PROFILES_VAR
    from tools import launch
    monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    monkeypatch.delenv(PROFILES_VAR, raising=False)
    captured = {}

    def fake_start(spec, opts, env, out, reports=None):
        captured[spec.name] = (env.get("ROS_AUTOMATIC_DISCOVERY_RANGE"), env.get(PROFILES_VAR))
        raise _Stop

    monkeypatch.setattr(launch, "start", fake_start)
    with pytest.raises(_Stop):
        launch.launch(launch.LaunchOptions(
            scenario=REPO / "config" / "scenarios" / "plant_free_drift.yaml"))
    assert set(captured.values()) == {("LOCALHOST", str(DDS_PROFILE))}


@pytest.mark.parametrize("argv", [["topics"], ["echo", "/clock"], ["hz", "/clock"]])
def test_cli_tools_set_localhost_before_init(argv, monkeypatch):
    from tools import cli
    seen = _stop_at_init(monkeypatch)
    with pytest.raises(_Stop):
        cli.main(argv)
    assert seen["range"] == "LOCALHOST"


@pytest.mark.parametrize("name", ["sim", "flight", "graph"])
def test_a_container_sets_localhost_before_init(name, monkeypatch):
    from tools import container
    seen = _stop_at_init(monkeypatch)
    with pytest.raises(_Stop):
        container.main([name, "--ros-args", "--params-file",
                        str(REPO / "config" / "scenarios" / "plant_free_drift.yaml")])
    assert seen["range"] == "LOCALHOST"


def test_replay_sets_localhost_before_init(monkeypatch, tmp_path):
    from rclpy.serialization import serialize_message
    from msgs_py import bag, convert, topics as T
    from tools import cli
    path = tmp_path / "one.mcap"
    with bag.BagWriter(path) as w:
        ch = w.add_topic(T.TRUTH_COM.name, T.TRUTH_COM.type_name, [T.TRUTH_COM.qos])
        import numpy as np
        w.write(ch, 0, serialize_message(convert.point_msg(0, "world", np.zeros(3))))
    seen = _stop_at_init(monkeypatch)
    with pytest.raises(_Stop):
        cli.main(["replay", str(path), "--rate", "max"])
    assert seen["range"] == "LOCALHOST"


def test_run_gives_the_node_localhost(monkeypatch):
    import os
    from tools import cli
    monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    seen = {}

    def fake_exec(file, args):
        seen["range"] = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
        raise _Stop

    monkeypatch.setattr(os, "execvp", fake_exec)
    with pytest.raises(_Stop):
        cli.main(["run", "observer"])
    assert seen["range"] == "LOCALHOST"


@pytest.mark.parametrize("extra", [[], ["--processes", "sim-flight"], ["--processes", "per-node"],
                                   ["--composed", "--no-record"],
                                   ["--processes", "one", "--no-record"]])
def test_record_in_process_needs_processes_one_and_a_bag(extra, capsys):
    from tools import cli
    scenario = str(REPO / "config" / "scenarios" / "plant_free_drift.yaml")
    assert cli.main(["launch", scenario, "--record-in-process", *extra]) == 2
    assert "--record-in-process needs --processes one (or --composed) and a bag" in \
        capsys.readouterr().err


@pytest.mark.parametrize("processes", ["per-node", "one"])
def test_topics_between_containers_needs_sim_flight(processes, capsys):
    from tools import cli
    scenario = str(REPO / "config" / "scenarios" / "plant_free_drift.yaml")
    assert cli.main(["launch", scenario, "--processes", processes,
                     "--topics-between-containers"]) == 2
    assert "--topics-between-containers needs --processes sim-flight" in capsys.readouterr().err


@pytest.mark.parametrize("processes,first,records", [("sim-flight", "recorder", False),
                                                     ("per-node", "recorder", False),
                                                     ("one", "graph", True)])
def test_only_the_one_process_launch_records_in_process(processes, first, records, monkeypatch,
                                                        tmp_path):
    """The one process records with --record-in-process (no recorder process); the launcher
    refuses the option for the other deployments (LaunchOptions.check)."""
    from tools import launch
    started = []

    def fake_start(process, opts, env, out, reports=None):
        started.append((process.name, "--record" in launch.command(process, opts)))
        raise _Stop

    monkeypatch.setattr(launch, "start", fake_start)
    opts = launch.LaunchOptions(scenario=REPO / "config" / "scenarios" / "plant_free_drift.yaml",
                                bag=tmp_path / "bag", processes=processes, record_in_process=True)
    if not records:
        with pytest.raises(launch.LaunchError, match="--record-in-process needs"):
            launch.launch(opts, io.StringIO())
        opts.record_in_process = False
    with pytest.raises(_Stop):
        launch.launch(opts, io.StringIO())
    assert started == [(first, records)]
