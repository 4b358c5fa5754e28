"""``freeflyer analyze BAG [--out DIR] [--compare OTHER_BAG]``: metrics and the paper's figures.

Reads a recorded bag (rosbag2 directory or ``.mcap``), truth topics included
(this is analysis, not flight software), and writes into ``DIR`` (default
``<bag>_analysis/``):

* ``metrics.json``: the metrics below, SI units, the unit in each key's suffix;
* ``report.md``: the scenario, the metrics with units, the figures;
* ``fig4_contact_force.png`` (estimated vs true force components, Fig. 4),
  ``fig6_contact_force_norm.png`` (|f| over time; with ``--compare`` the other
  run overlaid, Fig. 6), ``fig7a_residual_momentum.png`` and
  ``fig7b_residual_joints.png`` (residuals and the Eq. 22 thresholds as red
  dashed lines, Fig. 7), ``fig9_com.png`` (Fig. 9), ``fig10_attitude_error.png``
  (Fig. 10), ``fig11_joints.png`` (Fig. 11).

Progress goes to stderr, a line per stage. Exit code 0; 1 when the bag is
damaged (truncated: what is readable is analysed, one line says what was
lost, as ``freeflyer info`` does); 2 with a one-line error when the path is
not a bag or holds no readable simulation time.

Samples
-------
Every stamped topic is de-duplicated by ``header.stamp`` (the plant re-sends
tick 0 at start-up; the first copy's values are kept, the last copy's publish
time) and sorted by stamp. Times are simulation time (the plant starts at
t = 0). A recorder that joined late misses the first ticks: the "initial"
values below are then those of the first recorded sample, and the report says
when the truth series start. A *tick* is the median stamp spacing of
``/truth/contact``.

Metric definitions
------------------
* **contact tick**: a ``/truth/contact`` sample with ``frame_id != none``
  (the plant's convention: ``none`` with a zero force when there is no contact).
* **first contact** t_c: the first contact tick. **detection** t_d: the first
  ``/observer/status`` sample whose level is not OK (WARN) and that names residual
  components (a WARN naming only a ``sensor_fault`` is not a detection). **detection delay**
  = t_d - t_c (negative: a WARN before any true contact, flagged as a false
  alarm); the status key/values name the residual components above threshold
  (at detection, and all seen during the run). **false-alarm ticks**: WARN samples outside every
  [episode start, episode end + 5/K_m] window; 5/K_m is the residual decay
  (Eq. 21, K_m of ``config/observer.yaml``).
* **episodes**: maximal runs of consecutive contact ticks; two runs separated
  by contact-free ticks are one episode only if the gap (time from the last
  contact tick of one to the first of the next, minus one tick) is at most
  ``merge_gap`` seconds (default 0: any contact-free tick separates two
  episodes). Duration of an episode = (last - first) + one tick.
* **peak force** = max |f| over the contact ticks; **impulse** = the integral
  of |f| dt by the trapezoid rule over every ``/truth/contact`` sample (|f| = 0
  outside contact); per episode over the trapezoid segments touching its ticks
  (the per-episode impulses sum to the total).
* **isolated links**: the ``frame_id`` values of ``/observer/contact_point``
  other than ``none``, with their tick counts; first isolation time and link;
  **correct-link ticks**: contact ticks where the observer names the true link.
* **contact-point error** = |p_obs - p_true| (both in the link frame), and
  **force error** = |f_obs - f_true| / |f_true| (``/observer/contact`` vs
  ``/truth/contact``, world), over the ticks where the observer and the truth
  name the same link and at least 5/K_m after the start of the current
  episode (the residual transient); max and mean. The same over all matched
  ticks (no transient cut: ``..._all_matched``). An impact shorter than 5/K_m
  leaves no tick after the transient; ``point_error_m_vs_episode_mean`` then
  says how well the point was isolated: |p_obs - mean true point of the
  episode| for the observer ticks naming the episode's link in
  [episode start, episode end + 5/K_m] (the isolator holds its point over the
  episode).
* **CoM displacement**: p_c(end) - p_c(t_ref) of ``/truth/com``, with t_ref =
  t_d (t_c without detection or when t_d < t_c); its norm, its largest
  excursion max |p_c(t) - p_c(t_ref)|, and the **angle** between it and the
  estimated contact force at detection: ``/observer/contact`` at the first
  tick at or after t_d that names a link (the Eq. 25 estimate, which the
  controller freezes into the escape point of Eq. 59; the detection tick's
  own value, often the not-yet-isolated Eq. 20a residual, if no link is ever
  named). Also reported: the angle to the detection tick's value
  (``..._detection_tick_...``) and to the true force at t_c.
* **attitude error**: the rotation R_0^T R_tb(t) from the first
  ``/truth/base_odom`` orientation, as roll-pitch-yaw Euler angles
  (R = Rz(yaw) Ry(pitch) Rx(roll), ``sim_bridge.rotations``); max |angle| per
  axis and the max rotation angle, over the run and after t_ref.
* **joint excursions**: per joint, max |q_i(t) - q_i(t_ref)| over t >= t_ref
  (``/truth/joint_states``), and the final q_i(end) - q_i(t_ref).
* **modes**: ``/control/mode`` changes (time = the bag's log time: the
  simulation time when the recorder got it, 0 for the latched first one).
* **real-time factor** = simulated span / wall span of ``/clock`` (wall times:
  the bag's publish times, DDS source timestamps; the run starts at the last
  copy of the first recorded tick, so the start-up wait is not counted;
  including it: ``wall_with_startup_s``).
"""
from __future__ import annotations

import json
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from msgs_py import topics as T
from msgs_py.bag import BagError, iter_messages
from msgs_py.convert import stamp_ns
from sim_bridge.config import CONFIG_DIR
from sim_bridge.rotations import attitude_error, quat_to_euler_xyz
from sim_bridge.schema import JOINT_NAMES

ROSOUT = "/rosout"                     # rcl's log topic (the plant logs the scenario name there)
_SCENARIO_LOG = re.compile(r"scenario '([^']+)'")
_NONE = "none"

READ_TOPICS = (T.CLOCK, T.TRUTH_CONTACT, T.TRUTH_CONTACT_POINT, T.TRUTH_COM, T.TRUTH_BASE_ODOM,
               T.TRUTH_JOINT_STATES, T.OBSERVER_STATUS, T.OBSERVER_CONTACT,
               T.OBSERVER_CONTACT_POINT, T.OBSERVER_RESIDUAL_MOMENTUM,
               T.OBSERVER_RESIDUAL_JOINTS, T.CONTROL_MODE)

FIGURES = {
    "fig4": "fig4_contact_force.png",
    "fig6": "fig6_contact_force_norm.png",
    "fig7a": "fig7a_residual_momentum.png",
    "fig7b": "fig7b_residual_joints.png",
    "fig9": "fig9_com.png",
    "fig10": "fig10_attitude_error.png",
    "fig11": "fig11_joints.png",
}


class AnalysisError(Exception):
    """The bag holds too little to analyse (one-line message)."""


