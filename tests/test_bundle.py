"""The bundles (msgs_py/bundle.py): their wire format, a container's bus sending its record
bundle, the recorder writing what it carries to the topics' own channels, and the tick
bundle between the two containers of sim-flight."""
from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message

from graph_harness import BIN, Harness, spin_until
from msgs_py import bag, bundle
from msgs_py import topics as T
from msgs_py.codecs import LocatedCodec
from msgs_py.convert import joint_state_msg
from nodes.executor import LeanExecutor
from nodes.recorder import DROPPED, parse_drops
from nodes.transport import LocalBus, TickOutputs
from sim_bridge.schema import JOINT_NAMES
from sim_bridge.signals import Located

TICK = 5_000_000                    # [ns]
T0 = 1_000_000_000                  # [ns]


def _entries(parts: list[tuple]) -> bytes:
    return bundle.pack([p for e in parts for p in bundle.entry(*e)])


# ------------------------------------------------------------------ wire format
def test_a_bundle_is_a_uint8_multi_array_whose_entries_read_back_padded_as_dds_delivers():
    one, three = b"\x00\x01\x00\x00" + b"a" * 5, b"\x00\x01\x00\x00" + b"b" * 8
    data = _entries([(T.TRUTH_COM.name, 1, 123, one), (T.CLOCK.name, 7, 456, three)])
    msg = deserialize_message(data, bundle.TYPE)          # a ROS message any tool can read
    assert not msg.layout.dim and len(msg.data) == len(data) - 16
    got = [(bundle.NAMES[i], seq, ns, bytes(b)) for i, seq, ns, b in bundle.unpack(data)]
    assert got == [(T.TRUTH_COM.name, 1, 123, one + b"\x00\x00\x00"),   # to 12 bytes
                   (T.CLOCK.name, 7, 456, three)]
    # As DDS delivers it: the whole message padded to 4 bytes.
    assert [e[3] for e in bundle.unpack(data + b"\x00" * (-len(data) % 4))] == \
        [e[3] for e in bundle.unpack(data)]


@pytest.mark.parametrize("cut, error", [
    (lambda d: d[:10], "shorter than its header"),
    (lambda d: b"\x00\x00" + d[2:], "not a bundle"),
    (lambda d: d[:-8], "not a bundle"),                    # data length beyond its end
    (lambda d: d[:16] + d[16:20], "an entry's header"),
])
def test_a_broken_bundle_is_refused_saying_where(cut, error):
    data = _entries([(T.TRUTH_COM.name, 1, 0, b"\x00\x01\x00\x00abcd")] * 2)
    broken = bytearray(cut(data))
    if error == "an entry's header":     # a well-formed head around a cut entry
        broken[12:16] = (len(broken) - 16).to_bytes(4, "little")
    with pytest.raises(ValueError, match=error):
        list(bundle.unpack(bytes(broken)))
    bad_index = bytearray(data)
    bad_index[16:18] = (len(bundle.NAMES)).to_bytes(2, "little")
    with pytest.raises(ValueError, match="topic index"):
        list(bundle.unpack(bytes(bad_index)))


def test_the_bundle_carries_the_tick_topics_but_not_the_gate_nor_what_changes_rarely():
    assert bundle.bundled(T.TRUTH_BASE_ODOM) and bundle.bundled(T.CLOCK)
    assert bundle.bundled(T.ACTUATORS_BASE_WRENCH)        # transient local, every tick
    assert bundle.bundled(T.SENSORS_CAMERA)               # 3 Hz
    assert not bundle.bundled(bundle.GATE)
    assert not bundle.bundled(T.CONTROL_MODE) and not bundle.bundled(T.ROBOT_DESCRIPTION)
    assert bundle.relative("sim") == "_record/sim"


# ------------------------------------------------------------------ the bus


