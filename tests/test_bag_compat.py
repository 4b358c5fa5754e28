"""Bags of the hand-written MCAP writer and of msgs_py.bag carry the same messages (no DDS).

``data/collision_reaction_main_writer.mcap`` is the first 0.1 s of a recorded
run of the shipped ``collision_reaction.yaml`` scenario (every catalog topic,
``/rosout``, ``/parameter_events``, ``/diagnostics``: 1237 messages in 8
chunks), written by the writer that ``tools/bag.py`` held before
``msgs_py.bag`` (``data/README.md`` says how). Its stream is written again,
message by message with the same times, by today's :class:`BagWriter`; read
back by the mcap library, the two bags hold the same payload bytes, times and
sequence numbers chunk by chunk, the same schemas, and channel QoS, type
hashes and rosbag2 metadata that mean the same. Our readers and rosbags read
the old bag's messages to the same decoded messages as the new one's.

A short run of today's graph, recorded split in several files, is decoded by
Foxglove's own TypeScript libraries (``tests/ts_decoders/``) to the same
topics, counts, log times and stamps as our reader, the new topics included.
"""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader, breakup_chunk

from graph_harness import launch
from msgs_py import bag
from msgs_py import topics as T
from msgs_py.convert import stamp_ns
from sim_bridge.config import CONFIG_DIR
from tools.bag import recover

OLD = Path(__file__).parent / "data" / "collision_reaction_main_writer.mcap"
CHUNK_SIZE = 32 * 1024          # [bytes] the reference's chunk size
TS_DECODERS = Path(__file__).parent / "ts_decoders"


def contents(path: Path) -> dict:
    """Everything a bag says, read by the mcap library: by topic, not by id."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topic = {c.id: c.topic for c in summary.channels.values()}
        chunks = []
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset)
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
            chunks.append([(topic[r.channel_id], r.log_time, r.publish_time, r.sequence, r.data)
                           for r in breakup_chunk(chunk, validate_crc=True)
                           if isinstance(r, Message)])
        rosbag2 = {m.name: m.metadata for m in reader.iter_metadata()}["rosbag2"]
        st = summary.statistics
    return {
        "schemas": {s.name: (s.encoding, s.data) for s in summary.schemas.values()},
        "channels": {c.topic: (c.message_encoding, summary.schemas[c.schema_id].name,
                               c.metadata["topic_type_hash"],
                               yaml.safe_load(c.metadata["offered_qos_profiles"]))
                     for c in summary.channels.values()},
        "chunks": chunks,
        "counts": {topic[ch]: n for ch, n in st.channel_message_counts.items()},
        "times": (st.message_count, st.message_start_time, st.message_end_time),
        "rosbag2": yaml.safe_load(rosbag2["serialized_metadata"]),
    }


@pytest.fixture(scope="module")
def rewritten(tmp_path_factory) -> Path:
    """The reference's stream, written again by today's writer."""
    old = contents(OLD)
    path = tmp_path_factory.mktemp("compat") / OLD.name        # named so in its metadata
    with bag.BagWriter(path, chunk_size=CHUNK_SIZE,
                       custom_data=old["rosbag2"]["custom_data"]) as w:
        ids = {topic: w.add_topic(topic, type_name, qos or [], type_hash, encoding)
               for topic, (encoding, type_name, type_hash, qos) in old["channels"].items()}
        for chunk in old["chunks"]:
            for topic, log_time, publish_time, sequence, data in chunk:
                w.write(ids[topic], log_time, data, publish_time, sequence)
    return path


def test_the_new_writer_writes_the_same_bag_from_the_same_stream(rewritten):
    old, new = contents(OLD), contents(rewritten)
    assert len(old["chunks"]) == 8 and sum(map(len, old["chunks"])) == 1237
    assert len(old["channels"]) == 35
    # Schemas generated again from the installed .msg files: rosbag2's text, unchanged.
    assert new["schemas"] == old["schemas"]
    for key in ("channels", "counts", "times", "rosbag2"):
        assert new[key] == old[key], key
    # Chunk by chunk (same size rule), the same payload bytes, times and sequence numbers.
    assert new["chunks"] == old["chunks"]


def test_our_readers_and_rosbags_decode_the_old_bag_as_the_new_one(rewritten):
    from rosbags.highlevel import AnyReader
    old = [(m.topic, m.log_time, m.publish_time, m.msg) for m in bag.iter_messages(OLD)]
    new = [(m.topic, m.log_time, m.publish_time, m.msg) for m in bag.iter_messages(rewritten)]
    assert len(old) == 1237 and old == new
    assert [t for t, *_ in old] != sorted(t for t, *_ in old)        # several topics, mixed
    assert [t for _, t, *_ in old] == sorted(t for _, t, *_ in old)  # log-time order
    info_old, info_new = bag.read_info(OLD), bag.read_info(rewritten)
    assert info_old.problem is None and info_new.problem is None
    assert [(t.name, t.type_name, t.count, t.offered_qos, t.type_hash) for t in info_old.topics] \
        == [(t.name, t.type_name, t.count, t.offered_qos, t.type_hash) for t in info_new.topics]
    for path in (OLD, rewritten):
        with AnyReader([path]) as reader:
            decoded = [(c.topic, t, reader.deserialize(raw, c.msgtype))
                       for c, t, raw in reader.messages()]
        assert [(c, t) for c, t, _ in decoded] == [(c, t) for c, t, *_ in old], path


def test_a_killed_old_bag_is_read_and_recovered(tmp_path):
    """A bag of the old writer cut mid-chunk (its Schemas and Channels are in the data section
    only, not in the chunks): read up to its last whole chunk, recovered to the same messages."""
    data = OLD.read_bytes()
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(data[:len(data) // 2])
    problems: list[str] = []
    raw = [(m.topic, m.log_time, m.data) for m in bag.iter_raw(cut, order="file",
                                                              problems=problems)]
    complete = [(m.topic, m.log_time, m.data) for m in bag.iter_raw(OLD, order="file")]
    assert 0 < len(raw) < len(complete) and raw == complete[:len(raw)]
    assert len(problems) == 1 and "truncated" in problems[0]
    report = recover(cut, tmp_path / "recovered.mcap")
    assert report.message_count == len(raw) and report.skipped == 0
    assert [(m.topic, m.log_time, m.data) for m in bag.iter_raw(report.output, order="file")] \
        == raw


def _summary(msg) -> dict | None:
    """What decode.mjs summarises of a message, from our decoded one."""
    if isinstance(msg, T.SCENE_MARKERS.type):
        return {"markers": len(msg.markers), "namespaces": sorted({m.ns for m in msg.markers})}
    if isinstance(msg, T.ROBOT_DESCRIPTION.type):
        return {"length": len(msg.data)}
    return None


def _ours(path: Path) -> dict[str, tuple[list, list]]:
    """Per topic, the message's field names and the sorted (log time, header stamp, summary)
    of our reader's messages."""
    out: dict[str, tuple[list, list]] = {}
    for m in bag.iter_messages(path):
        stamp = stamp_ns(m.msg.header.stamp) if hasattr(m.msg, "header") else None
        _, rows = out.setdefault(m.topic, (list(m.msg.get_fields_and_field_types()), []))
        rows.append((m.log_time, stamp, _summary(m.msg)))
    for _, rows in out.values():
        rows.sort(key=repr)                                             # one order for ties
    return out


