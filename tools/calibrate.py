"""``freeflyer calibrate-thresholds``: detection thresholds (Eq. 22) from a contact-free run.

Runs a contact-free scenario with every noise source and actuator
non-ideality on through the real graph (:func:`tools.launch.launch`,
recorded; default ``config/scenarios/calibration_nominal.yaml``: the nominal
manoeuvre of ``collision_reaction.yaml`` without the obstacle), or reads an
existing bag (``--bag``), and takes per component the largest |residual| of
``/observer/residual_momentum`` (m̂_ext,c, 3) and ``/observer/residual_joints``
(τ̂*_ext, 7) after ``--settle`` seconds of simulation time (default 0.5 s:
the observer starts from r = 0, the manoeuvre at 0.5 s)::

    suggested_k = ceil_2(margin * max_t |r_k(t)|)      margin default 2

where ceil_2 rounds up to two significant digits (so a suggestion is never
below margin x max). They are printed next to the current values of
``config/observer.yaml`` and the margin each of those has (current / max);
``--write`` puts the suggestions into the file's ``thresholds`` block, editing
the two lines (``m_ext_c: [...]``, ``tau_ext_star: [...]``) in place so every
comment stays, and checks the result loads.

A bag with a true contact (``/truth/contact`` ``frame_id != none``) is
refused: its residuals are not noise.
"""
from __future__ import annotations

import math
import os
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from msgs_py import topics as T
from msgs_py.bag import BagError, bag_namespace, iter_messages
from nodes.signals import STOP_SIGNALS, Interrupted
from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import JOINT_NAMES

DEFAULT_SCENARIO = CONFIG_DIR / "scenarios" / "calibration_nominal.yaml"
DEFAULT_MARGIN = 2.0
DEFAULT_SETTLE = 0.5        # [s] simulation time ignored at the start
M_NAMES = tuple(f"m_ext_c.{a}" for a in "xyz")
TAU_NAMES = tuple(f"tau_ext_star.{j}" for j in JOINT_NAMES)


class CalibrationError(Exception):
    """Calibration impossible (one-line message)."""


@dataclass(frozen=True)
class Maxima:
    """Per-component max |residual| over the run after the settling time."""

    m: np.ndarray          # (3,) [N m] m_ext_c_hat
    tau: np.ndarray        # (7,) [N m] tau_ext_star_hat
    t_m: np.ndarray        # (3,) [s] when each max occurs
    t_tau: np.ndarray      # (7,) [s]
    samples: int           # ticks used (per topic, the smaller count)
    span: tuple[float, float]   # [s] first and last stamp used
    problems: tuple[str, ...] = ()


def _stamp_s(stamp) -> float:
    return int(stamp.sec) + int(stamp.nanosec) * 1e-9


def residual_maxima(bag: str | Path, settle: float = DEFAULT_SETTLE) -> Maxima:
    """Max |component| of the two residuals in ``bag`` for t >= ``settle`` (stamps
    de-duplicated). Raises :class:`CalibrationError` if a residual is missing or the
    run has a true contact, :class:`BagError` if ``bag`` is not a bag."""
    problems: list[str] = []
    m: dict[float, np.ndarray] = {}
    tau: dict[float, np.ndarray] = {}
    contact: list[float] = []
    topics = [T.OBSERVER_RESIDUAL_MOMENTUM.name, T.OBSERVER_RESIDUAL_JOINTS.name,
              T.TRUTH_CONTACT.name]
    for msg in iter_messages(bag, topics, problems=problems,
                             namespace=bag_namespace(bag, T.CATALOG)):
        t = _stamp_s(msg.msg.header.stamp)
        if msg.topic == T.TRUTH_CONTACT.name:
            if msg.msg.header.frame_id != "none":
                contact.append(t)
            continue
        if t < settle:
            continue
        if msg.topic == T.OBSERVER_RESIDUAL_MOMENTUM.name:
            v = msg.msg.vector
            m.setdefault(t, np.array([v.x, v.y, v.z], float))
        else:
            names = list(msg.msg.name)
            effort = list(msg.msg.effort)
            try:
                tau.setdefault(t, np.array([effort[names.index(j)] for j in JOINT_NAMES], float))
            except (ValueError, IndexError):
                raise CalibrationError(f"{bag}: {T.OBSERVER_RESIDUAL_JOINTS.name} at t={t:.3f} s "
                                       f"does not carry {', '.join(JOINT_NAMES)}") from None
    if contact:
        raise CalibrationError(f"{bag}: the run has a true contact ({len(contact)} ticks from "
                               f"t={min(contact):.3f} s): calibrate on a contact-free run")
    for name, d in ((T.OBSERVER_RESIDUAL_MOMENTUM.name, m), (T.OBSERVER_RESIDUAL_JOINTS.name, tau)):
        if not d:
            raise CalibrationError(f"{bag}: no {name} message after t={settle:g} s"
                                   + (f" ({problems[0]})" if problems else ""))
    tm, ttau = np.array(sorted(m)), np.array(sorted(tau))
    vm = np.abs(np.array([m[t] for t in tm]))
    vtau = np.abs(np.array([tau[t] for t in ttau]))
    return Maxima(vm.max(axis=0), vtau.max(axis=0), tm[vm.argmax(axis=0)],
                  ttau[vtau.argmax(axis=0)], min(len(tm), len(ttau)),
                  (float(min(tm[0], ttau[0])), float(max(tm[-1], ttau[-1]))), tuple(problems))


