"""Reading bags on the mcap library, complete or cut short.

* A complete file (footer and magic at its end, a summary whose CRC holds, with
  Chunk Indexes) is read by the library's seeking reader (``make_reader``,
  ``get_summary``, ``iter_messages``, ``iter_metadata``): only the chunks of
  the topics asked for are read.
* Any other file (a recorder killed mid-run, a file cut or damaged) is read
  from its start by the library's ``StreamReader``, up to the first record
  that does not parse or a chunk whose CRC fails; :attr:`McapFile.problem`
  says what is missing in one line. Log-time order then comes from
  :func:`_in_log_time_order`: a first pass reads the chunks' start times
  (no decompression), the second releases a message once no chunk still to
  be read can hold an earlier one.

Every reader here answers a path that is not a bag with :class:`BagError`
(one line) and reads what a damaged bag still holds; it raises nothing else.
"""
from __future__ import annotations

import heapq
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import MCAP0_MAGIC as MAGIC

from msgs_py import names
from msgs_py.bag.layout import BagError, bag_files
from msgs_py.bag.rosbag2 import parse_qos_profiles, parse_ros_distro

_RECORD_HEAD = struct.Struct("<BQ")      # opcode, length
_OP_HEADER, _OP_FOOTER = 0x01, 0x02
_FOOTER_LEN = 9 + 20                     # footer record: head, two offsets, CRC


@dataclass
class FileStats:
    """Message counts of one file (from its Statistics record, else counted)."""
    channel_counts: dict[int, int]
    start_ns: int | None
    end_ns: int | None
    chunk_count: int
    compressions: set[str]


