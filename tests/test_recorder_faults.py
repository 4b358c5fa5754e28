"""The recorder when recording goes wrong: a refused write, a starved recorder, a bad path.

* A refused write mid-run. ``RLIMIT_FSIZE`` in the recorder's process (no root needed)
  makes the OS refuse a write beyond the size with EFBIG, after writing what fits, as a
  full disk refuses one with ENOSPC: the same ``write(2)`` failure, handled by the same
  code. It is not the whole of a full disk (that refuses every file, ``metadata.yaml``
  too, and may accept writes again later), so ``test_launch_on_a_full_disk`` also runs
  ``freeflyer launch`` on a real full disk: a 600 kB tmpfs, mounted in a user and mount
  namespace of its own (``unshare -rm``, unprivileged where the kernel allows it; skipped
  where it does not).
* A starved recorder: SIGSTOP freezes it (its DDS threads too) while a publisher goes on;
  the messages its queue and the publisher's history could not hold are lost, and every
  one of them must be counted: written + dropped = published, exactly.
* The launcher's pre-flight check of the bag's path and disk, and its end lines.
"""
from __future__ import annotations

import copy
import io
import resource
import shutil
import signal
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.qos import ReliabilityPolicy

from graph_harness import BIN, Harness
from msgs_py import bag
from msgs_py import topics as T
from msgs_py.convert import joint_state_msg, stamp_ns
from nodes.health import ERROR, WARN, level_of
from nodes.recorder import DROPPED, FAILED, drops_text, parse_drops
from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import JOINT_NAMES
from tools import cli
from tools.bag import check_bag_path, recover
from tools.graph import DEPLOYMENTS, Process
from tools.launch import (RECORDER_PROCESS, LaunchOptions, RunReports, Running, _summary,
                          command)

TOPIC = T.SENSORS_JOINT_STATES      # reliable, one publisher: the test's
TICK = 5_000_000                    # [ns]
T0 = 1_000_000_000                  # [ns] the first stamp (the recorder reports from > 0)


def recorder(bag_path: Path, *params: str, preexec_fn=None) -> subprocess.Popen:
    args = [str(BIN / "freeflyer-recorder"), "--ros-args", "-p", f"recorder.bag:={bag_path}",
            "-p", f"recorder.include:=['{TOPIC.name}']"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=preexec_fn)


def tick_message(k: int):
    """Tick k's message: the same size for every k (the chunks fill alike)."""
    return joint_state_msg(T0 + k * TICK, JOINT_NAMES, np.full(7, 0.5), np.zeros(7), np.zeros(7))


class Publisher:
    """The test's publisher of TOPIC (with its catalog QoS, or ``reliability``) and its view
    of the recorder's /diagnostics."""

    def __init__(self, reliability: ReliabilityPolicy | None = None):
        self.h = Harness("recorder_faults")
        qos = copy.copy(TOPIC.qos)
        qos.reliability = reliability or qos.reliability
        self.pub = self.h.node.create_publisher(TOPIC.type, TOPIC.name, qos)
        self.reports = []
        self.h.node.create_subscription(T.DIAGNOSTICS.type, T.DIAGNOSTICS.name,
                                        self.on_diagnostics, T.DIAGNOSTICS.qos)
        self.sent = 0

    def on_diagnostics(self, msg) -> None:
        self.reports += [(stamp_ns(msg.header.stamp), st) for st in msg.status
                         if st.name == "recorder"]

    def matched(self, timeout: float = 30.0) -> bool:
        return self.h.spin_until(lambda: self.pub.get_subscription_count() > 0, timeout)

    def send(self, n: int, period: float = 0.0, until=lambda: False, k: int | None = None
             ) -> None:
        """``n`` messages (stamped as ticks ``k``, ``k + 1`` ..., default the next ones)."""
        k = self.sent if k is None else k
        for i in range(n):
            self.pub.publish(tick_message(k + i))
            self.sent += 1
            if period:
                self.h.spin_until(until, period)
            if until():
                return

    def levels(self) -> list[int]:
        return [level_of(st) for _, st in self.reports]


def values(report) -> dict[str, str]:
    return {kv.key: kv.value for kv in report.values}


