"""The shared spin loop (nodes/executor.py, nodes/process.py), TickSync and the transport.

TickSync is tested on its own (no ROS). The executor tests use a private
rclpy Context each (STYLE.md 11) and nodes in this process; they count
callbacks and wake-ups, never time.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped
from rcl_interfaces.srv import GetParameters
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header, String

from graph_harness import spin_until
from nodes.executor import (POLL_PERIOD, RCLPY_SERIES, LeanExecutor, check_rclpy_version,
                            wake_only_when)
from nodes.process import spin_all
from nodes.tick_sync import TickSync, Trigger
from msgs_py.codecs import LocatedCodec, VectorCodec
from nodes.transport import LocalBus, TickOutputs, subscribe_payloads, subscribe_raw
from sim_bridge.signals import Located

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
TICK = 5_000_000


# ------------------------------------------------------------------ TickSync
class Recorder:
    def __init__(self):
        self.fired: list[tuple[int, dict]] = []
        self.repeats: list[int] = []

    def sync(self, required=lambda ns: ("a", "b")) -> TickSync:
        return TickSync(required, lambda ns, group: self.fired.append((ns, dict(group))),
                        self.repeats.append)


def test_ticksync_fires_once_the_set_is_complete_in_any_order():
    r = Recorder()
    sync = r.sync()
    sync.add("b", TICK, "b1")
    assert r.fired == []
    sync.add("a", TICK, "a1")
    assert r.fired == [(TICK, {"a": "a1", "b": "b1"})]
    sync.add("a", 2 * TICK, "a2")
    sync.add("b", 2 * TICK, "b2")
    assert [ns for ns, _ in r.fired] == [TICK, 2 * TICK]
    assert sync.pending == {} and sync.dropped_ticks == 0


def test_ticksync_required_inputs_depend_on_the_stamp():
    r = Recorder()
    sync = r.sync(lambda ns: ("a", "slow") if ns % (3 * TICK) == 0 else ("a",))
    sync.add("a", TICK, 1)                 # 'slow' not due: fires alone
    sync.add("a", 3 * TICK, 3)             # due: waits for it
    assert [ns for ns, _ in r.fired] == [TICK]
    sync.add("slow", 3 * TICK, "s")
    assert r.fired[-1] == (3 * TICK, {"a": 3, "slow": "s"})


def test_ticksync_drops_older_incomplete_ticks_and_counts_stale_messages():
    r = Recorder()
    sync = r.sync()
    sync.add("a", TICK, 1)                  # tick 1 never completes
    sync.add("a", 2 * TICK, 2)
    sync.add("b", 2 * TICK, 2)
    assert [ns for ns, _ in r.fired] == [2 * TICK]
    assert sync.dropped_ticks == 1 and sync.pending == {}
    sync.add("b", TICK, 1)                  # older than the last fired tick
    assert sync.stale == 1 and len(r.fired) == 1


def test_ticksync_repeat_of_the_last_tick_calls_on_repeat_once_per_first_input():
    r = Recorder()
    sync = r.sync()
    sync.add("a", 0, 0)
    sync.add("b", 0, 0)
    sync.add("b", 0, 0)                     # not the first required input
    sync.add("a", 0, 0)                     # the plant re-sent tick 0
    assert r.repeats == [0] and len(r.fired) == 1 and sync.stale == 2


def test_ticksync_keeps_a_newer_partial_tick_when_an_older_one_completes():
    r = Recorder()
    sync = r.sync()
    sync.add("a", 2 * TICK, 2)
    sync.add("a", TICK, 1)
    sync.add("b", TICK, 1)
    assert [ns for ns, _ in r.fired] == [TICK] and list(sync.pending) == [2 * TICK]
    sync.add("b", 2 * TICK, 2)
    assert [ns for ns, _ in r.fired] == [TICK, 2 * TICK]


def test_ticksync_learns_the_input_that_completes_ticks_and_says_which_inputs_wake():
    r = Recorder()
    sync = r.sync(lambda ns: ("a", "b", "slow") if ns == 0 else ("a", "b"))
    assert sync.trigger is None and sync.wakes("a") and sync.wakes("b")   # nothing learnt
    for key in ("a", "slow", "b"):                 # tick 0: one tick teaches nothing
        sync.add(key, 0, key)
    assert sync.trigger is None and sync.wakes("a")
    sync.add("a", TICK, 1)
    sync.add("b", TICK, 1)                  # tick 1: 'b' completes it again
    assert sync.trigger == "b"
    assert sync.wakes("b") and not sync.wakes("a") and not sync.wakes("slow")
    sync.add("a", 2 * TICK, 2)              # the usual order: still only 'b' wakes
    assert not sync.wakes("a")
    sync.add("b", 2 * TICK, 2)
    sync.add("b", 3 * TICK, 3)              # the trigger came, 'a' is late:
    assert sync.wakes("a")                         # every input wakes until it is in
    sync.add("a", 3 * TICK, 3)
    assert sync.trigger == "a" and sync.wakes("a") and not sync.wakes("b")


def test_ticksync_never_learns_an_input_that_is_not_in_every_tick():
    r = Recorder()
    sync = r.sync(lambda ns: ("a", "slow") if ns % (3 * TICK) == 0 else ("a",))
    sync.add("a", 0, 0)
    sync.add("slow", 0, 0)                  # completes tick 0 ...
    sync.add("a", TICK, 1)                  # ... but is absent from tick 1
    assert sync.trigger == "a"
    sync.add("a", 3 * TICK, 3)
    sync.add("slow", 3 * TICK, 3)           # completes tick 3: not every tick's
    assert sync.trigger is None and sync.wakes("a") and sync.wakes("slow")


# ------------------------------------------------------------ executor tests


def stamped(ns: int) -> PointStamped:
    return PointStamped(header=Header(stamp=Time(sec=ns // 1_000_000_000,
                                                 nanosec=ns % 1_000_000_000)))




def test_every_queued_message_is_taken_in_one_wake_up(ctx):
    pub_node = Node("pub", context=ctx)
    sub_node = Node("sub", context=ctx)
    got = []
    sub_node.create_subscription(String, "/lean_a", lambda m: got.append(m.data), QOS)
    pub = pub_node.create_publisher(String, "/lean_a", QOS)
    ex = LeanExecutor(context=ctx)
    ex.add_node(sub_node)
    try:
        assert spin_until(ex, lambda: pub.get_subscription_count() == 1)
        ex.spin_once(timeout_sec=0.0)
        for i in range(5):
            pub.publish(String(data=str(i)))
        assert spin_until(ex, lambda: len(got) >= 1)
        assert spin_until(ex, lambda: len(got) == 5)
        assert got == ["0", "1", "2", "3", "4"]
        # all five came with the wake-up that took the first, unless DDS delivered late
        assert ex.taken == 5
    finally:
        ex.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()


def test_timers_services_and_entities_created_while_spinning(ctx):
    node = Node("lean_node", context=ctx, parameter_overrides=[])
    node.declare_parameter("answer", 42)
    client_node = Node("lean_client", context=ctx)
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(client_node)
    ticks, got = [], []
    try:
        node.create_timer(0.01, lambda: ticks.append(1),
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        assert spin_until(ex, lambda: len(ticks) >= 3)
        # a subscription created after the executor started is waited on too
        pub = client_node.create_publisher(String, "/lean_b", QOS)
        node.create_subscription(String, "/lean_b", lambda m: got.append(m.data), QOS)
        assert spin_until(ex, lambda: pub.get_subscription_count() == 1)
        pub.publish(String(data="late"))
        assert spin_until(ex, lambda: got == ["late"])
        # the parameter services answer (polled every POLL_PERIOD)
        cli = client_node.create_client(GetParameters, "/lean_node/get_parameters")
        assert spin_until(ex, cli.service_is_ready)
        future = cli.call_async(GetParameters.Request(names=["answer"]))
        ex.spin_until_future_complete(future, timeout_sec=5.0)
        assert future.done() and future.result().values[0].integer_value == 42
    finally:
        ex.shutdown()
        node.destroy_node()
        client_node.destroy_node()


def test_coroutine_callbacks_run_to_completion(ctx):
    node = Node("lean_async", context=ctx)
    done = []

    async def callback():
        done.append(1)

    node.create_timer(0.01, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    try:
        assert spin_until(ex, lambda: len(done) >= 2)
    finally:
        ex.shutdown()
        node.destroy_node()


def test_conditional_subscription_waits_for_the_next_wake_up_and_comes_first(ctx):
    """wake_only_when(False): taken when the loop wakes for another message, before it."""
    pub_node = Node("cond_pub", context=ctx)
    node = Node("cond_sub", context=ctx)
    order = []
    lazy = node.create_subscription(String, "/lean_lazy", lambda m: order.append("lazy"), QOS)
    wake_only_when(lazy, lambda: False)
    node.create_subscription(String, "/lean_hot", lambda m: order.append("hot"), QOS)
    pub_lazy = pub_node.create_publisher(String, "/lean_lazy", QOS)
    pub_hot = pub_node.create_publisher(String, "/lean_hot", QOS)
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    try:
        assert spin_until(ex, lambda: pub_lazy.get_subscription_count() == 1
                          and pub_hot.get_subscription_count() == 1)
        for _ in range(3):                    # past the first poll of the run
            ex.spin_once(timeout_sec=POLL_PERIOD)
        pub_lazy.publish(String(data="x"))
        time.sleep(0.05)                      # delivered, but it must not wake the loop
        pub_hot.publish(String(data="y"))
        assert spin_until(ex, lambda: "hot" in order)
        assert order == ["lazy", "hot"]
        # a lazy message alone is still taken, at the next poll
        order.clear()
        pub_lazy.publish(String(data="z"))
        assert spin_until(ex, lambda: order == ["lazy"])
    finally:
        ex.shutdown()
        pub_node.destroy_node()
        node.destroy_node()


def test_subscribe_payloads_wakes_only_for_the_trigger_once_learnt(ctx):
    pub_node = Node("in_pub", context=ctx)
    node = Node("in_sub", context=ctx)
    fired = []
    sync = TickSync(lambda ns: ("/in_a", "/in_b"), lambda ns, g: fired.append(ns))
    topics = [type("Topic", (), {"name": n, "relative": n[1:], "type": PointStamped, "qos": QOS}) for n in
              ("/in_a", "/in_b")]
    for t in topics:
        subscribe_payloads(node, t, VectorCodec(PointStamped, ""), sync)
    pubs = {t.name: pub_node.create_publisher(PointStamped, t.name, QOS) for t in topics}
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    try:
        assert spin_until(ex, lambda: all(p.get_subscription_count() == 1
                                          for p in pubs.values()))
        for k in range(1, 4):
            pubs["/in_a"].publish(stamped(k * TICK))
            pubs["/in_b"].publish(stamped(k * TICK))
            assert spin_until(ex, lambda: len(fired) == k)
        assert fired == [TICK, 2 * TICK, 3 * TICK]
        assert sync.trigger in ("/in_a", "/in_b")
        other = "/in_b" if sync.trigger == "/in_a" else "/in_a"
        assert sync.wakes(sync.trigger) and not sync.wakes(other)
    finally:
        ex.shutdown()
        pub_node.destroy_node()
        node.destroy_node()


def test_an_input_of_a_stage_that_skips_ticks_wakes_only_before_a_tick_it_takes(ctx):
    """With ``accept`` (every other tick here), the message after the last one taken must be
    one the stage takes for it to wake the loop (a 25 Hz scene of a 200 Hz graph)."""
    from rclpy.serialization import serialize_message
    node = Node("skipper", context=ctx)
    fired = []
    sync = TickSync(lambda ns: ("/skip_a",), lambda ns, g: fired.append(ns))
    topic = type("Topic", (), {"name": "/skip_a", "relative": "skip_a", "type": PointStamped,
                               "qos": QOS})
    subscribe_payloads(node, topic, VectorCodec(PointStamped, ""), sync,
                       accept=lambda ns: ns % (2 * TICK) == 0, period_ns=TICK)
    (sub,) = node.subscriptions
    try:
        assert sub.wake_when()                       # nothing taken yet
        for k in range(4):
            sub.callback(serialize_message(stamped(k * TICK)))
            assert sub.wake_when() == (k % 2 == 1)   # the next tick is taken after odd ones
        assert fired == [0, 2 * TICK]
    finally:
        node.destroy_node()


def test_spin_all_returns_when_a_node_is_finished_and_on_shutdown(ctx):
    node = Node("finisher", context=ctx)
    node.finished = False
    count = []

    def tick():
        count.append(1)
        node.finished = len(count) >= 3

    node.create_timer(0.01, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
    spin_all([node])
    assert len(count) == 3
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    rclpy.shutdown(context=ctx)
    with pytest.raises(ExternalShutdownException):
        ex.spin_once(timeout_sec=1.0)
    ex.shutdown()
    node.destroy_node()


# ---------------------------------------------------------------- TickOutputs
def test_tick_outputs_repeat_sends_the_same_messages_only_for_their_tick(ctx):
    pub_node = Node("outs", context=ctx)
    node = Node("outs_sub", context=ctx)
    got = []
    node.create_subscription(PointStamped, "/lean_out", lambda m: got.append(m.header.frame_id),
                             QOS)
    topic = type("Topic", (), {"name": "/lean_out", "relative": "lean_out", "type": PointStamped, "qos": QOS})
    out = TickOutputs(pub_node, (topic,), {"/lean_out": LocatedCodec()})
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    try:
        assert spin_until(ex, lambda: out.pub["/lean_out"].get_subscription_count() == 1)
        out.publish(TICK, "/lean_out", Located("t1", np.zeros(3)))
        out.repeat(TICK)
        out.repeat(2 * TICK)                   # not the tick sent: nothing
        assert spin_until(ex, lambda: len(got) == 2)
        for _ in range(3):
            ex.spin_once(timeout_sec=0.02)
        assert got == ["t1", "t1"]
    finally:
        ex.shutdown()
        pub_node.destroy_node()
        node.destroy_node()


# ------------------------------------------------------------------ LocalBus
def test_local_bus_delivers_in_order_what_callbacks_publish_too_up_to_the_limit():
    bus, got = LocalBus({"/a", "/b", "/nobody"}), []

    def relay(data):              # a node that answers each message on another topic
        got.append(("relay", data))
        bus.publish("/b", data + b"'")

    bus.subscribe("/a", relay)
    bus.subscribe("/a", lambda data: got.append(("second", data)))
    bus.subscribe("/b", lambda data: got.append(("b", data)))
    bus.publish("/a", b"1")
    bus.publish("/a", b"2")
    bus.publish("/nobody", b"x")              # no subscriber: nothing queued
    assert len(bus.queue) == 4
    assert bus.deliver(limit=5) == 5          # the four, and the first answer
    assert got == [("relay", b"1"), ("second", b"1"), ("relay", b"2"), ("second", b"2"),
                   ("b", b"1'")]
    assert bus.deliver(limit=5) == 1 and got[-1] == ("b", b"2'") and not bus.queue


def test_local_bus_hands_a_published_payload_to_its_readers_when_the_codec_is_exact():
    """A reader's decode gets the (stamp, payload) the bytes encode, and skips parsing them,
    only for the very bytes a node published with that exact codec; others are parsed."""
    bus, codec, seen = LocalBus({"/a"}), LocatedCodec(), []

    def decode(data, parsed=None):
        seen.append(parsed)
        return parsed if parsed is not None else codec.decode(data, "/a")
    payload = Located("link_3", np.array([0.1, 0.2, 0.3]))
    data = codec.encode(TICK, payload)
    bus.publish("/a", data, codec, (TICK, payload))
    assert bus.decoded("/a", codec, data, decode) == (TICK, payload)
    assert bus.decoded("/a", codec, data, decode) == (TICK, payload)   # once for all readers
    assert seen == [(TICK, payload)]
    other = codec.encode(2 * TICK, payload)            # bytes not published with a payload
    ns, back = bus.decoded("/a", codec, other, decode)
    assert seen[-1] is None and ns == 2 * TICK and back.frame == "link_3"
    assert bus.decoded("/a", LocatedCodec(), data, decode)[0] == TICK and seen[-1] is None
    inexact = LocatedCodec()
    inexact.exact = False                               # as MarkersCodec: always parsed
    data = inexact.encode(3 * TICK, payload)
    bus.publish("/a", data, inexact, (3 * TICK, payload))
    assert bus.decoded("/a", inexact, data, decode)[0] == 3 * TICK and seen[-1] is None


def test_tick_outputs_go_on_the_bus_and_on_dds_only_for_outside_subscribers_or_latched(ctx):
    bus = LocalBus({"/bus_data", "/bus_latched"})
    data = type("Topic", (), {"name": "/bus_data", "relative": "bus_data", "type": PointStamped, "qos": QOS})
    latched = type("Topic", (), {"name": "/bus_latched", "relative": "bus_latched", "type": PointStamped, "qos": LATCHED})
    codec = LocatedCodec()
    pub_node, local, outside = (Node(n, context=ctx) for n in ("bus_pub", "bus_local",
                                                               "bus_outside"))
    local_got, outside_got, late_got = [], [], []
    assert subscribe_raw(local, data, lambda b: local_got.append(codec.decode(b, "")[1].frame),
                         bus) is None
    assert list(local.subscriptions) == []            # no DDS subscription for the bus
    out = TickOutputs(pub_node, (data, latched), {"/bus_data": codec, "/bus_latched": codec},
                      bus)
    ex = LeanExecutor(context=ctx, bus=bus)
    for n in (local, outside):
        ex.add_node(n)
    try:
        out.publish(TICK, "/bus_data", Located("t1", np.zeros(3)))
        out.publish(TICK, "/bus_latched", Located("kept", np.zeros(3)))
        assert out.pub["/bus_data"].get_subscription_count() == 0
        ex.spin_once(timeout_sec=0.0)
        assert local_got == ["t1"]
        # An outside listener: the next messages go on DDS too.
        outside.create_subscription(PointStamped, "/bus_data",
                                    lambda m: outside_got.append(m.header.frame_id), QOS)
        assert spin_until(ex, lambda: out.pub["/bus_data"].get_subscription_count() == 1)
        out.publish(2 * TICK, "/bus_data", Located("t2", np.zeros(3)))
        assert spin_until(ex, lambda: outside_got == ["t2"])
        assert local_got == ["t1", "t2"]
        # The latched topic went on DDS with no subscriber at all: a late joiner gets it.
        outside.create_subscription(PointStamped, "/bus_latched",
                                    lambda m: late_got.append(m.header.frame_id), LATCHED)
        assert spin_until(ex, lambda: late_got == ["kept"])
    finally:
        ex.shutdown()
        for n in (pub_node, local, outside):
            n.destroy_node()


def test_outputs_only_outside_readers_take_wait_on_the_bus_until_it_would_wait(ctx):
    """The urgent topic (a graph node elsewhere takes it) goes on DDS at once; the other one
    is held by the bus and sent, in order, when the executor would wait."""
    bus = LocalBus({"/bus_urgent", "/bus_outside", "/bus_kept"}, urgent={"/bus_urgent"})
    urgent, outside, kept = (type("Topic", (), {"name": f"/bus_{n}", "relative": f"bus_{n}",
                                                "type": PointStamped, "qos": qos})
                             for n, qos in (("urgent", QOS), ("outside", QOS), ("kept", LATCHED)))
    codec = LocatedCodec()
    pub_node, reader = Node("held_pub", context=ctx), Node("held_reader", context=ctx)
    got = []
    for t in (urgent, outside):
        reader.create_subscription(PointStamped, t.name,
                                   lambda m, n=t.name: got.append((n, m.header.frame_id)), QOS)
    out = TickOutputs(pub_node, (urgent, outside), {urgent.name: codec, outside.name: codec}, bus)
    ex = LeanExecutor(context=ctx, bus=bus)
    ex.add_node(reader)
    try:
        assert spin_until(ex, lambda: all(p.get_subscription_count() == 1
                                          for p in out.pub.values()))
        out.publish(TICK, outside.name, Located("o1", np.zeros(3)))
        out.publish(TICK, urgent.name, Located("u1", np.zeros(3)))
        out.publish(TICK, outside.name, Located("o2", np.zeros(3)))
        assert [pub for pub, _ in bus.held] == [out.pub[outside.name]] * 2   # urgent: sent
        ex.spin_once(timeout_sec=0.0)                       # flushed before the wait
        assert not bus.held
        assert spin_until(ex, lambda: len(got) == 3)
        assert [f for n, f in got if n == outside.name] == ["o1", "o2"]
        # A transient-local topic off the lockstep's path: held too, and sent even with no
        # subscriber (kept for a late joiner).
        latched = TickOutputs(pub_node, (kept,), {kept.name: codec}, bus)
        latched.publish(TICK, kept.name, Located("k1", np.zeros(3)))
        assert [pub for pub, _ in bus.held] == [latched.pub[kept.name]]
        ex.spin_once(timeout_sec=0.0)
        reader.create_subscription(PointStamped, kept.name,
                                   lambda m: got.append((kept.name, m.header.frame_id)),
                                   LATCHED)
        assert spin_until(ex, lambda: (kept.name, "k1") in got)
    finally:
        ex.shutdown()
        for n in (pub_node, reader):
            n.destroy_node()


def test_a_dds_topic_of_a_container_wakes_while_one_of_its_readers_needs_it(ctx):
    bus = LocalBus(())
    node = Node("bus_wakes", context=ctx)
    topic = type("Topic", (), {"name": "/bus_in", "relative": "bus_in", "type": Header, "qos": QOS})
    needs = {"a": False, "b": False}
    try:
        sub = subscribe_raw(node, topic, lambda m: None, bus, wake=lambda: needs["a"])
        assert subscribe_raw(node, topic, lambda m: None, bus, wake=lambda: needs["b"]) is None
        assert not sub.wake_when()
        needs["b"] = True
        assert sub.wake_when()
        needs["b"] = False
        subscribe_raw(node, topic, lambda m: None, bus)       # a reader that always needs it
        assert sub.wake_when()
    finally:
        node.destroy_node()


def test_trigger_is_the_input_that_completes_every_set_and_only_it_wakes():
    t = Trigger()
    t.completed("b", ("a", "b", "slow"))          # one set: nothing learnt yet
    assert t.key is None and t.wakes("a", lambda: False)
    t.completed("b", ("a", "b"))
    assert t.key == "b" and t.wakes("b", lambda: False) and not t.wakes("a", lambda: False)
    assert t.wakes("a", lambda: True)             # the trigger came first: every input wakes
    t.completed("slow", ("a", "b", "slow"))      # not in every set: never the trigger
    assert t.key is None


def test_the_sim_sends_at_once_what_the_flight_computer_takes_and_holds_the_truth():
    from tools.graph import DEPLOYMENTS, GRAPH, lockstep_nodes
    sim, flight = DEPLOYMENTS["sim-flight"]
    assert sim.urgent_topics() == {"/clock", "/sensors/imu", "/sensors/star_tracker",
                                   "/sensors/camera", "/sensors/joint_states",
                                   "/sensors/vscmg", "/sensors/wrist_wrench"}
    assert flight.urgent_topics() == {"/actuators/thrusters", "/actuators/vscmg",
                                      "/actuators/joint_torques", "/control/gripper"}
    # The scene draws the flight software's outputs of the tick before: off the lockstep's
    # path (it waits for the plant's commands, and so for every node but the scene).
    assert lockstep_nodes() == {spec.name for spec in GRAPH} - {"scene"}
    assert not any(t.startswith(("/truth/", "/estimation/")) for t in
                   sim.urgent_topics() | flight.urgent_topics())
    (one,) = DEPLOYMENTS["one"]
    assert one.urgent_topics() == set()


# ----------------------------------------------------------------------- main
def test_main_treats_an_rcl_error_from_a_shut_down_context_as_a_clean_stop():
    """Ctrl-C: rclpy's handler shuts the context down from its own thread; a callback's rcl
    call can then fail (here: a graph query after the shutdown). main() still returns 0."""
    from nodes.process import main

    class Quitter(Node):
        def __init__(self):
            super().__init__("quitter")
            self.destroyed = False
            self.create_timer(0.01, self.tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

        def tick(self):
            rclpy.shutdown()
            self.get_topic_names_and_types()       # RCLError: the context is invalid

        def destroy_node(self):
            self.destroyed = True
            return super().destroy_node()

    made = []
    assert main(lambda: made.append(Quitter()) or made[-1], args=[]) == 0
    assert made[0].destroyed


def test_a_topic_the_bus_does_not_carry_is_a_dds_subscription(ctx):
    bus = LocalBus({"/bus_local"})
    node = Node("bus_mixed", context=ctx)
    local = type("Topic", (), {"name": "/bus_local", "relative": "bus_local", "type": Header, "qos": QOS})
    remote = type("Topic", (), {"name": "/bus_remote", "relative": "bus_remote", "type": Header, "qos": QOS})
    try:
        assert subscribe_raw(node, local, lambda m: None, bus) is None
        assert subscribe_raw(node, remote, lambda m: None, bus) is not None
        assert [s.topic_name for s in node.subscriptions] == ["/bus_remote"]
        assert list(bus.subscribers) == ["/bus_local"]
    finally:
        node.destroy_node()


def test_the_bus_refuses_a_local_topic_that_nobody_publishes_on_it(ctx):
    bus = LocalBus({"/bus_fed", "/bus_unfed"})
    node = Node("bus_check", context=ctx)
    fed = type("Topic", (), {"name": "/bus_fed", "relative": "bus_fed", "type": PointStamped, "qos": QOS})
    unfed = type("Topic", (), {"name": "/bus_unfed", "relative": "bus_unfed", "type": PointStamped, "qos": QOS})
    codecs = {"/bus_fed": LocatedCodec(), "/bus_unfed": LocatedCodec()}
    try:
        for topic in (fed, unfed):
            subscribe_raw(node, topic, lambda m: None, bus)
        TickOutputs(node, (fed,), codecs, bus)
        with pytest.raises(ValueError, match="/bus_unfed subscribed on the bus but not "
                                             "published on it"):
            bus.check()
        TickOutputs(node, (unfed,), codecs, bus)
        bus.check()
    finally:
        node.destroy_node()


# ------------------------------------------------------------- rclpy internals
@pytest.mark.parametrize("installed", ["7.1.5", "7.1.0"])
def test_the_executor_accepts_the_rclpy_series_it_was_written_for(installed):
    check_rclpy_version(installed)


@pytest.mark.parametrize("installed", ["7.2.0", "8.0.1", "4.1.5"])
def test_another_rclpy_is_refused_with_one_line_naming_both_versions(installed):
    with pytest.raises(ImportError) as err:
        check_rclpy_version(installed)
    text = str(err.value)
    assert "\n" not in text and f"rclpy {installed} is installed" in text
    assert f"rclpy {RCLPY_SERIES}.x internals" in text


def test_a_node_process_on_another_rclpy_stops_with_that_one_line():
    import subprocess
    import sys
    code = ("import importlib.metadata as m; real = m.version; "
            "m.version = lambda n: '8.0.0' if n == 'rclpy' else real(n); import nodes.executor")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 1
    assert proc.stderr.splitlines() == [
        f"freeflyer: nodes/executor.py uses rclpy {RCLPY_SERIES}.x internals, but rclpy 8.0.0 is "
        f"installed: install rclpy {RCLPY_SERIES}.x (see constraints.txt) or port "
        "nodes/executor.py"]
