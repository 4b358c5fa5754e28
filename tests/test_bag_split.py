"""Split bags (``--max-bag-size``, ``--max-bag-duration``): rosbag2's layout, read as one bag
by rosbags, by our readers and by info, analyze, replay and recover (no DDS).

A bag split by the writer must hold what the same bag unsplit holds, message for message;
each file is a complete MCAP file (its own summary and statistics) named as rosbag2 names
them, and ``metadata.yaml`` lists the files with their own counts and times.
"""
from __future__ import annotations

import json
import shutil

import pytest
import yaml
from mcap.reader import make_reader

import analysis_bag
from msgs_py import bag
from test_bag import N, TOPICS, chunk_ends, write_bag
from tools import cli
from tools.analysis import command
from tools.bag import recover
from tools.playback import tick_groups
from tools.replay import ReplayOptions, make_plan

SPLITS = {"duration": {"max_bag_duration": 0.1}, "size": {"max_bag_size": 6000}}


def raw(path) -> list[tuple]:
    return [(m.topic, m.log_time, m.data) for m in bag.iter_raw(path)]


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    path = tmp_path_factory.mktemp("whole") / "run"
    return path, write_bag(path)


@pytest.fixture(scope="module", params=list(SPLITS))
def split(request, tmp_path_factory):
    path = tmp_path_factory.mktemp(f"split_{request.param}") / "run"
    source = path.parent / "source"
    write_bag(source)
    with bag.BagWriter(path, chunk_size=4096, **SPLITS[request.param]) as w:
        channels = {t.name: w.add_topic(t.name, t.type_name, [t.qos]) for t in TOPICS}
        for topic, log_time, data in raw(source):
            w.write(channels[topic], log_time, data)
    return path


def test_files_and_metadata_yaml_follow_rosbag2(split):
    meta = yaml.safe_load((split / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    names = meta["relative_file_paths"]
    assert len(names) >= 3 and names == [f"run_{i}.mcap" for i in range(len(names))]
    assert sorted(p.name for p in split.glob("*.mcap")) == sorted(names)
    assert [f["path"] for f in meta["files"]] == names
    assert sum(f["message_count"] for f in meta["files"]) == meta["message_count"] == \
        N * len(TOPICS)
    for f in meta["files"]:                        # each file complete, its own statistics
        with open(split / f["path"], "rb") as fh:
            summary = make_reader(fh).get_summary()
        st = summary.statistics
        assert st.message_count == f["message_count"] > 0
        assert st.message_start_time == f["starting_time"]["nanoseconds_since_epoch"]
        assert st.message_end_time - st.message_start_time == f["duration"]["nanoseconds"]
        assert {c.topic for c in summary.channels.values()} == {t.name for t in TOPICS}
    if "max_bag_duration" in str(split.parent):
        assert all(f["duration"]["nanoseconds"] <= 100_000_000 for f in meta["files"])


def test_rosbags_reads_a_split_bag_as_one(split, whole):
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader
    _, expected = whole
    with Reader(split) as reader:
        assert reader.message_count == N * len(TOPICS)
        assert [len(list(reader.messages([c]))) for c in reader.connections] == [N] * len(TOPICS)
    got = {t: [] for t in expected}
    with AnyReader([split]) as reader:
        for conn, log_time, data in reader.messages():
            got[conn.topic].append(log_time)
    assert got == {t: [lt for lt, _ in v] for t, v in expected.items()}


def test_our_readers_and_info_see_one_bag(split, capsys):
    source = split.parent / "source"               # the same bytes unsplit
    assert raw(split) == raw(source)               # log-time order across the files
    info, one = bag.read_info(split), bag.read_info(source)
    assert (info.message_count, info.start_ns, info.end_ns, info.problem) == (
        one.message_count, one.start_ns, one.end_ns, None)
    assert [(t.name, t.count) for t in info.topics] == [(t.name, t.count) for t in one.topics]
    assert cli.main(["info", str(split)]) == 0
    out = capsys.readouterr().out
    assert all(str(f) in out for f in bag.bag_files(split))


def test_analyze_and_replay_read_a_split_bag_as_one(tmp_path):
    whole = analysis_bag.write_bag(tmp_path / "whole" / "synthetic")
    split = analysis_bag.write_bag(tmp_path / "split" / "synthetic", chunk_size=8192,
                                   max_bag_duration=1.0)
    assert len(bag.bag_files(split)) >= 3
    metrics = [json.loads((command.analyze(b, tmp_path / f"out_{i}").out / "metrics.json")
                          .read_text()) for i, b in enumerate((whole, split))]
    assert [m.pop("bag") for m in metrics] == [str(whole), str(split)]
    assert metrics[0] == metrics[1] and metrics[0]["contact"]["episodes"] == 3
    plans = [make_plan(ReplayOptions(b)) for b in (whole, split)]
    assert [(t.name, t.qos) for t in plans[0].topics] == [(t.name, t.qos) for t in plans[1].topics]
    groups = [[(t, [(m.topic, m.publish_time) for m in g])   # (CDR padding is not the same)
               for t, g in tick_groups(bag.iter_raw(b, [t.name for t in p.topics]), p.start_ns)]
              for b, p in zip((whole, split), plans)]
    assert groups[0] == groups[1] and len(groups[0]) == analysis_bag.N


def test_recover_a_split_bag_cut_in_its_last_file(split, tmp_path):
    """A recorder killed in its last file: the files before it complete, no metadata.yaml;
    recover rewrites each file in place and lists them all."""
    from rosbags.rosbag2 import Reader
    killed = tmp_path / "run"
    shutil.copytree(split, killed)
    files = bag.bag_files(killed)
    cut_at = chunk_ends(files[-1])[0]
    first_chunk = tmp_path / "first_chunk.mcap"
    first_chunk.write_bytes(files[-1].read_bytes()[:cut_at])
    files[-1].write_bytes(files[-1].read_bytes()[:cut_at + 10])   # into the record after it
    (killed / "metadata.yaml").unlink()
    expected = [m for f in files[:-1] for m in raw(f)] + raw(first_chunk)
    report = recover(killed)
    assert report.problem.startswith(f"{files[-1].name}: truncated")
    assert sorted(p.name for p in killed.iterdir()) == sorted(
        [f.name for f in files] + ["metadata.yaml"])
    assert not list(tmp_path.glob(".*recovering*"))
    with Reader(killed) as reader:
        assert reader.message_count == report.message_count == len(expected)
    assert sorted(raw(killed)) == sorted(expected)
    assert bag.read_info(killed).problem is None
