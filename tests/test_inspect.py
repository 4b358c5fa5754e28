"""freeflyer topics / echo / hz against a running plant (the CLI, as a user runs it)."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml

from graph_harness import BIN, node_process
from msgs_py import topics as T

pytestmark = pytest.mark.graph
SCENARIO = Path(__file__).parent / "scenarios" / "plant_idle.yaml"
#: The plant paced at twice real time: open loop in lockstep it steps as fast as it can and
#: keeps a core busy for the module's whole run; paced, it takes a fraction of one, and its
#: wall rate (400 Hz) still differs from the simulated one that hz must report (200 Hz).
PACED = ("-p", "plant.mode:=realtime", "-p", "plant.realtime_factor:=2.0")


@pytest.fixture(scope="module")
def plant():
    proc = node_process("plant", SCENARIO, *PACED)
    # The tests start once the plant publishes (its start-up takes seconds on a loaded machine).
    ready = cli("echo", T.CLOCK.name, "--once", "--timeout", "60", timeout=90)
    assert ready.returncode == 0, ready.stderr
    yield proc
    proc.terminate()
    proc.communicate(timeout=10)


def cli(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "freeflyer"), *args], capture_output=True, text=True,
                          timeout=timeout)


def test_topics_lists_the_plant_topics_with_types(plant):
    out = cli("topics").stdout.splitlines()
    for topic in (T.CLOCK, T.TRUTH_BASE_ODOM, T.TRUTH_CONTACT, T.TRUTH_VSCMG):
        assert f"{topic.name} [{topic.type_name}]" in out


def test_echo_once_prints_one_yaml_document(plant):
    res = cli("echo", T.TRUTH_COM.name, "--once")
    assert res.returncode == 0, res.stderr
    docs = [d for d in res.stdout.split("---\n") if d.strip()]
    assert len(docs) == 1
    msg = yaml.safe_load(docs[0])
    assert msg["header"]["frame_id"] == "world" and set(msg["point"]) == {"x", "y", "z"}


def test_echo_field_as_csv_and_best_effort_clock(plant):
    res = cli("echo", T.TRUTH_JOINT_STATES.name, "--field", "position", "--csv", "--count", "3")
    lines = res.stdout.strip().splitlines()
    assert lines[0] == "0,1,2,3,4,5,6" and len(lines) == 4
    assert [float(x) for x in lines[1].split(",")][1] == pytest.approx(0.6)
    clock = cli("echo", T.CLOCK.name, "--once", "--field", "clock.sec")
    assert clock.returncode == 0 and clock.stdout.split("\n")[:2][1] == "---"
    assert clock.stdout.split("\n")[0].isdigit()


def test_hz_reports_the_simulated_200_hz(plant):
    res = cli("hz", T.TRUTH_BASE_ODOM.name, "--duration", "3")
    rates = [float(line.split("|")[1].split()[0]) for line in res.stdout.splitlines()
             if "simulated" in line]
    assert rates and rates[-1] == pytest.approx(200.0, rel=1e-3)


def test_echo_on_a_missing_topic_fails_clearly(plant):
    res = cli("echo", "/no_such_topic", "--timeout", "1")
    assert res.returncode == 1 and "no publisher on /no_such_topic after 1 s" in res.stderr


def test_the_simulated_rate_counts_a_lost_message_as_a_gap_not_as_a_slower_clock():
    from tools.inspect import _rates
    stamps = [k * 0.005 for k in range(50) if k != 20]          # tick 20 lost by the listener
    arrivals = [k * 0.02 for k in range(len(stamps))]
    r = _rates(arrivals, stamps)
    assert r["sim_hz"] == pytest.approx(200.0, rel=1e-9) and r["gaps"] == 1
    assert r["wall_hz"] == pytest.approx(50.0, rel=1e-9)
