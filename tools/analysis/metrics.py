"""The metrics of a run, as dataclasses; :meth:`Metrics.as_dict` is ``metrics.json``.

SI units, the unit in each field's suffix (the JSON keys are the field names).

Definitions
-----------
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
  **correct-link ticks**: contact ticks where the observer names the true link; the same
  counted over the contact ticks at least 5/K_m after the start of their episode
  (``..._after_transient``).
* **buried contact ticks**: contact ticks whose true point lies deeper than the
  isolation's ``OCCLUSION_DEPTH`` (1 mm) inside another body at that tick's true
  configuration (``/truth/joint_states``, ``/truth/base_odom``; shapes of
  ``config/robot.yaml``): a contact no obstacle can make (a scripted force at a point
  drawn on the outer surface that the moving arm has since covered). They are counted,
  and left out of every count and error below.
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
* **run summary** (:class:`RunSummary`, a campaign's row): the headline figures above, flat.
* **thruster residual**: RMS of m_ext_c_hat per axis over the contact-free
  ticks (outside every [episode start, episode end + 5/K_m]), and of
  m_ext_c_hat minus the thrusters' part of it (Fig. 8, :mod:`tools.analysis.thrusters`).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from flight.isolation import OCCLUSION_DEPTH
from msgs_py import topics as T
from sim_bridge.model import build_model
from sim_bridge.rotations import attitude_error, quat_to_euler_xyz
from sim_bridge.schema import RobotConfig, load_robot
from tools.analysis.grasp import GraspMetrics, grasp_metrics
from tools.analysis.load import NONE, ObserverParams, Run, Series, ThrusterGeometry
from tools.analysis.thrusters import thruster_residual
from tools.campaign.surface import RobotSurface


# ================================================================ the records
@dataclass
class Stats:
    max: float | None = None
    mean: float | None = None
    median: float | None = None
    p95: float | None = None     # 95th percentile (numpy's linear interpolation)
    samples: int = 0

    @staticmethod
    def of(x) -> "Stats":
        x = np.asarray(x, float)
        if not len(x):
            return Stats()
        return Stats(float(np.max(x)), float(np.mean(x)), float(np.median(x)),
                     float(np.percentile(x, 95)), int(len(x)))


@dataclass
class EpisodeMetrics:
    start_s: float
    end_s: float
    duration_s: float
    peak_force_N: float
    impulse_Ns: float
    links: list[str]


@dataclass
class ContactMetrics:
    merge_gap_s: float
    tick_s: float
    episodes: int
    contact_ticks: int
    peak_force_N: float | None = None
    peak_time_s: float | None = None
    peak_link: str | None = None
    impulse_Ns: float = 0.0
    first_contact_s: float | None = None
    first_contact_link: str | None = None
    links: dict[str, int] = field(default_factory=dict)
    episode_list: list[EpisodeMetrics] = field(default_factory=list)


@dataclass
class DetectionMetrics:
    detection_s: float | None = None
    first_contact_s: float | None = None
    delay_s: float | None = None
    false_alarm: bool = False
    components_at_detection: list[str] = field(default_factory=list)
    components_during_run: list[str] = field(default_factory=list)
    message_at_detection: str | None = None
    warn_ticks: int = 0
    false_alarm_ticks: int | None = None
    decay_window_s: float | None = None


@dataclass
class IsolationMetrics:
    isolated_links: dict[str, int]
    first_isolation_s: float | None
    first_isolated_link: str | None
    true_links: dict[str, int]
    contact_ticks: int
    correct_link_ticks: int
    transient_s: float
    contact_ticks_after_transient: int
    correct_link_ticks_after_transient: int
    buried_contact_ticks: int
    point_error_m: Stats
    force_error_rel: Stats
    point_error_m_all_matched: Stats
    force_error_rel_all_matched: Stats
    point_error_m_vs_episode_mean: Stats


@dataclass
class ComMetrics:
    reference: str
    reference_s: float | None = None
    displacement_m: list[float] | None = None
    displacement_norm_m: float | None = None
    max_excursion_m: float | None = None
    estimated_force_N: list[float] | None = None
    estimated_force_s: float | None = None
    angle_to_estimated_force_deg: float | None = None
    detection_tick_force_N: list[float] | None = None
    angle_to_detection_tick_force_deg: float | None = None
    true_force_at_first_contact_N: list[float] | None = None
    angle_to_true_force_deg: float | None = None


@dataclass
class AttitudeMetrics:
    initial_sample_s: float | None = None
    max_abs_rpy_rad: list[float] | None = None
    max_abs_rpy_deg: list[float] | None = None
    max_angle_rad: float | None = None
    max_angle_deg: float | None = None
    max_abs_rpy_after_reference_rad: list[float] | None = None


@dataclass
class JointMetrics:
    reference: str
    reference_s: float | None = None
    max_excursion_rad: list[float] | None = None
    final_change_rad: list[float] | None = None
    q_at_reference_rad: list[float] | None = None


@dataclass
class ModeChange:
    time_s: float
    mode: str


@dataclass
class TimingMetrics:
    sim_span_s: float | None = None
    wall_s: float | None = None
    wall_with_startup_s: float | None = None
    real_time_factor: float | None = None
    ticks: int = 0


@dataclass
class ThrusterResidualMetrics:
    ticks: int = 0
    rms_residual_Nm: list[float] | None = None
    rms_without_thruster_part_Nm: list[float] | None = None


@dataclass
class Coverage:
    first_s: float
    last_s: float
    samples: int


@dataclass
class ObserverConfig:
    source: str
    K_m_per_s: float
    threshold_m_ext_c_Nm: list[float]
    threshold_tau_ext_star_Nm: list[float]


@dataclass
class CompareMetrics:
    """The compared run (``--compare``): its contact only."""

    bag: str
    scenario: str
    contact: ContactMetrics
    bag_problems: list[str]


@dataclass
class Metrics:
    bag: str
    scenario: str
    bag_problems: list[str]
    missing_topics: list[str]
    coverage: dict[str, Coverage]
    observer_config: ObserverConfig
    contact: ContactMetrics
    detection: DetectionMetrics
    isolation: IsolationMetrics
    com: ComMetrics
    attitude: AttitudeMetrics
    joints: JointMetrics
    modes: list[ModeChange]
    timing: TimingMetrics
    thruster_residual: ThrusterResidualMetrics
    compare: CompareMetrics | None = None
    grasp: GraspMetrics | None = None    # the planned contact (tools/analysis/grasp.py)
    figures: dict[str, str] = field(default_factory=dict)   # figure key -> file name

    def as_dict(self) -> dict:
        """JSON-ready: nested dicts and lists, NaN/Inf as None, no ``compare`` without one."""
        d = asdict(self)
        for optional in ("compare", "grasp"):
            if d[optional] is None:
                del d[optional]
        return _json_ready(d)

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), indent=2) + "\n"


def _json_ready(x):
    """Numpy scalars to Python, NaN/Inf to None."""
    if isinstance(x, dict):
        return {str(k): _json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_ready(v) for v in x]
    if isinstance(x, np.ndarray):
        return _json_ready(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


# ================================================================== episodes
@dataclass(frozen=True)
class Episode:
    first: int     # index into run.contact of the first contact tick
    last: int      # index of the last contact tick


def contact_mask(run: Run) -> np.ndarray:
    f = run.contact.frames
    return np.array([fr != NONE for fr in f], bool) if f is not None else np.zeros(0, bool)


def episodes(run: Run, merge_gap: float = 0.0) -> list[Episode]:
    """Maximal runs of consecutive contact ticks, runs merged when the contact-free gap
    (time between them minus one tick) is <= ``merge_gap`` [s] (see the module doc)."""
    ns = run.contact.ns
    out: list[Episode] = []
    tol = run.tick_ns // 2
    for i in np.flatnonzero(contact_mask(run)):
        if out:
            prev = out[-1].last
            consecutive = (i == prev + 1) and (ns[i] - ns[prev] <= run.tick_ns + tol)
            gap_s = (ns[i] - ns[prev] - run.tick_ns) * 1e-9
            if consecutive or gap_s <= merge_gap + 1e-12:
                out[-1] = Episode(out[-1].first, int(i))
                continue
        out.append(Episode(int(i), int(i)))
    return out


def episode_span_s(run: Run, ep: Episode) -> tuple[float, float]:
    """(first, last) contact tick of ``ep`` [s]."""
    return float(run.t(run.contact.ns[ep.first])), float(run.t(run.contact.ns[ep.last]))


def contact_free(run: Run, ns: np.ndarray, eps: list[Episode], decay_ns: int) -> np.ndarray:
    """Which of the stamps ``ns`` lie outside every [episode start, episode end + decay]."""
    free = np.ones(len(ns), bool)
    for e in eps:
        free &= ~((ns >= run.contact.ns[e.first]) & (ns <= run.contact.ns[e.last] + decay_ns))
    return free


def force_norm(run: Run) -> np.ndarray:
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


def _decay_ns(params: ObserverParams) -> int:
    """5/K_m [ns]: the residual transient and decay (Eq. 21)."""
    return int(round(5.0 / params.K_m * 1e9))


def _link_counts(frames: np.ndarray) -> dict[str, int]:
    links, counts = np.unique(frames.astype(str), return_counts=True)
    return {str(a): int(b) for a, b in zip(links, counts)}


# =================================================================== metrics
def contact_metrics(run: Run, merge_gap: float = 0.0) -> ContactMetrics:
    t = run.t(run.contact.ns)
    fn = force_norm(run)
    eps = episodes(run, merge_gap)
    mask = contact_mask(run)
    out = ContactMetrics(merge_gap_s=merge_gap, tick_s=run.tick_ns * 1e-9, episodes=len(eps),
                         contact_ticks=int(mask.sum()), impulse_Ns=_trapezoid(fn, t))
    if not eps:
        return out
    k = int(np.argmax(fn))
    out.peak_force_N, out.peak_time_s, out.peak_link = (float(fn[k]), float(t[k]),
                                                        str(run.contact.frames[k]))
    out.first_contact_s = float(t[eps[0].first])
    out.first_contact_link = str(run.contact.frames[eps[0].first])
    out.links = _link_counts(run.contact.frames[mask])
    for ep in eps:
        sl = slice(ep.first, ep.last + 1)
        out.episode_list.append(EpisodeMetrics(
            start_s=float(t[ep.first]), end_s=float(t[ep.last]),
            duration_s=float(t[ep.last] - t[ep.first] + run.tick_ns * 1e-9),
            peak_force_N=float(fn[sl].max()), impulse_Ns=_segment_impulse(fn, t, ep),
            links=sorted({str(x) for x in run.contact.frames[sl] if x != NONE})))
    return out


def detection_metrics(run: Run, params: ObserverParams, merge_gap: float = 0.0
                      ) -> DetectionMetrics:
    out = DetectionMetrics(warn_ticks=int(run.status.warn.sum()),
                           decay_window_s=5.0 / params.K_m)
    eps = episodes(run, merge_gap)
    i = _first_warn(run)
    if eps:
        out.first_contact_s = float(run.t(run.contact.ns[eps[0].first]))
    if i is not None:
        out.detection_s = float(run.t(run.status.ns[i]))
        out.components_at_detection = run.status.keys[i]
        out.message_at_detection = run.status.message[i]
        if eps:
            out.delay_s = float((run.status.ns[i] - run.contact.ns[eps[0].first]) * 1e-9)
            out.false_alarm = out.delay_s < 0
        else:
            out.false_alarm = True
    seen: list[str] = []
    for keys in (run.status.keys[j] for j in np.flatnonzero(run.status.warn)):
        seen += [k for k in keys if k not in seen]
    out.components_during_run = seen
    warn_ns = run.status.ns[run.status.warn]
    out.false_alarm_ticks = int(contact_free(run, warn_ns, eps, _decay_ns(params)).sum())
    return out


def _matched_errors(run: Run, eps: list[Episode], transient_ns: int
                    ) -> tuple[dict[str, int], dict[str, Stats]]:
    """Contact and correct-link ticks (all, and after the transient), and the point and
    force errors over the matched ticks (after the transient and all)."""
    start = np.full(len(run.contact), -1, dtype=np.int64)   # stamp of each tick's episode start
    for e in eps:
        start[e.first:e.last + 1] = run.contact.ns[e.first]
    p_err, f_err, p_all, f_all = [], [], [], []
    ticks = dict.fromkeys(("contact_ticks", "correct_link_ticks", "contact_ticks_after_transient",
                           "correct_link_ticks_after_transient", "buried_contact_ticks"), 0)
    buried = buried_contact(run)
    for j in np.flatnonzero(contact_mask(run)):
        ns, link = run.contact.ns[j], run.contact.frames[j]
        if buried[j]:
            ticks["buried_contact_ticks"] += 1
            continue
        after = ns >= start[j] + transient_ns
        ticks["contact_ticks"] += 1
        ticks["contact_ticks_after_transient"] += int(after)
        a, b = run.obs_point.index(ns), run.contact_point.index(ns)
        if a is None or run.obs_point.frames[a] != link:
            continue
        ticks["correct_link_ticks"] += 1
        ticks["correct_link_ticks_after_transient"] += int(after)
        if b is None or run.contact_point.frames[b] != link:
            continue
        pe = float(np.linalg.norm(run.obs_point.v[a] - run.contact_point.v[b]))
        c = run.obs_contact.index(ns)
        f_true = run.contact.v[j]
        fe = (float(np.linalg.norm(run.obs_contact.v[c] - f_true) / np.linalg.norm(f_true))
              if c is not None and np.linalg.norm(f_true) > 0 else None)
        p_all.append(pe)
        if after:
            p_err.append(pe)
        if fe is not None:
            f_all.append(fe)
            if after:
                f_err.append(fe)
    return ticks, {"point_error_m": Stats.of(p_err), "force_error_rel": Stats.of(f_err),
                     "point_error_m_all_matched": Stats.of(p_all),
                     "force_error_rel_all_matched": Stats.of(f_all)}


def buried_contact(run: Run, robot: RobotConfig | None = None) -> np.ndarray:
    """Per ``/truth/contact`` sample: is it a buried contact tick (module docstring)? False
    where the truth does not say (no point, pose or joints at that stamp)."""
    out = np.zeros(len(run.contact), bool)
    cp = run.contact_point
    if not len(cp) or cp.frames is None or not len(run.joints) or not len(run.base_p):
        return out
    robot = robot or load_robot()
    rm = build_model(robot)
    for j in np.flatnonzero(contact_mask(run)):
        ns = run.contact.ns[j]
        a, b, c, d = (cp.index(ns), run.joints.index(ns), run.base_p.index(ns),
                      run.base_q.index(ns))
        if None in (a, b, c, d) or cp.frames[a] not in robot.shapes:
            continue
        surface = RobotSurface(robot, run.base_p.v[c], run.base_q.v[d], run.joints.v[b], rm)
        out[j] = surface.buried(str(cp.frames[a]), cp.v[a], OCCLUSION_DEPTH)
    return out


def _episode_mean_errors(run: Run, eps: list[Episode], transient_ns: int) -> Stats:
    """|p_obs - the episode's mean true point| over [start, end + 5/K_m] (short impacts)."""
    cp, obs = run.contact_point, run.obs_point
    err = []
    for e in eps:
        idx = [cp.index(n) for n in run.contact.ns[e.first:e.last + 1]]
        idx = [i for i in idx if i is not None and cp.frames[i] != NONE]
        if not idx:
            continue
        counts = _link_counts(cp.frames[idx])
        link = max(counts, key=counts.get)
        p_mean = np.mean([cp.v[i] for i in idx if cp.frames[i] == link], axis=0)
        lo, hi = run.contact.ns[e.first], run.contact.ns[e.last] + transient_ns
        sel = ((obs.ns >= lo) & (obs.ns <= hi) & (obs.frames == link)
               if obs.frames is not None else np.zeros(0, bool))
        err += list(np.linalg.norm(obs.v[sel] - p_mean, axis=1))
    return Stats.of(err)


