"""Bag -> the time series of the analysis (:class:`Run`), and the configuration it reads.

Reads a recorded bag (rosbag2 directory or ``.mcap``), truth topics included
(this is analysis, not flight software); a damaged bag is read as far as it
is readable and ``Run.problems`` says what was lost.

Samples
-------
Every stamped topic is de-duplicated by ``header.stamp`` (the plant re-sends
tick 0 at start-up; the first copy's values are kept, the last copy's publish
time) and sorted by stamp. Times are simulation time (the plant starts at
t = 0). A recorder that joined late misses the first ticks: the "initial"
values of the metrics are then those of the first recorded sample, and the
report says when the truth series start. A *tick* is the median stamp spacing
of ``/truth/contact``.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from msgs_py import topics as T
from msgs_py.bag import BagMessage, Deserializer, RawMessage, bag_namespace, iter_raw
from msgs_py.cdr import DecodeError
from msgs_py.codecs import JointsCodec, topic_codecs
from msgs_py.convert import MessageError, stamp_ns
from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import JOINT_NAMES, load_actuators
from sim_bridge.thrusters import ThrusterCluster

ROSOUT = "/rosout"                     # rcl's log topic (the plant logs the scenario name there)
_SCENARIO_LOG = re.compile(r"scenario '([^']+)'")
NONE = "none"                          # frame_id of a contact topic without contact

READ_TOPICS = (T.CLOCK, T.TRUTH_CONTACT, T.TRUTH_CONTACT_POINT, T.TRUTH_COM, T.TRUTH_BASE_ODOM,
               T.TRUTH_JOINT_STATES, T.TRUTH_THRUSTERS, T.ACTUATORS_BASE_WRENCH,
               T.OBSERVER_STATUS, T.OBSERVER_CONTACT, T.OBSERVER_CONTACT_POINT,
               T.OBSERVER_RESIDUAL_MOMENTUM, T.OBSERVER_RESIDUAL_JOINTS, T.CONTROL_MODE,
               T.TRUTH_WRIST_WRENCH, T.SENSORS_WRIST_WRENCH)
#: published only in a run with a grasp: not "absent" from the others
GRASP_TOPICS = tuple(t.name for t in READ_TOPICS if t.only_with == "grasp")
#: every topic name the analysis reads
ANALYSIS_TOPICS = tuple(t.name for t in READ_TOPICS) + (ROSOUT,)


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

    def columns(self, cols: slice) -> "Series":
        """The same samples, values ``v[:, cols]`` only."""
        return Series(self.ns, self.v[:, cols], self.frames, self.pub_ns, self.pub_first_ns)


@dataclass
class Status:
    ns: np.ndarray          # int64 (n,)
    warn: np.ndarray        # bool (n,): a WARN that is a detection (names residual components)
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
    base_p: Series           # /truth/base_odom position of the base origin (n, 3) world
    joints: Series           # /truth/joint_states position (n, 7)
    thrust: Series           # /truth/thrusters effort: actual thrust [N] (n, thrusters)
    f_b_cmd: Series          # /actuators/base_wrench force: commanded f_b [N] (n, 3) base
    status: Status
    obs_contact: Series      # /observer/contact (n, 3) world, frames = isolated link
    obs_point: Series        # /observer/contact_point (n, 3) link frame
    res_m: Series            # /observer/residual_momentum (n, 3)
    res_tau: Series          # /observer/residual_joints effort (n, 7)
    modes: list[tuple[int, str]]
    wrist: Series            # /truth/wrist_wrench (n, 6) force, torque in ee (a grasp only)
    wrist_measured: Series   # /sensors/wrist_wrench (n, 6)
    problems: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)   # topics with no message

    def t(self, ns) -> np.ndarray | float:
        """Seconds since the run's start."""
        return (np.asarray(ns, dtype=np.int64) - self.t0_ns) * 1e-9

    @property
    def end_s(self) -> float:
        """Time of the last tick (of /clock, else /truth/contact) [s]."""
        c = self.clock if len(self.clock) else self.contact
        return float(self.t(c.ns[-1])) if len(c) else 0.0


# ============================================================ configuration
@dataclass(frozen=True)
class ObserverParams:
    K_m: float                  # [1/s]
    threshold_m: np.ndarray     # (3,) [N m]
    threshold_tau: np.ndarray   # (7,) [N m]
    source: str
    thrust: str = "pwm_model"   # the observer's base wrench (observer.thrust): pwm_model | allocated


