"""``freeflyer launch SCENARIO.yaml``: start the graph, one process per node.

Every node of :data:`tools.graph.GRAPH` is started as its own process with its
parameter files and the scenario (``--ros-args --params-file``). Their output
is printed line by line with a ``[node]`` prefix. The run ends when the plant
reaches the scenario's end time (it exits 0), on Ctrl-C / SIGTERM, or when a
node dies; then every node is stopped (SIGINT, then SIGTERM, then SIGKILL
after grace periods) and a summary is printed. With a bag path the recorder
(``freeflyer-recorder``) is started first and records every topic; it is
stopped last with the others, with SIGINT, so the bag is finalized.

Exit code 0 if the plant finished the scenario, no node died before it and the
recorder closed its bag; 1 if a node died, or the recorder (or, after an
interrupt, any node) did not stop cleanly; 130 if interrupted. A
flight-software node that had to be killed after a completed scenario (it
ignored SIGINT and SIGTERM: a hang in its shutdown; it prints its threads'
stacks on ``nodes.runtime.STACK_DUMP_SIGNAL`` first) is reported as a WARNING:
its outputs are all in the bag, as ``ros2 launch`` treats it.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from nodes.runtime import STACK_DUMP_SIGNAL, ensure_localhost_discovery
from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import (check_fault_targets, load_actuators, load_plant, load_robot,
                               load_scenario, load_sensors)
from tools.graph import GRAPH, RECORDER, TIMEKEEPER, NodeSpec

STOP_GRACE = 5.0   # [s] per escalation step (SIGINT -> SIGTERM -> SIGKILL)
STACK_DUMP_WAIT = 0.5   # [s] for a hung node's stacks to reach its log before the SIGKILL
#: Watchdog threshold of every node in realtime mode (nodes/health.py): the plant does not
#: wait there, and a graph that lags behind the wall clock (start-up, a loaded host: seen
#: 0.25 s) is late, not dead; 200 ticks (1 s simulated at 200 Hz) still tells a dead node
#: within a second. Lockstep keeps the nodes' own (3, the allocator 4): deterministic there.
REALTIME_STALE_TICKS = 200
CLEAN_STOP_CODES = (-signal.SIGINT, 130, -signal.SIGTERM)   # a node we stopped, stopping


@dataclass
class Running:
    spec: NodeSpec
    proc: subprocess.Popen
    reader: threading.Thread
    returncode: int | None = None
    stopped_by_us: bool = False


@dataclass
class LaunchOptions:
    scenario: Path
    realtime: bool = False
    rate: float = 1.0
    composed: bool = False    # all nodes in one process (tools/composed.py)
    record_in_process: bool = False   # composed: that process records too (no recorder process)
    bag: Path | None = None   # record every topic there (None: no recorder)
    config_dir: Path = CONFIG_DIR
    extra_args: dict[str, list[str]] = field(default_factory=dict)   # node -> extra ros args

    @property
    def records_in_process(self) -> bool:
        """The composed process records (and no recorder process is started)."""
        return self.composed and self.record_in_process and self.bag is not None


def validate_files(opts: LaunchOptions) -> None:
    """Fail before starting anything if a parameter file is bad (message names file and field)."""
    scenario = load_scenario(opts.scenario)
    cfg = opts.config_dir
    load_robot(cfg / "robot.yaml")
    check_fault_targets(scenario, load_actuators(cfg / "actuators.yaml"))
    load_sensors(cfg / "sensors.yaml")
    load_plant(cfg / "plant.yaml")


#: The one process of ``--composed`` (it ends, like the plant, at the scenario's end).
COMPOSED = NodeSpec("composed", sys.executable, "", ())


def command(spec: NodeSpec, opts: LaunchOptions) -> list[str]:
    if spec is COMPOSED:
        extra = ["--realtime", "--rate", str(opts.rate)] if opts.realtime else []
        if opts.records_in_process:
            extra += ["--bag", str(opts.bag)]
        return [sys.executable, "-m", "tools.composed", str(opts.scenario)] + extra
    args = [spec.script, "--ros-args"]
    for name in spec.params:
        args += ["--params-file", str(opts.config_dir / name)]
    args += ["--params-file", str(opts.scenario)]
    if spec.sim_time:
        args += ["-p", "use_sim_time:=true"]
    if spec.name == TIMEKEEPER and opts.realtime:
        args += ["-p", "plant.mode:=realtime", "-p", f"plant.realtime_factor:={opts.rate}"]
    if spec.sim_time and opts.realtime:
        args += ["-p", f"stale_ticks:={REALTIME_STALE_TICKS}"]
    if spec.name == TIMEKEEPER and opts.bag is not None:
        args += ["-p", "plant.wait_for_recorder:=true"]
    if spec is RECORDER:
        args = [spec.script, "--ros-args", "-p", f"recorder.bag:={opts.bag}",
                "-p", "recorder.catalog:=true"]
    return args + opts.extra_args.get(spec.name, [])


def _pump(prefix: str, stream, out) -> None:
    for line in iter(stream.readline, ""):
        out.write(f"[{prefix}] {line}")
        out.flush()
    stream.close()


def start(spec: NodeSpec, opts: LaunchOptions, env: dict, out) -> Running:
    bindir = Path(sys.executable).parent
    cmd = command(spec, opts)
    script = bindir / cmd[0]
    cmd[0] = str(script) if script.exists() else cmd[0]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, start_new_session=True, bufsize=1)
    reader = threading.Thread(target=_pump, args=(spec.name, proc.stdout, out), daemon=True)
    reader.start()
    return Running(spec, proc, reader)


def stop_all(running: list[Running]) -> None:
    """SIGINT every live node, then escalate to SIGTERM and SIGKILL after grace periods
    (before SIGKILL, a node still alive is asked to print its stacks)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        live = [r for r in running if r.proc.poll() is None]
        if not live:
            break
        if sig == signal.SIGKILL:
            for r in live:
                _signal(r, STACK_DUMP_SIGNAL)
            time.sleep(STACK_DUMP_WAIT)
        for r in live:
            r.stopped_by_us = True
            _signal(r, sig)
        deadline = time.monotonic() + STOP_GRACE
        while time.monotonic() < deadline and any(r.proc.poll() is None for r in live):
            time.sleep(0.05)
    for r in running:
        r.returncode = r.proc.wait()
        r.reader.join(timeout=2.0)