class McapFile:
    """One MCAP file: its summary if complete, else what its data section holds.

    ``problem`` is None for a complete file, else one line saying what is
    missing (truncation, CRC ...); everything before it stays readable.
    ``schemas`` and ``channels`` are the summary's, or those met so far.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self._f = open(self.path, "rb")
        except OSError as exc:
            raise BagError(f"{self.path}: {(exc.strerror or str(exc)).lower()}") from None
        self.size = self.path.stat().st_size
        if self._f.read(len(MAGIC)) != MAGIC:
            self._f.close()
            raise BagError(f"{self.path}: not an MCAP file (no MCAP magic at its start)")
        self.profile = self.library = ""
        self.problem: str | None = None
        self.summary = None                  # the library's Summary of a complete file
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.orphans = 0                     # messages whose Channel record was never found
        self._chunks_seen: list[str] = []    # compression of each chunk met while streaming
        self._metadata: dict[str, dict[str, str]] | None = None
        self._footer_ok = False
        self._readable = self._read_header()
        if self._readable:
            self._read_summary()

    def close(self) -> None:
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------ structure
    def _read_header(self) -> bool:
        head = self._f.read(_RECORD_HEAD.size)
        op, length = _RECORD_HEAD.unpack(head) if len(head) == _RECORD_HEAD.size else (1, 1 << 63)
        if op != _OP_HEADER:
            self.problem = "not a valid MCAP file: no header record after the magic"
            return False
        if len(MAGIC) + _RECORD_HEAD.size + length > self.size:
            self.problem = "truncated MCAP file: cut inside its header record"
            return False
        self._f.seek(len(MAGIC))
        try:
            header = next(StreamReader(self._f, skip_magic=True).records)
            self.profile, self.library = header.profile, header.library
        except Exception:
            self.problem = "not a valid MCAP file: malformed header record"
            return False
        return True

    def _read_summary(self) -> None:
        """The library's summary, if the footer is whole and the summary CRC holds."""
        f, size = self._f, self.size
        if size < 2 * len(MAGIC) + _FOOTER_LEN:
            return
        f.seek(size - len(MAGIC))
        if f.read(len(MAGIC)) != MAGIC:
            return
        foot = size - len(MAGIC) - _FOOTER_LEN
        f.seek(foot)
        op, length = _RECORD_HEAD.unpack(f.read(_RECORD_HEAD.size))
        if op != _OP_FOOTER or length != _FOOTER_LEN - _RECORD_HEAD.size:
            return
        f.seek(foot)
        footer = next(StreamReader(f, skip_magic=True).records)
        self._footer_ok = True
        if footer.summary_start == 0:          # valid footer, no summary section
            return
        if not 0 < footer.summary_start <= foot:
            self.problem = "corrupt footer (summary ignored)"
            return
        f.seek(footer.summary_start)
        crc = zlib.crc32(f.read(size - len(MAGIC) - 4 - footer.summary_start))
        if footer.summary_crc and crc != footer.summary_crc:
            self.problem = "summary CRC mismatch (summary ignored)"
            return
        f.seek(0)
        try:
            summary = make_reader(f, validate_crcs=True).get_summary()
        except Exception as exc:
            self.problem = f"corrupt summary section ({exc}; ignored)"
            return
        if summary is not None and summary.chunk_indexes:
            self.summary = summary
            self.schemas, self.channels = dict(summary.schemas), dict(summary.channels)

    # ------------------------------------------------------------- messages
    def messages(self, topics: Iterable[str] | None = None, log_time_order: bool = True
                 ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """(schema, channel, message), as the library gives them, of ``topics`` (default:
        all), in log-time order (ties in file order) or in file order; stops at the first
        damaged chunk (``problem`` says so)."""
        wanted = set(topics) if topics is not None else None
        if self.summary is None:
            messages = self._stream_messages(wanted)
            if log_time_order:
                messages = _in_log_time_order(messages, self._chunk_starts())
            yield from (item[1:] for item in messages)
            return
        self._f.seek(0)
        reader = make_reader(self._f, validate_crcs=True)
        try:
            yield from reader.iter_messages(wanted, log_time_order=log_time_order)
        except Exception as exc:
            self.problem = self.problem or f"damaged chunk ({exc}); read up to there"

    def _data(self, decompress: bool) -> Iterator[tuple[int, object]]:
        """(chunk number, record) of the data section read from its start, each chunk's
        records in turn (``decompress``) or the chunk itself; up to the first problem."""
        f, start = self._f, len(MAGIC)
        f.seek(0)
        records = StreamReader(f, emit_chunks=True, record_size_limit=self.size).records
        chunk = -1
        while self._readable:
            try:
                record = next(records)
                inner = [record]
                if isinstance(record, (Chunk, Message)):
                    chunk += 1
                    if isinstance(record, Chunk) and decompress:
                        inner = breakup_chunk(record, validate_crc=True)
                        self._chunks_seen.append(record.compression)
            except StopIteration:
                return
            except Exception as exc:
                self._stream_problem(start, exc)
                return
            if isinstance(record, (DataEnd, Footer)):
                if not self._footer_ok and self.problem is None:
                    self.problem = ("truncated MCAP file: cut after its data section (every "
                                    "message is there; no summary or footer)")
                return
            for r in inner:
                yield chunk, r
            start = f.tell()

    def _stream_problem(self, start: int, exc: Exception) -> None:
        if self.problem is not None:
            return
        if start >= self.size:
            self.problem = (f"truncated MCAP file: no summary or footer (the data ends at "
                            f"byte {start} of {self.size})")
        elif isinstance(exc, EndOfFile) or self._f.tell() >= self.size:
            self.problem = (f"truncated MCAP file: cut inside a record at byte {start} of "
                            f"{self.size}, no summary")
        else:
            self.problem = f"damaged record at byte {start} ({exc}); read up to there"

    def _stream_messages(self, wanted: set[str] | None
                         ) -> Iterator[tuple[int, Schema | None, Channel, Message]]:
        """(chunk number, schema, channel, message) in file order, registering the
        Schema, Channel and Metadata records met on the way."""
        metadata: dict[str, dict[str, str]] = {}
        for chunk, r in self._data(decompress=True):
            if isinstance(r, Message):
                channel = self.channels.get(r.channel_id)
                if channel is None:
                    self.orphans += 1
                elif wanted is None or channel.topic in wanted:
                    yield chunk, self.schemas.get(channel.schema_id), channel, r
            elif isinstance(r, Channel):
                self.channels.setdefault(r.id, r)
            elif isinstance(r, Schema):
                self.schemas.setdefault(r.id, r)
            elif isinstance(r, Metadata):
                metadata[r.name] = r.metadata
        self._metadata = metadata

    def _chunk_starts(self) -> list[int]:
        """The first log time of every chunk (or lone message) in file order."""
        return [r.message_start_time if isinstance(r, Chunk) else r.log_time
                for _, r in self._data(decompress=False) if isinstance(r, (Chunk, Message))]

    # ------------------------------------------------------------ summaries
    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name."""
        if self._metadata is None:
            if self.summary is not None:
                self._f.seek(0)
                try:
                    self._metadata = {m.name: m.metadata for m in
                                      make_reader(self._f).iter_metadata()}
                except Exception:
                    self._metadata = {}
            else:
                self._metadata = {r.name: r.metadata for _, r in self._data(decompress=False)
                                  if isinstance(r, Metadata)}
        return self._metadata

    def stats(self) -> FileStats:
        """Counts from the Statistics record of a complete file, else by reading it."""
        st = self.summary.statistics if self.summary is not None else None
        if st is not None:
            return FileStats(dict(st.channel_message_counts),
                             st.message_start_time if st.message_count else None,
                             st.message_end_time if st.message_count else None,
                             st.chunk_count, {c.compression for c in self.summary.chunk_indexes})
        counts: dict[int, int] = {}
        t0 = t1 = None
        self._chunks_seen = []
        for _s, _c, m in self.messages(log_time_order=False):
            counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
            t0 = m.log_time if t0 is None or m.log_time < t0 else t0
            t1 = m.log_time if t1 is None or m.log_time > t1 else t1
        if self.summary is not None:
            return FileStats(counts, t0, t1, len(self.summary.chunk_indexes),
                             {c.compression for c in self.summary.chunk_indexes})
        return FileStats(counts, t0, t1, len(self._chunks_seen), set(self._chunks_seen))


def _in_log_time_order(messages: Iterator[tuple], chunk_starts: list[int]) -> Iterator[tuple]:
    """``(chunk number, ...)`` items, chunk by chunk in file order, in log-time order
    (ties in file order): an item is released once every chunk still to come starts
    later than it (``chunk_starts``: each chunk's first log time)."""
    later = [1 << 64] * (len(chunk_starts) + 1)
    for i in range(len(chunk_starts) - 1, -1, -1):
        later[i] = min(later[i + 1], chunk_starts[i])
    heap: list = []
    serial = 0
    for item in messages:
        bound = later[item[0]] if item[0] < len(later) else -1
        while heap and heap[0][0] < bound:
            yield heapq.heappop(heap)[2]
        heapq.heappush(heap, (item[3].log_time, serial, item))
        serial += 1
    while heap:
        yield heapq.heappop(heap)[2]


# ------------------------------------------------------------ whole bags
@dataclass(frozen=True)
class RawMessage:
    topic: str
    type_name: str
    log_time: int        # [ns] simulation time in our bags
    publish_time: int    # [ns] DDS source timestamp (wall clock) in our bags
    sequence: int
    data: bytes          # CDR


@dataclass(frozen=True)
class BagMessage:
    topic: str
    log_time: int        # [ns]
    msg: object          # the deserialized ROS message
    publish_time: int    # [ns]


def iter_raw(path: str | Path, topics: Iterable[str] | None = None,
             order: str = "log_time", problems: list[str] | None = None,
             namespace: str = names.DEFAULT) -> Iterator[RawMessage]:
    """Serialized messages of ``topics`` (default: all), in log-time order
    (``order="log_time"``, ties in file order; the files of a split bag merged) or in
    file order (``"file"``).

    ``namespace``: the run's (:func:`bag_namespace`); each of ``topics`` is read
    under its name resolved there (``/robot2/clock`` for ``/clock``) and, as
    ROS's global topics (``/rosout``), under its own, and comes back under the
    name asked for. A truncated or damaged file is read up to its last readable
    chunk; what went wrong is appended to ``problems`` (one line per file) when given.
    """
    if order not in ("log_time", "file"):
        raise ValueError(f"order must be 'log_time' or 'file', got {order!r}")
    files = bag_files(path)
    asked = None if topics is None else {                 # built once, read by every file
        n: t for t in topics for n in (t, names.resolve(t, namespace))}
    per_file = [_file_raw(f, asked, order == "log_time", problems) for f in files]
    if order == "file" or len(files) == 1:
        for messages in per_file:
            yield from messages
    else:
        yield from heapq.merge(*per_file, key=lambda m: m.log_time)


def _file_raw(path: Path, asked: dict[str, str] | None, log_time_order: bool,
              problems: list[str] | None) -> Iterator[RawMessage]:
    """One file's messages of the topics ``asked`` (name in the bag -> name handed back)."""
    with McapFile(path) as mf:
        for schema, channel, m in mf.messages(asked, log_time_order=log_time_order):
            yield RawMessage(channel.topic if asked is None else asked[channel.topic],
                             schema.name if schema else "", m.log_time,
                             m.publish_time, m.sequence, m.data)
        if problems is not None and mf.problem:
            problems.append(f"{mf.path}: {mf.problem}")


def iter_messages(path: str | Path, topics: Iterable[str] | None = None,
                  order: str = "log_time", problems: list[str] | None = None,
                  namespace: str = names.DEFAULT) -> Iterator[BagMessage]:
    """Deserialized ROS messages of ``topics`` with their log times (see :func:`iter_raw`);
    BagError for a type that is not installed."""
    message = Deserializer(path)
    for raw in iter_raw(path, topics, order, problems, namespace):
        yield BagMessage(raw.topic, raw.log_time, message(raw), raw.publish_time)


class Deserializer:
    """The ROS message of a :class:`RawMessage` of bag ``path`` (each type's class looked up
    once; BagError naming the topic for a type that is not installed)."""

    def __init__(self, path: str | Path):
        from rclpy.serialization import deserialize_message
        self.path, self._deserialize, self._classes = path, deserialize_message, {}

    def __call__(self, raw: RawMessage) -> object:
        cls = self._classes.get(raw.type_name)
        if cls is None:
            from msgs_py.introspect import message_class
            try:
                cls = self._classes[raw.type_name] = message_class(raw.type_name)
            except ValueError as exc:
                raise BagError(f"{self.path}: {raw.topic}: {exc}") from None
        return self._deserialize(raw.data, cls)


def read_topics(path: str | Path, topics: Iterable[str],
                problems: list[str] | None = None, namespace: str = names.DEFAULT
                ) -> dict[str, list[BagMessage]]:
    """Every message of each of ``topics``, by topic, in log-time order (``namespace``:
    :func:`iter_raw`)."""
    out: dict[str, list[BagMessage]] = {t: [] for t in topics}
    for m in iter_messages(path, out, problems=problems, namespace=namespace):
        out[m.topic].append(m)
    return out


def bag_namespace(path: str | Path, known: Iterable[str]) -> str:
    """The namespace the bag's run was recorded in: the one where most of the ``known``
    default-namespace names (the catalog's) are among its topics; ``/`` if none is."""
    present = [t.name for t in read_info(path).topics]
    return names.namespace_of(present, known) or names.DEFAULT


@dataclass
class TopicInfo:
    name: str
    type_name: str
    count: int
    serialization: str
    offered_qos: list[dict] = field(default_factory=list)
    type_hash: str = ""


@dataclass
class BagInfo:
    path: Path
    files: list[Path]
    size: int                      # [bytes]
    profile: str
    library: str
    ros_distro: str
    compression: str
    chunk_count: int
    message_count: int
    start_ns: int
    end_ns: int
    topics: list[TopicInfo]
    problem: str | None = None     # None: every file is complete and readable

    @property
    def duration_ns(self) -> int:
        return max(0, self.end_ns - self.start_ns) if self.message_count else 0


def read_info(path: str | Path) -> BagInfo:
    """What ``freeflyer info`` prints: from the summary when the file has one,
    else from a scan of its readable chunks (``problem`` then says why)."""
    files = bag_files(path)
    topics: dict[str, TopicInfo] = {}
    total, start, end, chunks, size = 0, None, 0, 0, 0
    problems: list[str] = []
    compressions: set[str] = set()
    profile = library = distro = ""
    for f in files:
        with McapFile(f) as mf:
            size += mf.size
            profile, library = profile or mf.profile, library or mf.library
            st = mf.stats()
            distro = distro or parse_ros_distro(
                mf.metadata().get("rosbag2", {}).get("serialized_metadata", ""))
            if mf.problem:
                problems.append(f"{f}: {mf.problem}")
            chunks += st.chunk_count
            compressions |= st.compressions
            for ch, c in sorted(mf.channels.items()):
                t = topics.get(c.topic)
                if t is None:
                    s = mf.schemas.get(c.schema_id)
                    t = topics[c.topic] = TopicInfo(
                        c.topic, s.name if s else "", 0, c.message_encoding,
                        parse_qos_profiles(c.metadata.get("offered_qos_profiles", "")),
                        c.metadata.get("topic_type_hash", ""))
                t.count += st.channel_counts.get(ch, 0)
            total += sum(st.channel_counts.values())
            if st.start_ns is not None:
                start = st.start_ns if start is None else min(start, st.start_ns)
                end = max(end, st.end_ns)
    return BagInfo(Path(path), files, size, profile, library, distro,
                   ", ".join(sorted(c or "none" for c in compressions)) or "-", chunks, total,
                   start or 0, end, list(topics.values()),
                   "; ".join(problems) if problems else None)
