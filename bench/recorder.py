"""Benchmark: the recorder's CPU cost per message and its throughput.

A publisher in this process plays the plant's stream (the clock and the eight
``/truth/*`` topics, the plant's types and message sizes, pre-serialized with
the tick's stamp patched into the CDR bytes, so the publisher costs little)
at each of ``--rates`` ticks per second for ``--seconds``, then flat out
(the recorder's ceiling); ``freeflyer-recorder`` runs as its own process,
recording to a temporary bag. Its CPU time (all its threads, DDS included,
from ``/proc/<pid>/task/*/schedstat``) is read when the stream starts and
once the recorder has taken the last message; the bag gives the message
count. Printed: CPU us per message, messages/s, and how many were lost.
For comparison each paced stream is also recorded by a baseline: the same
writer fed by rclpy's executor, one raw callback per message. The writer
alone (``msgs_py.bag.BagWriter.write`` with chunk compression, no DDS) is timed
too, beside the mcap library's ``Writer`` on the same stream. Figures go to
``bench/results/recorder.json``.

"us CPU/msg" counts every thread of the recorder (DDS's included), "Python
thread" its main thread only. A late publisher slips rather than catching up
in a burst: a burst of hundreds of messages overflows DDS's transport queues
(a loss no recorder can repair), which is not what the plant does.

    python bench/recorder.py [--rates 200 2000] [--seconds 8] [--flat-out-seconds 2]
                             [--no-baseline] [--keep DIR]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import write_results

BIN = Path(sys.executable).parent

# The baseline: the same writer fed by rclpy's executor, one raw callback per message.
BASELINE = """
import sys, json
from nodes.process import main
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from msgs_py import bag
from msgs_py.cdr import leading_stamp_ns
from msgs_py.introspect import message_class

class ExecutorRecorder(Node):
    def __init__(self):
        super().__init__("recorder")
        self.writer = bag.BagWriter(sys.argv[1])
        self.finished = False
        for name, type_name, reliability in json.loads(sys.argv[2]):
            cls = message_class(type_name)
            ch = self.writer.add_topic(name, type_name)
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy[reliability])
            self.create_subscription(cls, name, self._cb(ch), qos, raw=True)
        self.get_logger().info("recording to " + sys.argv[1])

    def _cb(self, ch):
        write = self.writer.write
        def callback(data):
            write(ch, leading_stamp_ns(data), data)
            self.writer.flush_if_due()
        return callback

    def destroy_node(self):
        s = self.writer.close()
        print(f"[baseline] bag closed: {s.message_count} messages", flush=True)
        return super().destroy_node()

raise SystemExit(main(ExecutorRecorder, []))
"""


def plant_stream():
    """(topic, serialized message) of one plant tick at t = 0, the plant's messages."""
    from rclpy.serialization import serialize_message

    from msgs_py import convert
    from msgs_py import topics as T
    z, q = np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])
    names7 = [f"joint_{i}" for i in range(1, 8)]
    msgs = [
        (T.CLOCK, convert.clock_msg(0)),
        (T.TRUTH_BASE_ODOM, convert.odometry_msg(0, z + 0.1, q, z + 0.2, z + 0.3)),
        (T.TRUTH_JOINT_STATES, convert.joint_state_msg(0, names7, np.ones(7), np.ones(7),
                                                       np.ones(7))),
        (T.TRUTH_COM, convert.point_msg(0, "world", z + 0.4)),
        (T.TRUTH_CONTACT, convert.wrench_msg(0, "none", z)),
        (T.TRUTH_CONTACT_POINT, convert.point_msg(0, "none", z)),
        (T.TRUTH_VSCMG, convert.joint_state_msg(
            0, [f"gimbal_{i}" for i in range(1, 5)] + [f"wheel_{i}" for i in range(1, 5)],
            position=np.ones(8), velocity=np.ones(8))),
        (T.TRUTH_BASE_ACCEL, convert.accel_msg(0, "base", z, z)),
        (T.TRUTH_THRUSTERS, convert.joint_state_msg(0, [f"thruster_{i}" for i in range(1, 13)],
                                                    effort=np.zeros(12))),
    ]
    return [(t, bytearray(serialize_message(m))) for t, m in msgs]