def test_the_bus_sends_its_recorded_messages_in_one_bundle_when_it_would_wait(ctx):
    """Two tick topics of the container, one the graph waits for (sent at once on its own
    too), one only outside readers take (held): both go in the bundle, numbered per topic,
    stamped with their publish time, sent once before the wait."""
    urgent, held = T.TRUTH_COM, T.TRUTH_CONTACT_POINT
    bus = LocalBus({urgent.name, held.name}, urgent={urgent.name})
    pub_node, reader = Node("bundle_pub", context=ctx), Node("bundle_reader", context=ctx)
    codec = LocatedCodec()
    out = TickOutputs(pub_node, (urgent, held), {urgent.name: codec, held.name: codec}, bus)
    bus.record_on(pub_node, "testbox")
    got: list[bytes] = []
    reader.create_subscription(bundle.TYPE, "/_record/testbox", got.append, bundle.QOS, raw=True)
    ex = LeanExecutor(context=ctx, bus=bus)
    ex.add_node(reader)
    try:
        assert spin_until(ex, lambda: bus._bundle_pub.get_subscription_count() == 1)
        ex.spin_once(timeout_sec=0.0)          # a wait: the bus sees its subscriber
        before = time.time_ns()
        for k in (1, 2):
            out.publish(k * TICK, held.name, Located(f"h{k}", np.zeros(3)))
            out.publish(k * TICK, urgent.name, Located(f"u{k}", np.ones(3)))
        after = time.time_ns()
        sent = [codec.encode(k * TICK, Located(f"{n}{k}", v)) for k in (1, 2)
                for n, v in (("h", np.zeros(3)), ("u", np.ones(3)))]
        assert not got
        assert spin_until(ex, lambda: len(got) == 1)
        entries = list(bundle.unpack(got[0]))
        assert [(bundle.NAMES[i], seq) for i, seq, _, _ in entries] == [
            (held.name, 1), (urgent.name, 1), (held.name, 2), (urgent.name, 2)]
        assert all(before <= ns <= after for _, _, ns, _ in entries)
        assert [bytes(b) for *_, b in entries] == [s + b"\x00" * (-len(s) % 4) for s in sent]
        assert [deserialize_message(bytes(b), held.type).header.frame_id
                for *_, b in entries] == ["h1", "u1", "h2", "u2"]
    finally:
        ex.shutdown()
        for n in (pub_node, reader):
            n.destroy_node()



# ------------------------------------------------------------------ the tick bundle
def test_a_container_sends_the_other_its_topics_in_one_tick_bundle_per_wait(ctx):
    """Container ``box_a`` exports two topics, ``box_b`` imports them: b takes them from a's
    tick bundle (one message per wait, the entries in publication order, as DDS delivers them)
    on no subscription of the topics; a reader outside the pair still gets a topic it
    subscribes to on its own, and a broken tick bundle reaches no reader."""
    urgent, held = T.TRUTH_COM, T.TRUTH_CONTACT_POINT
    names = {urgent.name, held.name}
    bus_a = LocalBus(names, urgent={urgent.name}, exported=names)
    bus_b = LocalBus((), imported=names)
    node_a, node_b, outside = (Node(n, context=ctx) for n in ("box_a", "box_b", "outsider"))
    codec = LocatedCodec()
    out = TickOutputs(node_a, (urgent, held), {urgent.name: codec, held.name: codec}, bus_a)
    got: list[tuple[str, bytes]] = []
    for topic in (urgent, held):
        assert bus_b.subscribe_dds(node_b, topic, lambda d, n=topic.name: got.append((n, d)),
                                   topic.qos) is None
    bus_a.tick_on(node_a, "box_a", ["box_b"])
    bus_b.tick_on(node_b, "box_b", ["box_a"])
    on_its_own: list[bytes] = []
    outside.create_subscription(urgent.type, urgent.name, on_its_own.append, urgent.qos,
                                raw=True)
    ex_a, ex_b = LeanExecutor(context=ctx, bus=bus_a), LeanExecutor(context=ctx, bus=bus_b)
    ex_a.add_node(node_a)
    ex_a.add_node(outside)
    ex_b.add_node(node_b)

    def spin(done) -> bool:
        for _ in range(200):
            if done():
                return True
            ex_a.spin_once(timeout_sec=0.02)
            ex_b.spin_once(timeout_sec=0.02)
        return done()
    try:
        assert {s.topic_name for s in node_b.subscriptions} == {"/_tick/box_a"}
        assert spin(lambda: bus_a._tick_pub.get_subscription_count() == 1
                    and out.pub[urgent.name].get_subscription_count() == 1)
        sent = []
        for k in (1, 2):
            for topic, frame in ((held, f"h{k}"), (urgent, f"u{k}")):
                out.publish(k * TICK, topic.name, Located(frame, np.full(3, k)))
                sent.append((topic.name, codec.encode(k * TICK, Located(frame, np.full(3, k)))))
        assert spin(lambda: len(got) == 4 and len(on_its_own) == 2)
        assert got == [(n, d + b"\x00" * (-len(d) % 4)) for n, d in sent]
        assert [deserialize_message(d, urgent.type).header.frame_id for d in on_its_own] == [
            "u1", "u2"]
        node_a.create_publisher(bundle.TYPE, "/_tick/box_a", bundle.QOS).publish(
            b"\x00\x01\x00\x00" + bytes(12) + b"junk")
        for _ in range(25):                    # 1 s for the broken bundle to arrive
            ex_a.spin_once(timeout_sec=0.02)
            ex_b.spin_once(timeout_sec=0.02)
        assert len(got) == 4
    finally:
        ex_a.shutdown()
        ex_b.shutdown()
        for n in (node_a, node_b, outside):
            n.destroy_node()


