"""The campaign file: a base scenario, its dispersions, a seed and a run count.

A ROS-style parameter file like every config (``/**: ros__parameters: campaign:``),
validated on load with file and dotted field in each error::

    config/campaigns/x.yaml: campaign.dispersions.contact.magnitude.uniform: must be >= 0, got -2

Fields of ``campaign``: ``name``, ``description``, ``scenario`` (the base
scenario, relative to the campaign file), ``seed``, ``runs``, ``time_limit``
[s wall] per run (default 600), ``duration`` [s] (replaces the scenario's),
and ``dispersions``, each optional:

* ``contact``: a scripted force at a point of a body's outer contact surface
  (:mod:`tools.campaign.surface`), pushing inward: ``body``, ``magnitude`` [N],
  ``duration`` [s], ``start`` [s], ``tilt_deg`` (from the inward normal; default 0).
  It replaces the scenario's own scripted forces;
* ``obstacles``: ``<name>: {offset: [dx, dy, dz]}`` [m], the obstacle of the base
  scenario moved by a uniform draw in +-offset per axis (a sphere's centre, a
  plane's point);
* ``noise_seed``: true: the scenario's seed (every sensor's noise) drawn per run;
* ``joint_offset`` [rad]: each initial joint position moved by a uniform draw in +-offset;
* ``observer``: ``threshold_scale`` (both Eq. 22 threshold vectors times it),
  ``k_f``, ``k_m``, ``k_tau`` [1/s];
* ``reaction``: the controller's reaction on (true) or off;
* ``manoeuvre``: ``distance`` [m], ``peak_speed`` [m/s], ``start`` [s] of the
  base scenario's manoeuvre.

Each dispersed value is a distribution, a mapping with one key:
``uniform: [lo, hi]``, ``choice: [a, b, ...]`` (a random pick) or ``cycle: [a, b, ...]``
(run i takes element i mod n: a balanced sweep). Run i's draws come from
streams seeded by (campaign seed, i, the input's name) alone, so a run's inputs
never depend on the other runs, on the order they run in or on the other
dispersions: ``--resume`` reruns exactly the same inputs.
"""
from __future__ import annotations

import copy
import functools
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sim_bridge.config import CONFIG_DIR, Fields, load_section
from sim_bridge.model import RobotModel, build_model
from sim_bridge.schema import (BODY_NAMES, N_JOINTS, RobotConfig, ScenarioConfig, load_robot,
                               load_scenario)
from tools.campaign.surface import RobotSurface
from tools.loop import applies_to, ros_parameters, scenario_section

DEFAULT_TIME_LIMIT = 600.0     # [s wall] one run
KINDS = ("uniform", "choice", "cycle")
CONTACT_FORCE = "campaign_contact"   # the scripted force's name in a run's scenario
OBSERVER_GAINS = ("k_f", "k_m", "k_tau")                  # [1/s]
MANOEUVRE_UNITS = {"distance": "m", "peak_speed": "m_per_s", "start": "s"}


# ============================================================ distributions
@dataclass(frozen=True)
class Dist:
    """One dispersed value: ``kind`` (uniform, choice, cycle) over ``values``."""

    kind: str
    values: tuple

    def draw(self, rng: np.random.Generator, run: int) -> Any:
        if self.kind == "uniform":
            return float(rng.uniform(*self.values))
        if self.kind == "cycle":
            return self.values[run % len(self.values)]
        return self.values[int(rng.integers(len(self.values)))]

    @property
    def swept(self) -> tuple:
        """The values a choice or cycle takes (empty for a uniform draw)."""
        return () if self.kind == "uniform" else self.values