def cpu_ns(pid: int, main_only: bool = False) -> int:
    """CPU time of every thread of ``pid`` (or of its main thread only) [ns]."""
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        if main_only and task.name != str(pid):
            continue
        try:
            total += int((task / "schedstat").read_text().split()[0])
        except (OSError, ValueError, IndexError):
            pass
    return total


QUIET = 0.3   # [s] a recorder using < 2 % of a core this long has taken everything


def wait_until_idle(pid: int, quiet: float = QUIET, timeout: float = 30.0) -> None:
    """Wait until the recorder stops burning CPU (it has taken everything)."""
    deadline = time.monotonic() + timeout
    last = cpu_ns(pid)
    while time.monotonic() < deadline:
        time.sleep(quiet)
        now = cpu_ns(pid)
        if now - last < 0.02 * quiet * 1e9:    # < 2 % of a core
            return
        last = now


def run_stream(rate: float, seconds: float, workdir: Path, label: str,
               baseline: bool = False) -> dict:
    import rclpy
    from rclpy.node import Node

    from nodes.process import ensure_dds_environment
    from msgs_py import bag
    env = dict(os.environ)
    ensure_dds_environment(env)
    bag_path = workdir / f"{label}.mcap"
    stream = plant_stream()
    names = [t.name for t, _ in stream]
    if baseline:       # same depth as the recorder's subscriptions, the publishers' QoS
        specs = [(t.name, t.type_name, t.qos.reliability.name) for t, _ in stream]
        cmd = [sys.executable, "-c", BASELINE, str(bag_path), json.dumps(specs)]
        env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1])
    else:
        cmd = [str(BIN / "freeflyer-recorder"), "--ros-args", "-p", f"recorder.bag:={bag_path}",
               "-p", f"recorder.include:={json.dumps(names)}"]
    rec = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           env=env)
    ensure_dds_environment()
    rclpy.init()
    node = Node("bench_stream")
    pubs = [(node.create_publisher(t.type, t.name, t.qos), data) for t, data in stream]
    try:
        deadline = time.monotonic() + 30.0
        while any(p.get_subscription_count() == 0 for p, _ in pubs):
            if time.monotonic() > deadline or rec.poll() is not None:
                rec.kill()
                raise RuntimeError(f"the recorder did not subscribe to the stream:\n"
                                   f"{rec.communicate()[0]}")
            time.sleep(0.05)
        time.sleep(0.5)                                   # let matching settle
        wait_until_idle(rec.pid)
        cpu0, main0, t0 = cpu_ns(rec.pid), cpu_ns(rec.pid, True), time.monotonic()
        n_ticks = int(seconds * (rate or 2000.0))
        period = 1.0 / rate if rate else 0.0
        pack = struct.Struct("<iI").pack_into
        next_tick = t0
        for k in range(n_ticks):
            ns = k * 5_000_000
            for pub, data in pubs:
                pack(data, 4, ns // 1_000_000_000, ns % 1_000_000_000)
                pub.publish(bytes(data))
            if period:
                next_tick += period
                delay = next_tick - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -0.002:          # late: slip, no catch-up burst (as a plant would)
                    next_tick = time.monotonic()
        t_pub = time.monotonic() - t0
        wait_until_idle(rec.pid)
        cpu1, main1 = cpu_ns(rec.pid), cpu_ns(rec.pid, True)
        t1 = time.monotonic() - QUIET                     # idle since about then
    finally:
        rec.send_signal(signal.SIGINT)
        out, _ = rec.communicate(timeout=30)
        node.destroy_node()
        rclpy.try_shutdown()
    info = bag.read_info(bag_path)
    counts = {t.name: t.count for t in info.topics}
    got = sum(counts.get(n, 0) for n in names)
    sent = n_ticks * len(names)
    return {"recorder": "rclpy executor (baseline)" if baseline else "freeflyer-recorder",
            "rate_ticks_per_s": rate or "flat out", "topics": len(names), "published": sent,
            "recorded": got, "lost": sent - got, "publish_wall_s": t_pub,
            "messages_per_s": got / (t1 - t0) if rate == 0 else sent / t_pub,
            "recorder_cpu_s": (cpu1 - cpu0) / 1e9,
            "cpu_us_per_message": (cpu1 - cpu0) / 1e3 / max(got, 1),
            "main_thread_us_per_message": (main1 - main0) / 1e3 / max(got, 1),
            "recorder_cpu_load": (cpu1 - cpu0) / 1e9 / (t1 - t0),
            "bag_bytes": info.size, "problem": info.problem,
            "recorder_exit": rec.returncode, "recorder_last_line": out.strip().splitlines()[-1]}


def writer_only(n_ticks: int, workdir: Path) -> dict:
    """BagWriter.write + chunking + zstd, no DDS: the writer's share of the cost; and the
    mcap library's own ``Writer`` on the same stream (what the hot path would cost on it)."""
    from mcap.writer import Writer

    from msgs_py import bag
    stream = plant_stream()
    w = bag.BagWriter(workdir / "writer_only.mcap")
    channels = [(w.add_topic(t.name, t.type_name), bytes(d)) for t, d in stream]
    t0 = time.process_time()
    for k in range(n_ticks):
        ns = k * 5_000_000
        for ch, data in channels:
            w.write(ch, ns, data, ns)
    summary = w.close()
    cpu = time.process_time() - t0
    with open(workdir / "mcap_writer_only.mcap", "wb") as f:
        lib = Writer(f, chunk_size=bag.DEFAULT_CHUNK_SIZE)
        lib.start("ros2", "bench")
        schema = lib.register_schema("x", "ros2msg", b"")
        lib_channels = [(lib.register_channel(t.name, "cdr", schema), bytes(d)) for t, d in stream]
        t0 = time.process_time()
        for k in range(n_ticks):
            ns = k * 5_000_000
            for ch, data in lib_channels:
                lib.add_message(ch, ns, data, ns)
        lib.finish()
        lib_cpu = time.process_time() - t0
    return {"messages": summary.message_count, "cpu_us_per_message":
            cpu / summary.message_count * 1e6, "chunks": summary.chunk_count,
            "bytes": summary.bytes,
            "mcap_writer_cpu_us_per_message": lib_cpu / summary.message_count * 1e6}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[200.0, 2000.0],
                        help="ticks per second of the paced streams (9 messages per tick; "
                        "200 = the plant in real time, 2000 = a lockstep run 10x faster)")
    parser.add_argument("--seconds", type=float, default=8.0, help="paced stream duration")
    parser.add_argument("--keep", metavar="DIR", help="keep the recorded bags in DIR")
    parser.add_argument("--no-baseline", dest="baseline", action="store_false",
                        help="skip the executor-fed baseline recorder")
    parser.add_argument("--flat-out-seconds", type=float, default=2.0,
                        help="duration (in 2000-tick/s stream time) of the unpaced stream "
                        "(0: skip)")
    args = parser.parse_args()
    results = {"machine": platform.processor() or platform.machine(),
               "cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
        work = Path(args.keep or tmp)
        work.mkdir(parents=True, exist_ok=True)
        results["writer_only"] = writer_only(20000, work)
        results["streams"] = []
        for rate in args.rates:
            results["streams"].append(run_stream(rate, args.seconds, work, f"paced_{rate:g}"))
            if args.baseline:
                results["streams"].append(run_stream(rate, args.seconds, work,
                                                     f"baseline_{rate:g}", baseline=True))
        if args.flat_out_seconds > 0:
            results["streams"].append(run_stream(0.0, args.flat_out_seconds, work, "flat_out"))
    print(f"recorder benchmark on {results['machine']} ({results['cpus']} CPUs)")
    w = results["writer_only"]
    print(f"writer alone (no DDS): {w['cpu_us_per_message']:.2f} us/message "
          f"({w['messages']} messages, {w['chunks']} zstd chunks); the mcap library's "
          f"Writer: {w['mcap_writer_cpu_us_per_message']:.2f} us/message")
    print(f"{'recorder':<12} {'stream':<26} {'msg/s':>8} {'us CPU/msg':>11} "
          f"{'(Python thread)':>15} {'CPU load':>9} {'lost':>6}")
    for r in results["streams"]:
        rate = r["rate_ticks_per_s"]
        name = f"{r['topics']} topics @ {rate:g} ticks/s" if rate != "flat out" \
            else f"{r['topics']} topics flat out"
        who = "executor" if r["recorder"].startswith("rclpy") else "lean loop"
        print(f"{who:<12} {name:<26} {r['messages_per_s']:8.0f} {r['cpu_us_per_message']:11.1f} "
              f"{r['main_thread_us_per_message']:15.1f} {r['recorder_cpu_load']:9.0%} "
              f"{r['lost']:6d}")
    write_results("recorder", results)


if __name__ == "__main__":
    main()