# ------------------------------------------------------------- a refused write
def test_a_refused_write_stops_the_recording_with_one_error_line(tmp_path):
    """EFBIG at 100 kB: one ERROR line (file, error, last simulated time written, what is
    lost), /diagnostics ERROR, exit code 1; the bag is cut at its last whole chunk and has
    its summary (the 16 kB chunk that failed left room for it)."""
    path = tmp_path / "bag"
    limit = 100_000

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    rec = recorder(path, "recorder.compression:=none", "recorder.chunk_size:=16384",
                   "recorder.chunk_period:=3600.0", preexec_fn=small_files)
    p = Publisher()
    try:
        assert p.matched(), "the recorder did not subscribe"
        p.send(2000, period=0.002, until=lambda: rec.poll() is not None)
        code = rec.wait(timeout=30.0)
        p.h.spin_until(lambda: ERROR in p.levels(), 5.0)
        out = rec.stdout.read()
    finally:
        if rec.poll() is None:
            rec.kill()
        p.h.close()
    failed = [line for line in out.splitlines() if FAILED in line]
    assert code == 1 and len(failed) == 1 and "Traceback" not in out, out
    info = bag.read_info(path)
    assert info.problem is None and info.message_count > 0
    assert f"{path / 'bag_0.mcap'}: File too large (EFBIG); last simulated time written " \
           f"{info.end_ns * 1e-9:.3f} s ({info.message_count} messages)" in failed[0]
    assert (path / "bag_0.mcap").stat().st_size <= limit
    stamps = [m.log_time for m in bag.iter_raw(path)]
    assert stamps == [T0 + k * TICK for k in range(len(stamps))]       # a whole prefix
    error = next(st for _, st in p.reports if level_of(st) == ERROR)
    assert FAILED in error.message and values(error)["messages_written"] == str(len(stamps))
    lost = int(failed[0].split("; ")[-2].split()[0])
    assert lost > 0 and len(stamps) + lost <= p.sent
    report = recover(path, tmp_path / "recovered.mcap")       # and recover takes it whole
    assert report.message_count == len(stamps) and report.problem is None


def written_so_far(path: Path) -> int:
    try:
        return bag.read_info(path).message_count
    except bag.BagError:
        return 0


# ------------------------------------------------------------ a starved recorder
@pytest.mark.parametrize("reliability", [ReliabilityPolicy.RELIABLE,
                                         ReliabilityPolicy.BEST_EFFORT],
                         ids=["reliable", "best_effort"])
def test_a_starved_recorder_counts_every_message_it_dropped(tmp_path, reliability):
    """Frozen (SIGSTOP) while 300 messages are published: what its queue (5) and the
    publisher's history (10) could not hold is lost; every message is in the bag or
    counted dropped, on /diagnostics and in the recorder's closing line. The graph's
    lockstep never waits for the recorder (nodes/recorder.py says why), so counting is
    what the recorder can do. Best effort (the recorder's subscription follows the
    publisher, as for /clock): what the transport lost is counted alike."""
    path = tmp_path / "starved"
    rec = recorder(path, "recorder.queue_depth:=5", "recorder.max_bag_duration:=0.2")
    p = Publisher(reliability)
    try:
        assert p.matched(), "the recorder did not subscribe"
        p.send(20, period=0.01)
        assert p.h.spin_until(lambda: written_so_far(path) == 20, 20.0)   # (1 s chunks)
        rec.send_signal(signal.SIGSTOP)
        p.send(300)
        rec.send_signal(signal.SIGCONT)
        p.h.spin_until(lambda: False, 2.0)
        p.send(20, period=0.01)                # after the gap: it is seen and counted
        p.send(1, k=400)                       # at 3 s simulated: the periodic report
        assert p.h.spin_until(lambda: any(ns >= T0 + 400 * TICK for ns, _ in p.reports), 20.0)
        rec.send_signal(signal.SIGINT)
        out, _ = rec.communicate(timeout=30.0)
    finally:
        if rec.poll() is None:
            rec.kill()
        p.h.close()
    written = bag.read_info(path).message_count
    assert len(bag.bag_files(path)) >= 3   # split every 0.2 s simulated: 1.0, ~2.6, 3.0 s
    (line,) = [x for x in out.splitlines() if DROPPED in x]
    dropped = int(line.split(DROPPED)[1].split()[0])
    assert rec.returncode == 0 and "Traceback" not in out, out
    assert dropped > 0 and written + dropped == p.sent == 341
    assert line.endswith(f"{TOPIC.name} {dropped}")
    assert parse_drops(out) == {TOPIC.name: dropped}
    last = max(p.reports, key=lambda r: r[0])[1]
    assert level_of(last) == WARN and "messages dropped" in last.message
    assert values(last)[f"dropped.{TOPIC.name}"] == values(last)["messages_dropped"] == \
        str(dropped)