@dataclass(frozen=True)
class ThrusterGeometry:
    """The plant's thruster wrench map (``sim_bridge.thrusters``), about the base origin, in B."""

    names: tuple[str, ...]
    force_map: np.ndarray       # (3, n) [N per N of thrust]
    torque_map: np.ndarray      # (3, n) [N m per N of thrust]
    pwm_period: float           # [s]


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
                          np.asarray(cfg.threshold_tau, float), _display(path), cfg.thrust)


def thruster_geometry(path: str | Path = CONFIG_DIR / "actuators.yaml") -> ThrusterGeometry:
    cfg = load_actuators(path).thrusters
    cluster = ThrusterCluster(cfg)
    return ThrusterGeometry(tuple(cfg.names), cluster.force_map, cluster.torque_map,
                            cfg.pwm_period)


# ================================================================== reading
class _Collector:
    """Accumulates one topic's samples keyed by stamp (first copy's values): ``values`` of the
    ROS message, or, faster, ``parsed`` of the payload its ``codec`` parses from the bytes
    (msgs_py/codecs.py, about 5x cheaper than a rosidl message; the same float64s)."""

    def __init__(self, k: int, frames: bool, values: Callable, codec=None,
                 parsed: Callable | None = None):
        self.k, self.has_frames, self.values_of = k, frames, values
        self.codec, self.parsed = codec, parsed
        self.values: dict[int, tuple] = {}
        self.pub_last: dict[int, int] = {}
        self.pub_first = 0

    def add(self, ns: int, msg, pub: int) -> None:
        self._add(ns, pub, lambda: (self.values_of(msg),
                                    msg.header.frame_id if self.has_frames else None))

    def add_bytes(self, topic: str, data: bytes, pub: int) -> bool:
        """Add a message from its bytes; False if the codec does not take them (another
        layout, entries or names: then :meth:`add` the message)."""
        try:
            ns, payload = self.codec.parse(data, topic)
        except (MessageError, DecodeError):
            return False
        self._add(ns, pub, lambda: self.parsed(payload))
        return True

    def _add(self, ns: int, pub: int, value: Callable[[], tuple]) -> None:
        if not self.values and not self.pub_first:
            self.pub_first = pub
        if ns not in self.values:
            self.values[ns] = value()
        self.pub_last[ns] = pub

    def series(self) -> Series:
        keys = sorted(self.values)
        if not keys:
            return Series(np.zeros(0, dtype=np.int64), np.zeros((0, self.k)),
                          np.zeros(0, dtype=object), np.zeros(0, dtype=np.int64))
        v = np.array([self.values[k][0] for k in keys], dtype=float).reshape(len(keys), self.k)
        frames = (np.array([self.values[k][1] for k in keys], dtype=object) if self.has_frames
                  else None)
        return Series(np.array(keys, dtype=np.int64), v, frames,
                      np.array([self.pub_last[k] for k in keys], dtype=np.int64), self.pub_first)


def _xyz(v) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _named_values(msg, field_name: str, names: Sequence[str]) -> list[float]:
    """``field_name`` of a JointState in ``names`` order (NaN for a missing name)."""
    values = list(getattr(msg, field_name))
    got = list(msg.name)
    out = []
    for n in names:
        i = got.index(n) if n in got else -1
        out.append(float(values[i]) if 0 <= i < len(values) else math.nan)
    return out


def _pose(msg) -> tuple[float, ...]:
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    return (p.x, p.y, p.z, o.x, o.y, o.z, o.w)


