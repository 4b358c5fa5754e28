"""The paper's figures from a :class:`~tools.analysis.load.Run`, one function per figure.

Each figure function draws what the bag's topics allow (None when they are
absent) and says in its caption what it draws. Windows: Figs. 4 and 6b span
every contact tick of the runs drawn; Figs. 6a, 7b and 11 the first contact
episode with margins (:func:`margins`); Fig. 8 the stretch before the
first contact; the others the whole run.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import JOINT_NAMES
from tools.analysis.load import ObserverParams, Run, Series, ThrusterGeometry
from tools.analysis.metrics import (Metrics, contact_mask, episode_span_s, episodes,
                                    euler_error, force_norm)
from tools.analysis.thrusters import thruster_residual

FIGURES = {
    "fig4": "fig4_contact_force.png",
    "fig6": "fig6_contact_force_norm.png",
    "fig7a": "fig7a_residual_momentum.png",
    "fig7b": "fig7b_residual_joints.png",
    "fig8": "fig8_thrusters_residual.png",
    "fig9": "fig9_com.png",
    "fig10": "fig10_attitude_error.png",
    "fig11": "fig11_joints.png",
    "scene": "scene_impact.png",
}

#: Fig. 8 spans this many PWM periods before the first contact (each pulse stays visible).
FIG8_PWM_PERIODS = 40

_XYZ = ("x", "y", "z")
_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
           "tab:pink")
STYLE = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 8,
          "axes.grid": True, "grid.alpha": 0.3, "lines.linewidth": 1.1, "figure.dpi": 100,
          "savefig.dpi": 100, "axes.spines.top": False, "axes.spines.right": False,
          "legend.frameon": False}
_THRESHOLD = {"color": "red", "ls": "--", "lw": 1.0,
              "label": r"thresholds $\pm\epsilon$ (Eq. 22)"}

Window = tuple[float, float]


@dataclass
class Inputs:
    """What the figures are drawn from."""

    run: Run
    metrics: Metrics
    params: ObserverParams
    geometry: ThrusterGeometry
    compare: Run | None = None     # the --compare run (Fig. 6)


@dataclass
class Drawing:
    figure: object                 # matplotlib Figure
    caption: str                   # what is drawn: series, topics, window


@dataclass(frozen=True)
class FigureFile:
    path: Path
    caption: str


# =================================================================== windows
def contact_window(runs: Sequence[Run]) -> Window | None:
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


def episode_window(runs: Sequence[Run], before: float, after: float,
                   merge_gap: float = 0.0) -> Window | None:
    """[first episode start - ``before``, first episode end + ``after``] [s] over ``runs``
    (the union of their first episodes), within [0, the last tick]; None without contact."""
    spans = [episode_span_s(r, eps[0]) for r in runs if (eps := episodes(r, merge_gap))]
    if not spans:
        return None
    end = max(r.end_s for r in runs)
    return max(min(a for a, _ in spans) - before, 0.0), min(max(b for _, b in spans) + after,
                                                          end)


def margins(key: str, params: ObserverParams) -> tuple[float, float]:
    """[s] (before, after) the first contact episode in Figs. 6a, 7b and 11.

    Fig. 6a: the impact; Fig. 7b: the residuals' rise and several of their decays (5/K_m,
    Eq. 21); Fig. 11: the approach before the contact and the escape after it.
    """
    decay = 5.0 / params.K_m
    return {"fig6": (0.1, 0.3), "fig7b": (2 * decay, 4 * decay), "fig11": (1.0, 2.0)}[key]


def _figure_window(key: str, x: Inputs, runs: Sequence[Run] | None = None
                   ) -> tuple[Window | None, str]:
    """The window of figure ``key`` and the caption's words about it."""
    before, after = margins(key, x.params)
    w = episode_window(runs or [x.run], before, after, x.metrics.contact.merge_gap_s)
    if w is None:
        return None, "the whole run (no contact)"
    which = "the first contact episode" + (" of either run" if len(runs or ()) > 1 else "")
    return w, (f"{w[0]:.2f}-{w[1]:.2f} s, {which} from {before:.2f} s before to {after:.2f} s "
               "after")


