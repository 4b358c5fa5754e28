"""The launcher's stop escalation against a real process that ignores SIGINT and SIGTERM.

A hung node (stuck in its shutdown) is asked for its stacks, then killed; after a completed
scenario that is a WARNING for a flight-software node and a failure for the recorder (its bag
would not be finalized). Grace periods shortened for the test (0.3 s per step).
"""
from __future__ import annotations

import io
import subprocess
import sys
import threading

import pytest

from nodes.process import SCENARIO_END, STACK_DUMP_SIGNAL
from sim_bridge.config import CONFIG_DIR
from tools import launch
from tools.graph import GRAPH, RECORDER, Process

HUNG = f"""
import faulthandler, signal, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, signal.SIG_IGN)
faulthandler.register({int(STACK_DUMP_SIGNAL)}, all_threads=True)
print("ready", flush=True)
def stuck_in_shutdown():
    time.sleep(60)
stuck_in_shutdown()
"""


def _running(spec, code: str, out, ready: bool = True) -> launch.Running:
    """``code`` run as the process of node ``spec`` alone (the per-node deployment)."""
    process = Process(spec.name, (spec,), container=False)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            bufsize=1)
    if ready:                                     # its signal handlers are in place
        assert proc.stdout.readline() == "ready\n"
    reader = threading.Thread(target=launch._pump, args=(process, proc.stdout, out),
                              daemon=True)
    reader.start()
    return launch.Running(process, proc, reader)


@pytest.fixture
def quick(monkeypatch):
    monkeypatch.setattr(launch, "STOP_GRACE", 0.3)
    monkeypatch.setattr(launch, "STACK_DUMP_WAIT", 0.3)


def _plant_done(out) -> launch.Running:
    r = _running(GRAPH[0], "pass", out, ready=False)   # the timekeeper, exited 0 at the end
    r.proc.wait()
    return r


@pytest.mark.parametrize("spec, expected_code", [(GRAPH[2], 0), (RECORDER, 1)])
def test_a_node_hung_at_stop_prints_its_stacks_and_is_killed(quick, spec, expected_code):
    out = io.StringIO()
    plant, hung = _plant_done(out), _running(spec, HUNG, out)
    launch.stop_all([plant, hung])
    assert hung.returncode == -9
    log = out.getvalue()
    assert f"[{spec.name}] " in log and "in stuck_in_shutdown" in log     # its stack dump
    summary = io.StringIO()
    assert launch._summary([plant, hung], [], [], 1.0, summary) == expected_code
    text = summary.getvalue()
    if expected_code == 0:
        assert "killed: did not stop on SIGINT and SIGTERM (WARNING)" in text
        assert f"WARNING: {spec.name} hung while stopping" in text
    else:
        assert "exit code -9 when stopped" in text


def test_a_hung_node_fails_the_run_when_the_scenario_did_not_complete(quick):
    out = io.StringIO()
    plant, hung = _plant_done(out), _running(GRAPH[2], HUNG, out)
    launch.stop_all([plant, hung])
    assert launch._summary([plant, hung], [], [2], 1.0, io.StringIO()) == 1   # interrupted


PLANT_HUNG_AFTER_END = f"""
import faulthandler, signal, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, signal.SIG_IGN)
faulthandler.register({int(STACK_DUMP_SIGNAL)}, all_threads=True)
print("[INFO] [1.0] [plant]: {SCENARIO_END}2.000 s: 400 ticks in 3.00 s wall", flush=True)
time.sleep(60)                 # stuck in its shutdown (rclpy, DDS)
"""
WAITS_FOR_SIGINT = """
import time
try:
    time.sleep(60)
except KeyboardInterrupt:
    raise SystemExit(130)
"""


def test_a_plant_that_hangs_after_its_scenario_end_still_ends_the_run(quick, monkeypatch):
    """The plant printed its scenario-end line and then ignores every signal: END_GRACE later
    the run is over, the plant is killed with a WARNING, the launch exits 0."""
    plant, controller = (Process(s.name, (s,), container=False) for s in GRAPH[:1] + GRAPH[5:6])
    codes = {plant.name: PLANT_HUNG_AFTER_END, controller.name: WAITS_FOR_SIGINT}
    monkeypatch.setattr(launch, "DEPLOYMENTS", {"per-node": (plant, controller)})
    monkeypatch.setattr(launch, "command", lambda process, opts: [sys.executable, "-c",
                                                                   codes[process.name]])
    monkeypatch.setattr(launch, "END_GRACE", 0.5)
    out = io.StringIO()
    code = launch.launch(launch.LaunchOptions(
        scenario=CONFIG_DIR / "scenarios" / "plant_free_drift.yaml", processes="per-node",
        progress=False), out=out)
    log = out.getvalue()
    assert code == 0, log
    assert "plant          killed: did not stop on SIGINT and SIGTERM (WARNING)" in log
    assert f"{controller.name:<14} stopped" in log
    assert "WARNING: plant hung while stopping after the scenario's end" in log


def _catches(pid: int, sig: int) -> bool:
    """Has process ``pid`` a handler for ``sig`` (SigCgt of /proc/<pid>/status)?"""
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    return False


@pytest.mark.graph
def test_every_node_prints_its_stacks_on_the_stack_dump_signal():
    import signal
    import time
    from pathlib import Path

    from graph_harness import finish, node_process
    proc = node_process("sensors", Path(__file__).parent / "scenarios" / "lockstep_short.yaml")
    deadline = time.monotonic() + 60.0
    while not _catches(proc.pid, STACK_DUMP_SIGNAL) and time.monotonic() < deadline:
        assert proc.poll() is None
        time.sleep(0.05)
    proc.send_signal(STACK_DUMP_SIGNAL)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    code, out = finish(proc, timeout=30.0)
    # the dump (from wherever the node is: building itself or spinning), and it lives on
    assert code == 0 and "most recent call first" in out and "nodes/process.py" in out, \
        out[-2000:]