def read_dist(f: Fields, key: str, kind: str = "number", choices: tuple[str, ...] = (),
              ge: float | None = None, gt: float | None = None, lt: float | None = None
              ) -> Dist:
    """The distribution at ``f.key``; ``kind`` of its values: number (in the range), text
    (one of ``choices``) or flag."""
    d = f.sub(key)
    present = [k for k in KINDS if d.has(k)]
    if len(present) != 1:
        raise f.error(key, f"must hold exactly one of {', '.join(KINDS)} (a distribution), "
                           f"got {', '.join(d.keys()) or 'nothing'}")
    which = present[0]
    if which == "uniform":
        if kind != "number":
            raise d.error(which, f"a uniform draw needs numbers; use choice or cycle for a {kind}")
        lo, hi = d.vector(which, 2, ge=ge, gt=gt)
        # (a value already refused reads as NaN: its line is recorded, no second one here)
        if math.isfinite(lo) and math.isfinite(hi) and (
                not lo <= hi or lt is not None and not hi < lt):
            bound = f" < {lt:g}" if lt is not None else ""
            d.fail(which, f"must be [lo, hi] with lo <= hi{bound}, got [{lo:g}, {hi:g}]")
        values: tuple = (lo, hi)
    else:
        values = tuple(_element(d, which, i, v, kind, choices, ge, gt, lt)
                       for i, v in enumerate(d.items(which)))
    d.done()
    return Dist(which, values)


def _element(d: Fields, key: str, i: int, v: Any, kind: str, choices: tuple[str, ...],
             ge, gt, lt) -> Any:
    where = f"{key}[{i}]"
    if kind == "flag":
        if not isinstance(v, bool):
            raise d.error(where, f"must be true or false, got {v!r}")
        return v
    if kind == "text":
        if v not in choices:
            raise d.error(where, f"must be one of {list(choices)}, got {v!r}")
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise d.error(where, f"must be a finite number, got {v!r}")
    for bound, ok, text in ((ge, lambda b: v >= b, ">="), (gt, lambda b: v > b, ">"),
                            (lt, lambda b: v < b, "<")):
        if bound is not None and not ok(bound):
            raise d.error(where, f"must be {text} {bound:g}, got {v:g}")
    return float(v)


# ============================================================== dispersions
@dataclass(frozen=True)
class ContactDispersion:
    body: Dist
    magnitude: Dist          # [N]
    duration: Dist           # [s]
    start: Dist              # [s]
    tilt_deg: Dist | None    # from the inward normal


@dataclass(frozen=True)
class Dispersions:
    contact: ContactDispersion | None = None
    obstacles: dict[str, np.ndarray] = field(default_factory=dict)   # name -> +-offset [m]
    noise_seed: bool = False
    joint_offset: float = 0.0                                        # [rad] +-
    threshold_scale: Dist | None = None
    gains: dict[str, Dist] = field(default_factory=dict)             # k_f, k_m, k_tau
    reaction: Dist | None = None
    manoeuvre: dict[str, Dist] = field(default_factory=dict)         # distance, peak_speed, start


def _contact(f: Fields, duration: float) -> ContactDispersion:
    c = ContactDispersion(
        body=read_dist(f, "body", "text", BODY_NAMES), magnitude=read_dist(f, "magnitude", gt=0),
        duration=read_dist(f, "duration", gt=0), start=read_dist(f, "start", ge=0, lt=duration),
        tilt_deg=read_dist(f, "tilt_deg", ge=0, lt=90) if f.has("tilt_deg") else None)
    f.done()
    return c


def _dispersions(f: Fields, scenario: ScenarioConfig) -> Dispersions:
    out: dict[str, Any] = {}
    if f.has("contact"):
        out["contact"] = _contact(f.sub("contact"), scenario.duration)
    if f.has("obstacles"):
        known = {ob.name for ob in scenario.obstacles}
        obstacles = {}
        for name, of in f.subs("obstacles").items():
            if name not in known:
                raise f.error(f"obstacles.{name}", f"no obstacle '{name}' in the scenario "
                                                   f"(it has {', '.join(sorted(known)) or 'none'})")
            obstacles[name] = of.vector("offset", 3, ge=0)
            of.done()
        out["obstacles"] = obstacles
    out["noise_seed"] = f.flag("noise_seed", default=False)
    out["joint_offset"] = f.number("joint_offset", default=0.0, ge=0)
    if f.has("observer"):
        o = f.sub("observer")
        if o.has("threshold_scale"):
            out["threshold_scale"] = read_dist(o, "threshold_scale", gt=0)
        out["gains"] = {k: read_dist(o, k, gt=0) for k in OBSERVER_GAINS if o.has(k)}
        o.done()
    if f.has("reaction"):
        out["reaction"] = read_dist(f, "reaction", "flag")
    if f.has("manoeuvre"):
        if scenario.controller.manoeuvre is None:
            raise f.error("manoeuvre", "the scenario has no controller.manoeuvre to disperse")
        m = f.sub("manoeuvre")
        out["manoeuvre"] = {k: read_dist(m, k, ge=0 if k == "start" else None,
                                         gt=None if k == "start" else 0)
                            for k in MANOEUVRE_UNITS if m.has(k)}
        m.done()
    f.done()
    return Dispersions(**out)


