"""Benchmark: the whole graph's speed, side by side with its compute floor, and its latencies.

In one run, on the paper's collision-handling scenario (``collision_reaction``,
16 simulated s) unless told otherwise:

* **real-time factor** (simulated s / wall s, from the plant's first step to
  the scenario's end, start-up excluded; the plant logs that span) of
  - the lockstep graph, one process per node, with the recorder on
    (``freeflyer launch --processes per-node --bag``),
  - the same in the default deployment, a simulator and a flight-computer
    container (``--processes sim-flight``), with the recorder on,
  - the same graph in one process (``--processes one``), without a
    recorder, with the recorder process, and recording in that process
    (``--record-in-process``),
  - the **compute floor**: the graph's stages in one loop (``tools/loop.py``:
    the nodes' own stages, wiring and input checks, no DDS, no messages), with
    the compiled numerics and with the Python reference, interleaved, and the
    cost of each stage per tick;
* from each recorded run's bag: **per-hop latency**, median and p99. A
  stage's time at a stamp is the latest publish time (DDS source timestamp,
  wall clock) of its outputs with that header stamp; a hop is the
  difference to the stages it waits for, the latest of them (plant -> sensors ->
  attitude EKF and velocity KF side by side -> observer -> controller ->
  allocator -> plant at the next stamp). The graph latency is plant ->
  allocator at one stamp, the tick period plant -> plant;
* **CPU share and peak memory per node process** over the same span (from
  ``/proc/<pid>/stat`` utime + stime, all threads, and ``VmHWM``), with the
  machine's load (``/proc/stat``, ``/proc/loadavg``): the other engineers'
  processes share these cores;
* **real time** (``--realtime``, recorder on), per-node, sim-flight and one
  process (with the recorder process, and recording in process):
  missed deadlines (the plant's count, ``sim_bridge.clock.Deadlines``: late
  answers and skipped frames; its pacing starts once the graph has answered
  tick 0) and lockstep time-outs at 1x for ``--realtime-seconds`` simulated
  seconds, with, from the bag, the ticks whose commands were published after
  the plant's next tick (never in one process: the plant steps in the thread
  that runs the chain, its lateness is in the plant's count); then a short
  search (runs of ``--search-seconds``) for the highest rate factor that
  still keeps 0 missed deadlines, and that rate for the full duration (if it
  is 1/4x or faster).

Wall-clock figures depend on what else runs on the machine: each lockstep
figure is the median of ``--repeat`` runs, and the load is printed with it.
Figures go to ``bench/results/graph.json``.

    python bench/graph.py [--scenario FILE] [--repeat 3] [--realtime-seconds 60]
                          [--no-realtime] [--only floor|lockstep|realtime] [--keep DIR]
"""
from __future__ import annotations

import argparse
import os
import platform
import re
import shutil
import statistics
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.chdir(REPO)

from common import write_results  # noqa: E402
from msgs_py import topics as T  # noqa: E402
from sim_bridge.config import CONFIG_DIR  # noqa: E402

DEFAULT_SCENARIO = CONFIG_DIR / "scenarios" / "collision_reaction.yaml"
CLK_TCK = os.sysconf("SC_CLK_TCK")

#: The compute floor's numerics, run side by side (sim_bridge/numerics.py).
FLOOR_NUMERICS = ("python", "native")

