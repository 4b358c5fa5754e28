"""The live view: ``freeflyer launch --foxglove`` serves the graph to a Foxglove client.

A client written from the protocol's spec (tests/foxglove_client.py, not the
server's library) connects on loopback while a short lockstep scenario runs,
gets ``serverInfo`` and the advertisement of every catalog topic (ros2msg
schema as the bags have it, cdr), subscribes to ``/clock`` and
``/observer/status`` and decodes what it receives from the advertised schema
text alone. The run must still complete in lockstep without a time-out. A
client that stops reading loses messages in the server, which the bridge
counts, while it goes on taking them. The shipped layout
(docs/foxglove_layout.json) is the one tools/foxglove_layout.py builds.
"""
from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from foxglove_client import connected
from graph_harness import Harness
from msgs_py import topics as T
from msgs_py.bag.schema import message_definition
from msgs_py.codecs import MarkersCodec
from msgs_py.convert import stamp_ns
from flight.observer import load_observer
from nodes.foxglove_bridge import load_options
from sim_bridge.signals import Marker
from tools.foxglove_layout import LAYOUT_FILE, layout_text
from tools.graph import FOXGLOVE
from tools.launch import LaunchOptions, node_command

BIN = Path(sys.executable).parent
SCENARIO = Path(__file__).parent.parent / "config" / "scenarios" / "observer_validation.yaml"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_server_binds_loopback_unless_told_otherwise():
    assert load_options().host == "127.0.0.1"
    cmd = node_command(FOXGLOVE, LaunchOptions(scenario=None))
    assert "foxglove.yaml" in " ".join(cmd) and not any("foxglove.host" in a for a in cmd)
    cmd = node_command(FOXGLOVE, LaunchOptions(scenario=None, foxglove_host="0.0.0.0",
                                               foxglove_port=9000))
    assert cmd[-4:] == ["-p", "foxglove.port:=9000", "-p", "foxglove.host:=0.0.0.0"]


