"""Bags: rosbag2-compatible MCAP files, read by the ``mcap`` library, written with its
records around a hot path of our own (:mod:`msgs_py.bag.writer` says why).

No rclpy at import (``freeflyer info`` and ``recover`` stay fast);
:func:`iter_messages` imports ``rclpy.serialization`` when it is first used.

What a bag holds (as rosbag2's MCAP storage plugin writes it, Jazzy)
--------------------------------------------------------------------
* Profile ``ros2``. One Schema per type: name ``pkg/msg/Type``, encoding
  ``ros2msg``, data = rosbag2's definition text with its dependencies
  (:mod:`msgs_py.bag.schema`).
* One Channel per topic: message encoding ``cdr``; metadata
  ``offered_qos_profiles`` (the publishers' QoS, YAML as rosbag2 version 9
  serializes it) and ``topic_type_hash`` (``RIHS01_...``).
* Messages: log time and publish time as given by the caller (the recorder:
  simulation time and the DDS source timestamp), sequence = the publication
  sequence number.
* Chunks: zstd (level 1) or lz4 compressed or not, with their CRC, each
  followed by its Message Index records, closed by size or by age
  (:mod:`msgs_py.bag.writer`: a killed writer loses at most the open chunk).
  Schema and Channel records are in the data section before the first chunk
  that uses them.
* At :meth:`BagWriter.close`: the ``rosbag2`` Metadata record
  (``serialized_metadata``: rosbag2 BagMetadata YAML, version 9), Data End,
  the summary (Schemas, Channels, Statistics, Chunk Indexes, Metadata Index,
  Summary Offsets) and the footer with the summary CRC. A rosbag2 directory
  also gets its ``metadata.yaml``.

Layout: a path ending in ``.mcap`` is one file; any other path ``P`` is a
rosbag2 directory ``P/`` holding ``P/<basename>_0.mcap`` (and ``_1.mcap`` ...
when split by size or duration, as ``ros2 bag record`` splits) and
``P/metadata.yaml``; the readers read a split bag as one.

Reading (:mod:`msgs_py.bag.reader`): :func:`read_info`, :func:`iter_raw`
(serialized messages), :func:`iter_messages` (deserialized ROS messages with
their log times), :func:`read_topics`. A namespaced run's bag
(``freeflyer launch --namespace /robot2``) holds its topics under their
resolved names (``/robot2/clock``); :func:`bag_namespace` finds the namespace
and the readers, given it, read the catalog's names there. All read what is readable: a truncated
file (recorder killed) is read up to its last complete chunk and the problem
is reported, never raised; a path that is not a bag raises :class:`BagError`
with a one-line message.
"""
from msgs_py.bag.layout import BagError, BagLayout, BagWriteError, bag_files, layout_for_writing
from msgs_py.bag.reader import (BagInfo, BagMessage, Deserializer, McapFile, RawMessage,
                                TopicInfo, bag_namespace, iter_messages, iter_raw, read_info,
                                read_topics)
from msgs_py.bag.rosbag2 import INFINITE_NS, parse_qos_profiles, qos_dict
from msgs_py.bag.schema import MessageDefinition, interface_file, message_definition, type_hash
from msgs_py.bag.writer import (DEFAULT_CHUNK_PERIOD, DEFAULT_CHUNK_SIZE, LIBRARY, BagWriter,
                                WriteSummary)

__all__ = ["BagError", "BagInfo", "BagLayout", "BagMessage", "BagWriteError", "BagWriter",
           "DEFAULT_CHUNK_PERIOD", "DEFAULT_CHUNK_SIZE", "Deserializer", "INFINITE_NS", "LIBRARY",
           "McapFile", "MessageDefinition", "RawMessage", "TopicInfo", "WriteSummary", "bag_files",
           "bag_namespace", "interface_file", "iter_messages", "iter_raw", "layout_for_writing",
           "message_definition", "parse_qos_profiles", "qos_dict", "read_info", "read_topics",
           "type_hash"]