# ====================================================================== data
@dataclass
class Series:
    """One topic, de-duplicated by stamp and sorted: ``ns`` (n,), ``v`` (n, k)."""

    ns: np.ndarray                       # int64 [ns] simulation time (header stamp)
    v: np.ndarray                        # float (n, k)
    frames: np.ndarray | None = None     # (n,) str: header.frame_id
    pub_ns: np.ndarray | None = None     # int64 (n,) publish time of the last copy [ns wall]
    pub_first_ns: int = 0                # publish time of the very first message [ns wall]

    def __len__(self) -> int:
        return len(self.ns)

    def index(self, ns: int) -> int | None:
        """Index of the sample stamped exactly ``ns``, or None."""
        i = int(np.searchsorted(self.ns, ns))
        return i if i < len(self.ns) and self.ns[i] == ns else None

    def at_or_after(self, ns: int) -> int | None:
        i = int(np.searchsorted(self.ns, ns))
        return i if i < len(self.ns) else None


def _empty(k: int) -> Series:
    return Series(np.zeros(0, dtype=np.int64), np.zeros((0, k)), np.zeros(0, dtype=object),
                  np.zeros(0, dtype=np.int64))


@dataclass
class Status:
    ns: np.ndarray          # int64 (n,)
    warn: np.ndarray        # bool (n,): level != OK
    message: list[str]
    keys: list[list[str]]   # components above threshold


@dataclass
class Run:
    """What a bag holds for the analysis (every series de-duplicated and sorted)."""

    bag: Path
    scenario: str
    t0_ns: int
    tick_ns: int
    clock: Series
    contact: Series          # /truth/contact force (n, 3), frames = link or none
    contact_point: Series    # /truth/contact_point (n, 3) in the link frame
    com: Series              # /truth/com (n, 3) world
    base_q: Series           # /truth/base_odom orientation (n, 4) x, y, z, w
    joints: Series           # /truth/joint_states position (n, 7)
    status: Status
    obs_contact: Series      # /observer/contact (n, 3) world, frames = isolated link
    obs_point: Series        # /observer/contact_point (n, 3) link frame
    res_m: Series            # /observer/residual_momentum (n, 3)
    res_tau: Series          # /observer/residual_joints effort (n, 7)
    modes: list[tuple[int, str]]
    problems: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)   # topics with no message

    def t(self, ns) -> np.ndarray | float:
        """Seconds since the run's start."""
        return (np.asarray(ns, dtype=np.int64) - self.t0_ns) * 1e-9


class _Collector:
    """Accumulates one topic's samples keyed by stamp (first copy's values)."""

    def __init__(self, k: int, frames: bool):
        self.k, self.has_frames = k, frames
        self.values: dict[int, tuple] = {}
        self.pub_last: dict[int, int] = {}
        self.pub_first = 0

    def add(self, ns: int, values, frame: str | None, pub: int) -> None:
        if not self.values and not self.pub_first:
            self.pub_first = pub
        if ns not in self.values:
            self.values[ns] = (values, frame)
        self.pub_last[ns] = pub

    def series(self) -> Series:
        if not self.values:
            return _empty(self.k)
        keys = sorted(self.values)
        v = np.array([self.values[k][0] for k in keys], dtype=float).reshape(len(keys), self.k)
        frames = (np.array([self.values[k][1] for k in keys], dtype=object) if self.has_frames
                  else None)
        return Series(np.array(keys, dtype=np.int64), v, frames,
                      np.array([self.pub_last[k] for k in keys], dtype=np.int64), self.pub_first)


def _xyz(v) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _joint_values(msg, field_name: str) -> list[float]:
    """``field_name`` of a JointState in JOINT_NAMES order (NaN for a missing joint)."""
    values = list(getattr(msg, field_name))
    names = list(msg.name)
    out = []
    for n in JOINT_NAMES:
        i = names.index(n) if n in names else -1
        out.append(float(values[i]) if 0 <= i < len(values) else math.nan)
    return out


def load_run(bag: str | Path, progress: Callable[[str], None] = lambda s: None) -> Run:
    """Read the topics of the analysis from ``bag`` (what is readable of a damaged one).

    Raises :class:`BagError` if ``bag`` is not a bag, :class:`AnalysisError`
    if no simulation time can be read from it.
    """
    bag = Path(bag)
    problems: list[str] = []
    c = {t.name: _Collector(3, True) for t in (T.TRUTH_CONTACT, T.TRUTH_CONTACT_POINT,
                                                T.OBSERVER_CONTACT, T.OBSERVER_CONTACT_POINT)}
    c[T.CLOCK.name] = _Collector(1, False)
    c[T.TRUTH_COM.name] = _Collector(3, False)
    c[T.TRUTH_BASE_ODOM.name] = _Collector(4, False)
    c[T.TRUTH_JOINT_STATES.name] = _Collector(len(JOINT_NAMES), False)
    c[T.OBSERVER_RESIDUAL_MOMENTUM.name] = _Collector(3, False)
    c[T.OBSERVER_RESIDUAL_JOINTS.name] = _Collector(len(JOINT_NAMES), False)
    status: dict[int, tuple[bool, str, list[str]]] = {}
    modes: list[tuple[int, str]] = []
    scenario = ""
    counts: dict[str, int] = {t.name: 0 for t in READ_TOPICS}
    names = [t.name for t in READ_TOPICS] + [ROSOUT]
    n = 0
    for m in iter_messages(bag, names, problems=problems):
        n += 1
        if n % 20000 == 0:
            progress(f"read {n} messages (t = {m.log_time * 1e-9:.2f} s)")
        topic, msg, pub = m.topic, m.msg, m.publish_time
        if topic in counts:
            counts[topic] += 1
        if topic == ROSOUT:
            hit = _SCENARIO_LOG.search(msg.msg) if not scenario else None
            if hit and msg.name.endswith("plant"):
                scenario = hit.group(1)
            continue
        if topic == T.CLOCK.name:
            ns = stamp_ns(msg.clock)
            c[topic].add(ns, (ns * 1e-9,), None, pub)
            continue
        if topic == T.CONTROL_MODE.name:
            if not modes or modes[-1][1] != msg.data:
                modes.append((m.log_time, msg.data))
            continue
        ns = stamp_ns(msg.header.stamp)
        frame = msg.header.frame_id
        if topic in (T.TRUTH_CONTACT.name, T.OBSERVER_CONTACT.name):
            c[topic].add(ns, _xyz(msg.wrench.force), frame, pub)
        elif topic in (T.TRUTH_CONTACT_POINT.name, T.OBSERVER_CONTACT_POINT.name, T.TRUTH_COM.name):
            c[topic].add(ns, _xyz(msg.point), frame, pub)
        elif topic == T.TRUTH_BASE_ODOM.name:
            o = msg.pose.pose.orientation
            c[topic].add(ns, (o.x, o.y, o.z, o.w), None, pub)
        elif topic == T.TRUTH_JOINT_STATES.name:
            c[topic].add(ns, _joint_values(msg, "position"), None, pub)
        elif topic == T.OBSERVER_RESIDUAL_MOMENTUM.name:
            c[topic].add(ns, _xyz(msg.vector), None, pub)
        elif topic == T.OBSERVER_RESIDUAL_JOINTS.name:
            c[topic].add(ns, _joint_values(msg, "effort"), None, pub)
        elif topic == T.OBSERVER_STATUS.name and ns not in status:
            st = next((s for s in msg.status if s.name == "collision_observer"),
                      msg.status[0] if msg.status else None)
            if st is not None:
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                keys = [kv.key for kv in st.values]
                # A WARN that lists no residual component is a sensor fault, not a detection.
                contact = level != 0 and (not keys or any(
                    k.startswith(("m_ext_c.", "tau_ext_star.")) for k in keys))
                status[ns] = (contact, st.message, keys)
    progress(f"read {n} messages")
    s = {k: col.series() for k, col in c.items()}
    clock = s[T.CLOCK.name]
    starts = [x.ns[0] for x in s.values() if len(x)] + sorted(status)[:1]
    if not starts:
        raise AnalysisError(f"{bag}: no simulation-time message readable"
                            + (f" ({problems[0]})" if problems else ""))
    t0 = 0                      # simulation time: the plant starts at 0
    contact = s[T.TRUTH_CONTACT.name]
    ref = contact if len(contact) > 1 else clock
    tick = int(np.median(np.diff(ref.ns))) if len(ref) > 1 else 5_000_000
    keys = sorted(status)
    st = Status(np.array(keys, dtype=np.int64), np.array([status[k][0] for k in keys], bool),
                [status[k][1] for k in keys], [status[k][2] for k in keys])
    return Run(bag=bag, scenario=scenario or _name_from_path(bag), t0_ns=t0, tick_ns=tick,
               clock=clock, contact=contact, contact_point=s[T.TRUTH_CONTACT_POINT.name],
               com=s[T.TRUTH_COM.name], base_q=s[T.TRUTH_BASE_ODOM.name],
               joints=s[T.TRUTH_JOINT_STATES.name], status=st,
               obs_contact=s[T.OBSERVER_CONTACT.name], obs_point=s[T.OBSERVER_CONTACT_POINT.name],
               res_m=s[T.OBSERVER_RESIDUAL_MOMENTUM.name],
               res_tau=s[T.OBSERVER_RESIDUAL_JOINTS.name], modes=modes, problems=problems,
               missing=[k for k, v in counts.items() if v == 0])


