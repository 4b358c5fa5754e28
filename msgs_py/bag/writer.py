"""The bag writer: rosbag2's MCAP layout, a hot path of our own around the library's records.

The mcap library's ``Writer`` builds a ``Message`` dataclass and encodes each
record through ``BytesIO``: several times our cost per message
(``bench/recorder.py`` times both), and a recorder on it drops messages of a
fast lockstep run. So messages go into the open chunk here: one ``struct`` pack
and one append per message, a Message Index as an array of (log time, offset)
pairs. Every other record (header, schemas, channels, chunk, chunk indexes,
metadata, statistics, summary offsets, footer) is encoded by the library's
record classes.

* A chunk is closed when it holds ``chunk_size`` bytes of Message records or
  when its first message is ``chunk_period`` wall seconds old
  (:meth:`BagWriter.flush_if_due`): the chunk and its Message Index records
  are written in one piece and flushed to the OS, so a writer killed with
  SIGKILL loses at most the open chunk.
* Schema and Channel records go to the data section (flushed) when a topic is
  added, so even a killed bag with no complete chunk names its topics.
* Files are written unbuffered, every record whole or not at all: a write the
  OS refuses (ENOSPC, EIO, EFBIG) cuts the file back to its last whole record.
* A rosbag2 directory can be split into several files (:class:`BagWriter`).
"""
from __future__ import annotations

import os
import struct
import sys
import time
import zlib
from array import array
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC as MAGIC

from msgs_py.bag.layout import BagWriteError, layout_for_writing, prepare
from msgs_py.bag.rosbag2 import (PROFILE, bag_metadata, file_info, qos_dict, qos_profiles_yaml,
                                 to_yaml, write_metadata_yaml)
from msgs_py.bag.schema import MessageDefinition, message_definition
from msgs_py.bag.schema import type_hash as installed_type_hash

LIBRARY = "freeflyer-recorder"
DEFAULT_CHUNK_SIZE = 1 << 20      # [bytes] uncompressed (rosbag2's mcap default is 768 KiB)
DEFAULT_CHUNK_PERIOD = 1.0        # [s wall] oldest message of an open chunk
ZSTD_LEVEL = 1                    # mcap's CompressionLevel::Default (C++)
COMPRESSIONS = ("zstd", "lz4", "none")

_MESSAGE = struct.Struct("<BQHIQQ")   # Message record: opcode, length, channel, sequence, times
_OP_MESSAGE = int(Opcode.MESSAGE)
_INDEX_HEAD = struct.Struct("<BQHI")  # Message Index record: opcode, length, channel, bytes
_NEVER = 1 << 64                      # a log time [ns] and a size [bytes] beyond any


@dataclass
class _Topic:
    channel_id: int
    topic: str
    type_name: str
    serialization: str
    offered_qos: list[dict]
    type_hash: str
    count: int = 0


@dataclass
class WriteSummary:
    path: Path
    message_count: int
    topic_counts: dict[str, int]
    chunk_count: int
    start_ns: int
    end_ns: int
    bytes: int
    files: list[Path]
    error: str | None = None     # the first failed write (then messages_lost says how much)
    messages_lost: int = 0       # taken but not written (the chunk of a failed write)
    complete: bool = True        # every file has its summary (and a directory its metadata.yaml)


def _records(*records) -> bytes:
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


def _compressor(compression: str):
    if compression == "zstd":
        import zstandard
        return zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.compress
    return bytes


