"""Command-line manners: every ``--help`` shows an example; ``echo``, ``hz`` and ``record``
say what they wait for; every command and every node stops on SIGINT and on SIGTERM
without a traceback, with the exit codes the README documents (a command 130 or 143,
128 + the signal; a node 0: stopping is how a node ends).

A signal is sent once the process is *ready*: its node is in the ROS graph (the handlers
are in place before rclpy is initialised), or it printed the line that says it started.
"""
from __future__ import annotations

import re
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

import analysis_bag
from graph_harness import BIN, Harness
from sim_bridge.config import CONFIG_DIR
from tools import cli
from tools.graph import FOXGLOVE, GRAPH, RECORDER
from tools.launch import LaunchOptions, node_command

SCENARIO = CONFIG_DIR / "scenarios" / "plant_free_drift.yaml"
LONG = CONFIG_DIR / "scenarios" / "contact_free_long.yaml"     # 30 s: no node ends first


def test_every_command_help_shows_an_example(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    listed = re.search(r"\{([a-z,-]+)\}", capsys.readouterr().out).group(1).split(",")
    commands = [[c] for c in listed] + [["bag", "recover"]]
    assert set(listed) | {"recover"} == set(cli.EXAMPLES)
    for argv in commands:
        with pytest.raises(SystemExit) as done:
            cli.main(argv + ["--help"])
        out = capsys.readouterr().out
        assert done.value.code == 0 and f"example:\n  freeflyer {' '.join(argv)}" in out, argv


@dataclass
class Proc:
    name: str
    cmd: list[str]
    signum: int
    ready: str                  # a node name in the graph, or a line of its output
    expect: tuple[str, ...] = ()  # lines (parts) its output must hold
    code: int | None = None

    def start(self, tmp: Path) -> None:
        self.log = tmp / f"{self.name}.log"
        self.proc = subprocess.Popen(self.cmd, stdout=self.log.open("w"),
                                     stderr=subprocess.STDOUT)
        self.sent = False

    def output(self) -> str:
        return self.log.read_text()

    def is_ready(self, nodes: set[str]) -> bool:
        pid_node = self.ready.format(pid=self.proc.pid)
        return pid_node in nodes or self.ready in self.output()


def run_all(procs: list[Proc], tmp: Path, timeout: float = 150.0) -> None:
    """Start every process, signal each once ready (and its expected lines out), wait."""
    h = Harness("manners")
    try:
        for p in procs:
            p.start(tmp)
        deadline = time.monotonic() + timeout
        while any(p.proc.poll() is None for p in procs) and time.monotonic() < deadline:
            h.spin_until(lambda: False, 0.2)
            nodes = {name for name, _ in h.node.get_node_names_and_namespaces()}
            for p in procs:
                text = p.output()
                if not p.sent and p.is_ready(nodes) and all(e in text for e in p.expect):
                    p.proc.send_signal(p.signum)
                    p.sent = True
    finally:
        for p in procs:
            if p.proc.poll() is None:
                p.proc.kill()
            p.code = p.proc.wait()
        h.close()


def check(procs: list[Proc], code) -> None:
    for p in procs:
        out = p.output()
        assert p.sent, f"{p.name} never got ready: {out[-2000:]}"
        assert p.code == code(p) and "Traceback" not in out, f"{p.name}: {p.code}\n{out[-3000:]}"
        for e in p.expect:
            assert e in out, f"{p.name}: no {e!r}"


@pytest.mark.graph
def test_every_command_stops_on_sigint_and_sigterm(tmp_path):
    """echo, hz, record (each waiting for a topic nobody publishes, and saying so after
    2 s), topics, replay (waiting for subscribers), foxglove, analyze (mid-run), launch and
    calibrate-thresholds (its run under way): 130 after SIGINT, 143 after SIGTERM, no
    traceback. (info, check-config, catalog, bag recover end too soon to be caught; they
    run in the same main().)"""
    small = analysis_bag.write_bag(tmp_path / "synthetic")
    ff = str(BIN / "freeflyer")
    INT, TERM = signal.SIGINT, signal.SIGTERM
    procs = [
        Proc("echo", [ff, "echo", "/nope", "--once", "--timeout", "120"], TERM,
             "freeflyer_echo_{pid}", ("waiting for /nope to be published",)),
        Proc("hz", [ff, "hz", "/nope", "--timeout", "120"], INT, "freeflyer_hz_{pid}",
             ("waiting for /nope to be published",)),
        Proc("record", [ff, "record", "--bag", str(tmp_path / "rec"), "--include", "/nope"],
             TERM, "recorder", ("waiting for /nope to be published",)),
        Proc("topics", [ff, "topics"], INT, "freeflyer_topics_{pid}"),
        Proc("replay", [ff, "replay", str(small), "--wait-subscribers", "1",
                        "--wait-timeout", "120"], TERM, "freeflyer_replay_{pid}",
             ("[replay] waiting for 1 subscriber per topic",)),
        Proc("foxglove", [ff, "foxglove", "--port", "0"], INT, FOXGLOVE.name),
        Proc("analyze", [ff, "analyze", str(small), "--out", str(tmp_path / "a")], TERM,
             "[analyze] computing metrics"),
        Proc("launch", [ff, "launch", str(SCENARIO), "--no-record"], INT, "[sim/plant]"),
        Proc("calibrate", [ff, "calibrate-thresholds", "--record", str(tmp_path / "cal")], TERM,
             "[sim/plant]"),
    ]
    run_all(procs, tmp_path)
    check(procs, lambda p: 128 + p.signum)
    assert "[recorder] bag closed" in procs[2].output()
    assert "[replay] interrupted before the first message" in procs[4].output()


@pytest.mark.graph
def test_every_node_stops_on_sigint_and_sigterm(tmp_path):
    """Every node's entry script alone (all of them at once: a graph that runs), stopped
    by SIGINT or SIGTERM in turn: exit code 0, no traceback, the recorder's bag closed.
    The two signals take one path (nodes.signals.note_stop), so each node gets one of
    them, and the recorder, whose shutdown closes a bag, both."""
    specs = GRAPH + (RECORDER, RECORDER, FOXGLOVE)
    procs = []
    for i, spec in enumerate(specs):
        name = spec.name + ("_2" if spec in specs[:i] else "")
        cmd = node_command(spec, LaunchOptions(scenario=LONG))
        cmd[0] = str(BIN / cmd[0])
        if spec is RECORDER:
            cmd += ["-p", f"recorder.bag:={tmp_path / name}", "-r", f"__node:={name}"]
        if spec is FOXGLOVE:
            cmd += ["-p", "foxglove.port:=0"]
        procs.append(Proc(name, cmd, (signal.SIGINT, signal.SIGTERM)[i % 2], name))
    assert {p.signum for p in procs if p.name.startswith("recorder")} == {
        signal.SIGINT, signal.SIGTERM}
    run_all(procs, tmp_path)
    check(procs, lambda p: 0)
    for p in procs:
        if p.name.startswith("recorder"):
            assert "[recorder] bag closed" in p.output(), p.name


SIGNAL_STORM = """
import signal, sys, time
from nodes.signals import STOP_SIGNALS, note_stop, stop_requested
for sig in STOP_SIGNALS:
    signal.signal(sig, lambda signum, _frame: note_stop(signum))
print("ready", flush=True)
while not stop_requested():
    time.sleep(0.001)
end = time.monotonic() + 1.0
while time.monotonic() < end:       # the storm goes on: every signal handled, none waited on
    pass
print("stopped", flush=True)
"""


def test_a_node_process_handles_a_storm_of_stop_signals_without_hanging():
    """note_stop takes no lock: a signal that comes while the handler of the one before runs
    (it runs between two bytecodes, inside whatever the main thread is doing) handles it
    again and returns (a threading.Event's lock made a recorder hang for good)."""
    import sys
    proc = subprocess.Popen([sys.executable, "-c", SIGNAL_STORM], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "ready"
    for _ in range(3000):
        try:
            proc.send_signal(signal.SIGTERM)
        except ProcessLookupError:
            break
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0 and out.strip() == "stopped"
