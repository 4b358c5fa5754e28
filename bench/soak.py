"""Benchmark: a long run of the whole graph, recorder on, to show that nothing creeps.

Per deployment (``sim-flight``, the default, and ``per-node``), one lockstep run of
``--scenario`` (default ``contact_free_long``) stretched to ``--duration`` simulated
seconds (default 600), with ``freeflyer launch --bag``, in this process (its graph's
processes as children):

* every ``--period`` wall seconds (default 10), per process: RSS, CPU time, open file
  descriptors, threads (``/proc/<pid>/status``, ``/proc/<pid>/fd``), the bag's size on
  disk, and the simulated time then (the bag's ``/clock``: its log time against its
  publish time);
* **RSS growth** per process from its first sample at or after the first simulated
  minute (half the run if it is shorter) to its last;
* from the bag, **every 200 Hz topic's ticks**: messages, distinct stamps, the run's
  ticks (0 to the end) without one;
* **lockstep time-outs** (the plant's end line), and the recorder's **taken, written,
  dropped and lost** message counts (its last ``/diagnostics`` report in the bag, and
  its closing line);
* **bag growth**: MB per simulated minute (the compressed chunks and their message
  indexes, by the chunk's first log time) and MB per simulated second over the run
  (``config/bag.yaml``'s estimate).

Targets (the issue's): RSS growth <= 10 % after the first minute, 0 lost ticks, 0
lockstep time-outs. Figures go to ``bench/results/soak.json``.

    python bench/soak.py [--duration 600] [--period 10] [--processes sim-flight per-node]
                         [--scenario FILE] [--keep DIR]
"""
from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.chdir(REPO)

from common import write_results  # noqa: E402
from graph import (END_LINE, ProcSampler, _Lines, _proc_cpu_s, _proc_name,  # noqa: E402
                   _scenario_with_duration)
from msgs_py import bag as B  # noqa: E402
from msgs_py import topics as T  # noqa: E402
from sim_bridge.config import CONFIG_DIR  # noqa: E402

DEFAULT_SCENARIO = CONFIG_DIR / "scenarios" / "contact_free_long.yaml"
TICK_HZ = 200.0                                  # the control path's topics
RSS_GROWTH_TARGET = 10.0                         # [%]
SETTLE_S = 60.0                                  # [s simulated] RSS baseline from here


def _proc_status(pid: int) -> dict[str, float] | None:
    """RSS [MB], threads, open file descriptors of ``pid``."""
    try:
        status = dict(line.split(":", 1) for line in
                      Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line)
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None
    return {"rss_mb": int(status["VmRSS"].split()[0]) / 1024.0,
            "threads": int(status["Threads"]), "fds": fds}


class SoakSampler(ProcSampler):
    """Every ``period`` s: each child process's RSS, CPU, fds, threads, and the bag's size."""

    def __init__(self, bag: Path, period: float):
        super().__init__(period)
        self.bag = bag
        self.rows: list[dict] = []

    def run(self) -> None:
        while not self._halt.is_set():
            row = {"wall": time.time(), "bag_mb": _bag_mb(self.bag), "processes": {}}
            for pid in self._children():
                name = self.names.get(pid) or _proc_name(pid)
                status, cpu = _proc_status(pid), _proc_cpu_s(pid)
                if name is None or status is None or cpu is None:
                    continue
                self.names[pid] = name
                row["processes"][name] = status | {"cpu_s": cpu}
            self.rows.append(row)
            self._halt.wait(self.period)


def _bag_mb(path: Path) -> float:
    return sum(f.stat().st_size for f in path.glob("*.mcap")) / 1e6 if path.is_dir() else 0.0


def _sim_of_wall(bag: Path) -> tuple[np.ndarray, np.ndarray]:
    """(wall [s], simulated [s]) of the bag's /clock messages."""
    pairs = [(m.publish_time * 1e-9, m.log_time * 1e-9) for m in B.iter_raw(bag, [T.CLOCK.name])]
    wall, sim = (np.array(x) for x in zip(*pairs))
    return wall, sim


