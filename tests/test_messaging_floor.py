"""bench/messaging_floor.py's plan: each deployment's processes wait for what the graph's nodes
wait for, and the lockstep it builds runs to its end (no process waits for a tick never sent)."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
import messaging_floor as mf  # noqa: E402
from tools.graph import DEPLOYMENTS  # noqa: E402


def run_plan(plan: dict, ticks: int) -> dict[str, int]:
    """The plan's lockstep with instant delivery: ticks done by each graph node."""
    made: dict[str, int] = {}
    done = {n["name"]: 0 for p in plan.values() for n in p["nodes"]}
    periods = mf.tick_topics()
    moved = True
    while moved:
        moved = False
        for p in plan.values():
            for n in p["nodes"]:
                k = done[n["name"]]
                if k < ticks and mf.can_run(n, k, lambda t: made.get(t, 0)):
                    for topic in n["publishes"]:
                        made[topic] = made.get(topic, 0) + (k % periods[topic] == 0)
                    done[n["name"]] = k + 1
                    moved = True
    return done


@pytest.mark.parametrize("deployment", sorted(DEPLOYMENTS))
def test_every_deployment_runs_to_its_end(deployment):
    plan = mf.plan(deployment, recorder=True)
    assert run_plan(plan, 50) == {n["name"]: 50 for p in plan.values() for n in p["nodes"]}


def test_sim_flight_waits_as_the_lockstep():
    plan = mf.plan("sim-flight", recorder=True)
    sim = {n["name"]: n for n in plan["sim"]["nodes"]}
    flight = {n["name"]: n for n in plan["flight"]["nodes"]}
    # the plant steps to tick k on the commands of k - 1; the flight computer waits for tick k
    assert sim["plant"]["waits"] == {"/actuators/thrusters": 1, "/actuators/vscmg": 1,
                                     "/actuators/joint_torques": 1}
    assert set(plan["flight"]["waits"]) == {"/sensors/imu", "/sensors/joint_states",
                                            "/sensors/vscmg"}
    assert flight["observer"]["waits"]["/actuators/base_wrench"] == 1   # the tick before's
    assert sim["scene"]["period"] == 8                  # /scene/markers at 25 Hz
    # the urgent topics go first; the recorder takes every topic the processes publish
    assert sim["sensors"]["publishes"][:3] == ["/sensors/camera", "/sensors/imu",
                                              "/sensors/joint_states"]
    published = {t for name in ("sim", "flight") for n in plan[name]["nodes"]
                 for t in n["publishes"]}
    assert plan["recorder"]["takes"] == sorted(published) and len(published) == 31
    assert plan["sim"]["readers"]["/sensors/imu"] == 2 and plan["sim"]["readers"]["/truth/com"] == 1