# ================================================================= campaign
@dataclass(frozen=True)
class Campaign:
    name: str
    description: str
    source: Path             # the campaign file
    scenario_path: Path
    scenario: ScenarioConfig  # the base scenario (with ``duration`` applied)
    seed: int
    runs: int
    time_limit: float        # [s wall] one run
    duration: float | None   # [s] replaces the scenario's
    dispersions: Dispersions

    @property
    def swept(self) -> dict[str, tuple]:
        """The inputs that a choice or cycle sweeps over a few values (the report groups by
        them: a ROC curve over ``threshold_scale``)."""
        d = self.dispersions
        named = {"threshold_scale": d.threshold_scale, "reaction": d.reaction, **d.gains}
        return {k: v.swept for k, v in named.items() if v is not None and v.swept}


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file (ConfigError naming file and field)."""
    path = Path(path)
    f = load_section(path, "campaign")
    scenario_path = (path.parent / f.text("scenario")).resolve()
    if not scenario_path.is_file():
        raise f.error("scenario", f"no such file {scenario_path}")
    scenario = load_scenario(scenario_path)
    duration = f.number("duration", gt=0) if f.has("duration") else None
    if duration is not None:
        scenario = _with_duration(scenario_path, duration)
    campaign = Campaign(
        name=f.text("name"), description=f.text("description", default=""), source=path,
        scenario_path=scenario_path, scenario=scenario, seed=f.integer("seed", ge=0),
        runs=f.integer("runs", ge=1),
        time_limit=f.number("time_limit", default=DEFAULT_TIME_LIMIT, gt=0), duration=duration,
        dispersions=_dispersions(f.sub("dispersions"), scenario) if f.has("dispersions")
        else Dispersions())
    f.done()
    return campaign


def _with_duration(scenario_path: Path, duration: float) -> ScenarioConfig:
    doc = copy.deepcopy(_read_yaml(scenario_path))
    scenario_section(doc)["duration"] = duration
    return ScenarioConfig.from_fields(Fields(scenario_section(doc), str(scenario_path),
                                             "scenario"))


@functools.lru_cache(maxsize=16)
def _read_yaml(path: Path) -> dict:
    """A parameter file's document, parsed once (callers copy before changing it)."""
    return yaml.safe_load(path.read_text())


# ============================================================== run inputs
@dataclass(frozen=True)
class RunInputs:
    """What run ``run`` gets: its dispersed values (``values``: the CSV's input columns)
    and the parameter file the loop runs (``document``: scenario and observer sections)."""

    run: int
    values: dict[str, Any]
    document: dict

    def write(self, path: Path) -> Path:
        path.write_text(yaml.safe_dump(self.document, sort_keys=False))
        return path


def _stream(seed: int, run: int, name: str) -> np.random.Generator:
    """The random stream of one input of one run (module docstring)."""
    return np.random.default_rng(np.random.SeedSequence([seed, run, zlib.crc32(name.encode())]))


