"""A campaign's ``report.md``: the statistics per body and the figures, from its rows.

Per body (:func:`per_body`, over the ok runs whose true contact body it is):
runs, detected (share), missed, median detection delay, right-body rate (the
share of runs whose most-named body is the true one), median right-body
fraction after the transient, the median and the largest of the runs'
isolation-error medians, the median of their p95s, the median force error;
false alarms are counted over every run (a contact-free one included).

Figures: the isolation error per body (box plots of the runs' medians), the
detection delay (histogram), the right-body rate per body, the force error
against the dispersed magnitude (else the peak force), peak force and impulse
with the reaction on against off (when ``reaction`` is dispersed), and where
the thresholds are swept (``threshold_scale`` by choice or cycle) a ROC curve:
per threshold scale, the share of contact runs detected against the share of
runs with a false alarm.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from sim_bridge.schema import BODY_NAMES
from tools.analysis.figures import STYLE, pyplot
from tools.campaign.spec import Campaign


def _values(rows: list[dict], key: str) -> np.ndarray:
    """The rows' finite values of ``key``."""
    v = [r.get(key) for r in rows]
    return np.array([x for x in v if isinstance(x, (int, float)) and not isinstance(x, bool)
                     and math.isfinite(x)], float)


def _median(rows: list[dict], key: str) -> float | None:
    v = _values(rows, key)
    return float(np.median(v)) if len(v) else None


@dataclass(frozen=True)
class BodyStats:
    """One body's figures over its runs (module docstring)."""

    body: str
    runs: int
    detected: float                         # share of its runs
    missed: int
    detection_delay_median_s: float | None
    right_body_rate: float                  # share of runs isolated on the true body
    right_body_fraction_median: float | None
    isolation_error_median_m: float | None  # median over the runs of their medians
    isolation_error_max_median_m: float | None
    isolation_error_p95_median_m: float | None
    force_error_median: float | None


def per_body(rows: list[dict]) -> list[BodyStats]:
    """The per-body statistics of the ok rows, in body order (bodies without runs left out)."""
    ok = [r for r in rows if r["status"] == "ok"]
    out = []
    for body in BODY_NAMES:
        mine = [r for r in ok if r["body"] == body]
        if not mine:
            continue
        iso = _values(mine, "isolation_error_median_m")
        out.append(BodyStats(
            body, len(mine), float(np.mean([r["detected"] for r in mine])),
            sum(not r["detected"] for r in mine), _median(mine, "detection_delay_s"),
            float(np.mean([r["isolated_body"] == body for r in mine])),
            _median(mine, "right_body_fraction"), _median(mine, "isolation_error_median_m"),
            float(iso.max()) if len(iso) else None, _median(mine, "isolation_error_p95_m"),
            _median(mine, "force_error_median")))
    return out


def roc(rows: list[dict], key: str = "threshold_scale") -> list[tuple[float, float, float, int]]:
    """(threshold scale, detection rate over the contact runs, false-alarm rate over all runs,
    runs) per swept value, ascending."""
    ok = [r for r in rows if r["status"] == "ok" and r.get(key) is not None]
    out = []
    for value in sorted({r[key] for r in ok}):
        mine = [r for r in ok if r[key] == value]
        contact = [r for r in mine if r["body"]]
        out.append((value, float(np.mean([r["detected"] for r in contact])) if contact
                    else math.nan, float(np.mean([r["false_alarm"] for r in mine])), len(mine)))
    return out


# ================================================================== figures
def _by_body(plt, rows):
    stats = per_body(rows)
    data = [(s.body, _values([r for r in rows if r.get("body") == s.body and r["status"] == "ok"],
                             "isolation_error_median_m") * 100) for s in stats]
    data = [(b, v) for b, v in data if len(v)]
    if not data:
        return None
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.boxplot([v for _, v in data], tick_labels=[b for b, _ in data])
    ax.set_ylabel("isolation error, run median [cm]")
    return fig, ("Isolation error per body: box plots of the runs' median contact-point error "
                 "after the transient (|p_obs - p_true|, body frame).")