@pytest.mark.graph
def test_a_port_in_use_is_a_one_line_error_naming_the_parameters():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        res = subprocess.run([str(BIN / "freeflyer"), "foxglove", "--port", str(port)],
                             capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stdout + res.stderr
    assert (f"configuration error: foxglove.host, foxglove.port: cannot serve on "
            f"127.0.0.1:{port}") in res.stdout


def _values(node):
    """Every series expression (``value``) of a layout, depth first."""
    if isinstance(node, dict):
        for key, child in node.items():
            if key == "value" and isinstance(child, str):
                yield child
            else:
                yield from _values(child)
    elif isinstance(node, list):
        for child in node:
            yield from _values(child)


def test_a_robots_layout_draws_its_namespaces_topics(tmp_path):
    """``python -m tools.foxglove_layout --namespace /robot2``: every path a catalog topic of
    /robot2 (as launch --namespace names them), the same panels as the default one's."""
    from tools.foxglove_layout import main
    out = tmp_path / "robot2.json"
    assert main(["--namespace", "/robot2", "-o", str(out)]) == 0
    values = list(_values(json.loads(out.read_text())))
    assert values and all(v.startswith("/robot2/") for v in values)
    assert {v.split(".")[0].removeprefix("/robot2") for v in values} <= set(T.CATALOG)
    assert out.read_text().replace("/robot2/", "/") == LAYOUT_FILE.read_text()
    with pytest.raises(SystemExit):
        main(["--namespace", "robot 2", "-o", str(out)])


def test_the_layout_file_is_current_and_draws_catalog_topics_and_the_thresholds():
    text = LAYOUT_FILE.read_text()
    assert text == layout_text(), f"{LAYOUT_FILE} is stale: python -m tools.foxglove_layout"
    doc = json.loads(text)
    values = list(_values(doc))
    assert {v.split(".")[0] for v in values} <= set(T.CATALOG)
    scene = doc["content"]["items"][0]["content"]
    assert scene["panelType"] == "ThreeDee" and list(scene["config"]["topics"]) == \
        [T.SCENE_MARKERS.name] and scene["config"]["fixedFrame"] == "world"
    cfg = load_observer()
    for eps in set(cfg.threshold_m.tolist()) | set(cfg.threshold_tau.tolist()):
        assert sum(v.endswith(f".@add({eps:g})") or v.endswith(f".@add({-eps:g})")
                   for v in values) >= 2, eps
    for topic in (T.TRUTH_CONTACT, T.OBSERVER_CONTACT):
        assert {f"{topic.name}.wrench.force.{a}" for a in "xyz"} <= set(values)
    assert f"{T.CONTROL_MODE.name}.data" in values


@pytest.mark.graph
def test_a_foxglove_client_gets_the_catalog_and_decodes_live_messages():
    port = _free_port()
    launch = subprocess.Popen([str(BIN / "freeflyer"), "launch", str(SCENARIO), "--no-record",
                               "--foxglove", "--foxglove-port", str(port)],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with connected(f"ws://127.0.0.1:{port}", timeout=30.0) as client:
            assert client.receive_until(lambda: len(client.channels) >= len(T.CATALOG), 10.0)
            assert client.server_info["name"] == "freeflyer"
            assert "time" in client.server_info["capabilities"]
            assert set(client.channels) == set(T.CATALOG)
            for name, topic in T.CATALOG.items():
                c = client.channels[name]
                assert (c["encoding"], c["schemaName"], c["schemaEncoding"]) == \
                    ("cdr", topic.type_name, "ros2msg"), name
                assert c["schema"] == message_definition(topic.type_name).text, name
            client.subscribe(T.CLOCK.name, T.OBSERVER_STATUS.name)
            assert client.receive_until(lambda: all(
                len(client.messages.get(t, [])) >= 50
                for t in (T.CLOCK.name, T.OBSERVER_STATUS.name)), 60.0), \
                {t: len(m) for t, m in client.messages.items()}
        clocks = [(t, client.decode(T.CLOCK.name, data))
                  for t, data in client.messages[T.CLOCK.name]]
        for log_time, msg in clocks:       # log time = the simulation time it carries
            assert log_time == msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        assert [t for t, _ in clocks] == sorted(t for t, _ in clocks)
        for log_time, data in client.messages[T.OBSERVER_STATUS.name]:
            msg = client.decode(T.OBSERVER_STATUS.name, data)
            assert msg.status[0].name == "collision_observer"
            assert log_time == msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert client.times and client.times[-1] > 0     # the server's clock: simulation time
        out, _ = launch.communicate(timeout=300)
    finally:
        if launch.poll() is None:
            launch.kill()
            launch.communicate()
    assert launch.returncode == 0, out
    assert "lockstep timeouts 0" in out, out
    assert f"Foxglove WebSocket server on ws://127.0.0.1:{port}" in out


def _bridge_reports(h: Harness) -> dict[int, dict[str, str]]:
    """The bridge's /diagnostics key/values by stamp [ns] (its own status only)."""
    reports: dict[int, dict[str, str]] = {}

    def on_diag(msg):
        for s in msg.status:
            if s.name == "foxglove":
                reports[stamp_ns(msg.header.stamp)] = {kv.key: kv.value for kv in s.values}
    h.node.create_subscription(T.DIAGNOSTICS.type, T.DIAGNOSTICS.name, on_diag,
                               T.DIAGNOSTICS.qos)
    return reports


def _taken(report: dict[str, str]) -> int:
    return int(report["messages_forwarded"]) + int(report["messages_lost"])


@pytest.mark.graph
def test_a_client_that_stops_reading_loses_messages_in_the_server_and_they_are_counted():
    """3000 scenes of 7 kB published far faster than a client that never reads takes them
    (21 MB): its socket buffers fill, then its queue (256 messages here), whose oldest the
    server drops and notices, which the bridge counts. The bridge itself took, or counted
    as lost in DDS, every message published once its reader was matched (between its
    report at a whole second after its first one and at the end; a report at each simulated
    second: every 200 ticks)."""
    port, n, tick_ns = _free_port(), 3000, 5_000_000
    bridge = subprocess.Popen([str(BIN / "freeflyer-foxglove"), "--ros-args", "--params-file",
                               str(Path(__file__).parent.parent / "config" / "foxglove.yaml"),
                               "-p", f"foxglove.port:={port}", "-p", "foxglove.backlog:=256"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    h = Harness()
    try:
        reports = _bridge_reports(h)
        pub = h.node.create_publisher(T.SCENE_MARKERS.type, T.SCENE_MARKERS.name,
                                      T.SCENE_MARKERS.qos)
        markers = tuple(Marker("base", k, "cube", np.array([0.0, 0.0, k]), np.array([0, 0, 0, 1.0]),
                               np.ones(3), (1.0, 1.0, 1.0, 1.0)) for k in range(30))
        codec = MarkersCodec()

        def publish(tick: int) -> None:
            pub.publish(codec.encode(tick * tick_ns, markers))

        with connected(f"ws://127.0.0.1:{port}", timeout=30.0) as client:
            assert client.receive_until(lambda: T.SCENE_MARKERS.name in client.channels, 10.0)
            client.subscribe(T.SCENE_MARKERS.name)
            # Until the bridge takes one and its report comes: each message a second later,
            # so a report lost while this /diagnostics reader was not yet matched is followed
            # by another (the bridge reports once per simulated second it sees).
            deadline, base = time.monotonic() + 20.0, 0
            while not reports and time.monotonic() < deadline:
                publish(base)
                base += 200
                h.spin_until(lambda: bool(reports), 0.1)
            h.spin_until(lambda: False, 1.0)
            publish(base)
            assert h.spin_until(lambda: base * tick_ns in reports, 10.0), reports
            for tick in range(base + 1, base + 1 + n):
                publish(tick)
                if tick % 100 == 0:
                    h.spin_until(lambda: False, 0.05)
            h.spin_until(lambda: False, 1.0)        # the bridge drains what is queued
            end = base + (n // 200 + 2) * 200
            publish(end)
            assert h.spin_until(lambda: end * tick_ns in reports, 20.0), reports
        last = reports[end * tick_ns]
        print(f"the bridge's counters: {last}")
        assert _taken(last) - _taken(reports[base * tick_ns]) == n + 1
        assert last["slow_client_notices"] != "0"
    finally:
        h.close()
        bridge.send_signal(signal.SIGINT)
        out, _ = bridge.communicate(timeout=20)
    assert bridge.returncode == 0, out
