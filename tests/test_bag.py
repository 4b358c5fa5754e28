"""The bag writer and readers (msgs_py.bag) against two independent readers (no DDS).

A bag written from known messages is read back by ``rosbags`` (its rosbag2
reader and AnyReader) and by ``mcap`` + ``mcap-ros2-support`` (its own
schema parser and CDR decoder): every topic decodes to what was written.
The schema of a type with nested dependencies is rosbag2's text and means
what rosbags' own definition means; truncation, recovery and the ``info``
command's errors are checked on files cut on purpose.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader, breakup_chunk
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from msgs_py import bag, convert
from msgs_py import topics as T
from tools import cli
from tools.bag import recover

N = 60                    # ticks written
TICK = 5_000_000          # [ns]
JOINTS = [f"joint_{i}" for i in range(1, 8)]
TOPICS = (T.CLOCK, T.TRUTH_BASE_ODOM, T.TRUTH_JOINT_STATES, T.TRUTH_CONTACT,
          T.OBSERVER_STATUS, T.CONTROL_MODE)


def messages(k: int) -> dict[str, object]:
    """The messages of tick k (values that depend on k only)."""
    ns = k * TICK
    rng = np.random.default_rng(k)
    q = rng.normal(size=4)
    status = DiagnosticStatus(level=DiagnosticStatus.WARN if k % 2 else DiagnosticStatus.OK,
                              name="collision_observer", message=f"link_{k % 7 + 1}",
                              values=[KeyValue(key="tau_3", value=f"{k * 0.5:.2f}")])
    diag = DiagnosticArray(status=[status])
    diag.header.stamp = convert.stamp(ns)
    return {
        T.CLOCK.name: convert.clock_msg(ns),
        T.TRUTH_BASE_ODOM.name: convert.odometry_msg(ns, rng.normal(size=3), q / np.linalg.norm(q),
                                                     rng.normal(size=3), rng.normal(size=3)),
        T.TRUTH_JOINT_STATES.name: convert.joint_state_msg(ns, JOINTS, rng.normal(size=7),
                                                           rng.normal(size=7), rng.normal(size=7)),
        T.TRUTH_CONTACT.name: convert.wrench_msg(ns, "link_5" if k % 3 else "none",
                                                 rng.normal(size=3)),
        T.OBSERVER_STATUS.name: diag,
        T.CONTROL_MODE.name: String(data="REACTION" if k > N // 2 else "NOMINAL"),
    }


def plain(topic: str, m) -> tuple:
    """What we compare, by attribute access only (works for all three readers' objects)."""
    def xyz(v):
        return (float(v.x), float(v.y), float(v.z))

    def stamp(h):
        return (int(h.stamp.sec), int(h.stamp.nanosec), str(h.frame_id))

    if topic == T.CLOCK.name:
        return (int(m.clock.sec), int(m.clock.nanosec))
    if topic == T.TRUTH_BASE_ODOM.name:
        o = m.pose.pose.orientation
        return (stamp(m.header), m.child_frame_id, xyz(m.pose.pose.position),
                (float(o.x), float(o.y), float(o.z), float(o.w)), xyz(m.twist.twist.linear),
                xyz(m.twist.twist.angular), [float(c) for c in m.pose.covariance])
    if topic == T.TRUTH_JOINT_STATES.name:
        return (stamp(m.header), list(m.name), [float(x) for x in m.position],
                [float(x) for x in m.velocity], [float(x) for x in m.effort])
    if topic == T.TRUTH_CONTACT.name:
        return (stamp(m.header), xyz(m.wrench.force), xyz(m.wrench.torque))
    if topic == T.OBSERVER_STATUS.name:
        def level(v):
            return v[0] if isinstance(v, (bytes, bytearray)) else int(v)
        return (stamp(m.header), [(level(s.level), s.name, s.message, s.hardware_id,
                                   [(kv.key, kv.value) for kv in s.values]) for s in m.status])
    if topic == T.CONTROL_MODE.name:
        return (m.data,)
    raise KeyError(topic)


def write_bag(path: Path, chunk_size: int = 4096, compression: str = "zstd") -> dict:
    """Write N ticks of TOPICS; returns topic -> [(log_time, plain value)]."""
    expected: dict[str, list] = {t.name: [] for t in TOPICS}
    with bag.BagWriter(path, compression=compression, chunk_size=chunk_size) as w:
        channels = {t.name: w.add_topic(t.name, t.type_name, [t.qos]) for t in TOPICS}
        for k in range(N):
            for topic, msg in messages(k).items():
                log_time = k * TICK + (7 if topic == T.CONTROL_MODE.name else 0)
                w.write(channels[topic], log_time, serialize_message(msg), 10**18 + k, k)
                expected[topic].append((log_time, plain(topic, msg)))
    return expected


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("bag") / "known"
    return path, write_bag(path)


# ---------------------------------------------------------------- readers
def test_rosbags_reads_every_topic_back(written):
    from rosbags.highlevel import AnyReader
    root, expected = written
    for path in (root, bag.layout_for_writing(root).mcap):      # directory and bare file
        got: dict[str, list] = {t: [] for t in expected}
        with AnyReader([path]) as reader:
            assert {c.topic: c.msgtype for c in reader.connections} == \
                {t.name: t.type_name for t in TOPICS}
            for conn, log_time, raw in reader.messages():
                got[conn.topic].append((log_time, plain(conn.topic,
                                                        reader.deserialize(raw, conn.msgtype))))
        assert got == expected, path


def test_rosbags_rosbag2_reader_sees_rosbag2_metadata(written):
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2 import Reader
    root, _ = written
    with Reader(root) as reader:
        assert reader.message_count == N * len(TOPICS)
        assert reader.ros_distro == "jazzy"
        by_topic = {c.topic: c for c in reader.connections}
        assert by_topic[T.CLOCK.name].ext.offered_qos_profiles[0].reliability == \
            QosReliability.BEST_EFFORT
        assert by_topic[T.CONTROL_MODE.name].ext.offered_qos_profiles[0].durability == \
            QosDurability.TRANSIENT_LOCAL
        assert by_topic[T.TRUTH_BASE_ODOM.name].digest == bag.type_hash("nav_msgs/msg/Odometry")
        assert all(c.msgcount == N for c in reader.connections)


def test_mcap_ros2_decoder_reads_every_topic_back(written):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    root, expected = written
    got: dict[str, list] = {t: [] for t in expected}
    with open(bag.layout_for_writing(root).mcap, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header, summary = reader.get_header(), reader.get_summary()
        assert header.profile == "ros2"
        assert summary.statistics.message_count == N * len(TOPICS)
        assert len(summary.chunk_indexes) == summary.statistics.chunk_count > 1
        assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
        for schema, channel, message, decoded in reader.iter_decoded_messages(
                log_time_order=True):
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            got[channel.topic].append((message.log_time, plain(channel.topic, decoded)))
            assert message.publish_time >= 10**18
        (meta,) = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    assert got == expected
    rosbag2 = yaml.safe_load(meta.metadata["serialized_metadata"])
    assert rosbag2["version"] == 9 and rosbag2["storage_identifier"] == "mcap"
    assert rosbag2["message_count"] == N * len(TOPICS)
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in rosbag2["topics_with_message_count"]} == {t.name: N for t in TOPICS}


def test_our_reader_gives_messages_in_log_time_order(written):
    root, expected = written
    out = bag.read_topics(root, [t.name for t in TOPICS])
    assert {t: [(m.log_time, plain(t, m.msg)) for m in ms] for t, ms in out.items()} == expected
    times = [m.log_time for m in bag.iter_raw(root)]
    assert times == sorted(times) and len(times) == N * len(TOPICS)
    assert [m.topic for m in bag.iter_raw(root, [T.CONTROL_MODE.name])] == \
        [T.CONTROL_MODE.name] * N


def test_lz4_and_uncompressed_chunks_read_back(tmp_path):
    from rosbags.highlevel import AnyReader
    for compression in ("lz4", "none"):
        path = tmp_path / f"{compression}.mcap"
        expected = write_bag(path, compression=compression)
        with AnyReader([path]) as reader:
            assert reader.message_count == N * len(TOPICS)
        assert bag.read_info(path).problem is None
        assert len(list(bag.iter_raw(path))) == sum(len(v) for v in expected.values())


# ---------------------------------------------------------------- schemas
@pytest.mark.parametrize("type_name, sections", [
    ("nav_msgs/msg/Odometry", [
        "geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose", "geometry_msgs/Point",
        "geometry_msgs/Quaternion", "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist",
        "geometry_msgs/Vector3", "std_msgs/Header", "builtin_interfaces/Time"]),
    ("diagnostic_msgs/msg/DiagnosticArray", [
        "diagnostic_msgs/DiagnosticStatus", "diagnostic_msgs/KeyValue", "std_msgs/Header",
        "builtin_interfaces/Time"]),
])
def test_schema_is_rosbag2_text_and_means_rosbags_definition(type_name, sections):
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    d = bag.message_definition(type_name)
    assert d.encoding == "ros2msg"
    # rosbag2's layout: the root .msg verbatim, then each dependency once, depth first in
    # sorted order, after 80 '=' and 'MSG: pkg/Type'.
    pkg, _, name = type_name.split("/")
    root_text = (bag.interface_file(pkg, f"{name}.msg")).read_text()
    parts = d.text.split("\n" + "=" * 80 + "\n")
    assert parts[0] == root_text
    assert [p.split("\n", 1)[0] for p in parts[1:]] == [f"MSG: {s}" for s in sections]
    for part, dep in zip(parts[1:], sections):
        dpkg, dname = dep.split("/")
        assert part.split("\n", 1)[1] == bag.interface_file(dpkg, f"{dname}.msg").read_text()
    # What it means: parsed by rosbags, it regenerates exactly rosbags' own definition
    # (generate_msgdef) and hashes to the installed RIHS01 type hash.
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(d.text, type_name))
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    assert store.generate_msgdef(type_name, ros_version=2) == \
        jazzy.generate_msgdef(type_name, ros_version=2)
    assert store.hash_rihs01(type_name) == bag.type_hash(type_name) == jazzy.hash_rihs01(type_name)


