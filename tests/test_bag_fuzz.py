"""The bag readers against random bytes, truncations and corruption (issue 8, no DDS).

Every reader of msgs_py.bag (``read_info``, ``iter_raw``, ``iter_messages``,
``read_topics``) and ``freeflyer bag recover`` are fed files that are not bags,
bags cut at many offsets and bags with bytes flipped: each call either succeeds
or raises :class:`msgs_py.bag.BagError`, never anything else; what a damaged bag
still holds is read (a truncated bag gives a subset of the original messages,
growing with the cut offset), and the CLI commands that read bags (``info``,
``analyze``, ``replay``) answer a bad file with one line and no traceback.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from msgs_py import bag, convert
from msgs_py import topics as T
from tools import cli
from tools.bag import recover

MAGIC = b"\x89MCAP0\r\n"                 # the MCAP specification's
JOINTS = [f"joint_{i}" for i in range(1, 8)]
TOPICS = (T.CLOCK, T.TRUTH_JOINT_STATES, T.TRUTH_CONTACT, T.CONTROL_MODE, T.DIAGNOSTICS)


def write_bag(path: Path, n: int = 120, compression: str = "zstd") -> list[tuple]:
    """A small bag of known messages in several chunks; returns (topic, log_time, data)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from std_msgs.msg import String
    written = []
    with bag.BagWriter(path, compression=compression, chunk_size=4096) as w:
        ch = {t.name: w.add_topic(t.name, t.type_name, [t.qos]) for t in TOPICS}
        rng = np.random.default_rng(0)
        for k in range(n):
            ns = k * 5_000_000
            diag = DiagnosticArray(status=[DiagnosticStatus(name="observer", message="ok")])
            diag.header.stamp = convert.stamp(ns)
            for topic, msg in ((T.CLOCK.name, convert.clock_msg(ns)),
                               (T.TRUTH_JOINT_STATES.name, convert.joint_state_msg(
                                   ns, JOINTS, rng.normal(size=7), rng.normal(size=7))),
                               (T.TRUTH_CONTACT.name, convert.wrench_msg(ns, "none", np.zeros(3))),
                               (T.CONTROL_MODE.name, String(data="HOLD")),
                               (T.DIAGNOSTICS.name, diag)):
                data = serialize_message(msg)
                w.write(ch[topic], ns, data, ns, k)
                written.append((topic, ns, bytes(data)))
    return written


def read_everything(path: Path, tmp: Path) -> tuple[list | None, list[str]]:
    """Every reader on ``path``: the raw messages read (None if it is not a bag) and the
    problems reported. Anything but BagError propagates and fails the test."""
    problems: list[str] = []
    try:
        info = bag.read_info(path)
    except bag.BagError as exc:
        assert str(exc) and "\n" not in str(exc)
        info = None
    raw = None
    try:
        raw = [(m.topic, m.log_time, m.data) for m in bag.iter_raw(path, problems=problems)]
        list(bag.iter_raw(path, order="file"))
    except bag.BagError:
        pass
    try:
        for m in bag.iter_messages(path, problems=problems):
            assert m.msg is not None
        bag.read_topics(path, [T.CLOCK.name, T.TRUTH_JOINT_STATES.name])
    except bag.BagError:
        pass
    out = tmp / f"recovered_{abs(hash((str(path), len(problems)))) % 10**8}.mcap"
    try:
        recover(path, out)
    except bag.BagError:
        pass
    if info is not None:
        assert isinstance(info.message_count, int)
    return raw, problems


@pytest.mark.parametrize("prefix", [b"", MAGIC, MAGIC + b"\x01"],
                         ids=["random", "magic then random", "magic, header opcode, random"])
def test_random_bytes_give_bag_errors_only(tmp_path, prefix):
    rng = np.random.default_rng(len(prefix))
    for i, size in enumerate([0, 1, 7, 8, 16, 17, 30, 100, 1000, 5000] * 3):
        f = tmp_path / f"random_{i}.mcap"
        f.write_bytes(prefix + rng.integers(0, 256, size, dtype=np.uint8).tobytes())
        raw, _ = read_everything(f, tmp_path)
        assert not raw                       # nothing that looks like a message
    d = tmp_path / "random_dir"
    d.mkdir()
    (d / "random_dir_0.mcap").write_bytes(prefix + rng.bytes(300))
    (d / "metadata.yaml").write_bytes(rng.bytes(50))
    read_everything(d, tmp_path)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_a_bag_cut_anywhere_reads_up_to_its_last_complete_chunk(tmp_path, compression):
    full = tmp_path / "full.mcap"
    written = write_bag(full, compression=compression)
    data = full.read_bytes()
    everything = set(written)
    raw, problems = read_everything(full, tmp_path)
    assert set(raw) == everything and not problems
    counts = []
    for cut in sorted({int(x) for x in np.linspace(0, len(data) - 1, 60)}):
        f = tmp_path / f"cut_{cut}.mcap"
        f.write_bytes(data[:cut])
        raw, problems = read_everything(f, tmp_path)
        got = set(raw or ())
        assert got <= everything, cut                     # never a message that was not written
        counts.append(len(got))
        if cut >= len(MAGIC):
            assert problems or not got, cut              # a cut file says it is cut
    assert counts == sorted(counts)                      # a longer file never reads less
    assert counts[-1] >= 0.8 * len(written)               # the last chunks are there


def test_flipped_bytes_give_bag_errors_or_a_subset(tmp_path):
    full = tmp_path / "full.mcap"
    everything = set(write_bag(full, compression="none"))
    data = bytearray(full.read_bytes())
    rng = np.random.default_rng(4)
    for i in range(60):
        damaged = bytearray(data)
        for _ in range(int(rng.integers(1, 8))):
            damaged[int(rng.integers(len(damaged)))] = int(rng.integers(256))
        f = tmp_path / f"flip_{i}.mcap"
        f.write_bytes(bytes(damaged))
        raw, _ = read_everything(f, tmp_path)
        # Chunks carry a CRC: a message is read intact or not at all (its topic may be
        # mislabelled only if the flip hit a Channel record, outside the chunks).
        assert {(t, d) for _, t, d in [(x[0], x[1], x[2]) for x in raw or ()]} <= \
            {(lt, d) for _, lt, d in everything}, i


@pytest.mark.parametrize("argv", [["info"], ["analyze"], ["replay"]])
def test_cli_readers_answer_a_bad_bag_with_one_line(tmp_path, capsys, argv):
    f = tmp_path / "garbage.mcap"
    f.write_bytes(b"not a bag at all" * 10)
    code = cli.main(argv + [str(f)])
    err = capsys.readouterr().err
    assert code != 0 and "Traceback" not in err
    last = err.strip().splitlines()[-1]             # analyze says what it reads first
    assert last.startswith(f"freeflyer {argv[0]}: {f}: not an MCAP file"), err
