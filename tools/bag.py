"""The CLI's bag commands: ``freeflyer info`` (text like ``ros2 bag info``) and
``freeflyer bag recover`` (a killed recorder's bag rewritten with summary and
indexes). Bags themselves are :mod:`msgs_py.bag`'s.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from msgs_py.bag import (BagError, BagInfo, BagWriter, LIBRARY, McapFile, MessageDefinition,
                         bag_files, parse_qos_profiles)
from msgs_py import names
from msgs_py.bag.rosbag2 import write_metadata_yaml


def _fmt_size(n: float) -> str:
    if n < 1024:
        return f"{int(n)} B"
    for unit in ("KiB", "MiB", "GiB"):
        n /= 1024
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}"
    return f"{n:.1f} GiB"


def _fmt_time(ns: int) -> str:
    s = f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"
    if ns >= 100_000_000 * 1_000_000_000:        # a wall-clock time (after 1973)
        stamp = time.strftime("%b %d %Y %H:%M:%S", time.gmtime(ns // 1_000_000_000))
        return f"{stamp}.{ns % 1_000_000_000:09d} UTC ({s})"
    return f"{s} s"


def format_info(info: BagInfo, namespace: str | None = None) -> str:
    """``ros2 bag info``-like text (times are the log times: simulation time in our bags),
    with the run's namespace; ``namespace``: only the topics in it."""
    from msgs_py.topics import CATALOG
    run_ns = names.namespace_of([t.name for t in info.topics], CATALOG) or names.DEFAULT
    topics = [t for t in info.topics if namespace is None or names.strip(t.name, namespace)]
    lines = [
        f"Files:             {', '.join(str(f) for f in info.files)}",
        f"Bag size:          {_fmt_size(info.size)}",
        f"Storage id:        mcap (profile {info.profile or '?'}, written by "
        f"{info.library or '?'})",
        f"ROS Distro:        {info.ros_distro or '-'}",
        f"Duration:          {info.duration_ns // 1_000_000_000}."
        f"{info.duration_ns % 1_000_000_000:09d}s",
        f"Start:             {_fmt_time(info.start_ns)}",
        f"End:               {_fmt_time(info.end_ns)}",
        f"Messages:          {info.message_count}",
        f"Chunks:            {info.chunk_count} ({info.compression})",
        f"Namespace:         {run_ns}"
        + (f" (shown: the {len(topics)} topics in {namespace})" if namespace else ""),
    ]
    width = max((len(t.name) for t in topics), default=0)
    twidth = max((len(t.type_name) for t in topics), default=0)
    head = "Topic information: "
    for i, t in enumerate(topics):
        lines.append(f"{head if i == 0 else ' ' * len(head)}Topic: {t.name:<{width}} | "
                     f"Type: {t.type_name:<{twidth}} | Count: {t.count} | "
                     f"Serialization Format: {t.serialization}")
    if not topics:
        lines.append(f"{head}(none)")
    return "\n".join(lines)


# -------------------------------------------------------------------- recover
@dataclass
class RecoverReport:
    source: Path
    output: Path
    message_count: int
    chunk_count: int
    topic_count: int
    skipped: int          # messages whose Channel record was never found
    problem: str | None   # what the source lacked, or where reading stopped


def recover(path: str | Path, out: str | Path | None = None,
            compression: str = "zstd") -> RecoverReport:
    """Rewrite a bag (typically a killed recorder's) with its summary and indexes.

    Every readable chunk is read in file order and its messages written again
    by :class:`msgs_py.bag.BagWriter`, with the Schemas and Channels (and their
    QoS and type-hash metadata) as they were; the rosbag2 metadata is regenerated
    from the real counts, and a rosbag2 directory gets its ``metadata.yaml``.
    ``out`` (a ``.mcap`` file or a directory, as for the recorder) defaults to
    the bag itself, replaced atomically once the new file is complete.
    """
    src_root = Path(path)
    files = bag_files(path)
    if len(files) != 1:
        raise BagError(f"{path}: recover handles a bag of one .mcap file, found {len(files)}")
    src = files[0]
    in_place = out is None or Path(out).resolve() in (src_root.resolve(), src.resolve())
    with McapFile(src) as mf:
        target = src.with_name(src.stem + ".recovering.mcap") if in_place else Path(out)
        writer = BagWriter(target, compression=compression, overwrite=in_place,
                           library=mf.library or LIBRARY)
        if in_place:
            writer.file_name = src.name
        skipped = 0
        try:
            skipped = _copy(mf, writer)
        finally:
            summary = writer.close()
    if in_place:
        target.replace(src)
        if src_root.is_dir():
            write_metadata_yaml(src_root / "metadata.yaml", writer.rosbag2_metadata())
    return RecoverReport(src_root, src_root if in_place else Path(out), summary.message_count,
                         summary.chunk_count, len(writer.topics), mf.orphans + skipped, mf.problem)


def _copy(mf: McapFile, writer: BagWriter) -> int:
    """Every readable message of ``mf`` in file order, then its topics without one;
    returns how many messages were dropped for want of their Schema record."""
    channels: dict[int, int | None] = {}      # source channel -> writer's (None: no schema)

    def channel(c) -> int | None:
        if c.id not in channels:
            s = mf.schemas.get(c.schema_id)
            channels[c.id] = None if s is None else writer.add_topic(
                c.topic, s.name, parse_qos_profiles(c.metadata.get("offered_qos_profiles", "")),
                c.metadata.get("topic_type_hash", ""), c.message_encoding,
                MessageDefinition(s.name, s.encoding, s.data.decode(errors="replace")))
        return channels[c.id]

    skipped = 0
    for _schema, c, m in mf.messages(log_time_order=False):
        ch = channel(c)
        if ch is None:
            skipped += 1
        else:
            writer.write(ch, m.log_time, m.data, m.publish_time, m.sequence)
    for _, c in sorted(mf.channels.items()):
        channel(c)
    return skipped