def isolation_metrics(run: Run, params: ObserverParams, merge_gap: float = 0.0
                      ) -> IsolationMetrics:
    isolated, first_s, first_link = {}, None, None
    fr = run.obs_point.frames
    if fr is not None and len(fr):
        iso = np.array([f != NONE for f in fr], bool)
        isolated = _link_counts(fr[iso])
        if iso.any():
            k = int(np.flatnonzero(iso)[0])
            first_s, first_link = float(run.t(run.obs_point.ns[k])), str(fr[k])
    eps = episodes(run, merge_gap)
    transient = _decay_ns(params)
    ticks, errors = _matched_errors(run, eps, transient)
    return IsolationMetrics(
        isolated_links=isolated, first_isolation_s=first_s, first_isolated_link=first_link,
        true_links=contact_metrics(run, merge_gap).links, transient_s=5.0 / params.K_m,
        **ticks, **errors,
        point_error_m_vs_episode_mean=_episode_mean_errors(run, eps, transient))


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


def com_metrics(run: Run, merge_gap: float = 0.0) -> ComMetrics:
    ref_ns, which = reference_ns(run, merge_gap)
    out = ComMetrics(reference=which)
    i = run.com.at_or_after(ref_ns) if ref_ns is not None and len(run.com) else None
    if i is None:
        return out
    p = run.com.v
    d = p[-1] - p[i]
    out.reference_s = float(run.t(run.com.ns[i]))
    out.displacement_m, out.displacement_norm_m = d.tolist(), float(np.linalg.norm(d))
    out.max_excursion_m = float(np.linalg.norm(p[i:] - p[i], axis=1).max())
    w = _first_warn(run)
    k = run.obs_contact.index(int(run.status.ns[w])) if w is not None else None
    if k is not None:
        out.detection_tick_force_N = run.obs_contact.v[k].tolist()
        out.angle_to_detection_tick_force_deg = _angle_deg(d, run.obs_contact.v[k])
        fr = run.obs_contact.frames
        named = [j for j in range(k, len(fr)) if fr[j] != NONE][:1]
        e = named[0] if named else k
        out.estimated_force_N = run.obs_contact.v[e].tolist()
        out.estimated_force_s = float(run.t(run.obs_contact.ns[e]))
        out.angle_to_estimated_force_deg = _angle_deg(d, run.obs_contact.v[e])
    mask = contact_mask(run)
    if mask.any():
        f_true = run.contact.v[np.flatnonzero(mask)[0]]
        out.true_force_at_first_contact_N = f_true.tolist()
        out.angle_to_true_force_deg = _angle_deg(d, f_true)
    return out


