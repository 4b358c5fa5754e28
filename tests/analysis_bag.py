"""A synthetic bag of known content for the analysis tests (tools/analysis/), no DDS.

The bag is written with ``msgs_py.bag.BagWriter`` from messages built here: three
contact episodes (two on link 5 separated by one contact-free tick, one on
link 6), an observer that detects 2 ticks after the first contact, isolates
one tick later with a known point and a force 10 % short, a WARN false alarm,
a CoM that moves at constant velocity after detection, an attitude and joint
angles given by closed-form functions, thrusts and commanded base forces given
by closed-form functions, three mode changes, a /clock whose publish times
give a real-time factor of 0.25 (tick 0 re-sent as the plant does at start-up),
and a 3D scene every ``SCENE_EVERY`` ticks (the base box, one link, the true
contact arrow while a contact lasts).
The tests check every metric and drawn series against values computed here
independently (scipy's trapezoid, scipy's rotations, the construction).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import Log
from rclpy.serialization import serialize_message
from scipy.spatial.transform import Rotation
from std_msgs.msg import String

from msgs_py import bag, convert
from msgs_py import topics as T
from msgs_py.codecs import MarkersCodec
from sim_bridge.config import CONFIG_DIR
from sim_bridge.signals import Marker

TICK = 5_000_000                     # [ns]
DT = TICK * 1e-9
N = 600                              # ticks 0..599 (3 s)
JOINTS = [f"joint_{i}" for i in range(1, 8)]
WALL0 = 1_700_000_000 * 10**9        # [ns] wall clock of tick 0 (its last copy)
WALL_TICK = 20_000_000               # [ns] wall per tick: real-time factor 0.25
STARTUP = 500_000_000                # [ns] the first copy of tick 0 is this much earlier

EP_A = range(100, 200)               # link_5
EP_B = range(201, 211)               # link_5, after one contact-free tick (200)
EP_C = range(300, 310)               # link_6
DETECT = 102                         # first WARN tick
ISO_5 = range(103, 216)              # observer names link_5 (holds 5 ticks after B)
ISO_6 = range(303, 321)              # observer names link_6
WARN = set(range(102, 251)) | set(range(302, 331)) | {400, 401}   # 400, 401: false alarms
F_A = np.array([1.0, -3.0, 0.5])     # [N]
F_C = np.array([0.0, 2.0, 0.0])
P5 = np.array([0.01, 0.02, 0.095])   # [m] true point in link_5
P6 = np.array([0.0, 0.03, 0.05])
V_COM = np.array([0.01, -0.05, 0.002])   # [m/s] CoM velocity after detection
P_COM0 = np.array([0.02, 0.0, 0.079])
P_BASE = np.array([0.1, -0.2, 0.05])     # [m] base origin in world (fixed)
Q0 = Rotation.from_euler("xyz", [0.3, -0.2, 1.0])   # initial attitude (not identity)
Q_JOINT0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0])
AMP_JOINT = np.array([0.26, 0.01, 0.14, 0.0, 0.05, -0.02, 0.03])
MODES = ((0, "NOMINAL"), (103, "REACTION"), (450, "HOLD"))
SCENE_EVERY = 8                      # ticks between /scene/markers (25 Hz)
K_M = 20.0                           # config/observer.yaml (transient 5/K_m = 50 ticks)

_UNITS = yaml.safe_load((CONFIG_DIR / "actuators.yaml").read_text())[
    "/**"]["ros__parameters"]["actuators"]["thrusters"]["units"]
THRUSTERS = list(_UNITS)                                              # thruster_1..12
THRUSTER_POS = np.array([_UNITS[n]["position"] for n in THRUSTERS])    # (12, 3) [m] base
THRUSTER_DIR = np.array([_UNITS[n]["direction"] for n in THRUSTERS])   # (12, 3) base


# ------------------------------------------------------------------ the run
def true_force(k: int) -> tuple[str, np.ndarray]:
    if k in EP_A:
        return "link_5", F_A * (1.0 + 0.5 * math.sin(0.1 * k))
    if k in EP_B:
        return "link_5", 0.5 * F_A
    if k in EP_C:
        return "link_6", F_C * (1.0 + 0.01 * (k - 300))
    return "none", np.zeros(3)


def point_error(k: int) -> np.ndarray:
    """Observer point minus true point on link_5: 2 cm in the transient, then 0..4 mm."""
    if k < 150:
        return np.array([0.02, 0.0, 0.0])
    return np.array([0.0, 0.001 * (k % 5), 0.0])


def observer(k: int) -> tuple[str, np.ndarray, np.ndarray]:
    """(isolated link, estimated force, estimated point)."""
    link, f = true_force(k)
    if k in ISO_5:
        f_hat = 0.9 * f if link != "none" else 0.9 * 0.5 * F_A
        return "link_5", f_hat, P5 + point_error(k)
    if k in ISO_6:
        return "link_6", (0.9 * f if link != "none" else 0.9 * F_C), P6 + [0.01, 0.0, 0.0]
    if k == DETECT:
        return "none", np.array([0.1, 0.2, 0.3]), np.zeros(3)
    return "none", np.zeros(3), np.zeros(3)


def euler_err(k: int) -> np.ndarray:
    """(roll, pitch, yaw) [rad] of R_0^T R(t_k)."""
    return np.array([0.01 * math.sin(0.02 * k), 0.02 * k / N, -0.005 * (k > DETECT)])


def attitude(k: int) -> Rotation:
    return Q0 * Rotation.from_euler("xyz", euler_err(k))


def com(k: int) -> np.ndarray:
    return P_COM0 + V_COM * max(0, k - DETECT) * DT


def joints(k: int) -> np.ndarray:
    return Q_JOINT0 + AMP_JOINT * math.sin(0.01 * max(0, k - 50))


def residuals(k: int) -> tuple[np.ndarray, np.ndarray]:
    m = np.array([0.05 * math.sin(0.3 * k), 0.02 * math.cos(0.1 * k), 0.01])
    tau = 0.01 * np.arange(1, 8) * math.sin(0.05 * k)
    return m, tau


def thrust(k: int) -> np.ndarray:
    """(12,) [N] actual thrust: each thruster a shifted half-wave, every one at its own phase."""
    return np.maximum(0.0, 4.0 * np.sin(0.07 * k + np.arange(12)))


def base_force_command(k: int) -> np.ndarray:
    """[N] commanded f_b in base (/actuators/base_wrench) stamped k."""
    return np.array([0.5 * math.sin(0.02 * k), -0.3, 0.1 * math.cos(0.03 * k)])


def status(ns: int, warn: bool) -> DiagnosticArray:
    st = DiagnosticStatus(name="collision_observer", hardware_id="freeflyer",
                          level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK,
                          message="contact" if warn else "no contact",
                          values=[KeyValue(key="m_ext_c.x", value="0.6")] if warn else [])
    if warn and ns >= 110 * TICK:
        st.values.append(KeyValue(key="tau_ext_star.joint_3", value="0.7"))
    msg = DiagnosticArray(status=[st])
    msg.header.stamp = convert.stamp(ns)
    return msg


def tick_messages(k: int, ns: int) -> dict[str, object]:
    """The messages of tick ``k`` of the construction, stamped ``ns``."""
    link, f = true_force(k)
    iso, f_hat, p_hat = observer(k)
    m, tau = residuals(k)
    true_point = P5 if link == "link_5" else P6 if link == "link_6" else np.zeros(3)
    return {
        T.CLOCK.name: convert.clock_msg(ns),
        T.TRUTH_CONTACT.name: convert.wrench_msg(ns, link, f),
        T.TRUTH_CONTACT_POINT.name: convert.point_msg(ns, link, true_point),
        T.TRUTH_COM.name: convert.point_msg(ns, "world", com(k)),
        T.TRUTH_BASE_ODOM.name: convert.odometry_msg(ns, P_BASE, attitude(k).as_quat(),
                                                     np.zeros(3), np.zeros(3)),
        T.TRUTH_JOINT_STATES.name: convert.joint_state_msg(ns, JOINTS, joints(k), np.zeros(7),
                                                           np.zeros(7)),
        T.TRUTH_THRUSTERS.name: convert.joint_state_msg(ns, THRUSTERS, effort=thrust(k)),
        T.ACTUATORS_BASE_WRENCH.name: convert.wrench_msg(ns, "base", base_force_command(k)),
        T.OBSERVER_STATUS.name: status(ns, k in WARN),
        T.OBSERVER_CONTACT.name: convert.wrench_msg(ns, iso, f_hat),
        T.OBSERVER_CONTACT_POINT.name: convert.point_msg(ns, iso, p_hat),
        T.OBSERVER_RESIDUAL_MOMENTUM.name: convert.vector_msg(ns, "base", m),
        T.OBSERVER_RESIDUAL_JOINTS.name: convert.joint_state_msg(ns, JOINTS, effort=tau),
    }


TOPICS = (T.CLOCK, T.TRUTH_CONTACT, T.TRUTH_CONTACT_POINT, T.TRUTH_COM, T.TRUTH_BASE_ODOM,
          T.TRUTH_JOINT_STATES, T.TRUTH_THRUSTERS, T.ACTUATORS_BASE_WRENCH, T.OBSERVER_STATUS,
          T.OBSERVER_CONTACT, T.OBSERVER_CONTACT_POINT, T.OBSERVER_RESIDUAL_MOMENTUM,
          T.OBSERVER_RESIDUAL_JOINTS, T.CONTROL_MODE)


def write_bag(path: Path, chunk_size: int = bag.DEFAULT_CHUNK_SIZE, scenario: str = "synthetic",
              ticks=None, shift: int = 0, **writer_options) -> Path:
    """Ticks ``ticks`` (default 0..N-1) of the construction, tick k stamped k + ``shift``;
    ``writer_options`` for the BagWriter (splitting ...)."""
    ticks = range(N) if ticks is None else ticks
    with bag.BagWriter(path, chunk_size=chunk_size, **writer_options) as w:
        ch = {t.name: w.add_topic(t.name, t.type_name, [t.qos])
              for t in TOPICS + (T.SCENE_MARKERS,)}
        ch["/rosout"] = w.add_topic("/rosout", "rcl_interfaces/msg/Log")
        log = Log(name="plant", msg=f"scenario '{scenario}' (3 s), mode lockstep, 200 Hz ticks")
        w.write(ch["/rosout"], 0, serialize_message(log), WALL0 - STARTUP)
        modes = dict(MODES)
        for k in ticks:
            ns = (k + shift) * TICK
            wall = WALL0 + (k + shift) * WALL_TICK
            msgs = tick_messages(k, ns)
            copies = 2 if ns == 0 else 1                # tick 0 re-sent at start-up
            for c in range(copies):
                pub = wall - STARTUP if copies == 2 and c == 0 else wall
                for topic, msg in msgs.items():
                    w.write(ch[topic], ns, serialize_message(msg), pub)
            if k in modes:
                w.write(ch[T.CONTROL_MODE.name], ns, serialize_message(String(data=modes[k])),
                        wall)
            if k % SCENE_EVERY == 0:
                w.write(ch[T.SCENE_MARKERS.name], ns, MARKERS.encode(ns, scene(k)), wall)
    return path


MARKERS = MarkersCodec()


def scene(k: int) -> tuple[Marker, ...]:
    """Tick k's /scene/markers: the base box, link 5 as a cylinder, and while a contact lasts
    the true force as an arrow ending at a point above the base."""
    q = Q0.as_quat()
    out = [Marker("base", 0, "cube", P_BASE, q, np.array([1.2, 1.2, 1.2]), (0.8, 0.7, 0.3, 1.0)),
           Marker("link_5", 0, "cylinder", P_BASE + [0.0, 0.0, 1.0], q,
                  np.array([0.1, 0.1, 0.19]), (0.6, 0.6, 0.7, 1.0))]
    body, f = true_force(k)
    if body != "none":
        head = P_BASE + np.array([0.0, 0.0, 1.0])
        out.append(Marker("contact_true", 0, "arrow", np.zeros(3), np.array([0, 0, 0, 1.0]),
                          np.array([0.01, 0.02, 0.02]), (1.0, 0.1, 0.1, 1.0),
                          np.array([head - 0.05 * f, head])))
    return tuple(out)


# ------------------------------------------------------------ expected values
def contact_ticks() -> list[int]:
    return [k for k in range(N) if true_force(k)[0] != "none"]


def force_norms(ticks=range(N)) -> np.ndarray:
    return np.array([np.linalg.norm(true_force(k)[1]) for k in ticks])


def t_of(k: int) -> float:
    return k * DT


def thruster_part(ticks=range(N)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(f_thr, r, f_b), each (n, 3), of the tools/analysis/thrusters.py docstring, from the
    construction (the thruster wrench map written out from config/actuators.yaml)."""
    ticks = list(ticks)
    f_thr = np.array([THRUSTER_DIR.T @ thrust(k) for k in ticks])
    m_thr = np.array([np.cross(THRUSTER_POS, THRUSTER_DIR).T @ thrust(k) for k in ticks])
    p_bc = np.array([attitude(k).inv().apply(com(k) - P_BASE) for k in ticks])
    f_b = np.array([base_force_command(k) for k in ticks])
    a = math.exp(-K_M * DT)
    r = np.zeros((len(ticks), 3))
    for j in range(1, len(ticks)):
        step = f_b[j - 1]                               # the command held over the step
        dm = [m_thr[i] - np.cross(p_bc[i], f_thr[i] - step) for i in (j - 1, j)]
        r[j] = a * r[j - 1] + (1 - a) * 0.5 * (dm[0] + dm[1])
    return f_thr, r, f_b