class BagWriter:
    """Writes a rosbag2-compatible MCAP bag (``.mcap`` file or rosbag2 directory).

    ``write()`` is the hot path: it appends one Message record to the open
    chunk (no decoding, no per-message allocation beyond the record bytes).

    Splitting, as ``ros2 bag record --max-bag-size / --max-bag-duration`` does
    (rosbag2's SequentialWriter): before a message is written, the file is
    closed (with its summary and the rosbag2 Metadata record of the bag so far)
    and the next one, ``<name>_<n+1>.mcap`` with every Schema and Channel again,
    opened once the file holds ``max_bag_size`` bytes (and a chunk at least: a
    file ends at most a chunk beyond) or the message's log time is more than
    ``max_bag_duration`` seconds after the file's first. ``metadata.yaml`` lists
    the files at :meth:`close`.

    A failed write (disk full, I/O error) raises :class:`BagWriteError`; the
    file is cut back to its last whole record (readable, recoverable) and the
    messages of the chunk that failed are counted in ``messages_lost``.
    :meth:`close` then still tries the summary and ``metadata.yaml``: written
    if space allows.
    """

    def __init__(self, path: str | Path, compression: str = "zstd",
                 chunk_size: int = DEFAULT_CHUNK_SIZE, chunk_period: float = DEFAULT_CHUNK_PERIOD,
                 overwrite: bool = False, library: str = LIBRARY,
                 custom_data: dict[str, str] | None = None, max_bag_size: int = 0,
                 max_bag_duration: float = 0.0):
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be zstd, lz4 or none, got {compression!r}")
        if chunk_size < 1024:
            raise ValueError(f"chunk_size must be >= 1024 bytes, got {chunk_size}")
        if max_bag_size < 0 or max_bag_duration < 0:
            raise ValueError(f"max_bag_size and max_bag_duration must be >= 0 (0: no split), "
                             f"got {max_bag_size} B, {max_bag_duration} s")
        self.layout = layout_for_writing(path)
        if (max_bag_size or max_bag_duration) and not self.layout.is_directory:
            raise ValueError(f"{path}: splitting needs a rosbag2 directory (a path without "
                             f".mcap)")
        prepare(self.layout, overwrite)
        self.compression = "" if compression == "none" else compression
        self._compress = _compressor(compression)
        self.chunk_size = int(chunk_size)
        self.chunk_period = float(chunk_period)
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = round(max_bag_duration * 1e9)
        self.custom_data = dict(custom_data or {})
        self.library = library
        self._schemas: dict[str, Schema] = {}            # by type name
        self._channels: list[Channel] = []
        self.topics: dict[int, _Topic] = {}
        self._by_name: dict[str, _Topic] = {}
        self.message_count = 0                           # in closed chunks
        self.start_ns: int | None = None
        self.end_ns = 0
        self._files: list[dict] = []                     # rosbag2 file_info of closed files
        self._done_chunks = self._done_bytes = 0         # of the closed files
        self.error: BagWriteError | None = None
        self.messages_lost = 0
        self.closed = False
        self._open_file(0)

    # ----------------------------------------------------------------- files
    def _open_file(self, index: int) -> None:
        """Open the ``index``-th file: magic, header, every Schema and Channel so far."""
        self.path = self.layout.file(index)
        self._file = open(self.path, "wb", buffering=0)
        self._file_open = True
        self._pos = 0
        self._chunk_indexes: list[ChunkIndex] = []
        self._file_counts: dict[int, int] = {}           # channel -> messages in closed chunks
        self._file_start: int | None = None
        self._file_end = 0
        self._split_pos = _NEVER       # max_bag_size once the file holds a chunk
        self._split_time = _NEVER      # set at the file's first message (max_bag_duration)
        self._new_chunk()
        self._emit(MAGIC + _records(Header(profile=PROFILE, library=self.library),
                                    *self._schemas.values(), *self._channels))

    def _emit(self, data: bytes) -> None:
        """Append to the file, handed to the OS at once (unbuffered); BagWriteError if the
        OS refuses, the file then cut back to its last whole record."""
        view, done = memoryview(data), 0
        try:
            while done < len(view):
                done += self._file.write(view[done:])
        except OSError as exc:
            self.error = self.error or BagWriteError(self.path, exc)
            try:                                  # (a partial write moved the offset)
                os.ftruncate(self._file.fileno(), self._pos)
                self._file.seek(self._pos)
            except OSError:
                pass
            raise BagWriteError(self.path, exc) from None
        self._pos += len(data)

    def _new_chunk(self) -> None:
        self._buf = bytearray()
        self._index: dict[int, array] = {}      # channel -> log time, offset, log time ...
        self._chunk_start = self._chunk_end = 0
        self._chunk_opened = 0.0

    def split(self) -> None:
        """Close this file (its open chunk, summary) and go on in the next one."""
        self.flush()
        index = len(self._files)
        self._finish_file()
        self._open_file(index + 1)

    # ---------------------------------------------------------------- topics
    def add_topic(self, topic: str, type_name: str, offered_qos: Sequence = (),
                  type_hash: str | None = None, serialization: str = "cdr",
                  definition: MessageDefinition | None = None) -> int:
        """Declare a topic (Schema once per type, one Channel); returns its channel id.

        ``offered_qos``: the publishers' QoS profiles (rclpy ``QoSProfile`` or
        :func:`qos_dict` dicts); ``type_hash``: ``RIHS01_...`` as the publishers
        report it (None: the installed type description's). BagError if the
        type's definition is not installed.
        """
        if topic in self._by_name:
            return self._by_name[topic].channel_id
        if type_hash is None:
            type_hash = installed_type_hash(type_name)
        new = []
        schema = self._schemas.get(type_name)
        if schema is None:
            d = definition or message_definition(type_name)
            schema = Schema(id=len(self._schemas) + 1, name=type_name, encoding=d.encoding,
                            data=d.text.encode())
            self._schemas[type_name] = schema
            new.append(schema)
        qos = [qos_dict(p) for p in offered_qos]
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=serialization,
                          schema_id=schema.id, metadata={
                              "offered_qos_profiles": qos_profiles_yaml(qos),
                              "topic_type_hash": type_hash})
        self._channels.append(channel)
        new.append(channel)
        t = _Topic(channel.id, topic, type_name, serialization, qos, type_hash)
        self.topics[channel.id] = t
        self._by_name[topic] = t
        self._emit(_records(*new))
        return channel.id

    # -------------------------------------------------------------- messages
    def write(self, channel_id: int, log_time: int, data, publish_time: int = 0,
              sequence: int = 0) -> None:
        """Append one serialized message (``data``: CDR bytes) to the open chunk."""
        if log_time > self._split_time or self._pos >= self._split_pos:
            self.split()
        buf = self._buf
        offset = len(buf)
        if offset == 0:
            self._chunk_start = self._chunk_end = log_time
            self._chunk_opened = time.monotonic()
            if self._file_start is None and self.max_bag_duration_ns:
                self._split_time = log_time + self.max_bag_duration_ns
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        buf += _MESSAGE.pack(_OP_MESSAGE, 22 + len(data), channel_id,
                             sequence & 0xFFFFFFFF, log_time, publish_time)
        buf += data
        idx = self._index.get(channel_id)
        if idx is None:
            idx = self._index[channel_id] = array("Q")
        idx.append(log_time)
        idx.append(offset)
        if len(buf) >= self.chunk_size:
            self._finish_chunk()

    def flush_if_due(self, now: float | None = None) -> bool:
        """Close the open chunk if its first message is ``chunk_period`` s old."""
        if self._buf and ((now if now is not None else time.monotonic())
                          - self._chunk_opened >= self.chunk_period):
            self._finish_chunk()
            return True
        return False

    def flush(self) -> None:
        """Close the open chunk now (if it holds anything)."""
        if self._buf:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        """The Chunk record and its Message Index records, in one write; the counts once
        it is written (a failed write: its messages counted lost)."""
        raw = bytes(self._buf)
        data = self._compress(raw)
        chunk_offset = self._pos
        chunk = _records(Chunk(compression=self.compression, data=data,
                               message_start_time=self._chunk_start,
                               message_end_time=self._chunk_end,
                               uncompressed_crc=zlib.crc32(raw), uncompressed_size=len(raw)))
        parts, offsets, counts, pos = [chunk], {}, {}, chunk_offset + len(chunk)
        for ch in sorted(self._index):
            entries = _sorted_index(self._index[ch])
            counts[ch] = len(entries) // 2
            if sys.byteorder != "little":
                entries.byteswap()
            body = entries.tobytes()
            parts.append(_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + len(body), ch, len(body)))
            parts.append(body)
            offsets[ch] = pos
            pos += _INDEX_HEAD.size + len(body)
        start, end = self._chunk_start, self._chunk_end
        self._new_chunk()
        try:
            self._emit(b"".join(parts))
        except BagWriteError:
            self.messages_lost += sum(counts.values())
            raise
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end,
            chunk_start_offset=chunk_offset, chunk_length=len(chunk),
            message_index_offsets=offsets, message_index_length=pos - chunk_offset - len(chunk),
            compression=self.compression, compressed_size=len(data), uncompressed_size=len(raw)))
        for ch, n in counts.items():
            self.topics[ch].count += n
            self._file_counts[ch] = self._file_counts.get(ch, 0) + n
        self.message_count += sum(counts.values())
        self._split_pos = self.max_bag_size or _NEVER
        self._file_start = start if self._file_start is None else min(self._file_start, start)
        self._file_end = max(self._file_end, end)
        self.start_ns = start if self.start_ns is None else min(self.start_ns, start)
        self.end_ns = max(self.end_ns, end)

    @property
    def chunk_count(self) -> int:
        """Chunks written so far (the open one not counted)."""
        return self._done_chunks + (len(self._chunk_indexes) if self._file_open else 0)

    @property
    def bytes_written(self) -> int:
        return self._done_bytes + (self._pos if self._file_open else 0)

    @property
    def files(self) -> list[Path]:
        """The bag's files so far, the open one last."""
        return [self.layout.file(i) for i in range(len(self._files) + 1)]

    # ----------------------------------------------------------------- close
    def _file_info(self) -> dict:
        """rosbag2's entry of the open file in BagMetadata ``files``."""
        return file_info(self.path.name, sum(self._file_counts.values()),
                         self._file_start or 0, self._file_end)

    def rosbag2_metadata(self) -> dict:
        """rosbag2 BagMetadata (version 9) of what has been written."""
        topics = [{"name": t.topic, "type": t.type_name, "serialization_format": t.serialization,
                   "offered_qos_profiles": t.offered_qos, "type_description_hash": t.type_hash,
                   "message_count": t.count} for t in self.topics.values()]
        files = self._files + ([self._file_info()] if self._file_open else [])
        return bag_metadata(files, topics, self.message_count, self.start_ns or 0, self.end_ns,
                            self.custom_data)

    def _finish_file(self) -> None:
        """The open file's rosbag2 Metadata record, Data End, summary and footer; closed."""
        try:
            meta = self.rosbag2_metadata()
            metadata = _records(Metadata(name="rosbag2",
                                         metadata={"serialized_metadata": to_yaml(meta)}))
            metadata_index = MetadataIndex(offset=self._pos, length=len(metadata), name="rosbag2")
            self._emit(metadata + _records(DataEnd(data_section_crc=0)))
            self._emit(self._summary_section(metadata_index))
        finally:
            self._file.close()
            self._files.append(self._file_info())
            self._file_open = False
            self._done_chunks += len(self._chunk_indexes)
            self._done_bytes += self._pos

    def close(self) -> WriteSummary:
        """Finalize: last chunk, the rosbag2 Metadata record, summary, footer and, for
        a rosbag2 directory, ``metadata.yaml``. After a failed write, what space allows
        (``complete`` says whether it all was)."""
        if self.closed:
            return self._summary
        complete = True
        try:
            self.flush()
        except BagWriteError:
            pass
        try:
            if self._file_open:
                self._finish_file()
        except BagWriteError:
            complete = False
        if self.layout.metadata_yaml is not None:
            try:
                write_metadata_yaml(self.layout.metadata_yaml, self.rosbag2_metadata())
            except OSError:
                complete = False
        self.closed = True
        self._summary = WriteSummary(
            self.layout.root, self.message_count,
            {t.topic: t.count for t in self.topics.values()}, self.chunk_count,
            self.start_ns or 0, self.end_ns, self._done_bytes,
            [self.layout.file(i) for i in range(len(self._files))],
            str(self.error) if self.error else None, self.messages_lost, complete)
        return self._summary
    def _summary_section(self, metadata_index: MetadataIndex) -> bytes:
        """Summary groups, their Summary Offsets, the footer with the summary CRC, magic."""
        counts = {t.channel_id: self._file_counts.get(t.channel_id, 0)
                  for t in self.topics.values()}
        stats = Statistics(
            message_count=sum(counts.values()), schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0, metadata_count=1,
            chunk_count=len(self._chunk_indexes), message_start_time=self._file_start or 0,
            message_end_time=self._file_end, channel_message_counts=counts)
        groups = [(Opcode.SCHEMA, list(self._schemas.values())),
                  (Opcode.CHANNEL, self._channels), (Opcode.STATISTICS, [stats]),
                  (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.METADATA_INDEX, [metadata_index])]
        start, summary, offsets = self._pos, b"", []
        for opcode, records in groups:
            if records:
                group = _records(*records)
                offsets.append(SummaryOffset(group_opcode=opcode,
                                             group_start=start + len(summary),
                                             group_length=len(group)))
                summary += group
        offsets_start = start + len(summary)
        summary += _records(*offsets)
        footer = _records(Footer(summary_start=start, summary_offset_start=offsets_start,
                                 summary_crc=0))[:-4]      # the CRC covers the footer up to it
        crc = zlib.crc32(footer, zlib.crc32(summary))
        return summary + footer + struct.pack("<I", crc) + MAGIC

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _sorted_index(idx: array) -> array:
    """A Message Index's (log time, offset) pairs by log time, as the specification wants
    (a topic's messages may come out of stamp order, e.g. a transient-local copy)."""
    times = idx[0::2]
    if all(times[i] <= times[i + 1] for i in range(len(times) - 1)):
        return array("Q", idx)
    pairs = sorted(zip(times, idx[1::2]))
    return array("Q", [v for pair in pairs for v in pair])