# ------------------------------------------------------------------ the recorder
TOPIC = T.SENSORS_JOINT_STATES


def tick_message(k: int) -> bytes:
    return serialize_message(joint_state_msg(T0 + k * TICK, JOINT_NAMES, np.full(7, 0.5),
                                             np.zeros(7), np.zeros(7)))


def test_the_recorder_writes_a_bundles_messages_to_their_topics_and_counts_the_gaps(tmp_path):
    """A recorder told that ``testbox`` bundles the sensors' topics subscribes to the bundle,
    not to the topic; it writes each message under its topic with the bundle's publish time
    and sequence number, counts the numbers missing as dropped, and drops a broken bundle
    with one error line and goes on."""
    path = tmp_path / "bundled"
    rec = subprocess.Popen(
        [str(BIN / "freeflyer-recorder"), "--ros-args", "-p", f"recorder.bag:={path}",
         "-p", f"recorder.include:=['{TOPIC.name}']", "-p", "recorder.bundles:=[testbox]",
         "-p", "recorder.bundled:=[sensors]"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    h = Harness("bundle_source")
    box = h.node.create_publisher(bundle.TYPE, "/_record/testbox", bundle.QOS)
    own = h.node.create_publisher(TOPIC.type, TOPIC.name, TOPIC.qos)
    sent = []                                   # (k, sequence, publish time)
    try:
        assert h.spin_until(lambda: box.get_subscription_count() > 0, 30.0), "no subscriber"
        for k in range(0, 40, 2):               # two ticks a bundle; 20-22 lost on the way
            ticks = [j for j in (k, k + 1) if not 20 <= j < 23]
            box.publish(_entries([(TOPIC.name, j + 1, 10_000 + j, tick_message(j))
                                  for j in ticks]))
            sent += [(j, j + 1, 10_000 + j) for j in ticks]
            if k == 10:
                box.publish(b"\x00\x01\x00\x00" + bytes(12) + b"junk")   # broken: dropped
            h.spin_until(lambda: False, 0.01)
        h.spin_until(lambda: False, 1.0)
        assert own.get_subscription_count() == 0     # the topic itself: not subscribed to
        rec.send_signal(signal.SIGINT)
        out, _ = rec.communicate(timeout=30.0)
    finally:
        if rec.poll() is None:
            rec.kill()
        h.close()
    assert rec.returncode == 0 and "Traceback" not in out, out
    assert out.count("/_record/testbox: bundle dropped: not a bundle") == 1, out
    got = [(m.log_time, m.sequence, m.publish_time) for m in bag.iter_raw(path, [TOPIC.name])]
    assert got == [(T0 + j * TICK, seq, ns) for j, seq, ns in sent]
    assert len(got) == 37
    (line,) = [x for x in out.splitlines() if DROPPED in x]
    assert parse_drops(line) == {TOPIC.name: 3}