def euler_error(run: Run) -> np.ndarray:
    """(n, 3) roll, pitch, yaw [rad] of R_0^T R_tb(t) (Fig. 10)."""
    q = run.base_q.v
    if not len(q):
        return np.zeros((0, 3))
    q0 = q[0] / np.linalg.norm(q[0])
    return np.array([quat_to_euler_xyz(attitude_error(q0, qi / np.linalg.norm(qi))) for qi in q])


def attitude_metrics(run: Run, merge_gap: float = 0.0) -> AttitudeMetrics:
    e = euler_error(run)
    out = AttitudeMetrics()
    if not len(e):
        return out
    q0 = run.base_q.v[0] / np.linalg.norm(run.base_q.v[0])
    w = np.array([attitude_error(q0, qi / np.linalg.norm(qi))[3] for qi in run.base_q.v])
    ang = 2.0 * np.arccos(np.clip(w, -1.0, 1.0))
    m = np.abs(e).max(axis=0)
    out.initial_sample_s = float(run.t(run.base_q.ns[0]))
    out.max_abs_rpy_rad, out.max_abs_rpy_deg = m.tolist(), np.degrees(m).tolist()
    out.max_angle_rad, out.max_angle_deg = float(ang.max()), float(np.degrees(ang.max()))
    ref, _ = reference_ns(run, merge_gap)
    i = run.base_q.at_or_after(ref) if ref is not None else None
    if i is not None:
        out.max_abs_rpy_after_reference_rad = np.abs(e[i:]).max(axis=0).tolist()
    return out


