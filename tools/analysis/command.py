"""``freeflyer analyze BAG [--out DIR] [--compare OTHER_BAG]``: metrics and the paper's figures.

Writes into ``DIR`` (default ``<bag>_analysis/``):

* ``metrics.json``: the metrics (:mod:`tools.analysis.metrics` defines them), SI
  units, the unit in each key's suffix;
* ``report.md``: the scenario, the metrics with units, the figures with captions
  saying what each draws;
* ``fig4_contact_force.png`` (estimated vs true force components, Fig. 4),
  ``fig6_contact_force_norm.png`` (|f| around the first contact and over every
  contact; with ``--compare`` both runs, Fig. 6), ``fig7a_residual_momentum.png``
  and ``fig7b_residual_joints.png`` (residuals and the Eq. 22 thresholds as red
  dashed lines, Fig. 7), ``fig8_thrusters_residual.png`` (the thrusters' effect on
  m_ext_c_hat, Fig. 8), ``fig9_com.png`` (Fig. 9), ``fig10_attitude_error.png``
  (Fig. 10), ``fig11_joints.png`` (Fig. 11), ``scene_impact.png`` (the recorded 3D
  scene at the first contact);
* with ``--animate [FILE]``: the recorded scene over the whole run (default
  ``scene.gif`` in ``DIR``; an ``.mp4`` name needs ffmpeg), ``--animate-fps``
  frames per simulated second (default 10).

Progress goes to stderr, a line per stage. Exit code 0; 1 when the bag is
damaged (truncated: what is readable is analysed, one line says what was
lost, as ``freeflyer info`` does); 2 with a one-line error when the path is
not a bag or holds no readable simulation time.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from msgs_py.bag import BagError
from sim_bridge.config import CONFIG_DIR
from tools.analysis.figures import FigureFile, Inputs, make_figures, pyplot
from tools.analysis.load import AnalysisError, load_run, observer_params, thruster_geometry
from tools.analysis.metrics import CompareMetrics, Metrics, compute_metrics
from tools.analysis.report import summary_lines, write_report


@dataclass
class AnalysisResult:
    out: Path
    metrics: Metrics
    figures: dict[str, FigureFile]
    report: Path
    problems: list[str]


def default_out(bag: str | Path) -> Path:
    bag = Path(bag)
    root = bag.with_suffix("") if bag.suffix == ".mcap" else bag
    return root.parent / f"{root.name}_analysis"


def analyze(bag: str | Path, out: str | Path | None = None, compare: str | Path | None = None,
            merge_gap: float = 0.0, observer_config: str | Path = CONFIG_DIR / "observer.yaml",
            figures: bool = True, progress: Callable[[str], None] = lambda s: None,
            actuators_config: str | Path = CONFIG_DIR / "actuators.yaml",
            animate: str | None = None, animate_fps: float = 10.0,
            jobs: int = 1) -> AnalysisResult:
    """Analyse ``bag`` into ``out`` (metrics.json, report.md, figures, drawn by ``jobs``
    processes; with ``animate`` the scene animation, a file name relative to ``out``)."""
    out = Path(out) if out is not None else default_out(bag)
    if animate is not None:
        from tools.analysis.animation import check_writable
        check_writable(out / animate)
    params, geometry = observer_params(observer_config), thruster_geometry(actuators_config)
    progress(f"reading {bag}")
    run = load_run(bag, progress, geometry.names)
    other = other_metrics = None
    if compare is not None:
        progress(f"reading {compare} (compared run)")
        other = load_run(compare, progress, geometry.names)
    progress("computing metrics")
    metrics = compute_metrics(run, params, geometry, merge_gap)
    if other is not None:
        other_metrics = compute_metrics(other, params, geometry, merge_gap)
        metrics.compare = CompareMetrics(str(other.bag), other.scenario, other_metrics.contact,
                                         other.problems)
    out.mkdir(parents=True, exist_ok=True)
    figs: dict[str, FigureFile] = {}
    if figures:
        progress("drawing figures")
        try:
            figs = make_figures(Inputs(run, metrics, params, geometry, other), out, jobs)
        except ImportError as exc:          # matplotlib missing: metrics and report only
            progress(f"no figures: {exc}")
    if animate is not None:
        figs["animation"] = _animation(bag, out / animate, animate_fps, progress)
    metrics.figures = {k: f.path.name for k, f in figs.items()}
    (out / "metrics.json").write_text(metrics.to_json())
    progress("writing report")
    report = write_report(metrics, figs, out, other_metrics)
    return AnalysisResult(out, metrics, figs, report,
                          run.problems + (other.problems if other is not None else []))


def _animation(bag, path: Path, fps: float, progress) -> FigureFile:
    """The scene animation of ``bag`` (tools/analysis/animation.py) at ``path``."""
    from tools.analysis.animation import load_scene, write_animation
    scene = load_scene(bag)
    if scene is None:
        raise AnalysisError(f"{bag}: no /scene/markers to animate")
    progress(f"animating {len(scene.frames)} scene frames into {path} ({fps:g} per s)")
    write_animation(pyplot(), scene, path, fps)
    return FigureFile(path, f"The recorded 3D scene over the run, {fps:g} frames per simulated "
                            "second, played in real time.")


def main(args) -> int:
    """The ``freeflyer analyze`` subcommand (argparse namespace from tools/cli.py)."""
    def progress(s: str) -> None:
        print(f"[analyze] {s}", file=sys.stderr, flush=True)

    try:
        res = analyze(args.bag, args.out, args.compare, args.merge_gap,
                      args.observer_config, progress=progress, animate=args.animate,
                      animate_fps=args.animate_fps, jobs=args.jobs)
    except (BagError, AnalysisError, OSError, RuntimeError) as exc:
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