def _name_from_path(bag: Path) -> str:
    return bag.stem if bag.suffix == ".mcap" else bag.name


# ============================================================= observer cfg
@dataclass(frozen=True)
class ObserverParams:
    K_m: float                  # [1/s]
    threshold_m: np.ndarray     # (3,) [N m]
    threshold_tau: np.ndarray   # (7,) [N m]
    source: str


def _display(path: str | Path) -> str:
    """``path`` relative to the repository when it is inside it (reports stay portable)."""
    try:
        return str(Path(path).resolve().relative_to(CONFIG_DIR.parent))
    except ValueError:
        return str(path)


def observer_params(path: str | Path = CONFIG_DIR / "observer.yaml") -> ObserverParams:
    from flight.observer import load_observer
    cfg = load_observer(path)
    return ObserverParams(cfg.K_m, np.asarray(cfg.threshold_m, float),
                          np.asarray(cfg.threshold_tau, float), _display(path))


# ================================================================== metrics
@dataclass(frozen=True)
class Episode:
    first: int     # index into run.contact of the first contact tick
    last: int      # index of the last contact tick


def contact_mask(run: Run) -> np.ndarray:
    f = run.contact.frames
    return np.array([fr != _NONE for fr in f], bool) if f is not None else np.zeros(0, bool)


def episodes(run: Run, merge_gap: float = 0.0) -> list[Episode]:
    """Maximal runs of consecutive contact ticks, runs merged when the contact-free gap
    (time between them minus one tick) is <= ``merge_gap`` [s] (see the module doc)."""
    mask = contact_mask(run)
    ns = run.contact.ns
    idx = np.flatnonzero(mask)
    out: list[Episode] = []
    tol = run.tick_ns // 2
    for i in idx:
        if out:
            prev = out[-1].last
            consecutive = (i == prev + 1) and (ns[i] - ns[prev] <= run.tick_ns + tol)
            gap_s = (ns[i] - ns[prev] - run.tick_ns) * 1e-9
            if consecutive or gap_s <= merge_gap + 1e-12:
                out[-1] = Episode(out[-1].first, int(i))
                continue
        out.append(Episode(int(i), int(i)))
    return out


def _force_norm(run: Run) -> np.ndarray:
    """|f| of every /truth/contact sample, 0 where frame_id = none."""
    if not len(run.contact):
        return np.zeros(0)
    return np.where(contact_mask(run), np.linalg.norm(run.contact.v, axis=1), 0.0)


def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    if len(y) < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def _segment_impulse(fn: np.ndarray, t: np.ndarray, ep: Episode) -> float:
    """Trapezoid segments [k, k+1] touching the episode's ticks (k+1 >= first, k <= last)."""
    lo, hi = max(ep.first - 1, 0), min(ep.last + 1, len(fn) - 1)
    return _trapezoid(fn[lo:hi + 1], t[lo:hi + 1])


def _first_warn(run: Run) -> int | None:
    w = np.flatnonzero(run.status.warn)
    return int(w[0]) if len(w) else None


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float | None:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-12 or nb < 1e-12:
        return None
    return math.degrees(math.acos(float(np.clip(a @ b / (na * nb), -1.0, 1.0))))


def _stats(x: np.ndarray) -> dict:
    if not len(x):
        return {"max": None, "mean": None, "samples": 0}
    return {"max": float(np.max(x)), "mean": float(np.mean(x)), "samples": int(len(x))}


def contact_metrics(run: Run, merge_gap: float = 0.0) -> dict:
    t = run.t(run.contact.ns)
    fn = _force_norm(run)
    eps = episodes(run, merge_gap)
    mask = contact_mask(run)
    out = {"merge_gap_s": merge_gap, "tick_s": run.tick_ns * 1e-9, "episodes": len(eps),
           "contact_ticks": int(mask.sum()), "peak_force_N": None, "peak_time_s": None,
           "peak_link": None, "impulse_Ns": _trapezoid(fn, t), "first_contact_s": None,
           "first_contact_link": None, "links": {}, "episode_list": []}
    if not eps:
        return out
    k = int(np.argmax(fn))
    out.update(peak_force_N=float(fn[k]), peak_time_s=float(t[k]),
               peak_link=str(run.contact.frames[k]), first_contact_s=float(t[eps[0].first]),
               first_contact_link=str(run.contact.frames[eps[0].first]))
    links, counts = np.unique(run.contact.frames[mask].astype(str), return_counts=True)
    out["links"] = {str(a): int(b) for a, b in zip(links, counts)}
    for ep in eps:
        sl = slice(ep.first, ep.last + 1)
        out["episode_list"].append({
            "start_s": float(t[ep.first]), "end_s": float(t[ep.last]),
            "duration_s": float(t[ep.last] - t[ep.first] + run.tick_ns * 1e-9),
            "peak_force_N": float(fn[sl].max()), "impulse_Ns": _segment_impulse(fn, t, ep),
            "links": sorted({str(x) for x in run.contact.frames[sl] if x != _NONE})})
    return out