def joint_metrics(run: Run, merge_gap: float = 0.0) -> JointMetrics:
    ref_ns, which = reference_ns(run, merge_gap)
    out = JointMetrics(reference=which)
    i = run.joints.at_or_after(ref_ns) if ref_ns is not None and len(run.joints) else None
    if i is None:
        return out
    q = run.joints.v
    dq = q[i:] - q[i]
    out.reference_s = float(run.t(run.joints.ns[i]))
    out.max_excursion_rad = np.abs(dq).max(axis=0).tolist()
    out.final_change_rad, out.q_at_reference_rad = dq[-1].tolist(), q[i].tolist()
    return out


def timing_metrics(run: Run) -> TimingMetrics:
    c = run.clock if len(run.clock) else run.contact
    out = TimingMetrics(ticks=int(len(c)))
    if len(c) < 2:
        return out
    sim = (c.ns[-1] - c.ns[0]) * 1e-9
    out.sim_span_s = float(sim)
    if c.pub_ns is None or c.pub_ns[0] <= 0:
        return out
    wall = (c.pub_ns[-1] - c.pub_ns[0]) * 1e-9
    out.wall_with_startup_s = float((c.pub_ns[-1] - c.pub_first_ns) * 1e-9)
    if wall > 0:
        out.wall_s, out.real_time_factor = float(wall), float(sim / wall)
    return out