#: Each stage of the tick chain and its stamped outputs, in causal order (the two
#: estimators side by side: both wait for the sensors only, the observer for both).
STAGES = (
    ("plant", (T.TRUTH_BASE_ODOM, T.TRUTH_JOINT_STATES, T.TRUTH_COM, T.TRUTH_CONTACT,
               T.TRUTH_CONTACT_POINT, T.TRUTH_VSCMG, T.TRUTH_BASE_ACCEL, T.TRUTH_THRUSTERS)),
    ("sensors", (T.SENSORS_IMU, T.SENSORS_JOINT_STATES, T.SENSORS_VSCMG,
                 T.SENSORS_STAR_TRACKER, T.SENSORS_CAMERA)),
    ("attitude_ekf", (T.ESTIMATION_ATTITUDE, T.ESTIMATION_ANGULAR_VELOCITY)),
    ("velocity_kf", (T.ESTIMATION_BASE_TWIST, T.ESTIMATION_TARGET_POSITION)),
    ("observer", (T.OBSERVER_RESIDUAL_MOMENTUM, T.OBSERVER_RESIDUAL_JOINTS,
                  T.OBSERVER_RESIDUAL_FORCE, T.OBSERVER_STATUS, T.OBSERVER_CONTACT,
                  T.OBSERVER_CONTACT_POINT)),
    ("controller", (T.CONTROL_GENERALIZED_FORCES, T.CONTROL_SETPOINT)),
    ("allocator", (T.ACTUATORS_BASE_WRENCH, T.ACTUATORS_THRUSTERS, T.ACTUATORS_VSCMG,
                   T.ACTUATORS_JOINT_TORQUES)),
)
#: The stages each stage waits for within a tick (the plant: the allocator, one tick before).
WAITS_FOR = {"sensors": ("plant",), "attitude_ekf": ("sensors",), "velocity_kf": ("sensors",),
             "observer": ("attitude_ekf", "velocity_kf"), "controller": ("observer",),
             "allocator": ("controller",)}

END_LINE = re.compile(
    r"\[plant\]: scenario end at t=(?P<t>[\d.]+) s: (?P<ticks>\d+) ticks in (?P<wall>[\d.]+) s "
    r"wall \(real-time factor [\d.]+; (?P<stepping>[\d.]+) s from the first step: [\d.]+\); "
    r"lockstep timeouts (?P<timeouts>\d+), missed deadlines (?P<missed>\d+) \(skipped frames "
    r"(?P<skipped>\d+)\), rejected commands \d+(?:, answer latency median (?P<answer_median>"
    r"[\d.]+) ms, p99 (?P<answer_p99>[\d.]+) ms over (?P<answered>\d+) ticks)?")
LOG_STAMP = re.compile(r"\[INFO\] \[(?P<epoch>\d+\.\d+)\] \[plant\]: scenario end")


# ======================================================================= floor
def compute_floor(scenario_path: Path, numerics: str) -> dict:
    """The graph's stages in one loop (tools/loop.py, the nodes' own stages and wiring, no
    DDS): real-time factor and cost per tick by stage, with ``numerics`` (native | python)."""
    from tools.loop import Loop
    modes, bodies = [], set()

    def on_tick(ns: int, payloads: dict) -> None:
        if payloads.get(T.CONTROL_MODE.name) is not None:
            modes.append(payloads[T.CONTROL_MODE.name])
        bodies.add(payloads[T.OBSERVER_CONTACT.name].frame)

    loop = Loop(scenario_path, numerics=numerics)
    cpu0 = time.process_time()
    run = loop.run(on_tick, timed=True)
    cpu, simulated = time.process_time() - cpu0, run.ticks * loop.plant.sim.dt
    return {"numerics": numerics, "simulated_s": simulated, "wall_s": run.wall_s, "cpu_s": cpu,
            "real_time_factor": simulated / run.wall_s, "real_time_factor_cpu": simulated / cpu,
            "us_per_tick": {name: v / run.ticks * 1e6 for name, v in run.cost_s.items()},
            "us_per_tick_total": run.wall_s / run.ticks * 1e6,
            "modes": modes, "isolated_bodies": sorted(bodies)}


# ================================================================ /proc reading
def _proc_cpu_s(pid: int) -> float | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK      # utime + stime


