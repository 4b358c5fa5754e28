"""``freeflyer``: the command-line entry point of the project's tools.

Subcommands:

* ``launch SCENARIO.yaml [--processes per-node|sim-flight|one] [--realtime [--rate R]]
  [--record-in-process] [--topics-between-containers] [--max-bag-size B] [--max-bag-duration S]
  [--keep-running-on-record-error] [--foxglove [--foxglove-port N] [--foxglove-host ADDR]]
  [-p NODE:PARAM:=VALUE] [--params-file NODE=FILE] [--set SECTION.FIELD=VALUE]
  [--namespace NS] [--quiet]``: run the node graph (``--composed``: ``--processes one``).
* ``catalog [--internal]``: the topic catalog (name, type, rate, producer, QoS).
* ``topics``, ``echo TOPIC [--once] [--field a.b] [--csv]``, ``hz TOPIC``: the live graph.
* ``foxglove [--port N] [--host ADDR]``: the live graph to Foxglove (``launch --foxglove``).
* ``check-config [FILE ...]``: validate the parameter files and scenarios.
* ``record [--bag PATH] [--include GLOB ...] [--exclude GLOB ...] [--max-bag-size B]
  [--max-bag-duration S]``: run the recorder node.
* ``info BAG``: duration, start, end, messages per topic of a bag (like ``ros2 bag info``).
* ``bag recover BAG [-o OUT]``: rewrite a killed recorder's bag with its summary and indexes.
* ``replay BAG [--topics T ...] [--exclude GLOB ...] [--rate R|max] [--start-offset S]
  [--playback-until T] [--start-paused] [--clock] [--loop] [--remap FROM:=TO ...]
  [--wait-subscribers N] [--sync TOPIC ...]``: publish a bag again.
* ``run NODE [--params-file F ...] [--scenario S] [--namespace NS] [--ros-args ...]``: one graph
  node alone.
* ``analyze BAG [--out DIR] [--compare OTHER_BAG]``: metrics, report and the paper's figures.
* ``calibrate-thresholds [--scenario PATH | --bag BAG] [--margin M] [--write]``: detection
  thresholds from a contact-free run.
* ``calibrate-accel-bias [--scenario PATH] [--write]``: the velocity KF's accelerometer-bias
  prior from a contact-free commissioning run.
* ``campaign CAMPAIGN.yaml --out DIR [--runs N] [--workers W] [--scheduler tcp://HOST:PORT]
  [--keep-bags] [--resume]``: a Monte Carlo campaign on Dask (``tools/campaign/``).

Every command's ``--help`` ends with an example. SIGINT (Ctrl-C) or SIGTERM stops a
command without a traceback: exit code 130 or 143 (:func:`main`).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from nodes.signals import script as console_script
from sim_bridge.config import CONFIG_DIR, ConfigError


def _overrides(items: list[tuple[str, str]]) -> tuple:
    """The launch's -p, --params-file and --set, parsed, in the order given."""
    from tools import overrides
    parse = {"-p": lambda a: [overrides.parse_param(a)],
             "--set": lambda a: [overrides.parse_set(a)],
             "--params-file": overrides.read_params_file}
    return tuple(o for kind, arg in items for o in parse[kind](arg))


def _launch(args) -> int:
    from tools.launch import LaunchError, LaunchOptions, launch
    scenario = Path(args.scenario)
    bag = None
    if not args.no_record:
        bag = Path(args.bag) if args.bag else Path("bags") / (
            f"{scenario.stem}_{time.strftime('%Y%m%d-%H%M%S')}")
    opts = LaunchOptions(scenario=scenario, realtime=args.realtime, rate=args.rate,
                         processes=args.processes, bag=bag,
                         record_in_process=args.record_in_process,
                         tick_bundles=not args.topics_between_containers,
                         foxglove=args.foxglove or args.foxglove_port is not None
                         or args.foxglove_host is not None,
                         foxglove_port=args.foxglove_port, foxglove_host=args.foxglove_host,
                         max_bag_size=args.max_bag_size, max_bag_duration=args.max_bag_duration,
                         keep_running_on_record_error=args.keep_running_on_record_error,
                         namespace=args.namespace, overrides=_overrides(args.overrides or []),
                         progress=not args.quiet)
    try:
        return launch(opts)
    except LaunchError as exc:
        print(f"freeflyer launch: {exc}", file=sys.stderr)
        return 2