def fig8_window(x: Inputs, ns: np.ndarray) -> tuple[Window, str]:
    """:data:`FIG8_PWM_PERIODS` PWM periods up to the first contact tick (excluded), clipped to
    the samples ``ns`` (all of them when none comes before a contact), and the caption's words
    about it."""
    t0, t1 = float(x.run.t(ns[0])), float(x.run.t(ns[-1]))
    eps = episodes(x.run, x.metrics.contact.merge_gap_s)
    if not eps:
        return (t0, t1), "the whole run (no contact)"
    end = episode_span_s(x.run, eps[0])[0] - x.run.tick_ns * 1e-9
    if end <= t0:
        return (t0, t1), "the whole run (in contact from its first sample)"
    w = max(end - FIG8_PWM_PERIODS * x.geometry.pwm_period, t0), end
    return w, (f"{w[0]:.2f}-{w[1]:.2f} s, the {FIG8_PWM_PERIODS} PWM periods before the first "
               "contact")


# ==================================================================== helpers
def _events(ax, metrics: Metrics) -> None:
    """First contact (grey dash-dot) and detection (purple dotted) as vertical lines."""
    tc, td = metrics.detection.first_contact_s, metrics.detection.detection_s
    if tc is not None:
        ax.axvline(tc, color="0.4", ls="-.", lw=0.9, label="first contact")
    if td is not None:
        ax.axvline(td, color="tab:purple", ls=":", lw=1.3, label="detection (WARN)")


def _label(run: Run) -> str:
    path = CONFIG_DIR / "scenarios" / f"{run.scenario}.yaml"
    try:
        from sim_bridge.schema import load_scenario
        reaction = load_scenario(path).controller.reaction_enabled
    except Exception:   # not one of ours, or an old bag: the scenario name only
        return run.scenario
    return f"{'reaction' if reaction else 'no reaction'} ({run.scenario})"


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


def _zoom(ax, window: Window, series: Sequence[tuple[np.ndarray, np.ndarray]],
          levels: Sequence[float] = ()) -> None:
    """Show ``window`` on ``ax``, its y range fitted to the samples of ``series`` (t, y) inside
    it and to ``levels`` (thresholds that stay in view)."""
    ax.set_xlim(*window)
    ys = [y[(t >= window[0]) & (t <= window[1])] for t, y in series]
    ys = np.concatenate([y[np.isfinite(y)] for y in ys] + [np.asarray(levels, float)])
    if len(ys):
        lo, hi = float(ys.min()), float(ys.max())
        pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.05
        ax.set_ylim(lo - pad, hi + pad)


def _rows(plt, n: int = 3):
    return plt.subplots(n, 1, figsize=(7, 1.8 * n), sharex=True, layout="constrained")


def _joint_grid(plt):
    """Seven axes, joints 1-4 down the left column and 5-7 down the right one."""
    fig, axes = plt.subplots(4, 2, figsize=(8, 7), sharex=True, layout="constrained")
    axes[-1, 1].axis("off")
    axes[-2, 1].set_xlabel("time [s]")
    axes[-2, 1].xaxis.set_tick_params(labelbottom=True)
    axes[-1, 0].set_xlabel("time [s]")
    return fig, axes, axes.T.flatten()[:len(JOINT_NAMES)]


# ==================================================================== figures
def fig4(plt, x: Inputs) -> Drawing | None:
    run = x.run
    if not (len(run.contact) and len(run.obs_contact)):
        return None
    fig, axes = _rows(plt)
    f_true = np.where(contact_mask(run)[:, None], run.contact.v, 0.0)
    for i, ax in enumerate(axes):
        ax.plot(run.t(run.contact.ns), f_true[:, i], "k-", label="true (/truth/contact)")
        ax.plot(run.t(run.obs_contact.ns), run.obs_contact.v[:, i], color=_COLORS[i], ls="--",
                label=r"estimated $\hat f_{ext}$ (Eq. 25, /observer/contact)")
        ax.set_ylabel(f"$f_{{ext,{_XYZ[i]}}}$ [N]")
        _events(ax, x.metrics)
    window = contact_window([run])
    if window:
        axes[0].set_xlim(*window)
    axes[-1].set_xlabel("time [s]")
    _finish(fig, axes, f"Fig. 4: contact force in world, estimated vs true ({run.scenario})")
    return Drawing(fig, "Fig. 4: estimated (Eq. 25, `/observer/contact`) vs true "
                        "(`/truth/contact`) contact force components, world frame.")


