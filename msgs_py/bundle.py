"""A container's bundles: many tick messages in one DDS message, to the launch's recorder (the
record bundle) or to the other container (the tick bundle).

A container (``tools/container.py``) publishes most of its nodes' tick
messages for the recorder alone: the truth topics, the estimates, the
observer's outputs. One DDS message per topic and tick costs the publisher
20-30 µs and the recorder a take each; so the container gathers them
between two waits of its spin loop and sends them as one message on
``_record/<container>`` (:func:`relative`), which the launch's recorder
unpacks into the topics' own channels (``nodes/transport.py`` sends,
``nodes/recorder.py`` takes). The topics stay on DDS as topics for every
other reader: a topic is published on its own whenever a subscriber of it
is matched (the other container, ``freeflyer echo``, a live view).

Which topics (:func:`bundled`): the catalog's topics of a rate, but not
:data:`GATE`, the recorder's signal to the plant that it is ready (its
subscription of it, nodes/plant.py). A topic published on change
(``/control/mode``) goes on its own: it is transient local, for a reader that
comes after its one message, and the bundle is not.

The two containers of ``sim-flight`` send each other, the same way, the
topics the other takes: each its *tick bundle* on ``_tick/<container>``
(:func:`tick_relative`; entries numbered 0 and stamped 0, which the taker does
not read), from which the other hands each message to its readers as if it
had come alone (``LocalBus.tick_on``).

The topics are hidden (a leading underscore: ``ros2 topic list`` and the
recorder's discovery skip them). Their type is ``std_msgs/UInt8MultiArray``
with no layout; its data is the entries, each

    uint16 topic (index in the catalog, :data:`NAMES`), uint32 sequence number (the topic's
    publication count, from 1, as DDS numbers a publisher's messages), int64 publish time
    [ns since the epoch, wall clock, when the node published it], uint32 length, the
    message's CDR bytes (encapsulation header included) padded with zeros to a multiple of
    4 bytes, as DDS delivers them

little-endian, unaligned.
"""
from __future__ import annotations

from struct import Struct, error as StructError
from typing import Iterator

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt8MultiArray

from msgs_py import topics as T

TYPE = UInt8MultiArray
#: The writer's history is what a recorder that falls behind can still take: the tick topics
#: keep 100 ticks (msgs_py.topics.DATA_QOS), and a container sends a bundle per wait of its
#: loop (about one a tick) or, holding nothing (the whole graph), one per node and tick
#: (eight): 1000 bundles keep 0.5 s or more.
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: The topic the launch's recorder subscribes to last, once the expected publishers have
#: matched; the plant waits for that subscription (nodes/plant.py). Never bundled.
GATE = T.TRUTH_CONTACT
#: Catalog names by their index in a bundle.
NAMES: tuple[str, ...] = tuple(T.CATALOG)
INDEX: dict[str, int] = {name: i for i, name in enumerate(NAMES)}

ENTRY = Struct("<HIqI")
#: The CDR of a UInt8MultiArray with an empty layout, up to its data: the encapsulation
#: header (little-endian CDR), layout.dim's length 0, layout.data_offset 0, data's length.
_HEAD = Struct("<4sIII")
_ENCAPSULATION = b"\x00\x01\x00\x00"
_ZEROS = (b"", b"\x00", b"\x00\x00", b"\x00\x00\x00")


def relative(container: str) -> str:
    """The bundle topic of container ``container``, relative (resolved in the nodes'
    namespace, as the catalog's topics)."""
    return f"_record/{container}"


def tick_relative(container: str) -> str:
    """The tick bundle topic of container ``container`` (what it sends the other container
    of its deployment, nodes/transport.py: LocalBus.tick_on), relative."""
    return f"_tick/{container}"


def bundled(topic: T.Topic) -> bool:
    """Does a container send ``topic``'s messages to the recorder in its bundle?"""
    return topic.rate_hz is not None and topic is not GATE


def entry(name: str, sequence: int, published_ns: int, data: bytes) -> tuple[bytes, ...]:
    """One entry's parts: its header, the message's bytes, and the zeros that pad them to a
    multiple of 4 bytes, as DDS delivers a message (so a bag holds the same bytes either way)."""
    pad = -len(data) % 4
    header = ENTRY.pack(INDEX[name], sequence, published_ns, len(data) + pad)
    return (header, data, _ZEROS[pad]) if pad else (header, data)


def pack(parts: list[bytes]) -> bytes:
    """The serialized bundle of ``parts``: the entries' parts (:func:`entry`) in order."""
    body = b"".join(parts)
    return _HEAD.pack(_ENCAPSULATION, 0, 0, len(body)) + body


def unpack(data: bytes) -> Iterator[tuple[int, int, int, memoryview]]:
    """(catalog index, sequence number, publish time [ns], CDR bytes) of each entry of a
    serialized bundle (as DDS delivers it: padded to 4 bytes); ValueError if it is not one
    (cut, or a length beyond its end)."""
    try:
        encapsulation, dims, _, length = _HEAD.unpack_from(data, 0)
    except StructError:
        raise ValueError(f"bundle of {len(data)} bytes: shorter than its header") from None
    end = _HEAD.size + length
    if encapsulation != _ENCAPSULATION or dims != 0 or not end <= len(data) < end + 4:
        raise ValueError(f"not a bundle (encapsulation {encapsulation.hex()}, "
                         f"{dims} layout dimensions, data {length} of {len(data)} bytes)")
    view, at = memoryview(data), _HEAD.size
    while at < end:
        if at + ENTRY.size > end:
            raise ValueError(f"bundle cut at byte {at} of {end}: an entry's header")
        index, sequence, published, size = ENTRY.unpack_from(data, at)
        at += ENTRY.size
        if at + size > end or index >= len(NAMES):
            raise ValueError(f"bundle entry at byte {at - ENTRY.size}: topic index {index} "
                             f"(of {len(NAMES)}), {size} bytes (of {end - at} left)")
        yield index, sequence, published, view[at:at + size]
        at += size
