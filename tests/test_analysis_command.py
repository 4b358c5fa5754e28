"""``freeflyer analyze`` (tools/analysis/command.py, report.py): the files it writes, the
compared run, the command line and bad input, on the synthetic bag of tests/analysis_bag.py
(no DDS).
"""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from analysis_bag import EP_A, K_M, N, SCENE_EVERY, TICK, WALL0, write_bag
from msgs_py import bag, convert
from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from tools import cli
from tools.analysis import command, figures, load


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp("analyze") / "synthetic")


@pytest.fixture(scope="module")
def result(synthetic, tmp_path_factory):
    return command.analyze(synthetic, tmp_path_factory.mktemp("out") / "a")


def test_outputs_written(result):
    out = result.out
    m = json.loads((out / "metrics.json").read_text())
    assert m["contact"]["episodes"] == 3 and m["scenario"] == "synthetic"
    report = (out / "report.md").read_text()
    assert "synthetic" in report and "| peak contact force |" in report
    for name in figures.FIGURES.values():
        png = out / name
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert 5_000 < png.stat().st_size < 300_000, name
        assert f"]({name})" in report
    thresholds = load.observer_params(CONFIG_DIR / "observer.yaml")
    assert m["observer_config"]["K_m_per_s"] == K_M == thresholds.K_m
    assert m["figures"] == figures.FIGURES                     # Fig. 8 among them
    for key, f in result.figures.items():                      # each with what it draws
        assert f"\n{f.caption}\n" in report, key
    assert "| m̂_ext,c RMS without contact" in report


def test_two_drawing_processes_write_the_same_files(result, synthetic, tmp_path):
    """``jobs=2`` (the CLI's default on two CPUs): the figures drawn by forked processes are
    the serial run's, byte for byte, and so are the metrics and the report."""
    res = command.analyze(synthetic, tmp_path / "two", jobs=2)
    assert res.figures.keys() == result.figures.keys()
    for name in [*figures.FIGURES.values(), "metrics.json", "report.md"]:
        assert (res.out / name).read_bytes() == (result.out / name).read_bytes(), name


