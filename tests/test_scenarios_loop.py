"""The paper's scenarios through the stages in one loop (tools/loop.py), no DDS (Basilisk style).

The same stages as the graph's nodes (nodes/wiring.py), tick by tick as the
lockstep graph runs them, all noise and actuator non-idealities on; the
assertions are the paper's results, as tests/test_collision.py and
tests/test_observer_validation.py check them on the real graph's bags:

* Sect. VI.C.1 (observer_validation): a constant force on link 5 is detected
  within 4 ticks, isolated on link 5 within the paper's 1.4 cm, and no alarm
  0.3 s after it ends;
* Sect. VI.C.2 (collision_reaction / collision_no_reaction, Fig. 6, 9-11):
  with the reaction, one contact episode, detection within 50 ms of the
  impact, NOMINAL -> REACTION -> HOLD, the CoM moved 75-110 % of Delta_p_tc
  along the force estimate with the attitude kept, joints 1 and 3 carrying
  the escape; without it the robot keeps pushing (more episodes, a higher
  peak and impulse).
"""
from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from sim_bridge.rotations import attitude_error, quat_to_rotvec
from tools.loop import Loop

DT = 0.005
SCENARIOS = CONFIG_DIR / "scenarios"


def run_loop(name: str) -> dict[str, list]:
    """Every tick's payload of each topic (None where a topic had none that tick)."""
    series: dict[str, list] = defaultdict(list)
    topics = [t.name for t in T.CATALOG.values()]

    def on_tick(ns, payloads):
        series["t"].append(ns * 1e-9)
        for name in topics:
            series[name].append(payloads.get(name))
    Loop(SCENARIOS / f"{name}.yaml").run(on_tick)
    return series


class Metrics:
    """The collision scenario's figures from a loop's series."""

    def __init__(self, s: dict[str, list]):
        self.force = np.array([np.linalg.norm(w.force) for w in s[T.TRUTH_CONTACT.name]])
        on = self.force > 0.0
        self.episodes = int(on[0]) + int(np.sum(on[1:] & ~on[:-1]))
        self.peak, self.impulse = float(self.force.max()), float(self.force.sum() * DT)
        self.modes = [m for m in s[T.CONTROL_MODE.name] if m is not None]
        detected = [k for k, st in enumerate(s[T.OBSERVER_STATUS.name]) if st.contact]
        self.k_detect = detected[0] if detected else None
        self.com = np.array(s[T.TRUTH_COM.name])
        self.q = np.array([j.position for j in s[T.TRUTH_JOINT_STATES.name]])
        quats = [o.q_tb for o in s[T.TRUTH_BASE_ODOM.name]]
        self.attitude_error = np.array([np.linalg.norm(quat_to_rotvec(attitude_error(quats[0], q)))
                                        for q in quats])
        estimates = s[T.OBSERVER_CONTACT.name]
        isolated = [k for k, w in enumerate(estimates) if w.frame != "none"]
        self.f_hat = estimates[isolated[0]].force if isolated else np.zeros(3)


@pytest.fixture(scope="module")
def collision():
    return Metrics(run_loop("collision_reaction")), Metrics(run_loop("collision_no_reaction"))


def test_reaction_detects_escapes_and_holds(collision):
    r, _ = collision
    assert r.modes == ["REACTION", "HOLD"]        # changes from the initial NOMINAL
    assert r.episodes == 1
    first_contact = int(np.argmax(r.force > 0))
    assert 0 <= r.k_detect - first_contact <= 10          # within 50 ms of the impact
    moved = r.com[-1] - r.com[r.k_detect]
    angle = np.degrees(np.arccos(moved @ r.f_hat / np.linalg.norm(moved)
                                 / np.linalg.norm(r.f_hat)))
    print(f"detection delay {(r.k_detect - first_contact) * DT * 1e3:.0f} ms; CoM moved "
          f"{np.linalg.norm(moved):.3f} m, {angle:.1f} deg from the force estimate")
    assert 0.45 <= np.linalg.norm(moved) <= 0.66          # 75-110 % of 0.6 m by t = 16 s
    assert angle < 15.0
    assert r.attitude_error.max() < 0.02                    # [rad] attitude kept (Fig. 10)
    excursion = np.abs(r.q[-1] - r.q[r.k_detect])
    assert set(np.argsort(excursion)[-2:]) == {0, 2}        # joints 1 and 3 (Fig. 11)


def test_without_reaction_the_robot_keeps_pushing(collision):
    r, n = collision
    print(f"peak force {r.peak:.2f} vs {n.peak:.2f} N; impulse {r.impulse:.3f} vs "
          f"{n.impulse:.3f} N s; episodes {r.episodes} vs {n.episodes}")
    assert n.modes == [] and n.episodes > 1
    assert r.peak < n.peak and r.impulse < n.impulse


def test_observer_validation_within_the_papers_figures():
    s = run_loop("observer_validation")
    t = np.array(s["t"])
    detected = t[[st.contact for st in s[T.OBSERVER_STATUS.name]]]
    assert 1.5 <= detected[0] <= 1.52 and detected.max() < 2.5 + 0.3
    errors = []
    for k in np.flatnonzero((t >= 1.5 + 0.25) & (t < 2.5)):     # after 5/K of the step
        est, true = s[T.OBSERVER_CONTACT_POINT.name][k], s[T.TRUTH_CONTACT_POINT.name][k]
        assert est.frame == true.frame == "link_5", (t[k], est.frame)
        errors.append(np.linalg.norm(est.v - true.v))
    print(f"isolation error max {max(errors) * 100:.2f} cm, median "
          f"{np.median(errors) * 100:.2f} cm")
    assert max(errors) < 0.014                                  # the paper's 1.4 cm
