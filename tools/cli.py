"""``freeflyer``: the command-line entry point of the project's tools.

Subcommands:

* ``launch SCENARIO.yaml [--realtime [--rate R]] [--composed]``: run the node graph.
* ``catalog [--internal]``: the topic catalog (name, type, rate, producer, QoS).
* ``check-config [FILE ...]``: validate the parameter files and scenarios.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sim_bridge.config import CONFIG_DIR, ConfigError


def _launch(args) -> int:
    from tools.launch import LaunchOptions, launch
    return launch(LaunchOptions(scenario=Path(args.scenario), realtime=args.realtime,
                                rate=args.rate, composed=args.composed))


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


def _check_config(args) -> int:
    from sim_bridge import schema
    loaders = {"robot.yaml": schema.load_robot, "actuators.yaml": schema.load_actuators,
               "sensors.yaml": schema.load_sensors, "plant.yaml": schema.load_plant}
    files = [Path(f) for f in args.files] or (
        [CONFIG_DIR / n for n in loaders] + sorted((CONFIG_DIR / "scenarios").glob("*.yaml")))
    failed = 0
    for path in files:
        loader = loaders.get(path.name, schema.load_scenario)
        try:
            loader(path)
            print(f"ok      {path}")
        except ConfigError as exc:
            failed += 1
            print(f"INVALID {exc}")
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="freeflyer", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("launch", help="run the node graph on a scenario")
    p.add_argument("scenario", help="scenario file, e.g. config/scenarios/plant_free_drift.yaml")
    p.add_argument("--realtime", action="store_true", help="pace the plant to the wall clock")
    p.add_argument("--rate", type=float, default=1.0, help="real-time factor with --realtime")
    p.add_argument("--composed", action="store_true", help="run all nodes in one process")
    p.set_defaults(func=_launch)
    p = sub.add_parser("catalog", help="list the topics (public ICD ones by default)")
    p.add_argument("--internal", action="store_true", help="include the internal topics")
    p.set_defaults(func=_catalog)
    p = sub.add_parser("check-config", help="validate parameter files and scenarios")
    p.add_argument("files", nargs="*", help="files to check (default: all of config/)")
    p.set_defaults(func=_check_config)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"freeflyer {args.command}: configuration error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