def fig6(plt, x: Inputs) -> Drawing | None:
    if not len(x.run.contact):
        return None
    runs = [x.run] + ([x.compare] if x.compare is not None else [])
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.4), layout="constrained")
    zoom, zoom_text = _figure_window("fig6", x, runs)
    series = [(r.t(r.contact.ns), force_norm(r)) for r in runs]
    for ax, window in zip(axes, (zoom, contact_window(runs))):
        for r, (t, fn), color, ls, z in zip(runs, series, ("tab:blue", "tab:red"), ("-", "--"),
                                            (3, 2)):
            # this run on top: its contact is often the shorter one
            ax.plot(t, fn, color=color, ls=ls, zorder=z, label=_label(r))
        if window:
            _zoom(ax, window, series)
        ax.set_ylabel(r"$\|f_{ext}\|$ [N]")
    axes[0].set_title("(a) first contact", loc="left")
    axes[1].set_title("(b) every contact", loc="left")
    axes[1].set_xlabel("time [s]")
    _finish(fig, axes, "Fig. 6: magnitude of the contact force (truth)", ncol=2)
    both = (f" Both runs: this one and `{x.compare.bag}`." if x.compare is not None
            else " One run (no --compare).")
    return Drawing(fig, "Fig. 6: magnitude of the true contact force (`/truth/contact`), (a) "
                        "around the first contact, (b) over every contact." + both
                        + f" Window of (a): {zoom_text}.")


def fig7a(plt, x: Inputs) -> Drawing | None:
    run = x.run
    if not len(run.res_m):
        return None
    fig, axes = _rows(plt)
    for i, ax in enumerate(axes):
        ax.plot(run.t(run.res_m.ns), run.res_m.v[:, i], color=_COLORS[i], label="_residual")
        for s in (1, -1):
            ax.axhline(s * x.params.threshold_m[i], **_THRESHOLD)
        ax.set_ylabel(rf"$\hat m_{{ext,c,{_XYZ[i]}}}$ [N m]")
        _events(ax, x.metrics)
    axes[-1].set_xlabel("time [s]")
    _finish(fig, axes, r"Fig. 7a: residual $\hat m_{ext,c}$ (Eq. 72), base axes "
                       f"({run.scenario})")
    return Drawing(fig, "Fig. 7a: residual m̂_ext,c and its detection thresholds (red dashed).")


def _joints_in_window(plt, x: Inputs, key: str, series: Series,
                      ylabel: Callable[[int], str], thresholds: np.ndarray | None = None):
    """``series`` (n, 7) on the joint grid, in the window of figure ``key``, with its
    +-``thresholds`` kept in view; returns (figure, axes, the caption's window words)."""
    fig, axes, joint_axes = _joint_grid(plt)
    window, text = _figure_window(key, x)
    t = x.run.t(series.ns)
    for i, ax in enumerate(joint_axes):
        ax.plot(t, series.v[:, i], color=_COLORS[i], label="_series")
        levels = () if thresholds is None else (thresholds[i], -thresholds[i])
        for level in levels:
            ax.axhline(level, **_THRESHOLD)
        ax.set_ylabel(ylabel(i))
        _events(ax, x.metrics)
        if window:
            _zoom(ax, window, [(t, series.v[:, i])], levels)
    return fig, axes, text


def fig7b(plt, x: Inputs) -> Drawing | None:
    run = x.run
    if not len(run.res_tau):
        return None
    fig, axes, text = _joints_in_window(plt, x, "fig7b", run.res_tau,
                                        lambda i: rf"$\hat\tau^*_{{ext,{i + 1}}}$ [N m]",
                                        x.params.threshold_tau)
    _finish(fig, axes, rf"Fig. 7b: residual $\hat\tau^*_{{ext}}$ (Eq. 20c) ({run.scenario})")
    return Drawing(fig, "Fig. 7b: residual τ̂*_ext and its detection thresholds (red dashed). "
                        f"Window: {text}.")


