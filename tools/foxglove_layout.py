"""The Foxglove layout of ``docs/foxglove_layout.json``, built from the catalog and the config.

Four panels, for a live view (``freeflyer launch --foxglove``) or a bag: the
3D scene (``/scene/markers`` in ``world``, no tf needed); the momentum and
joint residuals with their detection thresholds (Eq. 22, config/observer.yaml,
drawn at plus and minus each distinct value); the controller's mode and the
observer's isolated link; the contact force, true (solid) against estimated
(dashed). Written with foxglove-sdk's layout types (``foxglove.layouts``).
``python -m tools.foxglove_layout`` writes the file again (tests/test_foxglove.py
checks that it is current); ``--namespace /robot2 -o FILE`` writes the layout of a
robot launched in that namespace (``freeflyer launch --namespace``).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import foxglove.layouts as fl

from flight.observer import load_observer
from msgs_py import names
from msgs_py import topics as T
from sim_bridge.schema import JOINT_NAMES

LAYOUT_FILE = Path(__file__).resolve().parent.parent / "docs" / "foxglove_layout.json"
AXES = (("x", "#e41a1c"), ("y", "#4daf4a"), ("z", "#377eb8"))
JOINT_COLORS = ("#e41a1c", "#377eb8", "#4daf4a", "#984ea3", "#ff7f00", "#a65628", "#f781bf")


def _thresholds(path: str, values) -> list[fl.PlotSeries]:
    """A constant line at plus and minus each distinct threshold, sampled with ``path``."""
    out = []
    for value in sorted(set(float(v) for v in values)):
        for sign in (1.0, -1.0):
            out.append(fl.PlotSeries(value=f"{path}.@mul(0).@add({sign * value:g})",
                                     label=f"{'+' if sign > 0 else '-'}eps {value:g}",
                                     color="#888888", line_style="dashed"))
    return out


def _residuals(ns: str) -> list[fl.SplitItem]:
    cfg = load_observer()
    momentum = T.OBSERVER_RESIDUAL_MOMENTUM.resolved(ns)
    joints = T.OBSERVER_RESIDUAL_JOINTS.resolved(ns)
    m_series = [fl.PlotSeries(value=f"{momentum}.vector.{a}", label=f"m_ext_c.{a}", color=c)
                for a, c in AXES]
    tau_series = [fl.PlotSeries(value=f"{joints}.effort[{i}]", label=f"tau_ext*.{name}",
                                color=JOINT_COLORS[i]) for i, name in enumerate(JOINT_NAMES)]
    return [
        fl.SplitItem(content=fl.PlotPanel(
            title="momentum residual m_ext_c [N m] (Eq. 72) and thresholds (Eq. 22)",
            config=fl.PlotConfig(paths=m_series + _thresholds(f"{momentum}.vector.x",
                                                              cfg.threshold_m),
                                 y_axis_label="N m"))),
        fl.SplitItem(content=fl.PlotPanel(
            title="joint residuals tau_ext* [N m] (Eq. 20c) and thresholds (Eq. 22)",
            config=fl.PlotConfig(paths=tau_series + _thresholds(f"{joints}.effort[0]",
                                                                cfg.threshold_tau),
                                 y_axis_label="N m"))),
    ]


def _mode(ns: str) -> fl.SplitItem:
    return fl.SplitItem(proportion=0.6, content=fl.StateTransitionsPanel(
        title="mode, isolated link",
        config=fl.StateTransitionsConfig(paths=[
            fl.StateTransitionsSeries(value=f"{T.CONTROL_MODE.resolved(ns)}.data", label="mode"),
            fl.StateTransitionsSeries(value=f"{T.OBSERVER_CONTACT.resolved(ns)}.header.frame_id",
                                      label="isolated link")])))


def _contact_force(ns: str) -> fl.SplitItem:
    series = []
    for topic, what, style in ((T.TRUTH_CONTACT, "true", "solid"),
                               (T.OBSERVER_CONTACT, "estimated", "dashed")):
        series += [fl.PlotSeries(value=f"{topic.resolved(ns)}.wrench.force.{a}",
                                 label=f"{what} f_{a}",
                                 color=c, line_style=style) for a, c in AXES]
    return fl.SplitItem(content=fl.PlotPanel(
        title="contact force in world [N]: true (solid) against estimated (dashed)",
        config=fl.PlotConfig(paths=series, y_axis_label="N")))


def _scene(ns: str) -> fl.SplitItem:
    return fl.SplitItem(proportion=1.2, content=fl.ThreeDeePanel(
        title="scene (world)",
        config=fl.ThreeDeeConfig(
            follow_tf="world", fixed_frame="world",
            topics={T.SCENE_MARKERS.resolved(ns):
                    fl.BaseRendererRosMarkerTopicSettings(visible=True)},
            layers={"grid": fl.BaseRendererGridLayerSettings(frame_id="world", size=4.0,
                                                             divisions=8)},
            camera_state=fl.ThreeDeeCameraState(distance=6.0, perspective=True, phi=60.0,
                                                theta_offset=45.0,
                                                target=(0.3, 0.0, 0.8)))))


def layout(namespace: str = names.DEFAULT) -> fl.Layout:
    """The layout of the robot whose topics are in ``namespace``."""
    right = fl.SplitContainer(direction="column", items=_residuals(namespace) + [
        _mode(namespace), _contact_force(namespace)])
    return fl.Layout(content=fl.SplitContainer(
        direction="row", items=[_scene(namespace), fl.SplitItem(content=right)]))


def layout_text(namespace: str = names.DEFAULT) -> str:
    """The layout as the file holds it: JSON, indented."""
    return json.dumps(json.loads(layout(namespace).to_json()), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.foxglove_layout",
                                     description="write the Foxglove layout")
    parser.add_argument("--namespace", default=names.DEFAULT,
                        help="the robot's namespace (launch --namespace; default /)")
    parser.add_argument("-o", "--output", type=Path, default=LAYOUT_FILE,
                        help=f"the file to write (default {LAYOUT_FILE})")
    args = parser.parse_args(argv)
    try:
        names.check_namespace(args.namespace)
    except names.NamespaceError as exc:
        parser.error(f"--namespace: {exc}")
    args.output.write_text(layout_text(args.namespace))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