def _collectors(thruster_names: Sequence[str]) -> dict[str, _Collector]:
    """One collector per stamped series topic: its width, frame_id kept or not, its values
    from the message and, parsed by its codec, from the payload (the same values)."""
    codecs = topic_codecs(None) | {T.TRUTH_THRUSTERS.name: JointsCodec(thruster_names, "effort")}

    def col(topic: T.Topic, k: int, frames: bool, values: Callable, parsed: Callable):
        return topic.name, _Collector(k, frames, values, codecs[topic.name], parsed)
    force = (lambda m: _xyz(m.wrench.force), lambda w: (tuple(w.force.tolist()), w.frame))
    point = (lambda m: _xyz(m.point), lambda p: (tuple(p.v.tolist()), p.frame))
    vector = (lambda m: _xyz(m.vector), lambda v: (tuple(v.tolist()), None))
    return dict([
        *(col(t, 3, True, *force) for t in (T.TRUTH_CONTACT, T.OBSERVER_CONTACT)),
        *(col(t, 3, True, *point) for t in (T.TRUTH_CONTACT_POINT, T.OBSERVER_CONTACT_POINT)),
        col(T.CLOCK, 1, False, lambda m: (stamp_ns(m.clock) * 1e-9,),
            lambda ns: ((ns * 1e-9,), None)),
        col(T.TRUTH_COM, 3, False, point[0], vector[1]),
        col(T.TRUTH_BASE_ODOM, 7, False, _pose,
            lambda o: (tuple(o.p_tb_t.tolist() + o.q_tb.tolist()), None)),
        col(T.TRUTH_JOINT_STATES, len(JOINT_NAMES), False,
            lambda m: _named_values(m, "position", JOINT_NAMES),
            lambda j: (tuple(j.position.tolist()), None)),
        col(T.TRUTH_THRUSTERS, len(thruster_names), False,
            lambda m: _named_values(m, "effort", thruster_names),
            lambda j: (tuple(j.effort.tolist()), None)),
        col(T.ACTUATORS_BASE_WRENCH, 3, False, force[0],
            lambda w: (tuple(w.force.tolist()), None)),
        *(col(t, 6, False, lambda m: _xyz(m.wrench.force) + _xyz(m.wrench.torque),
              lambda w: (tuple(w.force.tolist() + w.torque.tolist()), None))
          for t in (T.TRUTH_WRIST_WRENCH, T.SENSORS_WRIST_WRENCH)),
        col(T.OBSERVER_RESIDUAL_MOMENTUM, 3, False, *vector),
        col(T.OBSERVER_RESIDUAL_JOINTS, len(JOINT_NAMES), False,
            lambda m: _named_values(m, "effort", JOINT_NAMES),
            lambda j: (tuple(j.effort.tolist()), None))])


def _status_entry(msg) -> tuple[bool, str, list[str]] | None:
    """(detection, message, components) of the ``collision_observer`` status, or None."""
    st = next((s for s in msg.status if s.name == "collision_observer"),
              msg.status[0] if msg.status else None)
    if st is None:
        return None
    level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
    keys = [kv.key for kv in st.values]
    # A WARN that lists no residual component is a sensor fault, not a detection.
    contact = level != 0 and (not keys or any(
        k.startswith(("m_ext_c.", "tau_ext_star.")) for k in keys))
    return contact, st.message, keys


@dataclass
class _Reading:
    """Everything gathered in one pass over the bag."""

    series: dict[str, _Collector]
    status: dict[int, tuple[bool, str, list[str]]] = field(default_factory=dict)
    modes: list[tuple[int, str]] = field(default_factory=list)
    scenario: str = ""
    counts: dict[str, int] = field(default_factory=lambda: {t.name: 0 for t in READ_TOPICS})
    plant_logger: str = "plant"    # the plant's logger in the run's namespace (/rosout is global)

    def take_raw(self, raw: RawMessage, message: Deserializer) -> None:
        """File one bag message from its bytes (a series topic's parsed by its codec when it
        takes them, else the ROS message)."""
        col = self.series.get(raw.topic)
        if col is not None and col.add_bytes(raw.topic, raw.data, raw.publish_time):
            self.counts[raw.topic] += 1
        else:
            self.take(BagMessage(raw.topic, raw.log_time, message(raw), raw.publish_time))

    def take(self, m) -> None:
        """File one bag message."""
        topic, msg = m.topic, m.msg
        if topic in self.counts:
            self.counts[topic] += 1
        if topic == ROSOUT:
            hit = _SCENARIO_LOG.search(msg.msg) if not self.scenario else None
            if hit and msg.name == self.plant_logger:
                self.scenario = hit.group(1)
        elif topic == T.CONTROL_MODE.name:
            if not self.modes or self.modes[-1][1] != msg.data:
                self.modes.append((m.log_time, msg.data))
        elif topic == T.CLOCK.name:
            self.series[topic].add(stamp_ns(msg.clock), msg, m.publish_time)
        elif topic == T.OBSERVER_STATUS.name:
            ns = stamp_ns(msg.header.stamp)
            entry = _status_entry(msg) if ns not in self.status else None
            if entry is not None:
                self.status[ns] = entry
        else:
            self.series[topic].add(stamp_ns(msg.header.stamp), msg, m.publish_time)