def _catalog(args) -> int:
    from msgs_py.topics import CATALOG
    rows = [t for t in CATALOG.values() if args.internal or t.public]
    print(f"{'topic':<32} {'type':<44} {'rate':>6}  {'from':<13} {'QoS':<26} ICD")
    for t in rows:
        rate = f"{t.rate_hz:g}" if t.rate_hz else "change"
        qos = f"{t.qos.reliability.name.lower()}/{t.qos.durability.name.lower()}/{t.qos.depth}"
        print(f"{t.name:<32} {t.type_name:<44} {rate:>6}  {t.producer:<13} {qos:<26} "
              f"{'yes' if t.public else 'no'}")
    return 0


def _topics(args) -> int:
    from tools.inspect import topic_list
    for name, type_name in topic_list(args.wait, args.include_hidden_topics):
        print(f"{name} [{type_name}]" if args.show_types else name)
    return 0


def _echo(args) -> int:
    from msgs_py.names import resolve
    from tools.inspect import ToolError, echo
    try:
        echo(resolve(args.topic, args.namespace), once=args.once, field=args.field,
             as_csv=args.csv, count=args.count, timeout=args.timeout)
    except (ToolError, KeyError) as exc:
        print(f"freeflyer echo: {exc}", file=sys.stderr)
        return 1
    return 0


def _hz(args) -> int:
    from msgs_py.names import resolve
    from tools.inspect import ToolError, hz
    try:
        hz(resolve(args.topic, args.namespace), window=args.window, duration=args.duration,
           timeout=args.timeout)
    except ToolError as exc:
        print(f"freeflyer hz: {exc}", file=sys.stderr)
        return 1
    return 0


def _record(args) -> int:
    import json
    from nodes.recorder import main as recorder_main
    from tools.launch import namespace_args
    ros_args = ["freeflyer-recorder", "--ros-args"] + namespace_args(args.namespace)
    if args.bag:
        ros_args += ["-p", f"recorder.bag:={args.bag}"]
    for name in ("max_bag_size", "max_bag_duration"):
        if getattr(args, name):
            ros_args += ["-p", f"recorder.{name}:={getattr(args, name)}"]
    for name in ("include", "exclude"):
        if getattr(args, name):
            ros_args += ["-p", f"recorder.{name}:={json.dumps(getattr(args, name))}"]
    return recorder_main(ros_args)


def _foxglove(args) -> int:
    from nodes.foxglove_bridge import main as bridge_main
    from tools.launch import LaunchOptions, node_command
    from tools.graph import FOXGLOVE
    opts = LaunchOptions(scenario=None, foxglove_port=args.port, foxglove_host=args.host,
                         namespace=args.namespace)
    return bridge_main(node_command(FOXGLOVE, opts))


def _info(args) -> int:
    from msgs_py.bag import BagError, read_info
    from tools.bag import format_info
    try:
        info = read_info(args.bag)
    except BagError as exc:
        print(f"freeflyer info: {exc}", file=sys.stderr)
        return 2
    print(format_info(info, args.namespace))
    if info.problem:
        print(f"freeflyer info: {info.problem} (shown: what is readable; "
              f"'freeflyer bag recover {args.bag}' rewrites it)", file=sys.stderr)
        return 1
    return 0


def _bag_recover(args) -> int:
    from msgs_py.bag import BagError
    from tools.bag import recover
    try:
        r = recover(args.bag, args.output)
    except (BagError, OSError) as exc:
        print(f"freeflyer bag recover: {exc}", file=sys.stderr)
        return 2
    print(f"recovered {r.message_count} messages on {r.topic_count} topics in {r.chunk_count} "
          f"chunks: {r.source} -> {r.output}"
          + (f"; {r.skipped} messages without a channel dropped" if r.skipped else ""))
    if r.problem:
        print(f"source: {r.problem}")
    return 0


def _analyze(args) -> int:
    from tools.analysis.command import main as analyze_main
    return analyze_main(args)