def fig8(plt, x: Inputs) -> Drawing | None:
    part = thruster_residual(x.run, x.params, x.geometry)
    if part is None:
        return None
    fig, axes = _rows(plt, 4)
    t = x.run.t(part.ns)
    window, window_text = fig8_window(x, part.ns)
    for i in range(3):
        axes[0].plot(t, part.f_thr[:, i], color=_COLORS[i], label="_f_thr", gid=f"f_thr.{i}")
        axes[0].step(t, part.f_b[:, i], where="post", color=_COLORS[i], ls="--", lw=0.9,
                     label="_f_b", gid=f"f_b.{i}")
        ax = axes[i + 1]
        ax.plot(t, part.residual[:, i], color=_COLORS[i], label="_residual", gid=f"m_ext_c.{i}")
        ax.plot(t, part.thrusters[:, i], color="k", lw=0.8, gid=f"thrusters.{i}",
                label=r"thrusters' part of $\hat m_{ext,c}$ (Eq. 21) with the held $f_b$")
        ax.set_ylabel(rf"$\hat m_{{ext,c,{_XYZ[i]}}}$ [N m]")
        _zoom(ax, window, [(t, part.residual[:, i]), (t, part.thrusters[:, i])])
    axes[0].plot([], [], color="0.4", label="actual thrust force $f_{thr}$ (/truth/thrusters)")
    axes[0].plot([], [], color="0.4", ls="--", lw=0.9,
                 label="commanded $f_b$ (/actuators/base_wrench)")
    axes[0].set_ylabel("base force [N]\n(x, y, z as below)")
    _zoom(axes[0], window, [(t, part.f_thr[:, i]) for i in range(3)]
          + [(t, part.f_b[:, i]) for i in range(3)])
    axes[-1].set_xlabel("time [s]")
    _finish(fig, axes, "Fig. 8: the thrusters' effect on the residual $\\hat m_{ext,c}$, base "
                       f"axes ({x.run.scenario})", ncol=2)
    return Drawing(fig, (
        "Fig. 8: the thrusters' effect on the residual m̂_ext,c (base axes). Top: the "
        "thrusters' actual force (`/truth/thrusters` through the thruster geometry of "
        "`config/actuators.yaml`, solid) and the commanded base force f_b "
        "(`/actuators/base_wrench`, dashed). Below: m̂_ext,c (`/observer/residual_momentum`, "
        "colour) and its thrusters' part (black) with the held f_b (the paper's input): the "
        "torque about C of the actual minus the commanded thrust, through the observer's filter "
        "(Eq. 21; `tools/analysis/thrusters.py`). "
        + ("The observer integrated its model of the thrust over each tick "
           "(`observer.thrust: pwm_model`), so m̂_ext,c is free of that part. "
           if x.params.thrust == "pwm_model" else
           "The observer took the held f_b (`observer.thrust: allocated`), so m̂_ext,c "
           "carries that part. ")
        + f"Window: {window_text}."))


def fig9(plt, x: Inputs) -> Drawing | None:
    run = x.run
    if not len(run.com):
        return None
    fig, axes = _rows(plt)
    p0 = run.com.v[0]
    for i, ax in enumerate(axes):
        ax.plot(run.t(run.com.ns), (run.com.v[:, i] - p0[i]) * 1e3, color=_COLORS[i],
                label="_com")
        ax.set_ylabel(f"$\\Delta p_{{c,{_XYZ[i]}}}$ [mm]")
        _events(ax, x.metrics)
    axes[-1].set_xlabel("time [s]")
    _finish(fig, axes, f"Fig. 9: CoM position in world w.r.t. $p_c(t_0)$ = "
                       f"{np.round(p0, 3).tolist()} m ({run.scenario})")
    return Drawing(fig, "Fig. 9: CoM of the whole robot (`/truth/com`) relative to its initial "
                        "position.")