def tick_topics(bag: Path, duration: float) -> dict[str, dict]:
    """Per 200 Hz topic: messages, distinct stamps, and the ticks of the run (0 to
    ``duration``) without one (the first few listed)."""
    names = [t.name for t in T.CATALOG.values() if t.rate_hz == TICK_HZ]
    stamps: dict[str, set[int]] = {n: set() for n in names}
    counts = dict.fromkeys(names, 0)
    for m in B.iter_raw(bag, names):
        stamps[m.topic].add(m.log_time)
        counts[m.topic] += 1
    tick = round(1e9 / TICK_HZ)
    grid = range(0, round(duration * TICK_HZ) * tick + 1, tick)
    out = {}
    for name in names:
        missing = [ns for ns in grid if ns not in stamps[name]]
        out[name] = {"messages": counts[name], "ticks": len(stamps[name]),
                     "missing": len(missing), "first_missing_s": [ns * 1e-9 for ns in missing[:5]]}
    return out


def recorder_counts(bag: Path, lines: list[str]) -> dict:
    """The recorder's last report in the bag (taken, written, dropped, lost) and its
    closing line."""
    last = None
    for m in B.iter_messages(bag, [T.DIAGNOSTICS.name]):
        last = next((st for st in m.msg.status if st.name == "recorder"), None) or last
    values = {kv.key: kv.value for kv in last.values} if last is not None else {}
    keys = ("messages_taken", "messages_written", "messages_dropped", "messages_lost")
    closed = next((line.split("] ", 2)[-1] for line in lines if "bag closed:" in line), "")
    return {k: int(values[k]) for k in keys if k in values} | {"closing_line": closed}