def _campaign(args) -> int:
    from tools.campaign.engine import main as campaign_main
    return campaign_main(args)


def _calibrate(args) -> int:
    from tools.calibrate import main as calibrate_main
    return calibrate_main(args)


def _calibrate_bias(args) -> int:
    from tools.calibrate_bias import main as calibrate_bias_main
    return calibrate_bias_main(args)


def _replay(args) -> int:
    from msgs_py.bag import BagError
    from msgs_py.names import DEFAULT, resolve
    from tools.playback import ReplayError, parse_rate
    from tools.replay import ReplayOptions, replay
    try:
        opts = ReplayOptions(
            bag=Path(args.bag), topics=tuple(args.topics or ()), rate=parse_rate(args.rate),
            start_offset=args.start_offset, clock=args.clock, loop=args.loop,
            exclude=tuple(args.exclude or ()), until=args.playback_until,
            start_paused=args.start_paused,
            remap=tuple(args.remap or ()), wait_subscribers=args.wait_subscribers,
            wait_timeout=args.wait_timeout, delay=args.delay,
            sync=tuple(resolve(s, args.namespace or DEFAULT) for s in args.sync or ()),
            sync_timeout=args.sync_timeout, progress=args.progress, namespace=args.namespace)
        return replay(opts)
    except (ReplayError, BagError) as exc:
        print(f"freeflyer replay: {exc}", file=sys.stderr)
        return 2


def _run(args) -> int:
    import os
    from tools.launch import LaunchError, run_command
    try:
        cmd = run_command(args.node, args.params_file or (), args.scenario, args.ros_args,
                          args.namespace)
    except LaunchError as exc:
        print(f"freeflyer run: {exc}", file=sys.stderr)
        return 2
    from nodes.process import ensure_dds_environment
    ensure_dds_environment()
    print("freeflyer run: " + " ".join(cmd), flush=True)
    os.execvp(cmd[0], cmd)


def _check_config(args) -> int:
    from flight.allocation import load_steering
    from flight.controller import load_controller
    from flight.observer import load_observer
    from sim_bridge import schema
    from nodes.foxglove_bridge import load_options
    from sim_bridge.scene import load_scene
    from tools.bag import load_bag_sizing
    loaders = {"robot.yaml": schema.load_robot, "actuators.yaml": schema.load_actuators,
               "sensors.yaml": schema.load_sensors, "plant.yaml": schema.load_plant,
               "observer.yaml": load_observer, "allocator.yaml": load_steering,
               "controller.yaml": lambda p: load_controller(schema.HOLD_POSE, p),
               "scene.yaml": load_scene, "foxglove.yaml": load_options,
               "bag.yaml": load_bag_sizing}
    from tools.campaign.spec import load_campaign
    files = [Path(f) for f in args.files] or (
        [CONFIG_DIR / n for n in loaders] + sorted((CONFIG_DIR / "scenarios").glob("*.yaml"))
        + sorted((CONFIG_DIR / "campaigns").glob("*.yaml")))
    failed = 0

    def load_scenario(path):   # and the thrusters / VSCMGs its faults name exist
        schema.check_fault_targets(schema.load_scenario(path), schema.load_actuators())

    for path in files:
        loader = (load_campaign if path.parent.name == "campaigns"
                  else loaders.get(path.name, load_scenario))
        try:
            loader(path)
            print(f"ok      {path}")
        except ConfigError as exc:
            failed += 1
            for line in exc.lines:
                print(f"INVALID {line}")
    return 1 if failed else 0