def _delay(plt, rows):
    v = _values([r for r in rows if r["status"] == "ok"], "detection_delay_s") * 1000
    if not len(v):
        return None
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.hist(v, bins=min(30, max(5, len(v) // 3)))
    ax.set_xlabel("detection delay [ms]")
    ax.set_ylabel("runs")
    return fig, f"Detection delay t_d - t_c of the {len(v)} detected runs."


def _right_body(plt, rows):
    stats = per_body(rows)
    if not stats:
        return None
    fig, ax = plt.subplots(figsize=(7, 3))
    x = np.arange(len(stats))
    ax.bar(x - 0.2, [s.right_body_rate for s in stats], 0.4, label="runs isolated on it")
    ax.bar(x + 0.2, [s.right_body_fraction_median or 0.0 for s in stats], 0.4,
           label="median right-body fraction of the contact ticks after the transient")
    ax.set_xticks(x, [s.body for s in stats])
    ax.set_ylim(0, 1.3)
    ax.set_yticks(np.linspace(0, 1, 6))
    ax.legend(loc="upper left")
    return fig, "Right-body rate per body (the true contact body named by the observer)."


def _force_error(plt, rows):
    ok = [r for r in rows if r["status"] == "ok" and r.get("force_error_median") is not None]
    key = "magnitude_N" if any("magnitude_N" in r for r in ok) else "peak_force_N"
    ok = [r for r in ok if r.get(key) is not None]
    if not ok:
        return None
    fig, ax = plt.subplots(figsize=(6, 3.2))
    for body in BODY_NAMES:
        mine = [r for r in ok if r["body"] == body]
        if mine:
            ax.scatter([r[key] for r in mine], [100 * r["force_error_median"] for r in mine],
                       s=12, label=body)
    ax.set_xlabel("force magnitude [N]" if key == "magnitude_N" else "peak contact force [N]")
    ax.set_ylabel("force error, run median [%]")
    ax.legend(ncol=2)
    return fig, (f"Relative force error |f_obs - f_true| / |f_true| after the transient "
                 f"against the {'dispersed magnitude' if key == 'magnitude_N' else 'peak force'}.")


def _reaction(plt, rows):
    ok = [r for r in rows if r["status"] == "ok" and r.get("reaction") is not None]
    groups = {on: [r for r in ok if r["reaction"] == on] for on in (True, False)}
    if not all(groups.values()):
        return None
    fig, axes = plt.subplots(1, 2, figsize=(7, 3))
    for ax, key, unit in zip(axes, ("peak_force_N", "impulse_Ns"), ("N", "N s")):
        ax.boxplot([_values(groups[True], key), _values(groups[False], key)],
                   tick_labels=["reaction on", "reaction off"])
        ax.set_ylabel(f"{key.rsplit('_', 1)[0].replace('_', ' ')} [{unit}]")
    return fig, (f"Peak contact force and impulse, reaction on ({len(groups[True])} runs) "
                 f"against off ({len(groups[False])} runs).")


def _roc(plt, rows):
    points = [p for p in roc(rows) if not math.isnan(p[1])]
    if len(points) < 2:
        return None
    fig, ax = plt.subplots(figsize=(4.5, 4))
    ax.plot([p[2] for p in points], [p[1] for p in points], "o-")
    for scale, det, fa, _ in points:
        ax.annotate(f"x{scale:g}", (fa, det), textcoords="offset points", xytext=(4, -10))
    ax.set_xlabel("false-alarm rate (runs)")
    ax.set_ylabel("detection rate (contact runs)")
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(-0.05, 1.05)
    return fig, ("ROC: per threshold scale (Eq. 22 thresholds times it), detection against "
                 "false alarms.")


FIGURES: dict[str, Callable] = {
    "isolation_error_per_body.png": _by_body, "detection_delay.png": _delay,
    "right_body_rate.png": _right_body, "force_error_vs_magnitude.png": _force_error,
    "reaction_on_off.png": _reaction, "roc.png": _roc}


# =================================================================== report
def _f(x, scale: float = 1.0, fmt: str = ".2f") -> str:
    return "-" if x is None else format(x * scale, fmt)


def _table(rows: list[dict]) -> list[str]:
    lines = ["| body | runs | detected | missed | delay median [ms] | right-body rate | "
             "right-body fraction | isolation error median / max [cm] | p95 median [cm] | "
             "force error median [%] |", "|" + " --- |" * 10]
    for s in per_body(rows):
        lines.append(f"| {s.body} | {s.runs} | {_f(s.detected, 100, '.0f')} % | {s.missed} | "
                     f"{_f(s.detection_delay_median_s, 1000, '.0f')} | "
                     f"{_f(s.right_body_rate, 100, '.0f')} % | "
                     f"{_f(s.right_body_fraction_median, 100, '.0f')} % | "
                     f"{_f(s.isolation_error_median_m, 100)} / "
                     f"{_f(s.isolation_error_max_median_m, 100)} | "
                     f"{_f(s.isolation_error_p95_median_m, 100)} | "
                     f"{_f(s.force_error_median, 100, '.1f')} |")
    return lines


def write_report(c: Campaign, rows: list[dict], out: Path) -> Path:
    """``out/report.md`` and its figures; the report's path."""
    import matplotlib
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] == "failed"]
    lines = [f"# Campaign {c.name}", "", c.description, "",
             f"Campaign file `{c.source}`, base scenario `{c.scenario_path.name}`, seed {c.seed}: "
             f"{len(rows)} runs, {len(ok)} ok, {len(failed)} failed; "
             f"{sum(bool(r['false_alarm']) for r in ok)} runs with a false alarm. "
             "Definitions: `tools/analysis/metrics.py` (`RunSummary`) and "
             "`tools/campaign/report.py`; every run's row is in `runs.csv`.", "",
             "## Per body", ""] + _table(rows)
    if c.swept.get("threshold_scale"):
        lines += ["", "## Threshold sweep", "", "| threshold scale | runs | detection rate | "
                  "false-alarm rate |", "| --- | --- | --- | --- |"]
        lines += [f"| {s:g} | {n} | {_f(d, 100, '.0f')} % | {_f(fa, 100, '.0f')} % |"
                  for s, d, fa, n in roc(rows)]
    lines += ["", "## Figures", ""]
    plt = pyplot()
    with matplotlib.rc_context(STYLE):
        for name, draw in FIGURES.items():
            drawn = draw(plt, rows)
            if drawn is None:
                continue
            fig, caption = drawn
            fig.tight_layout()
            fig.savefig(out / name)
            plt.close(fig)
            lines += [f"![{name}]({name})", "", caption, ""]
    if failed:
        lines += ["## Failed runs", ""] + [f"- run {r['run']} ({r['attempts']} attempts): "
                                          f"{r['error']}" for r in failed]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
