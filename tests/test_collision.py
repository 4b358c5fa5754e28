"""The paper's collision handling (Sect. VI.C.2) through the real graph, with and without reaction.

Both scenarios run with ``freeflyer launch SCENARIO --bag PATH`` (all noise and
actuator non-idealities on; the run without reaction cut to its first 6 s, which hold
what is asserted of it); the assertions read the bags. The comparison is
the paper's Fig. 6: with the reaction the contact force stays lower and there
is one contact episode; without it the robot keeps pushing.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graph_harness import launch as run_launch
from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from sim_bridge.rotations import attitude_error, quat_to_rotvec
from msgs_py.bag import read_topics

pytestmark = pytest.mark.graph
DT = 0.005     # [s] control tick
TOPICS = (T.TRUTH_CONTACT, T.TRUTH_COM, T.TRUTH_JOINT_STATES, T.TRUTH_BASE_ODOM, T.CONTROL_MODE,
          T.OBSERVER_STATUS, T.OBSERVER_CONTACT)


def _series(messages) -> tuple[np.ndarray, list]:
    """Messages by stamp (the plant re-sends tick 0 at start-up: keep one per stamp)."""
    by_stamp = {m.log_time: m.msg for m in messages}
    stamps = sorted(by_stamp)
    return np.array(stamps) * 1e-9, [by_stamp[s] for s in stamps]


def _xyz(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


class Run:
    """Metrics of one recorded run."""

    def __init__(self, bag: Path, log: str):
        self.log = log
        d = read_topics(bag, [t.name for t in TOPICS])
        self.modes = [m.msg.data for m in d[T.CONTROL_MODE.name]]
        t, contact = _series(d[T.TRUTH_CONTACT.name])
        self.t = t
        self.force = np.array([np.linalg.norm(_xyz(m.wrench.force)) for m in contact])
        on = self.force > 0.0
        self.episodes = int(on[0]) + int(np.sum(on[1:] & ~on[:-1]))
        self.peak = float(self.force.max())
        self.impulse = float(np.sum(self.force) * DT)          # |f| held over each tick
        _, status = _series(d[T.OBSERVER_STATUS.name])
        detected = [k for k, m in enumerate(status) if m.status[0].level != b"\x00"]
        self.k_detect = detected[0] if detected else None
        _, com = _series(d[T.TRUTH_COM.name])
        self.com = np.array([_xyz(m.point) for m in com])
        _, joints = _series(d[T.TRUTH_JOINT_STATES.name])
        self.q = np.array([m.position for m in joints])
        _, odom = _series(d[T.TRUTH_BASE_ODOM.name])
        quats = np.array([[o.pose.pose.orientation.x, o.pose.pose.orientation.y,
                           o.pose.pose.orientation.z, o.pose.pose.orientation.w] for o in odom])
        self.attitude_error = np.array([np.linalg.norm(quat_to_rotvec(attitude_error(quats[0], q)))
                                        for q in quats])
        _, est = _series(d[T.OBSERVER_CONTACT.name])
        isolated = [k for k, m in enumerate(est) if m.header.frame_id != "none"]
        self.f_hat = _xyz(est[isolated[0]].wrench.force) if isolated else np.zeros(3)


#: [s] The run without reaction, cut short: by then it has hit the obstacle twice (from
#: 4.19 s and 4.55 s), its peak force is reached and its impulse is 25 times the reaction
#: run's, all that its assertions read (test_scenarios_loop runs both to 16 s through the same
#: stages); the reaction run needs its 16 s (HOLD from 12.3 s, the CoM's escape).
NO_REACTION_DURATION = 6.0


def launch(scenario: str, tmp: Path, *options: str) -> Run:
    bag = tmp / scenario
    code, out = run_launch(str(CONFIG_DIR / "scenarios" / f"{scenario}.yaml"), "--bag", str(bag),
                           *options)
    assert code == 0, out[-5000:]
    return Run(bag, out)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("collision")
    return launch("collision_reaction", tmp), launch(
        "collision_no_reaction", tmp, "--set", f"scenario.duration={NO_REACTION_DURATION}")


def test_both_runs_complete_in_lockstep(runs):
    r, n = runs
    assert "scenario end at t=16.000 s: 3200 ticks" in r.log
    assert f"scenario end at t={NO_REACTION_DURATION:.3f} s: " \
           f"{round(NO_REACTION_DURATION * 200)} ticks" in n.log
    for run in runs:
        assert "lockstep timeouts 0" in run.log


def test_reaction_detects_escapes_and_holds(runs):
    r, _ = runs
    assert r.modes == ["NOMINAL", "REACTION", "HOLD"]
    assert r.episodes == 1
    k = r.k_detect
    first_contact = int(np.argmax(r.force > 0))
    print(f"detection delay {(k - first_contact) * DT * 1e3:.0f} ms; isolated force at "
          f"detection {r.f_hat.round(2)} N")
    assert 0 <= k - first_contact <= 10                      # within 50 ms of the impact
    # The CoM moves about Delta_p_tc = 0.6 m away, along the estimated force (Eq. 59).
    moved = r.com[-1] - r.com[k]
    angle = np.degrees(np.arccos(moved @ r.f_hat / np.linalg.norm(moved) / np.linalg.norm(r.f_hat)))
    print(f"CoM moved {np.linalg.norm(moved):.3f} m, {angle:.1f} deg from the force estimate; "
          f"max attitude error {r.attitude_error.max():.4f} rad")
    assert 0.45 <= np.linalg.norm(moved) <= 0.66            # 75-110 % of 0.6 m by t = 16 s
    assert angle < 15.0
    assert r.attitude_error.max() < 0.02                      # [rad] attitude kept (Fig. 10)
    # Joints 1 and 3 carry most of the escape (Fig. 11).
    excursion = np.abs(r.q[-1] - r.q[k])
    print("joint excursions from detection [rad]:", excursion.round(3))
    assert set(np.argsort(excursion)[-2:]) == {0, 2}


def test_without_reaction_the_robot_keeps_pushing(runs):
    r, n = runs
    print(f"peak force {r.peak:.2f} vs {n.peak:.2f} N; impulse {r.impulse:.3f} vs "
          f"{n.impulse:.3f} N s; episodes {r.episodes} vs {n.episodes}")
    assert n.modes == ["NOMINAL"]
    assert n.episodes > 1
    assert r.peak < n.peak and r.impulse < n.impulse