def _proc_wakeups(pid: int) -> int | None:
    """Voluntary context switches of the main thread: how often it blocked (then woke)."""
    try:
        for line in Path(f"/proc/{pid}/task/{pid}/status").read_text().splitlines():
            if line.startswith("voluntary_ctxt_switches:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _proc_hwm_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _proc_name(pid: int) -> str | None:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    for a in argv:
        a = a.decode(errors="replace")
        if a == "tools.container":         # python -m tools.container NAME ...
            i = argv.index(b"tools.container")
            return argv[i + 1].decode(errors="replace") if i + 1 < len(argv) else "container"
        base = os.path.basename(a)
        if base.startswith("freeflyer-"):
            return base[len("freeflyer-"):].replace("-", "_")
    return None


def _machine_busy() -> tuple[float, float]:
    """(busy, total) jiffies of all CPUs."""
    v = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    idle = v[3] + v[4]
    return sum(v) - idle, sum(v)


class ProcSampler(threading.Thread):
    """Samples every child process of this one (its node processes) every ``period`` s."""

    def __init__(self, period: float = 0.1):
        super().__init__(daemon=True)
        self.period = period
        self.samples: dict[int, list[tuple[float, float, float, int]]] = defaultdict(list)
        self.names: dict[int, str] = {}
        self.machine: list[tuple[float, float, float]] = []
        self._halt = threading.Event()

    def _children(self) -> list[int]:
        me, out = os.getpid(), []
        for entry in os.scandir("/proc"):
            if not entry.name.isdigit():
                continue
            try:
                stat = Path(f"/proc/{entry.name}/stat").read_text()
            except OSError:
                continue
            if int(stat[stat.rindex(")") + 2:].split()[1]) == me:
                out.append(int(entry.name))
        return out

    def run(self) -> None:
        while not self._halt.is_set():
            now = time.time()
            for pid in self._children():
                if pid not in self.names:
                    name = _proc_name(pid)
                    if name is None:
                        continue
                    self.names[pid] = name
                cpu, hwm, wake = _proc_cpu_s(pid), _proc_hwm_mb(pid), _proc_wakeups(pid)
                if cpu is not None and hwm is not None and wake is not None:
                    self.samples[pid].append((now, cpu, hwm, wake))
            busy, total = _machine_busy()
            self.machine.append((now, busy, total))
            self._halt.wait(self.period)

    def stop(self) -> None:
        self._halt.set()
        self.join()

    def per_node(self, t0: float, t1: float, ticks: int) -> dict[str, dict]:
        """By node over [t0, t1] (interpolated): CPU share [% of one core], CPU and main-thread
        wake-ups per tick; peak memory."""
        out = {}
        for pid, s in self.samples.items():
            ts = np.array([x[0] for x in s])
            if ts.size < 2 or ts[0] > t0 or ts[-1] < t1 - 2 * self.period:
                continue     # not alive over the window (or a short-lived helper)
            t_end = min(t1, ts[-1])
            c0, c1 = np.interp([t0, t_end], ts, [x[1] for x in s])
            w0, w1 = np.interp([t0, t_end], ts, [x[3] for x in s])
            share = (t_end - t0) / (t1 - t0)
            out[self.names[pid]] = {"cpu_percent": 100.0 * (c1 - c0) / (t_end - t0),
                                    "cpu_us_per_tick": (c1 - c0) / (ticks * share) * 1e6,
                                    "wakeups_per_tick": (w1 - w0) / (ticks * share),
                                    "peak_rss_mb": max(x[2] for x in s)}
        return out

    def machine_busy_percent(self, t0: float, t1: float) -> float:
        """All CPUs busy [% of one core] over [t0, t1] (ours and everyone else's)."""
        ts = np.array([m[0] for m in self.machine])
        busy = np.interp([t0, t1], ts, [m[1] for m in self.machine])
        return 100.0 * (busy[1] - busy[0]) / CLK_TCK / (t1 - t0)


# =============================================================== graph runs
class _Lines:
    """A ``write``/``flush`` sink for the launcher's output; keeps the lines."""

    def __init__(self, echo: bool = False):
        self.lines: list[str] = []
        self.echo = echo
        self._part = ""

    def write(self, text: str) -> None:
        self._part += text
        *done, self._part = self._part.split("\n")
        self.lines += done
        if self.echo:
            sys.stdout.write(text)

    def flush(self) -> None:
        pass


#: The graph's ways of running, measured side by side: (key, label, recorder on, options of
#: ``run_graph``). The recorded ones also run in real time (the late ticks are read from the
#: bag).
MODES = (
    ("multiprocess_recorder", "per-node processes, recorder on", True,
     {"processes": "per-node"}),
    ("sim_flight_recorder", "sim-flight (two containers), recorder on", True,
     {"processes": "sim-flight"}),
    ("composed", "one process, no recorder", False, {"processes": "one"}),
    ("composed_recorder", "one process, recorder process", True, {"processes": "one"}),
    ("composed_in_process", "one process, recording in process (--record-in-process)", True,
     {"processes": "one", "record_in_process": True}),
)


def run_graph(scenario: Path, *, processes: str, bag: Path | None = None,
              record_in_process: bool = False, realtime: bool = False, rate: float = 1.0,
              echo: bool = False) -> dict:
    """One ``freeflyer launch --processes PROCESSES`` (in this process, the graph's processes
    as children), measured."""
    from tools.launch import LaunchOptions, launch

    opts = LaunchOptions(scenario=scenario, processes=processes, bag=bag, realtime=realtime,
                         rate=rate, record_in_process=record_in_process, progress=False)
    out = _Lines(echo)
    sampler = ProcSampler()
    load_before = Path("/proc/loadavg").read_text().split()[:3]
    sampler.start()
    try:
        code = launch(opts, out)
    finally:
        sampler.stop()
    text = "\n".join(out.lines)
    end = END_LINE.search(text)
    stamp = LOG_STAMP.search(text)
    if code != 0 or end is None or stamp is None:
        raise RuntimeError(f"graph run failed (exit {code}):\n{text[-4000:]}")
    t_end = float(stamp["epoch"])
    stepping = float(end["stepping"])
    t_first = t_end - stepping
    result = {"exit_code": code, "simulated_s": float(end["t"]), "ticks": int(end["ticks"]),
              "stepping_wall_s": stepping, "real_time_factor": float(end["t"]) / stepping,
              "lockstep_timeouts": int(end["timeouts"]),
              "missed_deadlines_plant": int(end["missed"]),
              "skipped_frames_plant": int(end["skipped"]),
              "answer_latency_plant": None if end["answered"] is None else {
                  "median_ms": float(end["answer_median"]), "p99_ms": float(end["answer_p99"]),
                  "n": int(end["answered"])},
              "nodes": sampler.per_node(t_first, t_end, int(end["ticks"])),
              "machine_busy_percent": sampler.machine_busy_percent(t_first, t_end),
              "loadavg_before": load_before,
              "loadavg_after": Path("/proc/loadavg").read_text().split()[:3],
              "first_step_epoch": t_first, "end_epoch": t_end}
    ours = sum(n["cpu_percent"] for name, n in result["nodes"].items())
    result["graph_cpu_percent"] = ours
    result["others_cpu_percent"] = result["machine_busy_percent"] - ours
    return result


# ============================================================ bag analysis
def stage_times(bag_path: Path) -> dict[str, dict[int, int]]:
    """stage -> {header stamp [ns]: latest publish time [ns wall] of its outputs}."""
    from msgs_py import bag as B

    stage_of = {t.name: name for name, topics in STAGES for t in topics}
    times: dict[str, dict[int, int]] = {name: {} for name, _ in STAGES}
    for m in B.iter_raw(bag_path, list(stage_of), order="file"):
        d = times[stage_of[m.topic]]
        if m.publish_time > d.get(m.log_time, 0):
            d[m.log_time] = m.publish_time
    return times


def _stats_ms(values: list[float]) -> dict:
    if not values:
        return {"n": 0}
    a = np.array(values) * 1e-6
    return {"n": int(a.size), "median_ms": float(np.median(a)),
            "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def latencies(times: dict[str, dict[int, int]], tick_ns: int) -> dict:
    """Per-hop, graph and tick latencies (stamp 0 skipped: it is re-sent at start-up)."""
    names = [name for name, _ in STAGES]
    stamps = sorted(s for s in times["plant"] if s > 0
                    and all(s in times[n] for n in names) and s + tick_ns in times["plant"])
    hops = {}
    for b, before in WAITS_FOR.items():
        hops[f"{' | '.join(before)} -> {b}"] = _stats_ms(
            [times[b][s] - max(times[a][s] for a in before) for s in stamps])
    hops["allocator -> plant (next tick)"] = _stats_ms(
        [times["plant"][s + tick_ns] - times["allocator"][s] for s in stamps])
    return {"hops": hops,
            "graph_plant_to_allocator": _stats_ms(
                [times["allocator"][s] - times["plant"][s] for s in stamps]),
            "tick_period_plant_to_plant": _stats_ms(
                [times["plant"][s + tick_ns] - times["plant"][s] for s in stamps]),
            "stamps": len(stamps)}


def late_ticks(times: dict[str, dict[int, int]], tick_ns: int) -> dict:
    """Realtime: ticks after the graph's first answer (start-up excluded) whose commands were
    published after the plant published its next tick, i.e. after it had stepped without them
    (the plant's own criterion, minus the delivery time)."""
    plant, alloc = times["plant"], times["allocator"]
    if not alloc:
        return {"checked": 0, "late": None, "first_answered_stamp_s": None}
    first = min(alloc)                      # the first tick the whole graph answered
    checked = late = 0
    for s in sorted(plant):
        nxt = plant.get(s + tick_ns)
        if s < first or nxt is None:
            continue
        checked += 1
        if s not in alloc or alloc[s] > nxt:
            late += 1
    return {"checked": checked, "late": late, "first_answered_stamp_s": first * 1e-9}


# =================================================================== driver
def _scenario_with_duration(src: Path, seconds: float, tmp: Path) -> Path:
    params = yaml.safe_load(src.read_text())
    params["/**"]["ros__parameters"]["scenario"]["duration"] = float(seconds)
    path = tmp / f"{src.stem}_{seconds:g}s.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def _median(runs: list[dict], key: str) -> float:
    return float(statistics.median(r[key] for r in runs))


def realtime_run(scenario: Path, rate: float, tmp: Path, tick_ns: int, tag: str,
                 mode: dict) -> dict:
    bag_path = tmp / f"rt_{tag}"
    r = run_graph(scenario, bag=bag_path, realtime=True, rate=rate, **mode)
    r["rate"] = rate
    times = stage_times(bag_path)
    r["late_ticks_bag"] = late_ticks(times, tick_ns)
    r["latency"] = latencies(times, tick_ns)
    shutil.rmtree(bag_path, ignore_errors=True)
    print(f"  realtime x{rate:g} {tag}: missed deadlines "
          f"{r['missed_deadlines_plant']} (skipped frames {r['skipped_frames_plant']}) of "
          f"{r['ticks'] + r['skipped_frames_plant']} periods"
          f" (bag: {r['late_ticks_bag']['late']} of {r['late_ticks_bag']['checked']} late), "
          f"achieved factor {r['real_time_factor']:.2f}, load {' '.join(r['loadavg_before'])}",
          flush=True)
    return r


def rate_search(scenario: Path, tmp: Path, tick_ns: int, mode: dict, key: str,
                min_rate: float = 1 / 16, max_rate: float = 16.0
                ) -> tuple[float | None, list[dict]]:
    """Highest rate factor with 0 missed deadlines (the plant's count): from 1x, doubling
    while it holds or halving until it does, then one bisection step."""
    tried: list[dict] = []

    def ok(rate: float) -> bool:
        r = realtime_run(scenario, rate, tmp, tick_ns, f"search_{rate:g}_{key}", mode)
        tried.append(r)
        return r["missed_deadlines_plant"] == 0

    rate = 1.0
    if ok(rate):
        good, bad = rate, None
        while rate * 2 <= max_rate:
            rate *= 2
            if not ok(rate):
                bad = rate
                break
            good = rate
    else:
        good, bad = None, rate
        while rate / 2 >= min_rate:
            rate /= 2
            if ok(rate):
                good = rate
                break
            bad = rate
    if good is not None and bad is not None:
        mid = round((good + bad) / 2, 3)
        if ok(mid):
            good = mid
    return good, tried


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    parser.add_argument("--repeat", type=int, default=3, help="runs per lockstep figure")
    parser.add_argument("--realtime-seconds", type=float, default=60.0)
    parser.add_argument("--search-seconds", type=float, default=8.0,
                        help="simulated seconds of each run of the rate search")
    parser.add_argument("--no-realtime", action="store_true")
    parser.add_argument("--only", choices=("floor", "lockstep", "realtime"))
    parser.add_argument("--keep", type=Path, help="keep the bags in this directory")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from sim_bridge.schema import load_plant
    tick_ns = load_plant().tick_ns
    tmp = Path(tempfile.mkdtemp(prefix="bench_graph_"))
    keep = args.keep
    if keep:
        keep.mkdir(parents=True, exist_ok=True)
    results: dict = {"scenario": str(args.scenario), "machine": {
        "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
        "loadavg_at_start": Path("/proc/loadavg").read_text().split()[:3]}}
    want = (lambda part: args.only in (None, part))
    try:
        if want("floor"):
            print(f"compute floor ({args.scenario.name}), {args.repeat} runs of each numerics, "
                  f"interleaved ...", flush=True)
            floors: dict[str, list[dict]] = {n: [] for n in FLOOR_NUMERICS}
            for _ in range(args.repeat):
                for numerics in FLOOR_NUMERICS:
                    floors[numerics].append(compute_floor(args.scenario, numerics))
            results["floor"] = {n: {"runs": runs,
                                    "real_time_factor": _median(runs, "real_time_factor"),
                                    "real_time_factor_cpu": _median(runs, "real_time_factor_cpu")}
                                for n, runs in floors.items()}
            results["floor"]["native_over_python"] = (
                results["floor"]["native"]["real_time_factor"]
                / results["floor"]["python"]["real_time_factor"])
        if want("lockstep"):
            runs: dict[str, list[dict]] = {key: [] for key, *_ in MODES}
            for i in range(args.repeat):      # interleaved, so all see the same load
                for key, label, recorded, mode in MODES:
                    print(f"lockstep run {i + 1}/{args.repeat}: {label} ...", flush=True)
                    bag_path = (keep or tmp) / f"lockstep_{key}_{i}" if recorded else None
                    if bag_path is not None:
                        shutil.rmtree(bag_path, ignore_errors=True)
                    r = run_graph(args.scenario, bag=bag_path, **mode)
                    if bag_path is not None:
                        r["latency"] = latencies(stage_times(bag_path), tick_ns)
                        if not keep:
                            shutil.rmtree(bag_path, ignore_errors=True)
                    runs[key].append(r)
            for key, *_ in MODES:
                results[f"lockstep_{key}"] = {
                    "runs": runs[key], "real_time_factor": _median(runs[key], "real_time_factor")}
        if want("realtime") and not args.no_realtime:
            long = _scenario_with_duration(args.scenario, args.realtime_seconds, tmp)
            short = _scenario_with_duration(args.scenario, args.search_seconds, tmp)
            for key, label, recorded, mode in MODES:
                if not recorded:
                    continue
                print(f"realtime x1 {label}, {args.realtime_seconds:g} s ...", flush=True)
                rt1 = realtime_run(long, 1.0, tmp, tick_ns, f"x1_{key}", mode)
                print(f"rate search {label} ...", flush=True)
                best, tried = rate_search(short, tmp, tick_ns, mode, key)
                rt_best = None
                if best is not None and 0.25 <= best != 1.0:
                    print(f"realtime x{best:g} {label}, {args.realtime_seconds:g} s ...",
                          flush=True)
                    rt_best = realtime_run(long, best, tmp, tick_ns, f"x{best:g}_{key}", mode)
                results[f"realtime_{key}"] = {"x1": rt1, "best_rate": best, "search": tried,
                                              "at_best_rate": rt_best}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    results["machine"]["loadavg_at_end"] = Path("/proc/loadavg").read_text().split()[:3]
    report(results)
    write_results("graph", results)


def report(r: dict) -> None:
    m = r["machine"]
    print(f"\ngraph benchmark, {r['scenario']}, {m['cpus']} CPUs {m['processor']}, load average "
          f"{' '.join(m['loadavg_at_start'])} at start, {' '.join(m['loadavg_at_end'])} at end")
    if "floor" in r:
        f = r["floor"]
        print("\ncompute floor (the stages in one loop, no DDS), median of "
              f"{len(f['native']['runs'])} runs each: native/python "
              f"{f['native_over_python']:.2f}x")
        per = {n: {k: statistics.median(run["us_per_tick"][k] for run in f[n]["runs"])
                   for k in f[n]["runs"][0]["us_per_tick"]} for n in FLOOR_NUMERICS}
        print(f"  {'':<14}" + "".join(f"{n:>22}" for n in FLOOR_NUMERICS))
        print(f"  {'real time':<14}" + "".join(
            f"{f[n]['real_time_factor']:17.2f}x    " for n in FLOOR_NUMERICS))
        for k in per["native"]:
            print(f"  {k:<14}" + "".join(f"{per[n][k]:12.0f} us/tick   " for n in FLOOR_NUMERICS))
    for key, label, *_ in MODES:
        key, label = f"lockstep_{key}", f"lockstep, {label}"
        if key not in r:
            continue
        g = r[key]
        rtfs = ", ".join(f"{x['real_time_factor']:.2f}" for x in g["runs"])
        print(f"\n{label}: real-time factor {g['real_time_factor']:.2f} (median; runs {rtfs})")
        run = sorted(g["runs"], key=lambda x: x["real_time_factor"])[len(g["runs"]) // 2]
        print(f"  median run: machine busy {run['machine_busy_percent']:.0f} % of one core "
              f"(graph {run['graph_cpu_percent']:.0f} %, others {run['others_cpu_percent']:.0f} "
              f"%), load {' '.join(run['loadavg_before'])}")
        for name, n in sorted(run["nodes"].items()):
            print(f"    {name:<14} CPU {n['cpu_percent']:5.1f} % "
                  f"({n['cpu_us_per_tick']:6.0f} us/tick, {n['wakeups_per_tick']:4.1f} "
                  f"wake-ups/tick)   peak RSS {n['peak_rss_mb']:6.1f} MB")
        if "latency" in run:
            lat = run["latency"]
            print(f"  latency over {lat['stamps']} ticks (publish times, ms)   median      p99")
            for hop, s in lat["hops"].items():
                print(f"    {hop:<34} {s['median_ms']:8.3f} {s['p99_ms']:8.3f}")
            for k in ("graph_plant_to_allocator", "tick_period_plant_to_plant"):
                s = lat[k]
                print(f"    {k:<34} {s['median_ms']:8.3f} {s['p99_ms']:8.3f}")
    for key, mode_label, *_ in MODES:
        key = f"realtime_{key}"
        if key not in r:
            continue
        rt = r[key]
        for label, run in (("x1", rt["x1"]), (f"x{rt['best_rate']}", rt["at_best_rate"])):
            if run is None:
                continue
            print(f"\nrealtime {label} {mode_label}, {run['simulated_s']:g} s: missed deadlines "
                  f"{run['missed_deadlines_plant']} of {run['ticks'] + run['skipped_frames_plant']}"
                  f" periods (skipped frames "
                  f"{run['skipped_frames_plant']}; bag: commands after the next tick "
                  f"{run['late_ticks_bag']['late']} of {run['late_ticks_bag']['checked']}), "
                  f"lockstep timeouts {run['lockstep_timeouts']}, achieved factor "
                  f"{run['real_time_factor']:.2f}")
            a = run.get("answer_latency_plant")
            if a:
                print(f"  end-to-end tick latency (the plant's tick out -> its commands in): "
                      f"median {a['median_ms']:.2f} ms, p99 {a['p99_ms']:.2f} ms over {a['n']} "
                      "ticks")
            g = run["latency"]["graph_plant_to_allocator"]
            if g["n"]:
                print(f"  from the bag's publish times (plant -> allocator): median "
                      f"{g['median_ms']:.2f} ms, p99 {g['p99_ms']:.2f} ms over {g['n']} ticks")
        print(f"highest rate factor with 0 missed deadlines ({mode_label}): {rt['best_rate']} "
              "(tried "
              + ", ".join(f"x{x['rate']:g}: {x['missed_deadlines_plant']}" for x in rt["search"])
              + ")")


if __name__ == "__main__":
    main()