def thruster_residual_metrics(run: Run, params: ObserverParams, geometry: ThrusterGeometry,
                              merge_gap: float = 0.0) -> ThrusterResidualMetrics:
    part = thruster_residual(run, params, geometry)
    if part is None:
        return ThrusterResidualMetrics()
    free = contact_free(run, part.ns, episodes(run, merge_gap), _decay_ns(params))
    if not free.any():
        return ThrusterResidualMetrics()
    r, rest = part.residual[free], part.residual[free] - part.thrusters[free]
    return ThrusterResidualMetrics(
        ticks=int(free.sum()), rms_residual_Nm=np.sqrt(np.mean(r ** 2, axis=0)).tolist(),
        rms_without_thruster_part_Nm=np.sqrt(np.mean(rest ** 2, axis=0)).tolist())


def coverage(run: Run) -> dict[str, Coverage]:
    """First and last stamp [s] of each series (a late recorder misses the first ticks)."""
    series: dict[str, Series] = {
        T.CLOCK.name: run.clock, T.TRUTH_CONTACT.name: run.contact, T.TRUTH_COM.name: run.com,
        T.TRUTH_BASE_ODOM.name: run.base_q, T.TRUTH_JOINT_STATES.name: run.joints,
        T.OBSERVER_CONTACT.name: run.obs_contact, T.OBSERVER_RESIDUAL_MOMENTUM.name: run.res_m}
    return {k: Coverage(float(run.t(v.ns[0])), float(run.t(v.ns[-1])), len(v))
            for k, v in series.items() if len(v)}