def _signal(r: Running, sig: int) -> None:
    try:
        os.killpg(r.proc.pid, sig)
    except ProcessLookupError:
        pass


def launch(opts: LaunchOptions, out=sys.stdout) -> int:
    validate_files(opts)
    env = dict(os.environ)
    ensure_localhost_discovery(env)
    out.write(f"[launch] scenario {opts.scenario} | nodes: "
              f"{', '.join(s.name for s in GRAPH)}{' (composed)' if opts.composed else ''} | ROS_DOMAIN_ID="
              f"{env.get('ROS_DOMAIN_ID', '0')} | discovery {env['ROS_AUTOMATIC_DISCOVERY_RANGE']}\n")
    interrupted = []

    def on_signal(signum, _frame):
        interrupted.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    running: list[Running] = []
    died: list[Running] = []
    try:
        recorder = (RECORDER,) if opts.bag is not None and not opts.records_in_process else ()
        for spec in recorder + ((COMPOSED,) if opts.composed else GRAPH):
            running.append(start(spec, opts, env, out))
        while not interrupted:
            ended = [r for r in running if r.proc.poll() is not None]
            keeper_done = any(_keeps_time(r) and r.proc.returncode == 0 for r in ended)
            died = [r for r in ended if not (_keeps_time(r) and r.proc.returncode == 0)]
            if keeper_done or died:
                break
            time.sleep(0.05)
    finally:
        # The graph first, the recorder last: it still takes what they sent before stopping.
        stop_all([r for r in running if r.spec is not RECORDER])
        stop_all([r for r in running if r.spec is RECORDER])
        for s, handler in old.items():
            signal.signal(s, handler)
    wall = time.monotonic() - t0
    code = _summary(running, died, interrupted, wall, out)
    if opts.bag is not None:
        out.write(f"[launch] bag: {opts.bag}\n")
    return code


def _keeps_time(r: Running) -> bool:
    return r.spec.name in (TIMEKEEPER, COMPOSED.name)


def _summary(running: list[Running], died: list[Running], interrupted: list, wall: float,
             out) -> int:
    out.write(f"[launch] run ended after {wall:.1f} s wall"
              f"{' (interrupted)' if interrupted else ''}\n")
    failed = False
    completed = not died and not interrupted and any(
        _keeps_time(r) and r.returncode == 0 for r in running)
    stragglers = []
    for r in running:
        if r in died:
            status, failed = f"DIED with exit code {r.returncode} before the scenario ended", True
        elif r.returncode == 0:
            status = "ok"
        elif r.stopped_by_us and r.returncode in CLEAN_STOP_CODES:
            status = f"stopped ({r.returncode})"
        elif completed and r.spec is not RECORDER and r.returncode == -signal.SIGKILL:
            status = "killed: did not stop on SIGINT and SIGTERM (WARNING)"
            stragglers.append(r.spec.name)
        else:
            status, failed = f"exit code {r.returncode} when stopped", True
        out.write(f"[launch]   {r.spec.name:<14} {status}\n")
    if stragglers:
        out.write(f"[launch] WARNING: {', '.join(stragglers)} hung while stopping after the "
                  "scenario's end (their stacks above, printed before the kill); the run is "
                  "complete\n")
    if died:
        out.write(f"[launch] FAILED: {', '.join(r.spec.name for r in died)} died\n")
    if failed:
        return 1
    return 130 if interrupted else 0
