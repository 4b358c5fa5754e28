"""The launcher's progress line (tools/progress.py): its text, its pacing, and how it sits
among the nodes' lines on a terminal and in a log. The graph test
(tests/test_namespaces_graph.py) sees it fed by a real graph."""
from __future__ import annotations

import io

from tools.progress import Console, Figures, Progress, progress_line


def test_the_line_tells_time_share_speed_mode_and_contact():
    line = progress_line(Figures(12.4, "REACTION", "contact on link_5"), 16.0, 0.714)
    assert line == ("[launch] t 12.40 / 16.00 s (78%) | 0.71x real time | REACTION | "
                    "contact on link_5")
    assert "waiting for the simulation clock" in progress_line(Figures(None, None, None), 16.0,
                                                               None)


def test_a_line_every_period_with_the_real_time_factor_of_that_period():
    console = Console(io.StringIO(), tty=False)
    figures = iter([Figures(1.0, "NOMINAL", "no contact"), Figures(2.5, "NOMINAL", "no contact")])
    progress = Progress(console, lambda: next(figures), 10.0, period=2.0)
    for wall in (100.0, 101.0, 102.0, 103.9, 104.0):      # due at 102 and 104
        progress.poll(wall)
    lines = console.out.getvalue().splitlines()
    assert lines == ["[launch] t 1.00 / 10.00 s (10%) | NOMINAL | no contact",
                     "[launch] t 2.50 / 10.00 s (25%) | 0.75x real time | NOMINAL | no contact"]


def test_a_run_shorter_than_a_period_ends_with_its_line():
    console = Console(io.StringIO(), tty=False)
    progress = Progress(console, lambda: Figures(1.0, "NOMINAL", "no contact"), 1.0, period=2.0)
    progress.poll(100.0)
    progress.final(101.2)          # the scenario's end, before the first period
    assert console.out.getvalue().splitlines() == [
        "[launch] t 1.00 / 1.00 s (100%) | NOMINAL | no contact"]


def test_a_run_that_ends_before_the_reader_heard_the_graph_ends_at_the_plants_time():
    """The launcher's reader can match the graph's topics after a short run has ended: the
    last line then gives the end time from the plant's end line, not "waiting"."""
    console = Console(io.StringIO(), tty=False)
    progress = Progress(console, lambda: Figures(None, "NOMINAL", None), 1.0, period=2.0)
    progress.poll(100.0)
    progress.final(100.6, end_s=1.0)
    assert console.out.getvalue().splitlines() == [
        "[launch] t 1.00 / 1.00 s (100%) | NOMINAL | contact -"]


def test_the_launch_reads_the_plants_end_time():
    from tools.launch import RunReports
    reports = RunReports()
    reports.read("[sim/plant] [INFO] [1797.1] [plant]: scenario end at t=16.000 s: 3200 ticks")
    assert reports.ended_s == 16.0 and reports.ended_at is not None


def test_on_a_terminal_the_status_is_redrawn_below_each_node_line():
    console = Console(io.StringIO(), tty=True)
    console.status("[launch] t 1.00")
    console.write("[plant] hello\n")
    console.status("[launch] t 2.00")
    console.end_status()
    console.write("[launch] run ended\n")
    assert console.out.getvalue() == ("\r\x1b[K[launch] t 1.00" "\r\x1b[K[plant] hello\n"
                                      "[launch] t 1.00" "\r\x1b[K[launch] t 2.00" "\n"
                                      "[launch] run ended\n")


def test_in_a_log_node_lines_are_written_as_they_come():
    console = Console(io.StringIO(), tty=False)
    console.status("[launch] t 1.00")
    console.write("[plant] hello\n")
    console.end_status()
    assert console.out.getvalue() == "[launch] t 1.00\n[plant] hello\n"


def test_an_output_without_isatty_is_a_log():
    """The benchmarks hand the launcher a line collector with ``write`` only: plain lines."""
    class Lines:
        def __init__(self):
            self.text = ""

        def write(self, text: str) -> None:
            self.text += text

        def flush(self) -> None:
            pass

    out = Lines()
    console = Console(out)
    console.write("[plant] hello\n")
    assert not console.tty and out.text == "[plant] hello\n"