#: One example per command, shown by its --help.
EXAMPLES = {
    "launch": "freeflyer launch config/scenarios/collision_reaction.yaml --bag bags/demo",
    "foxglove": "freeflyer foxglove --port 8765    # then open ws://127.0.0.1:8765 in Foxglove",
    "catalog": "freeflyer catalog --internal",
    "topics": "freeflyer topics --no-types",
    "echo": "freeflyer echo /truth/base_odom --count 3 --field pose.pose.position",
    "hz": "freeflyer hz /clock --duration 5",
    "record": "freeflyer record --bag bags/run --max-bag-duration 60",
    "info": "freeflyer info bags/demo",
    "bag": "freeflyer bag recover bags/demo",
    "recover": "freeflyer bag recover bags/killed_run -o bags/killed_run_recovered",
    "analyze": "freeflyer analyze bags/demo --compare bags/demo_no_reaction",
    "calibrate-thresholds": "freeflyer calibrate-thresholds --margin 2 --write",
    "calibrate-accel-bias": "freeflyer calibrate-accel-bias --write",
    "replay": "freeflyer replay bags/demo --rate max --clock",
    "run": "freeflyer run observer --params-file config/observer_retuned_example.yaml",
    "check-config": "freeflyer check-config config/scenarios/collision_reaction.yaml",
    "campaign": "freeflyer campaign config/campaigns/isolation_sweep.yaml --out runs/sweep "
                "--runs 80 --workers 2",
}


def _command(sub, name: str, **kwargs) -> argparse.ArgumentParser:
    """A subcommand whose --help ends with its example."""
    return sub.add_parser(name, epilog=f"example:\n  {EXAMPLES[name]}",
                          formatter_class=argparse.RawDescriptionHelpFormatter, **kwargs)


def _add_graph_commands(sub) -> None:
    """launch, catalog, topics, echo, hz: the node graph and its live topics."""
    from tools.graph import DEFAULT_DEPLOYMENT, DEPLOYMENTS
    p = _command(sub, "launch", help="run the node graph on a scenario")
    p.add_argument("scenario", help="scenario file, e.g. config/scenarios/plant_free_drift.yaml")
    p.add_argument("--realtime", action="store_true", help="pace the plant to the wall clock")
    p.add_argument("--rate", type=float, default=1.0, help="real-time factor with --realtime")
    p.add_argument("--processes", default=DEFAULT_DEPLOYMENT, choices=DEPLOYMENTS,
                   help="how the nodes are grouped into processes (tools/graph.py; default "
                        "%(default)s)")
    p.add_argument("--composed", dest="processes", action="store_const", const="one",
                   help="the same as --processes one (all nodes in one process)")
    p.add_argument("--bag", help="bag to record (.mcap file or rosbag2 directory); "
                                 "default bags/SCENARIO_DATE")
    p.add_argument("--no-record", action="store_true", help="do not start the recorder")
    p.add_argument("--record-in-process", action="store_true",
                   help="with --processes one: record in that process (faster; a crash of "
                        "it also loses the bag's open chunk)")
    p.add_argument("--topics-between-containers", action="store_true",
                   help="sim-flight: the containers take each other's topics one by one "
                        "over DDS, as from hardware in the loop (default: one tick bundle "
                        "per tick and direction)")
    _add_split_options(p)
    p.add_argument("--keep-running-on-record-error", action="store_true",
                   help="a failed recording (disk full ...) does not stop the run: the graph "
                        "runs to the scenario's end (the exit code is still 1)")
    _add_foxglove_options(p, "--foxglove-port", "--foxglove-host")
    p.add_argument("--foxglove", action="store_true",
                   help="serve the live topics to Foxglove (ws://127.0.0.1:8765)")
    _add_override_options(p)
    _add_namespace(p, "run the graph in this namespace (its topics /NS/...), e.g. beside "
                      "another robot in the same ROS domain")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=_launch)
    p = _command(sub, "foxglove", help="serve the live topics of a running graph to Foxglove "
                                        "(WebSocket, foxglove.websocket.v1)")
    _add_foxglove_options(p, "--port", "--host")
    _add_namespace(p, "the graph's namespace (its topics /NS/...)")
    p.set_defaults(func=_foxglove)
    p = _command(sub, "catalog", help="list the topics (public ICD ones by default)")
    p.add_argument("--internal", action="store_true", help="include the internal topics")
    p.set_defaults(func=_catalog)
    p = _command(sub, "topics", help="list the live topics (like ros2 topic list -t)")
    p.add_argument("--no-types", dest="show_types", action="store_false")
    p.add_argument("--wait", type=float, default=2.0, help="discovery time [s]")
    p.add_argument("--include-hidden-topics", action="store_true",
                   help="also the hidden ones (/_...: the containers' record bundles)")
    p.set_defaults(func=_topics)
    p = _command(sub, "echo", help="print a live topic (YAML documents, or CSV)")
    p.add_argument("topic")
    p.add_argument("--once", action="store_true", help="print one message and exit")
    p.add_argument("--count", type=int, help="exit after this many messages")
    p.add_argument("--field", help="print only this field, e.g. pose.pose.position")
    p.add_argument("--csv", action="store_true", help="one CSV row per message")
    p.add_argument("--timeout", type=float, default=10.0, help="wait for a publisher [s]")
    _add_namespace(p, "TOPIC in this namespace: /NS/TOPIC")
    p.set_defaults(func=_echo)
    p = _command(sub, "hz", help="rate of a live topic, wall clock and simulated time")
    p.add_argument("topic")
    p.add_argument("--window", type=int, default=200)
    p.add_argument("--duration", type=float, help="stop after this many wall seconds")
    p.add_argument("--timeout", type=float, default=10.0)
    _add_namespace(p, "TOPIC in this namespace: /NS/TOPIC")
    p.set_defaults(func=_hz)


