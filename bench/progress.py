"""Does ``freeflyer launch``'s progress line slow the lockstep? The graph's CPU time per tick
with and without its reader, alternating in one run.

One ``freeflyer launch --quiet`` (sim-flight, recording; default: the contact-free
scenario, lengthened with ``--set scenario.duration`` to outlast the phases), and in this
process the launcher's reader of the figures
(:class:`tools.progress.Monitor`, polled every 2 s as the launcher does) created and
destroyed in turn: ``--phases`` phases of ``--seconds`` wall seconds each, off and on,
each measured after ``--settle`` seconds for DDS to (un)match. Per phase: the CPU time
(``/proc``, utime + stime, all threads) of the graph's processes (``sim``, ``flight``;
not the recorder, nor this one) over the ticks the plant published in it (the
``/truth/base_odom`` messages of the bag, by their DDS source time), and the
real-time factor.

    python bench/progress.py [--scenario F] [--phases 6] [--seconds 5]
"""
from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import write_results
from graph import _proc_cpu_s, _proc_name

from msgs_py import bag
from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from tools.progress import PERIOD, Monitor

GRAPH_PROCESSES = ("sim", "flight")


def _graph_pids(launcher: int) -> dict[str, int]:
    """The launcher's children that run graph nodes, by name."""
    out = {}
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                stat = Path(f"/proc/{entry.name}/stat").read_text()
            except OSError:
                continue
            if int(stat[stat.rindex(")") + 2:].split()[1]) == launcher:
                name = _proc_name(int(entry.name))
                if name in GRAPH_PROCESSES:
                    out[name] = int(entry.name)
    return out


def _cpu(pids: dict[str, int]) -> float:
    return sum(_proc_cpu_s(pid) or 0.0 for pid in pids.values())


def _phase(monitor: Monitor | None, seconds: float) -> None:
    """``seconds`` of wall time, polling the reader as the launcher does."""
    end, next_poll = time.monotonic() + seconds, 0.0
    while time.monotonic() < end:
        if monitor is not None and time.monotonic() >= next_poll:
            monitor.read()
            next_poll = time.monotonic() + PERIOD
        time.sleep(0.05)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default=str(CONFIG_DIR / "scenarios" / "contact_free_long.yaml"))
    p.add_argument("--phases", type=int, default=6, help="off and on in turn (default 6)")
    p.add_argument("--seconds", type=float, default=5.0, help="measured per phase [s wall]")
    p.add_argument("--settle", type=float, default=1.5, help="before each phase [s wall]")
    a = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_progress_"))
    lasts = a.phases * (a.seconds + a.settle) + 30.0      # [s simulated]: beyond the phases
    launcher = subprocess.Popen([sys.executable, "-m", "tools.cli", "launch", a.scenario,
                                 "--quiet", "--bag", str(tmp / "bag"),
                                 "--set", f"scenario.duration={lasts}"], stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
    for line in launcher.stdout:                       # the graph runs once every topic matched
        if "expected topics matched" in line or "recording starts without" in line:
            break
    pids = _graph_pids(launcher.pid)
    phases = []
    for i in range(a.phases):
        if launcher.poll() is not None:
            raise SystemExit(f"the graph ended before phase {i + 1}: {launcher.stdout.read()}")
        monitor = Monitor() if i % 2 else None
        time.sleep(a.settle)
        w0, c0 = time.time(), _cpu(pids)
        _phase(monitor, a.seconds)
        phases.append({"progress": monitor is not None, "wall": (w0, time.time()),
                       "cpu_s": _cpu(pids) - c0})
        if monitor is not None:
            monitor.close()
    os.killpg(launcher.pid, signal.SIGINT)
    launcher.communicate(timeout=60)
    publish = [m.publish_time * 1e-9 for m in bag.iter_raw(tmp / "bag", [T.TRUTH_BASE_ODOM.name])]
    for ph in phases:
        w0, w1 = ph["wall"]
        ph["ticks"] = sum(w0 <= t < w1 for t in publish)
        ph["cpu_us_per_tick"] = ph["cpu_s"] / max(ph["ticks"], 1) * 1e6
        ph["rtf"] = ph["ticks"] * 0.005 / (w1 - w0)
        print(f"progress {'on ' if ph['progress'] else 'off'}: {ph['ticks']:5d} ticks, "
              f"{ph['cpu_us_per_tick']:7.0f} us CPU per tick (sim + flight), "
              f"real-time factor {ph['rtf']:.2f}")
    by = {on: [ph["cpu_us_per_tick"] for ph in phases if ph["progress"] == on]
          for on in (False, True)}
    summary = {k: {"mean_us": statistics.mean(v), "values_us": v}
               for k, v in (("off", by[False]), ("on", by[True]))}
    print(f"CPU per tick: off {summary['off']['mean_us']:.0f} us, on "
          f"{summary['on']['mean_us']:.0f} us "
          f"({summary['on']['mean_us'] / summary['off']['mean_us'] - 1:+.1%})")
    write_results("progress", {"scenario": a.scenario, "phases": phases, "summary": summary,
                               "date": time.strftime("%Y-%m-%d"), "machine": os.uname().machine})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