def load_run(bag: str | Path, progress: Callable[[str], None] = lambda s: None,
             thruster_names: Sequence[str] | None = None) -> Run:
    """Read the topics of the analysis from ``bag`` (what is readable of a damaged one).

    ``thruster_names``: the columns of ``Run.thrust`` (default: config/actuators.yaml's).
    Raises :class:`msgs_py.bag.BagError` if ``bag`` is not a bag, :class:`AnalysisError`
    if no simulation time can be read from it.
    """
    bag = Path(bag)
    problems: list[str] = []
    namespace = bag_namespace(bag, T.CATALOG)       # a namespaced run's: read there
    reading, message, n = _reading(thruster_names, namespace), Deserializer(bag), 0
    # File order (a topic's messages in the order written, i.e. published: each topic
    # has one producer), not log-time order, which the series, sorted by stamp, need not
    # and the library pays for per message (a heap over the chunks)
    for n, raw in enumerate(iter_raw(bag, ANALYSIS_TOPICS, order="file", problems=problems,
                                     namespace=namespace), 1):
        if n % 20000 == 0:
            progress(f"read {n} messages (t = {raw.log_time * 1e-9:.2f} s)")
        reading.take_raw(raw, message)
    progress(f"read {n} messages")
    return _run(bag, reading, problems)


def run_from_messages(bag: Path, messages: Iterable[BagMessage],
                      thruster_names: Sequence[str] | None = None,
                      problems: list[str] | None = None, namespace: str = "/") -> Run:
    """The :class:`Run` of messages as a bag gives them (topic, log time, message, publish
    time; in log-time order; the catalog's names): a bag's, or a run's own as it records
    them. ``bag`` names the run (its scenario when no ``/rosout`` line of the plant in
    ``namespace`` does)."""
    reading = _reading(thruster_names, namespace)
    for m in messages:
        reading.take(m)
    return _run(Path(bag), reading, problems if problems is not None else [])


def _reading(thruster_names: Sequence[str] | None, namespace: str) -> _Reading:
    names = thruster_names if thruster_names is not None else thruster_geometry().names
    plant_logger = ".".join(namespace.strip("/").split("/") + ["plant"]).strip(".")
    return _Reading(_collectors(names), plant_logger=plant_logger)


def _run(bag: Path, reading: _Reading, problems: list[str]) -> Run:
    s = {k: col.series() for k, col in reading.series.items()}
    status = reading.status
    if not any(len(x) for x in s.values()) and not status:
        raise AnalysisError(f"{bag}: no simulation-time message readable"
                            + (f" ({problems[0]})" if problems else ""))
    clock, contact = s[T.CLOCK.name], s[T.TRUTH_CONTACT.name]
    ref = contact if len(contact) > 1 else clock
    tick = int(np.median(np.diff(ref.ns))) if len(ref) > 1 else 5_000_000
    keys = sorted(status)
    st = Status(np.array(keys, dtype=np.int64), np.array([status[k][0] for k in keys], bool),
                [status[k][1] for k in keys], [status[k][2] for k in keys])
    odom = s[T.TRUTH_BASE_ODOM.name]
    return Run(bag=bag, scenario=reading.scenario or _name_from_path(bag),
               t0_ns=0,                     # simulation time: the plant starts at 0
               tick_ns=tick, clock=clock, contact=contact,
               contact_point=s[T.TRUTH_CONTACT_POINT.name], com=s[T.TRUTH_COM.name],
               base_q=odom.columns(slice(3, 7)), base_p=odom.columns(slice(0, 3)),
               joints=s[T.TRUTH_JOINT_STATES.name], thrust=s[T.TRUTH_THRUSTERS.name],
               f_b_cmd=s[T.ACTUATORS_BASE_WRENCH.name], status=st,
               obs_contact=s[T.OBSERVER_CONTACT.name], obs_point=s[T.OBSERVER_CONTACT_POINT.name],
               res_m=s[T.OBSERVER_RESIDUAL_MOMENTUM.name],
               res_tau=s[T.OBSERVER_RESIDUAL_JOINTS.name], modes=reading.modes,
               wrist=s[T.TRUTH_WRIST_WRENCH.name],
               wrist_measured=s[T.SENSORS_WRIST_WRENCH.name], problems=problems,
               missing=[k for k, v in reading.counts.items() if v == 0 and k not in GRASP_TOPICS])


def _name_from_path(bag: Path) -> str:
    return bag.stem if bag.suffix == ".mcap" else bag.name