def detection_metrics(run: Run, params: ObserverParams, merge_gap: float = 0.0) -> dict:
    out = {"detection_s": None, "first_contact_s": None, "delay_s": None, "false_alarm": False,
           "components_at_detection": [], "components_during_run": [],
           "message_at_detection": None,
           "warn_ticks": int(run.status.warn.sum()), "false_alarm_ticks": None,
           "decay_window_s": 5.0 / params.K_m}
    eps = episodes(run, merge_gap)
    i = _first_warn(run)
    if eps:
        out["first_contact_s"] = float(run.t(run.contact.ns[eps[0].first]))
    if i is not None:
        out["detection_s"] = float(run.t(run.status.ns[i]))
        out["components_at_detection"] = run.status.keys[i]
        out["message_at_detection"] = run.status.message[i]
        if eps:
            out["delay_s"] = float((run.status.ns[i] - run.contact.ns[eps[0].first]) * 1e-9)
            out["false_alarm"] = out["delay_s"] < 0
        else:
            out["false_alarm"] = True
    seen: list[str] = []
    for keys in (run.status.keys[j] for j in np.flatnonzero(run.status.warn)):
        seen += [k for k in keys if k not in seen]
    out["components_during_run"] = seen
    decay = int(round(5.0 / params.K_m * 1e9))
    windows = [(run.contact.ns[e.first], run.contact.ns[e.last] + decay) for e in eps]
    wns = run.status.ns[run.status.warn]
    out["false_alarm_ticks"] = int(sum(not any(a <= x <= b for a, b in windows) for x in wns))
    return out


def _episode_start_for(run: Run, eps: list[Episode]) -> np.ndarray:
    """For each /truth/contact sample, the stamp of the start of its episode (or -1)."""
    start = np.full(len(run.contact), -1, dtype=np.int64)
    for e in eps:
        start[e.first:e.last + 1] = run.contact.ns[e.first]
    return start


def isolation_metrics(run: Run, params: ObserverParams, merge_gap: float = 0.0) -> dict:
    mask = contact_mask(run)
    out: dict = {"isolated_links": {}, "first_isolation_s": None, "first_isolated_link": None,
                 "true_links": contact_metrics(run, merge_gap)["links"],
                 "contact_ticks": int(mask.sum()), "correct_link_ticks": 0,
                 "transient_s": 5.0 / params.K_m}
    fr = run.obs_point.frames
    if fr is not None and len(fr):
        iso = np.array([f != _NONE for f in fr], bool)
        links, counts = np.unique(fr[iso].astype(str), return_counts=True)
        out["isolated_links"] = {str(a): int(b) for a, b in zip(links, counts)}
        if iso.any():
            k = int(np.flatnonzero(iso)[0])
            out["first_isolation_s"] = float(run.t(run.obs_point.ns[k]))
            out["first_isolated_link"] = str(fr[k])
    eps = episodes(run, merge_gap)
    ep_start = _episode_start_for(run, eps)
    transient = int(round(5.0 / params.K_m * 1e9))
    p_err, f_err, p_all, f_all = [], [], [], []
    correct = 0
    for j in np.flatnonzero(mask):
        ns, link = run.contact.ns[j], run.contact.frames[j]
        a, b = run.obs_point.index(ns), run.contact_point.index(ns)
        if a is None or run.obs_point.frames[a] != link:
            continue
        correct += 1
        if b is None or run.contact_point.frames[b] != link:
            continue
        pe = float(np.linalg.norm(run.obs_point.v[a] - run.contact_point.v[b]))
        c = run.obs_contact.index(ns)
        f_true = run.contact.v[j]
        fe = (float(np.linalg.norm(run.obs_contact.v[c] - f_true) / np.linalg.norm(f_true))
              if c is not None and np.linalg.norm(f_true) > 0 else None)
        after = ns >= ep_start[j] + transient
        p_all.append(pe)
        if after:
            p_err.append(pe)
        if fe is not None:
            f_all.append(fe)
            if after:
                f_err.append(fe)
    out["correct_link_ticks"] = correct
    out["point_error_m"] = _stats(np.array(p_err))
    out["force_error_rel"] = _stats(np.array(f_err))
    out["point_error_m_all_matched"] = _stats(np.array(p_all))
    out["force_error_rel_all_matched"] = _stats(np.array(f_all))
    # vs the episode's mean true point, over [start, end + 5/K_m] (short impacts)
    ep_err = []
    for e in eps:
        idx = [run.contact_point.index(n) for n in run.contact.ns[e.first:e.last + 1]]
        idx = [i for i in idx if i is not None and run.contact_point.frames[i] != _NONE]
        if not idx:
            continue
        links, counts = np.unique(run.contact_point.frames[idx].astype(str), return_counts=True)
        link = links[int(np.argmax(counts))]
        p_mean = np.mean([run.contact_point.v[i] for i in idx
                          if run.contact_point.frames[i] == link], axis=0)
        lo, hi = run.contact.ns[e.first], run.contact.ns[e.last] + transient
        sel = ((run.obs_point.ns >= lo) & (run.obs_point.ns <= hi)
               & (run.obs_point.frames == link)) if fr is not None else np.zeros(0, bool)
        ep_err += list(np.linalg.norm(run.obs_point.v[sel] - p_mean, axis=1))
    out["point_error_m_vs_episode_mean"] = _stats(np.array(ep_err))
    return out


def reference_ns(run: Run, merge_gap: float = 0.0) -> tuple[int | None, str]:
    """t_ref of the CoM, attitude and joint metrics: the detection tick, or the first
    contact without detection or when the first WARN precedes it (false alarm)."""
    eps = episodes(run, merge_gap)
    i = _first_warn(run)
    tc = int(run.contact.ns[eps[0].first]) if eps else None
    if i is not None and (tc is None or run.status.ns[i] >= tc):
        return int(run.status.ns[i]), "detection"
    if tc is not None:
        return tc, "first_contact"
    return None, "none"


def com_metrics(run: Run, merge_gap: float = 0.0) -> dict:
    ref_ns, which = reference_ns(run, merge_gap)
    out = {"reference": which, "reference_s": None, "displacement_m": None,
           "displacement_norm_m": None, "max_excursion_m": None,
           "estimated_force_N": None, "estimated_force_s": None,
           "angle_to_estimated_force_deg": None, "detection_tick_force_N": None,
           "angle_to_detection_tick_force_deg": None, "true_force_at_first_contact_N": None,
           "angle_to_true_force_deg": None}
    if ref_ns is None or not len(run.com):
        return out
    i = run.com.at_or_after(ref_ns)
    if i is None:
        return out
    p = run.com.v
    d = p[-1] - p[i]
    out.update(reference_s=float(run.t(run.com.ns[i])), displacement_m=d.tolist(),
               displacement_norm_m=float(np.linalg.norm(d)),
               max_excursion_m=float(np.linalg.norm(p[i:] - p[i], axis=1).max()))
    w = _first_warn(run)
    k = run.obs_contact.index(int(run.status.ns[w])) if w is not None else None
    if k is not None:
        out["detection_tick_force_N"] = run.obs_contact.v[k].tolist()
        out["angle_to_detection_tick_force_deg"] = _angle_deg(d, run.obs_contact.v[k])
        fr = run.obs_contact.frames
        named = [j for j in range(k, len(fr)) if fr[j] != _NONE][:1]
        e = named[0] if named else k
        out["estimated_force_N"] = run.obs_contact.v[e].tolist()
        out["estimated_force_s"] = float(run.t(run.obs_contact.ns[e]))
        out["angle_to_estimated_force_deg"] = _angle_deg(d, run.obs_contact.v[e])
    mask = contact_mask(run)
    if mask.any():
        f_true = run.contact.v[np.flatnonzero(mask)[0]]
        out["true_force_at_first_contact_N"] = f_true.tolist()
        out["angle_to_true_force_deg"] = _angle_deg(d, f_true)
    return out


