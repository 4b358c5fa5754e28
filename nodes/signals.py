"""Stop signals, for node processes and tools alike, without rclpy (the ``freeflyer`` command
line imports it for every command).

* A node process (:func:`nodes.process.init_process`) handles SIGINT and SIGTERM by
  :func:`note_stop`: its spin loops see :func:`stop_requested` and return, and it shuts
  down from the main thread.
* A tool (``freeflyer echo``, ``replay``, ``analyze`` ...) runs :func:`interruptible`:
  either signal raises :class:`Interrupted` where it is, as Ctrl-C does, and the command
  exits 128 + the signal (130, 143) without a traceback.

A signal is process-wide, so is this state (the stop flag and the first signal): the one
module-level state of the nodes.
"""
from __future__ import annotations

import os
import signal
import sys
from contextlib import contextmanager
from typing import Callable, Iterator, NoReturn

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: A node process was asked to stop (note_stop). A plain flag, not a threading.Event: a
#: handler runs between two bytecodes of the main thread, also inside an Event's own lock
#: (a second signal during the first's ``set``), and would wait for it forever (seen: a
#: recorder hung in nested handlers after its launcher died).
_STOP = [False]
_FIRST: list[int] = []         # the first stop signal received, in a node or a tool


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM in a tool (:func:`interruptible`); ``exit_code`` = 128 + the
    signal (130, 143), the shell's convention."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.exit_code = 128 + signum


def note_stop(signum: int) -> None:
    """A node process's handler: stop (:func:`stop_requested`), the signal remembered."""
    _note_signal(signum)
    _STOP[0] = True


def stop_with_launcher() -> None:
    """A node process whose launcher is gone stops too (no signal)."""
    _STOP[0] = True


def stop_requested() -> bool:
    """SIGINT or SIGTERM received by a node process (:func:`note_stop`)."""
    return _STOP[0]


def stop_signal() -> int | None:
    """The first SIGINT or SIGTERM this process received, if any."""
    return _FIRST[0] if _FIRST else None


def _note_signal(signum: int) -> None:
    if not _FIRST:
        _FIRST.append(signum)


def _interrupt(signum: int, _frame) -> None:
    _note_signal(signum)
    raise Interrupted(signum)


@contextmanager
def interruptible() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` in the main thread while inside (also
    when started with SIGINT ignored, as a script's background job is); the handlers
    before are restored on exit."""
    old = {sig: signal.signal(sig, _interrupt) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def exit_now(code: int) -> NoReturn:
    """End the process with ``code`` at once, its work done and what it wrote closed (a
    command's ``main`` returned: bags finished, rclpy shut down): without the interpreter's
    teardown, in which Fast DDS's static destructors sleep 100 ms and join their threads,
    0.15-0.2 s at the end of each process of a launch, one after the other."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):    # a closed or broken pipe: nothing more to say
            pass
    os._exit(code)


def script(main: Callable[..., int]) -> Callable[..., NoReturn]:
    """A console script's entry (pyproject.toml): ``main(args)``, then :func:`exit_now` with
    its exit code. ``main`` itself returns, for a caller in the same process (tests)."""
    def run(args: list[str] | None = None) -> NoReturn:
        exit_now(main(args))
    return run