# ------------------------------------------------------------- launcher: before
def test_launch_refuses_a_bag_it_cannot_write_before_starting_anything(tmp_path, capsys):
    scenario = CONFIG_DIR / "scenarios" / "plant_free_drift.yaml"
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert cli.main(["launch", str(scenario), "--bag", str(blocker / "bag")]) == 2
    err = capsys.readouterr().err
    assert err == f"freeflyer launch: --bag: {blocker / 'bag'}: cannot write there " \
                  f"(not a directory)\n"
    existing = tmp_path / "done"
    existing.mkdir()
    (existing / "metadata.yaml").write_text("")
    assert cli.main(["launch", str(scenario), "--bag", str(existing)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_the_free_space_warning_estimates_the_bag_from_config(tmp_path):
    """The estimate is config/bag.yaml's rate x the scenario's duration; a rate no disk
    holds gives the warning, the shipped one does not on this test's disk for 1 s."""
    assert check_bag_path(tmp_path / "small", 1.0) is None
    config = tmp_path / "config"
    config.mkdir()
    doc = yaml.safe_load((CONFIG_DIR / "bag.yaml").read_text())
    doc["/**"]["ros__parameters"]["bag"]["bytes_per_sim_second"] = 1.0e+18
    (config / "bag.yaml").write_text(yaml.safe_dump(doc))
    warning = check_bag_path(tmp_path / "big", 16.0, config)
    assert warning.startswith(f"{tmp_path / 'big'}: ") and " free on its disk" in warning
    need = float(warning.split("the bag may need ")[1].split(" GiB")[0])
    assert need == pytest.approx(16.0e18 / 2**30, rel=1e-9)       # printed to 0.1 GiB
    assert "(16 s simulated x 931322574.6 GiB per s, config/bag.yaml)" in warning


def test_the_launch_gives_the_recorder_its_splitting():
    """--max-bag-size / --max-bag-duration reach the recorder process, or the container that
    records in process."""
    split = ["-p", "recorder.max_bag_size:=1000000", "-p", "recorder.max_bag_duration:=30.0"]
    scenario = CONFIG_DIR / "scenarios" / "plant_free_drift.yaml"
    opts = LaunchOptions(scenario=scenario, bag=Path("bags/x"), max_bag_size=1_000_000,
                         max_bag_duration=30.0)
    assert command(RECORDER_PROCESS, opts)[-4:] == split
    one = LaunchOptions(scenario=scenario, bag=Path("bags/x"), processes="one",
                        record_in_process=True, max_bag_size=1_000_000, max_bag_duration=30.0)
    (graph,) = DEPLOYMENTS["one"]
    assert command(graph, one)[-4:] == split
    assert not any("max_bag" in a for a in command(RECORDER_PROCESS, LaunchOptions(
        scenario=scenario, bag=Path("bags/x"))))


def test_the_recorder_waits_for_the_grasp_topics_only_in_a_scenario_with_a_grasp():
    """/control/gripper, /sensors/wrist_wrench and /truth/wrist_wrench are published only
    with a grasp (``only_with``): the recorder is told to expect them there, and elsewhere
    does not wait its ``expect_timeout`` for them before opening the plant's gate."""
    def expect_with(name: str) -> list[str]:
        cmd = command(RECORDER_PROCESS, LaunchOptions(
            scenario=CONFIG_DIR / "scenarios" / f"{name}.yaml", bag=Path("bags/x")))
        return [a for a in cmd if a.startswith("recorder.expect_with:=")]
    assert expect_with("capture_collision_hold") == ["recorder.expect_with:=[grasp]"]
    assert expect_with("collision_reaction") == []


# --------------------------------------------------------------- launcher: after
def _ended(process: Process, code: int) -> Running:
    """A process that ended by itself with ``code`` (what _summary reads of it)."""
    return Running(process, proc=None, reader=None, returncode=code)


def test_a_drop_line_reads_back_per_topic():
    drops = {"/clock": 5, "/observer/status": 12, "/sensors/imu": 1}
    log = f"[flight/x] [INFO] [1.0] [x]: start\n[recorder] {DROPPED}{drops_text(drops)}\n"
    assert parse_drops(log) == drops and parse_drops("[recorder] bag closed") == {}


def test_the_launch_end_lines_repeat_the_recorders_reports():
    """A failure line (ROS log format, or a container's) and a drop line as the recorder
    prints them; the end: FAILED with the failure (exit 1), WARNING with the drops."""
    reports = RunReports()
    for line in ["[recorder] [INFO] [1.5] [recorder]: recording to bags/x",
                 f"[graph/recorder] [ERROR] [1797.2] [recorder]: {FAILED}bags/x/x_0.mcap: No "
                 "space left on device (ENOSPC); last simulated time written 1.235 s (9 "
                 "messages); 3 messages lost; recording stopped\n",
                 f"[recorder] [recorder] {DROPPED}5 messages dropped (...): /clock 5\n"]:
        reports.read(line)
    assert reports.failure == (f"{FAILED}bags/x/x_0.mcap: No space left on device (ENOSPC); "
                               "last simulated time written 1.235 s (9 messages); 3 messages "
                               "lost; recording stopped")
    assert reports.drops == "5 messages dropped (...): /clock 5"
    sim = next(p for p in DEPLOYMENTS["sim-flight"] if p.name == "sim")
    out = io.StringIO()
    running = [_ended(RECORDER_PROCESS, 1), _ended(sim, 0)]
    code = _summary(running, [], [], 3.0, out, {}, reports, ran_on=True)
    lines = out.getvalue().splitlines()
    assert code == 1 and "recording failed (exit code 1)" in lines[1]
    assert lines[-2] == "[launch] WARNING: the bag is incomplete: " + reports.drops
    assert lines[-1] == f"[launch] FAILED: {reports.failure} (the graph ran on: " \
                        "--keep-running-on-record-error)"
    assert _summary(running[1:], [], [], 3.0, io.StringIO(), {},
                    RunReports(drops=reports.drops)) == 0   # dropped: a warning only


# ----------------------------------------------------------- a real full disk
def _can_mount_tmpfs() -> bool:
    try:
        return subprocess.run(["unshare", "-rm", "sh", "-c",
                               "mount -t tmpfs -o size=64k none /mnt && umount /mnt"],
                              capture_output=True, timeout=20).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@pytest.mark.graph
@pytest.mark.skipif(not shutil.which("unshare") or not _can_mount_tmpfs(),
                    reason="no unprivileged user and mount namespace to mount a tmpfs in")
def test_launch_on_a_full_disk(tmp_path):
    """A 600 kB tmpfs fills at about 1.5 s simulated: the launch stops with the recorder's
    ERROR line as its reason (exit 1); with --keep-running-on-record-error the graph runs
    to the scenario's end (3 s), exit 1 still. Both bags are readable up to the cut and
    recover rewrites them (run inside the namespace: only it sees the tmpfs)."""
    params = yaml.safe_load((CONFIG_DIR / "scenarios" / "collision_reaction.yaml").read_text())
    params["/**"]["ros__parameters"]["scenario"]["duration"] = 3.0
    scenario = tmp_path / "collision_3s.yaml"
    scenario.write_text(yaml.safe_dump(params))
    script = textwrap.dedent(f"""
        set -u
        mkdir -p {tmp_path}/disk && mount -t tmpfs -o size=600k none {tmp_path}/disk
        for run in stop on; do
          flag=""; [ $run = on ] && flag=--keep-running-on-record-error
          {BIN}/freeflyer launch {scenario} --bag {tmp_path}/disk/$run $flag \\
              > {tmp_path}/$run.log 2>&1
          echo $? > {tmp_path}/$run.code
          {BIN}/freeflyer info {tmp_path}/disk/$run > {tmp_path}/$run.info 2>&1
          {BIN}/freeflyer bag recover {tmp_path}/disk/$run -o {tmp_path}/$run.mcap \\
              > {tmp_path}/$run.recover 2>&1
          rm -rf {tmp_path}/disk/$run
        done
        """)
    subprocess.run(["unshare", "-rm", "sh", "-c", script], timeout=400, check=True)
    for run in ("stop", "on"):
        log = (tmp_path / f"{run}.log").read_text()
        failed = [line for line in log.splitlines() if line.startswith("[launch] FAILED: ")]
        assert int((tmp_path / f"{run}.code").read_text()) == 1 and len(failed) == 1, log
        assert failed[0].startswith(f"[launch] FAILED: {FAILED}{tmp_path}/disk/{run}/{run}_0"
                                    ".mcap: No space left on device (ENOSPC); last simulated "
                                    "time written "), log
        written = float(failed[0].split("last simulated time written ")[1].split()[0])
        assert 0.2 < written < 2.9 and "Traceback" not in log, log
        info = (tmp_path / f"{run}.info").read_text()
        assert f"End:               {written:.3f}" in info, info
        recovered = bag.read_info(tmp_path / f"{run}.mcap")
        assert recovered.problem is None and abs(recovered.end_ns * 1e-9 - written) < 1e-3
    stopped, ran_on = ((tmp_path / f"{run}.log").read_text() for run in ("stop", "on"))
    assert "scenario end at t=" not in stopped and "scenario end at t=3.000 s" in ran_on
    assert "(the graph ran on: --keep-running-on-record-error)" in ran_on