def euler_error(run: Run) -> np.ndarray:
    """(n, 3) roll, pitch, yaw [rad] of R_0^T R_tb(t) (Fig. 10)."""
    q = run.base_q.v
    if not len(q):
        return np.zeros((0, 3))
    q0 = q[0] / np.linalg.norm(q[0])
    return np.array([quat_to_euler_xyz(attitude_error(q0, qi / np.linalg.norm(qi))) for qi in q])


def attitude_metrics(run: Run, merge_gap: float = 0.0) -> dict:
    e = euler_error(run)
    out = {"initial_sample_s": None, "max_abs_rpy_rad": None, "max_abs_rpy_deg": None,
           "max_angle_rad": None, "max_angle_deg": None, "max_abs_rpy_after_reference_rad": None}
    if not len(e):
        return out
    q0 = run.base_q.v[0] / np.linalg.norm(run.base_q.v[0])
    w = np.array([attitude_error(q0, qi / np.linalg.norm(qi))[3] for qi in run.base_q.v])
    ang = 2.0 * np.arccos(np.clip(w, -1.0, 1.0))
    m = np.abs(e).max(axis=0)
    out.update(initial_sample_s=float(run.t(run.base_q.ns[0])), max_abs_rpy_rad=m.tolist(),
               max_abs_rpy_deg=np.degrees(m).tolist(), max_angle_rad=float(ang.max()),
               max_angle_deg=float(np.degrees(ang.max())))
    ref, _ = reference_ns(run, merge_gap)
    i = run.base_q.at_or_after(ref) if ref is not None else None
    if i is not None:
        out["max_abs_rpy_after_reference_rad"] = np.abs(e[i:]).max(axis=0).tolist()
    return out


def joint_metrics(run: Run, merge_gap: float = 0.0) -> dict:
    ref_ns, which = reference_ns(run, merge_gap)
    out = {"reference": which, "reference_s": None, "max_excursion_rad": None,
           "final_change_rad": None, "q_at_reference_rad": None}
    if ref_ns is None or not len(run.joints):
        return out
    i = run.joints.at_or_after(ref_ns)
    if i is None:
        return out
    q = run.joints.v
    dq = q[i:] - q[i]
    out.update(reference_s=float(run.t(run.joints.ns[i])),
               max_excursion_rad=np.abs(dq).max(axis=0).tolist(),
               final_change_rad=dq[-1].tolist(), q_at_reference_rad=q[i].tolist())
    return out


def timing_metrics(run: Run) -> dict:
    c = run.clock if len(run.clock) else run.contact
    out = {"sim_span_s": None, "wall_s": None, "wall_with_startup_s": None,
           "real_time_factor": None, "ticks": int(len(c))}
    if len(c) < 2:
        return out
    sim = (c.ns[-1] - c.ns[0]) * 1e-9
    out["sim_span_s"] = float(sim)
    if c.pub_ns is None or c.pub_ns[0] <= 0:
        return out
    wall = (c.pub_ns[-1] - c.pub_ns[0]) * 1e-9
    out["wall_with_startup_s"] = float((c.pub_ns[-1] - c.pub_first_ns) * 1e-9)
    if wall > 0:
        out["wall_s"] = float(wall)
        out["real_time_factor"] = float(sim / wall)
    return out


def coverage(run: Run) -> dict:
    """First and last stamp [s] of each series (a late recorder misses the first ticks)."""
    series = {T.CLOCK.name: run.clock, T.TRUTH_CONTACT.name: run.contact,
              T.TRUTH_COM.name: run.com, T.TRUTH_BASE_ODOM.name: run.base_q,
              T.TRUTH_JOINT_STATES.name: run.joints, T.OBSERVER_CONTACT.name: run.obs_contact,
              T.OBSERVER_RESIDUAL_MOMENTUM.name: run.res_m}
    return {k: {"first_s": float(run.t(v.ns[0])), "last_s": float(run.t(v.ns[-1])),
                "samples": len(v)} for k, v in series.items() if len(v)}


def compute_metrics(run: Run, params: ObserverParams, merge_gap: float = 0.0) -> dict:
    return {
        "bag": str(run.bag),
        "scenario": run.scenario,
        "bag_problems": run.problems,
        "missing_topics": run.missing,
        "coverage": coverage(run),
        "observer_config": {"source": params.source, "K_m_per_s": params.K_m,
                            "threshold_m_ext_c_Nm": params.threshold_m.tolist(),
                            "threshold_tau_ext_star_Nm": params.threshold_tau.tolist()},
        "contact": contact_metrics(run, merge_gap),
        "detection": detection_metrics(run, params, merge_gap),
        "isolation": isolation_metrics(run, params, merge_gap),
        "com": com_metrics(run, merge_gap),
        "attitude": attitude_metrics(run, merge_gap),
        "joints": joint_metrics(run, merge_gap),
        "modes": [{"time_s": float(run.t(ns)), "mode": m} for ns, m in run.modes],
        "timing": timing_metrics(run),
    }