def test_channel_metadata_is_rosbag2s(written):
    root, _ = written
    with open(bag.layout_for_writing(root).mcap, "rb") as f:
        summary = make_reader(f).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    assert len({s.name for s in summary.schemas.values()}) == len(summary.schemas)  # one a type
    odom = channels[T.TRUTH_BASE_ODOM.name]
    assert set(odom.metadata) == {"offered_qos_profiles", "topic_type_hash"}
    assert odom.metadata["topic_type_hash"].startswith("RIHS01_")
    # rosbag2's (metadata version 9): policies as names, durations sec/nsec.
    assert yaml.safe_load(odom.metadata["offered_qos_profiles"]) == [{
        "history": "keep_last", "depth": T.DATA_QOS.depth, "reliability": "reliable",
        "durability": "volatile", "deadline": {"sec": 0, "nsec": 0},
        "lifespan": {"sec": 0, "nsec": 0}, "liveliness": "system_default",
        "liveliness_lease_duration": {"sec": 0, "nsec": 0},
        "avoid_ros_namespace_conventions": False}]
    meta = yaml.safe_load((root / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == [f"{root.name}_0.mcap"]
    assert meta["duration"]["nanoseconds"] == (N - 1) * TICK + 7
    assert meta["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"][0][
        "reliability"] == "best_effort"


def test_infinite_qos_durations_are_rmws():
    from rclpy.duration import Infinite
    q = QoSProfile(depth=1)
    q.deadline = Infinite
    assert bag.qos_dict(q)["deadline"] == {"sec": 9223372036, "nsec": 854775807}


# ------------------------------------------------------ truncation, recovery
def chunk_ends(path: Path) -> list[int]:
    """End offset of every chunk record (its message indexes follow), from the summary."""
    with open(path, "rb") as f:
        return [c.chunk_start_offset + c.chunk_length
                for c in make_reader(f).get_summary().chunk_indexes]


def messages_up_to(path: Path, end: int) -> int:
    """Messages of the complete file's chunks that end at or before byte ``end`` (read by
    the mcap library)."""
    n = 0
    with open(path, "rb") as f:
        for c in make_reader(f).get_summary().chunk_indexes:
            if c.chunk_start_offset + c.chunk_length <= end:
                f.seek(c.chunk_start_offset)
                chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
                n += sum(isinstance(r, Message) for r in breakup_chunk(chunk))
    return n


def test_a_killed_writer_loses_only_its_open_chunk(tmp_path):
    """The file as a SIGKILL leaves it, copied while the writer is open: the topics from
    the start, then every message of the closed chunks; ``flush_if_due`` closes the open
    chunk once its first message is ``chunk_period`` old (an hour here: the test decides)."""
    path = tmp_path / "open.mcap"
    w = bag.BagWriter(path, chunk_period=3600.0)

    def killed_now() -> tuple[bag.BagInfo, list]:
        snapshot = tmp_path / "snapshot.mcap"
        snapshot.write_bytes(path.read_bytes())
        return bag.read_info(snapshot), list(bag.iter_raw(snapshot))

    channels = {t.name: w.add_topic(t.name, t.type_name, [t.qos]) for t in TOPICS}
    info, _ = killed_now()
    assert [t.name for t in info.topics] == [t.name for t in TOPICS]
    assert info.message_count == 0 and "truncated" in info.problem
    stream = []
    for k in range(N):
        for topic, msg in messages(k).items():
            stream.append((topic, k * TICK, serialize_message(msg)))
    for topic, log_time, data in stream[:100]:
        w.write(channels[topic], log_time, data)
    assert not w.flush_if_due(time.monotonic()) and killed_now()[0].message_count == 0
    assert w.flush_if_due(time.monotonic() + 3600.0) and w.chunk_count == 1
    for topic, log_time, data in stream[100:]:
        w.write(channels[topic], log_time, data)
    info, raw = killed_now()
    assert [(m.topic, m.log_time, m.data) for m in raw] == stream[:100]
    assert info.message_count == w.message_count == 100
    w.close()
    assert len(list(bag.iter_raw(path))) == len(stream)


def test_a_truncated_file_is_read_up_to_its_last_complete_chunk(tmp_path):
    full = tmp_path / "full.mcap"
    write_bag(full)
    ends = chunk_ends(full)
    assert len(ends) > 6
    data = full.read_bytes()
    cut_at = (ends[4] + ends[5]) // 2                  # in the middle of the 6th chunk
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:cut_at])
    expected = messages_up_to(full, ends[4])
    assert 0 < expected < N * len(TOPICS)
    problems: list[str] = []
    got = list(bag.iter_raw(cut, problems=problems))
    assert len(got) == expected and len(problems) == 1 and "truncated" in problems[0]
    assert [m.log_time for m in got] == sorted(m.log_time for m in got)
    info = bag.read_info(cut)
    assert info.message_count == expected and "truncated" in info.problem
    assert {t.name for t in info.topics} == {t.name for t in TOPICS}   # channels come first
    # The mcap library's streaming reader agrees on what is readable.
    seen = 0
    with open(cut, "rb") as f, pytest.raises(Exception):
        for record in StreamReader(f).records:
            seen += type(record).__name__ == "Message"
    assert seen == expected