@pytest.mark.graph
def test_the_nodes_and_the_recorder_stop_when_the_launcher_is_killed(tmp_path):
    """SIGKILL of ``freeflyer launch`` (no chance to stop anything) still stops every process
    it started (the kernel's parent-death signal, SIGTERM), and the recorder
    finalizes its bag: no orphan keeps running, nothing recorded is lost."""
    import os
    import signal
    import time

    from msgs_py.bag import BagError, read_info
    from sim_bridge.config import CONFIG_DIR
    bag = tmp_path / "bag"
    launcher = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "launch",
         str(CONFIG_DIR / "scenarios" / "contact_free_long.yaml"), "--bag", str(bag)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)

    def chunks() -> int:
        try:
            return read_info(bag).chunk_count
        except (BagError, OSError):
            return 0
    deadline = time.monotonic() + 120.0
    while chunks() < 2:
        assert time.monotonic() < deadline and launcher.poll() is None, "no bag chunks"
        time.sleep(0.2)
    children = [int(p) for p in subprocess.run(["pgrep", "-P", str(launcher.pid)],
                                               capture_output=True, text=True).stdout.split()]
    assert len(children) == 3                       # the recorder, sim and flight
    launcher.send_signal(signal.SIGKILL)
    launcher.wait()
    deadline = time.monotonic() + 60.0       # a loaded machine: shutting down takes seconds
    alive = children
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [p for p in alive if os.path.exists(f"/proc/{p}")
                 and open(f"/proc/{p}/stat").read().split()[2] != "Z"]
    for p in alive:
        os.kill(p, signal.SIGKILL)
    assert not alive, f"still running 60 s after the launcher died: {alive}"
    info = read_info(bag)
    assert info.problem is None and info.message_count > 0     # the recorder closed its bag


STUCK_TEARDOWN = """
import os, sys, time
from rclpy.node import Node
from nodes import process

class Stuck(Node):
    def close_outputs(self):
        print("outputs closed", flush=True)

    def destroy_node(self):
        print("tearing down", flush=True)
        while True:         # as Fast DDS deleting a participant, seen hung at 100 % CPU
            pass

process.init_process()
process.destroy_nodes([Stuck("stuck_teardown")], timeout=1.0)
print("returned", flush=True)
"""


def test_a_process_whose_dds_teardown_hangs_exits_after_the_timeout_with_its_stacks():
    """nodes.process.destroy_nodes: the outputs are closed first (the recorder's bag), then a
    teardown that never returns ends the process (exit 1, every thread's stack printed) rather
    than leaving it spinning with nobody to stop it; a live launcher stops it first."""
    from nodes.process import TEARDOWN_TIMEOUT
    assert TEARDOWN_TIMEOUT > launch.END_GRACE + 2 * launch.STOP_GRACE
    proc = subprocess.run([sys.executable, "-c", STUCK_TEARDOWN], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr
    assert proc.stdout.split() == ["outputs", "closed", "tearing", "down"]
    assert "Timeout (0:00:01)" in proc.stderr and "destroy_node" in proc.stderr


FLUSH_AT_END = """
import sys
from rclpy.node import Node
from nodes import process, signals

class Done(Node):
    finished = True               # the scenario's end: spin_all returns at once

process.flush = lambda nodes, timeout: print("flush", timeout, flush=True) or True
if sys.argv[1] == "stopped":
    signals.note_stop(15)
process.run_nodes(lambda nodes: nodes.append(Done("flush_at_end")))
"""


@pytest.mark.parametrize("how", ["ended", "stopped"])
def test_a_process_waits_longer_for_its_last_acknowledgements_after_a_normal_end(how):
    """After the scenario's end the last messages get END_FLUSH_TIMEOUT to be acknowledged (a
    recorder lagging under load takes them); a stopped process, whose readers may be dead,
    FLUSH_TIMEOUT."""
    from nodes.process import END_FLUSH_TIMEOUT, FLUSH_TIMEOUT
    proc = subprocess.run([sys.executable, "-c", FLUSH_AT_END, how], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    want = END_FLUSH_TIMEOUT if how == "ended" else FLUSH_TIMEOUT
    assert proc.stdout.split() == ["flush", str(want)]
    assert launch.END_GRACE > END_FLUSH_TIMEOUT > FLUSH_TIMEOUT


def _catches(pid: int, signum: int) -> bool:
    """Has process ``pid`` a handler for ``signum`` (its SigCgt mask, /proc)?"""
    try:
        status = open(f"/proc/{pid}/status").read()
    except FileNotFoundError:
        return False
    caught = int(next(line for line in status.splitlines() if line.startswith("SigCgt:"))
                 .split()[1], 16)
    return bool(caught >> (signum - 1) & 1)


def test_a_container_stopped_while_it_imports_exits_143_without_a_traceback():
    """SIGTERM the moment a container can take it, while it is still importing rclpy and the
    nodes (a launch stopped as it starts): 143, as a stopped node, and no traceback."""
    import signal
    import time
    proc = subprocess.Popen([sys.executable, "-m", "tools.container", "flight"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30.0
    while not _catches(proc.pid, signal.SIGTERM) and time.monotonic() < deadline:
        time.sleep(0.001)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30.0)
    assert proc.returncode == 128 + signal.SIGTERM and "Traceback" not in out, out