def _clean(x):
    """JSON-ready: numpy scalars to Python, NaN/Inf to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


# ================================================================== figures
_XYZ = ("x", "y", "z")
_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
           "tab:pink")
_STYLE = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 8,
          "axes.grid": True, "grid.alpha": 0.3, "lines.linewidth": 1.1, "figure.dpi": 100,
          "savefig.dpi": 100, "axes.spines.top": False, "axes.spines.right": False,
          "legend.frameon": False}


def _events(ax, metrics: dict) -> None:
    """First contact (grey dash-dot) and detection (purple dotted) as vertical lines."""
    tc, td = metrics["detection"]["first_contact_s"], metrics["detection"]["detection_s"]
    if tc is not None:
        ax.axvline(tc, color="0.4", ls="-.", lw=0.9, label="first contact")
    if td is not None:
        ax.axvline(td, color="tab:purple", ls=":", lw=1.3, label="detection (WARN)")


def _contact_window(runs: Sequence[Run]) -> tuple[float, float] | None:
    """The contact ticks' span, widened by max(0.1 s, 10 %) before and max(0.3 s, 10 %) after
    (the residuals decay in 5/K_m = 0.25 s)."""
    lo, hi = [], []
    for r in runs:
        m = contact_mask(r)
        if m.any():
            t = r.t(r.contact.ns[m])
            lo.append(t.min())
            hi.append(t.max())
    if not lo:
        return None
    a, b = min(lo), max(hi)
    span = b - a
    return max(a - max(0.1, 0.1 * span), 0.0), b + max(0.3, 0.1 * span)


def _label(run: Run, reaction: bool | None) -> str:
    if reaction is None:
        return run.scenario
    return f"{'reaction' if reaction else 'no reaction'} ({run.scenario})"


def _reaction_enabled(run: Run) -> bool | None:
    path = CONFIG_DIR / "scenarios" / f"{run.scenario}.yaml"
    try:
        from sim_bridge.schema import load_scenario
        return load_scenario(path).controller.reaction_enabled
    except Exception:   # not one of ours, or an old bag: no label
        return None


def _finish(fig, axes, title: str, ncol: int = 4) -> None:
    """Title on top, one legend (the unique labels of every axes) at the bottom (the figure
    has the constrained layout)."""
    handles, labels = [], []
    for ax in np.ravel(axes):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels and not lab.startswith("_"):
                handles.append(h)
                labels.append(lab)
    fig.suptitle(title)
    if handles:
        ncol = min(ncol, len(labels))
        if sum(len(lab) for lab in labels) > 80:
            ncol = min(ncol, (len(labels) + 1) // 2)
        fig.legend(handles, labels, loc="outside lower center", ncol=ncol)


def make_figures(run: Run, metrics: dict, params: ObserverParams, out: Path,
                 compare: Run | None = None) -> dict[str, Path]:
    """Write the figures that the bag's topics allow; returns {figure key: path}."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: dict[str, Path] = {}

    def save(fig, key):
        path = out / FIGURES[key]
        fig.savefig(path)
        plt.close(fig)
        written[key] = path

    name = run.scenario
    with matplotlib.rc_context(_STYLE):
        window = _contact_window([run])
        # ---- Fig. 4: estimated vs true contact force components
        if len(run.contact) and len(run.obs_contact):
            fig, axes = plt.subplots(3, 1, figsize=(7, 5.4), sharex=True, layout="constrained")
            t_true, t_est = run.t(run.contact.ns), run.t(run.obs_contact.ns)
            f_true = np.where(contact_mask(run)[:, None], run.contact.v, 0.0)
            for i, ax in enumerate(axes):
                ax.plot(t_true, f_true[:, i], "k-", label="true (/truth/contact)")
                ax.plot(t_est, run.obs_contact.v[:, i], color=_COLORS[i], ls="--",
                        label=r"estimated $\hat f_{ext}$ (Eq. 25, /observer/contact)")
                ax.set_ylabel(f"$f_{{ext,{_XYZ[i]}}}$ [N]")
                _events(ax, metrics)
            if window:
                axes[0].set_xlim(*window)
            axes[-1].set_xlabel("time [s]")
            _finish(fig, axes, f"Fig. 4: contact force in world, estimated vs true ({name})")
            save(fig, "fig4")
        # ---- Fig. 6: |f| over time (with the compared run)
        if len(run.contact):
            fig, ax = plt.subplots(figsize=(7, 3.4), layout="constrained")
            runs = [run] + ([compare] if compare is not None else [])
            for r, color, ls in zip(runs, ("tab:blue", "tab:red"), ("-", "--")):
                ax.plot(r.t(r.contact.ns), _force_norm(r), color=color, ls=ls,
                        label=_label(r, _reaction_enabled(r)))
            w = _contact_window(runs)
            if w:
                ax.set_xlim(*w)
            ax.set_xlabel("time [s]")
            ax.set_ylabel(r"$\|f_{ext}\|$ [N]")
            _finish(fig, ax, "Fig. 6: magnitude of the contact force (truth)", ncol=2)
            save(fig, "fig6")
        # ---- Fig. 7: residuals with the thresholds
        if len(run.res_m):
            fig, axes = plt.subplots(3, 1, figsize=(7, 5.4), sharex=True, layout="constrained")
            t = run.t(run.res_m.ns)
            for i, ax in enumerate(axes):
                ax.plot(t, run.res_m.v[:, i], color=_COLORS[i], label="_residual")
                for s in (1, -1):
                    ax.axhline(s * params.threshold_m[i], color="red", ls="--", lw=1.0,
                               label=r"thresholds $\pm\epsilon$ (Eq. 22)")
                ax.set_ylabel(rf"$\hat m_{{ext,c,{_XYZ[i]}}}$ [N m]")
                _events(ax, metrics)
            axes[-1].set_xlabel("time [s]")
            _finish(fig, axes, r"Fig. 7a: residual $\hat m_{ext,c}$ (Eq. 72), base axes "
                               f"({name})")
            save(fig, "fig7a")
        if len(run.res_tau):
            fig, axes = plt.subplots(4, 2, figsize=(8, 7), sharex=True, layout="constrained")
            t = run.t(run.res_tau.ns)
            flat = axes.T.flatten()
            for i in range(len(JOINT_NAMES)):
                ax = flat[i]
                ax.plot(t, run.res_tau.v[:, i], color=_COLORS[i], label="_residual")
                for s in (1, -1):
                    ax.axhline(s * params.threshold_tau[i], color="red", ls="--", lw=1.0,
                               label=r"thresholds $\pm\epsilon$ (Eq. 22)")
                ax.set_ylabel(rf"$\hat\tau^*_{{ext,{i + 1}}}$ [N m]")
                _events(ax, metrics)
            flat[-1].axis("off")
            axes[-2, 1].set_xlabel("time [s]")
            axes[-2, 1].xaxis.set_tick_params(labelbottom=True)
            axes[-1, 0].set_xlabel("time [s]")
            _finish(fig, axes, rf"Fig. 7b: residual $\hat\tau^*_{{ext}}$ (Eq. 20c) ({name})")
            save(fig, "fig7b")
        # ---- Fig. 9: CoM position
        if len(run.com):
            fig, axes = plt.subplots(3, 1, figsize=(7, 5.4), sharex=True, layout="constrained")
            t = run.t(run.com.ns)
            p0 = run.com.v[0]
            for i, ax in enumerate(axes):
                ax.plot(t, (run.com.v[:, i] - p0[i]) * 1e3, color=_COLORS[i], label="_com")
                ax.set_ylabel(f"$\\Delta p_{{c,{_XYZ[i]}}}$ [mm]")
                _events(ax, metrics)
            axes[-1].set_xlabel("time [s]")
            _finish(fig, axes, f"Fig. 9: CoM position in world w.r.t. $p_c(t_0)$ = "
                               f"{np.round(p0, 3).tolist()} m ({name})")
            save(fig, "fig9")
        # ---- Fig. 10: Euler-angle error of the base
        if len(run.base_q):
            e = np.degrees(euler_error(run))
            fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
            t = run.t(run.base_q.ns)
            for i, lab in enumerate(("roll", "pitch", "yaw")):
                ax.plot(t, e[:, i], color=_COLORS[i], label=lab)
            _events(ax, metrics)
            ax.set_xlabel("time [s]")
            ax.set_ylabel("Euler-angle error [deg]")
            _finish(fig, ax, f"Fig. 10: base attitude error w.r.t. the initial attitude ({name})",
                    ncol=5)
            save(fig, "fig10")
        # ---- Fig. 11: joint angles
        if len(run.joints):
            fig, axes = plt.subplots(4, 2, figsize=(8, 7), sharex=True, layout="constrained")
            t = run.t(run.joints.ns)
            flat = axes.T.flatten()
            for i in range(len(JOINT_NAMES)):
                ax = flat[i]
                ax.plot(t, run.joints.v[:, i], color=_COLORS[i], label="_q")
                ax.set_ylabel(f"$q_{i + 1}$ [rad]")
                _events(ax, metrics)
            flat[-1].axis("off")
            axes[-2, 1].set_xlabel("time [s]")
            axes[-2, 1].xaxis.set_tick_params(labelbottom=True)
            axes[-1, 0].set_xlabel("time [s]")
            _finish(fig, axes, f"Fig. 11: joint angles ({name})")
            save(fig, "fig11")
    return written


# =================================================================== report
def _f(x, fmt: str = ".4g", unit: str = "") -> str:
    if x is None:
        return "n/a"
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_f(v, fmt) for v in x) + "]" + (f" {unit}" if unit else "")
    return f"{x:{fmt}}" + (f" {unit}" if unit else "")


def _scaled(x, k: float):
    if x is None:
        return None
    if isinstance(x, (list, tuple)):
        return [None if v is None else v * k for v in x]
    return x * k


