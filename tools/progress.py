"""The progress line of ``freeflyer launch`` (``--quiet``: none).

Every :data:`PERIOD` wall seconds: the simulation time against the scenario's
duration, the real-time factor over the last period, the controller's mode and
the observer's contact state::

    [launch] t 12.40 / 16.00 s (78%) | 0.71x real time | REACTION | contact on link_5

On a terminal the line is refreshed in place below the nodes' output
(:class:`Console` redraws it after each of their lines); otherwise (a log)
each refresh is a line of its own.

The figures come from the graph without slowing it (:class:`Monitor`): the
launcher's own rclpy context subscribes to ``/clock`` and ``/observer/status``
best effort, keep last 1 (the writers never wait for it nor resend to it; DDS
keeps only the newest message) and to ``/control/mode`` as the controller
latches it; nothing spins them: at each refresh the newest message of each is
taken, the others were overwritten in DDS's queue. ``bench/progress.py``
measures the graph's CPU time per tick with and without it.
"""
from __future__ import annotations

import os
import threading
from dataclasses import dataclass, replace

from msgs_py import names

PERIOD = 2.0        # [s wall] between two refreshes
_CLEAR = "\r\x1b[K"     # to the line's start, erase it (a terminal's status line)


class Console:
    """The launcher's output: whole lines as they come (``write``, from several threads) and
    one status line (:meth:`status`): on a terminal kept below the others, redrawn after
    each of them; elsewhere written as a line of its own."""

    def __init__(self, out, tty: bool | None = None):
        self.out = out
        isatty = getattr(out, "isatty", None)        # a line collector (bench/) has none
        self.tty = (callable(isatty) and isatty()) if tty is None else tty
        self._lock = threading.Lock()
        self._status = ""

    def write(self, text: str) -> None:
        with self._lock:
            if self._status:
                self.out.write(_CLEAR)
            self.out.write(text)
            if self._status:
                self.out.write(self._status)
            self.out.flush()

    def flush(self) -> None:
        self.out.flush()

    def status(self, line: str) -> None:
        with self._lock:
            if self.tty:
                self._status = line
                self.out.write(_CLEAR + line)
            else:
                self.out.write(line + "\n")
            self.out.flush()

    def end_status(self) -> None:
        """Leave the last status line where it is: the lines after it go below it."""
        with self._lock:
            if self._status:
                self.out.write("\n")
                self.out.flush()
            self._status = ""


@dataclass(frozen=True)
class Figures:
    """What the graph says at one moment (None: nothing received yet)."""
    sim_s: float | None
    mode: str | None
    contact: str | None


def progress_line(now: Figures, duration_s: float, rtf: float | None) -> str:
    """The line for ``now`` (``rtf``: the real-time factor of the last period)."""
    if now.sim_s is None:
        return "[launch] waiting for the simulation clock (the graph is starting)"
    share = f" ({100 * now.sim_s / duration_s:.0f}%)" if duration_s > 0 else ""
    speed = f" | {rtf:.2f}x real time" if rtf is not None else ""
    return (f"[launch] t {now.sim_s:.2f} / {duration_s:.2f} s{share}{speed} | "
            f"{now.mode or 'mode -'} | {now.contact or 'contact -'}")


class Progress:
    """Writes :func:`progress_line` to ``console`` every :data:`PERIOD` (``poll(now)``, from the
    launcher's loop) from ``read()``'s :class:`Figures`."""

    def __init__(self, console: Console, read, duration_s: float, period: float = PERIOD):
        self.console, self.read, self.duration_s, self.period = console, read, duration_s, period
        self._next: float | None = None
        self._last: tuple[float, float] | None = None     # (wall, sim) of the last line

    def poll(self, wall: float, end_s: float | None = None) -> None:
        """The line if one is due; ``end_s``: the simulated time the run ended at (the
        plant's end line), shown if the graph has told nothing later."""
        if self._next is None:
            self._next = wall + self.period
        if wall < self._next:
            return
        self._next = wall + self.period
        now = self.read()
        if end_s is not None and (now.sim_s is None or now.sim_s < end_s):
            now = replace(now, sim_s=end_s)
        rtf = None
        if now.sim_s is not None and self._last is not None and wall > self._last[0]:
            rtf = (now.sim_s - self._last[1]) / (wall - self._last[0])
        if now.sim_s is not None:
            self._last = (wall, now.sim_s)
        self.console.status(progress_line(now, self.duration_s, rtf))

    def final(self, wall: float, end_s: float | None = None) -> None:
        """The line at the run's end, whenever the last one was (a short run may end before
        its first period, even before the launcher's reader has matched the graph's topics:
        ``end_s``, the plant's end time, then gives the time)."""
        self._next = wall
        self.poll(wall, end_s)


class Monitor:
    """The launcher's reader of the graph's figures (module docstring): a private rclpy
    context and a hidden node in ``namespace``; :meth:`read` takes the newest messages."""

    def __init__(self, namespace: str = names.DEFAULT):
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        from msgs_py import topics as T
        from nodes.executor import raw_subscription
        self.context = Context()
        rclpy.init(context=self.context, args=[],
                   signal_handler_options=SignalHandlerOptions.NO)   # the launcher's own
        self.node = Node(f"_freeflyer_launch_{os.getpid()}", context=self.context,
                         namespace=namespace, start_parameter_services=False)
        newest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        topics = {"clock": (T.CLOCK, newest), "status": (T.OBSERVER_STATUS, newest),
                  "mode": (T.CONTROL_MODE, T.CONTROL_MODE.qos)}
        self.subs = {key: (raw_subscription(self.node, t.type, t.resolved(namespace), qos), t.type)
                     for key, (t, qos) in topics.items()}
        self._kept: dict[str, object] = {}

    def _newest(self, key: str):
        handle, cls = self.subs[key]
        while (got := handle.take_message(cls, False)) is not None:
            self._kept[key] = got[0]
        return self._kept.get(key)

    def read(self) -> Figures:
        clock, status, mode = (self._newest(k) for k in ("clock", "status", "mode"))
        sim_s = clock.clock.sec + clock.clock.nanosec * 1e-9 if clock is not None else None
        contact = status.status[0].message if status is not None and status.status else None
        return Figures(sim_s, mode.data if mode is not None else None, contact)

    def close(self) -> None:
        import rclpy
        for handle, _ in self.subs.values():
            handle.destroy_when_not_in_use()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
