"""The recorded 3D scene drawn by matplotlib: a still of the impact and ``--animate``.

Draws what the bag's ``/scene/markers`` carry (sim_bridge/scene.py: the base
box and the link capsules at the true pose, the obstacles, the true and the
estimated contact arrows, the CoM and its set point), the same geometry a
Foxglove 3D panel shows, with the simulated time, the controller's mode
(``/control/mode``) and the observer's verdict (``/observer/status``) in the
title. A still at the first contact goes into the report; ``freeflyer analyze
BAG --animate`` writes the whole run as a GIF (Pillow, matplotlib's own
dependency) or, with an ``.mp4`` name, an MP4 where ffmpeg is installed.
Callers pass matplotlib's pyplot (tools/analysis/figures.py ``pyplot``).
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from msgs_py import topics as T
from msgs_py.bag import Deserializer, iter_raw
from msgs_py.codecs import MarkersCodec
from msgs_py.wire import STAMP_END
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.signals import Marker

NS_PER_S = 1_000_000_000
MESH = 10               # facets around a cylinder or a sphere (a coarse mesh: frames are many)
BOX_ALPHA = 0.35        # the base box drawn see-through: the arm is often behind it
VIEW = (20.0, 35.0)     # [deg] elevation and azimuth of the camera (the arm's side)
CONTACT_NS = ("contact_true", "contact_estimated")


@dataclass(frozen=True)
class Scene:
    """A bag's scene: marker frames by time, and the mode and status timelines."""

    t: list[float]                         # [s] each frame's stamp
    frames: list[tuple[Marker, ...]]
    mode: list[tuple[float, str]]          # (time, mode) at each change
    status: list[tuple[float, str]]        # (time, the observer's message) at each change

    def at(self, timeline: list[tuple[float, str]], t: float) -> str:
        i = bisect_right([s for s, _ in timeline], t)
        return timeline[i - 1][1] if i else ""

    def nearest(self, t: float) -> int:
        return int(np.argmin(np.abs(np.asarray(self.t) - t)))

    def impact(self, t: float) -> int:
        """The first frame from ``t`` [s] on that shows a contact arrow (the scene runs at
        20-50 Hz, a short impact can fall between frames: then the frame nearest ``t``)."""
        for i in range(bisect_right(self.t, t - 1e-9), len(self.t)):
            if any(m.ns in CONTACT_NS for m in self.frames[i]):
                return i
        return self.nearest(t)

    def bounds(self) -> tuple[np.ndarray, float]:
        """Centre and half-width of a cube holding every marker of every frame."""
        pts = np.array([m.position for f in self.frames for m in f if m.kind != "arrow"]
                       + [p for f in self.frames for m in f if m.kind == "arrow"
                          for p in m.points])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return 0.5 * (lo + hi), 0.55 * float((hi - lo).max()) + 0.1


def load_scene(bag: str | Path) -> Scene | None:
    """The scene of ``bag``; None if it has no /scene/markers. One pass over the bag; a status
    whose bytes after its stamp are the last one's (most ticks: the observer re-sends its
    last status restamped) says the same and is not deserialized."""
    codec, message, t, frames = MarkersCodec(), Deserializer(bag), [], []
    mode, status, last_tail = [], [], None
    for m in iter_raw(bag, [T.SCENE_MARKERS.name, T.CONTROL_MODE.name, T.OBSERVER_STATUS.name]):
        if m.topic == T.SCENE_MARKERS.name:
            ns, markers = codec.parse(m.data, T.SCENE_MARKERS.name)
            t.append(ns / NS_PER_S)
            frames.append(markers)
        elif m.topic == T.CONTROL_MODE.name:
            mode.append((m.log_time / NS_PER_S, message(m).data))
        elif m.data[STAMP_END:] != last_tail:
            last_tail, msg = m.data[STAMP_END:], message(m)
            if msg.status:
                text, stamp = msg.status[0].message, msg.header.stamp
                if not status or status[-1][1] != text:
                    status.append((stamp.sec + stamp.nanosec / NS_PER_S, text))
    if not frames:
        return None
    return Scene(t, frames, mode, status)


