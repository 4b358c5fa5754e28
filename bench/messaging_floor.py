"""Benchmark: a deployment's messaging floor, the graph's DDS traffic with no computation.

Each process of a deployment (``tools/graph.py``: ``sim-flight``, ``per-node``, ``one``)
is stood in for by one rclpy node on the project's executor
(:class:`nodes.executor.LeanExecutor`) and, with ``--recorder``, a recorder stand-in
takes every topic. Tick by tick, as the lockstep graph does, a process publishes its
topics of a tick (the bytes of a real message of each, from a bag of the scenario) once
it has the messages of that tick its graph nodes wait for from the other processes
(``nodes/wiring.py``; the plant waits for the commands of the tick before). The topics a
graph node of another process waits for go first, the others after
(``Process.urgent_topics``, as the containers hold them). Topics slower than the tick
go out at their catalog rate, those published on change or only with a grasp not at all.

No stage runs, nothing is decoded, checked or recorded: the real-time factor measured
here is what rclpy and Fast DDS allow the deployment on this machine, the bound of
``bench/graph.py``'s lockstep figure. The CPU of every process per tick is reported
beside it, and the messages a reader missed: /clock is best effort, and a reliable
topic keeps its last few messages only, which a reader that falls behind a process
never held back (``one``) loses.

    python bench/messaging_floor.py [--processes sim-flight] [--recorder] [--seconds 10]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common import write_results  # noqa: E402
from msgs_py import topics as T  # noqa: E402
from msgs_py.topics import CATALOG  # noqa: E402
from tools.graph import DEPLOYMENTS, TIMEKEEPER  # noqa: E402

BAG = ROOT / "bags" / "demo_collision_reaction"
TICK_HZ = 200.0
RECORDER = "recorder"


def tick_topics() -> dict[str, int]:
    """Topic name -> its period in ticks, for the topics published at a catalog rate."""
    return {t.name: max(1, round(TICK_HZ / t.rate_hz)) for t in CATALOG.values()
            if t.rate_hz and not t.only_with}


def plan(deployment: str, recorder: bool) -> dict[str, dict]:
    """Per process: its graph nodes in the graph's order, each with the topics it publishes, the tick inputs it
    waits for (topic -> tick offset: 0 the same tick, 1 the tick before, as the plant's
    commands) and its period in ticks (the scene runs at its markers' rate); the slower
    topics it only takes from other processes."""
    from nodes.wiring import WIRING
    periods = tick_topics()
    producer = {}
    for proc in DEPLOYMENTS[deployment]:
        for spec in proc.nodes:
            for t in CATALOG.values():
                if t.producer == spec.producer and t.name in periods:
                    producer[t.name] = (proc.name, spec.name)
    out = {}
    for proc in DEPLOYMENTS[deployment]:
        urgent = proc.urgent_topics()
        nodes, takes = [], set()
        for spec in proc.nodes:
            mine = sorted((n for n, (_, node) in producer.items() if node == spec.name),
                          key=lambda n: (n not in urgent, n))
            waits = {}
            for port in WIRING[spec.name].inputs if spec.name in WIRING else ():
                name = port.topic.name
                if name not in producer:
                    continue
                if periods[name] == 1:
                    # the plant steps to tick k on the commands of k - 1
                    waits[name] = int(port.previous or spec.name == TIMEKEEPER)
                elif producer[name][0] != proc.name:
                    takes.add(name)
            nodes.append({"name": spec.name, "publishes": mine, "waits": waits,
                          "period": min((periods[n] for n in mine), default=1)})
        if any(s.sim_time for s in proc.nodes) and producer[T.CLOCK.name][0] != proc.name:
            takes.add(T.CLOCK.name)
        external = {t for node in nodes for t in node["waits"] if producer[t][0] != proc.name}
        out[proc.name] = {"nodes": nodes, "takes": sorted(takes | external),
                          "waits": sorted(external), "urgent": sorted(urgent)}
    if recorder:
        out[RECORDER] = {"nodes": [], "takes": sorted(producer), "waits": [], "urgent": []}
    for p in out.values():            # readers in other processes, for the start's matching
        p["readers"] = {t: sum(t in q["takes"] for q in out.values())
                        for node in p["nodes"] for t in node["publishes"]}
    return out


def can_run(node: dict, k: int, count) -> bool:
    """Can a graph node of the plan do tick ``k`` (``count(topic)``: ticks of it so far)?
    Off its period it takes nothing, so it waits for nothing."""
    return k % node["period"] != 0 or all(count(t) >= k + 1 - off
                                          for t, off in node["waits"].items())


def sample_bytes(names: list[str]) -> dict[str, bytes]:
    """One real message of each topic from the demo bag (a default message if none)."""
    from mcap.reader import make_reader
    from rclpy.serialization import serialize_message
    found: dict[str, bytes] = {}
    for path in sorted(BAG.glob("*.mcap")):
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(topics=names):
                found.setdefault(channel.topic, message.data)
                if len(found) == len(names):
                    break
    for name in names:
        found.setdefault(name, serialize_message(CATALOG[name].type()))
    return found


def role(name: str, deployment: str, recorder: bool, ticks: int) -> None:
    """One process of the plan: publish tick by tick as its waits allow; print its figures."""
    import rclpy
    from rclpy.node import Node
    from nodes.executor import LeanExecutor
    from nodes.process import destroy_nodes

    p = plan(deployment, recorder)[name]
    periods = tick_topics()
    rclpy.init()
    node = Node(f"messaging_floor_{name.replace('-', '_')}")
    got = dict.fromkeys(p["takes"], 0)

    def counter(topic):
        def receive(_data):
            got[topic] += 1
        return receive
    for topic in got:
        t = CATALOG[topic]
        node.create_subscription(t.type, t.relative, counter(topic), t.qos, raw=True)
    published = [t for n in p["nodes"] for t in n["publishes"]]
    pubs = {topic: node.create_publisher(CATALOG[topic].type, CATALOG[topic].relative,
                                         CATALOG[topic].qos) for topic in published}
    urgent = set(p["urgent"])
    data = sample_bytes(published)
    executor = LeanExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + 30.0
    while any(pubs[t].get_subscription_count() < n for t, n in p["readers"].items()):
        if time.monotonic() > deadline:
            raise SystemExit(f"messaging_floor {name}: readers not matched in 30 s")
        executor.spin_once(timeout_sec=0.05)
    time.sleep(1.0)           # the other processes' publishers matched too
    t0, c0 = time.perf_counter(), time.process_time()
    if not p["nodes"]:               # a reader only: from its first message to its last
        expected = sum(-(-ticks // periods[t]) for t in p["takes"])
        while sum(got.values()) == 0:
            executor.spin_once(timeout_sec=5.0)
        t0, c0 = time.perf_counter(), time.process_time()
        last, t_last = 0, t0
        while sum(got.values()) < expected and time.perf_counter() - t_last < 3.0:
            executor.spin_once(timeout_sec=1.0)
            if sum(got.values()) > last:
                last, t_last = sum(got.values()), time.perf_counter()
    done = dict.fromkeys((n["name"] for n in p["nodes"]), 0)   # ticks each node has done
    made = dict.fromkeys(published, 0)                         # ticks of each local topic
    held: list[str] = []
    while p["nodes"] and min(done.values()) < ticks:
        moved = False
        for n in p["nodes"]:
            k = done[n["name"]]
            if k >= ticks:
                continue
            if not can_run(n, k, lambda t: got[t] if t in got else made[t]):
                continue
            if k % n["period"] == 0:
                if k == 0 and n is p["nodes"][0]:     # timed from the first tick out
                    t0, c0 = time.perf_counter(), time.process_time()
                for topic in n["publishes"]:
                    if k % periods[topic] == 0:
                        if topic in urgent:
                            pubs[topic].publish(data[topic])
                        else:
                            held.append(topic)
                        made[topic] += 1
            done[n["name"]] = k + 1
            moved = True
        if not moved:
            for topic in held:        # what only outside readers take, before the wait
                pubs[topic].publish(data[topic])
            held.clear()
            executor.spin_once(timeout_sec=5.0)
    for topic in held:
        pubs[topic].publish(data[topic])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    time.sleep(1.0 if p["nodes"] else 0.0)     # the readers take the last ticks
    print(json.dumps({"process": name, "ticks": ticks, "wall_s": wall,
                      "cpu_us_per_tick": cpu / ticks * 1e6,
                      "published_per_tick": sum(1 / periods[t] for t in published),
                      "taken": sum(got.values()),
                      "missing": {t: -(-ticks // periods[t]) - n for t, n in got.items()
                                  if n < -(-ticks // periods[t]) and not p["nodes"]}}),
          flush=True)
    executor.remove_node(node)        # as nodes/process.py: out of the wait set first
    executor.shutdown()
    destroy_nodes([node])


def run(deployment: str, recorder: bool, ticks: int) -> dict:
    """All the plan's processes at once: the figures of each, and the real-time factor of
    the process that keeps the time (the plant's, as the graph's)."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 40))
    procs = [subprocess.Popen([sys.executable, __file__, "--role", name, "--processes",
                               deployment, "--ticks", str(ticks)]
                              + (["--recorder"] if recorder else []),
                              env=env, stdout=subprocess.PIPE, text=True)
             for name in plan(deployment, recorder)]
    rows = []
    for proc in procs:
        out, _ = proc.communicate(timeout=300)
        if proc.returncode:
            raise SystemExit(f"messaging_floor: a process failed (exit {proc.returncode})")
        rows.append(json.loads(out.strip().splitlines()[-1]))
    timekeeper = next(proc.name for proc in DEPLOYMENTS[deployment]
                      if any(spec.name == TIMEKEEPER for spec in proc.nodes))
    wall = next(r["wall_s"] for r in rows if r["process"] == timekeeper)
    return {"deployment": deployment, "recorder": recorder, "ticks": ticks,
            "real_time_factor": ticks / TICK_HZ / wall, "processes": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--processes", default="sim-flight", choices=sorted(DEPLOYMENTS))
    parser.add_argument("--recorder", action="store_true", help="a recorder stand-in too")
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds")
    parser.add_argument("--role", help=argparse.SUPPRESS)
    parser.add_argument("--ticks", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        role(args.role, args.processes, args.recorder, args.ticks)
        return
    r = run(args.processes, args.recorder, round(args.seconds * TICK_HZ))
    print(f"messaging floor, {r['deployment']}{' with the recorder' if r['recorder'] else ''}, "
          f"{r['ticks']} ticks: real-time factor {r['real_time_factor']:.2f}")
    for row in r["processes"]:
        print(f"  {row['process']:>12}: {row['cpu_us_per_tick']:7.0f} us CPU per tick, "
              f"{row['published_per_tick']:5.1f} messages out, {row['taken']} taken"
              + (f", missing {row['missing']}" if row["missing"] else ""))
    suffix = f"{r['deployment']}{'_recorder' if r['recorder'] else ''}"
    write_results(f"messaging_floor_{suffix}", r)


if __name__ == "__main__":
    main()