def _add_split_options(p) -> None:
    p.add_argument("--max-bag-size", type=int, default=0, metavar="BYTES",
                   help="split the bag (a rosbag2 directory) into files of about this size, "
                        "as ros2 bag record (default 0: one file)")
    p.add_argument("--max-bag-duration", type=float, default=0.0, metavar="S",
                   help="split the bag into files of this many simulated seconds (default 0: "
                        "one file)")


def _namespace(text: str) -> str:
    from msgs_py.names import NamespaceError, check_namespace
    try:
        return check_namespace(text)
    except NamespaceError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_namespace(p, help: str, default: str | None = "/") -> None:
    p.add_argument("--namespace", type=_namespace, default=default, metavar="NS", help=help)


def _add_override_options(p) -> None:
    """launch's -p, --params-file, --set: into one list, in the order given."""
    for kind, flags, metavar, help in (
            ("-p", ("-p", "--param"), "NODE:PARAM:=VALUE",
             "set a parameter of one node, e.g. observer:observer.gains.k_f:=8.0"),
            ("--params-file", ("--params-file",), "NODE=FILE",
             "a ROS parameter file for one node"),
            ("--set", ("--set",), "SECTION.FIELD=VALUE",
             "set a parameter of every node that reads it, e.g. scenario.seed=3")):
        p.add_argument(*flags, dest="overrides", action="append", metavar=metavar, help=help,
                       type=lambda arg, kind=kind: (kind, arg))


def _add_foxglove_options(p, port: str, host: str) -> None:
    p.add_argument(port, type=int, metavar="PORT",
                   help="the live view's port (default config/foxglove.yaml: 8765; 0: any free)")
    p.add_argument(host, metavar="ADDR",
                   help="serve on this address instead of 127.0.0.1 (loopback): other "
                        "machines can then connect, on purpose only")


def _add_bag_commands(sub) -> None:
    """record, info, bag recover."""
    p = _command(sub, "record", help="record every topic into a bag (the recorder node)")
    p.add_argument("--bag", help="BAG.mcap (one file) or a rosbag2 directory "
                   "(default bags/freeflyer_<date>-<time>)")
    p.add_argument("--include", nargs="+", metavar="GLOB",
                   help="record only topics matching one of these (fnmatch: * also matches /)")
    p.add_argument("--exclude", nargs="+", metavar="GLOB", help="do not record these topics")
    _add_split_options(p)
    _add_namespace(p, "record the graph in this namespace (the catalog's topics /NS/...; "
                      "not another namespace's)")
    p.set_defaults(func=_record)
    p = _command(sub, "info", help="summary of a bag (like ros2 bag info)")
    p.add_argument("bag", help="a .mcap file or a rosbag2 directory")
    _add_namespace(p, "list only the topics in this namespace", default=None)
    p.set_defaults(func=_info)
    p = _command(sub, "bag", help="bag maintenance")
    bag_sub = p.add_subparsers(dest="bag_command", required=True)
    q = _command(bag_sub, "recover", help="rewrite a truncated bag with its summary and indexes")
    q.add_argument("bag", help="a .mcap file or a rosbag2 directory")
    q.add_argument("-o", "--output", help="write here (.mcap or directory) instead of in place")
    q.set_defaults(func=_bag_recover)