# ------------------------------------------------------------------ drawing
def _surface(ax, X, Y, Z, color) -> None:
    ax.plot_surface(X, Y, Z, color=color[:3], alpha=color[3], linewidth=0, shade=True)


def _draw(ax, m: Marker) -> None:
    R, p, s, c = quat_to_matrix(m.orientation), m.position, m.scale, m.color
    if m.kind == "arrow":
        tail, head = m.points
        d = head - tail
        ax.quiver(*tail, *d, color=c[:3], alpha=c[3], linewidth=2.0, arrow_length_ratio=0.25)
        return
    if m.kind == "cube":
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        v = p + (corners * 0.5 * s) @ R.T
        faces = [[v[i] for i in f] for f in ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4),
                                             (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))]
        ax.add_collection3d(Poly3DCollection(faces, facecolor=c[:3], alpha=min(c[3], BOX_ALPHA),
                                             edgecolor=(0.3, 0.3, 0.3, 0.4)))
        return
    u = np.linspace(0.0, 2.0 * np.pi, MESH + 1)
    if m.kind == "sphere":
        w = np.linspace(0.0, np.pi, MESH // 2 + 1)
        local = 0.5 * s[0] * np.stack([np.outer(np.cos(u), np.sin(w)),
                                       np.outer(np.sin(u), np.sin(w)),
                                       np.outer(np.ones_like(u), np.cos(w))], axis=-1)
    else:                                   # cylinder along its z, centred
        z = np.array([-0.5, 0.5]) * s[2]
        local = np.stack([0.5 * s[0] * np.outer(np.cos(u), np.ones(2)),
                          0.5 * s[1] * np.outer(np.sin(u), np.ones(2)),
                          np.outer(np.ones_like(u), z)], axis=-1)
    world = p + local @ R.T
    _surface(ax, world[..., 0], world[..., 1], world[..., 2], c)


def draw_frame(ax, scene: Scene, i: int, centre: np.ndarray, half: float) -> None:
    """Frame ``i`` of ``scene`` on the 3D axes ``ax`` (cleared first)."""
    ax.clear()
    for m in scene.frames[i]:
        _draw(ax, m)
    for k, set_lim in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        set_lim(centre[k] - half, centre[k] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(*VIEW)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    t = scene.t[i]
    ax.set_title(f"t = {t:6.3f} s   mode {scene.at(scene.mode, t) or '?'}\n"
                 f"{scene.at(scene.status, t) or ''}", fontsize=9)


def scene_figure(plt, scene: Scene, i: int):
    """A figure of frame ``i`` alone (the caller saves and closes it)."""
    fig = plt.figure(figsize=(6.4, 6.0), dpi=100)
    draw_frame(fig.add_subplot(projection="3d"), scene, i, *scene.bounds())
    return fig


def check_writable(path: Path) -> None:
    """RuntimeError if no writer here can write ``path``: an MP4 needs ffmpeg (a GIF needs
    only Pillow). Called before the bag is read, so a bad name fails at once."""
    from matplotlib.animation import FFMpegWriter
    if path.suffix == ".mp4" and not FFMpegWriter.isAvailable():
        raise RuntimeError(f"{path}: an MP4 needs ffmpeg, which is not installed (write a .gif)")


def write_animation(plt, scene: Scene, path: Path, fps: float = 10.0) -> Path:
    """The whole run at ``fps`` frames per simulated second (the scene's frames nearest each),
    played in real time: a GIF, or an MP4 for a ``.mp4`` path (needs ffmpeg)."""
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter
    check_writable(path)
    times = np.arange(scene.t[0], scene.t[-1] + 1e-9, 1.0 / fps)
    picks = [scene.nearest(t) for t in times]
    fig = plt.figure(figsize=(6.4, 6.0), dpi=100)
    ax = fig.add_subplot(projection="3d")
    centre, half = scene.bounds()
    anim = FuncAnimation(fig, lambda k: draw_frame(ax, scene, picks[k], centre, half),
                         frames=len(picks))
    anim.save(path, writer=FFMpegWriter(fps=fps) if path.suffix == ".mp4"
              else PillowWriter(fps=fps))
    plt.close(fig)
    return path