def ceil_sig(x: float, digits: int = 2) -> float:
    """``x`` rounded up to ``digits`` significant digits (x > 0)."""
    if not (x > 0 and math.isfinite(x)):
        raise CalibrationError(f"cannot round a threshold of {x!r}")
    step = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    n = math.ceil(round(x / step, 9))
    return float(f"{n * step:.{digits}g}")


def suggest(maxima: Maxima, margin: float = DEFAULT_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """Suggested (m_ext_c, tau_ext_star) thresholds = ceil_2(margin * max)."""
    if not margin > 0:
        raise CalibrationError(f"margin must be > 0, got {margin:g}")
    return (np.array([ceil_sig(margin * x) for x in maxima.m]),
            np.array([ceil_sig(margin * x) for x in maxima.tau]))


def current_thresholds(config: str | Path) -> tuple[np.ndarray, np.ndarray]:
    from flight.observer import load_observer
    cfg = load_observer(config)
    return np.asarray(cfg.threshold_m, float), np.asarray(cfg.threshold_tau, float)


def format_table(maxima: Maxima, suggested: tuple[np.ndarray, np.ndarray],
                 current: tuple[np.ndarray, np.ndarray], margin: float, config: str) -> str:
    names = M_NAMES + TAU_NAMES
    mx = np.concatenate([maxima.m, maxima.tau])
    tmax = np.concatenate([maxima.t_m, maxima.t_tau])
    sug = np.concatenate(suggested)
    cur = np.concatenate(current)
    lines = [f"max |residual| over t = {maxima.span[0]:.3f} .. {maxima.span[1]:.3f} s "
             f"({maxima.samples} ticks); suggested = {margin:g} x max, rounded up to 2 "
             f"significant digits; current from {config}",
             f"{'component':<22} {'max [N m]':>10} {'at t [s]':>9} {'suggested':>10} "
             f"{'current':>8} {'current margin':>15}"]
    for n, a, t, s, c in zip(names, mx, tmax, sug, cur):
        cm = f"{c / a:.1f} x" if a > 0 else "inf"
        lines.append(f"{n:<22} {a:>10.4f} {t:>9.3f} {s:>10.4g} {c:>8.4g} {cm:>15}")
    return "\n".join(lines)


# ------------------------------------------------------------------- --write
def yaml_number(v: float) -> str:
    """``v`` as YAML that rcl and PyYAML both read as a float (YAML 1.1 reads 1e-05 as a
    string: no exponent)."""
    r = repr(float(v))
    if "e" in r or "E" in r:
        r = f"{float(v):.10f}".rstrip("0")
        r = r + "0" if r.endswith(".") else r
    return r


def yaml_list(values) -> str:
    return "[" + ", ".join(yaml_number(v) for v in values) + "]"


def edit_entry(text: str, block: str, key: str, value: str) -> str:
    """``text`` (a parameter file) with the one-line value of ``key:`` in the ``block:``
    mapping replaced by ``value``; anything after the value on the line (a comment) stays."""
    lines = text.splitlines(keepends=True)
    start = next((i for i, ln in enumerate(lines) if re.match(rf"^\s*{block}:", ln)), None)
    if start is None:
        raise CalibrationError(f"no '{block}:' block in the parameter file")
    indent = len(lines[start]) - len(lines[start].lstrip())
    found = None
    for i in range(start + 1, len(lines)):
        ln = lines[i]
        if ln.strip() and not ln.lstrip().startswith("#") and \
                len(ln) - len(ln.lstrip()) <= indent:
            break                                   # end of the block
        if re.match(rf"^\s*{key}\s*:", ln):
            if found is not None:
                raise CalibrationError(f"two '{key}:' lines in the {block} block")
            found = i
    if found is None:
        raise CalibrationError(f"no '{key}:' line in the {block} block")
    m = re.match(rf"^(\s*{key}\s*:\s*)(\[[^\]]*\]|[^#\s\[]+)(.*?)(\r?\n)?$", lines[found], re.S)
    if m is None:
        raise CalibrationError(f"line {found + 1}: '{key}:' has no one-line value")
    lines[found] = m.group(1) + value + m.group(3) + (m.group(4) or "")
    return "".join(lines)


def edit_thresholds(text: str, m_thr: np.ndarray, tau_thr: np.ndarray) -> str:
    """``text`` (observer.yaml) with the two threshold lists of its ``thresholds:`` block
    replaced, comments kept."""
    for key, values, n in (("m_ext_c", m_thr, 3), ("tau_ext_star", tau_thr, len(JOINT_NAMES))):
        if len(values) != n:
            raise CalibrationError(f"{key}: {len(values)} values for {n} components")
        text = edit_entry(text, "thresholds", key, yaml_list(values))
    return text


def write_edited(config: str | Path, text: str, load) -> None:
    """Replace ``config`` by ``text`` (atomically) if ``load(path)`` accepts it; else it is
    left as it was."""
    config = Path(config)
    tmp = config.with_name(config.name + ".calibrating")
    tmp.write_text(text)
    try:
        load(tmp)
    except Exception as exc:
        tmp.unlink()
        raise CalibrationError(f"the edited file would not load ({exc}); {config} unchanged") \
            from None
    os.replace(tmp, config)


def write_thresholds(config: str | Path, m_thr: np.ndarray, tau_thr: np.ndarray) -> None:
    """Edit ``config`` in place (atomically); the new file must load, else it is left as it was."""
    from flight.observer import load_observer
    write_edited(config, edit_thresholds(Path(config).read_text(), m_thr, tau_thr), load_observer)


# ---------------------------------------------------------------------- run
def require_contact_free(scenario: Path):
    """The scenario of file ``scenario``; CalibrationError if it has obstacles or scripted
    forces (a calibration needs a contact-free run)."""
    from sim_bridge.schema import load_scenario
    sc = load_scenario(scenario)
    if sc.obstacles or sc.forces:
        raise CalibrationError(f"{scenario}: has obstacles or scripted forces; calibration "
                               "needs a contact-free scenario")
    return sc


def record_run(scenario: Path, bag: Path, out=sys.stderr) -> None:
    """Run ``scenario`` through the real graph, recording every topic into ``bag``."""
    from tools.launch import LaunchOptions, launch
    require_contact_free(scenario)
    code = launch(LaunchOptions(scenario=scenario, bag=bag), out=out)
    if code - 128 in STOP_SIGNALS:         # interrupted: the command stops as the run did
        raise Interrupted(code - 128)
    if code != 0:
        raise CalibrationError(f"the run of {scenario} failed (launch exit {code}); see the log "
                               "above")


def main(args) -> int:
    """The ``freeflyer calibrate-thresholds`` subcommand (argparse namespace from tools/cli.py)."""
    def progress(s: str) -> None:
        print(f"[calibrate] {s}", file=sys.stderr, flush=True)

    try:
        if args.bag:
            bag = Path(args.bag)
        else:
            scenario = Path(args.scenario)
            bag = Path(args.record) if args.record else Path("bags") / (
                f"{scenario.stem}_{time.strftime('%Y%m%d-%H%M%S')}")
            progress(f"running {scenario} through the graph, recording {bag} "
                     "(node logs on stderr)")
            record_run(scenario, bag)
        progress(f"reading the residuals of {bag} (t >= {args.settle:g} s)")
        maxima = residual_maxima(bag, args.settle)
        suggested = suggest(maxima, args.margin)
        current = current_thresholds(args.config)
    except (BagError, CalibrationError, OSError) as exc:
        print(f"freeflyer calibrate-thresholds: {exc}", file=sys.stderr)
        return 2
    print(format_table(maxima, suggested, current, args.margin, args.config))
    print(f"observer.yaml lines: m_ext_c: {yaml_list(suggested[0])}")
    print(f"                     tau_ext_star: {yaml_list(suggested[1])}")
    if maxima.problems:
        print(f"freeflyer calibrate-thresholds: {'; '.join(maxima.problems)} (used: what is "
              "readable)", file=sys.stderr)
    if args.write:
        try:
            write_thresholds(args.config, *suggested)
        except (CalibrationError, OSError) as exc:
            print(f"freeflyer calibrate-thresholds: {exc}", file=sys.stderr)
            return 2
        print(f"wrote the suggested thresholds into {args.config}")
    return 1 if maxima.problems else 0