def compute_metrics(run: Run, params: ObserverParams, geometry: ThrusterGeometry,
                    merge_gap: float = 0.0) -> Metrics:
    return Metrics(
        bag=str(run.bag), scenario=run.scenario, bag_problems=run.problems,
        missing_topics=run.missing, coverage=coverage(run),
        observer_config=ObserverConfig(params.source, params.K_m, params.threshold_m.tolist(),
                                       params.threshold_tau.tolist()),
        contact=contact_metrics(run, merge_gap),
        detection=detection_metrics(run, params, merge_gap),
        isolation=isolation_metrics(run, params, merge_gap),
        com=com_metrics(run, merge_gap), attitude=attitude_metrics(run, merge_gap),
        joints=joint_metrics(run, merge_gap),
        modes=[ModeChange(float(run.t(ns)), m) for ns, m in run.modes],
        timing=timing_metrics(run),
        thruster_residual=thruster_residual_metrics(run, params, geometry, merge_gap),
        grasp=grasp_metrics(run))


# ================================================================ run summary
@dataclass
class RunSummary:
    """A run's headline figures, flat: one row of a campaign's ``runs.csv`` (None: not
    applicable, e.g. no contact or no tick after the transient)."""

    body: str | None                         # the true contact body at the first contact
    detected: bool                           # a detection at or after the first contact
    detection_delay_s: float | None          # t_d - t_c when detected
    isolated_body: str | None                # the body the observer names in most ticks
    right_body_fraction: float | None        # correct-link / contact ticks, after the transient
    isolation_error_median_m: float | None   # contact-point error after the transient
    isolation_error_p95_m: float | None
    force_error_median: float | None         # relative force error after the transient
    false_alarm: bool                        # a detection without contact or outside every
                                             # [episode start, end + 5/K_m]
    peak_force_N: float | None
    impulse_Ns: float
    episodes: int


def run_summary(m: Metrics) -> RunSummary:
    """The :class:`RunSummary` of a run's metrics."""
    d, iso, c = m.detection, m.isolation, m.contact
    detected = d.detection_s is not None and d.delay_s is not None and d.delay_s >= 0
    after = iso.contact_ticks_after_transient
    return RunSummary(
        body=c.first_contact_link, detected=detected,
        detection_delay_s=d.delay_s if detected else None,
        isolated_body=(max(iso.isolated_links, key=iso.isolated_links.get)
                       if iso.isolated_links else None),
        right_body_fraction=iso.correct_link_ticks_after_transient / after if after else None,
        isolation_error_median_m=iso.point_error_m.median,
        isolation_error_p95_m=iso.point_error_m.p95,
        force_error_median=iso.force_error_rel.median,
        false_alarm=bool(d.false_alarm or (d.false_alarm_ticks or 0) > 0),
        peak_force_N=c.peak_force_N, impulse_Ns=c.impulse_Ns, episodes=c.episodes)