def test_recover_restores_a_file_with_summary_and_indexes(tmp_path):
    from rosbags.highlevel import AnyReader
    full = tmp_path / "full.mcap"
    write_bag(full)
    ends = chunk_ends(full)
    killed = tmp_path / "killed.mcap"
    killed.write_bytes(full.read_bytes()[:ends[6]])   # ends right after a chunk (SIGKILL)
    expected = messages_up_to(full, ends[6])
    report = recover(killed)
    assert report.message_count == expected and report.output == killed
    assert "no summary" in report.problem
    with open(killed, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == expected
        assert summary.chunk_indexes and len(list(reader.iter_messages())) == expected
    with AnyReader([killed]) as reader:
        assert reader.message_count == expected
    assert bag.read_info(killed).problem is None
    assert not list(tmp_path.glob("*.recovering.mcap"))


def test_recover_a_killed_directory_bag_writes_its_metadata_yaml(tmp_path):
    from rosbags.rosbag2 import Reader
    root = tmp_path / "run"
    write_bag(root)
    mcap_path = bag.layout_for_writing(root).mcap
    ends = chunk_ends(mcap_path)
    expected = messages_up_to(mcap_path, ends[3])
    mcap_path.write_bytes(mcap_path.read_bytes()[:ends[3] + 100])   # into the next record
    (root / "metadata.yaml").unlink()
    report = recover(root, tmp_path / "out")
    assert report.message_count == expected
    out = tmp_path / "out"
    assert (out / "metadata.yaml").is_file() and (out / "out_0.mcap").is_file()
    with Reader(out) as reader:
        assert reader.message_count == report.message_count > 0
    recover(root)                                   # in place, too
    with Reader(root) as reader:
        assert reader.message_count == report.message_count


# -------------------------------------------------------------- freeflyer info
def run_cli(argv, capsys) -> tuple[int, str, str]:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_info_prints_duration_start_end_and_topics(written, capsys):
    root, _ = written
    code, out, err = run_cli(["info", str(root)], capsys)
    assert code == 0 and err == ""
    assert f"Duration:          0.{(N - 1) * TICK + 7:09d}s" in out
    assert "Start:             0.000000000 s" in out
    assert f"Messages:          {N * len(TOPICS)}" in out
    for t in TOPICS:
        assert f"Topic: {t.name}" in out and f"Type: {t.type_name}" in out
    assert out.count(f"Count: {N} |") == len(TOPICS)


def test_info_on_a_truncated_file_reads_what_it_can_and_says_so_in_one_line(tmp_path, capsys):
    full = tmp_path / "full.mcap"
    write_bag(full)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:full.stat().st_size // 2])
    code, out, err = run_cli(["info", str(cut)], capsys)
    assert code == 1
    assert len(err.strip().splitlines()) == 1 and "truncated" in err and "Traceback" not in err
    assert "Topic information:" in out and "Messages:" in out


@pytest.mark.parametrize("content", [b"", b"hello, not a bag\n", b"\x89MCAP0\r\n\x01\x05"])
def test_info_on_a_non_mcap_file_is_one_clear_line(tmp_path, capsys, content):
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    code, out, err = run_cli(["info", str(path)], capsys)
    assert code in (1, 2) and "Traceback" not in err + out
    assert len(err.strip().splitlines()) == 1
    assert ("not an MCAP file" in err) if code == 2 else ("truncated" in err)


def test_info_and_recover_on_missing_paths(tmp_path, capsys):
    code, _, err = run_cli(["info", str(tmp_path / "nope")], capsys)
    assert code == 2 and err.strip().endswith("no such file or directory")
    code, _, err = run_cli(["info", str(tmp_path)], capsys)
    assert code == 2 and "no .mcap file" in err
    code, _, err = run_cli(["bag", "recover", str(tmp_path / "nope")], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1


def test_a_bag_is_never_overwritten(tmp_path):
    write_bag(tmp_path / "once")
    with pytest.raises(bag.BagError, match="already exists"):
        bag.BagWriter(tmp_path / "once")
