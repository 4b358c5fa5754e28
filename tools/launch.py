"""``freeflyer launch SCENARIO.yaml``: start the graph in the processes of a deployment.

``--processes`` picks a deployment of :data:`tools.graph.DEPLOYMENTS`:
``sim-flight`` (default: a simulator and a flight-computer container),
``per-node`` (every node its own entry script) or ``one`` (one container).
Each process is started with its nodes' parameter files and the scenario
(``--ros-args --params-file``, :func:`ros_args`). Their output is printed line
by line with a ``[node]`` prefix, ``[container/node]`` in a container
(:func:`line_prefix`). The run ends when the plant reaches the scenario's end
time (its process exits 0, or :data:`END_GRACE` after its scenario-end line if
it hangs in its shutdown), on Ctrl-C / SIGTERM, or when a process dies; then
every process is stopped (SIGINT, then SIGTERM, then SIGKILL after grace
periods) and a summary is printed. With a bag path the recorder
(``freeflyer-recorder``) is started first and records every topic; it is
stopped last with the others, with SIGINT, so the bag is finalized.

Before anything starts, the bag's path is checked (:func:`tools.bag.check_bag_path`:
writable, a warning if its disk is short of space for the scenario). When the recording
fails (disk full ...), the recorder's ERROR line ends the run as its reason, or, with
``keep_running_on_record_error``, the graph runs on to the scenario's end; what the
recorder dropped (it fell behind) is repeated in a WARNING at the end
(:class:`RunReports`).

Exit code 0 if the plant finished the scenario, no process died before it and
the recorder closed its bag; 1 if a process died (named; a container killed by
a scenario's ``node_crash`` fault names that node too), the recording failed, or
the recorder (or, after an interrupt, any process) did not stop cleanly; 130 or 143 if
interrupted by SIGINT or SIGTERM. A
flight-software process that had to be killed after a completed scenario (it
ignored SIGINT and SIGTERM: a hang in its shutdown; it prints its threads'
stacks on ``nodes.process.STACK_DUMP_SIGNAL`` first) is reported as a WARNING:
its outputs are all in the bag, as ``ros2 launch`` treats it.

Overrides (``-p NODE:PARAM:=VALUE``, ``--params-file NODE=FILE``, ``--set
SECTION.FIELD=VALUE``, :mod:`tools.overrides`) are checked with the files
before anything starts and passed to every process in one parameter file,
last. ``--namespace /robot2`` puts every node, the recorder and the live view
in that namespace (``-r __ns:=/robot2``; rclpy's sim-time subscription of
``/clock`` remapped to the robot's clock): a second graph beside the first in
one ROS domain, its topics under ``/robot2/``. Unless ``--quiet``, a progress
line every 2 s wall (:mod:`tools.progress`).

``freeflyer run NODE`` (:func:`run_command`) starts one node alone, with the
command line the launcher gives it plus the user's files and arguments.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Sequence

from msgs_py import names
from msgs_py.bag import BagError
from nodes.process import (LAUNCHER_VAR, SCENARIO_END, STACK_DUMP_SIGNAL,
                           ensure_dds_environment)
from nodes.recorder import DROPPED, FAILED
from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import ScenarioConfig, load_run, load_scenario
from tools.bag import check_bag_path
from tools.graph import (DEFAULT_DEPLOYMENT, DEPLOYMENTS, FOXGLOVE, GRAPH, RECORDER, TIMEKEEPER,
                         NodeSpec, Process, record_bundles)
from tools.progress import Console, Progress

STOP_GRACE = 5.0   # [s] per escalation step (SIGINT -> SIGTERM -> SIGKILL)
STACK_DUMP_WAIT = 0.5   # [s] for a hung node's stacks to reach its log before the SIGKILL
#: [s wall] The plant has this long to exit after its scenario-end line; then the run is over
#: and it is stopped like the others (a hang in its shutdown must not hold the launch).
END_GRACE = 10.0
#: Watchdog threshold of every node in realtime mode (nodes/health.py): the plant does not
#: wait there, and a graph that lags behind the wall clock (start-up, a loaded host: seen
#: 0.25 s) is late, not dead; 200 ticks (1 s simulated at 200 Hz) still tells a dead node
#: within a second. Lockstep keeps the nodes' own (3, the allocator 4): deterministic there.
REALTIME_STALE_TICKS = 200
CLEAN_STOP_CODES = (-signal.SIGINT, 130, -signal.SIGTERM)   # a node we stopped, stopping
#: The recorder's own process (every deployment but ``one --record-in-process``).
RECORDER_PROCESS = Process(RECORDER.name, (RECORDER,), container=False)
#: The live view's process (``--foxglove``).
FOXGLOVE_PROCESS = Process(FOXGLOVE.name, (FOXGLOVE,), container=False)


class LaunchError(Exception):
    """The launch (or ``freeflyer run``) cannot start: a one-line message, no traceback."""


@dataclass
class Running:
    process: Process
    proc: subprocess.Popen
    reader: threading.Thread
    returncode: int | None = None
    stopped_by_us: bool = False


@dataclass
class LaunchOptions:
    scenario: Path | None        # None only for ``freeflyer run`` of a node that needs none
    realtime: bool = False
    rate: float = 1.0
    processes: str = DEFAULT_DEPLOYMENT   # a key of tools.graph.DEPLOYMENTS
    record_in_process: bool = False   # --processes one: that process records too
    tick_bundles: bool = True     # sim-flight: the containers' topics to each other in bundles
    bag: Path | None = None   # record every topic there (None: no recorder)
    config_dir: Path = CONFIG_DIR
    params_files: tuple[Path, ...] = ()   # more parameter files, after the scenario
    extra_args: dict[str, list[str]] = field(default_factory=dict)   # node -> extra ros args
    foxglove: bool = False        # start the live view's server (nodes/foxglove_bridge.py)
    foxglove_port: int | None = None      # None: config/foxglove.yaml's
    foxglove_host: str | None = None      # None: config/foxglove.yaml's (loopback)
    max_bag_size: int = 0             # [bytes] split the bag's files (0: one file)
    max_bag_duration: float = 0.0     # [s simulated] split the bag's files (0: one file)
    keep_running_on_record_error: bool = False   # a failed recording does not stop the run
    namespace: str = names.DEFAULT        # every node's (and the recorder's, the live view's)
    overrides: tuple = ()         # tools.overrides.Override, in the order given
    overrides_file: Path | None = None    # where launch() wrote them (tools.overrides.write)
    progress: bool = True         # the progress line (--quiet: False)

    @property
    def records_in_process(self) -> bool:
        """The one process records (and no recorder process is started)."""
        return self.processes == "one" and self.record_in_process and self.bag is not None

    def check(self) -> None:
        """LaunchError (one line) for options that do not go together."""
        if self.processes not in DEPLOYMENTS:
            raise LaunchError(f"--processes: one of {', '.join(DEPLOYMENTS)}, got "
                              f"{self.processes!r}")
        if self.record_in_process and not self.records_in_process:
            raise LaunchError("--record-in-process needs --processes one (or --composed) and "
                              "a bag (not --no-record): only a process that hosts every node "
                              "can record without a recorder process")
        if not self.tick_bundles and self.processes != "sim-flight":
            raise LaunchError("--topics-between-containers needs --processes sim-flight: only "
                              "its two containers send each other tick bundles")
        try:
            names.check_namespace(self.namespace)
        except names.NamespaceError as exc:
            raise LaunchError(f"--namespace: {exc}") from None


def validate_files(opts: LaunchOptions) -> ScenarioConfig:
    """Fail before starting anything if a parameter file is bad (every bad field of every
    file at once, :func:`sim_bridge.schema.load_run`); returns the scenario, with the
    ``--set`` overrides of ``opts``."""
    scenario = load_run(opts.scenario, opts.config_dir)
    return launched_scenario(opts) if opts.overrides else scenario


def launched_scenario(opts: LaunchOptions) -> ScenarioConfig:
    """The scenario as the plant gets it: its file with the ``--set`` overrides of ``opts``."""
    if opts.overrides:
        from tools.overrides import scenario as overridden
        return overridden(opts.overrides, opts.scenario)
    return load_scenario(opts.scenario)


def scenario_features(opts: LaunchOptions) -> list[str]:
    """The catalog's scenario features (``Topic.only_with``, each the scenario field of its
    name: ``grasp``) that the launched scenario has: the recorder waits for their topics."""
    from msgs_py.topics import FEATURES
    scenario = launched_scenario(opts)
    return sorted(tag for tag in FEATURES if getattr(scenario, tag) is not None)


def namespace_args(namespace: str) -> list[str]:
    """The ROS arguments that put a process's nodes in ``namespace`` (none for ``/``): the
    catalog's relative names resolve there, and so does rclpy's sim-time ``/clock``."""
    from msgs_py.topics import CLOCK
    if namespace == names.DEFAULT:
        return []
    return ["-r", f"__ns:={namespace}", "-r", f"{CLOCK.name}:={CLOCK.resolved(namespace)}"]


def ros_args(specs: Sequence[NodeSpec], opts: LaunchOptions) -> list[str]:
    """The ROS arguments of a process running ``specs`` (one node, or a container's nodes).

    The namespace (:func:`namespace_args`); their parameter files (config/, each
    once, in graph order), the scenario and ``opts.params_files`` (later files
    override earlier ones, parameter by parameter), then the launch's overrides;
    ``use_sim_time`` for a node alone (in a container each node gets its own,
    tools/container.py); in realtime the plant's mode and the
    watchdogs' threshold (in a container they reach every node: the others
    read ``plant.*`` for the tick only, the plant has no watchdog); with a bag
    the plant waits for the recorder.
    """
    args = ["--ros-args"] + namespace_args(opts.namespace)
    for name in dict.fromkeys(f for spec in specs for f in spec.params):
        args += ["--params-file", str(opts.config_dir / name)]
    for path in ([opts.scenario] if opts.scenario else []) + list(opts.params_files) + (
            [opts.overrides_file] if opts.overrides_file else []):
        args += ["--params-file", str(path)]
    if len(specs) == 1 and specs[0].sim_time:
        args += ["-p", "use_sim_time:=true"]
    has_plant = any(spec.name == TIMEKEEPER for spec in specs)
    if opts.realtime and has_plant:
        args += ["-p", "plant.mode:=realtime", "-p", f"plant.realtime_factor:={opts.rate}"]
    if opts.realtime and any(spec.sim_time for spec in specs):
        args += ["-p", f"stale_ticks:={REALTIME_STALE_TICKS}"]
    if opts.bag is not None and has_plant:
        args += ["-p", "plant.wait_for_recorder:=true"]
    return args


def node_command(spec: NodeSpec, opts: LaunchOptions) -> list[str]:
    """The command line of one node run alone by its entry script (the recorder: no config
    file of its own nor the scenario; the launch's bag, the whole catalog and the graph's
    nodes as the producers it waits for, if a bag; the live view: its config file, the
    launch's port and address if given, no scenario)."""
    if spec in (RECORDER, FOXGLOVE):
        args = ["--ros-args"] + namespace_args(opts.namespace)
        for path in [opts.config_dir / f for f in spec.params] + list(opts.params_files):
            args += ["--params-file", str(path)]
    else:
        args = ros_args((spec,), opts)
    if spec is RECORDER and opts.bag is not None:
        expect = ",".join(spec.producer for spec in GRAPH)
        args += ["-p", f"recorder.bag:={opts.bag}", "-p", "recorder.catalog:=true",
                 "-p", f"recorder.expect:=[{expect}]"]
        for name, values in record_bundles(DEPLOYMENTS[opts.processes]).items():
            if values:
                args += ["-p", f"recorder.{name}:=[{','.join(values)}]"]
        args += split_args(opts)
        features = scenario_features(opts) if opts.scenario else []
        if features:
            args += ["-p", f"recorder.expect_with:=[{','.join(features)}]"]
    if spec is FOXGLOVE:
        for name, value in (("port", opts.foxglove_port), ("host", opts.foxglove_host)):
            if value is not None:
                args += ["-p", f"foxglove.{name}:={value}"]
    return [spec.script] + args + opts.extra_args.get(spec.name, [])


def command(process: Process, opts: LaunchOptions) -> list[str]:
    """The command line of one process of a deployment (tools/graph.py)."""
    if not process.container:
        return node_command(process.nodes[0], opts)
    record = ["--record", str(opts.bag)] if opts.records_in_process else []
    ticks = ["--tick-bundles"] if opts.tick_bundles and process.peers() else []
    return ([sys.executable, "-m", "tools.container", process.name] + record + ticks
            + ros_args(process.nodes, opts) + (split_args(opts) if record else []))


def split_args(opts: LaunchOptions) -> list[str]:
    """The recorder's splitting parameters, if the launch splits the bag."""
    return [arg for name in ("max_bag_size", "max_bag_duration") if getattr(opts, name)
            for arg in ("-p", f"recorder.{name}:={getattr(opts, name)}")]


def run_command(name: str, params_files: Sequence[str | Path] = (),
                scenario: str | Path | None = None, extra: Sequence[str] = (),
                namespace: str = names.DEFAULT) -> list[str]:
    """``freeflyer run NODE``: the command line of graph node ``name`` (``observer`` or
    ``freeflyer-observer``) started alone, as the launcher starts it (in ``namespace``, as
    ``launch --namespace`` puts it), then the scenario if given, then ``params_files``, then
    the ROS arguments ``extra``; LaunchError on an unknown node, a missing file or a bad
    namespace."""
    specs = {s.name: s for s in GRAPH + (RECORDER,)}
    spec = specs.get(name.removeprefix("freeflyer-").replace("-", "_"))
    if spec is None:
        raise LaunchError(f"unknown node {name!r} (nodes: {', '.join(specs)})")
    files = ([scenario] if scenario else []) + list(params_files)
    for f in files:
        if not Path(f).is_file():
            raise LaunchError(f"parameter file {f}: no such file")
    rest = list(extra)
    for lead in ("--", "--ros-args"):
        if rest[:1] == [lead]:
            rest = rest[1:]
    opts = LaunchOptions(scenario=None, params_files=tuple(Path(f) for f in files),
                         extra_args={spec.name: rest}, namespace=namespace)
    opts.check()
    return resolve(node_command(spec, opts))


#: A log line of rcutils' default format, ``[INFO] [1734.5] [plant]: ...``: the logger's name.
_ROS_LOG = re.compile(r"\[[A-Z]+\] \[[0-9.]+\] \[([A-Za-z0-9_]+)[.\]]")
#: A line a node prints itself (``[attitude_ekf] node_crash fault ...``): the node's name.
_OWN_LINE = re.compile(r"\[([a-z_]+)\] ")
_NODE_NAMES = frozenset(spec.name for spec in GRAPH + (RECORDER, FOXGLOVE))


def line_prefix(process: Process, line: str) -> str:
    """The launcher's prefix of one output line: ``[node]`` for a process of its own, and
    ``[container/node]`` for a container's line that names its node (a ROS log line, or one
    the node prints), ``[container]`` for the others (a traceback ...)."""
    if not process.container:
        return f"[{process.name}]"
    m = _ROS_LOG.match(line) or _OWN_LINE.match(line)
    if m and m.group(1) in _NODE_NAMES:
        return f"[{process.name}/{m.group(1)}]"
    return f"[{process.name}]"


@dataclass
class RunReports:
    """The lines that the launch acts on: the recorder's failed write and what it dropped
    (nodes/recorder.py), repeated at the end; the plant's scenario-end line (when it came)."""
    failure: str | None = None
    drops: str | None = None
    ended_at: float | None = None   # [s, time.monotonic] the plant's SCENARIO_END line
    ended_s: float | None = None    # [s simulated] the time it gives

    def read(self, line: str) -> None:
        if SCENARIO_END in line and f"[{TIMEKEEPER}]" in line and self.ended_at is None:
            self.ended_at = time.monotonic()
            self.ended_s = float(line.split(SCENARIO_END, 1)[1].split(" ", 1)[0])
        if "[recorder]" not in line:
            return
        if FAILED in line and self.failure is None:
            self.failure = line[line.index(FAILED):].strip()
        elif DROPPED in line:
            self.drops = line[line.index(DROPPED) + len(DROPPED):].strip()


def _pump(process: Process, stream, out, reports: RunReports | None = None) -> None:
    for line in iter(stream.readline, ""):
        out.write(f"{line_prefix(process, line)} {line}")
        out.flush()
        if reports is not None:
            reports.read(line)
    stream.close()


def resolve(cmd: list[str]) -> list[str]:
    """``cmd`` with its entry script from this interpreter's bin/ (the .venv), if it is there."""
    script = Path(sys.executable).parent / cmd[0]
    return [str(script) if script.exists() else cmd[0]] + cmd[1:]


def start(process: Process, opts: LaunchOptions, env: dict, out,
          reports: RunReports | None = None) -> Running:
    """Start ``process``; its output is printed, and read for ``reports`` if given."""
    proc = subprocess.Popen(resolve(command(process, opts)), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env,
                            start_new_session=True, bufsize=1)
    reader = threading.Thread(target=_pump, args=(process, proc.stdout, out, reports),
                              daemon=True)
    reader.start()
    return Running(process, proc, reader)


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
    """Run the graph (module docstring); returns the exit code. ``out``: where the lines go."""
    opts.check()
    if opts.overrides:
        from tools import overrides
        opts = replace(opts, overrides=tuple(overrides.check(opts.overrides, opts.scenario,
                                                             opts.config_dir)))
    scenario = validate_files(opts)
    if opts.bag is not None:
        try:
            warning = check_bag_path(opts.bag, scenario.duration, opts.config_dir)
        except BagError as exc:
            raise LaunchError(f"--bag: {exc}") from None
        if warning:
            out.write(f"[launch] WARNING: {warning}\n")
    with tempfile.TemporaryDirectory(prefix="freeflyer-launch-") as tmp:
        if opts.overrides:
            opts = replace(opts, overrides_file=overrides.write(
                opts.overrides, Path(tmp) / "overrides.yaml", opts.namespace))
        return _run(opts, scenario, Console(out))


def _run(opts: LaunchOptions, scenario: ScenarioConfig, out: Console) -> int:
    crashes = {f.node: f.name for f in scenario.faults if f.type == "node_crash"}
    processes = DEPLOYMENTS[opts.processes]
    env = dict(os.environ)
    ensure_dds_environment(env)
    env[LAUNCHER_VAR] = str(os.getpid())      # the nodes stop if this process dies
    groups = ", ".join(p.name if not p.container else
                       f"{p.name} ({', '.join(s.name for s in p.nodes)})" for p in processes)
    out.write(f"[launch] scenario {opts.scenario} | processes {opts.processes}: {groups} | "
              f"ROS_DOMAIN_ID={env.get('ROS_DOMAIN_ID', '0')} | namespace {opts.namespace} | "
              f"discovery {env['ROS_AUTOMATIC_DISCOVERY_RANGE']}\n")
    if opts.overrides:
        out.write(f"[launch] overrides: {', '.join(o.source for o in opts.overrides)}\n")
    interrupted = []

    def on_signal(signum, _frame):
        interrupted.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    running: list[Running] = []
    died: list[Running] = []
    reports = RunReports()
    monitor = progress = None
    try:
        if opts.progress:
            from tools.progress import Monitor
            monitor = Monitor(opts.namespace)
            progress = Progress(out, monitor.read, scenario.duration)
        recorder = ((RECORDER_PROCESS,) if opts.bag is not None and not opts.records_in_process
                    else ())
        viewer = (FOXGLOVE_PROCESS,) if opts.foxglove else ()
        for process in recorder + viewer + processes:
            reads = process in recorder or opts.records_in_process or any(
                spec.name == TIMEKEEPER for spec in process.nodes)
            running.append(start(process, opts, env, out, reports if reads else None))
        while not interrupted:
            ended = [r for r in running if r.proc.poll() is not None]
            for r in ended:
                r.reader.join(timeout=2.0)        # its last lines read (a recording failure)
            run_on = opts.keep_running_on_record_error and reports.failure is not None
            if reports.failure is not None and not run_on:
                break
            keeper_done = any(_keeps_time(r) and r.proc.returncode == 0 for r in ended) or (
                reports.ended_at is not None and time.monotonic() - reports.ended_at > END_GRACE)
            died = [r for r in ended if not (_keeps_time(r) and r.proc.returncode == 0)
                    and not (run_on and _records(r))]
            if keeper_done and progress is not None:
                progress.final(time.monotonic(), reports.ended_s)
            if keeper_done or died:
                break
            if progress is not None:
                progress.poll(time.monotonic())
            time.sleep(0.05)
    finally:
        out.end_status()
        # The graph first, the recorder last: it still takes what they sent before stopping.
        stop_all([r for r in running if not _records(r)])
        stop_all([r for r in running if _records(r)])
        for s, handler in old.items():
            signal.signal(s, handler)
        if monitor is not None:
            monitor.close()
    wall = time.monotonic() - t0
    code = _summary(running, died, interrupted, wall, out, crashes, reports,
                    opts.keep_running_on_record_error)
    if opts.bag is not None:
        out.write(f"[launch] bag: {opts.bag}\n")
    return code


def _records(r: Running) -> bool:
    """The recorder's own process (stopped last; it must stop cleanly)."""
    return r.process.nodes == (RECORDER,)


def _keeps_time(r: Running) -> bool:
    return any(spec.name == TIMEKEEPER for spec in r.process.nodes)


def _died_as(r: Running, crashes: dict[str, str]) -> str:
    """The process's name, and for a container killed by a ``node_crash`` fault the node."""
    if not r.process.container or r.returncode != -signal.SIGKILL:
        return r.process.name
    named = [spec.name for spec in r.process.nodes if spec.name in crashes]
    return f"{r.process.name} ({', '.join(named)}: node_crash)" if named else r.process.name


def _summary(running: list[Running], died: list[Running], interrupted: list, wall: float,
             out, crashes: dict[str, str] | None = None,
             reports: RunReports | None = None, ran_on: bool = False) -> int:
    """Print each process's end and the verdict; returns the launch's exit code.
    ``crashes``: node -> name of the scenario's ``node_crash`` fault that kills it;
    ``reports``: the recorder's failure (exit 1) and drops (a WARNING), the plant's
    scenario-end line (the run is complete even if the plant then hung); ``ran_on``: the
    graph ran on after a failed recording."""
    reports = reports or RunReports()
    out.write(f"[launch] run ended after {wall:.1f} s wall"
              f"{' (interrupted)' if interrupted else ''}\n")
    failed = False
    completed = not died and not interrupted and (reports.ended_at is not None or any(
        _keeps_time(r) and r.returncode == 0 for r in running))
    stragglers = []
    for r in running:
        if r in died:
            status, failed = f"DIED with exit code {r.returncode} before the scenario ended", True
        elif reports.failure and _records(r) and r.returncode == 1:
            status, failed = "recording failed (exit code 1)", True
        elif r.returncode == 0:
            status = "ok"
        elif r.stopped_by_us and r.returncode in CLEAN_STOP_CODES:
            status = f"stopped ({r.returncode})"
        elif completed and not _records(r) and r.returncode == -signal.SIGKILL:
            status = "killed: did not stop on SIGINT and SIGTERM (WARNING)"
            stragglers.append(r.process.name)
        else:
            status, failed = f"exit code {r.returncode} when stopped", True
        out.write(f"[launch]   {r.process.name:<14} {status}\n")
    if stragglers:
        out.write(f"[launch] WARNING: {', '.join(stragglers)} hung while stopping after the "
                  "scenario's end (their stacks above, printed before the kill); the run is "
                  "complete\n")
    if died:
        out.write(f"[launch] FAILED: {', '.join(_died_as(r, crashes or {}) for r in died)} "
                  "died\n")
    if reports.drops:
        out.write(f"[launch] WARNING: the bag is incomplete: {reports.drops}\n")
    if reports.failure:
        out.write(f"[launch] FAILED: {reports.failure}"
                  f"{' (the graph ran on: --keep-running-on-record-error)' if ran_on else ''}\n")
        return 1
    if failed:
        return 1
    return 128 + interrupted[0] if interrupted else 0