def run_inputs(c: Campaign, run: int, config_dir: Path = CONFIG_DIR) -> RunInputs:
    """Draw run ``run``'s inputs and build its parameter file (a pure function of the
    campaign file and ``run``)."""
    d = c.dispersions
    doc = copy.deepcopy(_read_yaml(c.scenario_path))
    s = scenario_section(doc)
    s["name"] = f"{c.name}_{run:04d}"
    if c.duration is not None:
        s["duration"] = c.duration
    values: dict[str, Any] = {}
    if d.noise_seed:
        s["seed"] = values["noise_seed"] = int(_stream(c.seed, run, "noise_seed").integers(2**31))
    if d.joint_offset > 0:
        dq = _stream(c.seed, run, "joint_offset").uniform(-d.joint_offset, d.joint_offset, N_JOINTS)
        q0 = np.asarray(s["initial_state"]["joint_positions"], float) + dq
        s["initial_state"]["joint_positions"] = [float(x) for x in q0]
        values.update({f"joint_offset_{i + 1}_rad": float(x) for i, x in enumerate(dq)})
    for name, half in d.obstacles.items():
        ob = s["obstacles"][name]
        key = "center" if ob["type"] == "sphere" else "point"
        delta = _stream(c.seed, run, f"obstacle.{name}").uniform(-half, half)
        ob[key] = [float(x) for x in np.asarray(ob[key], float) + delta]
        values.update({f"obstacle_{name}_{a}_m": float(x) for a, x in zip("xyz", ob[key])})
    if d.reaction is not None:
        on = d.reaction.draw(_stream(c.seed, run, "reaction"), run)
        s.setdefault("controller", {"initial_mode": "HOLD"})["reaction_enabled"] = values[
            "reaction"] = bool(on)
    for k, dist in d.manoeuvre.items():
        value = dist.draw(_stream(c.seed, run, f"manoeuvre.{k}"), run)
        s["controller"]["manoeuvre"][k] = values[f"manoeuvre_{k}_{MANOEUVRE_UNITS[k]}"] = value
    if d.contact is not None:
        values.update(_add_contact(c, run, s, config_dir))
    doc["/**/observer"] = {"ros__parameters": {"observer": _observer_section(c, run, values,
                                                                             config_dir)}}
    source = f"{c.source}: run {run}"
    ScenarioConfig.from_fields(Fields(s, source, "scenario"))       # what the loop will read
    return RunInputs(run, values, doc)


def _add_contact(c: Campaign, run: int, s: dict, config_dir: Path) -> dict[str, Any]:
    """The dispersed scripted force, on the run's initial configuration."""
    dc = c.dispersions.contact
    draw = {k: getattr(dc, k).draw(_stream(c.seed, run, f"contact.{k}"), run)
            for k in ("body", "magnitude", "duration", "start")}
    tilt = dc.tilt_deg.draw(_stream(c.seed, run, "contact.tilt_deg"), run) if dc.tilt_deg else 0.0
    initial = ScenarioConfig.from_fields(Fields(s, str(c.source), "scenario")).initial
    robot, model = _robot(config_dir)
    surface = RobotSurface.at_initial(robot, initial, model)
    hit = surface.contact(draw["body"], _stream(c.seed, run, "contact.point"), math.radians(tilt))
    force = draw["magnitude"] * hit.direction_w
    s["external_forces"] = {CONTACT_FORCE: {
        "link": hit.body, "point": [float(x) for x in hit.point_b],
        "force": [float(x) for x in force], "start": draw["start"], "duration": draw["duration"]}}
    return {"contact_body": hit.body, "magnitude_N": draw["magnitude"],
            "contact_duration_s": draw["duration"], "contact_start_s": draw["start"],
            "tilt_deg": tilt,
            **{f"point_{a}_m": float(x) for a, x in zip("xyz", hit.point_b)},
            **{f"force_{a}_N": float(x) for a, x in zip("xyz", force)}}


@functools.lru_cache(maxsize=4)
def _robot(config_dir: Path) -> tuple[RobotConfig, RobotModel]:
    """The robot and its model (built once: every run's contact is drawn on it)."""
    robot = load_robot(config_dir / "robot.yaml")
    return robot, build_model(robot)


def _observer_section(c: Campaign, run: int, values: dict, config_dir: Path) -> dict:
    """The observer section with the dispersed thresholds and gains (in every run's file, so
    that it is whole: the analysis reads its K_m and thresholds there)."""
    d = c.dispersions
    section = copy.deepcopy(next(
        params["observer"] for key, params in ros_parameters(config_dir / "observer.yaml")
        if applies_to(key, "observer") and "observer" in params))
    if d.threshold_scale is not None:
        k = values["threshold_scale"] = d.threshold_scale.draw(
            _stream(c.seed, run, "threshold_scale"), run)
        th = section["thresholds"]
        for name in ("m_ext_c", "tau_ext_star"):
            th[name] = [float(x) * k for x in th[name]]
    for name, dist in d.gains.items():
        section["gains"][name] = values[f"{name}_per_s"] = dist.draw(_stream(c.seed, run, name),
                                                                     run)
    return section