def _add_analysis_commands(sub) -> None:
    """analyze, calibrate-thresholds, calibrate-accel-bias, campaign."""
    p = _command(sub, "analyze", help="metrics, report and the paper's figures of a bag")
    p.add_argument("bag", help="a .mcap file or a rosbag2 directory")
    p.add_argument("--out", help="output directory (default <bag>_analysis/)")
    p.add_argument("--compare", metavar="OTHER_BAG",
                   help="overlay this run's contact force in Fig. 6 (e.g. reaction vs none)")
    p.add_argument("--merge-gap", type=float, default=0.0, metavar="S",
                   help="merge contact episodes separated by at most S contact-free seconds "
                        "(default 0: any contact-free tick separates)")
    p.add_argument("--observer-config", default=str(CONFIG_DIR / "observer.yaml"),
                   help="observer parameters (K_m, thresholds; default config/observer.yaml)")
    p.add_argument("--animate", nargs="?", const="scene.gif", metavar="FILE",
                   help="also animate the recorded 3D scene (default scene.gif in the output "
                        "directory; an .mp4 name needs ffmpeg)")
    p.add_argument("--animate-fps", type=float, default=10.0, metavar="N",
                   help="animation frames per simulated second (default 10)")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), metavar="N",
                   help="processes drawing the figures (default: 2, or 1 on one CPU)")
    p.set_defaults(func=_analyze)
    p = _command(sub, "calibrate-thresholds",
                       help="suggest detection thresholds from a contact-free run")
    p.add_argument("--scenario", default=str(CONFIG_DIR / "scenarios" / "calibration_nominal.yaml"),
                   help="contact-free scenario to run (default calibration_nominal.yaml)")
    p.add_argument("--bag", help="use this existing bag instead of running the scenario")
    p.add_argument("--record", metavar="BAG",
                   help="where to record the run (default bags/calibration_<date>)")
    p.add_argument("--margin", type=float, default=2.0,
                   help="suggested threshold = margin x max |residual| (default 2)")
    p.add_argument("--settle", type=float, default=0.5, metavar="S",
                   help="ignore the first S simulated seconds (default 0.5)")
    p.add_argument("--config", default=str(CONFIG_DIR / "observer.yaml"),
                   help="observer parameter file to compare with and --write into")
    p.add_argument("--write", action="store_true",
                   help="write the suggested thresholds into the observer parameter file")
    p.set_defaults(func=_calibrate)
    p = _command(sub, "calibrate-accel-bias",
                 help="the velocity KF's accelerometer-bias prior from a contact-free run")
    p.add_argument("--scenario", default=str(CONFIG_DIR / "scenarios" / "contact_free_long.yaml"),
                   help="contact-free scenario to run in one process (default "
                        "contact_free_long.yaml)")
    p.add_argument("--config", default=str(CONFIG_DIR / "estimators.yaml"),
                   help="estimators parameter file to compare with and --write into (its "
                        "directory's sensors.yaml and the others are used for the run)")
    p.add_argument("--write", action="store_true",
                   help="write the calibrated prior into the estimators parameter file")
    p.set_defaults(func=_calibrate_bias)
    p = _command(sub, "campaign", help="a Monte Carlo campaign of runs on Dask (runs.csv, "
                                        "report.md)")
    p.add_argument("campaign", help="campaign file, e.g. config/campaigns/isolation_sweep.yaml")
    p.add_argument("--out", required=True, help="results directory (runs.csv, report.md ...)")
    p.add_argument("--runs", type=int, help="run count (default the file's)")
    p.add_argument("--workers", type=int, default=2,
                   help="local worker processes (default 2; not with --scheduler)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="a running Dask scheduler instead of the local cluster")
    p.add_argument("--keep-bags", action="store_true", help="keep each run's bag in DIR/bags/")
    p.add_argument("--resume", action="store_true",
                   help="continue the campaign in DIR: run only what is missing")
    p.set_defaults(func=_campaign)


def _add_replay_commands(sub) -> None:
    """replay, run: recorded data into a node under test."""
    p = _command(sub, "replay", help="publish a bag's messages again (like ros2 bag play)")
    p.add_argument("bag", help="a .mcap file or a rosbag2 directory")
    p.add_argument("--topics", nargs="+", metavar="T", help="topic names or globs (default: "
                   "all but /clock, /rosout, /parameter_events)")
    p.add_argument("--rate", default="1", help="factor on the log times, or 'max' (or 0): as "
                   "fast as possible, in order (default 1)")
    p.add_argument("--exclude", nargs="+", metavar="GLOB",
                   help="topics (names or globs) not to replay, taken out of --topics' choice")
    p.add_argument("--playback-until", type=float, metavar="T",
                   help="stop after the messages logged T s after the bag's first log time")
    p.add_argument("--start-paused", action="store_true",
                   help="wait before the first message until resumed: Enter on a terminal, "
                        "or the replay node's ~/resume service (std_srvs/srv/Trigger)")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                   help="start S seconds into the bag")
    p.add_argument("--clock", action="store_true", help="publish /clock from the log times")
    p.add_argument("--loop", action="store_true", help="start over at the end (Ctrl-C stops)")
    p.add_argument("--remap", nargs="+", metavar="FROM:=TO", help="publish FROM on TO")
    p.add_argument("--wait-subscribers", type=int, default=0, metavar="N",
                   help="wait for N matched subscribers on every replayed topic first")
    p.add_argument("--wait-timeout", type=float, default=30.0, metavar="S",
                   help="give up waiting for subscribers / sync publishers after S s")
    p.add_argument("--delay", type=float, default=0.0, metavar="S",
                   help="wait S more wall seconds before the first message")
    p.add_argument("--sync", nargs="+", metavar="TOPIC", help="after each tick wait for a "
                   "message stamped at that tick on these topics (deterministic replay into a "
                   "node under test)")
    p.add_argument("--sync-timeout", type=float, default=2.0, metavar="S",
                   help="per tick, with --sync (default 2)")
    p.add_argument("--progress", type=float, default=1.0, metavar="S",
                   help="a progress line every S simulated seconds (0: none)")
    _add_namespace(p, "publish the run's topics (and --clock, --sync) in this namespace "
                      "instead of the bag's", default=None)
    p.set_defaults(func=_replay)
    p = _command(sub, "run", help="start one node of the graph alone (its config files "
                       "plus yours)")
    p.add_argument("node", help="node name (observer, controller ...) or entry script")
    p.add_argument("--params-file", action="append", metavar="F",
                   help="extra parameter file, after the node's own (repeatable)")
    p.add_argument("--scenario", help="scenario file (the nodes that need one)")
    p.add_argument("--namespace", default="/", metavar="NS",
                   help="the node's namespace, as launch --namespace gives it (default /)")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[],
                   help="the rest: more ROS arguments, e.g. --ros-args -p "
                        "observer.gains.k_m:=10.0 -r /observer/status:=/new/status")
    p.set_defaults(func=_run)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="freeflyer", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _add_graph_commands(sub)
    _add_bag_commands(sub)
    _add_analysis_commands(sub)
    _add_replay_commands(sub)
    p = _command(sub, "check-config", help="validate parameter files and scenarios")
    p.add_argument("files", nargs="*", help="files to check (default: all of config/)")
    p.set_defaults(func=_check_config)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run a command. SIGINT (Ctrl-C) or SIGTERM stops it without a traceback, with exit
    code 130 or 143 (128 + the signal), after it closed what it writes."""
    from nodes.signals import Interrupted, interruptible, stop_signal
    args = build_parser().parse_args(argv)
    with interruptible():
        try:
            code = args.func(args)
        except Interrupted as exc:
            return exc.exit_code
        except ConfigError as exc:
            for line in exc.lines:
                print(f"freeflyer {args.command}: configuration error: {line}", file=sys.stderr)
            return 2
    signum = stop_signal()      # a command that ends itself on the signal (record, replay)
    return 128 + signum if signum is not None and code in (0, 130) else code


#: The ``freeflyer`` console script: :func:`main`, then the process ends at once
#: (:func:`nodes.signals.exit_now`).
script = console_script(main)


if __name__ == "__main__":
    script()