_CAPTIONS = {
    "fig4": "Fig. 4: estimated (Eq. 25, `/observer/contact`) vs true (`/truth/contact`) contact "
            "force components, world frame.",
    "fig6": "Fig. 6: magnitude of the true contact force (with --compare: both runs).",
    "fig7a": "Fig. 7a: residual m̂_ext,c and its detection thresholds (red dashed).",
    "fig7b": "Fig. 7b: residual τ̂*_ext and its detection thresholds (red dashed).",
    "fig9": "Fig. 9: CoM of the whole robot (`/truth/com`) relative to its initial position.",
    "fig10": "Fig. 10: roll-pitch-yaw error of the base w.r.t. its initial attitude.",
    "fig11": "Fig. 11: joint angles (`/truth/joint_states`).",
}


def _stat_row(s: dict, k: float, fmt: str, unit: str) -> str:
    return (f"{_f(_scaled(s['max'], k), fmt)} / {_f(_scaled(s['mean'], k), fmt)} {unit} "
            f"({s['samples']} ticks)")


def _ticks(d: dict) -> str:
    return ", ".join(f"{k} ({v})" for k, v in d.items()) or "none"


def write_report(metrics: dict, figures: dict[str, Path], out: Path,
                 compare_metrics: dict | None = None) -> Path:
    m = metrics
    c, d, iso = m["contact"], m["detection"], m["isolation"]
    com, att, jm, tm = m["com"], m["attitude"], m["joints"], m["timing"]
    desc = ""
    try:
        from sim_bridge.schema import load_scenario
        desc = load_scenario(CONFIG_DIR / "scenarios" / f"{m['scenario']}.yaml").description
    except Exception:   # a scenario that is not (or no longer) in config/scenarios
        pass
    lines = [f"# Analysis of `{m['bag']}`", "",
             f"Scenario: **{m['scenario']}**" + (f": {desc}" if desc else "")
             + f" (`config/scenarios/{m['scenario']}.yaml`).", "",
             "Generated by `freeflyer analyze` (`tools/analyze.py`: its docstring defines every "
             "metric). Times are simulation time [s]; `metrics.json` has every value in SI "
             "units.", ""]
    if m["bag_problems"]:
        lines += ["**Bag problem:** " + "; ".join(m["bag_problems"])
                  + " (analysed: what is readable).", ""]
    if m["missing_topics"]:
        lines += ["Topics absent from the bag (their metrics and figures are skipped): "
                  + ", ".join(f"`{t}`" for t in m["missing_topics"]) + ".", ""]
    late = {k: v["first_s"] for k, v in m["coverage"].items() if v["first_s"] > 0}
    if late:
        lines += ["Recorded from: " + ", ".join(f"`{k}` t = {v:.3f} s" for k, v in late.items())
                  + " (the recorder joined late; initial values are the first recorded "
                    "samples).", ""]
    ref = com["reference"].replace("_", " ")
    rows = [
        ("first true contact", _f(c["first_contact_s"], ".3f", "s")
         + (f" on {c['first_contact_link']}" if c["first_contact_link"] else "")),
        ("detection (first WARN)", _f(d["detection_s"], ".3f", "s")
         + (f", components {', '.join(d['components_at_detection'])}"
            if d["components_at_detection"] else "")),
        ("detection delay", _f(_scaled(d["delay_s"], 1e3), ".1f", "ms")
         + (" **false alarm**" if d["false_alarm"] else "")),
        ("components above threshold during the run (first-seen order)",
         ", ".join(d["components_during_run"]) or "none"),
        ("WARN ticks / false-alarm ticks", f"{d['warn_ticks']} / {d['false_alarm_ticks']}"),
        ("true contact links (ticks)", _ticks(iso["true_links"])),
        ("isolated links (ticks)", _ticks(iso["isolated_links"])),
        ("contact ticks with the true link isolated",
         f"{iso['correct_link_ticks']} / {iso['contact_ticks']}"),
        ("first isolation", _f(iso["first_isolation_s"], ".3f", "s")
         + (f" on {iso['first_isolated_link']}" if iso["first_isolated_link"] else "")),
        (f"contact-point error after the {iso['transient_s']:.2f} s transient, max / mean",
         _stat_row(iso["point_error_m"], 100, ".2f", "cm")),
        ("contact-point error, all matched ticks, max / mean",
         _stat_row(iso["point_error_m_all_matched"], 100, ".2f", "cm")),
        ("contact-point error vs the episode's mean true point, max / mean",
         _stat_row(iso["point_error_m_vs_episode_mean"], 100, ".2f", "cm")),
        ("force-estimate error after the transient, max / mean",
         _stat_row(iso["force_error_rel"], 100, ".1f", "% of \\|f\\|")),
        ("force-estimate error, all matched ticks, max / mean",
         _stat_row(iso["force_error_rel_all_matched"], 100, ".1f", "% of \\|f\\|")),
        ("peak contact force", _f(c["peak_force_N"], ".3g", "N")
         + (f" at {c['peak_time_s']:.3f} s" if c["peak_time_s"] is not None else "")),
        ("contact impulse ∫\\|f\\| dt", _f(c["impulse_Ns"], ".4g", "N s")),
        ("contact episodes", f"{c['episodes']} ({c['contact_ticks']} contact ticks; gaps "
                             f"merged up to {c['merge_gap_s']:g} s)"),
        (f"CoM displacement, {ref} to end",
         _f(_scaled(com["displacement_m"], 1e3), ".1f", "mm")
         + f", norm {_f(_scaled(com['displacement_norm_m'], 1e3), '.1f', 'mm')}"
         + f", max excursion {_f(_scaled(com['max_excursion_m'], 1e3), '.1f', 'mm')}"),
        ("angle to the estimated force at detection (Eq. 25, first isolated tick)",
         _f(com["angle_to_estimated_force_deg"], ".1f", "deg")
         + f", f̂ = {_f(com['estimated_force_N'], '.3g', 'N')}"
         + (f" at {com['estimated_force_s']:.3f} s" if com["estimated_force_s"] is not None
            else "")),
        ("angle to the detection tick's estimate",
         _f(com["angle_to_detection_tick_force_deg"], ".1f", "deg")
         + f", f̂ = {_f(com['detection_tick_force_N'], '.3g', 'N')}"),
        ("angle to the true force at first contact",
         _f(com["angle_to_true_force_deg"], ".1f", "deg")
         + f", f = {_f(com['true_force_at_first_contact_N'], '.3g', 'N')}"),
        ("max attitude error \\|roll\\|, \\|pitch\\|, \\|yaw\\|",
         _f(att["max_abs_rpy_deg"], ".3g", "deg")
         + f" (rotation angle {_f(att['max_angle_deg'], '.3g', 'deg')})"),
        (f"joint excursions from {ref}, max \\|q_i - q_i(t_ref)\\|",
         _f(jm["max_excursion_rad"], ".3f", "rad")),
        ("final joint change q_i(end) - q_i(t_ref)", _f(jm["final_change_rad"], ".3f", "rad")),
        ("mode sequence", " → ".join(f"{x['mode']} ({x['time_s']:.3f} s)" for x in m["modes"])
         or "n/a"),
        ("simulated span / wall span", f"{_f(tm['sim_span_s'], '.3f', 's')} / "
                                       f"{_f(tm['wall_s'], '.2f', 's')} (with start-up "
                                       f"{_f(tm['wall_with_startup_s'], '.2f', 's')})"),
        ("real-time factor", _f(tm["real_time_factor"], ".3f")),
    ]
    lines += ["## Metrics", "", "| metric | value |", "| --- | --- |"]
    lines += [f"| {a} | {b} |" for a, b in rows]
    if c["episode_list"]:
        lines += ["", "### Contact episodes", "", "| # | start [s] | end [s] | duration [ms] | "
                  "peak [N] | impulse [N s] | links |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for k, e in enumerate(c["episode_list"][:50], 1):
            lines.append(f"| {k} | {e['start_s']:.3f} | {e['end_s']:.3f} | "
                         f"{e['duration_s'] * 1e3:.0f} | {e['peak_force_N']:.3g} | "
                         f"{e['impulse_Ns']:.4g} | {', '.join(e['links'])} |")
        if len(c["episode_list"]) > 50:
            lines.append(f"| … | {len(c['episode_list']) - 50} more in metrics.json | | | | | |")
    if compare_metrics is not None:
        cc, cd = compare_metrics["contact"], compare_metrics["detection"]
        lines += ["", f"### Compared run: `{compare_metrics['bag']}` "
                      f"({compare_metrics['scenario']})", "",
                  "| metric | this run | compared run |", "| --- | --- | --- |",
                  f"| peak contact force [N] | {_f(c['peak_force_N'], '.3g')} | "
                  f"{_f(cc['peak_force_N'], '.3g')} |",
                  f"| impulse [N s] | {_f(c['impulse_Ns'], '.4g')} | "
                  f"{_f(cc['impulse_Ns'], '.4g')} |",
                  f"| episodes | {c['episodes']} | {cc['episodes']} |",
                  f"| contact ticks | {c['contact_ticks']} | {cc['contact_ticks']} |",
                  f"| detection delay [ms] | {_f(_scaled(d['delay_s'], 1e3), '.1f')} | "
                  f"{_f(_scaled(cd['delay_s'], 1e3), '.1f')} |"]
    obs = m["observer_config"]
    lines += ["", f"Observer parameters (`{obs['source']}`): K_m = {obs['K_m_per_s']:g} 1/s "
                  f"(transient 5/K_m = {5 / obs['K_m_per_s']:.2f} s), thresholds m̂_ext,c "
                  f"{obs['threshold_m_ext_c_Nm']} N m, τ̂*_ext {obs['threshold_tau_ext_star_Nm']}"
                  " N m.", "", "## Figures", ""]
    for key in FIGURES:
        if key in figures:
            lines += [f"![{_CAPTIONS[key]}]({figures[key].name})", "", _CAPTIONS[key], ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


# ===================================================================== entry
@dataclass
class AnalysisResult:
    out: Path
    metrics: dict
    figures: dict[str, Path]
    report: Path
    problems: list[str]


def default_out(bag: str | Path) -> Path:
    bag = Path(bag)
    root = bag.with_suffix("") if bag.suffix == ".mcap" else bag
    return root.parent / f"{root.name}_analysis"


def analyze(bag: str | Path, out: str | Path | None = None, compare: str | Path | None = None,
            merge_gap: float = 0.0, observer_config: str | Path = CONFIG_DIR / "observer.yaml",
            figures: bool = True, progress: Callable[[str], None] = lambda s: None
            ) -> AnalysisResult:
    """Analyse ``bag`` into ``out`` (metrics.json, report.md, figures)."""
    out = Path(out) if out is not None else default_out(bag)
    params = observer_params(observer_config)
    progress(f"reading {bag}")
    run = load_run(bag, progress)
    other = other_metrics = None
    if compare is not None:
        progress(f"reading {compare} (compared run)")
        other = load_run(compare, progress)
    progress("computing metrics")
    metrics = compute_metrics(run, params, merge_gap)
    if other is not None:
        other_metrics = compute_metrics(other, params, merge_gap)
        metrics["compare"] = {"bag": str(other.bag), "scenario": other.scenario,
                              "contact": other_metrics["contact"],
                              "bag_problems": other.problems}
    out.mkdir(parents=True, exist_ok=True)
    figs: dict[str, Path] = {}
    if figures:
        progress("drawing figures")
        try:
            figs = make_figures(run, metrics, params, out, other)
        except ImportError as exc:          # matplotlib missing: metrics and report only
            progress(f"no figures: {exc}")
    metrics["figures"] = {k: p.name for k, p in figs.items()}
    (out / "metrics.json").write_text(json.dumps(_clean(metrics), indent=2) + "\n")
    progress("writing report")
    report = write_report(metrics, figs, out, other_metrics)
    return AnalysisResult(out, metrics, figs, report,
                          run.problems + (other.problems if other is not None else []))


def summary_lines(m: dict) -> list[str]:
    """A few lines for the terminal."""
    c, d, iso, com = m["contact"], m["detection"], m["isolation"], m["com"]
    att, jm, tm = m["attitude"], m["joints"], m["timing"]
    return [
        f"scenario {m['scenario']}: {c['episodes']} contact episode(s), peak "
        f"{_f(c['peak_force_N'], '.3g', 'N')}, impulse {_f(c['impulse_Ns'], '.4g', 'N s')}",
        f"detection at {_f(d['detection_s'], '.3f', 's')}, delay "
        f"{_f(_scaled(d['delay_s'], 1e3), '.1f', 'ms')}"
        + (" (FALSE ALARM)" if d["false_alarm"] else "")
        + f"; isolated {', '.join(iso['isolated_links']) or 'none'}; point error max "
        f"{_f(_scaled(iso['point_error_m']['max'], 100), '.2f', 'cm')} (vs episode mean "
        f"{_f(_scaled(iso['point_error_m_vs_episode_mean']['max'], 100), '.2f', 'cm')})",
        f"CoM displacement {_f(_scaled(com['displacement_norm_m'], 1e3), '.1f', 'mm')} at "
        f"{_f(com['angle_to_estimated_force_deg'], '.1f', 'deg')} from f_hat at detection, "
        f"{_f(com['angle_to_true_force_deg'], '.1f', 'deg')} from f; attitude error "
        f"max {_f(att['max_angle_deg'], '.3g', 'deg')}; joint excursions "
        f"{_f(jm['max_excursion_rad'], '.3f', 'rad')}",
        f"modes {' -> '.join(x['mode'] for x in m['modes']) or 'n/a'}; real-time factor "
        f"{_f(tm['real_time_factor'], '.3f')}",
    ]


def main(args) -> int:
    """The ``freeflyer analyze`` subcommand (argparse namespace from tools/cli.py)."""
    def progress(s: str) -> None:
        print(f"[analyze] {s}", file=sys.stderr, flush=True)

    try:
        res = analyze(args.bag, args.out, args.compare, args.merge_gap,
                      args.observer_config, progress=progress)
    except (BagError, AnalysisError, OSError) as exc:
        print(f"freeflyer analyze: {exc}", file=sys.stderr)
        return 2
    for line in summary_lines(res.metrics):
        print(line)
    print(f"wrote {res.out / 'metrics.json'}, {res.report} and {len(res.figures)} figures")
    if res.problems:
        print(f"freeflyer analyze: {'; '.join(res.problems)} (analysed: what is readable)",
              file=sys.stderr)
        return 1
    return 0
