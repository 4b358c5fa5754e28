"""The Foxglove layout of ``docs/foxglove_layout.json``, built from the catalog and the config.

Four panels, for a live view (``freeflyer launch --foxglove``) or a bag: the
3D scene (``/scene/markers`` in ``world``, no tf needed); the momentum and
joint residuals with their detection thresholds (Eq. 22, config/observer.yaml,
drawn at plus and minus each distinct value); the controller's mode and the
observer's isolated link; the contact force, true (solid) against estimated
(dashed). Written with foxglove-sdk's layout types (``foxglove.layouts``).
``python -m tools.foxglove_layout`` writes the file again (tests/test_foxglove.py
checks that it is current).
"""
from __future__ import annotations

import json
from pathlib import Path

import foxglove.layouts as fl

from flight.observer import load_observer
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


def _residuals() -> list[fl.SplitItem]:
    cfg = load_observer()
    momentum = T.OBSERVER_RESIDUAL_MOMENTUM.name
    joints = T.OBSERVER_RESIDUAL_JOINTS.name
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


def _mode() -> fl.SplitItem:
    return fl.SplitItem(proportion=0.6, content=fl.StateTransitionsPanel(
        title="mode, isolated link",
        config=fl.StateTransitionsConfig(paths=[
            fl.StateTransitionsSeries(value=f"{T.CONTROL_MODE.name}.data", label="mode"),
            fl.StateTransitionsSeries(value=f"{T.OBSERVER_CONTACT.name}.header.frame_id",
                                      label="isolated link")])))


def _contact_force() -> fl.SplitItem:
    series = []
    for topic, what, style in ((T.TRUTH_CONTACT, "true", "solid"),
                               (T.OBSERVER_CONTACT, "estimated", "dashed")):
        series += [fl.PlotSeries(value=f"{topic.name}.wrench.force.{a}", label=f"{what} f_{a}",
                                 color=c, line_style=style) for a, c in AXES]
    return fl.SplitItem(content=fl.PlotPanel(
        title="contact force in world [N]: true (solid) against estimated (dashed)",
        config=fl.PlotConfig(paths=series, y_axis_label="N")))


def _scene() -> fl.SplitItem:
    return fl.SplitItem(proportion=1.2, content=fl.ThreeDeePanel(
        title="scene (world)",
        config=fl.ThreeDeeConfig(
            follow_tf="world", fixed_frame="world",
            topics={T.SCENE_MARKERS.name: fl.BaseRendererRosMarkerTopicSettings(visible=True)},
            layers={"grid": fl.BaseRendererGridLayerSettings(frame_id="world", size=4.0,
                                                             divisions=8)},
            camera_state=fl.ThreeDeeCameraState(distance=6.0, perspective=True, phi=60.0,
                                                theta_offset=45.0,
                                                target=(0.3, 0.0, 0.8)))))


def layout() -> fl.Layout:
    right = fl.SplitContainer(direction="column",
                              items=_residuals() + [_mode(), _contact_force()])
    return fl.Layout(content=fl.SplitContainer(
        direction="row", items=[_scene(), fl.SplitItem(content=right)]))


def layout_text() -> str:
    """The layout as the file holds it: JSON, indented."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


if __name__ == "__main__":
    LAYOUT_FILE.write_text(layout_text())
    print(f"wrote {LAYOUT_FILE}")
