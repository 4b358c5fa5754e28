"""One campaign run, on a Dask worker: the stages in one loop, their bag, the run's figures.

The run executes the real stage code in one process without DDS
(:class:`tools.loop.Loop`, the data flow of ``nodes/wiring.py``), so parallel
runs never cross-talk. :class:`LoopRecording` records every payload of every
tick as the recorder would (CDR from the stages' codecs, log time = the
tick's stamp); the figures are those of ``freeflyer analyze`` on these
messages (:func:`tools.analysis.metrics.run_summary`). With ``keep_dir`` the
run's bag goes to ``<keep_dir>/<run>/`` (written as ``<run>.partial`` and
renamed when complete); without it no bag is written.

A run that passes its time limit raises :class:`RunTimeLimit` at the next tick.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

from std_msgs.msg import String

from msgs_py import bag, cdr
from msgs_py import topics as T
from msgs_py.bag import BagMessage
from tools.analysis.load import (ANALYSIS_TOPICS, Run, observer_params, run_from_messages,
                                 thruster_geometry)
from tools.analysis.metrics import compute_metrics, run_summary
from tools.campaign.spec import RunInputs
from tools.loop import Loop


class RunTimeLimit(RuntimeError):
    """A run went past its wall-time limit."""


class LoopRecording:
    """A loop run's payloads as the recorder would record them, tick by tick (``Loop.run``'s
    ``on_tick``): CDR from the stages' codecs, log time = the tick's stamp. The analysis
    topics' messages are kept for :meth:`analysis_run`; with ``bag`` every topic is also
    written there."""

    def __init__(self, loop: Loop, bag_path: Path | None = None):
        self.codecs = loop.codecs
        self.writer = bag.BagWriter(bag_path) if bag_path is not None else None
        self.channels: dict[str, int] = {}
        self.kept: list[tuple[str, int, bytes, int]] = []    # topic, log time, CDR, publish time
        self._record(T.CONTROL_MODE.name, 0, loop.stages["controller"].mode)   # latched

    def _record(self, topic: str, ns: int, payload) -> None:
        analysed = topic in ANALYSIS_TOPICS
        if not analysed and self.writer is None:
            return
        data = (cdr.encode(String(data=payload)) if topic == T.CONTROL_MODE.name
                else self.codecs[topic].encode(ns, payload))
        wall = time.time_ns()
        if analysed:
            self.kept.append((topic, ns, data, wall))
        if self.writer is not None:
            ch = self.channels.get(topic)
            if ch is None:
                t = T.CATALOG[topic]
                ch = self.channels[topic] = self.writer.add_topic(topic, t.type_name, [t.qos])
            self.writer.write(ch, ns, data, wall)

    def __call__(self, ns: int, payloads: dict) -> None:
        for topic, payload in payloads.items():
            self._record(topic, ns, payload)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()

    def analysis_run(self, name: str, thruster_names) -> Run:
        """The analysis's :class:`Run` of the recorded messages (decoded from their CDR, as
        from the bag)."""
        classes = {t: T.CATALOG[t].type for t in {k[0] for k in self.kept}}
        return run_from_messages(Path(name), (
            BagMessage(topic, ns, cdr.decode(data, classes[topic]), wall)
            for topic, ns, data, wall in self.kept), thruster_names)


def execute(inputs: RunInputs, time_limit: float, keep_dir: str | None) -> dict:
    """Run one campaign run; its summary as a dict, with its wall times [s]: ``setup_s``
    (the stages built), ``wall_s`` (the loop, recording included), ``analysis_s`` (the
    metrics) and ``total_s``."""
    clock = time.perf_counter
    t_start = clock()
    run = inputs.run
    with tempfile.TemporaryDirectory(prefix=f"campaign_{run:04d}_") as tmp:
        document_path = inputs.write(Path(tmp) / "run.yaml")
        loop = Loop(document_path)
        params = observer_params(document_path)
    target = Path(keep_dir) / f"{run:04d}" if keep_dir else None
    partial = target.with_name(target.name + ".partial") if target else None
    if partial:
        shutil.rmtree(partial, ignore_errors=True)             # a retried run's remains
    t_setup = clock()
    recording = LoopRecording(loop, partial)
    deadline = t_setup + time_limit

    def on_tick(ns: int, payloads: dict) -> None:
        recording(ns, payloads)
        if clock() > deadline:
            raise RunTimeLimit(f"run {run}: past its time limit of {time_limit:g} s "
                               f"at t = {ns * 1e-9:.3f} s")
    try:
        result = loop.run(on_tick)
    finally:
        recording.close()
    if target:
        shutil.rmtree(target, ignore_errors=True)
        os.replace(partial, target)
    t_analysis = clock()
    geometry = thruster_geometry()
    metrics = compute_metrics(recording.analysis_run(f"{run:04d}", geometry.names), params,
                              geometry)
    t_end = clock()
    return {**asdict(run_summary(metrics)), "setup_s": t_setup - t_start, "wall_s": result.wall_s,
            "analysis_s": t_end - t_analysis, "total_s": t_end - t_start}
