"""The CLI's bag commands: ``freeflyer info`` (text like ``ros2 bag info``),
``freeflyer bag recover`` (a killed recorder's bag rewritten with summary and
indexes) and the launcher's pre-flight check of a bag's path and disk
(:func:`check_bag_path`). Bags themselves are :mod:`msgs_py.bag`'s.
"""
from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from msgs_py import names
from msgs_py.bag import (BagError, BagInfo, BagWriter, LIBRARY, McapFile, MessageDefinition,
                         bag_files, layout_for_writing, parse_qos_profiles)
from msgs_py.bag.layout import prepare
from sim_bridge.config import CONFIG_DIR, Fields, load_section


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


# ------------------------------------------------------------------ pre-flight
@dataclass(frozen=True)
class BagSizing:
    """How big a recorded bag grows (``config/bag.yaml``)."""
    bytes_per_sim_second: float   # [B per simulated second]
    free_space_margin: float      # warn below this many times the estimate free

    @staticmethod
    def from_fields(f: Fields) -> "BagSizing":
        cfg = BagSizing(f.number("bytes_per_sim_second", gt=0),
                        f.number("free_space_margin", ge=1))
        f.done()
        return cfg


def load_bag_sizing(path: str | Path = CONFIG_DIR / "bag.yaml") -> BagSizing:
    return BagSizing.from_fields(load_section(path, "bag"))


def check_bag_path(path: str | Path, duration: float, config_dir: Path = CONFIG_DIR
                   ) -> str | None:
    """Before a run of ``duration`` simulated seconds records bag ``path``: BagError (one
    line) if the bag exists or its directory cannot be written (created if need be, a file
    written and removed there); a warning if the disk has less than ``free_space_margin``
    times the estimated size free (``bytes_per_sim_second`` x ``duration``), else None."""
    sizing = load_bag_sizing(Path(config_dir) / "bag.yaml")
    layout = layout_for_writing(path)
    try:
        prepare(layout, overwrite=False)
        with tempfile.TemporaryFile(dir=layout.mcap.parent, prefix=".freeflyer-probe-") as f:
            f.write(b"\0")
            f.flush()
    except OSError as exc:
        raise BagError(f"{layout.mcap.parent}: cannot write there "
                       f"({(exc.strerror or str(exc)).lower()})") from None
    free = shutil.disk_usage(layout.mcap.parent).free
    estimate = sizing.bytes_per_sim_second * duration
    if free >= sizing.free_space_margin * estimate:
        return None
    return (f"{layout.root}: {_fmt_size(free)} free on its disk, the bag may need "
            f"{_fmt_size(estimate)} ({duration:g} s simulated x "
            f"{_fmt_size(sizing.bytes_per_sim_second)} per s, config/bag.yaml); the recording "
            f"stops if the disk fills")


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

    Every readable chunk of each file is read in file order and its messages
    written again by :class:`msgs_py.bag.BagWriter`, with the Schemas and
    Channels (and their QoS and type-hash metadata) as they were, file by file
    (a split bag stays split where it was); the rosbag2 metadata is regenerated
    from the real counts, and a rosbag2 directory gets its ``metadata.yaml``.
    ``out`` (a ``.mcap`` file: the files merged into one, or a directory, as for
    the recorder) defaults to the bag itself, replaced once the new files are
    complete: they are written under a temporary directory beside it with the
    bag's own names, then moved over the old ones.
    """
    src_root = Path(path)
    files = bag_files(path)
    in_place = out is None or Path(out).resolve() == src_root.resolve()
    scratch = src_root.parent / f".{src_root.name}.recovering"
    target = scratch / src_root.name if in_place else Path(out)
    if in_place:
        shutil.rmtree(scratch, ignore_errors=True)
    try:
        writer, summary, skipped, problems = _rewrite(files, target, compression)
    except BaseException:
        if in_place:
            shutil.rmtree(scratch, ignore_errors=True)
        raise
    if in_place:
        _move_over(target, src_root, files)
        shutil.rmtree(scratch, ignore_errors=True)
    return RecoverReport(src_root, src_root if in_place else Path(out), summary.message_count,
                         summary.chunk_count, len(writer.topics), skipped,
                         "; ".join(problems) or None)


def _rewrite(files: list[Path], target: Path, compression: str):
    """Every readable message of ``files`` into a new bag at ``target``, a file for each
    (a directory) or all in one (a .mcap file): (writer, its summary, messages dropped for
    want of their Schema or Channel, each source file's problem)."""
    writer, skipped, problems = None, 0, []
    try:
        for f in files:
            with McapFile(f) as mf:
                if writer is None:
                    writer = BagWriter(target, compression=compression,
                                       library=mf.library or LIBRARY)
                elif writer.layout.is_directory:
                    writer.split()
                skipped += _copy(mf, writer) + mf.orphans
                if mf.problem:
                    problems.append(f"{f.name}: {mf.problem}")
    finally:
        summary = writer.close() if writer is not None else None
    return writer, summary, skipped, problems


def _move_over(new: Path, old: Path, old_files: list[Path]) -> None:
    """Replace bag ``old`` (its ``old_files``) by bag ``new`` of the same name."""
    if new.is_file():
        new.replace(old)
        return
    moved = {p.name for p in new.iterdir()}
    for p in new.iterdir():
        p.replace(old / p.name)
    for f in old_files:
        if f.name not in moved:
            f.unlink()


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