def fig10(plt, x: Inputs) -> Drawing | None:
    run = x.run
    if not len(run.base_q):
        return None
    e = np.degrees(euler_error(run))
    fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
    for i, lab in enumerate(("roll", "pitch", "yaw")):
        ax.plot(run.t(run.base_q.ns), e[:, i], color=_COLORS[i], label=lab)
    _events(ax, x.metrics)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("Euler-angle error [deg]")
    _finish(fig, ax, f"Fig. 10: base attitude error w.r.t. the initial attitude "
                     f"({run.scenario})", ncol=5)
    return Drawing(fig, "Fig. 10: roll-pitch-yaw error of the base w.r.t. its initial attitude.")


def fig11(plt, x: Inputs) -> Drawing | None:
    run = x.run
    if not len(run.joints):
        return None
    fig, axes, text = _joints_in_window(plt, x, "fig11", run.joints,
                                        lambda i: f"$q_{i + 1}$ [rad]")
    _finish(fig, axes, f"Fig. 11: joint angles ({run.scenario})")
    return Drawing(fig, f"Fig. 11: joint angles (`/truth/joint_states`). Window: {text}.")


def scene_impact(plt, x: Inputs) -> Drawing | None:
    """The recorded 3D scene at the first contact (tools/analysis/animation.py)."""
    from tools.analysis.animation import load_scene, scene_figure
    t = x.metrics.contact.first_contact_s
    scene = None if t is None else load_scene(x.run.bag)
    if scene is None:
        return None
    i = scene.impact(t)
    return Drawing(scene_figure(plt, scene, i), (
        f"The scene at t = {scene.t[i]:.3f} s, the first `/scene/markers` frame showing the "
        f"contact (first contact at {t:.3f} s): the robot at its true pose, the obstacles, "
        "the true (`/truth/contact`) and estimated (`/observer/contact`) force arrows, the "
        "CoM and its set point; mode and the observer's status above."))


DRAW: dict[str, Callable[..., Drawing | None]] = {
    "fig4": fig4, "fig6": fig6, "fig7a": fig7a, "fig7b": fig7b, "fig8": fig8, "fig9": fig9,
    "fig10": fig10, "fig11": fig11, "scene": scene_impact}


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend (ImportError without matplotlib)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def draw(key: str, x: Inputs) -> Drawing | None:
    """Figure ``key`` of :data:`FIGURES` alone (the caller closes it)."""
    import matplotlib
    plt = pyplot()
    with matplotlib.rc_context(STYLE):
        return DRAW[key](plt, x)


def make_figures(x: Inputs, out: Path, jobs: int = 1) -> dict[str, FigureFile]:
    """Write the figures that the bag's topics allow into ``out``; {figure key: file}.
    ``jobs`` > 1: drawn by that many processes forked from this one (each inherits ``x``),
    the scene (the slowest: it reads its markers from the bag) first."""
    global _DRAWING
    _DRAWING = (x, out)
    pyplot()                    # imported once, before the drawers fork (each inherits it)
    try:
        if jobs > 1:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor
            order = sorted(FIGURES, key=lambda key: key != "scene")
            with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("fork")) as pool:
                captions = dict(zip(order, pool.map(_draw, order)))
        else:
            captions = {key: _draw(key) for key in FIGURES}
    finally:
        _DRAWING = None
    return {key: FigureFile(out / name, captions[key]) for key, name in FIGURES.items()
            if captions[key] is not None}


#: (inputs, output directory) of the figures being drawn (make_figures: a forked drawer
#: inherits them)
_DRAWING: tuple[Inputs, Path] | None = None


def _draw(key: str) -> str | None:
    """Draw figure ``key`` of :data:`_DRAWING` into its file; its caption (None: the bag's
    topics do not allow it)."""
    import matplotlib
    x, out = _DRAWING
    plt = pyplot()
    with matplotlib.rc_context(STYLE):
        drawing = DRAW[key](plt, x)
        if drawing is None:
            return None
        drawing.figure.savefig(out / FIGURES[key])
        plt.close(drawing.figure)
    return drawing.caption
