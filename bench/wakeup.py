"""Benchmark: how long this machine takes to wake a sleeping thread (no ROS, no DDS).

Every hop of the lockstep graph is a wake-up of the next node's process (and of
its DDS receive thread first), so the machine's wake-up latency bounds the
graph's per-hop latency and its tail. Two figures, as percentiles:

* **oversleep** of ``time.sleep(0.001)``: the wall time past the 1 ms asked
  (timer wake-up of an idle thread);
* **round trip** between two processes over a pipe, one byte each way (two
  wake-ups of a blocked process, the OS's own cost of a lockstep hop pair);
* **stalls of a spinning thread**: a loop reading the monotonic clock for
  ``--spin-seconds``, counting the gaps between two readings longer than
  2, 5, 10 and 20 ms. A thread that never sleeps still stops when the
  machine (a VM's host) takes its CPU away: no pacing of a real-time run can
  beat these.

Figures go to ``bench/results/wakeup.json``.

    python bench/wakeup.py [--samples 3000] [--spin-seconds 20]
"""
from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from common import write_results


def percentiles_us(samples: list[float]) -> dict:
    a = np.asarray(samples) * 1e6
    return {"n": int(a.size), "median_us": float(np.median(a)),
            "p99_us": float(np.percentile(a, 99)), "p99.9_us": float(np.percentile(a, 99.9)),
            "max_us": float(a.max())}


def oversleep(samples: int) -> dict:
    late = []
    for _ in range(samples):
        t0 = time.perf_counter()
        time.sleep(0.001)
        late.append(time.perf_counter() - t0 - 0.001)
    return percentiles_us(late)


def pipe_round_trip(samples: int) -> dict:
    to_child_r, to_child_w = os.pipe()
    to_parent_r, to_parent_w = os.pipe()
    pid = os.fork()
    if pid == 0:                                   # echo each byte back, then exit
        for _ in range(samples):
            os.write(to_parent_w, os.read(to_child_r, 1))
        os._exit(0)
    trips = []
    for _ in range(samples):
        t0 = time.perf_counter()
        os.write(to_child_w, b"x")
        os.read(to_parent_r, 1)
        trips.append(time.perf_counter() - t0)
        time.sleep(0.0005)                         # let the child block again, as a node does
    os.waitpid(pid, 0)
    return percentiles_us(trips)


SPIN_GAPS_MS = (2, 5, 10, 20)


def spin_stalls(seconds: float) -> dict:
    gaps = []
    last = t0 = time.monotonic()
    while last - t0 < seconds:
        now = time.monotonic()
        if now - last > SPIN_GAPS_MS[0] * 1e-3:
            gaps.append(now - last)
        last = now
    out = {"seconds": seconds, "max_ms": max(gaps, default=0.0) * 1e3}
    for ms in SPIN_GAPS_MS:
        out[f"over_{ms}ms"] = sum(g > ms * 1e-3 for g in gaps)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=3000)
    parser.add_argument("--spin-seconds", type=float, default=20.0)
    args = parser.parse_args()
    results = {"machine": {"cpus": os.cpu_count(), "processor": platform.machine(),
                           "loadavg": Path("/proc/loadavg").read_text().split()[:3]},
               "oversleep_1ms": oversleep(args.samples),
               "pipe_round_trip": pipe_round_trip(args.samples),
               "spin_stalls": spin_stalls(args.spin_seconds)}
    print(f"wake-up latency, {args.samples} samples, {os.cpu_count()} CPUs "
          f"{platform.machine()}, load {' '.join(results['machine']['loadavg'])}")
    print(f"{'':28} {'median':>9} {'p99':>9} {'p99.9':>9} {'max':>9}  (us)")
    for name in ("oversleep_1ms", "pipe_round_trip"):
        r = results[name]
        print(f"{name:28} {r['median_us']:9.0f} {r['p99_us']:9.0f} {r['p99.9_us']:9.0f} "
              f"{r['max_us']:9.0f}")
    st = results["spin_stalls"]
    print(f"spinning {st['seconds']:g} s, gaps between two clock readings: "
          + ", ".join(f"> {ms} ms: {st[f'over_{ms}ms']}" for ms in SPIN_GAPS_MS)
          + f"; longest {st['max_ms']:.1f} ms")
    write_results("wakeup", results)


if __name__ == "__main__":
    main()