def bag_growth(bag: Path, duration: float) -> dict:
    """MB per simulated minute (the compressed chunks and their message indexes, by the
    chunk's first log time), and per second over the whole bag."""
    per_minute: dict[int, float] = {}
    for f in B.bag_files(bag):
        with B.McapFile(f) as mf:
            for c in mf.summary.chunk_indexes if mf.summary else ():
                minute = int(c.message_start_time * 1e-9 // 60)
                size = (c.chunk_length + c.message_index_length) / 1e6
                per_minute[minute] = per_minute.get(minute, 0.0) + size
    total = _bag_mb(bag)
    return {"mb_per_sim_minute": [round(per_minute[k], 3) for k in sorted(per_minute)],
            "mb_total": total, "mb_per_sim_second": total / duration,
            "files": len(B.bag_files(bag))}


def rss_growth(rows: list[dict], wall: np.ndarray, sim: np.ndarray, duration: float) -> dict:
    """Per process: RSS at the baseline (first sample at or after the first simulated
    minute, or half the run), at the end, growth [%]; peak fds and threads."""
    settle = min(SETTLE_S, duration / 2)
    out: dict[str, dict] = {}
    for row in rows:
        t = float(np.interp(row["wall"], wall, sim, left=-1.0, right=duration + 1))
        for name, p in row["processes"].items():
            o = out.setdefault(name, {"rss_start_mb": None, "samples": 0, "fds_max": 0,
                                      "threads_max": 0})
            if o["rss_start_mb"] is None and settle <= t <= duration:
                o["rss_start_mb"] = p["rss_mb"]
            if 0 <= t <= duration:
                o["rss_end_mb"] = p["rss_mb"]
            o["samples"] += 1
            o["fds_max"] = max(o["fds_max"], p["fds"])
            o["threads_max"] = max(o["threads_max"], p["threads"])
            o["cpu_s"] = p["cpu_s"]
    for o in out.values():
        if o["rss_start_mb"] and o.get("rss_end_mb"):
            o["rss_growth_percent"] = 100.0 * (o["rss_end_mb"] / o["rss_start_mb"] - 1.0)
    return out


def soak(scenario: Path, processes: str, period: float, duration: float, keep: Path) -> dict:
    from tools.launch import LaunchOptions, launch
    bag = keep / f"soak_{processes}"
    shutil.rmtree(bag, ignore_errors=True)
    out = _Lines(echo=False)
    sampler = SoakSampler(bag, period)
    t0 = time.time()
    sampler.start()
    try:
        code = launch(LaunchOptions(scenario=scenario, processes=processes, bag=bag,
                                    progress=False), out)
    finally:
        sampler.stop()
    text = "\n".join(out.lines)
    end = END_LINE.search(text)
    if code != 0 or end is None:
        raise RuntimeError(f"soak run failed (exit {code}):\n{text[-4000:]}")
    wall, sim = _sim_of_wall(bag)
    ticks = tick_topics(bag, duration)
    return {"processes": processes, "exit_code": code, "wall_s": time.time() - t0,
            "simulated_s": float(end["t"]), "lockstep_timeouts": int(end["timeouts"]),
            "tick_topics": ticks, "lost_ticks": sum(t["missing"] for t in ticks.values()),
            "recorder": recorder_counts(bag, out.lines), "bag": bag_growth(bag, duration),
            "per_process": rss_growth(sampler.rows, wall, sim, duration),
            "samples": sampler.rows}


def report(r: dict) -> None:
    print(f"\n== {r['processes']}: {r['simulated_s']:.0f} s simulated in {r['wall_s']:.0f} s wall")
    print(f"{'process':<14} {'RSS start':>10} {'RSS end':>9} {'growth':>8} {'fds':>5} "
          f"{'threads':>8} {'CPU s':>7}")
    worst = 0.0
    for name, p in sorted(r["per_process"].items()):
        growth = p.get("rss_growth_percent")
        worst = max(worst, growth or 0.0)
        print(f"{name:<14} {p['rss_start_mb'] or 0:>8.1f}MB {p.get('rss_end_mb', 0):>7.1f}MB "
              f"{'-' if growth is None else f'{growth:+.1f}%':>8} {p['fds_max']:>5} "
              f"{p['threads_max']:>8} {p['cpu_s']:>7.1f}")
    full = [n for n, t in r["tick_topics"].items() if t["missing"] == 0]
    print(f"200 Hz topics: {len(full)} of {len(r['tick_topics'])} without a missing tick; "
          f"lost ticks {r['lost_ticks']}; per topic "
          + ", ".join(f"{n} {t['ticks']}" for n, t in sorted(r["tick_topics"].items())))
    rec, bag = r["recorder"], r["bag"]
    print(f"lockstep time-outs {r['lockstep_timeouts']}; recorder taken "
          f"{rec.get('messages_taken')}, written {rec.get('messages_written')}, dropped "
          f"{rec.get('messages_dropped')}, lost {rec.get('messages_lost')}")
    print(f"bag: {bag['mb_total']:.1f} MB in {bag['files']} file(s), "
          f"{bag['mb_per_sim_second']:.3f} MB per simulated second; per simulated minute "
          f"{bag['mb_per_sim_minute']}")
    verdict = {"RSS growth <= 10 %": worst <= RSS_GROWTH_TARGET,
               "0 lost ticks": r["lost_ticks"] == 0,
               "0 lockstep time-outs": r["lockstep_timeouts"] == 0}
    print("targets: " + "; ".join(f"{k}: {'ok' if v else 'MISSED'}" for k, v in verdict.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="simulated seconds")
    ap.add_argument("--period", type=float, default=10.0, help="sampling period [s wall]")
    ap.add_argument("--processes", nargs="+", default=["sim-flight", "per-node"])
    ap.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    ap.add_argument("--keep", type=Path, help="keep the bags here (default: a temp dir)")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="soak_"))
    keep = a.keep or tmp
    keep.mkdir(parents=True, exist_ok=True)
    scenario = _scenario_with_duration(a.scenario, a.duration, tmp)
    results = {"machine": {"host": platform.node(), "cpus": os.cpu_count(),
                           "loadavg_at_start": Path("/proc/loadavg").read_text().split()[:3]},
               "scenario": str(a.scenario), "duration_s": a.duration, "period_s": a.period,
               "date": time.strftime("%Y-%m-%d %H:%M"), "runs": []}
    try:
        for processes in a.processes:
            run = soak(scenario, processes, a.period, a.duration, keep)
            report(run)
            results["runs"].append(run)
    finally:
        if a.keep is None:
            shutil.rmtree(tmp, ignore_errors=True)
    results["machine"]["loadavg_at_end"] = Path("/proc/loadavg").read_text().split()[:3]
    write_results("soak", results)


if __name__ == "__main__":
    main()