def _foxglove(path: Path) -> dict[str, tuple[list, list]]:
    """The same, decoded by Foxglove's TypeScript libraries (decode.mjs)."""
    res = subprocess.run(["node", str(TS_DECODERS / "decode.mjs"), str(path)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = {}
    for topic, entry in json.loads(res.stdout)["topics"].items():
        rows = [(int(m["log_time"]), m["stamp"] and m["stamp"][0] * 10**9 + m["stamp"][1],
                 m["summary"]) for m in entry["messages"]]
        assert entry["count"] == len(rows), topic
        out[topic] = (entry["fields"], sorted(rows, key=repr))
    return out


@pytest.mark.graph
def test_foxglove_typescript_decoders_read_a_recorded_bag_as_we_do(tmp_path):
    """A 0.5 s run of the graph (every catalog topic the graph publishes, split in files of
    0.2 s) decodes in @mcap/core + @foxglove/rosmsg + @foxglove/rosmsg2-serialization to
    the same messages as ours: topics, field names, counts, log times, header stamps; the
    URDF and the scene's markers read the same."""
    if shutil.which("node") is None:
        pytest.skip("node (Node.js) is not installed: Foxglove's TypeScript decoders need it")
    if not (TS_DECODERS / "node_modules").is_dir():
        pytest.skip("tests/ts_decoders/node_modules is missing: run `make install` with npm")
    path = tmp_path / "run"
    code, out = launch(str(CONFIG_DIR / "scenarios" / "collision_reaction.yaml"),
                       "--set", "scenario.duration=0.5", "--max-bag-duration", "0.2",
                       "--bag", str(path), "--quiet")
    assert code == 0, out[-5000:]
    assert len(bag.bag_files(path)) > 1                       # a split bag: every file read
    ours, theirs = _ours(path), _foxglove(path)
    assert set(theirs) == set(ours)
    for topic in ours:
        assert theirs[topic] == ours[topic], topic
    published = {t.name for t in T.CATALOG.values()      # (this scenario has no grasp)
                 if t.producer != "user" and not t.only_with}
    assert published <= set(ours), sorted(published - set(ours))
    (urdf,) = ours[T.ROBOT_DESCRIPTION.name][1]
    assert urdf[2]["length"] > 1000
    scenes = [summary for _, _, summary in ours[T.SCENE_MARKERS.name][1]]
    # Each scene: a DELETEALL (namespace "") then the base, the links and the obstacle.
    bodies = {"", "base", *(f"link_{i}" for i in range(1, 8)), "obstacles"}
    assert len(scenes) >= 10 and all(bodies <= set(s["namespaces"]) for s in scenes)