def test_the_scene_still_is_the_first_frame_showing_the_contact(synthetic):
    """The report's scene still: the first /scene/markers frame at or after the first contact
    that carries a contact arrow (the scene runs at 25 Hz, the contact starts between frames),
    with the mode and the observer's status of that time."""
    from tools.analysis.animation import load_scene
    scene = load_scene(synthetic)
    assert len(scene.frames) == -(-N // SCENE_EVERY)
    i = scene.impact(EP_A.start * TICK * 1e-9)
    first_frame_tick = -(-EP_A.start // SCENE_EVERY) * SCENE_EVERY
    assert scene.t[i] == pytest.approx(first_frame_tick * TICK * 1e-9, abs=1e-12)
    assert any(m.ns == "contact_true" for m in scene.frames[i])
    assert first_frame_tick == 104 and scene.at(scene.mode, scene.t[i]) == "REACTION"  # tick 103
    assert scene.at(scene.mode, 102 * TICK * 1e-9) == "NOMINAL"


def test_animate_writes_a_gif_of_the_run(synthetic, tmp_path):
    """``freeflyer analyze --animate``: a GIF of the run at the asked frame rate (scene frames
    from 0 to 2.96 s at 2 per simulated second: t = 0, 0.5 ... 2.5, 6 frames), named in
    metrics.json."""
    from PIL import Image
    assert cli.main(["analyze", str(synthetic), "--out", str(tmp_path / "an"),
                     "--animate", "run.gif", "--animate-fps", "2"]) == 0
    gif = Image.open(tmp_path / "an" / "run.gif")
    assert gif.format == "GIF" and gif.n_frames == 6
    m = json.loads((tmp_path / "an" / "metrics.json").read_text())
    assert m["figures"]["animation"] == "run.gif"


def test_animate_refuses_an_mp4_without_ffmpeg(synthetic, tmp_path, capsys, monkeypatch):
    """Before anything is read or written."""
    from matplotlib.animation import FFMpegWriter
    monkeypatch.setattr(FFMpegWriter, "isAvailable", classmethod(lambda cls: False))
    assert cli.main(["analyze", str(synthetic), "--out", str(tmp_path / "an"),
                     "--animate", "run.mp4"]) == 2
    err = capsys.readouterr().err
    assert "an MP4 needs ffmpeg" in err and "[analyze] reading" not in err
    assert not (tmp_path / "an").exists()


def test_compare_overlays_a_second_run(synthetic, tmp_path):
    other = write_bag(tmp_path / "other", scenario="other_run", ticks=range(0, 250))
    res = command.analyze(synthetic, tmp_path / "cmp", compare=other)
    m = res.metrics.as_dict()
    assert m["compare"]["scenario"] == "other_run"
    assert m["compare"]["contact"]["episodes"] == 2      # bag ends at tick 249
    assert json.loads((tmp_path / "cmp" / "metrics.json").read_text())["compare"] == m["compare"]
    assert (tmp_path / "cmp" / figures.FIGURES["fig6"]).is_file()
    assert "Compared run" in res.report.read_text()


def test_cli_default_out_and_summary(synthetic, tmp_path, capsys):
    copy = tmp_path / "run"
    shutil.copytree(synthetic, copy)
    assert cli.main(["analyze", str(copy)]) == 0
    out, err = capsys.readouterr()
    assert (tmp_path / "run_analysis" / "metrics.json").is_file()
    assert "3 contact episode(s)" in out and "delay 10.0 ms" in out
    assert "[analyze] computing metrics" in err               # progress per stage


def test_truncated_bag_is_analysed_up_to_the_cut(tmp_path, capsys):
    full = write_bag(tmp_path / "full.mcap", chunk_size=4096)
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[:int(len(data) * 0.6)])
    code = cli.main(["analyze", str(cut), "--out", str(tmp_path / "cut_out")])
    out, err = capsys.readouterr()
    assert code == 1
    lines = [ln for ln in err.splitlines() if not ln.startswith("[analyze]")]
    assert len(lines) == 1 and lines[0].startswith("freeflyer analyze: ") and \
        "truncated" in lines[0], err
    assert "Traceback" not in err
    m = json.loads((tmp_path / "cut_out" / "metrics.json").read_text())
    assert m["bag_problems"] and 0 < m["timing"]["ticks"] < N
    assert "Bag problem" in (tmp_path / "cut_out" / "report.md").read_text()


@pytest.mark.parametrize("content", [b"not a bag at all\n", b""])
def test_non_mcap_file_gives_one_line_error(tmp_path, capsys, content):
    path = tmp_path / "junk.mcap"
    path.write_bytes(content)
    assert cli.main(["analyze", str(path), "--out", str(tmp_path / "o")]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("[analyze]")]
    assert len(err) == 1 and err[0].startswith("freeflyer analyze: ") and "MCAP" in err[0]


def test_missing_path_gives_one_line_error(tmp_path, capsys):
    assert cli.main(["analyze", str(tmp_path / "nope")]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("[analyze]")]
    assert err == [f"freeflyer analyze: {tmp_path / 'nope'}: no such file or directory"]


def test_bag_without_contact_or_observer(tmp_path):
    """Only /clock and truth without contact: metrics are null, no crash, fewer figures."""
    path = tmp_path / "quiet.mcap"
    with bag.BagWriter(path) as w:
        ch = w.add_topic(T.CLOCK.name, T.CLOCK.type_name)
        cc = w.add_topic(T.TRUTH_CONTACT.name, T.TRUTH_CONTACT.type_name)
        for k in range(50):
            w.write(ch, k * TICK, serialize_message(convert.clock_msg(k * TICK)), WALL0 + k)
            w.write(cc, k * TICK, serialize_message(convert.wrench_msg(k * TICK, "none",
                                                                       np.zeros(3))), WALL0 + k)
    res = command.analyze(path, tmp_path / "q")
    m = res.metrics.as_dict()
    assert m["contact"]["episodes"] == 0 and m["contact"]["impulse_Ns"] == 0.0
    assert m["detection"]["detection_s"] is None and m["com"]["displacement_m"] is None
    assert T.OBSERVER_STATUS.name in m["missing_topics"]
    assert set(res.figures) == {"fig6"}
    json.loads((tmp_path / "q" / "metrics.json").read_text())


def test_summary_falls_back_to_every_matched_tick_for_an_impact(result):
    """An impact shorter than the transient has no point error after it: the terminal line
    then gives the error over the matched ticks, and says so."""
    from dataclasses import replace
    from tools.analysis.metrics import Stats
    from tools.analysis.report import summary_lines
    m = result.metrics
    assert "after the transient" in summary_lines(m)[1]
    impact = replace(m, isolation=replace(m.isolation, point_error_m=Stats.of([])))
    line = summary_lines(impact)[1]
    expected = f"{m.isolation.point_error_m_all_matched.max * 100:.2f} cm (all matched ticks"
    assert expected in line, line
